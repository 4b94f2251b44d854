//! Seed roles and shards.

use core::ops::Range;

use serde::{Deserialize, Serialize};

use super::protocol::ProtocolSeeds;

/// Why a set of seed roles, or a shard, was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SeedError {
    /// A role has no seed.
    #[error("the {role} seeds are empty")]
    Empty {
        /// The role.
        role: &'static str,
    },
    /// Two roles share a seed: a run would be used both to choose and to score (or to fit and
    /// to verify).
    #[error("the {a} seeds {a_range:?} and the {b} seeds {b_range:?} overlap (seed {seed}); seed roles must be disjoint")]
    Overlap {
        /// One role.
        a: &'static str,
        /// Its seeds.
        a_range: Range<u64>,
        /// The other role.
        b: &'static str,
        /// Its seeds.
        b_range: Range<u64>,
        /// The first seed in both.
        seed: u64,
    },
    /// The test seeds overflow a 64-bit seed.
    #[error("--seed-start {seed_start} with --seeds {seeds}: the test seeds or the nominal test seeds ({factor} per test seed) overflow a 64-bit seed")]
    Overflow {
        /// First test seed.
        seed_start: u64,
        /// Test seeds.
        seeds: u64,
        /// Nominal test runs per fault test seed.
        factor: u64,
    },
    /// No test seed.
    #[error("--seeds must be at least 1 (the study needs test seeds)")]
    NoTestSeeds,
    /// A shard `I/N` with `N = 0` or `I ≥ N`, or text that is not `I/N`.
    #[error("shard {0:?}: expected I/N with 0 ≤ I < N")]
    BadShard(String),
}

/// Which seeds each stage of the study uses. Every simulated run is a `(scenario, severity,
/// seed)`: the training runs (bin edges, learning, calibration, verification) are nominal;
/// tuning runs (one set per fault at severity 1, one nominal set) choose the configuration,
/// the adaptation policy and the learned diagnosis; test runs (every fault × severity, and
/// nominal) are scored once, after every choice is frozen. All eight ranges are pairwise
/// disjoint ([`check`](Self::check), which [`run_shard`](super::run_shard) calls first): no run
/// is used both to choose and to score, and no nominal test run shares its seed — its noise —
/// with a fault run.
///
/// ```
/// use infotwin::study::{ProtocolSeeds, SeedError, SeedRoles};
/// let p = ProtocolSeeds {
///     edges: 50_000, learn: [50_001, 50_010], calibrate: [50_011, 50_030],
///     verify: [50_031, 50_150], tune: [60_000, 60_004], nominal_tune: [60_005, 60_024],
///     nominal_test_offset: 1_000_000,
/// };
/// let r = SeedRoles::from_protocol(&p, 4, 1, 50, false)?;
/// assert_eq!(r.test, 1..51);
/// assert_eq!(r.nominal_test, 1_000_004..1_000_204);
/// // test seeds that run into the training seeds are refused, naming both ranges
/// let e = SeedRoles::from_protocol(&p, 4, 49_990, 50, false).unwrap_err();
/// assert!(e.to_string().contains("50000..50001") && e.to_string().contains("49990..50040"));
/// # Ok::<(), SeedError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedRoles {
    /// The nominal runs the twin is fitted on ([`FitData`](crate::fit::FitData)'s roles);
    /// flattened: its keys stand beside the others'.
    #[serde(flatten)]
    pub train: TrainSeeds,
    /// Fault runs (severity 1, every fault) the choices are made on.
    pub tune: Range<u64>,
    /// Nominal runs whose false alarms the configuration choice counts.
    pub nominal_tune: Range<u64>,
    /// Fault test seeds (every fault × severity).
    pub test: Range<u64>,
    /// Nominal test seeds (the realised false-alarm rates).
    pub nominal_test: Range<u64>,
}

fn first_overlap(a: &Range<u64>, b: &Range<u64>) -> Option<u64> {
    let lo = a.start.max(b.start);
    (lo < a.end.min(b.end)).then_some(lo)
}

/// The training seeds of a study: the nominal runs of each role of a
/// [`FitData`](crate::fit::FitData).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrainSeeds {
    /// The nominal run the bin edges are fitted on.
    pub edges: u64,
    /// Nominal runs the fleet baseline is learned on.
    pub learn: Range<u64>,
    /// Nominal runs the Gumbel laws are fitted on.
    pub calibrate: Range<u64>,
    /// Nominal runs held out of the Gumbel fit, for the verification factor.
    pub verify: Range<u64>,
}

impl TrainSeeds {
    /// The roles, by name, in the order a study records them.
    fn named(&self) -> [(&'static str, Range<u64>); 4] {
        [
            ("edge", self.edges..self.edges.saturating_add(1)),
            ("learning", self.learn.clone()),
            ("calibration", self.calibrate.clone()),
            ("verification", self.verify.clone()),
        ]
    }
}

/// `[first, last]` as a range.
fn span(s: [u64; 2]) -> Range<u64> {
    s[0]..s[1].saturating_add(1)
}

/// `[first, last]` of a non-empty range.
pub(crate) fn first_last(r: &Range<u64>) -> [u64; 2] {
    [r.start, r.end.saturating_sub(1)]
}

impl SeedRoles {
    /// The roles, by name.
    fn named(&self) -> [(&'static str, Range<u64>); 8] {
        let [e, l, c, v] = self.train.named();
        [
            e,
            l,
            c,
            v,
            ("fault tuning", self.tune.clone()),
            ("nominal tuning", self.nominal_tune.clone()),
            ("fault test", self.test.clone()),
            ("nominal test", self.nominal_test.clone()),
        ]
    }

    /// Checks that no role is empty and that the roles are pairwise disjoint.
    ///
    /// # Errors
    /// [`SeedError::Empty`]; [`SeedError::Overlap`] naming both roles and their ranges.
    pub fn check(&self) -> Result<(), SeedError> {
        let named = self.named();
        for (role, r) in &named {
            if r.is_empty() {
                return Err(SeedError::Empty { role });
            }
        }
        for (i, (a, ra)) in named.iter().enumerate() {
            for (b, rb) in &named[i + 1..] {
                if let Some(seed) = first_overlap(ra, rb) {
                    return Err(SeedError::Overlap {
                        a,
                        a_range: ra.clone(),
                        b,
                        b_range: rb.clone(),
                        seed,
                    });
                }
            }
        }
        Ok(())
    }

    /// The roles of a protocol: its training and tuning seeds (with `quick`: the first 3, 3,
    /// 3, 1 and 1 of them), fault test seeds `seed_start..seed_start + seeds`, and
    /// `nominal_runs_per_seed` nominal test seeds per test seed from the protocol's offset
    /// ([`ProtocolSeeds::nominal_test_offset`]). Checked ([`check`](Self::check)).
    ///
    /// # Errors
    /// [`SeedError::NoTestSeeds`], [`SeedError::Overflow`], and as [`check`](Self::check).
    pub fn from_protocol(
        p: &ProtocolSeeds,
        nominal_runs_per_seed: u64,
        seed_start: u64,
        seeds: u64,
        quick: bool,
    ) -> Result<Self, SeedError> {
        if seeds == 0 {
            return Err(SeedError::NoTestSeeds);
        }
        let overflow = SeedError::Overflow {
            seed_start,
            seeds,
            factor: nominal_runs_per_seed,
        };
        let test_end = seed_start.checked_add(seeds).ok_or(overflow.clone())?;
        let at = |s: u64| {
            s.checked_mul(nominal_runs_per_seed)
                .and_then(|x| x.checked_add(p.nominal_test_offset))
        };
        let (Some(nominal_start), Some(nominal_end)) = (at(seed_start), at(test_end)) else {
            return Err(overflow);
        };
        let first = |r: Range<u64>, n: u64| r.start..r.start + n.min(r.end - r.start);
        let (l, c, v, t, nt) = if quick {
            (3, 3, 3, 1, 1)
        } else {
            (u64::MAX, u64::MAX, u64::MAX, u64::MAX, u64::MAX)
        };
        let roles = SeedRoles {
            train: TrainSeeds {
                edges: p.edges,
                learn: first(span(p.learn), l),
                calibrate: first(span(p.calibrate), c),
                verify: first(span(p.verify), v),
            },
            tune: first(span(p.tune), t),
            nominal_tune: first(span(p.nominal_tune), nt),
            test: seed_start..test_end,
            nominal_test: nominal_start..nominal_end,
        };
        roles.check()?;
        Ok(roles)
    }

    /// `[first, last]` of the roles `validation.json` reports: `train` (edges, learning,
    /// calibration, verification), `tune` (fault and nominal tuning), `test`, `nominal_test`.
    pub fn spans(&self) -> SeedSpans {
        let lo_hi = |rs: &[Range<u64>]| {
            let lo = rs.iter().map(|r| r.start).min().unwrap_or(0);
            let hi = rs.iter().map(|r| r.end).max().unwrap_or(1);
            [lo, hi.saturating_sub(1)]
        };
        SeedSpans {
            train: lo_hi(&self.train.named().map(|(_, r)| r)),
            tune: lo_hi(&[self.tune.clone(), self.nominal_tune.clone()]),
            test: first_last(&self.test),
            nominal_test: first_last(&self.nominal_test),
        }
    }
}

/// The seed roles as `validation.json` reports them: `[first, last]` per role.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedSpans {
    /// Training runs (edges, learning, calibration, verification).
    pub train: [u64; 2],
    /// Tuning runs (fault and nominal).
    pub tune: [u64; 2],
    /// Fault test seeds.
    pub test: [u64; 2],
    /// Nominal test seeds.
    pub nominal_test: [u64; 2],
}

/// One share of a study: shard `index` of `count` records and scores the test seeds `s` with
/// `(s − first test seed) mod count = index` (and the nominal test seeds likewise).
///
/// ```
/// use infotwin::study::Shard;
/// let s: Shard = "1/3".parse()?;
/// assert_eq!((s.index(), s.count()), (1, 3));
/// assert!("3/3".parse::<Shard>().is_err());
/// # Ok::<(), infotwin::study::SeedError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    index: u64,
    count: u64,
}

impl Shard {
    /// The whole study in one process.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// [`SeedError::BadShard`] unless `index < count`.
    pub fn new(index: u64, count: u64) -> Result<Self, SeedError> {
        if index < count {
            Ok(Shard { index, count })
        } else {
            Err(SeedError::BadShard(format!("{index}/{count}")))
        }
    }
    /// This shard's index.
    pub fn index(&self) -> u64 {
        self.index
    }
    /// Shards in the study.
    pub fn count(&self) -> u64 {
        self.count
    }
    /// Whether seed `seed` of `range` is this shard's.
    pub fn owns(&self, range: &Range<u64>, seed: u64) -> bool {
        range.contains(&seed) && (seed - range.start) % self.count == self.index
    }
}

impl core::str::FromStr for Shard {
    type Err = SeedError;
    fn from_str(s: &str) -> Result<Self, SeedError> {
        let bad = || SeedError::BadShard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let i = i.trim().parse().map_err(|_| bad())?;
        let n = n.trim().parse().map_err(|_| bad())?;
        Shard::new(i, n).map_err(|_| bad())
    }
}

impl core::fmt::Display for Shard {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

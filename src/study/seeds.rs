//! Seed roles and shards.

use core::ops::Range;

use serde::{Deserialize, Serialize};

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
    #[error("--seed-start {seed_start} with --seeds {seeds}: the nominal test seeds (seed-start + {factor} × seeds) overflow a 64-bit seed")]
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
/// tuning runs (one set per fault at severity 1, one nominal set) choose the configuration;
/// test runs (every fault × severity, and nominal) are scored. The constructor refuses:
///
/// * overlapping training sub-roles (a verification run must be held out of calibration, …);
/// * a training seed that is also a tuning or test seed, a tuning seed that is also a test
///   seed — within one role, fault and nominal runs may share a seed (the same noise, a
///   different scenario).
///
/// ```
/// use infotwin::study::{SeedError, SeedRoles};
/// let r = SeedRoles::standard(1, 50, false)?;
/// assert_eq!(r.test(), 1..51);
/// assert_eq!(r.nominal_test(), 1..201);
/// // test seeds that run into the training seeds are refused
/// assert!(matches!(SeedRoles::standard(49_990, 5, false), Err(SeedError::Overlap { .. })));
/// # Ok::<(), SeedError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedRoles {
    edges: u64,
    learn: Range<u64>,
    calibrate: Range<u64>,
    verify: Range<u64>,
    tune: Range<u64>,
    nominal_tune: Range<u64>,
    test: Range<u64>,
    nominal_test: Range<u64>,
}

/// Held-out nominal test runs per fault test seed (more nominal hours to measure a rate of one
/// alarm per hour).
pub const NOMINAL_TEST_FACTOR: u64 = 4;

fn first_overlap(a: &Range<u64>, b: &Range<u64>) -> Option<u64> {
    let lo = a.start.max(b.start);
    (lo < a.end.min(b.end)).then_some(lo)
}

impl SeedRoles {
    /// Seed roles from explicit ranges (`edges` is one seed).
    ///
    /// # Errors
    /// [`SeedError::Empty`] for an empty range, [`SeedError::Overlap`] as described on the type.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        edges: u64,
        learn: Range<u64>,
        calibrate: Range<u64>,
        verify: Range<u64>,
        tune: Range<u64>,
        nominal_tune: Range<u64>,
        test: Range<u64>,
        nominal_test: Range<u64>,
    ) -> Result<Self, SeedError> {
        let roles = SeedRoles {
            edges,
            learn,
            calibrate,
            verify,
            tune,
            nominal_tune,
            test,
            nominal_test,
        };
        let edges_r = edges..edges.saturating_add(1);
        let named: [(&'static str, &Range<u64>, u8); 8] = [
            ("edge", &edges_r, 0),
            ("learning", &roles.learn, 1),
            ("calibration", &roles.calibrate, 2),
            ("verification", &roles.verify, 3),
            ("fault tuning", &roles.tune, 10),
            ("nominal tuning", &roles.nominal_tune, 10),
            ("fault test", &roles.test, 20),
            ("nominal test", &roles.nominal_test, 20),
        ];
        for (role, r, _) in &named {
            if r.is_empty() {
                return Err(SeedError::Empty { role });
            }
        }
        for (i, (a, ra, ga)) in named.iter().enumerate() {
            for (b, rb, gb) in &named[i + 1..] {
                // the same group (tuning, test) may share seeds across fault and nominal runs
                if ga == gb && *ga >= 10 {
                    continue;
                }
                if let Some(seed) = first_overlap(ra, rb) {
                    return Err(SeedError::Overlap {
                        a,
                        a_range: (*ra).clone(),
                        b,
                        b_range: (*rb).clone(),
                        seed,
                    });
                }
            }
        }
        Ok(roles)
    }

    /// The study's standard roles: edges from seed 50 000, learning 50 001–50 010, calibration
    /// 50 011–50 030, verification 50 031–50 150, fault tuning 60 000–60 004, nominal tuning
    /// 60 000–60 019 (with `quick`: the first 3, 3, 3, 1 and 1 of them); fault test seeds
    /// `seed_start..seed_start + seeds`, nominal test seeds `seed_start..seed_start +`
    /// [`NOMINAL_TEST_FACTOR`]` × seeds`.
    ///
    /// # Errors
    /// [`SeedError::NoTestSeeds`], [`SeedError::Overflow`], [`SeedError::Overlap`].
    pub fn standard(seed_start: u64, seeds: u64, quick: bool) -> Result<Self, SeedError> {
        if seeds == 0 {
            return Err(SeedError::NoTestSeeds);
        }
        let end = seeds
            .checked_mul(NOMINAL_TEST_FACTOR)
            .and_then(|n| seed_start.checked_add(n))
            .ok_or(SeedError::Overflow {
                seed_start,
                seeds,
                factor: NOMINAL_TEST_FACTOR,
            })?;
        let first = |r: Range<u64>, n: u64| r.start..r.start + n.min(r.end - r.start);
        let (l, c, v, t, nt) = if quick {
            (3, 3, 3, 1, 1)
        } else {
            (10, 20, 120, 5, 20)
        };
        Self::new(
            50_000,
            first(50_001..50_011, l),
            first(50_011..50_031, c),
            first(50_031..50_151, v),
            first(60_000..60_005, t),
            first(60_000..60_020, nt),
            seed_start..seed_start + seeds,
            seed_start..end,
        )
    }

    /// The nominal run the bin edges are fitted on.
    pub fn edges(&self) -> u64 {
        self.edges
    }
    /// Nominal runs the fleet baseline is learned on.
    pub fn learn(&self) -> Range<u64> {
        self.learn.clone()
    }
    /// Nominal runs the Gumbel laws are fitted on.
    pub fn calibrate(&self) -> Range<u64> {
        self.calibrate.clone()
    }
    /// Nominal runs held out of the Gumbel fit, for the verification factor.
    pub fn verify(&self) -> Range<u64> {
        self.verify.clone()
    }
    /// Fault runs (severity 1, every fault) the configuration is chosen on.
    pub fn tune(&self) -> Range<u64> {
        self.tune.clone()
    }
    /// Nominal runs whose false alarms the configuration choice counts.
    pub fn nominal_tune(&self) -> Range<u64> {
        self.nominal_tune.clone()
    }
    /// Fault test seeds (every fault × severity).
    pub fn test(&self) -> Range<u64> {
        self.test.clone()
    }
    /// Nominal test seeds (the realised false-alarm rate).
    pub fn nominal_test(&self) -> Range<u64> {
        self.nominal_test.clone()
    }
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

//! A shard's share of a study, as written to `part-I-of-N.json`, and the checks that parts form
//! one study.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::{io, MergeError, StudyError};
use super::run::Settings;
use super::seeds::Shard;
use super::train::{Classical, TwinConfig};
use crate::batch::FailedItem;

/// Version of the [`Part`] file format.
pub(crate) const PART_VERSION: u32 = 5;

/// The detectors compared at matched false-alarm rates, in `validation.json`'s order. A test
/// run's [`TestRun::oc`] holds the first four; the union is drawn from the two classical ones.
pub(crate) const OC_DETECTORS: [&str; 5] = [
    "twin",
    "twin_info_only",
    "error_cusum",
    "innovation_cusum",
    "classical_union",
];

/// Serde of an `f64` that may be non-finite: a number, or `"NaN"`, `"inf"`, `"-inf"`.
mod any_f64 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Repr {
        N(f64),
        S(String),
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if *v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        match Repr::deserialize(d)? {
            Repr::N(x) => Ok(x),
            Repr::S(s) => match s.as_str() {
                "NaN" => Ok(f64::NAN),
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                _ => Err(serde::de::Error::custom(format!("not a number: {s}"))),
            },
        }
    }
}

/// A configuration as trained and tuned (the same in every shard).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Tuned {
    pub(crate) tuning_detection_rate: f64,
    pub(crate) tuning_median_delay_s: Option<f64>,
    pub(crate) tuning_false_alarms: usize,
    pub(crate) calibrated: bool,
    #[serde(with = "any_f64")]
    pub(crate) threshold_factor: f64,
}

/// Everything chosen on the training and tuning seeds: the same in every shard.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Frozen {
    pub(crate) plant: String,
    pub(crate) dt_s: f64,
    /// The protocol's detection deadline for this plant, s.
    pub(crate) deadline_s: f64,
    pub(crate) tube: f64,
    pub(crate) error_unit: String,
    /// `(name, kind, expected cause)`.
    pub(crate) faults: Vec<(String, String, String)>,
    /// Fault onset per fault (from its tuning runs; 0 without one).
    pub(crate) onsets: Vec<f64>,
    /// Every configuration tried, trained and tuned or with the reason it was not.
    pub(crate) configs: Vec<(TwinConfig, Result<Tuned, String>)>,
    /// Index into `configs` of the best configuration and of the best fleet one.
    pub(crate) best: usize,
    pub(crate) best_fleet: usize,
    /// The best configuration whose features are optimizer inputs and actions only.
    pub(crate) best_info: Option<usize>,
    pub(crate) classical: Classical,
    /// The twin policy chosen on the tuning seeds (index into the twin policies), and each
    /// policy's mean RMSE ratio to the fixed controller there.
    pub(crate) policy: usize,
    pub(crate) tune_ratios: Vec<Option<f64>>,
    /// Nominal runs: learning, calibration, verification, tuning.
    pub(crate) nominal_runs: [usize; 4],
    /// Hours the best configuration was verified on, and the hours
    /// [`nominal_hours_needed`](crate::fit::nominal_hours_needed) asks for at the target rate.
    pub(crate) verification_hours: [f64; 2],
    /// Recorded training and tuning loops, and those that failed.
    pub(crate) training_items: usize,
    pub(crate) failed_training: Vec<FailedItem>,
    /// Recorded test loops and adapting loops of the whole study.
    pub(crate) test_items: usize,
    pub(crate) adapt_items: usize,
    /// Adapting loops on the tuning seeds (the policy's choice, and each candidate's nominal
    /// tuning runs), run by every shard.
    pub(crate) tune_adapt_items: usize,
    /// Per twin policy ([`Adapt::TWIN_POLICIES`](super::Adapt::TWIN_POLICIES) order): its
    /// settings candidates as tuned (empty when the plan offers none) and the index of the
    /// chosen one (what the test seeds fly). Empty in parts written before candidates existed.
    #[serde(default)]
    pub(crate) candidates: Vec<(Vec<CandidateTuning>, usize)>,
}

/// One settings candidate of a twin policy on the tuning seeds
/// ([`Plan::candidates`](super::Plan::candidates)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct CandidateTuning {
    /// The plan's description of the candidate.
    pub(crate) name: String,
    /// Post-fault RMSE over the fixed MPC's on the tuning faults (mean over faults of the
    /// ratio of means).
    pub(crate) fault_ratio: Option<f64>,
    /// RMSE over the fixed MPC's on the nominal tuning runs (ratio of sums over the seeds
    /// where both ran).
    pub(crate) nominal_ratio: Option<f64>,
}

/// The best configuration's details on one test run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct BestRun {
    pub(crate) causes: Vec<String>,
    pub(crate) metrics: Vec<String>,
    pub(crate) rho: Option<f64>,
    pub(crate) learned: Option<String>,
    pub(crate) by_measure: Vec<(String, Vec<f64>)>,
    #[serde(with = "any_f64")]
    pub(crate) us_per_cycle: f64,
}

/// How one closed loop ended (a test run's or an adapting loop's): what the adaptation
/// comparison reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct LoopEnd {
    pub(crate) rmse_after_fault: Option<f64>,
    #[serde(with = "any_f64")]
    pub(crate) max_error: f64,
    pub(crate) diverged: bool,
    /// Seconds outside the safety tube after the onset.
    pub(crate) tube_s: f64,
}

/// One recorded test run, scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct TestRun {
    pub(crate) index: usize,
    pub(crate) scenario: String,
    pub(crate) severity: f64,
    pub(crate) seed: u64,
    pub(crate) onset_s: Option<f64>,
    pub(crate) cycles: usize,
    /// Merged twin alarm times per configuration (order of `Frozen::configs`; `None` for a
    /// configuration not trained).
    pub(crate) twin: Vec<Option<Result<Vec<f64>, String>>>,
    pub(crate) best: Option<BestRun>,
    /// Merged alarm times per detector ([`OC_DETECTORS`] but the union) per threshold scale
    /// of the protocol; empty for a fault run at a severity other than 1, and the
    /// information-only twin's empty without one.
    pub(crate) oc: Vec<Vec<Vec<f64>>>,
    pub(crate) error_cusum: Vec<f64>,
    pub(crate) innovation_cusum: Vec<f64>,
    #[serde(flatten)]
    pub(crate) end: LoopEnd,
    #[serde(with = "any_f64")]
    pub(crate) controller_us: f64,
}

/// One adapting loop's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct AdaptRun {
    pub(crate) index: usize,
    pub(crate) scenario: String,
    pub(crate) how: String,
    /// The twin policy's settings candidate flown ([`Plan::candidates`](super::Plan::candidates);
    /// 0 without candidates).
    #[serde(default)]
    pub(crate) candidate: usize,
    pub(crate) seed: u64,
    #[serde(flatten)]
    pub(crate) end: LoopEnd,
    /// Changes applied per parameter name.
    pub(crate) adaptations: Vec<(String, usize)>,
}

/// A run figure drawn by the shard holding its run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct PartFigure {
    pub(crate) kind: String,
    pub(crate) run_index: usize,
    /// Relative to the part's directory.
    pub(crate) path: String,
}

/// One shard's share of a study: the frozen choices (with their fingerprint), and its test
/// runs and adapting loops scored. Written as JSON by [`write_part`]; joined by [`merge`](super::merge()).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub(crate) version: u32,
    pub(crate) shard: Shard,
    pub(crate) settings: Settings,
    pub(crate) fingerprint: String,
    pub(crate) frozen: Frozen,
    pub(crate) runs: Vec<TestRun>,
    pub(crate) adapting: Vec<AdaptRun>,
    pub(crate) failed_recorded: Vec<FailedItem>,
    pub(crate) failed_adapting: Vec<FailedItem>,
    pub(crate) figures: Vec<PartFigure>,
    pub(crate) wall_s: f64,
}

impl Part {
    /// The shard this part is.
    pub fn shard(&self) -> Shard {
        self.shard
    }
    /// The fingerprint of the settings and of every choice made on training and tuning seeds.
    pub fn fingerprint(&self) -> &str {
        &self.fingerprint
    }
    /// Seeds of the test runs that failed in this shard, with their label and error.
    pub fn failed_runs(&self) -> impl Iterator<Item = &FailedItem> {
        self.failed_recorded.iter().chain(&self.failed_adapting)
    }
}

/// FNV-1a, 64 bits, of the JSON of the settings and the frozen choices.
pub(crate) fn fingerprint(settings: &Settings, frozen: &Frozen) -> String {
    let text = serde_json::to_string(&(settings, frozen)).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Checks that `parts` are the shards `0..N` of one study, each once, with the same settings
/// and frozen choices; returns them in shard order.
pub(crate) fn check_parts(parts: &[Part]) -> Result<Vec<&Part>, MergeError> {
    let first = parts.first().ok_or(MergeError::NoParts)?;
    let n = first.shard.count();
    let mut slots: Vec<Option<&Part>> = vec![None; n as usize];
    for p in parts {
        let index = p.shard.index();
        if p.version != PART_VERSION {
            return Err(MergeError::Version {
                index,
                got: p.version,
            });
        }
        if p.shard.count() != n {
            return Err(MergeError::ShardCount {
                index,
                expected: n,
                got: p.shard.count(),
            });
        }
        if fingerprint(&p.settings, &p.frozen) != p.fingerprint {
            return Err(MergeError::Corrupt { index });
        }
        if p.settings != first.settings {
            return Err(MergeError::Settings { index });
        }
        if p.fingerprint != first.fingerprint || p.frozen != first.frozen {
            return Err(MergeError::Fingerprint {
                index,
                expected: first.fingerprint.clone(),
                got: p.fingerprint.clone(),
            });
        }
        let slot = &mut slots[index as usize];
        if slot.is_some() {
            return Err(MergeError::Duplicate { index });
        }
        *slot = Some(p);
    }
    slots
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            p.ok_or(MergeError::Missing {
                index: i as u64,
                count: n,
            })
        })
        .collect()
}

/// Writes `dir/part-I-of-N.json`; returns its path.
///
/// # Errors
/// [`StudyError::Io`].
pub fn write_part(dir: &Path, part: &Part) -> Result<PathBuf, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let path = dir.join(format!(
        "part-{}-of-{}.json",
        part.shard.index(),
        part.shard.count()
    ));
    let text = serde_json::to_string(part).map_err(|e| io(&path, e))?;
    std::fs::write(&path, text).map_err(|e| io(&path, e))?;
    Ok(path)
}

/// Reads a part written by [`write_part`].
///
/// # Errors
/// [`StudyError::Io`] for a file that cannot be read or is not a part.
pub fn read_part(path: &Path) -> Result<Part, StudyError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
    serde_json::from_str(&text).map_err(|e| io(path, e))
}

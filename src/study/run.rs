//! Running a study: one shard's recording and scoring ([`run_shard`] → a [`Part`]), the
//! aggregation of parts ([`merge`]), and the one-process [`run`] (one shard of one, then the
//! same aggregation).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::figures::{run_figure, summary_figures};
use super::results::{
    mean_std, quartiles, seconds_outside, spearman, ByDetector, ConfigResult, MeanStd,
    MeasureResult, Rmse, ScenarioDetails, ScenarioResult, Validation,
};
use super::seeds::{SeedError, SeedRoles, Shard};
use super::train::{
    calibrate_classical, detection, error_alarms, fitted_twin, hours_of, innovation_alarms, train,
    twin_alarms, Alarms, Classical, Training, TwinConfig,
};
use super::{Adapt, AdaptOutcome, Plan, Progress, Recorded, Spec, SEVERITIES};
use crate::batch::{run_item, BatchError, BatchSummary, FailedItem, FailurePolicy};
use crate::report::median;
use crate::twin::Baseline;

/// Version of the [`Part`] file format.
const PART_VERSION: u32 = 1;

/// Settings of a study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Which seeds each stage uses.
    pub seeds: SeedRoles,
    /// Target false alarms per hour (default 1).
    pub far_per_hour: f64,
    /// A smoke run of the machinery: 2 twin configurations instead of the sweep (use with
    /// [`SeedRoles::standard`]`(.., true)` for few training runs).
    pub quick: bool,
    /// When the study fails as a whole: a closed loop that fails (an error, a panic) is listed
    /// and left out of every figure; the study stops only when more than this share of the
    /// recorded (or of the adapting) loops failed. A shard checks its own loops, [`merge`]
    /// all of them.
    pub failure: FailurePolicy,
}

impl Settings {
    /// The standard seeds from `seed_start` with `seeds` test seeds, 1 false alarm per hour,
    /// the full sweep and the default failure policy.
    ///
    /// # Errors
    /// As [`SeedRoles::standard`].
    pub fn standard(seed_start: u64, seeds: u64) -> Result<Self, SeedError> {
        Ok(Settings {
            seeds: SeedRoles::standard(seed_start, seeds, false)?,
            far_per_hour: 1.0,
            quick: false,
            failure: FailurePolicy::default(),
        })
    }
}

/// Why a study failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// Bad seeds or shard.
    #[error(transparent)]
    Seeds(#[from] SeedError),
    /// More loops failed than the failure policy allows.
    #[error(transparent)]
    TooManyFailed(#[from] BatchError),
    /// The plan has no fault, no feature set, or a bad control period.
    #[error("the plan is not usable: {0}")]
    Plan(String),
    /// The nominal run the bin edges are fitted on failed.
    #[error("the nominal run the bin edges are fitted on failed: {0}")]
    EdgesRun(String),
    /// No configuration could be trained and calibrated.
    #[error("no calibrated configuration")]
    NoCalibratedConfig,
    /// The classical monitors could not be calibrated.
    #[error("classical monitors: {0}")]
    Classical(String),
    /// The chosen configuration failed on a test run.
    #[error("the chosen configuration {config} failed on a test run: {error}")]
    BestFailed {
        /// The configuration.
        config: String,
        /// The error.
        error: String,
    },
    /// A figure could not be drawn.
    #[error("figure: {0}")]
    Figure(String),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Parts that do not form one study.
    #[error(transparent)]
    Merge(#[from] MergeError),
}

fn io(path: &Path, e: impl ToString) -> StudyError {
    StudyError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Why parts were refused by [`merge`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// No part given.
    #[error("no part to merge")]
    NoParts,
    /// A part of another format version.
    #[error("part {index}: format version {got}, expected {PART_VERSION}")]
    Version {
        /// The part's shard index.
        index: u64,
        /// Its version.
        got: u32,
    },
    /// Parts of studies split into different numbers of shards.
    #[error("part {index} is one of {got} shards, the first part one of {expected}")]
    ShardCount {
        /// The part's shard index.
        index: u64,
        /// Shards of the first part.
        expected: u64,
        /// Shards of this part.
        got: u64,
    },
    /// A shard is missing.
    #[error("shard {index}/{count} is missing")]
    Missing {
        /// The missing shard.
        index: u64,
        /// Shards in the study.
        count: u64,
    },
    /// A shard is given twice.
    #[error("shard {index} is given twice")]
    Duplicate {
        /// The shard.
        index: u64,
    },
    /// Parts run with different settings.
    #[error("part {index} was run with other settings than the first part")]
    Settings {
        /// The part's shard index.
        index: u64,
    },
    /// Parts whose frozen choices (thresholds, best configuration, …) differ.
    #[error("part {index} has fingerprint {got}, the first part {expected}: their training or tuning differ")]
    Fingerprint {
        /// The part's shard index.
        index: u64,
        /// The first part's fingerprint.
        expected: String,
        /// This part's.
        got: String,
    },
    /// A part whose content does not match its own fingerprint (edited or corrupt).
    #[error("part {index}: its content does not match its fingerprint")]
    Corrupt {
        /// The part's shard index.
        index: u64,
    },
}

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
struct Tuned {
    tuning_detection_rate: f64,
    tuning_median_delay_s: Option<f64>,
    tuning_false_alarms: usize,
    calibrated: bool,
    #[serde(with = "any_f64")]
    threshold_factor: f64,
}

/// Everything chosen on the training and tuning seeds: the same in every shard.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Frozen {
    plant: String,
    dt_s: f64,
    tube: f64,
    error_unit: String,
    /// `(name, kind, expected cause)`.
    faults: Vec<(String, String, String)>,
    /// Fault onset per fault (from its tuning runs; 0 without one).
    onsets: Vec<f64>,
    /// Every configuration tried, trained and tuned or with the reason it was not.
    configs: Vec<(TwinConfig, Result<Tuned, String>)>,
    /// Index into `configs` of the best configuration and of the best fleet one.
    best: usize,
    best_fleet: usize,
    classical: Classical,
    /// Nominal runs: learning, calibration, verification, tuning.
    nominal_runs: [usize; 4],
    /// Recorded training and tuning loops, and those that failed.
    training_items: usize,
    failed_training: Vec<FailedItem>,
    /// Recorded test loops and adapting loops of the whole study.
    test_items: usize,
    adapt_items: usize,
}

/// The best configuration's details on one test run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct BestRun {
    causes: Vec<String>,
    metrics: Vec<String>,
    rho: Option<f64>,
    learned: Option<String>,
    by_measure: Vec<(String, Vec<f64>)>,
    #[serde(with = "any_f64")]
    us_per_cycle: f64,
}

/// One recorded test run, scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct TestRun {
    index: usize,
    scenario: String,
    severity: f64,
    seed: u64,
    onset_s: Option<f64>,
    cycles: usize,
    /// Merged twin alarm times per configuration (order of `Frozen::configs`; `None` for a
    /// configuration not trained).
    twin: Vec<Option<Result<Vec<f64>, String>>>,
    best: Option<BestRun>,
    error_cusum: Vec<f64>,
    innovation_cusum: Vec<f64>,
    rmse_after_fault: Option<f64>,
    #[serde(with = "any_f64")]
    max_error: f64,
    diverged: bool,
    tube_s: f64,
    #[serde(with = "any_f64")]
    controller_us: f64,
}

/// One adapting loop's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct AdaptRun {
    index: usize,
    scenario: String,
    how: String,
    rmse_after_fault: Option<f64>,
    #[serde(with = "any_f64")]
    max_error: f64,
    diverged: bool,
    tube_s: f64,
}

/// A run figure drawn by the shard holding its run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PartFigure {
    kind: String,
    run_index: usize,
    /// Relative to the part's directory.
    path: String,
}

/// One shard's share of a study: the frozen choices (with their fingerprint), and its test
/// runs and adapting loops scored. Written as JSON by [`write_part`]; joined by [`merge`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    version: u32,
    shard: Shard,
    settings: Settings,
    fingerprint: String,
    frozen: Frozen,
    runs: Vec<TestRun>,
    adapting: Vec<AdaptRun>,
    failed_recorded: Vec<FailedItem>,
    failed_adapting: Vec<FailedItem>,
    figures: Vec<PartFigure>,
    wall_s: f64,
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
fn fingerprint(settings: &Settings, frozen: &Frozen) -> String {
    let text = serde_json::to_string(&(settings, frozen)).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn run_label(stage: &str, scenario: &str, severity: f64) -> String {
    if scenario == "nominal" {
        format!("{stage} nominal")
    } else {
        format!("{stage} {scenario} severity {severity}")
    }
}

fn check_spec(spec: &Spec) -> Result<(), StudyError> {
    if !(spec.dt_s.is_finite() && spec.dt_s > 0.0) {
        return Err(StudyError::Plan(format!("control period {} s", spec.dt_s)));
    }
    if spec.faults.is_empty() {
        return Err(StudyError::Plan("no fault scenario".into()));
    }
    if spec.features.is_empty() {
        return Err(StudyError::Plan("no feature set".into()));
    }
    Ok(())
}

/// The configurations tried.
fn configurations(spec: &Spec, quick: bool) -> Vec<TwinConfig> {
    let base = |features: &str, bins, window, lag, baseline: &str| TwinConfig {
        features: features.into(),
        bins,
        window,
        lag,
        baseline: baseline.into(),
    };
    let f0 = spec.features[0].name.as_str();
    if quick {
        return vec![
            base(f0, 6, spec.window, spec.lag, "fleet"),
            base(f0, 3, spec.window, spec.lag, "per_run"),
        ];
    }
    let mut configs = Vec::new();
    for bins in [3, 5, 6, 8, 16, 50] {
        for window in [128, 256, 512, 1024] {
            configs.push(base(f0, bins, window, spec.lag, "fleet"));
        }
    }
    for &lag in &spec.lags {
        if lag != spec.lag {
            configs.push(base(f0, 6, spec.window, lag, "fleet"));
        }
    }
    configs.push(base(f0, 6, spec.window, spec.lag, "fleet"));
    configs.push(base(f0, 6, spec.window, spec.lag, "per_run"));
    configs.push(base(f0, 16, spec.window, spec.lag, "per_run"));
    for f in &spec.features[1..] {
        configs.push(base(&f.name, 6, spec.window, spec.lag, "fleet"));
    }
    configs
}

/// Runs one shard of a study: records the training and tuning runs, trains, calibrates,
/// verifies and tunes every configuration on them (identically in every shard), then records
/// and scores this shard's test seeds and runs their adapting loops. Run figures of the first
/// abrupt and gradual test run this shard holds are written under `dir` (in `figures/` for
/// the whole study in one shard, else in `figures/part-I-of-N/`).
///
/// # Errors
/// [`StudyError`]: the plan is unusable, the edge run failed, too many loops failed, nothing
/// calibrated, a file could not be written.
pub fn run_shard(
    plan: &dyn Plan,
    st: &Settings,
    shard: Shard,
    dir: &Path,
    progress: &dyn Progress,
) -> Result<Part, StudyError> {
    let clock = std::time::Instant::now();
    let spec = plan.spec();
    check_spec(spec)?;
    let roles = &st.seeds;
    let dt = spec.dt_s;
    let faults: Vec<(String, String, String)> = spec
        .faults
        .iter()
        .map(|f| (f.name.clone(), f.kind.clone(), f.cause.clone()))
        .collect();
    // 1. record: training, tuning, this shard's tests
    let mut jobs: Vec<(String, f64, u64)> = vec![("nominal".into(), 0.0, roles.edges())];
    for s in roles.learn().chain(roles.calibrate()).chain(roles.verify()) {
        jobs.push(("nominal".into(), 0.0, s));
    }
    for (f, _, _) in &faults {
        for s in roles.tune() {
            jobs.push((f.clone(), 1.0, s));
        }
    }
    for s in roles.nominal_tune() {
        jobs.push(("nominal".into(), 0.0, s));
    }
    let training_items = jobs.len();
    let mut tests: Vec<(String, f64, u64)> = Vec::new();
    let mut owned: Vec<bool> = Vec::new();
    for s in roles.nominal_test() {
        tests.push(("nominal".into(), 0.0, s));
        owned.push(shard.owns(&roles.nominal_test(), s));
    }
    for s in roles.test() {
        for (f, _, _) in &faults {
            for sv in SEVERITIES {
                tests.push((f.clone(), sv, s));
                owned.push(shard.owns(&roles.test(), s));
            }
        }
    }
    let test_items = tests.len();
    // (global index, job)
    let mine: Vec<(usize, &(String, f64, u64))> = jobs
        .iter()
        .enumerate()
        .chain(
            tests
                .iter()
                .enumerate()
                .filter(|(j, _)| owned[*j])
                .map(|(j, t)| (training_items + j, t)),
        )
        .collect();
    progress.start(&format!("{}: recording loops", spec.plant), mine.len());
    let results: Vec<Result<Recorded, String>> = mine
        .par_iter()
        .map(|(_, (sc, sv, seed))| {
            let r = run_item(|| plan.record(sc, *sv, *seed));
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    let mut failed_training = Vec::new();
    let mut failed_recorded = Vec::new();
    let mut slots: Vec<Option<Recorded>> = Vec::with_capacity(results.len());
    for ((index, (sc, sv, seed)), r) in mine.iter().zip(results) {
        match r {
            Ok(x) => slots.push(Some(x)),
            Err(error) => {
                let item = FailedItem {
                    index: *index,
                    label: run_label("record", sc, *sv),
                    seed: Some(*seed),
                    error,
                };
                if *index < training_items {
                    failed_training.push(item);
                } else {
                    failed_recorded.push(item);
                }
                slots.push(None);
            }
        }
    }
    let n_failed = failed_training.len() + failed_recorded.len();
    if !st.failure.allows(n_failed, slots.len()) {
        return Err(BatchError::TooManyFailed {
            failed: n_failed,
            items: slots.len(),
            max_failed_share: st.failure.max_failed_share,
            failures: failed_training
                .iter()
                .chain(&failed_recorded)
                .cloned()
                .collect(),
        }
        .into());
    }
    let mut it = slots.into_iter();
    let edges = it.next().flatten().ok_or_else(|| {
        StudyError::EdgesRun(
            failed_training
                .first()
                .map_or_else(String::new, |f| f.error.clone()),
        )
    })?;
    let count = |r: std::ops::Range<u64>| (r.end - r.start) as usize;
    let (n_learn, n_cal, n_ver) = (
        count(roles.learn()),
        count(roles.calibrate()),
        count(roles.verify()),
    );
    let (n_tune, n_ntune) = (count(roles.tune()), count(roles.nominal_tune()));
    let mut take = |n: usize| -> Vec<Recorded> { it.by_ref().take(n).flatten().collect() };
    let learn = take(n_learn);
    let calibrate = take(n_cal);
    let verify = take(n_ver);
    let tuning = take(faults.len() * n_tune);
    let tuning_nominal = take(n_ntune);
    // this shard's tests, with their global index
    let test_index: Vec<usize> = mine[training_items..].iter().map(|m| m.0).collect();
    let tests_mine: Vec<(usize, Recorded)> = test_index
        .into_iter()
        .zip(it)
        .filter_map(|(i, r)| r.map(|r| (i, r)))
        .collect();
    let training = Training {
        edges,
        learn,
        calibrate,
        verify,
    };
    let onsets: Vec<f64> = faults
        .iter()
        .map(|(f, _, _)| {
            tuning
                .iter()
                .filter(|s| &s.recording.labels.scenario == f)
                .find_map(|s| s.recording.labels.fault_onset_s)
                .unwrap_or(0.0)
        })
        .collect();

    // 2. configurations: trained and tuned on training and tuning runs, then run on the tests
    let configs = configurations(spec, st.quick);
    progress.start(
        &format!("{}: scoring twin configs", spec.plant),
        configs.len(),
    );
    type Scored = (Tuned, Baseline, Vec<Alarms>, Vec<Result<Alarms, String>>);
    let attempts: Vec<Result<Scored, String>> = configs
        .par_iter()
        .map(|cfg| -> Result<Scored, String> {
            let e = |e: Box<dyn std::error::Error + Send + Sync>| format!("{cfg:?}: {e}");
            let r = (|| {
                let (b, threshold_factor) =
                    train(spec, cfg, &training, st.far_per_hour).map_err(e)?;
                let tune: Vec<Alarms> = tuning
                    .iter()
                    .map(|s| twin_alarms(spec, cfg, &b, &s.recording))
                    .collect::<Result<_, _>>()
                    .map_err(e)?;
                let delays: Vec<f64> = tune
                    .iter()
                    .zip(&tuning)
                    .filter_map(|(a, s)| detection(&a.times, s.recording.labels.fault_onset_s))
                    .map(|d| d.1)
                    .collect();
                let tr = if tuning.is_empty() {
                    0.0
                } else {
                    delays.len() as f64 / tuning.len() as f64
                };
                let mut tuning_false_alarms = 0usize;
                for s in &tuning_nominal {
                    tuning_false_alarms += twin_alarms(spec, cfg, &b, &s.recording)
                        .map_err(e)?
                        .times
                        .len();
                }
                let calibrated = b
                    .channels
                    .iter()
                    .any(|c| c.thresholds.iter().flatten().any(Option::is_some));
                let test: Vec<Result<Alarms, String>> = tests_mine
                    .iter()
                    .map(|(_, s)| twin_alarms(spec, cfg, &b, &s.recording).map_err(e))
                    .collect();
                Ok((
                    Tuned {
                        tuning_detection_rate: tr,
                        tuning_median_delay_s: median(&delays),
                        tuning_false_alarms,
                        calibrated,
                        threshold_factor,
                    },
                    b,
                    tune,
                    test,
                ))
            })();
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    // best: among calibrated configurations, those within the false-alarm budget on the
    // nominal tuning runs, then the highest tuning detection rate, then the shortest tuning
    // delay, then the fewest tuning false alarms
    let tuning_budget = (st.far_per_hour * hours_of(&tuning_nominal, dt)).floor() as usize;
    let key = |r: &Tuned| {
        (
            r.tuning_false_alarms <= tuning_budget,
            r.tuning_detection_rate,
            -r.tuning_median_delay_s.unwrap_or(f64::INFINITY),
            std::cmp::Reverse(r.tuning_false_alarms),
        )
    };
    let pick = |fleet_only: bool| {
        (0..attempts.len())
            .filter(|&i| matches!(&attempts[i], Ok(x) if x.0.calibrated))
            .filter(|&i| !fleet_only || configs[i].baseline == "fleet")
            .max_by(|&a, &b| {
                let (Ok(x), Ok(y)) = (&attempts[a], &attempts[b]) else {
                    return std::cmp::Ordering::Equal;
                };
                let (x, y) = (key(&x.0), key(&y.0));
                x.0.cmp(&y.0)
                    .then(x.1.total_cmp(&y.1))
                    .then(x.2.total_cmp(&y.2))
                    .then(x.3.cmp(&y.3))
            })
            .ok_or(StudyError::NoCalibratedConfig)
    };
    let best = pick(false)?;
    let best_fleet = pick(true)?;
    let (Ok(best_scored), Ok(fleet_scored)) = (&attempts[best], &attempts[best_fleet]) else {
        return Err(StudyError::NoCalibratedConfig);
    };
    // the learned diagnosis: nearest centroid of the deviation signatures of the tuning runs
    let mut centroids: Vec<(String, Vec<f64>, usize)> = Vec::new();
    for (a, s) in best_scored.2.iter().zip(&tuning) {
        let Some(sig) = &a.signature else { continue };
        let Some((_, _, cause)) = faults.iter().find(|f| f.0 == s.recording.labels.scenario) else {
            continue;
        };
        match centroids.iter_mut().find(|c| &c.0 == cause) {
            Some(c) => {
                c.1.iter_mut().zip(sig).for_each(|(x, y)| *x += y);
                c.2 += 1;
            }
            None => centroids.push((cause.clone(), sig.clone(), 1)),
        }
    }
    for c in &mut centroids {
        let n = c.2 as f64;
        c.1.iter_mut().for_each(|x| *x /= n);
    }
    let classify = |sig: &[f64]| -> Option<String> {
        centroids
            .iter()
            .map(|c| {
                let d: f64 = c.1.iter().zip(sig).map(|(x, y)| (x - y) * (x - y)).sum();
                (d, &c.0)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|x| x.1.clone())
    };
    let adapt_cfg = configs[best_fleet].clone();
    let adapt_baseline = fleet_scored.1.clone();

    // 3. classical monitors
    let classical = calibrate_classical(&training, dt, st.far_per_hour, 3 * spec.window)
        .map_err(|e| StudyError::Classical(e.to_string()))?;

    // 4. adapting loops (severity 1, test seeds), this shard's
    let mut ajobs: Vec<(usize, &str, u64, Adapt)> = Vec::new();
    let mut adapt_items = 0usize;
    for (f, _, _) in &faults {
        for s in roles.test() {
            for a in Adapt::ALL {
                if shard.owns(&roles.test(), s) {
                    ajobs.push((adapt_items, f.as_str(), s, a));
                }
                adapt_items += 1;
            }
        }
    }
    progress.start(&format!("{}: adapting loops", spec.plant), ajobs.len());
    let results: Vec<Result<AdaptOutcome, String>> = ajobs
        .par_iter()
        .map(|(_, f, s, a)| {
            let r = run_item(|| -> Result<AdaptOutcome, String> {
                let twin = if a.uses_twin() {
                    Some(
                        fitted_twin(spec, &adapt_cfg, &adapt_baseline)
                            .map_err(|e| e.to_string())?,
                    )
                } else {
                    None
                };
                plan.adapt(f, *s, *a, twin)
            });
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    let mut adapting = Vec::new();
    let mut failed_adapting = Vec::new();
    for ((index, f, s, a), r) in ajobs.iter().zip(results) {
        match r {
            Ok(o) => {
                let fi = faults.iter().position(|x| x.0 == *f).unwrap_or(0);
                adapting.push(AdaptRun {
                    index: *index,
                    scenario: f.to_string(),
                    how: a.label().to_string(),
                    rmse_after_fault: o.rmse_after_fault,
                    max_error: o.max_error,
                    diverged: o.diverged,
                    tube_s: seconds_outside(&o.error, spec.tube, dt, onsets[fi]),
                })
            }
            Err(error) => failed_adapting.push(FailedItem {
                index: *index,
                label: format!("adapt {} {f}", a.label()),
                seed: Some(*s),
                error,
            }),
        }
    }
    if !st.failure.allows(failed_adapting.len(), ajobs.len()) {
        return Err(BatchError::TooManyFailed {
            failed: failed_adapting.len(),
            items: ajobs.len(),
            max_failed_share: st.failure.max_failed_share,
            failures: failed_adapting,
        }
        .into());
    }

    // 5. this shard's test runs, scored
    let mut runs = Vec::with_capacity(tests_mine.len());
    for (j, (index, s)) in tests_mine.iter().enumerate() {
        let r = &s.recording;
        let fi = faults.iter().position(|x| x.0 == r.labels.scenario);
        let twin: Vec<Option<Result<Vec<f64>, String>>> = attempts
            .iter()
            .map(|a| {
                a.as_ref().ok().map(|x| {
                    x.3[j]
                        .as_ref()
                        .map(|al| al.times.clone())
                        .map_err(Clone::clone)
                })
            })
            .collect();
        let best_run = best_scored.3[j].as_ref().ok().map(|a| BestRun {
            causes: a.causes.clone(),
            metrics: a.metrics.clone(),
            rho: spearman(&a.psi_vs_error),
            learned: a.signature.as_deref().and_then(classify),
            by_measure: a.by_measure.clone(),
            us_per_cycle: a.us_per_cycle,
        });
        let cl = |e: Box<dyn std::error::Error + Send + Sync>| StudyError::Classical(e.to_string());
        runs.push(TestRun {
            index: *index,
            scenario: r.labels.scenario.clone(),
            severity: r.labels.severity,
            seed: r.labels.seed.unwrap_or(tests[index - training_items].2),
            onset_s: r.labels.fault_onset_s,
            cycles: r.len(),
            twin,
            best: best_run,
            error_cusum: error_alarms(&classical.error, r, dt).map_err(cl)?,
            innovation_cusum: innovation_alarms(classical.innovation_threshold, r, dt)
                .map_err(cl)?,
            rmse_after_fault: s.outcome.rmse_after_fault,
            max_error: s.outcome.max_error,
            diverged: s.outcome.diverged,
            tube_s: seconds_outside(&r.error, spec.tube, dt, fi.map_or(0.0, |i| onsets[i])),
            controller_us: s.outcome.controller_us,
        });
    }

    // 6. run figures of the first abrupt and gradual test run this shard holds
    let sub = if shard.count() == 1 {
        "figures".to_string()
    } else {
        format!("figures/part-{}-of-{}", shard.index(), shard.count())
    };
    let mut figures = Vec::new();
    for kind in ["abrupt", "gradual"] {
        let Some((name, _, _)) = faults.iter().find(|f| f.1 == kind) else {
            continue;
        };
        if let Some((index, s)) = tests_mine.iter().find(|(_, s)| {
            &s.recording.labels.scenario == name && s.recording.labels.severity == 1.0
        }) {
            let fig_dir = dir.join(&sub);
            std::fs::create_dir_all(&fig_dir).map_err(|e| io(&fig_dir, e))?;
            let file = format!("{}-run-{name}.svg", spec.plant);
            run_figure(
                spec,
                &configs[best],
                &best_scored.1,
                &classical,
                &s.recording,
                &fig_dir.join(&file),
            )
            .map_err(|e| StudyError::Figure(e.to_string()))?;
            figures.push(PartFigure {
                kind: kind.to_string(),
                run_index: *index,
                path: format!("{sub}/{file}"),
            });
        }
    }
    let frozen = Frozen {
        plant: spec.plant.clone(),
        dt_s: dt,
        tube: spec.tube,
        error_unit: spec.error_unit.clone(),
        faults,
        onsets,
        configs: configs
            .iter()
            .cloned()
            .zip(
                attempts
                    .iter()
                    .map(|a| a.as_ref().map(|x| x.0.clone()).map_err(Clone::clone)),
            )
            .collect(),
        best,
        best_fleet,
        classical,
        nominal_runs: [
            training.learn.len(),
            training.calibrate.len(),
            training.verify.len(),
            tuning_nominal.len(),
        ],
        training_items,
        failed_training,
        test_items,
        adapt_items,
    };
    Ok(Part {
        version: PART_VERSION,
        shard,
        fingerprint: fingerprint(st, &frozen),
        settings: st.clone(),
        frozen,
        runs,
        adapting,
        failed_recorded,
        failed_adapting,
        figures,
        wall_s: clock.elapsed().as_secs_f64(),
    })
}

/// Checks that `parts` are the shards `0..N` of one study, each once, with the same settings
/// and frozen choices; returns them in shard order.
fn check_parts(parts: &[Part]) -> Result<Vec<&Part>, MergeError> {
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

/// Joins the parts of a study (`dirs[i]` is the directory `parts[i]` was read from, for its
/// figures) into its [`Validation`], writes the summary figures and copies the run figures
/// into `out/figures/`. The one-process [`run`] is this over its single part, so a merged
/// study equals the one-process run.
///
/// # Errors
/// [`MergeError`] for parts that are not the shards of one study; [`StudyError::TooManyFailed`]
/// when the whole study has more failed loops than its policy allows; file errors.
pub fn merge(parts: &[Part], dirs: &[PathBuf], out: &Path) -> Result<Validation, StudyError> {
    let ordered = check_parts(parts)?;
    let first = ordered[0];
    let fz = &first.frozen;
    let st = &first.settings;
    let dt = fz.dt_s;
    let mut runs: Vec<&TestRun> = ordered.iter().flat_map(|p| &p.runs).collect();
    runs.sort_by_key(|r| r.index);
    let mut adapting: Vec<&AdaptRun> = ordered.iter().flat_map(|p| &p.adapting).collect();
    adapting.sort_by_key(|r| r.index);
    let mut failures: Vec<FailedItem> = fz.failed_training.clone();
    failures.extend(
        ordered
            .iter()
            .flat_map(|p| p.failed_recorded.iter().cloned()),
    );
    failures.sort_by_key(|f| f.index);
    let mut afailures: Vec<FailedItem> = ordered
        .iter()
        .flat_map(|p| p.failed_adapting.iter().cloned())
        .collect();
    afailures.sort_by_key(|f| f.index);
    let recorded_items = fz.training_items + fz.test_items;
    for (failed, items) in [(&failures, recorded_items), (&afailures, fz.adapt_items)] {
        if !st.failure.allows(failed.len(), items) {
            return Err(BatchError::TooManyFailed {
                failed: failed.len(),
                items,
                max_failed_share: st.failure.max_failed_share,
                failures: failed.clone(),
            }
            .into());
        }
    }
    let summary = |failed: Vec<FailedItem>, items| BatchSummary {
        items,
        failed: failed.len(),
        max_failed_share: st.failure.max_failed_share,
        failures: failed,
    };

    let nominal: Vec<&&TestRun> = runs.iter().filter(|r| r.onset_s.is_none()).collect();
    let nominal_hours =
        (nominal.iter().map(|r| r.cycles as f64 * dt).sum::<f64>() / 3600.0).max(1e-12);
    let far = |times: &dyn Fn(&TestRun) -> usize| {
        nominal.iter().map(|r| times(r)).sum::<usize>() as f64 / nominal_hours
    };
    let sev1: Vec<&&TestRun> = runs.iter().filter(|r| r.severity == 1.0).collect();

    // every configuration on the tests
    let mut configs = Vec::new();
    let mut failed_configs = Vec::new();
    let mut position = vec![None; fz.configs.len()];
    for (i, (cfg, tuned)) in fz.configs.iter().enumerate() {
        let tuned = match tuned {
            Ok(t) => t,
            Err(e) => {
                failed_configs.push((cfg.clone(), e.clone()));
                continue;
            }
        };
        let failed = runs.iter().find_map(|r| match &r.twin[i] {
            Some(Err(e)) => Some(e.clone()),
            _ => None,
        });
        if let Some(e) = failed {
            if i == fz.best || i == fz.best_fleet {
                return Err(StudyError::BestFailed {
                    config: format!("{cfg:?}"),
                    error: e,
                });
            }
            failed_configs.push((cfg.clone(), e));
            continue;
        }
        let times = |r: &TestRun| -> Vec<f64> {
            match &r.twin[i] {
                Some(Ok(t)) => t.clone(),
                _ => Vec::new(),
            }
        };
        let delays: Vec<f64> = sev1
            .iter()
            .filter_map(|r| detection(&times(r), r.onset_s))
            .map(|d| d.1)
            .collect();
        let rate = if sev1.is_empty() {
            0.0
        } else {
            delays.len() as f64 / sev1.len() as f64
        };
        position[i] = Some(configs.len());
        configs.push(ConfigResult {
            config: cfg.clone(),
            far_per_hour: far(&|r| times(r).len()),
            detection_rate: rate,
            median_delay_s: median(&delays),
            tuning_detection_rate: tuned.tuning_detection_rate,
            tuning_median_delay_s: tuned.tuning_median_delay_s,
            tuning_false_alarms: tuned.tuning_false_alarms,
            calibrated: tuned.calibrated,
            threshold_factor: tuned.threshold_factor,
        });
    }
    let best_result = position[fz.best]
        .map(|p| configs[p].clone())
        .ok_or(StudyError::NoCalibratedConfig)?;
    let best_times = |r: &TestRun| -> Vec<f64> {
        match &r.twin[fz.best] {
            Some(Ok(t)) => t.clone(),
            _ => Vec::new(),
        }
    };
    let best_of = |r: &TestRun| -> Result<BestRun, StudyError> {
        r.best.clone().ok_or_else(|| StudyError::BestFailed {
            config: format!("{:?}", fz.configs[fz.best].0),
            error: format!("test run {} (seed {})", r.index, r.seed),
        })
    };

    // per scenario
    let mut scenarios = Vec::new();
    let mut policy_ratios = [0.0f64; 3];
    for (fi, (name, kind, expected)) in fz.faults.iter().enumerate() {
        let pick = |sv: f64| -> Vec<&TestRun> {
            runs.iter()
                .filter(|r| &r.scenario == name && r.severity == sv)
                .map(|r| &**r)
                .collect()
        };
        let delays_of = |rs: &[&TestRun], f: &dyn Fn(&TestRun) -> Vec<f64>| -> (f64, Vec<f64>) {
            let d: Vec<f64> = rs
                .iter()
                .filter_map(|r| detection(&f(r), r.onset_s))
                .map(|d| d.1)
                .collect();
            let rate = if rs.is_empty() {
                0.0
            } else {
                d.len() as f64 / rs.len() as f64
            };
            (rate, d)
        };
        let err = |r: &TestRun| r.error_cusum.clone();
        let inn = |r: &TestRun| r.innovation_cusum.clone();
        let mut by_severity = Vec::new();
        let mut sev1_stats = None;
        for sv in SEVERITIES {
            let rs = pick(sv);
            let (rt, dtw) = delays_of(&rs, &best_times);
            let (re, dte) = delays_of(&rs, &err);
            let (ri, dti) = delays_of(&rs, &inn);
            by_severity.push((
                sv,
                ByDetector {
                    twin: rt,
                    error_cusum: re,
                    innovation_cusum: ri,
                },
                ByDetector {
                    twin: median(&dtw),
                    error_cusum: median(&dte),
                    innovation_cusum: median(&dti),
                },
            ));
            if sv == 1.0 {
                sev1_stats = Some((rs, (rt, re, ri), (dtw, dte, dti)));
            }
        }
        let (ss, rates, delays) = sev1_stats.ok_or(StudyError::Plan("no severity 1".into()))?;
        let mut leads = Vec::new();
        let mut diagnosed: Vec<(String, usize)> = Vec::new();
        let mut measures: Vec<(String, usize)> = Vec::new();
        let (mut correct, mut detected) = (0usize, 0usize);
        let mut learned: Vec<(String, usize)> = Vec::new();
        let (mut learned_correct, mut learned_n) = (0usize, 0usize);
        let mut rhos = Vec::new();
        for r in &ss {
            let b = best_of(r)?;
            let t = best_times(r);
            let tf = r.onset_s.unwrap_or(0.0);
            if let Some(i) = t.iter().position(|&x| x >= tf) {
                let tt = t[i];
                detected += 1;
                let c = &b.causes[i];
                correct += usize::from(c == expected);
                match diagnosed.iter_mut().find(|d| &d.0 == c) {
                    Some(d) => d.1 += 1,
                    None => diagnosed.push((c.clone(), 1)),
                }
                let m = &b.metrics[i];
                match measures.iter_mut().find(|d| &d.0 == m) {
                    Some(d) => d.1 += 1,
                    None => measures.push((m.clone(), 1)),
                }
                if let Some(&te) = r.error_cusum.iter().find(|&&x| x >= tf) {
                    leads.push(te - tt);
                }
            }
            if let Some(c) = b.learned {
                learned_n += 1;
                learned_correct += usize::from(&c == expected);
                match learned.iter_mut().find(|d| d.0 == c) {
                    Some(d) => d.1 += 1,
                    None => learned.push((c, 1)),
                }
            }
            if let Some(x) = b.rho {
                rhos.push(x);
            }
        }
        let _ = fi;
        let fixed: Vec<f64> = ss.iter().filter_map(|r| r.rmse_after_fault).collect();
        let mut rmse = Vec::new();
        let mut max_error = Vec::new();
        let mut divergences = Vec::new();
        let mut tube_s = Vec::new();
        let mut outside = Vec::new();
        let mut means = Vec::new();
        // (rmse, max error, diverged, seconds outside the tube)
        type Row = (Option<f64>, f64, bool, f64);
        let labels = ["fixed"]
            .into_iter()
            .chain(Adapt::ALL.iter().map(|a| a.label()));
        for label in labels {
            let rs: Vec<Row> = if label == "fixed" {
                ss.iter()
                    .map(|r| (r.rmse_after_fault, r.max_error, r.diverged, r.tube_s))
                    .collect()
            } else {
                adapting
                    .iter()
                    .filter(|a| &a.scenario == name && a.how == label)
                    .map(|a| (a.rmse_after_fault, a.max_error, a.diverged, a.tube_s))
                    .collect()
            };
            let v: Vec<f64> = rs.iter().filter_map(|r| r.0).collect();
            let ms = mean_std(&v);
            if label != "fixed" {
                means.push(ms.map(|m| m.mean));
            }
            rmse.push((label.to_string(), ms));
            max_error.push((
                label.to_string(),
                mean_std(&rs.iter().map(|r| r.1).collect::<Vec<_>>()),
            ));
            divergences.push((label.to_string(), rs.iter().filter(|r| r.2).count()));
            let secs: Vec<f64> = rs.iter().map(|r| r.3).collect();
            outside.push((label.to_string(), secs.iter().filter(|&&x| x > 0.0).count()));
            tube_s.push((label.to_string(), mean_std(&secs)));
        }
        let fixed_mean = mean_std(&fixed).map(|m| m.mean);
        for (acc, m) in policy_ratios.iter_mut().zip(&means) {
            *acc += match (m, fixed_mean) {
                (Some(m), Some(f)) if f > 0.0 => m / f,
                _ => f64::NAN,
            } / fz.faults.len() as f64;
        }
        scenarios.push(ScenarioResult {
            name: name.clone(),
            kind: kind.clone(),
            detection_rate: ByDetector {
                twin: rates.0,
                error_cusum: rates.1,
                innovation_cusum: rates.2,
            },
            median_delay_s: ByDetector {
                twin: median(&delays.0),
                error_cusum: median(&delays.1),
                innovation_cusum: median(&delays.2),
            },
            lead_time_s: median(&leads),
            spearman_psi_vs_error: median(&rhos),
            diagnosis_accuracy: (detected > 0).then(|| correct as f64 / detected as f64),
            rmse_after_fault: Rmse {
                fixed: fixed_mean,
                paper_policy: means[0],
                best_policy: None,
                baseline_adaptive: means[3],
            },
            details: ScenarioDetails {
                expected_cause: expected.clone(),
                delay_quartiles_s: ByDetector {
                    twin: quartiles(&delays.0),
                    error_cusum: quartiles(&delays.1),
                    innovation_cusum: quartiles(&delays.2),
                },
                by_severity,
                diagnosed,
                first_measure: measures,
                rmse,
                max_error,
                divergences,
                tube_violation_s: tube_s,
                runs_outside_tube: outside,
                learned_diagnosed: learned,
                learned_diagnosis_accuracy: (learned_n > 0)
                    .then(|| learned_correct as f64 / learned_n as f64),
            },
        });
    }
    const POLICIES: [(&str, &str); 3] = [
        ("paper", "paper_policy"),
        ("reident", "reident_policy"),
        ("gated-offset-free", "gated_offset_free"),
    ];
    let best_index = (0..3)
        .min_by(|&a, &b| {
            let key = |i: usize| {
                let r: f64 = policy_ratios[i];
                if r.is_nan() {
                    f64::INFINITY
                } else {
                    r
                }
            };
            key(a).total_cmp(&key(b))
        })
        .unwrap_or(0);
    for s in &mut scenarios {
        let key = POLICIES[best_index].1;
        s.rmse_after_fault.best_policy = s
            .details
            .rmse
            .iter()
            .find(|r| r.0 == key)
            .and_then(|r| r.1)
            .map(|m: MeanStd| m.mean);
    }
    // every measure on its own
    let bests: Vec<BestRun> = runs.iter().map(|r| best_of(r)).collect::<Result<_, _>>()?;
    let mut names: Vec<String> = bests
        .iter()
        .flat_map(|b| b.by_measure.iter().map(|m| m.0.clone()))
        .collect();
    names.sort();
    names.dedup();
    let measures: Vec<MeasureResult> = names
        .into_iter()
        .map(|m| {
            let mut fa = 0usize;
            let mut n = 0usize;
            let mut delays = Vec::new();
            for (b, r) in bests.iter().zip(&runs) {
                let t: &[f64] = b.by_measure.iter().find(|x| x.0 == m).map_or(&[], |x| &x.1);
                match r.onset_s {
                    None => fa += t.len(),
                    Some(tf) if r.severity == 1.0 => {
                        n += 1;
                        if let Some(&x) = t.iter().find(|&&x| x >= tf) {
                            delays.push(x - tf);
                        }
                    }
                    Some(_) => {}
                }
            }
            MeasureResult {
                far_per_hour: fa as f64 / nominal_hours,
                detection_rate: delays.len() as f64 / n.max(1) as f64,
                median_delay_s: median(&delays),
                measure: m,
            }
        })
        .collect();
    let twin_us: Vec<f64> = bests.iter().map(|b| b.us_per_cycle).collect();
    let mpc_us: Vec<f64> = runs.iter().map(|r| r.controller_us).collect();
    let test = st.seeds.test();
    let [n_learn, n_cal, n_ver, n_ntune] = fz.nominal_runs;
    let mut v = Validation {
        plant: fz.plant.clone(),
        seeds: test.end - test.start,
        seed_start: test.start,
        far_per_hour: ByDetector {
            twin: best_result.far_per_hour,
            error_cusum: far(&|r| r.error_cusum.len()),
            innovation_cusum: far(&|r| r.innovation_cusum.len()),
        },
        scenarios,
        best_config: fz.configs[fz.best].0.clone(),
        twin_threshold_factor: best_result.threshold_factor,
        adapt_config: fz.configs[fz.best_fleet].0.clone(),
        nominal_runs: [n_learn, n_cal, n_ver, n_ntune, nominal.len()],
        nominal_test_hours: nominal_hours,
        tube: fz.tube,
        error_unit: fz.error_unit.clone(),
        figures: Vec::new(),
        best_policy_name: POLICIES[best_index].0.to_string(),
        configs,
        measures,
        failed_configs,
        error_cusum: fz.classical.error,
        innovation_threshold: fz.classical.innovation_threshold,
        classical_threshold_factors: [fz.classical.error_margin, fz.classical.innovation_margin],
        twin_us_per_cycle: Some(median(&twin_us).unwrap_or(f64::NAN)),
        mpc_us_per_cycle: Some(median(&mpc_us).unwrap_or(f64::NAN)),
        target_far_per_hour: st.far_per_hour,
        wall_s: Some(ordered.iter().map(|p| p.wall_s).sum()),
        loops: fz.training_items + fz.test_items + fz.adapt_items,
        failed_recorded: summary(failures, recorded_items),
        failed_adapting: summary(afailures, fz.adapt_items),
    };
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    let mut figures = summary_figures(&v, &dir).map_err(|e| StudyError::Figure(e.to_string()))?;
    for kind in ["abrupt", "gradual"] {
        let chosen = parts
            .iter()
            .zip(dirs)
            .flat_map(|(p, d)| p.figures.iter().map(move |f| (f, d)))
            .filter(|(f, _)| f.kind == kind)
            .min_by_key(|(f, _)| f.run_index);
        if let Some((f, d)) = chosen {
            let from = d.join(&f.path);
            let name = Path::new(&f.path)
                .file_name()
                .ok_or_else(|| io(&from, "figure without a name"))?
                .to_string_lossy()
                .to_string();
            let to = dir.join(&name);
            let same = match (from.canonicalize(), to.canonicalize()) {
                (Ok(a), Ok(b)) => a == b,
                _ => false,
            };
            if !same {
                std::fs::copy(&from, &to).map_err(|e| io(&from, e))?;
            }
            figures.push(name);
        }
    }
    v.figures = figures
        .into_iter()
        .map(|f| format!("figures/{f}"))
        .collect();
    Ok(v)
}

/// Runs the whole study in one process (one shard of one, then [`merge`]) and writes its
/// figures under `out/figures/`. Write the result with [`write_validation`].
///
/// # Errors
/// As [`run_shard`] and [`merge`].
pub fn run(
    plan: &dyn Plan,
    st: &Settings,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Validation, StudyError> {
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let part = run_shard(plan, st, Shard::ALL, out, progress)?;
    merge(&[part], &[out.to_path_buf()], out)
}

/// Writes `out/validation.json`; without `timing` the wall-clock fields (`wall_s`,
/// `twin_us_per_cycle`, `mpc_us_per_cycle`) are left out, so that the file depends on the
/// seeds only.
///
/// # Errors
/// [`StudyError::Io`].
pub fn write_validation(out: &Path, v: &Validation, timing: bool) -> Result<PathBuf, StudyError> {
    let path = out.join("validation.json");
    let mut v = v.clone();
    if !timing {
        v.wall_s = None;
        v.twin_us_per_cycle = None;
        v.mpc_us_per_cycle = None;
    }
    crate::report::write_json(&path, &v).map_err(|e| io(&path, e))?;
    Ok(path)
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

//! One shard of a study: record, train, tune, and score this shard's test seeds.

use std::path::Path;

use rayon::prelude::*;

use super::error::{io, StudyError};
use super::figures::run_figure;
use super::part::*;
use super::results::{seconds_outside, spearman};
use super::run::Settings;
use super::seeds::{SeedRoles, Shard};
use super::train::{
    calibrate_classical, error_alarms, innovation_alarms, is_calibrated, scaled, train, twin_run,
    twin_times, BoxError, Classical, Training, TwinConfig, TwinRun, MERGE_CYCLES,
};
use super::{Adapt, AdaptOutcome, Plan, Progress, Recorded, Spec, SEVERITIES};
use crate::batch::{run_item, BatchError, FailedItem};
use crate::classical::CusumSettings;
use crate::fit::{nominal_hours_needed, FitData, FittedDiagnosis, FittedTwin, Recording};
use crate::score::{detection_summary, score_recording};
use crate::twin::{cause_from_name, SignatureDiagnosis, SignatureSettings, Twin};

/// `(name, kind, expected cause)` of each fault.
type Faults = Vec<(String, String, String)>;
/// One loop to record: `(scenario, severity, seed)`.
type Job = (String, f64, u64);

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
    // the information-only twin's feature set, when the default one uses innovations
    let info = spec
        .features
        .iter()
        .find(|f| !f.innovations)
        .filter(|_| spec.features[0].innovations);
    if quick {
        let mut configs = vec![
            base(f0, 6, spec.window, spec.lag, "fleet"),
            base(f0, 3, spec.window, spec.lag, "per_run"),
        ];
        configs.extend(info.map(|f| base(&f.name, 6, spec.window, spec.lag, "fleet")));
        return configs;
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
    for bins in [16, 50] {
        for window in [256, 512] {
            configs.extend(info.map(|f| base(&f.name, bins, window, spec.lag, "fleet")));
        }
    }
    configs
}

/// The loops of the whole study: training and tuning first (recorded by every shard), then
/// the tests, each with whether this shard owns it.
struct Jobs {
    training: Vec<Job>,
    tests: Vec<Job>,
    owned: Vec<bool>,
}

impl Jobs {
    fn new(roles: &SeedRoles, faults: &Faults, shard: Shard) -> Self {
        let nominal = |s| ("nominal".to_string(), 0.0, s);
        let mut training: Vec<Job> = vec![nominal(roles.train.edges)];
        training.extend(
            roles
                .train
                .learn
                .clone()
                .chain(roles.train.calibrate.clone())
                .chain(roles.train.verify.clone())
                .map(nominal),
        );
        for (f, _, _) in faults {
            training.extend(roles.tune.clone().map(|s| (f.clone(), 1.0, s)));
        }
        training.extend(roles.nominal_tune.clone().map(nominal));
        let (mut tests, mut owned) = (Vec::new(), Vec::new());
        for s in roles.nominal_test.clone() {
            tests.push(nominal(s));
            owned.push(shard.owns(&roles.nominal_test.clone(), s));
        }
        for s in roles.test.clone() {
            for (f, _, _) in faults {
                for sv in SEVERITIES {
                    tests.push((f.clone(), sv, s));
                    owned.push(shard.owns(&roles.test.clone(), s));
                }
            }
        }
        Jobs {
            training,
            tests,
            owned,
        }
    }

    /// This shard's loops, with their global index.
    fn mine(&self) -> Vec<(usize, &Job)> {
        let n = self.training.len();
        self.training
            .iter()
            .enumerate()
            .chain(
                self.tests
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| self.owned[*j])
                    .map(|(j, t)| (n + j, t)),
            )
            .collect()
    }
}

/// The recorded loops of a shard, by role.
struct Recordings {
    training: Training,
    tuning: Vec<Recorded>,
    tuning_nominal: Vec<Recorded>,
    /// This shard's tests, with their global index.
    tests: Vec<(usize, Recorded)>,
    failed_training: Vec<FailedItem>,
    failed_recorded: Vec<FailedItem>,
}

/// Records this shard's loops in parallel and sorts them into roles.
fn record_loops(
    plan: &dyn Plan,
    st: &Settings,
    jobs: &Jobs,
    n_faults: usize,
    progress: &dyn Progress,
) -> Result<Recordings, StudyError> {
    let mine = jobs.mine();
    let training_items = jobs.training.len();
    progress.start(
        &format!("{}: recording loops", plan.spec().plant),
        mine.len(),
    );
    let results: Vec<Result<Recorded, String>> = mine
        .par_iter()
        .map(|(_, (sc, sv, seed))| {
            let r = run_item(|| plan.record(sc, *sv, *seed));
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    let (mut failed_training, mut failed_recorded) = (Vec::new(), Vec::new());
    let mut slots: Vec<Option<Recorded>> = Vec::with_capacity(results.len());
    for ((index, (sc, sv, seed)), r) in mine.iter().zip(results) {
        let error = match r {
            Ok(x) => {
                slots.push(Some(x));
                continue;
            }
            Err(error) => error,
        };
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
    let roles = &st.seeds;
    let count = |r: std::ops::Range<u64>| (r.end - r.start) as usize;
    let mut take = |n: usize| -> Vec<Recorded> { it.by_ref().take(n).flatten().collect() };
    let recordings =
        |v: Vec<Recorded>| -> Vec<Recording> { v.into_iter().map(|r| r.recording).collect() };
    let training = FitData {
        edges: vec![edges.recording],
        learning: recordings(take(count(roles.train.learn.clone()))),
        calibration: recordings(take(count(roles.train.calibrate.clone()))),
        verification: recordings(take(count(roles.train.verify.clone()))),
    };
    let tuning = take(n_faults * count(roles.tune.clone()));
    let tuning_nominal = take(count(roles.nominal_tune.clone()));
    let tests = mine[training_items..]
        .iter()
        .map(|m| m.0)
        .zip(it)
        .filter_map(|(i, r)| r.map(|r| (i, r)))
        .collect();
    Ok(Recordings {
        training,
        tuning,
        tuning_nominal,
        tests,
        failed_training,
        failed_recorded,
    })
}

/// A configuration fitted, tuned, and run on the tuning runs and this shard's tests.
struct Scored {
    tuned: Tuned,
    fitted: FittedTwin,
    tuning: Vec<TwinRun>,
    tests: Vec<Result<TwinRun, String>>,
}

/// Fits `cfg`, scores it on the tuning runs (detection within the deadline, false alarms on
/// the nominal tuning runs), and runs it on the tests.
fn score_config(
    spec: &Spec,
    cfg: &TwinConfig,
    rec: &Recordings,
    far: f64,
    deadline_s: f64,
) -> Result<Scored, String> {
    let e = |e: Box<dyn std::error::Error + Send + Sync>| format!("{cfg:?}: {e}");
    let fitted = train(spec, cfg, &rec.training, far).map_err(e)?;
    let run = |r: &Recording| twin_run(spec, cfg, &fitted, r).map_err(e);
    let tuning: Vec<TwinRun> = rec
        .tuning
        .iter()
        .map(|s| run(&s.recording))
        .collect::<Result<_, _>>()?;
    let scores = tuning
        .iter()
        .zip(&rec.tuning)
        .map(|(a, s)| score_recording(&a.alarms, &s.recording, deadline_s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|x| e(x.into()))?;
    let detection = detection_summary(&scores);
    let mut tuning_false_alarms = 0usize;
    for s in &rec.tuning_nominal {
        tuning_false_alarms += run(&s.recording)?.alarms.len();
    }
    let tests = rec.tests.iter().map(|(_, s)| run(&s.recording)).collect();
    Ok(Scored {
        tuned: Tuned {
            tuning_detection_rate: detection.rate.unwrap_or(0.0),
            tuning_median_delay_s: detection.median_delay_s,
            tuning_false_alarms,
            calibrated: is_calibrated(&fitted),
            threshold_factor: fitted.verification.factor,
        },
        fitted,
        tuning,
        tests,
    })
}

/// Fits and scores every configuration, in parallel.
fn score_configs(
    spec: &Spec,
    configs: &[TwinConfig],
    rec: &Recordings,
    (far, deadline_s): (f64, f64),
    progress: &dyn Progress,
) -> Vec<Result<Scored, String>> {
    progress.start(
        &format!("{}: scoring twin configs", spec.plant),
        configs.len(),
    );
    let attempts = configs
        .par_iter()
        .map(|cfg| {
            let r = score_config(spec, cfg, rec, far, deadline_s);
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    attempts
}

/// The best configuration among those `allowed`: among calibrated configurations, those
/// within the false-alarm budget on the nominal tuning runs, then the highest tuning
/// detection rate, then the shortest tuning delay, then the fewest tuning false alarms.
fn pick_best(
    attempts: &[Result<Scored, String>],
    configs: &[TwinConfig],
    budget: usize,
    allowed: &dyn Fn(&TwinConfig) -> bool,
) -> Result<usize, StudyError> {
    let key = |r: &Tuned| {
        (
            r.tuning_false_alarms <= budget,
            r.tuning_detection_rate,
            -r.tuning_median_delay_s.unwrap_or(f64::INFINITY),
            std::cmp::Reverse(r.tuning_false_alarms),
        )
    };
    (0..attempts.len())
        .filter(|&i| matches!(&attempts[i], Ok(x) if x.tuned.calibrated))
        .filter(|&i| allowed(&configs[i]))
        .max_by(|&a, &b| {
            let (Ok(x), Ok(y)) = (&attempts[a], &attempts[b]) else {
                return std::cmp::Ordering::Equal;
            };
            let (x, y) = (key(&x.tuned), key(&y.tuned));
            x.0.cmp(&y.0)
                .then(x.1.total_cmp(&y.1))
                .then(x.2.total_cmp(&y.2))
                .then(x.3.cmp(&y.3))
        })
        .ok_or(StudyError::NoCalibratedConfig)
}

/// The learned diagnosis ([`SignatureDiagnosis`], open set), fitted on the signatures of the
/// best configuration's first alarm after the onset in each tuning fault run, labelled with
/// its fault's expected cause. `None` when no signature is usable.
fn learned_diagnosis(
    best: &Scored,
    tuning: &[Recorded],
    faults: &Faults,
) -> Option<SignatureDiagnosis> {
    learned_fit(best, tuning, faults).map(|d| d.model)
}

/// [`learned_diagnosis`] with what it was fitted on: the tuning fault runs that gave a
/// signature, and those that did not.
fn learned_fit(best: &Scored, tuning: &[Recorded], faults: &Faults) -> Option<FittedDiagnosis> {
    let fault_runs = tuning
        .iter()
        .filter(|s| faults.iter().any(|f| f.0 == s.recording.labels.scenario))
        .count();
    let samples: Vec<_> = best
        .tuning
        .iter()
        .zip(tuning)
        .filter_map(|(a, s)| {
            let sig = a.signature.clone()?;
            let fault = faults.iter().find(|f| f.0 == s.recording.labels.scenario)?;
            Some((cause_from_name(&fault.2)?, sig))
        })
        .collect();
    let config = SignatureSettings {
        window_cycles: MERGE_CYCLES,
        ..SignatureSettings::default()
    };
    let runs = samples.len();
    let model = SignatureDiagnosis::fit(&samples, config).ok()?;
    Some(FittedDiagnosis {
        runs,
        skipped: fault_runs.saturating_sub(runs),
        model,
    })
}

/// Fault onset per fault (from its tuning runs; 0 without one).
fn onsets(faults: &Faults, tuning: &[Recorded]) -> Vec<f64> {
    faults
        .iter()
        .map(|(f, _, _)| {
            tuning
                .iter()
                .filter(|s| &s.recording.labels.scenario == f)
                .find_map(|s| s.recording.labels.fault_onset_s)
                .unwrap_or(0.0)
        })
        .collect()
}

/// One adapting loop to run: `(global index, fault index (`None`: nominal), seed,
/// controller, its settings candidate)`.
type AdaptJob = (usize, Option<usize>, u64, Adapt, usize);

/// The scenario of an adapting loop's fault index, and its onset (0 for a nominal run).
fn job_scenario<'a>(spec: &'a Spec, onsets: &[f64], fi: Option<usize>) -> (&'a str, f64) {
    fi.map_or(("nominal", 0.0), |fi| {
        (spec.faults[fi].name.as_str(), onsets[fi])
    })
}

/// Runs adapting loops (faults at severity 1, and nominal runs) with the fitted fleet twin;
/// returns them and the loops that failed, or an error when more failed than the policy
/// allows.
fn adapting_loops(
    plan: &dyn Plan,
    st: &Settings,
    jobs: &[AdaptJob],
    (twin, onsets): (&FittedTwin, &[f64]),
    (stage, progress): (&str, &dyn Progress),
) -> Result<(Vec<AdaptRun>, Vec<FailedItem>), StudyError> {
    let spec = plan.spec();
    progress.start(&format!("{}: {stage}", spec.plant), jobs.len());
    let results: Vec<Result<AdaptOutcome, String>> = jobs
        .par_iter()
        .map(|&(_, fi, s, a, c)| {
            let r = run_item(|| -> Result<AdaptOutcome, String> {
                let t = if a.uses_twin() {
                    Some(Twin::from_fitted(twin).map_err(|e| e.to_string())?)
                } else {
                    None
                };
                plan.adapt(job_scenario(spec, onsets, fi).0, s, a, c, t)
            });
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    let (mut adapting, mut failed) = (Vec::new(), Vec::new());
    for (&(index, fi, seed, a, c), r) in jobs.iter().zip(results) {
        let (f, onset) = job_scenario(spec, onsets, fi);
        match r {
            Ok(o) => adapting.push(AdaptRun {
                index,
                scenario: f.to_string(),
                how: a.label().to_string(),
                candidate: c,
                seed,
                end: LoopEnd {
                    rmse_after_fault: o.rmse_after_fault,
                    max_error: o.max_error,
                    diverged: o.diverged,
                    tube_s: seconds_outside(&o.error, spec.tube, spec.dt_s, onset),
                },
                adaptations: o.adaptations,
            }),
            Err(error) => failed.push(FailedItem {
                index,
                label: if c == 0 {
                    format!("{stage}: {} {f}", a.label())
                } else {
                    format!("{stage}: {} (candidate {c}) {f}", a.label())
                },
                seed: Some(seed),
                error,
            }),
        }
    }
    if !st.failure.allows(failed.len(), jobs.len()) {
        return Err(BatchError::TooManyFailed {
            failed: failed.len(),
            items: jobs.len(),
            max_failed_share: st.failure.max_failed_share,
            failures: failed,
        }
        .into());
    }
    Ok((adapting, failed))
}

/// The test seeds' adapting loops of the whole study, each with its global index from
/// `first_index`, and whether this shard owns it: every fault with each of [`Adapt::ALL`],
/// then a nominal run with each of [`Adapt::NOMINAL`] (the no-harm check; on the test seed
/// itself, as the comparison is between controllers on the same seed). A twin policy flies
/// its `chosen` settings candidate ([`Adapt::TWIN_POLICIES`] order).
fn test_adapt_jobs(
    st: &Settings,
    n_faults: usize,
    shard: Shard,
    (first_index, chosen): (usize, &[usize]),
) -> Vec<(AdaptJob, bool)> {
    let test = st.seeds.test.clone();
    let candidate = |a: Adapt| {
        Adapt::TWIN_POLICIES
            .iter()
            .position(|&p| p == a)
            .and_then(|i| chosen.get(i).copied())
            .unwrap_or(0)
    };
    let mut jobs = Vec::new();
    for fi in 0..n_faults {
        for s in test.clone() {
            for a in Adapt::ALL {
                jobs.push((
                    (first_index + jobs.len(), Some(fi), s, a, candidate(a)),
                    shard.owns(&test, s),
                ));
            }
        }
    }
    for s in test.clone() {
        for a in Adapt::NOMINAL {
            jobs.push((
                (first_index + jobs.len(), None, s, a, candidate(a)),
                shard.owns(&test, s),
            ));
        }
    }
    jobs
}

/// The tuning seeds' adapting loops, indexed from `first_index`: every fault on every tuning
/// seed with each twin policy's every settings candidate (`counts`, in
/// [`Adapt::TWIN_POLICIES`] order, at least 1 each); then, when some policy has more than one
/// candidate, a nominal run on every nominal tuning seed with the fixed MPC and with each
/// candidate of those policies (their no-harm check).
fn tune_adapt_jobs(
    st: &Settings,
    n_faults: usize,
    counts: &[usize],
    first_index: usize,
) -> Vec<AdaptJob> {
    let policies: Vec<(Adapt, usize)> = Adapt::TWIN_POLICIES
        .iter()
        .zip(counts)
        .map(|(&a, &n)| (a, n.max(1)))
        .collect();
    let mut jobs: Vec<(Option<usize>, u64, Adapt, usize)> = Vec::new();
    for fi in 0..n_faults {
        for s in st.seeds.tune.clone() {
            for &(a, n) in &policies {
                jobs.extend((0..n).map(|c| (Some(fi), s, a, c)));
            }
        }
    }
    if policies.iter().any(|&(_, n)| n > 1) {
        for s in st.seeds.nominal_tune.clone() {
            jobs.push((None, s, Adapt::Fixed, 0));
            for &(a, n) in policies.iter().filter(|p| p.1 > 1) {
                jobs.extend((0..n).map(|c| (None, s, a, c)));
            }
        }
    }
    jobs.into_iter()
        .enumerate()
        .map(|(k, (fi, s, a, c))| (first_index + k, fi, s, a, c))
        .collect()
}

/// Post-fault RMSE of twin policy `a`'s settings candidate `c` relative to the fixed
/// controller's on the same tuning faults: per fault the ratio of the means over seeds, then
/// the mean over faults (`None` when some fault has no ratio).
fn tune_fault_ratio(
    faults: &Faults,
    tuning: &[Recorded],
    runs: &[AdaptRun],
    (a, c): (Adapt, usize),
) -> Option<f64> {
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let per_fault: Option<Vec<f64>> = faults
        .iter()
        .map(|(f, _, _)| {
            let fixed: Vec<f64> = tuning
                .iter()
                .filter(|r| &r.recording.labels.scenario == f)
                .filter_map(|r| r.outcome.rmse_after_fault)
                .collect();
            let adapted: Vec<f64> = runs
                .iter()
                .filter(|r| &r.scenario == f && r.how == a.label() && r.candidate == c)
                .filter_map(|r| r.end.rmse_after_fault)
                .collect();
            match (mean(&adapted), mean(&fixed)) {
                (Some(x), Some(y)) if y > 0.0 => Some(x / y),
                _ => None,
            }
        })
        .collect();
    per_fault.and_then(|v| mean(&v)).filter(|x| x.is_finite())
}

/// RMSE of twin policy `a`'s candidate `c` over the fixed MPC's on the nominal tuning runs:
/// the ratio of the sums over the seeds where both ran (`None` without such a seed).
fn tune_nominal_ratio(runs: &[AdaptRun], (a, c): (Adapt, usize)) -> Option<f64> {
    let of = |how: Adapt, c: usize, seed: u64| {
        runs.iter()
            .find(|r| {
                r.scenario == "nominal"
                    && r.how == how.label()
                    && r.candidate == c
                    && r.seed == seed
            })
            .and_then(|r| r.end.rmse_after_fault)
    };
    let (mut num, mut den) = (0.0, 0.0);
    for r in runs
        .iter()
        .filter(|r| r.scenario == "nominal" && r.how == a.label() && r.candidate == c)
    {
        if let (Some(x), Some(y)) = (r.end.rmse_after_fault, of(Adapt::Fixed, 0, r.seed)) {
            num += x;
            den += y;
        }
    }
    (den > 0.0).then(|| num / den).filter(|x| x.is_finite())
}

/// The settings candidate of each twin policy, chosen on the tuning seeds (see
/// [`Plan::candidates`]): among the candidates whose nominal ratio is at most `bound`, the
/// lowest fault ratio; when none is, the lowest nominal ratio (first on ties, unknown ratios
/// last). A policy without candidates keeps candidate 0 and an empty list.
fn choose_candidates(
    names: &[Vec<String>],
    faults: &Faults,
    tuning: &[Recorded],
    runs: &[AdaptRun],
    bound: f64,
) -> Vec<(Vec<CandidateTuning>, usize)> {
    let key = |x: Option<f64>| x.unwrap_or(f64::INFINITY);
    Adapt::TWIN_POLICIES
        .iter()
        .zip(names)
        .map(|(&a, names)| {
            if names.len() < 2 {
                return (Vec::new(), 0);
            }
            let tuned: Vec<CandidateTuning> = names
                .iter()
                .enumerate()
                .map(|(c, name)| CandidateTuning {
                    name: name.clone(),
                    fault_ratio: tune_fault_ratio(faults, tuning, runs, (a, c)),
                    nominal_ratio: tune_nominal_ratio(runs, (a, c)),
                })
                .collect();
            let fault = |c: usize| key(tuned[c].fault_ratio);
            let nominal = |c: usize| key(tuned[c].nominal_ratio);
            let chosen = (0..tuned.len())
                .filter(|&c| nominal(c) <= bound)
                .min_by(|&x, &y| fault(x).total_cmp(&fault(y)))
                .or_else(|| (0..tuned.len()).min_by(|&x, &y| nominal(x).total_cmp(&nominal(y))))
                .unwrap_or(0);
            (tuned, chosen)
        })
        .collect()
}

/// The adaptation policy, chosen on the tuning seeds: each twin policy's post-fault RMSE
/// relative to the fixed controller's on the same tuning runs, for its chosen settings
/// candidate (mean over seeds, then over faults); the lowest wins (a policy without a ratio
/// on some fault counts as worst). Returns the index into [`Adapt::TWIN_POLICIES`] and the
/// ratios.
fn choose_policy_on_tune(
    faults: &Faults,
    tuning: &[Recorded],
    runs: &[AdaptRun],
    chosen: &[usize],
) -> (usize, Vec<Option<f64>>) {
    let ratios: Vec<Option<f64>> = Adapt::TWIN_POLICIES
        .iter()
        .enumerate()
        .map(|(i, &a)| {
            tune_fault_ratio(
                faults,
                tuning,
                runs,
                (a, chosen.get(i).copied().unwrap_or(0)),
            )
        })
        .collect();
    let key = |i: usize| ratios[i].unwrap_or(f64::INFINITY);
    let best = (0..Adapt::TWIN_POLICIES.len())
        .min_by(|&a, &b| key(a).total_cmp(&key(b)))
        .unwrap_or(0);
    (best, ratios)
}

/// The detectors of the operating characteristics, in [`OC_DETECTORS`](super::part::OC_DETECTORS)
/// order but the union (the merge draws it from the two classical monitors): the twin and
/// the information-only twin at each scale of their calibrated thresholds, the classical
/// monitors likewise.
struct Swept<'a> {
    twins: [Option<(&'a TwinConfig, Vec<FittedTwin>)>; 2],
    classical: &'a Classical,
    scales: &'a [f64],
}

impl Swept<'_> {
    /// Alarm times on `r` at every scale, per detector; empty for a run the curves do not
    /// use (a fault run at a severity other than 1).
    fn alarms(&self, spec: &Spec, r: &Recording) -> Result<Vec<Vec<Vec<f64>>>, BoxError> {
        if r.labels.fault_onset_s.is_some() && r.labels.severity != 1.0 {
            return Ok(Vec::new());
        }
        let dt = spec.dt_s;
        let mut out = Vec::with_capacity(4);
        for twin in &self.twins {
            out.push(match twin {
                Some((cfg, fitted)) => fitted
                    .iter()
                    .map(|f| twin_times(spec, cfg, f, r))
                    .collect::<Result<_, _>>()?,
                None => Vec::new(),
            });
        }
        let e = self.classical.error;
        out.push(
            self.scales
                .iter()
                .map(|&c| {
                    let cfg = CusumSettings {
                        threshold: c * e.threshold,
                        ..e
                    };
                    error_alarms(&cfg, r, dt)
                })
                .collect::<Result<_, _>>()?,
        );
        let h = self.classical.innovation_threshold;
        out.push(
            self.scales
                .iter()
                .map(|&c| innovation_alarms(c * h, r, dt))
                .collect::<Result<_, _>>()?,
        );
        Ok(out)
    }
}

/// The best configuration's details on test `j`.
fn best_run(a: &TwinRun, learned: Option<&SignatureDiagnosis>) -> BestRun {
    let events = a.alarms.events();
    BestRun {
        causes: events
            .iter()
            .map(|e| e.cause.clone().unwrap_or_default())
            .collect(),
        metrics: events
            .iter()
            .map(|e| e.metric.clone().unwrap_or_default())
            .collect(),
        rho: spearman(&a.psi_vs_error),
        learned: a
            .signature
            .as_deref()
            .zip(learned)
            .map(|(s, d)| d.classify(s).name().to_string()),
        by_measure: a.by_measure.clone(),
        us_per_cycle: a.us_per_cycle,
    }
}

/// What the tests are scored with besides every configuration: the best configuration, its
/// learned diagnosis, the classical monitors.
#[derive(Clone, Copy)]
struct Chosen<'a> {
    best: &'a Scored,
    learned: Option<&'a SignatureDiagnosis>,
    classical: &'a Classical,
}

/// Scores this shard's test runs: every configuration's alarms, the best one's details, the
/// classical monitors and the loop's outcome.
fn score_tests(
    spec: &Spec,
    jobs: &Jobs,
    rec: &Recordings,
    attempts: &[Result<Scored, String>],
    chosen: Chosen<'_>,
    (onsets, swept, progress): (&[f64], &Swept<'_>, &dyn Progress),
) -> Result<Vec<TestRun>, StudyError> {
    let Chosen {
        best,
        learned,
        classical,
    } = chosen;
    let dt = spec.dt_s;
    let cl = |e: Box<dyn std::error::Error + Send + Sync>| StudyError::Classical(e.to_string());
    progress.start(
        &format!("{}: operating characteristics", spec.plant),
        rec.tests.len(),
    );
    let curves: Vec<Result<Vec<Vec<Vec<f64>>>, String>> = rec
        .tests
        .par_iter()
        .map(|(_, s)| {
            let r = swept.alarms(spec, &s.recording).map_err(|e| e.to_string());
            progress.inc();
            r
        })
        .collect();
    progress.finish();
    let mut runs = Vec::with_capacity(rec.tests.len());
    for (j, (index, s)) in rec.tests.iter().enumerate() {
        let r = &s.recording;
        let fi = spec.faults.iter().position(|x| x.name == r.labels.scenario);
        let twin = attempts
            .iter()
            .map(|a| {
                a.as_ref().ok().map(|x| {
                    x.tests[j]
                        .as_ref()
                        .map(|t| t.alarms.times())
                        .map_err(Clone::clone)
                })
            })
            .collect();
        runs.push(TestRun {
            index: *index,
            scenario: r.labels.scenario.clone(),
            severity: r.labels.severity,
            seed: r
                .labels
                .seed
                .unwrap_or(jobs.tests[index - jobs.training.len()].2),
            onset_s: r.labels.fault_onset_s,
            cycles: r.len(),
            twin,
            best: best.tests[j].as_ref().ok().map(|a| best_run(a, learned)),
            oc: curves[j].clone().map_err(|e| StudyError::BestFailed {
                config: "operating characteristics".into(),
                error: e,
            })?,
            error_cusum: error_alarms(&classical.error, r, dt).map_err(cl)?,
            innovation_cusum: innovation_alarms(classical.innovation_threshold, r, dt)
                .map_err(cl)?,
            end: LoopEnd {
                rmse_after_fault: s.outcome.rmse_after_fault,
                max_error: s.outcome.max_error,
                diverged: s.outcome.diverged,
                tube_s: seconds_outside(&r.error, spec.tube, dt, fi.map_or(0.0, |i| onsets[i])),
            },
            controller_us: s.outcome.controller_us,
        });
    }
    Ok(runs)
}

/// Run figures of the first abrupt and gradual test run (severity 1) this shard holds, under
/// `dir` (in `figures/` for the whole study in one shard, else `figures/part-I-of-N/`).
fn run_figures(
    spec: &Spec,
    shard: Shard,
    dir: &Path,
    rec: &Recordings,
    best: (&TwinConfig, &FittedTwin),
    classical: &Classical,
) -> Result<Vec<PartFigure>, StudyError> {
    let sub = if shard.count() == 1 {
        "figures".to_string()
    } else {
        format!("figures/part-{}-of-{}", shard.index(), shard.count())
    };
    let mut figures = Vec::new();
    for kind in ["abrupt", "gradual"] {
        let Some(fault) = spec.faults.iter().find(|f| f.kind == kind) else {
            continue;
        };
        let Some((index, s)) = rec.tests.iter().find(|(_, s)| {
            s.recording.labels.scenario == fault.name && s.recording.labels.severity == 1.0
        }) else {
            continue;
        };
        let fig_dir = dir.join(&sub);
        std::fs::create_dir_all(&fig_dir).map_err(|e| io(&fig_dir, e))?;
        let file = format!("{}-run-{}.svg", spec.plant, fault.name);
        run_figure(
            spec,
            best.0,
            best.1,
            classical,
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
    Ok(figures)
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
    st.seeds.check()?;
    let pp = st.protocol.plant(&spec.plant)?;
    if let (Some(run_s), false) = (plan.run_length_s(), st.quick) {
        let hours = run_s * pp.nominal_test_runs_per_seed as f64 / 3600.0;
        if hours < pp.min_nominal_test_hours_per_seed {
            return Err(StudyError::NominalHours {
                runs: pp.nominal_test_runs_per_seed,
                run_s,
                hours,
                needed: pp.min_nominal_test_hours_per_seed,
            });
        }
    }
    let faults: Faults = spec
        .faults
        .iter()
        .map(|f| (f.name.clone(), f.kind.clone(), f.cause.clone()))
        .collect();
    // 1. record: training, tuning, this shard's tests
    let jobs = Jobs::new(&st.seeds, &faults, shard);
    let rec = record_loops(plan, st, &jobs, faults.len(), progress)?;
    let onsets = onsets(&faults, &rec.tuning);
    // 2. configurations: trained and tuned on training and tuning runs, then run on the tests
    let configs = configurations(spec, st.quick);
    let attempts = score_configs(
        spec,
        &configs,
        &rec,
        (st.far_per_hour, pp.deadline_s),
        progress,
    );
    let tuning_h: f64 = rec
        .tuning_nominal
        .iter()
        .map(|r| r.recording.len() as f64 * spec.dt_s)
        .sum::<f64>()
        / 3600.0;
    let budget = (st.far_per_hour * tuning_h).floor() as usize;
    let info_only = |c: &TwinConfig| {
        spec.features
            .iter()
            .any(|f| f.name == c.features && !f.innovations)
    };
    let best = pick_best(&attempts, &configs, budget, &|_| true)?;
    let best_fleet = pick_best(&attempts, &configs, budget, &|c| c.baseline == "fleet")?;
    let best_info = pick_best(&attempts, &configs, budget, &info_only).ok();
    let (Ok(best_scored), Ok(fleet_scored)) = (&attempts[best], &attempts[best_fleet]) else {
        return Err(StudyError::NoCalibratedConfig);
    };
    let learned = learned_diagnosis(best_scored, &rec.tuning, &faults);
    // 3. classical monitors
    let classical = calibrate_classical(&rec.training, spec.dt_s, st.far_per_hour, 3 * spec.window)
        .map_err(|e| StudyError::Classical(e.to_string()))?;
    // 4. the adaptation policy, chosen on the tuning seeds
    let n_tests = jobs.tests.len();
    let names: Vec<Vec<String>> = Adapt::TWIN_POLICIES
        .iter()
        .map(|&a| plan.candidates(a))
        .collect();
    let counts: Vec<usize> = names.iter().map(|n| n.len().max(1)).collect();
    // test loops are indexed before the tuning loops: their count does not depend on the choice
    let n_test_adapt = test_adapt_jobs(st, faults.len(), shard, (0, &[])).len();
    let tune_jobs = tune_adapt_jobs(
        st,
        faults.len(),
        &counts,
        jobs.training.len() + n_tests + n_test_adapt,
    );
    // the adapting loops' twin: the best fleet configuration, with the learned diagnosis
    // fitted on its own tuning signatures (the cause-routed policies route on it once named)
    let adapting_twin = FittedTwin {
        diagnosis: learned_fit(fleet_scored, &rec.tuning, &faults),
        ..fleet_scored.fitted.clone()
    };
    let fleet = (&adapting_twin, onsets.as_slice());
    let (tune_runs, failed_tune) = adapting_loops(
        plan,
        st,
        &tune_jobs,
        fleet,
        ("adapting loops (tuning seeds)", progress),
    )?;
    let bound = 1.0 + st.protocol.goals.adaptation.nominal_rmse_increase_at_most;
    let candidates = choose_candidates(&names, &faults, &rec.tuning, &tune_runs, bound);
    let chosen: Vec<usize> = candidates.iter().map(|c| c.1).collect();
    let (policy, tune_ratios) = choose_policy_on_tune(&faults, &rec.tuning, &tune_runs, &chosen);
    let test_adapt = test_adapt_jobs(
        st,
        faults.len(),
        shard,
        (jobs.training.len() + n_tests, &chosen),
    );
    // 5. adapting loops (severity 1, test seeds), this shard's
    let mine: Vec<AdaptJob> = test_adapt
        .iter()
        .filter(|(_, owned)| *owned)
        .map(|(j, _)| *j)
        .collect();
    let (adapting, failed_adapting) =
        adapting_loops(plan, st, &mine, fleet, ("adapting loops", progress))?;
    // 6. this shard's test runs, scored, with the operating characteristics
    let scales = &st.protocol.threshold_scales;
    let sweep = |i: Option<usize>| -> Result<_, StudyError> {
        let Some(i) = i else { return Ok(None) };
        let Ok(x) = &attempts[i] else { return Ok(None) };
        let fitted = scales
            .iter()
            .map(|&c| scaled(&x.fitted, c))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| StudyError::BestFailed {
                config: format!("{:?}", configs[i]),
                error: e.to_string(),
            })?;
        Ok(Some((&configs[i], fitted)))
    };
    let swept = Swept {
        twins: [sweep(Some(best))?, sweep(best_info)?],
        classical: &classical,
        scales,
    };
    let runs = score_tests(
        spec,
        &jobs,
        &rec,
        &attempts,
        Chosen {
            best: best_scored,
            learned: learned.as_ref(),
            classical: &classical,
        },
        (&onsets, &swept, progress),
    )?;
    let figures = run_figures(
        spec,
        shard,
        dir,
        &rec,
        (&configs[best], &best_scored.fitted),
        &classical,
    )?;
    let verification = &best_scored.fitted.verification;
    let frozen = Frozen {
        plant: spec.plant.clone(),
        dt_s: spec.dt_s,
        deadline_s: pp.deadline_s,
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
                    .map(|a| a.as_ref().map(|x| x.tuned.clone()).map_err(Clone::clone)),
            )
            .collect(),
        best,
        best_fleet,
        best_info,
        classical,
        policy,
        tune_ratios,
        nominal_runs: [
            rec.training.learning.len(),
            rec.training.calibration.len(),
            rec.training.verification.len(),
            rec.tuning_nominal.len(),
        ],
        verification_hours: [verification.hours, nominal_hours_needed(st.far_per_hour)],
        training_items: jobs.training.len(),
        failed_training: rec.failed_training.into_iter().chain(failed_tune).collect(),
        test_items: jobs.tests.len(),
        adapt_items: test_adapt.len(),
        tune_adapt_items: tune_jobs.len(),
        candidates,
    };
    Ok(Part {
        version: PART_VERSION,
        shard,
        fingerprint: fingerprint(st, &frozen),
        settings: st.clone(),
        frozen,
        runs,
        adapting,
        failed_recorded: rec.failed_recorded,
        failed_adapting,
        figures,
        wall_s: clock.elapsed().as_secs_f64(),
    })
}

//! One shard of a study: record, train, tune, and score this shard's test seeds.

use std::path::Path;

use rayon::prelude::*;

use super::error::{io, StudyError};
use super::figures::run_figure;
use super::part::*;
use super::results::{seconds_outside, spearman};
use super::run::Settings;
use super::seeds::Shard;
use super::train::{
    calibrate_classical, detection, error_alarms, fitted_twin, hours_of, innovation_alarms, train,
    twin_alarms, Alarms, Training, TwinConfig,
};
use super::{Adapt, AdaptOutcome, Plan, Progress, Recorded, Spec, SEVERITIES};
use crate::batch::{run_item, BatchError, FailedItem};
use crate::report::median;
use crate::twin::Baseline;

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

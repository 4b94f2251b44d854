//! The aggregation of a study's parts into its `Validation`. Every detection, delay, false
//! alarm and diagnosis count comes from [`crate::score`], within the protocol's deadline:
//! the first alarm event starting at or after the onset is the detection when it starts no
//! later than the deadline after it.

use std::path::{Path, PathBuf};

use super::error::{io, StudyError};
use super::figures::summary_figures;
use super::matched::{curves, Curves};
use super::part::*;
use super::protocol::Protocol;
use super::results::{
    mean_std, quartiles, ByDetector, ConfigResult, MeanStd, MeasureResult, Rmse, ScenarioDetails,
    ScenarioResult, Validation,
};
use super::results::{
    AdaptationRatios, AdaptationResult, CandidateResult, Detectors, Estimate, PolicyCandidates,
    VerdictRecord,
};
use super::train::MERGE_CYCLES;
use super::verdicts::{adaptation_goals, delay_at_most, earlier_than, fmt_ci, pct, record};
use super::{Adapt, SEVERITIES};
use crate::batch::{BatchError, BatchSummary, FailedItem};
use crate::fit::Labels;
use crate::report::median;
use crate::score::{
    detection_summary, diagnosis_by_cause, false_alarm_rate, score_run, AlarmEvent, Alarms,
    Diagnoser, DiagnosisSummary, RunScore,
};
use crate::stats::{wilson, Bootstrap, Verdict};
use crate::traits::Parameter;

/// The parts' runs and failures, in global order.
struct Gathered<'a> {
    runs: Vec<&'a TestRun>,
    adapting: Vec<&'a AdaptRun>,
    failures: Vec<FailedItem>,
    afailures: Vec<FailedItem>,
}

/// Collects the parts' runs and failures and checks the study's failure policy.
fn gather<'a>(ordered: &[&'a Part]) -> Result<Gathered<'a>, StudyError> {
    let fz = &ordered[0].frozen;
    let st = &ordered[0].settings;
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
    Ok(Gathered {
        runs,
        adapting,
        failures,
        afailures,
    })
}

/// Scores a test run's alarm events (already merged at the study's gap).
fn score(
    fz: &Frozen,
    r: &TestRun,
    events: Vec<AlarmEvent>,
    expected: Option<&str>,
) -> Result<RunScore, StudyError> {
    let deadline_s = fz.deadline_s;
    let scored = || {
        let alarms = Alarms::merge(events, MERGE_CYCLES as f64 * fz.dt_s)?;
        let labels = Labels {
            scenario: r.scenario.clone(),
            severity: r.severity,
            fault_onset_s: r.onset_s,
            cause: expected.map(str::to_string),
            seed: Some(r.seed),
        };
        score_run(&alarms, &labels, r.cycles as f64 * fz.dt_s, deadline_s)
    };
    scored().map_err(|e| StudyError::Plan(format!("scoring test run {}: {e}", r.index)))
}

/// Scores bare alarm times of a test run.
fn score_times(fz: &Frozen, r: &TestRun, times: &[f64]) -> Result<RunScore, StudyError> {
    score(
        fz,
        r,
        times.iter().map(|&t| AlarmEvent::at(t)).collect(),
        None,
    )
}

/// Configuration `i`'s merged alarm times on a run (none when it was not trained).
fn config_times(r: &TestRun, i: usize) -> &[f64] {
    match &r.twin[i] {
        Some(Ok(t)) => t.as_slice(),
        _ => &[],
    }
}

/// Detection rate (0 for no run) and delays of the fault runs among `scores`.
fn rate_and_delays(scores: &[RunScore]) -> (f64, Vec<f64>) {
    let d = detection_summary(scores);
    (d.rate.unwrap_or(0.0), d.delays_s)
}

/// False alarms per hour over the nominal runs among `scores` (0 without nominal hours).
fn far(scores: &[RunScore]) -> f64 {
    false_alarm_rate(scores).per_hour.unwrap_or(0.0)
}

/// Every configuration on the test runs: its results, the configurations that failed, and
/// each configuration's position among the results.
#[allow(clippy::type_complexity)]
fn config_results(
    fz: &Frozen,
    runs: &[&TestRun],
) -> Result<
    (
        Vec<ConfigResult>,
        Vec<(super::TwinConfig, String)>,
        Vec<Option<usize>>,
    ),
    StudyError,
> {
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
        let scores: Vec<RunScore> = runs
            .iter()
            .filter(|r| r.onset_s.is_none() || r.severity == 1.0)
            .map(|r| score_times(fz, r, config_times(r, i)))
            .collect::<Result<_, _>>()?;
        let (rate, delays) = rate_and_delays(&scores);
        position[i] = Some(configs.len());
        configs.push(ConfigResult {
            config: cfg.clone(),
            far_per_hour: far(&scores),
            detection_rate: rate,
            median_delay_s: median(&delays),
            tuning_detection_rate: tuned.tuning_detection_rate,
            tuning_median_delay_s: tuned.tuning_median_delay_s,
            tuning_false_alarms: tuned.tuning_false_alarms,
            calibrated: tuned.calibrated,
            threshold_factor: tuned.threshold_factor,
        });
    }
    Ok((configs, failed_configs, position))
}

/// The best configuration's details on a run.
fn best_of(fz: &Frozen, r: &TestRun) -> Result<BestRun, StudyError> {
    r.best.clone().ok_or_else(|| StudyError::BestFailed {
        config: format!("{:?}", fz.configs[fz.best].0),
        error: format!("test run {} (seed {})", r.index, r.seed),
    })
}

/// The best configuration's scored run: alarm events with the cause and measure named at each,
/// and the learned cause attached to the detection.
fn best_score(fz: &Frozen, r: &TestRun, expected: &str) -> Result<RunScore, StudyError> {
    let b = best_of(fz, r)?;
    let events = config_times(r, fz.best)
        .iter()
        .enumerate()
        .map(|(i, &t)| AlarmEvent {
            time_s: t,
            cause: b.causes.get(i).cloned(),
            metric: b.metrics.get(i).cloned(),
            ..AlarmEvent::default()
        })
        .collect();
    let mut s = score(fz, r, events, Some(expected))?;
    if let (Some(f), Some(c)) = (s.fault.as_mut(), b.learned) {
        if f.detected {
            f.late_cause = Some(c);
        }
    }
    Ok(s)
}

/// One severity's detection by each detector: rates and delays.
type Detected = (ByDetector<f64>, (Vec<f64>, Vec<f64>, Vec<f64>));

/// Detection of fault `name` at `severity` by the twin's best configuration and the classical
/// monitors.
fn detection_at(
    fz: &Frozen,
    runs: &[&TestRun],
    name: &str,
    severity: f64,
) -> Result<Detected, StudyError> {
    let rs: Vec<&TestRun> = runs
        .iter()
        .filter(|r| r.scenario == name && r.severity == severity)
        .copied()
        .collect();
    let by = |times: &dyn Fn(&TestRun) -> &[f64]| -> Result<(f64, Vec<f64>), StudyError> {
        let s: Vec<RunScore> = rs
            .iter()
            .map(|r| score_times(fz, r, times(r)))
            .collect::<Result<_, _>>()?;
        Ok(rate_and_delays(&s))
    };
    let (rt, dt) = by(&|r| config_times(r, fz.best))?;
    let (re, de) = by(&|r| &r.error_cusum)?;
    let (ri, di) = by(&|r| &r.innovation_cusum)?;
    let rates = ByDetector {
        twin: rt,
        error_cusum: re,
        innovation_cusum: ri,
    };
    Ok((rates, (dt, de, di)))
}

fn medians(d: &(Vec<f64>, Vec<f64>, Vec<f64>)) -> ByDetector<Option<f64>> {
    ByDetector {
        twin: median(&d.0),
        error_cusum: median(&d.1),
        innovation_cusum: median(&d.2),
    }
}

/// The diagnoses of a fault's severity-1 runs: at the alarm and learned, the first measure,
/// the twin's lead over the error CUSUM, and the ψ–error rank correlations.
#[derive(Clone)]
struct Diagnosis {
    at_alarm: Option<DiagnosisSummary>,
    learned: Option<DiagnosisSummary>,
    measures: Vec<(String, usize)>,
    leads: Vec<f64>,
    rhos: Vec<f64>,
}

fn diagnosis(fz: &Frozen, ss: &[&TestRun], expected: &str) -> Result<Diagnosis, StudyError> {
    let mut scores = Vec::with_capacity(ss.len());
    let mut measures: Vec<(String, usize)> = Vec::new();
    let (mut leads, mut rhos) = (Vec::new(), Vec::new());
    for r in ss {
        let s = best_score(fz, r, expected)?;
        let ec = score_times(fz, r, &r.error_cusum)?;
        if let Some(f) = s.fault.as_ref().filter(|f| f.detected) {
            let m = f.metric.clone().unwrap_or_default();
            match measures.iter_mut().find(|d| d.0 == m) {
                Some(d) => d.1 += 1,
                None => measures.push((m, 1)),
            }
            let te = ec.fault.as_ref().and_then(|e| e.alarm_time_s);
            if let (Some(te), Some(tt)) = (te, f.alarm_time_s) {
                leads.push(te - tt);
            }
        }
        if let Some(x) = best_of(fz, r)?.rho {
            rhos.push(x);
        }
        scores.push(s);
    }
    let row = |which| diagnosis_by_cause(&scores, which).into_iter().next();
    Ok(Diagnosis {
        at_alarm: row(Diagnoser::AtAlarm),
        learned: row(Diagnoser::Late),
        measures,
        leads,
        rhos,
    })
}

/// Closed-loop outcomes per controller of one fault: `(label, value)` per controller.
#[derive(Default)]
struct Adaptation {
    rmse: Vec<(String, Option<MeanStd>)>,
    max_error: Vec<(String, Option<MeanStd>)>,
    divergences: Vec<(String, usize)>,
    tube_s: Vec<(String, Option<MeanStd>)>,
    outside: Vec<(String, usize)>,
    /// Mean RMSE of each adapting controller, in [`Adapt::ALL`] order.
    means: Vec<Option<f64>>,
    /// Mean RMSE of the fixed controller.
    fixed: Option<f64>,
}

fn adaptation(ss: &[&TestRun], adapting: &[&AdaptRun], name: &str) -> Adaptation {
    let mut a = Adaptation::default();
    let labels = ["fixed"]
        .into_iter()
        .chain(Adapt::ALL.iter().map(|a| a.label()));
    for label in labels {
        let rs: Vec<&LoopEnd> = if label == "fixed" {
            ss.iter().map(|r| &r.end).collect()
        } else {
            adapting
                .iter()
                .filter(|a| a.scenario == name && a.how == label)
                .map(|a| &a.end)
                .collect()
        };
        let v: Vec<f64> = rs.iter().filter_map(|r| r.rmse_after_fault).collect();
        let ms = mean_std(&v);
        if label == "fixed" {
            a.fixed = ms.map(|m| m.mean);
        } else {
            a.means.push(ms.map(|m| m.mean));
        }
        let l = label.to_string();
        a.rmse.push((l.clone(), ms));
        let maxima: Vec<f64> = rs.iter().map(|r| r.max_error).collect();
        a.max_error.push((l.clone(), mean_std(&maxima)));
        a.divergences
            .push((l.clone(), rs.iter().filter(|r| r.diverged).count()));
        let secs: Vec<f64> = rs.iter().map(|r| r.tube_s).collect();
        a.outside
            .push((l.clone(), secs.iter().filter(|&&x| x > 0.0).count()));
        a.tube_s.push((l, mean_std(&secs)));
    }
    a
}

/// The named causes and accuracy of a diagnosis row.
fn named(row: Option<DiagnosisSummary>) -> (Vec<(String, usize)>, Option<f64>) {
    row.map_or((Vec::new(), None), |r| (r.named, r.accuracy))
}

/// One fault's result, and the adapting controllers' mean RMSE relative to the fixed one's.
fn scenario_result(
    fz: &Frozen,
    g: &Gathered<'_>,
    (name, kind, expected): &(String, String, String),
    matched: (&Curves, usize, &Protocol),
) -> Result<(ScenarioResult, Diagnosis), StudyError> {
    let (curves, fi, protocol) = matched;
    let (at_matched_far, operating_characteristics) = curves.fault(
        fi,
        &protocol.threshold_scales,
        &protocol.matched_rates_per_hour,
        &protocol.bootstrap(),
    );
    let mut by_severity = Vec::new();
    let mut sev1 = None;
    for sv in SEVERITIES {
        let (rates, delays) = detection_at(fz, &g.runs, name, sv)?;
        by_severity.push((sv, rates, medians(&delays)));
        if sv == 1.0 {
            sev1 = Some((rates, delays));
        }
    }
    let (rates, delays) = sev1.ok_or(StudyError::Plan("no severity 1".into()))?;
    let ss = at_severity_1(g, name);
    let d = diagnosis(fz, &ss, expected)?;
    let a = adaptation(&ss, &g.adapting, name);
    // `a.means` follows `Adapt::ALL`
    let mean_of = |c: Adapt| {
        Adapt::ALL
            .iter()
            .position(|&x| x == c)
            .and_then(|i| a.means.get(i).copied().flatten())
    };
    let (diagnosed, accuracy) = named(d.at_alarm.clone());
    let (learned, learned_accuracy) = named(d.learned.clone());
    let result = ScenarioResult {
        name: name.clone(),
        kind: kind.clone(),
        detection_rate: rates,
        median_delay_s: medians(&delays),
        lead_time_s: median(&d.leads),
        spearman_psi_vs_error: median(&d.rhos),
        diagnosis_accuracy: accuracy,
        rmse_after_fault: Rmse {
            fixed: a.fixed,
            paper_policy: mean_of(Adapt::Paper),
            paper_any_alarm: mean_of(Adapt::PaperAnyAlarm),
            cause_routed: mean_of(Adapt::CauseRouted),
            cause_routed_observer: mean_of(Adapt::CauseRoutedObserver),
            best_policy: mean_of(chosen(fz)),
            offset_free: mean_of(Adapt::OffsetFree),
        },
        at_matched_far,
        operating_characteristics,
        details: ScenarioDetails {
            expected_cause: expected.clone(),
            delay_quartiles_s: ByDetector {
                twin: quartiles(&delays.0),
                error_cusum: quartiles(&delays.1),
                innovation_cusum: quartiles(&delays.2),
            },
            by_severity,
            diagnosed,
            first_measure: d.measures.clone(),
            rmse: a.rmse,
            max_error: a.max_error,
            divergences: a.divergences,
            tube_violation_s: a.tube_s,
            runs_outside_tube: a.outside,
            learned_diagnosed: learned,
            learned_diagnosis_accuracy: learned_accuracy,
        },
    };
    Ok((result, d))
}

/// Every twin measure on its own (best configuration): false alarms per hour on the nominal
/// runs, detection rate and median delay on the severity-1 fault runs.
fn measure_results(
    fz: &Frozen,
    runs: &[&TestRun],
    bests: &[BestRun],
) -> Result<Vec<MeasureResult>, StudyError> {
    let mut names: Vec<String> = bests
        .iter()
        .flat_map(|b| b.by_measure.iter().map(|m| m.0.clone()))
        .collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .map(|m| {
            let scores: Vec<RunScore> = bests
                .iter()
                .zip(runs)
                .filter(|(_, r)| r.onset_s.is_none() || r.severity == 1.0)
                .map(|(b, r)| {
                    let t: &[f64] = b.by_measure.iter().find(|x| x.0 == m).map_or(&[], |x| &x.1);
                    score_times(fz, r, t)
                })
                .collect::<Result<_, _>>()?;
            let d = detection_summary(&scores);
            Ok(MeasureResult {
                far_per_hour: far(&scores),
                detection_rate: d.detected as f64 / d.runs.max(1) as f64,
                median_delay_s: d.median_delay_s,
                measure: m,
            })
        })
        .collect()
}

/// Writes the summary figures and copies the run figures (the earliest run of each kind over
/// the parts) into `out/figures/`; returns their paths relative to `out`.
fn write_figures(
    v: &Validation,
    parts: &[Part],
    dirs: &[PathBuf],
    out: &Path,
) -> Result<Vec<String>, StudyError> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
    let mut figures = summary_figures(v, &dir).map_err(|e| StudyError::Figure(e.to_string()))?;
    for kind in ["abrupt", "gradual"] {
        let chosen = parts
            .iter()
            .zip(dirs)
            .flat_map(|(p, d)| p.figures.iter().map(move |f| (f, d)))
            .filter(|(f, _)| f.kind == kind)
            .min_by_key(|(f, _)| f.run_index);
        let Some((f, d)) = chosen else { continue };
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
    Ok(figures
        .into_iter()
        .map(|f| format!("figures/{f}"))
        .collect())
}

/// Joins the parts of a study (`dirs[i]` is the directory `parts[i]` was read from, for its
/// figures) into its [`Validation`], writes the summary figures and copies the run figures
/// into `out/figures/`. The one-process [`run`](super::run()) is this over its single part, so a merged
/// study equals the one-process run.
///
/// # Errors
/// [`MergeError`](super::MergeError) for parts that are not the shards of one study; [`StudyError::TooManyFailed`]
/// when the whole study has more failed loops than its policy allows; file errors.
pub fn merge(parts: &[Part], dirs: &[PathBuf], out: &Path) -> Result<Validation, StudyError> {
    let ordered = check_parts(parts)?;
    let fz = &ordered[0].frozen;
    let st = &ordered[0].settings;
    let g = gather(&ordered)?;
    let summary = |failed: Vec<FailedItem>, items| BatchSummary {
        items,
        failed: failed.len(),
        max_failed_share: st.failure.max_failed_share,
        failures: failed,
    };
    let nominal: Vec<&TestRun> = g
        .runs
        .iter()
        .filter(|r| r.onset_s.is_none())
        .copied()
        .collect();
    let nominal_hours = (nominal
        .iter()
        .map(|r| r.cycles as f64 * fz.dt_s)
        .sum::<f64>()
        / 3600.0)
        .max(1e-12);
    let nominal_far = |times: &dyn Fn(&TestRun) -> &[f64]| -> Result<f64, StudyError> {
        let s: Vec<RunScore> = nominal
            .iter()
            .map(|r| score_times(fz, r, times(r)))
            .collect::<Result<_, _>>()?;
        Ok(far(&s))
    };

    let (configs, failed_configs, position) = config_results(fz, &g.runs)?;
    let best_result = position[fz.best]
        .map(|p| configs[p].clone())
        .ok_or(StudyError::NoCalibratedConfig)?;
    let protocol = &st.protocol;
    let scales = protocol.threshold_scales.len();
    let curves = curves(fz, &g.runs, scales, &|r, t| score_times(fz, r, t))?;
    let mut scenarios = Vec::new();
    let mut diagnoses = Vec::new();
    for (fi, f) in fz.faults.iter().enumerate() {
        let (s, d) = scenario_result(fz, &g, f, (&curves, fi, protocol))?;
        scenarios.push(s);
        diagnoses.push(d);
    }
    let adaptation = adaptation_result(fz, &g, protocol);
    let verdicts = verdicts(fz, protocol, &curves, (&scenarios, &diagnoses), &adaptation);
    let bests: Vec<BestRun> = g
        .runs
        .iter()
        .map(|r| best_of(fz, r))
        .collect::<Result<_, _>>()?;
    let measures = measure_results(fz, &g.runs, &bests)?;
    let twin_us: Vec<f64> = bests.iter().map(|b| b.us_per_cycle).collect();
    let mpc_us: Vec<f64> = g.runs.iter().map(|r| r.controller_us).collect();
    let test = st.seeds.test.clone();
    let [n_learn, n_cal, n_ver, n_ntune] = fz.nominal_runs;
    let mut v = Validation {
        plant: fz.plant.clone(),
        seeds: test.end - test.start,
        seed_start: test.start,
        seed_roles: st.seeds.spans(),
        deadline_s: fz.deadline_s,
        protocol: protocol.clone(),
        threshold_scales: protocol.threshold_scales.clone(),
        far_by_scale: Detectors::from_fn(|d| curves.far[d].clone()),
        info_config: fz.best_info.map(|i| fz.configs[i].0.clone()),
        adaptation,
        verdicts,
        far_per_hour: ByDetector {
            twin: best_result.far_per_hour,
            error_cusum: nominal_far(&|r| &r.error_cusum)?,
            innovation_cusum: nominal_far(&|r| &r.innovation_cusum)?,
        },
        scenarios,
        best_config: fz.configs[fz.best].0.clone(),
        twin_threshold_factor: best_result.threshold_factor,
        adapt_config: fz.configs[fz.best_fleet].0.clone(),
        nominal_runs: [n_learn, n_cal, n_ver, n_ntune, nominal.len()],
        verification_hours: fz.verification_hours[0],
        verification_hours_needed: fz.verification_hours[1],
        nominal_test_hours: nominal_hours,
        tube: fz.tube,
        error_unit: fz.error_unit.clone(),
        figures: Vec::new(),
        best_policy_name: chosen(fz).policy_name().to_string(),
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
        loops: fz.training_items + fz.test_items + fz.adapt_items + fz.tune_adapt_items,
        failed_recorded: summary(g.failures, fz.training_items + fz.test_items),
        failed_adapting: summary(g.afailures, fz.adapt_items),
    };
    v.figures = write_figures(&v, parts, dirs, out)?;
    Ok(v)
}

/// The recorded (fixed-MPC) test runs of fault `name` at severity 1.
fn at_severity_1<'a>(g: &Gathered<'a>, name: &str) -> Vec<&'a TestRun> {
    g.runs
        .iter()
        .filter(|r| r.scenario == name && r.severity == 1.0)
        .copied()
        .collect()
}

/// The twin policy chosen on the tuning seeds.
fn chosen(fz: &Frozen) -> Adapt {
    Adapt::TWIN_POLICIES
        .get(fz.policy)
        .copied()
        .unwrap_or(Adapt::Paper)
}

/// Ratios of mean RMSE between controllers over paired seeds: `rows[seed][controller]`, the
/// value of numerator column `num` over denominator column `den` with its paired bootstrap
/// interval (resampling seeds).
fn paired_ratio(rows: &[Vec<f64>], num: usize, den: usize, boot: &Bootstrap) -> Estimate {
    let ratio = |idx: &[usize]| {
        let (n, d) = idx.iter().fold((0.0, 0.0), |(n, d), &i| {
            (n + rows[i][num], d + rows[i][den])
        });
        (d > 0.0).then(|| n / d)
    };
    let all: Vec<usize> = (0..rows.len()).collect();
    Estimate {
        value: ratio(&all),
        ci: boot.interval(rows.len(), ratio),
    }
}

/// Per seed, the RMSE of each of `columns` (the fixed MPC's from `fixed` when given, the
/// others from the adapting loops of `scenario`), for the seeds where all ran.
fn rmse_rows(
    g: &Gathered<'_>,
    scenario: &str,
    fixed: Option<&[&TestRun]>,
    columns: &[Adapt],
) -> Vec<Vec<f64>> {
    let of = |how: Adapt, seed: u64| {
        g.adapting
            .iter()
            .find(|a| a.scenario == scenario && a.how == how.label() && a.seed == seed)
            .and_then(|a| a.end.rmse_after_fault)
    };
    let seeds: Vec<(u64, Option<f64>)> = match fixed {
        Some(runs) => runs
            .iter()
            .map(|r| (r.seed, r.end.rmse_after_fault))
            .collect(),
        None => {
            let mut s: Vec<u64> = g
                .adapting
                .iter()
                .filter(|a| a.scenario == scenario)
                .map(|a| a.seed)
                .collect();
            s.sort_unstable();
            s.dedup();
            s.into_iter().map(|s| (s, of(Adapt::Fixed, s))).collect()
        }
    };
    seeds
        .into_iter()
        .filter_map(|(seed, f)| {
            let mut row = vec![f?];
            for &c in columns {
                row.push(of(c, seed)?);
            }
            Some(row)
        })
        .collect()
}

/// Runs of `scenario` per controller that diverged.
fn divergences(
    g: &Gathered<'_>,
    scenario: &str,
    fixed: usize,
    hows: &[Adapt],
) -> Vec<(String, usize)> {
    let mut out = vec![("fixed".to_string(), fixed)];
    for &h in hows {
        let n = g
            .adapting
            .iter()
            .filter(|a| a.scenario == scenario && a.how == h.label() && a.end.diverged)
            .count();
        out.push((h.label().to_string(), n));
    }
    out
}

/// The adaptation comparison on the test seeds: per fault every controller's RMSE ratio to
/// the fixed MPC's and each twin policy's to the offset-free MPC's (paired by seed, with
/// bootstrap intervals), divergences and control-period changes; the no-harm check on the
/// nominal runs; beside the tuning ratios the policy was chosen on.
fn adaptation_result(fz: &Frozen, g: &Gathered<'_>, protocol: &Protocol) -> AdaptationResult {
    let boot = protocol.bootstrap();
    let policy = chosen(fz);
    let cols = Adapt::ALL;
    let col = |a: Adapt| 1 + cols.iter().position(|&c| c == a).unwrap_or(0);
    let faults = fz
        .faults
        .iter()
        .map(|(name, _, _)| {
            let fixed = at_severity_1(g, name);
            let rows = rmse_rows(g, name, Some(&fixed), &cols);
            let of = col(Adapt::OffsetFree);
            let twin = Adapt::TWIN_POLICIES;
            AdaptationRatios {
                name: name.clone(),
                seeds: rows.len(),
                vs: [0, of].map(|k| paired_ratio(&rows, col(policy), k, &boot)),
                vs_fixed: cols
                    .iter()
                    .map(|&c| (c.label().to_string(), paired_ratio(&rows, col(c), 0, &boot)))
                    .collect(),
                vs_offset_free: twin
                    .iter()
                    .map(|&c| {
                        (
                            c.label().to_string(),
                            paired_ratio(&rows, col(c), of, &boot),
                        )
                    })
                    .collect(),
                divergences: divergences(
                    g,
                    name,
                    fixed.iter().filter(|r| r.end.diverged).count(),
                    &cols,
                ),
                sampling_time_runs: twin
                    .iter()
                    .map(|&c| {
                        let changed: Vec<&&AdaptRun> = g
                            .adapting
                            .iter()
                            .filter(|a| &a.scenario == name && a.how == c.label())
                            .filter(|a| {
                                a.adaptations
                                    .iter()
                                    .any(|(p, n)| p == Parameter::SamplingTime.name() && *n > 0)
                            })
                            .collect();
                        let diverged = changed.iter().filter(|a| a.end.diverged).count();
                        (c.label().to_string(), [changed.len(), diverged])
                    })
                    .collect(),
            }
        })
        .collect();
    let nominal_cols = &Adapt::NOMINAL[1..];
    let rows = rmse_rows(g, "nominal", None, nominal_cols);
    let nominal_fixed = g
        .adapting
        .iter()
        .filter(|a| a.scenario == "nominal" && a.how == Adapt::Fixed.label() && a.end.diverged)
        .count();
    AdaptationResult {
        policy_chosen_on: "tune".into(),
        policy: policy.policy_name().into(),
        tune_ratios: Adapt::TWIN_POLICIES
            .iter()
            .zip(&fz.tune_ratios)
            .map(|(p, r)| (p.policy_name().to_string(), *r))
            .collect(),
        faults,
        nominal: nominal_cols
            .iter()
            .enumerate()
            .map(|(k, c)| (c.label().to_string(), paired_ratio(&rows, k + 1, 0, &boot)))
            .collect(),
        nominal_divergences: divergences(g, "nominal", nominal_fixed, nominal_cols),
        nominal_seeds: rows.len(),
        candidates: Adapt::TWIN_POLICIES
            .iter()
            .zip(&fz.candidates)
            .filter(|(_, (c, _))| !c.is_empty())
            .map(|(p, (c, chosen))| PolicyCandidates {
                policy: p.policy_name().to_string(),
                candidates: c
                    .iter()
                    .map(|t| CandidateResult {
                        name: t.name.clone(),
                        fault_ratio: t.fault_ratio,
                        nominal_ratio: t.nominal_ratio,
                    })
                    .collect(),
                chosen: c.get(*chosen).map(|t| t.name.clone()).unwrap_or_default(),
            })
            .collect(),
    }
}

/// The goals' verdicts, from intervals: detection and delays at the protocol's goal rate,
/// within the deadline; diagnosis at the twin's calibrated thresholds; adaptation on the test
/// seeds with the policy chosen on the tuning seeds.
fn verdicts(
    fz: &Frozen,
    protocol: &Protocol,
    curves: &Curves,
    (scenarios, diagnoses): (&[ScenarioResult], &[Diagnosis]),
    adaptation: &AdaptationResult,
) -> Vec<VerdictRecord> {
    let g = &protocol.goals;
    let rate = g.at_far_per_hour;
    let boot = protocol.bootstrap();
    let key = super::protocol::rate_key(rate);
    let mut out = Vec::new();
    let mut push = |goal: String, parts: Vec<(String, Verdict)>| {
        out.push(record(
            goal,
            Verdict::all(parts.iter().map(|p| p.1)),
            &parts,
        ));
    };
    // detection
    let parts = scenarios
        .iter()
        .map(|s| {
            let t = s.at_matched_far.get(&key).and_then(|d| d.twin.as_ref());
            let v = match t {
                None => Verdict::NotMet,
                Some(t) => Verdict::at_least(t.detection_ci, g.detection_rate),
            };
            let d = t.map_or("cannot run at this rate".into(), |t| {
                format!(
                    "{} {}",
                    t.detection_rate.map_or("—".into(), pct),
                    fmt_ci(t.detection_ci, &pct)
                )
            });
            (format!("{} {d}", s.name), v)
        })
        .collect();
    push(
        format!(
            "twin detection ≥ {} within the deadline ({} s) at {rate} false alarm(s)/h, on every fault",
            pct(g.detection_rate),
            fz.deadline_s
        ),
        parts,
    );
    // delays
    let classical = [2usize, 3, 4];
    let mut abrupt = Vec::new();
    let mut gradual = Vec::new();
    for (fi, s) in scenarios.iter().enumerate() {
        let twin = curves.side(fi, 0, rate);
        if s.kind == "abrupt" {
            let best = classical
                .iter()
                .filter_map(|&d| {
                    let side = curves.side(fi, d, rate)?;
                    Some((d, side.censored_median(None)?, side))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let (v, ci) = delay_at_most(twin, best.map(|b| b.2), g.abrupt_delay_ratio, &boot);
            let name = best.map_or("none", |b| OC_NAMES[b.0]);
            abrupt.push((
                format!(
                    "{} vs {name}: twin − {}× best {}",
                    s.name,
                    g.abrupt_delay_ratio,
                    fmt_ci(ci, &|x| format!("{x:.1} s"))
                ),
                v,
            ));
        } else {
            let others = [curves.side(fi, 2, rate), curves.side(fi, 3, rate)];
            gradual.push((s.name.clone(), earlier_than(twin, &others, &boot)));
        }
    }
    push(
        format!(
            "twin median delay (censored at the deadline) ≤ {}× the best classical monitor's on abrupt faults, at {rate}/h",
            g.abrupt_delay_ratio
        ),
        abrupt,
    );
    push(
        format!("twin earlier than both classical monitors on gradual faults, at {rate}/h (censored medians)"),
        gradual,
    );
    // diagnosis
    for (label, pick) in [
        ("the paper's rules", 0usize),
        ("the learned signature diagnosis", 1),
    ] {
        let parts = scenarios
            .iter()
            .zip(diagnoses)
            .map(|(s, d)| {
                let row = if pick == 0 { &d.at_alarm } else { &d.learned };
                let v = match row {
                    Some(r) if r.detected > 0 => Verdict::at_least(
                        wilson(r.correct as f64, r.detected as f64, protocol.confidence),
                        g.diagnosis_accuracy,
                    ),
                    _ => Verdict::NotMet,
                };
                let acc = row.as_ref().map_or("no detection".into(), |r| {
                    format!("{}/{}", r.correct, r.detected)
                });
                (format!("{} {acc}", s.name), v)
            })
            .collect();
        push(
            format!(
                "diagnosis names the fault class ≥ {} of detected runs — {label}",
                pct(g.diagnosis_accuracy)
            ),
            parts,
        );
    }
    // adaptation: against the fixed MPC (the cut), and against the classical remedy
    let goals = [
        (
            format!(
                "adaptation (policy `{}`, chosen on the tuning seeds) cuts post-fault RMSE ≥ {} vs the fixed MPC",
                adaptation.policy,
                pct(g.rmse_cut)
            ),
            1.0 - g.rmse_cut,
        ),
        (
            format!(
                "adaptation (policy `{}`) no worse than the always-on offset-free MPC",
                adaptation.policy
            ),
            1.0,
        ),
    ];
    for (k, (goal, bound)) in goals.into_iter().enumerate() {
        let parts = adaptation
            .faults
            .iter()
            .map(|a| {
                let ci = a.vs[k].ci;
                let text = format!("{} ratio {}", a.name, fmt_ci(ci, &|x| format!("{x:.2}")));
                (text, Verdict::at_most(ci, bound))
            })
            .collect();
        push(goal, parts);
    }
    // the twin's own policy against the classical remedy, and the no-harm check
    if let Ok(plant) = protocol.plant(&fz.plant) {
        out.extend(adaptation_goals(g, plant, adaptation));
    }
    out
}

/// Names of the detectors, as in the report.
const OC_NAMES: [&str; 5] = [
    "twin",
    "information-only twin",
    "error CUSUM",
    "innovation CUSUM",
    "classical union",
];

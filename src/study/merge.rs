//! The aggregation of a study's parts into its `Validation`.

use std::path::{Path, PathBuf};

use super::error::{io, StudyError};
use super::figures::summary_figures;
use super::part::*;
use super::results::{
    mean_std, quartiles, ByDetector, ConfigResult, MeanStd, MeasureResult, Rmse, ScenarioDetails,
    ScenarioResult, Validation,
};
use super::train::detection;
use super::{Adapt, SEVERITIES};
use crate::batch::{BatchError, BatchSummary, FailedItem};
use crate::report::median;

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
    for (name, kind, expected) in &fz.faults {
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

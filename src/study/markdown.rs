//! The validation document: one markdown section per plant, and its place in
//! `docs/VALIDATION.md`.

use std::path::Path;

use super::results::{Estimate, MeanStd, ScenarioResult, Validation};
use super::train::MERGE_CYCLES;
use super::Adapt;
use crate::score::AtMatchedRate;
use crate::stats::Interval;

/// The paragraph on failed loops: how many of each stage, which (label, seed, error), and the
/// policy.
fn failed_runs_section(s: &mut String, v: &Validation) {
    let (r, a) = (&v.failed_recorded, &v.failed_adapting);
    s.push_str("\n### Failed runs\n\n");
    if r.failed == 0 && a.failed == 0 {
        s.push_str(&format!(
            "None: all {} recorded and {} adapting closed loops, and the {} adapting loops on the tuning seeds that chose the policy, ran to the end (a loop that errors — a non-finite estimate, a solver failure, a panic — would be listed here and left out of every table and figure; the study stops only when more than {:.0} % of a stage fails).\n",
            r.items,
            a.items,
            v.loops.saturating_sub(r.items + a.items),
            100.0 * r.max_failed_share
        ));
        return;
    }
    s.push_str(&format!(
        "{} of {} recorded loops (fixed MPC) and {} of {} adapting loops failed with an error; they are left out of every table and figure of this section (rates, delays and means are over the runs that completed), and the study stops only when more than {:.0} % of a stage fails.\n\n",
        r.failed,
        r.items,
        a.failed,
        a.items,
        100.0 * r.max_failed_share
    ));
    table_head(s, "| loop | seed | error |", "|---|---:|---|");
    for f in r.failures.iter().chain(&a.failures) {
        s.push_str(&format!(
            "| {} | {} | {} |\n",
            f.label,
            f.seed.map_or("—".to_string(), |x| x.to_string()),
            f.error.replace('|', "\\|")
        ));
    }
}

/// Appends a line.
fn w(s: &mut String, t: String) {
    s.push_str(&t);
    s.push('\n');
}

/// A table's header row and its alignment row, each a line.
fn table_head(s: &mut String, header: &str, align: &str) {
    s.push_str(header);
    s.push('\n');
    s.push_str(align);
    s.push('\n');
}

fn fmt_opt(v: Option<f64>, d: usize) -> String {
    v.map_or("—".to_string(), |x| format!("{x:.d$}"))
}

/// `"cause count, cause count, …"`: one table cell of (label, count) pairs.
fn counts(l: &[(String, usize)]) -> String {
    l.iter()
        .map(|(c, n)| format!("{c} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `"name value, name value, …"` over the scenarios.
fn per_scenario(v: &Validation, value: impl Fn(&ScenarioResult) -> String) -> String {
    v.scenarios
        .iter()
        .map(|r| format!("{} {}", r.name, value(r)))
        .collect::<Vec<_>>()
        .join(", ")
}

fn pct(v: f64) -> String {
    format!("{:.0} %", 100.0 * v)
}

/// The markdown section of one plant (deterministic given `validation.json`; the wall time
/// and the cost paragraph only when the study was timed).
pub fn markdown(v: &Validation, command: &str) -> String {
    let mut s = String::new();

    w(&mut s, format!("## {}\n", v.plant.to_uppercase()));
    let [n_learn, n_cal, n_ver, n_tune, n_test] = v.nominal_runs;
    let r = &v.seed_roles;
    w(&mut s, format!("Command: `{command}` — {} closed loops{}. Seed roles (each `[first, last]`, checked pairwise disjoint before the study ran): training {}–{}, tuning {}–{}, fault test {}–{} per scenario and severity, {n_test} held-out nominal test runs on seeds {}–{} ({:.1} h, {:.2} h per test seed). Detection deadline {} s after the onset: a later alarm is a miss.\n", v.loops, v.wall_s.map_or(String::new(), |w| format!(", {w:.0} s wall time on the development machine (2 cores)")), r.train[0], r.train[1], r.tune[0], r.tune[1], r.test[0], r.test[1], r.nominal_test[0], r.nominal_test[1], v.nominal_test_hours, v.nominal_test_hours / v.seeds.max(1) as f64, v.deadline_s));
    let c = &v.best_config;
    let info = v.info_config.as_ref().map_or(
        "none (every feature set uses innovations)".to_string(),
        |c| {
            format!(
                "features `{}`, {} bins, window {}, lag {}, {} baseline",
                c.features, c.bins, c.window, c.lag, c.baseline
            )
        },
    );
    w(&mut s, format!("Twin configuration picked on the tuning seeds: features `{}`, {} bins, window {}, lag {}, {} baseline; information-only twin (no innovation features), picked likewise among its configurations: {info}. Classical monitors: error CUSUM (drift 0.5 σ, threshold {:.2} σ, μ = {:.4}, σ = {:.4}); innovation CUSUM bank (drift 0.5, threshold {:.2} on each whitened component and on the standardised NIS).\n", c.features, c.bins, c.window, c.lag, c.baseline, v.error_cusum.threshold, v.error_cusum.mean, v.error_cusum.std, v.innovation_threshold));
    w(&mut s, format!("Calibration, the same for the twin and the classical monitors, for {} false alarm(s) per hour: a Gumbel law fitted to the maxima of each statistic over blocks of three twin windows of {n_cal} calibration runs (the twin: Bonferroni over its statistics and channels), then every threshold raised by the smallest common factor ≥ 1 at which {n_ver} verification runs, held out of the fit, raise at most ⌊rate × their hours⌋ alarms. Factors needed: twin {:.2}, error CUSUM {:.2}, innovation CUSUM {:.2} (1 = the Gumbel threshold held). Baselines from {n_learn} learning runs; configuration chosen with {n_tune} nominal tuning runs.\n", v.target_far_per_hour, v.twin_threshold_factor, v.classical_threshold_factors[0], v.classical_threshold_factors[1]));
    failed_runs_section(&mut s, v);
    matched_section(&mut s, v);
    w(
        &mut s,
        "\n### Detection at the calibrated thresholds (severity 1, within the deadline)\n".into(),
    );
    w(&mut s, format!("Each detector at its own calibrated thresholds (scale 1), so at its own realised rate: the comparison at matched rates is above. Realised false alarms per hour on the {:.1} h of held-out nominal runs: twin {:.2}, error CUSUM {:.2}, innovation CUSUM {:.2}.\n", v.nominal_test_hours, v.far_per_hour.twin, v.far_per_hour.error_cusum, v.far_per_hour.innovation_cusum));
    table_head(&mut s, "| scenario | kind | detection: twin | error CUSUM | innovation CUSUM | median delay (s): twin [IQR] | error CUSUM | innovation CUSUM | lead τ (s) | Spearman ψ vs error | diagnosis accuracy |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in &v.scenarios {
        let q = r
            .details
            .delay_quartiles_s
            .twin
            .map_or(String::new(), |q| format!(" [{:.1}–{:.1}]", q.q25, q.q75));
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} | {} | {}{} | {} | {} | {} | {} | {} |",
                r.name,
                r.kind,
                pct(r.detection_rate.twin),
                pct(r.detection_rate.error_cusum),
                pct(r.detection_rate.innovation_cusum),
                fmt_opt(r.median_delay_s.twin, 2),
                q,
                fmt_opt(r.median_delay_s.error_cusum, 2),
                fmt_opt(r.median_delay_s.innovation_cusum, 2),
                fmt_opt(r.lead_time_s, 2),
                fmt_opt(r.spearman_psi_vs_error, 2),
                r.diagnosis_accuracy.map_or("—".into(), pct)
            ),
        );
    }
    measure_table(&mut s, v);
    w(
        &mut s,
        "\n### Weaker faults: detection rate / median delay (s) by severity\n".into(),
    );
    table_head(
        &mut s,
        "| scenario | severity | twin | error CUSUM | innovation CUSUM |",
        "|---|---:|---|---|---|",
    );
    for r in &v.scenarios {
        for (sv, rate, d) in &r.details.by_severity {
            w(
                &mut s,
                format!(
                    "| {} | {} | {} / {} | {} / {} | {} / {} |",
                    r.name,
                    sv,
                    pct(rate.twin),
                    fmt_opt(d.twin, 1),
                    pct(rate.error_cusum),
                    fmt_opt(d.error_cusum, 1),
                    pct(rate.innovation_cusum),
                    fmt_opt(d.innovation_cusum, 1)
                ),
            );
        }
    }
    w(
        &mut s,
        format!("\n### Diagnosis (cause named for the twin's first alarm after the fault, within the deadline)\n\nTwo diagnosers, each a confusion-matrix row per injected fault: the paper's sign rules (`PaperRules`, at the alarm), and a learned one — the nearest centroid of the alarm's deviation signature (share of the next {MERGE_CYCLES} cycles each channel × measure × direction is active), centroids from the tuning runs of each fault class, so it names its cause {MERGE_CYCLES} cycles after the alarm.\n"),
    );
    table_head(&mut s, "| scenario | expected | paper rules (count) | accuracy | learned signature (count) | accuracy | measure that alarmed first (count) |", "|---|---|---|---:|---|---:|---|");
    for r in &v.scenarios {
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                r.details.expected_cause,
                counts(&r.details.diagnosed),
                r.diagnosis_accuracy.map_or("—".into(), pct),
                counts(&r.details.learned_diagnosed),
                r.details.learned_diagnosis_accuracy.map_or("—".into(), pct),
                counts(&r.details.first_measure)
            ),
        );
    }
    let a = &v.adapt_config;
    w(&mut s, format!("\n### Adaptation (severity 1)\n\nPer controller: post-fault RMSE mean ± std over the test seeds; largest error mean ± std; time outside the safety tube (|e| > {} {}) after the fault, mean ± std, with the number of runs that left it; divergences. Actions are clamped to their bounds, so input constraints hold by construction; the tube is the state constraint. The twin runs with the best fleet-baseline configuration (`{}`, {} bins, window {}, lag {}). Controllers: the fixed MPC; the twin with the paper's laws (eqs. 8–12), each law on its own metric's trigger (`paper`) and all of them on any alarm (`paper-any-alarm`); the twin's cause-routed policy (`cause-routed`: the diagnosed cause picks the remedy — re-identification or the disturbance observer for a model mismatch, the estimator's measurement noise for a sensor, robustness for an environment change, alert only when unknown; the study's loops route on the learned signature diagnosis once it has named the alarm's cause, on the paper's rules before); the same policy on the offset-free MPC (`cause-routed-observer`: the disturbance observer on from the start, the diagnosed cause's remedy on top); the offset-free MPC (its disturbance observer always on, no twin: the classical remedy). Twin policy chosen on the tuning seeds (lowest post-fault RMSE relative to the fixed MPC's on the same tuning runs, averaged over the faults; {}): `{}`.\n", v.tube, v.error_unit, a.features, a.bins, a.window, a.lag, v.adaptation.tune_ratios.iter().map(|(p, r)| format!("{p} {}", fmt_opt(*r, 3))).collect::<Vec<_>>().join(", "), v.best_policy_name));
    if !v.adaptation.candidates.is_empty() {
        let bound = 1.0 + v.protocol.goals.adaptation.nominal_rmse_increase_at_most;
        let each: Vec<String> = v
            .adaptation
            .candidates
            .iter()
            .map(|p| {
                let cs: Vec<String> = p
                    .candidates
                    .iter()
                    .map(|c| {
                        format!(
                            "{}: faults {}, nominal {}",
                            c.name,
                            fmt_opt(c.fault_ratio, 3),
                            fmt_opt(c.nominal_ratio, 3)
                        )
                    })
                    .collect();
                format!("`{}` — {} — chose {}", p.policy, cs.join("; "), p.chosen)
            })
            .collect();
        w(&mut s, format!("\nSettings candidates, chosen on the tuning seeds before the policy (since protocol version 5): each candidate's post-fault RMSE over the fixed MPC's on the tuning faults, and its RMSE over the fixed MPC's on the nominal tuning runs; the lowest fault ratio among the candidates whose nominal ratio is at most {bound:.3} (the no-harm bound), else the least harmful. {}.\n", each.join(". ")));
    }
    let columns: Vec<Adapt> = core::iter::once(Adapt::Fixed).chain(Adapt::ALL).collect();
    let keys: Vec<&str> = columns.iter().map(|c| c.label()).collect();
    let titles: Vec<&str> = columns.iter().map(|c| c.title()).collect();
    table_head(
        &mut s,
        &format!("| scenario | {} |", titles.join(" | ")),
        &format!("|---|{}", "---|".repeat(titles.len())),
    );
    for r in &v.scenarios {
        let cell = |k: &str| {
            let m = r.details.rmse.iter().find(|x| x.0 == k).and_then(|x| x.1);
            let find =
                |l: &[(String, Option<MeanStd>)]| l.iter().find(|x| x.0 == k).and_then(|x| x.1);
            let count = |l: &[(String, usize)]| l.iter().find(|x| x.0 == k).map_or(0, |x| x.1);
            let ms = |m: Option<MeanStd>, d: usize| {
                m.map_or("—".into(), |m| format!("{:.d$} ± {:.d$}", m.mean, m.std))
            };
            format!(
                "{}; max {}; tube {} s ({} runs); div {}",
                ms(m, 4),
                ms(find(&r.details.max_error), 3),
                ms(find(&r.details.tube_violation_s), 1),
                count(&r.details.runs_outside_tube),
                count(&r.details.divergences)
            )
        };
        let cells: Vec<String> = keys.iter().map(|k| cell(k)).collect();
        w(&mut s, format!("| {} | {} |", r.name, cells.join(" | ")));
    }
    adaptation_ratios(&mut s, v);
    w(
        &mut s,
        "\n### Sensitivity: every configuration (test seeds; severity 1, all faults pooled)\n"
            .into(),
    );
    config_table(&mut s, v);
    if !v.figures.is_empty() {
        w(&mut s, "\n### Figures\n".into());
        for f in &v.figures {
            w(&mut s, format!("![{f}]({f})\n"));
        }
        w(&mut s, "Sensitivity: detection rate, delay and realised false-alarm rate against the window, one curve per bin count (default features and lag, fleet baseline; a gap is an uncalibrated configuration). Severity: detection rate within the deadline of the twin and the two classical monitors at their calibrated thresholds, at severities ¼, ½, 1. Delay vs false alarms (one per fault): each detector's censored mean delay and detection rate at every false-alarm rate its curve reaches. Runs: the first test seed of the first abrupt and the first gradual fault — tracking error against the tube, ψ per channel, and each detector's statistic over its threshold (orange lines: the twin's alarms; red: the fault).\n".into());
    }
    if let (Some(twin), Some(mpc)) = (v.twin_us_per_cycle, v.mpc_us_per_cycle) {
        w(&mut s, format!("\n### Cost\n\nTwin (all channels, with detection) {twin:.2} µs per cycle when replaying the recorded test runs (a hot loop, not inside the control loop), against the MPC's {mpc:.0} µs in the loop (medians of the per-run means): ratio {:.4}.\n", twin / mpc));
    }
    s.push_str(&verdict(v));
    s
}

/// The adaptation comparison's ratios with their intervals: per fault every controller over
/// the fixed MPC and the twin policies over the offset-free MPC, the control-period changes,
/// and the no-harm check on nominal runs.
fn adaptation_ratios(s: &mut String, v: &Validation) {
    let ad = &v.adaptation;
    let level = 100.0 * v.protocol.confidence;
    w(s, format!("\nRatios of mean RMSE over the seeds where every controller ran (paired by seed; {level:.0} % bootstrap intervals over seeds, {} resamples): below 1 the numerator controller tracks better. `Ts changed` counts the runs of each twin policy that changed the control period (eq. 11), and of them how many diverged.\n", v.protocol.bootstrap_resamples));
    let twin = Adapt::TWIN_POLICIES;
    let head: Vec<String> = Adapt::ALL
        .iter()
        .map(|a| format!("{} / fixed", a.short()))
        .chain(twin.iter().map(|a| format!("{} / offset-free", a.short())))
        .collect();
    let ts: Vec<&str> = twin.iter().map(|a| a.short()).collect();
    table_head(
        s,
        &format!(
            "| fault | seeds | {} | Ts changed ({}) |",
            head.join(" | "),
            ts.join("; ")
        ),
        &format!("|---|---|{}---|", "---|".repeat(head.len())),
    );
    let est = |e: &Estimate| {
        let v = e.value.map_or("—".into(), |x| format!("{x:.3}"));
        let ci =
            e.ci.map_or(String::new(), |i| format!(" [{:.3}, {:.3}]", i.lo, i.hi));
        format!("{v}{ci}")
    };
    for f in &ad.faults {
        let mut cells: Vec<String> = f.vs_fixed.iter().map(|(_, e)| est(e)).collect();
        cells.extend(f.vs_offset_free.iter().map(|(_, e)| est(e)));
        let ts: Vec<String> = f
            .sampling_time_runs
            .iter()
            .map(|(_, [n, d])| format!("{n} ({d} div)"))
            .collect();
        w(
            s,
            format!(
                "| {} | {} | {} | {} |",
                f.name,
                f.seeds,
                cells.join(" | "),
                ts.join("; ")
            ),
        );
    }
    let nominal: Vec<String> = ad
        .nominal
        .iter()
        .map(|(k, e)| format!("{k} {}", est(e)))
        .collect();
    let div: Vec<String> = ad
        .nominal_divergences
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    w(s, format!("\nNo harm when nothing is wrong: on nominal runs of the {} test seeds (each controller on the same seed), RMSE over the fixed MPC's: {}; divergences: {}.\n", ad.nominal_seeds, nominal.join(", "), div.join(", ")));
}

/// The verdicts, each read from its intervals (`validation.json`'s `verdicts`), and the two
/// equations' measures, which have no goal.
pub fn verdict(v: &Validation) -> String {
    let mut s = String::from("### Verdict\n\n");
    s.push_str(&format!(
        "Each goal of the protocol, read from {:.0} % intervals: **met** when the whole interval satisfies it, **not met** when none of it does, **not distinguishable** otherwise; a goal over several faults is met only when it is met on each.\n\n",
        100.0 * v.protocol.confidence
    ));
    for r in &v.verdicts {
        s.push_str(&format!("* **{}: {}** ({}).\n", r.goal, r.result, r.detail));
    }
    let goal = v.protocol.goals.detection_rate;
    if let Some(z) = crate::stats::normal_quantile(0.5 + v.protocol.confidence / 2.0) {
        let n = v.seeds as f64;
        let needed = (goal * z * z / (1.0 - goal)).ceil();
        s.push_str(&format!("* How far the sample reaches: with {} fault runs per fault, even all of them detected gives a Wilson lower bound of {} / ({} + z²) = {:.1} %, so a detection goal of {} can be met only with at least {needed:.0} runs per fault; below that, a perfect record reads \"not distinguishable\".\n", v.seeds, v.seeds, v.seeds, 100.0 * n / (n + z * z), pct(goal)));
    }
    let leads = per_scenario(v, |r| fmt_opt(r.lead_time_s, 1));
    s.push_str(&format!("* Eq. 6 (entanglement falls before tracking degrades), no goal: median lead of the twin's alarm over the error CUSUM's at their calibrated thresholds, s (positive = twin first): {leads}.\n"));
    let rho = per_scenario(v, |r| fmt_opt(r.spearman_psi_vs_error, 2));
    s.push_str(&format!("* Eq. 5 (performance follows the metrics), no goal: median Spearman correlation of windowed ψ with windowed tracking RMSE (negative = ψ falls as the error grows): {rho}.\n"));
    s
}

fn ci(i: Option<Interval>, d: usize, scale: f64) -> String {
    i.map_or(String::new(), |i| {
        format!(" [{:.d$}–{:.d$}]", scale * i.lo, scale * i.hi)
    })
}

/// The comparison at matched false-alarm rates: one table per rate.
fn matched_section(s: &mut String, v: &Validation) {
    s.push_str(&format!("\n### Detectors at matched false-alarm rates (severity 1, deadline {} s)\n\nEvery detector's thresholds are scaled together (scales {}–{} of its calibrated ones); at each scale its realised false alarms per hour are measured on the {:.1} h of held-out nominal runs, and on each fault its detection rate within the deadline and its delays. At each matched rate every value is interpolated linearly in the realised rate between the two neighbouring scales (intervals end by end); a detector whose lowest threshold already alarms less often is shown at that lower rate. Detection: Wilson {:.0} % interval; median delay over the detected runs with its bootstrap interval ({} resamples); censored mean: misses count as the deadline. The classical union alarms when either classical monitor does, both scaled together, so it is matched on its total rate. A curve need not fall monotonically: a detector whose thresholds are so low that it stays in alarm raises fewer alarm events, not more, so its rate falls again at the low end of its curve, where it misses every fault; the match is therefore the crossing nearest the highest thresholds (`score::match_rate`). *Method note:* this rule was corrected after the first merge of the CSTR study on seeds 1–50 (the recorded and scored runs were not redone; only the merge was): the first version took the lowest thresholds whenever they already alarmed less often than the rate, a degenerate point on such a curve (the information-only twin at 1/h: realised 0.82/h, 2 % detection on catalyst decay). The replication on seeds 1001–1050 was merged with the corrected rule only.\n", v.deadline_s, fmt_opt(v.threshold_scales.first().copied(), 3), fmt_opt(v.threshold_scales.last().copied(), 3), v.nominal_test_hours, 100.0 * v.protocol.confidence, v.protocol.bootstrap_resamples));
    let names = [
        "twin",
        "information-only twin",
        "error CUSUM",
        "innovation CUSUM",
        "classical union",
    ];
    for &rate in &v.protocol.matched_rates_per_hour {
        let key = super::protocol::rate_key(rate);
        s.push_str(&format!("\n**At {key} false alarm(s) per hour**\n\n"));
        table_head(
            s,
            "| scenario | kind | detector | realised rate (/h) | detection [CI] | median delay (s) [CI] | censored mean delay (s) |",
            "|---|---|---|---:|---:|---:|---:|",
        );
        for r in &v.scenarios {
            let Some(at) = r.at_matched_far.get(&key) else {
                continue;
            };
            for (name, m) in names.iter().zip(at.as_array()) {
                let cells = m.as_ref().map_or(
                    "cannot run at this rate | | | |".to_string(),
                    |m: &AtMatchedRate| {
                        format!(
                            "{:.3} | {}{} | {}{} | {} |",
                            m.far_per_hour,
                            m.detection_rate.map_or("—".into(), pct),
                            ci(m.detection_ci, 0, 100.0).replace(']', " %]"),
                            fmt_opt(m.median_delay_s, 2),
                            ci(m.delay_ci, 2, 1.0),
                            fmt_opt(m.censored_mean_delay_s, 2)
                        )
                    },
                );
                s.push_str(&format!("| {} | {} | {name} | {cells}\n", r.name, r.kind));
            }
        }
    }
}

/// Writes (or replaces) this plant's section of `doc` between markers.
pub fn write_doc_section(doc: &Path, plant: &str, section: &str) -> std::io::Result<()> {
    let begin = format!("<!-- BEGIN {plant} -->");
    let end = format!("<!-- END {plant} -->");
    let mut text = std::fs::read_to_string(doc).unwrap_or_else(|_| HEADER.to_string());
    let block = format!("{begin}\n{section}\n{end}");
    // the text above the first section is this study's description: keep it current
    if let Some(first) = text.find("<!-- BEGIN ") {
        text.replace_range(..first, &format!("{HEADER}\n"));
    }
    match (text.find(&begin), text.find(&end)) {
        (Some(a), Some(b)) if b > a => text.replace_range(a..b + end.len(), &block),
        _ => {
            text.push('\n');
            text.push_str(&block);
            text.push('\n');
        }
    }
    std::fs::write(doc, text)
}

/// A JSON object one top-level field a line, each value compact.
fn compact_json(value: &impl serde::Serialize) -> String {
    let Ok(serde_json::Value::Object(map)) = serde_json::to_value(value) else {
        return String::new();
    };
    let lines: Vec<String> = map
        .iter()
        .map(|(k, v)| format!("  {}: {v}", serde_json::Value::String(k.clone())))
        .collect();
    format!("{{\n{}\n}}\n", lines.join(",\n"))
}

/// Where a study's figures go, relative to the document (`figures/cstr-seeds-1`): one folder
/// per plant and seed range, so that a replication does not overwrite the study's figures.
pub fn doc_figures_dir(v: &Validation) -> String {
    format!("figures/{}-seeds-{}", v.plant, v.seed_roles.test[0])
}

/// The label of a study's seed range in the document (`"seeds 1–50"`).
fn seeds_label(v: &Validation) -> String {
    format!("seeds {}–{}", v.seed_roles.test[0], v.seed_roles.test[1])
}

/// A study's sub-block of its plant's section: the marker carries its first seed (the order
/// of the sub-blocks) and its verdicts as JSON (the side-by-side table reads them back).
fn study_block(v: &Validation, section: &str) -> String {
    let verdicts: Vec<(&str, &str)> = v
        .verdicts
        .iter()
        .map(|r| (r.goal.as_str(), r.result.as_str()))
        .collect();
    let json = serde_json::to_string(&verdicts).unwrap_or_default();
    let mut body = String::new();
    for (i, line) in section.lines().enumerate() {
        if i == 0 && line.starts_with("## ") {
            body.push_str(&format!(
                "### Study on {}\n\nRan under protocol version {}.\n",
                seeds_label(v),
                v.protocol.version
            ));
            continue;
        }
        if line.starts_with("### ") {
            body.push('#');
        }
        if line.starts_with("![") {
            // the figures, in this study's folder ([`doc_figures_dir`])
            body.push_str(&line.replace("figures/", &format!("{}/", doc_figures_dir(v))));
        } else {
            body.push_str(line);
        }
        body.push('\n');
    }
    format!(
        "<!-- BEGIN {plant} study {first} -->\n<!-- verdicts {} -->\n{}<!-- END {plant} study {first} -->",
        json.replace("--", "\\u002d\\u002d"),
        body,
        plant = v.plant,
        first = v.seed_roles.test[0],
    )
}

/// `(goal, result)` per verdict.
type Verdicts = Vec<(String, String)>;

/// The studies' sub-blocks in a plant's section: `(first seed, verdicts, block)`.
fn study_blocks(text: &str, plant: &str) -> Vec<(u64, Verdicts, String)> {
    let open = format!("<!-- BEGIN {plant} study ");
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(a) = rest.find(&open) {
        let after = &rest[a + open.len()..];
        let Some(first) = after
            .split_whitespace()
            .next()
            .and_then(|x| x.parse::<u64>().ok())
        else {
            break;
        };
        let close = format!("<!-- END {plant} study {first} -->");
        let Some(b) = rest[a..].find(&close) else {
            break;
        };
        let block = &rest[a..a + b + close.len()];
        let verdicts = block
            .lines()
            .find_map(|l| l.strip_prefix("<!-- verdicts ")?.strip_suffix(" -->"))
            .and_then(|j| serde_json::from_str::<Verdicts>(j).ok())
            .unwrap_or_default();
        out.push((first, verdicts, block.to_string()));
        rest = &rest[a + b + close.len()..];
    }
    out
}

/// Writes (or replaces) this study's part of its plant's section of `doc` (its figures are
/// linked in [`doc_figures_dir`]; copy them there): the section holds
/// the protocol, quoted, then the verdicts of every study of the plant side by side (one
/// column per seed range, read back from the studies' blocks), then each study's block, in
/// the order of their first seeds. Blocks of other seed ranges are kept; a section of the
/// older layout (no study block) is replaced.
pub fn write_doc_study(doc: &Path, v: &Validation, section: &str) -> std::io::Result<()> {
    let begin = format!("<!-- BEGIN {} -->", v.plant);
    let end = format!("<!-- END {} -->", v.plant);
    let text = std::fs::read_to_string(doc).unwrap_or_default();
    let old = match (text.find(&begin), text.find(&end)) {
        (Some(a), Some(b)) if b > a => &text[a..b],
        _ => "",
    };
    let mut blocks = study_blocks(old, &v.plant);
    let mine = study_block(v, section);
    let verdicts: Verdicts = v
        .verdicts
        .iter()
        .map(|r| (r.goal.clone(), r.result.clone()))
        .collect();
    blocks.retain(|b| b.0 != v.seed_roles.test[0]);
    blocks.push((v.seed_roles.test[0], verdicts, mine));
    blocks.sort_by_key(|b| b.0);
    let mut s = format!("## {}\n\n", v.plant.to_uppercase());
    s.push_str(&format!("The protocol of this plant's latest study (version {}), as committed in `docs/validation-protocol.json` before it ran (the study reads it and refuses to run without it), one field a line; its `registered` field says what each version changed and when. Each study's block names the version it ran under; a block without that line ran under version 2, the version in force before blocks named theirs:\n\n```json\n", v.protocol.version));
    s.push_str(&compact_json(&v.protocol));
    s.push_str("```\n\n### Verdicts side by side\n\n");
    let labels: Vec<String> = blocks
        .iter()
        .map(|b| {
            b.2.lines()
                .find_map(|l| l.strip_prefix("### Study on "))
                .unwrap_or("?")
                .to_string()
        })
        .collect();
    let head = format!("| goal | {} |", labels.join(" | "));
    let align = format!("|---|{}", "---|".repeat(labels.len()));
    table_head(&mut s, &head, &align);
    // every goal of every study, in the order the studies first name them (a goal a
    // protocol version renamed keeps its row, "—" where a study did not have it)
    let mut goals: Vec<&str> = Vec::new();
    for (goal, _) in blocks.iter().flat_map(|b| &b.1) {
        if !goals.contains(&goal.as_str()) {
            goals.push(goal);
        }
    }
    for goal in goals {
        let cells: Vec<String> = blocks
            .iter()
            .map(|b| {
                b.1.iter()
                    .find(|(g, _)| g == goal)
                    .map_or("—".to_string(), |(_, r)| format!("**{r}**"))
            })
            .collect();
        s.push_str(&format!("| {goal} | {} |\n", cells.join(" | ")));
    }
    s.push('\n');
    for b in &blocks {
        s.push_str(&b.2);
        s.push_str("\n\n");
    }
    write_doc_section(doc, &v.plant, s.trim_end())
}

/// The table of every configuration.
fn config_table(s: &mut String, v: &Validation) {
    s.push_str("A configuration is \"not calibrated\" when its calibration runs hold fewer than 5 blocks of three windows: it then never alarms, and its zeros mean nothing. `per_run`: the baseline is learned on the first part of the monitored run itself (before the fault), thresholds from the fleet's calibration. Threshold factor: what the verification runs raised the Gumbel thresholds by.\n\n");
    table_head(s, "| features | bins | window | lag | baseline | false alarms / h | detection rate | median delay (s) | tuning detection | tuning delay (s) | tuning false alarms | threshold factor |", "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|");
    for r in &v.configs {
        let c = &r.config;
        let head = format!(
            "| {} | {} | {} | {} | {} |",
            c.features, c.bins, c.window, c.lag, c.baseline
        );
        if r.calibrated {
            s.push_str(&format!(
                "{head} {:.2} | {} | {} | {} | {} | {} | {:.2} |\n",
                r.far_per_hour,
                pct(r.detection_rate),
                fmt_opt(r.median_delay_s, 2),
                pct(r.tuning_detection_rate),
                fmt_opt(r.tuning_median_delay_s, 2),
                r.tuning_false_alarms,
                r.threshold_factor
            ));
        } else {
            s.push_str(&format!("{head} not calibrated | | | | | | |\n"));
        }
    }
    for (c, e) in &v.failed_configs {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | not trained: {} | | | | | | |\n",
            c.features,
            c.bins,
            c.window,
            c.lag,
            c.baseline,
            e.rsplit(": ").next().unwrap_or(e)
        ));
    }
}

/// The table of every measure.
fn measure_table(s: &mut String, v: &Validation) {
    s.push_str("\n### Every twin measure on its own (best configuration, severity 1, all faults pooled)\n\nEach measure's own firing (any channel, any of its tests), whatever the other measures do; the twin's alarm is the first of them. False alarms are counted on the held-out nominal runs.\n\n");
    table_head(
        s,
        "| measure | firing events / h (nominal) | detection rate | median delay (s) |",
        "|---|---:|---:|---:|",
    );
    for m in &v.measures {
        s.push_str(&format!(
            "| {} | {:.2} | {} | {} |\n",
            m.measure,
            m.far_per_hour,
            pct(m.detection_rate),
            fmt_opt(m.median_delay_s, 2)
        ));
    }
}

/// Copies the real-data section written by `cargo run --release --example real_data` (its
/// `out/real_data/real_data.md`) into `doc`, when it exists.
pub fn include_real_data(doc: &Path) -> std::io::Result<bool> {
    match std::fs::read_to_string("out/real_data/real_data.md") {
        Ok(md) => write_doc_section(doc, "real-data", md.trim_end()).map(|()| true),
        Err(_) => Ok(false),
    }
}

/// The top of `docs/VALIDATION.md`.
pub const HEADER: &str = "# Validation study: does the twin do what the paper says?

The paper is a hypothesis: entanglement falls before tracking degrades (eq. 6), performance
follows the metrics (eq. 5), and adapting on them helps. This page measures it on both
plants, against the classical monitors a control engineer would use today. It is written by
the commands named in each section (`validate --write-doc`), not by hand; each plant's
section (and its figures in `docs/figures/`) is replaced when its study is rerun.

How the study works (issue 13). Before any study runs, a protocol is committed
(`docs/validation-protocol.json`, quoted in each plant's section): the detection deadline
per plant, the false-alarm rates detectors are compared at (1 and 0.1 per hour), the
threshold scales of the operating characteristics, the seed roles, the intervals' level and
the goals. The study reads it and refuses to run without it. Every seed × scenario ×
severity is simulated once with the fixed MPC and recorded (optimizer inputs, actions,
tracking error, whitened Kalman innovations); every detector is then trained, calibrated and
scored on the recorded streams. Training, tuning, fault test and nominal test seeds are
disjoint ranges, checked before anything runs; the nominal test runs have seeds of their
own, so their noise is not the fault runs' before the onset. Every choice — the twin's
configuration, the information-only twin's, the adaptation policy, the learned diagnosis'
classes, thresholds and their verification margins — is made on training and tuning seeds;
the test seeds are scored once, after the choices are frozen. Thresholds, the twin's and
the classical monitors' alike, are calibrated to one false alarm per hour (a Gumbel law on
block maxima of the calibration runs, then the smallest common factor at which held-out
verification runs raise at most ⌊rate × their hours⌋ alarms). Then every detector's
thresholds are scaled over the protocol's grid, and at each scale its realised false
alarms per hour are measured on the held-out nominal test runs (at least one hour per test
seed) and, per fault, its detection rate within the deadline and its delay (a miss counts as
the deadline in the censored mean). Detectors are compared at matched realised rates,
interpolated on each curve: the twin (the configuration chosen on tuning seeds), the
information-only twin (the paper's and our measures on optimizer inputs and actions, no
innovation features), the error CUSUM, the innovation CUSUM bank, and their union (both
scaled together, matched on its total rate). Rates carry Wilson intervals, delays and RMSE
ratios bootstrap intervals (seeded, resampling runs so that paired comparisons stay paired);
a goal is met when its whole interval satisfies it, not met when none of it does, and not
distinguishable otherwise. Alarms closer than 100 cycles count as one. ψ and the tracking
error are compared (eq. 5) over the same sliding window, sampled every quarter window.

Adaptation (issue 14; protocol versions 2 to 5). Every fault run at severity 1 is flown
again in closed loop by each adapting controller on the same seed: the twin with the
paper's laws, each on its own metric's threshold crossing (`paper`) and all of them on any
alarm (`paper-any-alarm`); the twin's cause-routed policy (`cause-routed`); since version 3,
the same policy on the offset-free MPC (`cause-routed-observer`: the observer on from the
start, the diagnosed cause's remedy on top), and the cause-routed loops route on the
learned signature diagnosis (fitted on the tuning runs) once it has named the alarm's
cause; and the offset-free MPC, its disturbance observer always on and no twin (the
classical remedy). Since version 4 the cause-routed policy does not re-identify a model
parameter when the observer already runs at nominal (`cause-routed-observer`'s model
remedy is the observer it has). Since version 5 each paper policy's eq. 10 gain `γ` is
chosen on the tuning seeds between 0.5 (the default) and 0 (the law off): every candidate
flies the tuning faults and the nominal tuning runs, and the study keeps the one with the
lower tuning-fault ratio among those whose nominal RMSE stays within the no-harm bound of
the fixed MPC's, else the less harmful (`Plan::candidates`). Every twin policy and the fixed
MPC also fly one nominal run per test seed (the no-harm check). The policy the headline
rows read is chosen on the tuning seeds; the protocol's adaptation goals are about the
policy it names (`cause-routed` in version 2, `cause-routed-observer` since version 3),
whichever is chosen. Each version was registered after the previous one had been scored,
so each is scored on a fresh range only: version 2 on seeds 1–50 and 1001–1050, version 3
on 2001–2050, version 4 on 3001–3050, version 5 on 4001–4050. A ratio within 10⁻⁹ of 1 is
a tie, not a win (*method note:* this rule was added after the first merge of the CSTR
study on seeds 3001–3050, where
`cause-routed-observer` equalled the offset-free MPC on catalyst decay to 13 digits and was
read as beating it; the runs were not redone, only the merge).
RMSE ratios are ratios of means over the seeds where every controller ran, with paired
bootstrap intervals over seeds.
";

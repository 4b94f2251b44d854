//! The study's SVG figures.

use std::path::Path;

use super::results::{ByDetector, ConfigResult, Validation};
use super::train::{gap_s, identity, monitor, BoxError, Classical, TwinConfig};
use super::{Spec, SEVERITIES};
use crate::classical::{Cusum, InnovationCusum};
use crate::fit::Recording;
use crate::fit::{threshold_ratio, FittedTwin};
use crate::score::{match_rate, Alarms};
use crate::twin::Twin;

/// Keeps at most `max_points` points: the largest value of each chunk (peaks of a detector
/// statistic or of the error survive), the first time of each chunk.
fn decimate(time: &[f64], series: &mut [Vec<f64>], max_points: usize) -> Vec<f64> {
    let chunk = time.len().div_ceil(max_points.max(1)).max(1);
    for v in series.iter_mut() {
        *v = v
            .chunks(chunk)
            .map(|c| {
                c.iter()
                    .copied()
                    .filter(|x| x.is_finite())
                    .fold(f64::NAN, f64::max)
            })
            .collect();
    }
    time.chunks(chunk).map(|c| c[0]).collect()
}

/// Colour of reference lines (tube, threshold).
const GREY: [u8; 3] = [140, 140, 140];
/// Ratios above this are drawn at it (a twin far past its threshold would flatten the rest).
const RATIO_CLIP: f64 = 3.0;

/// Ratios clipped at [`RATIO_CLIP`]; NaN (nothing to draw) stays NaN.
fn clip(v: &[f64]) -> Vec<f64> {
    v.iter()
        .map(|&x| if x > RATIO_CLIP { RATIO_CLIP } else { x })
        .collect()
}

/// One recorded test run as a figure: tracking error against the tube, ψ per channel, and the
/// three detectors' statistics over their thresholds (an alarm where a curve crosses 1), with
/// the twin's alarms as markers.
pub(crate) fn run_figure(
    plan: &Spec,
    cfg: &TwinConfig,
    fitted: &FittedTwin,
    classical: &Classical,
    s: &Recording,
    path: &Path,
) -> Result<(), BoxError> {
    use crate::report::{Figure, Marker, Panel, Series};
    let n = s.len();
    let dt = plan.dt_s;
    let nch = fitted.channels.len();
    let mut psi = vec![vec![f64::NAN; n]; nch];
    let mut twin_ratio = vec![f64::NAN; n];
    let mut alarms = Vec::new();
    monitor(plan, cfg, fitted, s, |k, twin: &Twin| {
        for (c, m) in twin.report().metrics.iter().enumerate() {
            psi[c][k] = m.psi;
        }
        let r = twin
            .baseline()
            .map_or(f64::NAN, |base| threshold_ratio(twin.detectors(), base));
        // before its windows are full a detector does not alarm: its statistic means nothing
        if k + 1 >= cfg.window + cfg.lag {
            twin_ratio[k] = r;
        }
        alarms.extend(twin.report().detections.iter().map(|d| d.deviation.time_s));
    })?;
    let mut ec = Cusum::new(classical.error)?;
    let err_ratio: Vec<f64> = s
        .error
        .iter()
        .map(|&e| {
            ec.update(e);
            ec.statistic() / classical.error.threshold
        })
        .collect();
    let h = classical.innovation_threshold;
    let mut ic = InnovationCusum::new(s.n_innovations, 0.5, h, 0.5, h)?;
    let eye = identity(s.n_innovations);
    let inn_ratio: Vec<f64> = (0..n)
        .map(|k| {
            ic.update(s.innovations_at(k).unwrap_or(&[]), &eye);
            ic.statistic() / h
        })
        .collect();
    let time: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let mut series = vec![s.error.clone(), twin_ratio, err_ratio, inn_ratio];
    series.extend(psi);
    let t = decimate(&time, &mut series, 1500);
    let names: Vec<String> = plan.features[0]
        .channels
        .iter()
        .map(|c| c.0.clone())
        .collect();
    let mut psi_panel = Panel::new("ψ = I(S,A;S') per channel (windowed)", "bits");
    for (c, v) in series[4..].iter().enumerate() {
        let name = names
            .get(c)
            .cloned()
            .unwrap_or_else(|| format!("channel {c}"));
        psi_panel = psi_panel.series(Series::new(name, v.clone()));
    }
    let fig = Figure::new(t.clone())
        .time_label("time [s]")
        .panel(
            Panel::new(
                format!(
                    "{}: {} (severity {}), tracking error",
                    plan.plant, s.labels.scenario, s.labels.severity
                ),
                format!("|e| [{}]", plan.error_unit),
            )
            .series(Series::new("error", series[0].clone()))
            .series(Series::new("safety tube", vec![plan.tube; t.len()]).colour(GREY))
            .y_min(0.0),
        )
        .panel(psi_panel)
        .panel(
            Panel::new(
                format!("Detector statistic / its threshold (alarm at 1; clipped at {RATIO_CLIP})"),
                "ratio",
            )
            .series(Series::new(
                "twin (largest over its tests)",
                clip(&series[1]),
            ))
            .series(Series::new("error CUSUM", clip(&series[2])))
            .series(Series::new("innovation CUSUM", clip(&series[3])))
            .series(Series::new("threshold", vec![1.0; t.len()]).colour(GREY))
            .y_min(0.0),
        )
        .fault_time_s(s.labels.fault_onset_s)
        .markers(
            Alarms::from_times(&alarms, gap_s(plan))?
                .times()
                .into_iter()
                .map(Marker::detection),
        );
    fig.write_svg(path)?;
    Ok(())
}

/// The study's figures, into `dir`: the sensitivity sweep, detection by severity, and one
/// recorded test run of the first abrupt and the first gradual fault. Returns the file names.
pub(crate) fn summary_figures(v: &Validation, dir: &Path) -> Result<Vec<String>, BoxError> {
    use crate::report::{Figure, Panel, Series};
    let mut out = Vec::new();
    // sensitivity: bins × window, default features, lag and fleet baseline
    let windows = [128usize, 256, 512, 1024];
    let mut bins: Vec<u32> = v.configs.iter().map(|r| r.config.bins).collect();
    bins.sort_unstable();
    bins.dedup();
    let features = &v.best_config.features;
    let cell = |b: u32, w: usize, f: &dyn Fn(&ConfigResult) -> Option<f64>| {
        v.configs
            .iter()
            .find(|r| {
                r.config.bins == b
                    && r.config.window == w
                    && r.config.baseline == "fleet"
                    && &r.config.features == features
                    && r.calibrated
            })
            .and_then(f)
            .unwrap_or(f64::NAN)
    };
    let mut panels = [
        Panel::new(
            format!(
                "{}: detection rate, severity 1, all faults (by bins per feature)",
                v.plant
            ),
            "rate",
        )
        .y_min(0.0),
        Panel::new("Median detection delay", "s").y_min(0.0),
        Panel::new("False alarms per hour, held-out nominal runs", "1/h").y_min(0.0),
    ];
    for &b in &bins {
        let row = |f: &dyn Fn(&ConfigResult) -> Option<f64>| -> Vec<f64> {
            windows.iter().map(|&w| cell(b, w, f)).collect()
        };
        let series = [
            row(&|r| Some(r.detection_rate)),
            row(&|r| r.median_delay_s),
            row(&|r| Some(r.far_per_hour)),
        ];
        for (p, values) in panels.iter_mut().zip(series) {
            *p = p.clone().series(Series::new(format!("{b} bins"), values));
        }
    }
    let mut fig =
        Figure::new(windows.iter().map(|&w| w as f64).collect()).time_label("window [cycles]");
    for p in panels {
        fig = fig.panel(p);
    }
    let name = format!("{}-sensitivity.svg", v.plant);
    fig.write_svg(dir.join(&name))?;
    out.push(name);
    // detection rate by severity, per scenario
    let mut fig = Figure::new(SEVERITIES.iter().rev().copied().collect())
        .time_label("fault severity")
        .size(Figure::DEFAULT_WIDTH, 200);
    for r in &v.scenarios {
        let mut rows: Vec<(f64, ByDetector<f64>)> =
            r.details.by_severity.iter().map(|x| (x.0, x.1)).collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let get = |f: &dyn Fn(&ByDetector<f64>) -> f64| rows.iter().map(|x| f(&x.1)).collect();
        fig = fig.panel(
            Panel::new(format!("{}: detection rate ({})", r.name, r.kind), "rate")
                .series(Series::new("twin", get(&|d| d.twin)))
                .series(Series::new("error CUSUM", get(&|d| d.error_cusum)))
                .series(Series::new(
                    "innovation CUSUM",
                    get(&|d| d.innovation_cusum),
                ))
                .y_min(0.0),
        );
    }
    let name = format!("{}-severity.svg", v.plant);
    fig.write_svg(dir.join(&name))?;
    out.push(name);
    out.extend(delay_vs_far(v, dir)?);
    Ok(out)
}

/// Per fault, each detector's censored mean delay (misses at the deadline) against its
/// realised false alarms per hour, on a log grid of rates from 0.01 to 10 per hour: the value
/// at each rate is the matched one ([`match_rate`], as in the tables), missing where the
/// detector cannot run at that rate or already alarms less often at its lowest threshold.
fn delay_vs_far(v: &Validation, dir: &Path) -> Result<Vec<String>, BoxError> {
    use crate::report::{Figure, Panel, Series};
    const NAMES: [&str; 5] = [
        "twin",
        "information-only twin",
        "error CUSUM",
        "innovation CUSUM",
        "classical union",
    ];
    let grid: Vec<f64> = (0..=60).map(|k| -2.0 + f64::from(k) * 0.05).collect();
    let mut out = Vec::new();
    for r in &v.scenarios {
        let mut delay = Panel::new(
            format!(
                "{}: {} ({}), censored mean delay (misses at {} s) against false alarms",
                v.plant, r.name, r.kind, v.deadline_s
            ),
            "s",
        )
        .y_min(0.0);
        let mut rate = Panel::new("Detection rate within the deadline", "rate").y_min(0.0);
        for (name, (far, oc)) in NAMES.iter().zip(
            v.far_by_scale
                .as_array()
                .into_iter()
                .zip(r.operating_characteristics.as_array()),
        ) {
            let at = |f: &dyn Fn(&crate::score::AtMatchedRate) -> Option<f64>| -> Vec<f64> {
                grid.iter()
                    .map(|&lg| {
                        let target = 10f64.powf(lg);
                        match_rate(far, target)
                            .filter(|m| m.far_per_hour == target)
                            .and_then(|m| m.value(|i| oc.get(i).and_then(f)))
                            .unwrap_or(f64::NAN)
                    })
                    .collect()
            };
            delay = delay.series(Series::new(*name, at(&|p| p.censored_mean_delay_s)));
            rate = rate.series(Series::new(*name, at(&|p| p.detection_rate)));
        }
        let fig = Figure::new(grid.clone())
            .time_label("log10(false alarms per hour), held-out nominal runs")
            .panel(delay)
            .panel(rate);
        let name = format!("{}-delay-vs-far-{}.svg", v.plant, r.name);
        fig.write_svg(dir.join(&name))?;
        out.push(name);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_keeps_nan_as_nothing_to_draw() {
        let c = clip(&[f64::NAN, 0.5, 7.0]);
        assert!(c[0].is_nan());
        assert_eq!(&c[1..], &[0.5, RATIO_CLIP]);
    }
}

//! The study's own fitting and scoring, isolated behind small functions: bin edges, learning,
//! calibration with the verification factor ([`margin`]), replay, a twin's alarms on a
//! recording, first alarm after the onset ([`detection`]), alarm merging ([`merge`]), and the
//! classical monitors. These are the pieces `infotwin::fit` and `infotwin::score` are to
//! replace.

use std::error::Error;

use serde::{Deserialize, Serialize};

use super::{Recorded, Spec};
use crate::classical::{
    calibrate_gumbel, calibrate_threshold, Cusum, CusumConfig, InnovationCusum,
};
use crate::discretize::NonUniform;
use crate::fit::Recording;
use crate::metrics::Estimator;
use crate::twin::{
    Baseline, Calibrator, ChannelSpec, Detector, Direction, Twin, TwinChannel, TwinReport,
    N_METRICS,
};

pub(crate) type BoxError = Box<dyn Error + Send + Sync>;

/// Alarm times closer than this many cycles count as one alarm.
pub(crate) const MERGE_CYCLES: usize = 100;

/// A twin configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwinConfig {
    /// Feature set name.
    pub features: String,
    /// Bins per feature.
    pub bins: u32,
    /// Window, cycles.
    pub window: usize,
    /// Lag, cycles.
    pub lag: usize,
    /// `"fleet"` (learned on the learning runs) or `"per_run"` (learned on the first
    /// [`Spec::per_run_learn_s`] of the monitored run itself); thresholds from the fleet's
    /// calibration and verification runs in both cases.
    pub baseline: String,
}

/// The smallest factor `c ≥ 1` on a detector's thresholds at which the verification runs raise
/// at most `allowed` alarms, from each run's largest ratio of a statistic to its threshold
/// with no alarm raised (`maxima`) and `alarms(c, runs)`, the exact count over the `runs`
/// (indices) whose maximum reaches `c`. The alarm count does not increase with `c`, so the
/// candidates — 1 and just above each run's maximum — are searched by bisection, then the
/// interval between the last two by [`calibrate_threshold`] (to a relative `1e-3`).
pub(crate) fn margin(maxima: &[f64], allowed: u64, alarms: impl Fn(f64, &[usize]) -> u64) -> f64 {
    let mut c: Vec<f64> = vec![1.0];
    let mut m: Vec<f64> = maxima.iter().copied().filter(|x| x.is_finite()).collect();
    m.sort_by(f64::total_cmp);
    c.extend(m.iter().filter(|&&x| x >= 1.0).map(|x| x * (1.0 + 1e-9)));
    let reaching = |f: f64| -> Vec<usize> {
        (0..maxima.len())
            .filter(|&i| maxima[i] >= f || maxima[i].is_nan())
            .collect()
    };
    let mut lo = c
        .iter()
        .position(|&f| reaching(f).len() as u64 <= allowed)
        .unwrap_or(c.len() - 1);
    let mut hi = c.len() - 1;
    if alarms(c[lo], &reaching(c[lo])) <= allowed {
        return c[lo];
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if alarms(c[mid], &reaching(c[mid])) <= allowed {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    calibrate_threshold(|f| alarms(f, &reaching(f)), allowed, c[lo], c[hi]).unwrap_or(c[hi])
}

/// Merges alarm times (sorted) into events at least `gap_s` apart.
pub(crate) fn merge(times: &[f64], gap_s: f64) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for &t in times {
        if out.last().is_none_or(|&l| t - l > gap_s) {
            out.push(t);
        }
    }
    out
}

/// One detector's alarms on one recording.
#[derive(Clone, Debug, Default)]
pub(crate) struct Alarms {
    /// Merged alarm times, s.
    pub times: Vec<f64>,
    /// Cause of each merged twin alarm (empty for classical monitors).
    pub causes: Vec<String>,
    /// Metric that raised each merged twin alarm.
    pub metrics: Vec<String>,
    /// Windowed mean ψ and windowed tracking RMSE, per sample (twin only).
    pub psi_vs_error: Vec<(f64, f64)>,
    /// Twin time per cycle in the replay, µs (twin only).
    pub us_per_cycle: f64,
    /// Per twin measure: the times it started firing (any channel, any test), merged.
    pub by_measure: Vec<(String, Vec<f64>)>,
    /// The deviation signature of the first alarm at or after the fault (fault runs only).
    pub signature: Option<Vec<f64>>,
}

/// The delay of the first alarm at or after `onset_s` (`None`: none, or a nominal run).
pub(crate) fn detection(times: &[f64], onset_s: Option<f64>) -> Option<(usize, f64)> {
    let tf = onset_s?;
    times
        .iter()
        .position(|&t| t >= tf)
        .map(|i| (i, times[i] - tf))
}

fn spec_of(cfg: &TwinConfig, name: &str, s: usize, a: usize) -> ChannelSpec {
    ChannelSpec {
        name: name.to_string(),
        s_features: vec![s],
        a_features: vec![a],
        lag: cfg.lag,
        window: cfg.window,
        estimator: Estimator::MillerMadow,
    }
}

/// Builds the channels of `cfg` with quantile edges fitted on `edges_from`.
fn channels(
    spec: &Spec,
    cfg: &TwinConfig,
    edges_from: &Recording,
) -> Result<Vec<TwinChannel>, BoxError> {
    let f = spec
        .features
        .iter()
        .find(|f| f.name == cfg.features)
        .ok_or("unknown feature set")?;
    let mut out = Vec::new();
    for (name, s, a) in &f.channels {
        let sv = edges_from.input_series(*s);
        let av = edges_from.action_series(*a);
        let se = NonUniform::from_quantiles(&sv, cfg.bins)?.edges().to_vec();
        let ae = NonUniform::from_quantiles(&av, cfg.bins)?.edges().to_vec();
        out.push(TwinChannel::from_edges(
            spec_of(cfg, name, *s, *a),
            vec![se],
            vec![ae],
        )?);
    }
    Ok(out)
}

/// The channels a baseline was learned with (edges from the baseline itself).
pub(crate) fn channels_of(
    spec: &Spec,
    cfg: &TwinConfig,
    b: &Baseline,
) -> Result<Vec<TwinChannel>, BoxError> {
    let f = spec
        .features
        .iter()
        .find(|f| f.name == cfg.features)
        .ok_or("unknown feature set")?;
    let mut out = Vec::new();
    for ((name, s, a), c) in f.channels.iter().zip(&b.channels) {
        out.push(TwinChannel::from_edges(
            spec_of(cfg, name, *s, *a),
            c.s_edges.clone(),
            c.a_edges.clone(),
        )?);
    }
    Ok(out)
}

/// A monitoring twin of `cfg` with baseline `b` installed (for the adapting loops).
pub(crate) fn fitted_twin(spec: &Spec, cfg: &TwinConfig, b: &Baseline) -> Result<Twin, BoxError> {
    let mut t = Twin::new(channels_of(spec, cfg, b)?, spec.dt_s);
    t.set_baseline(b.clone())?;
    Ok(t)
}

fn push(twin: &mut Twin, r: &Recording, k: usize, dt: f64) -> Result<(), BoxError> {
    let (Some(i), Some(a)) = (r.inputs_at(k), r.actions_at(k)) else {
        return Err("cycle past the end of the recording".into());
    };
    twin.push(k as f64 * dt, i, a)?;
    Ok(())
}

/// Replays `s` through a twin built on `template` (its bin edges and thresholds): with a
/// fleet baseline, `template` itself from the first cycle; with a per-run baseline, one
/// learned on the run's own first [`Spec::per_run_learn_s`] seconds with `template`'s
/// thresholds. `each(k, twin)` is called after every monitored cycle `k`.
pub(crate) fn replay(
    spec: &Spec,
    cfg: &TwinConfig,
    template: &Baseline,
    s: &Recording,
    mut each: impl FnMut(usize, &Twin),
) -> Result<(), BoxError> {
    let mut twin = Twin::new(channels_of(spec, cfg, template)?, spec.dt_s);
    // the template may be the uncalibrated fleet baseline (statistics for the calibration)
    twin.allow_uncalibrated(true);
    let learn_until = if cfg.baseline == "per_run" {
        twin.start_learning();
        ((spec.per_run_learn_s / spec.dt_s).round() as usize).max(1)
    } else {
        twin.set_baseline(template.clone())?;
        0
    };
    for k in 0..s.len() {
        if k == learn_until && learn_until > 0 {
            let mut own = twin.finish_learning(0.5)?.clone();
            own.copy_thresholds_from(template)?;
            twin.set_baseline(own)?;
        }
        push(&mut twin, s, k, spec.dt_s)?;
        if k >= learn_until {
            each(k, &twin);
        }
    }
    Ok(())
}

/// The largest ratio of a detector statistic to its threshold over every channel, metric and
/// test this cycle (NaN when none has a positive threshold and a finite statistic).
pub(crate) fn threshold_ratio(detectors: &[Detector], thresholds: &Baseline) -> f64 {
    let mut r = f64::NAN;
    for (det, ch) in detectors.iter().zip(&thresholds.channels) {
        for (row, th) in det.statistics().iter().zip(&ch.thresholds) {
            for (v, t) in row.iter().zip(th) {
                if let Some(t) = t.filter(|t| *t > 0.0) {
                    if v.is_finite() {
                        r = r.max(v / t);
                    }
                }
            }
        }
    }
    r
}

fn count_alarms(
    spec: &Spec,
    cfg: &TwinConfig,
    b: &Baseline,
    s: &Recording,
) -> Result<usize, BoxError> {
    let gap = MERGE_CYCLES as f64 * spec.dt_s;
    let mut last = f64::NEG_INFINITY;
    let mut n = 0;
    replay(spec, cfg, b, s, |_, twin: &Twin| {
        for d in &twin.report().detections {
            if d.deviation.time_s - last > gap {
                n += 1;
                last = d.deviation.time_s;
            }
        }
    })?;
    Ok(n)
}

/// The training recordings.
pub(crate) struct Training {
    pub edges: Recorded,
    pub learn: Vec<Recorded>,
    pub calibrate: Vec<Recorded>,
    pub verify: Vec<Recorded>,
}

fn hours(streams: &[Recorded], dt: f64) -> f64 {
    streams
        .iter()
        .map(|s| s.recording.len() as f64 * dt)
        .sum::<f64>()
        / 3600.0
}

/// Hours of `streams` at period `dt`.
pub(crate) fn hours_of(streams: &[Recorded], dt: f64) -> f64 {
    hours(streams, dt)
}

fn allowed_alarms(train: &Training, dt: f64, far: f64) -> u64 {
    (far * hours(&train.verify, dt)).floor() as u64
}

/// Learns and calibrates a baseline for `cfg` on the training recordings; returns it with the
/// factor the verification stage raised its thresholds by (a Gumbel law per statistic on the
/// calibration runs, then the smallest common factor ≥ 1 at which the held-out verification
/// runs raise at most `floor(rate × their hours)` alarms).
pub(crate) fn train(
    spec: &Spec,
    cfg: &TwinConfig,
    train: &Training,
    far: f64,
) -> Result<(Baseline, f64), BoxError> {
    let dt = spec.dt_s;
    let mut twin = Twin::new(channels(spec, cfg, &train.edges.recording)?, dt);
    let learn = if cfg.baseline == "per_run" {
        &train.learn[..1.min(train.learn.len())]
    } else {
        &train.learn[..]
    };
    twin.start_learning();
    for s in learn {
        for k in 0..s.recording.len() {
            push(&mut twin, &s.recording, k, dt)?;
        }
        twin.end_run();
    }
    let bare = twin.finish_learning(0.5)?.clone();
    let mut cal = Calibrator::new(bare.channels.len(), 3 * cfg.window);
    for s in &train.calibrate {
        replay(spec, cfg, &bare, &s.recording, |_, t: &Twin| {
            cal.record(t.detectors())
        })?;
        cal.end_run();
    }
    let mut template = bare.clone();
    cal.apply(&mut template, far, dt);
    let mut maxima = Vec::with_capacity(train.verify.len());
    for s in &train.verify {
        let mut m = f64::NEG_INFINITY;
        replay(spec, cfg, &bare, &s.recording, |_, t: &Twin| {
            m = m.max(threshold_ratio(t.detectors(), &template));
        })?;
        maxima.push(m);
    }
    let alarms = |c: f64, runs: &[usize]| -> u64 {
        let mut b = template.clone();
        if b.scale_thresholds(c).is_err() {
            return u64::MAX;
        }
        runs.iter()
            .map(|&i| {
                count_alarms(spec, cfg, &b, &train.verify[i].recording)
                    .map_or(u64::MAX, |n| n as u64)
            })
            .fold(0u64, u64::saturating_add)
    };
    let factor = margin(&maxima, allowed_alarms(train, dt, far), alarms);
    template.scale_thresholds(factor)?;
    Ok((template, factor))
}

/// Runs a trained twin over a recording.
pub(crate) fn twin_alarms(
    spec: &Spec,
    cfg: &TwinConfig,
    b: &Baseline,
    s: &Recording,
) -> Result<Alarms, BoxError> {
    let dt = spec.dt_s;
    let gap = MERGE_CYCLES as f64 * dt;
    let mut raw = Vec::new();
    let mut firing: Vec<(String, Vec<f64>, f64)> = Vec::new();
    let w = cfg.window;
    let step = (w / 4).max(1);
    let mut cum = Vec::with_capacity(s.len() + 1);
    cum.push(0.0);
    for e in &s.error {
        let last = *cum.last().unwrap_or(&0.0);
        cum.push(last + if e.is_finite() { e * e } else { 0.0 });
    }
    let mut pairs = Vec::new();
    let clock = std::time::Instant::now();
    let mut monitored = 0usize;
    let tf = s.labels.fault_onset_s.unwrap_or(f64::INFINITY);
    let dims = b.channels.len() * N_METRICS * 2;
    let mut signature: Option<(usize, Vec<f64>)> = None;
    replay(spec, cfg, b, s, |k, twin: &Twin| {
        monitored += 1;
        let r: &TwinReport = twin.report();
        let t = k as f64 * dt;
        if signature.is_none() && t >= tf && !r.detections.is_empty() {
            signature = Some((k, vec![0.0; dims]));
        }
        if let Some((k0, sig)) = &mut signature {
            if k < *k0 + MERGE_CYCLES {
                for (c, det) in twin.detectors().iter().enumerate() {
                    for dev in det.active() {
                        let i = (c * N_METRICS + dev.metric.index()) * 2
                            + usize::from(dev.direction == Direction::Down);
                        if let Some(x) = sig.get_mut(i) {
                            *x += 1.0 / MERGE_CYCLES as f64;
                        }
                    }
                }
            }
        }
        for d in &r.detections {
            raw.push((
                d.deviation.time_s,
                d.cause.name().to_string(),
                d.deviation.metric.name().to_string(),
            ));
        }
        let psi = r.metrics.iter().map(|m| m.psi).sum::<f64>() / r.metrics.len().max(1) as f64;
        if k + 1 >= w + cfg.lag && (k + 1) % step == 0 {
            pairs.push((psi, ((cum[k + 1] - cum[k + 1 - w]) / w as f64).sqrt()));
        }
        for det in twin.detectors() {
            for dev in det.active() {
                let name = dev.metric.name();
                let slot = match firing.iter().position(|m| m.0 == name) {
                    Some(i) => i,
                    None => {
                        firing.push((name.to_string(), Vec::new(), f64::NEG_INFINITY));
                        firing.len() - 1
                    }
                };
                let f = &mut firing[slot];
                if t - f.2 > gap {
                    f.1.push(t);
                }
                f.2 = t;
            }
        }
    })?;
    let us_per_cycle = clock.elapsed().as_secs_f64() * 1e6 / monitored.max(1) as f64;
    let mut a = Alarms {
        psi_vs_error: pairs,
        us_per_cycle,
        by_measure: firing.into_iter().map(|(m, t, _)| (m, t)).collect(),
        signature: signature.map(|x| x.1),
        ..Alarms::default()
    };
    for (t, c, m) in raw {
        if a.times.last().is_none_or(|&l| t - l > gap) {
            a.times.push(t);
            a.causes.push(c);
            a.metrics.push(m);
        }
    }
    Ok(a)
}

/// The classical monitors, calibrated on the training recordings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Classical {
    pub error: CusumConfig,
    /// Factor the verification stage raised the Gumbel threshold by.
    pub error_margin: f64,
    pub innovation_threshold: f64,
    pub innovation_margin: f64,
}

/// Merged alarm times of the error CUSUM on `s`.
pub(crate) fn error_alarms(c: &CusumConfig, s: &Recording, dt: f64) -> Result<Vec<f64>, BoxError> {
    let mut m = Cusum::new(*c)?;
    let t: Vec<f64> = s
        .error
        .iter()
        .enumerate()
        .filter(|(_, &e)| m.update(e))
        .map(|(k, _)| k as f64 * dt)
        .collect();
    Ok(merge(&t, MERGE_CYCLES as f64 * dt))
}

/// Merged alarm times of the innovation CUSUM bank at threshold `h` on `s`.
pub(crate) fn innovation_alarms(h: f64, s: &Recording, dt: f64) -> Result<Vec<f64>, BoxError> {
    let nw = s.n_innovations;
    let mut m = InnovationCusum::new(nw, 0.5, h, 0.5, h)?;
    let eye = identity(nw);
    let t: Vec<f64> = (0..s.len())
        .filter(|&k| m.update(s.innovations_at(k).unwrap_or(&[]), &eye))
        .map(|k| k as f64 * dt)
        .collect();
    Ok(merge(&t, MERGE_CYCLES as f64 * dt))
}

pub(crate) fn identity(n: usize) -> Vec<f64> {
    (0..n * n)
        .map(|i| if i % (n + 1) == 0 { 1.0 } else { 0.0 })
        .collect()
}

/// The classical monitors' thresholds, calibrated like the twin's.
pub(crate) fn calibrate_classical(
    train: &Training,
    dt: f64,
    far: f64,
    block: usize,
) -> Result<Classical, BoxError> {
    let nominal: Vec<f64> = train
        .learn
        .iter()
        .flat_map(|s| s.recording.error.iter().copied())
        .collect();
    let mut error = CusumConfig::fit(&nominal, 0.5)?;
    let mut paths = Vec::new();
    for s in &train.calibrate {
        let mut m = Cusum::new(error)?;
        paths.push(
            s.recording
                .error
                .iter()
                .map(|&e| {
                    m.update(e);
                    m.statistic()
                })
                .collect::<Vec<f64>>(),
        );
    }
    let allowed = allowed_alarms(train, dt, far);
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let mut maxima = Vec::new();
    for s in &train.verify {
        let mut m = Cusum::new(error)?;
        maxima.push(s.recording.error.iter().fold(f64::NEG_INFINITY, |a, &e| {
            m.update(e);
            a.max(m.statistic() / gumbel)
        }));
    }
    let count = |c: f64, runs: &[usize]| -> u64 {
        let cfg = CusumConfig {
            threshold: c * gumbel,
            ..error
        };
        runs.iter()
            .map(|&i| {
                error_alarms(&cfg, &train.verify[i].recording, dt)
                    .map_or(u64::MAX, |t| t.len() as u64)
            })
            .fold(0u64, u64::saturating_add)
    };
    let error_margin = margin(&maxima, allowed, count);
    error.threshold = error_margin * gumbel;
    let innovation_path = |s: &Recording, scale: f64| -> Result<Vec<f64>, BoxError> {
        let mut m = InnovationCusum::new(s.n_innovations, 0.5, f64::INFINITY, 0.5, f64::INFINITY)?;
        let eye = identity(s.n_innovations);
        Ok((0..s.len())
            .map(|k| {
                m.update(s.innovations_at(k).unwrap_or(&[]), &eye);
                m.statistic() / scale
            })
            .collect())
    };
    let paths: Vec<Vec<f64>> = train
        .calibrate
        .iter()
        .map(|s| innovation_path(&s.recording, 1.0))
        .collect::<Result<_, _>>()?;
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let maxima: Vec<f64> = train
        .verify
        .iter()
        .map(|s| {
            innovation_path(&s.recording, gumbel)
                .map(|p| p.into_iter().fold(f64::NEG_INFINITY, f64::max))
        })
        .collect::<Result<_, _>>()?;
    let count = |c: f64, runs: &[usize]| -> u64 {
        runs.iter()
            .map(|&i| {
                innovation_alarms(c * gumbel, &train.verify[i].recording, dt)
                    .map_or(u64::MAX, |t| t.len() as u64)
            })
            .fold(0u64, u64::saturating_add)
    };
    let innovation_margin = margin(&maxima, allowed, count);
    Ok(Classical {
        error,
        error_margin,
        innovation_threshold: innovation_margin * gumbel,
        innovation_margin,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A detector whose run `i` alarms `floor(max / c)` times when `max ≥ c`.
    fn count(maxima: &[f64]) -> impl Fn(f64, &[usize]) -> u64 + '_ {
        move |c, runs| {
            runs.iter()
                .map(|&i| {
                    if maxima[i] >= c {
                        (maxima[i] / c) as u64
                    } else {
                        0
                    }
                })
                .sum()
        }
    }

    #[test]
    fn margin_is_the_smallest_factor_within_the_allowed_alarms() {
        let maxima = [0.5, 0.9, 1.2, 1.5, 3.5, f64::NEG_INFINITY];
        assert_eq!(margin(&[0.5, 0.9], 0, count(&[0.5, 0.9])), 1.0);
        let c = margin(&maxima, 0, count(&maxima));
        assert!(c > 3.5 && c < 3.5 * (1.0 + 1e-6), "{c}");
        let c = margin(&maxima, 1, count(&maxima));
        assert!(count(&maxima)(c, &[0, 1, 2, 3, 4]) <= 1);
        assert!((c - 1.75).abs() < 0.01, "{c}");
        assert_eq!(margin(&maxima, 100, count(&maxima)), 1.0);
    }

    #[test]
    fn merge_keeps_events_more_than_the_gap_apart() {
        assert_eq!(merge(&[0.0, 0.5, 1.0, 2.5, 2.6], 1.0), vec![0.0, 2.5]);
        assert_eq!(detection(&[1.0, 5.0], Some(2.0)), Some((1, 3.0)));
        assert_eq!(detection(&[1.0], None), None);
    }
}

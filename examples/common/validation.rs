//! The Monte-Carlo validation study, shared by the examples (included with `#[path]`): record
//! closed loops once, then score every detector configuration on the recorded streams.
//!
//! What is plant-specific comes in through [`Plan`]: how to run one recorded loop, how to run
//! one adapting loop, and which optimizer inputs make the twin's channels. Everything else —
//! seeds, calibration to one false-alarm rate, the classical monitors, the statistics, the
//! JSON and the markdown — is here, so the two plants are scored the same way.

use std::error::Error;
use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};
use infotwin::batch::{run_item, BatchSummary, FailurePolicy, Outcomes};
use infotwin::classical::{
    calibrate_gumbel, calibrate_threshold, Cusum, CusumConfig, InnovationCusum,
};
use infotwin::discretize::NonUniform;
use infotwin::metrics::Estimator;
use infotwin::twin::{
    Baseline, Calibrator, ChannelSpec, Detector, Direction, Twin, TwinChannel, TwinReport,
    N_METRICS,
};
use rayon::prelude::*;
use serde::Serialize;

/// One recorded closed loop.
#[derive(Clone, Debug, Default)]
pub struct Stream {
    /// Scenario name.
    pub scenario: String,
    /// Severity of the fault (1, ½, ¼; 0 for nominal).
    pub severity: f64,
    /// Fault onset, s.
    pub fault_time_s: Option<f64>,
    /// Values per cycle in `inputs`.
    pub ni: usize,
    /// Values per cycle in `actions`.
    pub na: usize,
    /// Values per cycle in `whitened` (the whitened innovation; NIS is its squared norm).
    pub nw: usize,
    /// The controller's optimizer inputs, cycle after cycle.
    pub inputs: Vec<f64>,
    /// The actions.
    pub actions: Vec<f64>,
    /// The tracking error magnitude.
    pub error: Vec<f64>,
    /// The whitened Kalman innovation (NaN when the filter rejected the measurement).
    pub whitened: Vec<f64>,
    /// Whether the loop diverged.
    pub diverged: bool,
    /// Tracking RMSE from the fault on.
    pub rmse_after_fault: Option<f64>,
    /// Largest tracking error.
    pub max_error: f64,
    /// Mean controller time per cycle, µs.
    pub mpc_us: f64,
}

impl Stream {
    /// Cycles recorded.
    pub fn len(&self) -> usize {
        self.error.len()
    }
}

/// Which adapting loop to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Adapt {
    /// The twin with the paper's laws.
    Paper,
    /// The twin with the example's own policy (re-identification).
    Reident,
    /// The twin times the classical remedy: the disturbance observer is switched on at the
    /// twin's first alarm (off until then).
    Gated,
    /// No twin; offset-free MPC (disturbance observer).
    Classical,
}

/// A feature set of the twin's channels: `(name, S feature, A feature)` per channel, indices
/// into the optimizer inputs and the action.
#[derive(Clone, Debug)]
pub struct Features {
    /// Name in the report.
    pub name: &'static str,
    /// Channels.
    pub channels: Vec<(&'static str, usize, usize)>,
}

/// Runs one recorded loop: `(scenario, severity, seed)`.
pub type RecordFn = Box<dyn Fn(&str, f64, u64) -> Result<Stream, String> + Sync>;

/// What an adapting loop reports.
#[derive(Clone, Debug, Default)]
pub struct AdaptOutcome {
    /// Tracking RMSE from the fault on.
    pub rmse_after_fault: Option<f64>,
    /// Largest tracking error.
    pub max_error: f64,
    /// Whether the loop diverged.
    pub diverged: bool,
    /// The tracking error magnitude, cycle after cycle (for the safety-tube count).
    pub error: Vec<f64>,
}

/// Runs one adapting loop: `(scenario, seed, how, baseline, twin configuration)`.
pub type AdaptFn =
    Box<dyn Fn(&str, u64, Adapt, &Baseline, &TwinConfig) -> Result<AdaptOutcome, String> + Sync>;

/// What an example provides.
pub struct Plan {
    /// `"uav"` or `"cstr"`.
    pub plant: &'static str,
    /// Control period, s.
    pub dt_s: f64,
    /// Fault scenarios: `(name, kind, expected cause)`.
    pub faults: Vec<(&'static str, &'static str, &'static str)>,
    /// Feature sets; the first is the default.
    pub features: Vec<Features>,
    /// Default lag and window, cycles.
    pub lag: usize,
    /// See `lag`.
    pub window: usize,
    /// Lags tried.
    pub lags: Vec<usize>,
    /// A per-run baseline is learned on the first this many seconds of each run (before any
    /// fault onset), then the run is monitored from there on.
    pub per_run_learn_s: f64,
    /// The safety tube: a tracking error above this is a state-constraint violation
    /// (actions are clamped, so input constraints hold by construction).
    pub tube: f64,
    /// Unit of the tracking error (`"m"`, `"K"`).
    pub error_unit: &'static str,
    /// Runs one monitor-free loop and records it: `(scenario, severity, seed)`.
    pub record: RecordFn,
    /// Runs one adapting loop at severity 1 and returns `(rmse after fault, max error,
    /// diverged)`; the twin gets the baseline given.
    pub adapt: AdaptFn,
}

/// A twin configuration.
#[derive(Clone, Debug, Serialize)]
pub struct TwinConfig {
    /// Feature set name.
    pub features: String,
    /// Bins per feature.
    pub bins: u32,
    /// Window, cycles.
    pub window: usize,
    /// Lag, cycles.
    pub lag: usize,
    /// `"fleet"` (learned on the ten learning runs) or `"per_run"` (learned on the first
    /// [`Plan::per_run_learn_s`] of the monitored run itself); thresholds from the fleet's
    /// calibration and verification runs in both cases.
    pub baseline: String,
}

/// Settings of the study.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Test seeds per scenario and severity.
    pub seeds: u64,
    /// First test seed.
    pub seed_start: u64,
    /// Output directory.
    pub out: std::path::PathBuf,
    /// Target false alarms per hour.
    pub far_per_hour: f64,
    /// A smoke run of the machinery (for tests): 3 learning, 3 calibration and 3
    /// verification runs, 1 tuning seed, 2 configurations.
    pub quick: bool,
    /// When the study fails as a whole: a closed loop that fails (an error, a non-finite
    /// estimate, a panic) is listed and left out of every figure; the study stops only when
    /// more than this share of the recorded (or of the adapting) loops failed.
    pub failure: FailurePolicy,
}

impl Settings {
    /// The test seeds `seed_start..seed_start + seeds` and the nominal test seeds
    /// `seed_start..seed_start + NOMINAL_TEST_FACTOR * seeds` must be at least one and fit in
    /// a `u64`.
    ///
    /// # Errors
    /// A message naming `--seeds` or `--seed-start`.
    pub fn check(&self) -> Result<(), String> {
        if self.seeds == 0 {
            return Err("--seeds must be at least 1 (the study needs test seeds)".into());
        }
        let last = self
            .seeds
            .checked_mul(NOMINAL_TEST_FACTOR)
            .and_then(|n| self.seed_start.checked_add(n));
        if last.is_none() {
            return Err(format!(
                "--seed-start {} with --seeds {}: the nominal test seeds (seed-start + {} × seeds) overflow a 64-bit seed",
                self.seed_start, self.seeds, NOMINAL_TEST_FACTOR
            ));
        }
        Ok(())
    }
}

/// Alarm times closer than this many cycles count as one alarm.
const MERGE_CYCLES: usize = 100;
/// Seeds of the training runs (edges, learning, calibration) and of the tuning runs.
const EDGE_SEED: u64 = 50_000;
const LEARN_SEEDS: std::ops::Range<u64> = 50_001..50_011;
/// Runs the Gumbel law of every threshold is fitted on.
const CALIBRATION_SEEDS: std::ops::Range<u64> = 50_011..50_031;
/// Runs held out of the Gumbel fit: a threshold is raised until these raise at most
/// `floor(target rate × their hours)` alarms.
const VERIFICATION_SEEDS: std::ops::Range<u64> = 50_031..50_151;
/// Fault tuning runs (per fault) and nominal tuning runs.
const TUNING_SEEDS: std::ops::Range<u64> = 60_000..60_005;
const NOMINAL_TUNING_SEEDS: std::ops::Range<u64> = 60_000..60_020;
/// Held-out nominal test runs per fault test seed (more nominal hours to measure a rate of
/// one alarm per hour).
pub const NOMINAL_TEST_FACTOR: u64 = 4;
/// The smallest factor `c ≥ 1` on a detector's thresholds at which the verification runs raise
/// at most `allowed` alarms, from each run's largest ratio of a statistic to its threshold
/// with no alarm raised (`maxima`; an alarm changes nothing before it, so a run whose
/// maximum is below `c` raises none) and `alarms(c, runs)`, the exact count over the `runs`
/// (indices) whose maximum reaches `c`. The alarm count does not increase with `c`, so the
/// candidates — 1 and just above each run's maximum — are searched by bisection, then the
/// interval between the last two by [`calibrate_threshold`] (to a relative `1e-3`).
fn margin(maxima: &[f64], allowed: u64, alarms: impl Fn(f64, &[usize]) -> u64) -> f64 {
    let mut c: Vec<f64> = vec![1.0];
    let mut m: Vec<f64> = maxima.iter().copied().filter(|x| x.is_finite()).collect();
    m.sort_by(f64::total_cmp);
    c.extend(m.iter().filter(|&&x| x >= 1.0).map(|x| x * (1.0 + 1e-9)));
    let reaching = |f: f64| -> Vec<usize> {
        (0..maxima.len())
            .filter(|&i| maxima[i] >= f || maxima[i].is_nan())
            .collect()
    };
    // below `lo` more runs than allowed alarm; at the last candidate none does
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
    // between two candidates the runs that can alarm are the same; refine to 1e-3
    calibrate_threshold(|f| alarms(f, &reaching(f)), allowed, c[lo], c[hi]).unwrap_or(c[hi])
}
/// Severities of the study.
pub const SEVERITIES: [f64; 3] = [1.0, 0.5, 0.25];

/// Merges alarm times (sorted) into events at least `gap_s` apart.
fn merge(times: &[f64], gap_s: f64) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for &t in times {
        if out.last().is_none_or(|&l| t - l > gap_s) {
            out.push(t);
        }
    }
    out
}

/// One detector's alarms on one stream.
#[derive(Clone, Debug, Default)]
struct Alarms {
    /// Merged alarm times, s.
    times: Vec<f64>,
    /// Cause of each merged twin alarm (empty for classical monitors).
    causes: Vec<String>,
    /// Metric that raised each merged twin alarm.
    metrics: Vec<String>,
    /// Windowed mean ψ and windowed tracking RMSE, per non-overlapping window (twin only).
    psi_vs_error: Vec<(f64, f64)>,
    /// Twin time per cycle in the replay, µs (twin only).
    us_per_cycle: f64,
    /// Per twin measure: the times it started firing (any channel, any test), merged.
    by_measure: Vec<(String, Vec<f64>)>,
    /// The deviation signature of the first alarm at or after the fault (fault runs only):
    /// per channel, metric and direction, the share of the [`MERGE_CYCLES`] cycles from
    /// the alarm on in which that deviation was active.
    signature: Option<Vec<f64>>,
}

impl Alarms {
    fn first_after(&self, t0: f64) -> Option<(usize, f64)> {
        self.times
            .iter()
            .position(|&t| t >= t0)
            .map(|i| (i, self.times[i]))
    }
}

/// The spec of one channel of `cfg`.
fn spec(cfg: &TwinConfig, name: &str, s: usize, a: usize) -> ChannelSpec {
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
    plan: &Plan,
    cfg: &TwinConfig,
    edges_from: &Stream,
) -> Result<Vec<TwinChannel>, Box<dyn Error + Send + Sync>> {
    let f = plan
        .features
        .iter()
        .find(|f| f.name == cfg.features)
        .ok_or("unknown feature set")?;
    let mut out = Vec::new();
    for &(name, s, a) in &f.channels {
        let sv: Vec<f64> = (0..edges_from.len())
            .map(|k| edges_from.inputs[k * edges_from.ni + s])
            .collect();
        let av: Vec<f64> = (0..edges_from.len())
            .map(|k| edges_from.actions[k * edges_from.na + a])
            .collect();
        let se = NonUniform::from_quantiles(&sv, cfg.bins)?.edges().to_vec();
        let ae = NonUniform::from_quantiles(&av, cfg.bins)?.edges().to_vec();
        let spec = spec(cfg, name, s, a);
        out.push(TwinChannel::from_edges(spec, vec![se], vec![ae])?);
    }
    Ok(out)
}

fn feed(
    twin: &mut Twin,
    s: &Stream,
    dt: f64,
    mut each: impl FnMut(usize, &infotwin::twin::TwinReport),
) -> Result<(), Box<dyn Error + Send + Sync>> {
    for k in 0..s.len() {
        let r = twin.push(
            k as f64 * dt,
            &s.inputs[k * s.ni..(k + 1) * s.ni],
            &s.actions[k * s.na..(k + 1) * s.na],
        )?;
        each(k, r);
    }
    Ok(())
}

/// Replays `s` through a twin built on `template` (its bin edges and thresholds): with a
/// fleet baseline, `template` itself from the first cycle; with a per-run baseline, one
/// learned on the run's own first [`Plan::per_run_learn_s`] seconds (its windows are not
/// restarted) with `template`'s thresholds. `each(k, twin)` is called after every monitored
/// cycle `k`; a run too short to learn from is not monitored.
fn replay(
    plan: &Plan,
    cfg: &TwinConfig,
    template: &Baseline,
    s: &Stream,
    mut each: impl FnMut(usize, &Twin),
) -> Result<(), Box<dyn Error + Send + Sync>> {
    let mut twin = Twin::new(channels_of(plan, cfg, template)?, plan.dt_s);
    // the template may be the uncalibrated fleet baseline (statistics for the calibration)
    twin.allow_uncalibrated(true);
    let learn_until = if cfg.baseline == "per_run" {
        twin.start_learning();
        ((plan.per_run_learn_s / plan.dt_s).round() as usize).max(1)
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
        twin.push(
            k as f64 * plan.dt_s,
            &s.inputs[k * s.ni..(k + 1) * s.ni],
            &s.actions[k * s.na..(k + 1) * s.na],
        )?;
        if k >= learn_until {
            each(k, &twin);
        }
    }
    Ok(())
}

/// The largest ratio of a detector statistic to its threshold in `thresholds` over every
/// channel, metric and test this cycle (NaN when no test has a positive threshold and a
/// finite statistic).
fn threshold_ratio(detectors: &[Detector], thresholds: &Baseline) -> f64 {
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

/// Merged twin alarms of `b` on `s`.
fn count_alarms(
    plan: &Plan,
    cfg: &TwinConfig,
    b: &Baseline,
    s: &Stream,
) -> Result<usize, Box<dyn Error + Send + Sync>> {
    let gap = MERGE_CYCLES as f64 * plan.dt_s;
    let mut last = f64::NEG_INFINITY;
    let mut n = 0;
    replay(plan, cfg, b, s, |_, twin: &Twin| {
        for d in &twin.report().detections {
            if d.deviation.time_s - last > gap {
                n += 1;
                last = d.deviation.time_s;
            }
        }
    })?;
    Ok(n)
}

/// Hours of the streams.
fn hours(streams: &[Stream], dt: f64) -> f64 {
    streams.iter().map(|s| s.len() as f64 * dt).sum::<f64>() / 3600.0
}

/// Alarms allowed on the verification runs at `far` per hour.
fn allowed_alarms(train: &Training, dt: f64, far: f64) -> u64 {
    (far * hours(&train.verify, dt)).floor() as u64
}

/// Learns and calibrates a baseline for `cfg` on the training streams; returns it with the
/// factor the verification stage raised its thresholds by.
///
/// Thresholds come in two stages. First a Gumbel law per statistic, fitted to its maxima over
/// blocks of three windows of the calibration runs (Bonferroni over statistics and
/// channels; [`Calibrator`]). The calibration runs alone do not hold the rate out of sample
/// (every block maximum is below the threshold by construction, and run-to-run variation is
/// under-represented), so second, all thresholds are multiplied by the smallest common factor
/// `≥ 1` at which the verification runs — held out of the fit — raise at most
/// `floor(rate × their hours)` alarms.
fn train(
    plan: &Plan,
    cfg: &TwinConfig,
    train: &Training,
    far: f64,
) -> Result<(Baseline, f64), Box<dyn Error + Send + Sync>> {
    let mut twin = Twin::new(channels(plan, cfg, &train.edges)?, plan.dt_s);
    // a per-run baseline needs the fleet only for its thresholds: the template's statistics
    // (learned on one run) are replaced in every monitored run
    let learn = if cfg.baseline == "per_run" {
        &train.learn[..1]
    } else {
        &train.learn[..]
    };
    twin.start_learning();
    for s in learn {
        feed(&mut twin, s, plan.dt_s, |_, _| {})?;
        twin.end_run();
    }
    let bare = twin.finish_learning(0.5)?.clone();
    let mut cal = Calibrator::new(bare.channels.len(), 3 * cfg.window);
    for s in &train.calibrate {
        replay(plan, cfg, &bare, s, |_, t: &Twin| cal.record(t.detectors()))?;
        cal.end_run();
    }
    let mut template = bare.clone();
    cal.apply(&mut template, far, plan.dt_s);
    // each verification run's largest statistic-to-threshold ratio, replayed without
    // thresholds (so without alarms)
    let mut maxima = Vec::with_capacity(train.verify.len());
    for s in &train.verify {
        let mut m = f64::NEG_INFINITY;
        replay(plan, cfg, &bare, s, |_, t: &Twin| {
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
            .map(|&i| count_alarms(plan, cfg, &b, &train.verify[i]).map_or(u64::MAX, |n| n as u64))
            .fold(0u64, u64::saturating_add)
    };
    let factor = margin(&maxima, allowed_alarms(train, plan.dt_s, far), alarms);
    template.scale_thresholds(factor)?;
    Ok((template, factor))
}

/// Runs a trained twin over a stream.
fn twin_alarms(
    plan: &Plan,
    cfg: &TwinConfig,
    b: &Baseline,
    s: &Stream,
) -> Result<Alarms, Box<dyn Error + Send + Sync>> {
    let dt = plan.dt_s;
    let gap = MERGE_CYCLES as f64 * dt;
    let mut raw = Vec::new();
    // (measure, event start times, last cycle it fired)
    let mut firing: Vec<(String, Vec<f64>, f64)> = Vec::new();
    // ψ (mean over channels, each over its own window) against the RMS tracking error over the
    // same window, sampled every quarter window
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
    let tf = s.fault_time_s.unwrap_or(f64::INFINITY);
    let dims = b.channels.len() * N_METRICS * 2;
    let mut signature: Option<(usize, Vec<f64>)> = None;
    replay(plan, cfg, b, s, |k, twin: &Twin| {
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
                // firing again within the merge gap of its last firing: the same event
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

/// The channels a baseline was learned with (edges from the baseline itself).
pub fn channels_of(
    plan: &Plan,
    cfg: &TwinConfig,
    b: &Baseline,
) -> Result<Vec<TwinChannel>, Box<dyn Error + Send + Sync>> {
    let f = plan
        .features
        .iter()
        .find(|f| f.name == cfg.features)
        .ok_or("unknown feature set")?;
    let mut out = Vec::new();
    for (&(name, s, a), c) in f.channels.iter().zip(&b.channels) {
        let spec = spec(cfg, name, s, a);
        out.push(TwinChannel::from_edges(
            spec,
            c.s_edges.clone(),
            c.a_edges.clone(),
        )?);
    }
    Ok(out)
}

/// The classical monitors, calibrated on the training streams.
#[derive(Clone, Debug, Serialize)]
struct Classical {
    error: CusumConfig,
    /// Factor the verification stage raised the Gumbel threshold by.
    error_margin: f64,
    innovation_threshold: f64,
    innovation_margin: f64,
}

fn error_alarms(c: &CusumConfig, s: &Stream, dt: f64) -> Alarms {
    let mut m = Cusum::new(*c).expect("validated config");
    let t: Vec<f64> = s
        .error
        .iter()
        .enumerate()
        .filter(|(_, &e)| m.update(e))
        .map(|(k, _)| k as f64 * dt)
        .collect();
    Alarms {
        times: merge(&t, MERGE_CYCLES as f64 * dt),
        ..Alarms::default()
    }
}

fn innovation_alarms(h: f64, s: &Stream, dt: f64) -> Alarms {
    let mut m = InnovationCusum::new(s.nw, 0.5, h, 0.5, h).expect("valid settings");
    let eye: Vec<f64> = (0..s.nw * s.nw)
        .map(|i| if i % (s.nw + 1) == 0 { 1.0 } else { 0.0 })
        .collect();
    let t: Vec<f64> = (0..s.len())
        .filter(|&k| m.update(&s.whitened[k * s.nw..(k + 1) * s.nw], &eye))
        .map(|k| k as f64 * dt)
        .collect();
    Alarms {
        times: merge(&t, MERGE_CYCLES as f64 * dt),
        ..Alarms::default()
    }
}

/// The classical monitors' thresholds, calibrated like the twin's: a Gumbel law on the
/// maxima of their statistics over blocks of three twin windows of the calibration runs,
/// then raised until the verification runs raise at most `floor(rate × their hours)` alarms.
fn calibrate_classical(
    train: &Training,
    dt: f64,
    far: f64,
    block: usize,
) -> Result<Classical, Box<dyn Error + Send + Sync>> {
    let nominal: Vec<f64> = train
        .learn
        .iter()
        .flat_map(|s| s.error.iter().copied())
        .collect();
    let mut error = CusumConfig::fit(&nominal, 0.5)?;
    let paths: Vec<Vec<f64>> = train
        .calibrate
        .iter()
        .map(|s| {
            let mut m = Cusum::new(error).expect("fitted config");
            s.error
                .iter()
                .map(|&e| {
                    m.update(e);
                    m.statistic()
                })
                .collect()
        })
        .collect();
    let allowed = allowed_alarms(train, dt, far);
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let maxima: Vec<f64> = train
        .verify
        .iter()
        .map(|s| {
            let mut m = Cusum::new(error).expect("fitted config");
            s.error.iter().fold(f64::NEG_INFINITY, |a, &e| {
                m.update(e);
                a.max(m.statistic() / gumbel)
            })
        })
        .collect();
    let count = |c: f64, runs: &[usize]| -> u64 {
        let cfg = CusumConfig {
            threshold: c * gumbel,
            ..error
        };
        runs.iter()
            .map(|&i| error_alarms(&cfg, &train.verify[i], dt).times.len() as u64)
            .sum()
    };
    let error_margin = margin(&maxima, allowed, count);
    error.threshold = error_margin * gumbel;
    let paths: Vec<Vec<f64>> = train
        .calibrate
        .iter()
        .map(|s| {
            let mut m = InnovationCusum::new(s.nw, 0.5, f64::INFINITY, 0.5, f64::INFINITY)
                .expect("valid settings");
            let eye = identity(s.nw);
            (0..s.len())
                .map(|k| {
                    m.update(&s.whitened[k * s.nw..(k + 1) * s.nw], &eye);
                    m.statistic()
                })
                .collect()
        })
        .collect();
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let maxima: Vec<f64> = train
        .verify
        .iter()
        .map(|s| {
            let mut m = InnovationCusum::new(s.nw, 0.5, f64::INFINITY, 0.5, f64::INFINITY)
                .expect("valid settings");
            let eye = identity(s.nw);
            (0..s.len()).fold(f64::NEG_INFINITY, |a, k| {
                m.update(&s.whitened[k * s.nw..(k + 1) * s.nw], &eye);
                a.max(m.statistic() / gumbel)
            })
        })
        .collect();
    let count = |c: f64, runs: &[usize]| -> u64 {
        runs.iter()
            .map(|&i| {
                innovation_alarms(c * gumbel, &train.verify[i], dt)
                    .times
                    .len() as u64
            })
            .sum()
    };
    let innovation_margin = margin(&maxima, allowed, count);
    Ok(Classical {
        error,
        error_margin,
        innovation_threshold: innovation_margin * gumbel,
        innovation_margin,
    })
}

fn identity(n: usize) -> Vec<f64> {
    (0..n * n)
        .map(|i| if i % (n + 1) == 0 { 1.0 } else { 0.0 })
        .collect()
}

/// The training streams.
struct Training {
    edges: Stream,
    learn: Vec<Stream>,
    calibrate: Vec<Stream>,
    verify: Vec<Stream>,
}

/// Statistics of a sample: median and quartiles.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Quartiles {
    /// Median.
    pub median: f64,
    /// 25th percentile.
    pub q25: f64,
    /// 75th percentile.
    pub q75: f64,
}

fn quartiles(v: &[f64]) -> Option<Quartiles> {
    if v.is_empty() {
        return None;
    }
    Some(Quartiles {
        median: infotwin::report::percentile(v, 50.0)?,
        q25: infotwin::report::percentile(v, 25.0)?,
        q75: infotwin::report::percentile(v, 75.0)?,
    })
}

fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = rank;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (`None` for fewer than 3 pairs or a constant side).
pub fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    let pairs: Vec<(f64, f64)> = pairs
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    if pairs.len() < 3 {
        return None;
    }
    let a = ranks(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let b = ranks(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// A triple of values for the three detectors.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ByDetector<T> {
    /// The twin (best configuration).
    pub twin: T,
    /// CUSUM on the standardised tracking error.
    pub error_cusum: T,
    /// CUSUM bank on the whitened innovations and NIS.
    pub innovation_cusum: T,
}

/// Mean ± std.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Runs.
    pub n: usize,
}

fn mean_std(v: &[f64]) -> Option<MeanStd> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Some(MeanStd {
        mean,
        std: var.sqrt(),
        n: v.len(),
    })
}

/// Post-fault RMSE per controller.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Rmse {
    /// Fixed MPC (the monitor runs).
    pub fixed: Option<f64>,
    /// Twin + the paper's laws.
    pub paper_policy: Option<f64>,
    /// Twin + the best of its policies (named in `best_policy_name`).
    pub best_policy: Option<f64>,
    /// Offset-free MPC (disturbance observer), no twin.
    pub baseline_adaptive: Option<f64>,
}

/// One scenario's results (the schema of the issue, plus details).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ScenarioResult {
    /// Name.
    pub name: String,
    /// `"abrupt"` or `"gradual"`.
    pub kind: String,
    /// Detection rate at severity 1.
    pub detection_rate: ByDetector<f64>,
    /// Median delay at severity 1, s.
    pub median_delay_s: ByDetector<Option<f64>>,
    /// Median of (error-CUSUM time − twin time), s, over runs where both detect: positive when
    /// the twin is earlier (eq. 6).
    pub lead_time_s: Option<f64>,
    /// Median over runs of Spearman(windowed ψ, windowed tracking RMSE) (eq. 5).
    pub spearman_psi_vs_error: Option<f64>,
    /// Share of detected runs whose first alarm names the expected cause.
    pub diagnosis_accuracy: Option<f64>,
    /// Mean post-fault RMSE.
    pub rmse_after_fault: Rmse,
    /// Details.
    pub details: ScenarioDetails,
}

/// Everything else measured per scenario.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ScenarioDetails {
    /// Expected cause.
    pub expected_cause: String,
    /// Quartiles of the delay at severity 1, per detector.
    pub delay_quartiles_s: ByDetector<Option<Quartiles>>,
    /// Per severity: `(severity, detection rate, median delay)` per detector.
    pub by_severity: Vec<(f64, ByDetector<f64>, ByDetector<Option<f64>>)>,
    /// Diagnosed causes of the first alarm after the fault: `(cause, count)`.
    pub diagnosed: Vec<(String, usize)>,
    /// Measures that raised the twin's first alarm after the fault: `(measure, count)`.
    pub first_measure: Vec<(String, usize)>,
    /// Post-fault RMSE mean ± std per controller.
    pub rmse: Vec<(String, Option<MeanStd>)>,
    /// Largest tracking error, mean ± std, per controller.
    pub max_error: Vec<(String, Option<MeanStd>)>,
    /// Divergences per controller.
    pub divergences: Vec<(String, usize)>,
    /// Time with the tracking error outside the safety tube ([`Plan::tube`]) after the fault,
    /// s, mean ± std per controller (a diverged run counts until it stopped).
    pub tube_violation_s: Vec<(String, Option<MeanStd>)>,
    /// Runs that left the tube after the fault, per controller.
    pub runs_outside_tube: Vec<(String, usize)>,
    /// Causes named by the learned diagnosis (nearest centroid of the deviation signature of
    /// the first alarm, centroids from the tuning runs): `(cause, count)`.
    pub learned_diagnosed: Vec<(String, usize)>,
    /// Share of detected runs the learned diagnosis names the expected cause for.
    pub learned_diagnosis_accuracy: Option<f64>,
}

/// One row of the configuration sweep.
#[derive(Clone, Debug, Serialize)]
pub struct ConfigResult {
    /// The configuration.
    pub config: TwinConfig,
    /// Realised false alarms per hour on held-out nominal runs.
    pub far_per_hour: f64,
    /// Detection rate over all faults at severity 1.
    pub detection_rate: f64,
    /// Median delay over all detected faults at severity 1, s.
    pub median_delay_s: Option<f64>,
    /// Detection rate on the tuning seeds (used to pick the best).
    pub tuning_detection_rate: f64,
    /// Median delay on the tuning seeds.
    pub tuning_median_delay_s: Option<f64>,
    /// False alarms on the nominal tuning runs.
    pub tuning_false_alarms: usize,
    /// Whether calibration produced any threshold (it needs 5 blocks of three windows).
    pub calibrated: bool,
    /// Factor the verification runs raised the Gumbel thresholds by (1: they held).
    pub threshold_factor: f64,
}

/// One twin measure on its own (best configuration): each measure's firing, whatever the
/// other measures do.
#[derive(Clone, Debug, Serialize)]
pub struct MeasureResult {
    /// Measure name.
    pub measure: String,
    /// Firing events per hour on the held-out nominal runs.
    pub far_per_hour: f64,
    /// Share of fault runs (severity 1, all faults) in which it fires at or after the fault.
    pub detection_rate: f64,
    /// Median delay of its first firing after the fault, s.
    pub median_delay_s: Option<f64>,
}

/// `validation.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Validation {
    /// Plant.
    pub plant: String,
    /// Test seeds per scenario and severity.
    pub seeds: u64,
    /// First test seed.
    pub seed_start: u64,
    /// Realised false alarms per hour on held-out nominal runs.
    pub far_per_hour: ByDetector<f64>,
    /// Per scenario.
    pub scenarios: Vec<ScenarioResult>,
    /// The twin configuration picked on the tuning seeds.
    pub best_config: TwinConfig,
    /// Factor the verification runs raised the best configuration's Gumbel thresholds by.
    pub twin_threshold_factor: f64,
    /// The configuration of the adapting loops: the best with a fleet baseline (they install
    /// a saved baseline).
    pub adapt_config: TwinConfig,
    /// Nominal runs: learning, calibration (Gumbel fit), verification (margin), tuning, test.
    pub nominal_runs: [usize; 5],
    /// Hours of the held-out nominal test runs the false-alarm rates are measured on.
    pub nominal_test_hours: f64,
    /// The safety tube of the tracking error.
    pub tube: f64,
    /// Unit of the tracking error.
    pub error_unit: String,
    /// Figures written next to `validation.json`, relative to it.
    pub figures: Vec<String>,
    /// The twin policy with the lowest post-fault RMSE relative to the fixed MPC's, averaged
    /// over the faults.
    pub best_policy_name: String,
    /// Every configuration tried.
    pub configs: Vec<ConfigResult>,
    /// Every twin measure on its own, best configuration.
    pub measures: Vec<MeasureResult>,
    /// Configurations that could not be trained, with the reason.
    pub failed_configs: Vec<(TwinConfig, String)>,
    /// Classical monitor settings.
    pub error_cusum: CusumConfig,
    /// Innovation CUSUM threshold (components and NIS), σ.
    pub innovation_threshold: f64,
    /// Factors the verification runs raised the classical Gumbel thresholds by: error CUSUM,
    /// innovation CUSUM.
    pub classical_threshold_factors: [f64; 2],
    /// Median twin time per cycle (all channels, detection included) replaying the test runs
    /// with the best configuration, µs.
    pub twin_us_per_cycle: f64,
    /// Median MPC time per cycle, µs.
    pub mpc_us_per_cycle: f64,
    /// Target false-alarm rate, per hour.
    pub target_far_per_hour: f64,
    /// Wall time of the study, s.
    pub wall_s: f64,
    /// Closed loops simulated.
    pub loops: usize,
    /// Recorded loops (fixed MPC) that failed: left out of every figure above.
    pub failed_recorded: BatchSummary,
    /// Adapting loops that failed: left out of the adaptation figures.
    pub failed_adapting: BatchSummary,
}

fn bar(n: usize, what: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(n as u64);
    b.set_style(
        ProgressStyle::with_template("{msg:28} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b.set_message(what.to_string());
    b
}

/// The fault onset of the streams (the same in every run of a plant), 0 without one.
fn plan_fault_time(streams: &[Stream]) -> f64 {
    streams.iter().find_map(|s| s.fault_time_s).unwrap_or(0.0)
}

/// Seconds from `t0_s` on with the error above `tube` (a non-finite error counts as outside).
pub fn seconds_outside(error: &[f64], tube: f64, dt_s: f64, t0_s: f64) -> f64 {
    let k0 = (t0_s / dt_s).ceil().max(0.0) as usize;
    error
        .iter()
        .skip(k0)
        .filter(|e| e.abs() > tube || e.is_nan())
        .count() as f64
        * dt_s
}

/// Detection summary of one detector over fault streams.
fn detection(alarms: &[&Alarms], streams: &[&Stream]) -> (f64, Vec<f64>) {
    let mut delays = Vec::new();
    for (a, s) in alarms.iter().zip(streams) {
        if let Some(tf) = s.fault_time_s {
            if let Some((_, t)) = a.first_after(tf) {
                delays.push(t - tf);
            }
        }
    }
    let rate = if streams.is_empty() {
        0.0
    } else {
        delays.len() as f64 / streams.len() as f64
    };
    (rate, delays)
}

/// Runs the whole study.
pub fn run(
    plan: &Plan,
    st: &Settings,
    quiet: bool,
) -> Result<Validation, Box<dyn Error + Send + Sync>> {
    st.check()?;
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&st.out)?;
    // 1. record: training, tuning, test
    let (n_learn, n_cal, n_ver, n_tune, n_ntune) = if st.quick {
        (3, 3, 3, 1, 1)
    } else {
        (
            LEARN_SEEDS.count(),
            CALIBRATION_SEEDS.count(),
            VERIFICATION_SEEDS.count(),
            TUNING_SEEDS.count(),
            NOMINAL_TUNING_SEEDS.count(),
        )
    };
    let first = |r: std::ops::Range<u64>, n: usize| r.start..r.start + n as u64;
    let tuning_seeds = first(TUNING_SEEDS, n_tune);
    let mut jobs: Vec<(String, f64, u64)> = Vec::new();
    jobs.push(("nominal".into(), 0.0, EDGE_SEED));
    for s in first(LEARN_SEEDS, n_learn)
        .chain(first(CALIBRATION_SEEDS, n_cal))
        .chain(first(VERIFICATION_SEEDS, n_ver))
    {
        jobs.push(("nominal".into(), 0.0, s));
    }
    for &(f, _, _) in &plan.faults {
        for s in tuning_seeds.clone() {
            jobs.push((f.into(), 1.0, s));
        }
    }
    // nominal tuning runs: the false alarms a configuration raises off the test seeds
    for s in first(NOMINAL_TUNING_SEEDS, n_ntune) {
        jobs.push(("nominal".into(), 0.0, s));
    }
    let test: std::ops::Range<u64> = st.seed_start..st.seed_start + st.seeds;
    for s in st.seed_start..st.seed_start + NOMINAL_TEST_FACTOR * st.seeds {
        jobs.push(("nominal".into(), 0.0, s));
    }
    for s in test.clone() {
        for &(f, _, _) in &plan.faults {
            for sv in SEVERITIES {
                jobs.push((f.into(), sv, s));
            }
        }
    }
    let pb = bar(
        jobs.len(),
        &format!("{}: recording loops", plan.plant),
        quiet,
    );
    // a loop that fails (an error, a panic) is listed and left out; the study goes on
    let results: Vec<Result<Stream, String>> = jobs
        .par_iter()
        .map(|(sc, sv, seed)| {
            let r = run_item(|| (plan.record)(sc, *sv, *seed));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish();
    let recorded = Outcomes::from_results(
        jobs.iter()
            .zip(results)
            .map(|((sc, sv, seed), r)| (run_label("record", sc, *sv), Some(*seed), r)),
    );
    recorded.check(&st.failure)?;
    let failed_recorded = recorded.summary(&st.failure);
    let mut it = recorded.into_slots().into_iter();
    let edges = it
        .next()
        .flatten()
        .ok_or("the nominal run the bin edges are fitted on failed")?;
    let mut take = |n: usize| -> Vec<Stream> { it.by_ref().take(n).flatten().collect() };
    let learn = take(n_learn);
    let calibrate = take(n_cal);
    let verify = take(n_ver);
    let tuning = take(plan.faults.len() * n_tune);
    let tuning_nominal = take(n_ntune);
    let tests: Vec<Stream> = it.flatten().collect();
    let training = Training {
        edges,
        learn,
        calibrate,
        verify,
    };
    let nominal_test: Vec<&Stream> = tests.iter().filter(|s| s.fault_time_s.is_none()).collect();
    let dt = plan.dt_s;

    // 2. configurations
    let mut configs: Vec<TwinConfig> = Vec::new();
    let base = |features: &str, bins, window, lag, baseline: &str| TwinConfig {
        features: features.into(),
        bins,
        window,
        lag,
        baseline: baseline.into(),
    };
    let f0 = plan.features[0].name;
    for bins in [3, 5, 6, 8, 16, 50] {
        for window in [128, 256, 512, 1024] {
            configs.push(base(f0, bins, window, plan.lag, "fleet"));
        }
    }
    for &lag in &plan.lags {
        if lag != plan.lag {
            configs.push(base(f0, 6, plan.window, lag, "fleet"));
        }
    }
    configs.push(base(f0, 6, plan.window, plan.lag, "fleet"));
    configs.push(base(f0, 6, plan.window, plan.lag, "per_run"));
    configs.push(base(f0, 16, plan.window, plan.lag, "per_run"));
    for f in &plan.features[1..] {
        configs.push(base(f.name, 6, plan.window, plan.lag, "fleet"));
    }
    if st.quick {
        configs = vec![
            base(f0, 6, plan.window, plan.lag, "fleet"),
            base(f0, 3, plan.window, plan.lag, "per_run"),
        ];
    }
    let nominal_hours = nominal_test
        .iter()
        .map(|s| s.len() as f64 * dt)
        .sum::<f64>()
        / 3600.0;
    let nominal_hours = nominal_hours.max(1e-12);
    let pb = bar(
        configs.len(),
        &format!("{}: scoring twin configs", plan.plant),
        quiet,
    );
    type Scored = (ConfigResult, Baseline, Vec<Alarms>, Vec<Alarms>);
    let attempts: Vec<Result<Scored, String>> = configs
        .par_iter()
        .map(|cfg| -> Result<_, String> {
            let e = |e: Box<dyn Error + Send + Sync>| format!("{cfg:?}: {e}");
            let (b, threshold_factor) = train(plan, cfg, &training, st.far_per_hour).map_err(e)?;
            let tune: Vec<Alarms> = tuning
                .iter()
                .map(|s| twin_alarms(plan, cfg, &b, s))
                .collect::<Result<_, _>>()
                .map_err(e)?;
            let test_alarms: Vec<Alarms> = tests
                .iter()
                .map(|s| twin_alarms(plan, cfg, &b, s))
                .collect::<Result<_, _>>()
                .map_err(e)?;
            let (tr, td) = detection(
                &tune.iter().collect::<Vec<_>>(),
                &tuning.iter().collect::<Vec<_>>(),
            );
            let mut tuning_false_alarms = 0usize;
            for st in &tuning_nominal {
                tuning_false_alarms += twin_alarms(plan, cfg, &b, st).map_err(e)?.times.len();
            }
            let calibrated = b
                .channels
                .iter()
                .any(|c| c.thresholds.iter().flatten().any(Option::is_some));
            let sev1: Vec<(&Alarms, &Stream)> = test_alarms
                .iter()
                .zip(&tests)
                .filter(|(_, s)| s.severity == 1.0)
                .collect();
            let (rate, delays) = detection(
                &sev1.iter().map(|p| p.0).collect::<Vec<_>>(),
                &sev1.iter().map(|p| p.1).collect::<Vec<_>>(),
            );
            let fa: usize = test_alarms
                .iter()
                .zip(&tests)
                .filter(|(_, s)| s.fault_time_s.is_none())
                .map(|(a, _)| a.times.len())
                .sum();
            pb.inc(1);
            Ok((
                ConfigResult {
                    config: cfg.clone(),
                    far_per_hour: fa as f64 / nominal_hours,
                    detection_rate: rate,
                    median_delay_s: infotwin::report::median(&delays),
                    tuning_detection_rate: tr,
                    tuning_median_delay_s: infotwin::report::median(&td),
                    tuning_false_alarms,
                    calibrated,
                    threshold_factor,
                },
                b,
                test_alarms,
                tune,
            ))
        })
        .collect();
    pb.finish();
    // a configuration that cannot be trained (e.g. a window longer than half a run) is
    // reported, not fatal
    let mut scored = Vec::new();
    let mut failed_configs = Vec::new();
    for (a, cfg) in attempts.into_iter().zip(&configs) {
        match a {
            Ok(x) => scored.push(x),
            Err(e) => failed_configs.push((cfg.clone(), e)),
        }
    }
    // best: among calibrated configurations, those within the false-alarm budget on the
    // nominal tuning runs (at most floor(rate × their hours)), then the highest tuning
    // detection rate, then the shortest tuning delay, then the fewest tuning false alarms
    let tuning_budget = (st.far_per_hour * hours(&tuning_nominal, dt)).floor() as usize;
    let key = |r: &ConfigResult| {
        (
            r.tuning_false_alarms <= tuning_budget,
            r.tuning_detection_rate,
            -r.tuning_median_delay_s.unwrap_or(f64::INFINITY),
            std::cmp::Reverse(r.tuning_false_alarms),
        )
    };
    let pick = |fleet_only: bool| {
        (0..scored.len())
            .filter(|&i| scored[i].0.calibrated)
            .filter(|&i| !fleet_only || scored[i].0.config.baseline == "fleet")
            .max_by(|&a, &b| {
                let (x, y) = (key(&scored[a].0), key(&scored[b].0));
                x.0.cmp(&y.0)
                    .then(x.1.total_cmp(&y.1))
                    .then(x.2.total_cmp(&y.2))
                    .then(x.3.cmp(&y.3))
            })
            .ok_or("no calibrated configuration")
    };
    let best = pick(false)?;
    // the adapting loops install a saved baseline, so they use the best fleet configuration
    let best_fleet = pick(true)?;
    let (best_cfg, best_alarms) = (scored[best].0.config.clone(), &scored[best].2);
    // the learned diagnosis: nearest centroid of the deviation signatures of the tuning runs,
    // one centroid per expected cause
    let mut centroids: Vec<(String, Vec<f64>, usize)> = Vec::new();
    for (a, st) in scored[best].3.iter().zip(&tuning) {
        let Some(sig) = &a.signature else { continue };
        let Some(&(_, _, cause)) = plan.faults.iter().find(|f| f.0 == st.scenario) else {
            continue;
        };
        match centroids.iter_mut().find(|c| c.0 == cause) {
            Some(c) => {
                c.1.iter_mut().zip(sig).for_each(|(x, y)| *x += y);
                c.2 += 1;
            }
            None => centroids.push((cause.to_string(), sig.clone(), 1)),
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
    let (adapt_cfg, adapt_baseline) = (
        scored[best_fleet].0.config.clone(),
        scored[best_fleet].1.clone(),
    );

    // 3. classical monitors
    let classical = calibrate_classical(&training, dt, st.far_per_hour, 3 * plan.window)?;
    let err_alarms: Vec<Alarms> = tests
        .iter()
        .map(|s| error_alarms(&classical.error, s, dt))
        .collect();
    let inn_alarms: Vec<Alarms> = tests
        .iter()
        .map(|s| innovation_alarms(classical.innovation_threshold, s, dt))
        .collect();
    let far = |al: &[Alarms]| {
        al.iter()
            .zip(&tests)
            .filter(|(_, s)| s.fault_time_s.is_none())
            .map(|(a, _)| a.times.len())
            .sum::<usize>() as f64
            / nominal_hours
    };

    // 4. adaptation loops (severity 1, test seeds)
    let mut ajobs = Vec::new();
    for &(f, _, _) in &plan.faults {
        for s in test.clone() {
            for a in [Adapt::Paper, Adapt::Reident, Adapt::Gated, Adapt::Classical] {
                ajobs.push((f, s, a));
            }
        }
    }
    let pb = bar(
        ajobs.len(),
        &format!("{}: adapting loops", plan.plant),
        quiet,
    );
    let results: Vec<Result<AdaptOutcome, String>> = ajobs
        .par_iter()
        .map(|(f, s, a)| {
            let r = run_item(|| (plan.adapt)(f, *s, *a, &adapt_baseline, &adapt_cfg));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish();
    let adapting = Outcomes::from_results(
        ajobs
            .iter()
            .zip(results)
            .map(|((f, s, a), r)| (format!("adapt {} {f}", adapt_label(*a)), Some(*s), r)),
    );
    adapting.check(&st.failure)?;
    let failed_adapting = adapting.summary(&st.failure);
    let adapted = adapting.into_slots();

    // 5. per scenario
    let mut scenarios = Vec::new();
    // per twin policy (paper, reident, gated): the mean over faults of its post-fault RMSE
    // relative to the fixed MPC's
    let mut policy_ratios = [0.0f64; 3];
    for &(name, kind, expected) in &plan.faults {
        let pick = |al: &[Alarms], sv: f64| -> (Vec<Alarms>, Vec<Stream>) {
            al.iter()
                .zip(&tests)
                .filter(|(_, s)| s.scenario == name && s.severity == sv)
                .map(|(a, s)| (a.clone(), s.clone()))
                .unzip()
        };
        let mut by_severity = Vec::new();
        let mut sev1 = None;
        for sv in SEVERITIES {
            let (ta, ss) = pick(best_alarms, sv);
            let (ea, _) = pick(&err_alarms, sv);
            let (ia, _) = pick(&inn_alarms, sv);
            let refs: Vec<&Stream> = ss.iter().collect();
            let (rt, dtw) = detection(&ta.iter().collect::<Vec<_>>(), &refs);
            let (re, dte) = detection(&ea.iter().collect::<Vec<_>>(), &refs);
            let (ri, dti) = detection(&ia.iter().collect::<Vec<_>>(), &refs);
            by_severity.push((
                sv,
                ByDetector {
                    twin: rt,
                    error_cusum: re,
                    innovation_cusum: ri,
                },
                ByDetector {
                    twin: infotwin::report::median(&dtw),
                    error_cusum: infotwin::report::median(&dte),
                    innovation_cusum: infotwin::report::median(&dti),
                },
            ));
            if sv == 1.0 {
                sev1 = Some((ta, ea, ss, (rt, re, ri), (dtw, dte, dti)));
            }
        }
        let (ta, ea, ss, rates, delays) = sev1.ok_or("no severity 1")?;
        let mut leads = Vec::new();
        let mut diagnosed: Vec<(String, usize)> = Vec::new();
        let mut measures: Vec<(String, usize)> = Vec::new();
        let mut correct = 0usize;
        let mut detected = 0usize;
        let mut learned: Vec<(String, usize)> = Vec::new();
        let mut learned_correct = 0usize;
        let mut learned_n = 0usize;
        let mut rhos = Vec::new();
        for ((t, e), s) in ta.iter().zip(&ea).zip(&ss) {
            let tf = s.fault_time_s.unwrap_or(0.0);
            if let Some((i, tt)) = t.first_after(tf) {
                detected += 1;
                let c = &t.causes[i];
                correct += usize::from(c == expected);
                match diagnosed.iter_mut().find(|d| &d.0 == c) {
                    Some(d) => d.1 += 1,
                    None => diagnosed.push((c.clone(), 1)),
                }
                let m = &t.metrics[i];
                match measures.iter_mut().find(|d| &d.0 == m) {
                    Some(d) => d.1 += 1,
                    None => measures.push((m.clone(), 1)),
                }
                if let Some((_, te)) = e.first_after(tf) {
                    leads.push(te - tt);
                }
            }
            if let Some(c) = t.signature.as_deref().and_then(classify) {
                learned_n += 1;
                learned_correct += usize::from(c == expected);
                match learned.iter_mut().find(|d| d.0 == c) {
                    Some(d) => d.1 += 1,
                    None => learned.push((c, 1)),
                }
            }
            if let Some(r) = spearman(&t.psi_vs_error) {
                rhos.push(r);
            }
        }
        // adaptation: the fixed MPC's are the recorded runs
        let fixed_runs: Vec<AdaptOutcome> = ss
            .iter()
            .map(|s| AdaptOutcome {
                rmse_after_fault: s.rmse_after_fault,
                max_error: s.max_error,
                diverged: s.diverged,
                error: s.error.clone(),
            })
            .collect();
        let fixed: Vec<f64> = ss.iter().filter_map(|s| s.rmse_after_fault).collect();
        let tf = plan_fault_time(&ss);
        let mut rmse = Vec::new();
        let mut max_error = Vec::new();
        let mut divergences = Vec::new();
        let mut tube_s = Vec::new();
        let mut outside = Vec::new();
        let mut means = Vec::new();
        for (a, label) in [
            (None, "fixed"),
            (Some(Adapt::Paper), "paper_policy"),
            (Some(Adapt::Reident), "reident_policy"),
            (Some(Adapt::Gated), "gated_offset_free"),
            (Some(Adapt::Classical), "baseline_adaptive"),
        ] {
            let rs: Vec<&AdaptOutcome> = match a {
                None => fixed_runs.iter().collect(),
                Some(a) => ajobs
                    .iter()
                    .zip(&adapted)
                    .filter(|((f, _, x), _)| *f == name && *x == a)
                    .filter_map(|(_, r)| r.as_ref())
                    .collect(),
            };
            let v: Vec<f64> = rs.iter().filter_map(|r| r.rmse_after_fault).collect();
            let ms = mean_std(&v);
            if a.is_some() {
                means.push(ms.map(|m| m.mean));
            }
            rmse.push((label.to_string(), ms));
            max_error.push((
                label.to_string(),
                mean_std(&rs.iter().map(|r| r.max_error).collect::<Vec<_>>()),
            ));
            divergences.push((label.to_string(), rs.iter().filter(|r| r.diverged).count()));
            let secs: Vec<f64> = rs
                .iter()
                .map(|r| seconds_outside(&r.error, plan.tube, plan.dt_s, tf))
                .collect();
            outside.push((label.to_string(), secs.iter().filter(|&&x| x > 0.0).count()));
            tube_s.push((label.to_string(), mean_std(&secs)));
        }
        let fixed_mean = mean_std(&fixed).map(|m| m.mean);
        for (acc, m) in policy_ratios.iter_mut().zip(&means) {
            *acc += match (m, fixed_mean) {
                (Some(m), Some(f)) if f > 0.0 => m / f,
                _ => f64::NAN,
            } / plan.faults.len() as f64;
        }
        scenarios.push(ScenarioResult {
            name: name.to_string(),
            kind: kind.to_string(),
            detection_rate: ByDetector {
                twin: rates.0,
                error_cusum: rates.1,
                innovation_cusum: rates.2,
            },
            median_delay_s: ByDetector {
                twin: infotwin::report::median(&delays.0),
                error_cusum: infotwin::report::median(&delays.1),
                innovation_cusum: infotwin::report::median(&delays.2),
            },
            lead_time_s: infotwin::report::median(&leads),
            spearman_psi_vs_error: infotwin::report::median(&rhos),
            diagnosis_accuracy: (detected > 0).then(|| correct as f64 / detected as f64),
            rmse_after_fault: Rmse {
                fixed: mean_std(&fixed).map(|m| m.mean),
                paper_policy: means[0],
                best_policy: None,
                baseline_adaptive: means[3],
            },
            details: ScenarioDetails {
                expected_cause: expected.to_string(),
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
    // NaN (a policy without a result on some fault) ranks last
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
    let best_policy_name = POLICIES[best_index].0.to_string();
    for s in &mut scenarios {
        let key = POLICIES[best_index].1;
        s.rmse_after_fault.best_policy = s
            .details
            .rmse
            .iter()
            .find(|r| r.0 == key)
            .and_then(|r| r.1)
            .map(|m| m.mean);
    }
    let monitor_twin_us: Vec<f64> = best_alarms.iter().map(|a| a.us_per_cycle).collect();
    let measures = measure_results(best_alarms, &tests, nominal_hours);
    let mpc_us: Vec<f64> = tests.iter().map(|s| s.mpc_us).collect();
    let best_cfg_for_fig = best_cfg.clone();
    let mut v = Validation {
        plant: plan.plant.to_string(),
        seeds: st.seeds,
        seed_start: st.seed_start,
        far_per_hour: ByDetector {
            twin: scored[best].0.far_per_hour,
            error_cusum: far(&err_alarms),
            innovation_cusum: far(&inn_alarms),
        },
        scenarios,
        best_config: best_cfg,
        twin_threshold_factor: scored[best].0.threshold_factor,
        adapt_config: adapt_cfg,
        nominal_runs: [
            training.learn.len(),
            training.calibrate.len(),
            training.verify.len(),
            tuning_nominal.len(),
            nominal_test.len(),
        ],
        nominal_test_hours: nominal_hours,
        tube: plan.tube,
        error_unit: plan.error_unit.to_string(),
        figures: Vec::new(),
        best_policy_name,
        configs: scored.iter().map(|s| s.0.clone()).collect(),
        measures,
        failed_configs,
        error_cusum: classical.error,
        innovation_threshold: classical.innovation_threshold,
        classical_threshold_factors: [classical.error_margin, classical.innovation_margin],
        twin_us_per_cycle: infotwin::report::median(&monitor_twin_us).unwrap_or(f64::NAN),
        mpc_us_per_cycle: infotwin::report::median(&mpc_us).unwrap_or(f64::NAN),
        target_far_per_hour: st.far_per_hour,
        wall_s: t0.elapsed().as_secs_f64(),
        loops: jobs.len() + ajobs.len(),
        failed_recorded,
        failed_adapting,
    };
    let dir = st.out.join("figures");
    std::fs::create_dir_all(&dir)?;
    let mut figures = summary_figures(&v, &dir)?;
    for kind in ["abrupt", "gradual"] {
        let Some(&(name, _, _)) = plan.faults.iter().find(|f| f.1 == kind) else {
            continue;
        };
        if let Some(s) = tests
            .iter()
            .find(|s| s.scenario == name && s.severity == 1.0)
        {
            let file = format!("{}-run-{name}.svg", plan.plant);
            run_figure(
                plan,
                &best_cfg_for_fig,
                &scored[best].1,
                &classical,
                s,
                &dir.join(&file),
            )?;
            figures.push(file);
        }
    }
    v.figures = figures
        .into_iter()
        .map(|f| format!("figures/{f}"))
        .collect();
    infotwin::report::write_json(st.out.join("validation.json"), &v)?;
    Ok(v)
}

/// The label of a recorded loop in the list of failed runs.
fn run_label(stage: &str, scenario: &str, severity: f64) -> String {
    if scenario == "nominal" {
        format!("{stage} nominal")
    } else {
        format!("{stage} {scenario} severity {severity}")
    }
}

/// The name of an adapting loop's controller in the list of failed runs.
fn adapt_label(a: Adapt) -> &'static str {
    match a {
        Adapt::Paper => "paper_policy",
        Adapt::Reident => "reident_policy",
        Adapt::Gated => "gated_offset_free",
        Adapt::Classical => "baseline_adaptive",
    }
}

/// The paragraph on failed loops: how many of each stage, which (label, seed, error), and the
/// policy.
fn failed_runs_section(s: &mut String, v: &Validation) {
    let (r, a) = (&v.failed_recorded, &v.failed_adapting);
    s.push_str("\n### Failed runs\n\n");
    if r.failed == 0 && a.failed == 0 {
        s.push_str(&format!(
            "None: all {} recorded and {} adapting closed loops ran to the end (a loop that errors — a non-finite estimate, a solver failure, a panic — would be listed here and left out of every table and figure; the study stops only when more than {:.0} % of a stage fails).\n",
            r.items,
            a.items,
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
    s.push_str("| loop | seed | error |\n|---|---:|---|\n");
    for f in r.failures.iter().chain(&a.failures) {
        s.push_str(&format!(
            "| {} | {} | {} |\n",
            f.label,
            f.seed.map_or("—".to_string(), |x| x.to_string()),
            f.error.replace('|', "\\|")
        ));
    }
}

fn fmt_opt(v: Option<f64>, d: usize) -> String {
    v.map_or("—".to_string(), |x| format!("{x:.d$}"))
}

fn pct(v: f64) -> String {
    format!("{:.0} %", 100.0 * v)
}

/// The markdown section of one plant (deterministic given `validation.json`, except the
/// stated wall time).
pub fn markdown(v: &Validation, command: &str) -> String {
    let mut s = String::new();
    let w = |s: &mut String, t: String| {
        s.push_str(&t);
        s.push('\n');
    };
    w(&mut s, format!("## {}\n", v.plant.to_uppercase()));
    let [n_learn, n_cal, n_ver, n_tune, n_test] = v.nominal_runs;
    w(&mut s, format!("Command: `{command}` — {} closed loops, {:.0} s wall time on the development machine (2 cores). Fault test seeds {}–{} per scenario and severity; {n_test} held-out nominal test runs (seeds {}–{}, {:.1} h); training and tuning seeds are disjoint from them.\n", v.loops, v.wall_s, v.seed_start, v.seed_start.saturating_add(v.seeds).saturating_sub(1), v.seed_start, v.seed_start.saturating_add(NOMINAL_TEST_FACTOR.saturating_mul(v.seeds)).saturating_sub(1), v.nominal_test_hours));
    let c = &v.best_config;
    w(&mut s, format!("Twin configuration picked on the tuning seeds: features `{}`, {} bins, window {}, lag {}, {} baseline. Classical monitors: error CUSUM (drift 0.5 σ, threshold {:.2} σ, μ = {:.4}, σ = {:.4}); innovation CUSUM bank (drift 0.5, threshold {:.2} on each whitened component and on the standardised NIS).\n", c.features, c.bins, c.window, c.lag, c.baseline, v.error_cusum.threshold, v.error_cusum.mean, v.error_cusum.std, v.innovation_threshold));
    w(&mut s, format!("Calibration, the same for the twin and the classical monitors, for {} false alarm(s) per hour: a Gumbel law fitted to the maxima of each statistic over blocks of three twin windows of {n_cal} calibration runs (the twin: Bonferroni over its statistics and channels), then every threshold raised by the smallest common factor ≥ 1 at which {n_ver} verification runs, held out of the fit, raise at most ⌊rate × their hours⌋ alarms. Factors needed: twin {:.2}, error CUSUM {:.2}, innovation CUSUM {:.2} (1 = the Gumbel threshold held). Baselines from {n_learn} learning runs; configuration chosen with {n_tune} nominal tuning runs.\n", v.target_far_per_hour, v.twin_threshold_factor, v.classical_threshold_factors[0], v.classical_threshold_factors[1]));
    failed_runs_section(&mut s, v);
    w(&mut s, "\n### Detection (severity 1)\n".into());
    w(&mut s, format!("Realised false alarms per hour on the {:.1} h of held-out nominal runs: twin {:.2}, error CUSUM {:.2}, innovation CUSUM {:.2}.\n", v.nominal_test_hours, v.far_per_hour.twin, v.far_per_hour.error_cusum, v.far_per_hour.innovation_cusum));
    w(&mut s, "| scenario | kind | detection: twin | error CUSUM | innovation CUSUM | median delay (s): twin [IQR] | error CUSUM | innovation CUSUM | lead τ (s) | Spearman ψ vs error | diagnosis accuracy |".into());
    w(
        &mut s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|".into(),
    );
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
    w(
        &mut s,
        "| scenario | severity | twin | error CUSUM | innovation CUSUM |".into(),
    );
    w(&mut s, "|---|---:|---|---|---|".into());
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
        "\n### Diagnosis (cause named for the twin's first alarm after the fault)\n\nTwo diagnosers, each a confusion-matrix row per injected fault: the paper's sign rules (`PaperRules`, at the alarm), and a learned one — the nearest centroid of the alarm's deviation signature (share of the next 100 cycles each channel × measure × direction is active), centroids from the tuning runs of each fault class, so it names its cause 100 cycles after the alarm.\n".into(),
    );
    w(
        &mut s,
        "| scenario | expected | paper rules (count) | accuracy | learned signature (count) | accuracy | measure that alarmed first (count) |".into(),
    );
    w(&mut s, "|---|---|---|---:|---|---:|---|".into());
    for r in &v.scenarios {
        let d: Vec<String> = r
            .details
            .diagnosed
            .iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect();
        let m: Vec<String> = r
            .details
            .first_measure
            .iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect();
        let l: Vec<String> = r
            .details
            .learned_diagnosed
            .iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect();
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                r.details.expected_cause,
                d.join(", "),
                r.diagnosis_accuracy.map_or("—".into(), pct),
                l.join(", "),
                r.details.learned_diagnosis_accuracy.map_or("—".into(), pct),
                m.join(", ")
            ),
        );
    }
    let a = &v.adapt_config;
    w(&mut s, format!("\n### Adaptation (severity 1)\n\nPer controller: post-fault RMSE mean ± std over the test seeds; largest error mean ± std; time outside the safety tube (|e| > {} {}) after the fault, mean ± std, with the number of runs that left it; divergences. Actions are clamped to their bounds, so input constraints hold by construction; the tube is the state constraint. The twin runs with the best fleet-baseline configuration (`{}`, {} bins, window {}, lag {}). Twin policies: the paper's laws (eqs. 7–12); re-identification of the mismatched parameter; twin-gated offset-free — the disturbance observer of the classical baseline, switched on at the twin's first alarm (the twin only times the classical remedy). Best twin policy (lowest post-fault RMSE relative to the fixed MPC's, averaged over the faults): `{}`.\n", v.tube, v.error_unit, a.features, a.bins, a.window, a.lag, v.best_policy_name));
    w(
        &mut s,
        "| scenario | fixed MPC | twin + paper | twin + reident | twin-gated offset-free | offset-free MPC (classical) |"
            .into(),
    );
    w(&mut s, "|---|---|---|---|---|---|".into());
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
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} | {} | {} |",
                r.name,
                cell("fixed"),
                cell("paper_policy"),
                cell("reident_policy"),
                cell("gated_offset_free"),
                cell("baseline_adaptive")
            ),
        );
    }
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
        w(&mut s, "Sensitivity: detection rate, delay and realised false-alarm rate against the window, one curve per bin count (default features and lag, fleet baseline; a gap is an uncalibrated configuration). Severity: detection rate of the three detectors at severities ¼, ½, 1. Runs: the first test seed of the first abrupt and the first gradual fault — tracking error against the tube, ψ per channel, and each detector's statistic over its threshold (orange lines: the twin's alarms; red: the fault).\n".into());
    }
    w(&mut s, format!("\n### Cost\n\nTwin (all channels, with detection) {:.2} µs per cycle when replaying the recorded test runs (a hot loop, not inside the control loop), against the MPC's {:.0} µs in the loop (medians of the per-run means): ratio {:.4}.\n", v.twin_us_per_cycle, v.mpc_us_per_cycle, v.twin_us_per_cycle / v.mpc_us_per_cycle));
    s.push_str(&verdict(v));
    s
}

/// Plain-language verdicts, computed from the numbers.
pub fn verdict(v: &Validation) -> String {
    let mut s = String::from("### Verdict\n\n");
    let worst = v
        .scenarios
        .iter()
        .min_by(|a, b| a.detection_rate.twin.total_cmp(&b.detection_rate.twin));
    let far_ok = v.far_per_hour.twin <= v.target_far_per_hour;
    if let Some(w) = worst {
        let met = w.detection_rate.twin >= 0.95 && far_ok;
        s.push_str(&format!("* **Detection ≥ 95 % at ≤ 1 false alarm per hour on every fault: {}.** Worst fault: {} at {}; realised false alarms {:.2}/h.\n", if met { "met" } else { "not met" }, w.name, pct(w.detection_rate.twin), v.far_per_hour.twin));
    }
    let mut abrupt = Vec::new();
    let mut gradual = Vec::new();
    for r in &v.scenarios {
        let best_classical = [
            r.median_delay_s.error_cusum,
            r.median_delay_s.innovation_cusum,
        ]
        .into_iter()
        .flatten()
        .fold(f64::INFINITY, f64::min);
        let t = r.median_delay_s.twin.unwrap_or(f64::INFINITY);
        if r.kind == "abrupt" {
            abrupt.push((r.name.clone(), t <= 1.5 * best_classical, t, best_classical));
        } else {
            let both = [
                r.median_delay_s.error_cusum,
                r.median_delay_s.innovation_cusum,
            ];
            gradual.push((
                r.name.clone(),
                both.iter().all(|d| d.is_none_or(|d| t < d)),
                t,
                best_classical,
            ));
        }
    }
    let list = |v: &[(String, bool, f64, f64)]| {
        v.iter()
            .map(|(n, ok, t, c)| {
                format!(
                    "{n} {} (twin {}, best classical {})",
                    if *ok { "yes" } else { "no" },
                    fmt_opt(t.is_finite().then_some(*t), 1),
                    fmt_opt(c.is_finite().then_some(*c), 1)
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    s.push_str(&format!(
        "* **Median delay within 1.5× of the best classical monitor on abrupt faults:** {}.\n",
        list(&abrupt)
    ));
    s.push_str(&format!(
        "* **Earlier than both classical monitors on gradual faults:** {}.\n",
        list(&gradual)
    ));
    let diag: Vec<String> = v
        .scenarios
        .iter()
        .map(|r| {
            format!(
                "{} {}",
                r.name,
                r.diagnosis_accuracy.map_or("—".into(), pct)
            )
        })
        .collect();
    let diag_ok = v
        .scenarios
        .iter()
        .all(|r| r.diagnosis_accuracy.is_some_and(|a| a >= 0.8));
    s.push_str(&format!(
        "* **Diagnosis names the fault class ≥ 80 % of the time — the paper's rules: {}** ({}).\n",
        if diag_ok { "met" } else { "not met" },
        diag.join(", ")
    ));
    let learned: Vec<String> = v
        .scenarios
        .iter()
        .map(|r| {
            format!(
                "{} {}",
                r.name,
                r.details.learned_diagnosis_accuracy.map_or("—".into(), pct)
            )
        })
        .collect();
    let learned_ok = v.scenarios.iter().all(|r| {
        r.details
            .learned_diagnosis_accuracy
            .is_some_and(|a| a >= 0.8)
    });
    s.push_str(&format!(
        "* **— the learned signature diagnosis (100 cycles after the alarm): {}** ({}).\n",
        if learned_ok { "met" } else { "not met" },
        learned.join(", ")
    ));
    let cuts: Vec<String> = v
        .scenarios
        .iter()
        .map(|r| {
            let cut = match (r.rmse_after_fault.fixed, r.rmse_after_fault.best_policy) {
                (Some(f), Some(b)) if f > 0.0 => format!("{:+.0} %", 100.0 * (b - f) / f),
                _ => "—".into(),
            };
            format!("{} {cut}", r.name)
        })
        .collect();
    let cut_ok = v.scenarios.iter().all(|r| matches!((r.rmse_after_fault.fixed, r.rmse_after_fault.best_policy), (Some(f), Some(b)) if b <= 0.7 * f));
    s.push_str(&format!("* **Adaptation cuts post-fault RMSE ≥ 30 % vs the fixed MPC: {}** (best policy `{}`: {}).\n", if cut_ok { "met" } else { "not met" }, v.best_policy_name, cuts.join(", ")));
    let leads: Vec<String> = v
        .scenarios
        .iter()
        .map(|r| format!("{} {}", r.name, fmt_opt(r.lead_time_s, 1)))
        .collect();
    s.push_str(&format!("* **Eq. 6 (entanglement falls before tracking degrades):** median lead of the twin's alarm over the error CUSUM's, s (positive = twin first): {}.\n", leads.join(", ")));
    let rho: Vec<String> = v
        .scenarios
        .iter()
        .map(|r| format!("{} {}", r.name, fmt_opt(r.spearman_psi_vs_error, 2)))
        .collect();
    s.push_str(&format!("* **Eq. 5 (performance follows the metrics):** median Spearman correlation of windowed ψ with windowed tracking RMSE (negative = ψ falls as the error grows): {}.\n", rho.join(", ")));
    s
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

/// Each twin measure's own detection figures.
fn measure_results(alarms: &[Alarms], tests: &[Stream], nominal_hours: f64) -> Vec<MeasureResult> {
    let mut names: Vec<String> = alarms
        .iter()
        .flat_map(|a| a.by_measure.iter().map(|m| m.0.clone()))
        .collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .map(|m| {
            let mut fa = 0usize;
            let mut runs = 0usize;
            let mut delays = Vec::new();
            for (a, st) in alarms.iter().zip(tests) {
                let t: &[f64] = a.by_measure.iter().find(|x| x.0 == m).map_or(&[], |x| &x.1);
                match st.fault_time_s {
                    None => fa += t.len(),
                    Some(tf) if st.severity == 1.0 => {
                        runs += 1;
                        if let Some(&x) = t.iter().find(|&&x| x >= tf) {
                            delays.push(x - tf);
                        }
                    }
                    Some(_) => {}
                }
            }
            MeasureResult {
                far_per_hour: fa as f64 / nominal_hours,
                detection_rate: delays.len() as f64 / runs.max(1) as f64,
                median_delay_s: infotwin::report::median(&delays),
                measure: m,
            }
        })
        .collect()
}

/// The table of every configuration.
fn config_table(s: &mut String, v: &Validation) {
    s.push_str("A configuration is \"not calibrated\" when its calibration runs hold fewer than 5 blocks of three windows: it then never alarms, and its zeros mean nothing. `per_run`: the baseline is learned on the first part of the monitored run itself (before the fault), thresholds from the fleet's calibration. Threshold factor: what the verification runs raised the Gumbel thresholds by.\n\n");
    s.push_str("| features | bins | window | lag | baseline | false alarms / h | detection rate | median delay (s) | tuning detection | tuning delay (s) | tuning false alarms | threshold factor |\n");
    s.push_str("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|\n");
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
    s.push_str("| measure | firing events / h (nominal) | detection rate | median delay (s) |\n|---|---:|---:|---:|\n");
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

/// The `validate` subcommand of an example: runs the study, writes `validation.md` next to
/// `validation.json`, and with `write_doc` this plant's section (and the real-data section,
/// if present) of `docs/VALIDATION.md`. `command` is the command line named in the doc.
pub fn cli(
    plan: &Plan,
    st: &Settings,
    command: &str,
    write_doc: bool,
    quiet: bool,
) -> Result<(), Box<dyn Error + Send + Sync>> {
    let result = run(plan, st, quiet)?;
    let md = markdown(&result, command);
    std::fs::write(st.out.join("validation.md"), &md)?;
    if write_doc {
        let doc = Path::new("docs/VALIDATION.md");
        let figures = Path::new("docs/figures");
        std::fs::create_dir_all(figures)?;
        for f in &result.figures {
            let name = Path::new(f).file_name().ok_or("figure without a name")?;
            std::fs::copy(st.out.join(f), figures.join(name))?;
        }
        write_doc_section(doc, plan.plant, &md)?;
        include_real_data(doc)?;
    }
    if !quiet {
        println!("{}", verdict(&result));
        println!("wrote {}", st.out.join("validation.json").display());
    }
    Ok(())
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

How the study works: every seed × scenario × severity is simulated once with the fixed MPC
and recorded (optimizer inputs, actions, tracking error, whitened Kalman innovations); every
detector configuration is then trained, calibrated and scored on the recorded streams. Bin
edges come from one nominal training run and baselines from ten (fleet), or from the first
part of the monitored run itself (per-run). Thresholds, the twin's and the classical
monitors' alike, are calibrated to one false alarm per hour in two stages: a Gumbel law on
block maxima of twenty calibration runs, then the smallest common factor raising them until
120 verification runs held out of the fit raise at most ⌊rate × their hours⌋ alarms. The
twin's configuration is picked on five tuning seeds per fault and twenty nominal tuning runs
(among calibrated configurations: within the false-alarm budget on the nominal tuning runs,
then highest detection rate, then shortest delay, then fewest false alarms); every number in the tables comes from separate test seeds, with four
held-out nominal test runs per fault test seed to measure the false-alarm rate. ψ and the
tracking error are compared (eq. 5) over the same sliding window, sampled every quarter
window. Alarms closer than 100 cycles count as one. Only the adaptation comparison runs
closed loops of its own (test seeds, severity 1).
";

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
fn run_figure(
    plan: &Plan,
    cfg: &TwinConfig,
    b: &Baseline,
    classical: &Classical,
    s: &Stream,
    path: &Path,
) -> Result<(), Box<dyn Error + Send + Sync>> {
    use infotwin::report::{Figure, Marker, Panel, Series};
    let n = s.len();
    let dt = plan.dt_s;
    let nch = b.channels.len();
    let mut psi = vec![vec![f64::NAN; n]; nch];
    let mut twin_ratio = vec![f64::NAN; n];
    let mut alarms = Vec::new();
    replay(plan, cfg, b, s, |k, twin: &Twin| {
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
    let mut ic = InnovationCusum::new(s.nw, 0.5, h, 0.5, h)?;
    let eye = identity(s.nw);
    let inn_ratio: Vec<f64> = (0..n)
        .map(|k| {
            ic.update(&s.whitened[k * s.nw..(k + 1) * s.nw], &eye);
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
        .map(|c| c.0.to_string())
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
                    plan.plant, s.scenario, s.severity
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
        .fault_time(s.fault_time_s)
        .markers(
            merge(&alarms, MERGE_CYCLES as f64 * dt)
                .into_iter()
                .map(Marker::detection),
        );
    fig.write_svg(path)?;
    Ok(())
}

/// The study's figures, into `dir`: the sensitivity sweep, detection by severity, and one
/// recorded test run of the first abrupt and the first gradual fault. Returns the file names.
fn summary_figures(
    v: &Validation,
    dir: &Path,
) -> Result<Vec<String>, Box<dyn Error + Send + Sync>> {
    use infotwin::report::{Figure, Panel, Series};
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
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A detector whose run `i` alarms once per unit its maximum exceeds the factor:
    /// `floor(max / c)` alarms when `max ≥ c` (more alarms for a larger excess).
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
        // nothing reaches 1: the Gumbel thresholds hold
        assert_eq!(margin(&[0.5, 0.9], 0, count(&[0.5, 0.9])), 1.0);
        // zero alarms allowed: just above the largest maximum
        let c = margin(&maxima, 0, count(&maxima));
        assert!(c > 3.5 && c < 3.5 * (1.0 + 1e-6), "{c}");
        // one alarm allowed: the run at 3.5 may alarm once, which needs c > 1.75 (the
        // count decides, not the number of runs)
        let c = margin(&maxima, 1, count(&maxima));
        assert!(count(&maxima)(c, &[0, 1, 2, 3, 4]) <= 1);
        assert!((c - 1.75).abs() < 0.01, "{c}");
        // every run allowed to alarm many times: no margin
        assert_eq!(margin(&maxima, 100, count(&maxima)), 1.0);
    }

    #[test]
    fn clipping_keeps_nan_as_nothing_to_draw() {
        let c = clip(&[f64::NAN, 0.5, 7.0]);
        assert!(c[0].is_nan());
        assert_eq!(&c[1..], &[0.5, RATIO_CLIP]);
    }

    #[test]
    fn seconds_outside_counts_from_the_onset_and_treats_nan_as_outside() {
        let e = [0.0, 5.0, 5.0, 0.1, f64::NAN, 0.1];
        assert_eq!(seconds_outside(&e, 1.0, 0.5, 0.0), 1.5);
        assert_eq!(seconds_outside(&e, 1.0, 0.5, 1.0), 1.0);
        assert_eq!(seconds_outside(&e, 10.0, 0.5, 0.0), 0.5);
    }
}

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
use infotwin::classical::{calibrate_gumbel, Cusum, CusumConfig, InnovationCusum};
use infotwin::discretize::NonUniform;
use infotwin::metrics::Estimator;
use infotwin::twin::{Baseline, ChannelSpec, Twin, TwinChannel};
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
/// `(rmse after fault, max error, diverged)` of an adapting loop.
pub type AdaptOutcome = (Option<f64>, f64, bool);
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
    /// `"fleet"` (10 learning + 10 calibration runs) or `"single"` (1 + 1).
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
    /// A smoke run of the machinery (for tests): 3 learning and 3 calibration runs, 1 tuning
    /// seed, 2 configurations.
    pub quick: bool,
}

/// Alarm times closer than this many cycles count as one alarm.
const MERGE_CYCLES: usize = 100;
/// Seeds of the training runs (edges, learning, calibration) and of the tuning runs.
const EDGE_SEED: u64 = 50_000;
const LEARN_SEEDS: std::ops::Range<u64> = 50_001..50_011;
const CALIBRATION_SEEDS: std::ops::Range<u64> = 50_011..50_021;
const TUNING_SEEDS: std::ops::Range<u64> = 60_000..60_005;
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

/// Learns and calibrates a baseline for `cfg` on the training streams.
fn train(
    plan: &Plan,
    cfg: &TwinConfig,
    train: &Training,
    far: f64,
) -> Result<Baseline, Box<dyn Error + Send + Sync>> {
    let mut twin = Twin::new(channels(plan, cfg, &train.edges)?, plan.dt_s);
    let (learn, cal) = if cfg.baseline == "single" {
        (&train.learn[..1], &train.calibrate[..1])
    } else {
        (&train.learn[..], &train.calibrate[..])
    };
    twin.start_learning();
    for s in learn {
        feed(&mut twin, s, plan.dt_s, |_, _| {})?;
        twin.end_run();
    }
    twin.finish_learning(0.5)?;
    twin.start_calibration()?;
    for s in cal {
        feed(&mut twin, s, plan.dt_s, |_, _| {})?;
        twin.end_run();
    }
    Ok(twin.finish_calibration(far)?.clone())
}

/// Runs a trained twin over a stream.
fn twin_alarms(
    plan: &Plan,
    cfg: &TwinConfig,
    b: &Baseline,
    s: &Stream,
) -> Result<Alarms, Box<dyn Error + Send + Sync>> {
    let mut twin = Twin::new(channels_of(plan, cfg, b)?, plan.dt_s);
    twin.set_baseline(b.clone())?;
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
    let mut pairs = Vec::new();
    let clock = std::time::Instant::now();
    for k in 0..s.len() {
        let r = twin.push(
            k as f64 * dt,
            &s.inputs[k * s.ni..(k + 1) * s.ni],
            &s.actions[k * s.na..(k + 1) * s.na],
        )?;
        for d in &r.detections {
            raw.push((
                d.deviation.time_s,
                d.cause.name().to_string(),
                d.deviation.metric.name().to_string(),
            ));
        }
        let psi = r.metrics.iter().map(|m| m.psi).sum::<f64>() / r.metrics.len().max(1) as f64;
        let e = s.error[k];
        cum.push(cum[k] + if e.is_finite() { e * e } else { 0.0 });
        if k + 1 >= w + cfg.lag && (k + 1) % step == 0 {
            pairs.push((psi, ((cum[k + 1] - cum[k + 1 - w]) / w as f64).sqrt()));
        }
        let t = k as f64 * dt;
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
    }
    let us_per_cycle = clock.elapsed().as_secs_f64() * 1e6 / s.len().max(1) as f64;
    let mut a = Alarms {
        psi_vs_error: pairs,
        us_per_cycle,
        by_measure: firing.into_iter().map(|(m, t, _)| (m, t)).collect(),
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
    innovation_threshold: f64,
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

/// The classical monitors' thresholds, calibrated like the twin's: Gumbel law on the maxima
/// of their statistics over blocks of three twin windows of the calibration runs.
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
    error.threshold = calibrate_gumbel(&paths, block, dt, far)?;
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
    let innovation_threshold = calibrate_gumbel(&paths, block, dt, far)?;
    Ok(Classical {
        error,
        innovation_threshold,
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
    /// Twin + the better of the two policies (named in `best_policy_name`).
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
    /// Mean largest tracking error per controller.
    pub max_error: Vec<(String, Option<f64>)>,
    /// Divergences per controller.
    pub divergences: Vec<(String, usize)>,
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
    /// The policy with the lower mean post-fault RMSE over all faults.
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
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&st.out)?;
    // 1. record: training, tuning, test
    let (n_learn, n_tune) = if st.quick {
        (3, 1)
    } else {
        (LEARN_SEEDS.count(), TUNING_SEEDS.count())
    };
    let learn_seeds = LEARN_SEEDS.start..LEARN_SEEDS.start + n_learn as u64;
    let calibration_seeds = CALIBRATION_SEEDS.start..CALIBRATION_SEEDS.start + n_learn as u64;
    let tuning_seeds = TUNING_SEEDS.start..TUNING_SEEDS.start + n_tune as u64;
    let mut jobs: Vec<(String, f64, u64)> = Vec::new();
    jobs.push(("nominal".into(), 0.0, EDGE_SEED));
    for s in learn_seeds.chain(calibration_seeds) {
        jobs.push(("nominal".into(), 0.0, s));
    }
    for &(f, _, _) in &plan.faults {
        for s in tuning_seeds.clone() {
            jobs.push((f.into(), 1.0, s));
        }
    }
    // nominal tuning runs: the false alarms a configuration raises off the test seeds
    for s in tuning_seeds.clone() {
        jobs.push(("nominal".into(), 0.0, s));
    }
    let test: std::ops::Range<u64> = st.seed_start..st.seed_start + st.seeds;
    for s in test.clone() {
        jobs.push(("nominal".into(), 0.0, s));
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
    let streams: Vec<Stream> = jobs
        .par_iter()
        .map(|(sc, sv, seed)| {
            let r = (plan.record)(sc, *sv, *seed);
            pb.inc(1);
            r
        })
        .collect::<Result<_, String>>()?;
    pb.finish();
    let mut it = streams.into_iter();
    let edges = it.next().ok_or("no streams")?;
    let learn: Vec<Stream> = it.by_ref().take(n_learn).collect();
    let calibrate: Vec<Stream> = it.by_ref().take(n_learn).collect();
    let tuning: Vec<Stream> = it.by_ref().take(plan.faults.len() * n_tune).collect();
    let tuning_nominal: Vec<Stream> = it.by_ref().take(n_tune).collect();
    let tests: Vec<Stream> = it.collect();
    let training = Training {
        edges,
        learn,
        calibrate,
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
    configs.push(base(f0, 6, plan.window, plan.lag, "single"));
    for f in &plan.features[1..] {
        configs.push(base(f.name, 6, plan.window, plan.lag, "fleet"));
    }
    if st.quick {
        configs = vec![
            base(f0, 6, plan.window, plan.lag, "fleet"),
            base(f0, 3, plan.window, plan.lag, "single"),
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
    type Scored = (ConfigResult, Baseline, Vec<Alarms>);
    let attempts: Vec<Result<Scored, String>> = configs
        .par_iter()
        .map(|cfg| -> Result<_, String> {
            let e = |e: Box<dyn Error + Send + Sync>| format!("{cfg:?}: {e}");
            let b = train(plan, cfg, &training, st.far_per_hour).map_err(e)?;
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
                },
                b,
                test_alarms,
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
    // best: among calibrated configurations, the fewest false alarms on the nominal tuning
    // runs, then the highest tuning detection rate, then the shortest tuning delay
    let key = |r: &ConfigResult| {
        (
            std::cmp::Reverse(r.tuning_false_alarms),
            r.tuning_detection_rate,
            -r.tuning_median_delay_s.unwrap_or(f64::INFINITY),
        )
    };
    let best = (0..scored.len())
        .filter(|&i| scored[i].0.calibrated)
        .max_by(|&a, &b| {
            let (x, y) = (key(&scored[a].0), key(&scored[b].0));
            x.0.cmp(&y.0)
                .then(x.1.total_cmp(&y.1))
                .then(x.2.total_cmp(&y.2))
        })
        .ok_or("no calibrated configuration")?;
    let (best_cfg, best_baseline, best_alarms) = (
        scored[best].0.config.clone(),
        scored[best].1.clone(),
        &scored[best].2,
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
            for a in [Adapt::Paper, Adapt::Reident, Adapt::Classical] {
                ajobs.push((f, s, a));
            }
        }
    }
    let pb = bar(
        ajobs.len(),
        &format!("{}: adapting loops", plan.plant),
        quiet,
    );
    let adapted: Vec<(Option<f64>, f64, bool)> = ajobs
        .par_iter()
        .map(|(f, s, a)| {
            let r = (plan.adapt)(f, *s, *a, &best_baseline, &best_cfg);
            pb.inc(1);
            r
        })
        .collect::<Result<_, String>>()?;
    pb.finish();

    // 5. per scenario
    let mut scenarios = Vec::new();
    let mut policy_means = [0.0f64; 2];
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
            if let Some(r) = spearman(&t.psi_vs_error) {
                rhos.push(r);
            }
        }
        // adaptation
        let fixed: Vec<f64> = ss.iter().filter_map(|s| s.rmse_after_fault).collect();
        let mut rmse = vec![("fixed".to_string(), mean_std(&fixed))];
        let mut max_error = vec![(
            "fixed".to_string(),
            mean_std(&ss.iter().map(|s| s.max_error).collect::<Vec<_>>()).map(|m| m.mean),
        )];
        let mut divergences = vec![(
            "fixed".to_string(),
            ss.iter().filter(|s| s.diverged).count(),
        )];
        let mut means = Vec::new();
        for (a, label) in [
            (Adapt::Paper, "paper_policy"),
            (Adapt::Reident, "reident_policy"),
            (Adapt::Classical, "baseline_adaptive"),
        ] {
            let rs: Vec<&(Option<f64>, f64, bool)> = ajobs
                .iter()
                .zip(&adapted)
                .filter(|((f, _, x), _)| *f == name && *x == a)
                .map(|(_, r)| r)
                .collect();
            let v: Vec<f64> = rs.iter().filter_map(|r| r.0).collect();
            let ms = mean_std(&v);
            means.push(ms.map(|m| m.mean));
            rmse.push((label.to_string(), ms));
            max_error.push((
                label.to_string(),
                mean_std(&rs.iter().map(|r| r.1).collect::<Vec<_>>()).map(|m| m.mean),
            ));
            divergences.push((label.to_string(), rs.iter().filter(|r| r.2).count()));
        }
        policy_means[0] += means[0].unwrap_or(f64::NAN);
        policy_means[1] += means[1].unwrap_or(f64::NAN);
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
                baseline_adaptive: means[2],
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
            },
        });
        let _ = means[1];
    }
    let best_is_paper =
        policy_means[1].partial_cmp(&policy_means[0]) != Some(std::cmp::Ordering::Less);
    let best_policy_name = if best_is_paper { "paper" } else { "reident" }.to_string();
    for s in &mut scenarios {
        let key = if best_is_paper {
            "paper_policy"
        } else {
            "reident_policy"
        };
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
    let v = Validation {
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
        best_policy_name,
        configs: scored.iter().map(|s| s.0.clone()).collect(),
        measures,
        failed_configs,
        error_cusum: classical.error,
        innovation_threshold: classical.innovation_threshold,
        twin_us_per_cycle: infotwin::report::median(&monitor_twin_us).unwrap_or(f64::NAN),
        mpc_us_per_cycle: infotwin::report::median(&mpc_us).unwrap_or(f64::NAN),
        target_far_per_hour: st.far_per_hour,
        wall_s: t0.elapsed().as_secs_f64(),
        loops: jobs.len() + ajobs.len(),
    };
    infotwin::report::write_json(st.out.join("validation.json"), &v)?;
    Ok(v)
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
    w(&mut s, format!("Command: `{command}` — {} closed loops, {:.0} s wall time on the development machine (2 cores). Test seeds {}–{} per scenario and severity; training and tuning seeds are disjoint from them.\n", v.loops, v.wall_s, v.seed_start, v.seed_start + v.seeds - 1));
    let c = &v.best_config;
    w(&mut s, format!("Twin configuration picked on the tuning seeds: features `{}`, {} bins, window {}, lag {}, {} baseline. Classical monitors: error CUSUM (drift 0.5 σ, threshold {:.2} σ, μ = {:.4}, σ = {:.4}); innovation CUSUM bank (drift 0.5, threshold {:.2} on each whitened component and on the standardised NIS). All thresholds, the twin's and the classical monitors', are calibrated the same way: a Gumbel law fitted to the maxima of each statistic over blocks of three twin windows of the ten calibration runs, set for {} false alarm(s) per hour.\n", c.features, c.bins, c.window, c.lag, c.baseline, v.error_cusum.threshold, v.error_cusum.mean, v.error_cusum.std, v.innovation_threshold, v.target_far_per_hour));
    w(&mut s, "### Detection (severity 1)\n".into());
    w(&mut s, format!("Realised false alarms per hour on the held-out nominal runs: twin {:.2}, error CUSUM {:.2}, innovation CUSUM {:.2}.\n", v.far_per_hour.twin, v.far_per_hour.error_cusum, v.far_per_hour.innovation_cusum));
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
        "\n### Diagnosis (cause named by the twin's first alarm after the fault)\n".into(),
    );
    w(
        &mut s,
        "| scenario | expected | diagnosed (count) | measure that alarmed first (count) |".into(),
    );
    w(&mut s, "|---|---|---|---|".into());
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
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} |",
                r.name,
                r.details.expected_cause,
                d.join(", "),
                m.join(", ")
            ),
        );
    }
    w(&mut s, format!("\n### Adaptation (severity 1): post-fault RMSE mean ± std, mean max error, divergences\n\nBest twin policy over all faults: `{}`.\n", v.best_policy_name));
    w(
        &mut s,
        "| scenario | fixed MPC | twin + paper | twin + reident | offset-free MPC (classical) |"
            .into(),
    );
    w(&mut s, "|---|---|---|---|---|".into());
    for r in &v.scenarios {
        let cell = |k: &str| {
            let m = r.details.rmse.iter().find(|x| x.0 == k).and_then(|x| x.1);
            let mx = r
                .details
                .max_error
                .iter()
                .find(|x| x.0 == k)
                .and_then(|x| x.1);
            let dv = r
                .details
                .divergences
                .iter()
                .find(|x| x.0 == k)
                .map_or(0, |x| x.1);
            format!(
                "{} (max {}, div {dv})",
                m.map_or("—".into(), |m| format!("{:.4} ± {:.4}", m.mean, m.std)),
                fmt_opt(mx, 3)
            )
        };
        w(
            &mut s,
            format!(
                "| {} | {} | {} | {} | {} |",
                r.name,
                cell("fixed"),
                cell("paper_policy"),
                cell("reident_policy"),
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
        "* **Diagnosis names the fault class ≥ 80 % of the time: {}** ({}).\n",
        if diag_ok { "met" } else { "not met" },
        diag.join(", ")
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
    s.push_str("A configuration is \"not calibrated\" when its calibration runs hold fewer than 5 blocks of three windows: it then never alarms, and its zeros mean nothing.\n\n");
    s.push_str("| features | bins | window | lag | baseline | false alarms / h | detection rate | median delay (s) | tuning detection | tuning delay (s) | tuning false alarms |\n");
    s.push_str("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|\n");
    for r in &v.configs {
        let c = &r.config;
        let head = format!(
            "| {} | {} | {} | {} | {} |",
            c.features, c.bins, c.window, c.lag, c.baseline
        );
        if r.calibrated {
            s.push_str(&format!(
                "{head} {:.2} | {} | {} | {} | {} | {} |\n",
                r.far_per_hour,
                pct(r.detection_rate),
                fmt_opt(r.median_delay_s, 2),
                pct(r.tuning_detection_rate),
                fmt_opt(r.tuning_median_delay_s, 2),
                r.tuning_false_alarms
            ));
        } else {
            s.push_str(&format!("{head} not calibrated | | | | | |\n"));
        }
    }
    for (c, e) in &v.failed_configs {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | not trained: {} | | | | | |\n",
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
section is replaced when its study is rerun.

How the study works: every seed × scenario × severity is simulated once with the fixed MPC
and recorded (optimizer inputs, actions, tracking error, whitened Kalman innovations); every
detector configuration is then trained, calibrated and scored on the recorded streams. Bin
edges come from one nominal training run, baselines from ten, thresholds (twin and classical
alike) from ten more, calibrated to one false alarm per hour; the twin's configuration is
picked on five tuning seeds per fault and five nominal tuning runs (among calibrated
configurations: fewest false alarms on the nominal tuning runs, then highest detection rate,
then shortest delay); every number in the tables comes from separate test seeds. ψ and the
tracking error are compared (eq. 5) over the same sliding window, sampled every quarter
window. Alarms closer than 100 cycles count as one. Only the adaptation comparison runs closed
loops of its own (test seeds, severity 1).
";

//! The study's use of the library's fit and scoring: a configuration becomes a
//! [`FitSpec`] and is fitted by [`fit::fit`]; a fitted twin is replayed over a recording and
//! its alarms collected by [`TwinAlarms`]; the classical monitors are verified by
//! [`verification_factor`] like the twin.
//!
//! One piece stays here: the **per-run baseline** configurations (a baseline learned on the
//! first [`Spec::per_run_learn_s`] of each monitored run, thresholds shared by the fleet).
//! [`fit::fit`] calibrates and verifies every statistic against the *fleet* baseline; a
//! per-run configuration's thresholds must be calibrated and verified against the per-run
//! baselines its runs will actually use, which the library's pipeline cannot express. Its
//! edges and learning baseline still come from [`fit::fit`]; only its calibration and
//! verification ([`per_run_thresholds`]) are done here, with the library's
//! [`Calibrator`] and [`verification_factor`].

use std::error::Error;

use serde::{Deserialize, Serialize};

use super::Spec;
use crate::classical::{calibrate_gumbel, Cusum, CusumSettings, InnovationCusum};
use crate::fit::{
    self, hours, threshold_ratio, verification_factor, FitData, FitSpec, FittedTwin, Recording,
    VerificationRecord,
};
use crate::metrics::EntropyEstimator;
use crate::score::{Alarms, FirstAlarmSignature, ScoreError, TwinAlarms};
use crate::twin::{Baseline, Calibrator, ChannelSpec, Twin};

pub(crate) type BoxError = Box<dyn Error + Send + Sync>;

/// Alarm times closer than this many cycles count as one alarm; also the learned diagnosis'
/// signature window.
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

impl TwinConfig {
    fn per_run(&self) -> bool {
        self.baseline == "per_run"
    }
}

/// The merge gap of the study, s.
pub(crate) fn gap_s(spec: &Spec) -> f64 {
    MERGE_CYCLES as f64 * spec.dt_s
}

/// The nominal recordings the twins and classical monitors are fitted on, by role.
pub(crate) type Training = FitData;

/// The [`FitSpec`] of a configuration: one channel per (name, S, A) of its feature set, the
/// study's merge gap and target rate, and verification on the given hours.
///
/// The study verifies on fewer hours than [`fit::nominal_hours_needed`] asks for (its seed
/// roles are fixed: e.g. 120 one-minute runs, 2 h, where 1/h asks for 3 h): the verification
/// hours it has are accepted explicitly (`min_verification_hours`, recorded in the fit).
pub(crate) fn fit_spec(
    spec: &Spec,
    cfg: &TwinConfig,
    far_per_hour: f64,
    verification_hours: f64,
) -> Result<FitSpec, BoxError> {
    let f = spec
        .features
        .iter()
        .find(|f| f.name == cfg.features)
        .ok_or("unknown feature set")?;
    let channels = f
        .channels
        .iter()
        .map(|(name, s, a)| ChannelSpec {
            name: name.clone(),
            s_features: vec![*s],
            a_features: vec![*a],
            lag: cfg.lag,
            window: cfg.window,
            estimator: EntropyEstimator::MillerMadow,
        })
        .collect();
    let mut fs = FitSpec::new(spec.dt_s, channels, cfg.bins);
    fs.far_per_hour = far_per_hour;
    fs.merge_gap_cycles = MERGE_CYCLES;
    fs.min_verification_hours = Some(verification_hours);
    Ok(fs)
}

/// Fits `cfg` on the training recordings: [`fit::fit`] for a fleet baseline; for a per-run
/// one, [`fit::fit`] on the first learning run (edges and the template baseline), then
/// [`per_run_thresholds`]. The verification factor is `verification.factor` of the result.
pub(crate) fn train(
    spec: &Spec,
    cfg: &TwinConfig,
    train: &Training,
    far: f64,
) -> Result<FittedTwin, BoxError> {
    let mut fs = fit_spec(spec, cfg, far, hours(&train.verification))?;
    if !cfg.per_run() {
        return Ok(fit::fit(&fs, train)?);
    }
    fs.verify = false;
    let data = FitData {
        edges: train.edges.clone(),
        learning: train.learning.iter().take(1).cloned().collect(),
        calibration: train.calibration.clone(),
        verification: Vec::new(),
    };
    let mut fitted = fit::fit(&fs, &data)?;
    per_run_thresholds(spec, &mut fitted, train, far)?;
    Ok(fitted)
}

/// Replays `rec` through a twin learned on its own first [`Spec::per_run_learn_s`] seconds
/// with the thresholds of `thresholds` (none: monitored uncalibrated), calling `each(k, twin)`
/// after every monitored cycle `k`.
fn replay_per_run(
    spec: &Spec,
    fitted: &FittedTwin,
    thresholds: &Baseline,
    rec: &Recording,
    mut each: impl FnMut(usize, &Twin),
) -> Result<(), BoxError> {
    rec.validate()?;
    let mut twin = fitted.bare_twin()?;
    twin.allow_uncalibrated(true);
    twin.start_learning();
    let learn_until = ((spec.per_run_learn_s / spec.dt_s).round() as usize).max(1);
    for k in 0..rec.len() {
        if k == learn_until {
            let mut own = twin.finish_learning(fitted.smoothing)?.clone();
            own.copy_thresholds_from(thresholds)?;
            twin.set_baseline(own)?;
        }
        let (Some(x), Some(u)) = (rec.inputs_at(k), rec.actions_at(k)) else {
            return Err("cycle past the end of the recording".into());
        };
        twin.push(rec.time_s(k), x, u)?;
        if k >= learn_until {
            each(k, &twin);
        }
    }
    Ok(())
}

/// Replays `rec` through the twin of `cfg` fitted as `fitted` (its fleet baseline, or a
/// per-run one with its thresholds), calling `each(k, twin)` after every monitored cycle.
pub(crate) fn monitor(
    spec: &Spec,
    cfg: &TwinConfig,
    fitted: &FittedTwin,
    rec: &Recording,
    each: impl FnMut(usize, &Twin),
) -> Result<(), BoxError> {
    if cfg.per_run() {
        return replay_per_run(spec, fitted, &fitted.baseline(), rec, each);
    }
    let mut twin = Twin::from_fitted(fitted)?;
    fit::replay(&mut twin, rec, each)?;
    Ok(())
}

/// `fitted` with every threshold multiplied by `factor` (a point of its operating
/// characteristic; 1 is the calibrated twin).
pub(crate) fn scaled(fitted: &FittedTwin, factor: f64) -> Result<FittedTwin, BoxError> {
    let mut b = fitted.baseline();
    b.scale_thresholds(factor)?;
    let mut out = fitted.clone();
    for (c, t) in out.channels.iter_mut().zip(&b.channels) {
        c.thresholds = t.thresholds;
    }
    Ok(out)
}

/// The merged alarm times of `cfg` fitted as `fitted` on `rec`.
pub(crate) fn twin_times(
    spec: &Spec,
    cfg: &TwinConfig,
    fitted: &FittedTwin,
    rec: &Recording,
) -> Result<Vec<f64>, BoxError> {
    let mut col = TwinAlarms::new(gap_s(spec))?;
    monitor(spec, cfg, fitted, rec, |_, t| col.observe(t.report()))?;
    Ok(col.into_alarms().times())
}

/// A baseline with every threshold removed.
fn without_thresholds(mut b: Baseline) -> Baseline {
    for c in &mut b.channels {
        c.thresholds = Default::default();
    }
    b
}

/// The per-run configuration's thresholds: a Gumbel law per statistic on the calibration
/// runs monitored with their own per-run baselines, raised by the smallest common factor at
/// which the verification runs, monitored likewise, raise at most `floor(far × hours)`
/// merged alarms. Written into `fitted` with its verification record.
fn per_run_thresholds(
    spec: &Spec,
    fitted: &mut FittedTwin,
    train: &Training,
    far: f64,
) -> Result<(), BoxError> {
    let dt = spec.dt_s;
    let bare = without_thresholds(fitted.baseline());
    let window = fitted.channels.iter().map(|c| c.window).max().unwrap_or(1);
    let mut cal = Calibrator::new(bare.channels.len(), fitted.block_windows * window);
    for r in &train.calibration {
        replay_per_run(spec, fitted, &bare, r, |_, t| cal.record(t.detectors()))?;
        cal.end_run();
    }
    let mut template = bare.clone();
    cal.apply(&mut template, far, dt);
    let runs = &train.verification;
    let mut maxima = Vec::with_capacity(runs.len());
    for r in runs {
        let mut m = f64::NEG_INFINITY;
        replay_per_run(spec, fitted, &bare, r, |_, t| {
            m = m.max(threshold_ratio(t.detectors(), &template));
        })?;
        maxima.push(m);
    }
    let count = |c: f64, idx: &[usize]| -> u64 {
        let mut b = template.clone();
        if b.scale_thresholds(c).is_err() {
            return u64::MAX;
        }
        idx.iter()
            .map(|&i| {
                let mut col = TwinAlarms::new(gap_s(spec)).map_err(BoxError::from)?;
                replay_per_run(spec, fitted, &b, &runs[i], |_, t| col.observe(t.report()))?;
                Ok::<u64, BoxError>(col.alarms().len() as u64)
            })
            .map(|n| n.unwrap_or(u64::MAX))
            .fold(0u64, u64::saturating_add)
    };
    let h = hours(runs);
    let allowed = (far * h).floor() as u64;
    let factor = verification_factor(&maxima, allowed, &count);
    let all: Vec<usize> = (0..runs.len()).collect();
    let alarms_at_calibration = count(1.0, &all);
    let alarms = count(factor, &all);
    template.scale_thresholds(factor)?;
    for (c, b) in fitted.channels.iter_mut().zip(&template.channels) {
        c.thresholds = b.thresholds;
    }
    fitted.verification = VerificationRecord {
        skipped: false,
        runs: runs.len(),
        hours: h,
        hours_needed: h,
        min_hours: Some(h),
        allowed_alarms: allowed,
        alarms_at_calibration,
        alarms,
        factor,
    };
    Ok(())
}

/// Whether a fitted twin has any threshold.
pub(crate) fn is_calibrated(fitted: &FittedTwin) -> bool {
    fitted
        .channels
        .iter()
        .any(|c| c.thresholds.iter().flatten().any(Option::is_some))
}

/// A fitted twin's run over one recording.
#[derive(Clone, Debug, Default)]
pub(crate) struct TwinRun {
    /// Merged alarm events, with the cause and measure named at each.
    pub alarms: Alarms,
    /// Windowed mean ψ and windowed tracking RMSE, per sample.
    pub psi_vs_error: Vec<(f64, f64)>,
    /// Twin time per cycle in the replay, µs.
    pub us_per_cycle: f64,
    /// Per twin measure: the times it started firing (any channel, any test), merged.
    pub by_measure: Vec<(String, Vec<f64>)>,
    /// The deviation signature ([`SignatureWindow`], [`MERGE_CYCLES`] cycles) of the first
    /// alarm at or after the fault's onset (fault runs whose window completes only).
    pub signature: Option<Vec<f64>>,
}

/// The study's measures beside the alarms: ψ against the tracking error, and when each
/// measure started firing.
struct Measures {
    window: usize,
    step: usize,
    lag: usize,
    gap_s: f64,
    /// Cumulative squared tracking error.
    cum: Vec<f64>,
    pairs: Vec<(f64, f64)>,
    /// (measure, start times, last time firing).
    firing: Vec<(String, Vec<f64>, f64)>,
}

impl Measures {
    fn new(cfg: &TwinConfig, gap_s: f64, error: &[f64]) -> Self {
        let mut cum = Vec::with_capacity(error.len() + 1);
        cum.push(0.0);
        for e in error {
            let last = *cum.last().unwrap_or(&0.0);
            cum.push(last + if e.is_finite() { e * e } else { 0.0 });
        }
        Measures {
            window: cfg.window,
            step: (cfg.window / 4).max(1),
            lag: cfg.lag,
            gap_s,
            cum,
            pairs: Vec::new(),
            firing: Vec::new(),
        }
    }

    fn observe(&mut self, k: usize, t: f64, twin: &Twin) {
        let r = twin.report();
        let w = self.window;
        let psi = r.metrics.iter().map(|m| m.psi).sum::<f64>() / r.metrics.len().max(1) as f64;
        if k + 1 >= w + self.lag && (k + 1) % self.step == 0 && k + 1 < self.cum.len() {
            let rmse = ((self.cum[k + 1] - self.cum[k + 1 - w]) / w as f64).sqrt();
            self.pairs.push((psi, rmse));
        }
        for det in twin.detectors() {
            for dev in det.active() {
                let name = dev.metric.name();
                let slot = match self.firing.iter().position(|m| m.0 == name) {
                    Some(i) => i,
                    None => {
                        self.firing
                            .push((name.to_string(), Vec::new(), f64::NEG_INFINITY));
                        self.firing.len() - 1
                    }
                };
                let f = &mut self.firing[slot];
                if t - f.2 > self.gap_s {
                    f.1.push(t);
                }
                f.2 = t;
            }
        }
    }
}

/// Runs a fitted twin over a recording: its merged alarms ([`TwinAlarms`]), the signature of
/// its first alarm at or after the onset, and the study's measures.
pub(crate) fn twin_run(
    spec: &Spec,
    cfg: &TwinConfig,
    fitted: &FittedTwin,
    s: &Recording,
) -> Result<TwinRun, BoxError> {
    let gap = gap_s(spec);
    let mut alarms = TwinAlarms::new(gap)?;
    let mut measures = Measures::new(cfg, gap, &s.error);
    let onset = s.labels.fault_onset_s.unwrap_or(f64::INFINITY);
    let mut sig = FirstAlarmSignature::new(MERGE_CYCLES, fitted.channels.len(), onset)?;
    let clock = std::time::Instant::now();
    let mut monitored = 0usize;
    monitor(spec, cfg, fitted, s, |k, twin| {
        monitored += 1;
        sig.observe(twin);
        let r = twin.report();
        alarms.observe(r);
        measures.observe(k, r.time_s, twin);
    })?;
    Ok(TwinRun {
        alarms: alarms.into_alarms(),
        psi_vs_error: measures.pairs,
        us_per_cycle: clock.elapsed().as_secs_f64() * 1e6 / monitored.max(1) as f64,
        by_measure: measures
            .firing
            .into_iter()
            .map(|(m, t, _)| (m, t))
            .collect(),
        signature: sig.signature(),
    })
}

/// The classical monitors, calibrated on the training recordings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Classical {
    pub error: CusumSettings,
    /// Factor the verification stage raised the Gumbel threshold by.
    pub error_margin: f64,
    pub innovation_threshold: f64,
    pub innovation_margin: f64,
}

/// Merged alarm times (at the study's gap) of bare alarm times.
fn merged(times: &[f64], dt: f64) -> Result<Vec<f64>, ScoreError> {
    Ok(Alarms::from_times(times, MERGE_CYCLES as f64 * dt)?.times())
}

/// Merged alarm times of the error CUSUM on `s`.
pub(crate) fn error_alarms(
    c: &CusumSettings,
    s: &Recording,
    dt: f64,
) -> Result<Vec<f64>, BoxError> {
    let mut m = Cusum::new(*c)?;
    let t: Vec<f64> = s
        .error
        .iter()
        .enumerate()
        .filter(|(_, &e)| m.update(e))
        .map(|(k, _)| k as f64 * dt)
        .collect();
    Ok(merged(&t, dt)?)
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
    Ok(merged(&t, dt)?)
}

pub(crate) fn identity(n: usize) -> Vec<f64> {
    (0..n * n)
        .map(|i| if i % (n + 1) == 0 { 1.0 } else { 0.0 })
        .collect()
}

/// The innovation CUSUM bank's statistic over `s`, divided by `scale`, cycle after cycle.
fn innovation_path(s: &Recording, scale: f64) -> Result<Vec<f64>, BoxError> {
    let mut m = InnovationCusum::new(s.n_innovations, 0.5, f64::INFINITY, 0.5, f64::INFINITY)?;
    let eye = identity(s.n_innovations);
    Ok((0..s.len())
        .map(|k| {
            m.update(s.innovations_at(k).unwrap_or(&[]), &eye);
            m.statistic() / scale
        })
        .collect())
}

/// The error CUSUM's statistic over `s`, divided by `scale`, cycle after cycle.
fn error_path(c: CusumSettings, s: &Recording, scale: f64) -> Result<Vec<f64>, BoxError> {
    let mut m = Cusum::new(c)?;
    Ok(s.error
        .iter()
        .map(|&e| {
            m.update(e);
            m.statistic() / scale
        })
        .collect())
}

fn path_max(p: Vec<f64>) -> f64 {
    p.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

/// Sums `alarms(run)` over the runs, saturating (an error counts as `u64::MAX`).
fn total(runs: &[usize], alarms: impl Fn(usize) -> Result<Vec<f64>, BoxError>) -> u64 {
    runs.iter()
        .map(|&i| alarms(i).map_or(u64::MAX, |t| t.len() as u64))
        .fold(0u64, u64::saturating_add)
}

/// The classical monitors' thresholds, calibrated like the twin's: a Gumbel law on the
/// calibration runs, raised by [`verification_factor`] on the verification runs.
pub(crate) fn calibrate_classical(
    train: &Training,
    dt: f64,
    far: f64,
    block: usize,
) -> Result<Classical, BoxError> {
    let nominal: Vec<f64> = train
        .learning
        .iter()
        .flat_map(|s| s.error.iter().copied())
        .collect();
    let ver = &train.verification;
    let allowed = (far * hours(ver)).floor() as u64;
    let mut error = CusumSettings::fit(&nominal, 0.5)?;
    let paths: Vec<Vec<f64>> = train
        .calibration
        .iter()
        .map(|s| error_path(error, s, 1.0))
        .collect::<Result<_, _>>()?;
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let maxima: Vec<f64> = ver
        .iter()
        .map(|s| error_path(error, s, gumbel).map(path_max))
        .collect::<Result<_, _>>()?;
    let count = |c: f64, runs: &[usize]| {
        let cfg = CusumSettings {
            threshold: c * gumbel,
            ..error
        };
        total(runs, |i| error_alarms(&cfg, &ver[i], dt))
    };
    let error_margin = verification_factor(&maxima, allowed, count);
    error.threshold = error_margin * gumbel;
    let paths: Vec<Vec<f64>> = train
        .calibration
        .iter()
        .map(|s| innovation_path(s, 1.0))
        .collect::<Result<_, _>>()?;
    let gumbel = calibrate_gumbel(&paths, block, dt, far)?;
    let maxima: Vec<f64> = ver
        .iter()
        .map(|s| innovation_path(s, gumbel).map(path_max))
        .collect::<Result<_, _>>()?;
    let count =
        |c: f64, runs: &[usize]| total(runs, |i| innovation_alarms(c * gumbel, &ver[i], dt));
    let innovation_margin = verification_factor(&maxima, allowed, count);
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
    use crate::fit::Labels;
    use crate::score::{alarm_signature, twin_alarms};
    use crate::study::Fault;

    const DT: f64 = 0.1;
    const ONSET_S: f64 = 50.0;

    fn spec() -> Spec {
        crate::study::toy_spec(vec![Fault::new("gain", "gradual", "model_mismatch")])
    }

    /// SplitMix64 and Box–Muller: a seeded Gaussian source.
    struct Noise(u64);

    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn gaussian(&mut self) -> f64 {
            let u = self.uniform().max(1e-300);
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
        }
    }

    /// `x' = 0.9 x + b u + w`, `u = −0.5 x`; the gain `b` falls to 0.2 at the onset.
    fn fly(fault: bool, seed: u64) -> Recording {
        let labels = Labels {
            scenario: if fault { "gain" } else { "nominal" }.into(),
            severity: f64::from(u8::from(fault)),
            fault_onset_s: fault.then_some(ONSET_S),
            cause: None,
            seed: Some(seed),
        };
        let mut r = Recording::new(DT, 1, 1, 1, labels).unwrap();
        let mut rng = Noise(seed);
        let mut x = 0.0;
        for k in 0..1000 {
            let b = if fault && k as f64 * DT >= ONSET_S {
                0.2
            } else {
                1.0
            };
            let u = -0.5 * x;
            let w = 0.1 * rng.gaussian();
            r.push(&[x], &[u], x, &[w / 0.1]).unwrap();
            x = 0.9 * x + b * u + w;
        }
        r
    }

    fn training() -> Training {
        let runs = |from: u64, n: u64| (from..from + n).map(|s| fly(false, s)).collect();
        FitData {
            edges: vec![fly(false, 0)],
            learning: runs(1, 4),
            calibration: runs(10, 4),
            verification: runs(20, 4),
        }
    }

    fn cfg(baseline: &str) -> TwinConfig {
        TwinConfig {
            features: "error".into(),
            bins: 4,
            window: 32,
            lag: 1,
            baseline: baseline.into(),
        }
    }

    /// The study's one-pass collection of a fleet twin's alarms and signature equals the
    /// library's own scoring replays (`score::twin_alarms`, `score::alarm_signature`) of the
    /// twin rebuilt from the fitted file.
    #[test]
    fn twin_run_agrees_with_the_library_scoring() {
        let (spec, cfg) = (spec(), cfg("fleet"));
        let fitted = train(&spec, &cfg, &training(), 1.0).unwrap();
        assert_eq!(
            fitted.verification.min_hours,
            Some(hours(&training().verification))
        );
        for (fault, seed) in [(true, 30), (true, 31), (false, 32)] {
            let rec = fly(fault, seed);
            let run = twin_run(&spec, &cfg, &fitted, &rec).unwrap();
            let mut twin = Twin::from_fitted(&fitted).unwrap();
            let lib = twin_alarms(&mut twin, &rec, gap_s(&spec)).unwrap();
            assert_eq!(run.alarms, lib);
            let onset = rec.labels.fault_onset_s.unwrap_or(f64::INFINITY);
            let mut twin = Twin::from_fitted(&fitted).unwrap();
            let sig = alarm_signature(&mut twin, &rec, onset, MERGE_CYCLES).unwrap();
            assert_eq!(run.signature, sig);
            if fault {
                assert!(
                    !lib.is_empty(),
                    "the gain fault of seed {seed} is not detected"
                );
            }
        }
    }

    /// A per-run configuration's thresholds hold the verification runs, monitored with their
    /// own per-run baselines, to `floor(rate × hours)` merged alarms, as its record says.
    #[test]
    fn per_run_thresholds_are_verified_on_per_run_baselines() {
        let (spec, cfg) = (spec(), cfg("per_run"));
        let data = training();
        let fitted = train(&spec, &cfg, &data, 1.0).unwrap();
        assert!(is_calibrated(&fitted));
        let v = &fitted.verification;
        assert!(!v.skipped && v.factor >= 1.0);
        assert_eq!(v.allowed_alarms, hours(&data.verification).floor() as u64);
        let recount: usize = data
            .verification
            .iter()
            .map(|r| twin_run(&spec, &cfg, &fitted, r).unwrap().alarms.len())
            .sum();
        assert_eq!(recount as u64, v.alarms);
        assert!(v.alarms <= v.allowed_alarms);
    }
}

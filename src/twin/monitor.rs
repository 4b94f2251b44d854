//! The twin as one object: channels → baseline → detection → diagnosis, fed by a push per
//! control cycle.

use alloc::boxed::Box;
use alloc::format;
use alloc::vec::Vec;

use super::baseline::{Baseline, BaselineError, BaselineLearner};
use super::channel::{ChannelError, TwinChannel};
use super::detect::{Calibrator, Detector, DetectorConfig, Observation};
use super::deviation::Deviation;
use super::diagnose::{ActiveDeviations, CycleEvidence, Diagnose, LateDiagnosis, PaperRules};
use super::health::{channel_health, ChannelHealth, HealthError};
use crate::metrics::EntanglementMetrics;
use crate::signal::{Cause, TwinSignal};

/// A new alarm: the deviation that raised it and the diagnosed cause.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// The first deviation of the alarm.
    pub deviation: Deviation,
    /// The diagnosis of all deviations firing at that cycle.
    pub cause: Cause,
}

/// What the twin concluded from one cycle.
#[derive(Clone, Debug, Default)]
pub struct TwinReport {
    /// Time of the cycle, s.
    pub time_s: f64,
    /// Per channel: the windowed metrics.
    pub metrics: Vec<EntanglementMetrics>,
    /// Per channel: the signal for an adaptation policy (baseline means, alarm, cause).
    pub signals: Vec<TwinSignal>,
    /// Alarms raised at this cycle.
    pub detections: Vec<Detection>,
    /// Causes an online diagnosis named at this cycle for earlier alarms
    /// ([`Diagnose::on_cycle`]; always empty with [`PaperRules`]).
    pub diagnoses: Vec<LateDiagnosis>,
}

/// What the twin is doing with the data it is fed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Computing metrics only (no baseline yet).
    Metrics,
    /// Learning a baseline.
    Learning,
    /// Recording detector statistics to calibrate thresholds.
    Calibrating,
    /// Detecting against the baseline.
    Monitoring,
}

/// The Information Digital Twin, for users who keep their own control loop.
///
/// Each cycle, hand it the optimizer inputs the controller acted on and the action it took
/// ([`push`](Self::push)); read back the metrics, alarms and diagnoses ([`TwinReport`]). No
/// runner, plant or `Controller` implementation is needed.
///
/// A baseline comes from nominal operation: [`start_learning`](Self::start_learning), push
/// nominal cycles (over one or many runs, calling [`end_run`](Self::end_run) between them),
/// [`finish_learning`](Self::finish_learning); optionally calibrate thresholds on further
/// nominal runs ([`start_calibration`](Self::start_calibration) …
/// [`finish_calibration`](Self::finish_calibration)); or load a saved [`Baseline`] with
/// [`set_baseline`](Self::set_baseline).
///
/// ```
/// use infotwin::metrics::Estimator;
/// use infotwin::twin::{ChannelSpec, Twin, TwinChannel};
///
/// let edges = vec![-1.0, -0.1, 0.1, 1.0];
/// let spec = ChannelSpec { name: "x".into(), s_features: vec![0], a_features: vec![0],
///                          lag: 1, window: 100, estimator: Estimator::PlugIn };
/// let mut twin = Twin::new(vec![TwinChannel::from_edges(spec, vec![edges.clone()], vec![edges])?], 0.02);
/// twin.start_learning();
/// for run in 0..3 {
///     for k in 0..1_000 {
///         let e = ((k + 17 * run) as f64 * 0.13).sin() * 0.5;
///         twin.push(k as f64 * 0.02, &[e], &[-e])?;   // optimizer inputs, action
///     }
///     twin.end_run();
/// }
/// let baseline = twin.finish_learning(0.5)?;
/// assert_eq!(baseline.runs, 3);
/// let report = twin.push(0.0, &[0.3], &[-0.3])?;
/// assert!(report.detections.is_empty()); // no thresholds yet: calibrate or load them
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Twin {
    channels: Vec<TwinChannel>,
    dt_s: f64,
    mode: Mode,
    learner: Option<BaselineLearner>,
    calibrator: Option<Calibrator>,
    baseline: Option<Baseline>,
    detectors: Vec<Detector>,
    config: DetectorConfig,
    diagnose: Box<dyn Diagnose + Send>,
    report: TwinReport,
}

impl core::fmt::Debug for Twin {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Twin")
            .field("channels", &self.channels)
            .field("mode", &self.mode)
            .finish()
    }
}

impl Twin {
    /// A twin over `channels` at control period `dt_s`, computing metrics only until it has a
    /// baseline. Diagnosis uses [`PaperRules`].
    pub fn new(channels: Vec<TwinChannel>, dt_s: f64) -> Self {
        let n = channels.len();
        Twin {
            channels,
            dt_s,
            mode: Mode::Metrics,
            learner: None,
            calibrator: None,
            baseline: None,
            detectors: Vec::new(),
            config: DetectorConfig::default(),
            diagnose: Box::new(PaperRules),
            report: TwinReport {
                metrics: alloc::vec![EntanglementMetrics::default(); n],
                signals: Vec::with_capacity(n),
                detections: Vec::with_capacity(n),
                ..TwinReport::default()
            },
        }
    }

    /// Replaces the diagnosis rules.
    pub fn with_diagnosis(mut self, rules: Box<dyn Diagnose + Send>) -> Self {
        self.diagnose = rules;
        self
    }

    /// Replaces the detector settings (takes effect at the next [`set_baseline`](Self::set_baseline)).
    pub fn with_detector_config(mut self, config: DetectorConfig) -> Self {
        self.config = config;
        self
    }

    /// The channels.
    pub fn channels(&self) -> &[TwinChannel] {
        &self.channels
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The baseline in use, if any.
    pub fn baseline(&self) -> Option<&Baseline> {
        self.baseline.as_ref()
    }

    /// The detectors (one per channel while monitoring or calibrating).
    pub fn detectors(&self) -> &[Detector] {
        &self.detectors
    }

    /// Starts learning a baseline from the cycles pushed from now on.
    pub fn start_learning(&mut self) {
        let layouts = self.channels.iter().map(TwinChannel::layout).collect();
        self.learner = Some(BaselineLearner::new(layouts, self.dt_s));
        self.mode = Mode::Learning;
    }

    /// Ends one nominal run (learning or calibrating): the channels' windows and lag
    /// histories are cleared so that the next run starts fresh.
    pub fn end_run(&mut self) {
        if let Some(l) = &mut self.learner {
            l.end_run();
        }
        if let Some(c) = &mut self.calibrator {
            c.end_run();
        }
        for ch in &mut self.channels {
            ch.reset();
        }
        self.diagnose.reset();
        if let Some(b) = &self.baseline {
            self.detectors = Detector::for_baseline(b, self.config);
        }
    }

    /// Finishes learning with add-`alpha` smoothing (e.g. 0.5) and starts monitoring with the
    /// new baseline (uncalibrated: no thresholds, nothing fires until calibrated or set).
    ///
    /// # Errors
    /// [`BaselineError`] when learning was not started or saw too little data.
    pub fn finish_learning(&mut self, alpha: f64) -> Result<&Baseline, BaselineError> {
        let learner = self
            .learner
            .take()
            .ok_or_else(|| BaselineError::NotEnoughData("(learning not started)".into()))?;
        let b = learner.finish(alpha)?;
        self.install(b);
        Ok(self.baseline.as_ref().expect("just installed"))
    }

    /// Starts recording detector statistics to calibrate thresholds (needs a baseline).
    ///
    /// # Errors
    /// [`BaselineError::Layout`] when there is no baseline.
    pub fn start_calibration(&mut self) -> Result<(), BaselineError> {
        if self.baseline.is_none() {
            return Err(BaselineError::Layout("no baseline to calibrate".into()));
        }
        // blocks of three windows: long enough for nearly independent maxima
        let block = 3 * self
            .channels
            .iter()
            .map(|c| c.spec().window)
            .max()
            .unwrap_or(1);
        self.calibrator = Some(Calibrator::new(self.channels.len(), block));
        self.mode = Mode::Calibrating;
        Ok(())
    }

    /// Sets thresholds for `rate_per_hour` false alarms per hour from the recorded statistics
    /// and starts monitoring.
    ///
    /// # Errors
    /// [`BaselineError::Layout`] when calibration was not started.
    pub fn finish_calibration(&mut self, rate_per_hour: f64) -> Result<&Baseline, BaselineError> {
        let cal = self
            .calibrator
            .take()
            .ok_or_else(|| BaselineError::Layout("calibration not started".into()))?;
        let mut b = self
            .baseline
            .take()
            .ok_or_else(|| BaselineError::Layout("no baseline to calibrate".into()))?;
        cal.apply(&mut b, rate_per_hour, self.dt_s);
        self.install(b);
        Ok(self.baseline.as_ref().expect("just installed"))
    }

    /// Uses a saved baseline.
    ///
    /// # Errors
    /// [`BaselineError::Version`], or [`BaselineError::Layout`] when its channels differ from
    /// the twin's (count, names, lags, windows, alphabets or bin edges).
    pub fn set_baseline(&mut self, baseline: Baseline) -> Result<(), BaselineError> {
        baseline.check_version()?;
        if baseline.channels.len() != self.channels.len() {
            return Err(BaselineError::Layout(format!(
                "baseline has {} channels, the twin {}",
                baseline.channels.len(),
                self.channels.len()
            )));
        }
        for (b, ch) in baseline.channels.iter().zip(&self.channels) {
            let l = ch.layout();
            let (n_s, n_a, _) = b.distribution.alphabets();
            let same = b.name == l.name
                && b.lag == l.lag
                && b.window == l.window
                && n_s == l.n_s
                && n_a == l.n_a
                && (l.s_edges.is_empty() || (b.s_edges == l.s_edges && b.a_edges == l.a_edges));
            if !same {
                return Err(BaselineError::Layout(format!(
                    "channel '{}' (lag {}, window {}, {}x{} symbols) does not match baseline channel '{}' (lag {}, window {}, {}x{} symbols) or its bin edges",
                    l.name, l.lag, l.window, l.n_s, l.n_a, b.name, b.lag, b.window, n_s, n_a
                )));
            }
        }
        self.install(baseline);
        Ok(())
    }

    fn install(&mut self, b: Baseline) {
        self.detectors = Detector::for_baseline(&b, self.config);
        self.diagnose.reset();
        self.baseline = Some(b);
        self.mode = Mode::Monitoring;
    }

    /// Feeds one control cycle: the optimizer inputs the controller acted on and the action it
    /// applied, at time `time_s`.
    ///
    /// # Errors
    /// [`ChannelError::FeatureIndex`] when a channel selects a feature beyond the given
    /// vectors. Non-finite values are counted rejections, not errors.
    pub fn push(
        &mut self,
        time_s: f64,
        optimizer_inputs: &[f64],
        action: &[f64],
    ) -> Result<&TwinReport, ChannelError> {
        let r = &mut self.report;
        r.time_s = time_s;
        r.signals.clear();
        r.detections.clear();
        r.diagnoses.clear();
        for (i, ch) in self.channels.iter_mut().enumerate() {
            ch.observe(optimizer_inputs, action)?;
            let m = ch.metrics();
            r.metrics[i] = m;
            let triple = ch.last_triple();
            if let Some(l) = &mut self.learner {
                // the channel index is in range by construction
                let _ = l.observe(i, triple, &m);
            }
            let (mut alarm, mut cause, mut baseline_means) =
                (false, None, EntanglementMetrics::default());
            if let Some(d) = self.detectors.get_mut(i) {
                let obs = Observation {
                    time_s,
                    metrics: m,
                    triple,
                };
                let raised = d.observe(&obs);
                alarm = d.alarm();
                // one diagnosis per cycle and channel, shared by a new alarm's detection and
                // the signal (a raised alarm always has active deviations)
                if alarm && !d.active().is_empty() {
                    cause = Some(self.diagnose.diagnose(d.active()));
                }
                if let Some(dev) = raised {
                    let c = match cause {
                        Some(c) => c,
                        None => self.diagnose.diagnose(d.active()),
                    };
                    r.detections.push(Detection {
                        deviation: dev,
                        cause: c,
                    });
                }
                baseline_means = d.baseline().mean_metrics();
            }
            r.signals.push(TwinSignal {
                time_s,
                channel: i,
                current: m,
                baseline: baseline_means,
                alarm,
                cause,
            });
        }
        if let Some(c) = &mut self.calibrator {
            c.record(&self.detectors);
        }
        // the online diagnosis sees every cycle that has detectors (late causes)
        if !self.detectors.is_empty() {
            let cycle = CycleEvidence {
                time_s,
                detections: &r.detections,
                active: ActiveDeviations::from_detectors(&self.detectors),
            };
            if let Some(d) = self.diagnose.on_cycle(&cycle) {
                r.diagnoses.push(d);
            }
        }
        Ok(&self.report)
    }

    /// Degeneracy check of every channel's current window (see [`channel_health`]), with
    /// `shuffles` permutations of `S'` from `seed`. Channels with fewer than 2 triples are
    /// skipped.
    ///
    /// # Errors
    /// [`HealthError::Shuffles`] unless `1 ≤ shuffles ≤ MAX_SHUFFLES`.
    pub fn health(&self, shuffles: usize, seed: u64) -> Result<Vec<ChannelHealth>, HealthError> {
        self.channels
            .iter()
            .enumerate()
            .filter_map(|(i, c)| {
                channel_health(i, c, shuffles, seed.wrapping_add(i as u64)).transpose()
            })
            .collect()
    }

    /// The last report.
    pub fn report(&self) -> &TwinReport {
        &self.report
    }
}

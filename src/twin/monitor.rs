//! The twin as one object: channels → baseline → detection → diagnosis, fed by a push per
//! control cycle.

use alloc::boxed::Box;
use alloc::format;
use alloc::vec::Vec;

use super::baseline::{Baseline, BaselineLearner};
use super::channel::TwinChannel;
use super::detect::{Calibrator, Detector, DetectorSettings, Observation, MIN_CALIBRATION_BLOCKS};
use super::deviation::{Deviation, Direction, Metric};
use super::diagnose::{ActiveDeviations, CycleEvidence, Diagnose, LateDiagnosis, PaperRules};
use super::error::TwinError;
use super::health::{channel_health, ChannelHealth, HealthError};
use crate::metrics::EntanglementMetrics;
use crate::signal::{Cause, CoreMetric, Crossings, TwinSignal};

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
    /// Detecting against the baseline. A baseline without thresholds (learned, not
    /// calibrated) would never alarm: [`Twin::push`] then refuses with
    /// [`TwinError::Uncalibrated`] unless [`Twin::allow_uncalibrated`] was chosen.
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
/// [`finish_learning`](Self::finish_learning); then calibrate thresholds on further nominal
/// runs ([`start_calibration`](Self::start_calibration) …
/// [`finish_calibration`](Self::finish_calibration)); or load a saved [`Baseline`] with
/// [`set_baseline`](Self::set_baseline), or a whole fitted twin with
/// [`Twin::from_fitted`](crate::fit::FittedTwin). The fit pipeline ([`crate::fit::fit`]) does
/// all of it, verification included, from recorded runs.
///
/// Every misuse is a [`TwinError`] of its own, and a twin never monitors silently without
/// thresholds: a learned but uncalibrated twin refuses [`push`](Self::push)
/// ([`TwinError::Uncalibrated`]) unless [`allow_uncalibrated`](Self::allow_uncalibrated) says
/// it is meant.
///
/// ```
/// use infotwin::metrics::EntropyEstimator;
/// use infotwin::twin::{ChannelSpec, Twin, TwinChannel, TwinError};
///
/// let edges = vec![-1.0, -0.1, 0.1, 1.0];
/// let spec = ChannelSpec { name: "x".into(), s_features: vec![0], a_features: vec![0],
///                          lag: 1, window: 100, estimator: EntropyEstimator::PlugIn };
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
/// // no thresholds yet: monitoring now would never alarm, so the twin refuses
/// assert!(matches!(twin.push(0.0, &[0.3], &[-0.3]), Err(TwinError::Uncalibrated)));
/// twin.start_calibration()?;
/// twin.push(0.0, &[0.3], &[-0.3])?; // recording statistics for the thresholds
/// assert_eq!(twin.calibration_blocks(), Some(0));
/// // one cycle is far from the 5 blocks of 3 windows a threshold needs
/// assert!(matches!(twin.finish_calibration(1.0), Err(TwinError::TooLittleCalibration { .. })));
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
    config: DetectorSettings,
    diagnose: Box<dyn Diagnose + Send>,
    report: TwinReport,
    /// True when the baseline in use has at least one threshold.
    calibrated: bool,
    /// Monitoring without thresholds was chosen.
    allow_uncalibrated: bool,
    /// Calibration block length, in windows of the longest channel.
    block_windows: usize,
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
            config: DetectorSettings::default(),
            diagnose: Box::new(PaperRules),
            report: TwinReport {
                metrics: alloc::vec![EntanglementMetrics::default(); n],
                signals: Vec::with_capacity(n),
                detections: Vec::with_capacity(n),
                ..TwinReport::default()
            },
            calibrated: false,
            allow_uncalibrated: false,
            block_windows: DEFAULT_BLOCK_WINDOWS,
        }
    }

    /// Calibrates on blocks of `windows` windows of the longest channel (default 3, at least
    /// 1): longer blocks give more nearly independent maxima, shorter ones need less data.
    /// Takes effect at the next [`start_calibration`](Self::start_calibration).
    pub fn with_calibration_block(mut self, windows: usize) -> Self {
        self.block_windows = windows.max(1);
        self
    }

    /// Chooses (or refuses) monitoring with a baseline that has no threshold — metrics and
    /// detector statistics are computed but nothing can alarm. Off by default: such a twin's
    /// [`push`](Self::push) returns [`TwinError::Uncalibrated`].
    pub fn allow_uncalibrated(&mut self, allow: bool) -> &mut Self {
        self.allow_uncalibrated = allow;
        self
    }

    /// True when the baseline in use has at least one detection threshold.
    pub fn is_calibrated(&self) -> bool {
        self.calibrated
    }

    /// Cycles per calibration block: [`with_calibration_block`](Self::with_calibration_block)
    /// windows of the longest channel.
    pub fn calibration_block_cycles(&self) -> usize {
        self.block_windows
            * self
                .channels
                .iter()
                .map(|c| c.spec().window)
                .max()
                .unwrap_or(1)
    }

    /// Complete calibration blocks recorded so far (`None` when not calibrating);
    /// [`finish_calibration`](Self::finish_calibration) needs
    /// [`MIN_CALIBRATION_BLOCKS`].
    pub fn calibration_blocks(&self) -> Option<usize> {
        self.calibrator.as_ref().map(Calibrator::blocks)
    }

    /// The control period, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The installed diagnosis' [`name`](Diagnose::name): `"paper-rules"` unless
    /// [`with_diagnosis`](Self::with_diagnosis) replaced them (`"learned-signature"` for a
    /// [`SignatureDiagnosis`](super::SignatureDiagnosis)).
    pub fn diagnosis_name(&self) -> &'static str {
        self.diagnose.name()
    }

    /// Replaces the diagnosis rules.
    pub fn with_diagnosis(mut self, rules: Box<dyn Diagnose + Send>) -> Self {
        self.diagnose = rules;
        self
    }

    /// Replaces the detector settings (takes effect at the next [`set_baseline`](Self::set_baseline)).
    pub fn with_detector_settings(mut self, config: DetectorSettings) -> Self {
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

    /// The baseline in use, if any. With [`DetectorSettings::evolve_rate`] > 0 its statistics
    /// are the evolved ones (the detectors and the twin share one baseline).
    pub fn baseline(&self) -> Option<&Baseline> {
        self.baseline.as_ref()
    }

    /// The detectors (one per channel while monitoring or calibrating).
    pub fn detectors(&self) -> &[Detector] {
        &self.detectors
    }

    /// Starts learning a baseline from the cycles pushed from now on (a learning or a
    /// calibration in progress is dropped). Detection goes on against the baseline in use,
    /// if any.
    pub fn start_learning(&mut self) {
        self.calibrator = None;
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
    /// new baseline — uncalibrated: it has no thresholds, so [`push`](Self::push) refuses
    /// ([`TwinError::Uncalibrated`]) until it is calibrated, a calibrated baseline is set, or
    /// [`allow_uncalibrated`](Self::allow_uncalibrated) is chosen.
    ///
    /// # Errors
    /// [`TwinError::NotLearning`]; [`TwinError::Baseline`] when learning saw too little data
    /// or `alpha` is invalid (the learning is then lost: start again).
    pub fn finish_learning(&mut self, alpha: f64) -> Result<&Baseline, TwinError> {
        let learner = self
            .learner
            .take()
            .ok_or(TwinError::NotLearning(self.mode))?;
        let b = match learner.finish(alpha) {
            Ok(b) => b,
            Err(e) => {
                self.mode = if self.baseline.is_some() {
                    Mode::Monitoring
                } else {
                    Mode::Metrics
                };
                return Err(e.into());
            }
        };
        self.install(b);
        Ok(self.baseline.as_ref().expect("just installed"))
    }

    /// Starts recording detector statistics to calibrate thresholds against the baseline in
    /// use, on blocks of [`calibration_block_cycles`](Self::calibration_block_cycles).
    ///
    /// # Errors
    /// [`TwinError::LearningInProgress`], [`TwinError::CalibrationInProgress`],
    /// [`TwinError::NoBaseline`].
    pub fn start_calibration(&mut self) -> Result<(), TwinError> {
        if self.learner.is_some() {
            return Err(TwinError::LearningInProgress("start_calibration"));
        }
        if self.calibrator.is_some() {
            return Err(TwinError::CalibrationInProgress("start_calibration"));
        }
        if self.baseline.is_none() {
            return Err(TwinError::NoBaseline);
        }
        self.calibrator = Some(Calibrator::new(
            self.channels.len(),
            self.calibration_block_cycles(),
        ));
        self.mode = Mode::Calibrating;
        Ok(())
    }

    /// Sets thresholds for `rate_per_hour` false alarms per hour from the recorded statistics
    /// and starts monitoring.
    ///
    /// # Errors
    /// [`TwinError::NotCalibrating`], [`TwinError::BadRate`],
    /// [`TwinError::TooLittleCalibration`] (fewer than [`MIN_CALIBRATION_BLOCKS`] blocks),
    /// [`TwinError::NoThresholds`]. On every error the calibration goes on with what it
    /// recorded: push more nominal runs and call again.
    pub fn finish_calibration(&mut self, rate_per_hour: f64) -> Result<&Baseline, TwinError> {
        let Some(cal) = &self.calibrator else {
            return Err(TwinError::NotCalibrating(self.mode));
        };
        if !(rate_per_hour.is_finite() && rate_per_hour > 0.0) {
            return Err(TwinError::BadRate(rate_per_hour));
        }
        let blocks = cal.blocks();
        if blocks < MIN_CALIBRATION_BLOCKS {
            let block_cycles = self.calibration_block_cycles();
            let block_s = block_cycles as f64 * self.dt_s;
            return Err(TwinError::TooLittleCalibration {
                blocks,
                needed: MIN_CALIBRATION_BLOCKS,
                block_cycles,
                block_s,
                needed_hours: MIN_CALIBRATION_BLOCKS as f64 * block_s / 3600.0,
            });
        }
        let mut b = self.baseline.clone().ok_or(TwinError::NoBaseline)?;
        cal.apply(&mut b, rate_per_hour, self.dt_s);
        if !has_thresholds(&b) {
            return Err(TwinError::NoThresholds {
                rate_per_hour,
                blocks,
            });
        }
        self.calibrator = None;
        self.install(b);
        Ok(self.baseline.as_ref().expect("just installed"))
    }

    /// Uses a saved baseline (and starts monitoring with it).
    ///
    /// # Errors
    /// [`TwinError::LearningInProgress`], [`TwinError::CalibrationInProgress`];
    /// [`TwinError::Baseline`] for another format version; [`TwinError::DtMismatch`] when it
    /// was learned at another control period (relative difference above 1e-9);
    /// [`TwinError::ChannelCount`], or [`TwinError::Layout`] when a channel differs from the
    /// twin's (name, lag, window, alphabets or bin edges). The twin is unchanged on error.
    pub fn set_baseline(&mut self, baseline: Baseline) -> Result<(), TwinError> {
        if self.learner.is_some() {
            return Err(TwinError::LearningInProgress("set_baseline"));
        }
        if self.calibrator.is_some() {
            return Err(TwinError::CalibrationInProgress("set_baseline"));
        }
        baseline.check_version()?;
        if !same_period(baseline.dt_s, self.dt_s) {
            return Err(TwinError::DtMismatch {
                baseline_dt_s: baseline.dt_s,
                twin_dt_s: self.dt_s,
            });
        }
        if baseline.channels.len() != self.channels.len() {
            return Err(TwinError::ChannelCount {
                baseline: baseline.channels.len(),
                twin: self.channels.len(),
            });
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
                return Err(TwinError::Layout {
                    channel: l.name.clone(),
                    detail: format!(
                        "the twin's channel has lag {}, window {}, {}x{} symbols; the baseline's channel '{}' lag {}, window {}, {}x{} symbols{}",
                        l.lag,
                        l.window,
                        l.n_s,
                        l.n_a,
                        b.name,
                        b.lag,
                        b.window,
                        n_s,
                        n_a,
                        if b.s_edges != l.s_edges || b.a_edges != l.a_edges {
                            " (and other bin edges)"
                        } else {
                            ""
                        }
                    ),
                });
            }
        }
        self.install(baseline);
        Ok(())
    }

    fn install(&mut self, b: Baseline) {
        self.detectors = Detector::for_baseline(&b, self.config);
        self.diagnose.reset();
        self.calibrated = has_thresholds(&b);
        self.baseline = Some(b);
        self.mode = Mode::Monitoring;
    }

    /// Feeds one control cycle: the optimizer inputs the controller acted on and the action it
    /// applied, at time `time_s`.
    ///
    /// # Errors
    /// [`TwinError::Channel`] ([`ChannelError::FeatureIndex`](super::ChannelError)) when a
    /// channel selects a feature beyond the given vectors; [`TwinError::Uncalibrated`] when
    /// monitoring without thresholds was not chosen (the cycle is then not processed).
    /// Non-finite values are counted rejections, not errors.
    pub fn push(
        &mut self,
        time_s: f64,
        optimizer_inputs: &[f64],
        action: &[f64],
    ) -> Result<&TwinReport, TwinError> {
        if self.mode == Mode::Monitoring && !self.calibrated && !self.allow_uncalibrated {
            return Err(TwinError::Uncalibrated);
        }
        let r = &mut self.report;
        r.time_s = time_s;
        r.signals.clear();
        r.detections.clear();
        r.diagnoses.clear();
        // the baseline evolves only while no channel is alarmed (as of the last cycle)
        let any_alarm = self.detectors.iter().any(Detector::alarm);
        for d in &mut self.detectors {
            d.freeze_evolution(any_alarm);
        }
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
            let crossings = match self.detectors.get(i) {
                Some(d) if alarm => crossings_of(d.active()),
                _ => Crossings::NONE,
            };
            r.signals.push(TwinSignal {
                time_s,
                channel: i,
                current: m,
                baseline: baseline_means,
                alarm,
                cause,
                crossings,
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
        // one owner of the baseline: statistics that evolve in the detectors are the twin's
        if self.config.evolve_rate > 0.0 {
            if let Some(b) = &mut self.baseline {
                for (c, d) in b.channels.iter_mut().zip(&self.detectors) {
                    c.stats = d.baseline().stats;
                }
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

/// The core metrics among `active` deviations, with their directions.
fn crossings_of(active: &[Deviation]) -> Crossings {
    active.iter().fold(Crossings::NONE, |c, d| {
        let metric = match d.metric {
            Metric::Psi => CoreMetric::Psi,
            Metric::Asymmetry => CoreMetric::Asymmetry,
            Metric::Memory => CoreMetric::Memory,
            _ => return c,
        };
        c.with(metric, d.direction == Direction::Up)
    })
}

/// Default calibration block, in windows.
const DEFAULT_BLOCK_WINDOWS: usize = 3;

fn has_thresholds(b: &Baseline) -> bool {
    b.channels
        .iter()
        .any(|c| c.thresholds.iter().flatten().any(Option::is_some))
}

/// Two control periods are the same when they differ by at most 1e-9 relatively.
pub(crate) fn same_period(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

use crate::runner::Cycle;
use crate::traits::{EstimatorError, InputError, Parameter};
use crate::twin::{ChannelHealth, Twin};

use super::{median, AdaptationRecord, DetectionRecord, TwinCost};

/// Collects what a closed-loop run reports, cycle by cycle, into the pieces of a
/// [`RunSummary`](super::RunSummary): timings, detections (with channel names), parameter
/// adaptations merged into ramps, alerts, rejected measurements and the time the twin stopped.
///
/// The feedback stage moves a parameter by rate-limited steps, one per cycle; the recorder
/// merges steps of one parameter that follow each other within `ramp_gap_s` into one
/// [`AdaptationRecord`] (from the value before the first step to the value after the last).
///
/// ```
/// use infotwin::report::RunRecorder;
/// use infotwin::traits::Parameter;
///
/// let rec = RunRecorder::new(vec!["x".into()], vec![(Parameter::PredictionHorizon, 30.0)], 0.05);
/// assert!(rec.detections().is_empty() && rec.overhead_ratio().is_none());
/// ```
#[derive(Clone, Debug)]
pub struct RunRecorder {
    channels: Vec<String>,
    values: Vec<(Parameter, f64)>,
    ramp_gap_s: f64,
    detections: Vec<DetectionRecord>,
    adaptations: Vec<AdaptationRecord>,
    ramp_end: Vec<f64>,
    alerts: Vec<String>,
    controller_us: Vec<f64>,
    twin_us: Vec<f64>,
    feedback_us: Vec<f64>,
    timer_us: Vec<f64>,
    adjust_us: Vec<f64>,
    rejected_measurements: u64,
    twin_stopped_at_s: Option<f64>,
    monitored: bool,
}

/// Records every cycle and never stops the run.
impl crate::runner::Observer for RunRecorder {
    fn observe(&mut self, cycle: &Cycle<'_>) -> bool {
        self.record(cycle);
        true
    }
}

impl RunRecorder {
    /// A recorder for a twin with these channel names, the adaptable parameters' values at the
    /// start (adjustments of other parameters are not logged), and the ramp-merging gap.
    pub fn new(channels: Vec<String>, initial: Vec<(Parameter, f64)>, ramp_gap_s: f64) -> Self {
        RunRecorder {
            monitored: !channels.is_empty(),
            channels,
            values: initial,
            ramp_gap_s,
            detections: Vec::new(),
            adaptations: Vec::new(),
            ramp_end: Vec::new(),
            alerts: Vec::new(),
            controller_us: Vec::new(),
            twin_us: Vec::new(),
            feedback_us: Vec::new(),
            timer_us: Vec::new(),
            adjust_us: Vec::new(),
            rejected_measurements: 0,
            twin_stopped_at_s: None,
        }
    }

    /// Records one cycle.
    pub fn record(&mut self, cycle: &Cycle<'_>) {
        let t = cycle.time_s;
        self.controller_us.push(cycle.controller_ns as f64 * 1e-3);
        self.twin_us.push(cycle.twin_ns as f64 * 1e-3);
        self.feedback_us.push(cycle.feedback_ns as f64 * 1e-3);
        self.timer_us.push(cycle.timer_ns as f64 * 1e-3);
        self.adjust_us.push(cycle.adjust_ns as f64 * 1e-3);
        if matches!(
            cycle.estimator_error,
            Some(EstimatorError::Input(InputError::NonFinite {
                what: "measurement",
                ..
            }))
        ) {
            self.rejected_measurements += 1;
        }
        if self.monitored && cycle.unmonitored && self.twin_stopped_at_s.is_none() {
            self.twin_stopped_at_s = Some(t);
        }
        for d in cycle.detections {
            let dev = d.deviation;
            self.detections.push(DetectionRecord {
                time_s: dev.time_s,
                channel: self.channels.get(dev.channel).cloned().unwrap_or_default(),
                metric: dev.metric.name().to_string(),
                direction: dev.direction.name().to_string(),
                z: dev.z,
                cause: d.cause.name().to_string(),
            });
        }
        for a in cycle.applied {
            let Some(slot) = self.values.iter_mut().find(|v| v.0 == a.parameter) else {
                continue;
            };
            let from = slot.1;
            slot.1 = a.value;
            let last = self
                .adaptations
                .iter()
                .rposition(|x| x.parameter == a.parameter.name());
            match last {
                Some(i) if t - self.ramp_end[i] <= self.ramp_gap_s => {
                    self.adaptations[i].to = a.value;
                    self.ramp_end[i] = t;
                }
                _ => {
                    self.adaptations.push(AdaptationRecord {
                        time_s: t,
                        parameter: a.parameter.name().to_string(),
                        from,
                        to: a.value,
                    });
                    self.ramp_end.push(t);
                }
            }
        }
        self.alerts
            .extend(cycle.alerts.iter().map(ToString::to_string));
    }

    /// Notes that the twin was stopped at `time_s` (e.g. taken out of the loop on purpose); the
    /// first call counts.
    pub fn twin_stopped(&mut self, time_s: f64) {
        self.twin_stopped_at_s.get_or_insert(time_s);
    }

    /// Detections so far.
    pub fn detections(&self) -> &[DetectionRecord] {
        &self.detections
    }

    /// Adaptations so far (one per ramp).
    pub fn adaptations(&self) -> &[AdaptationRecord] {
        &self.adaptations
    }

    /// Alerts so far, one line each.
    pub fn alerts(&self) -> &[String] {
        &self.alerts
    }

    /// Controller compute time of each cycle, µs.
    pub fn controller_us(&self) -> &[f64] {
        &self.controller_us
    }

    /// Twin time of each cycle ([`Cycle::twin_ns`]: metrics, detection and diagnosis, or
    /// queueing in parallel mode), µs.
    pub fn twin_us(&self) -> &[f64] {
        &self.twin_us
    }

    /// Feedback-stage time of each cycle ([`Cycle::feedback_ns`]; 0 where it was not timed:
    /// no feedback stage, or parallel mode), µs.
    pub fn feedback_us(&self) -> &[f64] {
        &self.feedback_us
    }

    /// The clock's own cost measured in each cycle ([`Cycle::timer_ns`]), µs.
    pub fn timer_us(&self) -> &[f64] {
        &self.timer_us
    }

    /// Time spent applying adjustments in each cycle ([`Cycle::adjust_ns`]; 0 where none), µs.
    pub fn adjust_us(&self) -> &[f64] {
        &self.adjust_us
    }

    /// Measurements the estimator rejected as non-finite.
    pub fn rejected_measurements(&self) -> u64 {
        self.rejected_measurements
    }

    /// When the twin stopped, s.
    pub fn twin_stopped_at_s(&self) -> Option<f64> {
        self.twin_stopped_at_s
    }

    /// Total twin time (the twin's part and the feedback stage) over total controller time, as
    /// timed — each interval with the clock's own cost in it (`None` before any controller
    /// time). See [`cost`](Self::cost) for the figures with that cost removed.
    pub fn overhead_ratio(&self) -> Option<f64> {
        let c: f64 = self.controller_us.iter().sum();
        let t: f64 = self.twin_us.iter().sum::<f64>() + self.feedback_us.iter().sum::<f64>();
        (c > 0.0).then(|| t / c)
    }

    /// The twin's cost against the controller's, with the clock's own cost removed (`None`
    /// before any cycle or when the controller's time is not positive once corrected).
    ///
    /// Every timed interval includes one read of the clock on top of the work (about 50–90 ns
    /// on the development machine, a fifth of the twin's work); the runner times an empty
    /// interval in every cycle ([`Cycle::timer_ns`]). Each sum below has the median empty
    /// interval taken off once per interval it adds (the median, not the mean: an empty
    /// interval that was preempted says nothing about the clock), floored at 0.
    ///
    /// On a loaded machine the means are dominated by the few intervals the process was
    /// preempted in (each adds the other process's time slice); the median ratio is robust to
    /// that but hides work done on some cycles only, so both are given.
    pub fn cost(&self) -> Option<TwinCost> {
        let cycles = self.controller_us.len();
        if cycles == 0 {
            return None;
        }
        let timer = median(&self.timer_us).unwrap_or(0.0).max(0.0);
        let net = |v: &[f64]| -> f64 {
            let timed = v.iter().filter(|&&x| x > 0.0).count();
            (v.iter().sum::<f64>() - timed as f64 * timer).max(0.0)
        };
        let per_cycle = |x: f64| x / cycles as f64;
        let controller_us = per_cycle(net(&self.controller_us));
        if controller_us <= 0.0 {
            return None;
        }
        let twin_us = per_cycle(net(&self.twin_us));
        let feedback_us = per_cycle(net(&self.feedback_us));
        let adjust_us = per_cycle(net(&self.adjust_us));
        let whole: Vec<f64> = self
            .twin_us
            .iter()
            .zip(&self.feedback_us)
            .map(|(t, f)| t + f)
            .collect();
        let median_ratio = match (median(&whole), median(&self.controller_us)) {
            (Some(t), Some(c)) if c > 0.0 => Some(t / c),
            _ => None,
        };
        Some(TwinCost {
            cycles: cycles as u64,
            timer_ns: timer * 1e3,
            controller_us,
            twin_us,
            feedback_us,
            adjust_us,
            twin_ratio: twin_us / controller_us,
            feedback_ratio: feedback_us / controller_us,
            total_ratio: (twin_us + feedback_us) / controller_us,
            adjust_ratio: adjust_us / controller_us,
            median_ratio,
        })
    }
}

/// One line per degeneracy of each channel's final window ([`Twin::health`] with `shuffles`
/// permutations from `seed`), naming the channel; empty when no channel is degenerate. A
/// check that cannot run (`shuffles` out of range) is one line saying why.
pub fn health_warnings(twin: &Twin, shuffles: usize, seed: u64) -> Vec<String> {
    let names: Vec<&str> = twin.channels().iter().map(|c| c.name()).collect();
    let health = match twin.health(shuffles, seed) {
        Ok(h) => h,
        Err(e) => return vec![format!("channel health check not run: {e}")],
    };
    health
        .iter()
        .flat_map(|h| describe(h, names.get(h.channel).copied().unwrap_or("?")))
        .collect()
}

fn describe(h: &ChannelHealth, name: &str) -> Vec<String> {
    let mut out = Vec::new();
    if h.action_determined_by_state {
        out.push(format!(
            "channel {name}: the binned action is a function of the binned state (I(S;A) = H(A)): psi = memory by construction"
        ));
    }
    if h.action_at_null {
        out.push(format!(
            "channel {name}: I(A;S'|S) = {:.4} bits is within its shuffled null (95th percentile {:.4} bits) over the final window: psi is memory plus estimator bias",
            h.i_a_s_next_given_s, h.null_p95
        ));
    }
    out
}

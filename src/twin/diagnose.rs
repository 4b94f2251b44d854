use super::detect::Detector;
use super::deviation::{Deviation, Direction, Metric};
use super::monitor::Detection;
use crate::signal::Cause;

/// Turns the deviations of an alarm into a cause. Object safe: the twin holds
/// `Box<dyn Diagnose + Send>`, so a user can replace the rules.
///
/// Two ways to answer, both called by [`Twin::push`](super::Twin::push):
///
/// * [`diagnose`](Self::diagnose) — at the alarm, from the deviations firing at that cycle
///   (the answer goes into [`Detection::cause`] and the channel's
///   [`TwinSignal`](crate::signal::TwinSignal));
/// * [`on_cycle`](Self::on_cycle) — once per monitored cycle, after the detectors ran, with
///   the cycle's new alarms and every channel's active deviations: an online diagnosis can
///   watch the cycles after an alarm and name the cause later (the answer goes into
///   [`TwinReport::diagnoses`](super::TwinReport::diagnoses)). The default does nothing, so
///   rules that only read the alarm (such as [`PaperRules`]) implement `diagnose` alone.
pub trait Diagnose {
    /// The cause of an alarm whose firing deviations are `evidence` (never empty).
    fn diagnose(&self, evidence: &[Deviation]) -> Cause;

    /// Sees one monitored cycle; returns a cause named at this cycle for an earlier (or this)
    /// alarm, if any. Called after every push while the twin has detectors (calibrating or
    /// monitoring). The default names nothing.
    fn on_cycle(&mut self, cycle: &CycleEvidence<'_>) -> Option<LateDiagnosis> {
        let _ = cycle;
        None
    }

    /// Forgets any alarm being watched: called by [`Twin::end_run`](super::Twin::end_run) and
    /// whenever the twin installs a baseline. The default does nothing.
    fn reset(&mut self) {}

    /// A short name of the diagnosis, for reports ([`Twin::diagnosis_name`](super::Twin::diagnosis_name)).
    /// The default is `"custom"`.
    fn name(&self) -> &'static str {
        "custom"
    }
}

/// What an online diagnosis sees of one monitored cycle (see [`Diagnose::on_cycle`]).
#[derive(Clone, Copy, Debug)]
pub struct CycleEvidence<'a> {
    /// Time of the cycle, s.
    pub time_s: f64,
    /// The alarms raised at this cycle (empty on most cycles).
    pub detections: &'a [Detection],
    /// Every channel's deviations firing at this cycle.
    pub active: ActiveDeviations<'a>,
}

/// The deviations firing at one cycle, per channel: a view of the twin's detectors (no copy)
/// or of slices a caller assembled.
#[derive(Clone, Copy, Debug)]
pub struct ActiveDeviations<'a>(ActiveInner<'a>);

#[derive(Clone, Copy, Debug)]
enum ActiveInner<'a> {
    Detectors(&'a [Detector]),
    Slices(&'a [&'a [Deviation]]),
}

impl<'a> ActiveDeviations<'a> {
    /// The active deviations of each detector (channel `i` is `detectors[i]`).
    pub fn from_detectors(detectors: &'a [Detector]) -> Self {
        ActiveDeviations(ActiveInner::Detectors(detectors))
    }

    /// Deviations given per channel (channel `i` is `per_channel[i]`).
    pub fn from_slices(per_channel: &'a [&'a [Deviation]]) -> Self {
        ActiveDeviations(ActiveInner::Slices(per_channel))
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        match self.0 {
            ActiveInner::Detectors(d) => d.len(),
            ActiveInner::Slices(s) => s.len(),
        }
    }

    /// Channel `i`'s active deviations (empty when `i` is out of range).
    pub fn channel(&self, i: usize) -> &'a [Deviation] {
        match self.0 {
            ActiveInner::Detectors(d) => d.get(i).map_or(&[], Detector::active),
            ActiveInner::Slices(s) => s.get(i).copied().unwrap_or(&[]),
        }
    }

    /// True when no channel has an active deviation.
    pub fn is_empty(&self) -> bool {
        (0..self.channels()).all(|i| self.channel(i).is_empty())
    }
}

/// A cause named by an online diagnosis some cycles after the alarm it explains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LateDiagnosis {
    /// Time of the alarm the cause is for, s.
    pub alarm_time_s: f64,
    /// Time of the cycle at which the cause was named, s.
    pub time_s: f64,
    /// The cause.
    pub cause: Cause,
}

/// The paper's reading (section V.B), as a rule list applied in order:
///
/// 1. `H(S)` **up** and the cross-entropy **up** while Λψ is not deviating → **sensor
///    degradation** (noise spreads the state over more bins and makes transitions look
///    unfamiliar, while the actions keep their effect);
/// 2. Λψ **up** → **constraints too tight**;
/// 3. Λψ **down** → **prediction model error**;
/// 4. ψ **down** (Λψ steady, since rules 2–3 did not match) → **model mismatch**;
/// 5. μψ **down** → **environment or dynamics changing**;
/// 6. baseline cross-entropy or local entanglement deviating alone → **model mismatch** (the
///    transition law moved away from the baseline's, which mutual information alone may miss);
/// 7. anything else → **unknown**.
///
/// The paper states rules 2–5; rule 1 answers its call to tell sensor degradation from
/// environmental change, and rule 6 covers the baseline-referenced measures. All are hypotheses
/// that the validation study tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PaperRules;

fn any(evidence: &[Deviation], metric: Metric, direction: Direction) -> bool {
    evidence
        .iter()
        .any(|d| d.metric == metric && d.direction == direction)
}

fn touches(evidence: &[Deviation], metric: Metric) -> bool {
    evidence.iter().any(|d| d.metric == metric)
}

impl Diagnose for PaperRules {
    /// `"paper-rules"`.
    fn name(&self) -> &'static str {
        "paper-rules"
    }

    fn diagnose(&self, e: &[Deviation]) -> Cause {
        use Direction::{Down, Up};
        let cross_up = any(e, Metric::CrossEntropy, Up) || any(e, Metric::CrossEntropyMean, Up);
        if any(e, Metric::EntropyS, Up) && cross_up && !touches(e, Metric::Asymmetry) {
            Cause::SensorDegradation
        } else if any(e, Metric::Asymmetry, Up) {
            Cause::ConstraintsTooTight
        } else if any(e, Metric::Asymmetry, Down) {
            Cause::PredictionModelError
        } else if any(e, Metric::Psi, Down) {
            Cause::ModelMismatch
        } else if any(e, Metric::Memory, Down) {
            Cause::EnvironmentChange
        } else if touches(e, Metric::CrossEntropy)
            || touches(e, Metric::CrossEntropyMean)
            || touches(e, Metric::LocalEntanglement)
            || touches(e, Metric::LocalEntanglementMean)
        {
            Cause::ModelMismatch
        } else {
            Cause::Unknown
        }
    }
}

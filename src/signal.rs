//! What the twin tells the rest of the loop: the diagnosed [`Cause`] of a deviation and the
//! per-channel [`TwinSignal`] an adaptation policy reads.
//!
//! Below both the twin (which produces them) and the adaptation layer (which consumes them);
//! it depends on [`metrics`](crate::metrics) only. Builds without the standard library.

use crate::metrics::EntanglementMetrics;

/// What the twin's diagnosis attributes a deviation to (the paper's section V.B reading, plus
/// sensor degradation, which the paper asks to tell apart from environmental change).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum Cause {
    /// ψ falls while Λψ holds: the controller's model no longer matches the plant.
    ModelMismatch,
    /// Λψ rises: actions bind to outcomes more than states do — the constraints are too tight.
    ConstraintsTooTight,
    /// Λψ falls: actions no longer produce the predicted outcomes — prediction model error.
    PredictionModelError,
    /// μψ falls: the state's own evolution changed — environment or dynamics changing.
    EnvironmentChange,
    /// The state's entropy rises with its self-information falling and the baseline
    /// cross-entropy up, while actions keep their effect: the measurements degraded.
    SensorDegradation,
    /// A deviation no rule explains.
    Unknown,
}

impl Cause {
    /// `snake_case` name, as written in reports.
    pub fn name(self) -> &'static str {
        match self {
            Cause::ModelMismatch => "model_mismatch",
            Cause::ConstraintsTooTight => "constraints_too_tight",
            Cause::PredictionModelError => "prediction_model_error",
            Cause::EnvironmentChange => "environment_change",
            Cause::SensorDegradation => "sensor_degradation",
            Cause::Unknown => "unknown",
        }
    }
}

/// `impl Display` writing the type's `name()`, for the enums named in reports.
macro_rules! display_by_name {
    ($($t:ty),+ $(,)?) => {$(
        impl core::fmt::Display for $t {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    )+};
}
pub(crate) use display_by_name;

display_by_name!(Cause);

/// What the twin tells a policy about one channel at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwinSignal {
    /// Time of the signal, in seconds.
    pub time_s: f64,
    /// Index of the channel the signal is about.
    pub channel: usize,
    /// Metrics of the current window.
    pub current: EntanglementMetrics,
    /// Baseline (nominal) metrics.
    pub baseline: EntanglementMetrics,
    /// True while the detector raises an alarm on this channel.
    pub alarm: bool,
    /// The diagnosed cause while an alarm is raised.
    pub cause: Option<Cause>,
}

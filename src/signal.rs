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

/// One of the three core metrics whose threshold crossings a [`TwinSignal`] carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CoreMetric {
    /// Entanglement `ψ = I(S,A;S')`.
    Psi,
    /// Asymmetry `Λψ`.
    Asymmetry,
    /// Memory `μψ = I(S;S')`.
    Memory,
}

/// Which core metrics cross their detection thresholds at this cycle, and which way: the
/// detector's tests (magnitude, persistence, gradient) on `ψ`, `Λψ` and `μψ` that fire on the
/// signal's channel. A compact set (one byte), `Copy`.
///
/// ```
/// use infotwin::signal::{CoreMetric, Crossings};
/// let c = Crossings::NONE.with(CoreMetric::Psi, false);
/// assert!(c.down(CoreMetric::Psi) && !c.up(CoreMetric::Psi));
/// assert!(!c.down(CoreMetric::Memory));
/// assert!(!c.is_empty());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Crossings(u8);

impl Crossings {
    /// No metric crosses.
    pub const NONE: Crossings = Crossings(0);

    fn bit(metric: CoreMetric, up: bool) -> u8 {
        let m = match metric {
            CoreMetric::Psi => 0,
            CoreMetric::Asymmetry => 2,
            CoreMetric::Memory => 4,
        };
        1 << (m + u8::from(up))
    }

    /// This set with `metric` crossing upward (`up`) or downward.
    #[must_use]
    pub fn with(self, metric: CoreMetric, up: bool) -> Self {
        Crossings(self.0 | Self::bit(metric, up))
    }

    /// True when `metric` crosses its threshold upward.
    pub fn up(self, metric: CoreMetric) -> bool {
        self.0 & Self::bit(metric, true) != 0
    }

    /// True when `metric` crosses its threshold downward.
    pub fn down(self, metric: CoreMetric) -> bool {
        self.0 & Self::bit(metric, false) != 0
    }

    /// True when no core metric crosses.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
}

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
    /// The core metrics crossing their thresholds at this cycle (empty without an alarm, and
    /// without a baseline).
    pub crossings: Crossings,
}

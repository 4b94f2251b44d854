use super::InputError;

/// Outcome of one control computation (a numerical outcome, not an error).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum SolveStatus {
    /// Solved to the requested tolerance.
    Solved,
    /// Solved to a reduced tolerance.
    AlmostSolved,
    /// The problem was found infeasible; a fallback action was applied.
    Infeasible,
    /// The iteration limit was reached; a fallback action was applied.
    IterationLimit,
    /// The time limit was reached; a fallback action was applied.
    TimeLimit,
    /// The solver failed numerically; a fallback action was applied.
    NumericalError,
}

impl SolveStatus {
    /// True when the action came from a (possibly approximate) solution, not a fallback.
    pub fn is_solved(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
}

/// What a controller reports about one cycle, beside the action itself.
///
/// The fields are what an optimizing controller knows about its solve; a controller without an
/// optimizer (a PID, a lookup table) reports none of them: [`ControlReport::plain`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlReport {
    /// Solver outcome (`None`: the controller has no solver).
    pub status: Option<SolveStatus>,
    /// Optimal cost of the cycle's problem (`None` when the controller has no cost, or the
    /// solve failed).
    pub cost: Option<f64>,
    /// Number of inequality constraints active at the solution (`None` when the controller
    /// has no constraints to report, or the solve failed).
    pub active_constraints: Option<u32>,
}

impl ControlReport {
    /// The report of a controller without an optimizer: no status, cost or constraints.
    pub fn plain() -> Self {
        ControlReport::default()
    }

    /// The report of an optimizer's solve (cost and active constraints `None` on a failed one).
    pub fn from_solver(
        status: SolveStatus,
        cost: Option<f64>,
        active_constraints: Option<u32>,
    ) -> Self {
        ControlReport {
            status: Some(status),
            cost,
            active_constraints,
        }
    }

    /// False only when an optimizer reported a failed solve (the action is then a fallback);
    /// true for a plain report.
    pub fn action_is_solution(&self) -> bool {
        self.status.is_none_or(SolveStatus::is_solved)
    }
}

/// A parameter a user's controller defines: its own `snake_case` name and unit, reported under
/// that name. Its envelope comes from its [`ParameterSpec`] like any other parameter's.
///
/// Two custom parameters are the same parameter when name and unit agree.
///
/// ```
/// use infotwin::traits::{CustomParameter, Parameter};
/// const KP: Parameter = Parameter::Custom(CustomParameter { name: "kp", unit: "1/m" });
/// assert_eq!(KP.name(), "kp");
/// assert_eq!(KP.unit(), "1/m");
/// assert_eq!(KP.to_string(), "kp");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CustomParameter {
    /// `snake_case` name, as written in reports.
    pub name: &'static str,
    /// Unit of the value (`""` for dimensionless).
    pub unit: &'static str,
}

/// A tunable controller (or estimator) parameter the twin may adjust: the paper's eq. 8–12,
/// the cost weights beside eq. 8, and the remedies of the cause-routed policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum Parameter {
    /// Prediction horizon `Np`, in steps (eq. 8).
    PredictionHorizon,
    /// Scale on the nominal input bounds, dimensionless (eq. 9).
    InputBoundScale,
    /// Model drag coefficient, in the controller's model units (eq. 10).
    DragCoefficient,
    /// Sampling time `Ts`, in seconds (eq. 11).
    SamplingTime,
    /// Scale on the estimator's nominal process-noise covariance `Q`, dimensionless (eq. 12).
    EstimatorNoiseScale,
    /// Scale on the nominal state weight of the cost, dimensionless.
    StateWeightScale,
    /// Scale on the nominal input weight of the cost, dimensionless.
    InputWeightScale,
    /// Scale on the prediction model's input matrix `B` (input effectiveness: 1 nominal, 0.5
    /// an actuator delivering half its command), dimensionless.
    ActuatorGain,
    /// Gain of a disturbance observer (offset-free control), dimensionless: 0 off, larger
    /// faster. The cause-routed policy's remedy for a model mismatch when no model parameter
    /// can be re-identified.
    DisturbanceObserverGain,
    /// Scale on the estimator's nominal measurement-noise covariance `R`, dimensionless (1
    /// nominal, larger: trust the measurements less). Goes to the estimator
    /// ([`StateEstimator::set_measurement_noise_scale`](super::StateEstimator::set_measurement_noise_scale)),
    /// not the controller. The cause-routed policy's remedy for sensor degradation.
    MeasurementNoiseScale,
    /// Tube margin `m` of a constraint-tightened MPC, in tube widths (0 nominal, larger: keep
    /// the predicted states further inside their bounds). With per-state widths `w` the state
    /// box `[x_lo, x_hi]` is tightened to `[x_lo + m·w, x_hi − m·w]`
    /// (`LinearMpcBuilder::tube_widths`, feature `mpc`). The
    /// cause-routed policy's robustness remedy for an environment change, beside the horizon.
    TubeMargin,
    /// A parameter defined by the user's controller, under its own name and unit.
    Custom(CustomParameter),
}

impl Parameter {
    /// `snake_case` name, as written in reports.
    pub fn name(self) -> &'static str {
        match self {
            Parameter::PredictionHorizon => "prediction_horizon",
            Parameter::InputBoundScale => "input_bound_scale",
            Parameter::DragCoefficient => "drag_coefficient",
            Parameter::SamplingTime => "sampling_time_s",
            Parameter::EstimatorNoiseScale => "estimator_noise_scale",
            Parameter::StateWeightScale => "state_weight_scale",
            Parameter::InputWeightScale => "input_weight_scale",
            Parameter::ActuatorGain => "actuator_gain",
            Parameter::DisturbanceObserverGain => "disturbance_observer_gain",
            Parameter::MeasurementNoiseScale => "measurement_noise_scale",
            Parameter::TubeMargin => "tube_margin",
            Parameter::Custom(c) => c.name,
        }
    }

    /// Unit of the value: `"steps"`, `"s"`, the custom parameter's own, or `""` for the
    /// dimensionless scales and the drag coefficient (whose unit is the model's).
    pub fn unit(self) -> &'static str {
        match self {
            Parameter::PredictionHorizon => "steps",
            Parameter::SamplingTime => "s",
            Parameter::DragCoefficient
            | Parameter::InputBoundScale
            | Parameter::EstimatorNoiseScale
            | Parameter::StateWeightScale
            | Parameter::InputWeightScale
            | Parameter::ActuatorGain
            | Parameter::DisturbanceObserverGain
            | Parameter::MeasurementNoiseScale
            | Parameter::TubeMargin => "",
            Parameter::Custom(c) => c.unit,
        }
    }
}

crate::signal::display_by_name!(Parameter);

/// The safe envelope of a tunable parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParameterSpec {
    /// Which parameter.
    pub parameter: Parameter,
    /// Nominal (design) value.
    pub nominal: f64,
    /// Smallest allowed value.
    pub min: f64,
    /// Largest allowed value.
    pub max: f64,
    /// Largest allowed change per second (`f64::INFINITY` for none).
    pub max_rate_per_s: f64,
}

impl ParameterSpec {
    /// The envelope of `parameter`: nominal value, bounds and largest change per second
    /// (checked where it is used, e.g. by [`BoundedParameter::new`](crate::adapt::BoundedParameter::new)).
    pub const fn new(
        parameter: Parameter,
        nominal: f64,
        min: f64,
        max: f64,
        max_rate_per_s: f64,
    ) -> Self {
        ParameterSpec {
            parameter,
            nominal,
            min,
            max,
            max_rate_per_s,
        }
    }
}

/// A parameter's envelope and its current value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParameterState {
    /// The envelope.
    pub spec: ParameterSpec,
    /// The value in force.
    pub value: f64,
}

/// A request to set a parameter to a new value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adjustment {
    /// Which parameter.
    pub parameter: Parameter,
    /// The requested value, in the parameter's units.
    pub value: f64,
}

/// Errors of a controller.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ControllerError {
    /// A slice has the wrong length, or the estimate or reference holds a NaN or ±∞.
    ///
    /// (Since issue 11 the two slice checks are one [`InputError`] shared with
    /// [`EstimatorError`](super::EstimatorError); they were the variants `DimensionMismatch`
    /// and `NonFinite` of this enum.)
    #[error(transparent)]
    Input(#[from] InputError),
    /// The controller does not expose this parameter.
    #[error("parameter {0} is not adjustable on this controller")]
    UnsupportedParameter(Parameter),
    /// The requested value is outside the parameter's envelope (or not finite).
    #[error("{parameter} = {value} is outside [{min}, {max}]")]
    OutOfBounds {
        /// Which parameter.
        parameter: Parameter,
        /// The rejected value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The adjustment was valid but rebuilding the controller with it failed; the previous
    /// configuration stays in force.
    #[error("could not apply {parameter} = {value}: the rebuilt problem is invalid")]
    RebuildFailed {
        /// Which parameter.
        parameter: Parameter,
        /// The value that was tried.
        value: f64,
    },
}

/// What [`Controller::compute`] returns: the cycle's report, or why the inputs were refused.
pub type ControlResult = Result<ControlReport, ControllerError>;

/// A feedback controller the twin can watch and tune.
///
/// Each cycle the runner calls [`compute`](Controller::compute) with the state estimate and
/// the reference; the controller writes the action and returns a [`ControlReport`]. It then
/// exposes the *optimizer inputs* of that cycle (tracking error, predicted state, cost, active
/// constraints: whatever it bases its decision on) through
/// [`optimizer_inputs`](Controller::optimizer_inputs): these are the `S` of the twin.
///
/// Adjustments from the twin arrive through [`apply`](Controller::apply), which validates them
/// against the controller's [`parameters`](Controller::parameters) and refuses out-of-envelope
/// values, leaving the controller unchanged.
///
/// Object safe: a runner may hold `Box<dyn Controller>`.
pub trait Controller {
    /// Length of the state estimate [`compute`](Controller::compute) takes.
    fn state_dim(&self) -> usize;

    /// Length of the reference [`compute`](Controller::compute) takes.
    fn reference_dim(&self) -> usize;

    /// Length of the action [`compute`](Controller::compute) writes.
    fn action_dim(&self) -> usize;

    /// Checks the three slices of [`compute`](Controller::compute) against
    /// [`state_dim`](Controller::state_dim), [`reference_dim`](Controller::reference_dim) and
    /// [`action_dim`](Controller::action_dim), in that order (an implementation's first lines).
    ///
    /// # Errors
    /// [`ControllerError::Input`] with the first [`InputError::DimensionMismatch`], naming
    /// `estimate`, `reference` or `action`.
    fn check_compute_lengths(
        &self,
        estimate: &[f64],
        reference: &[f64],
        action: &[f64],
    ) -> Result<(), ControllerError> {
        InputError::check_len("estimate", estimate, self.state_dim())?;
        InputError::check_len("reference", reference, self.reference_dim())?;
        InputError::check_len("action", action, self.action_dim())?;
        Ok(())
    }

    /// Computes the action for this cycle into `action`.
    ///
    /// A numerical failure of the optimizer is not an error: it is reported in
    /// [`ControlReport::status`] and a documented fallback action is written. A controller
    /// without an optimizer returns [`ControlReport::plain`].
    ///
    /// # Errors
    /// [`ControllerError::Input`] (a slice of the wrong length, a non-finite value); `action`
    /// is then left unchanged.
    fn compute(&mut self, estimate: &[f64], reference: &[f64], action: &mut [f64])
        -> ControlResult;

    /// Number of optimizer-input features [`optimizer_inputs`](Controller::optimizer_inputs)
    /// writes (0 by default).
    fn optimizer_input_dim(&self) -> usize {
        0
    }

    /// Writes the optimizer inputs of the last [`compute`](Controller::compute) into `out`
    /// (`out.len() == optimizer_input_dim()`). The default writes nothing.
    fn optimizer_inputs(&self, out: &mut [f64]) {
        let _ = out;
    }

    /// The envelopes of the adjustable parameters (none by default).
    fn parameters(&self) -> &[ParameterSpec] {
        &[]
    }

    /// Current value of `parameter`, or `None` when it is not adjustable.
    fn parameter_value(&self, parameter: Parameter) -> Option<f64> {
        let _ = parameter;
        None
    }

    /// Applies a validated adjustment at the start of the next cycle.
    ///
    /// # Errors
    /// [`ControllerError::UnsupportedParameter`], [`ControllerError::OutOfBounds`] or
    /// [`ControllerError::RebuildFailed`]; the controller is then unchanged.
    fn apply(&mut self, adjustment: &Adjustment) -> Result<(), ControllerError> {
        Err(ControllerError::UnsupportedParameter(adjustment.parameter))
    }
}

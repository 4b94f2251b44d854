use crate::traits::Parameter;

/// Errors raised while building or reconfiguring a model, a Riccati solution, a Kalman filter
/// or a linear MPC (one type for the whole linear stack: the same mistake reads the same
/// wherever it is made).
///
/// Matrices are given as row-major `f64` slices; `what` names the offending argument
/// (`"A"`, `"Q"`, `"u_max"`, …).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A dimension is zero where at least one entry is needed.
    #[error("{what} = 0 is invalid: the dimension must be at least 1")]
    EmptyDimension {
        /// Which dimension.
        what: &'static str,
    },
    /// The dimensions of a matrix are so large that its entry count overflows `usize`.
    #[error("{what}: a {rows} x {cols} matrix is too large (its entry count overflows usize)")]
    DimensionTooLarge {
        /// Which argument.
        what: &'static str,
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
    /// A slice has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A value is NaN or ±∞ where a finite value is required.
    #[error("{what}[{index}] is not finite (NaN or ±inf): every entry must be finite")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// Row-major index of the bad value.
        index: usize,
    },
    /// A matrix that must be symmetric is not (relative asymmetry above `1e-9`).
    #[error("{what} is not symmetric")]
    NotSymmetric {
        /// Which matrix.
        what: &'static str,
    },
    /// A matrix that must be positive semidefinite has a negative eigenvalue.
    #[error("{what} is not positive semidefinite")]
    NotPositiveSemidefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A matrix that must be positive definite is not (its Cholesky factorisation failed).
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// The sampling time is not positive and finite.
    #[error("sampling time = {0} s is invalid: it must be finite and > 0")]
    InvalidSamplingTime(f64),
    /// The prediction horizon is outside `1..=MAX_HORIZON`.
    #[error(
        "prediction horizon = {0} is invalid: it must be in 1..={max}",
        max = super::MAX_HORIZON
    )]
    InvalidHorizon(usize),
    /// A lower bound exceeds its upper bound.
    #[error("{what}[{index}] = [{lo}, {hi}] is invalid: it must have lower <= upper")]
    InvertedBounds {
        /// Which bound pair.
        what: &'static str,
        /// Component index.
        index: usize,
        /// The lower bound given.
        lo: f64,
        /// The upper bound given.
        hi: f64,
    },
    /// A scalar setting is outside its valid range.
    #[error("setting {what} = {value} is invalid: {reason}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
        /// The rejected value.
        value: f64,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// The matrix exponential of the zero-order-hold discretisation is not finite (the
    /// continuous model or the sampling time is too large).
    #[error("zero-order-hold discretisation overflowed (model or sampling time too large)")]
    DiscretizationFailed,
    /// The Riccati iteration did not converge to a stabilising solution (the model may not be
    /// stabilisable with these weights, or it needs more iterations).
    #[error(
        "Riccati iteration did not converge after {iterations} iterations (residual {residual:e})"
    )]
    RiccatiNotConverged {
        /// Iterations performed.
        iterations: usize,
        /// Relative residual (or relative change) at the end, NaN if not finite.
        residual: f64,
    },
    /// A parameter envelope was given for a parameter this controller cannot adjust (for
    /// example [`Parameter::DragCoefficient`] on a model without a drag sensitivity).
    #[error("parameter {0} is not adjustable on this controller")]
    UnsupportedParameter(Parameter),
    /// A parameter envelope is malformed, or the configured value lies outside it.
    #[error("envelope of {parameter} is invalid: {reason}")]
    InvalidParameterSpec {
        /// Which parameter.
        parameter: Parameter,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// Clarabel refused the problem data or settings.
    #[error("QP solver setup failed: {0}")]
    SolverSetup(String),
}

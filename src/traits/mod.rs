//! The plug-in points: what a plant, a controller, a discretizer and an adaptation policy
//! must provide.
//!
//! | trait | used as `dyn`? | role |
//! |---|---|---|
//! | [`Plant`] | yes (object safe) | advances the true system one step, returns measurements |
//! | [`Controller`] | yes (object safe) | computes the action and reports the optimizer inputs the twin watches; applies validated adjustments |
//! | [`Discretizer`] | yes (object safe; the composite holds `Box<dyn Discretizer>`) | maps real values to a symbol, counting rejections |
//! | [`StateEstimator`] | yes (object safe) | turns measurements into the estimate the controller acts on |
//! | [`AdaptationPolicy`] | yes (object safe) | turns a twin signal and the current parameters into bounded adjustments |
//!
//! All four take and return plain `f64` slices and small structs, write into caller-provided
//! buffers on the per-cycle path, and report failures as typed errors, never panics.

mod adaptation;
mod controller;
mod discretizer;
mod estimator;
mod plant;

pub use adaptation::{AdaptationPolicy, Cause, TwinSignal};
pub use controller::{
    Adjustment, ControlReport, Controller, ControllerError, Parameter, ParameterSpec,
    ParameterState, SolveStatus,
};
pub use discretizer::{BinCounters, Discretizer, Placement};
pub use estimator::{EstimatorError, StateEstimator};
pub use plant::{Plant, PlantError};

//! The plug-in points: what a plant, a controller, a state estimator and a discretizer must
//! provide. (The fourth seam, the adaptation policy, lives with its signal in
//! [`adapt::AdaptationPolicy`](crate::adapt::AdaptationPolicy).)
//!
//! This module imports nothing else of the crate: every other module builds on it.
//!
//! | trait | used as `dyn`? | role |
//! |---|---|---|
//! | [`Plant`] | yes (object safe) | advances the true system one step, returns measurements |
//! | [`Controller`] | yes (object safe) | computes the action and reports the optimizer inputs the twin watches; applies validated adjustments |
//! | [`Discretizer`] | yes (object safe; the composite holds `Box<dyn Discretizer>`) | maps real values to a symbol, counting rejections |
//! | [`StateEstimator`] | yes (object safe) | turns measurements into the estimate the controller acts on |
//!
//! All take and return plain `f64` slices and small structs, write into caller-provided
//! buffers on the per-cycle path, and report failures as typed errors, never panics.

mod controller;
mod discretizer;
mod estimator;
mod input;
mod plant;

pub use controller::{
    Adjustment, ControlReport, ControlResult, Controller, ControllerError, CustomParameter,
    Parameter, ParameterSpec, ParameterState, SolveStatus,
};
pub use discretizer::{BinCounters, DiscretizeError, Discretizer, Placement};
pub use estimator::{EstimatorError, StateEstimator};
pub use input::InputError;
pub use plant::{Plant, PlantError};

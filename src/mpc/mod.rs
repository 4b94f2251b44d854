//! Linear model predictive control on Clarabel (feature `mpc`).
//!
//! | item | what |
//! |---|---|
//! | [`LinearMpc`] | the MPC, a [`Controller`](crate::traits::Controller), built by [`LinearMpcBuilder`] |
//! | [`LinearModel`], [`ContinuousModel`], [`expm`], [`dare`] | re-exported from [`model`](crate::model), where they live (feature `model`, no QP solver) |
//!
//! Matrices are passed as row-major `f64` slices throughout; errors are
//! [`ModelError`] (from `model`, re-exported here).
//!
//! # Example
//!
//! A double integrator from its continuous model, with an adjustable sampling time:
//!
//! ```
//! use infotwin::mpc::{ContinuousModel, LinearMpc};
//! use infotwin::traits::{Adjustment, Controller, Parameter, ParameterSpec};
//!
//! let plant = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0])?;
//! let mut mpc = LinearMpc::builder_continuous(plant, 0.1)
//!     .input_bounds(&[-2.0], &[2.0])
//!     .parameter(ParameterSpec {
//!         parameter: Parameter::SamplingTime,
//!         nominal: 0.1, min: 0.02, max: 0.2, max_rate_per_s: f64::INFINITY,
//!     })
//!     .build()?;
//! mpc.apply(&Adjustment { parameter: Parameter::SamplingTime, value: 0.05 })?;
//! assert!((mpc.model().a()[1] - 0.05).abs() < 1e-15);
//!
//! let mut u = [0.0];
//! mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u)?;
//! assert!(u[0] < 0.0 && u[0] >= -2.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod controller;
mod qp;
mod unconstrained;

pub use crate::model::{
    dare, expm, ContinuousModel, LinearModel, ModelError, RiccatiSettings, RiccatiSolution,
    MAX_HORIZON,
};
pub use controller::{LinearMpc, LinearMpcBuilder, TerminalCost};

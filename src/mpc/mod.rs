//! Linear model predictive control on Clarabel (feature `mpc`).
//!
//! | item | what |
//! |---|---|
//! | [`LinearModel`] | discrete-time `x⁺ = A x + B u + d` with sampling time `Ts` |
//! | [`ContinuousModel`] | `ẋ = (Ac0 + c·E) x + Bc u + cc`, exact zero-order-hold discretisation |
//! | [`expm`] | matrix exponential (scaling and squaring, Padé) |
//! | [`dare`] | discrete algebraic Riccati equation (doubling iteration) and LQR gain |
//! | [`LinearMpc`] | the MPC, a [`Controller`](crate::traits::Controller), built by [`LinearMpcBuilder`] |
//!
//! Matrices are passed as row-major `f64` slices throughout; errors are [`MpcError`].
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
pub(crate) mod dense;
mod error;
mod expm;
mod model;
mod qp;
mod riccati;

pub use controller::{LinearMpc, LinearMpcBuilder, TerminalCost};
pub use error::MpcError;
pub use expm::expm;
pub use model::{ContinuousModel, LinearModel};
pub use riccati::{dare, RiccatiOptions, RiccatiSolution};

/// Largest prediction horizon a [`LinearMpc`] accepts, in steps.
pub const MAX_HORIZON: usize = 1000;

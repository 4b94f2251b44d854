//! Linear models and the dense linear algebra under the MPC and the Kalman filter (feature
//! `model`: faer, no QP solver).
//!
//! | item | what |
//! |---|---|
//! | [`LinearModel`] | discrete-time `x⁺ = A x + B u + d` with sampling time `Ts` |
//! | [`ContinuousModel`] | `ẋ = (Ac0 + c·E) x + Bc u + cc`, exact zero-order-hold discretisation |
//! | [`expm`] | matrix exponential (scaling and squaring, Padé) |
//! | [`dare`] | discrete algebraic Riccati equation (doubling iteration) and LQR gain |
//! | [`ModelError`] | what can be wrong with a model, a weight, a covariance or a setting — shared by the models, the Kalman filter and the MPC |
//!
//! Matrices are passed as row-major `f64` slices throughout.

pub(crate) mod dense;
mod error;
mod expm;
mod linear;
mod riccati;

pub use error::ModelError;
pub use expm::expm;
pub use linear::{ContinuousModel, LinearModel};
pub use riccati::{dare, RiccatiSettings, RiccatiSolution};

/// Largest prediction horizon a [`LinearMpc`](crate::mpc::LinearMpc) accepts, in steps.
pub const MAX_HORIZON: usize = 1000;

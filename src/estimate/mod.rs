//! State estimators: the measurement as the estimate ([`PassThrough`], always built) and a
//! linear Kalman filter ([`KalmanFilter`], feature `model`: faer, no QP solver).
//!
//! [`KalmanFilter`] implements [`StateEstimator`](crate::traits::StateEstimator) on the
//! same [`LinearModel`](crate::model::LinearModel) / [`ContinuousModel`](crate::model::ContinuousModel)
//! types the MPC uses; its process-noise scale is the twin's
//! [`Parameter::EstimatorNoiseScale`](crate::traits::Parameter) (eq. 12). Its errors are the
//! linear stack's [`ModelError`](crate::model::ModelError).

#[cfg(feature = "model")]
mod kalman;
mod pass_through;

#[cfg(feature = "model")]
pub use kalman::{KalmanFilter, KalmanFilterBuilder};
pub use pass_through::PassThrough;

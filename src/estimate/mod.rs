//! State estimators: a linear Kalman filter (feature `mpc`).
//!
//! [`KalmanFilter`] implements [`StateEstimator`](crate::traits::StateEstimator) on the
//! same [`LinearModel`](crate::mpc::LinearModel) / [`ContinuousModel`](crate::mpc::ContinuousModel)
//! types the MPC uses; its process-noise scale is the twin's
//! [`Parameter::EstimatorNoiseScale`](crate::traits::Parameter) (eq. 12).

mod kalman;

pub use kalman::{KalmanError, KalmanFilter, KalmanFilterBuilder};

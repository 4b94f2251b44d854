//! State estimators: a linear Kalman filter (feature `mpc`).

//! Linear model predictive control on Clarabel (feature `mpc`).

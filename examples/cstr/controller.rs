//! The controller: the library's linear MPC on the linearisation at the unstable operating
//! point, in error coordinates about the nonlinear steady state of the set point, and a Kalman
//! filter re-linearised at its own estimate every cycle.
//!
//! **Why one fixed linearisation for the MPC.** Over the set points used here (345–355 K) the
//! reactor's Jacobian changes by about 40 % (the rate constant's Arrhenius factor), but the
//! feed-forward — the exact steady state `(C_A, T_c)` of the set point, from the nonlinear
//! model — carries the large-signal part, and the MPC only corrects small errors about it.
//! A fixed model also keeps the QP's structure (Clarabel's in-place updates) and makes the
//! controller's "model" one the twin can adapt: the catalyst activity `α` scales the reaction
//! terms of the Jacobian, `A(α) = A_flow + α·A_rxn`, which is the library's
//! `Parameter::DragCoefficient` (eq. 10's "model drag": the one linear model parameter), nominal
//! 1. The feed-forward uses the same `α`.
//!
//! **Why re-linearise the filter.** The filter's prediction must hold over the whole range of
//! set points, so it uses the Jacobian at its current estimate (successive linearisation, with
//! the affine term that makes the prediction exact to first order); this costs a 4×4 matrix
//! exponential per cycle.
//!
//! Units: the model is per minute; the library's runner and the MPC use seconds, so the
//! Jacobians are divided by 60 here and nowhere else.

use infotwin::estimate::KalmanFilter;
use infotwin::mpc::{ContinuousModel, LinearMpc};
use infotwin::traits::{Parameter, ParameterSpec};

use infotwin::adapt::Equation;

use crate::offset_free::{Law, OffsetFree};
use crate::plant::{CstrParams, MEASUREMENT_NOISE, TC_RANGE_K, TC_RATE_K_PER_MIN};
use crate::run::Balance;

/// Control period, s (0.05 min).
pub const CONTROL_DT_S: f64 = 3.0;
/// Shortest control period eq. 11 may set, s.
pub const MIN_CONTROL_DT_S: f64 = 1.5;
/// The grid of control periods, s.
pub const CONTROL_GRID_S: f64 = 0.5;
/// Operating point `(C_A` mol/L, `T` K, `T_c` K`)`: the classic unstable steady state.
pub const OPERATING_POINT: (f64, f64, f64) = (0.5, 350.0, 300.0);
/// Prediction horizon, steps (1.5 min).
pub const HORIZON: usize = 30;
/// Bound on the MPC's correction `δT_c` about the feed-forward, K.
pub const FEEDBACK_LIMIT: f64 = 40.0;
/// Twin lag: `S' = S(t + 5 cycles)` (15 s).
pub const TWIN_LAG: usize = 5;
/// Twin window, cycles (10 min).
pub const TWIN_WINDOW: usize = 200;

/// Per minute to per second.
const PER_MIN: f64 = 1.0 / 60.0;

/// The MPC's continuous model (per second) with the catalyst-activity sensitivity.
pub fn mpc_model(p: &CstrParams) -> Result<ContinuousModel, infotwin::model::ModelError> {
    let (ca, t, _) = OPERATING_POINT;
    let k = p.k(t);
    let dk = k * p.e_over_r / (t * t);
    let dil = p.q / p.v;
    let beta = p.minus_dh / (p.rho * p.cp);
    let gamma = p.ua / (p.v * p.rho * p.cp);
    let a_flow = [-dil, 0.0, 0.0, -dil - gamma].map(|v| v * PER_MIN);
    let a_rxn = [-k, -dk * ca, beta * k, beta * dk * ca].map(|v| v * PER_MIN);
    ContinuousModel::new(2, 1, &a_flow, &[0.0, gamma * PER_MIN])?.with_drag_sensitivity(&a_rxn, 1.0)
}

/// What the twin may adjust, and within which envelope.
const ENVELOPES: [ParameterSpec; 6] = {
    use Parameter::*;
    [
        ParameterSpec::new(PredictionHorizon, HORIZON as f64, 10.0, 60.0, 0.5),
        ParameterSpec::new(InputBoundScale, 1.0, 0.5, 1.2, 0.02),
        ParameterSpec::new(DragCoefficient, 1.0, 0.5, 1.5, 0.005),
        ParameterSpec::new(StateWeightScale, 1.0, 0.25, 4.0, 0.02),
        ParameterSpec::new(InputWeightScale, 1.0, 0.25, 4.0, 0.02),
        // eq. 11: down to 1.5 s, on a 0.5 s grid
        crate::offset_free::sampling_time_envelope(CONTROL_DT_S, MIN_CONTROL_DT_S),
    ]
};

/// The MPC with the envelopes of what the twin may adjust.
pub fn mpc(p: &CstrParams) -> Result<LinearMpc, Box<dyn std::error::Error>> {
    Ok(LinearMpc::builder_continuous(mpc_model(p)?, CONTROL_DT_S)
        .horizon(HORIZON)
        .state_weight(&[400.0, 1.0])
        .input_weight(&[0.1])
        .input_bounds(&[-FEEDBACK_LIMIT], &[FEEDBACK_LIMIT])
        .iterative_refinement(false)
        .parameters(&ENVELOPES)
        .build()?)
}

/// The MPC tracking the temperature set point in error coordinates.
///
/// Reference: `[T_sp]` (K). With `α` the model's catalyst activity, the feed-forward is the
/// steady state `(C_A*, T_c*)` of `T_sp`; the MPC drives `e = x̂ − (C_A*, T_sp)` to 0 with
/// `δT_c`, and the action is `T_c = T_c* + δT_c`, limited to the jacket's range and rate.
pub type CstrMpc = OffsetFree<Reactor>;

/// The reactor's [`Law`]: the error about the set point's steady state, the feed-forward
/// `T_c*`, the jacket's range and rate. The observer integrates the MPC's one-step residual
/// of `T`, `d̂ ← d̂ + g·r_T/Ts` (K/s), and the coolant is moved by `−d̂/b` (`b` = the jacket's
/// gain on `dT/dt`) to cancel it.
pub struct Reactor {
    params: CstrParams,
    /// This cycle's feed-forward coolant temperature `T_c*`, K.
    tc_ff: f64,
    last: Option<f64>,
}

impl CstrMpc {
    /// Wraps an MPC built by [`mpc`].
    pub fn new(mpc: LinearMpc, params: CstrParams) -> Self {
        OffsetFree::wrap(
            mpc,
            Reactor {
                params,
                tc_ff: 0.0,
                last: None,
            },
        )
    }

    /// The feed-forward `(C_A*, T_c*)` of set point `t_sp` under the model's activity.
    pub fn feed_forward(&self, t_sp: f64) -> (f64, f64) {
        self.law().feed_forward(self.mpc(), t_sp)
    }
}

impl Reactor {
    /// The feed-forward `(C_A*, T_c*)` of set point `t_sp` under `mpc`'s activity.
    fn feed_forward(&self, mpc: &LinearMpc, t_sp: f64) -> (f64, f64) {
        let mut p = self.params;
        p.k0 *= mpc.drag_coefficient().unwrap_or(1.0);
        p.steady_state_at(t_sp)
    }
}

impl Law for Reactor {
    const DIMS: (usize, usize, usize) = (2, 1, 1);
    /// The residual of `T`.
    const RESIDUALS: &'static [usize] = &[3];

    fn error(&mut self, mpc: &LinearMpc, estimate: &[f64], reference: &[f64], error: &mut [f64]) {
        let (ca_ff, tc_ff) = self.feed_forward(mpc, reference[0]);
        self.tc_ff = tc_ff;
        error.copy_from_slice(&[estimate[0] - ca_ff, estimate[1] - reference[0]]);
    }

    fn action(&mut self, mpc: &LinearMpc, _: &[f64], d_hat: &[f64], action: &mut [f64]) {
        let gamma = self.params.ua / (self.params.v * self.params.rho * self.params.cp) * PER_MIN;
        let mut tc = (self.tc_ff + action[0] - d_hat[0] / gamma).clamp(TC_RANGE_K.0, TC_RANGE_K.1);
        if let Some(last) = self.last {
            let max_move = TC_RATE_K_PER_MIN * mpc.sampling_time_s() / 60.0;
            tc = tc.clamp(last - max_move, last + max_move);
        }
        self.last = Some(tc);
        action[0] = tc;
    }
}

/// Process noise per cycle, standard deviations of `(C_A` mol/L, `T` K`)`: the feed's
/// wandering over one 3 s cycle, with margin.
pub const PROCESS_NOISE: [f64; 2] = [1e-3, 0.1];

/// A Kalman filter on `(C_A, T)` started at `x0` with the jacket at `tc0`, re-linearised at
/// its estimate every cycle (the model in force kept when that fails).
pub fn estimator(
    params: CstrParams,
    x0: [f64; 2],
    tc0: f64,
) -> Result<KalmanFilter, Box<dyn std::error::Error>> {
    let model = linearised(&params, x0, tc0)?.discretize(CONTROL_DT_S)?;
    Ok(KalmanFilter::builder(model, &[1.0, 0.0, 0.0, 1.0], 2)
        .process_noise(&PROCESS_NOISE.map(|s| s * s))
        .measurement_noise(&MEASUREMENT_NOISE.map(|s| s * s))
        .initial_state(&x0)
        .initial_covariance(&MEASUREMENT_NOISE.map(|s| s * s))
        .relinearized(move |x, last_action, dt_s| {
            // where the filter believes the reactor is, under the last coolant temperature
            let (x, tc) = ([x[0], x[1]], last_action.first().copied()?);
            if !(x.iter().all(|v| v.is_finite()) && tc.is_finite()) {
                return None;
            }
            linearised(&params, x, tc)
                .and_then(|m| m.discretize(dt_s))
                .ok()
        })
        .build()?)
}

/// The continuous model (per second) linearised at `(x, tc)`, with the affine term that makes
/// it exact there: `ẋ ≈ J x + b T_c + (f(x, T_c) − J x − b T_c)`.
pub fn linearised(
    p: &CstrParams,
    x: [f64; 2],
    tc: f64,
) -> Result<ContinuousModel, infotwin::model::ModelError> {
    let (j, b) = p.jacobian(x[0], x[1]);
    let f = p.rhs(x[0], x[1], tc);
    let c = [
        f[0] - j[0] * x[0] - j[1] * x[1] - b[0] * tc,
        f[1] - j[2] * x[0] - j[3] * x[1] - b[1] * tc,
    ];
    ContinuousModel::new(2, 1, &j.map(|v| v * PER_MIN), &b.map(|v| v * PER_MIN))?
        .with_affine(&c.map(|v| v * PER_MIN))
}

// ---- the twin (set in main.rs's `RunPlant` impl; this file keeps the regressor) ----
//
// * **Channels** — `T`: `S` = the temperature tracking error (the MPC's optimizer input),
//   `A` = the coolant temperature; `CA`: the concentration error and the coolant;
//   `T_resid`: the MPC's one-step prediction residual of `T` (what its model failed to
//   predict) and the coolant. `S' = S(t + 5 cycles)` (15 s), window 200 cycles (10 min),
//   Miller–Madow, 6 quantile bins per feature from a nominal run.
// * **Fit** — the library's fit (`infotwin::fit`) on nominal runs: edges from seed 1000,
//   distribution and metric statistics from seeds 1001–1010, thresholds for one false alarm
//   per hour from seeds 1011–1020, verified on the held-out seeds 1021–1025 (five two-hour
//   runs: 10 h, above the 3 h the rule of three asks for at 1/h). None of them is a
//   scenario's reference seed. Saved as one fitted-twin JSON file and reused while it
//   matches.

/// The catalyst activity seen through the concentration balance: over one cycle (trapezoid),
/// `ΔC_A/Δt − q/V (C_Af − C̄_A) = α · (−k̄ C_A)` with `k` at the nominal `k₀`.
#[derive(Clone, Copy, Debug)]
pub struct ActivityRegressor {
    /// Nominal constants.
    pub params: CstrParams,
}

impl Balance for ActivityRegressor {
    fn equations(&self, x: &[f64], _u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if x.len() < 2 || x_next.len() < 2 {
            return;
        }
        let p = &self.params;
        let dt_min = CONTROL_DT_S / 60.0;
        let ca_mean = 0.5 * (x[0] + x_next[0]);
        let r = 0.5 * (p.k(x[1]) * x[0] + p.k(x_next[1]) * x_next[0]);
        sink(Equation {
            phi: -r,
            y: (x_next[0] - x[0]) / dt_min - p.q / p.v * (p.caf - ca_mean),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_linearisation_predicts_the_nonlinear_step() {
        let p = CstrParams::default();
        for (x, tc) in [([0.5, 350.0], 300.0), ([0.45, 354.0], 295.0)] {
            let m = linearised(&p, x, tc)
                .unwrap()
                .discretize(CONTROL_DT_S)
                .unwrap();
            let mut lin = [0.0; 2];
            m.step(&x, &[tc], &mut lin);
            let exact = crate::plant::Cstr::integrate(&p, x, tc, CONTROL_DT_S / 60.0, 1e-4);
            // from the linearisation point, one step is exact to second order in the step
            assert!((lin[0] - exact[0]).abs() < 1e-4, "{lin:?} vs {exact:?}");
            assert!((lin[1] - exact[1]).abs() < 5e-3, "{lin:?} vs {exact:?}");
        }
    }

    #[test]
    fn mpc_model_is_the_jacobian_at_the_operating_point() {
        let p = CstrParams::default();
        let (ca, t, tc) = OPERATING_POINT;
        let a = mpc_model(&p).unwrap().state_matrix();
        let l = linearised(&p, [ca, t], tc).unwrap().state_matrix();
        for (x, y) in a.iter().zip(&l) {
            assert!((x - y).abs() < 1e-15, "{a:?} vs {l:?}");
        }
    }
}

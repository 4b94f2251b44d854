//! The outer controller: a position MPC on the hover-linearised translational model, its state
//! estimator, and the twin's channels.
//!
//! Why a translational MPC with an inner attitude loop, not a full-state MPC: the rotational
//! dynamics of a 0.5 kg quadrotor are about ten times faster than the translational ones, and
//! the attitude loop at 500 Hz tracks the tilt that a commanded acceleration needs within a few
//! tens of milliseconds. The translational model is then linear (a double integrator per axis
//! with linear drag) and exact up to that lag, so a linear MPC at 50 Hz on it is both correct
//! and cheap. A full-state MPC would need re-linearisation about the attitude at every cycle.
//!
//! Model (per axis i, world frame): `ṗ_i = v_i`, `v̇_i = a_i − (c·e_i / m) v_i`, with `a` the
//! commanded acceleration (gravity excluded: the inner loop adds it), `m` the nominal mass and `c`
//! the linear drag coefficient (N per m/s) that the twin may adapt (eq. 10); `e = (1, 1, 2)`
//! because the airframe's vertical drag coefficient is twice the horizontal one. The nominal
//! `c = 2 c_D v ≈ 0.02 N/(m/s)` linearises the quadratic parasitic drag `c_D |v| v`
//! (c_D = 5e-3 N/(m/s)²) at v = 2 m/s, the figure-eight's typical speed.

use infotwin::estimate::KalmanFilter;
use infotwin::mpc::{ContinuousModel, LinearMpc};
use infotwin::traits::{Parameter, ParameterSpec};

use infotwin::adapt::Equation;

use crate::offset_free::{Law, OffsetFree};
use crate::plant::QuadParams;
use crate::run::Balance;
use crate::sensors::{SensorNoise, MEASUREMENT_DIM};

/// Control period, s (50 Hz).
pub const CONTROL_DT_S: f64 = 0.02;
/// Shortest control period eq. 11 may set, s (100 Hz).
pub const MIN_CONTROL_DT_S: f64 = 0.01;
/// The grid of control periods, s: the inner attitude loop's step (500 Hz).
pub const CONTROL_GRID_S: f64 = 0.002;
/// States of the MPC model: position (3), velocity (3).
pub const NX: usize = 6;
/// Inputs: world-frame acceleration command (3), m/s².
pub const NU: usize = 3;
/// Prediction horizon, steps (0.6 s).
pub const HORIZON: usize = 30;
/// Nominal linear drag coefficient, N/(m/s).
pub const DRAG_NOMINAL: f64 = 0.02;
/// Acceleration command bound per axis, m/s² (the inner loop limits tilt to 35°, i.e. about
/// 6.9 m/s² horizontally).
pub const ACCEL_LIMIT: f64 = 6.0;
/// Bound on the MPC's feedback part `δu` per axis, m/s² (see [`TrackingMpc`]).
pub const FEEDBACK_LIMIT: f64 = 4.5;

/// The continuous translational model with its drag sensitivity.
pub fn translational_model(mass_kg: f64) -> Result<ContinuousModel, infotwin::model::ModelError> {
    let mut ac = vec![0.0; NX * NX];
    let mut bc = vec![0.0; NX * NU];
    let mut e = vec![0.0; NX * NX];
    let axis_drag = [1.0, 1.0, 2.0];
    for i in 0..3 {
        ac[i * NX + 3 + i] = 1.0;
        bc[(3 + i) * NU + i] = 1.0;
        e[(3 + i) * NX + 3 + i] = -axis_drag[i] / mass_kg;
    }
    ContinuousModel::new(NX, NU, &ac, &bc)?.with_drag_sensitivity(&e, DRAG_NOMINAL)
}

/// What the twin may adjust, and within which envelope.
const ENVELOPES: [ParameterSpec; 6] = {
    use Parameter::*;
    [
        ParameterSpec::new(PredictionHorizon, HORIZON as f64, 10.0, 60.0, 10.0),
        ParameterSpec::new(InputBoundScale, 1.0, 0.5, 1.15, 0.5),
        ParameterSpec::new(DragCoefficient, DRAG_NOMINAL, 0.0, 0.2, 0.05),
        ParameterSpec::new(StateWeightScale, 1.0, 0.25, 4.0, 1.0),
        ParameterSpec::new(InputWeightScale, 1.0, 0.25, 4.0, 1.0),
        // eq. 11: down to 100 Hz, on the inner loop's 2 ms grid
        crate::offset_free::sampling_time_envelope(CONTROL_DT_S, MIN_CONTROL_DT_S),
    ]
};

/// The position MPC (on the error and the feedback part of the command, see [`TrackingMpc`]),
/// with the envelopes of the parameters the twin may adjust.
pub fn mpc(params: &QuadParams) -> Result<LinearMpc, Box<dyn std::error::Error>> {
    Ok(
        LinearMpc::builder_continuous(translational_model(params.mass_kg)?, CONTROL_DT_S)
            .horizon(HORIZON)
            .state_weight(&[40.0, 40.0, 60.0, 4.0, 4.0, 4.0])
            .input_weight(&[1.0, 1.0, 1.0])
            .input_bounds(&[-FEEDBACK_LIMIT; NU], &[FEEDBACK_LIMIT; NU])
            .iterative_refinement(false)
            // the feedback bound rarely binds on the figure-eight: most cycles are then solved
            // exactly by the Riccati recursion, and Clarabel runs only when a bound would bind
            .unconstrained_shortcut(true)
            .parameters(&ENVELOPES)
            .build()?,
    )
}

/// The MPC flying a moving reference in error coordinates.
///
/// A linear MPC given a fixed target `x_ref` for the whole horizon lags a moving reference: it
/// believes the target stands still for 0.6 s while the figure-eight moves at 2 m/s. Along the
/// reference trajectory the model's error dynamics are exact: with the feed-forward
/// `u_ff = a_ref + (c·e_i/m) v_ref` that holds the reference on the drag model, the error
/// `e = x̂ − x_ref(t)` obeys the same linear model driven by `δu = u − u_ff`. So the MPC
/// optimises `δu` from `e` toward 0, and the action is `u = u_ff + δu`, clamped to
/// `±ACCEL_LIMIT`. The MPC's bounds on `δu` are `±FEEDBACK_LIMIT`, which leaves room for the
/// figure-eight's feed-forward (at most 1.5 m/s²) inside the vehicle's limit.
///
/// Reference layout: `[p_ref (3), v_ref (3), a_ref (3)]`.
pub type TrackingMpc = OffsetFree<Tracking>;

/// The quadrotor's [`Law`]: the error `x̂ − x_ref`, the feed-forward on the drag model, and
/// the observer's acceleration disturbance. The observer integrates the MPC's one-step
/// velocity residual, `d̂ ← d̂ + g·r_v/Ts`, and the action subtracts `d̂` (an unmodelled
/// constant acceleration — extra mass, lost thrust, steady wind — is then cancelled).
pub struct Tracking {
    mass_kg: f64,
}

impl TrackingMpc {
    /// Wraps a position MPC built by [`mpc`].
    pub fn new(mpc: LinearMpc, mass_kg: f64) -> Self {
        OffsetFree::wrap(mpc, Tracking { mass_kg })
    }
}

impl Law for Tracking {
    const DIMS: (usize, usize, usize) = (NX, NX + NU, NU);
    /// The velocity residuals.
    const RESIDUALS: &'static [usize] = &[NX + 3, NX + 4, NX + 5];

    fn error(&mut self, _: &LinearMpc, estimate: &[f64], reference: &[f64], error: &mut [f64]) {
        for i in 0..NX {
            error[i] = estimate[i] - reference[i];
        }
    }

    fn action(&mut self, mpc: &LinearMpc, reference: &[f64], d_hat: &[f64], action: &mut [f64]) {
        let drag = mpc.drag_coefficient().unwrap_or(DRAG_NOMINAL);
        let axis_drag = [1.0, 1.0, 2.0];
        for i in 0..NU {
            let feed_forward =
                reference[NX + i] + drag * axis_drag[i] / self.mass_kg * reference[3 + i];
            action[i] = (feed_forward + action[i] - d_hat[i]).clamp(-ACCEL_LIMIT, ACCEL_LIMIT);
        }
    }
}

/// Standard deviation of the unmodelled acceleration in the filter's process noise, m/s².
pub const ACCEL_NOISE: f64 = 1.0;

/// A Kalman filter on position and velocity for the vehicle's nominal sensors, started at rest
/// at `p0`: fed the measured position and velocity (the first `NX` of the sensors'
/// `MEASUREMENT_DIM` values; the attitude is the inner loop's business) and the commanded
/// acceleration. Its process noise (scaled by eq. 12) models unmodelled acceleration of
/// `ACCEL_NOISE` m/s² (wind, tilt lag).
pub fn estimator(
    params: &QuadParams,
    sensors: &SensorNoise,
    p0: [f64; 3],
) -> Result<KalmanFilter, Box<dyn std::error::Error>> {
    let dt = CONTROL_DT_S;
    // discrete white-noise acceleration per axis: G = [dt²/2, dt], Q = G Gᵀ σ²
    let mut q = vec![0.0; NX * NX];
    let s2 = ACCEL_NOISE * ACCEL_NOISE;
    for i in 0..3 {
        let (gp, gv) = (0.5 * dt * dt, dt);
        q[i * NX + i] = gp * gp * s2;
        q[i * NX + 3 + i] = gp * gv * s2;
        q[(3 + i) * NX + i] = gp * gv * s2;
        q[(3 + i) * NX + 3 + i] = gv * gv * s2;
    }
    let mut c = vec![0.0; NX * NX];
    for i in 0..NX {
        c[i * NX + i] = 1.0;
    }
    let (sp, sv) = (sensors.position_m, sensors.velocity_m_s);
    let r = [sp * sp, sp * sp, sp * sp, sv * sv, sv * sv, sv * sv];
    let mut x0 = [0.0; NX];
    x0[..3].copy_from_slice(&p0);
    Ok(
        KalmanFilter::builder_continuous(translational_model(params.mass_kg)?, dt, &c, NX)
            .process_noise(&q)
            .measurement_noise(&r)
            // the cause-routed remedy for sensor degradation trusts the position sensor less:
            // the twin's channels watch the position error, so that is the sensor a sensor
            // diagnosis points at; the velocity sensor keeps its nominal noise
            .scaled_measurements(&[0, 1, 2])
            .initial_state(&x0)
            .measurement_len(MEASUREMENT_DIM)
            .build()?,
    )
}

/// Cycles between a state and the next state the twin pairs it with (`S' = S(t + k)`):
/// 10 cycles = 0.2 s, long enough for a commanded acceleration to move the tracking error by
/// more than a bin (at one cycle it moves it by about 0.2 mm per m/s², far below a bin).
pub const TWIN_LAG: usize = 10;
/// Twin window, cycles (5 s).
pub const TWIN_WINDOW: usize = 250;

// ---- the twin (set in main.rs's `RunPlant` impl; this file keeps the regressor) ----
//
// * **Channels** — one per axis (x, y, z): `S` = the axis' position tracking error (the
//   MPC's optimizer input), `A` = the axis' acceleration command, `S' = S(t + 10 cycles)`
//   (0.2 s), window 250 cycles (5 s), Miller–Madow. Bin edges are quantiles (6 bins) of a
//   nominal flight, so that each bin holds about a sixth of nominal operation.
// * **Fit** — the library's fit (`infotwin::fit`) on nominal flights: edges from seed 1000,
//   the fleet baseline from seeds 1001–1010, thresholds calibrated to one false alarm per
//   hour on seeds 1011–1020, then verified on the held-out seeds 1021–1200 (180 one-minute
//   flights: the 3 h the rule of three asks for at 1/h), which must raise at most 3 merged
//   alarms. None of these seeds is used for the scenarios' reference runs (seed 1) or the
//   validation study's. Saved as one fitted-twin JSON file and reused while it matches.

/// Drag seen through the translational model: per axis i,
/// `v⁺ − v − Ts·u = −Ts·(e_i/m)·v · c` (first order in `Ts`), one equation `y = c·φ` per axis.
#[derive(Clone, Copy, Debug)]
pub struct DragRegressor {
    /// Nominal mass, kg.
    pub mass_kg: f64,
}

impl Balance for DragRegressor {
    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if x.len() < 6 || x_next.len() < 6 || u.len() < 3 {
            return;
        }
        let axis = [1.0, 1.0, 2.0];
        for i in 0..3 {
            let v = x[3 + i];
            sink(Equation {
                phi: -CONTROL_DT_S * axis[i] / self.mass_kg * v,
                y: x_next[3 + i] - v - CONTROL_DT_S * u[i],
            });
        }
    }
}

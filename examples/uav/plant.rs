//! Nonlinear 6-DOF rigid-body quadrotor (AscTec Hummingbird), integrated by classical RK4.
//!
//! # Model
//!
//! * Frames: world `W` is ENU-like with **z up**; body `B` has x forward, y left, z up (thrust
//!   axis). The quaternion `q = (w, x, y, z)` rotates body vectors into the world frame
//!   (`v_W = R(q) v_B`); it is renormalised after every step.
//! * State (17 values integrated together by RK4): position `p` (W), velocity `v` (W),
//!   quaternion `q` (B→W), body rates `ω` (B), four motor speeds `Ω_i` (rad/s).
//! * Motors: first-order lag `dΩ_i/dt = (Ω_cmd,i − Ω_i)/τ_m` with `τ_m = 5 ms`; the commands are
//!   clamped to `[Ω_min, Ω_max] = [0, 1500] rad/s`, so the speeds stay in that range. The lag is part
//!   of the RK4 state (a 2 ms step is 0.4 τ_m, too coarse for an explicit Euler update).
//! * Rotor forces: thrust `T_i = η_i s_f(t) k_f Ω_i²` along `+z_B`, yaw torque `d_i η_i s_f(t) k_m Ω_i²`
//!   with the spin directions `d = (+1, −1, +1, −1)`; `η_i` is the per-motor efficiency
//!   and `s_f(t)` the thrust-coefficient scale (battery sag), both 1 when healthy.
//! * **X configuration** as in RotorPy: rotors at `d/√2 · (+1,+1)`, `(+1,−1)`, `(−1,−1)`, `(−1,+1)`
//!   (front-left, front-right, rear-right, rear-left), arm `d = 0.17 m`.
//! * Parasitic drag, quadratic per **body** axis (as RotorPy): `F_B = −c_D ⊙ |v_air,B| ⊙ v_air,B`
//!   with `v_air,B = R(q)ᵀ (v − v_wind)`.
//! * Gravity `g = 9.81 m/s²` along `−z_W`. No ground contact (the flights stay airborne).
//!
//! Parameters: RotorPy's `rotorpy/vehicles/hummingbird_params.py`
//! (github.com/spencerfolk/rotorpy).

use infotwin::traits::PlantError;

/// 3-vector.
pub type Vec3 = [f64; 3];
/// Quaternion `(w, x, y, z)`.
pub type Quat = [f64; 4];

/// Physical parameters of the vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadParams {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Principal moments of inertia `(Ixx, Iyy, Izz)`, kg·m².
    pub inertia: Vec3,
    /// Distance from the centre of mass to each rotor, m.
    pub arm_m: f64,
    /// Thrust coefficient `k_f`, N/(rad/s)².
    pub k_f: f64,
    /// Yaw-moment coefficient `k_m`, N·m/(rad/s)².
    pub k_m: f64,
    /// Motor time constant, s.
    pub motor_tau_s: f64,
    /// Lowest motor speed, rad/s.
    pub motor_min_rad_s: f64,
    /// Highest motor speed, rad/s.
    pub motor_max_rad_s: f64,
    /// Parasitic drag coefficients per body axis, N/(m/s)².
    pub drag: Vec3,
    /// Gravitational acceleration, m/s².
    pub gravity: f64,
    /// Spin direction of each rotor (sign of its yaw torque).
    pub rotor_dirs: [f64; 4],
}

impl QuadParams {
    /// The AscTec Hummingbird as published with RotorPy (`hummingbird_params.py`).
    pub fn hummingbird() -> Self {
        Self {
            mass_kg: 0.5,
            inertia: [3.65e-3, 3.68e-3, 7.03e-3],
            arm_m: 0.17,
            k_f: 5.57e-6,
            k_m: 1.36e-7,
            motor_tau_s: 0.005,
            motor_min_rad_s: 0.0,
            motor_max_rad_s: 1500.0,
            drag: [5e-3, 5e-3, 1e-2],
            gravity: 9.81,
            rotor_dirs: [1.0, -1.0, 1.0, -1.0],
        }
    }

    /// Rotor positions in the body frame (X configuration), m.
    pub fn rotor_positions(&self) -> [Vec3; 4] {
        let a = self.arm_m * std::f64::consts::FRAC_1_SQRT_2;
        [[a, a, 0.0], [a, -a, 0.0], [-a, -a, 0.0], [-a, a, 0.0]]
    }

    /// Motor speed at which the four rotors together carry the (nominal) weight, rad/s.
    pub fn hover_speed(&self) -> f64 {
        (self.mass_kg * self.gravity / (4.0 * self.k_f)).sqrt()
    }

    /// Largest thrust of one rotor, N.
    pub fn max_rotor_thrust(&self) -> f64 {
        self.k_f * self.motor_max_rad_s * self.motor_max_rad_s
    }
}

/// A linear decay of the thrust coefficient (battery sag): the scale goes from 1 at `start_s`
/// to `final_scale` at `start_s + ramp_s` and stays there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustSag {
    /// Onset, s (plant time).
    pub start_s: f64,
    /// Length of the ramp, s.
    pub ramp_s: f64,
    /// Scale reached at the end of the ramp (e.g. 0.85 for −15 %).
    pub final_scale: f64,
}

impl ThrustSag {
    /// Thrust-coefficient scale at time `t_s`.
    pub fn scale_at(&self, t_s: f64) -> f64 {
        if t_s <= self.start_s {
            1.0
        } else if self.ramp_s <= 0.0 || t_s >= self.start_s + self.ramp_s {
            self.final_scale
        } else {
            1.0 + (self.final_scale - 1.0) * (t_s - self.start_s) / self.ramp_s
        }
    }
}

/// Fault hooks. All neutral (`1`, `None`) for the healthy vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct Faults {
    /// Scale on the true mass (payload: 1.3). The inertia is left unchanged (a point payload at
    /// the centre of mass).
    pub mass_scale: f64,
    /// Per-motor efficiency: scales that rotor's thrust and yaw torque at a given speed
    /// (motor fault: one motor at 0.75).
    pub motor_efficiency: [f64; 4],
    /// Thrust-coefficient decay over time (battery sag).
    pub thrust_sag: Option<ThrustSag>,
}

impl Default for Faults {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            motor_efficiency: [1.0; 4],
            thrust_sag: None,
        }
    }
}

impl Faults {
    /// Thrust-coefficient scale at time `t_s`.
    pub fn kf_scale_at(&self, t_s: f64) -> f64 {
        self.thrust_sag.map_or(1.0, |s| s.scale_at(t_s))
    }
}

/// The true state of the vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct QuadState {
    /// Position, world frame, m.
    pub p: Vec3,
    /// Velocity, world frame, m/s.
    pub v: Vec3,
    /// Attitude quaternion `(w, x, y, z)`, body → world.
    pub q: Quat,
    /// Body rates, rad/s.
    pub omega: Vec3,
    /// Motor speeds, rad/s.
    pub motors: [f64; 4],
}

/// Number of values in the integrated state vector.
const NX: usize = 17;

impl QuadState {
    /// At rest at `p` with level attitude and the motors at `motor_speed`.
    pub fn at_rest(p: Vec3, motor_speed: f64) -> Self {
        Self {
            p,
            v: [0.0; 3],
            q: [1.0, 0.0, 0.0, 0.0],
            omega: [0.0; 3],
            motors: [motor_speed; 4],
        }
    }

    fn to_array(&self) -> [f64; NX] {
        let mut x = [0.0; NX];
        x[0..3].copy_from_slice(&self.p);
        x[3..6].copy_from_slice(&self.v);
        x[6..10].copy_from_slice(&self.q);
        x[10..13].copy_from_slice(&self.omega);
        x[13..17].copy_from_slice(&self.motors);
        x
    }

    fn from_array(x: &[f64; NX]) -> Self {
        Self {
            p: [x[0], x[1], x[2]],
            v: [x[3], x[4], x[5]],
            q: [x[6], x[7], x[8], x[9]],
            omega: [x[10], x[11], x[12]],
            motors: [x[13], x[14], x[15], x[16]],
        }
    }

    /// Roll, pitch, yaw (ZYX Euler angles), rad.
    pub fn rpy(&self) -> Vec3 {
        quat_to_rpy(&self.q)
    }
}

/// Limits beyond which the simulation is declared diverged.
pub const MAX_POSITION_M: f64 = 1e3;
/// Speed limit for the divergence check, m/s.
pub const MAX_SPEED_M_S: f64 = 200.0;
/// Body-rate limit for the divergence check, rad/s.
pub const MAX_BODY_RATE_RAD_S: f64 = 500.0;

/// The rigid-body quadrotor: parameters, faults, true state and clock.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    params: QuadParams,
    faults: Faults,
    state: QuadState,
    time_s: f64,
}

impl Quadrotor {
    /// A vehicle in the given state at time 0.
    pub fn new(params: QuadParams, state: QuadState) -> Self {
        Self {
            params,
            faults: Faults::default(),
            state,
            time_s: 0.0,
        }
    }

    /// Hovering at `p`: level, at rest, motors at the hover speed.
    pub fn hovering(params: QuadParams, p: Vec3) -> Self {
        let w = params.hover_speed();
        Self::new(params, QuadState::at_rest(p, w))
    }

    /// The nominal parameters (without faults).
    pub fn params(&self) -> &QuadParams {
        &self.params
    }

    /// The true state.
    pub fn state(&self) -> &QuadState {
        &self.state
    }

    /// Replaces the true state.
    pub fn set_state(&mut self, state: QuadState) {
        self.state = state;
    }

    /// The active faults.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }

    /// The fault hooks.
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }

    /// Simulation time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// One classical RK4 step of length `h_s` holding the motor commands and the wind constant.
    ///
    /// Commands are clamped to the motor speed limits. The quaternion is renormalised after the
    /// step.
    ///
    /// # Errors
    /// [`PlantError::Diverged`] if the new state is not finite or leaves the limits
    /// ([`MAX_POSITION_M`], [`MAX_SPEED_M_S`], [`MAX_BODY_RATE_RAD_S`]); the state is then left
    /// at the diverged value.
    pub fn step_rk4(
        &mut self,
        motor_cmd: &[f64; 4],
        wind: &Vec3,
        h_s: f64,
    ) -> Result<(), PlantError> {
        let pr = &self.params;
        let mut cmd = [0.0; 4];
        for (c, &m) in cmd.iter_mut().zip(motor_cmd) {
            *c = if m.is_finite() {
                m.clamp(pr.motor_min_rad_s, pr.motor_max_rad_s)
            } else {
                0.0
            };
        }
        // The thrust coefficient is held at its value at the start of the step.
        let kf_scale = self.faults.kf_scale_at(self.time_s);
        let ctx = DerivContext {
            params: pr,
            cmd,
            wind: *wind,
            mass: pr.mass_kg * self.faults.mass_scale,
            eff: self.faults.motor_efficiency,
            kf_scale,
            rotor_pos: pr.rotor_positions(),
        };
        let x0 = self.state.to_array();
        let k1 = ctx.deriv(&x0);
        let k2 = ctx.deriv(&axpy(&x0, 0.5 * h_s, &k1));
        let k3 = ctx.deriv(&axpy(&x0, 0.5 * h_s, &k2));
        let k4 = ctx.deriv(&axpy(&x0, h_s, &k3));
        let mut x = x0;
        for i in 0..NX {
            x[i] += h_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        let mut s = QuadState::from_array(&x);
        s.q = quat_normalize(&s.q);
        self.state = s;
        self.time_s += h_s;
        self.check_divergence()
    }

    fn check_divergence(&self) -> Result<(), PlantError> {
        let s = &self.state;
        let x = s.to_array();
        let bad = x.iter().any(|v| !v.is_finite())
            || norm(&s.p) > MAX_POSITION_M
            || norm(&s.v) > MAX_SPEED_M_S
            || norm(&s.omega) > MAX_BODY_RATE_RAD_S;
        if bad {
            Err(PlantError::Diverged {
                time_s: self.time_s,
            })
        } else {
            Ok(())
        }
    }

    /// Translational acceleration (world frame, m/s²) of the current state — thrust of the
    /// current motor speeds, drag in the given wind, gravity — i.e. the state derivative's
    /// `dv/dt`.
    pub fn acceleration(&self, wind: &Vec3) -> Vec3 {
        let pr = &self.params;
        let ctx = DerivContext {
            params: pr,
            cmd: self.state.motors,
            wind: *wind,
            mass: pr.mass_kg * self.faults.mass_scale,
            eff: self.faults.motor_efficiency,
            kf_scale: self.faults.kf_scale_at(self.time_s),
            rotor_pos: pr.rotor_positions(),
        };
        let d = ctx.deriv(&self.state.to_array());
        [d[3], d[4], d[5]]
    }
}

struct DerivContext<'a> {
    params: &'a QuadParams,
    cmd: [f64; 4],
    wind: Vec3,
    mass: f64,
    eff: [f64; 4],
    kf_scale: f64,
    rotor_pos: [Vec3; 4],
}

impl DerivContext<'_> {
    fn deriv(&self, x: &[f64; NX]) -> [f64; NX] {
        let pr = self.params;
        let v = [x[3], x[4], x[5]];
        let q = [x[6], x[7], x[8], x[9]];
        let w = [x[10], x[11], x[12]];
        // Rotation from the (not necessarily unit, inside the RK4 stages) quaternion: use the
        // normalised one for forces so the stages see a proper rotation.
        let qn = quat_normalize(&q);
        let mut thrust = 0.0;
        let mut moment = [0.0; 3];
        for i in 0..4 {
            let om = x[13 + i];
            let om2 = om * om;
            let t_i = self.eff[i] * self.kf_scale * pr.k_f * om2;
            thrust += t_i;
            let r = self.rotor_pos[i];
            // r × (0, 0, T)
            moment[0] += r[1] * t_i;
            moment[1] -= r[0] * t_i;
            moment[2] += pr.rotor_dirs[i] * self.eff[i] * self.kf_scale * pr.k_m * om2;
        }
        let v_air_w = sub(&v, &self.wind);
        let v_air_b = quat_rotate_inv(&qn, &v_air_w);
        let mut f_b = [0.0, 0.0, thrust];
        for k in 0..3 {
            f_b[k] -= pr.drag[k] * v_air_b[k].abs() * v_air_b[k];
        }
        let f_w = quat_rotate(&qn, &f_b);
        let acc = [
            f_w[0] / self.mass,
            f_w[1] / self.mass,
            f_w[2] / self.mass - pr.gravity,
        ];
        let dq = quat_mul(&q, &[0.0, w[0], w[1], w[2]]);
        let iw = [
            pr.inertia[0] * w[0],
            pr.inertia[1] * w[1],
            pr.inertia[2] * w[2],
        ];
        let gyro = cross(&w, &iw);
        let dw = [
            (moment[0] - gyro[0]) / pr.inertia[0],
            (moment[1] - gyro[1]) / pr.inertia[1],
            (moment[2] - gyro[2]) / pr.inertia[2],
        ];
        let mut d = [0.0; NX];
        d[0..3].copy_from_slice(&v);
        d[3..6].copy_from_slice(&acc);
        for k in 0..4 {
            d[6 + k] = 0.5 * dq[k];
        }
        d[10..13].copy_from_slice(&dw);
        for i in 0..4 {
            d[13 + i] = (self.cmd[i] - x[13 + i]) / pr.motor_tau_s;
        }
        d
    }
}

fn axpy(x: &[f64; NX], a: f64, y: &[f64; NX]) -> [f64; NX] {
    let mut out = *x;
    for i in 0..NX {
        out[i] += a * y[i];
    }
    out
}

// ---- small vector and quaternion helpers (shared by the other modules) ----

/// `a − b`.
pub fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Dot product.
pub fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product.
pub fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm.
pub fn norm(a: &Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// Hamilton product `a ⊗ b`.
pub fn quat_mul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Conjugate (inverse of a unit quaternion).
pub fn quat_conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Unit quaternion in the direction of `q` (identity if `q` is zero).
pub fn quat_normalize(q: &Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 && n.is_finite() {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else if n == 0.0 {
        [1.0, 0.0, 0.0, 0.0]
    } else {
        *q
    }
}

/// Rotation matrix of a unit quaternion (columns are the body axes in world coordinates).
pub fn quat_to_rot(q: &Quat) -> [[f64; 3]; 3] {
    let [w, x, y, z] = *q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// `R(q) v` (body → world).
pub fn quat_rotate(q: &Quat, v: &Vec3) -> Vec3 {
    let r = quat_to_rot(q);
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

/// `R(q)ᵀ v` (world → body).
pub fn quat_rotate_inv(q: &Quat, v: &Vec3) -> Vec3 {
    let r = quat_to_rot(q);
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// Unit quaternion of a rotation matrix (Shepperd's method), sign chosen with `w ≥ 0`.
pub fn rot_to_quat(r: &[[f64; 3]; 3]) -> Quat {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = 2.0 * (tr + 1.0).sqrt();
        [
            0.25 * s,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt();
        [
            (r[2][1] - r[1][2]) / s,
            0.25 * s,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt();
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            0.25 * s,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt();
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            0.25 * s,
        ]
    };
    let q = quat_normalize(&q);
    if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

/// Roll, pitch, yaw (ZYX convention: `R = Rz(yaw) Ry(pitch) Rx(roll)`), rad.
pub fn quat_to_rpy(q: &Quat) -> Vec3 {
    let [w, x, y, z] = *q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// Unit quaternion of ZYX Euler angles.
pub fn rpy_to_quat(rpy: &Vec3) -> Quat {
    let (sr, cr) = (0.5 * rpy[0]).sin_cos();
    let (sp, cp) = (0.5 * rpy[1]).sin_cos();
    let (sy, cy) = (0.5 * rpy[2]).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state_diff(a: &QuadState, b: &QuadState) -> f64 {
        let (xa, xb) = (a.to_array(), b.to_array());
        // Motor speeds are ~1e3 rad/s; weigh them down so all components count comparably.
        (0..NX)
            .map(|i| {
                let s = if i >= 13 { 1e-3 } else { 1.0 };
                (s * (xa[i] - xb[i])).powi(2)
            })
            .sum::<f64>()
            .sqrt()
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let pr = QuadParams::hummingbird();
        let wh = pr.hover_speed();
        assert!((wh - 469.2).abs() < 0.5, "hover speed {wh}");
        let p0 = [1.0, -2.0, 2.0];
        let mut quad = Quadrotor::hovering(pr, p0);
        for _ in 0..500 {
            quad.step_rk4(&[wh; 4], &[0.0; 3], 0.002).unwrap();
        }
        let s = quad.state();
        assert!(norm(&sub(&s.p, &p0)) < 1e-9, "drift {:?}", s.p);
        assert!(norm(&s.v) < 1e-9);
        assert!(norm(&s.omega) < 1e-12);
        assert!((s.q[0] - 1.0).abs() < 1e-12);
        assert!(s.motors.iter().all(|m| (m - wh).abs() < 1e-9));
        assert!((quad.time_s() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn free_fall_follows_the_parabola() {
        let mut pr = QuadParams::hummingbird();
        pr.drag = [0.0; 3];
        let g = pr.gravity;
        let z0 = 100.0;
        let mut quad = Quadrotor::new(pr, QuadState::at_rest([0.0, 0.0, z0], 0.0));
        for _ in 0..1000 {
            quad.step_rk4(&[0.0; 4], &[0.0; 3], 0.002).unwrap();
        }
        let t = quad.time_s();
        let s = quad.state();
        let z_exact = z0 - 0.5 * g * t * t;
        assert!(
            (s.p[2] - z_exact).abs() < 1e-9,
            "z {} vs {}",
            s.p[2],
            z_exact
        );
        assert!((s.v[2] + g * t).abs() < 1e-9);
        assert!(s.p[0].abs() < 1e-12 && s.p[1].abs() < 1e-12);
    }

    /// A smooth manoeuvre: constant but unequal motor commands, motors starting away from them
    /// (so the lag transient is integrated too), with drag and a side wind.
    fn manoeuvre(h: f64, t_end: f64) -> QuadState {
        let pr = QuadParams::hummingbird();
        let wh = pr.hover_speed();
        let mut s0 = QuadState::at_rest([0.0, 0.0, 2.0], wh);
        s0.v = [1.0, -0.5, 0.2];
        s0.motors = [wh - 40.0, wh + 30.0, wh - 10.0, wh + 25.0];
        let cmd = [wh + 8.0, wh - 6.0, wh + 3.0, wh - 2.0];
        let mut quad = Quadrotor::new(pr, s0);
        let n = (t_end / h).round() as usize;
        for _ in 0..n {
            quad.step_rk4(&cmd, &[2.0, 1.0, 0.0], h).unwrap();
        }
        quad.state().clone()
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        let t_end = 0.5;
        let reference = manoeuvre(0.002 / 32.0, t_end);
        let e1 = state_diff(&manoeuvre(0.002, t_end), &reference);
        let e2 = state_diff(&manoeuvre(0.001, t_end), &reference);
        let ratio = e1 / e2;
        eprintln!("RK4: error at 2 ms {e1:.3e}, at 1 ms {e2:.3e}, ratio {ratio:.2}");
        assert!(e1 > 1e-12, "error too small to measure: {e1}");
        assert!(
            (12.0..=20.0).contains(&ratio),
            "ratio {ratio} (e1 {e1}, e2 {e2})"
        );
    }

    #[test]
    fn quaternion_stays_unit_while_tumbling() {
        let pr = QuadParams::hummingbird();
        let wh = pr.hover_speed();
        let mut quad = Quadrotor::hovering(pr, [0.0, 0.0, 500.0]);
        let cmd = [wh + 30.0, wh - 30.0, wh + 25.0, wh - 20.0];
        for _ in 0..1500 {
            quad.step_rk4(&cmd, &[0.0; 3], 0.002).unwrap();
            let q = quad.state().q;
            let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            assert!((n - 1.0).abs() < 1e-14);
        }
        // it really did rotate
        assert!(norm(&quad.state().omega) > 1.0);
    }

    #[test]
    fn divergence_is_reported() {
        let pr = QuadParams::hummingbird();
        let mut quad = Quadrotor::hovering(pr, [0.0, 0.0, 999.9]);
        let mut res = Ok(());
        for _ in 0..2000 {
            res = quad.step_rk4(&[1500.0; 4], &[0.0; 3], 0.002);
            if res.is_err() {
                break;
            }
        }
        assert!(matches!(res, Err(PlantError::Diverged { .. })));
    }

    #[test]
    fn faults_scale_the_forces() {
        let pr = QuadParams::hummingbird();
        let mut quad = Quadrotor::hovering(pr.clone(), [0.0; 3]);
        assert!(quad.acceleration(&[0.0; 3])[2].abs() < 1e-12);
        quad.faults_mut().mass_scale = 1.3;
        let az = quad.acceleration(&[0.0; 3])[2];
        assert!((az - (pr.gravity / 1.3 - pr.gravity)).abs() < 1e-12);
        let sag = ThrustSag {
            start_s: 1.0,
            ramp_s: 20.0,
            final_scale: 0.85,
        };
        assert_eq!(sag.scale_at(0.5), 1.0);
        assert!((sag.scale_at(11.0) - 0.925).abs() < 1e-12);
        assert_eq!(sag.scale_at(30.0), 0.85);
    }

    #[test]
    fn drag_pushes_along_the_relative_wind() {
        let pr = QuadParams::hummingbird();
        let quad = Quadrotor::hovering(pr.clone(), [0.0; 3]);
        // still air at rest: no drag; a 5 m/s wind along +x pushes along +x
        let a = quad.acceleration(&[5.0, 0.0, 0.0]);
        assert!((a[0] - pr.drag[0] * 25.0 / pr.mass_kg).abs() < 1e-12);
        assert!(a[1].abs() < 1e-12 && a[2].abs() < 1e-12);
        // flying at 4 m/s along -y in still air: drag along +y
        let mut s = quad.state().clone();
        s.v = [0.0, -4.0, 0.0];
        let mut moving = Quadrotor::new(pr.clone(), s);
        let a = moving.acceleration(&[0.0; 3]);
        assert!((a[1] - pr.drag[1] * 16.0 / pr.mass_kg).abs() < 1e-12);
        // in a yawed body the per-axis coefficients follow the body axes
        let mut s = moving.state().clone();
        s.q = rpy_to_quat(&[0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        moving.set_state(s);
        let a = moving.acceleration(&[0.0; 3]);
        assert!((a[1] - pr.drag[0] * 16.0 / pr.mass_kg).abs() < 1e-12);
    }

    #[test]
    fn rotations_round_trip() {
        let rpy = [0.3, -0.2, 1.1];
        let q = rpy_to_quat(&rpy);
        let back = quat_to_rpy(&q);
        for k in 0..3 {
            assert!((rpy[k] - back[k]).abs() < 1e-12);
        }
        let q2 = rot_to_quat(&quat_to_rot(&q));
        for k in 0..4 {
            assert!((q[k] - q2[k]).abs() < 1e-12);
        }
        let v = [0.3, 1.0, -2.0];
        let u = quat_rotate_inv(&q, &quat_rotate(&q, &v));
        assert!(norm(&sub(&u, &v)) < 1e-12);
    }
}

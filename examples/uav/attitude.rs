//! The inner loop and the vehicle the outer controller flies.
//!
//! The outer controller (50 Hz) commands a world-frame acceleration `a_cmd` (gravity excluded).
//! At the inner rate (500 Hz, 2 ms) the [`Vehicle`]
//!
//! 1. converts `a_cmd` by differential flatness into a collective thrust and a desired attitude:
//!    `f = m̂ (a_cmd + g e_z)` (tilt limited), `b₃ = f/|f|`, the heading from the yaw reference
//!    (`b₁ ∝ (−sin ψ, cos ψ, 0) × b₃`, so the ZYX yaw is exactly ψ), thrust `T = f · R e_z`
//!    (the part of `f` the current thrust axis can deliver); `m̂` is the *nominal* mass — the inner
//!    loop does not know about a payload;
//! 2. runs a quaternion attitude controller, PD on the attitude error plus rate damping:
//!    `q_e = q⁻¹ ⊗ q_d` (shortest way, `w ≥ 0`), `e = 2 vec(q_e)`,
//!    `M = J (K_p ⊙ e − K_d ⊙ ω) + ω × J ω`;
//!    with the default gains each roll/pitch axis is a second-order loop with natural frequency
//!    40 rad/s (≈ 6.4 Hz) and damping 0.8, yaw 12 rad/s and 0.9 — an attitude response an order of
//!    magnitude faster than the translational loop the 50 Hz outer controller closes
//!    (≈ 1–3 rad/s), and well inside the 200 rad/s motor pole and the 500 Hz inner rate;
//! 3. mixes thrust and moments into motor speeds with the inverse of the allocation matrix
//!    (yaw is given up first if a rotor saturates), clamped to the motor limits.
//!
//! [`Vehicle`] implements [`Plant`]: 3 inputs (`a_cmd`, m/s²), 9 measured outputs
//! (position, velocity, roll-pitch-yaw; noisy, see [`crate::sensors`]).

use infotwin::traits::{Plant, PlantError};

use crate::plant::{
    cross, dot, norm, quat_conj, quat_mul, quat_rotate, quat_to_rpy, rot_to_quat, QuadParams,
    QuadState, Quadrotor, Quat, Vec3,
};
use crate::sensors::{SensorNoise, Sensors, MEASUREMENT_DIM};
use crate::wind::WindField;

/// Number of action values: the commanded acceleration.
pub const ACTION_DIM: usize = 3;

/// Attitude-controller gains (per body axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeGains {
    /// Proportional gain on the attitude error, (rad/s²)/rad.
    pub kp: Vec3,
    /// Rate damping, 1/s.
    pub kd: Vec3,
}

impl AttitudeGains {
    /// Gains giving each axis the closed loop `s² + 2ζω_n s + ω_n²`.
    pub fn from_bandwidth(
        wn_roll_pitch: f64,
        zeta_roll_pitch: f64,
        wn_yaw: f64,
        zeta_yaw: f64,
    ) -> Self {
        let kp_rp = wn_roll_pitch * wn_roll_pitch;
        let kd_rp = 2.0 * zeta_roll_pitch * wn_roll_pitch;
        Self {
            kp: [kp_rp, kp_rp, wn_yaw * wn_yaw],
            kd: [kd_rp, kd_rp, 2.0 * zeta_yaw * wn_yaw],
        }
    }
}

impl Default for AttitudeGains {
    /// Roll/pitch 40 rad/s, ζ = 0.8; yaw 12 rad/s, ζ = 0.9.
    fn default() -> Self {
        Self::from_bandwidth(40.0, 0.8, 12.0, 0.9)
    }
}

/// Collective thrust and attitude from a commanded acceleration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustAttitude {
    /// Collective thrust, N.
    pub thrust_n: f64,
    /// Desired attitude (body → world).
    pub q_des: Quat,
}

/// Differential flatness: `a_cmd` (world, gravity excluded) → thrust and desired attitude.
///
/// `mass_kg` is the mass the inner loop assumes, `max_tilt_rad` limits the angle between the
/// thrust axis and the vertical (the horizontal part of `f` is scaled down), `q` is the current
/// attitude (the thrust is the projection of `f` on its thrust axis).
pub fn thrust_and_attitude(
    a_cmd: &Vec3,
    yaw_ref_rad: f64,
    mass_kg: f64,
    gravity: f64,
    max_tilt_rad: f64,
    max_thrust_n: f64,
    q: &Quat,
) -> ThrustAttitude {
    let mut f = [
        mass_kg * a_cmd[0],
        mass_kg * a_cmd[1],
        mass_kg * (a_cmd[2] + gravity),
    ];
    // never ask for less than 10 % of the weight upwards (no inverted flight)
    let fz_min = 0.1 * mass_kg * gravity;
    if f[2] < fz_min {
        f[2] = fz_min;
    }
    let fh = (f[0] * f[0] + f[1] * f[1]).sqrt();
    let fh_max = f[2] * max_tilt_rad.tan();
    if fh > fh_max {
        let s = fh_max / fh;
        f[0] *= s;
        f[1] *= s;
    }
    let fn_ = norm(&f);
    let b3 = [f[0] / fn_, f[1] / fn_, f[2] / fn_];
    // b₁ ⊥ (−sin ψ, cos ψ, 0): its horizontal projection points along the heading ψ, so the
    // ZYX yaw of the desired attitude is exactly ψ.
    let b2c = [-yaw_ref_rad.sin(), yaw_ref_rad.cos(), 0.0];
    let b1 = {
        let c = cross(&b2c, &b3);
        let n = norm(&c);
        [c[0] / n, c[1] / n, c[2] / n]
    };
    let b2 = cross(&b3, &b1);
    let r = [
        [b1[0], b2[0], b3[0]],
        [b1[1], b2[1], b3[1]],
        [b1[2], b2[2], b3[2]],
    ];
    let q_des = rot_to_quat(&r);
    let z_body = quat_rotate(q, &[0.0, 0.0, 1.0]);
    let thrust_n = dot(&f, &z_body).clamp(0.0, max_thrust_n);
    ThrustAttitude { thrust_n, q_des }
}

/// Quaternion PD attitude controller with rate damping and gyroscopic compensation.
#[derive(Clone, Debug)]
pub struct AttitudeController {
    gains: AttitudeGains,
    inertia: Vec3,
}

impl AttitudeController {
    /// A controller for a vehicle of the given principal inertia.
    pub fn new(gains: AttitudeGains, inertia: Vec3) -> Self {
        Self { gains, inertia }
    }

    /// The gains.
    pub fn gains(&self) -> &AttitudeGains {
        &self.gains
    }

    /// Attitude error `2 vec(q⁻¹ ⊗ q_d)` (body frame, ≈ rotation vector for small errors), rad.
    pub fn attitude_error(q: &Quat, q_des: &Quat) -> Vec3 {
        let qe = quat_mul(&quat_conj(q), q_des);
        let s = if qe[0] < 0.0 { -2.0 } else { 2.0 };
        [s * qe[1], s * qe[2], s * qe[3]]
    }

    /// Body moment, N·m.
    pub fn moment(&self, q: &Quat, omega: &Vec3, q_des: &Quat) -> Vec3 {
        let e = Self::attitude_error(q, q_des);
        let j = self.inertia;
        let jw = [j[0] * omega[0], j[1] * omega[1], j[2] * omega[2]];
        let gyro = cross(omega, &jw);
        let g = &self.gains;
        [
            j[0] * (g.kp[0] * e[0] - g.kd[0] * omega[0]) + gyro[0],
            j[1] * (g.kp[1] * e[1] - g.kd[1] * omega[1]) + gyro[1],
            j[2] * (g.kp[2] * e[2] - g.kd[2] * omega[2]) + gyro[2],
        ]
    }
}

/// Motor mixer: the inverse of the allocation matrix `[T, M_x, M_y, M_z]ᵀ = A [T_1..T_4]ᵀ`.
#[derive(Clone, Debug)]
pub struct Mixer {
    allocation: [[f64; 4]; 4],
    inverse: [[f64; 4]; 4],
    k_f: f64,
    speed_min: f64,
    speed_max: f64,
}

impl Mixer {
    /// The mixer of the nominal vehicle.
    pub fn new(params: &QuadParams) -> Self {
        let r = params.rotor_positions();
        let kappa = params.k_m / params.k_f;
        let mut a = [[0.0; 4]; 4];
        for i in 0..4 {
            a[0][i] = 1.0;
            a[1][i] = r[i][1];
            a[2][i] = -r[i][0];
            a[3][i] = params.rotor_dirs[i] * kappa;
        }
        let inverse = invert4(&a).expect("the allocation matrix of a quadrotor is invertible");
        Self {
            allocation: a,
            inverse,
            k_f: params.k_f,
            speed_min: params.motor_min_rad_s,
            speed_max: params.motor_max_rad_s,
        }
    }

    /// The allocation matrix `A`.
    pub fn allocation(&self) -> &[[f64; 4]; 4] {
        &self.allocation
    }

    /// The rotor thrusts for a wrench (unclamped), N.
    pub fn rotor_thrusts(&self, thrust_n: f64, moment: &Vec3) -> [f64; 4] {
        let w = [thrust_n, moment[0], moment[1], moment[2]];
        self.inverse
            .map(|row| row.iter().zip(&w).map(|(a, b)| a * b).sum())
    }

    /// Motor speed commands for a wrench, always within the motor limits.
    ///
    /// Saturation is resolved by priority, without clipping rotors individually (which would
    /// create spurious moments): the collective thrust may be *reduced* to make room for the
    /// roll/pitch moment at the top, but is never raised for it (raising it — "air mode" —
    /// lets a noisy attitude set-point pump the vehicle upwards); what still does not fit is
    /// met by scaling the roll/pitch moment down, keeping its direction. The yaw moment comes
    /// last, scaled to the room left.
    pub fn speeds(&self, thrust_n: f64, moment: &Vec3) -> [f64; 4] {
        let t_min = self.k_f * self.speed_min * self.speed_min;
        let t_max = self.k_f * self.speed_max * self.speed_max;
        let base = self.rotor_thrusts(1.0, &[0.0; 3]); // 1/4 each
        let d_rp = self.rotor_thrusts(0.0, &[moment[0], moment[1], 0.0]);
        let d_y = self.rotor_thrusts(0.0, &[0.0, 0.0, moment[2]]);
        let mut c = (thrust_n * base[0]).clamp(t_min, t_max); // collective per rotor
        let hi = d_rp.iter().map(|d| t_max - d).fold(f64::INFINITY, f64::min);
        if c > hi {
            c = hi.max(t_min);
        }
        let room = |c: f64, t: &[f64; 4], d: &[f64; 4]| -> f64 {
            let mut s: f64 = 1.0;
            for i in 0..4 {
                let base = c + t[i];
                if d[i] > 0.0 {
                    s = s.min(((t_max - base) / d[i]).max(0.0));
                } else if d[i] < 0.0 {
                    s = s.min(((t_min - base) / d[i]).max(0.0));
                }
            }
            s
        };
        let alpha = room(c, &[0.0; 4], &d_rp);
        let mut t = [0.0; 4];
        for i in 0..4 {
            t[i] = c + alpha * d_rp[i];
        }
        // yaw with the room left
        let beta = room(0.0, &t, &d_y);
        for i in 0..4 {
            t[i] += beta * d_y[i];
        }
        t.map(|ti| {
            (ti.clamp(t_min, t_max) / self.k_f)
                .sqrt()
                .clamp(self.speed_min, self.speed_max)
        })
    }
}

/// Gauss–Jordan inverse with partial pivoting.
fn invert4(a: &[[f64; 4]; 4]) -> Option<[[f64; 4]; 4]> {
    let mut m = *a;
    let mut inv = [[0.0; 4]; 4];
    for (i, row) in inv.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for c in 0..4 {
        let p = (c..4).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, p);
        inv.swap(c, p);
        let d = m[c][c];
        for j in 0..4 {
            m[c][j] /= d;
            inv[c][j] /= d;
        }
        for r in 0..4 {
            if r != c {
                let f = m[r][c];
                if f != 0.0 {
                    for j in 0..4 {
                        m[r][j] -= f * m[c][j];
                        inv[r][j] -= f * inv[c][j];
                    }
                }
            }
        }
    }
    Some(inv)
}

/// Configuration of the [`Vehicle`].
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleConfig {
    /// Physical parameters (also the nominal model the inner loop uses).
    pub params: QuadParams,
    /// Inner-loop and integration step, s (2 ms: 500 Hz).
    pub inner_dt_s: f64,
    /// Attitude gains.
    pub gains: AttitudeGains,
    /// Largest tilt the inner loop commands, rad.
    pub max_tilt_rad: f64,
    /// Yaw reference, rad.
    pub yaw_ref_rad: f64,
    /// Measurement noise.
    pub sensor_noise: SensorNoise,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self {
            params: QuadParams::hummingbird(),
            inner_dt_s: 0.002,
            gains: AttitudeGains::default(),
            max_tilt_rad: 35f64.to_radians(),
            yaw_ref_rad: 0.0,
            sensor_noise: SensorNoise::default(),
        }
    }
}

/// The quadrotor with its inner loop, wind and sensors: the plant the outer controller flies.
#[derive(Clone, Debug)]
pub struct Vehicle {
    config: VehicleConfig,
    quad: Quadrotor,
    attitude: AttitudeController,
    mixer: Mixer,
    wind: WindField,
    sensors: Sensors,
    last_action: Vec3,
    last_setpoint: ThrustAttitude,
    motor_cmd: [f64; 4],
    diverged_at: Option<f64>,
}

impl Vehicle {
    /// Hovering at `p0` in calm air; `seed` seeds the wind (stream 1) and the sensors (stream 2).
    pub fn new(config: VehicleConfig, p0: Vec3, seed: u64) -> Self {
        let quad = Quadrotor::hovering(config.params.clone(), p0);
        let attitude = AttitudeController::new(config.gains, config.params.inertia);
        let mixer = Mixer::new(&config.params);
        let wind = WindField::calm(seed, config.inner_dt_s);
        let sensors = Sensors::new(config.sensor_noise, seed);
        let wh = config.params.hover_speed();
        Self {
            config,
            quad,
            attitude,
            mixer,
            wind,
            sensors,
            last_action: [0.0; 3],
            last_setpoint: ThrustAttitude {
                thrust_n: 0.0,
                q_des: [1.0, 0.0, 0.0, 0.0],
            },
            motor_cmd: [wh; 4],
            diverged_at: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &VehicleConfig {
        &self.config
    }

    /// The rigid body (true state, parameters, faults).
    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quad
    }

    /// The rigid body, for fault injection.
    pub fn quadrotor_mut(&mut self) -> &mut Quadrotor {
        &mut self.quad
    }

    /// The true state.
    pub fn state(&self) -> &QuadState {
        self.quad.state()
    }

    /// True motor speeds, rad/s.
    pub fn motor_speeds(&self) -> [f64; 4] {
        self.quad.state().motors
    }

    /// Last motor speed commands of the mixer, rad/s.
    pub fn motor_commands(&self) -> [f64; 4] {
        self.motor_cmd
    }

    /// Wind velocity at the current time (world frame), m/s.
    pub fn wind_velocity(&self) -> Vec3 {
        self.wind.velocity()
    }

    /// The wind field.
    pub fn wind(&self) -> &WindField {
        &self.wind
    }

    /// The wind field, for scenarios.
    pub fn wind_mut(&mut self) -> &mut WindField {
        &mut self.wind
    }

    /// The sensors.
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// The sensors, for scenarios.
    pub fn sensors_mut(&mut self) -> &mut Sensors {
        &mut self.sensors
    }

    /// Sets the yaw reference, rad.
    pub fn set_yaw_ref(&mut self, yaw_rad: f64) {
        self.config.yaw_ref_rad = yaw_rad;
    }

    /// The last accepted action (`a_cmd`, m/s²).
    pub fn last_action(&self) -> Vec3 {
        self.last_action
    }

    /// The last thrust/attitude set-point of the inner loop.
    pub fn last_setpoint(&self) -> ThrustAttitude {
        self.last_setpoint
    }

    /// The noiseless measurement: position, velocity, roll-pitch-yaw.
    pub fn true_output(&self) -> [f64; MEASUREMENT_DIM] {
        let s = self.quad.state();
        let rpy = quat_to_rpy(&s.q);
        [
            s.p[0], s.p[1], s.p[2], s.v[0], s.v[1], s.v[2], rpy[0], rpy[1], rpy[2],
        ]
    }

    /// Time of the divergence, if the simulation diverged.
    pub fn diverged_at(&self) -> Option<f64> {
        self.diverged_at
    }

    fn inner_step(&mut self, a_cmd: &Vec3, h: f64) -> Result<(), PlantError> {
        let pr = &self.config.params;
        let wind = self.wind.velocity();
        let s = self.quad.state();
        let sp = thrust_and_attitude(
            a_cmd,
            self.config.yaw_ref_rad,
            pr.mass_kg,
            pr.gravity,
            self.config.max_tilt_rad,
            4.0 * pr.max_rotor_thrust(),
            &s.q,
        );
        let m = self.attitude.moment(&s.q, &s.omega, &sp.q_des);
        self.motor_cmd = self.mixer.speeds(sp.thrust_n, &m);
        self.last_setpoint = sp;
        self.quad.step_rk4(&self.motor_cmd, &wind, h)?;
        self.wind.advance(h);
        Ok(())
    }
}

impl Plant for Vehicle {
    fn input_dim(&self) -> usize {
        ACTION_DIM
    }

    fn output_dim(&self) -> usize {
        MEASUREMENT_DIM
    }

    fn time_s(&self) -> f64 {
        self.quad.time_s()
    }

    /// Integrates inner steps of `inner_dt_s` until `dt_s` is covered (the last one shorter
    /// if `dt_s` is not a multiple).
    fn step(&mut self, action: &[f64], dt_s: f64) -> Result<(), PlantError> {
        PlantError::check_step(action, ACTION_DIM, dt_s)?;
        if let Some(time_s) = self.diverged_at {
            return Err(PlantError::Diverged { time_s });
        }
        let a = [action[0], action[1], action[2]];
        self.last_action = a;
        let h = self.config.inner_dt_s;
        let n_full = (dt_s / h + 1e-9).floor() as usize;
        let rest = dt_s - n_full as f64 * h;
        let total = n_full + usize::from(rest > 1e-9 * h);
        for i in 0..total {
            let hk = if i < n_full { h } else { rest };
            if let Err(e) = self.inner_step(&a, hk) {
                if let PlantError::Diverged { time_s } = e {
                    self.diverged_at = Some(time_s);
                }
                return Err(e);
            }
        }
        Ok(())
    }

    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        if y.len() != MEASUREMENT_DIM {
            return Err(PlantError::DimensionMismatch {
                what: "measurement",
                expected: MEASUREMENT_DIM,
                got: y.len(),
            });
        }
        let s = self.quad.state();
        let rpy = quat_to_rpy(&s.q);
        let t = self.quad.time_s();
        let (p, v) = (s.p, s.v);
        self.sensors.measure(t, &p, &v, &rpy, y);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{quat_to_rot, sub};

    fn quiet_config() -> VehicleConfig {
        let mut c = VehicleConfig::default();
        c.params.drag = [0.0; 3];
        c
    }

    #[test]
    fn mixer_inverts_the_allocation() {
        let pr = QuadParams::hummingbird();
        let mx = Mixer::new(&pr);
        let a = mx.allocation();
        let w = [5.0, 0.01, -0.02, 0.003];
        let t = mx.rotor_thrusts(w[0], &[w[1], w[2], w[3]]);
        for r in 0..4 {
            let back: f64 = (0..4).map(|j| a[r][j] * t[j]).sum();
            assert!((back - w[r]).abs() < 1e-12, "row {r}");
        }
        let hover = mx.speeds(pr.mass_kg * pr.gravity, &[0.0; 3]);
        for s in hover {
            assert!((s - pr.hover_speed()).abs() < 1e-9);
        }
        // positive roll moment: left rotors (1, 4; y > 0) speed up
        let s = mx.speeds(pr.mass_kg * pr.gravity, &[0.02, 0.0, 0.0]);
        assert!(s[0] > s[1] && s[3] > s[2]);
        // saturation: speeds stay in range, and the realised moments keep their direction
        let wrench = |s: [f64; 4]| -> [f64; 4] {
            let t = s.map(|w| pr.k_f * w * w);
            let mut out = [0.0; 4];
            for r in 0..4 {
                out[r] = (0..4).map(|j| a[r][j] * t[j]).sum();
            }
            out
        };
        for (thrust, m) in [
            (100.0, [1.0, -1.0, 0.5]),
            (0.5, [0.6, 0.2, -0.1]),
            (5.0, [0.0, 0.0, 2.0]),
            (5.0, [3.0, 0.0, 0.1]),
        ] {
            let s = mx.speeds(thrust, &m);
            assert!(s.iter().all(|&x| (0.0..=1500.0).contains(&x)));
            let w = wrench(s);
            // roll/pitch realised in the commanded direction (scaled by the same factor)
            let n_cmd = (m[0] * m[0] + m[1] * m[1]).sqrt();
            let n_got = (w[1] * w[1] + w[2] * w[2]).sqrt();
            if n_cmd > 0.0 {
                let cos = (m[0] * w[1] + m[1] * w[2]) / (n_cmd * n_got);
                assert!(cos > 1.0 - 1e-9, "direction off for {m:?}: {w:?}");
            }
            // yaw never of the wrong sign
            assert!(w[3] * m[2] >= -1e-12, "yaw {w:?} for {m:?}");
        }
        // a moderate roll moment at hover thrust is met in full
        let hover = pr.mass_kg * pr.gravity;
        let w = wrench(mx.speeds(hover, &[0.2, 0.0, 0.0]));
        assert!((w[1] - 0.2).abs() < 1e-9 && (w[0] - hover).abs() < 1e-9);
        // at low thrust the collective is not raised: the moment is scaled down instead
        let w = wrench(mx.speeds(0.2, &[0.05, 0.0, 0.0]));
        assert!(w[0] <= 0.2 + 1e-9 && w[1] > 0.0 && w[1] < 0.05);
        // at the top the collective gives way to the moment
        let w = wrench(mx.speeds(48.0, &[0.3, 0.0, 0.0]));
        assert!((w[1] - 0.3).abs() < 1e-9 && w[0] < 48.0);
    }

    #[test]
    fn flatness_gives_level_hover_and_tilts_toward_the_command() {
        let q0 = [1.0, 0.0, 0.0, 0.0];
        let sp = thrust_and_attitude(&[0.0; 3], 0.0, 0.5, 9.81, 0.6, 50.0, &q0);
        assert!((sp.thrust_n - 4.905).abs() < 1e-12);
        assert!((sp.q_des[0] - 1.0).abs() < 1e-12);
        let sp = thrust_and_attitude(&[2.0, 0.0, 0.0], 0.0, 0.5, 9.81, 0.6, 50.0, &q0);
        let z_des = quat_to_rot(&sp.q_des);
        // body z tilts toward +x: positive pitch
        assert!(z_des[0][2] > 0.0 && z_des[1][2].abs() < 1e-12);
        assert!(((z_des[0][2] / z_des[2][2]) - 2.0 / 9.81).abs() < 1e-12);
    }

    #[test]
    fn inner_loop_tracks_a_constant_acceleration() {
        let mut veh = Vehicle::new(quiet_config(), [0.0, 0.0, 10.0], 1);
        let a_cmd = [1.0, -0.6, 0.4];
        for _ in 0..25 {
            veh.step(&a_cmd, 0.02).unwrap();
        }
        let v0 = veh.state().v;
        let t0 = veh.time_s();
        for _ in 0..50 {
            veh.step(&a_cmd, 0.02).unwrap();
        }
        let dt = veh.time_s() - t0;
        let v1 = veh.state().v;
        for k in 0..3 {
            let a = (v1[k] - v0[k]) / dt;
            assert!((a - a_cmd[k]).abs() < 0.02, "axis {k}: {a} vs {}", a_cmd[k]);
        }
        // the yaw stays at the reference
        assert!(quat_to_rpy(&veh.state().q)[2].abs() < 1e-3);
    }

    #[test]
    fn attitude_loop_settles_fast() {
        // a 0.2 rad pitch step (via a horizontal command) is 90 % done within 0.1 s
        let mut veh = Vehicle::new(quiet_config(), [0.0, 0.0, 10.0], 1);
        let a_cmd = [9.81 * 0.2f64.tan(), 0.0, 0.0];
        for _ in 0..50 {
            veh.step(&a_cmd, 0.002).unwrap();
        }
        let pitch = quat_to_rpy(&veh.state().q)[1];
        assert!(pitch > 0.18 && pitch < 0.23, "pitch {pitch}");
    }

    #[test]
    fn step_handles_non_multiples_and_rejects_bad_input() {
        let mut veh = Vehicle::new(VehicleConfig::default(), [0.0, 0.0, 2.0], 1);
        veh.step(&[0.0; 3], 0.005).unwrap();
        assert!((veh.time_s() - 0.005).abs() < 1e-15);
        veh.step(&[0.0; 3], 0.0007).unwrap();
        assert!((veh.time_s() - 0.0057).abs() < 1e-15);
        let before = veh.state().clone();
        assert!(matches!(
            veh.step(&[0.0; 2], 0.02),
            Err(PlantError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            veh.step(&[0.0; 3], 0.0),
            Err(PlantError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            veh.step(&[0.0; 3], f64::NAN),
            Err(PlantError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            veh.step(&[0.0, f64::INFINITY, 0.0], 0.02),
            Err(PlantError::NonFiniteAction { index: 1 })
        ));
        assert_eq!(&before, veh.state());
        let mut y = [0.0; 8];
        assert!(veh.measure(&mut y).is_err());
        let mut y = [0.0; 9];
        veh.measure(&mut y).unwrap();
        assert!(norm(&sub(&[y[0], y[1], y[2]], &[0.0, 0.0, 2.0])) < 0.2);
        assert_eq!(veh.input_dim(), 3);
        assert_eq!(veh.output_dim(), 9);
    }

    #[test]
    fn hover_command_keeps_the_vehicle_in_place() {
        let mut veh = Vehicle::new(quiet_config(), [0.0, 0.0, 2.0], 1);
        for _ in 0..50 {
            veh.step(&[0.0; 3], 0.02).unwrap();
        }
        assert!(norm(&sub(&veh.state().p, &[0.0, 0.0, 2.0])) < 1e-9);
    }
}

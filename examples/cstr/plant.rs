//! The exothermic CSTR (Henson & Seborg; also APMonitor's and MATLAB's adaptive-MPC example):
//! A → B, first order, in a jacketed tank.
//!
//! ```text
//! dC_A/dt = q/V (C_Af − C_A) − k₀ e^(−E/RT) C_A
//! dT/dt   = q/V (T_f − T) + (−ΔH)/(ρ C_p) k₀ e^(−E/RT) C_A + UA/(V ρ C_p) (T_c − T)
//! ```
//!
//! Time in **minutes** inside the model (the published constants are per minute);
//! [`Plant::step`] takes seconds, as the library's runner does, and converts. The coolant
//! temperature `T_c` is the action; the jacket follows it within `[250, 350]` K at no more than
//! [`TC_RATE_K_PER_MIN`]. The feed temperature and concentration wander (Ornstein–Uhlenbeck,
//! seeded) — the unmeasured disturbances a real reactor sees — and the measurement of
//! `(C_A, T)` is noisy.

use infotwin::traits::{Plant, PlantError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Model constants (Henson & Seborg, *Nonlinear Process Control*, 1997).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CstrParams {
    /// Flow rate q, L/min.
    pub q: f64,
    /// Volume V, L.
    pub v: f64,
    /// Feed concentration C_Af, mol/L.
    pub caf: f64,
    /// Feed temperature T_f, K.
    pub tf: f64,
    /// Density ρ, g/L.
    pub rho: f64,
    /// Heat capacity C_p, J/(g·K).
    pub cp: f64,
    /// Heat of reaction −ΔH, J/mol.
    pub minus_dh: f64,
    /// Activation temperature E/R, K.
    pub e_over_r: f64,
    /// Pre-exponential factor k₀, 1/min.
    pub k0: f64,
    /// Heat-transfer coefficient UA, J/(min·K).
    pub ua: f64,
}

impl Default for CstrParams {
    fn default() -> Self {
        CstrParams {
            q: 100.0,
            v: 100.0,
            caf: 1.0,
            tf: 350.0,
            rho: 1000.0,
            cp: 0.239,
            minus_dh: 5e4,
            e_over_r: 8750.0,
            k0: 7.2e10,
            ua: 5e4,
        }
    }
}

impl CstrParams {
    /// Rate constant k(T) = k₀ e^(−E/RT), 1/min.
    pub fn k(&self, t: f64) -> f64 {
        self.k0 * (-self.e_over_r / t).exp()
    }

    /// `(dC_A/dt, dT/dt)` per minute at state `(ca, t)` and coolant `tc`.
    pub fn rhs(&self, ca: f64, t: f64, tc: f64) -> [f64; 2] {
        let r = self.k(t) * ca;
        let dil = self.q / self.v;
        [
            dil * (self.caf - ca) - r,
            dil * (self.tf - t)
                + self.minus_dh / (self.rho * self.cp) * r
                + self.ua / (self.v * self.rho * self.cp) * (tc - t),
        ]
    }

    /// Jacobians `(∂f/∂x` row-major 2×2, `∂f/∂T_c` 2×1`)` per minute.
    pub fn jacobian(&self, ca: f64, t: f64) -> ([f64; 4], [f64; 2]) {
        let k = self.k(t);
        let dk = k * self.e_over_r / (t * t);
        let dil = self.q / self.v;
        let beta = self.minus_dh / (self.rho * self.cp);
        let gamma = self.ua / (self.v * self.rho * self.cp);
        (
            [-dil - k, -dk * ca, beta * k, -dil + beta * dk * ca - gamma],
            [0.0, gamma],
        )
    }

    /// The steady state at temperature `t`: `(C_A, T_c)` that hold it.
    pub fn steady_state_at(&self, t: f64) -> (f64, f64) {
        let dil = self.q / self.v;
        let ca = dil * self.caf / (dil + self.k(t));
        let gamma = self.ua / (self.v * self.rho * self.cp);
        let beta = self.minus_dh / (self.rho * self.cp);
        let tc = t - (dil * (self.tf - t) + beta * self.k(t) * ca) / gamma;
        (ca, tc)
    }
}

/// Coolant temperature range, K.
pub const TC_RANGE_K: (f64, f64) = (250.0, 350.0);
/// Largest coolant temperature change, K/min.
pub const TC_RATE_K_PER_MIN: f64 = 20.0;
/// Integration step, min (RK4; the fastest mode near the upper steady state is a few per
/// minute, so this is far inside RK4's stability region and accurate to ~1e-10).
pub const RK4_STEP_MIN: f64 = 0.005;

/// Measurement noise, standard deviations of `(C_A` mol/L, `T` K`)`.
pub const MEASUREMENT_NOISE: [f64; 2] = [0.005, 0.2];
/// Feed disturbances: stationary standard deviations of `(C_Af` mol/L, `T_f` K`)` and their
/// correlation time, min.
pub const FEED_NOISE: [f64; 2] = [0.01, 1.0];
/// See [`FEED_NOISE`].
pub const FEED_CORRELATION_MIN: f64 = 5.0;

/// Faults, applied to the true plant (the controller's model stays nominal).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Faults {
    /// Catalyst activity: k₀ is scaled by this.
    pub activity: f64,
    /// Fouling: UA is scaled by this.
    pub ua_scale: f64,
    /// Feed temperature offset, K.
    pub tf_offset: f64,
    /// Feed concentration offset, mol/L.
    pub caf_offset: f64,
}

impl Default for Faults {
    fn default() -> Self {
        Faults {
            activity: 1.0,
            ua_scale: 1.0,
            tf_offset: 0.0,
            caf_offset: 0.0,
        }
    }
}

/// The simulated reactor.
#[derive(Clone, Debug)]
pub struct Cstr {
    params: CstrParams,
    /// Faults in force.
    pub faults: Faults,
    ca: f64,
    t: f64,
    tc: f64,
    /// Feed disturbances (C_Af, T_f) deviations.
    feed: [f64; 2],
    time_min: f64,
    rng: ChaCha8Rng,
    noise: ChaCha8Rng,
    diverged: bool,
}

impl Cstr {
    /// A reactor at `(ca, t)` with the jacket at `tc`, noise seeded by `seed`.
    pub fn new(params: CstrParams, ca: f64, t: f64, tc: f64, seed: u64) -> Self {
        Cstr {
            params,
            faults: Faults::default(),
            ca,
            t,
            tc,
            feed: [0.0; 2],
            time_min: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0001),
            diverged: false,
        }
    }

    /// True state `(C_A, T)`.
    pub fn state(&self) -> [f64; 2] {
        [self.ca, self.t]
    }

    /// Coolant temperature in force, K.
    pub fn coolant(&self) -> f64 {
        self.tc
    }

    /// The plant's parameters with the faults and the feed disturbances applied.
    pub fn effective_params(&self) -> CstrParams {
        let mut p = self.params;
        p.k0 *= self.faults.activity;
        p.ua *= self.faults.ua_scale;
        p.tf += self.faults.tf_offset + self.feed[1];
        p.caf += self.faults.caf_offset + self.feed[0];
        p
    }

    /// Integrates `minutes` with the coolant held at `tc` (no noise, no disturbance update).
    pub fn integrate(p: &CstrParams, x: [f64; 2], tc: f64, minutes: f64, h: f64) -> [f64; 2] {
        let n = (minutes / h).ceil().max(1.0) as usize;
        let h = minutes / n as f64;
        let mut x = x;
        for _ in 0..n {
            let k1 = p.rhs(x[0], x[1], tc);
            let k2 = p.rhs(x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1], tc);
            let k3 = p.rhs(x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1], tc);
            let k4 = p.rhs(x[0] + h * k3[0], x[1] + h * k3[1], tc);
            for i in 0..2 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        x
    }
}

impl Plant for Cstr {
    fn input_dim(&self) -> usize {
        1
    }

    fn output_dim(&self) -> usize {
        2
    }

    fn time_s(&self) -> f64 {
        self.time_min * 60.0
    }

    fn step(&mut self, action: &[f64], dt_s: f64) -> Result<(), PlantError> {
        PlantError::check_step(action, 1, dt_s)?;
        if self.diverged {
            return Err(PlantError::Diverged {
                time_s: self.time_s(),
            });
        }
        let dt = dt_s / 60.0;
        // the jacket: rate limit, then range
        let max_move = TC_RATE_K_PER_MIN * dt;
        self.tc = (self.tc + (action[0] - self.tc).clamp(-max_move, max_move))
            .clamp(TC_RANGE_K.0, TC_RANGE_K.1);
        let p = self.effective_params();
        let x = Self::integrate(&p, [self.ca, self.t], self.tc, dt, RK4_STEP_MIN);
        // feed disturbances: exact OU update over dt
        let a = (-dt / FEED_CORRELATION_MIN).exp();
        for (f, sigma) in self.feed.iter_mut().zip(FEED_NOISE) {
            let w: f64 = self.rng.sample(StandardNormal);
            *f = a * *f + sigma * (1.0 - a * a).sqrt() * w;
        }
        self.time_min += dt;
        self.ca = x[0];
        self.t = x[1];
        if !(x[0].is_finite() && x[1].is_finite() && (200.0..=600.0).contains(&x[1])) {
            self.diverged = true;
            return Err(PlantError::Diverged {
                time_s: self.time_s(),
            });
        }
        Ok(())
    }

    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        if y.len() != 2 {
            return Err(PlantError::DimensionMismatch {
                what: "measurement",
                expected: 2,
                got: y.len(),
            });
        }
        for (i, (yi, x)) in y.iter_mut().zip([self.ca, self.t]).enumerate() {
            let w: f64 = self.noise.sample(StandardNormal);
            *yi = x + MEASUREMENT_NOISE[i] * w;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three steady states at T_c = 300 K.
    const STEADY: [[f64; 2]; 3] = [[0.877, 324.5], [0.5, 350.0], [0.209, 369.7]];

    #[test]
    fn the_three_published_steady_states_are_equilibria() {
        let p = CstrParams::default();
        for [ca, t] in STEADY {
            let f = p.rhs(ca, t, 300.0);
            // residuals relative to the terms' size (the published values have 3-4 digits)
            let scale_ca = p.q / p.v * p.caf;
            let scale_t = p.ua / (p.v * p.rho * p.cp) * 50.0;
            eprintln!(
                "steady state ({ca}, {t}): residual {:.2e} mol/(L·min), {:.2e} K/min",
                f[0], f[1]
            );
            assert!(f[0].abs() < 2e-3 * scale_ca, "{f:?}");
            assert!(f[1].abs() < 2e-2 * scale_t, "{f:?}");
            // and the exact steady-state map reproduces them
            let (ca_ss, tc_ss) = p.steady_state_at(t);
            assert!((ca_ss - ca).abs() < 2e-3, "{ca_ss}");
            assert!((tc_ss - 300.0).abs() < 0.6, "{tc_ss}");
            let g = p.rhs(ca_ss, t, tc_ss);
            assert!(g[0].abs() < 1e-12 && g[1].abs() < 1e-9, "{g:?}");
        }
        // the middle one is the unstable operating point: a saddle
        let (a, _) = p.jacobian(0.5, 350.0);
        let (tr, det) = (a[0] + a[3], a[0] * a[3] - a[1] * a[2]);
        assert!(det < 0.0, "saddle: det {det}, trace {tr}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = CstrParams::default();
        for (ca, t) in [(0.5, 350.0), (0.877, 324.5), (0.3, 360.0)] {
            let (a, b) = p.jacobian(ca, t);
            let tc = 300.0;
            let (hc, ht) = (1e-6, 1e-4);
            let f = |ca, t, tc| p.rhs(ca, t, tc);
            for i in 0..2 {
                let d_ca = (f(ca + hc, t, tc)[i] - f(ca - hc, t, tc)[i]) / (2.0 * hc);
                let d_t = (f(ca, t + ht, tc)[i] - f(ca, t - ht, tc)[i]) / (2.0 * ht);
                let d_tc = (f(ca, t, tc + ht)[i] - f(ca, t, tc - ht)[i]) / (2.0 * ht);
                for (an, fd) in [(a[2 * i], d_ca), (a[2 * i + 1], d_t), (b[i], d_tc)] {
                    assert!((an - fd).abs() <= 1e-6 * (1.0 + fd.abs()), "{an} vs {fd}");
                }
            }
        }
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        let p = CstrParams::default();
        // a transient off the unstable point, 2 minutes
        let x0 = [0.45, 352.0];
        let reference = Cstr::integrate(&p, x0, 300.0, 2.0, 1e-4);
        let err = |h| {
            let x = Cstr::integrate(&p, x0, 300.0, 2.0, h);
            ((x[0] - reference[0]).powi(2) + ((x[1] - reference[1]) / 100.0).powi(2)).sqrt()
        };
        let (e1, e2) = (err(0.02), err(0.01));
        let ratio = e1 / e2;
        eprintln!("RK4: error {e1:.3e} at h = 0.02 min, {e2:.3e} at 0.01 min, ratio {ratio:.1}; at the plant's step {:.1e}", err(RK4_STEP_MIN));
        assert!((12.0..20.0).contains(&ratio), "ratio {ratio}");
        assert!(err(RK4_STEP_MIN) < 1e-8);
    }

    #[test]
    fn plant_is_reproducible_and_limits_the_jacket() {
        let run = || {
            let mut c = Cstr::new(CstrParams::default(), 0.5, 350.0, 300.0, 9);
            let mut y = [0.0; 2];
            let mut out = Vec::new();
            for _ in 0..20 {
                c.step(&[250.0], 3.0).unwrap();
                c.measure(&mut y).unwrap();
                out.push((y, c.coolant()));
            }
            out
        };
        let a = run();
        assert_eq!(a, run());
        // 20 K/min for 3 s is 1 K per step
        assert!((a[0].1 - 299.0).abs() < 1e-12);
        let mut c = Cstr::new(CstrParams::default(), 0.5, 350.0, 300.0, 9);
        assert!(matches!(
            c.step(&[f64::NAN], 3.0),
            Err(PlantError::NonFiniteAction { .. })
        ));
        assert!(matches!(
            c.step(&[300.0], 0.0),
            Err(PlantError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            c.step(&[300.0, 1.0], 3.0),
            Err(PlantError::DimensionMismatch { .. })
        ));
    }
}

//! Wind: a mean vector, Dryden turbulence (MIL-F-8785C) and discrete `1 − cos` gusts.
//!
//! # Dryden turbulence
//!
//! The MIL-F-8785C shaping filters, with `V` the speed at which the vehicle moves through the
//! (frozen) turbulence field and `τ = L/V`:
//!
//! * longitudinal `u`: `H_u(s) ∝ 1 / (1 + τ_u s)` (first order),
//! * lateral `v` and vertical `w`: `H(s) ∝ (1 + √3 τ s) / (1 + τ s)²` (second order with a zero).
//!
//! Each filter is implemented as an **exactly discretised** linear state-space model driven by
//! continuous white noise: for the step `h` the transition matrix `Φ = e^{A h}` and the
//! process-noise covariance `Q_d = ∫₀ʰ e^{A s} B Bᵀ e^{Aᵀ s} ds` are computed in closed form and
//! the noise is drawn as `N(0, Q_d)` (Cholesky factor). The continuous noise intensity is chosen
//! so that the stationary variance of the output is exactly `σ²`; because the discretisation is
//! exact, the realised standard deviation equals the requested `σ` for any step length.
//!
//! The second-order filter is realised as the cascade of two equal first-order lags,
//! `z₁ = η/(1+τs)`, `z₂ = z₁/(1+τs)`, with output `y = √3 z₁ + (1 − √3) z₂`, which equals
//! `(1 + √3 τ s)/(1 + τ s)² η`.
//!
//! The components are along the mean-wind frame (MIL-F-8785C low-altitude form): `u` along the
//! horizontal mean-wind direction (world x if the mean wind is calm), `v` horizontal and
//! perpendicular to it, `w` vertical (up).
//!
//! Low-altitude parameters (altitude `h` in feet, clamped to `[10, 1000]` ft, `W20` the wind
//! speed at 20 ft): `L_u = L_v = h / (0.177 + 0.000823 h)^1.2`, `L_w = h`, `σ_w = 0.1 W20`,
//! `σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4`. σ and L may also be given directly.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::plant::Vec3;

const FT_PER_M: f64 = 1.0 / 0.3048;
const SQRT3: f64 = 1.732_050_807_568_877_2;

/// Parameters of the Dryden turbulence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrydenParams {
    /// Standard deviations `(σ_u, σ_v, σ_w)`, m/s.
    pub sigma: Vec3,
    /// Length scales `(L_u, L_v, L_w)`, m.
    pub length: Vec3,
    /// Speed through the turbulence field `V`, m/s (sets the time constants `τ = L/V`).
    pub airspeed_m_s: f64,
}

impl DrydenParams {
    /// MIL-F-8785C low-altitude model at altitude `altitude_m` with wind speed `w20_m_s` at
    /// 20 ft, for a vehicle moving through the field at `airspeed_m_s`.
    pub fn low_altitude(altitude_m: f64, w20_m_s: f64, airspeed_m_s: f64) -> Self {
        let h = (altitude_m * FT_PER_M).clamp(10.0, 1000.0);
        let f = 0.177 + 0.000823 * h;
        let l_u_ft = h / f.powf(1.2);
        let l_w_ft = h;
        let sigma_w = 0.1 * w20_m_s;
        let sigma_uv = sigma_w / f.powf(0.4);
        Self {
            sigma: [sigma_uv, sigma_uv, sigma_w],
            length: [l_u_ft / FT_PER_M, l_u_ft / FT_PER_M, l_w_ft / FT_PER_M],
            airspeed_m_s,
        }
    }
}

/// `∫₀ᵃ uⁿ e^{−2u} du` for `n ∈ {0, 1, 2}`, accurate for small `a` too.
fn exp_moments(a: f64) -> [f64; 3] {
    if a < 0.5 {
        // Σ_k (−2)^k/k! · a^{n+k+1}/(n+k+1); the terms shrink at least as fast as 1/k!.
        let mut out = [0.0; 3];
        for (n, o) in out.iter_mut().enumerate() {
            let mut coef = 1.0; // (−2)^k / k!
            let mut pw = a.powi(n as i32 + 1); // a^{n+k+1}
            let mut sum = 0.0;
            for k in 0..40 {
                let term = coef * pw / (n + k + 1) as f64;
                sum += term;
                if term.abs() < 1e-18 * sum.abs() {
                    break;
                }
                coef *= -2.0 / (k + 1) as f64;
                pw *= a;
            }
            *o = sum;
        }
        out
    } else {
        let e = (-2.0 * a).exp();
        [
            0.5 * (1.0 - e),
            0.25 - (0.5 * a + 0.25) * e,
            0.25 - (0.5 * a * a + 0.5 * a + 0.25) * e,
        ]
    }
}

/// Exact discretisation of one channel for a step.
#[derive(Clone, Copy, Debug)]
enum Coeffs {
    /// `1/(1+τs)`: `x ← φ x + g n`.
    First { phi: f64, g: f64 },
    /// `(1+√3τs)/(1+τs)²` as two cascaded lags; `l` is the Cholesky factor of `Q_d`.
    Second {
        phi: [[f64; 2]; 2],
        l: [[f64; 2]; 2],
    },
}

impl Coeffs {
    fn first(sigma: f64, tau: f64, h: f64) -> Self {
        let a = h / tau;
        // stationary variance σ²: Q_d = σ²(1 − e^{−2a})
        Self::First {
            phi: (-a).exp(),
            g: sigma * (-(-2.0 * a).exp_m1()).sqrt(),
        }
    }

    fn second(sigma: f64, tau: f64, h: f64) -> Self {
        let a = h / tau;
        let e = (-a).exp();
        let phi = [[e, 0.0], [a * e, e]];
        // continuous intensity q = σ² τ; Q_d = (q/τ) ∫₀ᵃ e^{−2u} [[1, u], [u, u²]] du
        let [i0, i1, i2] = exp_moments(a);
        let s2 = sigma * sigma;
        let (q11, q21, q22) = (s2 * i0, s2 * i1, s2 * i2);
        let l11 = q11.sqrt();
        let l21 = if l11 > 0.0 { q21 / l11 } else { 0.0 };
        let l22 = (q22 - l21 * l21).max(0.0).sqrt();
        Self::Second {
            phi,
            l: [[l11, 0.0], [l21, l22]],
        }
    }
}

/// One Dryden channel: its state and the discretisation for the last step length used.
#[derive(Clone, Debug)]
struct Channel {
    second_order: bool,
    sigma: f64,
    tau: f64,
    /// `x` for the first-order filter, `(z₁, z₂)` for the second-order one.
    z: [f64; 2],
    step_s: f64,
    coeffs: Coeffs,
}

impl Channel {
    fn new(second_order: bool, sigma: f64, tau: f64, step_s: f64, rng: &mut ChaCha8Rng) -> Self {
        let coeffs = Self::discretise(second_order, sigma, tau, step_s);
        // stationary initial state
        let n1: f64 = rng.sample(StandardNormal);
        let n2: f64 = rng.sample(StandardNormal);
        let z = if second_order {
            // stationary covariance σ² [[1/2, 1/4], [1/4, 1/4]]
            let l11 = sigma * 0.5f64.sqrt();
            let l21 = sigma * 0.25 / 0.5f64.sqrt();
            let l22 = (sigma * sigma * 0.25 - l21 * l21).max(0.0).sqrt();
            [l11 * n1, l21 * n1 + l22 * n2]
        } else {
            [sigma * n1, 0.0]
        };
        Self {
            second_order,
            sigma,
            tau,
            z,
            step_s,
            coeffs,
        }
    }

    fn discretise(second_order: bool, sigma: f64, tau: f64, h: f64) -> Coeffs {
        if second_order {
            Coeffs::second(sigma, tau, h)
        } else {
            Coeffs::first(sigma, tau, h)
        }
    }

    fn output(&self) -> f64 {
        if self.second_order {
            SQRT3 * self.z[0] + (1.0 - SQRT3) * self.z[1]
        } else {
            self.z[0]
        }
    }

    fn advance(&mut self, h: f64, rng: &mut ChaCha8Rng) {
        if h != self.step_s {
            self.coeffs = Self::discretise(self.second_order, self.sigma, self.tau, h);
            self.step_s = h;
        }
        match self.coeffs {
            Coeffs::First { phi, g } => {
                let n: f64 = rng.sample(StandardNormal);
                self.z[0] = phi * self.z[0] + g * n;
            }
            Coeffs::Second { phi, l } => {
                let n1: f64 = rng.sample(StandardNormal);
                let n2: f64 = rng.sample(StandardNormal);
                let z = self.z;
                self.z = [
                    phi[0][0] * z[0] + phi[0][1] * z[1] + l[0][0] * n1,
                    phi[1][0] * z[0] + phi[1][1] * z[1] + l[1][0] * n1 + l[1][1] * n2,
                ];
            }
        }
    }
}

/// Dryden turbulence in the mean-wind frame.
#[derive(Clone, Debug)]
pub struct Dryden {
    params: DrydenParams,
    channels: [Channel; 3],
}

impl Dryden {
    /// Filters discretised for the step `step_s` (re-discretised whenever another step length
    /// is used), starting from a stationary draw so σ holds from the first sample.
    pub fn new(params: DrydenParams, step_s: f64, rng: &mut ChaCha8Rng) -> Self {
        let v = params.airspeed_m_s.max(1e-3);
        let tau = |k: usize| (params.length[k] / v).max(1e-9);
        let channels = [
            Channel::new(false, params.sigma[0], tau(0), step_s, rng),
            Channel::new(true, params.sigma[1], tau(1), step_s, rng),
            Channel::new(true, params.sigma[2], tau(2), step_s, rng),
        ];
        Self { params, channels }
    }

    /// The parameters.
    pub fn params(&self) -> &DrydenParams {
        &self.params
    }

    /// Current `(u, v, w)` in the mean-wind frame, m/s.
    pub fn uvw(&self) -> Vec3 {
        [
            self.channels[0].output(),
            self.channels[1].output(),
            self.channels[2].output(),
        ]
    }

    /// Advances by `h_s`.
    pub fn advance(&mut self, h_s: f64, rng: &mut ChaCha8Rng) {
        for c in &mut self.channels {
            c.advance(h_s, rng);
        }
    }
}

/// A discrete `1 − cos` gust: `v(t) = A/2 · (1 − cos(2π (t − t₀)/d))` for `t₀ ≤ t ≤ t₀ + d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gust {
    /// Peak velocity vector `A` (world frame), m/s.
    pub amplitude: Vec3,
    /// Start time `t₀`, s.
    pub start_s: f64,
    /// Duration `d`, s.
    pub duration_s: f64,
}

impl Gust {
    /// Gust velocity at time `t_s` (world frame), m/s.
    pub fn velocity(&self, t_s: f64) -> Vec3 {
        let tau = t_s - self.start_s;
        if tau < 0.0 || tau > self.duration_s || self.duration_s <= 0.0 {
            return [0.0; 3];
        }
        let s = 0.5 * (1.0 - (2.0 * std::f64::consts::PI * tau / self.duration_s).cos());
        [
            self.amplitude[0] * s,
            self.amplitude[1] * s,
            self.amplitude[2] * s,
        ]
    }
}

/// The wind the vehicle flies in: mean + turbulence + gusts, with its own seeded generator.
#[derive(Clone, Debug)]
pub struct WindField {
    mean: Vec3,
    turbulence: Option<Dryden>,
    gusts: Vec<Gust>,
    rng: ChaCha8Rng,
    time_s: f64,
    step_s: f64,
}

impl WindField {
    /// Calm air (mean zero, no turbulence, no gusts) stepped at `step_s`, seeded.
    pub fn calm(seed: u64, step_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        Self {
            mean: [0.0; 3],
            turbulence: None,
            gusts: Vec::new(),
            rng,
            time_s: 0.0,
            step_s,
        }
    }

    /// Sets the mean wind (world frame), m/s.
    pub fn set_mean(&mut self, mean: Vec3) {
        self.mean = mean;
    }

    /// The mean wind (world frame), m/s.
    pub fn mean(&self) -> Vec3 {
        self.mean
    }

    /// Turns on Dryden turbulence (replacing any previous one), or off with `None`.
    pub fn set_turbulence(&mut self, params: Option<DrydenParams>) {
        self.turbulence = params.map(|p| Dryden::new(p, self.step_s, &mut self.rng));
    }

    /// The turbulence, if on.
    pub fn turbulence(&self) -> Option<&Dryden> {
        self.turbulence.as_ref()
    }

    /// Adds a gust.
    pub fn add_gust(&mut self, gust: Gust) {
        self.gusts.push(gust);
    }

    /// The gusts.
    pub fn gusts(&self) -> &[Gust] {
        &self.gusts
    }

    /// Time of the field, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Step length, s.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// Wind velocity at the field's current time (world frame), m/s.
    pub fn velocity(&self) -> Vec3 {
        let mut w = self.mean;
        if let Some(d) = &self.turbulence {
            let [u, v, ww] = d.uvw();
            // mean-wind frame: u along the horizontal mean direction, w up
            let (c, s) = {
                let hx = self.mean[0];
                let hy = self.mean[1];
                let n = (hx * hx + hy * hy).sqrt();
                if n > 1e-9 {
                    (hx / n, hy / n)
                } else {
                    (1.0, 0.0)
                }
            };
            w[0] += c * u - s * v;
            w[1] += s * u + c * v;
            w[2] += ww;
        }
        for g in &self.gusts {
            let gv = g.velocity(self.time_s);
            for k in 0..3 {
                w[k] += gv[k];
            }
        }
        w
    }

    /// Advances the field by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if let Some(d) = &mut self.turbulence {
            d.advance(dt_s, &mut self.rng);
        }
        self.time_s += dt_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn realised_sigma(params: DrydenParams, h: f64, n: usize, seed: u64) -> Vec3 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut d = Dryden::new(params, h, &mut rng);
        let mut s2 = [0.0; 3];
        for _ in 0..n {
            d.advance(h, &mut rng);
            let y = d.uvw();
            for k in 0..3 {
                s2[k] += y[k] * y[k];
            }
        }
        s2.map(|s| (s / n as f64).sqrt())
    }

    #[test]
    fn realised_sigma_matches_requested() {
        // τ = L/V = 0.1 s for every channel; 200 000 steps of 5 ms = 10 000 τ.
        let params = DrydenParams {
            sigma: [1.5, 0.8, 0.5],
            length: [1.0, 1.0, 1.0],
            airspeed_m_s: 10.0,
        };
        let got = realised_sigma(params, 0.005, 200_000, 7);
        eprintln!("Dryden σ requested {:?}, realised {got:?}", params.sigma);
        for (k, (g, want)) in got.iter().zip(params.sigma).enumerate() {
            let rel = g / want - 1.0;
            assert!(rel.abs() < 0.03, "channel {k}: σ {g} vs {want}");
        }
        // same σ with a much coarser step: the discretisation is exact
        let got = realised_sigma(params, 0.05, 100_000, 8);
        for (k, (g, want)) in got.iter().zip(params.sigma).enumerate() {
            let rel = g / want - 1.0;
            assert!(rel.abs() < 0.03, "coarse, channel {k}: σ {g} vs {want}");
        }
    }

    #[test]
    fn exp_moments_series_matches_closed_form() {
        for &a in &[0.3, 0.45, 0.499] {
            let s = exp_moments(a);
            let e = (-2.0 * a).exp();
            let c = [
                0.5 * (1.0 - e),
                0.25 - (0.5 * a + 0.25) * e,
                0.25 - (0.5 * a * a + 0.5 * a + 0.25) * e,
            ];
            for n in 0..3 {
                assert!(
                    (s[n] - c[n]).abs() < 1e-14,
                    "a {a} n {n}: {} vs {}",
                    s[n],
                    c[n]
                );
            }
        }
        // tiny steps stay positive definite
        let [i0, i1, i2] = exp_moments(1e-6);
        assert!(i0 > 0.0 && i2 > 0.0 && i2 * i0 - i1 * i1 > 0.0);
    }

    #[test]
    fn low_altitude_parameters() {
        // h = 1000 ft: f = 1, L_u = 1000 ft, σ_u = σ_w
        let p = DrydenParams::low_altitude(1000.0 * 0.3048, 10.0, 5.0);
        assert!((p.length[0] - 304.8).abs() < 1e-9);
        assert!((p.sigma[0] - 1.0).abs() < 1e-12 && (p.sigma[2] - 1.0).abs() < 1e-12);
        // 2 m is below the 10 ft floor
        let low = DrydenParams::low_altitude(2.0, 10.0, 5.0);
        assert!((low.length[2] - 3.048).abs() < 1e-9);
        assert!(low.sigma[0] > low.sigma[2]);
    }

    #[test]
    fn gust_shape() {
        let g = Gust {
            amplitude: [4.0, -2.0, 0.0],
            start_s: 10.0,
            duration_s: 2.0,
        };
        assert_eq!(g.velocity(9.9), [0.0; 3]);
        let mid = g.velocity(11.0);
        assert!((mid[0] - 4.0).abs() < 1e-12 && (mid[1] + 2.0).abs() < 1e-12);
        assert!(g.velocity(12.0)[0].abs() < 1e-12);
        assert_eq!(g.velocity(12.1), [0.0; 3]);
    }

    #[test]
    fn wind_field_is_reproducible() {
        let run = |seed| {
            let mut w = WindField::calm(seed, 0.002);
            w.set_mean([3.0, 1.0, 0.0]);
            w.set_turbulence(Some(DrydenParams::low_altitude(2.0, 10.0, 3.0)));
            let mut out = Vec::new();
            for _ in 0..100 {
                w.advance(0.002);
                out.push(w.velocity());
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}

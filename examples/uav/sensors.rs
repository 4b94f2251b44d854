//! Noisy measurements of position, velocity and attitude, with a degradation mode.
//!
//! Each measurement adds independent Gaussian noise (its own seeded ChaCha8 stream) to the true
//! value. The degradation (the `sensor-degradation` scenario) multiplies the position noise by
//! a factor (×5) and adds a position bias growing linearly from a start time.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::plant::Vec3;

/// Number of measured values: position (3), velocity (3), roll-pitch-yaw (3).
pub const MEASUREMENT_DIM: usize = 9;

/// Standard deviations of the measurement noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorNoise {
    /// Position noise per axis, m.
    pub position_m: f64,
    /// Velocity noise per axis, m/s.
    pub velocity_m_s: f64,
    /// Attitude noise per Euler angle, rad.
    pub attitude_rad: f64,
}

impl Default for SensorNoise {
    /// 2 cm, 5 cm/s, 0.5° — a motion-capture/RTK-grade position fix and an EKF-grade attitude.
    fn default() -> Self {
        Self {
            position_m: 0.02,
            velocity_m_s: 0.05,
            attitude_rad: 0.5_f64.to_radians(),
        }
    }
}

/// Position-sensor degradation from `start_s` on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Degradation {
    /// Onset, s.
    pub start_s: f64,
    /// Multiplier on the position noise σ (5 in the scenario).
    pub position_noise_factor: f64,
    /// Position bias growth rate per axis, m/s (the bias is `rate · (t − start)`).
    pub bias_rate_m_s: Vec3,
}

impl Degradation {
    /// Bias at time `t_s`, m.
    pub fn bias_at(&self, t_s: f64) -> Vec3 {
        let dt = (t_s - self.start_s).max(0.0);
        self.bias_rate_m_s.map(|r| r * dt)
    }
}

/// The sensor suite.
#[derive(Clone, Debug)]
pub struct Sensors {
    noise: SensorNoise,
    degradation: Option<Degradation>,
    rng: ChaCha8Rng,
}

impl Sensors {
    /// Sensors with the given noise, seeded (stream 2 of the seed's ChaCha8 generator).
    pub fn new(noise: SensorNoise, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);
        Self {
            noise,
            degradation: None,
            rng,
        }
    }

    /// The noise levels.
    pub fn noise(&self) -> &SensorNoise {
        &self.noise
    }

    /// Sets the noise levels.
    pub fn set_noise(&mut self, noise: SensorNoise) {
        self.noise = noise;
    }

    /// Sets (or clears) the degradation.
    pub fn set_degradation(&mut self, d: Option<Degradation>) {
        self.degradation = d;
    }

    /// The degradation, if any.
    pub fn degradation(&self) -> Option<&Degradation> {
        self.degradation.as_ref()
    }

    /// Effective position σ at time `t_s`, m.
    pub fn position_sigma_at(&self, t_s: f64) -> f64 {
        match &self.degradation {
            Some(d) if t_s >= d.start_s => self.noise.position_m * d.position_noise_factor,
            _ => self.noise.position_m,
        }
    }

    /// Writes `[p + bias + n_p, v + n_v, rpy + n_a]` (yaw wrapped to `(−π, π]`) into `out`
    /// (length [`MEASUREMENT_DIM`]).
    pub fn measure(&mut self, t_s: f64, p: &Vec3, v: &Vec3, rpy: &Vec3, out: &mut [f64]) {
        debug_assert_eq!(out.len(), MEASUREMENT_DIM);
        let sp = self.position_sigma_at(t_s);
        let bias = match &self.degradation {
            Some(d) => d.bias_at(t_s),
            None => [0.0; 3],
        };
        for k in 0..3 {
            let n: f64 = self.rng.sample(StandardNormal);
            out[k] = p[k] + bias[k] + sp * n;
        }
        for k in 0..3 {
            let n: f64 = self.rng.sample(StandardNormal);
            out[3 + k] = v[k] + self.noise.velocity_m_s * n;
        }
        for k in 0..3 {
            let n: f64 = self.rng.sample(StandardNormal);
            out[6 + k] = rpy[k] + self.noise.attitude_rad * n;
        }
        out[8] = wrap_pi(out[8]);
    }
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn position_stats(s: &mut Sensors, t: f64, n: usize) -> (f64, f64) {
        let mut out = [0.0; MEASUREMENT_DIM];
        let (mut m, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            s.measure(t, &[1.0, 2.0, 3.0], &[0.0; 3], &[0.0; 3], &mut out);
            let e = out[0] - 1.0;
            m += e;
            m2 += e * e;
        }
        let mean = m / n as f64;
        (mean, (m2 / n as f64 - mean * mean).sqrt())
    }

    #[test]
    fn noise_levels_and_degradation() {
        let mut s = Sensors::new(SensorNoise::default(), 11);
        let (mean, sd) = position_stats(&mut s, 0.0, 20_000);
        assert!(
            mean.abs() < 1e-3 && (sd / 0.02 - 1.0).abs() < 0.03,
            "{mean} {sd}"
        );
        s.set_degradation(Some(Degradation {
            start_s: 10.0,
            position_noise_factor: 5.0,
            bias_rate_m_s: [0.01, 0.0, 0.0],
        }));
        let (mean, sd) = position_stats(&mut s, 5.0, 5_000);
        assert!(mean.abs() < 2e-3 && (sd / 0.02 - 1.0).abs() < 0.05);
        let (mean, sd) = position_stats(&mut s, 30.0, 20_000);
        assert!((mean - 0.2).abs() < 3e-3, "bias {mean}");
        assert!((sd / 0.1 - 1.0).abs() < 0.03, "sd {sd}");
    }

    #[test]
    fn reproducible_and_wrapped() {
        let mut a = Sensors::new(SensorNoise::default(), 5);
        let mut b = Sensors::new(SensorNoise::default(), 5);
        let (mut ya, mut yb) = ([0.0; 9], [0.0; 9]);
        a.measure(0.0, &[0.0; 3], &[0.0; 3], &[0.0, 0.0, 3.1], &mut ya);
        b.measure(0.0, &[0.0; 3], &[0.0; 3], &[0.0, 0.0, 3.1], &mut yb);
        assert_eq!(ya, yb);
        assert!(ya[8] > -std::f64::consts::PI && ya[8] <= std::f64::consts::PI);
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}

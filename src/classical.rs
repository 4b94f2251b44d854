//! Classical change detectors — the monitors a control engineer uses today, as the bar the
//! twin must meet: a two-sided CUSUM on a standardised scalar (e.g. the tracking error) and a
//! CUSUM bank on a Kalman filter's whitened innovations (signed, per component) plus one on
//! its normalised innovation squared (NIS).
//!
//! Page's CUSUM on `z = (x − μ)/σ` with drift (reference value) `k` and threshold `h`:
//!
//! ```text
//! S⁺ ← max(0, S⁺ + z − k),   S⁻ ← max(0, S⁻ − z − k),   alarm when max(S⁺, S⁻) > h
//! ```
//!
//! After an alarm the sums restart from 0 (so a persistent fault alarms again, about every
//! `h / (|shift| − k)` samples). `k = 0.5` is tuned for a shift of one σ. The NIS CUSUM is
//! one-sided on `(NIS − m)/√(2m)` (the NIS of a consistent filter is χ² with `m` degrees of
//! freedom: mean `m`, variance `2m`).
//!
//! Thresholds are calibrated on nominal data to a false-alarm rate with
//! [`calibrate_threshold`]: the smallest `h` (by bisection) whose alarm count on the nominal
//! streams stays within the rate.
//!
//! Non-finite inputs are counted rejections: the sums are left as they were.
//!
//! ```
//! use infotwin::classical::{Cusum, CusumSettings};
//!
//! let mut c = Cusum::new(CusumSettings { mean: 0.0, std: 1.0, drift: 0.5, threshold: 5.0 })?;
//! assert!((0..100).all(|_| !c.update(0.0)));          // in control
//! let n = (0..100).position(|_| c.update(2.0)).unwrap(); // a 2σ shift
//! assert_eq!(n, 3);                                       // 1.5 per sample crosses 5 at the 4th
//! assert!(!c.update(f64::NAN) && c.rejected() == 1);
//! # Ok::<(), infotwin::classical::ClassicalError>(())
//! ```

use alloc::vec;
use alloc::vec::Vec;

/// A bad detector configuration.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClassicalError {
    /// A setting outside its range.
    #[error("{what} = {value} is invalid: must be {allowed}")]
    Invalid {
        /// Which setting.
        what: &'static str,
        /// The rejected value.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// A fitting or calibration sample is empty (or has no finite value).
    #[error("{what}: no finite samples")]
    Empty {
        /// Which sample.
        what: &'static str,
    },
}

fn check(
    what: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), ClassicalError> {
    if ok {
        Ok(())
    } else {
        Err(ClassicalError::Invalid {
            what,
            value,
            allowed,
        })
    }
}

/// Settings of a [`Cusum`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CusumSettings {
    /// In-control mean `μ` of the monitored value.
    pub mean: f64,
    /// In-control standard deviation `σ` (> 0).
    pub std: f64,
    /// Drift `k`, in σ (≥ 0).
    pub drift: f64,
    /// Threshold `h`, in σ (> 0; `+∞` never alarms).
    pub threshold: f64,
}

impl CusumSettings {
    /// Mean and standard deviation fitted on a nominal sample (non-finite values skipped),
    /// with drift `drift` and an infinite threshold (calibrate it next).
    ///
    /// # Errors
    /// [`ClassicalError::Empty`] without finite samples; [`ClassicalError::Invalid`] for a
    /// negative or non-finite drift or a constant sample.
    pub fn fit(nominal: &[f64], drift: f64) -> Result<Self, ClassicalError> {
        let (n, sum) = nominal
            .iter()
            .filter(|v| v.is_finite())
            .fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
        if n == 0 {
            return Err(ClassicalError::Empty {
                what: "nominal sample",
            });
        }
        let mean = sum / n as f64;
        let var = nominal
            .iter()
            .filter(|v| v.is_finite())
            .map(|v| (v - mean) * (v - mean))
            .sum::<f64>()
            / (n.max(2) - 1) as f64;
        let c = CusumSettings {
            mean,
            std: crate::math::sqrt(var),
            drift,
            threshold: f64::INFINITY,
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks the ranges.
    ///
    /// # Errors
    /// [`ClassicalError::Invalid`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ClassicalError> {
        check("mean", self.mean, self.mean.is_finite(), "finite")?;
        check(
            "std",
            self.std,
            self.std.is_finite() && self.std > 0.0,
            "positive and finite",
        )?;
        check(
            "drift",
            self.drift,
            self.drift.is_finite() && self.drift >= 0.0,
            "finite and >= 0",
        )?;
        check(
            "threshold",
            self.threshold,
            self.threshold > 0.0,
            "> 0 (+inf allowed)",
        )
    }
}

/// Two-sided CUSUM on a standardised scalar.
#[derive(Clone, Debug, PartialEq)]
pub struct Cusum {
    config: CusumSettings,
    hi: f64,
    lo: f64,
    alarms: u64,
    rejected: u64,
}

impl Cusum {
    /// A detector with these settings.
    ///
    /// # Errors
    /// [`ClassicalError::Invalid`] (see [`CusumSettings::validate`]).
    pub fn new(config: CusumSettings) -> Result<Self, ClassicalError> {
        config.validate()?;
        Ok(Cusum {
            config,
            hi: 0.0,
            lo: 0.0,
            alarms: 0,
            rejected: 0,
        })
    }

    /// Feeds one value; true when it raises an alarm (the sums then restart).
    pub fn update(&mut self, x: f64) -> bool {
        if !x.is_finite() {
            self.rejected += 1;
            return false;
        }
        let c = &self.config;
        let z = (x - c.mean) / c.std;
        self.hi = (self.hi + z - c.drift).max(0.0);
        self.lo = (self.lo - z - c.drift).max(0.0);
        if self.hi.max(self.lo) > c.threshold {
            self.hi = 0.0;
            self.lo = 0.0;
            self.alarms += 1;
            true
        } else {
            false
        }
    }

    /// Feeds one value to the upward sum only (a one-sided CUSUM for increases); true on an
    /// alarm.
    pub fn update_upper(&mut self, x: f64) -> bool {
        if !x.is_finite() {
            self.rejected += 1;
            return false;
        }
        let c = &self.config;
        self.hi = (self.hi + (x - c.mean) / c.std - c.drift).max(0.0);
        if self.hi > c.threshold {
            self.hi = 0.0;
            self.alarms += 1;
            true
        } else {
            false
        }
    }

    /// `max(S⁺, S⁻)`.
    pub fn statistic(&self) -> f64 {
        self.hi.max(self.lo)
    }

    /// The upward sum `S⁺` (positive when the value runs high).
    pub fn upper(&self) -> f64 {
        self.hi
    }

    /// Alarms so far.
    pub fn alarms(&self) -> u64 {
        self.alarms
    }

    /// Non-finite values rejected.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The settings.
    pub fn config(&self) -> &CusumSettings {
        &self.config
    }

    /// Restarts the sums (counters stay).
    pub fn reset(&mut self) {
        self.hi = 0.0;
        self.lo = 0.0;
    }
}

/// The largest innovation dimension [`InnovationCusum::new`] accepts (the bank keeps a
/// `dim × dim` Cholesky factor: 512 KiB at the maximum).
pub const MAX_INNOVATION_DIM: usize = 256;

/// A CUSUM bank on a Kalman filter's innovations: one two-sided CUSUM per component of the
/// whitened innovation `L⁻¹ν` (`S = L Lᵀ`, so each component is N(0, 1) when the filter is
/// consistent) and a one-sided CUSUM on the standardised NIS. Any of them alarming is an alarm.
#[derive(Clone, Debug, PartialEq)]
pub struct InnovationCusum {
    components: Vec<Cusum>,
    nis: Cusum,
    white: Vec<f64>,
    /// Cholesky factor of the last covariance, `dim × dim` row-major (kept: no allocation per
    /// update).
    chol: Vec<f64>,
    /// Forward substitution target, swapped into `white` when every component is finite.
    scratch: Vec<f64>,
    rejected: u64,
    alarms: u64,
}

impl InnovationCusum {
    /// A bank for `dim` innovations, drift `drift` and threshold `threshold` (both in σ) on the
    /// components, and `nis_drift`, `nis_threshold` on the NIS.
    ///
    /// # Errors
    /// [`ClassicalError::Invalid`] for `dim = 0`, `dim >` [`MAX_INNOVATION_DIM`] or bad
    /// drifts/thresholds.
    pub fn new(
        dim: usize,
        drift: f64,
        threshold: f64,
        nis_drift: f64,
        nis_threshold: f64,
    ) -> Result<Self, ClassicalError> {
        check(
            "innovation dimension",
            dim as f64,
            (1..=MAX_INNOVATION_DIM).contains(&dim),
            "in 1..=256 (MAX_INNOVATION_DIM)",
        )?;
        let unit = |drift, threshold| {
            Cusum::new(CusumSettings {
                mean: 0.0,
                std: 1.0,
                drift,
                threshold,
            })
        };
        let m = dim as f64;
        Ok(InnovationCusum {
            components: (0..dim)
                .map(|_| unit(drift, threshold))
                .collect::<Result<_, _>>()?,
            nis: Cusum::new(CusumSettings {
                mean: m,
                std: crate::math::sqrt(2.0 * m),
                drift: nis_drift,
                threshold: nis_threshold,
            })?,
            white: vec![0.0; dim],
            chol: vec![0.0; dim * dim],
            scratch: vec![0.0; dim],
            rejected: 0,
            alarms: 0,
        })
    }

    /// Feeds one innovation `nu` with its covariance `s` (row-major `dim × dim`); true on an
    /// alarm. A wrong length, a non-finite value or a covariance that is not positive definite
    /// is a counted rejection (nothing changes).
    pub fn update(&mut self, nu: &[f64], s: &[f64]) -> bool {
        let m = self.components.len();
        // m ≤ MAX_INNOVATION_DIM: m · m cannot overflow
        let whitened = if nu.len() == m && s.len() == m * m {
            self.whiten(nu, s)
        } else {
            None
        };
        let Some(nis) = whitened else {
            self.rejected += 1;
            return false;
        };
        let mut alarm = false;
        for (c, &w) in self.components.iter_mut().zip(&self.white) {
            alarm |= c.update(w);
        }
        // one-sided: a NIS above its mean is the evidence of an inconsistent filter
        alarm |= self.nis.update_upper(nis);
        if alarm {
            self.components.iter_mut().for_each(Cusum::reset);
            self.nis.reset();
            self.alarms += 1;
        }
        alarm
    }

    /// Cholesky of `s` and forward substitution into `self.white`, answering the NIS; `None`
    /// if `s` is not SPD or anything is non-finite (then `self.white` is untouched).
    fn whiten(&mut self, nu: &[f64], s: &[f64]) -> Option<f64> {
        let m = self.components.len();
        if nu.iter().chain(s).any(|v| !v.is_finite()) {
            return None;
        }
        let l = &mut self.chol;
        for i in 0..m {
            for j in 0..=i {
                let mut sum = s[i * m + j];
                for k in 0..j {
                    sum -= l[i * m + k] * l[j * m + k];
                }
                if i == j {
                    // also refuses a NaN or infinite pivot (finite entries can overflow)
                    if !(sum > 0.0 && sum.is_finite()) {
                        return None;
                    }
                    l[i * m + i] = crate::math::sqrt(sum);
                } else {
                    l[i * m + j] = sum / l[j * m + j];
                }
            }
        }
        let w = &mut self.scratch;
        for i in 0..m {
            let mut v = nu[i];
            for k in 0..i {
                v -= l[i * m + k] * w[k];
            }
            w[i] = v / l[i * m + i];
        }
        // non-finite when any component is (or the squares overflow)
        let nis: f64 = w.iter().map(|v| v * v).sum();
        if !nis.is_finite() {
            return None;
        }
        core::mem::swap(&mut self.white, &mut self.scratch);
        Some(nis)
    }

    /// The largest of the component statistics and the NIS's upward sum.
    pub fn statistic(&self) -> f64 {
        self.components
            .iter()
            .map(Cusum::statistic)
            .fold(self.nis.upper(), f64::max)
    }

    /// The whitened innovation of the last accepted update.
    pub fn whitened(&self) -> &[f64] {
        &self.white
    }

    /// Alarms so far.
    pub fn alarms(&self) -> u64 {
        self.alarms
    }

    /// Rejected updates.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

/// Fewest finite maxima [`gumbel_level`] fits a Gumbel law to.
pub const MIN_GUMBEL_MAXIMA: usize = 5;

/// The level a block maximum exceeds with probability `q`, from a Gumbel law fitted to
/// `maxima` by the method of moments (`β = s·√6/π`, `μ = m − γβ`): `μ − β ln(−ln(1 − q))`,
/// and never below the largest maximum seen. `None` with fewer than 5 finite maxima or `q`
/// outside (0, 1).
///
/// This is how the twin's thresholds are calibrated (strongly autocorrelated statistics make
/// per-sample quantiles misstate the alarm rate); [`calibrate_gumbel`] applies it to a
/// classical monitor so that both are calibrated the same way.
pub fn gumbel_level(maxima: &[f64], q: f64) -> Option<f64> {
    let m: Vec<f64> = maxima.iter().copied().filter(|v| v.is_finite()).collect();
    let n = m.len();
    if n < MIN_GUMBEL_MAXIMA || !(q > 0.0 && q < 1.0) {
        return None;
    }
    let mean = m.iter().sum::<f64>() / n as f64;
    let var = m.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
    const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;
    let beta = crate::math::sqrt(var) * crate::math::sqrt(6.0) / core::f64::consts::PI;
    let mu = mean - EULER_GAMMA * beta;
    // −ln(1 − q), without cancellation for small q
    let y = -crate::math::ln(-libm::log1p(-q));
    let top = m.iter().copied().fold(f64::MIN, f64::max);
    Some((mu + beta * y).max(top))
}

/// A threshold for a target false-alarm rate from a detector's statistic on nominal runs
/// (computed without alarms, i.e. with an infinite threshold): the maxima over blocks of
/// `block` samples are fitted with a Gumbel law ([`gumbel_level`]) and the threshold is the
/// level a block maximum exceeds with probability `rate_per_hour · block · dt_s / 3600`.
///
/// # Errors
/// [`ClassicalError::Invalid`] for a zero block, a non-positive rate or step, or an exceedance
/// probability that underflows to 0; [`ClassicalError::Empty`] with fewer than 5 complete
/// blocks.
pub fn calibrate_gumbel(
    runs: &[Vec<f64>],
    block: usize,
    dt_s: f64,
    rate_per_hour: f64,
) -> Result<f64, ClassicalError> {
    check("block", block as f64, block > 0, ">= 1")?;
    check(
        "dt_s",
        dt_s,
        dt_s.is_finite() && dt_s > 0.0,
        "positive and finite",
    )?;
    check(
        "rate_per_hour",
        rate_per_hour,
        rate_per_hour.is_finite() && rate_per_hour > 0.0,
        "positive and finite",
    )?;
    let maxima: Vec<f64> = runs
        .iter()
        .flat_map(|r| {
            r.chunks_exact(block).map(|c| {
                c.iter()
                    .copied()
                    .filter(|v| v.is_finite())
                    .fold(f64::MIN, f64::max)
            })
        })
        .collect();
    let q = (rate_per_hour * block as f64 * dt_s / 3600.0).min(0.5);
    check(
        "rate_per_hour * block * dt_s / 3600",
        q,
        q > 0.0,
        "> 0 (the product underflows)",
    )?;
    gumbel_level(&maxima, q).ok_or(ClassicalError::Empty {
        what: "calibration blocks (need 5)",
    })
}

/// The smallest threshold in `[lo, hi]` (to a relative `1e-3`) for which `alarms(h)` — the
/// number of alarms a detector with threshold `h` raises on the nominal data — is at most
/// `max_alarms`. `alarms` must not increase with `h` (true for a CUSUM with restart).
/// [`calibrate_threshold_to`] with `rel_tol = 1e-3`.
///
/// # Errors
/// [`ClassicalError::Invalid`] unless `0 < lo < hi` are finite; if even `hi` gives too many
/// alarms, `hi` is returned.
pub fn calibrate_threshold(
    alarms: impl FnMut(f64) -> u64,
    max_alarms: u64,
    lo: f64,
    hi: f64,
) -> Result<f64, ClassicalError> {
    calibrate_threshold_to(alarms, max_alarms, lo, hi, 1e-3)
}

/// [`calibrate_threshold`] to a relative tolerance `rel_tol` (bisection while
/// `b − a > rel_tol·b`). With `rel_tol = 0` the bisection runs until the bracket is two
/// adjacent floats and returns the smallest float threshold that keeps the alarms within
/// `max_alarms` — a value that does not depend on the bracket.
///
/// # Errors
/// As [`calibrate_threshold`], and [`ClassicalError::Invalid`] unless `rel_tol` is finite and
/// `≥ 0`.
pub fn calibrate_threshold_to(
    mut alarms: impl FnMut(f64) -> u64,
    max_alarms: u64,
    lo: f64,
    hi: f64,
    rel_tol: f64,
) -> Result<f64, ClassicalError> {
    check(
        "lower threshold",
        lo,
        lo.is_finite() && lo > 0.0,
        "positive and finite",
    )?;
    check(
        "upper threshold",
        hi,
        hi.is_finite() && hi > lo,
        "finite and above the lower",
    )?;
    check(
        "relative tolerance",
        rel_tol,
        rel_tol.is_finite() && rel_tol >= 0.0,
        "finite and >= 0",
    )?;
    if alarms(lo) <= max_alarms {
        return Ok(lo);
    }
    if alarms(hi) > max_alarms {
        return Ok(hi);
    }
    let (mut a, mut b) = (lo, hi);
    while b - a > rel_tol * b {
        // not 0.5·(a + b): the sum overflows for bounds near f64::MAX
        let mid = a + 0.5 * (b - a);
        if mid <= a || mid >= b {
            break; // adjacent floats: nothing left between them
        }
        if alarms(mid) <= max_alarms {
            b = mid;
        } else {
            a = mid;
        }
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CUSUM on unit-variance, zero-mean values with drift 0.5 and threshold `h`.
    fn standard(h: f64) -> Cusum {
        Cusum::new(CusumSettings {
            mean: 0.0,
            std: 1.0,
            drift: 0.5,
            threshold: h,
        })
        .unwrap()
    }

    fn gauss(n: usize, seed: u64) -> Vec<f64> {
        // Box–Muller on a splitmix stream: enough for in-control tests
        let mut stream = crate::rng::Draws::new(0.0, seed);
        let mut next = || stream.uniform();
        (0..n)
            .map(|_| {
                let (u, v) = (next().max(1e-300), next());
                crate::math::sqrt(-2.0 * libm::log(u)) * libm::cos(core::f64::consts::TAU * v)
            })
            .collect()
    }

    #[test]
    fn fit_and_validation() {
        let c = CusumSettings::fit(&[1.0, 3.0, f64::NAN], 0.5).unwrap();
        assert_eq!((c.mean, c.std), (2.0, 2f64.sqrt()));
        assert!(CusumSettings::fit(&[f64::NAN], 0.5).is_err());
        assert!(CusumSettings::fit(&[1.0, 1.0], 0.5).is_err());
        let e = Cusum::new(CusumSettings {
            mean: 0.0,
            std: -1.0,
            drift: 0.5,
            threshold: 4.0,
        })
        .unwrap_err();
        assert!(e.to_string().contains("std = -1"), "{e}");
        assert!(InnovationCusum::new(0, 0.5, 5.0, 0.5, 5.0).is_err());
    }

    #[test]
    fn in_control_run_length_is_long_and_shifts_are_found() {
        let x = gauss(200_000, 3);
        let mut c = standard(5.0);
        let alarms = x.iter().filter(|&&v| c.update(v)).count();
        // two-sided ARL₀ at k = 0.5, h = 5 is about 465 samples
        let arl = x.len() as f64 / alarms as f64;
        assert!((300.0..700.0).contains(&arl), "ARL0 {arl}");
        // a one-σ shift is found in about 10 samples
        let mut delays = Vec::new();
        for seed in 0..200 {
            let mut c = standard(5.0);
            let d = gauss(200, 100 + seed)
                .iter()
                .position(|v| c.update(v + 1.0))
                .unwrap();
            delays.push(d as f64);
        }
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((7.0..14.0).contains(&mean), "ARL1 {mean}");
    }

    #[test]
    fn calibration_meets_the_rate_on_its_data() {
        let x = gauss(50_000, 9);
        let count = |h: f64| {
            let mut c = standard(h);
            x.iter().filter(|&&v| c.update(v)).count() as u64
        };
        let h = calibrate_threshold(count, 2, 0.5, 50.0).unwrap();
        assert!(count(h) <= 2 && count(h * 0.97) > 2, "h {h}");
        assert!(calibrate_threshold(count, 2, 5.0, 1.0).is_err());
    }

    #[test]
    fn gumbel_calibration_meets_the_rate_out_of_sample() {
        // CUSUM statistics of iid noise: calibrate on 40 runs, count alarms on 40 others
        let path = |seed| {
            let mut c = standard(f64::INFINITY);
            gauss(20_000, seed)
                .into_iter()
                .map(|v| {
                    c.update(v);
                    c.statistic()
                })
                .collect::<Vec<f64>>()
        };
        let runs: Vec<Vec<f64>> = (0..40).map(path).collect();
        // dt = 1 s: 40 runs of 20 000 s; one alarm per hour
        let h = calibrate_gumbel(&runs, 500, 1.0, 1.0).unwrap();
        let mut alarms = 0;
        for seed in 100..140 {
            let mut c = standard(h);
            alarms += gauss(20_000, seed).iter().filter(|&&v| c.update(v)).count();
        }
        let per_hour = alarms as f64 / (40.0 * 20_000.0 / 3600.0);
        assert!(per_hour < 3.0, "h {h}: {per_hour} alarms per hour");
        assert!(h > 5.0 && h < 20.0, "h {h}");
        assert!(calibrate_gumbel(&runs, 0, 1.0, 1.0).is_err());
        assert!(calibrate_gumbel(&[vec![0.0; 10]], 5, 1.0, 1.0).is_err());
        assert!(gumbel_level(&[1.0, 2.0], 0.1).is_none());
    }

    #[test]
    fn innovation_bank_whitens_and_rejects() {
        let mut b = InnovationCusum::new(2, 0.5, 5.0, 0.5, 8.0).unwrap();
        // S = [[4, 2], [2, 2]]: L = [[2, 0], [1, 1]]
        assert!(!b.update(&[2.0, 2.0], &[4.0, 2.0, 2.0, 2.0]));
        assert_eq!(b.whitened(), &[1.0, 1.0]);
        assert!(!b.update(&[1.0, f64::NAN], &[4.0, 2.0, 2.0, 2.0]));
        assert!(!b.update(&[1.0, 1.0], &[1.0, 2.0, 2.0, 1.0])); // not positive definite
        assert!(!b.update(&[1.0], &[1.0]));
        assert_eq!(b.rejected(), 3);
        // consistent innovations: rare alarms; a bias in one component: found fast
        let z = gauss(20_000, 5);
        let mut b = InnovationCusum::new(2, 0.5, 6.0, 0.5, 10.0).unwrap();
        let alarms = z
            .chunks(2)
            .filter(|w| b.update(w, &[1.0, 0.0, 0.0, 1.0]))
            .count();
        assert!(alarms < 20, "{alarms} alarms in 10 000 consistent updates");
        let d = z
            .chunks(2)
            .position(|w| b.update(&[w[0] + 1.5, w[1]], &[1.0, 0.0, 0.0, 1.0]))
            .unwrap();
        assert!(d < 15, "{d}");
    }
}

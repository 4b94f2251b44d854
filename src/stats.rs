//! Order statistics (the crate's one quantile convention), intervals and verdicts.
//!
//! Quantiles interpolate linearly between order statistics (NumPy's default, Hyndman–Fan
//! type 7): with `n` sorted values, the `q`-quantile sits at position `q·(n − 1)`. The bin
//! edges of [`NonUniform::from_quantiles`](crate::discretize::NonUniform::from_quantiles),
//! the report's [`percentile`](crate::report::percentile) and the run statistics of
//! `runner::stats` all use it.
//!
//! Intervals for comparing monitors honestly: [`wilson`] for a proportion (a detection rate,
//! a diagnosis accuracy), [`poisson_rate`] for events per hour (false alarms), and a seeded
//! [`Bootstrap`] (percentile intervals, resampling run indices so that paired statistics stay
//! paired) for medians and ratios. A [`Verdict`] reads a goal from an interval: met when the
//! whole interval satisfies it, not met when none of it does, not distinguishable otherwise.
//! Builds without the standard library.

use alloc::vec::Vec;

/// The value at fractional position `pos` of a sorted, non-empty sample: `v[j] + f·(v[j+1] −
/// v[j])` with `j = ⌊pos⌋`, `f = pos − j`, never outside `[v[j], v[j+1]]` (when the gap
/// overflows, `v[j]·(1 − f) + v[j+1]·f`). `pos` is clamped into `[0, n − 1]`; NaN reads as 0.
pub(crate) fn interpolate_sorted(sorted: &[f64], pos: f64) -> f64 {
    let n = sorted.len();
    let last = n.saturating_sub(1);
    // the cast saturates (NaN → 0), the min keeps j in range
    let j = (pos.max(0.0) as usize).min(last);
    let (Some(&a), Some(&b)) = (sorted.get(j), sorted.get(j + 1)) else {
        return sorted.get(j).copied().unwrap_or(f64::NAN);
    };
    let frac = (pos - j as f64).clamp(0.0, 1.0);
    let gap = b - a;
    let x = if gap.is_finite() {
        a + frac * gap
    } else if frac == 0.0 || a == b {
        // an infinite order statistic: no interpolation (∞·0 would be NaN)
        a
    } else {
        // the gap overflows (values near ±f64::MAX, or an infinite one): interpolate without it
        a * (1.0 - frac) + b * frac
    };
    // never outside the two order statistics (comparisons, not `clamp`: no panic on NaN or
    // on an unsorted pair; NaN only between −∞ and +∞)
    if x < a {
        a
    } else if x > b {
        b
    } else {
        x
    }
}

/// The `q`-quantile (`q ∈ [0, 1]`) of a sorted sample, interpolating linearly between order
/// statistics (position `q·(n − 1)`). `None` when the sample is empty or `q` is NaN or outside
/// `[0, 1]`.
///
/// ```
/// use infotwin::stats::quantile_sorted;
/// assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.5));
/// assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.0), Some(1.0));
/// assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 1.0), Some(4.0));
/// assert_eq!(quantile_sorted(&[], 0.5), None);
/// assert_eq!(quantile_sorted(&[1.0], f64::NAN), None);
/// assert_eq!(quantile_sorted(&[1.0], 1.5), None);
/// ```
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    Some(interpolate_sorted(sorted, q * (sorted.len() - 1) as f64))
}

/// A two-sided interval `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Interval {
    /// `(1 − w)·self + w·other`, end by end: an interval between two operating points.
    pub fn lerp(self, other: Interval, w: f64) -> Interval {
        Interval {
            lo: self.lo + w * (other.lo - self.lo),
            hi: self.hi + w * (other.hi - self.hi),
        }
    }
}

/// The standard normal quantile `Φ⁻¹(p)` for `p ∈ (0, 1)` (Acklam's rational approximation,
/// relative error below 1.2·10⁻⁹); `None` outside `(0, 1)` or for NaN.
///
/// ```
/// use infotwin::stats::normal_quantile;
/// assert!((normal_quantile(0.975).unwrap() - 1.959_964).abs() < 1e-6);
/// assert_eq!(normal_quantile(0.5), Some(0.0));
/// assert_eq!(normal_quantile(1.0), None);
/// ```
pub fn normal_quantile(p: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0) {
        return None;
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        let q = crate::math::sqrt(-2.0 * crate::math::ln(q));
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const P_LOW: f64 = 0.024_25;
    if p == 0.5 {
        return Some(0.0);
    }
    Some(if p < P_LOW {
        tail(p)
    } else if p > 1.0 - P_LOW {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    })
}

/// `z` of a two-sided interval at `level` (0.95 → 1.96); `None` unless `0 < level < 1`.
fn z_of(level: f64) -> Option<f64> {
    if level > 0.0 && level < 1.0 {
        normal_quantile(0.5 + level / 2.0)
    } else {
        None
    }
}

/// The Wilson score interval of a proportion: `successes` of `n` trials, two-sided at `level`
/// (e.g. 0.95). Non-integer counts are accepted (a proportion interpolated between two
/// operating points). `None` for `n ≤ 0`, a count outside `[0, n]`, a non-finite input or a
/// level outside `(0, 1)`. Unlike the normal approximation it stays inside `[0, 1]` and is
/// not empty at 0 or `n` successes.
///
/// ```
/// use infotwin::stats::wilson;
/// let i = wilson(50.0, 50.0, 0.95).unwrap();
/// assert!((i.hi - 1.0).abs() < 1e-12 && (i.lo - 0.9287).abs() < 1e-4); // n / (n + z²)
/// let i = wilson(0.0, 10.0, 0.95).unwrap();
/// assert!(i.lo.abs() < 1e-12 && (i.hi - 0.2775).abs() < 1e-4); // z² / (n + z²)
/// assert!(wilson(3.0, 2.0, 0.95).is_none());
/// ```
pub fn wilson(successes: f64, n: f64, level: f64) -> Option<Interval> {
    let z = z_of(level)?;
    if !(n.is_finite() && n > 0.0 && successes >= 0.0 && successes <= n) {
        return None;
    }
    let p = successes / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = z * crate::math::sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom;
    Some(Interval {
        lo: (centre - half).max(0.0),
        hi: (centre + half).min(1.0),
    })
}

/// The score interval of a Poisson rate: `count` events in `exposure` (e.g. hours), two-sided
/// at `level`: `(x + z²/2 ± z·√(x + z²/4)) / T`. `None` for a non-positive exposure, a
/// negative count, a non-finite input or a level outside `(0, 1)`.
///
/// ```
/// use infotwin::stats::poisson_rate;
/// // 50 false alarms in 50 h: about 0.76–1.32 per hour
/// let i = poisson_rate(50.0, 50.0, 0.95).unwrap();
/// assert!((i.lo - 0.758).abs() < 1e-3 && (i.hi - 1.319).abs() < 1e-3);
/// assert!(poisson_rate(0.0, 10.0, 0.95).unwrap().lo == 0.0);
/// ```
pub fn poisson_rate(count: f64, exposure: f64, level: f64) -> Option<Interval> {
    let z = z_of(level)?;
    if !(exposure.is_finite() && exposure > 0.0 && count.is_finite() && count >= 0.0) {
        return None;
    }
    let z2 = z * z;
    let half = z * crate::math::sqrt(count + z2 / 4.0);
    Some(Interval {
        lo: ((count + z2 / 2.0 - half) / exposure).max(0.0),
        hi: (count + z2 / 2.0 + half) / exposure,
    })
}

/// A seeded percentile bootstrap over `n` items (runs): each resample draws `n` indices with
/// replacement, the statistic is computed on them, and the interval is the `(1 − level)/2`
/// and `(1 + level)/2` quantiles of the resampled statistics. The statistic sees indices,
/// not values, so that a paired comparison (two detectors on the same runs) resamples runs
/// jointly. Same seed, same interval.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Bootstrap {
    /// Resamples drawn.
    pub resamples: usize,
    /// Two-sided level, in `(0, 1)`.
    pub level: f64,
    /// Seed of the index draws.
    pub seed: u64,
}

impl Default for Bootstrap {
    /// 2 000 resamples at 95 %, seed 0.
    fn default() -> Self {
        Bootstrap {
            resamples: 2000,
            level: 0.95,
            seed: 0,
        }
    }
}

impl Bootstrap {
    /// The percentile interval of `stat` over `n` items. Resamples where `stat` gives `None`
    /// or NaN are dropped; `None` when `n = 0`, the level is outside `(0, 1)`, or fewer than
    /// half of the resamples give a value.
    ///
    /// ```
    /// use infotwin::stats::{quantile_sorted, Bootstrap};
    /// let delays = [1.0, 2.0, 2.5, 3.0, 3.5, 4.0, 9.0];
    /// let median = |idx: &[usize]| {
    ///     let mut v: Vec<f64> = idx.iter().map(|&i| delays[i]).collect();
    ///     v.sort_by(f64::total_cmp);
    ///     quantile_sorted(&v, 0.5)
    /// };
    /// let b = Bootstrap { resamples: 500, level: 0.9, seed: 7 };
    /// let i = b.interval(delays.len(), median).unwrap();
    /// assert!(i.lo <= 3.0 && 3.0 <= i.hi);
    /// assert_eq!(b.interval(delays.len(), median), Some(i)); // seeded
    /// ```
    pub fn interval(
        &self,
        n: usize,
        mut stat: impl FnMut(&[usize]) -> Option<f64>,
    ) -> Option<Interval> {
        if n == 0 || !(self.level > 0.0 && self.level < 1.0) {
            return None;
        }
        let mut draws = crate::rng::Draws::new(0.0, self.seed);
        let mut idx = alloc::vec![0usize; n];
        let mut values = Vec::with_capacity(self.resamples);
        for _ in 0..self.resamples {
            for slot in idx.iter_mut() {
                // `uniform < 1`, so the index is below n
                *slot = ((draws.uniform() * n as f64) as usize).min(n - 1);
            }
            if let Some(v) = stat(&idx).filter(|v| !v.is_nan()) {
                values.push(v);
            }
        }
        if values.is_empty() || 2 * values.len() < self.resamples {
            return None;
        }
        values.sort_unstable_by(f64::total_cmp);
        let a = (1.0 - self.level) / 2.0;
        Some(Interval {
            lo: quantile_sorted(&values, a)?,
            hi: quantile_sorted(&values, 1.0 - a)?,
        })
    }
}

/// A goal read from an interval.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Verdict {
    /// The whole interval satisfies the goal.
    Met,
    /// No part of the interval satisfies it.
    NotMet,
    /// The interval straddles the goal's bound, or nothing was measured.
    NotDistinguishable,
}

impl Verdict {
    /// `"met"`, `"not met"`, `"not distinguishable"`.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Met => "met",
            Verdict::NotMet => "not met",
            Verdict::NotDistinguishable => "not distinguishable",
        }
    }

    /// The goal "value ≥ `bound`": met when `lo ≥ bound`, not met when `hi < bound`, not
    /// distinguishable otherwise or without an interval (or with a NaN in it).
    ///
    /// ```
    /// use infotwin::stats::{Interval, Verdict};
    /// let i = |lo, hi| Some(Interval { lo, hi });
    /// assert_eq!(Verdict::at_least(i(0.96, 1.0), 0.95), Verdict::Met);
    /// assert_eq!(Verdict::at_least(i(0.80, 0.94), 0.95), Verdict::NotMet);
    /// assert_eq!(Verdict::at_least(i(0.90, 0.99), 0.95), Verdict::NotDistinguishable);
    /// assert_eq!(Verdict::at_least(None, 0.95), Verdict::NotDistinguishable);
    /// ```
    pub fn at_least(ci: Option<Interval>, bound: f64) -> Verdict {
        match ci {
            Some(i) if i.lo >= bound => Verdict::Met,
            Some(i) if i.hi < bound => Verdict::NotMet,
            _ => Verdict::NotDistinguishable,
        }
    }

    /// The goal "value ≤ `bound`": met when `hi ≤ bound`, not met when `lo > bound`.
    pub fn at_most(ci: Option<Interval>, bound: f64) -> Verdict {
        match ci {
            Some(i) if i.hi <= bound => Verdict::Met,
            Some(i) if i.lo > bound => Verdict::NotMet,
            _ => Verdict::NotDistinguishable,
        }
    }

    /// The goal "value < `bound`" (strictly): met when `hi < bound`, not met when
    /// `lo ≥ bound` (an interval that is exactly the bound is not met).
    pub fn below(ci: Option<Interval>, bound: f64) -> Verdict {
        match ci {
            Some(i) if i.hi < bound => Verdict::Met,
            Some(i) if i.lo >= bound => Verdict::NotMet,
            _ => Verdict::NotDistinguishable,
        }
    }

    /// Every one of `verdicts` (a goal "on every fault"): not met when any is not met, met
    /// when all are met, not distinguishable otherwise — and for no verdict at all (a goal
    /// over nothing is not met vacuously, nor met).
    ///
    /// ```
    /// use infotwin::stats::Verdict::*;
    /// use infotwin::stats::Verdict;
    /// assert_eq!(Verdict::all([Met, Met]), Met);
    /// assert_eq!(Verdict::all([Met, NotDistinguishable, NotMet]), NotMet);
    /// assert_eq!(Verdict::all([Met, NotDistinguishable]), NotDistinguishable);
    /// assert_eq!(Verdict::all([]), NotDistinguishable);
    /// ```
    pub fn all(verdicts: impl IntoIterator<Item = Verdict>) -> Verdict {
        let mut any = false;
        let mut all_met = true;
        for v in verdicts {
            any = true;
            match v {
                Verdict::NotMet => return Verdict::NotMet,
                Verdict::NotDistinguishable => all_met = false,
                Verdict::Met => {}
            }
        }
        if any && all_met {
            Verdict::Met
        } else {
            Verdict::NotDistinguishable
        }
    }

    /// At least `k` of `verdicts` (a goal "on at least k faults"): met when `k` or more are
    /// met, not met when fewer than `k` are even possibly met (met or not distinguishable),
    /// not distinguishable otherwise. `k = 0` is met.
    ///
    /// ```
    /// use infotwin::stats::Verdict::*;
    /// use infotwin::stats::Verdict;
    /// assert_eq!(Verdict::at_least_of(2, [Met, NotMet, Met]), Met);
    /// assert_eq!(Verdict::at_least_of(2, [Met, NotMet, NotDistinguishable]), NotDistinguishable);
    /// assert_eq!(Verdict::at_least_of(2, [Met, NotMet, NotMet]), NotMet);
    /// assert_eq!(Verdict::at_least_of(1, []), NotMet);
    /// ```
    pub fn at_least_of(k: usize, verdicts: impl IntoIterator<Item = Verdict>) -> Verdict {
        let (mut met, mut possible) = (0, 0);
        for v in verdicts {
            met += usize::from(v == Verdict::Met);
            possible += usize::from(v != Verdict::NotMet);
        }
        if met >= k {
            Verdict::Met
        } else if possible < k {
            Verdict::NotMet
        } else {
            Verdict::NotDistinguishable
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Wilson against the closed form computed by hand for 40 of 50 at 95 %:
    /// p = 0.8, z = 1.959964: centre 0.778596, half 0.108966.
    #[test]
    fn wilson_matches_the_closed_form_and_refuses_bad_input() {
        let i = wilson(40.0, 50.0, 0.95).unwrap();
        assert!((i.lo - 0.66963).abs() < 1e-4, "{i:?}");
        assert!((i.hi - 0.88756).abs() < 1e-4, "{i:?}");
        for (s, n, l) in [
            (-1.0, 5.0, 0.95),
            (6.0, 5.0, 0.95),
            (1.0, 0.0, 0.95),
            (f64::NAN, 5.0, 0.95),
            (1.0, f64::INFINITY, 0.95),
            (1.0, 5.0, 1.0),
            (1.0, 5.0, f64::NAN),
        ] {
            assert_eq!(wilson(s, n, l), None, "{s} {n} {l}");
        }
        // wider at a higher level, narrower with more trials
        let w = |i: Interval| i.hi - i.lo;
        assert!(w(wilson(40.0, 50.0, 0.99).unwrap()) > w(i));
        assert!(w(wilson(400.0, 500.0, 0.95).unwrap()) < w(i));
    }

    /// The normal quantile against known values of Φ⁻¹.
    #[test]
    fn normal_quantile_matches_tables() {
        for (p, z) in [
            (0.975, 1.959_963_985),
            (0.995, 2.575_829_304),
            (0.01, -2.326_347_874),
            (0.001, -3.090_232_306),
            (0.8, 0.841_621_234),
        ] {
            assert!((normal_quantile(p).unwrap() - z).abs() < 1e-7, "{p}");
        }
        assert_eq!(normal_quantile(0.0), None);
        assert_eq!(normal_quantile(f64::NAN), None);
    }

    /// The Poisson score interval covers the observed rate and refuses bad exposures.
    #[test]
    fn poisson_interval_covers_the_rate() {
        let i = poisson_rate(4.0, 3.3, 0.95).unwrap();
        assert!(i.lo < 4.0 / 3.3 && 4.0 / 3.3 < i.hi);
        assert!(poisson_rate(1.0, 0.0, 0.95).is_none());
        assert!(poisson_rate(-1.0, 1.0, 0.95).is_none());
        assert!(poisson_rate(1.0, f64::NAN, 0.95).is_none());
    }

    /// A constant statistic gives a point interval; the bootstrap of a mean covers the sample
    /// mean and is seeded; no items, a bad level or a statistic that is mostly undefined give
    /// none.
    #[test]
    fn bootstrap_is_seeded_and_covers_the_estimate() {
        let b = Bootstrap {
            resamples: 400,
            level: 0.95,
            seed: 3,
        };
        assert_eq!(
            b.interval(10, |_| Some(2.0)),
            Some(Interval { lo: 2.0, hi: 2.0 })
        );
        let x: Vec<f64> = (0..30).map(|i| f64::from(i % 7)).collect();
        let mean = |idx: &[usize]| Some(idx.iter().map(|&i| x[i]).sum::<f64>() / idx.len() as f64);
        let m = x.iter().sum::<f64>() / x.len() as f64;
        let i = b.interval(x.len(), mean).unwrap();
        assert!(i.lo < m && m < i.hi && i.hi - i.lo < 2.0, "{i:?}");
        assert_eq!(b.interval(x.len(), mean), Some(i));
        let other = Bootstrap { seed: 4, ..b };
        assert_ne!(other.interval(x.len(), mean), Some(i));
        assert_eq!(b.interval(0, mean), None);
        assert_eq!(Bootstrap { level: 1.0, ..b }.interval(5, mean), None);
        let mut k = 0;
        let mostly_none = |_: &[usize]| {
            k += 1;
            (k % 3 == 0).then_some(1.0)
        };
        assert_eq!(b.interval(5, mostly_none), None);
    }

    /// The three readings of a goal at its bound, and without an interval.
    #[test]
    fn verdicts_read_the_interval() {
        let i = |lo, hi| Some(Interval { lo, hi });
        assert_eq!(Verdict::at_most(i(0.5, 1.5), 1.5), Verdict::Met);
        assert_eq!(Verdict::at_most(i(1.6, 2.0), 1.5), Verdict::NotMet);
        assert_eq!(
            Verdict::at_most(i(1.0, 2.0), 1.5),
            Verdict::NotDistinguishable
        );
        assert_eq!(Verdict::at_most(None, 1.5), Verdict::NotDistinguishable);
        // an interval exactly at the bound of a strict goal is not met: equal is not earlier
        assert_eq!(Verdict::below(i(0.0, 0.0), 0.0), Verdict::NotMet);
        assert_eq!(Verdict::below(i(-2.0, -0.1), 0.0), Verdict::Met);
        assert_eq!(
            Verdict::below(i(-2.0, 0.1), 0.0),
            Verdict::NotDistinguishable
        );
        // a NaN end decides nothing
        assert_eq!(
            Verdict::at_least(i(f64::NAN, 1.0), 0.95),
            Verdict::NotDistinguishable
        );
        assert_eq!(Verdict::Met.name(), "met");
        assert_eq!(Verdict::NotDistinguishable.name(), "not distinguishable");
    }
}

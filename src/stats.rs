//! Order statistics: the crate's one quantile convention.
//!
//! Quantiles interpolate linearly between order statistics (NumPy's default, Hyndman–Fan
//! type 7): with `n` sorted values, the `q`-quantile sits at position `q·(n − 1)`. The bin
//! edges of [`NonUniform::from_quantiles`](crate::discretize::NonUniform::from_quantiles),
//! the report's [`percentile`](crate::report::percentile) and the run statistics of
//! `runner::stats` all use it. Builds without the standard library.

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

//! Summary statistics for run reports.

/// Median and 99th percentile of a sample (nearest-rank), or `None` when empty.
///
/// The sample is sorted in place; NaN values sort last (`f64::total_cmp`).
///
/// ```
/// use infotwin::runner::stats::median_p99;
/// let mut t: Vec<f64> = (1..=100).map(f64::from).collect();
/// assert_eq!(median_p99(&mut t), Some((50.0, 99.0)));
/// ```
pub fn median_p99(sample: &mut [f64]) -> Option<(f64, f64)> {
    if sample.is_empty() {
        return None;
    }
    sample.sort_unstable_by(f64::total_cmp);
    Some((
        quantile_sorted(sample, 0.5)?,
        quantile_sorted(sample, 0.99)?,
    ))
}

/// Nearest-rank quantile `q ∈ [0, 1]` of a sorted sample: the value of rank `⌈q·n⌉` (rank 1
/// for `q = 0`). `None` when the sample is empty or `q` is NaN or outside `[0, 1]`.
///
/// ```
/// use infotwin::runner::stats::quantile_sorted;
/// assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.0));
/// assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.0), Some(1.0));
/// assert_eq!(quantile_sorted(&[], 0.5), None);
/// assert_eq!(quantile_sorted(&[1.0], f64::NAN), None);
/// assert_eq!(quantile_sorted(&[1.0], 1.5), None);
/// ```
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 || !(0.0..=1.0).contains(&q) {
        return None;
    }
    // q·n ∈ [0, n], so the rank is in [1, n] (the cast saturates, the max lifts q = 0)
    let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
    sorted.get(rank - 1).copied()
}

/// Root mean square, or `None` when empty.
pub fn rms(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v * v;
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

//! Summary statistics for run reports.

/// Median and 99th percentile of a sample (linear between order statistics:
/// [`quantile_sorted`]), or `None` when empty.
///
/// The sample is sorted in place; NaN values sort last (`f64::total_cmp`).
///
/// ```
/// use infotwin::runner::stats::median_p99;
/// let mut t: Vec<f64> = (1..=100).map(f64::from).collect();
/// let (median, p99) = median_p99(&mut t).unwrap();
/// assert_eq!(median, 50.5);
/// assert!((p99 - 99.01).abs() < 1e-9);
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

pub use crate::stats::quantile_sorted;

/// Root mean square, or `None` when empty.
pub fn rms(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v * v;
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

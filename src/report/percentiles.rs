use serde::{Deserialize, Serialize};

/// Median and 99th percentile of a sample (e.g. a timing in µs); `null` in JSON when there
/// were no samples.
///
/// Percentiles interpolate linearly between order statistics (NumPy's default, the crate's
/// one convention: [`stats::quantile_sorted`](crate::stats::quantile_sorted)).
///
/// # Example
///
/// ```
/// use infotwin::report::Percentiles;
///
/// let p = Percentiles::from_samples(&[4.0, 1.0, 3.0, 2.0, f64::NAN]);
/// assert_eq!(p.median, Some(2.5));
/// assert_eq!(Percentiles::from_samples(&[]), Percentiles { median: None, p99: None });
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub median: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
}

impl Percentiles {
    /// From samples; NaNs are ignored, both `None` if no sample is left.
    pub fn from_samples(samples: &[f64]) -> Self {
        Self {
            median: median(samples),
            p99: percentile(samples, 99.0),
        }
    }
}

/// Median (`None` for no samples; NaNs are ignored).
pub fn median(samples: &[f64]) -> Option<f64> {
    percentile(samples, 50.0)
}

/// The `p`-th percentile (`p` in `[0, 100]`, clamped), interpolating linearly between order
/// statistics (NumPy's default): with the `n` non-NaN samples sorted, position
/// `p / 100 · (n − 1)`. `None` for no samples or a NaN `p`. NaNs are ignored.
///
/// ```
/// use infotwin::report::percentile;
///
/// let v: Vec<f64> = (0..=10).map(f64::from).collect();
/// assert_eq!(percentile(&v, 25.0), Some(2.5));
/// assert_eq!(percentile(&[], 50.0), None);
/// ```
pub fn percentile(samples: &[f64], p: f64) -> Option<f64> {
    if p.is_nan() {
        return None;
    }
    let mut v: Vec<f64> = samples.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    crate::stats::quantile_sorted(&v, (p / 100.0).clamp(0.0, 1.0))
}

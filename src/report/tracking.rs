use serde::Serialize;

use super::ReportError;

/// Times within this much before the fault time count as "after the fault" (times built as
/// `k · dt` carry rounding errors).
const FAULT_TIME_TOLERANCE_S: f64 = 1e-9;

/// RMS, RMS from the fault on, and maximum of a tracking error.
///
/// The error is a magnitude (`|y − r|` or a norm), so `max` starts from 0: it is 0 for no
/// samples. NaN errors propagate into the RMS values and are skipped by `max`.
///
/// # Example
///
/// ```
/// use infotwin::report::TrackingStats;
///
/// let t = [0.0, 1.0, 2.0, 3.0];
/// let e = [0.0, 0.0, 3.0, 4.0];
/// let s = TrackingStats::from_series(&e, &t, Some(2.0))?;
/// assert_eq!(s.rmse, 2.5);
/// assert_eq!(s.rmse_after_fault, Some(12.5_f64.sqrt()));
/// assert_eq!(s.max, 4.0);
/// # Ok::<(), infotwin::report::ReportError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TrackingStats {
    /// RMS over all samples (NaN for none).
    pub rmse: f64,
    /// RMS over the samples at `t ≥ fault time − 1e-9 s` (`None` without a fault time or
    /// without samples from it on).
    pub rmse_after_fault: Option<f64>,
    /// Largest error (0 for none).
    pub max: f64,
}

impl TrackingStats {
    /// From a tracking error and its sample times (same length, or
    /// [`ReportError::LengthMismatch`]).
    pub fn from_series(
        errors: &[f64],
        times_s: &[f64],
        fault_time_s: Option<f64>,
    ) -> Result<Self, ReportError> {
        if errors.len() != times_s.len() {
            return Err(ReportError::LengthMismatch {
                what: "tracking error".to_string(),
                expected: times_s.len(),
                found: errors.len(),
            });
        }
        Ok(Self::from_pairs(
            times_s.iter().copied().zip(errors.iter().copied()),
            fault_time_s,
        ))
    }

    /// From `(time_s, error)` pairs.
    pub fn from_pairs(
        samples: impl IntoIterator<Item = (f64, f64)>,
        fault_time_s: Option<f64>,
    ) -> Self {
        let (mut sum, mut n) = (0.0, 0usize);
        let (mut sum_after, mut n_after) = (0.0, 0usize);
        let mut max = 0.0_f64;
        for (t, e) in samples {
            sum += e * e;
            n += 1;
            if fault_time_s.is_some_and(|tf| t >= tf - FAULT_TIME_TOLERANCE_S) {
                sum_after += e * e;
                n_after += 1;
            }
            max = max.max(e);
        }
        let rms = |s: f64, n: usize| (n > 0).then(|| (s / n as f64).sqrt());
        Self {
            rmse: rms(sum, n).unwrap_or(f64::NAN),
            rmse_after_fault: rms(sum_after, n_after),
            max,
        }
    }
}

//! Fitting a twin to a controller from recorded closed loops: bin edges, the fleet baseline,
//! thresholds calibrated to a false-alarm rate and verified on held-out recordings.
//!
//! ```text
//! Recording (nominal runs, by role) ─ fit(FitSpec, FitData) ─▶ FittedTwin ─ Twin::from_fitted ─▶ Twin
//!   edges        → quantile bin edges per feature
//!   learning     → the fleet baseline (frozen distribution, metric statistics)
//!   calibration  → a Gumbel threshold per statistic for far_per_hour (≥ 5 blocks of 3 windows)
//!   verification → every threshold × the smallest factor c ≥ 1 at which these held-out runs
//!                  raise at most floor(far_per_hour × hours) merged alarms
//! ```
//!
//! **How much nominal data.** Calibration needs [`MIN_CALIBRATION_BLOCKS`] complete blocks of
//! `block_windows` windows ([`FitSpec::need`]); verification needs
//! [`nominal_hours_needed`]`(rate) = 3 / rate` hours (the rule of three: no alarm in that time
//! bounds the rate below `rate` at 95 %) — 3 h at one false alarm per hour. The fit refuses
//! less with an error naming the runs and hours needed, unless the spec lowers
//! `min_verification_hours` or skips verification (both recorded in the file).
//!
//! With feature `report`, a [`FittedTwin`] is saved and loaded as one versioned JSON file, and
//! [`load_or_fit`] reuses it while it matches the spec.

mod error_cusum;
#[cfg(feature = "report")]
mod file;
mod fitted;
mod pipeline;
mod recording;
mod spec;

pub use error_cusum::{
    fit_error_cusum, ErrorCusumAlarm, ErrorCusumCalibration, ErrorCusumRun, ErrorCusumSignal,
    FittedErrorCusum, ERROR_CUSUM_VERSION,
};
#[cfg(feature = "report")]
pub use file::{load_or_fit, FitFileError, FitOrigin, LoadOrFitError};
pub use fitted::{
    CalibrationRecord, DataUse, FeatureEdges, FittedChannel, FittedDiagnosis, FittedTwin,
    RefitReason, VerificationRecord, FITTED_VERSION,
};
pub use pipeline::{fit, replay, threshold_ratio, verification_factor, FitData};
pub use recording::{hours, Labels, Recording, RecordingError};
pub use spec::{
    nominal_hours_needed, DataNeed, FitError, FitSpec, MIN_CALIBRATION_BLOCKS, RULE_OF_THREE,
};

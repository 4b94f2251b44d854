//! The twin's errors: misuse of its lifecycle, too little calibration data, and baselines that
//! do not fit it.

use alloc::string::String;

use super::baseline::BaselineError;
use super::channel::ChannelError;
use super::monitor::Mode;

/// Errors of the [`Twin`](super::Twin): every lifecycle misuse has its own variant, and none
/// of them changes the twin (what it recorded is kept).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TwinError {
    /// `finish_learning` without `start_learning`.
    #[error("finish_learning: learning was not started (the twin is in mode {0:?}); call start_learning first")]
    NotLearning(Mode),
    /// A call that needs learning to be finished first (`start_calibration`, `set_baseline`).
    #[error("{0}: a baseline is being learned; call finish_learning first")]
    LearningInProgress(&'static str),
    /// A call that needs calibration to be finished first (`start_calibration` again,
    /// `set_baseline`).
    #[error("{0}: thresholds are being calibrated; call finish_calibration first")]
    CalibrationInProgress(&'static str),
    /// `start_calibration` without a baseline.
    #[error("start_calibration: there is no baseline to calibrate; learn one (start_learning … finish_learning) or set one first")]
    NoBaseline,
    /// `finish_calibration` without `start_calibration`.
    #[error("finish_calibration: calibration was not started (the twin is in mode {0:?}); call start_calibration first")]
    NotCalibrating(Mode),
    /// Too few blocks of nominal data to fit the thresholds' Gumbel laws. Calibration goes on:
    /// push more nominal runs and finish again.
    #[error(
        "too little calibration data: {blocks} complete blocks of {block_cycles} cycles ({block_s} s) recorded, {needed} needed — at least {needed_hours:.4} h of nominal runs, each longer than one block after the channels' window and lag fill; push more nominal runs and call finish_calibration again"
    )]
    TooLittleCalibration {
        /// Complete blocks recorded (for the statistic with the most).
        blocks: usize,
        /// Blocks needed ([`MIN_CALIBRATION_BLOCKS`](super::MIN_CALIBRATION_BLOCKS)).
        needed: usize,
        /// Cycles per block.
        block_cycles: usize,
        /// Seconds per block.
        block_s: f64,
        /// Hours of nominal data the needed blocks hold (a lower bound: every run also spends
        /// its first window and lag before any statistic exists).
        needed_hours: f64,
    },
    /// The calibration data gave no finite threshold (e.g. the rate is so high that every
    /// block would alarm). Calibration goes on.
    #[error("finish_calibration: no threshold could be set at {rate_per_hour} false alarms per hour from {blocks} blocks (the exceedance probability per block must be below 1 and the statistics finite)")]
    NoThresholds {
        /// The requested rate.
        rate_per_hour: f64,
        /// Blocks recorded.
        blocks: usize,
    },
    /// A false-alarm rate that is not finite and positive.
    #[error("false-alarm rate {0} per hour is invalid: it must be finite and > 0")]
    BadRate(f64),
    /// A baseline learned at another control period.
    #[error("the baseline was learned at dt = {baseline_dt_s} s but the twin runs at dt = {twin_dt_s} s")]
    DtMismatch {
        /// Period of the baseline, s.
        baseline_dt_s: f64,
        /// Period of the twin, s.
        twin_dt_s: f64,
    },
    /// A baseline with another number of channels.
    #[error("the baseline has {baseline} channels, the twin {twin}")]
    ChannelCount {
        /// Channels of the baseline.
        baseline: usize,
        /// Channels of the twin.
        twin: usize,
    },
    /// A baseline channel that does not match the twin's channel (name, lag, window,
    /// alphabets or bin edges).
    #[error("channel '{channel}' does not match the baseline: {detail}")]
    Layout {
        /// The twin's channel.
        channel: String,
        /// What differs.
        detail: String,
    },
    /// `push` while monitoring with a baseline that has no threshold: such a twin would never
    /// alarm. Calibrate, set a calibrated baseline, or choose it with
    /// [`Twin::allow_uncalibrated`](super::Twin::allow_uncalibrated).
    #[error("the twin is monitoring with an uncalibrated baseline (no threshold: it would never alarm); calibrate it (start_calibration … finish_calibration), set a calibrated baseline, or call allow_uncalibrated(true) to run it on purpose")]
    Uncalibrated,
    /// Learning or a baseline failed.
    #[error(transparent)]
    Baseline(#[from] BaselineError),
    /// A channel refused the cycle.
    #[error(transparent)]
    Channel(#[from] ChannelError),
}

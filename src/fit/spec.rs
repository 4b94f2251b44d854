//! What a fit is asked for, how much nominal data it needs, and how it fails.

use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::RecordingError;
use crate::discretize::DiscretizeError;
use crate::twin::{
    BaselineError, ChannelError, ChannelSpec, DetectorSettings, TwinChannel, TwinError,
};

/// Blocks of nominal data a threshold's Gumbel law needs
/// ([`MIN_CALIBRATION_BLOCKS`](crate::twin::MIN_CALIBRATION_BLOCKS)).
pub use crate::twin::MIN_CALIBRATION_BLOCKS;

/// `−ln 0.05 ≈ 3`: zero events over `3 / r` hours bound a Poisson rate below `r` at 95 %
/// confidence (the rule of three).
pub const RULE_OF_THREE: f64 = 3.0;

/// Hours of held-out nominal operation the verification of a false-alarm rate of
/// `far_per_hour` needs: `3 / far_per_hour` (the rule of three — a twin that raises no alarm
/// in that time has a rate below `far_per_hour` at 95 % confidence; with less, even a clean
/// verification cannot tell a rate of `far_per_hour` from zero). At 1 false alarm per hour:
/// 3 h. NaN for a rate that is not finite and positive.
///
/// The verification factor itself holds the count at `floor(rate × hours)`
/// ([`verification_factor`](super::verification_factor)); the fitted file records the count it
/// saw, so any confidence bound can be recomputed from it.
pub fn nominal_hours_needed(far_per_hour: f64) -> f64 {
    if far_per_hour.is_finite() && far_per_hour > 0.0 {
        RULE_OF_THREE / far_per_hour
    } else {
        f64::NAN
    }
}

/// How much nominal data a [`FitSpec`] needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataNeed {
    /// Complete calibration blocks needed per statistic.
    pub calibration_blocks: usize,
    /// Cycles per calibration block.
    pub calibration_block_cycles: usize,
    /// Seconds per calibration block.
    pub calibration_block_s: f64,
    /// Hours the needed blocks hold (a lower bound: each calibration run first fills the
    /// channels' lag, and an unfinished block at the end of a run is dropped).
    pub calibration_hours: f64,
    /// Hours of held-out verification runs ([`nominal_hours_needed`], or the spec's
    /// `min_verification_hours`; 0 when verification is skipped).
    pub verification_hours: f64,
}

/// What to fit: the channels, their binning, the false-alarm rate and the stages' settings.
///
/// [`FitSpec::new`] gives the defaults: add-½ smoothing, 1 false alarm per hour, calibration
/// blocks of 3 windows, alarms closer than 100 cycles merged, the default detector, and
/// verification on held-out runs over at least [`nominal_hours_needed`] hours.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FitSpec {
    /// Control period of every recording, s.
    pub dt_s: f64,
    /// The channels: name, `S` and `A` feature indices (into a recording's inputs and
    /// actions), lag, window and estimator.
    pub channels: Vec<ChannelSpec>,
    /// Quantile bins per feature (the edges are fitted on the edge recordings).
    pub bins: u32,
    /// Add-α smoothing of the frozen distribution.
    pub smoothing: f64,
    /// Target false alarms per hour, over all channels and statistics.
    pub far_per_hour: f64,
    /// Calibration block length, in windows of the longest channel.
    pub block_windows: usize,
    /// Alarms closer than this many cycles count as one (in the verification).
    pub merge_gap_cycles: usize,
    /// The detectors' settings (the thresholds are calibrated for them).
    pub detector: DetectorSettings,
    /// Verify the thresholds on held-out runs (the default). Skipping it is recorded in the
    /// fitted file.
    pub verify: bool,
    /// Least verification hours accepted; `None`: [`nominal_hours_needed`]`(far_per_hour)`.
    /// A lower value is an explicit choice, recorded in the fitted file.
    pub min_verification_hours: Option<f64>,
    /// What the fit data are (seeds, files…): kept in the fitted file and compared by
    /// [`load_or_fit`](super::load_or_fit), so that other data mean a refit.
    pub data_tag: String,
}

impl FitSpec {
    /// A spec with the defaults (see [`FitSpec`]).
    pub fn new(dt_s: f64, channels: Vec<ChannelSpec>, bins: u32) -> Self {
        FitSpec {
            dt_s,
            channels,
            bins,
            smoothing: 0.5,
            far_per_hour: 1.0,
            block_windows: 3,
            merge_gap_cycles: 100,
            detector: DetectorSettings::default(),
            verify: true,
            min_verification_hours: None,
            data_tag: String::new(),
        }
    }

    /// Cycles per calibration block: `block_windows` windows of the longest channel.
    pub fn calibration_block_cycles(&self) -> usize {
        self.block_windows.max(1) * self.channels.iter().map(|c| c.window).max().unwrap_or(1)
    }

    /// Verification hours required (0 when verification is skipped).
    pub fn verification_hours_needed(&self) -> f64 {
        if !self.verify {
            return 0.0;
        }
        self.min_verification_hours
            .unwrap_or_else(|| nominal_hours_needed(self.far_per_hour))
    }

    /// The nominal data this spec needs.
    pub fn need(&self) -> DataNeed {
        let block = self.calibration_block_cycles();
        let block_s = block as f64 * self.dt_s;
        DataNeed {
            calibration_blocks: MIN_CALIBRATION_BLOCKS,
            calibration_block_cycles: block,
            calibration_block_s: block_s,
            calibration_hours: MIN_CALIBRATION_BLOCKS as f64 * block_s / 3600.0,
            verification_hours: self.verification_hours_needed(),
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`FitError::Spec`] naming the field; [`FitError::Channel`] for a channel that cannot be
    /// built (lag, window, feature counts).
    pub fn validate(&self) -> Result<(), FitError> {
        let bad = |field: &'static str, value: String, allowed: &'static str| {
            Err(FitError::Spec {
                field,
                value,
                allowed,
            })
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return bad("dt_s", format!("{}", self.dt_s), "positive and finite");
        }
        if self.channels.is_empty() {
            return bad("channels", "[]".into(), "at least one channel");
        }
        if !(2..=crate::discretize::MAX_QUANTILE_BINS).contains(&self.bins) {
            return bad("bins", format!("{}", self.bins), "2..=MAX_QUANTILE_BINS");
        }
        if !(self.smoothing.is_finite() && self.smoothing > 0.0) {
            return bad("smoothing", format!("{}", self.smoothing), "finite and > 0");
        }
        if !(self.far_per_hour.is_finite() && self.far_per_hour > 0.0) {
            return bad(
                "far_per_hour",
                format!("{}", self.far_per_hour),
                "finite and > 0",
            );
        }
        if self.block_windows == 0 {
            return bad("block_windows", "0".into(), ">= 1");
        }
        if let Some(h) = self.min_verification_hours {
            if !(h.is_finite() && h >= 0.0) {
                return bad("min_verification_hours", format!("{h}"), "finite and >= 0");
            }
        }
        for (i, c) in self.channels.iter().enumerate() {
            if self.channels[..i].iter().any(|o| o.name == c.name) {
                return bad("channels", format!("'{}' twice", c.name), "distinct names");
            }
            // building the channel checks lag, window and feature counts
            let unit = |n: usize| vec![vec![0.0, 1.0]; n];
            TwinChannel::from_edges(
                c.clone(),
                unit(c.s_features.len()),
                unit(c.a_features.len()),
            )?;
        }
        Ok(())
    }
}

/// Errors of the fit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// A field of the spec is out of range.
    #[error("fit spec: {field} = {value} is invalid: it must be {allowed}")]
    Spec {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A channel of the spec cannot be built.
    #[error("fit spec: {0}")]
    Channel(#[from] ChannelError),
    /// A role has no recording.
    #[error("no {0} recording given: the fit needs at least one")]
    NoData(&'static str),
    /// A recording is malformed.
    #[error("{role} recording {index}: {source}")]
    Recording {
        /// Its role (`"edges"`, `"learning"`, `"calibration"`, `"verification"`, `"replay"`).
        role: &'static str,
        /// Its index in the role.
        index: usize,
        /// What is wrong.
        source: RecordingError,
    },
    /// A recording at another control period.
    #[error("{role} recording {index} was recorded at dt = {recording_dt_s} s, the fit is for dt = {spec_dt_s} s")]
    DtMismatch {
        /// Its role.
        role: &'static str,
        /// Its index.
        index: usize,
        /// Its period, s.
        recording_dt_s: f64,
        /// The spec's (or the twin's) period, s.
        spec_dt_s: f64,
    },
    /// A fault recording among the nominal data.
    #[error("{role} recording {index} is of scenario '{scenario}' with a fault: the fit takes nominal runs only")]
    NotNominal {
        /// Its role.
        role: &'static str,
        /// Its index.
        index: usize,
        /// Its scenario.
        scenario: String,
    },
    /// A channel selects a feature the recording does not have.
    #[error("{role} recording {index}: channel '{channel}' selects {side} feature {feature}, the recording has {width}")]
    FeatureIndex {
        /// Its role.
        role: &'static str,
        /// Its index.
        index: usize,
        /// The channel.
        channel: String,
        /// `"S"` (inputs) or `"A"` (actions).
        side: &'static str,
        /// The feature index.
        feature: usize,
        /// Values per cycle in the recording.
        width: usize,
    },
    /// Quantile edges could not be fitted (too few finite or distinct values).
    #[error("channel '{channel}': the {side} feature {feature} edges: {source}")]
    Edges {
        /// The channel.
        channel: String,
        /// `"S"` or `"A"`.
        side: &'static str,
        /// The feature index.
        feature: usize,
        /// Why.
        source: DiscretizeError,
    },
    /// Too little calibration data.
    #[error(
        "too little calibration data: {runs} runs ({hours:.4} h) give {blocks} complete blocks of {block_cycles} cycles ({block_s} s), {blocks_needed} needed — at least {hours_needed:.4} h{}",
        match runs_needed { Some(n) => format!(", i.e. {n} runs of this length"), None => String::from(", in runs longer than one block after the channels' lag and window") }
    )]
    TooLittleCalibration {
        /// Calibration runs given.
        runs: usize,
        /// Their hours.
        hours: f64,
        /// Complete blocks they give.
        blocks: usize,
        /// Blocks needed.
        blocks_needed: usize,
        /// Cycles per block.
        block_cycles: usize,
        /// Seconds per block.
        block_s: f64,
        /// Hours needed (lower bound).
        hours_needed: f64,
        /// Runs of the given runs' mean length needed (`None` when they are too short to hold
        /// one block).
        runs_needed: Option<usize>,
    },
    /// Too little verification data for the target rate.
    #[error(
        "too little verification data: {runs} runs ({hours:.4} h) held out, {hours_needed:.4} h needed to verify {far_per_hour} false alarms per hour{} (rule of three: no alarm in 3/rate hours bounds the rate at 95 %; set min_verification_hours to accept less, or verify = false to skip)",
        match runs_needed { Some(n) => format!(", i.e. {n} runs of this length"), None => String::new() }
    )]
    TooLittleVerification {
        /// Verification runs given.
        runs: usize,
        /// Their hours.
        hours: f64,
        /// Hours needed.
        hours_needed: f64,
        /// Runs of the given runs' mean length needed.
        runs_needed: Option<usize>,
        /// The target rate.
        far_per_hour: f64,
    },
    /// Even the largest verification factor left more alarms than allowed (a statistic that
    /// alarms at any threshold).
    #[error(
        "verification failed: {alarms} merged alarms at factor {factor}, at most {allowed} allowed"
    )]
    VerificationFailed {
        /// Alarms at the factor.
        alarms: u64,
        /// Alarms allowed.
        allowed: u64,
        /// The factor.
        factor: f64,
    },
    /// The classical error CUSUM could not be fitted (a constant signal, a bad setting).
    #[error("{signal}: {source}")]
    Classical {
        /// Which signal.
        signal: String,
        /// Why.
        source: crate::classical::ClassicalError,
    },
    /// The twin refused a stage.
    #[error(transparent)]
    Twin(#[from] TwinError),
    /// A baseline operation failed.
    #[error(transparent)]
    Baseline(#[from] BaselineError),
}

//! The twin: channels, baseline, detection and diagnosis (section VI of the paper, modules
//! 1 and 3–5).
//!
//! * [`TwinChannel`] — input processing: which features of the controller's optimizer inputs
//!   form `S`, which of the action form `A`, the lag `k` with `S' = S(t + k)`, and one streaming
//!   estimator per channel. With `k = 1` this is the paper's reading (eq. 7); at fast control
//!   rates a larger lag lets the action's effect show above the estimator's bias floor.
//! * [`Baseline`] — the nominal reference, learned by a [`BaselineLearner`] from one run or
//!   pooled over many, saved and loaded with serde (feature `serde`).
//! * [`Detector`] — two-sided magnitude, persistence (CUSUM) and gradient tests per metric, with
//!   thresholds calibrated to a false-alarm rate on nominal data by a [`Calibrator`].
//! * [`channel_health`] — warns when a channel is degenerate: `I(A;S'|S)` at its shuffled null,
//!   or the action a function of the binned state (`I(S;A) = H(A)`).
//! * [`Twin`] — all of it behind one push per control cycle, for users with their own loop.
//! * `ParallelTwin` (feature `std`) — the twin on its own thread behind a bounded lock-free
//!   queue, so the control loop never waits.
//! * [`Diagnose`] — turns deviations into a [`Cause`](crate::signal::Cause); [`PaperRules`] is
//!   the paper's reading; [`SignatureDiagnosis`] is the learned, online one (it names a cause
//!   a stated number of cycles after the alarm, or `Unknown` far from every fitted class).

mod baseline;
mod channel;
mod detect;
mod deviation;
mod diagnose;
mod error;
mod health;
mod monitor;
#[cfg(feature = "std")]
mod parallel;
mod signature;

pub use baseline::{
    Baseline, BaselineError, BaselineLearner, ChannelBaseline, ChannelLayout, FrozenDistribution,
    MetricStats, BASELINE_VERSION, N_METRICS, N_TESTS,
};
pub use channel::{ChannelError, ChannelSpec, TwinChannel, MAX_FEATURES, MAX_LAG};
pub use detect::{Calibrator, Detector, DetectorSettings, Observation, MIN_CALIBRATION_BLOCKS};
pub use deviation::{Deviation, Direction, Metric, Test};
pub use diagnose::{ActiveDeviations, CycleEvidence, Diagnose, LateDiagnosis, PaperRules};
pub use error::TwinError;
pub use health::{channel_health, ChannelHealth, HealthError, MAX_SHUFFLES};
pub(crate) use monitor::same_period;
pub use monitor::{Detection, Mode, Twin, TwinReport};
#[cfg(feature = "std")]
pub(crate) use parallel::check_capacity;
#[cfg(feature = "std")]
pub use parallel::{
    FeedbackFn, ParallelTwin, PushOutcome, TwinMessage, MAX_ACTION, MAX_INPUTS, MAX_QUEUE_CAPACITY,
};
pub use signature::{
    cause_from_name, signature_index, signature_len, SignatureClass, SignatureDiagnosis,
    SignatureError, SignatureSettings, SignatureWindow, DEFAULT_WINDOW_CYCLES, MAX_WINDOW_CYCLES,
};

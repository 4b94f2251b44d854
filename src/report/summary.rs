use serde::{Deserialize, Serialize};

use super::{AdaptationRecord, DetectionRecord, Percentiles};

/// The `summary.json` of a closed-loop run: one schema for every plant, so that scripts and
/// studies read the UAV, the CSTR and a user's own plant alike.
///
/// Times are in seconds whatever the plant's own time unit; `tracking_units` says what the
/// tracking figures measure. Fields added after the first release carry `#[serde(default)]`,
/// so older files still load.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Simulated duration, s.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub duration_s: f64,
    /// Fault onset, s (`null` for nominal).
    pub fault_time_s: Option<f64>,
    /// Which controller ran, in words.
    pub controller: String,
    /// RMS of the tracking error over the run.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub rmse_tracking: f64,
    /// RMS of the tracking error from the fault on (`null` without a fault inside the run).
    pub rmse_tracking_after_fault: Option<f64>,
    /// Largest tracking error.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub max_tracking_error: f64,
    /// Units of the tracking figures (e.g. `"m"`, `"K"`).
    pub tracking_units: String,
    /// Whether the simulation diverged.
    pub diverged: bool,
    /// Time of the divergence, s.
    pub diverged_at_s: Option<f64>,
    /// Controller solve failures (fallback applied), injected ones included.
    pub solver_failures: u64,
    /// Measurements the estimator rejected (non-finite), injected ones included.
    #[serde(default)]
    pub rejected_measurements: u64,
    /// When the twin was stopped, s (`null` if it ran to the end).
    #[serde(default)]
    pub twin_stopped_at_s: Option<f64>,
    /// Why the twin stopped: `"requested"` (`--stop-twin-at`), `"panicked"` (its thread
    /// panicked), `"stopped"` (its thread ended otherwise); `null` if it ran to the end.
    #[serde(default)]
    pub twin_stop_reason: Option<String>,
    /// Controller compute time, µs.
    pub mpc_solve_us: Percentiles,
    /// Twin update time (metrics, detection and diagnosis; in parallel mode, queueing the
    /// cycle), µs.
    pub twin_update_us: Percentiles,
    /// Feedback-stage time in the loop (its policy included; 0 where not timed), µs.
    #[serde(default)]
    pub feedback_update_us: Percentiles,
    /// Total twin time (update and feedback stage) over total controller time, as timed (the
    /// clock's own cost included in each interval).
    pub twin_overhead_ratio: Option<f64>,
    /// The twin's cost per cycle against the controller's, with the clock's own cost removed.
    #[serde(default)]
    pub twin_cost: Option<TwinCost>,
    /// Twin detections.
    pub detections: Vec<DetectionRecord>,
    /// Parameter adaptations (one entry per continuous ramp of a parameter).
    pub adaptations: Vec<AdaptationRecord>,
    /// Alerts of the feedback stage, one line each.
    pub alerts: Vec<String>,
    /// Cycles the twin's queue dropped (parallel mode).
    pub dropped_twin_samples: u64,
    /// Degenerate-channel warnings (from the final window of the run).
    pub warnings: Vec<String>,
}

/// What the twin cost in the loop, per cycle, against the controller, with the clock's own cost
/// removed from every timed interval (see
/// [`RunRecorder::cost`](super::RunRecorder::cost), which computes it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwinCost {
    /// Cycles timed.
    pub cycles: u64,
    /// Median cost of reading the clock (an empty interval), ns.
    pub timer_ns: f64,
    /// Controller compute time, mean per cycle, µs.
    pub controller_us: f64,
    /// Twin update time (metrics, detection, diagnosis; queueing in parallel mode), mean per
    /// cycle, µs.
    pub twin_us: f64,
    /// Feedback-stage time (with its policy), mean per cycle, µs.
    pub feedback_us: f64,
    /// Time spent applying the adjustments that came back (the controller may re-derive
    /// itself for each), mean per cycle, µs: work the twin's adaptation causes in the
    /// controller, not counted in `total_ratio`.
    pub adjust_us: f64,
    /// `twin_us / controller_us`.
    pub twin_ratio: f64,
    /// `feedback_us / controller_us`.
    pub feedback_ratio: f64,
    /// `(twin_us + feedback_us) / controller_us`.
    pub total_ratio: f64,
    /// `adjust_us / controller_us`.
    pub adjust_ratio: f64,
    /// Median per-cycle twin time (update and feedback stage, as timed) over the median
    /// controller time: robust to preemption on a loaded machine, blind to work done on a
    /// minority of cycles.
    pub median_ratio: Option<f64>,
}

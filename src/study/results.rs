//! The study's results: the schema of `validation.json` and the statistics behind it.

use serde::Serialize;

use std::collections::BTreeMap;

use super::protocol::Protocol;
use super::seeds::SeedSpans;
use super::train::TwinConfig;
use crate::batch::BatchSummary;
use crate::classical::CusumSettings;
use crate::score::AtMatchedRate;
use crate::stats::Interval;

/// One value per detector compared at matched false-alarm rates.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Detectors<T> {
    /// The twin, the configuration chosen on the tuning seeds.
    pub twin: T,
    /// The information-only twin: the best configuration on the tuning seeds among those whose
    /// features are optimizer inputs and actions only (no innovation features).
    pub twin_info_only: T,
    /// CUSUM on the standardised tracking error.
    pub error_cusum: T,
    /// CUSUM bank on the whitened innovations and NIS.
    pub innovation_cusum: T,
    /// The union of the two classical monitors (an alarm of either), both thresholds scaled
    /// together, so that the union is matched to the same total rate.
    pub classical_union: T,
}

impl<T> Detectors<T> {
    /// From a value per detector, in field order.
    pub fn from_fn(mut f: impl FnMut(usize) -> T) -> Self {
        Detectors {
            twin: f(0),
            twin_info_only: f(1),
            error_cusum: f(2),
            innovation_cusum: f(3),
            classical_union: f(4),
        }
    }

    /// The values in field order.
    pub fn as_array(&self) -> [&T; 5] {
        [
            &self.twin,
            &self.twin_info_only,
            &self.error_cusum,
            &self.innovation_cusum,
            &self.classical_union,
        ]
    }
}

/// The adaptation comparison: the policy chosen on the tuning seeds, and every controller's
/// ratios on the test seeds' fault runs and nominal runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AdaptationResult {
    /// Where the policy was chosen: `"tune"`.
    pub policy_chosen_on: String,
    /// The policy chosen.
    pub policy: String,
    /// Each twin policy's mean post-fault RMSE ratio to the fixed MPC on the tuning seeds
    /// (mean over seeds, then over faults).
    pub tune_ratios: Vec<(String, Option<f64>)>,
    /// Per fault, on the test seeds.
    pub faults: Vec<AdaptationRatios>,
    /// The no-harm check on nominal runs of the test seeds: each twin policy's RMSE over the
    /// fixed MPC's on the same seeds (ratio of means, paired bootstrap interval), keyed by
    /// its report key.
    pub nominal: Vec<(String, Estimate)>,
    /// Nominal runs per controller that diverged.
    pub nominal_divergences: Vec<(String, usize)>,
    /// Seeds of the nominal comparison (those where every controller ran).
    pub nominal_seeds: usize,
    /// Each twin policy with settings candidates ([`Plan::candidates`](super::Plan::candidates)):
    /// the candidates as tuned and the one chosen (what the test seeds flew).
    pub candidates: Vec<PolicyCandidates>,
}

/// A twin policy's settings candidates on the tuning seeds, and the one chosen.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PolicyCandidates {
    /// The policy, by its study name (`"paper"`).
    pub policy: String,
    /// Every candidate, in the plan's order.
    pub candidates: Vec<CandidateResult>,
    /// The chosen candidate's name.
    pub chosen: String,
}

/// One settings candidate of a twin policy on the tuning seeds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CandidateResult {
    /// The plan's description.
    pub name: String,
    /// Post-fault RMSE over the fixed MPC's on the tuning faults (mean over faults of the
    /// ratio of means over seeds).
    pub fault_ratio: Option<f64>,
    /// RMSE over the fixed MPC's on the nominal tuning runs (ratio of sums over seeds).
    pub nominal_ratio: Option<f64>,
}

/// One fault's adaptation comparison on the test seeds: ratios of mean post-fault RMSE over
/// the seeds where every controller ran, with paired bootstrap intervals.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AdaptationRatios {
    /// Fault.
    pub name: String,
    /// Seeds paired.
    pub seeds: usize,
    /// The chosen policy's RMSE over the fixed MPC's, and over the offset-free MPC's.
    pub vs: [Estimate; 2],
    /// Every adapting controller's RMSE over the fixed MPC's, keyed by its report key.
    pub vs_fixed: Vec<(String, Estimate)>,
    /// Every twin policy's RMSE over the offset-free MPC's.
    pub vs_offset_free: Vec<(String, Estimate)>,
    /// Runs per controller (the fixed MPC included) that diverged, over all its runs.
    pub divergences: Vec<(String, usize)>,
    /// Runs per twin policy that changed the control period (eq. 11), and of those how many
    /// diverged.
    pub sampling_time_runs: Vec<(String, [usize; 2])>,
}

/// A value with its interval.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Estimate {
    /// The value.
    pub value: Option<f64>,
    /// Its interval.
    pub ci: Option<Interval>,
}

/// One goal's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VerdictRecord {
    /// The goal, in words.
    pub goal: String,
    /// `"met"`, `"not met"` or `"not distinguishable"`.
    pub result: String,
    /// The figures it was read from.
    pub detail: String,
}

/// Statistics of a sample: median and quartiles.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Quartiles {
    /// Median.
    pub median: f64,
    /// 25th percentile.
    pub q25: f64,
    /// 75th percentile.
    pub q75: f64,
}

pub(crate) fn quartiles(v: &[f64]) -> Option<Quartiles> {
    if v.is_empty() {
        return None;
    }
    Some(Quartiles {
        median: crate::report::percentile(v, 50.0)?,
        q25: crate::report::percentile(v, 25.0)?,
        q75: crate::report::percentile(v, 75.0)?,
    })
}

fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = rank;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (`None` for fewer than 3 pairs or a constant side).
pub fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    let pairs: Vec<(f64, f64)> = pairs
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    if pairs.len() < 3 {
        return None;
    }
    let a = ranks(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let b = ranks(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// A triple of values for the three detectors.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ByDetector<T> {
    /// The twin (best configuration).
    pub twin: T,
    /// CUSUM on the standardised tracking error.
    pub error_cusum: T,
    /// CUSUM bank on the whitened innovations and NIS.
    pub innovation_cusum: T,
}

/// Mean ± std.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Runs.
    pub n: usize,
}

pub(crate) fn mean_std(v: &[f64]) -> Option<MeanStd> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Some(MeanStd {
        mean,
        std: var.sqrt(),
        n: v.len(),
    })
}

/// Post-fault RMSE per controller (means over the test seeds).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Rmse {
    /// Fixed MPC (the monitor runs).
    pub fixed: Option<f64>,
    /// Twin + the paper's laws, each on its own trigger.
    pub paper_policy: Option<f64>,
    /// Twin + the paper's laws, all on any alarm.
    pub paper_any_alarm: Option<f64>,
    /// Twin + the cause-routed policy.
    pub cause_routed: Option<f64>,
    /// The offset-free MPC + twin + the cause-routed policy (since protocol version 3).
    pub cause_routed_observer: Option<f64>,
    /// Twin + the policy chosen on the tuning seeds (named in `best_policy_name`).
    pub best_policy: Option<f64>,
    /// The offset-free MPC (disturbance observer always on), no twin: the classical remedy.
    pub offset_free: Option<f64>,
}

/// One scenario's results (the schema of the issue, plus details).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ScenarioResult {
    /// Name.
    pub name: String,
    /// `"abrupt"` or `"gradual"`.
    pub kind: String,
    /// Detection rate at severity 1.
    pub detection_rate: ByDetector<f64>,
    /// Median delay at severity 1, s.
    pub median_delay_s: ByDetector<Option<f64>>,
    /// Median of (error-CUSUM time − twin time), s, over runs where both detect: positive when
    /// the twin is earlier (eq. 6).
    pub lead_time_s: Option<f64>,
    /// Median over runs of Spearman(windowed ψ, windowed tracking RMSE) (eq. 5).
    pub spearman_psi_vs_error: Option<f64>,
    /// Share of detected runs whose first alarm names the expected cause.
    pub diagnosis_accuracy: Option<f64>,
    /// Mean post-fault RMSE.
    pub rmse_after_fault: Rmse,
    /// Per matched false-alarm rate (keyed as written: `"1"`, `"0.1"`), per detector: detection
    /// within the deadline and delays, interpolated on each detector's operating curve
    /// (`null` for a detector whose every operating point alarms more often).
    pub at_matched_far: BTreeMap<String, Detectors<Option<AtMatchedRate>>>,
    /// Per detector, its operating characteristic on this fault: the values at each
    /// threshold scale (every point as a match of its own realised rate).
    pub operating_characteristics: Detectors<Vec<AtMatchedRate>>,
    /// Details.
    pub details: ScenarioDetails,
}

/// Everything else measured per scenario.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ScenarioDetails {
    /// Expected cause.
    pub expected_cause: String,
    /// Quartiles of the delay at severity 1, per detector.
    pub delay_quartiles_s: ByDetector<Option<Quartiles>>,
    /// Per severity: `(severity, detection rate, median delay)` per detector.
    pub by_severity: Vec<(f64, ByDetector<f64>, ByDetector<Option<f64>>)>,
    /// Diagnosed causes of the first alarm after the fault: `(cause, count)`.
    pub diagnosed: Vec<(String, usize)>,
    /// Measures that raised the twin's first alarm after the fault: `(measure, count)`.
    pub first_measure: Vec<(String, usize)>,
    /// Post-fault RMSE mean ± std per controller.
    pub rmse: Vec<(String, Option<MeanStd>)>,
    /// Largest tracking error, mean ± std, per controller.
    pub max_error: Vec<(String, Option<MeanStd>)>,
    /// Divergences per controller.
    pub divergences: Vec<(String, usize)>,
    /// Time with the tracking error outside the safety tube ([`Spec::tube`](super::Spec::tube)) after the fault,
    /// s, mean ± std per controller (a diverged run counts until it stopped).
    pub tube_violation_s: Vec<(String, Option<MeanStd>)>,
    /// Runs that left the tube after the fault, per controller.
    pub runs_outside_tube: Vec<(String, usize)>,
    /// Causes named by the learned diagnosis (nearest centroid of the deviation signature of
    /// the first alarm, centroids from the tuning runs): `(cause, count)`.
    pub learned_diagnosed: Vec<(String, usize)>,
    /// Share of detected runs the learned diagnosis names the expected cause for.
    pub learned_diagnosis_accuracy: Option<f64>,
}

/// One row of the configuration sweep.
#[derive(Clone, Debug, Serialize)]
pub struct ConfigResult {
    /// The configuration.
    pub config: TwinConfig,
    /// Realised false alarms per hour on held-out nominal runs.
    pub far_per_hour: f64,
    /// Detection rate over all faults at severity 1.
    pub detection_rate: f64,
    /// Median delay over all detected faults at severity 1, s.
    pub median_delay_s: Option<f64>,
    /// Detection rate on the tuning seeds (used to pick the best).
    pub tuning_detection_rate: f64,
    /// Median delay on the tuning seeds.
    pub tuning_median_delay_s: Option<f64>,
    /// False alarms on the nominal tuning runs.
    pub tuning_false_alarms: usize,
    /// Whether calibration produced any threshold (it needs 5 blocks of three windows).
    pub calibrated: bool,
    /// Factor the verification runs raised the Gumbel thresholds by (1: they held).
    pub threshold_factor: f64,
}

/// One twin measure on its own (best configuration): each measure's firing, whatever the
/// other measures do.
#[derive(Clone, Debug, Serialize)]
pub struct MeasureResult {
    /// Measure name.
    pub measure: String,
    /// Firing events per hour on the held-out nominal runs.
    pub far_per_hour: f64,
    /// Share of fault runs (severity 1, all faults) in which it fires at or after the fault.
    pub detection_rate: f64,
    /// Median delay of its first firing after the fault, s.
    pub median_delay_s: Option<f64>,
}

/// `validation.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Validation {
    /// Plant.
    pub plant: String,
    /// Test seeds per scenario and severity.
    pub seeds: u64,
    /// First test seed.
    pub seed_start: u64,
    /// `[first, last]` seed of each role: disjoint, checked before the study ran.
    pub seed_roles: SeedSpans,
    /// Detection deadline after the fault's onset, s (from the protocol).
    pub deadline_s: f64,
    /// The protocol the study ran under.
    pub protocol: Protocol,
    /// Threshold scales of the operating characteristics.
    pub threshold_scales: Vec<f64>,
    /// Per detector, its realised false alarms per hour on the held-out nominal runs at each
    /// threshold scale (empty for a detector the study does not have).
    pub far_by_scale: Detectors<Vec<f64>>,
    /// The information-only twin's configuration (`None` without a feature set free of
    /// innovations).
    pub info_config: Option<TwinConfig>,
    /// The adaptation policy (chosen on the tuning seeds) and its ratios.
    pub adaptation: AdaptationResult,
    /// The goals' verdicts, read from intervals at matched rates within the deadline.
    pub verdicts: Vec<VerdictRecord>,
    /// Realised false alarms per hour on held-out nominal runs.
    pub far_per_hour: ByDetector<f64>,
    /// Per scenario.
    pub scenarios: Vec<ScenarioResult>,
    /// The twin configuration picked on the tuning seeds.
    pub best_config: TwinConfig,
    /// Factor the verification runs raised the best configuration's Gumbel thresholds by.
    pub twin_threshold_factor: f64,
    /// The configuration of the adapting loops: the best with a fleet baseline (they install
    /// a saved baseline).
    pub adapt_config: TwinConfig,
    /// Nominal runs: learning, calibration (Gumbel fit), verification (margin), tuning, test.
    pub nominal_runs: [usize; 5],
    /// Hours of the verification runs the best configuration's thresholds were verified on.
    /// The study accepts them explicitly (`FitSpec::min_verification_hours`) when they are
    /// fewer than `verification_hours_needed`.
    pub verification_hours: f64,
    /// Hours [`nominal_hours_needed`](crate::fit::nominal_hours_needed) asks for at the target
    /// rate (rule of three).
    pub verification_hours_needed: f64,
    /// Hours of the held-out nominal test runs the false-alarm rates are measured on.
    pub nominal_test_hours: f64,
    /// The safety tube of the tracking error.
    pub tube: f64,
    /// Unit of the tracking error.
    pub error_unit: String,
    /// Figures written next to `validation.json`, relative to it.
    pub figures: Vec<String>,
    /// The twin policy chosen on the tuning seeds (lowest post-fault RMSE relative to the
    /// fixed MPC's there, averaged over the faults).
    pub best_policy_name: String,
    /// Every configuration tried.
    pub configs: Vec<ConfigResult>,
    /// Every twin measure on its own, best configuration.
    pub measures: Vec<MeasureResult>,
    /// Configurations that could not be trained, with the reason.
    pub failed_configs: Vec<(TwinConfig, String)>,
    /// Classical monitor settings.
    pub error_cusum: CusumSettings,
    /// Innovation CUSUM threshold (components and NIS), σ.
    pub innovation_threshold: f64,
    /// Factors the verification runs raised the classical Gumbel thresholds by: error CUSUM,
    /// innovation CUSUM.
    pub classical_threshold_factors: [f64; 2],
    /// Median twin time per cycle (all channels, detection included) replaying the test runs
    /// with the best configuration, µs (wall clock: absent without timing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub twin_us_per_cycle: Option<f64>,
    /// Median MPC time per cycle, µs (wall clock: absent without timing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mpc_us_per_cycle: Option<f64>,
    /// Target false-alarm rate, per hour.
    pub target_far_per_hour: f64,
    /// Wall time of the study, s (the sum over the shards of a merged study; absent without
    /// timing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
    /// Closed loops simulated.
    pub loops: usize,
    /// Recorded loops (fixed MPC) that failed: left out of every figure above.
    pub failed_recorded: BatchSummary,
    /// Adapting loops that failed: left out of the adaptation figures.
    pub failed_adapting: BatchSummary,
}

/// Seconds from `t0_s` on with the error above `tube` (a non-finite error counts as outside).
pub fn seconds_outside(error: &[f64], tube: f64, dt_s: f64, t0_s: f64) -> f64 {
    let k0 = (t0_s / dt_s).ceil().max(0.0) as usize;
    error
        .iter()
        .skip(k0)
        .filter(|e| e.abs() > tube || e.is_nan())
        .count() as f64
        * dt_s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_outside_counts_from_the_onset_and_treats_nan_as_outside() {
        let e = [0.0, 5.0, 5.0, 0.1, f64::NAN, 0.1];
        assert_eq!(seconds_outside(&e, 1.0, 0.5, 0.0), 1.5);
        assert_eq!(seconds_outside(&e, 1.0, 0.5, 1.0), 1.0);
        assert_eq!(seconds_outside(&e, 10.0, 0.5, 0.0), 0.5);
    }
}

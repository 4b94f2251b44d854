//! Scoring a monitor on recorded runs: alarm events, the first alarm after a fault's onset
//! within a deadline, its delay and the cause named, false alarms per hour on nominal runs, and
//! the aggregates a study reports (detection rate, delays, diagnosis accuracy per expected
//! cause).
//!
//! All times are seconds on the recording's clock (cycle `k` at `k · dt_s`); rates are per
//! hour. Alarms are merged into **events**: an alarm within `gap_s` of the start of the current
//! event belongs to it ([`Alarms::push`]), so a fault that keeps a detector firing counts
//! once. Any monitor can be scored — the twin through [`TwinAlarms`] / [`twin_alarms`], a
//! classical monitor through [`Alarms::from_times`].
//!
//! ```
//! use infotwin::fit::Labels;
//! use infotwin::score::{score_run, AlarmEvent, Alarms};
//!
//! // a fault at 30 s; alarms at 10 s (false), 31, 31.5 (the same event) and 50 s
//! let alarms = Alarms::from_times(&[10.0, 31.0, 31.5, 50.0], 2.0)?;
//! let labels = Labels { scenario: "actuator".into(), severity: 1.0, fault_onset_s: Some(30.0),
//!                       cause: Some("model_mismatch".into()), seed: Some(1) };
//! let run = score_run(&alarms, &labels, 60.0, 10.0)?;
//! let fault = run.fault.unwrap();
//! assert_eq!(fault.delay_s, Some(1.0));
//! assert_eq!(fault.false_alarms, 1);
//! assert_eq!(run.alarms, 3);
//! # Ok::<(), infotwin::score::ScoreError>(())
//! ```

use alloc::collections::BTreeMap;
use alloc::string::{String, ToString};
use alloc::vec::Vec;

use crate::fit::{FitError, FittedDiagnosis, FittedTwin, Labels, Recording, RecordingError};
use crate::signal::Cause;
use crate::twin::{
    cause_from_name, ActiveDeviations, ChannelError, Detection, LateDiagnosis, SignatureDiagnosis,
    SignatureError, SignatureSettings, SignatureWindow, Twin, TwinReport,
};

/// Errors of scoring.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScoreError {
    /// The merge gap is negative or not finite.
    #[error("merge gap {0} s is not finite and >= 0")]
    Gap(f64),
    /// The detection deadline is NaN or negative (`+∞` means none).
    #[error("detection deadline {0} s is NaN or negative")]
    Deadline(f64),
    /// The fault onset is not finite or negative.
    #[error("fault onset {0} s is not finite and >= 0")]
    Onset(f64),
    /// A run's duration is not finite or negative.
    #[error("run duration {0} s is not finite and >= 0")]
    Duration(f64),
    /// A recording is malformed.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The twin refused a recorded cycle.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// The recording could not be replayed through the twin (malformed, another period, or
    /// a cycle the twin refused).
    #[error(transparent)]
    Replay(#[from] crate::fit::FitError),
    /// The learned diagnosis could not be fitted.
    #[error(transparent)]
    Signature(#[from] SignatureError),
}

/// One alarm event: when it started, and what the monitor said about it.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AlarmEvent {
    /// Start of the event, s.
    pub time_s: f64,
    /// Cause named at the alarm ([`Cause::name`] for the twin; `None` for a monitor that
    /// names none).
    pub cause: Option<String>,
    /// The measure that raised it (`None` when not known).
    pub metric: Option<String>,
    /// Cause named later by an online diagnosis (the twin's
    /// [`TwinReport::diagnoses`]), if any.
    pub late_cause: Option<String>,
    /// When the late cause was named, s.
    pub late_cause_time_s: Option<f64>,
}

impl AlarmEvent {
    /// An event at `time_s` with nothing named.
    pub fn at(time_s: f64) -> Self {
        AlarmEvent {
            time_s,
            ..AlarmEvent::default()
        }
    }
}

/// One run's alarm events, merged: an alarm within `gap_s` of the current event's start
/// belongs to that event. Alarms at non-finite times are rejected and counted.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Alarms {
    gap_s: f64,
    events: Vec<AlarmEvent>,
    rejected: usize,
}

fn check_gap(gap_s: f64) -> Result<(), ScoreError> {
    if gap_s.is_finite() && gap_s >= 0.0 {
        Ok(())
    } else {
        Err(ScoreError::Gap(gap_s))
    }
}

impl Alarms {
    /// No events yet, merging at `gap_s`.
    ///
    /// # Errors
    /// [`ScoreError::Gap`] unless `gap_s` is finite and `≥ 0`.
    pub fn new(gap_s: f64) -> Result<Self, ScoreError> {
        check_gap(gap_s)?;
        Ok(Alarms {
            gap_s,
            ..Alarms::default()
        })
    }

    /// Adds an alarm (in time order): it starts a new event when it is more than `gap_s`
    /// after the current event's start (returns true), else it belongs to that event (what it
    /// names is dropped). A non-finite time is rejected (counted).
    pub fn push(&mut self, alarm: AlarmEvent) -> bool {
        if !alarm.time_s.is_finite() {
            self.rejected += 1;
            return false;
        }
        if let Some(last) = self.events.last() {
            if alarm.time_s - last.time_s <= self.gap_s {
                return false;
            }
        }
        self.events.push(alarm);
        true
    }

    /// Merges alarms given in any order (sorted by time first; at equal times the first
    /// given names the event).
    ///
    /// # Errors
    /// [`ScoreError::Gap`].
    pub fn merge(
        alarms: impl IntoIterator<Item = AlarmEvent>,
        gap_s: f64,
    ) -> Result<Self, ScoreError> {
        let mut out = Alarms::new(gap_s)?;
        let mut raw: Vec<AlarmEvent> = alarms.into_iter().collect();
        // NaN sorts last with total_cmp; push rejects it
        raw.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
        for a in raw {
            out.push(a);
        }
        Ok(out)
    }

    /// Merges bare alarm times (a classical monitor's).
    ///
    /// # Errors
    /// [`ScoreError::Gap`].
    pub fn from_times(times: &[f64], gap_s: f64) -> Result<Self, ScoreError> {
        Alarms::merge(times.iter().map(|&t| AlarmEvent::at(t)), gap_s)
    }

    /// Records a cause named at `time_s` for the alarm at `alarm_time_s`: on the last event
    /// started at or before that alarm, unless it already has a late cause. Returns whether it
    /// was recorded (not when there is no such event or a time is not finite).
    pub fn attach_late(&mut self, alarm_time_s: f64, time_s: f64, cause: &str) -> bool {
        if !(alarm_time_s.is_finite() && time_s.is_finite()) {
            return false;
        }
        match self
            .events
            .iter_mut()
            .rev()
            .find(|e| e.time_s <= alarm_time_s)
        {
            Some(e) if e.late_cause.is_none() => {
                e.late_cause = Some(cause.to_string());
                e.late_cause_time_s = Some(time_s);
                true
            }
            _ => false,
        }
    }

    /// The merge gap, s.
    pub fn gap_s(&self) -> f64 {
        self.gap_s
    }

    /// The events, in time order.
    pub fn events(&self) -> &[AlarmEvent] {
        &self.events
    }

    /// The events' start times, s.
    pub fn times(&self) -> Vec<f64> {
        self.events.iter().map(|e| e.time_s).collect()
    }

    /// Number of events.
    pub fn len(&self) -> usize {
        self.events.len()
    }

    /// True without events.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty()
    }

    /// Alarms rejected for a non-finite time.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// The first event starting at or after `t0_s`, with its index (`None` for a NaN `t0_s`).
    pub fn first_at_or_after(&self, t0_s: f64) -> Option<(usize, &AlarmEvent)> {
        self.events
            .iter()
            .enumerate()
            .find(|(_, e)| e.time_s >= t0_s)
    }

    /// Events starting before `t_s` (all of them for `t_s = +∞`, none for NaN).
    pub fn count_before(&self, t_s: f64) -> usize {
        self.events.iter().filter(|e| e.time_s < t_s).count()
    }
}

/// The score of one fault run.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FaultScore {
    /// Fault onset, s.
    pub onset_s: f64,
    /// True when an event started at or after the onset and no later than onset + deadline.
    pub detected: bool,
    /// Start of that event, s.
    pub alarm_time_s: Option<f64>,
    /// Its delay after the onset, s.
    pub delay_s: Option<f64>,
    /// The cause named at that alarm.
    pub cause: Option<String>,
    /// The cause an online diagnosis named later for it.
    pub late_cause: Option<String>,
    /// The measure that raised it.
    pub metric: Option<String>,
    /// Events that started before the onset (false alarms).
    pub false_alarms: usize,
}

/// Scores a fault run: the first event starting at or after `onset_s` counts as the detection
/// when it starts no later than `onset_s + deadline_s` (`deadline_s = +∞`: no deadline); an
/// event after the deadline is not a detection. Events before the onset are false alarms. An
/// event that started before the onset and continues past it is a false alarm, not the
/// detection.
///
/// # Errors
/// [`ScoreError::Onset`] for a non-finite or negative onset; [`ScoreError::Deadline`] for a
/// NaN or negative deadline.
pub fn score_fault(
    alarms: &Alarms,
    onset_s: f64,
    deadline_s: f64,
) -> Result<FaultScore, ScoreError> {
    if !(onset_s.is_finite() && onset_s >= 0.0) {
        return Err(ScoreError::Onset(onset_s));
    }
    if deadline_s.is_nan() || deadline_s < 0.0 {
        return Err(ScoreError::Deadline(deadline_s));
    }
    let mut s = FaultScore {
        onset_s,
        false_alarms: alarms.count_before(onset_s),
        ..FaultScore::default()
    };
    if let Some((_, e)) = alarms.first_at_or_after(onset_s) {
        let delay = e.time_s - onset_s;
        if delay <= deadline_s {
            s.detected = true;
            s.alarm_time_s = Some(e.time_s);
            s.delay_s = Some(delay);
            s.cause.clone_from(&e.cause);
            s.late_cause.clone_from(&e.late_cause);
            s.metric.clone_from(&e.metric);
        }
    }
    Ok(s)
}

/// The score of one run, fault or nominal, with its labels.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RunScore {
    /// The run's labels (scenario, severity, onset, the cause a diagnosis should name, seed).
    pub labels: Labels,
    /// Duration of the run, s.
    pub duration_s: f64,
    /// Alarm events in the whole run.
    pub alarms: usize,
    /// The fault's score (`None` for a nominal run).
    pub fault: Option<FaultScore>,
}

/// Scores one run from its alarm events, labels and duration (s); `deadline_s` as in
/// [`score_fault`].
///
/// # Errors
/// [`ScoreError::Duration`], and those of [`score_fault`] for a fault run.
pub fn score_run(
    alarms: &Alarms,
    labels: &Labels,
    duration_s: f64,
    deadline_s: f64,
) -> Result<RunScore, ScoreError> {
    if !(duration_s.is_finite() && duration_s >= 0.0) {
        return Err(ScoreError::Duration(duration_s));
    }
    let fault = match labels.fault_onset_s {
        Some(t) => Some(score_fault(alarms, t, deadline_s)?),
        None => None,
    };
    Ok(RunScore {
        labels: labels.clone(),
        duration_s,
        alarms: alarms.len(),
        fault,
    })
}

/// Scores a recording's alarm events (its labels and duration).
///
/// # Errors
/// As [`score_run`].
pub fn score_recording(
    alarms: &Alarms,
    recording: &Recording,
    deadline_s: f64,
) -> Result<RunScore, ScoreError> {
    score_run(
        alarms,
        &recording.labels,
        recording.duration_s(),
        deadline_s,
    )
}

/// False alarms per hour over nominal runs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FalseAlarmRate {
    /// Nominal runs counted.
    pub runs: usize,
    /// Alarm events in them.
    pub alarms: usize,
    /// Their total duration, hours.
    pub hours: f64,
    /// `alarms / hours` (`None` for no hours).
    pub per_hour: Option<f64>,
}

impl FalseAlarmRate {
    /// From `(alarm events, duration in s)` per run; runs with a non-finite or negative
    /// duration are skipped.
    pub fn from_counts(runs: impl IntoIterator<Item = (usize, f64)>) -> Self {
        let mut r = FalseAlarmRate::default();
        for (alarms, duration_s) in runs {
            if duration_s.is_finite() && duration_s >= 0.0 {
                r.runs += 1;
                r.alarms += alarms;
                r.hours += duration_s / 3600.0;
            }
        }
        r.per_hour = (r.hours > 0.0).then(|| r.alarms as f64 / r.hours);
        r
    }
}

/// False alarms per hour over the nominal runs among `runs` (fault runs are ignored).
pub fn false_alarm_rate<'a>(runs: impl IntoIterator<Item = &'a RunScore>) -> FalseAlarmRate {
    FalseAlarmRate::from_counts(
        runs.into_iter()
            .filter(|r| r.fault.is_none())
            .map(|r| (r.alarms, r.duration_s)),
    )
}

/// Detection over fault runs.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DetectionSummary {
    /// Fault runs counted.
    pub runs: usize,
    /// Of them, detected within the deadline.
    pub detected: usize,
    /// `detected / runs` (`None` for no run).
    pub rate: Option<f64>,
    /// Delays of the detected runs, s, in run order.
    pub delays_s: Vec<f64>,
    /// Their median (linear interpolation between order statistics; `None` when none was
    /// detected).
    pub median_delay_s: Option<f64>,
    /// False alarms before the onset, summed over the runs.
    pub false_alarms_before_onset: usize,
}

/// Detection over the fault runs among `runs` (nominal runs are ignored).
pub fn detection_summary<'a>(runs: impl IntoIterator<Item = &'a RunScore>) -> DetectionSummary {
    let mut s = DetectionSummary::default();
    for f in runs.into_iter().filter_map(|r| r.fault.as_ref()) {
        s.runs += 1;
        s.false_alarms_before_onset += f.false_alarms;
        if let (true, Some(d)) = (f.detected, f.delay_s) {
            s.detected += 1;
            s.delays_s.push(d);
        }
    }
    s.rate = (s.runs > 0).then(|| s.detected as f64 / s.runs as f64);
    let mut sorted: Vec<f64> = s.delays_s.iter().copied().filter(|d| !d.is_nan()).collect();
    sorted.sort_unstable_by(f64::total_cmp);
    s.median_delay_s = crate::stats::quantile_sorted(&sorted, 0.5);
    s
}

/// Which diagnosis of a detected run to score.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Diagnoser {
    /// The cause named at the alarm ([`FaultScore::cause`]).
    AtAlarm,
    /// The cause an online diagnosis named later ([`FaultScore::late_cause`]).
    Late,
}

/// Name under which a detected run without a cause is counted in [`DiagnosisSummary::named`].
pub const NO_CAUSE: &str = "none";

/// One expected cause's diagnosis row: what was named for the detected runs.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DiagnosisSummary {
    /// The expected cause.
    pub expected: String,
    /// Fault runs expecting it.
    pub runs: usize,
    /// Of them, detected.
    pub detected: usize,
    /// The causes named for the detected runs, with counts, by name ([`NO_CAUSE`] when none
    /// was named).
    pub named: Vec<(String, usize)>,
    /// Detected runs whose named cause is the expected one.
    pub correct: usize,
    /// `correct / detected` (`None` when none was detected).
    pub accuracy: Option<f64>,
}

/// Diagnosis accuracy per expected cause over the fault runs among `runs` that have one
/// (rows ordered by the expected cause's name).
pub fn diagnosis_by_cause<'a>(
    runs: impl IntoIterator<Item = &'a RunScore>,
    which: Diagnoser,
) -> Vec<DiagnosisSummary> {
    let mut rows: BTreeMap<String, (DiagnosisSummary, BTreeMap<String, usize>)> = BTreeMap::new();
    for r in runs {
        let (Some(f), Some(expected)) = (&r.fault, &r.labels.cause) else {
            continue;
        };
        let (row, named) = rows.entry(expected.clone()).or_insert_with(|| {
            (
                DiagnosisSummary {
                    expected: expected.clone(),
                    ..DiagnosisSummary::default()
                },
                BTreeMap::new(),
            )
        });
        row.runs += 1;
        if !f.detected {
            continue;
        }
        row.detected += 1;
        let c = match which {
            Diagnoser::AtAlarm => f.cause.as_deref(),
            Diagnoser::Late => f.late_cause.as_deref(),
        };
        row.correct += usize::from(c == Some(expected.as_str()));
        *named.entry(c.unwrap_or(NO_CAUSE).to_string()).or_insert(0) += 1;
    }
    rows.into_values()
        .map(|(mut row, named)| {
            row.named = named.into_iter().collect();
            row.accuracy = (row.detected > 0).then(|| row.correct as f64 / row.detected as f64);
            row
        })
        .collect()
}

// ------------------------------------------------------------ operating characteristics

/// A detector's first-alarm delays on fault runs at one operating point, in run order, each
/// `None` when the run was not detected within the deadline (a miss). Two detectors scored on
/// the same runs give delays in the same order: paired.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Delays {
    /// The deadline the runs were scored with, s: a miss counts as this in the censored
    /// statistics.
    pub deadline_s: f64,
    /// Per fault run: the delay of its detection, s, or `None` for a miss.
    pub delays_s: Vec<Option<f64>>,
}

impl Delays {
    /// The delays of the fault runs among `runs` (scored with `deadline_s`; nominal runs are
    /// ignored).
    pub fn from_scores<'a>(runs: impl IntoIterator<Item = &'a RunScore>, deadline_s: f64) -> Self {
        Delays {
            deadline_s,
            delays_s: runs
                .into_iter()
                .filter_map(|r| r.fault.as_ref())
                .map(|f| f.delay_s.filter(|_| f.detected))
                .collect(),
        }
    }

    /// The runs at `idx` (a bootstrap resample), in that order.
    pub fn resample(&self, idx: &[usize]) -> Delays {
        Delays {
            deadline_s: self.deadline_s,
            delays_s: idx
                .iter()
                .filter_map(|&i| self.delays_s.get(i).copied())
                .collect(),
        }
    }

    /// Runs.
    pub fn runs(&self) -> usize {
        self.delays_s.len()
    }

    /// Runs detected within the deadline.
    pub fn detected(&self) -> usize {
        self.delays_s.iter().flatten().count()
    }

    /// `detected / runs` (`None` for no run).
    pub fn detection_rate(&self) -> Option<f64> {
        (self.runs() > 0).then(|| self.detected() as f64 / self.runs() as f64)
    }

    /// Median delay over the detected runs (`None` when none was detected): it says how fast
    /// the detections came, not how many there were.
    pub fn median_detected(&self) -> Option<f64> {
        let mut v: Vec<f64> = self.delays_s.iter().flatten().copied().collect();
        v.sort_unstable_by(f64::total_cmp);
        crate::stats::quantile_sorted(&v, 0.5)
    }

    /// Each run's delay with a miss counted as the deadline.
    pub fn censored(&self) -> Vec<f64> {
        self.delays_s
            .iter()
            .map(|d| d.unwrap_or(self.deadline_s))
            .collect()
    }

    /// Mean delay with misses counted as the deadline (`None` for no run): a detector that
    /// misses pays the whole deadline for it.
    pub fn censored_mean(&self) -> Option<f64> {
        let c = self.censored();
        (!c.is_empty()).then(|| c.iter().sum::<f64>() / c.len() as f64)
    }

    /// Median delay with misses counted as the deadline (`None` for no run; the deadline
    /// when half the runs or more were missed).
    pub fn censored_median(&self) -> Option<f64> {
        let mut c = self.censored();
        c.sort_unstable_by(f64::total_cmp);
        crate::stats::quantile_sorted(&c, 0.5)
    }
}

/// Where an operating curve meets a false-alarm rate: between the points `lower` and `upper`
/// (indices into the curve, ordered by threshold scale), at `weight` from `lower` towards
/// `upper`. Values at the matched rate are interpolated linearly in the realised rate,
/// [`Matched::lerp`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Matched {
    /// The point at or above the rate (the lower threshold).
    pub lower: usize,
    /// The point at or below it.
    pub upper: usize,
    /// `0` at `lower`, `1` at `upper`.
    pub weight: f64,
    /// The realised rate at the match: the rate asked for, or below it when even the lowest
    /// threshold of the curve alarms less often.
    pub far_per_hour: f64,
}

impl Matched {
    /// `(1 − weight)·at_lower + weight·at_upper`.
    pub fn lerp(&self, at_lower: f64, at_upper: f64) -> f64 {
        if self.weight == 0.0 {
            at_lower
        } else {
            at_lower + self.weight * (at_upper - at_lower)
        }
    }

    /// `value` at the two points, interpolated (`None` when either is `None`).
    pub fn value(&self, value: impl Fn(usize) -> Option<f64>) -> Option<f64> {
        Some(self.lerp(value(self.lower)?, value(self.upper)?))
    }
}

/// Matches a false-alarm rate on an operating curve: `far_per_hour[i]` is the realised rate
/// at the curve's `i`-th threshold scale, scales increasing. The match is the crossing nearest
/// the highest thresholds: the last pair `i, i + 1` with `far[i] > rate ≥ far[i + 1]`,
/// interpolated. (A curve need not fall monotonically: a monitor whose thresholds are so low
/// that it stays in alarm raises fewer alarm *events*, not more, so the rate can fall again at
/// the low end of the curve, where every fault is missed; that crossing is not an operating
/// point.) When no point alarms more often than `rate`, the point with the largest realised
/// rate (the highest threshold among ties), at its own, lower rate. `None` when every point
/// alarms more often than `rate` (the detector cannot be run at that rate on this curve), for
/// an empty curve, a NaN in it, or a negative or non-finite rate.
///
/// ```
/// use infotwin::score::match_rate;
/// let far = [4.0, 2.0, 0.5, 0.0];
/// let m = match_rate(&far, 1.0).unwrap();
/// assert_eq!((m.lower, m.upper), (1, 2));
/// assert!((m.weight - 2.0 / 3.0).abs() < 1e-12);
/// assert!((m.lerp(10.0, 40.0) - 30.0).abs() < 1e-12);
/// // a curve that falls again at its lowest thresholds: the crossing near the top counts
/// let m = match_rate(&[0.8, 3.0, 1.5, 0.6], 1.0).unwrap();
/// assert_eq!((m.lower, m.upper), (2, 3));
/// assert!(match_rate(&far, 0.0).is_some());
/// assert!(match_rate(&[3.0, 2.0], 1.0).is_none());
/// ```
pub fn match_rate(far_per_hour: &[f64], rate: f64) -> Option<Matched> {
    if !(rate.is_finite() && rate >= 0.0) || far_per_hour.iter().any(|f| f.is_nan()) {
        return None;
    }
    let crossing = far_per_hour
        .windows(2)
        .enumerate()
        .rev()
        .find(|(_, w)| w[0] > rate && w[1] <= rate);
    if let Some((i, w)) = crossing {
        return Some(Matched {
            lower: i,
            upper: i + 1,
            weight: (w[0] - rate) / (w[0] - w[1]),
            far_per_hour: rate,
        });
    }
    if far_per_hour.iter().any(|&f| f > rate) {
        return None;
    }
    // every point at or below the rate: the loudest, the highest threshold among ties
    // (`max_by` keeps the last of equal maxima)
    let (i, &f) = far_per_hour
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    Some(Matched {
        lower: i,
        upper: i,
        weight: 0.0,
        far_per_hour: f,
    })
}

/// A detector on one fault at a matched false-alarm rate: detection within the deadline with
/// its Wilson interval, the median delay of the detected runs with its bootstrap interval,
/// and the censored mean delay (misses at the deadline) — each interpolated between the two
/// operating points of the match, intervals end by end.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AtMatchedRate {
    /// Detection rate within the deadline.
    pub detection_rate: Option<f64>,
    /// Its Wilson interval.
    pub detection_ci: Option<crate::stats::Interval>,
    /// Median delay over the detected runs, s.
    pub median_delay_s: Option<f64>,
    /// Its bootstrap interval.
    pub delay_ci: Option<crate::stats::Interval>,
    /// Mean delay with misses counted as the deadline, s.
    pub censored_mean_delay_s: Option<f64>,
    /// The realised false-alarm rate of the match, per hour.
    pub far_per_hour: f64,
    /// The threshold scale of the match (interpolated).
    pub scale: f64,
}

/// [`AtMatchedRate`] from a match on a curve, the curve's threshold scales and the delays at
/// each of its points (one fault), with `bootstrap` for the delay interval and its level for
/// the Wilson interval.
pub fn at_matched_rate(
    m: &Matched,
    scales: &[f64],
    delays: &[Delays],
    bootstrap: &crate::stats::Bootstrap,
) -> AtMatchedRate {
    let level = bootstrap.level;
    let wilson = |d: &Delays| crate::stats::wilson(d.detected() as f64, d.runs() as f64, level);
    let delay_ci =
        |d: &Delays| bootstrap.interval(d.runs(), |idx| d.resample(idx).median_detected());
    let (a, b) = (delays.get(m.lower), delays.get(m.upper));
    let both = |f: &dyn Fn(&Delays) -> Option<f64>| m.lerp(f(a?)?, f(b?)?).into();
    let both_ci =
        |f: &dyn Fn(&Delays) -> Option<crate::stats::Interval>| Some(f(a?)?.lerp(f(b?)?, m.weight));
    AtMatchedRate {
        detection_rate: both(&Delays::detection_rate),
        detection_ci: both_ci(&wilson),
        median_delay_s: both(&Delays::median_detected),
        delay_ci: both_ci(&delay_ci),
        censored_mean_delay_s: both(&Delays::censored_mean),
        far_per_hour: m.far_per_hour,
        scale: m.value(|i| scales.get(i).copied()).unwrap_or(f64::NAN),
    }
}

// ------------------------------------------------------------------------ the twin's side

/// Collects a twin's alarm events while it runs: feed it every [`TwinReport`] (after each
/// [`Twin::push`]). Each detection is an alarm with its cause and measure; each late
/// diagnosis is attached to the event of the alarm it explains.
#[derive(Clone, Debug, Default)]
pub struct TwinAlarms {
    alarms: Alarms,
}

impl TwinAlarms {
    /// A collector merging at `gap_s`.
    ///
    /// # Errors
    /// [`ScoreError::Gap`].
    pub fn new(gap_s: f64) -> Result<Self, ScoreError> {
        Ok(TwinAlarms {
            alarms: Alarms::new(gap_s)?,
        })
    }

    /// Takes in one cycle's report.
    pub fn observe(&mut self, report: &TwinReport) {
        self.observe_events(&report.detections, &report.diagnoses);
    }

    /// Takes in one cycle's detections and late diagnoses — what a
    /// [`runner::Cycle`](crate::runner::Cycle) carries (`cycle.detections`,
    /// `cycle.diagnoses`), in both the serial and the parallel mode.
    pub fn observe_events(&mut self, detections: &[Detection], diagnoses: &[LateDiagnosis]) {
        for d in detections {
            self.alarms.push(AlarmEvent {
                time_s: d.deviation.time_s,
                cause: Some(d.cause.name().to_string()),
                metric: Some(d.deviation.metric.name().to_string()),
                ..AlarmEvent::default()
            });
        }
        for l in diagnoses {
            self.alarms
                .attach_late(l.alarm_time_s, l.time_s, l.cause.name());
        }
    }

    /// The events so far.
    pub fn alarms(&self) -> &Alarms {
        &self.alarms
    }

    /// The events.
    pub fn into_alarms(self) -> Alarms {
        self.alarms
    }
}

/// [`fit::replay`](crate::fit::replay), then [`Twin::end_run`] — also on error.
fn replay(
    twin: &mut Twin,
    recording: &Recording,
    each: impl FnMut(usize, &Twin),
) -> Result<(), ScoreError> {
    let out = crate::fit::replay(twin, recording, each);
    twin.end_run();
    out.map_err(ScoreError::from)
}

/// Replays `recording` through `twin` and returns its merged alarm events (with the causes
/// named at the alarms and later). The twin should be at the start of a run (fresh, or after
/// [`Twin::end_run`]); the run is ended afterwards.
///
/// # Errors
/// [`ScoreError::Gap`], [`ScoreError::Recording`] for a malformed recording,
/// [`ScoreError::Channel`] when the twin refuses a cycle.
pub fn twin_alarms(
    twin: &mut Twin,
    recording: &Recording,
    gap_s: f64,
) -> Result<Alarms, ScoreError> {
    let mut col = TwinAlarms::new(gap_s)?;
    replay(twin, recording, |_, t| col.observe(t.report()))?;
    Ok(col.into_alarms())
}

/// The deviation signature ([`SignatureWindow`]) of the first alarm of `twin` on `recording`
/// raised at or after `from_s` (for a fault run, its onset): over `window_cycles` cycles from
/// that alarm's cycle on. `None` when no alarm is raised then or the recording ends before
/// the window is complete. The twin is replayed as in [`twin_alarms`].
///
/// # Errors
/// [`ScoreError::Signature`] for a bad `window_cycles`, and as [`twin_alarms`].
pub fn alarm_signature(
    twin: &mut Twin,
    recording: &Recording,
    from_s: f64,
    window_cycles: usize,
) -> Result<Option<Vec<f64>>, ScoreError> {
    let mut sig = FirstAlarmSignature::new(window_cycles, twin.channels().len(), from_s)?;
    replay(twin, recording, |_, t| sig.observe(t))?;
    Ok(sig.signature())
}

/// Collects, while a twin runs, the deviation signature ([`SignatureWindow`]) of its first
/// alarm raised at or after a time: feed it the twin after every push.
#[derive(Clone, Debug)]
pub struct FirstAlarmSignature {
    window: SignatureWindow,
    channels: usize,
    from_s: f64,
    started: bool,
}

impl FirstAlarmSignature {
    /// A collector over `window_cycles` cycles of a twin with `channels` channels, for the
    /// first alarm at or after `from_s`.
    ///
    /// # Errors
    /// [`ScoreError::Signature`] for a bad `window_cycles`.
    pub fn new(window_cycles: usize, channels: usize, from_s: f64) -> Result<Self, ScoreError> {
        Ok(FirstAlarmSignature {
            window: SignatureWindow::new(window_cycles, channels, 0.0)?,
            channels,
            from_s,
            started: false,
        })
    }

    /// Takes in the twin after one cycle.
    pub fn observe(&mut self, twin: &Twin) {
        let r = twin.report();
        if !self.started && r.time_s >= self.from_s && !r.detections.is_empty() {
            self.started = true;
            self.window.restart(self.channels, r.time_s);
        }
        if self.started {
            self.window
                .add(&ActiveDeviations::from_detectors(twin.detectors()));
        }
    }

    /// The signature, once its window is complete (`None` before, or without an alarm).
    pub fn signature(&self) -> Option<Vec<f64>> {
        (self.started && self.window.is_complete()).then(|| self.window.signature())
    }
}

/// Labelled training signatures from fault recordings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelledSignatures {
    /// `(expected cause, signature of the first alarm at or after the onset)`.
    pub samples: Vec<(Cause, Vec<f64>)>,
    /// Fault recordings without a usable sample: no cause label, a cause name that is not a
    /// [`Cause`], no alarm after the onset, or a window cut short by the recording's end.
    /// Nominal recordings are ignored (not counted).
    pub skipped: usize,
}

/// The signature of every labelled fault recording's first post-onset alarm, replayed through
/// `twin` one after the other (see [`alarm_signature`]).
///
/// # Errors
/// As [`alarm_signature`].
pub fn labelled_signatures(
    twin: &mut Twin,
    recordings: &[Recording],
    window_cycles: usize,
) -> Result<LabelledSignatures, ScoreError> {
    let mut out = LabelledSignatures::default();
    for rec in recordings {
        let Some(onset) = rec.labels.fault_onset_s else {
            continue;
        };
        let Some(cause) = rec.labels.cause.as_deref().and_then(cause_from_name) else {
            out.skipped += 1;
            continue;
        };
        match alarm_signature(twin, rec, onset, window_cycles)? {
            Some(sig) => out.samples.push((cause, sig)),
            None => out.skipped += 1,
        }
    }
    Ok(out)
}

/// Fits the learned diagnosis on labelled fault recordings replayed through `twin` (a
/// calibrated twin, e.g. the fitted one), with the signature window of `config`.
///
/// # Errors
/// As [`labelled_signatures`], and [`ScoreError::Signature`] when nothing usable is left.
pub fn fit_signature_diagnosis(
    twin: &mut Twin,
    recordings: &[Recording],
    config: SignatureSettings,
) -> Result<SignatureDiagnosis, ScoreError> {
    config.check()?;
    let l = labelled_signatures(twin, recordings, config.window_cycles)?;
    Ok(SignatureDiagnosis::fit(&l.samples, config)?)
}

/// The pipeline's last, optional stage: fits the learned diagnosis of `fitted` on labelled
/// fault recordings (each with `labels.cause` set to a [`Cause::name`]), replayed through the
/// twin `fitted` describes, and stores it in the file ([`FittedTwin::diagnosis`]), so that
/// [`Twin::from_fitted`] installs it. Returns what it stored.
///
/// # Errors
/// [`ScoreError::Replay`] when the fitted twin cannot be rebuilt or a recording replayed, and
/// as [`fit_signature_diagnosis`].
pub fn fit_diagnosis<'a>(
    fitted: &'a mut FittedTwin,
    faults: &[Recording],
    settings: SignatureSettings,
) -> Result<&'a FittedDiagnosis, ScoreError> {
    settings.check()?;
    let mut twin = Twin::from_fitted(fitted).map_err(FitError::from)?;
    let l = labelled_signatures(&mut twin, faults, settings.window_cycles)?;
    let model = SignatureDiagnosis::fit(&l.samples, settings)?;
    Ok(fitted.diagnosis.insert(FittedDiagnosis {
        runs: l.samples.len(),
        skipped: l.skipped,
        model,
    }))
}

//! Monitoring a log with a fitted twin and its error CUSUM: alarms, events, the series a
//! report draws.

use std::collections::BTreeMap;

use crate::fit::{replay, Labels};
use crate::score::{score_fault, Alarms};
use crate::twin::{Metric, Test, Twin, N_TESTS};

use super::align::{ExprQuality, Segment};
use super::fit::{Files, LogTwin};
use super::source::TimeSpec;
use super::LogError;

/// A labelled event of a log: a name and a time (s, on the log's clock).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogEvent {
    /// Its name.
    pub name: String,
    /// Its time, s.
    pub time_s: f64,
}

impl LogEvent {
    /// Parses `NAME@TIME`.
    ///
    /// # Errors
    /// [`LogError::Argument`] without a name or a finite time.
    pub fn parse(text: &str) -> Result<LogEvent, LogError> {
        match text.rsplit_once('@') {
            Some((n, t)) if !n.trim().is_empty() => match t.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(LogEvent {
                    name: n.trim().to_string(),
                    time_s: v,
                }),
                _ => Err(LogError::argument(
                    "event",
                    text,
                    "the time is not a finite number",
                )),
            },
            _ => Err(LogError::argument(
                "event",
                text,
                "expected NAME@TIME (seconds)",
            )),
        }
    }

    /// Reads an events CSV with columns `time_s` and `event` (or `name`).
    ///
    /// # Errors
    /// [`LogError`] naming the file, row and column.
    pub fn read_csv(path: &std::path::Path) -> Result<Vec<LogEvent>, LogError> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            file: file.clone(),
            source,
        })?;
        let header = super::csv::CsvTable::header(&file, &bytes)?;
        let name_col = if header.iter().any(|h| h == "event") {
            "event"
        } else {
            "name"
        };
        let cols = ["time_s".to_string(), name_col.to_string()];
        let t = super::csv::CsvTable::parse(&file, &bytes, &cols)?;
        let mut out = Vec::with_capacity(t.rows.len());
        for (r, (_, cells)) in t.rows.iter().enumerate() {
            let time_s = match cells[0].as_deref().map(str::parse::<f64>) {
                Some(Ok(v)) if v.is_finite() => v,
                _ => {
                    return Err(LogError::at(
                        &file,
                        t.at(r, 0),
                        "not a finite time in seconds",
                    ))
                }
            };
            let Some(name) = cells[1].clone() else {
                return Err(LogError::at(&file, t.at(r, 1), "empty event name"));
            };
            out.push(LogEvent { name, time_s });
        }
        Ok(out)
    }
}

/// One alarm, of either detector, as `alarms.jsonl` writes it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AlarmRecord {
    /// When, s (the log's clock).
    pub time_s: f64,
    /// The channel (for the error CUSUM: the channel of the `S` expression).
    pub channel: String,
    /// The measure: a twin metric (`psi`, …), or the `S` expression for the error CUSUM.
    pub measure: String,
    /// The twin's test (`magnitude`, `cusum`, `gradient`); `cusum` for the error CUSUM.
    pub test: String,
    /// `up` or `down`.
    pub direction: String,
    /// The standardised deviation when it fired.
    pub z: f64,
    /// The twin's diagnosed cause (`null` for the error CUSUM, which names none).
    pub cause: Option<String>,
    /// `twin` or `error_cusum`.
    pub detector: String,
}

/// The first alarm of a detector at or after an event.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FirstAlarm {
    /// Its time, s (`None`: no alarm after the event).
    pub time_s: Option<f64>,
    /// Seconds after the event.
    pub delay_s: Option<f64>,
    /// What the alarm named (the twin's cause).
    pub cause: Option<String>,
}

/// Per labelled event: the first alarm of each detector after it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EventResult {
    /// The event.
    pub event: LogEvent,
    /// The twin's first alarm at or after it.
    pub twin: FirstAlarm,
    /// The error CUSUM's first alarm at or after it.
    pub error_cusum: FirstAlarm,
    /// Whether a twin alarm was already raised (not yet cleared) at the event.
    pub twin_alarm_active_at_event: bool,
}

/// The per-cycle series of a monitored log, for the figure.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DetectSeries {
    /// Per channel, per cycle: ψ, Λψ, μψ (bits).
    pub metrics: Vec<[Vec<f64>; 3]>,
    /// Per channel, per test, per cycle: the largest detector statistic over the metrics
    /// divided by its threshold (an alarm fires above 1).
    pub ratio: Vec<[Vec<f64>; N_TESTS]>,
    /// Per cycle: the error CUSUM's largest statistic over its threshold.
    pub error_cusum_ratio: Vec<f64>,
}

/// What monitoring a log gave.
#[derive(Clone, Debug, PartialEq)]
pub struct LogDetection {
    /// The log (segment) monitored.
    pub segment: Segment,
    /// The time base.
    pub base: String,
    /// Rows (records) of the file.
    pub rows: usize,
    /// Rows rejected, by reason.
    pub rejected_rows: BTreeMap<String, usize>,
    /// Per expression: held, missing and skipped cells.
    pub quality: Vec<ExprQuality>,
    /// The log's time of each cycle, s.
    pub time_s: Vec<f64>,
    /// Cycles each twin channel skipped (a non-finite `S` or `A` value).
    pub skipped_cycles: Vec<(String, u64)>,
    /// Every alarm of both detectors, in time order.
    pub alarms: Vec<AlarmRecord>,
    /// The twin's alarms merged into events (alarms of one cycle are one).
    pub twin_events: Alarms,
    /// The error CUSUM's alarms merged into events (alarms of one cycle are one).
    pub error_cusum_events: Alarms,
    /// Per labelled event.
    pub events: Vec<EventResult>,
    /// The series for the figure.
    pub series: DetectSeries,
    /// Per cycle: whether any twin channel's alarm is raised.
    pub twin_active: Vec<bool>,
}

/// The first alarm of `alarms` at or after `t_s`.
fn first_after(alarms: &Alarms, t_s: f64) -> Result<FirstAlarm, LogError> {
    let f = score_fault(alarms, t_s, f64::INFINITY)?;
    let cause = f
        .alarm_time_s
        .and_then(|t| alarms.events().iter().find(|e| e.time_s == t))
        .and_then(|e| e.late_cause.clone().or_else(|| e.cause.clone()));
    Ok(FirstAlarm {
        time_s: f.alarm_time_s,
        delay_s: f.delay_s,
        cause,
    })
}

/// Monitors `segment` of a log with `fitted`: the log is aligned as the fit's was (its `time`
/// spec unless `time` overrides the column), replayed through [`Twin::from_fitted`] and the
/// error CUSUM; alarms are placed on the log's own clock. `progress(done, total)` is called
/// every 1024 cycles and at the end.
///
/// # Errors
/// [`LogError`]: an unreadable or malformed log, a column the twin needs missing from it, a
/// log whose time base runs at another period than the fit's (more than 25 % off), the twin
/// refusing the file.
pub fn detect_log(
    fitted: &LogTwin,
    segment: &Segment,
    time: Option<&TimeSpec>,
    events: &[LogEvent],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<LogDetection, LogError> {
    let layout = &fitted.log.layout;
    let time = time.unwrap_or(&fitted.log.time);
    let aligned = Files::default().aligned(layout, segment, time)?;
    let dt_s = fitted.twin.dt_s;
    let observed = aligned.median_dt_s();
    if observed.is_finite() && ((observed - dt_s) / dt_s).abs() > 0.25 {
        return Err(LogError::Mismatch {
            file: segment.file.clone(),
            message: format!(
                "the log's time base '{}' runs at a median interval of {} s, the twin was \
                 fitted at dt = {dt_s} s (windows and lags would mean other times)",
                aligned.base,
                super::round_significant(observed, 6)
            ),
        });
    }
    let labels = Labels {
        scenario: segment.text(),
        ..Labels::default()
    };
    let rec = layout.recording(&aligned, dt_s, labels)?;
    let clock = &aligned.time_s;
    let n = rec.len();
    let mut twin = Twin::from_fitted(&fitted.twin)?;
    let baseline = fitted.twin.baseline();
    let names: Vec<String> = fitted
        .twin
        .channels
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let nc = names.len();
    let mut series = DetectSeries {
        metrics: vec![Default::default(); nc],
        ratio: vec![Default::default(); nc],
        error_cusum_ratio: Vec::new(),
    };
    let mut alarms = Vec::new();
    let mut twin_active = Vec::with_capacity(n);
    let mut twin_times = Vec::new();
    let mut late: Vec<(f64, f64, String)> = Vec::new();
    let at = |k: usize| clock.get(k).copied().unwrap_or(f64::NAN);
    replay(&mut twin, &rec, |k, t| {
        let r = t.report();
        for (c, m) in r.metrics.iter().enumerate().take(nc) {
            for (j, v) in [m.psi, m.asymmetry, m.memory].into_iter().enumerate() {
                series.metrics[c][j].push(v);
            }
        }
        for (c, det) in t.detectors().iter().enumerate().take(nc) {
            let th = &baseline.channels[c].thresholds;
            for test in Test::ALL {
                let mut best = f64::NAN;
                for m in Metric::ALL {
                    let v = det.statistics()[m.index()][test.index()];
                    if let Some(h) = th[m.index()][test.index()].filter(|h| *h > 0.0) {
                        if v.is_finite() {
                            best = best.max(v / h);
                        }
                    }
                }
                series.ratio[c][test.index()].push(best);
            }
        }
        for d in &r.detections {
            let dv = d.deviation;
            alarms.push(AlarmRecord {
                time_s: at(k),
                channel: names.get(dv.channel).cloned().unwrap_or_default(),
                measure: dv.metric.name().to_string(),
                test: dv.test.name().to_string(),
                direction: dv.direction.name().to_string(),
                z: dv.z,
                cause: Some(d.cause.name().to_string()),
                detector: "twin".into(),
            });
            twin_times.push((
                at(k),
                d.cause.name().to_string(),
                dv.metric.name().to_string(),
            ));
        }
        for l in &r.diagnoses {
            // the twin's clock is cycle × dt: back to the log's
            let idx = |s: f64| (s / dt_s).round() as usize;
            late.push((at(idx(l.alarm_time_s)), at(k), l.cause.name().to_string()));
        }
        twin_active.push(r.signals.iter().any(|s| s.alarm));
        if k % 1024 == 1023 {
            progress(k + 1, n);
        }
    })?;
    let skipped_cycles = twin
        .channels()
        .iter()
        .map(|c| (c.spec().name.clone(), c.rejected()))
        .collect();
    let mut twin_events = Alarms::merge(
        twin_times
            .into_iter()
            .map(|(t, cause, metric)| crate::score::AlarmEvent {
                time_s: t,
                cause: Some(cause),
                metric: Some(metric),
                ..Default::default()
            }),
        0.0,
    )?;
    for (a, t, c) in late {
        twin_events.attach_late(a, t, &c);
    }
    let mut cusum_times = Vec::new();
    if let Some(ec) = &fitted.twin.error_cusum {
        let run = ec.run(&rec)?;
        for a in &run.alarms {
            let s = &ec.signals[a.signal];
            let measure = layout.inputs.get(s.feature).cloned().unwrap_or_default();
            alarms.push(AlarmRecord {
                time_s: at(a.cycle),
                channel: s.channel.clone(),
                measure,
                test: "cusum".into(),
                direction: a.direction.name().to_string(),
                z: a.z,
                cause: None,
                detector: "error_cusum".into(),
            });
            cusum_times.push(at(a.cycle));
        }
        series.error_cusum_ratio = run.ratio;
    }
    let error_cusum_events = Alarms::from_times(&cusum_times, 0.0)?;
    alarms.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    let mut results = Vec::with_capacity(events.len());
    for e in events {
        let k = clock.partition_point(|&t| t < e.time_s);
        results.push(EventResult {
            event: e.clone(),
            twin: first_after(&twin_events, e.time_s)?,
            error_cusum: first_after(&error_cusum_events, e.time_s)?,
            twin_alarm_active_at_event: k > 0 && twin_active.get(k - 1).copied().unwrap_or(false),
        });
    }
    progress(n, n);
    Ok(LogDetection {
        segment: segment.clone(),
        base: aligned.base.clone(),
        rows: aligned.rows,
        rejected_rows: aligned.rejected_rows.clone(),
        quality: aligned.quality.clone(),
        time_s: aligned.time_s.clone(),
        skipped_cycles,
        alarms,
        twin_events,
        error_cusum_events,
        events: results,
        series,
        twin_active,
    })
}

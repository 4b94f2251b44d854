//! The outputs of `detect`: `alarms.jsonl`, `summary.json`, `report.svg` and `report.html`,
//! each written to a temporary name and renamed once all are written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::fit::{CalibrationRecord, DataUse, VerificationRecord};
use crate::report::{Figure, HtmlPage, HtmlTable, Marker, Panel, Series};
use crate::twin::Test;

use super::align::ExprQuality;
use super::detect::{EventResult, LogDetection};
use super::fit::LogTwin;
use super::LogError;

/// Writes every `(path, bytes)` to a temporary name beside it, then renames them all: on a
/// failure the temporary files, and the outputs already renamed, are removed — no partial
/// file and no partial set of outputs is left.
///
/// # Errors
/// [`LogError::Io`] naming the file.
pub fn write_atomically(files: &[(PathBuf, Vec<u8>)]) -> Result<(), LogError> {
    let tmp = |p: &Path| {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        p.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
    };
    let io = |p: &Path, source| LogError::Io {
        file: p.display().to_string(),
        source,
    };
    let mut written: Vec<PathBuf> = Vec::new();
    let cleanup = |w: &[PathBuf]| {
        for p in w {
            let _ = std::fs::remove_file(p);
        }
    };
    for (path, bytes) in files {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Err(e) = std::fs::create_dir_all(dir) {
                cleanup(&written);
                return Err(io(dir, e));
            }
        }
        let t = tmp(path);
        if let Err(e) = std::fs::write(&t, bytes) {
            let _ = std::fs::remove_file(&t);
            cleanup(&written);
            return Err(io(path, e));
        }
        written.push(t);
    }
    for (i, ((path, _), t)) in files.iter().zip(&written).enumerate() {
        if let Err(e) = std::fs::rename(t, path) {
            // the outputs renamed so far go too: no partial set of outputs is left
            let done: Vec<PathBuf> = files[..i].iter().map(|f| f.0.clone()).collect();
            cleanup(&done);
            cleanup(&written[i..]);
            return Err(io(path, e));
        }
    }
    Ok(())
}

/// The fitted file's provenance, as `summary.json` reports it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Provenance {
    /// The fitted-twin file.
    pub file: String,
    /// What the fit data were.
    pub data_tag: String,
    /// Control period, s.
    pub dt_s: f64,
    /// Target false alarms per hour.
    pub far_per_hour: f64,
    /// Learning data.
    pub learning: DataUse,
    /// Calibration data.
    pub calibration: CalibrationRecord,
    /// The twin's verification.
    pub verification: VerificationRecord,
    /// The error CUSUM's threshold (σ) and verification, if the file has one.
    pub error_cusum_threshold: Option<f64>,
    /// The error CUSUM's verification.
    pub error_cusum_verification: Option<VerificationRecord>,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectSummary {
    /// The log (segment) monitored.
    pub log: String,
    /// Rows (records) of the file.
    pub rows: usize,
    /// Rows rejected, total.
    pub rejected_rows: usize,
    /// Rows rejected, by reason.
    pub rejected_by_reason: BTreeMap<String, usize>,
    /// Cycles monitored (base times in the segment).
    pub cycles: usize,
    /// The time base.
    pub time_base: String,
    /// Base times at which some expression held an earlier value, summed over expressions.
    pub held_samples: usize,
    /// Per expression: held, missing and skipped cells.
    pub expressions: Vec<ExprQuality>,
    /// Cycles each twin channel skipped for a non-finite value.
    pub skipped_cycles: BTreeMap<String, u64>,
    /// Alarms the twin raised.
    pub alarms: usize,
    /// Alarms the error CUSUM raised (alarms of several signals in one cycle count once).
    pub classical_alarms: usize,
    /// The fitted file's provenance.
    pub fitted: Provenance,
    /// Per labelled event: the first alarm of each detector at or after it.
    pub events: Vec<EventResult>,
}

impl DetectSummary {
    /// The summary of `det`, monitored with `fitted` (read from `file`).
    pub fn new(det: &LogDetection, fitted: &LogTwin, file: &str) -> Self {
        let t = &fitted.twin;
        DetectSummary {
            log: det.segment.text(),
            rows: det.rows,
            rejected_rows: det.rejected_rows.values().sum(),
            rejected_by_reason: det.rejected_rows.clone(),
            cycles: det.time_s.len(),
            time_base: det.base.clone(),
            held_samples: det.quality.iter().map(|q| q.held).sum(),
            expressions: det.quality.clone(),
            skipped_cycles: det.skipped_cycles.iter().cloned().collect(),
            alarms: det.twin_events.len(),
            classical_alarms: det.error_cusum_events.len(),
            fitted: Provenance {
                file: file.to_string(),
                data_tag: t.data_tag.clone(),
                dt_s: t.dt_s,
                far_per_hour: t.far_per_hour,
                learning: t.learning,
                calibration: t.calibration,
                verification: t.verification,
                error_cusum_threshold: t.error_cusum.as_ref().map(|e| e.threshold),
                error_cusum_verification: t.error_cusum.as_ref().map(|e| e.verification),
            },
            events: det.events.clone(),
        }
    }
}

/// Points per series in `report.svg` at most: a longer log is drawn in buckets of
/// consecutive cycles, each at its first time with the largest value of the bucket (the
/// extremes, where alarms are, stay visible), and markers of one bucket drawn once.
pub const FIGURE_POINTS: usize = 2000;

/// `xs` in `n` buckets: each bucket's largest finite value (NaN when it has none).
fn bucket_max(xs: &[f64], n: usize) -> Vec<f64> {
    let per = xs.len().div_ceil(n.max(1)).max(1);
    xs.chunks(per)
        .map(|c| {
            c.iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(f64::NAN, f64::max)
        })
        .collect()
}

/// `report.svg`: per channel ψ, Λψ, μψ and the detector statistics over their thresholds,
/// then the error CUSUM over its threshold; twin alarms, CUSUM alarms and events marked. At
/// most [`FIGURE_POINTS`](crate::logs::FIGURE_POINTS) points per series.
///
/// # Errors
/// [`LogError::Report`] when the figure cannot be drawn.
pub fn figure(det: &LogDetection, fitted: &LogTwin) -> Result<String, LogError> {
    let n = FIGURE_POINTS;
    let per = det.time_s.len().div_ceil(n).max(1);
    let t: Vec<f64> = det.time_s.iter().step_by(per).copied().collect();
    let cut = |xs: &[f64]| bucket_max(xs, n);
    let one = vec![1.0; t.len()];
    // one marker per bucket: its first time
    let bucket_of = |time: f64| det.time_s.partition_point(|&x| x < time) / per;
    let mut seen = std::collections::BTreeSet::new();
    let mut marker = |m: Marker| {
        seen.insert((m.kind as u8, bucket_of(m.time_s)))
            .then_some(m)
    };
    let mut fig = Figure::new(t)
        .time_label("log time [s]")
        .size(1100, 230)
        .from_first_time()
        .legend_left();
    for (c, ch) in fitted.twin.channels.iter().enumerate() {
        let [psi, asym, mem] = &det.series.metrics[c];
        fig = fig.panel(
            Panel::new(format!("{}: metrics", ch.name), "bits")
                .series(Series::new("psi", cut(psi)))
                .series(Series::new("asymmetry", cut(asym)))
                .series(Series::new("memory", cut(mem))),
        );
        let mut p = Panel::new(
            format!(
                "{}: detector statistic / threshold (alarm above 1)",
                ch.name
            ),
            "ratio",
        )
        .y_min(0.0);
        for test in Test::ALL {
            p = p.series(Series::new(
                test.name(),
                cut(&det.series.ratio[c][test.index()]),
            ));
        }
        fig = fig.panel(p.series(Series::new("threshold", one.clone()).colour([0, 0, 0])));
    }
    if !det.series.error_cusum_ratio.is_empty() {
        fig = fig.panel(
            Panel::new(
                "error CUSUM: statistic / threshold (alarm above 1)",
                "ratio",
            )
            .series(Series::new(
                "error CUSUM",
                cut(&det.series.error_cusum_ratio),
            ))
            .series(Series::new("threshold", one).colour([0, 0, 0]))
            .y_min(0.0),
        );
    }
    let markers: Vec<Marker> = det
        .twin_events
        .events()
        .iter()
        .map(|e| Marker::detection(e.time_s))
        .chain(
            det.error_cusum_events
                .times()
                .into_iter()
                .map(Marker::classical),
        )
        .chain(det.events.iter().map(|e| Marker::event(e.event.time_s)))
        .filter_map(&mut marker)
        .collect();
    Ok(fig.markers(markers).render_svg()?)
}

/// One line on a twin's (or CUSUM's) verification: skipped, or what it saw.
pub fn verification_text(v: &VerificationRecord) -> String {
    if v.skipped {
        "verification skipped: the thresholds are unverified".to_string()
    } else {
        format!(
            "verified on {} run(s), {:.3} h: {} alarm(s), {} allowed, factor {:.3}",
            v.runs, v.hours, v.alarms, v.allowed_alarms, v.factor
        )
    }
}

/// An `item | value` table.
fn items(caption: &str, rows: Vec<(&str, String)>) -> HtmlTable {
    HtmlTable {
        caption: caption.into(),
        header: vec!["item".into(), "value".into()],
        rows: rows
            .into_iter()
            .map(|(k, v)| vec![k.to_string(), v])
            .collect(),
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "none".to_string(), |x| format!("{x:.3}{unit}"))
}

/// `report.html`: the summary, the events against both detectors, the channels, the fit's
/// provenance, the data quality, every alarm, and the figure inline.
pub fn html(summary: &DetectSummary, fitted: &LogTwin, svg: &str, det: &LogDetection) -> String {
    let s = summary;
    let rejected = if s.rejected_by_reason.is_empty() {
        "0".to_string()
    } else {
        let why: Vec<String> = (s.rejected_by_reason.iter())
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        format!("{} ({})", s.rejected_rows, why.join(", "))
    };
    let overview = items(
        "Summary",
        vec![
            ("log", s.log.clone()),
            ("rows", s.rows.to_string()),
            ("rejected rows", rejected),
            ("cycles monitored", s.cycles.to_string()),
            ("time base", s.time_base.clone()),
            ("held samples", s.held_samples.to_string()),
            ("twin alarms", s.alarms.to_string()),
            ("error CUSUM alarms", s.classical_alarms.to_string()),
            ("fitted twin", s.fitted.file.clone()),
        ],
    );
    let events = HtmlTable {
        caption: "Events: first alarm of each detector at or after".into(),
        header: [
            "event",
            "at (s)",
            "twin first alarm (s)",
            "twin delay (s)",
            "twin cause",
            "twin alarm already raised",
            "error CUSUM first alarm (s)",
            "error CUSUM delay (s)",
        ]
        .map(String::from)
        .to_vec(),
        rows: s
            .events
            .iter()
            .map(|e| {
                vec![
                    e.event.name.clone(),
                    format!("{:.3}", e.event.time_s),
                    opt(e.twin.time_s, ""),
                    opt(e.twin.delay_s, ""),
                    e.twin.cause.clone().unwrap_or_else(|| "none".into()),
                    if e.twin_alarm_active_at_event {
                        "yes"
                    } else {
                        "no"
                    }
                    .into(),
                    opt(e.error_cusum.time_s, ""),
                    opt(e.error_cusum.delay_s, ""),
                ]
            })
            .collect(),
    };
    let channels = HtmlTable {
        caption: "Channels".into(),
        header: ["channel", "S", "A", "lag", "window"]
            .map(String::from)
            .to_vec(),
        rows: fitted
            .log
            .layout
            .channels
            .iter()
            .zip(&fitted.twin.channels)
            .map(|(c, f)| {
                vec![
                    c.name.clone(),
                    c.s.join(", "),
                    c.a.join(", "),
                    c.lag.to_string(),
                    f.window.to_string(),
                ]
            })
            .collect(),
    };
    let f = &s.fitted;
    let provenance = items(
        "Fitted twin",
        vec![
            ("data", f.data_tag.clone()),
            ("dt (s)", f.dt_s.to_string()),
            ("false alarms per hour (target)", f.far_per_hour.to_string()),
            (
                "learning",
                format!("{} run(s), {:.4} h", f.learning.runs, f.learning.hours),
            ),
            (
                "calibration",
                format!(
                    "{} run(s), {:.4} h, {} blocks",
                    f.calibration.runs, f.calibration.hours, f.calibration.blocks
                ),
            ),
            ("twin", verification_text(&f.verification)),
            (
                "error CUSUM threshold (σ)",
                opt(f.error_cusum_threshold, ""),
            ),
            (
                "error CUSUM",
                f.error_cusum_verification
                    .as_ref()
                    .map_or_else(|| "none".into(), verification_text),
            ),
        ],
    );
    let quality = HtmlTable {
        caption: "Data quality per expression".into(),
        header: [
            "expression",
            "held",
            "missing",
            "empty cells",
            "NaN/inf cells",
        ]
        .map(String::from)
        .to_vec(),
        rows: s
            .expressions
            .iter()
            .map(|q| {
                vec![
                    q.expr.clone(),
                    q.held.to_string(),
                    q.missing.to_string(),
                    q.empty_cells.to_string(),
                    q.non_finite_cells.to_string(),
                ]
            })
            .collect(),
    };
    let alarms = HtmlTable {
        caption: "Alarms".into(),
        header: [
            "time (s)",
            "detector",
            "channel",
            "measure",
            "test",
            "direction",
            "z",
            "cause",
        ]
        .map(String::from)
        .to_vec(),
        rows: det
            .alarms
            .iter()
            .map(|a| {
                vec![
                    format!("{:.3}", a.time_s),
                    a.detector.clone(),
                    a.channel.clone(),
                    a.measure.clone(),
                    a.test.clone(),
                    a.direction.clone(),
                    format!("{:.2}", a.z),
                    a.cause.clone().unwrap_or_default(),
                ]
            })
            .collect(),
    };
    HtmlPage::new(format!("infotwin detect: {}", s.log))
        .paragraph(
            "The twin (entanglement metrics against a fitted baseline) and the classical error \
             CUSUM on the same S expressions, calibrated to the same false-alarm rate on the \
             same nominal data. Orange: twin alarms; blue-grey: error CUSUM alarms; black: \
             labelled events.",
        )
        .table(overview)
        .table(events)
        .svg("figure", svg)
        .table(channels)
        .table(provenance)
        .table(quality)
        .table(alarms)
        .render()
}

/// Writes the four outputs of `detect` to `dir` (atomically, see [`write_atomically`]).
///
/// # Errors
/// [`LogError::Io`], [`LogError::Report`].
pub fn write_outputs(
    dir: &Path,
    det: &LogDetection,
    fitted: &LogTwin,
    fitted_file: &str,
) -> Result<DetectSummary, LogError> {
    let summary = DetectSummary::new(det, fitted, fitted_file);
    let mut jsonl = String::new();
    for a in &det.alarms {
        let line = serde_json::to_string(a).map_err(crate::report::ReportError::from)?;
        jsonl.push_str(&line);
        jsonl.push('\n');
    }
    let svg = figure(det, fitted)?;
    let page = html(&summary, fitted, &svg, det);
    let json = crate::report::to_json_pretty(&summary)?;
    write_atomically(&[
        (dir.join("alarms.jsonl"), jsonl.into_bytes()),
        (dir.join("summary.json"), json.into_bytes()),
        (dir.join("report.svg"), svg.into_bytes()),
        (dir.join("report.html"), page.into_bytes()),
    ])?;
    Ok(summary)
}

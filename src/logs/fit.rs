//! Fitting a twin (and its error CUSUM) on nominal logs, and the file that holds both with
//! the column expressions.

use std::collections::HashMap;
use std::path::Path;

use crate::fit::{
    fit, fit_error_cusum, FitData, FitFileError, FitSpec, FittedTwin, Labels, Recording,
    FITTED_VERSION,
};
use crate::metrics::EntropyEstimator;

use super::align::{align, base_times, Aligned, ExprQuality, Segment};
use super::layout::LogLayout;
use super::source::{LogFile, TimeSpec};
use super::LogError;

/// Format version of the `log` section of a fitted-twin file made from logs.
pub const LOG_SECTION_VERSION: u32 = 1;

/// What a fit on logs is asked for, beyond the channels.
#[derive(Clone, Debug, PartialEq)]
pub struct LogFitSettings {
    /// Quantile bins per feature.
    pub bins: u32,
    /// Window, cycles.
    pub window: usize,
    /// Entropy estimator.
    pub estimator: EntropyEstimator,
    /// Target false alarms per hour (twin and error CUSUM).
    pub far_per_hour: f64,
    /// Calibration block, in windows.
    pub block_windows: usize,
    /// Verify on held-out data (else the file records the thresholds as unverified).
    pub verify: bool,
    /// Least verification hours accepted (`None`: the rule of three, 3 / rate).
    pub min_verification_hours: Option<f64>,
    /// Fractions of each nominal segment for learning, calibration and verification, in
    /// time order (used when no explicit calibration segments are given).
    pub split: [f64; 3],
    /// Control period, s; `None`: the median interval of the nominal time base.
    pub dt_s: Option<f64>,
    /// Reference value of the error CUSUM, in σ.
    pub cusum_drift: f64,
}

impl LogFitSettings {
    /// Defaults: 1 false alarm per hour, blocks of 3 windows, Miller–Madow, verification on,
    /// split 40 / 30 / 30 %, dt from the data, CUSUM reference 0.5 σ.
    pub fn new(bins: u32, window: usize) -> Self {
        LogFitSettings {
            bins,
            window,
            estimator: EntropyEstimator::MillerMadow,
            far_per_hour: 1.0,
            block_windows: 3,
            verify: true,
            min_verification_hours: None,
            split: [0.4, 0.3, 0.3],
            dt_s: None,
            cusum_drift: 0.5,
        }
    }
}

/// The nominal data of a fit on logs: segments by role. When `calibration` is empty, each
/// `nominal` segment is cut in time by [`LogFitSettings::split`]; else the `nominal` segments
/// are for learning (edges and baseline), and `verification` holds the held-out segments.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NominalLogs {
    /// Nominal segments.
    pub nominal: Vec<Segment>,
    /// Explicit calibration segments.
    pub calibration: Vec<Segment>,
    /// Explicit verification segments.
    pub verification: Vec<Segment>,
}

/// One segment used by a fit: its role, span and what the alignment did.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegmentUse {
    /// `"learning"`, `"calibration"` or `"verification"`.
    pub role: String,
    /// The file.
    pub file: String,
    /// First and last base time, s.
    pub span_s: [f64; 2],
    /// Cycles.
    pub cycles: usize,
    /// The time base.
    pub base: String,
    /// Per expression: held, missing and skipped cells.
    pub quality: Vec<ExprQuality>,
}

/// The `log` section of a fitted-twin file made from logs: how to turn a log into the twin's
/// inputs again.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogSection {
    /// [`LOG_SECTION_VERSION`].
    pub version: u32,
    /// The channels and their expressions.
    pub layout: LogLayout,
    /// The time column (CSV) or base topic, and its unit.
    pub time: TimeSpec,
    /// The median interval of the nominal time base, s (the fit's `dt_s` may be set apart
    /// from it).
    pub median_dt_s: f64,
    /// The segments used, by role.
    pub segments: Vec<SegmentUse>,
}

/// A fitted twin made from logs: the twin (with its error CUSUM) and the `log` section. One
/// JSON file: the [`FittedTwin`] keys at the top level (so [`FittedTwin::load`] reads it too),
/// plus `log`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogTwin {
    /// The fitted twin.
    #[serde(flatten)]
    pub twin: FittedTwin,
    /// The log section.
    pub log: LogSection,
}

#[derive(serde::Deserialize)]
struct Versions {
    version: u32,
    log: Option<LogVersion>,
}

#[derive(serde::Deserialize)]
struct LogVersion {
    version: u32,
}

impl LogTwin {
    /// Writes the file (to a temporary name, then renamed: a failure leaves no partial file).
    ///
    /// # Errors
    /// [`LogError::Io`], [`LogError::Report`].
    pub fn save(&self, path: &Path) -> Result<(), LogError> {
        let text = crate::report::to_json_pretty(self)?;
        super::write::write_atomically(&[(path.to_path_buf(), text.into_bytes())])
    }

    /// Reads a file written by [`save`](Self::save); the versions are checked first.
    ///
    /// # Errors
    /// [`LogError::FitFile`] for another twin version or a file that is not a fitted twin;
    /// [`LogError::Mismatch`] for a file without a `log` section (not fitted from logs) or
    /// with another section version.
    pub fn load(path: &Path) -> Result<LogTwin, LogError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LogError::Io {
            file: name.clone(),
            source,
        })?;
        let parse = |e: serde_json::Error| {
            LogError::FitFile(FitFileError::Parse {
                path: name.clone(),
                message: e.to_string(),
            })
        };
        let v: Versions = serde_json::from_str(&text).map_err(parse)?;
        if v.version != FITTED_VERSION {
            return Err(LogError::FitFile(FitFileError::Version {
                path: name,
                found: v.version,
                expected: FITTED_VERSION,
            }));
        }
        match v.log {
            None => {
                return Err(LogError::Mismatch {
                    file: name,
                    message: "a fitted twin without a 'log' section: it was not fitted from \
                              logs (fit one with `infotwin fit`)"
                        .into(),
                })
            }
            Some(l) if l.version != LOG_SECTION_VERSION => {
                return Err(LogError::Mismatch {
                    file: name,
                    message: format!(
                        "log section version {}, this build reads version {LOG_SECTION_VERSION}",
                        l.version
                    ),
                })
            }
            Some(_) => {}
        }
        let t: LogTwin = serde_json::from_str(&text).map_err(parse)?;
        // the twin's channels must be the layout's (a file edited by hand)
        let specs = t.log.layout.specs(
            t.twin.channels.first().map_or(1, |c| c.window),
            t.twin
                .channels
                .first()
                .map_or(EntropyEstimator::PlugIn, |c| c.estimator),
        );
        let mine: Vec<_> = t.twin.channels.iter().map(|c| c.spec()).collect();
        if specs != mine {
            return Err(LogError::Mismatch {
                file: name,
                message: "the twin's channels do not match the file's log section".into(),
            });
        }
        Ok(t)
    }
}

/// Opened files, each read once.
#[derive(Default)]
pub(crate) struct Files {
    open: HashMap<String, LogFile>,
}

impl Files {
    /// Aligns `layout`'s expressions over `seg` (whole files are read once and kept).
    pub(crate) fn aligned(
        &mut self,
        layout: &LogLayout,
        seg: &Segment,
        time: &TimeSpec,
    ) -> Result<Aligned, LogError> {
        if !self.open.contains_key(&seg.file) {
            let f = LogFile::open(Path::new(&seg.file))?;
            self.open.insert(seg.file.clone(), f);
        }
        let f = &self.open[&seg.file];
        let exprs = layout.resolve(f.name(), &|c| f.has(c))?;
        let mut columns: Vec<String> = Vec::new();
        for e in &exprs {
            for c in e.columns() {
                if !columns.iter().any(|x| x == c) {
                    columns.push(c.to_string());
                }
            }
        }
        let data = f.read(&columns, time)?;
        let (base_name, base) = base_times(&data, time.column.as_deref(), &exprs)?;
        align(&data, &exprs, &base_name, &base, seg)
    }
}

fn use_of(role: &str, a: &Aligned) -> SegmentUse {
    SegmentUse {
        role: role.to_string(),
        file: a.segment.file.clone(),
        span_s: [
            a.time_s.first().copied().unwrap_or(f64::NAN),
            a.time_s.last().copied().unwrap_or(f64::NAN),
        ],
        cycles: a.time_s.len(),
        base: a.base.clone(),
        quality: a.quality.clone(),
    }
}

/// Fits a twin on nominal logs: every segment is read and aligned, cut into roles, turned
/// into [`Recording`]s and fitted by [`fit::fit`](crate::fit::fit) (its verification and its
/// "needs N hours" errors included); the error CUSUM on the same `S` expressions is fitted on
/// the same roles to the same rate ([`fit_error_cusum`]) and stored in the twin.
///
/// # Errors
/// [`LogError`]: unreadable or malformed logs, unresolved expressions, bad settings, and the
/// fit's errors ([`crate::fit::FitError`]: too little calibration or verification data, with
/// the hours needed).
pub fn fit_logs(
    layout: &LogLayout,
    logs: &NominalLogs,
    time: &TimeSpec,
    settings: &LogFitSettings,
) -> Result<LogTwin, LogError> {
    if logs.nominal.is_empty() {
        return Err(LogError::argument(
            "nominal",
            "",
            "at least one --nominal log is needed",
        ));
    }
    let split = settings.split;
    if split.iter().any(|f| !(f.is_finite() && *f >= 0.0)) || split[0] <= 0.0 {
        return Err(LogError::argument(
            "split",
            &format!("{split:?}"),
            "fractions must be finite and >= 0, the learning one > 0",
        ));
    }
    let mut files = Files::default();
    let mut roles: [Vec<Aligned>; 3] = Default::default();
    for seg in &logs.nominal {
        let a = files.aligned(layout, seg, time)?;
        if !logs.calibration.is_empty() {
            roles[0].push(a);
            continue;
        }
        let (t0, t1) = (a.time_s[0], *a.time_s.last().unwrap_or(&a.time_s[0]));
        let total: f64 = if settings.verify {
            split.iter().sum()
        } else {
            split[0] + split[1]
        };
        let span = t1 - t0;
        let c1 = t0 + span * split[0] / total;
        let c2 = c1 + span * split[1] / total;
        roles[0].push(a.cut(f64::NEG_INFINITY, c1));
        roles[1].push(a.cut(c1, c2));
        if settings.verify {
            roles[2].push(a.cut(c2, f64::INFINITY));
        }
    }
    for seg in &logs.calibration {
        roles[1].push(files.aligned(layout, seg, time)?);
    }
    for seg in &logs.verification {
        roles[2].push(files.aligned(layout, seg, time)?);
    }
    // the period: given, or the median interval over the nominal data
    let mut intervals: Vec<f64> = roles
        .iter()
        .flatten()
        .flat_map(|a| a.time_s.windows(2).map(|w| w[1] - w[0]))
        .collect();
    intervals.sort_by(f64::total_cmp);
    // to 6 significant digits: a log's clock (µs stamps differenced at hundreds of seconds)
    // is not exact beyond that
    let median_dt_s = crate::stats::quantile_sorted(&intervals, 0.5)
        .map_or(f64::NAN, |d| super::round_significant(d, 6));
    let dt_s = settings.dt_s.unwrap_or(median_dt_s);
    let names = ["learning", "calibration", "verification"];
    let mut recs: [Vec<Recording>; 3] = Default::default();
    let mut segments = Vec::new();
    for (r, list) in roles.iter().enumerate() {
        for a in list.iter().filter(|a| !a.time_s.is_empty()) {
            let labels = Labels {
                scenario: format!("nominal {}", a.segment.text()),
                ..Labels::nominal(None)
            };
            recs[r].push(layout.recording(a, dt_s, labels)?);
            segments.push(use_of(names[r], a));
        }
    }
    let tag: Vec<String> = logs
        .nominal
        .iter()
        .chain(&logs.calibration)
        .chain(&logs.verification)
        .map(Segment::text)
        .collect();
    let [learning, calibration, verification] = recs;
    let spec = FitSpec {
        far_per_hour: settings.far_per_hour,
        block_windows: settings.block_windows,
        verify: settings.verify,
        min_verification_hours: settings.min_verification_hours,
        data_tag: tag.join(" "),
        ..FitSpec::new(
            dt_s,
            layout.specs(settings.window, settings.estimator),
            settings.bins,
        )
    };
    let data = FitData {
        edges: learning.clone(),
        learning,
        calibration,
        verification,
    };
    if spec.verify && data.verification.is_empty() {
        // nothing held out at all: say how much is needed (the fit would only say "none")
        return Err(crate::fit::FitError::TooLittleVerification {
            runs: 0,
            hours: 0.0,
            hours_needed: spec.verification_hours_needed(),
            runs_needed: None,
            far_per_hour: spec.far_per_hour,
        }
        .into());
    }
    let mut twin = fit(&spec, &data)?;
    twin.error_cusum = Some(fit_error_cusum(&spec, &data, settings.cusum_drift)?);
    Ok(LogTwin {
        twin,
        log: LogSection {
            version: LOG_SECTION_VERSION,
            layout: layout.clone(),
            time: time.clone(),
            median_dt_s,
            segments,
        },
    })
}

//! Output files of a closed-loop run (feature `report`): a CSV time series, the pieces of a
//! JSON summary, and an SVG figure of stacked panels.
//!
//! Nothing here knows about a particular plant: an example names its own columns, fills the
//! common [`RunSummary`], and chooses its own panels.
//!
//! | item | what |
//! |---|---|
//! | [`TimeSeries`] | named columns, rows of `f64` (length-checked), written as CSV with a fixed number format |
//! | [`Percentiles`], [`median`], [`percentile`] | median / p99 of a sample (linear interpolation) |
//! | [`TrackingStats`] | RMS, RMS after the fault, maximum of a tracking error |
//! | [`DetectionRecord`], [`AdaptationRecord`] | twin detections and parameter adaptations, as reported |
//! | [`RunSummary`] | the `summary.json` schema every example writes |
//! | [`RunRecorder`], [`health_warnings`] | collect a run's timings, detections, adaptations, alerts and injected faults from the runner's cycles (an [`Observer`](crate::runner::Observer)) |
//! | [`write_json`], [`to_json_pretty`] | pretty JSON with a final newline, for any `Serialize` value |
//! | [`Figure`], [`Panel`], [`Series`], [`Marker`] | panels over a shared time axis, with the fault time and markers |
//! | [`HtmlPage`], [`HtmlTable`] | one self-contained HTML page: tables and inline SVG, no external resource |
//! | [`ReportError`] | what can go wrong (i/o, JSON, plotting, mismatched lengths) |
//!
//! Writers produce the same bytes for the same data.
//!
//! ```
//! use infotwin::report::{write_json, Figure, Panel, Series, TimeSeries, TrackingStats};
//!
//! let dir = std::env::temp_dir().join(format!("infotwin-doc-report-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//!
//! let mut log = TimeSeries::new(vec!["t_s".into(), "error".into()]).with_decimals("t_s", 3)?;
//! for k in 0..50 {
//!     let t = k as f64 * 0.1;
//!     log.push([t, if t < 2.0 { 0.1 } else { 0.2 }])?;
//! }
//! log.write_csv(dir.join("timeseries.csv"))?;
//!
//! let (t, e) = (log.column("t_s").unwrap(), log.column("error").unwrap());
//! let stats = TrackingStats::from_series(&e, &t, Some(2.0))?;
//! assert!((stats.rmse_after_fault.unwrap() - 0.2).abs() < 1e-12);
//! write_json(dir.join("summary.json"), &stats)?;
//!
//! Figure::new(t)
//!     .panel(Panel::new("Tracking error", "|e| [m]").series(Series::new("error", e)).y_min(0.0))
//!     .fault_time_s(Some(2.0))
//!     .write_svg(dir.join("metrics.svg"))?;
//! std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), infotwin::report::ReportError>(())
//! ```

mod adaptation;
mod detection;
mod error;
mod figure;
mod html;
mod json;
mod marker;
mod panel;
mod percentiles;
mod recorder;
mod series;
mod summary;
mod timeseries;
mod tracking;

pub use adaptation::AdaptationRecord;
pub use detection::DetectionRecord;
pub use error::ReportError;
pub use figure::Figure;
pub use html::{escape_html, HtmlPage, HtmlTable};
pub use json::{to_json_pretty, write_json};
pub use marker::{Marker, MarkerKind};
pub use panel::Panel;
pub use percentiles::{median, percentile, Percentiles};
pub use recorder::{health_warnings, RunRecorder};
pub use series::Series;
pub use summary::{RunSummary, TwinCost};
pub use timeseries::TimeSeries;
pub use tracking::TrackingStats;

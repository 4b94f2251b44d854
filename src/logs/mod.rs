//! Flight and plant logs (feature `logs`): read them, fit a twin on the nominal parts, and
//! monitor another log against it and against the classical error CUSUM.
//!
//! ```text
//! log file ─ LogFile::open / read ─▶ LogData (timestamped columns)
//!          ─ align (hold latest, one time base) ─▶ Aligned (one value per expression per time)
//!          ─ LogLayout::recording ─▶ fit::Recording
//! nominal recordings ─ fit_logs (fit::fit + fit::fit_error_cusum) ─▶ LogTwin (one JSON file)
//! another log ─ detect_log (Twin::from_fitted, FittedErrorCusum::run) ─▶ LogDetection
//!             ─ write_outputs ─▶ alarms.jsonl, summary.json, report.svg, report.html
//! ```
//!
//! * **Formats.** CSV with a header row and a time column ([`TimeSpec`]); PX4 ULog (`.ulg`,
//!   feature `ulog`, columns `topic.field` and `topic.field[i]`, seconds from the log's
//!   first timestamp); ArduPilot DataFlash (`.bin`, feature `dataflash`, columns
//!   `MSG.Field`, seconds since boot).
//! * **Expressions.** A column, or the difference of two (`ATT_DesRoll-ATT_Roll`), either
//!   side possibly a number ([`Expr`]); a file is cut to `FILE@FROM:TO` ([`Segment`]).
//! * **Alignment.** Every expression is put onto one time base — the CSV rows, or the
//!   timestamps of the first `S` column's topic (another with [`TimeSpec::column`]) — by
//!   holding each column's latest sample at or before each base time, never a later one
//!   ([`align`]). Held samples, missing values (before a column's first sample), empty and
//!   NaN cells are counted per expression ([`ExprQuality`]); NaN and empty cells are skipped.
//! * **Errors** name the file, and the row, line and column where there is one
//!   ([`LogError`]): a time that goes backwards, a duplicated or missing column, a cell that
//!   is not a number, a twin file of another version, channels that do not match the file.
//! * **Outputs** are written to temporary names and renamed ([`write_atomically`]): a failed
//!   run leaves no partial file.

mod align;
mod csv;
#[cfg(feature = "dataflash")]
mod dataflash;
mod detect;
mod error;
mod expr;
mod fit;
mod layout;
mod source;
#[cfg(feature = "ulog")]
mod ulog;
mod write;

pub use align::{align, base_times, Aligned, ExprQuality, Segment};
pub use csv::CsvTable;
pub use detect::{
    detect_log, AlarmRecord, DetectSeries, EventResult, FirstAlarm, LogDetection, LogEvent,
};
pub use error::{At, LogError};
pub use expr::{Expr, Operand};
pub use fit::{
    fit_logs, LogFitSettings, LogSection, LogTwin, NominalLogs, SegmentUse, LOG_SECTION_VERSION,
};
pub use layout::{LogChannel, LogLayout};
pub use source::{LogData, LogFile, Series, TimeSpec};
pub use write::{
    figure, html, verification_text, write_atomically, write_outputs, DetectSummary, Provenance,
    FIGURE_POINTS,
};

/// `x` rounded to `digits` significant decimal digits (non-finite and zero unchanged).
pub(crate) fn round_significant(x: f64, digits: i32) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    let scale = 10f64.powi(digits - 1 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

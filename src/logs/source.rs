//! Log files as timestamped columns: CSV (a time column), PX4 ULog and ArduPilot DataFlash
//! (each topic with its own timestamps).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::csv::CsvTable;
#[cfg(any(feature = "ulog", feature = "dataflash"))]
use super::error::At;
use super::error::LogError;

/// How a CSV log's time column is read: its name and its unit.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TimeSpec {
    /// The time column of a CSV log (required there); for a ULog or DataFlash log, optional:
    /// the topic (or `topic.field`) whose timestamps form the time base.
    pub column: Option<String>,
    /// Seconds per unit of the time column (1 for seconds, 3600 for hours).
    pub unit_s: f64,
}

impl Default for TimeSpec {
    fn default() -> Self {
        TimeSpec {
            column: None,
            unit_s: 1.0,
        }
    }
}

impl TimeSpec {
    /// Seconds per unit named `s`, `ms`, `us`, `min` or `h`.
    ///
    /// # Errors
    /// [`LogError::Argument`] for another unit.
    pub fn unit(name: &str) -> Result<f64, LogError> {
        match name {
            "s" => Ok(1.0),
            "ms" => Ok(1e-3),
            "us" => Ok(1e-6),
            "min" => Ok(60.0),
            "h" => Ok(3600.0),
            _ => Err(LogError::argument(
                "time unit",
                name,
                "must be one of s, ms, us, min, h",
            )),
        }
    }
}

/// One column of a log: its samples (time, finite value), and the cells skipped.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Sample times, s, non-decreasing.
    pub times: Vec<f64>,
    /// Sample values (finite).
    pub values: Vec<f64>,
    /// Times of the empty cells (skipped).
    pub empty_at: Vec<f64>,
    /// Times of the NaN or infinite cells (skipped).
    pub non_finite_at: Vec<f64>,
}

impl Series {
    fn push(&mut self, t: f64, v: f64) {
        if v.is_finite() {
            self.times.push(t);
            self.values.push(v);
        } else {
            self.non_finite_at.push(t);
        }
    }
}

/// A log read into memory: its columns as timestamped [`Series`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogData {
    /// The file, as given.
    pub file: String,
    /// `"csv"`, `"ulog"` or `"dataflash"`.
    pub format: &'static str,
    /// Data rows (CSV) or records (binary logs) read.
    pub rows: usize,
    /// Rows that could not be placed in time, by reason (a CSV row with an empty or non-finite
    /// time cell).
    pub rejected_rows: BTreeMap<String, usize>,
    /// CSV: the time of every accepted row, s (the rows share one clock); `None` for a binary
    /// log, whose topics each have their own timestamps.
    pub clock: Option<Vec<f64>>,
    /// The clock's name (the CSV time column).
    pub clock_name: String,
    /// Every column read, by name.
    pub columns: HashMap<String, Series>,
}

/// A decoder of a binary log format.
type Decoder = fn(&Path) -> Result<LogData, LogError>;

#[cfg(feature = "ulog")]
const ULOG: Option<Decoder> = Some(super::ulog::read);
#[cfg(not(feature = "ulog"))]
const ULOG: Option<Decoder> = None;
#[cfg(feature = "dataflash")]
const DATAFLASH: Option<Decoder> = Some(super::dataflash::read);
#[cfg(not(feature = "dataflash"))]
const DATAFLASH: Option<Decoder> = None;

/// `path` decoded by `decoder`, or an error saying which feature the build lacks.
fn decode(
    path: &Path,
    decoder: Option<Decoder>,
    what: &str,
    feature: &str,
    otherwise: &str,
) -> Result<LogFile, LogError> {
    match decoder {
        Some(d) => d(path).map(LogFile::Binary),
        None => Err(LogError::file(
            &path.display().to_string(),
            format!(
                "{what}: this build cannot read it (build with feature `{feature}`{otherwise})"
            ),
        )),
    }
}

/// A log file opened for reading: its column names are known, its values are read for the
/// columns asked ([`LogFile::read`]).
#[derive(Debug)]
pub enum LogFile {
    /// A CSV file with a header row.
    Csv {
        /// The file.
        file: String,
        /// Its bytes.
        bytes: Vec<u8>,
        /// Its header.
        header: Vec<String>,
    },
    /// A binary log (ULog, DataFlash) decoded into every column.
    Binary(LogData),
}

impl LogFile {
    /// Opens a log: `.ulg` as PX4 ULog (feature `ulog`), `.bin` as ArduPilot DataFlash
    /// (feature `dataflash`), anything else as CSV with a header row.
    ///
    /// # Errors
    /// [`LogError::Io`]; [`LogError::File`] for an empty CSV, a binary log that does not
    /// decode, or a binary format this build was made without.
    pub fn open(path: &Path) -> Result<LogFile, LogError> {
        let file = path.display().to_string();
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "ulg" => return decode(path, ULOG, "a PX4 ULog file", "ulog", ""),
            "bin" => {
                let csv = ", or convert it to CSV: docs/LOGS.md";
                return decode(
                    path,
                    DATAFLASH,
                    "an ArduPilot DataFlash file",
                    "dataflash",
                    csv,
                );
            }
            _ => {}
        }
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            file: file.clone(),
            source,
        })?;
        let header = CsvTable::header(&file, &bytes)?;
        Ok(LogFile::Csv {
            file,
            bytes,
            header,
        })
    }

    /// The file's name, as given.
    pub fn name(&self) -> &str {
        match self {
            LogFile::Csv { file, .. } => file,
            LogFile::Binary(d) => &d.file,
        }
    }

    /// True when `column` is a column of the log.
    pub fn has(&self, column: &str) -> bool {
        match self {
            LogFile::Csv { header, .. } => header.iter().any(|h| h == column),
            LogFile::Binary(d) => d.columns.contains_key(column),
        }
    }

    /// Reads `columns` (and, for a CSV log, the time column `time.column`, required there);
    /// a binary log, decoded whole by [`open`](Self::open), is lent as it is.
    ///
    /// A CSV row whose time cell is empty or not finite is rejected (counted by reason); a
    /// time that is not a number, or earlier than the previous row's, is an error. In the
    /// other columns an empty cell and a NaN or infinite value are skipped (counted with their
    /// times); a cell that is not a number is an error.
    ///
    /// # Errors
    /// [`LogError`] naming the file, row, line and column.
    pub fn read(
        &self,
        columns: &[String],
        time: &TimeSpec,
    ) -> Result<std::borrow::Cow<'_, LogData>, LogError> {
        match self {
            // a binary log is decoded whole: every topic is there for the time base
            LogFile::Binary(d) => {
                if let Some(c) = columns.iter().find(|c| !d.columns.contains_key(*c)) {
                    return Err(LogError::file(
                        &d.file,
                        format!("no column '{c}' in the log"),
                    ));
                }
                Ok(std::borrow::Cow::Borrowed(d))
            }
            LogFile::Csv { file, bytes, .. } => {
                read_csv(file, bytes, columns, time).map(std::borrow::Cow::Owned)
            }
        }
    }
}

fn read_csv(
    file: &str,
    bytes: &[u8],
    columns: &[String],
    time: &TimeSpec,
) -> Result<LogData, LogError> {
    let Some(tcol) = time.column.clone() else {
        return Err(LogError::file(
            file,
            "a CSV log needs its time column named (--time COLUMN)",
        ));
    };
    let mut wanted = vec![tcol.clone()];
    wanted.extend(columns.iter().filter(|c| **c != tcol).cloned());
    let table = CsvTable::parse(file, bytes, &wanted)?;
    let mut data = LogData {
        file: file.to_string(),
        format: "csv",
        rows: table.rows.len(),
        clock_name: tcol,
        ..LogData::default()
    };
    let mut clock = Vec::with_capacity(table.rows.len());
    let mut series: Vec<Series> = vec![Series::default(); wanted.len()];
    let mut last: Option<(f64, usize)> = None;
    for (r, (_, cells)) in table.rows.iter().enumerate() {
        let t = match &cells[0] {
            None => {
                *data.rejected_rows.entry("time_empty".into()).or_insert(0) += 1;
                continue;
            }
            Some(cell) => match cell.parse::<f64>() {
                Ok(v) if v.is_finite() => v * time.unit_s,
                Ok(_) => {
                    *data
                        .rejected_rows
                        .entry("time_not_finite".into())
                        .or_insert(0) += 1;
                    continue;
                }
                Err(_) => {
                    return Err(LogError::at(
                        file,
                        table.at(r, 0),
                        format!("time '{cell}' is not a number"),
                    ))
                }
            },
        };
        if let Some((prev, pr)) = last {
            if t < prev {
                return Err(LogError::at(
                    file,
                    table.at(r, 0),
                    format!(
                        "time goes backwards: {} after {} at row {} (a log must be in time order)",
                        cells[0].as_deref().unwrap_or_default(),
                        prev / time.unit_s,
                        pr + 1
                    ),
                ));
            }
        }
        last = Some((t, r));
        clock.push(t);
        for (c, cell) in cells.iter().enumerate().skip(1) {
            match cell {
                None => series[c].empty_at.push(t),
                Some(cell) => {
                    let v = cell.parse::<f64>().map_err(|_| {
                        LogError::at(file, table.at(r, c), format!("'{cell}' is not a number"))
                    })?;
                    series[c].push(t, v);
                }
            }
        }
    }
    for (name, s) in wanted.into_iter().zip(series).skip(1) {
        data.columns.insert(name, s);
    }
    if columns.contains(&data.clock_name) {
        let s = Series {
            times: clock.clone(),
            values: clock.clone(),
            ..Series::default()
        };
        data.columns.insert(data.clock_name.clone(), s);
    }
    data.clock = Some(clock);
    Ok(data)
}

#[cfg(any(feature = "ulog", feature = "dataflash"))]
/// Builds a binary log's [`LogData`] from per-column samples in file order, checking that
/// each column's timestamps do not go backwards.
pub(crate) struct BinaryBuilder {
    data: LogData,
    /// Per column: the record number of its last sample (for messages).
    last_record: HashMap<String, u64>,
}

#[cfg(any(feature = "ulog", feature = "dataflash"))]
impl BinaryBuilder {
    pub(crate) fn new(file: &str, format: &'static str) -> Self {
        BinaryBuilder {
            data: LogData {
                file: file.to_string(),
                format,
                ..LogData::default()
            },
            last_record: HashMap::new(),
        }
    }

    /// One sample of `column` at `t` (s), from record `record` (1-based).
    pub(crate) fn push(
        &mut self,
        column: &str,
        t: f64,
        v: f64,
        record: u64,
    ) -> Result<(), LogError> {
        let s = self.data.columns.entry(column.to_string()).or_default();
        let prev = s.times.last().copied();
        if let Some(prev) = prev.filter(|&p| t < p) {
            let at = At {
                row: record,
                line: 0,
                column: column.to_string(),
            };
            let was = self.last_record.get(column).copied().unwrap_or(0);
            return Err(LogError::at(
                &self.data.file,
                at,
                format!(
                    "timestamp goes backwards: {t} s after {prev} s (record {was}); a log must \
                     be in time order"
                ),
            ));
        }
        s.push(t, v);
        self.last_record.insert(column.to_string(), record);
        Ok(())
    }

    pub(crate) fn finish(mut self, records: usize) -> LogData {
        self.data.rows = records;
        self.data
    }
}

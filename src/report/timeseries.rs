use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use super::ReportError;

/// A time-series log: named columns and rows of `f64`, written as CSV with a fixed number
/// format.
///
/// Every row has exactly one value per column; [`push`](Self::push) rejects a row of the
/// wrong length with [`ReportError::RowLength`]. Column names are free text; nothing
/// requires a time column, but by convention the first column is the time.
///
/// # CSV format
///
/// [`write_csv`](Self::write_csv) writes
/// * a header line: the column names, separated by `,` (a name that contains `,`, `"`, a
///   carriage return or a newline is quoted RFC 4180 style: in `"…"`, with `"` doubled);
/// * one line per row: each value in fixed-point notation with the column's number of
///   decimals (6 unless set with [`with_decimals`](Self::with_decimals)), rounded to
///   nearest — Rust's `format!("{:.N}", v)`, never an exponent, `-` for negatives
///   (including `-0.000000` for small negatives); NaN is written as `NaN`, infinities as
///   `inf` and `-inf`;
/// * `,` between fields and `\n` after every line (the last included), no trailing spaces.
///
/// The same data always gives the same bytes. `NaN`, `inf` and `-inf` parse back with
/// `str::parse::<f64>`.
///
/// # Example
///
/// ```
/// use infotwin::report::TimeSeries;
///
/// let mut log = TimeSeries::new(vec!["t_s".into(), "error".into()]).with_decimals("t_s", 3)?;
/// log.push([0.0, 0.25])?;
/// log.push(vec![0.02, f64::NAN])?;
/// assert!(log.push([0.04]).is_err()); // one value short
///
/// let path = std::env::temp_dir().join(format!("infotwin-doc-ts-{}.csv", std::process::id()));
/// log.write_csv(&path)?;
/// let text = std::fs::read_to_string(&path)?;
/// assert_eq!(text, "t_s,error\n0.000,0.250000\n0.020,NaN\n");
/// std::fs::remove_file(&path)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TimeSeries {
    columns: Vec<String>,
    decimals: Vec<usize>,
    rows: Vec<Vec<f64>>,
}

impl TimeSeries {
    /// Decimals of a column unless set otherwise.
    pub const DEFAULT_DECIMALS: usize = 6;

    /// The most decimals a column may have: 1 100 digits write any `f64` exactly (the
    /// smallest subnormal has 1 074 decimals), and the formatter refuses more than 65 535.
    pub const MAX_DECIMALS: usize = 1100;

    /// An empty log with the given columns, each written with
    /// [`DEFAULT_DECIMALS`](Self::DEFAULT_DECIMALS) decimals.
    pub fn new(columns: Vec<String>) -> Self {
        let decimals = vec![Self::DEFAULT_DECIMALS; columns.len()];
        Self {
            columns,
            decimals,
            rows: Vec::new(),
        }
    }

    /// Sets the number of decimals of every column named `column`
    /// ([`ReportError::UnknownColumn`] if there is none, [`ReportError::Decimals`] above
    /// [`MAX_DECIMALS`](Self::MAX_DECIMALS)).
    pub fn with_decimals(mut self, column: &str, decimals: usize) -> Result<Self, ReportError> {
        if decimals > Self::MAX_DECIMALS {
            return Err(ReportError::Decimals {
                decimals,
                max: Self::MAX_DECIMALS,
            });
        }
        let mut found = false;
        for (name, d) in self.columns.iter().zip(&mut self.decimals) {
            if name == column {
                *d = decimals;
                found = true;
            }
        }
        if found {
            Ok(self)
        } else {
            Err(ReportError::UnknownColumn(column.to_string()))
        }
    }

    /// The column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The number of decimals of each column, in column order.
    pub fn decimals(&self) -> &[usize] {
        &self.decimals
    }

    /// The rows, each with one value per column.
    pub fn rows(&self) -> &[Vec<f64>] {
        &self.rows
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Index of the first column named `name`.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The values of the first column named `name`, one per row.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.column_index(name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }

    /// Appends a row (a `Vec<f64>`, a slice or an array); [`ReportError::RowLength`] unless it
    /// has one value per column, in which case the log is unchanged.
    pub fn push(&mut self, row: impl Into<Vec<f64>>) -> Result<(), ReportError> {
        let row = row.into();
        if row.len() != self.columns.len() {
            return Err(ReportError::RowLength {
                expected: self.columns.len(),
                found: row.len(),
            });
        }
        self.rows.push(row);
        Ok(())
    }

    /// Writes the log as CSV to `path` (created or truncated); the format is described in the
    /// [type's documentation](Self#csv-format).
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<(), ReportError> {
        self.write_csv_to(File::create(path)?)
    }

    /// Writes the log as CSV into `writer` (buffered internally).
    pub fn write_csv_to<W: Write>(&self, writer: W) -> Result<(), ReportError> {
        let mut w = BufWriter::new(writer);
        for (i, c) in self.columns.iter().enumerate() {
            if i > 0 {
                w.write_all(b",")?;
            }
            write_field(&mut w, c)?;
        }
        w.write_all(b"\n")?;
        for row in &self.rows {
            for (i, (v, &d)) in row.iter().zip(&self.decimals).enumerate() {
                if i > 0 {
                    w.write_all(b",")?;
                }
                write!(w, "{v:.d$}")?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()?;
        Ok(())
    }
}

/// Writes a header field, quoted if it needs to be.
fn write_field<W: Write>(w: &mut W, field: &str) -> std::io::Result<()> {
    if field.contains([',', '"', '\r', '\n']) {
        write!(w, "\"{}\"", field.replace('"', "\"\""))
    } else {
        w.write_all(field.as_bytes())
    }
}

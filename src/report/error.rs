use std::error::Error;

/// Errors of the [`report`](super) writers.
///
/// Bad input (a row of the wrong length, a series that does not match its time vector) is
/// reported here rather than by a panic; writing files can fail with [`ReportError::Io`],
/// serialising with [`ReportError::Json`] and drawing with [`ReportError::Plot`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// Reading or writing a file failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// Serialising to JSON failed.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// Drawing a figure failed (the plotting back end's error, boxed).
    #[error("plot: {0}")]
    Plot(#[source] Box<dyn Error + Send + Sync + 'static>),
    /// A row pushed into a [`TimeSeries`](super::TimeSeries) has the wrong number of values.
    #[error("row has {found} values, expected {expected} (one per column)")]
    RowLength {
        /// Number of columns.
        expected: usize,
        /// Number of values in the row.
        found: usize,
    },
    /// Two sequences that must have the same length do not (a figure's series and its time
    /// vector, a tracking error and its times).
    #[error("{what}: expected {expected} values, got {found}")]
    LengthMismatch {
        /// Which sequence.
        what: String,
        /// Expected length (that of the time vector).
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// More decimals than a [`TimeSeries`](super::TimeSeries) column may have.
    #[error("decimals = {decimals} is invalid: it must be at most {max}")]
    Decimals {
        /// The rejected number of decimals.
        decimals: usize,
        /// [`TimeSeries::MAX_DECIMALS`](super::TimeSeries::MAX_DECIMALS).
        max: usize,
    },
    /// A column name that the [`TimeSeries`](super::TimeSeries) does not have.
    #[error("no column named '{0}'")]
    UnknownColumn(String),
}

impl ReportError {
    /// Wraps a plotting back-end error.
    pub(crate) fn plot<E: Error + Send + Sync + 'static>(e: E) -> Self {
        Self::Plot(Box::new(e))
    }
}

//! What can go wrong with a log: every message names the file, and the row and column where
//! there is one.

use std::fmt;

/// Where in a file: the data row (1-based, the header not counted), the file's line when
/// known, and the column.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct At {
    /// Data row, 1-based (the header is not a data row); 0 for the header.
    pub row: u64,
    /// Line of the file (1-based), 0 when not known (a binary log: the record number).
    pub line: u64,
    /// Column (for a binary log: `topic.field`), empty when the whole row is meant.
    pub column: String,
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.row == 0 {
            write!(f, "line 1 (header)")?;
        } else if self.line > 0 {
            write!(f, "row {} (line {})", self.row, self.line)?;
        } else {
            write!(f, "record {}", self.row)?;
        }
        if !self.column.is_empty() {
            write!(f, ", column '{}'", self.column)?;
        }
        Ok(())
    }
}

/// Errors of reading, aligning, fitting and monitoring logs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// Something wrong at a place in the file (a cell, a timestamp, a malformed row).
    #[error("{file}: {at}: {message}")]
    At {
        /// The file.
        file: String,
        /// Where.
        at: At,
        /// What.
        message: String,
    },
    /// Something wrong with the file as a whole (empty, unknown format, no such column).
    #[error("{file}: {message}")]
    File {
        /// The file.
        file: String,
        /// What.
        message: String,
    },
    /// A command-line argument (a column expression, a channel, a segment, an event) is
    /// malformed.
    #[error("{what} '{text}': {message}")]
    Argument {
        /// Which kind of argument.
        what: &'static str,
        /// As given.
        text: String,
        /// What is wrong.
        message: String,
    },
    /// The fitted twin does not match the log or the channels asked for.
    #[error("{file}: {message}")]
    Mismatch {
        /// The fitted twin file (or the log).
        file: String,
        /// What differs.
        message: String,
    },
    /// The fit failed.
    #[error(transparent)]
    Fit(#[from] crate::fit::FitError),
    /// The fitted-twin file could not be read or written.
    #[error(transparent)]
    FitFile(#[from] crate::fit::FitFileError),
    /// A twin refused to be built from the file.
    #[error(transparent)]
    Twin(#[from] crate::twin::TwinError),
    /// Scoring failed.
    #[error(transparent)]
    Score(#[from] crate::score::ScoreError),
    /// A report could not be drawn or written.
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
}

impl LogError {
    /// An error at `at` in `file`.
    pub fn at(file: &str, at: At, message: impl Into<String>) -> Self {
        LogError::At {
            file: file.to_string(),
            at,
            message: message.into(),
        }
    }

    /// An error about `file` as a whole.
    pub fn file(file: &str, message: impl Into<String>) -> Self {
        LogError::File {
            file: file.to_string(),
            message: message.into(),
        }
    }

    /// A malformed argument.
    pub fn argument(what: &'static str, text: &str, message: impl Into<String>) -> Self {
        LogError::Argument {
            what,
            text: text.to_string(),
            message: message.into(),
        }
    }
}

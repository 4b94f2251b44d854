//! The study's errors.

use std::path::{Path, PathBuf};

use super::seeds::SeedError;
use crate::batch::BatchError;

use super::part::PART_VERSION;

/// Why a study failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// Bad seeds or shard.
    #[error(transparent)]
    Seeds(#[from] SeedError),
    /// No protocol, a malformed one, or none for this plant.
    #[error(transparent)]
    Protocol(#[from] super::protocol::ProtocolError),
    /// The nominal test runs would hold fewer hours per test seed than the protocol asks.
    #[error("{runs} nominal test runs of {run_s} s per test seed hold {hours:.3} h, the protocol asks for at least {needed} h per test seed (longer runs, or more runs per seed in the protocol)")]
    NominalHours {
        /// Runs per test seed.
        runs: u64,
        /// Length of a run, s.
        run_s: f64,
        /// Hours they hold.
        hours: f64,
        /// Hours asked for.
        needed: f64,
    },
    /// More loops failed than the failure policy allows.
    #[error(transparent)]
    TooManyFailed(#[from] BatchError),
    /// The plan has no fault, no feature set, or a bad control period.
    #[error("the plan is not usable: {0}")]
    Plan(String),
    /// The nominal run the bin edges are fitted on failed.
    #[error("the nominal run the bin edges are fitted on failed: {0}")]
    EdgesRun(String),
    /// No configuration could be trained and calibrated.
    #[error("no calibrated configuration")]
    NoCalibratedConfig,
    /// The classical monitors could not be calibrated.
    #[error("classical monitors: {0}")]
    Classical(String),
    /// The chosen configuration failed on a test run.
    #[error("the chosen configuration {config} failed on a test run: {error}")]
    BestFailed {
        /// The configuration.
        config: String,
        /// The error.
        error: String,
    },
    /// A figure could not be drawn.
    #[error("figure: {0}")]
    Figure(String),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Parts that do not form one study.
    #[error(transparent)]
    Merge(#[from] MergeError),
}

pub(crate) fn io(path: &Path, e: impl ToString) -> StudyError {
    StudyError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Why parts were refused by [`merge`](super::merge()).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// No part given.
    #[error("no part to merge")]
    NoParts,
    /// A part of another format version.
    #[error("part {index}: format version {got}, expected {PART_VERSION}")]
    Version {
        /// The part's shard index.
        index: u64,
        /// Its version.
        got: u32,
    },
    /// Parts of studies split into different numbers of shards.
    #[error("part {index} is one of {got} shards, the first part one of {expected}")]
    ShardCount {
        /// The part's shard index.
        index: u64,
        /// Shards of the first part.
        expected: u64,
        /// Shards of this part.
        got: u64,
    },
    /// A shard is missing.
    #[error("shard {index}/{count} is missing")]
    Missing {
        /// The missing shard.
        index: u64,
        /// Shards in the study.
        count: u64,
    },
    /// A shard is given twice.
    #[error("shard {index} is given twice")]
    Duplicate {
        /// The shard.
        index: u64,
    },
    /// Parts run with different settings.
    #[error("part {index} was run with other settings than the first part")]
    Settings {
        /// The part's shard index.
        index: u64,
    },
    /// Parts whose frozen choices (thresholds, best configuration, …) differ.
    #[error("part {index} has fingerprint {got}, the first part {expected}: their training or tuning differ")]
    Fingerprint {
        /// The part's shard index.
        index: u64,
        /// The first part's fingerprint.
        expected: String,
        /// This part's.
        got: String,
    },
    /// A part whose content does not match its own fingerprint (edited or corrupt).
    #[error("part {index}: its content does not match its fingerprint")]
    Corrupt {
        /// The part's shard index.
        index: u64,
    },
}

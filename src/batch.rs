//! Failure bookkeeping for Monte-Carlo studies and batch jobs: one failed run is counted, not
//! fatal.
//!
//! A study runs many items (seeds × scenarios, files × faults). One item that errors — a
//! closed loop whose estimate goes non-finite, a solver that fails, a file that does not
//! parse, even a panic — must not throw away the results of the others. [`Outcomes`] keeps
//! every item's result in plan order: the ones that succeeded, and for the others a
//! [`FailedItem`] with its label (scenario, file…), seed and error. The job as a whole fails
//! only when the share of failed items exceeds [`FailurePolicy::max_failed_share`]
//! ([`DEFAULT_MAX_FAILED_SHARE`] = 5 % by default); [`Outcomes::check`] then returns a
//! [`BatchError::TooManyFailed`] naming the failed items.
//!
//! The module only collects results: run the items however you like (a loop, rayon's
//! `par_iter`, threads), wrap each in [`run_item`] to turn a panic into an error, and feed the
//! results in plan order.
//!
//! ```
//! use infotwin::batch::{run_item, FailurePolicy, Outcomes};
//!
//! // ten seeds; seed 3 fails on purpose
//! let mut out = Outcomes::new();
//! for seed in 0..10u64 {
//!     let r = run_item(|| if seed == 3 { Err("estimate is not finite") } else { Ok(seed * 2) });
//!     out.push("nominal", Some(seed), r);
//! }
//! assert_eq!(out.len(), 10);
//! assert_eq!(out.succeeded(), 9);
//! assert_eq!(out.failed()[0].seed, Some(3));
//! // 1 of 10 failed: more than 5 %, the job fails; at 10 % it is allowed
//! assert!(out.check(&FailurePolicy::default()).is_err());
//! assert!(out.check(&FailurePolicy::new(0.1)?).is_ok());
//! // the survivors, in plan order
//! assert_eq!(out.successes().copied().collect::<Vec<_>>(), [0, 2, 4, 8, 10, 12, 14, 16, 18]);
//! # Ok::<(), infotwin::batch::BatchError>(())
//! ```

use std::fmt;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Share of failed items a job tolerates unless told otherwise: 5 %.
pub const DEFAULT_MAX_FAILED_SHARE: f64 = 0.05;

/// One item of a batch that did not produce a result.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FailedItem {
    /// Index of the item in the plan (0-based).
    pub index: usize,
    /// What the item was: a scenario (with its severity, stage…), a file name.
    pub label: String,
    /// Its seed, when it has one.
    pub seed: Option<u64>,
    /// The error it returned (or `panicked: <message>`).
    pub error: String,
}

impl fmt::Display for FailedItem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.label)?;
        if let Some(s) = self.seed {
            write!(f, " seed {s}")?;
        }
        write!(f, ": {}", self.error)
    }
}

/// When a batch fails as a whole.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FailurePolicy {
    /// The job fails when more than this share of its items failed (`failed / items >
    /// max_failed_share`), in `[0, 1]`. 0: any failure fails the job; 1: never. Default
    /// [`DEFAULT_MAX_FAILED_SHARE`].
    pub max_failed_share: f64,
}

impl Default for FailurePolicy {
    fn default() -> Self {
        FailurePolicy {
            max_failed_share: DEFAULT_MAX_FAILED_SHARE,
        }
    }
}

impl FailurePolicy {
    /// A policy tolerating at most `max_failed_share` failed items.
    ///
    /// # Errors
    /// [`BatchError::InvalidShare`] unless `max_failed_share` is in `[0, 1]`.
    pub fn new(max_failed_share: f64) -> Result<Self, BatchError> {
        if !(0.0..=1.0).contains(&max_failed_share) {
            return Err(BatchError::InvalidShare(max_failed_share));
        }
        Ok(FailurePolicy { max_failed_share })
    }

    /// True when `failed` failures out of `items` stay within the policy (an empty batch
    /// fails nothing).
    pub fn allows(&self, failed: usize, items: usize) -> bool {
        // a correctly rounded quotient: exactly at the share (e.g. 29 of 100 at 0.29) is allowed
        items == 0 || failed as f64 / items as f64 <= self.max_failed_share
    }
}

/// Why a batch failed as a whole.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BatchError {
    /// More items failed than the policy tolerates.
    #[error("{failed} of {items} items failed ({:.1} %, more than the {:.1} % allowed): {}",
        100.0 * *failed as f64 / (*items).max(1) as f64,
        100.0 * max_failed_share,
        list(failures))]
    TooManyFailed {
        /// Items that failed.
        failed: usize,
        /// Items in the batch.
        items: usize,
        /// The policy's share.
        max_failed_share: f64,
        /// The failed items, in plan order.
        failures: Vec<FailedItem>,
    },
    /// A policy share outside `[0, 1]`.
    #[error("the share of failed items allowed must be in [0, 1], got {0}")]
    InvalidShare(f64),
}

fn list(items: &[FailedItem]) -> String {
    items
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// The results of a batch, item by item in plan order: a value for each item that succeeded, a
/// [`FailedItem`] for each that did not.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcomes<T> {
    slots: Vec<Option<T>>,
    failed: Vec<FailedItem>,
}

impl<T> Default for Outcomes<T> {
    fn default() -> Self {
        Outcomes {
            slots: Vec::new(),
            failed: Vec::new(),
        }
    }
}

impl<T> Outcomes<T> {
    /// An empty batch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Collects `(label, seed, result)` triples, in plan order.
    pub fn from_results<L, E, I>(results: I) -> Self
    where
        L: Into<String>,
        E: fmt::Display,
        I: IntoIterator<Item = (L, Option<u64>, Result<T, E>)>,
    {
        let mut out = Self::new();
        for (label, seed, r) in results {
            out.push(label, seed, r);
        }
        out
    }

    /// Records the next item's result.
    pub fn push<E: fmt::Display>(
        &mut self,
        label: impl Into<String>,
        seed: Option<u64>,
        result: Result<T, E>,
    ) {
        match result {
            Ok(v) => self.slots.push(Some(v)),
            Err(e) => {
                self.failed.push(FailedItem {
                    index: self.slots.len(),
                    label: label.into(),
                    seed,
                    error: e.to_string(),
                });
                self.slots.push(None);
            }
        }
    }

    /// Items recorded.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// True before any item.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Items that succeeded.
    pub fn succeeded(&self) -> usize {
        self.slots.len() - self.failed.len()
    }

    /// The failed items, in plan order.
    pub fn failed(&self) -> &[FailedItem] {
        &self.failed
    }

    /// Share of the items that failed (0 for an empty batch).
    pub fn failed_share(&self) -> f64 {
        if self.slots.is_empty() {
            0.0
        } else {
            self.failed.len() as f64 / self.slots.len() as f64
        }
    }

    /// Item `index`'s result, `None` when it failed (or is beyond the batch).
    pub fn get(&self, index: usize) -> Option<&T> {
        self.slots.get(index).and_then(Option::as_ref)
    }

    /// Every item in plan order: `Some` for a success, `None` for a failure.
    pub fn slots(&self) -> &[Option<T>] {
        &self.slots
    }

    /// The results of the items that succeeded, in plan order.
    pub fn successes(&self) -> impl Iterator<Item = &T> {
        self.slots.iter().flatten()
    }

    /// The items, `None` where one failed.
    pub fn into_slots(self) -> Vec<Option<T>> {
        self.slots
    }

    /// Counts of this batch, for a report.
    pub fn summary(&self, policy: &FailurePolicy) -> BatchSummary {
        BatchSummary {
            items: self.len(),
            failed: self.failed.len(),
            max_failed_share: policy.max_failed_share,
            failures: self.failed.clone(),
        }
    }

    /// Whether the batch as a whole stands under `policy`.
    ///
    /// # Errors
    /// [`BatchError::TooManyFailed`], naming every failed item, when `failed / items` exceeds
    /// `policy.max_failed_share`.
    pub fn check(&self, policy: &FailurePolicy) -> Result<(), BatchError> {
        if policy.allows(self.failed.len(), self.len()) {
            Ok(())
        } else {
            Err(BatchError::TooManyFailed {
                failed: self.failed.len(),
                items: self.len(),
                max_failed_share: policy.max_failed_share,
                failures: self.failed.clone(),
            })
        }
    }
}

/// What a report says about a batch: how many items ran, which failed and why, under which
/// policy.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BatchSummary {
    /// Items in the batch.
    pub items: usize,
    /// Items that failed (excluded from every result).
    pub failed: usize,
    /// The policy's share.
    pub max_failed_share: f64,
    /// The failed items, in plan order.
    pub failures: Vec<FailedItem>,
}

/// Runs one item, turning a panic inside it into an error (`panicked: <message>`), so that a
/// batch can count it like any other failure.
///
/// # Errors
/// The item's own error, as text, or the panic.
pub fn run_item<T, E: fmt::Display>(f: impl FnOnce() -> Result<T, E>) -> Result<T, String> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(e.to_string()),
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".to_string());
            Err(format!("panicked: {msg}"))
        }
    }
}

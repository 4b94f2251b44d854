//! One recorded closed loop: what the twin needs to be fitted, verified and scored offline.

use alloc::string::String;
use alloc::vec::Vec;

/// Errors of a [`Recording`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// The control period is not positive and finite.
    #[error("control period {0} s is not positive and finite")]
    BadPeriod(f64),
    /// A cycle's slice has the wrong length.
    #[error("{what}: expected {expected} values per cycle, got {got}")]
    DimensionMismatch {
        /// Which slice (`"inputs"`, `"actions"`, `"innovations"`).
        what: &'static str,
        /// Values per cycle the recording was declared with.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// The stored vectors do not hold the same number of cycles (a malformed file).
    #[error("{what} holds {got} values, {expected} expected for {cycles} cycles")]
    Inconsistent {
        /// Which vector.
        what: &'static str,
        /// Values expected.
        expected: usize,
        /// Values held.
        got: usize,
        /// Cycles recorded (the length of `error`).
        cycles: usize,
    },
    /// The fault onset is NaN or negative, or the severity is not finite.
    #[error("label {what} = {value} is not valid")]
    BadLabel {
        /// Which label.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

/// What a recording is of: the scenario, its fault (if any) and the seed.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Labels {
    /// Scenario name (`"nominal"` for a fault-free run).
    pub scenario: String,
    /// Severity of the fault (1 = as designed; 0 for a nominal run).
    pub severity: f64,
    /// Fault onset, seconds from the start of the recording; `None` for a nominal run.
    pub fault_onset_s: Option<f64>,
    /// The cause a diagnosis should name for this fault (`None` when unknown or nominal).
    pub cause: Option<String>,
    /// The seed of the simulation, if it was one.
    pub seed: Option<u64>,
}

impl Labels {
    /// Labels of a nominal (fault-free) run.
    pub fn nominal(seed: Option<u64>) -> Self {
        Labels {
            scenario: "nominal".into(),
            seed,
            ..Labels::default()
        }
    }

    /// True when the run has no fault.
    pub fn is_nominal(&self) -> bool {
        self.fault_onset_s.is_none()
    }
}

/// One closed loop, cycle after cycle: the controller's optimizer inputs (the twin's `S`
/// features), its actions (`A`), the tracking error magnitude, and the estimator's whitened
/// innovation (for the classical monitors; NaN where the measurement was rejected). Stored
/// flat: cycle `k`'s inputs are `inputs[k * n_inputs..(k + 1) * n_inputs]`.
///
/// Values are kept as recorded — NaN and ±∞ included — so a replay sees what the loop saw
/// (the twin counts non-finite samples as rejected). With feature `serde` a recording
/// serialises; non-finite values are written as `null` and read back as NaN.
///
/// ```
/// use infotwin::fit::{Labels, Recording};
/// let mut r = Recording::new(0.02, 2, 1, 0, Labels::nominal(Some(7)))?;
/// r.push(&[0.1, -0.2], &[0.5], 0.22, &[])?;
/// r.push(&[0.0, f64::NAN], &[0.4], 0.0, &[])?;
/// assert_eq!(r.len(), 2);
/// assert_eq!(r.inputs_at(1).map(|x| x[0]), Some(0.0));
/// assert!(r.push(&[0.0], &[0.4], 0.0, &[]).is_err()); // wrong width, nothing recorded
/// assert_eq!(r.len(), 2);
/// # Ok::<(), infotwin::fit::RecordingError>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Recording {
    /// Control period, seconds.
    pub dt_s: f64,
    /// Optimizer inputs per cycle.
    pub n_inputs: usize,
    /// Action values per cycle.
    pub n_actions: usize,
    /// Innovation values per cycle (0 when the estimator has none).
    pub n_innovations: usize,
    /// Optimizer inputs, flat.
    #[cfg_attr(feature = "serde", serde(with = "nan_as_null"))]
    pub inputs: Vec<f64>,
    /// Actions, flat.
    #[cfg_attr(feature = "serde", serde(with = "nan_as_null"))]
    pub actions: Vec<f64>,
    /// Tracking error magnitude, one per cycle.
    #[cfg_attr(feature = "serde", serde(with = "nan_as_null"))]
    pub error: Vec<f64>,
    /// Whitened innovations, flat.
    #[cfg_attr(feature = "serde", serde(with = "nan_as_null"))]
    pub innovations: Vec<f64>,
    /// What the recording is of.
    pub labels: Labels,
}

impl Recording {
    /// An empty recording.
    ///
    /// # Errors
    /// [`RecordingError::BadPeriod`] unless `dt_s` is positive and finite;
    /// [`RecordingError::BadLabel`] for a NaN or negative onset or a non-finite severity.
    pub fn new(
        dt_s: f64,
        n_inputs: usize,
        n_actions: usize,
        n_innovations: usize,
        labels: Labels,
    ) -> Result<Self, RecordingError> {
        let r = Recording {
            dt_s,
            n_inputs,
            n_actions,
            n_innovations,
            labels,
            ..Recording::default()
        };
        r.validate()?;
        Ok(r)
    }

    /// Appends one cycle. Nothing is recorded when a slice has the wrong length.
    ///
    /// # Errors
    /// [`RecordingError::DimensionMismatch`].
    pub fn push(
        &mut self,
        inputs: &[f64],
        actions: &[f64],
        error: f64,
        innovations: &[f64],
    ) -> Result<(), RecordingError> {
        for (what, expected, got) in [
            ("inputs", self.n_inputs, inputs.len()),
            ("actions", self.n_actions, actions.len()),
            ("innovations", self.n_innovations, innovations.len()),
        ] {
            if expected != got {
                return Err(RecordingError::DimensionMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        self.inputs.extend_from_slice(inputs);
        self.actions.extend_from_slice(actions);
        self.innovations.extend_from_slice(innovations);
        self.error.push(error);
        Ok(())
    }

    /// Checks the period, the labels and that every vector holds [`len`](Self::len) cycles
    /// (for a recording read from a file).
    ///
    /// # Errors
    /// As [`new`](Self::new), and [`RecordingError::Inconsistent`].
    pub fn validate(&self) -> Result<(), RecordingError> {
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(RecordingError::BadPeriod(self.dt_s));
        }
        if let Some(t) = self.labels.fault_onset_s {
            if t.is_nan() || t < 0.0 {
                return Err(RecordingError::BadLabel {
                    what: "fault_onset_s",
                    value: t,
                });
            }
        }
        if !self.labels.severity.is_finite() {
            return Err(RecordingError::BadLabel {
                what: "severity",
                value: self.labels.severity,
            });
        }
        let cycles = self.error.len();
        for (what, per, got) in [
            ("inputs", self.n_inputs, self.inputs.len()),
            ("actions", self.n_actions, self.actions.len()),
            ("innovations", self.n_innovations, self.innovations.len()),
        ] {
            let expected = per.checked_mul(cycles);
            if expected != Some(got) {
                return Err(RecordingError::Inconsistent {
                    what,
                    expected: expected.unwrap_or(usize::MAX),
                    got,
                    cycles,
                });
            }
        }
        Ok(())
    }

    /// Cycles recorded.
    pub fn len(&self) -> usize {
        self.error.len()
    }

    /// True when no cycle was recorded.
    pub fn is_empty(&self) -> bool {
        self.error.is_empty()
    }

    /// Duration, seconds (cycles × period).
    pub fn duration_s(&self) -> f64 {
        self.len() as f64 * self.dt_s
    }

    /// Time of cycle `k`, seconds.
    pub fn time_s(&self, k: usize) -> f64 {
        k as f64 * self.dt_s
    }

    /// Cycle `k`'s optimizer inputs (`None` past the end).
    pub fn inputs_at(&self, k: usize) -> Option<&[f64]> {
        row(&self.inputs, self.n_inputs, k, self.len())
    }

    /// Cycle `k`'s action (`None` past the end).
    pub fn actions_at(&self, k: usize) -> Option<&[f64]> {
        row(&self.actions, self.n_actions, k, self.len())
    }

    /// Cycle `k`'s whitened innovation (`None` past the end).
    pub fn innovations_at(&self, k: usize) -> Option<&[f64]> {
        row(&self.innovations, self.n_innovations, k, self.len())
    }

    /// Input feature `f` over the whole recording (empty when `f` is out of range).
    pub fn input_series(&self, f: usize) -> Vec<f64> {
        column(&self.inputs, self.n_inputs, f)
    }

    /// Action feature `f` over the whole recording (empty when `f` is out of range).
    pub fn action_series(&self, f: usize) -> Vec<f64> {
        column(&self.actions, self.n_actions, f)
    }
}

fn row(v: &[f64], width: usize, k: usize, cycles: usize) -> Option<&[f64]> {
    if k >= cycles {
        return None;
    }
    v.get(k * width..(k + 1) * width)
}

fn column(v: &[f64], width: usize, f: usize) -> Vec<f64> {
    if f >= width {
        return Vec::new();
    }
    v.iter().skip(f).step_by(width).copied().collect()
}

/// Total hours of a set of recordings.
pub fn hours(recordings: &[Recording]) -> f64 {
    recordings.iter().map(Recording::duration_s).sum::<f64>() / 3600.0
}

/// Serde for `Vec<f64>` with non-finite values as `null` (JSON has no NaN); `null` reads back
/// as NaN.
#[cfg(feature = "serde")]
pub(crate) mod nan_as_null {
    use alloc::vec::Vec;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let v: Vec<Option<f64>> = Vec::deserialize(d)?;
        Ok(v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}

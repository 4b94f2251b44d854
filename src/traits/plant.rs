/// Errors a plant may report.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    /// An input or output slice has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    DimensionMismatch {
        /// Which slice.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The time step is not a positive finite number.
    #[error("time step {dt_s} s is not positive and finite")]
    InvalidTimeStep {
        /// The rejected step.
        dt_s: f64,
    },
    /// An action contains NaN or ±∞.
    #[error("action value {index} is not finite")]
    NonFiniteAction {
        /// Index of the bad value.
        index: usize,
    },
    /// The simulated state left its domain (NaN, blow-up); the plant stopped.
    #[error("plant state diverged at t = {time_s} s")]
    Diverged {
        /// Simulation time of the divergence.
        time_s: f64,
    },
}

impl PlantError {
    /// What [`Plant::step`] refuses before it moves, in this order: an `action` of other than
    /// `dim` values ([`DimensionMismatch`](Self::DimensionMismatch)), a `dt_s` that is not
    /// positive and finite ([`InvalidTimeStep`](Self::InvalidTimeStep)), a NaN or ±∞ in
    /// `action` ([`NonFiniteAction`](Self::NonFiniteAction) naming the first).
    ///
    /// ```
    /// use infotwin::traits::PlantError;
    ///
    /// assert_eq!(PlantError::check_step(&[1.0, 2.0], 2, 0.1), Ok(()));
    /// assert_eq!(
    ///     PlantError::check_step(&[1.0, f64::NAN], 2, 0.1),
    ///     Err(PlantError::NonFiniteAction { index: 1 })
    /// );
    /// assert!(PlantError::check_step(&[1.0], 2, 0.1).is_err());
    /// assert!(PlantError::check_step(&[1.0, 2.0], 2, 0.0).is_err());
    /// ```
    ///
    /// # Errors
    /// The first refusal above.
    pub fn check_step(action: &[f64], dim: usize, dt_s: f64) -> Result<(), PlantError> {
        if action.len() != dim {
            return Err(PlantError::DimensionMismatch {
                what: "action",
                expected: dim,
                got: action.len(),
            });
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(PlantError::InvalidTimeStep { dt_s });
        }
        match action.iter().position(|a| !a.is_finite()) {
            Some(index) => Err(PlantError::NonFiniteAction { index }),
            None => Ok(()),
        }
    }
}

/// A system under control: it advances under an action and reports measurements.
///
/// The true state is the plant's own; a controller sees only [`measure`](Plant::measure).
/// Plants that simulate noise own a seeded random generator so that a run is reproducible.
///
/// Object safe: a runner may hold `Box<dyn Plant>`.
pub trait Plant {
    /// Number of action values [`step`](Plant::step) takes.
    fn input_dim(&self) -> usize;

    /// Number of measured values [`measure`](Plant::measure) writes.
    fn output_dim(&self) -> usize;

    /// Simulation time in seconds.
    fn time_s(&self) -> f64;

    /// Advances the plant by `dt_s` seconds holding `action` constant.
    ///
    /// # Errors
    /// [`PlantError::DimensionMismatch`], [`PlantError::InvalidTimeStep`],
    /// [`PlantError::NonFiniteAction`] (the state is left unchanged), or
    /// [`PlantError::Diverged`].
    fn step(&mut self, action: &[f64], dt_s: f64) -> Result<(), PlantError>;

    /// Writes the current measurement into `y` (`y.len() == output_dim()`).
    ///
    /// # Errors
    /// [`PlantError::DimensionMismatch`].
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError>;
}

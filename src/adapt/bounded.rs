use crate::traits::{Parameter, ParameterSpec, ParameterState};

/// Errors in a parameter envelope.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SpecError {
    /// `min ≤ nominal ≤ max` does not hold, or a bound is not finite.
    #[error("{parameter}: need finite min <= nominal <= max, got {min} <= {nominal} <= {max}")]
    InvalidEnvelope {
        /// Which parameter.
        parameter: Parameter,
        /// Smallest allowed value.
        min: f64,
        /// Nominal value.
        nominal: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The rate limit is not positive (it may be `+∞`).
    #[error(
        "{parameter}: max_rate_per_s = {rate} is invalid: it must be > 0 (f64::INFINITY for none)"
    )]
    InvalidRate {
        /// Which parameter.
        parameter: Parameter,
        /// The rejected limit.
        rate: f64,
    },
}

/// A tunable parameter that moves only inside its envelope.
///
/// ```
/// use infotwin::adapt::BoundedParameter;
/// use infotwin::traits::{Parameter, ParameterSpec};
///
/// let spec = ParameterSpec {
///     parameter: Parameter::PredictionHorizon,
///     nominal: 20.0, min: 10.0, max: 30.0, max_rate_per_s: 5.0,
/// };
/// let mut np = BoundedParameter::new(spec)?;
/// assert_eq!(np.step_toward(100.0, 1.0), 25.0); // rate limited: +5 per second
/// assert_eq!(np.step_toward(100.0, 10.0), 30.0); // clamped at max
/// assert_eq!(np.step_toward(f64::NAN, 1.0), 30.0); // a NaN request is ignored
/// # Ok::<(), infotwin::adapt::SpecError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundedParameter {
    state: ParameterState,
}

impl BoundedParameter {
    /// A parameter at its nominal value.
    ///
    /// # Errors
    /// [`SpecError`] when the envelope is inconsistent.
    pub fn new(spec: ParameterSpec) -> Result<Self, SpecError> {
        let ok = spec.min.is_finite()
            && spec.max.is_finite()
            && spec.nominal.is_finite()
            && spec.min <= spec.nominal
            && spec.nominal <= spec.max;
        if !ok {
            return Err(SpecError::InvalidEnvelope {
                parameter: spec.parameter,
                min: spec.min,
                nominal: spec.nominal,
                max: spec.max,
            });
        }
        if spec.max_rate_per_s.is_nan() || spec.max_rate_per_s <= 0.0 {
            return Err(SpecError::InvalidRate {
                parameter: spec.parameter,
                rate: spec.max_rate_per_s,
            });
        }
        Ok(BoundedParameter {
            state: ParameterState {
                spec,
                value: spec.nominal,
            },
        })
    }

    /// Current value.
    pub fn value(&self) -> f64 {
        self.state.value
    }

    /// The envelope.
    pub fn spec(&self) -> &ParameterSpec {
        &self.state.spec
    }

    /// Envelope and value.
    pub fn state(&self) -> ParameterState {
        self.state
    }

    /// Moves toward `target` over `dt_s` seconds: the target is clamped to `[min, max]` and
    /// the change to `max_rate_per_s · dt_s`. A non-finite target or a non-positive or
    /// non-finite `dt_s` leaves the value unchanged. Returns the new value.
    pub fn step_toward(&mut self, target: f64, dt_s: f64) -> f64 {
        if !target.is_finite() || !dt_s.is_finite() || dt_s <= 0.0 {
            return self.state.value;
        }
        let s = &self.state.spec;
        let goal = target.clamp(s.min, s.max);
        let max_step = s.max_rate_per_s * dt_s;
        let v = self.state.value;
        let next = if max_step.is_finite() {
            v + (goal - v).clamp(-max_step, max_step)
        } else {
            goal
        };
        self.state.value = next.clamp(s.min, s.max);
        self.state.value
    }

    /// Moves toward the nominal value (see [`step_toward`](Self::step_toward)).
    pub fn relax(&mut self, dt_s: f64) -> f64 {
        self.step_toward(self.state.spec.nominal, dt_s)
    }
}

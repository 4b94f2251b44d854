use super::InputError;

/// Errors of a state estimator.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EstimatorError {
    /// A slice has the wrong length (nothing changes), or a measurement or action value is
    /// NaN or ±∞ (the estimate was propagated without it).
    ///
    /// (Since issue 11 the two slice checks are one [`InputError`] shared with
    /// [`ControllerError`](super::ControllerError); they were the variants `DimensionMismatch`
    /// and `NonFinite` of this enum.)
    #[error(transparent)]
    Input(#[from] InputError),
    /// The innovation covariance could not be inverted; the update was skipped.
    #[error("innovation covariance is singular; measurement update skipped")]
    SingularInnovation,
}

/// Turns measurements into the state estimate a controller acts on.
///
/// Called once per control cycle with the new measurement and the action applied during the
/// last cycle. Estimators whose noise model the twin may scale (eq. 12 of the paper) expose
/// [`Parameter::EstimatorNoiseScale`](super::Parameter::EstimatorNoiseScale) through
/// [`noise_scale`](StateEstimator::noise_scale) and
/// [`set_noise_scale`](StateEstimator::set_noise_scale).
///
/// Object safe: a runner may hold `Box<dyn StateEstimator>`.
pub trait StateEstimator {
    /// Length of the measurement.
    fn measurement_dim(&self) -> usize;

    /// Length of the estimate.
    fn state_dim(&self) -> usize;

    /// Propagates over `dt_s` under `last_action`, corrects with `measurement`, and writes the
    /// new estimate into `estimate`.
    ///
    /// # Errors
    /// [`EstimatorError`]; on a bad measurement the estimate is propagated and still written.
    fn update(
        &mut self,
        measurement: &[f64],
        last_action: &[f64],
        dt_s: f64,
        estimate: &mut [f64],
    ) -> Result<(), EstimatorError>;

    /// The innovation (measurement minus its prediction) of the last update, if the estimator
    /// has one. Empty by default.
    fn innovation(&self) -> &[f64] {
        &[]
    }

    /// Current scale on the nominal process-noise covariance (1 by default).
    fn noise_scale(&self) -> f64 {
        1.0
    }

    /// Sets the scale on the nominal process-noise covariance; returns false when the
    /// estimator does not support it or the value is not positive and finite (nothing changes).
    fn set_noise_scale(&mut self, scale: f64) -> bool {
        let _ = scale;
        false
    }

    /// Current scale on the nominal measurement-noise covariance (1 by default).
    fn measurement_noise_scale(&self) -> f64 {
        1.0
    }

    /// Sets the scale on the nominal measurement-noise covariance
    /// ([`Parameter::MeasurementNoiseScale`](super::Parameter::MeasurementNoiseScale)); returns
    /// false when the estimator does not support it or the value is not positive and finite
    /// (nothing changes).
    fn set_measurement_noise_scale(&mut self, scale: f64) -> bool {
        let _ = scale;
        false
    }
}

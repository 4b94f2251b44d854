use alloc::vec;
use alloc::vec::Vec;

use crate::traits::{EstimatorError, InputError, StateEstimator};

/// The measurement as the estimate: for plants whose measured outputs are the controller's
/// state (full-state feedback), or controllers that filter on their own (a PID on a measured
/// error).
///
/// `measurement_dim() == state_dim() == dim`, so the runner's dimension check at
/// construction compares the plant's outputs with the controller's state. Each
/// [`update`](StateEstimator::update) checks the lengths (a wrong one is
/// [`EstimatorError::Input`], the estimate untouched) and copies the measurement;
/// a measurement with a NaN or ±∞ is refused ([`EstimatorError::Input`]) and the last
/// accepted one is written again (zeros before the first). The action and the time step are
/// not used; there is no innovation and no noise scale.
///
/// ```
/// use infotwin::estimate::PassThrough;
/// use infotwin::traits::{EstimatorError, InputError, StateEstimator};
///
/// let mut est = PassThrough::new(2);
/// let mut x = [0.0; 2];
/// est.update(&[1.0, 2.0], &[], 0.1, &mut x)?;
/// assert_eq!(x, [1.0, 2.0]);
/// assert!(matches!(
///     est.update(&[f64::NAN, 3.0], &[], 0.1, &mut x),
///     Err(EstimatorError::Input(InputError::NonFinite { index: 0, .. }))
/// ));
/// assert_eq!(x, [1.0, 2.0]); // held
/// # Ok::<(), EstimatorError>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct PassThrough {
    last: Vec<f64>,
}

impl PassThrough {
    /// An estimator passing `dim` measured values through as the state.
    pub fn new(dim: usize) -> Self {
        PassThrough {
            last: vec![0.0; dim],
        }
    }

    /// The last accepted measurement (zeros before the first).
    pub fn last(&self) -> &[f64] {
        &self.last
    }
}

impl StateEstimator for PassThrough {
    fn measurement_dim(&self) -> usize {
        self.last.len()
    }

    fn state_dim(&self) -> usize {
        self.last.len()
    }

    fn update(
        &mut self,
        measurement: &[f64],
        _last_action: &[f64],
        _dt_s: f64,
        estimate: &mut [f64],
    ) -> Result<(), EstimatorError> {
        InputError::check_len("measurement", measurement, self.last.len())?;
        InputError::check_len("estimate", estimate, self.last.len())?;
        let checked = InputError::check_finite("measurement", measurement);
        if checked.is_ok() {
            self.last.copy_from_slice(measurement);
        }
        estimate.copy_from_slice(&self.last);
        Ok(checked?)
    }
}

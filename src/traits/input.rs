/// A slice handed to a plug-in has the wrong length or a NaN/±∞ value: the check shared by
/// [`ControllerError::Input`](super::ControllerError::Input) and
/// [`EstimatorError::Input`](super::EstimatorError::Input).
///
/// ```
/// use infotwin::traits::InputError;
///
/// assert_eq!(InputError::check_finite("reference", &[1.0, 2.0]), Ok(()));
/// assert_eq!(
///     InputError::check_finite("reference", &[1.0, f64::NAN]),
///     Err(InputError::NonFinite { what: "reference", index: 1 })
/// );
/// assert_eq!(
///     InputError::check_len("action", &[1.0], 2),
///     Err(InputError::DimensionMismatch { what: "action", expected: 2, got: 1 })
/// );
/// ```
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum InputError {
    /// A slice has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    DimensionMismatch {
        /// Which slice.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A value of the slice is NaN or ±∞.
    #[error("{what} value {index} is not finite")]
    NonFinite {
        /// Which slice.
        what: &'static str,
        /// Index of the first bad value.
        index: usize,
    },
}

impl InputError {
    /// [`DimensionMismatch`](Self::DimensionMismatch) naming `what` unless `v` has `expected`
    /// values.
    ///
    /// # Errors
    /// That mismatch.
    pub fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), Self> {
        if v.len() != expected {
            return Err(InputError::DimensionMismatch {
                what,
                expected,
                got: v.len(),
            });
        }
        Ok(())
    }

    /// [`NonFinite`](Self::NonFinite) naming `what` and the first NaN or ±∞ of `v`, if any.
    ///
    /// # Errors
    /// That value.
    pub fn check_finite(what: &'static str, v: &[f64]) -> Result<(), Self> {
        match v.iter().position(|x| !x.is_finite()) {
            None => Ok(()),
            Some(index) => Err(InputError::NonFinite { what, index }),
        }
    }
}

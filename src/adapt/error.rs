/// A setting of a policy or of the feedback stage that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SettingsError {
    /// A numeric setting is outside its allowed range (or not a number).
    #[error("setting `{name}` = {value} is invalid: it must be {requirement}")]
    Invalid {
        /// Name of the setting, as spelled in its settings struct.
        name: &'static str,
        /// The rejected value (counts are converted to `f64`).
        value: f64,
        /// What the value must satisfy.
        requirement: &'static str,
    },
}

/// `Ok` when `value` is finite and `>= 0`.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SettingsError::Invalid {
            name,
            value,
            requirement: "finite and >= 0",
        })
    }
}

/// `Ok` when `value` is finite and `> 0`.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SettingsError::Invalid {
            name,
            value,
            requirement: "finite and > 0",
        })
    }
}

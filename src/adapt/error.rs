use alloc::vec::Vec;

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

/// `Ok` when `ok`, else [`SettingsError::Invalid`] for setting `name` = `value`.
pub(crate) fn require(
    ok: bool,
    name: &'static str,
    value: f64,
    requirement: &'static str,
) -> Result<(), SettingsError> {
    ok.then_some(()).ok_or(SettingsError::Invalid {
        name,
        value,
        requirement,
    })
}

/// `Ok` when `value` is finite and `>= 0`.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<(), SettingsError> {
    let ok = value.is_finite() && value >= 0.0;
    require(ok, name, value, "finite and >= 0")
}

/// `Ok` when every `(name, value)` is finite and `>= 0` (the first that is not is the error).
pub(crate) fn all_non_negative(settings: &[(&'static str, f64)]) -> Result<(), SettingsError> {
    settings
        .iter()
        .try_for_each(|&(name, value)| non_negative(name, value))
}

/// `Ok` when `value` is finite and `> 0`.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), SettingsError> {
    let ok = value.is_finite() && value > 0.0;
    require(ok, name, value, "finite and > 0")
}

/// `Ok` when the count `value` is at least 1.
pub(crate) fn at_least_one(name: &'static str, value: u64) -> Result<(), SettingsError> {
    require(value >= 1, name, value as f64, "at least 1")
}

/// Reserves room for exactly `n` more elements in `v`, or [`SettingsError::Invalid`] for
/// setting `name` = `n` when that cannot be allocated.
pub(crate) fn reserve_exact<T>(
    v: &mut Vec<T>,
    n: usize,
    name: &'static str,
) -> Result<(), SettingsError> {
    let ok = v.try_reserve_exact(n).is_ok();
    require(ok, name, n as f64, "small enough to allocate")
}

use serde::{Deserialize, Serialize};

/// A parameter adaptation: a tunable parameter changed from one value to another.
///
/// Serialises as `{time_s, parameter, from, to}`.
///
/// # Example
///
/// ```
/// use infotwin::report::AdaptationRecord;
///
/// let a = AdaptationRecord {
///     time_s: 22.0,
///     parameter: "estimator_noise_scale".into(),
///     from: 1.0,
///     to: 1.5,
/// };
/// let json = serde_json::to_string(&a)?;
/// assert_eq!(json, r#"{"time_s":22.0,"parameter":"estimator_noise_scale","from":1.0,"to":1.5}"#);
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptationRecord {
    /// Time, s.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub time_s: f64,
    /// Parameter name.
    pub parameter: String,
    /// Old value.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub from: f64,
    /// New value.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub to: f64,
}

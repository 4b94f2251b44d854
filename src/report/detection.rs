use serde::{Deserialize, Serialize};

/// A twin detection: a metric of a channel left its baseline.
///
/// Serialises as `{time_s, channel, metric, direction, z, cause}`.
///
/// # Example
///
/// ```
/// use infotwin::report::DetectionRecord;
///
/// let d = DetectionRecord {
///     time_s: 21.4,
///     channel: "x".into(),
///     metric: "psi".into(),
///     direction: "down".into(),
///     z: -4.2,
///     cause: "disturbance".into(),
/// };
/// let json = serde_json::to_string(&d)?;
/// assert!(json.starts_with(r#"{"time_s":21.4,"channel":"x""#));
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectionRecord {
    /// Time, s.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub time_s: f64,
    /// Twin channel.
    pub channel: String,
    /// Metric (`psi`, `asymmetry`, `memory`).
    pub metric: String,
    /// `up` or `down`.
    pub direction: String,
    /// Standardised deviation.
    #[serde(deserialize_with = "super::json::f64_or_nan")]
    pub z: f64,
    /// Attributed cause.
    pub cause: String,
}

use std::path::Path;

use serde::Serialize;

use super::ReportError;

/// `value` as pretty-printed JSON (two-space indent, as `serde_json::to_string_pretty`) with
/// a final newline.
///
/// Non-finite floats become `null` (serde_json's rule).
pub fn to_json_pretty<T: Serialize + ?Sized>(value: &T) -> Result<String, ReportError> {
    let mut s = serde_json::to_string_pretty(value)?;
    s.push('\n');
    Ok(s)
}

/// Writes `value` to `path` (created or truncated) as [`to_json_pretty`] renders it.
///
/// # Example
///
/// ```
/// use infotwin::report::{write_json, Percentiles};
///
/// #[derive(serde::Serialize)]
/// struct Summary {
///     scenario: String,
///     solve_us: Percentiles,
/// }
///
/// let s = Summary {
///     scenario: "nominal".into(),
///     solve_us: Percentiles::from_samples(&[1.0, 3.0]),
/// };
/// let path = std::env::temp_dir().join(format!("infotwin-doc-json-{}.json", std::process::id()));
/// write_json(&path, &s)?;
/// let text = std::fs::read_to_string(&path)?;
/// assert!(text.starts_with("{\n  \"scenario\": \"nominal\",") && text.ends_with("}\n"));
/// std::fs::remove_file(&path)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn write_json<T: Serialize + ?Sized>(
    path: impl AsRef<Path>,
    value: &T,
) -> Result<(), ReportError> {
    std::fs::write(path, to_json_pretty(value)?)?;
    Ok(())
}

/// Reads a float that JSON may hold as `null`: serde_json writes NaN and ±∞ as `null` (see
/// [`to_json_pretty`]), and such a file must still load; `null` reads as NaN.
pub(crate) fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

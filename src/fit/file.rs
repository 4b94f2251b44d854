//! Saving and loading a fitted twin as JSON (feature `report`), and reusing it while it fits.

use std::path::Path;
use std::string::{String, ToString};

use super::fitted::{FittedTwin, RefitReason, FITTED_VERSION};
use super::pipeline::{fit, FitData};
use super::spec::{FitError, FitSpec};

/// Errors of reading or writing a fitted twin file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FitFileError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a fitted twin.
    #[error("{path}: not a fitted twin: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message.
        message: String,
    },
    /// Another format version.
    #[error("{path}: fitted twin format version {found}, this build reads version {expected}")]
    Version {
        /// The file.
        path: String,
        /// In the file.
        found: u32,
        /// This build's.
        expected: u32,
    },
}

#[derive(serde::Deserialize)]
struct VersionOnly {
    version: u32,
}

impl FittedTwin {
    /// Writes the fitted twin as pretty JSON (the parent directory is created).
    ///
    /// # Errors
    /// [`FitFileError::Io`], [`FitFileError::Parse`] (a value JSON cannot hold).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), FitFileError> {
        let path = path.as_ref();
        let name = || path.display().to_string();
        let text = serde_json::to_string_pretty(self).map_err(|e| FitFileError::Parse {
            path: name(),
            message: e.to_string(),
        })?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| FitFileError::Io {
                path: name(),
                source,
            })?;
        }
        std::fs::write(path, text).map_err(|source| FitFileError::Io {
            path: name(),
            source,
        })
    }

    /// Reads a fitted twin; the version is checked before the rest is parsed.
    ///
    /// # Errors
    /// [`FitFileError`].
    pub fn load(path: impl AsRef<Path>) -> Result<FittedTwin, FitFileError> {
        let path = path.as_ref();
        let name = || path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| FitFileError::Io {
            path: name(),
            source,
        })?;
        let parse = |message: serde_json::Error| FitFileError::Parse {
            path: name(),
            message: message.to_string(),
        };
        let v: VersionOnly = serde_json::from_str(&text).map_err(parse)?;
        if v.version != FITTED_VERSION {
            return Err(FitFileError::Version {
                path: name(),
                found: v.version,
                expected: FITTED_VERSION,
            });
        }
        serde_json::from_str(&text).map_err(parse)
    }
}

/// Whether [`load_or_fit`] reused the file or fitted anew, and why.
#[derive(Clone, Debug, PartialEq)]
pub enum FitOrigin {
    /// The file matched the spec and was reused.
    Loaded,
    /// The twin was fitted (and saved), for this reason.
    Fitted(RefitReason),
}

impl core::fmt::Display for FitOrigin {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitOrigin::Loaded => write!(f, "reused (the file matches the spec)"),
            FitOrigin::Fitted(r) => write!(f, "fitted anew: {r}"),
        }
    }
}

/// Errors of [`load_or_fit`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadOrFitError<E> {
    /// The fit data could not be produced (the caller's error).
    #[error("producing the fit data: {0}")]
    Data(E),
    /// The fit failed.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The fitted twin could not be saved.
    #[error(transparent)]
    Save(FitFileError),
}

/// The fitted twin at `path` if it matches `spec` (version, period, channels and binning,
/// settings, data tag — [`FittedTwin::mismatch`]), else a new fit on `fit_data()` — called
/// only then — saved at `path`. With `refit`, fits anyway. Returns the twin and what
/// happened, with the reason, for the caller to print.
///
/// # Errors
/// [`LoadOrFitError`].
pub fn load_or_fit<E>(
    path: impl AsRef<Path>,
    spec: &FitSpec,
    refit: bool,
    fit_data: impl FnOnce() -> Result<FitData, E>,
) -> Result<(FittedTwin, FitOrigin), LoadOrFitError<E>> {
    let path = path.as_ref();
    let reason = if refit {
        RefitReason::Forced
    } else if !path.exists() {
        RefitReason::Missing
    } else {
        match FittedTwin::load(path) {
            Ok(f) => match f.mismatch(spec) {
                None => return Ok((f, FitOrigin::Loaded)),
                Some(r) => r,
            },
            Err(FitFileError::Version {
                found, expected, ..
            }) => RefitReason::Version { found, expected },
            Err(e) => RefitReason::Unreadable(e.to_string()),
        }
    };
    let data = fit_data().map_err(LoadOrFitError::Data)?;
    let fitted = fit(spec, &data)?;
    fitted.save(path).map_err(LoadOrFitError::Save)?;
    Ok((fitted, FitOrigin::Fitted(reason)))
}

//! Settings of a study, the one-process run, and the `validation.json` writer.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::{io, StudyError};
use super::merge::merge;
use super::results::Validation;
use super::seeds::{SeedError, SeedRoles, Shard};
use super::shard::run_shard;
use super::{Plan, Progress};
use crate::batch::FailurePolicy;

/// Settings of a study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Which seeds each stage uses.
    pub seeds: SeedRoles,
    /// Target false alarms per hour (default 1).
    pub far_per_hour: f64,
    /// A smoke run of the machinery: 2 twin configurations instead of the sweep (use with
    /// [`SeedRoles::standard`]`(.., true)` for few training runs).
    pub quick: bool,
    /// When the study fails as a whole: a closed loop that fails (an error, a panic) is listed
    /// and left out of every figure; the study stops only when more than this share of the
    /// recorded (or of the adapting) loops failed. A shard checks its own loops, [`merge`]
    /// all of them.
    pub failure: FailurePolicy,
}

impl Settings {
    /// The standard seeds from `seed_start` with `seeds` test seeds, 1 false alarm per hour,
    /// the full sweep and the default failure policy.
    ///
    /// # Errors
    /// As [`SeedRoles::standard`].
    pub fn standard(seed_start: u64, seeds: u64) -> Result<Self, SeedError> {
        Ok(Settings {
            seeds: SeedRoles::standard(seed_start, seeds, false)?,
            far_per_hour: 1.0,
            quick: false,
            failure: FailurePolicy::default(),
        })
    }
}

/// Runs the whole study in one process (one shard of one, then [`merge`]) and writes its
/// figures under `out/figures/`. Write the result with [`write_validation`].
///
/// # Errors
/// As [`run_shard`] and [`merge`].
pub fn run(
    plan: &dyn Plan,
    st: &Settings,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Validation, StudyError> {
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let part = run_shard(plan, st, Shard::ALL, out, progress)?;
    merge(&[part], &[out.to_path_buf()], out)
}

/// Writes `out/validation.json`; without `timing` the wall-clock fields (`wall_s`,
/// `twin_us_per_cycle`, `mpc_us_per_cycle`) are left out, so that the file depends on the
/// seeds only.
///
/// # Errors
/// [`StudyError::Io`].
pub fn write_validation(out: &Path, v: &Validation, timing: bool) -> Result<PathBuf, StudyError> {
    let path = out.join("validation.json");
    let mut v = v.clone();
    if !timing {
        v.wall_s = None;
        v.twin_us_per_cycle = None;
        v.mpc_us_per_cycle = None;
    }
    crate::report::write_json(&path, &v).map_err(|e| io(&path, e))?;
    Ok(path)
}

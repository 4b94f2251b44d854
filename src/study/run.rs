//! Settings of a study, the one-process run, and the `validation.json` writer.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::{io, StudyError};
use super::merge::merge;
use super::protocol::Protocol;
use super::results::Validation;
use super::seeds::{SeedRoles, Shard};
use super::shard::run_shard;
use super::{Plan, Progress};
use crate::batch::FailurePolicy;

/// Settings of a study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// The pre-registered protocol (deadlines, matched rates, threshold scales, intervals,
    /// goals); the plan's plant must have an entry.
    pub protocol: Protocol,
    /// Which seeds each stage uses.
    pub seeds: SeedRoles,
    /// Target false alarms per hour (default 1).
    pub far_per_hour: f64,
    /// A smoke run of the machinery: 2 twin configurations instead of the sweep (use with
    /// [`Settings::new`] with `quick`, for few training runs).
    pub quick: bool,
    /// When the study fails as a whole: a closed loop that fails (an error, a panic) is listed
    /// and left out of every figure; the study stops only when more than this share of the
    /// recorded (or of the adapting) loops failed. A shard checks its own loops, [`merge`]
    /// all of them.
    pub failure: FailurePolicy,
}

impl Settings {
    /// The settings of `protocol` for `plant`: its seed roles with `seeds` test seeds from
    /// `seed_start` ([`SeedRoles::from_protocol`]), thresholds calibrated to the goals' rate,
    /// the full sweep (or with `quick` the smoke run) and the default failure policy.
    ///
    /// # Errors
    /// [`StudyError::Protocol`] without an entry for `plant`; [`StudyError::Seeds`].
    pub fn new(
        protocol: Protocol,
        plant: &str,
        seed_start: u64,
        seeds: u64,
        quick: bool,
    ) -> Result<Self, StudyError> {
        let runs = protocol.plant(plant)?.nominal_test_runs_per_seed;
        Ok(Settings {
            seeds: SeedRoles::from_protocol(&protocol.seeds, runs, seed_start, seeds, quick)?,
            far_per_hour: protocol.goals.at_far_per_hour,
            quick,
            failure: FailurePolicy::default(),
            protocol,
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

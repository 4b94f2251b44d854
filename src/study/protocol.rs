//! The pre-registered protocol: a committed JSON file (`docs/validation-protocol.json`) that
//! fixes, before a study runs, its detection deadlines, the false-alarm rates detectors are
//! compared at, the threshold scales of the operating characteristics, the seed roles, the
//! intervals' level and the goals. The study reads it and refuses to run without it; its text
//! is quoted in the validation document before the results.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::stats::Bootstrap;

/// The version of the protocol format this build reads.
pub const PROTOCOL_VERSION: u32 = 5;

/// Why a protocol was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// The file could not be read.
    #[error(
        "protocol {path}: {message} (the study does not run without its pre-registered protocol)"
    )]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Not JSON of the protocol's shape (a missing or unknown field, a wrong type).
    #[error("protocol: malformed: {0}")]
    Malformed(String),
    /// Another format version.
    #[error("protocol: version {0}, this build reads version {PROTOCOL_VERSION}")]
    Version(u32),
    /// A value out of its range.
    #[error("protocol: {field}: {message}")]
    Invalid {
        /// The field.
        field: String,
        /// Why.
        message: String,
    },
    /// The plant has no entry.
    #[error(
        "protocol: no entry for plant {0:?} (its deadline and nominal hours must be registered)"
    )]
    NoPlant(String),
}

/// `[first, last]` seeds, both included.
pub type SeedSpan = [u64; 2];

/// The seed roles of the protocol (the test seeds come from the command line).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolSeeds {
    /// The nominal run the bin edges are fitted on.
    pub edges: u64,
    /// Baseline learning runs.
    pub learn: SeedSpan,
    /// Gumbel calibration runs.
    pub calibrate: SeedSpan,
    /// Verification runs (held out of the calibration).
    pub verify: SeedSpan,
    /// Fault tuning seeds (every fault, severity 1).
    pub tune: SeedSpan,
    /// Nominal tuning runs.
    pub nominal_tune: SeedSpan,
    /// Nominal test seeds of test seed `s` are `offset + s·k … offset + s·k + k − 1` (`k` runs
    /// per test seed): disjoint from every fault run's seed, so that their noise is not the
    /// fault runs' before the onset.
    pub nominal_test_offset: u64,
}

/// The goals, as figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goals {
    /// Twin detection rate within the deadline on every fault …
    pub detection_rate: f64,
    /// … at this false-alarm rate, per hour (one of the matched rates).
    pub at_far_per_hour: f64,
    /// On abrupt faults the twin's median delay is at most this times the best classical
    /// monitor's (censored, at the matched rate); on gradual ones it is below both.
    pub abrupt_delay_ratio: f64,
    /// Diagnosis names the fault class at least this often.
    pub diagnosis_accuracy: f64,
    /// Twin-driven adaptation cuts post-fault RMSE by at least this share vs the fixed MPC.
    pub rmse_cut: f64,
    /// The goals of the twin's own adaptation policy against the classical remedy.
    pub adaptation: AdaptationGoals,
}

/// The goals of one twin policy (a cause-routed one) against the fixed MPC, the always-on
/// offset-free MPC and the nominal runs (since version 2 of the protocol).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationGoals {
    /// The policy the goals are about, by its study name (`"cause-routed-observer"`, see
    /// [`Adapt::policy_name`](super::Adapt::policy_name)).
    pub policy: String,
    /// It cuts post-fault RMSE by at least [`Goals::rmse_cut`] vs the fixed MPC on every
    /// fault where some controller of the comparison does (by its point ratio).
    pub cut_where_any_does: bool,
    /// It beats the offset-free MPC (ratio interval below 1) on at least this many faults
    /// per plant (and on each of the plant's [`PlantProtocol::adaptation_must_beat`]).
    pub beats_offset_free_on_faults: usize,
    /// On no fault is it worse than the offset-free MPC by more than this share.
    pub worse_than_offset_free_at_most: f64,
    /// On nominal runs every twin policy's RMSE is at most this share above the fixed MPC's.
    pub nominal_rmse_increase_at_most: f64,
}

/// One plant's entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantProtocol {
    /// An alarm later than this after the fault's onset is a miss, s.
    pub deadline_s: f64,
    /// Held-out nominal test runs per test seed.
    pub nominal_test_runs_per_seed: u64,
    /// Held-out nominal operation per test seed the study must have, hours.
    pub min_nominal_test_hours_per_seed: f64,
    /// Faults on which the adaptation policy must beat the offset-free MPC.
    #[serde(default)]
    pub adaptation_must_beat: Vec<String>,
    /// Whether a fault run of the paper policy must record a change of the control period
    /// (eq. 11) and fly without divergence.
    #[serde(default)]
    pub sampling_time_adaptation: bool,
}

/// The protocol file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    /// Format version ([`PROTOCOL_VERSION`]).
    pub version: u32,
    /// When and before what it was registered.
    pub registered: String,
    /// The deadline rule, in words.
    pub detection_deadline: String,
    /// False-alarm rates detectors are compared at, per hour.
    pub matched_rates_per_hour: Vec<f64>,
    /// Threshold scales of the operating characteristics (increasing, with 1 among them).
    pub threshold_scales: Vec<f64>,
    /// Two-sided level of every interval.
    pub confidence: f64,
    /// Bootstrap resamples.
    pub bootstrap_resamples: usize,
    /// Bootstrap seed.
    pub bootstrap_seed: u64,
    /// Seed roles.
    pub seeds: ProtocolSeeds,
    /// Goals.
    pub goals: Goals,
    /// Per plant.
    pub plants: BTreeMap<String, PlantProtocol>,
}

fn invalid(field: &str, message: impl Into<String>) -> ProtocolError {
    ProtocolError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn positive(field: &str, x: f64) -> Result<(), ProtocolError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("{x} is not finite and > 0")))
    }
}

fn share(field: &str, x: f64) -> Result<(), ProtocolError> {
    if x > 0.0 && x < 1.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("{x} is not in (0, 1)")))
    }
}

impl Protocol {
    /// Parses and checks a protocol.
    ///
    /// # Errors
    /// [`ProtocolError::Malformed`], [`ProtocolError::Version`], [`ProtocolError::Invalid`].
    pub fn from_json(text: &str) -> Result<Self, ProtocolError> {
        let p: Protocol =
            serde_json::from_str(text).map_err(|e| ProtocolError::Malformed(e.to_string()))?;
        p.check()?;
        Ok(p)
    }

    /// Reads and checks the protocol file at `path`.
    ///
    /// # Errors
    /// [`ProtocolError::Read`], and as [`from_json`](Self::from_json).
    pub fn load(path: &Path) -> Result<Self, ProtocolError> {
        let text = std::fs::read_to_string(path).map_err(|e| ProtocolError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Protocol::from_json(&text)
    }

    /// Checks every value's range.
    ///
    /// # Errors
    /// [`ProtocolError::Version`], [`ProtocolError::Invalid`].
    pub fn check(&self) -> Result<(), ProtocolError> {
        if self.version != PROTOCOL_VERSION {
            return Err(ProtocolError::Version(self.version));
        }
        if self.matched_rates_per_hour.is_empty() {
            return Err(invalid("matched_rates_per_hour", "empty"));
        }
        for &r in &self.matched_rates_per_hour {
            positive("matched_rates_per_hour", r)?;
        }
        for &s in &self.threshold_scales {
            positive("threshold_scales", s)?;
        }
        if self.threshold_scales.windows(2).any(|w| w[0] >= w[1]) {
            return Err(invalid("threshold_scales", "not strictly increasing"));
        }
        if !self.threshold_scales.contains(&1.0) {
            return Err(invalid(
                "threshold_scales",
                "1 (the calibrated thresholds) is not among them",
            ));
        }
        share("confidence", self.confidence)?;
        if self.bootstrap_resamples < 100 {
            return Err(invalid("bootstrap_resamples", "fewer than 100"));
        }
        let g = &self.goals;
        share("goals.detection_rate", g.detection_rate)?;
        share("goals.diagnosis_accuracy", g.diagnosis_accuracy)?;
        share("goals.rmse_cut", g.rmse_cut)?;
        share(
            "goals.adaptation.worse_than_offset_free_at_most",
            g.adaptation.worse_than_offset_free_at_most,
        )?;
        share(
            "goals.adaptation.nominal_rmse_increase_at_most",
            g.adaptation.nominal_rmse_increase_at_most,
        )?;
        positive("goals.abrupt_delay_ratio", g.abrupt_delay_ratio)?;
        if !self.matched_rates_per_hour.contains(&g.at_far_per_hour) {
            return Err(invalid(
                "goals.at_far_per_hour",
                "not one of matched_rates_per_hour",
            ));
        }
        if self.plants.is_empty() {
            return Err(invalid("plants", "empty"));
        }
        for (name, p) in &self.plants {
            positive(&format!("plants.{name}.deadline_s"), p.deadline_s)?;
            positive(
                &format!("plants.{name}.min_nominal_test_hours_per_seed"),
                p.min_nominal_test_hours_per_seed,
            )?;
            if p.nominal_test_runs_per_seed == 0 {
                return Err(invalid(
                    &format!("plants.{name}.nominal_test_runs_per_seed"),
                    "0",
                ));
            }
        }
        Ok(())
    }

    /// The entry of `plant`.
    ///
    /// # Errors
    /// [`ProtocolError::NoPlant`].
    pub fn plant(&self, plant: &str) -> Result<&PlantProtocol, ProtocolError> {
        self.plants
            .get(plant)
            .ok_or_else(|| ProtocolError::NoPlant(plant.into()))
    }

    /// The bootstrap of the protocol.
    pub fn bootstrap(&self) -> Bootstrap {
        Bootstrap {
            resamples: self.bootstrap_resamples,
            level: self.confidence,
            seed: self.bootstrap_seed,
        }
    }
}

/// A matched rate as written in `validation.json`'s keys (`1.0` → `"1"`, `0.1` → `"0.1"`).
pub fn rate_key(rate: f64) -> String {
    format!("{rate}")
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = include_str!("../../docs/validation-protocol.json");

    /// The committed protocol parses and checks, and holds both plants.
    #[test]
    fn the_committed_protocol_is_valid() {
        let p = Protocol::from_json(FILE).unwrap();
        assert_eq!(p.plant("uav").unwrap().deadline_s, 10.0);
        assert_eq!(p.plant("cstr").unwrap().deadline_s, 1800.0);
        assert_eq!(p.matched_rates_per_hour, [1.0, 0.1]);
        assert_eq!(rate_key(1.0), "1");
        assert_eq!(rate_key(0.1), "0.1");
        assert!(matches!(p.plant("boat"), Err(ProtocolError::NoPlant(_))));
    }

    /// Each kind of bad protocol gets its typed error.
    #[test]
    fn malformed_protocols_are_refused() {
        let v: serde_json::Value = serde_json::from_str(FILE).unwrap();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v = v.clone();
            f(&mut v);
            Protocol::from_json(&v.to_string())
        };
        assert!(matches!(
            Protocol::from_json("{"),
            Err(ProtocolError::Malformed(_))
        ));
        assert!(matches!(
            edit(&|v| v["surprise"] = 1.into()),
            Err(ProtocolError::Malformed(_))
        ));
        assert!(matches!(
            edit(&|v| {
                v.as_object_mut().unwrap().remove("goals");
            }),
            Err(ProtocolError::Malformed(_))
        ));
        assert_eq!(
            edit(&|v| v["version"] = 1.into()),
            Err(ProtocolError::Version(1))
        );
        for (field, change) in [
            ("threshold_scales", serde_json::json!([0.5, 2.0])),
            ("threshold_scales", serde_json::json!([2.0, 1.0])),
            ("matched_rates_per_hour", serde_json::json!([])),
            ("matched_rates_per_hour", serde_json::json!([-1.0])),
            ("confidence", serde_json::json!(1.0)),
        ] {
            let got = edit(&|v| v[field] = change.clone());
            assert!(
                matches!(&got, Err(ProtocolError::Invalid { field: f, .. }) if f == field),
                "{field}: {got:?}"
            );
        }
        let got = edit(&|v| v["plants"]["cstr"]["deadline_s"] = (-1.0).into());
        assert!(matches!(got, Err(ProtocolError::Invalid { .. })), "{got:?}");
        let got = edit(&|v| v["goals"]["at_far_per_hour"] = 3.0.into());
        assert!(matches!(got, Err(ProtocolError::Invalid { .. })), "{got:?}");
        let missing = Protocol::load(Path::new("/nonexistent/protocol.json"));
        assert!(matches!(missing, Err(ProtocolError::Read { .. })));
    }
}

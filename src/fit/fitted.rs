//! The fitted twin: one versioned file with everything needed to rebuild the twin, and where
//! its numbers came from.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use super::spec::FitSpec;
use super::{hours, Recording};
use crate::twin::{
    same_period, Baseline, BaselineError, ChannelBaseline, ChannelSpec, DetectorSettings,
    FrozenDistribution, MetricStats, Twin, TwinChannel, TwinError, BASELINE_VERSION, N_METRICS,
    N_TESTS,
};

/// Format version of a [`FittedTwin`]; loading another version is refused (and
/// [`load_or_fit`](super::load_or_fit) refits).
pub const FITTED_VERSION: u32 = 1;

/// Bin edges of each `S` feature and of each `A` feature of a channel.
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FeatureEdges {
    /// Per `S` feature.
    pub s: Vec<Vec<f64>>,
    /// Per `A` feature.
    pub a: Vec<Vec<f64>>,
}

/// One channel of a fitted twin: what it watches (its [`ChannelSpec`], whose fields stand at
/// the top level of the channel's JSON object and which the channel reads as through
/// [`Deref`](core::ops::Deref)), its binning, its baseline and thresholds.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FittedChannel {
    /// Name, feature selection, lag, window and estimator.
    #[cfg_attr(feature = "serde", serde(flatten))]
    pub spec: ChannelSpec,
    /// Quantile bin edges.
    pub edges: FeatureEdges,
    /// Thresholds per metric and test (by name; `null`: disabled).
    #[cfg_attr(feature = "serde", serde(with = "by_metric::thresholds"))]
    pub thresholds: [[Option<f64>; N_TESTS]; N_METRICS],
    /// Baseline statistics per metric (by name).
    #[cfg_attr(feature = "serde", serde(with = "by_metric::stats"))]
    pub stats: [MetricStats; N_METRICS],
    /// The frozen baseline distribution.
    pub distribution: FrozenDistribution,
}

impl FittedChannel {
    /// The channel's spec (a copy).
    pub fn spec(&self) -> ChannelSpec {
        self.spec.clone()
    }
}

impl core::ops::Deref for FittedChannel {
    type Target = ChannelSpec;

    fn deref(&self) -> &ChannelSpec {
        &self.spec
    }
}

/// Runs and hours of one role.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DataUse {
    /// Recordings.
    pub runs: usize,
    /// Their hours.
    pub hours: f64,
}

impl DataUse {
    /// Runs and hours of `recs`.
    pub fn of(recs: &[Recording]) -> Self {
        DataUse {
            runs: recs.len(),
            hours: hours(recs),
        }
    }
}

/// What the calibration used.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CalibrationRecord {
    /// Recordings.
    pub runs: usize,
    /// Their hours.
    pub hours: f64,
    /// Complete blocks recorded (for the statistic with the most).
    pub blocks: usize,
    /// Blocks needed.
    pub blocks_needed: usize,
    /// Cycles per block.
    pub block_cycles: usize,
}

/// What the verification saw.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct VerificationRecord {
    /// Verification was skipped on purpose (`FitSpec::verify = false`): the thresholds are
    /// the calibration's, unverified.
    pub skipped: bool,
    /// Held-out recordings.
    pub runs: usize,
    /// Their hours.
    pub hours: f64,
    /// Hours required ([`nominal_hours_needed`](super::nominal_hours_needed) or the spec's
    /// minimum).
    pub hours_needed: f64,
    /// The spec's explicit minimum, if one was set.
    pub min_hours: Option<f64>,
    /// Merged alarms allowed: `floor(far_per_hour × hours)`.
    pub allowed_alarms: u64,
    /// Merged alarms the calibrated (unscaled) thresholds raised on the verification runs.
    pub alarms_at_calibration: u64,
    /// Merged alarms at the final thresholds.
    pub alarms: u64,
    /// The factor every threshold was multiplied by (1: the calibration held).
    pub factor: f64,
}

/// A fitted twin: per channel the `S` and `A` feature selection, lag, window, estimator, edges,
/// baseline and thresholds; the control period; the settings it was fitted with; and the
/// provenance — runs and hours used for the edges, learning, calibration and verification,
/// the factor the verification needed and the false alarms it saw.
///
/// Made by [`fit`](super::fit); rebuilt into a [`Twin`] by [`Twin::from_fitted`]; with feature
/// `report`, saved and loaded as JSON ([`save`](Self::save), [`load`](Self::load)).
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub struct FittedTwin {
    /// [`FITTED_VERSION`].
    pub version: u32,
    /// Control period, s.
    pub dt_s: f64,
    /// Target false alarms per hour.
    pub far_per_hour: f64,
    /// Quantile bins per feature.
    pub bins: u32,
    /// Add-α smoothing of the frozen distributions.
    pub smoothing: f64,
    /// Calibration block, in windows.
    pub block_windows: usize,
    /// Verification alarm merging gap, cycles.
    pub merge_gap_cycles: usize,
    /// The detectors' settings.
    pub detector: DetectorSettings,
    /// What the fit data were (the spec's `data_tag`).
    pub data_tag: String,
    /// Per channel.
    pub channels: Vec<FittedChannel>,
    /// The recordings the edges were fitted on.
    pub edges_from: DataUse,
    /// The recordings the baseline was learned on.
    pub learning: DataUse,
    /// The calibration.
    pub calibration: CalibrationRecord,
    /// The verification.
    pub verification: VerificationRecord,
    /// The learned diagnosis, fitted on labelled fault recordings by
    /// [`score::fit_diagnosis`](crate::score::fit_diagnosis) (`None`: the paper's rules only).
    /// [`Twin::from_fitted`] installs it.
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub diagnosis: Option<FittedDiagnosis>,
    /// The classical error CUSUM fitted on the same data to the same rate
    /// ([`fit_error_cusum`](super::fit_error_cusum)), the yardstick a report shows beside the
    /// twin; an optional section with its own version (files without it load).
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub error_cusum: Option<super::FittedErrorCusum>,
}

/// The learned diagnosis of a [`FittedTwin`] and what it was fitted on.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FittedDiagnosis {
    /// Labelled fault recordings that gave a training signature.
    pub runs: usize,
    /// Fault recordings without one (no cause label, no alarm after the onset, or a window cut
    /// short by the recording's end).
    pub skipped: usize,
    /// The fitted classes, their acceptance radii and the signature settings.
    pub model: crate::twin::SignatureDiagnosis,
}

impl FittedTwin {
    /// A twin over the fitted channels (feature selection, lag, window, estimator, edges)
    /// with the fitted detector settings and calibration block, but no baseline: for metrics
    /// only, or to learn another baseline on the same edges. [`Twin::from_fitted`] adds the
    /// baseline, thresholds and learned diagnosis.
    ///
    /// # Errors
    /// [`TwinError::Channel`] for a channel that cannot be built.
    pub fn bare_twin(&self) -> Result<Twin, TwinError> {
        let mut channels = Vec::with_capacity(self.channels.len());
        for c in &self.channels {
            channels.push(TwinChannel::from_edges(
                c.spec(),
                c.edges.s.clone(),
                c.edges.a.clone(),
            )?);
        }
        Ok(Twin::new(channels, self.dt_s)
            .with_detector_settings(self.detector)
            .with_calibration_block(self.block_windows))
    }

    /// The spec this twin was fitted with (compared by [`load_or_fit`](super::load_or_fit)).
    pub fn spec(&self) -> FitSpec {
        FitSpec {
            dt_s: self.dt_s,
            channels: self.channels.iter().map(FittedChannel::spec).collect(),
            bins: self.bins,
            smoothing: self.smoothing,
            far_per_hour: self.far_per_hour,
            block_windows: self.block_windows,
            merge_gap_cycles: self.merge_gap_cycles,
            detector: self.detector,
            verify: !self.verification.skipped,
            min_verification_hours: self.verification.min_hours,
            data_tag: self.data_tag.clone(),
        }
    }

    /// The baseline (statistics, thresholds, distributions) of the fitted channels.
    pub fn baseline(&self) -> Baseline {
        Baseline {
            version: BASELINE_VERSION,
            runs: u32::try_from(self.learning.runs).unwrap_or(u32::MAX),
            dt_s: self.dt_s,
            channels: self
                .channels
                .iter()
                .map(|c| ChannelBaseline {
                    name: c.name.clone(),
                    lag: c.lag,
                    window: c.window,
                    s_edges: c.edges.s.clone(),
                    a_edges: c.edges.a.clone(),
                    stats: c.stats,
                    thresholds: c.thresholds,
                    distribution: c.distribution.clone(),
                })
                .collect(),
        }
    }

    /// Why this file does not fit `spec` (`None`: it does) — version, period, channels and
    /// binning, then the other settings.
    pub fn mismatch(&self, spec: &FitSpec) -> Option<RefitReason> {
        if self.version != FITTED_VERSION {
            return Some(RefitReason::Version {
                found: self.version,
                expected: FITTED_VERSION,
            });
        }
        if !same_period(self.dt_s, spec.dt_s) {
            return Some(RefitReason::Dt {
                file_dt_s: self.dt_s,
                spec_dt_s: spec.dt_s,
            });
        }
        let mine = self.spec();
        if mine.channels != spec.channels {
            let names = |c: &[ChannelSpec]| -> Vec<String> {
                c.iter()
                    .map(|c| {
                        format!(
                            "{} (S {:?}, A {:?}, lag {}, window {}, {:?})",
                            c.name, c.s_features, c.a_features, c.lag, c.window, c.estimator
                        )
                    })
                    .collect()
            };
            return Some(RefitReason::Layout(format!(
                "channels in the file: {:?}; in the spec: {:?}",
                names(&mine.channels),
                names(&spec.channels)
            )));
        }
        if mine.bins != spec.bins {
            return Some(RefitReason::Layout(format!(
                "{} bins per feature in the file, {} in the spec",
                mine.bins, spec.bins
            )));
        }
        // (field, as in the file, as in the spec), each written with the given format
        macro_rules! setting {
            ($field:ident, $fmt:literal) => {
                (
                    stringify!($field),
                    format!($fmt, mine.$field),
                    format!($fmt, spec.$field),
                )
            };
        }
        let settings: [(&str, String, String); 8] = [
            setting!(far_per_hour, "{}"),
            setting!(smoothing, "{}"),
            setting!(block_windows, "{}"),
            setting!(merge_gap_cycles, "{}"),
            setting!(detector, "{:?}"),
            setting!(verify, "{}"),
            setting!(min_verification_hours, "{:?}"),
            setting!(data_tag, "{:?}"),
        ];
        for (field, file, wanted) in settings {
            if file != wanted {
                return Some(RefitReason::Settings(format!(
                    "{field} is {file} in the file, {wanted} in the spec"
                )));
            }
        }
        if let Err(e) = Twin::from_fitted(self) {
            return Some(RefitReason::Invalid(format!("{e}")));
        }
        None
    }
}

/// Why [`load_or_fit`](super::load_or_fit) fitted instead of loading.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum RefitReason {
    /// No file at the path.
    Missing,
    /// Asked to refit.
    Forced,
    /// The file could not be read or parsed.
    Unreadable(String),
    /// Another format version.
    Version {
        /// In the file.
        found: u32,
        /// This build's.
        expected: u32,
    },
    /// Another control period.
    Dt {
        /// In the file, s.
        file_dt_s: f64,
        /// In the spec, s.
        spec_dt_s: f64,
    },
    /// Other channels or binning.
    Layout(String),
    /// Other settings (rate, smoothing, blocks, merging, detector, verification, data tag).
    Settings(String),
    /// The file parsed but does not rebuild a twin.
    Invalid(String),
}

impl core::fmt::Display for RefitReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RefitReason::Missing => write!(f, "no fitted twin file yet"),
            RefitReason::Forced => write!(f, "a refit was asked for"),
            RefitReason::Unreadable(e) => write!(f, "the file is unreadable: {e}"),
            RefitReason::Version { found, expected } => write!(
                f,
                "the file has format version {found}, this build writes version {expected}"
            ),
            RefitReason::Dt {
                file_dt_s,
                spec_dt_s,
            } => write!(
                f,
                "the file was fitted at dt = {file_dt_s} s, the spec asks for dt = {spec_dt_s} s"
            ),
            RefitReason::Layout(s) => write!(f, "the channel layout differs: {s}"),
            RefitReason::Settings(s) => write!(f, "a setting differs: {s}"),
            RefitReason::Invalid(s) => write!(f, "the file does not rebuild a twin: {s}"),
        }
    }
}

impl Twin {
    /// The twin a [`FittedTwin`] describes, rebuilt from the file alone: its channels (feature
    /// selection, lag, window, estimator, edges), detector settings, calibration block,
    /// baseline and thresholds, and the learned diagnosis if the file holds one (else the
    /// paper's rules). The twin starts monitoring.
    ///
    /// # Errors
    /// [`TwinError::Baseline`] ([`BaselineError::Version`]) for another format version,
    /// [`TwinError::Channel`] for a channel that cannot be built, and the errors of
    /// [`set_baseline`](Twin::set_baseline).
    pub fn from_fitted(fitted: &FittedTwin) -> Result<Twin, TwinError> {
        if fitted.version != FITTED_VERSION {
            return Err(BaselineError::Version {
                found: fitted.version,
                expected: FITTED_VERSION,
            }
            .into());
        }
        let mut twin = fitted.bare_twin()?;
        twin.set_baseline(fitted.baseline())?;
        if let Some(d) = &fitted.diagnosis {
            twin = twin.with_diagnosis(alloc::boxed::Box::new(d.model.clone()));
        }
        Ok(twin)
    }
}

/// Serde of the per-metric tables as maps keyed by metric (and test) name.
#[cfg(feature = "serde")]
mod by_metric {
    use alloc::collections::BTreeMap;
    use alloc::format;
    use alloc::string::String;

    use crate::twin::{Metric, MetricStats, Test, N_METRICS, N_TESTS};

    fn metric(name: &str) -> Option<usize> {
        Metric::ALL.iter().position(|m| m.name() == name)
    }

    pub mod thresholds {
        use super::*;
        use serde::ser::SerializeMap;
        use serde::{Deserialize, Deserializer, Serializer};

        type Table = [[Option<f64>; N_TESTS]; N_METRICS];

        struct Row<'a>(&'a [Option<f64>; N_TESTS]);

        impl serde::Serialize for Row<'_> {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                let mut m = s.serialize_map(Some(N_TESTS))?;
                for t in Test::ALL {
                    m.serialize_entry(t.name(), &self.0[t.index()])?;
                }
                m.end()
            }
        }

        pub fn serialize<S: Serializer>(v: &Table, s: S) -> Result<S::Ok, S::Error> {
            let mut m = s.serialize_map(Some(N_METRICS))?;
            for mt in Metric::ALL {
                m.serialize_entry(mt.name(), &Row(&v[mt.index()]))?;
            }
            m.end()
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Table, D::Error> {
            let raw: BTreeMap<String, BTreeMap<String, Option<f64>>> = BTreeMap::deserialize(d)?;
            let mut out = [[None; N_TESTS]; N_METRICS];
            for (name, row) in raw {
                let i = metric(&name)
                    .ok_or_else(|| serde::de::Error::custom(format!("unknown metric '{name}'")))?;
                for (test, v) in row {
                    let j = Test::ALL
                        .iter()
                        .position(|t| t.name() == test)
                        .ok_or_else(|| {
                            serde::de::Error::custom(format!("unknown test '{test}'"))
                        })?;
                    out[i][j] = v;
                }
            }
            Ok(out)
        }
    }

    pub mod stats {
        use super::*;
        use serde::ser::SerializeMap;
        use serde::{Deserialize, Deserializer, Serializer};

        type Table = [MetricStats; N_METRICS];

        pub fn serialize<S: Serializer>(v: &Table, s: S) -> Result<S::Ok, S::Error> {
            let mut m = s.serialize_map(Some(N_METRICS))?;
            for mt in Metric::ALL {
                m.serialize_entry(mt.name(), &v[mt.index()])?;
            }
            m.end()
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Table, D::Error> {
            let raw: BTreeMap<String, MetricStats> = BTreeMap::deserialize(d)?;
            let mut out: [Option<MetricStats>; N_METRICS] = [None; N_METRICS];
            for (name, st) in raw {
                let i = metric(&name)
                    .ok_or_else(|| serde::de::Error::custom(format!("unknown metric '{name}'")))?;
                out[i] = Some(st);
            }
            let mut table = [MetricStats {
                mean: 0.0,
                std: MetricStats::STD_FLOOR,
                samples: 0,
            }; N_METRICS];
            for (i, st) in out.into_iter().enumerate() {
                table[i] = st.ok_or_else(|| {
                    serde::de::Error::custom(format!(
                        "missing statistics of metric '{}'",
                        Metric::ALL[i].name()
                    ))
                })?;
            }
            Ok(table)
        }
    }
}

//! The learned diagnosis: the deviation signature of an alarm, and an open-set classifier of
//! signatures fitted from labelled faults that names a cause a fixed number of cycles after the
//! alarm.
//!
//! **Signature.** From the cycle of an alarm on, for `N` cycles (the alarm's own cycle is the
//! first), the share of those cycles in which each (channel, metric, direction) deviation was
//! active — whichever test fired it, counted once per cycle. A vector of
//! `channels × N_METRICS × 2` values in `[0, 1]`, laid out by [`signature_index`].
//!
//! **Classes.** Per cause: the centroid of its training signatures, a per-entry spread (the
//! sample standard deviation, at least `spread_floor`), and an acceptance radius. Distances to
//! a class are standardised by its spread — `sqrt(Σ ((x − centroid) / spread)²)`, a diagonal
//! Mahalanobis distance — so a deviation the class never showed (spread at its floor) weighs
//! heavily, and one that varies within the class weighs little. The radius is the `quantile`
//! of the training signatures' leave-one-out distances (each to the centroid of the others),
//! times `margin`, at least `floor`. A signature is named after the class it is nearest to
//! *relative to that class's radius*, and only when it lies within the radius; otherwise the
//! answer is [`Cause::Unknown`] (open set: a fault unlike every fitted class is not forced
//! into one).

use alloc::vec::Vec;

use super::baseline::N_METRICS;
use super::deviation::{Deviation, Direction, Metric};
use super::diagnose::{ActiveDeviations, CycleEvidence, Diagnose, LateDiagnosis, PaperRules};
use crate::signal::Cause;

/// Default signature window, cycles.
pub const DEFAULT_WINDOW_CYCLES: usize = 100;

/// Largest signature window, cycles.
pub const MAX_WINDOW_CYCLES: usize = 1_000_000;

/// Errors of the learned diagnosis.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SignatureError {
    /// A setting is out of range.
    #[error("signature setting {what} = {value} is out of range ({range})")]
    Config {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The accepted range.
        range: &'static str,
    },
    /// No usable training signature (none given, or all non-finite or of mismatched length).
    #[error("no usable training signature ({rejected} rejected)")]
    NoTraining {
        /// Signatures rejected.
        rejected: usize,
    },
}

/// Every cause, in declaration order (for [`cause_from_name`]).
const CAUSES: [Cause; 6] = [
    Cause::ModelMismatch,
    Cause::ConstraintsTooTight,
    Cause::PredictionModelError,
    Cause::EnvironmentChange,
    Cause::SensorDegradation,
    Cause::Unknown,
];

/// The cause whose [`Cause::name`] is `name` (`"model_mismatch"`, …), if any.
///
/// ```
/// use infotwin::signal::Cause;
/// use infotwin::twin::cause_from_name;
/// assert_eq!(cause_from_name("sensor_degradation"), Some(Cause::SensorDegradation));
/// assert_eq!(cause_from_name("gremlins"), None);
/// ```
pub fn cause_from_name(name: &str) -> Option<Cause> {
    CAUSES.into_iter().find(|c| c.name() == name)
}

/// Length of a signature over `channels` channels: `channels × N_METRICS × 2`.
pub fn signature_len(channels: usize) -> usize {
    channels.saturating_mul(N_METRICS * 2)
}

/// Position of a (channel, metric, direction) in a signature:
/// `(channel × N_METRICS + metric index) × 2 + (1 if down)`.
pub fn signature_index(channel: usize, metric: Metric, direction: Direction) -> usize {
    channel
        .saturating_mul(N_METRICS)
        .saturating_add(metric.index())
        .saturating_mul(2)
        .saturating_add(usize::from(direction == Direction::Down))
}

fn check_window(window_cycles: usize) -> Result<(), SignatureError> {
    if (1..=MAX_WINDOW_CYCLES).contains(&window_cycles) {
        Ok(())
    } else {
        Err(SignatureError::Config {
            what: "window_cycles",
            value: window_cycles as f64,
            range: "1..=MAX_WINDOW_CYCLES",
        })
    }
}

/// Accumulates the signature of one alarm over its window of cycles.
///
/// ```
/// use infotwin::twin::{ActiveDeviations, Deviation, Direction, Metric, SignatureWindow, Test,
///                      signature_index};
/// let dev = Deviation { channel: 0, metric: Metric::Psi, direction: Direction::Down, z: -4.0,
///                       test: Test::Magnitude, time_s: 1.0, onset_s: 1.0 };
/// let mut w = SignatureWindow::new(4, 1, 1.0)?;
/// let (on, off): (&[Deviation], &[Deviation]) = (&[dev, Deviation { test: Test::Cusum, ..dev }], &[]);
/// assert!(!w.add(&ActiveDeviations::from_slices(&[on])));   // two tests, counted once
/// assert!(!w.add(&ActiveDeviations::from_slices(&[off])));
/// assert!(!w.add(&ActiveDeviations::from_slices(&[on])));
/// assert!(w.add(&ActiveDeviations::from_slices(&[off])));    // 4 cycles: complete
/// assert_eq!(w.signature()[signature_index(0, Metric::Psi, Direction::Down)], 0.5);
/// # Ok::<(), infotwin::twin::SignatureError>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct SignatureWindow {
    window_cycles: usize,
    alarm_time_s: f64,
    seen: usize,
    counts: Vec<u32>,
    /// The cycle (1-based) at which each entry was last counted, so that two tests firing the
    /// same deviation count once.
    stamp: Vec<usize>,
}

impl SignatureWindow {
    /// An empty window of `window_cycles` cycles over `channels` channels, for the alarm at
    /// `alarm_time_s`.
    ///
    /// # Errors
    /// [`SignatureError::Config`] unless `1 ≤ window_cycles ≤ MAX_WINDOW_CYCLES`.
    pub fn new(
        window_cycles: usize,
        channels: usize,
        alarm_time_s: f64,
    ) -> Result<Self, SignatureError> {
        check_window(window_cycles)?;
        let mut w = SignatureWindow {
            window_cycles,
            ..SignatureWindow::default()
        };
        w.restart(channels, alarm_time_s);
        Ok(w)
    }

    /// Empties the window for a new alarm (its storage is reused).
    pub fn restart(&mut self, channels: usize, alarm_time_s: f64) {
        let n = signature_len(channels);
        self.counts.clear();
        self.counts.resize(n, 0);
        self.stamp.clear();
        self.stamp.resize(n, 0);
        self.seen = 0;
        self.alarm_time_s = alarm_time_s;
    }

    /// Adds one cycle's active deviations; returns true when the window is complete (this
    /// cycle or before — a complete window ignores further cycles). Deviations on channels
    /// beyond the window's are ignored.
    pub fn add(&mut self, active: &ActiveDeviations<'_>) -> bool {
        if self.is_complete() {
            return true;
        }
        self.seen += 1;
        for c in 0..active.channels() {
            for d in active.channel(c) {
                self.count(c, d);
            }
        }
        self.is_complete()
    }

    fn count(&mut self, channel: usize, d: &Deviation) {
        let i = signature_index(channel, d.metric, d.direction);
        if let (Some(n), Some(s)) = (self.counts.get_mut(i), self.stamp.get_mut(i)) {
            if *s != self.seen {
                *s = self.seen;
                *n += 1;
            }
        }
    }

    /// True once the window has seen its `window_cycles` cycles.
    pub fn is_complete(&self) -> bool {
        self.seen >= self.window_cycles
    }

    /// Cycles added so far.
    pub fn cycles_seen(&self) -> usize {
        self.seen
    }

    /// Cycles in the window.
    pub fn window_cycles(&self) -> usize {
        self.window_cycles
    }

    /// Time of the alarm the window is for, s.
    pub fn alarm_time_s(&self) -> f64 {
        self.alarm_time_s
    }

    /// Length of the signature.
    pub fn len(&self) -> usize {
        self.counts.len()
    }

    /// True for a window over no channel.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// Share `i` of the signature: cycles with entry `i` active / `window_cycles` (0 out of
    /// range).
    pub fn share(&self, i: usize) -> f64 {
        self.counts
            .get(i)
            .map_or(0.0, |&n| f64::from(n) / self.window_cycles.max(1) as f64)
    }

    /// The signature (shares of the whole window; an incomplete window's shares are of the
    /// cycles it will have, so they only grow).
    pub fn signature(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.share(i)).collect()
    }
}

/// Settings of the learned diagnosis.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SignatureSettings {
    /// Cycles from the alarm on over which the signature is taken; the cause is named at the
    /// last of them (`window_cycles − 1` cycles after the alarm's cycle). Default 100.
    pub window_cycles: usize,
    /// Quantile of a class's leave-one-out training distances that sets its radius, in
    /// `[0, 1]` (linear interpolation between order statistics). Default 0.9.
    pub quantile: f64,
    /// Factor on that quantile, finite and `> 0`. Default 1.5.
    pub margin: f64,
    /// Smallest radius, in spreads (finite, `≥ 0`); also the radius of a class with one
    /// training signature. Default 3.
    pub floor: f64,
    /// Smallest per-entry spread, share units (finite, `> 0`). Default 0.05 (5 cycles in a
    /// window of 100).
    pub spread_floor: f64,
}

impl Default for SignatureSettings {
    fn default() -> Self {
        SignatureSettings {
            window_cycles: DEFAULT_WINDOW_CYCLES,
            quantile: 0.9,
            margin: 1.5,
            floor: 3.0,
            spread_floor: 0.05,
        }
    }
}

impl SignatureSettings {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`SignatureError::Config`] naming the first setting out of range.
    pub fn check(&self) -> Result<(), SignatureError> {
        check_window(self.window_cycles)?;
        let bad = |what, value, range| Err(SignatureError::Config { what, value, range });
        if !(0.0..=1.0).contains(&self.quantile) {
            return bad("quantile", self.quantile, "[0, 1]");
        }
        if !(self.margin.is_finite() && self.margin > 0.0) {
            return bad("margin", self.margin, "finite, > 0");
        }
        if !(self.floor.is_finite() && self.floor >= 0.0) {
            return bad("floor", self.floor, "finite, >= 0");
        }
        if !(self.spread_floor.is_finite() && self.spread_floor > 0.0) {
            return bad("spread_floor", self.spread_floor, "finite, > 0");
        }
        Ok(())
    }
}

/// One fitted class of the learned diagnosis.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SignatureClass {
    /// The cause the class names.
    #[cfg_attr(feature = "serde", serde(with = "cause_name"))]
    pub cause: Cause,
    /// Mean of its training signatures.
    pub centroid: Vec<f64>,
    /// Per-entry spread: the sample standard deviation of its training signatures, at least
    /// [`SignatureSettings::spread_floor`].
    pub spread: Vec<f64>,
    /// Acceptance radius, in spreads (standardised distance to the centroid).
    pub radius: f64,
    /// Training signatures it was fitted on.
    pub samples: usize,
}

/// The learned diagnosis, an online [`Diagnose`]: at an alarm it answers with the paper's
/// rules ([`PaperRules`], into [`Detection::cause`](super::Detection::cause)); it then
/// accumulates the alarm's signature over [`SignatureSettings::window_cycles`] cycles and names
/// the learned cause — a fitted class, or [`Cause::Unknown`] when the signature lies outside
/// every class's radius — in [`TwinReport::diagnoses`](super::TwinReport::diagnoses). An alarm
/// raised while a window is open belongs to that window's alarm.
///
/// With feature `serde` the fitted classes and settings serialise (the watch state does not).
///
/// ```
/// use infotwin::signal::Cause;
/// use infotwin::twin::{SignatureSettings, SignatureDiagnosis};
/// let train = vec![
///     (Cause::ModelMismatch, vec![0.9, 0.1, 0.0]),
///     (Cause::ModelMismatch, vec![0.8, 0.2, 0.0]),
///     (Cause::SensorDegradation, vec![0.0, 0.1, 0.9]),
///     (Cause::SensorDegradation, vec![0.1, 0.0, 0.8]),
/// ];
/// let d = SignatureDiagnosis::fit(&train, SignatureSettings::default())?;
/// assert_eq!(d.classify(&[0.85, 0.15, 0.0]), Cause::ModelMismatch);
/// assert_eq!(d.classify(&[0.0, 1.0, 0.0]), Cause::Unknown);     // like neither class
/// assert_eq!(d.classify(&[f64::NAN, 0.0, 0.0]), Cause::Unknown);
/// # Ok::<(), infotwin::twin::SignatureError>(())
/// ```
#[derive(Clone, Debug, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SignatureDiagnosis {
    config: SignatureSettings,
    classes: Vec<SignatureClass>,
    rejected: usize,
    #[cfg_attr(feature = "serde", serde(skip))]
    window: SignatureWindow,
    #[cfg_attr(feature = "serde", serde(skip))]
    watching: bool,
}

impl PartialEq for SignatureDiagnosis {
    /// Equal fits (the watch state is ignored).
    fn eq(&self, other: &Self) -> bool {
        self.config == other.config
            && self.classes == other.classes
            && self.rejected == other.rejected
    }
}

/// `sqrt(Σ ((a − b) / spread)²)`.
fn distance(a: &[f64], b: &[f64], spread: &[f64]) -> f64 {
    crate::math::sqrt(
        a.iter()
            .zip(b)
            .zip(spread)
            .map(|((x, y), s)| ((x - y) / s) * ((x - y) / s))
            .sum(),
    )
}

impl SignatureDiagnosis {
    /// Fits one class per cause from labelled signatures. Signatures with a non-finite value,
    /// or of another length than the first usable one, are rejected (counted in
    /// [`rejected`](Self::rejected)). The fit does not depend on the order of the samples.
    ///
    /// # Errors
    /// [`SignatureError::Config`] for a bad setting; [`SignatureError::NoTraining`] when no
    /// signature is usable.
    pub fn fit(
        samples: &[(Cause, Vec<f64>)],
        config: SignatureSettings,
    ) -> Result<Self, SignatureError> {
        config.check()?;
        let usable = |s: &[f64]| !s.is_empty() && s.iter().all(|x| x.is_finite());
        // the length: the most common among usable signatures (ties: the shorter), so that it
        // does not depend on the order of the samples
        let mut lens: Vec<usize> = samples
            .iter()
            .filter(|s| usable(&s.1))
            .map(|s| s.1.len())
            .collect();
        lens.sort_unstable();
        let mut dims = None;
        let mut best = 0usize;
        for run in lens.chunk_by(|a, b| a == b) {
            if run.len() > best {
                best = run.len();
                dims = Some(run[0]);
            }
        }
        let Some(dims) = dims else {
            return Err(SignatureError::NoTraining {
                rejected: samples.len(),
            });
        };
        let mut kept: Vec<(Cause, &[f64])> = samples
            .iter()
            .filter(|s| usable(&s.1) && s.1.len() == dims)
            .map(|s| (s.0, s.1.as_slice()))
            .collect();
        let rejected = samples.len() - kept.len();
        // sorted by cause, then lexicographically: sums in one order whatever the input order
        kept.sort_by(|a, b| {
            a.0.cmp(&b.0).then_with(|| {
                a.1.iter()
                    .zip(b.1)
                    .map(|(x, y)| x.total_cmp(y))
                    .find(|o| o.is_ne())
                    .unwrap_or(core::cmp::Ordering::Equal)
            })
        });
        let mut classes = Vec::new();
        for group in kept.chunk_by(|a, b| a.0 == b.0) {
            let n = group.len();
            let mut sum = alloc::vec![0.0; dims];
            for (_, s) in group {
                sum.iter_mut().zip(*s).for_each(|(a, x)| *a += x);
            }
            let centroid: Vec<f64> = sum.iter().map(|x| x / n as f64).collect();
            let mut spread = alloc::vec![0.0; dims];
            if n >= 2 {
                for (_, s) in group {
                    for ((v, x), m) in spread.iter_mut().zip(*s).zip(&centroid) {
                        *v += (x - m) * (x - m);
                    }
                }
            }
            for v in &mut spread {
                let sd = if n >= 2 {
                    crate::math::sqrt(*v / (n - 1) as f64)
                } else {
                    0.0
                };
                *v = sd.max(config.spread_floor);
            }
            let radius = if n >= 2 {
                let mut loo: Vec<f64> = group
                    .iter()
                    .map(|(_, s)| {
                        let others: Vec<f64> = sum
                            .iter()
                            .zip(*s)
                            .map(|(a, x)| (a - x) / (n - 1) as f64)
                            .collect();
                        distance(s, &others, &spread)
                    })
                    .collect();
                loo.sort_unstable_by(f64::total_cmp);
                let q = crate::stats::quantile_sorted(&loo, config.quantile).unwrap_or(0.0);
                (q * config.margin).max(config.floor)
            } else {
                config.floor
            };
            classes.push(SignatureClass {
                cause: group[0].0,
                centroid,
                spread,
                radius,
                samples: n,
            });
        }
        Ok(SignatureDiagnosis {
            config,
            classes,
            rejected,
            ..SignatureDiagnosis::default()
        })
    }

    /// The settings.
    pub fn config(&self) -> &SignatureSettings {
        &self.config
    }

    /// The fitted classes, ordered by cause.
    pub fn classes(&self) -> &[SignatureClass] {
        &self.classes
    }

    /// Training signatures rejected by the fit.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// Length of the signatures the classes were fitted on (0 without classes).
    pub fn dims(&self) -> usize {
        self.classes.first().map_or(0, |c| c.centroid.len())
    }

    /// The class nearest to the signature `share(0..len)` relative to its radius, with that
    /// ratio (distance / radius). Classes of another length, or with a non-positive spread or
    /// a non-finite or negative radius (a hostile file) are skipped; `None` when none is left or the signature has a
    /// non-finite value.
    fn nearest_by(&self, len: usize, share: impl Fn(usize) -> f64) -> Option<(Cause, f64)> {
        if (0..len).any(|i| !share(i).is_finite()) {
            return None;
        }
        let mut best: Option<(Cause, f64)> = None;
        for c in &self.classes {
            let spread_ok = c.spread.iter().all(|s| s.is_finite() && *s > 0.0);
            if c.centroid.len() != len
                || c.spread.len() != len
                || !spread_ok
                || !(c.radius.is_finite() && c.radius >= 0.0)
            {
                continue;
            }
            let d2: f64 = c
                .centroid
                .iter()
                .zip(&c.spread)
                .enumerate()
                .map(|(i, (m, s))| ((share(i) - m) / s) * ((share(i) - m) / s))
                .sum();
            let d = crate::math::sqrt(d2);
            let ratio = if c.radius > 0.0 {
                d / c.radius
            } else if d == 0.0 {
                0.0
            } else {
                f64::INFINITY
            };
            if ratio.is_nan() {
                continue;
            }
            if best.is_none_or(|b| ratio < b.1) {
                best = Some((c.cause, ratio));
            }
        }
        best
    }

    /// The class nearest to `signature` relative to its radius, and the ratio
    /// distance / radius (`≤ 1` inside the radius). `None` for a signature of another length
    /// than the classes', with a non-finite value, or without classes.
    pub fn nearest(&self, signature: &[f64]) -> Option<(Cause, f64)> {
        self.nearest_by(signature.len(), |i| signature[i])
    }

    /// The learned cause of a signature: the nearest class (relative to its radius) when the
    /// signature lies within that radius, else [`Cause::Unknown`] (also for a signature of the
    /// wrong length or with a non-finite value).
    pub fn classify(&self, signature: &[f64]) -> Cause {
        accept(self.nearest(signature))
    }
}

fn accept(nearest: Option<(Cause, f64)>) -> Cause {
    match nearest {
        Some((c, r)) if r <= 1.0 => c,
        _ => Cause::Unknown,
    }
}

impl Diagnose for SignatureDiagnosis {
    /// `"learned-signature"`.
    fn name(&self) -> &'static str {
        "learned-signature"
    }

    /// The paper's rules (the learned cause comes later, see [`Diagnose::on_cycle`]).
    fn diagnose(&self, evidence: &[Deviation]) -> Cause {
        PaperRules.diagnose(evidence)
    }

    /// Opens a window at a new alarm when none is open; names the learned cause at the
    /// window's last cycle.
    fn on_cycle(&mut self, cycle: &CycleEvidence<'_>) -> Option<LateDiagnosis> {
        if !self.watching {
            if cycle.detections.is_empty() || check_window(self.config.window_cycles).is_err() {
                return None;
            }
            self.window.window_cycles = self.config.window_cycles;
            self.window.restart(cycle.active.channels(), cycle.time_s);
            self.watching = true;
        }
        if !self.window.add(&cycle.active) {
            return None;
        }
        self.watching = false;
        let w = &self.window;
        let cause = accept(self.nearest_by(w.len(), |i| w.share(i)));
        Some(LateDiagnosis {
            alarm_time_s: w.alarm_time_s(),
            time_s: cycle.time_s,
            cause,
        })
    }

    fn reset(&mut self) {
        self.watching = false;
    }
}

/// Serde of a [`Cause`] by its name.
#[cfg(feature = "serde")]
mod cause_name {
    use super::{cause_from_name, Cause};
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &Cause, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(c.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Cause, D::Error> {
        let name = alloc::string::String::deserialize(d)?;
        cause_from_name(&name)
            .ok_or_else(|| serde::de::Error::custom(alloc::format!("unknown cause '{name}'")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates_linearly() {
        let v = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(crate::stats::quantile_sorted(&v, 0.5), Some(1.5));
        assert_eq!(crate::stats::quantile_sorted(&v, 1.0), Some(3.0));
        assert_eq!(crate::stats::quantile_sorted(&v, 0.0), Some(0.0));
        assert_eq!(crate::stats::quantile_sorted(&[], 0.5), None);
        assert_eq!(crate::stats::quantile_sorted(&v, f64::NAN), None);
    }

    #[test]
    fn every_cause_parses_from_its_name() {
        for c in CAUSES {
            assert_eq!(cause_from_name(c.name()), Some(c));
        }
    }

    #[test]
    fn signature_index_is_dense_and_unique() {
        let mut seen = alloc::vec![false; signature_len(2)];
        for ch in 0..2 {
            for m in Metric::ALL {
                for d in [Direction::Up, Direction::Down] {
                    let i = signature_index(ch, m, d);
                    assert!(!seen[i]);
                    seen[i] = true;
                }
            }
        }
        assert!(seen.iter().all(|&x| x));
    }
}

//! The classical yardstick stored beside a fitted twin: one two-sided CUSUM per `S` feature
//! (the tracking errors), with one common threshold calibrated to the twin's false-alarm rate
//! on the twin's own calibration recordings, and verified on its held-out recordings.

use alloc::string::String;
use alloc::vec::Vec;

use super::fitted::VerificationRecord;
use super::pipeline::{skipped_verification, verify_on, FitData};
use super::spec::{FitError, FitSpec};
use super::{hours, Recording};
use crate::classical::{calibrate_threshold_to, Cusum, CusumSettings};
use crate::twin::Direction;

/// Format version of a [`FittedErrorCusum`] (the section has its own version, so that a
/// fitted-twin file without it, or with an older one, still loads the twin).
pub const ERROR_CUSUM_VERSION: u32 = 1;

/// One monitored signal of a [`FittedErrorCusum`]: an `S` feature of a channel, and its
/// nominal mean and standard deviation.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ErrorCusumSignal {
    /// The channel whose `S` feature this is (the first channel selecting it).
    pub channel: String,
    /// Index into a recording's inputs.
    pub feature: usize,
    /// Nominal mean (learning recordings).
    pub mean: f64,
    /// Nominal standard deviation (learning recordings).
    pub std: f64,
}

/// What the calibration of a [`FittedErrorCusum`] used and saw.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ErrorCusumCalibration {
    /// Calibration recordings.
    pub runs: usize,
    /// Their hours.
    pub hours: f64,
    /// Merged alarms allowed on them: `floor(far_per_hour × hours)`.
    pub allowed_alarms: u64,
    /// Merged alarms at the calibrated threshold.
    pub alarms: u64,
}

/// The classical error CUSUM of a fitted twin: Page's two-sided CUSUM (reference `drift` σ,
/// restart after an alarm, non-finite samples skipped — [`Cusum`]) on each standardised `S`
/// feature, all with the threshold `threshold` (in σ). Alarms of all signals closer than
/// `merge_gap_cycles` count as one event, as for the twin's verification.
///
/// Fitted by [`fit_error_cusum`]: mean and σ on the learning recordings, the smallest
/// threshold with at most `floor(far_per_hour × hours)` merged alarms on the calibration
/// recordings, then — when the spec verifies — raised by the smallest factor at which the
/// held-out verification recordings hold the same count
/// ([`verification_factor`](super::verification_factor)).
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FittedErrorCusum {
    /// [`ERROR_CUSUM_VERSION`].
    pub version: u32,
    /// Reference value `k`, in σ.
    pub drift: f64,
    /// Common threshold `h`, in σ.
    pub threshold: f64,
    /// Alarms closer than this many cycles are one event.
    pub merge_gap_cycles: usize,
    /// The signals.
    pub signals: Vec<ErrorCusumSignal>,
    /// The calibration.
    pub calibration: ErrorCusumCalibration,
    /// The verification (same record as the twin's).
    pub verification: VerificationRecord,
}

/// One alarm of a [`FittedErrorCusum`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorCusumAlarm {
    /// Cycle of the recording.
    pub cycle: usize,
    /// Index into [`FittedErrorCusum::signals`].
    pub signal: usize,
    /// Which sum crossed: [`Direction::Up`] for `S⁺` (the signal ran high).
    pub direction: Direction,
    /// The standardised value `(x − mean) / σ` at the alarm.
    pub z: f64,
}

/// One run of a [`FittedErrorCusum`] over a recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ErrorCusumRun {
    /// Every alarm, in cycle order (several signals may alarm in one cycle).
    pub alarms: Vec<ErrorCusumAlarm>,
    /// Per cycle: the largest statistic over the signals divided by the threshold (an alarm
    /// is raised above 1; the statistics restart after it).
    pub ratio: Vec<f64>,
}

impl ErrorCusumRun {
    /// The cycles that start a merged alarm event (alarms closer than `gap_cycles` to the
    /// event's first cycle belong to it).
    pub fn event_cycles(&self, gap_cycles: usize) -> Vec<usize> {
        let mut out: Vec<usize> = Vec::new();
        for k in self.alarms.iter().map(|a| a.cycle) {
            if out.last().is_none_or(|&l| k - l > gap_cycles) {
                out.push(k);
            }
        }
        out
    }
}

impl FittedErrorCusum {
    fn settings(&self, threshold: f64) -> Vec<CusumSettings> {
        self.signals
            .iter()
            .map(|s| CusumSettings {
                mean: s.mean,
                std: s.std,
                drift: self.drift,
                threshold,
            })
            .collect()
    }

    /// Runs the bank over `rec` (fresh statistics) at threshold `self.threshold`.
    ///
    /// # Errors
    /// [`FitError::Recording`] for a malformed recording; [`FitError::FeatureIndex`] when a
    /// signal's feature is beyond the recording's inputs; [`FitError::Classical`] for settings
    /// out of range (a file edited by hand).
    pub fn run(&self, rec: &Recording) -> Result<ErrorCusumRun, FitError> {
        Ok(self.run_at(rec, self.threshold)?.0)
    }

    /// The run at `threshold`, and the largest statistic it reached.
    fn run_at(&self, rec: &Recording, threshold: f64) -> Result<(ErrorCusumRun, f64), FitError> {
        rec.validate().map_err(|source| FitError::Recording {
            role: "replay",
            index: 0,
            source,
        })?;
        if let Some(s) = self.signals.iter().find(|s| s.feature >= rec.n_inputs) {
            return Err(FitError::FeatureIndex {
                role: "replay",
                index: 0,
                channel: s.channel.clone(),
                side: "S",
                feature: s.feature,
                width: rec.n_inputs,
            });
        }
        let mut bank = Vec::with_capacity(self.signals.len());
        for c in self.settings(threshold) {
            bank.push(Cusum::new(c).map_err(|source| FitError::Classical {
                signal: String::from("error CUSUM"),
                source,
            })?);
        }
        let mut out = ErrorCusumRun {
            alarms: Vec::new(),
            ratio: Vec::with_capacity(rec.len()),
        };
        let mut top = 0.0f64;
        for k in 0..rec.len() {
            let x = rec.inputs_at(k).unwrap_or(&[]);
            let mut r = 0.0f64;
            for (j, (c, s)) in bank.iter_mut().zip(&self.signals).enumerate() {
                let v = x.get(s.feature).copied().unwrap_or(f64::NAN);
                let z = (v - s.mean) / s.std;
                // the upward sum this value gives (Cusum's own update), to tell the side
                let up = c.upper() + z - self.drift > threshold;
                let fired = c.update(v);
                top = top.max(c.statistic());
                if fired {
                    out.alarms.push(ErrorCusumAlarm {
                        cycle: k,
                        signal: j,
                        direction: if up { Direction::Up } else { Direction::Down },
                        z,
                    });
                    r = f64::INFINITY;
                } else {
                    r = r.max(c.statistic() / threshold);
                }
            }
            out.ratio.push(if r.is_infinite() { 1.0 } else { r });
        }
        Ok((out, top))
    }

    /// Merged alarm events on `rec` at `threshold`.
    fn events_at(&self, rec: &Recording, threshold: f64) -> Result<u64, FitError> {
        Ok(self
            .run_at(rec, threshold)?
            .0
            .event_cycles(self.merge_gap_cycles)
            .len() as u64)
    }

    /// The largest statistic over `rec` without any alarm (an infinite threshold): above it
    /// nothing fires (the statistic without restarts bounds the restarted one).
    fn top(&self, rec: &Recording) -> Result<f64, FitError> {
        Ok(self.run_at(rec, f64::INFINITY)?.1)
    }
}

/// Sum of `f(i)` over `idx`, saturating; the first error wins.
fn total(
    idx: &[usize],
    failure: &mut Option<FitError>,
    mut f: impl FnMut(usize) -> Result<u64, FitError>,
) -> u64 {
    let mut n = 0u64;
    for &i in idx {
        match f(i) {
            Ok(k) => n = n.saturating_add(k),
            Err(e) => {
                failure.get_or_insert(e);
                return u64::MAX;
            }
        }
    }
    n
}

/// Fits the error CUSUM of [`FittedErrorCusum`] on the data of a twin's fit: one signal per
/// distinct `S` feature of `spec`'s channels, mean and σ from `data.learning`, the threshold
/// for `spec.far_per_hour` on `data.calibration`, verified on `data.verification` when
/// `spec.verify`. Reference `drift` σ (0.5 is the textbook choice for a 1σ shift).
///
/// # Errors
/// [`FitError::NoData`] without learning or calibration recordings (or verification ones when
/// the spec verifies); [`FitError::Classical`] for a signal that is constant or has no finite
/// value on the learning data, or a bad drift; [`FitError::VerificationFailed`] when no
/// threshold holds the rate on the verification recordings; the recording errors of
/// [`FittedErrorCusum::run`].
pub fn fit_error_cusum(
    spec: &FitSpec,
    data: &FitData,
    drift: f64,
) -> Result<FittedErrorCusum, FitError> {
    if data.learning.is_empty() {
        return Err(FitError::NoData("learning"));
    }
    if data.calibration.is_empty() {
        return Err(FitError::NoData("calibration"));
    }
    let mut signals: Vec<ErrorCusumSignal> = Vec::new();
    for c in &spec.channels {
        for &f in &c.s_features {
            if signals.iter().any(|s| s.feature == f) {
                continue;
            }
            let pooled: Vec<f64> = data
                .learning
                .iter()
                .flat_map(|r| r.input_series(f))
                .collect();
            let fitted =
                CusumSettings::fit(&pooled, drift).map_err(|source| FitError::Classical {
                    signal: alloc::format!("channel '{}' S feature {f}", c.name),
                    source,
                })?;
            signals.push(ErrorCusumSignal {
                channel: c.name.clone(),
                feature: f,
                mean: fitted.mean,
                std: fitted.std,
            });
        }
    }
    let mut bank = FittedErrorCusum {
        version: ERROR_CUSUM_VERSION,
        drift,
        threshold: f64::INFINITY,
        merge_gap_cycles: spec.merge_gap_cycles,
        signals,
        calibration: ErrorCusumCalibration::default(),
        verification: VerificationRecord::default(),
    };

    // calibration: the smallest threshold (to adjacent floats) with at most `allowed` events
    let cal = &data.calibration;
    let cal_h = hours(cal);
    let allowed = crate::math::floor(spec.far_per_hour * cal_h + 1e-9) as u64;
    let mut top = 0.0f64;
    for r in cal {
        top = top.max(bank.top(r)?);
    }
    let hi = top * (1.0 + 1e-12) + 1e-12;
    let mut failure = None;
    let all: Vec<usize> = (0..cal.len()).collect();
    let h = calibrate_threshold_to(
        |h| total(&all, &mut failure, |i| bank.events_at(&cal[i], h)),
        allowed,
        f64::MIN_POSITIVE,
        hi,
        0.0,
    )
    .unwrap_or(hi);
    if let Some(e) = failure.take() {
        return Err(e);
    }
    bank.threshold = h;
    bank.calibration = ErrorCusumCalibration {
        runs: cal.len(),
        hours: cal_h,
        allowed_alarms: allowed,
        alarms: total(&all, &mut failure, |i| bank.events_at(&cal[i], h)),
    };

    // verification: the twin's rule on the same held-out runs
    if spec.verify {
        let ver = &data.verification;
        if ver.is_empty() {
            return Err(FitError::NoData("verification"));
        }
        let mut maxima = Vec::with_capacity(ver.len());
        for r in ver {
            maxima.push(bank.top(r)? / h);
        }
        let record = verify_on(spec, ver, &maxima, |c, idx| {
            let mut n = 0u64;
            for &i in idx {
                n = n.saturating_add(bank.events_at(&ver[i], c * h)?);
            }
            Ok(n)
        })?;
        bank.threshold = record.factor * h;
        bank.verification = record;
    } else {
        bank.verification = skipped_verification(spec);
    }
    Ok(bank)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::Labels;
    use crate::metrics::EntropyEstimator;
    use crate::twin::ChannelSpec;

    fn rec(x: &[f64]) -> Recording {
        let mut r = Recording::new(1.0, 1, 1, 0, Labels::nominal(None)).unwrap();
        for &v in x {
            r.push(&[v], &[0.0], f64::NAN, &[]).unwrap();
        }
        r
    }

    fn unit_bank(threshold: f64) -> FittedErrorCusum {
        FittedErrorCusum {
            version: ERROR_CUSUM_VERSION,
            drift: 0.5,
            threshold,
            merge_gap_cycles: 0,
            signals: vec![ErrorCusumSignal {
                channel: "c".into(),
                feature: 0,
                mean: 0.0,
                std: 1.0,
            }],
            calibration: ErrorCusumCalibration::default(),
            verification: VerificationRecord::default(),
        }
    }

    #[test]
    fn a_step_alarms_with_the_textbook_delay_and_side() {
        let mut x = vec![0.0; 50];
        x.extend([2.0; 20]); // +2σ from cycle 50
        let run = unit_bank(5.0).run(&rec(&x)).unwrap();
        // S⁺ grows by 2 − 0.5 = 1.5 per cycle: 1.5, 3, 4.5, 6 > 5 at the 4th; then restarts
        let cycles: Vec<usize> = run.alarms.iter().map(|a| a.cycle).collect();
        assert_eq!(cycles, [53, 57, 61, 65, 69]);
        assert!(run
            .alarms
            .iter()
            .all(|a| a.direction == Direction::Up && a.z == 2.0));
        assert_eq!(run.ratio[52], 4.5 / 5.0);
        assert_eq!(run.ratio[53], 1.0);
        let neg: Vec<f64> = x.iter().map(|v| -v).collect();
        let run = unit_bank(5.0).run(&rec(&neg)).unwrap();
        assert!(run.alarms.iter().all(|a| a.direction == Direction::Down));
        // merged at a gap of 5 cycles: 53, then 61 (57 is within 5 of 53), then 69
        assert_eq!(run.event_cycles(5), [53, 61, 69]);
    }

    fn noise(n: usize, seed: u64, scale: f64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5) * scale
            })
            .collect()
    }

    fn spec(verify: bool) -> FitSpec {
        let ch = ChannelSpec {
            name: "c".into(),
            s_features: vec![0],
            a_features: vec![0],
            lag: 1,
            window: 10,
            estimator: EntropyEstimator::PlugIn,
        };
        FitSpec {
            far_per_hour: 1.0,
            verify,
            merge_gap_cycles: 0,
            ..FitSpec::new(1.0, vec![ch], 2)
        }
    }

    #[test]
    fn the_threshold_is_the_smallest_that_holds_the_rate_then_verified() {
        // 2 h of calibration at 1 s: 2 alarms allowed
        let data = FitData {
            edges: vec![],
            learning: vec![rec(&noise(3000, 1, 2.0))],
            calibration: vec![rec(&noise(7200, 2, 2.0))],
            verification: vec![],
        };
        let b = fit_error_cusum(&spec(false), &data, 0.5).unwrap();
        assert_eq!(b.calibration.allowed_alarms, 2);
        assert!(b.calibration.alarms <= 2);
        let events = |h: f64| {
            FittedErrorCusum {
                threshold: h,
                ..b.clone()
            }
            .run(&data.calibration[0])
            .unwrap()
            .event_cycles(0)
            .len()
        };
        assert!(events(b.threshold) <= 2);
        // the next float down gives more: the smallest such threshold
        assert!(events(b.threshold * (1.0 - 1e-12)) > 2);
        assert!(b.verification.skipped);

        // held-out runs with larger noise: the factor raises the threshold until they hold
        let mut data = data;
        data.verification = vec![rec(&noise(7200, 3, 3.0)), rec(&noise(3600, 4, 3.0))];
        let v = fit_error_cusum(&spec(true), &data, 0.5).unwrap();
        assert!(!v.verification.skipped);
        assert_eq!(v.verification.allowed_alarms, 3);
        assert!(v.verification.alarms_at_calibration > 3);
        assert!(v.verification.factor > 1.0);
        assert!((v.threshold - v.verification.factor * b.threshold).abs() < 1e-9 * v.threshold);
        let held: usize = data
            .verification
            .iter()
            .map(|r| v.run(r).unwrap().event_cycles(0).len())
            .sum();
        assert!(held as u64 <= 3 && held as u64 == v.verification.alarms);
    }

    #[test]
    fn a_constant_signal_and_a_short_recording_are_errors() {
        let data = FitData {
            learning: vec![rec(&[1.0; 100])],
            calibration: vec![rec(&[1.0; 100])],
            ..FitData::default()
        };
        let e = fit_error_cusum(&spec(false), &data, 0.5).unwrap_err();
        assert!(e.to_string().contains("channel 'c' S feature 0"), "{e}");
        let empty = FitData::default();
        assert_eq!(
            fit_error_cusum(&spec(false), &empty, 0.5).unwrap_err(),
            FitError::NoData("learning")
        );
        // a recording without the signal's feature
        let mut narrow = Recording::new(1.0, 0, 1, 0, Labels::nominal(None)).unwrap();
        narrow.push(&[], &[0.0], 0.0, &[]).unwrap();
        assert!(matches!(
            unit_bank(5.0).run(&narrow),
            Err(FitError::FeatureIndex {
                feature: 0,
                width: 0,
                ..
            })
        ));
    }
}

//! The fit: edges → fleet baseline → calibrated thresholds → verified thresholds.

use alloc::vec;
use alloc::vec::Vec;

use super::fitted::{
    CalibrationRecord, DataUse, FeatureEdges, FittedChannel, FittedTwin, VerificationRecord,
    FITTED_VERSION,
};
use super::spec::{FitError, FitSpec, MIN_CALIBRATION_BLOCKS};
use super::{hours, Recording};
use crate::discretize::NonUniform;
use crate::twin::{same_period, Baseline, Detector, Twin, TwinChannel, TwinError};

/// The recordings of a fit, by role. Every recording must be nominal (no fault label) and at
/// the spec's control period; the roles should come from different runs (different seeds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitData {
    /// The quantile bin edges are fitted on these (pooled).
    pub edges: Vec<Recording>,
    /// The fleet baseline (distribution and metric statistics) is learned on these.
    pub learning: Vec<Recording>,
    /// The thresholds' Gumbel laws are fitted on these.
    pub calibration: Vec<Recording>,
    /// Held out of every fit: the thresholds are raised until these hold the target rate.
    /// Not needed when the spec skips verification.
    pub verification: Vec<Recording>,
}

/// Pushes every cycle of `rec` through `twin` (time `k · dt`), calling `each(k, twin)` after
/// cycle `k`. The twin's windows are not reset before or after: call
/// [`Twin::end_run`] between runs.
///
/// # Errors
/// [`FitError::Recording`] for a malformed recording, [`FitError::DtMismatch`] when it was
/// recorded at another period than the twin's, [`FitError::Twin`] when the twin refuses a
/// cycle (a feature index beyond the recording, monitoring without thresholds).
pub fn replay(
    twin: &mut Twin,
    rec: &Recording,
    mut each: impl FnMut(usize, &Twin),
) -> Result<(), FitError> {
    rec.validate().map_err(|source| FitError::Recording {
        role: "replay",
        index: 0,
        source,
    })?;
    if !same_period(rec.dt_s, twin.dt_s()) {
        return Err(FitError::DtMismatch {
            role: "replay",
            index: 0,
            recording_dt_s: rec.dt_s,
            spec_dt_s: twin.dt_s(),
        });
    }
    for k in 0..rec.len() {
        let (Some(x), Some(u)) = (rec.inputs_at(k), rec.actions_at(k)) else {
            break;
        };
        twin.push(rec.time_s(k), x, u)?;
        each(k, twin);
    }
    Ok(())
}

/// The smallest common factor `c ≥ 1` on a detector's thresholds at which held-out nominal
/// runs raise at most `allowed` alarms.
///
/// `maxima[i]` is run `i`'s largest ratio of a statistic to its threshold, computed with no
/// alarm raised (an alarm changes nothing before it, so a run whose maximum is below `c`
/// raises none at `c`); `alarms(c, runs)` is the exact alarm count at factor `c` over the runs
/// (indices) whose maximum reaches `c`. The count must not increase with `c`; the candidates —
/// 1 and just above each run's maximum — are searched by bisection, then the interval between
/// the last two by [`calibrate_threshold`](crate::classical::calibrate_threshold) (to a
/// relative 1e-3). Works for any monitor with a threshold: the twin (all its thresholds scaled
/// together) or a classical CUSUM.
///
/// ```
/// use infotwin::fit::verification_factor;
/// // run i alarms once when its maximum reaches c
/// let maxima = [0.5, 1.2, 2.0];
/// let count = |c: f64, runs: &[usize]| runs.iter().filter(|&&i| maxima[i] >= c).count() as u64;
/// assert_eq!(verification_factor(&maxima, 2, count), 1.0); // two runs may alarm: 1.2 and 2.0
/// let c = verification_factor(&maxima, 1, count);
/// assert!(c > 1.2 && c < 1.2 * (1.0 + 1e-6)); // one may: just above the second largest
/// ```
pub fn verification_factor(
    maxima: &[f64],
    allowed: u64,
    mut alarms: impl FnMut(f64, &[usize]) -> u64,
) -> f64 {
    let mut c: Vec<f64> = vec![1.0];
    let mut m: Vec<f64> = maxima.iter().copied().filter(|x| x.is_finite()).collect();
    m.sort_by(f64::total_cmp);
    c.extend(m.iter().filter(|&&x| x >= 1.0).map(|x| x * (1.0 + 1e-9)));
    let reaching = |f: f64| -> Vec<usize> {
        (0..maxima.len())
            .filter(|&i| maxima[i] >= f || maxima[i].is_nan())
            .collect()
    };
    // below `lo` more runs than allowed alarm; at the last candidate none does
    let mut lo = c
        .iter()
        .position(|&f| reaching(f).len() as u64 <= allowed)
        .unwrap_or(c.len() - 1);
    let mut hi = c.len() - 1;
    if alarms(c[lo], &reaching(c[lo])) <= allowed {
        return c[lo];
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if alarms(c[mid], &reaching(c[mid])) <= allowed {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    // between two candidates the runs that can alarm are the same; refine to 1e-3
    crate::classical::calibrate_threshold(|f| alarms(f, &reaching(f)), allowed, c[lo], c[hi])
        .unwrap_or(c[hi])
}

/// The largest ratio of a detector statistic to its threshold in `thresholds` over every
/// channel, metric and test this cycle (NaN when no test has a positive threshold and a
/// finite statistic).
pub fn threshold_ratio(detectors: &[Detector], thresholds: &Baseline) -> f64 {
    let mut r = f64::NAN;
    for (det, ch) in detectors.iter().zip(&thresholds.channels) {
        for (row, th) in det.statistics().iter().zip(&ch.thresholds) {
            for (v, t) in row.iter().zip(th) {
                if let Some(t) = t.filter(|t| *t > 0.0) {
                    if v.is_finite() {
                        r = r.max(v / t);
                    }
                }
            }
        }
    }
    r
}

/// The verification stage of any monitor with a threshold, on the held-out `runs`: the
/// smallest factor `c ≥ 1` ([`verification_factor`]) at which they raise at most
/// `floor(far_per_hour × hours)` merged alarms, with what was seen at 1 and at `c`.
/// `maxima[i]` is run `i`'s largest statistic-to-threshold ratio without alarms;
/// `alarms(c, runs)` the merged alarms at factor `c` over those run indices.
///
/// # Errors
/// The first error of `alarms`; [`FitError::VerificationFailed`] when even the factor found
/// leaves too many alarms.
pub(crate) fn verify_on(
    spec: &FitSpec,
    runs: &[Recording],
    maxima: &[f64],
    mut alarms: impl FnMut(f64, &[usize]) -> Result<u64, FitError>,
) -> Result<VerificationRecord, FitError> {
    let h = hours(runs);
    let allowed = crate::math::floor(spec.far_per_hour * h) as u64;
    let mut failure: Option<FitError> = None;
    let all: Vec<usize> = (0..runs.len()).collect();
    let (factor, n, at_calibration) = {
        let mut count = |c: f64, idx: &[usize]| -> u64 {
            alarms(c, idx).unwrap_or_else(|e| {
                failure.get_or_insert(e);
                u64::MAX
            })
        };
        let factor = verification_factor(maxima, allowed, &mut count);
        (factor, count(factor, &all), count(1.0, &all))
    };
    if let Some(e) = failure {
        return Err(e);
    }
    if n > allowed {
        return Err(FitError::VerificationFailed {
            alarms: n,
            allowed,
            factor,
        });
    }
    Ok(VerificationRecord {
        skipped: false,
        runs: runs.len(),
        hours: h,
        hours_needed: spec.verification_hours_needed(),
        min_hours: spec.min_verification_hours,
        allowed_alarms: allowed,
        alarms_at_calibration: at_calibration,
        alarms: n,
        factor,
    })
}

/// The record of a verification skipped on purpose (`spec.verify = false`).
pub(crate) fn skipped_verification(spec: &FitSpec) -> VerificationRecord {
    VerificationRecord {
        skipped: true,
        min_hours: spec.min_verification_hours,
        factor: 1.0,
        ..VerificationRecord::default()
    }
}

/// Checks the recordings of one role.
fn check_role(spec: &FitSpec, role: &'static str, recs: &[Recording]) -> Result<(), FitError> {
    if recs.is_empty() {
        return Err(FitError::NoData(role));
    }
    for (index, r) in recs.iter().enumerate() {
        r.validate().map_err(|source| FitError::Recording {
            role,
            index,
            source,
        })?;
        if !same_period(r.dt_s, spec.dt_s) {
            return Err(FitError::DtMismatch {
                role,
                index,
                recording_dt_s: r.dt_s,
                spec_dt_s: spec.dt_s,
            });
        }
        if !r.labels.is_nominal() {
            return Err(FitError::NotNominal {
                role,
                index,
                scenario: r.labels.scenario.clone(),
            });
        }
        for c in &spec.channels {
            for (side, feats, width) in [
                ("S", &c.s_features, r.n_inputs),
                ("A", &c.a_features, r.n_actions),
            ] {
                if let Some(&feature) = feats.iter().find(|&&f| f >= width) {
                    return Err(FitError::FeatureIndex {
                        role,
                        index,
                        channel: c.name.clone(),
                        side,
                        feature,
                        width,
                    });
                }
            }
        }
    }
    Ok(())
}

fn mean_cycles(recs: &[Recording]) -> f64 {
    recs.iter().map(Recording::len).sum::<usize>() as f64 / recs.len().max(1) as f64
}

/// Calibration blocks a run of `len` cycles can give (at most: the per-sample statistics
/// start after the longest lag).
fn blocks_in(spec: &FitSpec, len: usize) -> usize {
    let lag = spec.channels.iter().map(|c| c.lag).max().unwrap_or(0);
    len.saturating_sub(lag) / spec.calibration_block_cycles()
}

fn too_little_calibration(spec: &FitSpec, recs: &[Recording], blocks: usize) -> FitError {
    let need = spec.need();
    let per_run = {
        let w = spec
            .channels
            .iter()
            .map(|c| c.window + c.lag)
            .max()
            .unwrap_or(0);
        (mean_cycles(recs) as usize).saturating_sub(w) / need.calibration_block_cycles
    };
    FitError::TooLittleCalibration {
        runs: recs.len(),
        hours: hours(recs),
        blocks,
        blocks_needed: need.calibration_blocks,
        block_cycles: need.calibration_block_cycles,
        block_s: need.calibration_block_s,
        hours_needed: need.calibration_hours,
        runs_needed: (per_run > 0).then(|| need.calibration_blocks.div_ceil(per_run)),
    }
}

/// A twin over the spec's channels with these edges.
fn make_twin(spec: &FitSpec, edges: &[FeatureEdges]) -> Result<Twin, FitError> {
    let mut channels = Vec::with_capacity(spec.channels.len());
    for (c, e) in spec.channels.iter().zip(edges) {
        channels.push(TwinChannel::from_edges(
            c.clone(),
            e.s.clone(),
            e.a.clone(),
        )?);
    }
    Ok(Twin::new(channels, spec.dt_s)
        .with_detector_settings(spec.detector)
        .with_calibration_block(spec.block_windows))
}

/// Merged alarms (closer than `gap_s` count as one) of a twin with `baseline` over `rec`.
fn count_alarms(
    spec: &FitSpec,
    edges: &[FeatureEdges],
    baseline: &Baseline,
    rec: &Recording,
) -> Result<u64, FitError> {
    let gap_s = spec.merge_gap_cycles as f64 * spec.dt_s;
    let mut twin = make_twin(spec, edges)?;
    twin.set_baseline(baseline.clone())?;
    let (mut n, mut last) = (0u64, f64::NEG_INFINITY);
    replay(&mut twin, rec, |_, t| {
        for d in &t.report().detections {
            if d.deviation.time_s - last > gap_s {
                n += 1;
                last = d.deviation.time_s;
            }
        }
    })?;
    Ok(n)
}

/// Fits a twin: quantile edges on `data.edges`, the fleet baseline on `data.learning`,
/// thresholds for `spec.far_per_hour` on `data.calibration` (a Gumbel law per statistic on its
/// maxima over blocks of `block_windows` windows, Bonferroni over statistics and channels:
/// [`Calibrator`](crate::twin::Calibrator)), then — unless `spec.verify` is false — every
/// threshold multiplied by the smallest common factor `c ≥ 1` at which the held-out
/// `data.verification` runs raise at most `floor(far_per_hour × their hours)` merged alarms
/// ([`verification_factor`]). The calibration runs alone do not hold the rate out of sample:
/// every block maximum is below its threshold by construction, and run-to-run variation is
/// under-represented.
///
/// # Errors
/// [`FitError`]: an invalid spec, a missing role, a malformed, fault-labelled or mis-timed
/// recording, a feature the recordings lack, edges that cannot be fitted, learning on too
/// little data, too little calibration ([`FitError::TooLittleCalibration`], naming the runs
/// and hours needed) or verification data ([`FitError::TooLittleVerification`]).
pub fn fit(spec: &FitSpec, data: &FitData) -> Result<FittedTwin, FitError> {
    spec.validate()?;
    check_role(spec, "edges", &data.edges)?;
    check_role(spec, "learning", &data.learning)?;
    check_role(spec, "calibration", &data.calibration)?;
    let need = spec.need();
    let possible: usize = data
        .calibration
        .iter()
        .map(|r| blocks_in(spec, r.len()))
        .sum();
    if possible < MIN_CALIBRATION_BLOCKS {
        return Err(too_little_calibration(spec, &data.calibration, possible));
    }
    if spec.verify {
        check_role(spec, "verification", &data.verification)?;
        let h = hours(&data.verification);
        if h < need.verification_hours {
            let run_h = h / data.verification.len() as f64;
            return Err(FitError::TooLittleVerification {
                runs: data.verification.len(),
                hours: h,
                hours_needed: need.verification_hours,
                runs_needed: (run_h > 0.0)
                    .then(|| libm::ceil(need.verification_hours / run_h) as usize),
                far_per_hour: spec.far_per_hour,
            });
        }
    }

    // 1. edges
    let mut edges = Vec::with_capacity(spec.channels.len());
    for c in &spec.channels {
        let side = |side: &'static str, feats: &[usize]| -> Result<Vec<Vec<f64>>, FitError> {
            feats
                .iter()
                .map(|&f| {
                    let pooled: Vec<f64> = data
                        .edges
                        .iter()
                        .flat_map(|r| {
                            if side == "S" {
                                r.input_series(f)
                            } else {
                                r.action_series(f)
                            }
                        })
                        .collect();
                    NonUniform::from_quantiles(&pooled, spec.bins)
                        .map(|q| q.edges().to_vec())
                        .map_err(|source| FitError::Edges {
                            channel: c.name.clone(),
                            side,
                            feature: f,
                            source,
                        })
                })
                .collect()
        };
        edges.push(FeatureEdges {
            s: side("S", &c.s_features)?,
            a: side("A", &c.a_features)?,
        });
    }

    // 2. the fleet baseline
    let mut twin = make_twin(spec, &edges)?;
    twin.start_learning();
    for r in &data.learning {
        replay(&mut twin, r, |_, _| {})?;
        twin.end_run();
    }
    let bare = twin.finish_learning(spec.smoothing)?.clone();

    // 3. calibration
    twin.start_calibration()?;
    for r in &data.calibration {
        replay(&mut twin, r, |_, _| {})?;
        twin.end_run();
    }
    let blocks = twin.calibration_blocks().unwrap_or(0);
    let mut calibrated = match twin.finish_calibration(spec.far_per_hour) {
        Ok(b) => b.clone(),
        Err(TwinError::TooLittleCalibration { blocks, .. }) => {
            return Err(too_little_calibration(spec, &data.calibration, blocks))
        }
        Err(e) => return Err(e.into()),
    };

    // 4. verification
    let verification = if spec.verify {
        let runs = &data.verification;
        let mut maxima = Vec::with_capacity(runs.len());
        for r in runs {
            let mut t = make_twin(spec, &edges)?;
            t.set_baseline(bare.clone())?;
            t.allow_uncalibrated(true);
            let mut m = f64::NEG_INFINITY;
            replay(&mut t, r, |_, t| {
                m = m.max(threshold_ratio(t.detectors(), &calibrated));
            })?;
            maxima.push(m);
        }
        let record = verify_on(spec, runs, &maxima, |c, idx| {
            let mut b = calibrated.clone();
            b.scale_thresholds(c)?;
            let mut n = 0u64;
            for &i in idx {
                n = n.saturating_add(count_alarms(spec, &edges, &b, &runs[i])?);
            }
            Ok(n)
        })?;
        calibrated.scale_thresholds(record.factor)?;
        record
    } else {
        skipped_verification(spec)
    };

    let channels = spec
        .channels
        .iter()
        .zip(edges)
        .zip(calibrated.channels)
        .map(|((c, e), b)| FittedChannel {
            spec: c.clone(),
            edges: e,
            thresholds: b.thresholds,
            stats: b.stats,
            distribution: b.distribution,
        })
        .collect();
    Ok(FittedTwin {
        version: FITTED_VERSION,
        dt_s: spec.dt_s,
        far_per_hour: spec.far_per_hour,
        bins: spec.bins,
        smoothing: spec.smoothing,
        block_windows: spec.block_windows,
        merge_gap_cycles: spec.merge_gap_cycles,
        detector: spec.detector,
        data_tag: spec.data_tag.clone(),
        channels,
        edges_from: DataUse::of(&data.edges),
        learning: DataUse::of(&data.learning),
        calibration: CalibrationRecord {
            runs: data.calibration.len(),
            hours: hours(&data.calibration),
            blocks,
            blocks_needed: need.calibration_blocks,
            block_cycles: need.calibration_block_cycles,
        },
        verification,
        diagnosis: None,
        error_cusum: None,
    })
}

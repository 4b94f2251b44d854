//! Operating characteristics and the comparison at matched false-alarm rates, from the
//! alarm times each test run holds at every threshold scale ([`TestRun::oc`]).

use std::collections::BTreeMap;

use super::error::StudyError;
use super::part::{Frozen, TestRun, OC_DETECTORS};
use super::protocol::rate_key;
use super::results::Detectors;
use super::verdicts::Side;
use crate::score::{
    at_matched_rate, false_alarm_rate, match_rate, AtMatchedRate, Delays, Matched, RunScore,
};
use crate::stats::Bootstrap;

/// The curves of every detector: realised false alarms per hour at each scale, and per fault
/// the delays at each scale (severity 1; runs in index order, so paired across detectors).
pub(crate) struct Curves {
    /// Per detector, per scale (empty for a detector the study does not have).
    pub far: Vec<Vec<f64>>,
    /// Per fault, per detector, per scale.
    pub delays: Vec<Vec<Vec<Delays>>>,
}

/// Scores a test run's alarm times (the merge's scoring, within the deadline).
pub(crate) type ScoreTimes<'a> = dyn Fn(&TestRun, &[f64]) -> Result<RunScore, StudyError> + 'a;

/// Detector `d`'s alarm times at scale `i` on `r` (the union: both classical monitors'),
/// `None` when the run does not hold them.
fn oc_times(r: &TestRun, d: usize, i: usize) -> Option<Vec<f64>> {
    if d + 1 < OC_DETECTORS.len() {
        return r.oc.get(d)?.get(i).cloned();
    }
    let mut t = oc_times(r, 2, i)?;
    t.extend(oc_times(r, 3, i)?);
    Some(t)
}

/// The curves of every detector over the test runs.
pub(crate) fn curves(
    fz: &Frozen,
    runs: &[&TestRun],
    scales: usize,
    score_times: &ScoreTimes<'_>,
) -> Result<Curves, StudyError> {
    let used: Vec<&TestRun> = runs
        .iter()
        .filter(|r| r.onset_s.is_none() || r.severity == 1.0)
        .copied()
        .collect();
    let mut far = Vec::new();
    let mut delays = vec![Vec::new(); fz.faults.len()];
    for d in 0..OC_DETECTORS.len() {
        // per scale, every used run's score (`None`: the detector is absent)
        let mut per_scale: Option<Vec<Vec<RunScore>>> = Some(Vec::with_capacity(scales));
        for i in 0..scales {
            let scores: Option<Vec<RunScore>> = used
                .iter()
                .map(|r| oc_times(r, d, i).map(|t| score_times(r, &t)))
                .map(|x| x.transpose())
                .collect::<Result<Option<Vec<_>>, _>>()?;
            match (scores, per_scale.as_mut()) {
                (Some(s), Some(p)) => p.push(s),
                _ => per_scale = None,
            }
        }
        let per_scale = per_scale.unwrap_or_default();
        far.push(
            per_scale
                .iter()
                .map(|s| false_alarm_rate(s).per_hour.unwrap_or(0.0))
                .collect(),
        );
        for (fi, (name, _, _)) in fz.faults.iter().enumerate() {
            delays[fi].push(
                per_scale
                    .iter()
                    .map(|s| {
                        Delays::from_scores(
                            s.iter().filter(|r| &r.labels.scenario == name),
                            fz.deadline_s,
                        )
                    })
                    .collect(),
            );
        }
    }
    Ok(Curves { far, delays })
}

impl Curves {
    /// Detector `d`'s match at `rate`.
    pub(crate) fn matched(&self, d: usize, rate: f64) -> Option<Matched> {
        self.far.get(d).and_then(|f| match_rate(f, rate))
    }

    /// Detector `d` on fault `fi` at `rate`, for the verdicts.
    pub(crate) fn side(&self, fi: usize, d: usize, rate: f64) -> Option<Side<'_>> {
        Some(Side {
            matched: self.matched(d, rate)?,
            delays: self.delays.get(fi)?.get(d)?,
        })
    }

    /// Fault `fi` at every matched rate, per detector, and its operating characteristics.
    #[allow(clippy::type_complexity)]
    pub(crate) fn fault(
        &self,
        fi: usize,
        scales: &[f64],
        rates: &[f64],
        bootstrap: &Bootstrap,
    ) -> (
        BTreeMap<String, Detectors<Option<AtMatchedRate>>>,
        Detectors<Vec<AtMatchedRate>>,
    ) {
        let mut at = BTreeMap::new();
        for &rate in rates {
            at.insert(
                rate_key(rate),
                Detectors::from_fn(|d| {
                    let m = self.matched(d, rate)?;
                    Some(at_matched_rate(&m, scales, &self.delays[fi][d], bootstrap))
                }),
            );
        }
        let oc = Detectors::from_fn(|d| {
            let point = |(i, &far_per_hour)| Matched {
                lower: i,
                upper: i,
                weight: 0.0,
                far_per_hour,
            };
            self.far[d]
                .iter()
                .enumerate()
                .map(|p| at_matched_rate(&point(p), scales, &self.delays[fi][d], bootstrap))
                .collect()
        });
        (at, oc)
    }
}

//! The delay goals read at a matched false-alarm rate, from paired bootstrap intervals of
//! censored medians (a miss counts as the deadline), with the cases that would otherwise be
//! vacuous decided explicitly: a twin that cannot run at the rate, or detects nothing within
//! the deadline, does not meet a delay goal, whatever the monitor it is compared with.

use crate::score::{Delays, Matched};
use crate::stats::{Bootstrap, Interval, Verdict};

/// A detector at a matched rate on one fault: the match on its curve and its delays at each
/// point of the curve (the same fault runs, in the same order, for every detector).
#[derive(Clone, Copy, Debug)]
pub struct Side<'a> {
    /// Where its curve meets the rate.
    pub matched: Matched,
    /// Its delays at each threshold scale.
    pub delays: &'a [Delays],
}

impl Side<'_> {
    /// The censored median delay of the runs `idx` (all runs for `None`), interpolated
    /// between the match's two points.
    pub fn censored_median(&self, idx: Option<&[usize]>) -> Option<f64> {
        let at = |i: usize| {
            let d = self.delays.get(i)?;
            match idx {
                Some(idx) => d.resample(idx).censored_median(),
                None => d.censored_median(),
            }
        };
        self.matched.value(at)
    }

    /// Runs detected within the deadline, interpolated between the match's points.
    pub fn detected(&self) -> Option<f64> {
        self.matched
            .value(|i| self.delays.get(i).map(|d| d.detected() as f64))
    }

    /// Fault runs.
    pub fn runs(&self) -> usize {
        self.delays.first().map_or(0, Delays::runs)
    }
}

/// `NotMet` for a twin that cannot run at the rate or detects nothing within the deadline.
fn twin_fails(twin: Option<&Side<'_>>) -> bool {
    twin.is_none_or(|t| t.detected().is_none_or(|d| d <= 0.0))
}

/// The goal "the twin's median delay is at most `ratio` × the best classical monitor's" at a
/// matched rate: the paired bootstrap interval of `median_twin − ratio · median_classical`
/// (censored medians, the same resampled runs for both), met when it lies at or below 0, not
/// met when above. Not met for a twin that cannot run at the rate or detects nothing within
/// the deadline (the vacuous `∞ ≤ 1.5·∞`); not distinguishable without a classical monitor
/// at the rate. Returns the interval too.
pub fn delay_at_most(
    twin: Option<Side<'_>>,
    classical: Option<Side<'_>>,
    ratio: f64,
    bootstrap: &Bootstrap,
) -> (Verdict, Option<Interval>) {
    if twin_fails(twin.as_ref()) {
        return (Verdict::NotMet, None);
    }
    let (Some(t), Some(c)) = (twin, classical) else {
        return (Verdict::NotDistinguishable, None);
    };
    let ci = bootstrap.interval(t.runs(), |idx| {
        Some(t.censored_median(Some(idx))? - ratio * c.censored_median(Some(idx))?)
    });
    (Verdict::at_most(ci, 0.0), ci)
}

/// The goal "the twin is earlier than every one of `others`" at a matched rate: for each, the
/// paired bootstrap interval of `median_twin − median_other` (censored) must lie below 0 —
/// equal delays (both missing every run, say) are not earlier. Not met for a twin that cannot
/// run at the rate or detects nothing within the deadline; a monitor that cannot run at the
/// rate leaves the goal not distinguishable (unless another comparison is not met).
pub fn earlier_than(
    twin: Option<Side<'_>>,
    others: &[Option<Side<'_>>],
    bootstrap: &Bootstrap,
) -> Verdict {
    if twin_fails(twin.as_ref()) {
        return Verdict::NotMet;
    }
    let Some(t) = twin else {
        return Verdict::NotMet;
    };
    Verdict::all(others.iter().map(|o| {
        let Some(o) = o else {
            return Verdict::NotDistinguishable;
        };
        let ci = bootstrap.interval(t.runs(), |idx| {
            Some(t.censored_median(Some(idx))? - o.censored_median(Some(idx))?)
        });
        Verdict::below(ci, 0.0)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEADLINE: f64 = 10.0;

    /// One operating point whose runs have these delays (`None`: a miss).
    fn curve(delays: &[Option<f64>]) -> Vec<Delays> {
        vec![Delays {
            deadline_s: DEADLINE,
            delays_s: delays.to_vec(),
        }]
    }

    fn side(d: &[Delays]) -> Side<'_> {
        Side {
            matched: Matched {
                lower: 0,
                upper: 0,
                weight: 0.0,
                far_per_hour: 1.0,
            },
            delays: d,
        }
    }

    fn boot() -> Bootstrap {
        Bootstrap {
            resamples: 500,
            level: 0.95,
            seed: 1,
        }
    }

    /// A twin that never detects meets no delay goal, even against monitors that never
    /// detect either (the old `∞ ≤ 1.5·∞` and the `all(is_none_or)` over two misses).
    #[test]
    fn no_detection_is_not_met_even_when_the_monitors_miss_too() {
        let miss = curve(&[None; 20]);
        let (v, _) = delay_at_most(Some(side(&miss)), Some(side(&miss)), 1.5, &boot());
        assert_eq!(v, Verdict::NotMet);
        assert_eq!(
            earlier_than(
                Some(side(&miss)),
                &[Some(side(&miss)), Some(side(&miss))],
                &boot()
            ),
            Verdict::NotMet
        );
        // a twin that cannot run at the rate at all
        assert_eq!(
            delay_at_most(None, Some(side(&miss)), 1.5, &boot()).0,
            Verdict::NotMet
        );
        assert_eq!(earlier_than(None, &[], &boot()), Verdict::NotMet);
    }

    /// Against monitors that miss every run, a twin that detects every run early meets both
    /// goals: the misses count as the deadline, not as nothing.
    #[test]
    fn all_miss_monitors_lose_to_a_detecting_twin() {
        let fast = curve(&[Some(1.0); 20]);
        let miss = curve(&[None; 20]);
        let (v, ci) = delay_at_most(Some(side(&fast)), Some(side(&miss)), 1.5, &boot());
        assert_eq!(v, Verdict::Met);
        // 1 − 1.5 × 10 in every resample
        assert_eq!(
            ci,
            Some(Interval {
                lo: -14.0,
                hi: -14.0
            })
        );
        assert_eq!(
            earlier_than(Some(side(&fast)), &[Some(side(&miss))], &boot()),
            Verdict::Met
        );
    }

    /// Equal delays are within 1.5× but not earlier; a twin that misses most runs while the
    /// monitor detects them all is not within 1.5×.
    #[test]
    fn ties_and_losses() {
        let d: Vec<Option<f64>> = (0..30).map(|i| Some(2.0 + f64::from(i % 5))).collect();
        let a = curve(&d);
        let (v, _) = delay_at_most(Some(side(&a)), Some(side(&a)), 1.5, &boot());
        assert_eq!(v, Verdict::Met);
        assert_eq!(
            earlier_than(Some(side(&a)), &[Some(side(&a))], &boot()),
            Verdict::NotMet
        );
        let mostly_missed: Vec<Option<f64>> =
            (0..30).map(|i| (i % 4 == 0).then_some(1.0)).collect();
        let m = curve(&mostly_missed);
        let (v, _) = delay_at_most(Some(side(&m)), Some(side(&a)), 1.5, &boot());
        assert_eq!(v, Verdict::NotMet);
        // a monitor that cannot run at the rate leaves the comparison open
        let (v, _) = delay_at_most(Some(side(&a)), None, 1.5, &boot());
        assert_eq!(v, Verdict::NotDistinguishable);
        assert_eq!(
            earlier_than(Some(side(&a)), &[None], &boot()),
            Verdict::NotDistinguishable
        );
    }

    /// Half the runs a little earlier, half a little later: the interval straddles 0.
    #[test]
    fn overlapping_delays_are_not_distinguishable() {
        let twin: Vec<Option<f64>> = (0..40).map(|i| Some(3.0 + f64::from(i % 7))).collect();
        let other: Vec<Option<f64>> = (0..40)
            .map(|i| Some(3.0 + f64::from((i + 3) % 7)))
            .collect();
        let (t, o) = (curve(&twin), curve(&other));
        assert_eq!(
            earlier_than(Some(side(&t)), &[Some(side(&o))], &boot()),
            Verdict::NotDistinguishable
        );
    }
}

//! The delay goals read at a matched false-alarm rate, from paired bootstrap intervals of
//! censored medians (a miss counts as the deadline), with the cases that would otherwise be
//! vacuous decided explicitly: a twin that cannot run at the rate, or detects nothing within
//! the deadline, does not meet a delay goal, whatever the monitor it is compared with.

use super::protocol::{Goals, PlantProtocol};
use super::results::{AdaptationResult, Estimate, VerdictRecord};
use super::Adapt;
use crate::score::{Delays, Matched};
use crate::stats::{Bootstrap, Interval, Verdict};

/// A share as a whole percentage (`"30 %"`).
pub(crate) fn pct(x: f64) -> String {
    format!("{:.0} %", 100.0 * x)
}

/// An interval as `[lo, hi]` in `f`'s format, `—` without one.
pub(crate) fn fmt_ci(ci: Option<Interval>, f: &dyn Fn(f64) -> String) -> String {
    ci.map_or("—".into(), |i| format!("[{}, {}]", f(i.lo), f(i.hi)))
}

/// One goal's record: its result and the parts' verdicts as its detail.
pub(crate) fn record(goal: String, result: Verdict, parts: &[(String, Verdict)]) -> VerdictRecord {
    let detail = parts
        .iter()
        .map(|(d, v)| format!("{d}: {}", v.name()))
        .collect::<Vec<_>>()
        .join("; ");
    VerdictRecord {
        goal,
        result: result.name().into(),
        detail,
    }
}

/// One ratio's part of a goal: `name ratio 0.620 [0.550, 0.700]`, and when the goal is not
/// met there, by how much the ratio misses its bound (`; 0.080 over the bound 0.700`). Three
/// decimals: a goal against the offset-free MPC is decided by margins of a few thousandths.
fn ratio_part(name: &str, e: &Estimate, bound: f64, v: Verdict) -> (String, Verdict) {
    let value = e.value.map_or("—".into(), |x| format!("{x:.3}"));
    let mut text = format!(
        "{name} ratio {value} {}",
        fmt_ci(e.ci, &|x| format!("{x:.3}"))
    );
    if let (Some(x), false) = (e.value, v == Verdict::Met) {
        let side = if x > bound { "over" } else { "under" };
        let gap = (x - bound).abs();
        // a gap that three decimals would show as 0.000 is shown as it is
        let gap = if gap < 5e-4 {
            format!("{gap:.1e}")
        } else {
            format!("{gap:.3}")
        };
        text += &format!("; {gap} {side} the bound {bound:.3}");
    }
    (text, v)
}

/// The estimate keyed `key`, or none.
fn keyed<'a>(list: &'a [(String, Estimate)], key: &str) -> Option<&'a Estimate> {
    list.iter().find(|(k, _)| k == key).map(|(_, e)| e)
}

/// RMSE ratios within this of 1 are ties, not wins: two loops whose trajectories agree but
/// whose floating-point operations differ in order (a twin proposing the value already in
/// force re-derives the MPC) give ratios such as `1 − 2·10⁻¹³`. A correction made after the
/// first merge of the CSTR study on seeds 3001–3050 (protocol version 4), where
/// `cause-routed-observer` equals the offset-free MPC on catalyst decay to 13 digits and had
/// been read as beating it; the recorded and adapting runs were not redone, only the merge.
pub(crate) const TIE: f64 = 1e-9;

/// The adaptation goals of the protocol's `goals.adaptation` (issue 14's figures) read from
/// the comparison on the test seeds:
///
/// 1. the goals' policy cuts post-fault RMSE by at least [`Goals::rmse_cut`] vs the fixed
///    MPC on every fault where some controller of the comparison does (by its point ratio;
///    a fault where none does is listed and left out, and no such fault at all leaves the
///    goal not distinguishable);
/// 2. it beats the offset-free MPC (ratio interval below `1 −` [`TIE`]) on at least
///    `beats_offset_free_on_faults` faults, and on each of the plant's
///    `adaptation_must_beat`;
/// 3. on no fault is it worse than the offset-free MPC by more than
///    `worse_than_offset_free_at_most`;
/// 4. on no fault does it diverge more often than the offset-free MPC (counts);
/// 5. on the nominal runs every twin policy's RMSE is at most
///    `nominal_rmse_increase_at_most` above the fixed MPC's;
/// 6. for a plant with `sampling_time_adaptation`: a paper-policy fault run changes the
///    control period (eq. 11), and no such run diverges.
///
/// A policy the study did not run meets none of them.
pub(crate) fn adaptation_goals(
    goals: &Goals,
    plant: &PlantProtocol,
    a: &AdaptationResult,
) -> Vec<VerdictRecord> {
    let g = &goals.adaptation;
    let Some(policy) = Adapt::TWIN_POLICIES
        .into_iter()
        .find(|p| p.policy_name() == g.policy)
    else {
        return vec![record(
            format!("adaptation goals of policy `{}`", g.policy),
            Verdict::NotMet,
            &[("the study has no such policy".into(), Verdict::NotMet)],
        )];
    };
    let key = policy.label();
    let name = policy.policy_name();
    let bound = 1.0 - goals.rmse_cut;
    let mut out = Vec::new();
    // 1. the cut where some controller cuts
    let mut cut = Vec::new();
    let mut skipped = Vec::new();
    for f in &a.faults {
        let any = f
            .vs_fixed
            .iter()
            .any(|(_, e)| e.value.is_some_and(|x| x <= bound));
        if !any {
            skipped.push(f.name.clone());
            continue;
        }
        let e = keyed(&f.vs_fixed, key).copied().unwrap_or_default();
        cut.push(ratio_part(
            &f.name,
            &e,
            bound,
            Verdict::at_most(e.ci, bound),
        ));
    }
    let skipped = if skipped.is_empty() {
        String::new()
    } else {
        format!(" (no controller cuts it on {})", skipped.join(", "))
    };
    out.push(record(
        format!(
            "`{name}` cuts post-fault RMSE ≥ {} vs the fixed MPC on every fault where some controller does{skipped}",
            pct(goals.rmse_cut)
        ),
        Verdict::all(cut.iter().map(|p| p.1)),
        &cut,
    ));
    // 2. beats the offset-free MPC on k faults, the required ones among them
    // the policy over the offset-free MPC, per fault, read by `verdict` against `bound`
    let vs_offset_free = |bound: f64, verdict: &dyn Fn(Option<Interval>, f64) -> Verdict| {
        a.faults
            .iter()
            .map(|f| {
                let e = keyed(&f.vs_offset_free, key).copied().unwrap_or_default();
                ratio_part(&f.name, &e, bound, verdict(e.ci, bound))
            })
            .collect::<Vec<_>>()
    };
    let mut beats = vs_offset_free(1.0 - TIE, &Verdict::below);
    for (part, f) in beats.iter_mut().zip(&a.faults) {
        let near = |x: f64| (x - 1.0).abs() <= TIE;
        let ci = keyed(&f.vs_offset_free, key).and_then(|e| e.ci);
        if ci.is_some_and(|i| near(i.lo) && near(i.hi)) {
            part.0 += "; a tie: within 1e-9 of 1 on every resample";
        }
    }
    let required = plant.adaptation_must_beat.iter().map(|m| {
        a.faults
            .iter()
            .zip(&beats)
            .find(|(f, _)| &f.name == m)
            .map_or(Verdict::NotMet, |(_, b)| b.1)
    });
    let result = Verdict::all(
        std::iter::once(Verdict::at_least_of(
            g.beats_offset_free_on_faults,
            beats.iter().map(|p| p.1),
        ))
        .chain(required),
    );
    let must = if plant.adaptation_must_beat.is_empty() {
        String::new()
    } else {
        format!(", {} among them", plant.adaptation_must_beat.join(", "))
    };
    out.push(record(
        format!(
            "`{name}` beats the always-on offset-free MPC (RMSE ratio < 1) on at least {} faults{must}",
            g.beats_offset_free_on_faults
        ),
        result,
        &beats,
    ));
    // 3. never much worse than the offset-free MPC
    let worse = vs_offset_free(1.0 + g.worse_than_offset_free_at_most, &Verdict::at_most);
    out.push(record(
        format!(
            "`{name}` never worse than the offset-free MPC by more than {} on any fault",
            pct(g.worse_than_offset_free_at_most)
        ),
        Verdict::all(worse.iter().map(|p| p.1)),
        &worse,
    ));
    // 4. divergences
    let count = |l: &[(String, usize)], k: &str| l.iter().find(|x| x.0 == k).map_or(0, |x| x.1);
    let div: Vec<(String, Verdict)> = a
        .faults
        .iter()
        .map(|f| {
            let (p, o) = (
                count(&f.divergences, key),
                count(&f.divergences, Adapt::OffsetFree.label()),
            );
            let v = if p <= o {
                Verdict::Met
            } else {
                Verdict::NotMet
            };
            (format!("{} {p} vs {o}", f.name), v)
        })
        .collect();
    out.push(record(
        format!("`{name}` never diverges more often than the offset-free MPC"),
        Verdict::all(div.iter().map(|p| p.1)),
        &div,
    ));
    // 5. no harm on nominal runs
    let nominal: Vec<(String, Verdict)> = Adapt::TWIN_POLICIES
        .iter()
        .map(|p| {
            let e = keyed(&a.nominal, p.label()).copied().unwrap_or_default();
            let bound = 1.0 + g.nominal_rmse_increase_at_most;
            ratio_part(p.policy_name(), &e, bound, Verdict::at_most(e.ci, bound))
        })
        .collect();
    out.push(record(
        format!(
            "on nominal runs every twin policy's RMSE within {} of the fixed MPC's ({} seeds)",
            pct(g.nominal_rmse_increase_at_most),
            a.nominal_seeds
        ),
        Verdict::all(nominal.iter().map(|p| p.1)),
        &nominal,
    ));
    // 6. eq. 11 runs
    if plant.sampling_time_adaptation {
        let paper = Adapt::Paper.label();
        let parts: Vec<(String, Verdict)> = a
            .faults
            .iter()
            .map(|f| {
                let [n, d] = f
                    .sampling_time_runs
                    .iter()
                    .find(|x| x.0 == paper)
                    .map_or([0, 0], |x| x.1);
                let v = if n > 0 && d == 0 {
                    Verdict::Met
                } else {
                    Verdict::NotMet
                };
                (format!("{} {n} runs changed Ts, {d} diverged", f.name), v)
            })
            .collect();
        let changed = parts.iter().any(|p| p.1 == Verdict::Met);
        let diverged = a.faults.iter().any(|f| {
            f.sampling_time_runs
                .iter()
                .any(|x| x.0 == paper && x.1[1] > 0)
        });
        let v = if changed && !diverged {
            Verdict::Met
        } else {
            Verdict::NotMet
        };
        out.push(record(
            "with the paper policy a fault run changes the control period (eq. 11, `sampling_time_s`) and no such run diverges".into(),
            v,
            &parts,
        ));
    }
    out
}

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
    use crate::study::AdaptationRatios;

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

    fn est(value: f64, lo: f64, hi: f64) -> Estimate {
        Estimate {
            value: Some(value),
            ci: Some(Interval { lo, hi }),
        }
    }

    /// One fault of the comparison: every controller over the fixed MPC (paper, any alarm,
    /// cause-routed, offset-free), the twin policies over the offset-free MPC, divergences of
    /// the cause-routed and offset-free MPC, and the paper policy's Ts runs.
    fn fault(
        name: &str,
        vs_fixed: [Estimate; 4],
        vs_offset_free: [Estimate; 3],
        div: [usize; 2],
        ts: [usize; 2],
    ) -> AdaptationRatios {
        let twin = [Adapt::Paper, Adapt::PaperAnyAlarm, Adapt::CauseRouted];
        let all = [twin[0], twin[1], twin[2], Adapt::OffsetFree];
        let labelled = |a: &[Adapt]| a.iter().map(|a| a.label().to_string()).collect::<Vec<_>>();
        AdaptationRatios {
            name: name.into(),
            seeds: 50,
            vs: [vs_fixed[2], vs_offset_free[2]],
            vs_fixed: labelled(&all).into_iter().zip(vs_fixed).collect(),
            vs_offset_free: labelled(&twin).into_iter().zip(vs_offset_free).collect(),
            divergences: vec![
                ("cause_routed".into(), div[0]),
                ("offset_free".into(), div[1]),
            ],
            sampling_time_runs: vec![("paper_policy".into(), ts)],
        }
    }

    /// The committed protocol's goals, read for the cause-routed policy (the made-up ratios
    /// below are the cause-routed policy's; the goals read any twin policy alike).
    fn protocol() -> (Goals, PlantProtocol) {
        let p = super::super::Protocol::load(std::path::Path::new("docs/validation-protocol.json"))
            .unwrap();
        let mut goals = p.goals.clone();
        goals.adaptation.policy = Adapt::CauseRouted.policy_name().into();
        (goals, p.plant("uav").unwrap().clone())
    }

    /// The committed protocol names a policy the study runs.
    #[test]
    fn the_committed_goals_name_a_twin_policy() {
        let p = super::super::Protocol::load(std::path::Path::new("docs/validation-protocol.json"))
            .unwrap();
        assert!(Adapt::TWIN_POLICIES
            .iter()
            .any(|a| a.policy_name() == p.goals.adaptation.policy));
    }

    fn results(v: &[VerdictRecord]) -> Vec<&str> {
        v.iter().map(|r| r.result.as_str()).collect()
    }

    /// The goals of issue 14 read from made-up ratios: each of the six is decided as the
    /// protocol says, including a fault no controller cuts (left out), the required fault
    /// (sensor degradation) and nominal harm.
    #[test]
    fn adaptation_goals_follow_the_intervals() {
        let (goals, uav) = protocol();
        let one = est(1.0, 0.98, 1.02);
        let cut = est(0.4, 0.35, 0.45);
        let a = AdaptationResult {
            faults: vec![
                // cut by everyone; cause-routed beats offset-free clearly
                fault(
                    "payload",
                    [cut, cut, est(0.3, 0.25, 0.35), est(0.5, 0.45, 0.55)],
                    [one, one, est(0.6, 0.5, 0.7)],
                    [0, 1],
                    [3, 0],
                ),
                // nobody cuts 30 %: left out of the first goal
                fault(
                    "sensor-degradation",
                    [one, one, est(0.9, 0.85, 0.95), one],
                    [one, one, est(0.9, 0.85, 0.95)],
                    [0, 0],
                    [0, 0],
                ),
                // offset-free cuts, cause-routed does not: worse by more than 5 %
                fault(
                    "wind-gust",
                    [one, one, one, est(0.6, 0.55, 0.65)],
                    [one, one, est(1.6, 1.5, 1.7)],
                    [2, 0],
                    [0, 0],
                ),
            ],
            nominal: vec![
                ("paper_policy".into(), one),
                ("paper_any_alarm".into(), est(1.05, 1.03, 1.07)),
                ("cause_routed".into(), est(1.0, 0.99, 1.01)),
            ],
            nominal_seeds: 50,
            ..AdaptationResult::default()
        };
        let v = adaptation_goals(&goals, &uav, &a);
        assert_eq!(v.len(), 6);
        assert!(v[0]
            .goal
            .contains("no controller cuts it on sensor-degradation"));
        // the miss says by how much, to three decimals
        assert!(
            v[0].detail
                .contains("wind-gust ratio 1.000 [0.980, 1.020]; 0.300 over the bound 0.700"),
            "{}",
            v[0].detail
        );
        assert_eq!(
            results(&v),
            [
                // wind-gust: offset-free cuts, cause-routed's [0.98, 1.02] does not
                "not met",
                // beats on payload and sensor-degradation (the required one): 2 of 3
                "met",     // wind-gust 1.5-1.7 > 1.05
                "not met", // wind-gust 2 vs 0
                "not met", // paper-any-alarm 1.03-1.07 > 1.02
                "not met", // 3 paper runs changed Ts on payload, none diverged
                "met",
            ]
        );
        // the required fault lost: the second goal is not met however many others are
        // beaten; merely open on it, the goal is open
        let mut b = a.clone();
        b.faults[1].vs_offset_free[2].1 = est(1.1, 1.05, 1.15);
        b.faults[2].vs_offset_free[2].1 = est(0.5, 0.4, 0.6);
        assert_eq!(adaptation_goals(&goals, &uav, &b)[1].result, "not met");
        b.faults[1].vs_offset_free[2].1 = est(1.0, 0.97, 1.03);
        assert_eq!(
            adaptation_goals(&goals, &uav, &b)[1].result,
            "not distinguishable"
        );
        // straddling the bound on the one remaining candidate: not distinguishable
        let mut c = a.clone();
        c.faults[0].vs_offset_free[2].1 = est(0.99, 0.9, 1.05);
        assert_eq!(
            adaptation_goals(&goals, &uav, &c)[1].result,
            "not distinguishable"
        );
    }

    /// A policy equal to the offset-free MPC up to floating-point rounding ties it: a ratio
    /// interval within [`TIE`] of 1 below it is not a win, and the detail says it is a tie
    /// with the gap shown as it is; a win by 3·10⁻⁶ (the UAV's battery sag, seeds 3001–3050)
    /// still counts.
    #[test]
    fn a_tie_to_rounding_is_not_a_win() {
        let (goals, uav) = protocol();
        let one = est(1.0, 0.98, 1.02);
        let cstr = PlantProtocol {
            adaptation_must_beat: Vec::new(),
            ..uav
        };
        let tie = est(1.0 - 2e-13, 1.0 - 3e-13, 1.0 - 9e-14);
        let tiny_win = est(0.9958, 0.9879, 1.0 - 3e-6);
        let beats = |first: Estimate, second: Estimate| {
            let a = AdaptationResult {
                faults: vec![
                    fault(
                        "catalyst-decay",
                        [one; 4],
                        [one, one, first],
                        [0, 0],
                        [0, 0],
                    ),
                    fault("feed-temp", [one; 4], [one, one, second], [0, 0], [0, 0]),
                ],
                ..AdaptationResult::default()
            };
            adaptation_goals(&goals, &cstr, &a).swap_remove(1)
        };
        let v = beats(tie, tie);
        assert_eq!(v.result, "not met");
        assert!(
            v.detail.contains(
                "catalyst-decay ratio 1.000 [1.000, 1.000]; 1.0e-9 over the bound 1.000; a tie: within 1e-9 of 1 on every resample"
            ),
            "{}",
            v.detail
        );
        assert_eq!(beats(tiny_win, tie).result, "not met");
        assert_eq!(beats(tiny_win, tiny_win).result, "met");
    }

    /// The vacuous cases: no fault that any controller cuts leaves the first goal not
    /// distinguishable (not met vacuously, nor met); a diverging Ts run fails the eq. 11
    /// goal; no Ts change at all fails it too; an unknown policy meets nothing.
    #[test]
    fn vacuous_adaptation_goals_are_not_met() {
        let (mut goals, uav) = protocol();
        let one = est(1.0, 0.98, 1.02);
        let a = AdaptationResult {
            faults: vec![fault("payload", [one; 4], [one; 3], [0, 0], [0, 0])],
            ..AdaptationResult::default()
        };
        let v = adaptation_goals(&goals, &uav, &a);
        assert_eq!(v[0].result, "not distinguishable");
        assert_eq!(v[5].result, "not met");
        // nominal: no seeds, no intervals
        assert_eq!(v[4].result, "not distinguishable");
        let mut b = a.clone();
        b.faults[0].sampling_time_runs[0].1 = [4, 1];
        assert_eq!(adaptation_goals(&goals, &uav, &b)[5].result, "not met");
        // a plant without the eq. 11 goal has five
        let cstr = PlantProtocol {
            sampling_time_adaptation: false,
            ..uav.clone()
        };
        assert_eq!(adaptation_goals(&goals, &cstr, &a).len(), 5);
        goals.adaptation.policy = "no-such-policy".into();
        let v = adaptation_goals(&goals, &uav, &a);
        assert_eq!(results(&v), ["not met"]);
    }
}

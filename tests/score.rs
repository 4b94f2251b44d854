//! `infotwin::score` against hand-computed cases: merging alarms into events, the first alarm
//! after a fault's onset within a deadline, false alarms, rates and the aggregates.

use infotwin::fit::Labels;
use infotwin::metrics::EntanglementMetrics;
use infotwin::score::{
    at_matched_rate, detection_summary, diagnosis_by_cause, false_alarm_rate, match_rate,
    score_fault, score_run, AlarmEvent, Alarms, Delays, Diagnoser, FalseAlarmRate, Matched,
    RunScore, ScoreError, TwinAlarms, NO_CAUSE,
};
use infotwin::signal::Cause;
use infotwin::stats::Bootstrap;
use infotwin::twin::{Detection, Deviation, Direction, LateDiagnosis, Metric, Test, TwinReport};

fn fault_labels(onset_s: f64, cause: &str) -> Labels {
    Labels {
        scenario: "fault".into(),
        severity: 1.0,
        fault_onset_s: Some(onset_s),
        cause: Some(cause.into()),
        seed: Some(1),
    }
}

#[test]
fn alarms_merge_into_events_gap_apart() {
    // 1.0 is within 2 s of 0.0; 2.5 is 2.5 s after the event at 0.0; 2.6 joins 2.5; 4.5 is
    // exactly 2 s after 2.5 (joins: more than the gap is needed); 10 starts the third event
    let a = Alarms::from_times(&[0.0, 1.0, 2.5, 2.6, 4.5, 10.0], 2.0).unwrap();
    assert_eq!(a.times(), vec![0.0, 2.5, 10.0]);
    assert_eq!(a.rejected(), 0);
    // any order in, the same events out
    let b = Alarms::from_times(&[10.0, 2.6, 0.0, 4.5, 1.0, 2.5], 2.0).unwrap();
    assert_eq!(b.times(), a.times());
    // gap 0: only equal times merge
    let c = Alarms::from_times(&[1.0, 1.0, 1.5], 0.0).unwrap();
    assert_eq!(c.times(), vec![1.0, 1.5]);
}

#[test]
fn non_finite_alarm_times_are_rejected_and_counted() {
    let a =
        Alarms::from_times(&[f64::NAN, 3.0, f64::INFINITY, f64::NEG_INFINITY, 9.0], 1.0).unwrap();
    assert_eq!(a.times(), vec![3.0, 9.0]);
    assert_eq!(a.rejected(), 3);
    let mut b = Alarms::new(1.0).unwrap();
    assert!(!b.push(AlarmEvent::at(f64::NAN)));
    assert!(b.push(AlarmEvent::at(0.5)));
    assert!(!b.push(AlarmEvent::at(1.2)), "within the gap of 0.5");
    assert_eq!((b.len(), b.rejected()), (1, 1));
}

#[test]
fn bad_settings_are_errors() {
    for g in [f64::NAN, -1.0, f64::INFINITY] {
        assert!(matches!(Alarms::new(g), Err(ScoreError::Gap(_))), "{g}");
        assert!(Alarms::from_times(&[1.0], g).is_err());
    }
    let a = Alarms::from_times(&[1.0], 1.0).unwrap();
    assert!(matches!(
        score_fault(&a, f64::NAN, 5.0),
        Err(ScoreError::Onset(_))
    ));
    assert!(matches!(
        score_fault(&a, -1.0, 5.0),
        Err(ScoreError::Onset(_))
    ));
    assert!(matches!(
        score_fault(&a, 0.0, f64::NAN),
        Err(ScoreError::Deadline(_))
    ));
    assert!(matches!(
        score_fault(&a, 0.0, -0.1),
        Err(ScoreError::Deadline(_))
    ));
    let l = fault_labels(0.0, "x");
    assert!(matches!(
        score_run(&a, &l, f64::NAN, 5.0),
        Err(ScoreError::Duration(_))
    ));
    assert!(matches!(
        score_run(&a, &l, -5.0, 5.0),
        Err(ScoreError::Duration(_))
    ));
}

#[test]
fn onset_exactly_at_an_alarm_is_a_detection_with_zero_delay() {
    let a = Alarms::from_times(&[30.0, 45.0], 1.0).unwrap();
    let s = score_fault(&a, 30.0, 10.0).unwrap();
    assert!(s.detected);
    assert_eq!(s.alarm_time_s, Some(30.0));
    assert_eq!(s.delay_s, Some(0.0));
    assert_eq!(s.false_alarms, 0);
}

#[test]
fn the_deadline_is_inclusive_and_a_later_alarm_is_no_detection() {
    let a = Alarms::from_times(&[40.0], 1.0).unwrap();
    // 40 = 30 + 10: on the deadline, detected
    let on = score_fault(&a, 30.0, 10.0).unwrap();
    assert_eq!((on.detected, on.delay_s), (true, Some(10.0)));
    // a deadline of 9.5 s: the alarm at 40 s comes too late
    let late = score_fault(&a, 30.0, 9.5).unwrap();
    assert!(!late.detected);
    assert_eq!(
        (late.alarm_time_s, late.delay_s, late.cause),
        (None, None, None)
    );
    assert_eq!(
        late.false_alarms, 0,
        "an alarm after the deadline is not a false alarm"
    );
    // no deadline
    assert!(score_fault(&a, 30.0, f64::INFINITY).unwrap().detected);
}

#[test]
fn alarms_before_the_onset_are_false_alarms() {
    // 5 and 12 are before the onset at 20; 19.5 starts an event that lasts past it
    let a = Alarms::from_times(&[5.0, 12.0, 19.5, 20.4, 26.0], 1.0).unwrap();
    assert_eq!(a.times(), vec![5.0, 12.0, 19.5, 26.0]);
    let s = score_fault(&a, 20.0, 10.0).unwrap();
    assert_eq!(s.false_alarms, 3);
    // the event that began at 19.5 (and absorbed 20.4) is a false alarm; 26 is the detection
    assert_eq!(s.delay_s, Some(6.0));
}

#[test]
fn empty_runs_score_as_nothing_detected() {
    let a = Alarms::from_times(&[], 1.0).unwrap();
    let s = score_fault(&a, 10.0, 5.0).unwrap();
    assert!(!s.detected && s.false_alarms == 0);
    let d = detection_summary(&[]);
    assert_eq!((d.runs, d.rate, d.median_delay_s), (0, None, None));
    let f = false_alarm_rate(&[]);
    assert_eq!(f, FalseAlarmRate::default());
    assert!(diagnosis_by_cause(&[], Diagnoser::AtAlarm).is_empty());
    let nominal = score_run(&a, &Labels::nominal(None), 0.0, 5.0).unwrap();
    let f = false_alarm_rate([&nominal]);
    assert_eq!(
        (f.runs, f.alarms, f.per_hour),
        (1, 0, None),
        "zero hours: no rate"
    );
}

#[test]
fn false_alarms_per_hour_over_nominal_runs_only() {
    let gap = 1.0;
    let runs: Vec<RunScore> = [vec![100.0], vec![], vec![10.0, 900.0]]
        .into_iter()
        .map(|t| {
            let a = Alarms::from_times(&t, gap).unwrap();
            score_run(&a, &Labels::nominal(None), 1800.0, 60.0).unwrap()
        })
        .chain(std::iter::once({
            // a fault run with 5 alarms: not counted
            let a = Alarms::from_times(&[1.0, 3.0, 5.0, 7.0, 9.0], gap).unwrap();
            score_run(&a, &fault_labels(4.0, "x"), 1800.0, 60.0).unwrap()
        }))
        .collect();
    let f = false_alarm_rate(&runs);
    // 3 alarms in 3 × 1800 s = 1.5 h
    assert_eq!((f.runs, f.alarms, f.hours), (3, 3, 1.5));
    assert_eq!(f.per_hour, Some(2.0));
    // a non-finite duration is skipped
    let g = FalseAlarmRate::from_counts([(2, 3600.0), (7, f64::NAN)]);
    assert_eq!((g.runs, g.alarms, g.per_hour), (1, 2, Some(2.0)));
}

fn fault_run(onset: f64, times: &[(f64, &str, Option<&str>)], expected: &str) -> RunScore {
    let mut a = Alarms::new(1.0).unwrap();
    for &(t, c, late) in times {
        a.push(AlarmEvent {
            time_s: t,
            cause: Some(c.into()),
            metric: Some("psi".into()),
            ..AlarmEvent::default()
        });
        if let Some(l) = late {
            a.attach_late(t, t + 2.0, l);
        }
    }
    score_run(&a, &fault_labels(onset, expected), 60.0, 10.0).unwrap()
}

#[test]
fn detection_rate_delays_and_diagnosis_per_cause() {
    let runs = vec![
        fault_run(
            10.0,
            &[(11.0, "model_mismatch", Some("model_mismatch"))],
            "model_mismatch",
        ),
        fault_run(
            10.0,
            &[
                (5.0, "unknown", None),
                (13.0, "unknown", Some("model_mismatch")),
            ],
            "model_mismatch",
        ),
        fault_run(10.0, &[(12.0, "model_mismatch", None)], "model_mismatch"),
        fault_run(10.0, &[(25.0, "model_mismatch", None)], "model_mismatch"), // after the deadline
        fault_run(
            10.0,
            &[(10.5, "sensor_degradation", Some("unknown"))],
            "sensor_degradation",
        ),
        score_run(
            &Alarms::from_times(&[3.0], 1.0).unwrap(),
            &Labels::nominal(None),
            60.0,
            10.0,
        )
        .unwrap(),
    ];
    let d = detection_summary(&runs);
    assert_eq!((d.runs, d.detected), (5, 4));
    assert_eq!(d.rate, Some(0.8));
    assert_eq!(d.delays_s, vec![1.0, 3.0, 2.0, 0.5]);
    assert_eq!(d.median_delay_s, Some(1.5)); // (1 + 2) / 2
    assert_eq!(d.false_alarms_before_onset, 1);

    let at = diagnosis_by_cause(&runs, Diagnoser::AtAlarm);
    assert_eq!(at.len(), 2);
    assert_eq!(at[0].expected, "model_mismatch");
    assert_eq!((at[0].runs, at[0].detected, at[0].correct), (4, 3, 2));
    assert_eq!(
        at[0].named,
        vec![
            ("model_mismatch".to_string(), 2),
            ("unknown".to_string(), 1)
        ]
    );
    assert_eq!(at[0].accuracy, Some(2.0 / 3.0));
    assert_eq!(at[1].expected, "sensor_degradation");
    assert_eq!((at[1].correct, at[1].accuracy), (1, Some(1.0)));

    let late = diagnosis_by_cause(&runs, Diagnoser::Late);
    assert_eq!((late[0].detected, late[0].correct), (3, 2));
    assert_eq!(
        late[0].named,
        vec![("model_mismatch".to_string(), 2), (NO_CAUSE.to_string(), 1)]
    );
    assert_eq!(late[1].accuracy, Some(0.0));
}

fn dev(time_s: f64, metric: Metric) -> Deviation {
    Deviation {
        channel: 0,
        metric,
        direction: Direction::Down,
        z: -5.0,
        test: Test::Magnitude,
        time_s,
        onset_s: time_s,
    }
}

fn report(time_s: f64, detections: Vec<Detection>, diagnoses: Vec<LateDiagnosis>) -> TwinReport {
    TwinReport {
        time_s,
        metrics: vec![EntanglementMetrics::default()],
        signals: Vec::new(),
        detections,
        diagnoses,
    }
}

#[test]
fn twin_alarms_collects_causes_and_attaches_late_diagnoses() {
    let mut col = TwinAlarms::new(2.0).unwrap();
    let det = |t, m, c| Detection {
        deviation: dev(t, m),
        cause: c,
    };
    col.observe(&report(
        1.0,
        vec![det(1.0, Metric::Psi, Cause::ModelMismatch)],
        vec![],
    ));
    col.observe(&report(
        1.5,
        vec![det(1.5, Metric::Memory, Cause::EnvironmentChange)],
        vec![],
    ));
    col.observe(&report(
        2.0,
        vec![],
        vec![LateDiagnosis {
            alarm_time_s: 1.5,
            time_s: 2.0,
            cause: Cause::SensorDegradation,
        }],
    ));
    col.observe(&report(
        9.0,
        vec![det(9.0, Metric::Asymmetry, Cause::ConstraintsTooTight)],
        vec![],
    ));
    // a late diagnosis for an alarm before every event is dropped
    col.observe(&report(
        9.5,
        vec![],
        vec![LateDiagnosis {
            alarm_time_s: 0.5,
            time_s: 9.5,
            cause: Cause::Unknown,
        }],
    ));
    let a = col.into_alarms();
    let e = a.events();
    assert_eq!(a.times(), vec![1.0, 9.0]);
    assert_eq!(e[0].cause.as_deref(), Some("model_mismatch"));
    assert_eq!(e[0].metric.as_deref(), Some("psi"));
    // the alarm at 1.5 s belongs to the event at 1.0 s: its late cause lands there
    assert_eq!(e[0].late_cause.as_deref(), Some("sensor_degradation"));
    assert_eq!(e[0].late_cause_time_s, Some(2.0));
    assert_eq!(e[1].cause.as_deref(), Some("constraints_too_tight"));
    assert_eq!(e[1].late_cause, None);
    let s = score_fault(&a, 0.5, 5.0).unwrap();
    assert_eq!(s.late_cause.as_deref(), Some("sensor_degradation"));
    assert_eq!(s.metric.as_deref(), Some("psi"));
}

#[cfg(feature = "serde")]
#[test]
fn run_scores_and_alarms_round_trip_through_json() {
    let r = fault_run(
        10.0,
        &[(11.0, "model_mismatch", Some("unknown"))],
        "model_mismatch",
    );
    let json = serde_json::to_string(&r).unwrap();
    let back: RunScore = serde_json::from_str(&json).unwrap();
    assert_eq!(back, r);
    let a = Alarms::from_times(&[1.0, 5.0], 1.0).unwrap();
    let back: Alarms = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
    assert_eq!(back, a);
}

/// Delays of scored fault runs: a run alarmed after the deadline is a miss, which the
/// censored statistics count as the deadline and the median over detected runs leaves out.
#[test]
fn censored_delays_count_a_miss_as_the_deadline() {
    let deadline = 10.0;
    let runs: Vec<RunScore> = [Some(32.0), Some(31.0), Some(45.0), None, Some(33.0)]
        .iter()
        .map(|t| {
            let times: Vec<f64> = t.iter().copied().collect();
            let a = Alarms::from_times(&times, 1.0).unwrap();
            score_run(&a, &fault_labels(30.0, "model_mismatch"), 60.0, deadline).unwrap()
        })
        .collect();
    let d = Delays::from_scores(&runs, deadline);
    // 45 s is 15 s after the onset: past the 10 s deadline
    assert_eq!(d.delays_s, [Some(2.0), Some(1.0), None, None, Some(3.0)]);
    assert_eq!((d.runs(), d.detected()), (5, 3));
    assert_eq!(d.detection_rate(), Some(0.6));
    assert_eq!(d.median_detected(), Some(2.0));
    assert_eq!(d.censored(), [2.0, 1.0, 10.0, 10.0, 3.0]);
    assert_eq!(d.censored_mean(), Some(26.0 / 5.0));
    assert_eq!(d.censored_median(), Some(3.0));
    assert_eq!(
        d.resample(&[1, 1, 3]).delays_s,
        [Some(1.0), Some(1.0), None]
    );
    // a nominal run is not a fault run
    let nominal = score_run(
        &Alarms::new(1.0).unwrap(),
        &Labels::nominal(Some(1)),
        60.0,
        10.0,
    )
    .unwrap();
    assert_eq!(Delays::from_scores([&nominal], 10.0).runs(), 0);
    let none = Delays::default();
    assert_eq!((none.detection_rate(), none.censored_mean()), (None, None));
}

/// The match on a curve: interpolated between the points around the rate, at the lowest
/// threshold when it is already quieter, none when every point is louder.
#[test]
fn matching_a_rate_on_an_operating_curve() {
    // rates at scales 0.5, 1, 2, 4
    let far = [3.0, 1.5, 0.6, 0.05];
    let m = match_rate(&far, 1.0).unwrap();
    assert_eq!((m.lower, m.upper), (1, 2));
    // (1.5 − 1) / (1.5 − 0.6)
    assert!((m.weight - 0.5 / 0.9).abs() < 1e-12);
    assert_eq!(m.far_per_hour, 1.0);
    let m = match_rate(&far, 0.1).unwrap();
    assert_eq!((m.lower, m.upper), (2, 3));
    // exactly on a point
    let m = match_rate(&far, 1.5).unwrap();
    assert_eq!((m.lower, m.upper, m.weight), (0, 1, 1.0));
    // quieter than asked everywhere: the loudest point, at its own rate (the highest
    // threshold among ties)
    let m = match_rate(&[0.4, 0.1], 1.0).unwrap();
    assert_eq!(
        (m.lower, m.upper, m.weight, m.far_per_hour),
        (0, 0, 0.0, 0.4)
    );
    let m = match_rate(&[0.2, 0.4, 0.4, 0.1], 1.0).unwrap();
    assert_eq!((m.lower, m.far_per_hour), (2, 0.4));
    // a curve that falls again at its low end (a monitor stuck in alarm raises few events):
    // the crossing nearest the highest thresholds, not the degenerate low end
    let m = match_rate(&[0.8, 2.0, 4.0, 1.5, 0.6, 0.05], 1.0).unwrap();
    assert_eq!((m.lower, m.upper), (3, 4));
    assert!((m.weight - 0.5 / 0.9).abs() < 1e-12);
    // louder than asked everywhere, or nothing to match
    assert!(match_rate(&[5.0, 3.0], 1.0).is_none());
    assert!(match_rate(&[], 1.0).is_none());
    assert!(match_rate(&[1.0, f64::NAN], 1.0).is_none());
    assert!(match_rate(&far, -1.0).is_none());
    assert!(match_rate(&far, f64::NAN).is_none());
}

/// A detector at a matched rate: its values are those of the two points, mixed by the
/// match's weight — checked against the points' own values computed by hand.
#[test]
fn values_at_a_matched_rate_are_interpolated_between_the_points() {
    let at = |d: &[Option<f64>]| Delays {
        deadline_s: 10.0,
        delays_s: d.to_vec(),
    };
    // scale 1: 4 of 4 detected at 1 s; scale 2: 2 of 4 detected at 3 s
    let delays = [
        at(&[Some(1.0), Some(1.0), Some(1.0), Some(1.0)]),
        at(&[Some(3.0), None, Some(3.0), None]),
    ];
    let m = Matched {
        lower: 0,
        upper: 1,
        weight: 0.25,
        far_per_hour: 1.0,
    };
    let b = Bootstrap {
        resamples: 200,
        level: 0.95,
        seed: 5,
    };
    let x = at_matched_rate(&m, &[1.0, 2.0], &delays, &b);
    assert_eq!(x.detection_rate, Some(0.75 * 1.0 + 0.25 * 0.5));
    assert_eq!(x.median_delay_s, Some(0.75 * 1.0 + 0.25 * 3.0));
    // censored means: 1 and (3 + 10 + 3 + 10) / 4 = 6.5
    assert_eq!(x.censored_mean_delay_s, Some(0.75 * 1.0 + 0.25 * 6.5));
    assert_eq!(x.scale, 1.25);
    // every resample of the detected delays at each point is constant: the interval is the
    // interpolated point
    let ci = x.delay_ci.unwrap();
    assert!(
        (ci.lo - 1.5).abs() < 1e-12 && (ci.hi - 1.5).abs() < 1e-12,
        "{ci:?}"
    );
    let d = x.detection_ci.unwrap();
    assert!(d.lo < 0.875 && 0.875 < d.hi);
}

//! The learned diagnosis (`SignatureDiagnosis`): open-set classification of deviation
//! signatures on seeded synthetic classes, robustness (order of the training data, NaN, empty
//! training, hostile settings), and the online path through `Twin::push` — the cause is named
//! a fixed number of cycles after the alarm, from the signature of those cycles.

use std::collections::HashSet;

use infotwin::fit::{self, FitData, FitSpec, FittedTwin, Labels, Recording};
use infotwin::metrics::EntropyEstimator;
use infotwin::score::{self, alarm_signature, fit_signature_diagnosis, score_fault, twin_alarms};
use infotwin::signal::Cause;
use infotwin::twin::{
    signature_index, signature_len, Diagnose, Direction, Metric, Mode, PaperRules,
    SignatureDiagnosis, SignatureError, SignatureSettings, Twin, TwinChannel,
};

mod common;
use common::Rng;

// ------------------------------------------------------------------ synthetic signatures

const CHANNELS: usize = 2;

/// A class prototype: the listed (channel, metric, direction) deviations active for the
/// given share of the window, the rest never.
fn prototype(active: &[(usize, Metric, Direction, f64)]) -> Vec<f64> {
    let mut p = vec![0.0; signature_len(CHANNELS)];
    for &(c, m, d, share) in active {
        p[signature_index(c, m, d)] = share;
    }
    p
}

/// A noisy draw of a prototype: each share jittered by N(0, 0.05²), clamped to [0, 1].
fn draw(p: &[f64], rng: &mut Rng) -> Vec<f64> {
    p.iter()
        .map(|x| (x + 0.05 * rng.normal()).clamp(0.0, 1.0))
        .collect()
}

fn classes() -> Vec<(Cause, Vec<f64>)> {
    use Direction::{Down, Up};
    vec![
        (
            Cause::ModelMismatch,
            prototype(&[
                (0, Metric::Psi, Down, 0.8),
                (0, Metric::CrossEntropy, Up, 0.6),
            ]),
        ),
        (
            Cause::SensorDegradation,
            prototype(&[
                (1, Metric::EntropyS, Up, 0.9),
                (1, Metric::CrossEntropyMean, Up, 0.7),
            ]),
        ),
        (
            Cause::ConstraintsTooTight,
            prototype(&[
                (0, Metric::Asymmetry, Up, 0.7),
                (1, Metric::Asymmetry, Up, 0.5),
            ]),
        ),
    ]
}

fn samples(classes: &[(Cause, Vec<f64>)], n: usize, seed: u64) -> Vec<(Cause, Vec<f64>)> {
    let mut rng = Rng(seed);
    let mut out = Vec::new();
    for _ in 0..n {
        for (c, p) in classes {
            out.push((*c, draw(p, &mut rng)));
        }
    }
    out
}

#[test]
fn names_fitted_classes_on_held_out_signatures() {
    let all = classes();
    let d = SignatureDiagnosis::fit(&samples(&all, 20, 1), SignatureSettings::default()).unwrap();
    assert_eq!(d.classes().len(), 3);
    assert_eq!(d.dims(), signature_len(CHANNELS));
    let test = samples(&all, 50, 2);
    let correct = test.iter().filter(|(c, s)| d.classify(s) == *c).count();
    eprintln!(
        "held-out fitted classes: {correct}/{} named correctly; radii {:?}",
        test.len(),
        d.classes().iter().map(|c| c.radius).collect::<Vec<_>>()
    );
    assert!(
        correct as f64 >= 0.95 * test.len() as f64,
        "{correct}/{}",
        test.len()
    );
}

#[test]
fn answers_unknown_on_a_class_it_was_not_fitted_on() {
    let all = classes();
    // fitted on model mismatch and sensor degradation only
    let d =
        SignatureDiagnosis::fit(&samples(&all[..2], 20, 3), SignatureSettings::default()).unwrap();
    assert_eq!(d.classes().len(), 2);
    let unseen = samples(&all[2..], 50, 4);
    let unknown = unseen
        .iter()
        .filter(|(_, s)| d.classify(s) == Cause::Unknown)
        .count();
    // what closed-set nearest centroid would have answered: always a fitted class
    let closed: HashSet<Cause> = unseen
        .iter()
        .filter_map(|(_, s)| d.nearest(s).map(|n| n.0))
        .collect();
    eprintln!(
        "unseen class: {unknown}/{} answered unknown (the nearest class would be {closed:?})",
        unseen.len()
    );
    assert_eq!(unknown, unseen.len());
    assert!(closed.iter().all(|c| *c != Cause::Unknown));
    // and the fitted classes are still named
    let seen = samples(&all[..2], 50, 5);
    let correct = seen.iter().filter(|(c, s)| d.classify(s) == *c).count();
    assert!(correct as f64 >= 0.95 * seen.len() as f64, "{correct}");
}

#[test]
fn the_fit_does_not_depend_on_the_order_of_the_training_data() {
    let train = samples(&classes(), 15, 6);
    let a = SignatureDiagnosis::fit(&train, SignatureSettings::default()).unwrap();
    let mut shuffled = train.clone();
    let mut rng = Rng(7);
    for i in (1..shuffled.len()).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize;
        shuffled.swap(i, j.min(i));
    }
    assert_ne!(shuffled, train);
    let mut reversed = train.clone();
    reversed.reverse();
    for other in [shuffled, reversed] {
        let b = SignatureDiagnosis::fit(&other, SignatureSettings::default()).unwrap();
        assert_eq!(a, b, "bit-identical classes whatever the order");
    }
}

#[test]
fn nan_signatures_empty_training_and_bad_settings_never_panic() {
    let cfg = SignatureSettings::default();
    assert!(matches!(
        SignatureDiagnosis::fit(&[], cfg),
        Err(SignatureError::NoTraining { rejected: 0 })
    ));
    let nan = vec![
        (Cause::ModelMismatch, vec![f64::NAN; 4]),
        (Cause::Unknown, vec![]),
    ];
    assert!(matches!(
        SignatureDiagnosis::fit(&nan, cfg),
        Err(SignatureError::NoTraining { rejected: 2 })
    ));
    // NaN, ±∞ and mismatched lengths are rejected and counted; the rest is fitted
    let mut train = samples(&classes(), 5, 8);
    let n_good = train.len();
    train.push((
        Cause::ModelMismatch,
        vec![f64::NAN; signature_len(CHANNELS)],
    ));
    train.push((
        Cause::ModelMismatch,
        vec![f64::INFINITY; signature_len(CHANNELS)],
    ));
    train.push((Cause::ModelMismatch, vec![0.5; 3]));
    let d = SignatureDiagnosis::fit(&train, cfg).unwrap();
    assert_eq!(d.rejected(), 3);
    assert_eq!(d.classes().iter().map(|c| c.samples).sum::<usize>(), n_good);
    // queries that cannot be classified are Unknown
    let mut q = classes()[0].1.clone();
    assert_eq!(d.classify(&q), Cause::ModelMismatch);
    q[0] = f64::NAN;
    assert_eq!(d.classify(&q), Cause::Unknown);
    assert_eq!(d.nearest(&q), None);
    assert_eq!(d.classify(&[]), Cause::Unknown);
    assert_eq!(d.classify(&[0.1; 5]), Cause::Unknown);
    // hostile settings
    for bad in [
        SignatureSettings {
            window_cycles: 0,
            ..cfg
        },
        SignatureSettings {
            quantile: f64::NAN,
            ..cfg
        },
        SignatureSettings {
            quantile: 1.5,
            ..cfg
        },
        SignatureSettings { margin: 0.0, ..cfg },
        SignatureSettings {
            margin: f64::INFINITY,
            ..cfg
        },
        SignatureSettings { floor: -0.1, ..cfg },
        SignatureSettings {
            spread_floor: 0.0,
            ..cfg
        },
        SignatureSettings {
            spread_floor: f64::NAN,
            ..cfg
        },
    ] {
        assert!(
            matches!(
                SignatureDiagnosis::fit(&train, bad),
                Err(SignatureError::Config { .. })
            ),
            "{bad:?}"
        );
    }
    // a single training signature per class: the radius is the floor, in spreads at their
    // floor (3 × 0.05 = 0.15 share units)
    let one = SignatureDiagnosis::fit(&[(Cause::ModelMismatch, vec![0.5, 0.5])], cfg).unwrap();
    assert_eq!(one.classes()[0].radius, cfg.floor);
    assert_eq!(one.classify(&[0.55, 0.5]), Cause::ModelMismatch);
    assert_eq!(one.classify(&[0.7, 0.5]), Cause::Unknown);
}

#[cfg(feature = "serde")]
#[test]
fn a_fitted_diagnosis_round_trips_through_json() {
    let d =
        SignatureDiagnosis::fit(&samples(&classes(), 10, 9), SignatureSettings::default()).unwrap();
    let json = serde_json::to_string(&d).unwrap();
    assert!(
        json.contains("\"model_mismatch\""),
        "causes by name: {json}"
    );
    let back: SignatureDiagnosis = serde_json::from_str(&json).unwrap();
    assert_eq!(back, d);
    for (_, s) in samples(&classes(), 5, 10) {
        assert_eq!(back.classify(&s), d.classify(&s));
    }
    // a cause that does not exist is refused, not guessed
    let bad = json.replace("\"model_mismatch\"", "\"gremlins\"");
    assert!(serde_json::from_str::<SignatureDiagnosis>(&bad).is_err());
}

// ------------------------------------------------------------------ online, through the twin

const DT: f64 = 0.02;
const STEPS: usize = 3000; // 60 s
const ONSET_S: f64 = 30.0;

fn channel() -> TwinChannel {
    common::scalar_channel(&common::FINE_EDGES, 200, EntropyEstimator::MillerMadow)
}

/// The faults of the toy loop x⁺ = a x + b u + w, u = −0.8 y + v (y the measured x), from
/// `ONSET_S` on.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fault {
    None,
    /// The actuator gain b drops from 0.5 to 0.1.
    Actuator,
    /// The measurement y = x + n gains noise n ~ N(0, 0.5²).
    Sensor,
    /// The plant's own dynamics a drops from 0.9 to 0.5.
    Dynamics,
}

/// One recorded run of the toy loop (inputs: the measurement; action: u).
fn record(fault: Fault, seed: u64) -> Recording {
    let labels = match fault {
        Fault::None => Labels::nominal(Some(seed)),
        f => Labels {
            scenario: format!("{f:?}"),
            severity: 1.0,
            fault_onset_s: Some(ONSET_S),
            cause: Some(
                match f {
                    Fault::Actuator => "model_mismatch",
                    Fault::Sensor => "sensor_degradation",
                    _ => "environment_change",
                }
                .into(),
            ),
            seed: Some(seed),
        },
    };
    let mut rec = Recording::new(DT, 1, 1, 0, labels).unwrap();
    let mut rng = Rng(seed);
    let mut x = 0.0;
    for k in 0..STEPS {
        let on = k as f64 * DT >= ONSET_S;
        let y = if on && fault == Fault::Sensor {
            x + 0.5 * rng.normal()
        } else {
            x
        };
        let u = -0.8 * y + 0.3 * rng.normal();
        rec.push(&[y], &[u], y.abs(), &[]).unwrap();
        let b = if on && fault == Fault::Actuator {
            0.1
        } else {
            0.5
        };
        let a = if on && fault == Fault::Dynamics {
            0.5
        } else {
            0.9
        };
        x = a * x + b * u + 0.2 * rng.normal();
    }
    rec
}

/// A twin learned on 10 nominal runs and calibrated at 1 false alarm per hour on 10 others,
/// with the given diagnosis.
fn calibrated_twin(diagnosis: Box<dyn Diagnose + Send>) -> Twin {
    let mut twin = Twin::new(vec![channel()], DT).with_diagnosis(diagnosis);
    twin.start_learning();
    for seed in 100..110 {
        feed(&mut twin, &record(Fault::None, seed));
    }
    twin.finish_learning(0.5).unwrap();
    twin.start_calibration().unwrap();
    for seed in 200..210 {
        feed(&mut twin, &record(Fault::None, seed));
    }
    twin.finish_calibration(1.0).unwrap();
    assert_eq!(twin.mode(), Mode::Monitoring);
    twin
}

/// The tiny replay loop: every cycle into `Twin::push`, then the end of the run.
fn feed(twin: &mut Twin, rec: &Recording) {
    for k in 0..rec.len() {
        twin.push(
            rec.time_s(k),
            rec.inputs_at(k).unwrap(),
            rec.actions_at(k).unwrap(),
        )
        .unwrap();
    }
    twin.end_run();
}

#[test]
fn online_the_cause_is_named_at_the_last_cycle_of_the_window_after_the_alarm() {
    const N: usize = 50;
    let cfg = SignatureSettings {
        window_cycles: N,
        ..SignatureSettings::default()
    };
    // fitted on synthetic one-channel classes; what it answers is checked against an
    // independent classification of an independently accumulated signature
    let one = |m, d| {
        let mut p = vec![0.0; signature_len(1)];
        p[signature_index(0, m, d)] = 0.8;
        p
    };
    let mut rng = Rng(11);
    let mut train = Vec::new();
    for _ in 0..10 {
        train.push((
            Cause::ModelMismatch,
            draw(&one(Metric::Psi, Direction::Down), &mut rng),
        ));
        train.push((
            Cause::EnvironmentChange,
            draw(&one(Metric::Memory, Direction::Down), &mut rng),
        ));
    }
    let learned = SignatureDiagnosis::fit(&train, cfg).unwrap();
    let mut twin = calibrated_twin(Box::new(learned.clone()));

    let mut checked = 0;
    for seed in 400..404 {
        let rec = record(Fault::Actuator, seed);
        // (cycle, time) of each alarm; (cycle, diagnosis) of each late diagnosis
        let mut alarms = Vec::new();
        let mut late = Vec::new();
        // the independent signature: (channel, metric, direction) active per cycle, counted
        // once per cycle, over the N cycles from the first alarm on
        let mut counts = vec![0usize; signature_len(1)];
        let mut first: Option<usize> = None;
        for k in 0..rec.len() {
            let r = twin
                .push(
                    rec.time_s(k),
                    rec.inputs_at(k).unwrap(),
                    rec.actions_at(k).unwrap(),
                )
                .unwrap();
            if !r.detections.is_empty() {
                alarms.push((k, r.time_s));
                // PaperRules at the alarm
                let cause = r.detections[0].cause;
                let paper = PaperRules.diagnose(twin.detectors()[0].active());
                assert_eq!(cause, paper, "the at-alarm cause is the paper's");
            }
            let r = twin.report();
            for d in &r.diagnoses {
                late.push((k, *d));
            }
            if first.is_none() && !r.detections.is_empty() {
                first = Some(k);
            }
            if let Some(k0) = first {
                if k < k0 + N {
                    let set: HashSet<(usize, Metric, Direction)> = twin
                        .detectors()
                        .iter()
                        .flat_map(|d| {
                            d.active()
                                .iter()
                                .map(|v| (v.channel, v.metric, v.direction))
                        })
                        .collect();
                    for (c, m, d) in set {
                        counts[signature_index(c, m, d)] += 1;
                    }
                }
            }
        }
        twin.end_run();
        let Some(k0) = first else {
            eprintln!("seed {seed}: not detected");
            continue;
        };
        assert!(k0 + N <= rec.len(), "alarm too late to test the window");
        let (k, d) = late.first().copied().expect("no late diagnosis");
        assert_eq!(
            k,
            k0 + N - 1,
            "named at the N-th cycle counting the alarm's"
        );
        assert_eq!(d.alarm_time_s, rec.time_s(k0));
        assert_eq!(d.time_s, rec.time_s(k0 + N - 1));
        let sig: Vec<f64> = counts.iter().map(|&n| n as f64 / N as f64).collect();
        assert_eq!(d.cause, learned.classify(&sig));
        // one late diagnosis per window: none before the first window ends; any later one
        // is for an alarm raised after that window
        for (kk, dd) in &late[1..] {
            assert!(*kk > k && dd.alarm_time_s > d.time_s);
        }
        eprintln!(
            "seed {seed}: alarm at cycle {k0}, learned cause {} at cycle {k}; signature {:?}",
            d.cause,
            sig.iter()
                .enumerate()
                .filter(|x| *x.1 > 0.0)
                .collect::<Vec<_>>()
        );
        // the collected events of a replay carry the same alarm time and late cause
        let events = twin_alarms(&mut twin, &rec, N as f64 * DT).unwrap();
        let e = &events.events()[0];
        assert_eq!(e.time_s, rec.time_s(alarms[0].0));
        assert_eq!(e.late_cause.as_deref(), Some(d.cause.name()));
        assert_eq!(e.late_cause_time_s, Some(d.time_s));
        // the offline signature of the same alarm is the same
        let off = alarm_signature(&mut twin, &rec, ONSET_S, N).unwrap();
        if rec.time_s(k0) >= ONSET_S {
            assert_eq!(off.as_deref(), Some(sig.as_slice()));
        }
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} of 4 fault runs detected");
}

/// Fitted on the actuator and sensor faults of the toy loop, replayed through a calibrated
/// twin: held-out runs of those faults are named (online, `window_cycles` after the alarm), and
/// the plant-dynamics fault it never saw is answered `Unknown` rather than forced into a class.
#[test]
fn fitted_from_fault_recordings_it_names_seen_faults_and_not_an_unseen_one() {
    let mut twin = calibrated_twin(Box::new(PaperRules));
    let cfg = SignatureSettings::default();
    let mut train = Vec::new();
    for seed in 500..506 {
        train.push(record(Fault::Actuator, seed));
        train.push(record(Fault::Sensor, seed));
    }
    let learned = fit_signature_diagnosis(&mut twin, &train, cfg).unwrap();
    let summary: Vec<_> = learned
        .classes()
        .iter()
        .map(|c| (c.cause, c.samples, c.radius))
        .collect();
    eprintln!("classes (cause, runs, radius): {summary:?}");
    assert_eq!(learned.classes().len(), 2);
    assert_eq!(learned.rejected(), 0);

    let mut twin = calibrated_twin(Box::new(learned));
    let gap = cfg.window_cycles as f64 * DT;
    for (fault, expected) in [
        (Fault::Actuator, Cause::ModelMismatch),
        (Fault::Sensor, Cause::SensorDegradation),
        (Fault::Dynamics, Cause::Unknown),
    ] {
        let mut named = Vec::new();
        for seed in 600..606 {
            let a = twin_alarms(&mut twin, &record(fault, seed), gap).unwrap();
            let s = score_fault(&a, ONSET_S, 20.0).unwrap();
            assert!(s.detected, "{fault:?} seed {seed} not detected");
            // the window ends before the recording does: every detection gets its late cause
            named.push(s.late_cause.expect("no late cause"));
        }
        let right = named.iter().filter(|c| *c == expected.name()).count();
        eprintln!("{fault:?}: learned causes {named:?}");
        assert!(
            right >= 5,
            "{fault:?}: {right}/6 named {expected}: {named:?}"
        );
    }
}

/// The pipeline's last stage: `score::fit_diagnosis` stores the learned diagnosis in the fitted
/// file, the file round-trips through JSON with it, and `Twin::from_fitted` installs it (late
/// causes on fault runs); without it the rebuilt twin names none.
#[test]
fn the_fitted_file_carries_the_learned_diagnosis() {
    let spec = {
        let mut s = FitSpec::new(DT, vec![channel().spec().clone()], 6);
        s.far_per_hour = 60.0; // verification on 3 minutes of nominal runs
        s
    };
    let nominal = |seeds: std::ops::Range<u64>| -> Vec<Recording> {
        seeds.map(|s| record(Fault::None, s)).collect()
    };
    let data = FitData {
        edges: nominal(700..701),
        learning: nominal(710..720),
        calibration: nominal(720..730),
        verification: nominal(730..734),
    };
    let mut fitted = fit::fit(&spec, &data).unwrap();
    assert!(fitted.diagnosis.is_none());
    let bare = fitted.clone();
    let faults: Vec<Recording> = (740..746)
        .flat_map(|s| [record(Fault::Actuator, s), record(Fault::Sensor, s)])
        .collect();
    let d = score::fit_diagnosis(&mut fitted, &faults, SignatureSettings::default()).unwrap();
    assert_eq!(d.runs + d.skipped, faults.len());
    assert!(
        d.runs >= 6,
        "{} of {} fault runs gave a signature",
        d.runs,
        faults.len()
    );
    let text = serde_json::to_string(&fitted).unwrap();
    let back: FittedTwin = serde_json::from_str(&text).unwrap();
    assert_eq!(back, fitted);
    let late = |f: &FittedTwin| -> usize {
        let mut twin = Twin::from_fitted(f).unwrap();
        (750..753)
            .map(|s| {
                let a = twin_alarms(&mut twin, &record(Fault::Sensor, s), 2.0).unwrap();
                a.events().iter().filter(|e| e.late_cause.is_some()).count()
            })
            .sum()
    };
    assert!(
        late(&back) > 0,
        "the installed diagnosis named no late cause"
    );
    assert_eq!(late(&bare), 0, "the paper's rules name no late cause");
}

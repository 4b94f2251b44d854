//! The twin pipeline on a synthetic loop with a known change point: baseline pooled over
//! nominal runs, thresholds calibrated on other nominal runs, detection delay and false alarms
//! measured, diagnosis rules, and baseline persistence.

use infotwin::metrics::EntropyEstimator;
use infotwin::signal::Cause;
use infotwin::twin::{
    Baseline, BaselineError, Deviation, Diagnose, Direction, Metric, Mode, PaperRules, Test, Twin,
    TwinChannel, TwinError,
};

const DT: f64 = 0.02;
const STEPS: usize = 3000; // 60 s

mod common;
use common::Rng;

fn channel() -> TwinChannel {
    common::scalar_channel(&common::FINE_EDGES, 200, EntropyEstimator::MillerMadow)
}

/// x⁺ = 0.9 x + b u + w, u = −0.8 x + v; the actuator gain b drops from 0.5 to `b_fault` at
/// `fault_s`. Returns the times of the detections.
fn run(twin: &mut Twin, seed: u64, fault_s: f64, b_fault: f64) -> Vec<(f64, Cause, Deviation)> {
    let mut rng = Rng(seed);
    let mut x = 0.0;
    let mut out = Vec::new();
    for k in 0..STEPS {
        let t = k as f64 * DT;
        let u = -0.8 * x + 0.3 * rng.normal();
        let report = twin.push(t, &[x], &[u]).unwrap();
        for d in &report.detections {
            out.push((t, d.cause, d.deviation));
        }
        let b = if t >= fault_s { b_fault } else { 0.5 };
        x = 0.9 * x + b * u + 0.2 * rng.normal();
    }
    twin.end_run();
    out
}

fn calibrated_twin() -> Twin {
    let mut twin = Twin::new(vec![channel()], DT);
    twin.start_learning();
    assert_eq!(twin.mode(), Mode::Learning);
    for seed in 100..110 {
        run(&mut twin, seed, f64::INFINITY, 0.5);
    }
    twin.finish_learning(0.5).unwrap();
    twin.start_calibration().unwrap();
    for seed in 200..210 {
        assert!(
            run(&mut twin, seed, f64::INFINITY, 0.5).is_empty(),
            "uncalibrated thresholds must not fire"
        );
    }
    twin.finish_calibration(1.0).unwrap();
    assert_eq!(twin.mode(), Mode::Monitoring);
    twin
}

#[test]
fn detects_an_actuator_fault_with_at_most_one_false_alarm_in_ten_nominal_minutes() {
    let mut twin = calibrated_twin();
    let b = twin.baseline().unwrap();
    assert_eq!(b.runs, 10);
    let psi = b.channels[0].stats(Metric::Psi);
    assert!(psi.mean > 0.1 && psi.std > 0.0 && psi.samples >= 100);
    assert!(b.channels[0]
        .threshold(Metric::CrossEntropy, Test::Cusum)
        .is_finite());

    // nominal runs on fresh seeds: false alarms counted (10 minutes of operation). The
    // thresholds are calibrated for 1 false alarm per hour (`finish_calibration(1.0)`), so 10
    // minutes expect 1/6 of one, and about 15 % of ten-minute stretches (Poisson, 1 - e^(-1/6))
    // hold one at the target rate: 0 is not what the calibration promises, and requiring it
    // would only pin these seeds. At most 1 is required (these seeds give 0, printed below).
    let mut false_alarms = 0;
    for seed in 300..310 {
        false_alarms += run(&mut twin, seed, f64::INFINITY, 0.5).len();
    }
    eprintln!("false alarms in 10 nominal minutes: {false_alarms}");
    assert!(
        false_alarms <= 1,
        "{false_alarms} false alarms in 10 minutes at a 1/h target"
    );

    // the actuator gain drops at 30 s: detected after the change, with a measured delay
    let mut delays = Vec::new();
    for seed in 400..405 {
        let det = run(&mut twin, seed, 30.0, 0.1);
        assert!(
            det.iter().all(|d| d.0 >= 30.0),
            "alarm before the change: {det:?}"
        );
        let first = det.first().expect("fault not detected");
        delays.push(first.0 - 30.0);
        assert_eq!(first.2.channel, 0);
    }
    eprintln!("detection delays (s): {delays:?}");
    assert!(delays.iter().all(|&d| d < 15.0), "{delays:?}");
}

#[cfg(feature = "serde")]
#[test]
fn baseline_round_trips_and_mismatches_are_refused() {
    let twin = calibrated_twin();
    let b = twin.baseline().unwrap().clone();
    let json = serde_json::to_string(&b).unwrap();
    let back: Baseline = serde_json::from_str(&json).unwrap();
    assert_eq!(back.channels[0].stats, b.channels[0].stats);
    assert_eq!(back.channels[0].distribution, b.channels[0].distribution);

    let mut fresh = Twin::new(vec![channel()], DT);
    fresh.set_baseline(back.clone()).unwrap();
    assert_eq!(fresh.mode(), Mode::Monitoring);

    let mut old = back.clone();
    old.version = 0;
    assert!(matches!(
        fresh.set_baseline(old),
        Err(TwinError::Baseline(BaselineError::Version { found: 0, .. }))
    ));

    let other =
        common::scalar_channel_lag(&[-1.0, 0.0, 1.0], 2, 200, EntropyEstimator::MillerMadow);
    let mut wrong = Twin::new(vec![other], DT);
    assert!(matches!(
        wrong.set_baseline(back),
        Err(TwinError::Layout { .. })
    ));
}

fn dev(metric: Metric, direction: Direction) -> Deviation {
    Deviation {
        channel: 0,
        metric,
        direction,
        z: 5.0,
        test: Test::Cusum,
        time_s: 1.0,
        onset_s: 0.5,
    }
}

#[test]
fn paper_rules_map_deviations_to_causes() {
    let r = PaperRules;
    use Direction::{Down, Up};
    assert_eq!(
        r.diagnose(&[dev(Metric::Asymmetry, Up)]),
        Cause::ConstraintsTooTight
    );
    assert_eq!(
        r.diagnose(&[dev(Metric::Asymmetry, Down), dev(Metric::Psi, Down)]),
        Cause::PredictionModelError
    );
    assert_eq!(r.diagnose(&[dev(Metric::Psi, Down)]), Cause::ModelMismatch);
    assert_eq!(
        r.diagnose(&[dev(Metric::Memory, Down)]),
        Cause::EnvironmentChange
    );
    assert_eq!(
        r.diagnose(&[
            dev(Metric::EntropyS, Up),
            dev(Metric::CrossEntropy, Up),
            dev(Metric::Memory, Down)
        ]),
        Cause::SensorDegradation
    );
    assert_eq!(
        r.diagnose(&[dev(Metric::CrossEntropy, Up)]),
        Cause::ModelMismatch
    );
    assert_eq!(r.diagnose(&[dev(Metric::Psi, Up)]), Cause::Unknown);
}

#[test]
fn learning_without_data_is_an_error() {
    let mut twin = Twin::new(vec![channel()], DT);
    assert!(twin.finish_learning(0.5).is_err());
    twin.start_learning();
    twin.push(0.0, &[0.0], &[0.0]).unwrap();
    assert!(matches!(
        twin.finish_learning(0.5),
        Err(TwinError::Baseline(BaselineError::NotEnoughData(_)))
    ));
    assert!(twin.push(0.0, &[], &[0.0]).is_err());
}

#[test]
fn degenerate_channels_are_flagged() {
    use infotwin::twin::channel_health;
    let mut rng = Rng(5);
    // (a) the action is a function of the binned state, and S' ignores it
    let mut ch = channel();
    let mut x: f64 = 0.0;
    for _ in 0..400 {
        let u = if x > 0.1 {
            -0.5
        } else if x < -0.1 {
            0.5
        } else {
            0.0
        };
        ch.observe(&[x], &[u]).unwrap();
        x = 0.5 * x + 0.3 * rng.normal();
    }
    let h = channel_health(0, &ch, 50, 1).unwrap().unwrap();
    assert!(h.action_determined_by_state, "{h:?}");
    assert!(h.is_degenerate());
    // (b) the action moves the next state: I(A;S'|S) well above its shuffled null
    let mut ch = channel();
    let mut x: f64 = 0.0;
    for _ in 0..400 {
        let u = rng.normal();
        ch.observe(&[x], &[u]).unwrap();
        x = 0.2 * x + 0.8 * u + 0.05 * rng.normal();
    }
    let h = channel_health(0, &ch, 50, 1).unwrap().unwrap();
    assert!(!h.action_at_null && !h.action_determined_by_state, "{h:?}");
    assert!(h.i_a_s_next_given_s > h.null_p95 && h.null_mean >= 0.0);
    // same seed, same answer
    assert_eq!(channel_health(0, &ch, 50, 1), Ok(Some(h)));
}

#[test]
fn thresholds_scale_and_copy_onto_a_per_run_baseline() {
    let fleet = calibrated_twin().baseline().unwrap().clone();
    let t0 = fleet.channels[0].threshold(Metric::CrossEntropy, Test::Cusum);
    assert!(t0.is_finite());

    // scaling: finite positive factors multiply every enabled threshold; others are refused
    // and leave the thresholds as they were
    let mut scaled = fleet.clone();
    scaled.scale_thresholds(2.0).unwrap();
    assert_eq!(
        scaled.channels[0].threshold(Metric::CrossEntropy, Test::Cusum),
        2.0 * t0
    );
    for (a, b) in scaled.channels[0]
        .thresholds
        .iter()
        .flatten()
        .zip(fleet.channels[0].thresholds.iter().flatten())
    {
        assert_eq!(a.is_some(), b.is_some(), "disabled tests stay disabled");
    }
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let before = scaled.clone();
        assert!(matches!(
            scaled.scale_thresholds(bad),
            Err(BaselineError::Factor(_))
        ));
        assert_eq!(scaled, before);
    }

    // a per-run baseline: learned on the first half of one run, thresholds from the fleet,
    // monitoring the rest of the same run without restarting its windows
    let mut twin = Twin::new(vec![channel()], DT);
    twin.start_learning();
    let mut rng = Rng(77);
    let mut x = 0.0;
    let mut alarms_before = 0;
    let mut alarms_after = 0;
    for k in 0..STEPS {
        let t = k as f64 * DT;
        if k == STEPS / 2 {
            let mut own = twin.finish_learning(0.5).unwrap().clone();
            assert!(own.channels[0]
                .threshold(Metric::CrossEntropy, Test::Cusum)
                .is_nan());
            own.copy_thresholds_from(&fleet).unwrap();
            twin.set_baseline(own).unwrap();
        }
        let u = -0.8 * x + 0.3 * rng.normal();
        let n = twin.push(t, &[x], &[u]).unwrap().detections.len();
        if k < STEPS * 3 / 4 {
            alarms_before += n;
        } else {
            alarms_after += n;
        }
        let b = if k >= STEPS * 3 / 4 { 0.05 } else { 0.5 };
        x = 0.9 * x + b * u + 0.2 * rng.normal();
    }
    assert_eq!(alarms_before, 0, "no alarm before the fault");
    assert!(
        alarms_after > 0,
        "the fault is detected with a per-run baseline"
    );

    // thresholds cannot be copied across layouts
    let mut two = fleet.clone();
    two.channels.push(fleet.channels[0].clone());
    assert!(matches!(
        two.copy_thresholds_from(&fleet),
        Err(BaselineError::Layout(_))
    ));
    let mut renamed = fleet.clone();
    renamed.channels[0].name = "other".into();
    assert!(matches!(
        renamed.copy_thresholds_from(&fleet),
        Err(BaselineError::Layout(_))
    ));
}

/// A twin of two channels on the same signal, its baseline learned from `run` with evolution
/// at `evolve_rate`; channel 1's thresholds are all `threshold_1` (0: alarmed every cycle,
/// huge: never), channel 0 has none (it never alarms by itself).
fn evolving_twin(evolve_rate: f64, threshold_1: f64) -> Twin {
    let settings = infotwin::twin::DetectorSettings {
        evolve_rate,
        ..Default::default()
    };
    let mut twin = Twin::new(vec![channel(), channel()], DT).with_detector_settings(settings);
    twin.start_learning();
    for seed in 300..305 {
        run(&mut twin, seed, f64::INFINITY, 0.5);
    }
    let mut b = twin.finish_learning(0.5).unwrap().clone();
    for row in b.channels[1].thresholds.iter_mut() {
        row.fill(Some(threshold_1));
    }
    twin.set_baseline(b).unwrap();
    twin
}

/// The loop of [`run`] with the actuator gain drifting slowly from 0.5 to 0.1 over the run;
/// returns channel 0's windowed ψ over the last 10 s.
fn drift(twin: &mut Twin, seed: u64) -> f64 {
    let mut rng = Rng(seed);
    let (mut x, mut late) = (0.0, Vec::new());
    for k in 0..STEPS {
        let t = k as f64 * DT;
        let u = -0.8 * x + 0.3 * rng.normal();
        let r = twin.push(t, &[x], &[u]).unwrap();
        if k >= STEPS - 500 {
            late.push(r.metrics[0].psi);
        }
        let b = 0.5 - 0.4 * k as f64 / STEPS as f64;
        x = 0.9 * x + b * u + 0.2 * rng.normal();
    }
    late.iter().sum::<f64>() / late.len() as f64
}

#[test]
fn the_baseline_follows_a_slow_drift_and_freezes_while_any_channel_is_alarmed() {
    let psi = |t: &Twin| t.baseline().unwrap().channels[0].stats[Metric::Psi.index()].mean;
    // no alarm anywhere: channel 0's baseline ψ follows the drift toward the late data
    // (rate 0.002 per cycle: a time constant of 500 cycles, the last 10 s)
    let mut quiet = evolving_twin(0.002, 1e300);
    let start = psi(&quiet);
    let late = drift(&mut quiet, 7);
    assert!(quiet.detectors().iter().all(|d| !d.alarm()));
    let end = psi(&quiet);
    assert!(
        (late - end).abs() < 0.4 * (late - start).abs(),
        "ψ baseline {start} → {end}, data at the end {late}"
    );
    // the twin's baseline is the detectors' (one owner)
    for (c, d) in quiet
        .baseline()
        .unwrap()
        .channels
        .iter()
        .zip(quiet.detectors())
    {
        assert_eq!(c.stats, d.baseline().stats);
    }
    // channel 1 alarmed every cycle: channel 0, never alarmed itself, is frozen too
    let mut alarmed = evolving_twin(0.01, 0.0);
    let before = alarmed.baseline().unwrap().channels[0].stats;
    drift(&mut alarmed, 7);
    assert!(alarmed.detectors()[1].alarm() && !alarmed.detectors()[0].alarm());
    assert_eq!(alarmed.baseline().unwrap().channels[0].stats, before);
    // rate 0: frozen as well, alarm or not
    let mut off = evolving_twin(0.0, 1e300);
    let before = off.baseline().unwrap().channels[0].stats;
    drift(&mut off, 7);
    assert_eq!(off.baseline().unwrap().channels[0].stats, before);
}

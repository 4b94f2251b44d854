//! The closed-loop runner and the twin channels, on a toy loop.
#![cfg(feature = "std")]

use infotwin::runner::{no_hook, ClosedLoop, Cycle, RunnerError, StopReason};
use infotwin::traits::{Adjustment, ControllerError, CustomParameter, InputError, Parameter};
use infotwin::twin::ChannelError;

mod common;
use common::{
    integrator, toy_loop, Integrator, PassThrough, Proportional, RaiseGain, RaiseOnAlarm,
};

use common::loop_channel as channel;
use common::proportional as controller;

fn lcg(st: &mut u64) -> f64 {
    *st = st
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*st >> 11) as f64) / (1u64 << 53) as f64
}

#[test]
fn closed_loop_runs_observes_and_times_the_twin() {
    let mut lp = toy_loop(1.0, 5.0, vec![channel(3, 100, 0).unwrap()]);
    let mut seen = 0u64;
    let mut twin_ns = 0u64;
    let mut last_n = 0;
    let mut obs = |c: &Cycle<'_>| {
        assert_eq!(c.step, seen);
        assert!((c.time_s - 0.02 * seen as f64).abs() < 1e-9);
        assert!(c.action[0].abs() <= 2.0);
        assert_eq!(c.twin.len(), 1);
        seen += 1;
        twin_ns += c.twin_ns;
        last_n = c.twin[0].n;
        // no feedback stage and no adjustment: neither is timed
        assert_eq!((c.feedback_ns, c.adjust_ns), (0, 0));
        true
    };
    let stop = lp
        .run(
            500,
            |t, r| r[0] = if t < 2.0 { 0.0 } else { 0.1 },
            no_hook,
            &mut obs,
        )
        .unwrap();
    assert_eq!(stop, StopReason::Completed);
    assert_eq!(seen, 500);
    assert_eq!(last_n, 100);
    assert!(twin_ns > 0);
    assert_eq!(lp.cycles(), 500);
    // the window holds the last 100 triples
    assert_eq!(lp.channels()[0].estimator().len(), 100);
}

#[test]
fn adjustments_apply_at_the_next_cycle_and_refusals_are_counted() {
    let plant = integrator(0.0, f64::INFINITY);
    let mut lp = ClosedLoop::new(plant, PassThrough::new(1), controller(), vec![], 0.02).unwrap();
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::StateWeightScale,
        value: 3.0,
    });
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::StateWeightScale,
        value: 30.0,
    });
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::PredictionHorizon,
        value: 3.0,
    });
    assert_eq!(lp.controller().gain, 2.0);
    let c = lp.step(&[0.0]).unwrap();
    assert_eq!(c.refused_adjustments, 2);
    assert_eq!(lp.controller().gain, 3.0);
}

#[test]
fn observer_can_stop_and_errors_are_typed() {
    let mut lp = toy_loop(0.0, f64::INFINITY, vec![channel(1, 10, 0).unwrap()]);
    let mut n = 0;
    let stop = lp
        .run(100, |_, r| r[0] = 0.0, no_hook, &mut |_: &Cycle<'_>| {
            n += 1;
            n < 7
        })
        .unwrap();
    assert_eq!((stop, n), (StopReason::Observer, 7));
    assert!(matches!(
        lp.step(&[0.0, 1.0]),
        Err(RunnerError::Controller(_))
    ));
    assert!(matches!(
        lp.step(&[f64::NAN]),
        Err(RunnerError::Controller(ControllerError::Input(
            InputError::NonFinite { .. }
        )))
    ));
    assert!(matches!(
        ClosedLoop::new(
            Integrator {
                x: 0.0,
                t: 0.0,
                fault_s: 0.0
            },
            PassThrough::new(1),
            controller(),
            vec![],
            0.0
        ),
        Err(RunnerError::InvalidPeriod(_))
    ));
    // a channel reading a feature the controller does not provide
    let mut lp = toy_loop(0.0, 0.0, vec![channel(1, 10, 5).unwrap()]);
    assert!(matches!(
        lp.step(&[0.0]),
        Err(RunnerError::Channel(ChannelError::FeatureIndex {
            index: 5,
            ..
        }))
    ));
}

#[test]
fn channel_pairs_each_state_with_the_state_lag_cycles_later() {
    // features chosen so that bins are known: S bins of width 0.1 over [-0.3, 0.3]
    let mut ch = channel(2, 50, 0).unwrap();
    let mut st = 9u64;
    let mut symbols = Vec::new();
    for _ in 0..40 {
        let e = lcg(&mut st) * 0.6 - 0.3;
        let u = lcg(&mut st) * 4.0 - 2.0;
        ch.observe(&[e, 0.0], &[u]).unwrap();
        let s = (((e + 0.3) / 0.1).floor() as u32).min(5);
        let a = (((u + 2.0) / (4.0 / 6.0)).floor() as u32).min(5);
        symbols.push((s, a));
    }
    let expected: Vec<(u32, u32, u32)> = (2..40)
        .map(|t| (symbols[t - 2].0, symbols[t - 2].1, symbols[t].0))
        .collect();
    assert_eq!(ch.estimator().samples().collect::<Vec<_>>(), expected);
}

#[test]
fn non_finite_cycles_are_rejected_without_losing_the_window() {
    let mut ch = channel(1, 50, 0).unwrap();
    for t in 0..20 {
        ch.observe(&[(t as f64 * 0.7).sin() * 0.3, 0.0], &[0.5])
            .unwrap();
    }
    let before = ch.estimator().samples().collect::<Vec<_>>();
    assert_eq!(before.len(), 19);
    assert!(!ch.observe(&[f64::NAN, 0.0], &[0.5]).unwrap());
    // the triple ending at the NaN cycle and the one starting from it are both skipped
    assert!(!ch.observe(&[0.1, 0.0], &[0.5]).unwrap());
    assert!(ch.observe(&[0.1, 0.0], &[f64::INFINITY]).is_ok());
    assert_eq!(ch.rejected(), 2);
    assert_eq!(
        ch.estimator().samples().collect::<Vec<_>>()[..19],
        before[..]
    );
    assert!(matches!(channel(0, 10, 0), Err(ChannelError::ZeroLag(_))));
    assert!(matches!(
        channel(1, 0, 0),
        Err(ChannelError::Metrics { .. })
    ));
}

/// A loop whose twin has learned a baseline with every threshold at 0 (every cycle alarms).
fn alarmed_loop() -> ClosedLoop<Integrator, PassThrough, Proportional> {
    alarmed_loop_with(controller(), Box::new(RaiseGain))
}

use common::alarmed_loop as alarmed_loop_with;

#[test]
fn feedback_adjusts_the_controller_within_its_rate_limit() {
    let mut lp = alarmed_loop();
    let mut detections = 0;
    let mut applied = Vec::new();
    lp.run(200, |_, r| r[0] = 0.0, no_hook, &mut |c: &Cycle<'_>| {
        detections += c.detections.len();
        applied.extend(c.applied.iter().map(|a| a.value));
        true
    })
    .unwrap();
    assert!(detections >= 1);
    // rate limit 1 per second at 50 Hz: 0.02 per cycle, from 2 toward 3
    assert!(
        applied
            .windows(2)
            .all(|w| (w[1] - w[0]).abs() <= 0.02 + 1e-9),
        "{applied:?}"
    );
    assert!((lp.controller().gain - 3.0).abs() < 1e-9);
}

#[test]
fn feedback_and_adjustments_are_timed_apart_from_the_twin() {
    let mut lp = alarmed_loop();
    let (mut feedback_cycles, mut adjust_cycles, mut applied_cycles) = (0, 0, 0);
    lp.run(100, |_, r| r[0] = 0.0, no_hook, &mut |c: &Cycle<'_>| {
        // with a feedback stage in the loop every cycle times it (the interval holds at least
        // a read of the clock)
        feedback_cycles += usize::from(c.feedback_ns > 0);
        adjust_cycles += usize::from(c.adjust_ns > 0);
        applied_cycles += usize::from(!c.applied.is_empty() || c.refused_adjustments > 0);
        // an adjustment is timed exactly when one was applied or refused
        assert_eq!(
            c.adjust_ns > 0,
            !c.applied.is_empty() || c.refused_adjustments > 0
        );
        true
    })
    .unwrap();
    assert_eq!(feedback_cycles, 100);
    assert!(applied_cycles > 0);
    assert_eq!(adjust_cycles, applied_cycles);
}

/// Holds the twin's thread inside its first diagnosis until [`Gate::open`]; counts the
/// diagnoses entered, and gives up after 60 s, holding no later diagnosis (so that a loop that
/// waited for its twin fails the test instead of hanging it; the 60 s are a guard, not a
/// measurement).
#[derive(Clone, Default)]
struct Gate(std::sync::Arc<GateState>);

#[derive(Default)]
struct GateState {
    open: std::sync::Mutex<bool>,
    opened: std::sync::Condvar,
    entered: std::sync::atomic::AtomicUsize,
    gave_up: std::sync::atomic::AtomicBool,
}

impl Gate {
    fn open(&self) {
        *self.0.open.lock().unwrap() = true;
        self.0.opened.notify_all();
    }
    fn entered(&self) -> usize {
        self.0.entered.load(std::sync::atomic::Ordering::SeqCst)
    }
    fn gave_up(&self) -> bool {
        self.0.gave_up.load(std::sync::atomic::Ordering::SeqCst)
    }
}

impl infotwin::twin::Diagnose for Gate {
    fn diagnose(&self, _: &[infotwin::twin::Deviation]) -> infotwin::signal::Cause {
        self.0
            .entered
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if self.gave_up() {
            return infotwin::signal::Cause::Unknown;
        }
        let open = self.0.open.lock().unwrap();
        let (open, timeout) = self
            .0
            .opened
            .wait_timeout_while(open, std::time::Duration::from_secs(60), |o| !*o)
            .unwrap();
        if timeout.timed_out() && !*open {
            self.0
                .gave_up
                .store(true, std::sync::atomic::Ordering::SeqCst);
        }
        infotwin::signal::Cause::Unknown
    }
}

#[test]
fn parallel_mode_runs_the_twin_off_the_loop() {
    let mut lp = alarmed_loop();
    // the twin's thread will be held inside its first diagnosis for the whole run
    let gate = Gate::default();
    let twin = std::mem::replace(
        lp.twin_mut().unwrap(),
        infotwin::twin::Twin::new(Vec::new(), 0.02),
    );
    *lp.twin_mut().unwrap() = twin.with_diagnosis(Box::new(gate.clone()));
    // room for the whole run: a loop running flat out outpaces the twin thread
    lp.go_parallel(1024).unwrap();
    assert!(lp.twin().is_none());
    let mut detections = 0;
    // cycles until the twin's thread is held (its first detection)
    let mut waited = 0;
    while gate.entered() == 0 {
        assert!(waited < 5000, "the twin never detected");
        waited += 1;
        std::thread::sleep(std::time::Duration::from_millis(1));
        detections += lp.step(&[0.0]).unwrap().detections.len();
    }
    let mut seen = 0;
    lp.run(400, |_, r| r[0] = 0.0, no_hook, &mut |c: &Cycle<'_>| {
        assert!(c.twin.is_empty() && !c.unmonitored);
        detections += c.detections.len();
        seen += 1;
        true
    })
    .unwrap();
    // the loop did not wait for the twin: it ran all its cycles while the twin's thread was
    // held in its first diagnosis, so nothing came back
    assert_eq!(seen, 400);
    assert_eq!(gate.entered(), 1);
    assert!(!gate.gave_up(), "the loop waited for its twin");
    assert_eq!(detections, 0);
    assert_eq!(lp.controller().gain, 2.0);
    assert_eq!(lp.dropped_samples(), 0);
    eprintln!("{waited} cycles before the twin was held");
    // released, the twin works through the queue: what it found arrives with later cycles
    gate.open();
    for _ in 0..5000 {
        if detections >= 1 && lp.controller().gain > 2.0 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
        detections += lp.step(&[0.0]).unwrap().detections.len();
    }
    assert!(detections >= 1, "no detection came back");
    assert!(lp.controller().gain > 2.0, "no adjustment came back");
    assert!(!gate.gave_up());
}

/// A user-defined gain, under its own name and unit.
const KP: Parameter = Parameter::Custom(CustomParameter {
    name: "kp",
    unit: "1/s",
});

/// Proposes `kp = 3` whenever a channel is alarmed.
const RAISE_KP: RaiseOnAlarm = RaiseOnAlarm {
    name: "raise-kp",
    parameter: KP,
    value: 3.0,
};

#[cfg(feature = "report")]
#[test]
fn a_custom_gain_adapted_by_the_feedback_stage_is_recorded_under_its_own_name() {
    use infotwin::report::RunRecorder;
    let mut ctrl = controller();
    ctrl.spec[0].parameter = KP;
    let mut lp = alarmed_loop_with(ctrl, Box::new(RAISE_KP));
    let mut recorder = RunRecorder::new(vec!["x".into()], vec![(KP, 2.0)], 0.05);
    let mut applied = 0usize;
    let mut count = |c: &Cycle<'_>| {
        applied += c.applied.iter().filter(|a| a.parameter == KP).count();
        true
    };
    // two observers in one run: the recorder and a counter
    let mut observers: [&mut dyn infotwin::runner::Observer; 2] = [&mut recorder, &mut count];
    lp.run(200, |_, r| r[0] = 0.0, no_hook, &mut observers)
        .unwrap();
    assert!(applied > 0);
    // the gain went 2 → 3 at 1 per second (0.02 per cycle), applied to the controller
    assert!((lp.controller().gain - 3.0).abs() < 1e-9);
    let adaptations = recorder.adaptations();
    assert!(!adaptations.is_empty());
    assert!(
        adaptations.iter().all(|a| a.parameter == "kp"),
        "{adaptations:?}"
    );
    assert_eq!(adaptations[0].from, 2.0);
    assert!((adaptations.last().unwrap().to - 3.0).abs() < 1e-9);
    let json = serde_json::to_string(&adaptations[0]).unwrap();
    assert!(json.contains(r#""parameter":"kp""#), "{json}");
}

#[test]
fn the_hook_changes_the_loop_before_each_cycle() {
    let plant = integrator(0.0, f64::INFINITY);
    let mut lp = ClosedLoop::new(plant, PassThrough::new(1), controller(), vec![], 0.02).unwrap();
    let mut hook_times = Vec::new();
    let mut cycle_times = Vec::new();
    let mut seen = Vec::new();
    lp.run(
        50,
        |_, r| r[0] = 0.0,
        |t: f64, plant: &mut Integrator, _: &mut PassThrough, ctrl: &mut Proportional| {
            hook_times.push(t);
            if hook_times.len() == 11 {
                plant.x = 5.0; // a step disturbance before cycle 10
                ctrl.gain = 1.0; // and a retuned controller
            }
        },
        &mut |c: &Cycle<'_>| {
            cycle_times.push(c.time_s);
            seen.push((c.step, c.measurement[0], c.action[0]));
            true
        },
    )
    .unwrap();
    // once per cycle, at the cycle's time
    assert_eq!(hook_times, cycle_times);
    // the disturbance is in the very cycle's measurement, and the new gain in its action:
    // u = clamp(−gain·x) = −1·5 clamped into [−2, 2]
    assert_eq!(seen[10].0, 10);
    assert_eq!(seen[10].1, 5.0);
    assert_eq!(seen[10].2, -2.0);
    assert!(seen[9].1.abs() < 0.1);
    assert_eq!(lp.controller().gain, 1.0);
}

#[test]
fn several_observers_see_every_cycle_and_any_stops_the_run() {
    let plant = integrator(1.0, f64::INFINITY);
    let mut lp = ClosedLoop::new(plant, PassThrough::new(1), controller(), vec![], 0.02).unwrap();
    let (mut a, mut b) = (0u64, 0u64);
    let mut first = |_: &Cycle<'_>| {
        a += 1;
        true
    };
    let mut second = |c: &Cycle<'_>| {
        b += 1;
        c.step < 29 // refuses after cycle 29
    };
    let mut all: [&mut dyn infotwin::runner::Observer; 2] = [&mut first, &mut second];
    let stop = lp.run(100, |_, r| r[0] = 0.0, no_hook, &mut all).unwrap();
    assert_eq!(stop, StopReason::Observer);
    // both saw the cycle that stopped the run
    assert_eq!((a, b, lp.cycles()), (30, 30, 30));

    let (mut c1, mut c2, mut c3) = (0u64, 0u64, 0u64);
    let stop = lp
        .run(
            20,
            |_, r| r[0] = 0.0,
            no_hook,
            &mut (
                |_: &Cycle<'_>| {
                    c1 += 1;
                    true
                },
                |_: &Cycle<'_>| {
                    c2 += 1;
                    true
                },
                |_: &Cycle<'_>| {
                    c3 += 1;
                    true
                },
            ),
        )
        .unwrap();
    assert_eq!(stop, StopReason::Completed);
    assert_eq!((c1, c2, c3, lp.cycles()), (20, 20, 20, 50));
}

#[test]
fn the_pass_through_estimator_in_the_loop() {
    use infotwin::runner::faults::NanMeasurements;
    use infotwin::traits::EstimatorError;
    // its dimension is checked against the plant and the controller at construction
    let plant = || integrator(1.0, f64::INFINITY);
    assert!(matches!(
        ClosedLoop::new(plant(), PassThrough::new(2), controller(), vec![], 0.02),
        Err(RunnerError::Mismatch {
            what: "measurement",
            ..
        })
    ));
    // a share of the measurements lost: the estimate is the measurement, or the last good one
    let lossy = NanMeasurements::new(plant(), 0.3, 11).unwrap();
    let mut lp = ClosedLoop::new(lossy, PassThrough::new(1), controller(), vec![], 0.02).unwrap();
    let (mut last_good, mut refused, mut passed) = (0.0, 0u32, 0u32);
    lp.run(300, |_, r| r[0] = 0.0, no_hook, &mut |c: &Cycle<'_>| {
        if c.measurement[0].is_finite() {
            assert_eq!(c.estimate, c.measurement);
            assert!(c.estimator_error.is_none());
            last_good = c.measurement[0];
            passed += 1;
        } else {
            assert_eq!(c.estimate[0], last_good);
            assert!(matches!(
                c.estimator_error,
                Some(EstimatorError::Input(InputError::NonFinite {
                    what: "measurement",
                    index: 0
                }))
            ));
            refused += 1;
        }
        true
    })
    .unwrap();
    assert_eq!(u64::from(refused), lp.plant().injected());
    assert!(refused > 50 && passed > 150, "{refused} {passed}");
    assert!(lp.estimator().last()[0].is_finite());
}

/// The runner keeps one control period: a controller registering the sampling time as
/// adjustable is refused at construction (an MPC re-discretised to another period would
/// predict with the wrong one), and a queued sampling-time adjustment is refused, not applied.
#[test]
fn a_sampling_time_the_runner_cannot_honour_is_an_error() {
    let mut ctrl = controller();
    ctrl.spec[0].parameter = Parameter::SamplingTime;
    ctrl.spec[0].nominal = 0.02;
    ctrl.spec[0].min = 0.01;
    let err = ClosedLoop::new(
        integrator(0.0, f64::INFINITY),
        PassThrough::new(1),
        ctrl,
        vec![],
        0.02,
    )
    .err()
    .expect("refused");
    assert!(
        matches!(
            err,
            RunnerError::UnsupportedParameter(Parameter::SamplingTime)
        ),
        "{err}"
    );
    assert!(err.to_string().contains("sampling_time_s"), "{err}");
    // a controller that starts registering it after construction would accept it: the
    // runner refuses the adjustment itself, and counts it
    let mut lp = toy_loop(0.0, f64::INFINITY, vec![]);
    lp.controller_mut().spec[0].parameter = Parameter::SamplingTime;
    lp.controller_mut().spec[0].min = 0.01;
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::SamplingTime,
        value: 0.01,
    });
    let c = lp.step(&[0.0]).unwrap();
    assert_eq!((c.refused_adjustments, c.applied.len()), (1, 0));
    assert_eq!((lp.dt_s(), lp.controller().gain), (0.02, 2.0));
}

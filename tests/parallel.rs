//! Parallel mode: the twin on its own thread behind a bounded queue.
#![cfg(feature = "std")]

mod common;
use common::{Integrator, PassThrough, Proportional, RaiseGain};
use infotwin::metrics::EntropyEstimator;
use infotwin::report::RunRecorder;
use infotwin::runner::{ClosedLoop, TwinStop, TwinStopReason};
use infotwin::signal::Cause;
use infotwin::traits::{Adjustment, Parameter, Plant};
use infotwin::twin::{
    CycleEvidence, Deviation, Diagnose, LateDiagnosis, ParallelTwin, PushOutcome, Twin,
    TwinChannel, TwinMessage,
};

fn channel() -> TwinChannel {
    common::scalar_channel(&common::COARSE_EDGES, 20, EntropyEstimator::PlugIn)
}

fn signal(k: usize) -> (f64, f64) {
    let x = ((k as f64) * 0.37).sin() * 0.8;
    (x, -0.5 * x)
}

/// A twin with a baseline whose thresholds are all 0: every cycle fires.
fn trigger_happy_twin() -> Twin {
    let mut twin = Twin::new(vec![channel()], 0.02);
    twin.start_learning();
    for k in 0..200 {
        let (x, u) = signal(k);
        twin.push(k as f64 * 0.02, &[x], &[u]).unwrap();
    }
    let mut b = twin.finish_learning(0.5).unwrap().clone();
    for row in b.channels[0].thresholds.iter_mut() {
        for t in row.iter_mut() {
            *t = Some(0.0);
        }
    }
    let mut fresh = Twin::new(vec![channel()], 0.02);
    fresh.set_baseline(b).unwrap();
    fresh
}

fn wait_for(mut cond: impl FnMut() -> bool) {
    for _ in 0..2000 {
        if cond() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    panic!("timed out");
}

/// With the twin thread paused, a push into the full queue returns `Dropped` and is counted.
/// That it returns at once is not measured (no timing in tests): a blocking push would hang
/// this test rather than fail it.
#[test]
fn a_full_queue_drops_and_counts() {
    let mut pt = ParallelTwin::spawn(Twin::new(vec![channel()], 0.02), 4, None).unwrap();
    pt.set_paused(true);
    let outcomes: Vec<PushOutcome> = (0..10).map(|k| pt.push(k as f64, &[0.1], &[0.2])).collect();
    assert_eq!(
        outcomes
            .iter()
            .filter(|&&o| o == PushOutcome::Queued)
            .count(),
        4
    );
    assert_eq!(pt.dropped(), 6);
    assert_eq!(pt.push(0.0, &[0.0; 40], &[0.0]), PushOutcome::TooLarge);
    pt.set_paused(false);
    wait_for(|| pt.processed() == 4);
    let twin = pt.stop().unwrap();
    assert_eq!(twin.report().time_s, 3.0);
}

#[test]
fn detections_and_adjustments_come_back() {
    let feedback: infotwin::twin::FeedbackFn = Box::new(|report, _x, _u, out| {
        if report.signals.iter().any(|s| s.alarm) {
            out.push(TwinMessage::Adjustment(Adjustment {
                parameter: Parameter::PredictionHorizon,
                value: 25.0,
            }));
        }
    });
    let mut pt = ParallelTwin::spawn(trigger_happy_twin(), 64, Some(feedback)).unwrap();
    for k in 0..30 {
        let (x, u) = signal(k);
        assert_eq!(pt.push(k as f64 * 0.02, &[x], &[u]), PushOutcome::Queued);
    }
    wait_for(|| pt.processed() == 30);
    let mut msgs = Vec::new();
    pt.poll(&mut msgs);
    assert!(msgs.iter().any(|m| matches!(m, TwinMessage::Detection(_))));
    assert!(msgs
        .iter()
        .any(|m| matches!(m, TwinMessage::Adjustment(a) if a.value == 25.0)));
    assert!(pt.stop().is_some());
}

struct Panics;

impl Diagnose for Panics {
    fn diagnose(&self, _: &[Deviation]) -> Cause {
        panic!("diagnosis failed (test)")
    }
}

#[test]
fn a_panicking_twin_leaves_the_loop_running_unmonitored_with_an_alert() {
    let twin = trigger_happy_twin().with_diagnosis(Box::new(Panics));
    let mut pt = ParallelTwin::spawn(twin, 16, None).unwrap();
    let mut k = 0;
    // the control loop keeps pushing; the twin dies on its first detection
    wait_for(|| {
        let (x, u) = signal(k);
        k += 1;
        pt.push(k as f64 * 0.02, &[x], &[u]) == PushOutcome::Unmonitored
    });
    assert!(!pt.is_alive());
    let mut msgs = Vec::new();
    pt.poll(&mut msgs);
    assert!(
        msgs.contains(&TwinMessage::Stopped { reason: "panicked" }),
        "{msgs:?}"
    );
    assert!(pt.stop().is_none());
}

/// The `Stopped` messages in `msgs`.
fn stops(msgs: &[TwinMessage]) -> Vec<&TwinMessage> {
    msgs.iter()
        .filter(|m| matches!(m, TwinMessage::Stopped { .. }))
        .collect()
}

#[test]
fn a_stopped_twin_is_reported_once() {
    // a twin stopped with `stop` is handed back (there is no handle left to poll)
    let mut pt = ParallelTwin::spawn(Twin::new(vec![channel()], 0.02), 8, None).unwrap();
    assert_eq!(pt.push(0.0, &[0.1], &[0.1]), PushOutcome::Queued);
    wait_for(|| pt.processed() == 1);
    let twin = pt.stop();
    assert!(twin.is_some());

    // a twin thread that stops on its own (here: it panics on its first detection) while the
    // loop polls every cycle: every message polled is kept, and the stop is in them once
    let twin = trigger_happy_twin().with_diagnosis(Box::new(Panics));
    let mut pt = ParallelTwin::spawn(twin, 64, None).unwrap();
    for k in 0..40 {
        let (x, u) = signal(k);
        assert_eq!(pt.push(k as f64 * 0.02, &[x], &[u]), PushOutcome::Queued);
    }
    let mut msgs = Vec::new();
    wait_for(|| {
        pt.poll(&mut msgs);
        !stops(&msgs).is_empty()
    });
    assert!(!pt.is_alive());
    // polls after the stop report nothing more
    for _ in 0..20 {
        pt.poll(&mut msgs);
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(
        stops(&msgs),
        [&TwinMessage::Stopped { reason: "panicked" }],
        "{msgs:?}"
    );
    assert_eq!(pt.push(1.0, &[0.1], &[0.1]), PushOutcome::Unmonitored);
    assert!(pt.stop().is_none());
}

use common::proportional as controller;

/// A loop whose twin has learned a baseline with every threshold at 0 (every cycle alarms).
fn alarmed_loop(
    policy: Box<dyn infotwin::adapt::AdaptationPolicy + Send>,
) -> ClosedLoop<Integrator, PassThrough, Proportional> {
    common::alarmed_loop(controller(), policy)
}

// ------------------------------------------------------------------------------------------
// The twin dying beside a running loop: ClosedLoop::stop_twin, a panic inside the twin's
// thread, ParallelTwin::kill and a dropped handle.
// ------------------------------------------------------------------------------------------

/// Like [`RaiseGain`], and panics once the twin's time reaches `at_s` (a bug in the policy,
/// on the twin's thread).
struct PanicsAt {
    at_s: f64,
}

impl infotwin::adapt::AdaptationPolicy for PanicsAt {
    fn name(&self) -> &str {
        "panics-at"
    }
    fn propose(
        &mut self,
        signal: &infotwin::signal::TwinSignal,
        params: &[infotwin::traits::ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        if signal.time_s >= self.at_s {
            panic!("policy bug at {} s (on purpose)", signal.time_s);
        }
        let mut inner = RaiseGain;
        inner.propose(signal, params, out);
    }
}

/// One cycle toward 0, paced like a real-time loop (the twin's thread keeps up), with what
/// the runner says about it.
struct Seen {
    time_s: f64,
    unmonitored: bool,
    applied: usize,
    twin_stopped_alert: bool,
    gain: f64,
}

fn paced_step(
    lp: &mut ClosedLoop<Integrator, PassThrough, Proportional>,
    rec: &mut RunRecorder,
) -> Seen {
    std::thread::sleep(std::time::Duration::from_micros(500));
    let c = lp.step(&[0.0]).unwrap();
    rec.record(&c);
    let seen = Seen {
        time_s: c.time_s,
        unmonitored: c.unmonitored,
        applied: c.applied.len(),
        twin_stopped_alert: c
            .alerts
            .iter()
            .any(|a| a.to_string().contains("twin stopped")),
        gain: 0.0,
    };
    Seen {
        gain: lp.controller().gain,
        ..seen
    }
}

fn recorder() -> RunRecorder {
    RunRecorder::new(
        vec!["x".into()],
        vec![(Parameter::StateWeightScale, 2.0)],
        0.05,
    )
}

/// Steps until the feedback stage has moved the gain off its nominal 2 (the twin is alive
/// and adapting), at most 3000 cycles.
fn until_adapting(
    lp: &mut ClosedLoop<Integrator, PassThrough, Proportional>,
    rec: &mut RunRecorder,
) {
    for _ in 0..3000 {
        let s = paced_step(lp, rec);
        assert!(!s.unmonitored);
        if s.gain > 2.1 {
            return;
        }
    }
    panic!("the twin never adapted");
}

/// After the stop: the loop goes on, unmonitored, and the gain never moves again.
fn flies_on_unmonitored_at(
    lp: &mut ClosedLoop<Integrator, PassThrough, Proportional>,
    rec: &mut RunRecorder,
    gain: f64,
) {
    let t0 = lp.plant().time_s();
    for k in 0..300 {
        let s = paced_step(lp, rec);
        assert!(s.unmonitored, "cycle {k}");
        assert_eq!(s.applied, 0, "cycle {k}");
        assert_eq!(
            s.gain, gain,
            "cycle {k}: the parameters moved after the stop"
        );
        assert!((s.time_s - (t0 + k as f64 * 0.02)).abs() < 1e-9);
    }
    assert!(
        lp.plant().x.abs() < 1.0,
        "the loop lost control: x = {}",
        lp.plant().x
    );
}

#[test]
fn stop_twin_in_parallel_mode_kills_the_thread_and_keeps_the_last_parameters() {
    let mut lp = alarmed_loop(Box::new(RaiseGain));
    lp.go_parallel(256).unwrap();
    let mut rec = recorder();
    until_adapting(&mut lp, &mut rec);
    assert!(lp.twin_running() && lp.twin_stop().is_none());
    // the feedback stage has moved the gain from 2 toward 3 (mid-ramp, unless the twin thread
    // lagged and caught up at once)
    let gain = lp.controller().gain;
    assert!(gain > 2.0 && gain <= 3.0, "{gain}");
    let t_stop = lp.plant().time_s();
    assert!(lp.stop_twin());
    rec.twin_stopped(t_stop);
    assert!(!lp.twin_running() && !lp.stop_twin());
    assert_eq!(
        lp.twin_stop(),
        Some(TwinStop {
            time_s: t_stop,
            reason: TwinStopReason::Requested
        })
    );
    // the adjustments still in flight from the dead thread are not applied
    flies_on_unmonitored_at(&mut lp, &mut rec, gain);
    assert_eq!(rec.twin_stopped_at_s(), Some(t_stop));
    assert!(lp.take_twin().is_none());
}

#[test]
fn stop_twin_in_the_loop_keeps_the_last_parameters() {
    let mut lp = alarmed_loop(Box::new(RaiseGain));
    let mut rec = recorder();
    until_adapting(&mut lp, &mut rec);
    let gain = lp.controller().gain;
    assert!(gain > 2.0 && gain <= 3.0, "{gain}");
    let t_stop = lp.plant().time_s();
    assert!(lp.stop_twin());
    assert_eq!(lp.twin_stop().map(|s| s.time_s), Some(t_stop));
    flies_on_unmonitored_at(&mut lp, &mut rec, gain);
    // the recorder saw the first unmonitored cycle
    assert_eq!(rec.twin_stopped_at_s(), Some(t_stop));
}

#[test]
fn a_panic_inside_the_twin_thread_leaves_the_loop_flying_on_the_last_parameters() {
    // the learning phase of `alarmed_loop` ends at 6 s; the policy panics at 6.5 s
    let mut lp = alarmed_loop(Box::new(PanicsAt { at_s: 6.5 }));
    lp.go_parallel(256).unwrap();
    let mut rec = recorder();
    let mut alert_at = None;
    let mut last = None;
    for _ in 0..5000 {
        let s = paced_step(&mut lp, &mut rec);
        if s.twin_stopped_alert {
            alert_at = Some(s.time_s);
        }
        if s.unmonitored {
            last = Some(s);
            break;
        }
    }
    let first = last.expect("the twin thread never died");
    assert!(!lp.twin_running());
    let stop = lp.twin_stop().expect("the stop was not recorded");
    assert_eq!(stop.reason, TwinStopReason::Panicked);
    // recorded at the first cycle the loop ran without it, with an alert, after the panic
    assert_eq!(Some(stop.time_s), alert_at);
    assert_eq!(stop.time_s, first.time_s);
    assert!(stop.time_s >= 6.5, "{}", stop.time_s);
    assert_eq!(rec.twin_stopped_at_s(), Some(stop.time_s));
    // the twin had adapted before it died; the gain stays where it was left
    assert!(first.gain > 2.0 && first.gain <= 3.0, "{}", first.gain);
    flies_on_unmonitored_at(&mut lp, &mut rec, first.gain);
}

#[test]
fn kill_ends_the_thread_without_draining_and_reports_once() {
    let mut pt = ParallelTwin::spawn(trigger_happy_twin(), 64, None).unwrap();
    // cycles processed before the kill send detections back; cycles queued behind a pause
    // are never processed
    for k in 0..10 {
        let (x, u) = signal(k);
        pt.push(k as f64 * 0.02, &[x], &[u]);
    }
    wait_for(|| pt.processed() == 10);
    pt.set_paused(true);
    for k in 10..40 {
        let (x, u) = signal(k);
        assert_eq!(pt.push(k as f64 * 0.02, &[x], &[u]), PushOutcome::Queued);
    }
    pt.kill();
    assert!(!pt.is_alive());
    assert_eq!(pt.push(1.0, &[0.1], &[0.1]), PushOutcome::Unmonitored);
    pt.set_paused(false);
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert_eq!(pt.processed(), 10, "the queue was drained after the kill");
    let mut msgs = Vec::new();
    pt.poll(&mut msgs);
    // the detections not yet polled are discarded: only the stop comes back, once
    assert_eq!(msgs, [TwinMessage::Stopped { reason: "killed" }]);
    msgs.clear();
    pt.poll(&mut msgs);
    pt.kill();
    assert!(msgs.is_empty());
    assert!(pt.stop().is_none(), "a killed twin is lost");
}

/// Diagnoses nothing; raises its flag when dropped (when the twin that owns it is).
struct DropFlag(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Diagnose for DropFlag {
    fn diagnose(&self, _: &[Deviation]) -> Cause {
        Cause::Unknown
    }
}

impl Drop for DropFlag {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::SeqCst);
    }
}

#[test]
fn dropping_the_handle_ends_the_thread() {
    let gone = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let twin = trigger_happy_twin().with_diagnosis(Box::new(DropFlag(gone.clone())));
    let mut pt = ParallelTwin::spawn(twin, 1024, None).unwrap();
    for k in 0..1000 {
        let (x, u) = signal(k);
        assert_eq!(pt.push(k as f64 * 0.02, &[x], &[u]), PushOutcome::Queued);
    }
    // the drop does not wait; the thread exits on its own and drops the twin
    drop(pt);
    wait_for(|| gone.load(std::sync::atomic::Ordering::SeqCst));
}

/// Names `SensorDegradation` five cycles after each alarm it sees (an online diagnosis).
struct LateByFive(Option<(f64, usize)>);

impl Diagnose for LateByFive {
    fn diagnose(&self, _: &[Deviation]) -> Cause {
        Cause::Unknown
    }
    fn on_cycle(&mut self, cycle: &CycleEvidence<'_>) -> Option<LateDiagnosis> {
        if self.0.is_none() {
            self.0 = cycle.detections.first().map(|d| (d.deviation.time_s, 0));
        }
        let (alarm_time_s, n) = self.0.as_mut()?;
        *n += 1;
        (*n == 5).then_some(LateDiagnosis {
            alarm_time_s: *alarm_time_s,
            time_s: cycle.time_s,
            cause: Cause::SensorDegradation,
        })
    }
}

/// A late diagnosis made on the twin's thread comes back through the queue, the same as the
/// twin in the loop reports it.
#[test]
fn late_diagnoses_come_back_from_the_twin_thread() {
    let mut serial = trigger_happy_twin().with_diagnosis(Box::new(LateByFive(None)));
    let mut expected = Vec::new();
    for k in 0..40 {
        let (x, u) = signal(k);
        let r = serial.push(k as f64 * 0.02, &[x], &[u]).unwrap();
        expected.extend(r.diagnoses.iter().copied());
    }
    assert_eq!(expected.len(), 1, "{expected:?}");
    let twin = trigger_happy_twin().with_diagnosis(Box::new(LateByFive(None)));
    let mut pt = ParallelTwin::spawn(twin, 64, None).unwrap();
    for k in 0..40 {
        let (x, u) = signal(k);
        assert_eq!(pt.push(k as f64 * 0.02, &[x], &[u]), PushOutcome::Queued);
    }
    let mut got = Vec::new();
    let mut msgs = Vec::new();
    wait_for(|| {
        pt.poll(&mut msgs);
        got.extend(msgs.drain(..).filter_map(|m| match m {
            TwinMessage::Diagnosis(d) => Some(d),
            _ => None,
        }));
        pt.processed() == 40
    });
    pt.poll(&mut msgs);
    got.extend(msgs.drain(..).filter_map(|m| match m {
        TwinMessage::Diagnosis(d) => Some(d),
        _ => None,
    }));
    assert_eq!(got, expected);
}

//! Parallel mode: the twin on its own thread behind a bounded queue.
#![cfg(feature = "std")]

use infotwin::metrics::Estimator;
use infotwin::traits::{Adjustment, Cause, Parameter};
use infotwin::twin::{
    ChannelSpec, Deviation, Diagnose, ParallelTwin, PushOutcome, Twin, TwinChannel, TwinMessage,
};

fn channel() -> TwinChannel {
    let e = vec![-1.0, -0.3, 0.0, 0.3, 1.0];
    TwinChannel::from_edges(
        ChannelSpec {
            name: "x".into(),
            s_features: vec![0],
            a_features: vec![0],
            lag: 1,
            window: 20,
            estimator: Estimator::PlugIn,
        },
        vec![e.clone()],
        vec![e],
    )
    .unwrap()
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

#[test]
fn a_full_queue_drops_and_counts_without_blocking() {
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

#[test]
fn a_stopped_twin_is_reported_once() {
    let mut pt = ParallelTwin::spawn(Twin::new(vec![channel()], 0.02), 8, None).unwrap();
    assert_eq!(pt.push(0.0, &[0.1], &[0.1]), PushOutcome::Queued);
    wait_for(|| pt.processed() == 1);
    let twin = pt.stop();
    assert!(twin.is_some());
}

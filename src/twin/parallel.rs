//! The twin on its own thread: the control loop pushes into a bounded lock-free queue and never
//! waits.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_queue::ArrayQueue;

use super::diagnose::LateDiagnosis;
use super::monitor::{Detection, Twin};
use crate::adapt::Alert;
use crate::traits::Adjustment;

/// Most optimizer-input values a queued cycle carries.
pub const MAX_INPUTS: usize = 32;
/// Most action values a queued cycle carries.
pub const MAX_ACTION: usize = 16;
/// Largest queue [`ParallelTwin::spawn`] accepts, in cycles (the queue is allocated up front,
/// about 0.7 kB per cycle: 16 384 cycles are 11 MB, minutes of a 100 Hz loop).
pub const MAX_QUEUE_CAPACITY: usize = 1 << 14;

/// One cycle, copied into the queue (fixed size: queueing allocates nothing).
#[derive(Clone, Copy, Debug)]
struct CycleSample {
    time_s: f64,
    inputs: [f64; MAX_INPUTS],
    n_inputs: usize,
    estimate: [f64; MAX_INPUTS],
    n_estimate: usize,
    action: [f64; MAX_ACTION],
    n_action: usize,
}

/// What comes back from the twin thread.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum TwinMessage {
    /// An alarm was raised.
    Detection(Detection),
    /// An online diagnosis named a cause some cycles after its alarm.
    Diagnosis(LateDiagnosis),
    /// An adjustment for the controller, to apply at the start of the next cycle.
    Adjustment(Adjustment),
    /// An alert from the feedback stage.
    Alert(Alert),
    /// The twin thread stopped: the loop now runs unmonitored.
    Stopped {
        /// Why: `"panicked"` (a panic inside the twin or its feedback stage), `"killed"`
        /// ([`ParallelTwin::kill`]) or `"stopped"` (the thread ended otherwise).
        reason: &'static str,
    },
}

/// What happened to a pushed cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PushOutcome {
    /// Queued for the twin.
    Queued,
    /// The queue was full: the cycle was dropped and counted.
    Dropped,
    /// The cycle had more values than a queued sample carries ([`MAX_INPUTS`],
    /// [`MAX_ACTION`]): dropped and counted.
    TooLarge,
    /// The twin thread is not running: the loop is unmonitored.
    Unmonitored,
}

/// Runs on the twin thread after every cycle with the twin's report and the cycle's state
/// estimate and action, and appends messages (adjustments, alerts) for the control loop: the
/// feedback stage and its policy live here, so the control loop only applies what comes back.
pub type FeedbackFn =
    Box<dyn FnMut(&super::TwinReport, &[f64], &[f64], &mut Vec<TwinMessage>) + Send>;

struct Shared {
    samples: ArrayQueue<CycleSample>,
    messages: ArrayQueue<TwinMessage>,
    alive: AtomicBool,
    stop: AtomicBool,
    /// Exit at once, without draining the queue.
    kill: AtomicBool,
    paused: AtomicBool,
    processed: AtomicU64,
    lost_messages: AtomicU64,
}

/// A [`Twin`] running on its own thread.
///
/// [`push`](Self::push) copies the cycle into a bounded lock-free queue (crossbeam's
/// `ArrayQueue`) and returns at once; a full queue drops the cycle and counts it. Detections and
/// adjustments come back through a second queue, read with [`poll`](Self::poll) at the start of
/// the next cycle. If the twin thread panics or stops, pushes return
/// [`PushOutcome::Unmonitored`], the control loop keeps running, and one
/// [`TwinMessage::Stopped`] says so. [`kill`](Self::kill) ends the thread as if it had died;
/// dropping the handle does the same. Neither waits for the thread.
pub struct ParallelTwin {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<Option<Twin>>>,
    dropped: u64,
    stop_reported: bool,
    killed: bool,
}

impl core::fmt::Debug for ParallelTwin {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ParallelTwin")
            .field("alive", &self.is_alive())
            .field("dropped", &self.dropped)
            .finish()
    }
}

impl ParallelTwin {
    /// Starts `twin` on a new thread with room for `capacity` queued cycles (at least 1, at
    /// most [`MAX_QUEUE_CAPACITY`]; and as many messages back, at least 64). `feedback`, if
    /// given, runs on the twin thread after every cycle.
    ///
    /// # Errors
    /// [`std::io::ErrorKind::InvalidInput`] when `capacity` exceeds [`MAX_QUEUE_CAPACITY`]
    /// (`twin` is dropped), or the operating system's error when the thread cannot be started.
    pub fn spawn(
        twin: Twin,
        capacity: usize,
        feedback: Option<FeedbackFn>,
    ) -> std::io::Result<Self> {
        check_capacity(capacity)?;
        let capacity = capacity.max(1);
        let shared = Arc::new(Shared {
            samples: ArrayQueue::new(capacity),
            messages: ArrayQueue::new(capacity.max(64)),
            alive: AtomicBool::new(true),
            stop: AtomicBool::new(false),
            kill: AtomicBool::new(false),
            paused: AtomicBool::new(false),
            processed: AtomicU64::new(0),
            lost_messages: AtomicU64::new(0),
        });
        let worker = Arc::clone(&shared);
        let handle = std::thread::Builder::new()
            .name("infotwin".into())
            .spawn(move || {
                let result = catch_unwind(AssertUnwindSafe(|| run_twin(twin, feedback, &worker)));
                let reason = if result.is_ok() {
                    "stopped"
                } else {
                    "panicked"
                };
                // the message first: a poll that sees the thread dead also finds it
                send(&worker, TwinMessage::Stopped { reason });
                worker.alive.store(false, Ordering::Release);
                result.ok()
            })?;
        Ok(ParallelTwin {
            shared,
            handle: Some(handle),
            dropped: 0,
            stop_reported: false,
            killed: false,
        })
    }

    /// Queues one cycle. Never blocks.
    pub fn push(&mut self, time_s: f64, optimizer_inputs: &[f64], action: &[f64]) -> PushOutcome {
        self.push_with_estimate(time_s, optimizer_inputs, action, &[])
    }

    /// Queues one cycle together with the state estimate the controller acted on (for a
    /// feedback stage whose policy learns from transitions). Never blocks.
    pub fn push_with_estimate(
        &mut self,
        time_s: f64,
        optimizer_inputs: &[f64],
        action: &[f64],
        estimate: &[f64],
    ) -> PushOutcome {
        if !self.is_alive() {
            return PushOutcome::Unmonitored;
        }
        if optimizer_inputs.len() > MAX_INPUTS
            || action.len() > MAX_ACTION
            || estimate.len() > MAX_INPUTS
        {
            self.dropped += 1;
            return PushOutcome::TooLarge;
        }
        let mut s = CycleSample {
            time_s,
            inputs: [0.0; MAX_INPUTS],
            n_inputs: optimizer_inputs.len(),
            estimate: [0.0; MAX_INPUTS],
            n_estimate: estimate.len(),
            action: [0.0; MAX_ACTION],
            n_action: action.len(),
        };
        s.inputs[..s.n_inputs].copy_from_slice(optimizer_inputs);
        s.estimate[..s.n_estimate].copy_from_slice(estimate);
        s.action[..s.n_action].copy_from_slice(action);
        match self.shared.samples.push(s) {
            Ok(()) => PushOutcome::Queued,
            Err(_) => {
                self.dropped += 1;
                PushOutcome::Dropped
            }
        }
    }

    /// Moves the messages that arrived since the last poll into `out` (after
    /// [`kill`](Self::kill): only the one [`TwinMessage::Stopped`]).
    pub fn poll(&mut self, out: &mut Vec<TwinMessage>) {
        if self.killed {
            // what the twin had not delivered is discarded
            while self.shared.messages.pop().is_some() {}
            if !self.stop_reported {
                self.stop_reported = true;
                out.push(TwinMessage::Stopped { reason: "killed" });
            }
            return;
        }
        // read before the queue: once the thread is seen dead, its `Stopped` (sent before it
        // cleared `alive`) is in the queue, unless the queue was full
        let dead = !self.is_alive();
        while let Some(m) = self.shared.messages.pop() {
            if matches!(m, TwinMessage::Stopped { .. }) {
                if self.stop_reported {
                    continue;
                }
                self.stop_reported = true;
            }
            out.push(m);
        }
        if dead && !self.stop_reported {
            // the thread could not report (the return queue was full)
            self.stop_reported = true;
            out.push(TwinMessage::Stopped { reason: "stopped" });
        }
    }

    /// True while the twin thread runs (false from [`kill`](Self::kill) on).
    pub fn is_alive(&self) -> bool {
        !self.killed && self.shared.alive.load(Ordering::Acquire)
    }

    /// Ends the twin thread as if it had died, without waiting for it: from this call on,
    /// pushes return [`PushOutcome::Unmonitored`], the queued cycles are not processed (the
    /// thread exits after the cycle it is on, if any), the messages not yet polled are
    /// discarded, the next [`poll`](Self::poll) reports one `Stopped { reason: "killed" }`, and
    /// the twin is lost. Calling it again does nothing.
    pub fn kill(&mut self) {
        if self.killed {
            return;
        }
        self.killed = true;
        self.shared.kill.store(true, Ordering::Release);
        // detach: the thread ends on its own
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
        }
    }

    /// Cycles dropped because the queue was full (or a cycle was too large).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Cycles the twin thread has processed.
    pub fn processed(&self) -> u64 {
        self.shared.processed.load(Ordering::Acquire)
    }

    /// Messages lost because the return queue was full.
    pub fn lost_messages(&self) -> u64 {
        self.shared.lost_messages.load(Ordering::Acquire)
    }

    /// Pauses (true) or resumes (false) the twin thread's processing; queued cycles wait.
    pub fn set_paused(&self, paused: bool) {
        self.shared.paused.store(paused, Ordering::Release);
    }

    /// Lets the twin thread drain the queue, stops it and returns the twin (`None` if the thread
    /// panicked).
    pub fn stop(mut self) -> Option<Twin> {
        self.shared.paused.store(false, Ordering::Release);
        self.shared.stop.store(true, Ordering::Release);
        self.handle.take().and_then(|h| h.join().ok().flatten())
    }
}

/// Dropping the handle kills the thread ([`ParallelTwin::kill`]): it exits without draining the
/// queue, and the drop does not wait for it.
impl Drop for ParallelTwin {
    fn drop(&mut self) {
        self.kill();
    }
}

/// `Ok` for a queue capacity [`ParallelTwin::spawn`] accepts.
pub(crate) fn check_capacity(capacity: usize) -> std::io::Result<()> {
    if capacity > MAX_QUEUE_CAPACITY {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("twin queue capacity {capacity} exceeds {MAX_QUEUE_CAPACITY} cycles"),
        ));
    }
    Ok(())
}

fn send(shared: &Shared, m: TwinMessage) {
    if shared.messages.push(m).is_err() {
        shared.lost_messages.fetch_add(1, Ordering::AcqRel);
    }
}

fn run_twin(mut twin: Twin, mut feedback: Option<FeedbackFn>, shared: &Shared) -> Twin {
    let mut outbox = Vec::with_capacity(16);
    loop {
        if shared.kill.load(Ordering::Acquire) {
            return twin;
        }
        let paused = shared.paused.load(Ordering::Acquire);
        match (!paused).then(|| shared.samples.pop()).flatten() {
            Some(s) => {
                // a feature index beyond the sample is a configuration error of the caller:
                // the cycle is skipped (the channel counts it)
                if let Ok(report) =
                    twin.push(s.time_s, &s.inputs[..s.n_inputs], &s.action[..s.n_action])
                {
                    for d in &report.detections {
                        send(shared, TwinMessage::Detection(*d));
                    }
                    for d in &report.diagnoses {
                        send(shared, TwinMessage::Diagnosis(*d));
                    }
                    if let Some(f) = feedback.as_mut() {
                        f(
                            report,
                            &s.estimate[..s.n_estimate],
                            &s.action[..s.n_action],
                            &mut outbox,
                        );
                        for m in outbox.drain(..) {
                            send(shared, m);
                        }
                    }
                }
                shared.processed.fetch_add(1, Ordering::AcqRel);
            }
            None => {
                if shared.stop.load(Ordering::Acquire) && (paused || shared.samples.is_empty()) {
                    return twin;
                }
                std::thread::park_timeout(Duration::from_micros(200));
            }
        }
    }
}

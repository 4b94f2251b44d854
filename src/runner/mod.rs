//! The closed loop: plant → estimator → controller → plant, with the twin's channels fed every
//! cycle and timed apart from the controller.
//!
//! [`ClosedLoop::step`] runs one control cycle and returns a typed [`Cycle`] snapshot;
//! [`ClosedLoop::run`] loops over it, applies a hook before each cycle (faults, disturbances,
//! set-point changes) and hands each snapshot to one or several [`Observer`]s. Buffers are
//! allocated once, at construction: a cycle allocates nothing in the runner (the controller
//! and the plant may, if they do).
//!
//! One cycle, in order:
//! 1. apply the adjustments that came back from the twin since the last cycle (and any queued
//!    with [`ClosedLoop::queue_adjustment`]): [`Parameter::EstimatorNoiseScale`] and
//!    [`Parameter::MeasurementNoiseScale`] go to the estimator, everything else to the
//!    controller; either may refuse;
//! 2. measure the plant; update the estimate with the measurement and the last action;
//! 3. compute the action (timed: `controller_ns`);
//! 4. hand the twin the controller's optimizer inputs and the action — in the loop
//!    ([`Twin::push`], timed: `twin_ns`, then the feedback stage, timed: `feedback_ns`), or
//!    queued for the twin's thread in parallel mode (timed: `twin_ns`);
//! 5. advance the plant by `dt_s` under the action.
//!
//! A loop built with [`ClosedLoop::with_base_step`] lets the control period change at run
//! time ([`Parameter::SamplingTime`], eq. 11 of the paper): the controller acts every `k`
//! base steps of a finer grid, the plant is advanced over each period, and the twin stays on
//! the nominal period's grid. [`ClosedLoop::new`] refuses a controller that registers the sampling time.

use std::time::Instant;

use crate::adapt::{AdaptationPolicy, Alert, Feedback};
use crate::metrics::EntanglementMetrics;
use crate::traits::{
    Adjustment, ControlReport, Controller, ControllerError, EstimatorError, InputError, Parameter,
    Plant, PlantError, StateEstimator,
};
use crate::twin::{
    ChannelError, Detection, FeedbackFn, LateDiagnosis, ParallelTwin, PushOutcome, Twin,
    TwinChannel, TwinMessage,
};

pub mod faults;
pub mod stats;

/// Errors that stop the loop.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunnerError {
    /// The parts do not fit together.
    #[error("{what}: {left} = {left_dim} but {right} = {right_dim}")]
    Mismatch {
        /// What was compared.
        what: &'static str,
        /// First side.
        left: &'static str,
        /// Its dimension.
        left_dim: usize,
        /// Second side.
        right: &'static str,
        /// Its dimension.
        right_dim: usize,
    },
    /// The time step is not positive and finite.
    #[error("control period {0} s is not positive and finite")]
    InvalidPeriod(f64),
    /// The plant failed (diverged, or refused the action).
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The controller refused its inputs.
    #[error("controller: {0}")]
    Controller(#[from] ControllerError),
    /// A twin channel is misconfigured for this controller.
    #[error("twin: {0}")]
    Channel(#[from] ChannelError),
    /// The twin refused the cycle (e.g. monitoring without thresholds).
    #[error("twin: {0}")]
    Twin(#[from] crate::twin::TwinError),
    /// The controller registers a parameter the runner cannot honour:
    /// [`Parameter::SamplingTime`] on a loop built with [`ClosedLoop::new`], whose plant,
    /// estimator, controller and twin run on one fixed period (an MPC re-discretised to another
    /// period would predict with the wrong one); build it with
    /// [`ClosedLoop::with_base_step`] instead.
    #[error(
        "the controller registers {0} as adjustable, but this loop runs on a fixed control period (build it with_base_step)"
    )]
    UnsupportedParameter(Parameter),
}

/// A snapshot of one control cycle, borrowed from the runner's buffers.
#[derive(Debug)]
pub struct Cycle<'a> {
    /// Cycle index, from 0.
    pub step: u64,
    /// Time at the start of the cycle (when the measurement was taken), seconds.
    pub time_s: f64,
    /// The measurement.
    pub measurement: &'a [f64],
    /// The state estimate the controller acted on.
    pub estimate: &'a [f64],
    /// The reference.
    pub reference: &'a [f64],
    /// The action applied during this cycle.
    pub action: &'a [f64],
    /// The controller's report.
    pub report: ControlReport,
    /// The controller's optimizer inputs (the twin's `S` features).
    pub optimizer_inputs: &'a [f64],
    /// Each channel's metrics after this cycle, in channel order (empty in parallel mode — the
    /// metrics live on the twin's thread — and without a twin).
    pub twin: &'a [EntanglementMetrics],
    /// Alarms raised this cycle (in parallel mode: those that came back since the last cycle).
    pub detections: &'a [Detection],
    /// Causes named this cycle by an online diagnosis, some cycles after the alarm they
    /// explain ([`Diagnose::on_cycle`](crate::twin::Diagnose::on_cycle); in parallel mode:
    /// those that came back since the last cycle).
    pub diagnoses: &'a [LateDiagnosis],
    /// Adjustments applied at the start of this cycle.
    pub applied: &'a [Adjustment],
    /// Alerts raised this cycle by the feedback stage (or by the runner when the twin's thread
    /// stopped).
    pub alerts: &'a [Alert],
    /// True while the loop runs without a twin (it was never attached, or its thread stopped).
    pub unmonitored: bool,
    /// True when this cycle's sample was dropped because the twin's queue was full.
    pub dropped: bool,
    /// The control period of this cycle (the time the plant was advanced by after it), s:
    /// the nominal period, or the one a [`Parameter::SamplingTime`] adjustment set on a loop
    /// built [`with_base_step`](ClosedLoop::with_base_step).
    pub period_s: f64,
    /// True when the twin was fed this cycle (every cycle at the nominal period; on the
    /// nominal grid otherwise, see [`ClosedLoop::with_base_step`]).
    pub twin_tick: bool,
    /// The estimator's complaint about this cycle's measurement, if any (the estimate was then
    /// propagated without it).
    pub estimator_error: Option<EstimatorError>,
    /// Adjustments the controller refused at the start of this cycle.
    pub refused_adjustments: u32,
    /// Wall time of `Controller::compute`, nanoseconds.
    pub controller_ns: u64,
    /// Wall time of the twin's part of the cycle: [`Twin::push`] (every channel's metrics,
    /// detection and diagnosis), or queueing the cycle for the twin's thread in parallel mode,
    /// nanoseconds. The feedback stage is timed apart, in `feedback_ns`.
    pub twin_ns: u64,
    /// Wall time of the feedback stage and its policy in the loop, nanoseconds (0 without a
    /// feedback stage, and in parallel mode, where it runs on the twin's thread).
    pub feedback_ns: u64,
    /// An empty interval timed in this cycle, right after the others, nanoseconds: what reading
    /// the clock twice costs. Each of `controller_ns`, `twin_ns` and `feedback_ns` includes
    /// one such cost on top of the work it times; subtract it to compare work with work (see
    /// [`RunRecorder`](crate::report::RunRecorder)'s cost figures).
    pub timer_ns: u64,
    /// Wall time of applying this cycle's adjustments to the estimator and the controller
    /// (step 1; a controller may re-derive itself for each), nanoseconds; 0 when there was none.
    /// Work the twin's adaptation causes, apart from `controller_ns` and `twin_ns`.
    pub adjust_ns: u64,
}

/// Receives every cycle of [`ClosedLoop::run`].
///
/// Implemented by closures `FnMut(&Cycle) -> bool`, by `()` (observes nothing), by
/// [`RunRecorder`](crate::report::RunRecorder) (feature `report`), and by tuples of up to four
/// observers and arrays `[&mut dyn Observer; N]`, so one run feeds several: each sees every
/// cycle, in order, and the run stops after a cycle any of them refused.
pub trait Observer {
    /// Called after each cycle. Return `false` to stop the run.
    fn observe(&mut self, cycle: &Cycle<'_>) -> bool;
}

/// Observes nothing.
impl Observer for () {
    fn observe(&mut self, _: &Cycle<'_>) -> bool {
        true
    }
}

impl<F: FnMut(&Cycle<'_>) -> bool> Observer for F {
    fn observe(&mut self, cycle: &Cycle<'_>) -> bool {
        self(cycle)
    }
}

macro_rules! observer_tuple {
    ($($name:ident . $index:tt),+) => {
        /// Every observer sees the cycle; the run goes on only if all agree.
        impl<$($name: Observer),+> Observer for ($($name,)+) {
            fn observe(&mut self, cycle: &Cycle<'_>) -> bool {
                let mut go_on = true;
                $(go_on &= self.$index.observe(cycle);)+
                go_on
            }
        }
    };
}
observer_tuple!(A.0, B.1);
observer_tuple!(A.0, B.1, C.2);
observer_tuple!(A.0, B.1, C.2, D.3);

/// Every observer sees the cycle; the run goes on only if all agree.
impl<const N: usize> Observer for [&mut dyn Observer; N] {
    fn observe(&mut self, cycle: &Cycle<'_>) -> bool {
        let mut go_on = true;
        for o in self.iter_mut() {
            go_on &= o.observe(cycle);
        }
        go_on
    }
}

/// A hook for [`ClosedLoop::run`] that changes nothing.
pub fn no_hook<P, E, C>(_time_s: f64, _plant: &mut P, _estimator: &mut E, _controller: &mut C) {}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// All requested cycles ran.
    Completed,
    /// The observer asked to stop.
    Observer,
}

/// Why the twin left the loop ([`ClosedLoop::twin_stop`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TwinStopReason {
    /// [`ClosedLoop::stop_twin`] was called.
    Requested,
    /// The twin's thread panicked (inside the twin, its diagnosis or its feedback stage).
    Panicked,
    /// The twin's thread ended otherwise.
    Stopped,
}

impl TwinStopReason {
    /// `"requested"`, `"panicked"` or `"stopped"`.
    pub fn name(self) -> &'static str {
        match self {
            TwinStopReason::Requested => "requested",
            TwinStopReason::Panicked => "panicked",
            TwinStopReason::Stopped => "stopped",
        }
    }
}

/// When and why the twin left the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwinStop {
    /// Plant time of the first cycle run without the twin, s.
    pub time_s: f64,
    /// Why.
    pub reason: TwinStopReason,
}

/// A plant, its estimator, a controller and the twin's channels, stepped together.
pub struct ClosedLoop<P, E, C> {
    plant: P,
    estimator: E,
    controller: C,
    twin: TwinSlot,
    /// The first channel of the serial twin reading a feature the controller does not provide.
    twin_misfit: Option<ChannelError>,
    twin_stop: Option<TwinStop>,
    feedback: Option<(Feedback, Box<dyn AdaptationPolicy + Send>)>,
    dt_s: f64,
    /// The multirate clock (see [`ClosedLoop::with_base_step`]); one base step of `dt_s`,
    /// one per cycle, otherwise.
    clock: Multirate,
    y: Vec<f64>,
    x_hat: Vec<f64>,
    /// The estimate at the last twin tick (the transition the policy sees starts there).
    x_prev: Vec<f64>,
    /// The action at the last twin tick.
    u_tick: Vec<f64>,
    u: Vec<f64>,
    u_prev: Vec<f64>,
    reference: Vec<f64>,
    inputs: Vec<f64>,
    metrics: Vec<EntanglementMetrics>,
    detections: Vec<Detection>,
    diagnoses: Vec<LateDiagnosis>,
    pending: Vec<Adjustment>,
    applied: Vec<Adjustment>,
    alerts: Vec<Alert>,
    messages: Vec<TwinMessage>,
    step: u64,
}

/// The runner's clocks: the plant's base step, the control period in base steps, and the
/// twin's tick (the nominal period).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Multirate {
    /// The grid of control instants, s (periods are whole base steps).
    base_s: f64,
    /// The nominal period in base steps (the twin's tick); 1 for a single-rate loop.
    nominal: u32,
    /// The control period in force, in base steps (`1..=nominal`).
    every: u32,
    /// Base steps since the nominal grid's last tick point (`nominal` or more: this cycle
    /// ticks; the remainder is kept, so ticks average one per nominal period).
    since_tick: u32,
    /// Plant time of the last twin tick, s.
    last_tick_s: Option<f64>,
    /// Base steps since the last twin tick.
    since_last_tick: u32,
    /// The time the estimator has to propagate over at the next cycle, s.
    since_measurement_s: f64,
}

impl Multirate {
    fn single(dt_s: f64) -> Self {
        Multirate {
            base_s: dt_s,
            nominal: 1,
            every: 1,
            since_tick: 1,
            last_tick_s: None,
            since_last_tick: 1,
            since_measurement_s: dt_s,
        }
    }

    fn period_s(&self) -> f64 {
        f64::from(self.every) * self.base_s
    }
}

/// Where the twin runs.
enum TwinSlot {
    Serial(Box<Twin>),
    Parallel(ParallelTwin),
    /// The twin's thread stopped (or was never started): the loop runs unmonitored.
    Detached,
}

impl<P: Plant, E: StateEstimator, C: Controller> ClosedLoop<P, E, C> {
    /// Ties the parts together at a control period of `dt_s` seconds, starting from a zero
    /// action.
    ///
    /// # Errors
    /// [`RunnerError::Mismatch`] when dimensions disagree (plant output vs estimator
    /// measurement, estimate vs controller state, controller action vs plant input),
    /// [`RunnerError::InvalidPeriod`], [`RunnerError::UnsupportedParameter`] when the
    /// controller registers [`Parameter::SamplingTime`] (the period is fixed).
    pub fn new(
        plant: P,
        estimator: E,
        controller: C,
        channels: Vec<TwinChannel>,
        dt_s: f64,
    ) -> Result<Self, RunnerError> {
        if let Some(p) = controller
            .parameters()
            .iter()
            .find(|p| p.parameter == Parameter::SamplingTime)
        {
            return Err(RunnerError::UnsupportedParameter(p.parameter));
        }
        Self::build(
            plant,
            estimator,
            controller,
            channels,
            Multirate::single(dt_s),
        )
    }

    /// A loop whose control period may change at run time (eq. 11 of the paper): control
    /// instants lie on a fine grid of base steps of `base_s` seconds, and the controller acts
    /// every `k` base steps, `k` chosen by [`Parameter::SamplingTime`] adjustments (from the
    /// feedback stage or [`queue_adjustment`](Self::queue_adjustment)): a requested period
    /// `Ts` becomes `k = round(Ts / base_s)` within `1..=dt_s / base_s`, and the controller is
    /// told the quantised `k·base_s` (an MPC re-discretises its model), which is what
    /// [`Cycle::applied`] reports (a request that rounds to the period in force is absorbed:
    /// neither applied nor refused). The controller starts at the nominal period `dt_s`, which
    /// must be a whole number of base steps; a controller registering
    /// [`Parameter::SamplingTime`] must have `dt_s` as its nominal.
    ///
    /// Per cycle: adjustments, measurement, the estimator's update over the time since the
    /// last measurement, the controller, then the plant advanced by the period `k·base_s` in
    /// one [`Plant::step`] (the plant integrates it on its own internal step, so a base step
    /// is the resolution of the period, e.g. a multiple of an inner loop's step). The twin keeps its
    /// clock: it is fed on the nominal grid — at the first cycle at or after each nominal
    /// period (`dt_s`) since its last tick, at most one control period late — so its lag and
    /// window keep their length in time and its metrics stay comparable with a baseline
    /// learned at the nominal period. The feedback stage and the policy's transitions
    /// ([`AdaptationPolicy::observe_transition`]: from one tick's estimate and action to the
    /// next tick's estimate) run on those ticks. Cycles between ticks carry the last metrics
    /// and no detections ([`Cycle::twin_tick`] says which is which). With the period at its
    /// nominal every cycle is a tick and the loop is the single-rate one of
    /// [`new`](Self::new).
    ///
    /// # Errors
    /// As [`new`](Self::new) (without its refusal of the sampling time), and
    /// [`RunnerError::InvalidPeriod`] when `base_s` is not positive and finite, `dt_s` is
    /// not a whole number (at least 1) of base steps, or the controller's sampling-time
    /// nominal is not `dt_s`.
    pub fn with_base_step(
        plant: P,
        estimator: E,
        controller: C,
        channels: Vec<TwinChannel>,
        dt_s: f64,
        base_s: f64,
    ) -> Result<Self, RunnerError> {
        if !(base_s.is_finite() && base_s > 0.0) {
            return Err(RunnerError::InvalidPeriod(base_s));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(RunnerError::InvalidPeriod(dt_s));
        }
        let ratio = (dt_s / base_s).round();
        let whole = ratio >= 1.0 && ratio <= f64::from(u32::MAX);
        if !whole || !crate::twin::same_period(ratio * base_s, dt_s) {
            return Err(RunnerError::InvalidPeriod(dt_s));
        }
        if let Some(p) = controller
            .parameters()
            .iter()
            .find(|p| p.parameter == Parameter::SamplingTime)
        {
            if !crate::twin::same_period(p.nominal, dt_s) {
                return Err(RunnerError::InvalidPeriod(p.nominal));
            }
        }
        let nominal = ratio as u32;
        let clock = Multirate {
            base_s,
            nominal,
            every: nominal,
            since_tick: nominal,
            last_tick_s: None,
            since_last_tick: nominal,
            since_measurement_s: dt_s,
        };
        Self::build(plant, estimator, controller, channels, clock)
    }

    fn build(
        plant: P,
        estimator: E,
        controller: C,
        channels: Vec<TwinChannel>,
        clock: Multirate,
    ) -> Result<Self, RunnerError> {
        let dt_s = f64::from(clock.nominal) * clock.base_s;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(RunnerError::InvalidPeriod(dt_s));
        }
        let checks = [
            (
                "measurement",
                "plant.output_dim",
                plant.output_dim(),
                "estimator.measurement_dim",
                estimator.measurement_dim(),
            ),
            (
                "estimate",
                "estimator.state_dim",
                estimator.state_dim(),
                "controller.state_dim",
                controller.state_dim(),
            ),
            (
                "action",
                "controller.action_dim",
                controller.action_dim(),
                "plant.input_dim",
                plant.input_dim(),
            ),
        ];
        for (what, left, left_dim, right, right_dim) in checks {
            if left_dim != right_dim {
                return Err(RunnerError::Mismatch {
                    what,
                    left,
                    left_dim,
                    right,
                    right_dim,
                });
            }
        }
        let n_channels = channels.len();
        let twin_misfit = misfit(
            &channels,
            controller.optimizer_input_dim(),
            controller.action_dim(),
        );
        Ok(ClosedLoop {
            y: vec![0.0; plant.output_dim()],
            x_hat: vec![0.0; estimator.state_dim()],
            x_prev: vec![0.0; estimator.state_dim()],
            u_tick: vec![0.0; controller.action_dim()],
            u: vec![0.0; controller.action_dim()],
            u_prev: vec![0.0; controller.action_dim()],
            reference: vec![0.0; controller.reference_dim()],
            inputs: vec![0.0; controller.optimizer_input_dim()],
            metrics: vec![EntanglementMetrics::default(); n_channels],
            detections: Vec::with_capacity(n_channels),
            diagnoses: Vec::with_capacity(n_channels),
            pending: Vec::with_capacity(16),
            applied: Vec::with_capacity(16),
            alerts: Vec::with_capacity(8),
            messages: Vec::with_capacity(16),
            twin: TwinSlot::Serial(Box::new(Twin::new(channels, dt_s))),
            twin_misfit,
            twin_stop: None,
            feedback: None,
            plant,
            estimator,
            controller,
            dt_s,
            clock,
            step: 0,
        })
    }

    /// Sets the action the estimator is told was applied before the first cycle (zeros by
    /// default) — for plants that rest at a non-zero input, e.g. a reactor's coolant
    /// temperature. Only meaningful before the first [`step`](Self::step).
    ///
    /// # Errors
    /// [`RunnerError::Mismatch`] when `action` does not have the controller's action length.
    pub fn set_initial_action(&mut self, action: &[f64]) -> Result<(), RunnerError> {
        if action.len() != self.u_prev.len() {
            return Err(RunnerError::Mismatch {
                what: "initial action",
                left: "action",
                left_dim: action.len(),
                right: "controller action",
                right_dim: self.u_prev.len(),
            });
        }
        self.u_prev.copy_from_slice(action);
        Ok(())
    }

    /// Queues an adjustment, applied (or refused) at the start of the next cycle.
    pub fn queue_adjustment(&mut self, adjustment: Adjustment) {
        self.pending.push(adjustment);
    }

    /// Attaches a feedback stage and its policy: after each cycle the twin's signals go through
    /// `policy`, bounded by `feedback`, and the resulting adjustments are applied at the start
    /// of the next cycle. Call before [`go_parallel`](Self::go_parallel) to run it on the
    /// twin's thread.
    pub fn set_feedback(&mut self, feedback: Feedback, policy: Box<dyn AdaptationPolicy + Send>) {
        self.feedback = Some((feedback, policy));
    }

    /// The feedback stage (while it runs in the loop).
    pub fn feedback(&self) -> Option<&Feedback> {
        self.feedback.as_ref().map(|(f, _)| f)
    }

    /// The twin, while it runs in the loop (not in parallel mode).
    pub fn twin(&self) -> Option<&Twin> {
        match &self.twin {
            TwinSlot::Serial(t) => Some(t),
            _ => None,
        }
    }

    /// Replaces the twin (for instance one that learned its baseline in earlier runs). Its
    /// channels must read features the controller provides. A parallel twin is stopped first.
    pub fn set_twin(&mut self, twin: Twin) {
        self.metrics = vec![EntanglementMetrics::default(); twin.channels().len()];
        self.twin_misfit = misfit(twin.channels(), self.inputs.len(), self.u.len());
        self.twin = TwinSlot::Serial(Box::new(twin));
    }

    /// Takes the twin out of the loop (stopping its thread in parallel mode); the loop then runs
    /// unmonitored. `None` when there is none (or its thread panicked).
    pub fn take_twin(&mut self) -> Option<Twin> {
        match std::mem::replace(&mut self.twin, TwinSlot::Detached) {
            TwinSlot::Serial(t) => Some(*t),
            TwinSlot::Parallel(p) => p.stop(),
            TwinSlot::Detached => None,
        }
    }

    /// The twin, mutably (to learn or load a baseline), while it runs in the loop.
    pub fn twin_mut(&mut self) -> Option<&mut Twin> {
        match &mut self.twin {
            TwinSlot::Serial(t) => Some(t),
            _ => None,
        }
    }

    /// Stops the twin, in the loop or on its thread, as if it had died; the loop flies on
    /// unmonitored. Returns false when no twin was running.
    ///
    /// The controller keeps the parameters last applied (each within the feedback stage's
    /// bounds): the feedback stage stops with the twin, and adjustments not yet applied —
    /// queued by the feedback stage, waiting in the twin thread's return queue, or queued with
    /// [`queue_adjustment`](Self::queue_adjustment) — are discarded. In parallel mode the
    /// thread is not waited for and the cycles in its queue are not processed. The stop is
    /// recorded ([`twin_stop`](Self::twin_stop), reason [`TwinStopReason::Requested`]) at the
    /// plant's current time, the time of the next cycle.
    pub fn stop_twin(&mut self) -> bool {
        let running = match &mut self.twin {
            TwinSlot::Serial(_) => true,
            TwinSlot::Parallel(p) => {
                let alive = p.is_alive();
                p.kill();
                alive
            }
            TwinSlot::Detached => false,
        };
        self.twin = TwinSlot::Detached;
        self.feedback = None;
        if running {
            self.pending.clear();
            self.twin_stop.get_or_insert(TwinStop {
                time_s: self.plant.time_s(),
                reason: TwinStopReason::Requested,
            });
        }
        running
    }

    /// True while a twin runs: in the loop, or on a thread that is alive.
    pub fn twin_running(&self) -> bool {
        match &self.twin {
            TwinSlot::Serial(_) => true,
            TwinSlot::Parallel(p) => p.is_alive(),
            TwinSlot::Detached => false,
        }
    }

    /// When and why the twin first left the loop: [`stop_twin`](Self::stop_twin), or its
    /// thread dying (a panic, or it ended); `None` while it runs, and when it was taken out
    /// with [`take_twin`](Self::take_twin) or never attached.
    pub fn twin_stop(&self) -> Option<TwinStop> {
        self.twin_stop
    }

    /// Moves the twin (and the feedback stage, if any) to its own thread behind a queue of
    /// `capacity` cycles. From then on the loop never waits for the twin: a full queue drops
    /// the cycle and counts it, and if the thread stops the loop runs on unmonitored. Does
    /// nothing when the twin already runs on its thread, or when there is no twin.
    ///
    /// # Errors
    /// [`std::io::ErrorKind::InvalidInput`] when `capacity` exceeds
    /// [`MAX_QUEUE_CAPACITY`](crate::twin::MAX_QUEUE_CAPACITY) (nothing changes: the twin
    /// stays in the loop), or the operating system's error when the thread cannot be started
    /// (the twin is then lost and the loop runs unmonitored).
    pub fn go_parallel(&mut self, capacity: usize) -> std::io::Result<()> {
        // a twin already on its thread stays there (replacing it would drop, and so kill, it)
        if !matches!(self.twin, TwinSlot::Serial(_)) {
            return Ok(());
        }
        crate::twin::check_capacity(capacity)?;
        let TwinSlot::Serial(twin) = std::mem::replace(&mut self.twin, TwinSlot::Detached) else {
            return Ok(());
        };
        let dt = self.dt_s;
        let feedback: Option<FeedbackFn> = self.feedback.take().map(|(mut fb, mut policy)| {
            let mut prev: Option<(Vec<f64>, Vec<f64>)> = None;
            let mut adjustments = Vec::with_capacity(16);
            let f: FeedbackFn = Box::new(move |report, estimate, action, out| {
                if let Some((x0, u0)) = &prev {
                    policy.observe_transition(x0, u0, estimate);
                }
                for d in &report.diagnoses {
                    policy.observe_cause(d.time_s, d.cause);
                }
                match &mut prev {
                    Some((x0, u0)) if x0.len() == estimate.len() && u0.len() == action.len() => {
                        x0.copy_from_slice(estimate);
                        u0.copy_from_slice(action);
                    }
                    _ => prev = Some((estimate.to_vec(), action.to_vec())),
                }
                adjustments.clear();
                fb.update(
                    report.time_s,
                    dt,
                    &report.signals,
                    &mut *policy,
                    &mut adjustments,
                );
                out.extend(adjustments.iter().map(|a| TwinMessage::Adjustment(*a)));
                out.extend(fb.drain_alerts().map(TwinMessage::Alert));
            });
            f
        });
        self.twin = TwinSlot::Parallel(ParallelTwin::spawn(*twin, capacity, feedback)?);
        Ok(())
    }

    /// Cycles dropped because the twin's queue was full (parallel mode).
    pub fn dropped_samples(&self) -> u64 {
        match &self.twin {
            TwinSlot::Parallel(p) => p.dropped(),
            _ => 0,
        }
    }

    fn apply_pending(&mut self) -> u32 {
        let mut refused = 0;
        self.applied.clear();
        for adj in self.pending.drain(..) {
            let ok = match adj.parameter {
                Parameter::EstimatorNoiseScale => self.estimator.set_noise_scale(adj.value),
                Parameter::MeasurementNoiseScale => {
                    self.estimator.set_measurement_noise_scale(adj.value)
                }
                Parameter::SamplingTime => match quantised(&self.clock, adj.value) {
                    // the controller is told the period the loop will run
                    // a request that rounds to the period in force changes nothing
                    Some((every, _)) if every == self.clock.every => continue,
                    Some((every, ts)) => {
                        let q = Adjustment {
                            parameter: adj.parameter,
                            value: ts,
                        };
                        let ok = self.controller.apply(&q).is_ok();
                        if ok {
                            self.clock.every = every;
                            self.applied.push(q);
                        } else {
                            refused += 1;
                        }
                        continue;
                    }
                    // a single-rate loop cannot change its period
                    None => false,
                },
                _ => self.controller.apply(&adj).is_ok(),
            };
            if ok {
                self.applied.push(adj);
            } else {
                refused += 1;
            }
        }
        refused
    }

    /// Runs one control cycle toward `reference` (`controller.reference_dim()` values).
    ///
    /// # Errors
    /// [`RunnerError::Plant`] (e.g. divergence), [`RunnerError::Controller`] (a reference of
    /// the wrong length or with a non-finite value: refused before anything changes),
    /// [`RunnerError::Channel`] (a channel of the twin running in the loop reads a feature
    /// beyond the optimizer inputs or the action: refused before anything changes; on the
    /// twin's thread such a cycle is skipped and counted by the channel instead).
    pub fn step(&mut self, reference: &[f64]) -> Result<Cycle<'_>, RunnerError> {
        if reference.len() != self.reference.len() {
            return Err(ControllerError::from(InputError::DimensionMismatch {
                what: "reference",
                expected: self.reference.len(),
                got: reference.len(),
            })
            .into());
        }
        // refused before anything moves (the estimator, the twin's queue, pending adjustments)
        if let Some(index) = reference.iter().position(|v| !v.is_finite()) {
            return Err(ControllerError::from(InputError::NonFinite {
                what: "reference",
                index,
            })
            .into());
        }
        if let (TwinSlot::Serial(_), Some(e)) = (&self.twin, &self.twin_misfit) {
            return Err(e.clone().into());
        }
        self.reference.copy_from_slice(reference);
        self.detections.clear();
        self.diagnoses.clear();
        self.alerts.clear();
        if let TwinSlot::Parallel(p) = &mut self.twin {
            self.messages.clear();
            p.poll(&mut self.messages);
            let mut stopped = false;
            for m in self.messages.drain(..) {
                match m {
                    TwinMessage::Detection(d) => self.detections.push(d),
                    TwinMessage::Diagnosis(d) => self.diagnoses.push(d),
                    TwinMessage::Adjustment(a) => self.pending.push(a),
                    TwinMessage::Alert(a) => self.alerts.push(a),
                    TwinMessage::Stopped { reason } => {
                        stopped = true;
                        let time_s = self.plant.time_s();
                        self.alerts.push(Alert::twin_stopped(time_s));
                        self.twin_stop.get_or_insert(TwinStop {
                            time_s,
                            reason: if reason == "panicked" {
                                TwinStopReason::Panicked
                            } else {
                                TwinStopReason::Stopped
                            },
                        });
                    }
                }
            }
            if stopped {
                // the loop flies on the parameters it has; the feedback stage died with the
                // thread (a poll that sees the thread dead reports its stop)
                self.twin = TwinSlot::Detached;
            }
        }
        let ta = Instant::now();
        let had_pending = !self.pending.is_empty();
        let refused = self.apply_pending();
        let adjust_ns = if had_pending { nanos(ta.elapsed()) } else { 0 };
        let time_s = self.plant.time_s();
        self.plant.measure(&mut self.y)?;
        let estimator_error = self
            .estimator
            .update(
                &self.y,
                &self.u_prev,
                self.clock.since_measurement_s,
                &mut self.x_hat,
            )
            .err();

        let t0 = Instant::now();
        let report = self
            .controller
            .compute(&self.x_hat, &self.reference, &mut self.u)?;
        let t1 = Instant::now();
        self.controller.optimizer_inputs(&mut self.inputs);
        let t2 = Instant::now();
        let mut dropped = false;
        let mut t_fb = None;
        let tick = self.clock.since_tick >= self.clock.nominal;
        // the feedback stage's step: the time since the last tick (the nominal period, or up
        // to one control period more)
        let c = &self.clock;
        let tick_dt_s = match c.last_tick_s {
            Some(_) if c.since_last_tick != c.nominal => f64::from(c.since_last_tick) * c.base_s,
            _ => self.dt_s,
        };
        match (tick, &mut self.twin) {
            (true, TwinSlot::Serial(twin)) => {
                let report = twin.push(time_s, &self.inputs, &self.u)?;
                self.metrics.copy_from_slice(&report.metrics);
                self.detections.extend_from_slice(&report.detections);
                self.diagnoses.extend_from_slice(&report.diagnoses);
                if let Some((fb, policy)) = &mut self.feedback {
                    t_fb = Some(Instant::now());
                    if self.clock.last_tick_s.is_some() {
                        policy.observe_transition(&self.x_prev, &self.u_tick, &self.x_hat);
                    }
                    for d in &report.diagnoses {
                        policy.observe_cause(d.time_s, d.cause);
                    }
                    fb.update(
                        time_s,
                        tick_dt_s,
                        &report.signals,
                        &mut **policy,
                        &mut self.pending,
                    );
                    self.alerts.extend(fb.drain_alerts());
                }
            }
            (true, TwinSlot::Parallel(p)) => {
                dropped = p.push_with_estimate(time_s, &self.inputs, &self.u, &self.x_hat)
                    == PushOutcome::Dropped;
            }
            _ => {}
        }
        let t3 = Instant::now();
        // an empty interval: the clock's own cost, included once in each interval above
        let t4 = Instant::now();
        let (twin_ns, feedback_ns) = match t_fb {
            Some(tf) => (nanos(tf - t2), nanos(t3 - tf)),
            None => (nanos(t3 - t2), 0),
        };

        if tick {
            // keep the remainder: on average one tick per nominal period
            self.clock.since_tick -= self.clock.nominal;
            self.clock.last_tick_s = Some(time_s);
            self.clock.since_last_tick = 0;
            self.x_prev.copy_from_slice(&self.x_hat);
            self.u_tick.copy_from_slice(&self.u);
        }
        // one call over the whole period: the plant sub-steps with its own integrator, and a
        // loop at its nominal period steps exactly as a single-rate one
        self.plant.step(&self.u, self.clock.period_s())?;
        self.clock.since_tick = self.clock.since_tick.saturating_add(self.clock.every);
        self.clock.since_last_tick = self.clock.since_last_tick.saturating_add(self.clock.every);
        self.clock.since_measurement_s = self.clock.period_s();
        self.u_prev.copy_from_slice(&self.u);
        let step = self.step;
        self.step += 1;
        let parallel = matches!(self.twin, TwinSlot::Parallel(_));
        let unmonitored = matches!(self.twin, TwinSlot::Detached);
        Ok(Cycle {
            step,
            time_s,
            measurement: &self.y,
            estimate: &self.x_hat,
            reference: &self.reference,
            action: &self.u,
            report,
            optimizer_inputs: &self.inputs,
            twin: if parallel || unmonitored {
                &[]
            } else {
                &self.metrics
            },
            detections: &self.detections,
            diagnoses: &self.diagnoses,
            applied: &self.applied,
            alerts: &self.alerts,
            unmonitored,
            dropped,
            period_s: self.clock.period_s(),
            twin_tick: tick,
            estimator_error,
            refused_adjustments: refused,
            controller_ns: nanos(t1 - t0),
            twin_ns,
            feedback_ns,
            timer_ns: nanos(t4 - t3),
            adjust_ns,
        })
    }

    /// Runs up to `cycles` cycles. Before each, at the plant's time `t` (the time the cycle's
    /// measurement is taken), `hook(t, plant, estimator, controller)` may change any part of
    /// the loop — inject a fault, a disturbance, a sensor failure, a parameter change — and
    /// then `reference(t, out)` writes the reference; after each, `observer` sees the cycle
    /// and may stop the run. Pass [`no_hook`] for none; several observers go in a tuple or an
    /// array (see [`Observer`]).
    ///
    /// # Errors
    /// As [`step`](Self::step); cycles completed before the error were observed.
    pub fn run(
        &mut self,
        cycles: u64,
        mut reference: impl FnMut(f64, &mut [f64]),
        mut hook: impl FnMut(f64, &mut P, &mut E, &mut C),
        observer: &mut dyn Observer,
    ) -> Result<StopReason, RunnerError> {
        let mut r = vec![0.0; self.reference.len()];
        for _ in 0..cycles {
            let t = self.plant.time_s();
            hook(
                t,
                &mut self.plant,
                &mut self.estimator,
                &mut self.controller,
            );
            reference(t, &mut r);
            let cycle = self.step(&r)?;
            if !observer.observe(&cycle) {
                return Ok(StopReason::Observer);
            }
        }
        Ok(StopReason::Completed)
    }

    /// Nominal control period (the twin's tick), seconds.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The control period in force, seconds: [`dt_s`](Self::dt_s) unless a
    /// [`Parameter::SamplingTime`] adjustment changed it (see
    /// [`with_base_step`](Self::with_base_step)).
    pub fn control_period_s(&self) -> f64 {
        self.clock.period_s()
    }

    /// The base step of the control grid, seconds ([`dt_s`](Self::dt_s) for a single-rate
    /// loop).
    pub fn base_step_s(&self) -> f64 {
        self.clock.base_s
    }

    /// Cycles run so far.
    pub fn cycles(&self) -> u64 {
        self.step
    }

    /// The plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The plant, mutably (to inject faults between cycles).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// The estimator.
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// The estimator, mutably.
    pub fn estimator_mut(&mut self) -> &mut E {
        &mut self.estimator
    }

    /// The controller.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// The controller, mutably.
    pub fn controller_mut(&mut self) -> &mut C {
        &mut self.controller
    }

    /// The twin's channels (empty in parallel mode).
    pub fn channels(&self) -> &[TwinChannel] {
        self.twin().map_or(&[], Twin::channels)
    }
}

/// A requested control period as whole base steps of `c` within `1..=nominal`, and that
/// period in seconds; `None` for a single-rate loop or a period that is not finite.
fn quantised(c: &Multirate, ts: f64) -> Option<(u32, f64)> {
    if c.nominal == 1 || !ts.is_finite() {
        return None;
    }
    let every = (ts / c.base_s).round().clamp(1.0, f64::from(c.nominal)) as u32;
    Some((every, f64::from(every) * c.base_s))
}

/// A duration in whole nanoseconds (saturating: a run would need 584 years to overflow).
fn nanos(d: std::time::Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// The first feature a channel reads beyond the controller's optimizer inputs (`S`) or action
/// (`A`), as the channel itself would report it.
fn misfit(channels: &[TwinChannel], n_inputs: usize, n_action: usize) -> Option<ChannelError> {
    channels.iter().find_map(|ch| {
        let spec = ch.spec();
        [
            ("S", &spec.s_features, n_inputs),
            ("A", &spec.a_features, n_action),
        ]
        .into_iter()
        .find_map(|(side, features, len)| {
            features
                .iter()
                .find(|&&i| i >= len)
                .map(|&index| ChannelError::FeatureIndex {
                    channel: spec.name.clone(),
                    side,
                    index,
                    len,
                })
        })
    })
}

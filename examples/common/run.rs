//! The run mode shared by the reference plants (included with `#[path]`, like `cli.rs`): the
//! command line, its checks, the closed loop with the scenario's faults and the injected ones,
//! the fleet the twin is fitted on, and the three output files with the printed summary. Each
//! plant implements [`RunPlant`]: how to build its loop, its scenarios, its log row, its
//! policies.

use std::error::Error;
use std::path::{Path, PathBuf};

use clap::{CommandFactory, FromArgMatches, Parser, ValueEnum};
use infotwin::adapt::{
    AdaptWhen, AdaptationPolicy, Equation, Feedback, FeedbackSettings, PaperPolicy, PaperSettings,
};
use infotwin::adapt::{Regressor, ReidentSettings, ReidentificationPolicy};
use infotwin::estimate::KalmanFilter;
use infotwin::fit::{load_or_fit, FitData, FitOrigin, FitSpec, FittedTwin, Labels, Recording};
use infotwin::mpc::LinearMpc;
use infotwin::report::{health_warnings, Marker, Percentiles, RunRecorder, RunSummary};
use infotwin::report::{ReportError, TrackingStats};
use infotwin::runner::faults::NanMeasurements;
use infotwin::runner::{ClosedLoop, Cycle, RunnerError};
use infotwin::traits::{Controller, Parameter, ParameterSpec, Plant, PlantError, StateEstimator};
use infotwin::twin::{ChannelSpec, Twin};
use rayon::prelude::*;

/// Command line of a reference plant (names, units and defaults set by [`RunPlant::command`]).
#[derive(Parser, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// `validate`: the Monte-Carlo validation study (see `validate --help`).
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Scenario (see --list-scenarios).
    #[arg(long, value_name = "S", default_value = "nominal")]
    pub scenario: String,
    /// Seed of the disturbances and the noise.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Simulated time.
    #[arg(long, value_name = "LENGTH", default_value_t = 60.0)]
    pub duration: f64,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print nothing.
    #[arg(long)]
    pub quiet: bool,
    /// Print the scenario names, one per line, and exit (alone: no other flag).
    #[arg(long, exclusive = true)]
    pub list_scenarios: bool,
    /// What the twin does.
    #[arg(long, value_enum, default_value_t = TwinMode::Adapt)]
    pub twin: TwinMode,
    /// Adaptation policy (see --list-policies) [default: paper]; needs --twin adapt.
    #[arg(long, value_name = "NAME")]
    pub policy: Option<String>,
    /// Print the policy names, one per line, and exit (alone: no other flag).
    #[arg(long, exclusive = true)]
    pub list_policies: bool,
    /// Run the twin on its own thread behind a bounded queue; needs a twin (--twin metrics,
    /// monitor or adapt).
    #[arg(long)]
    pub parallel: bool,
    /// The fitted twin.
    #[arg(long, value_name = "FILE")]
    pub baseline: Option<PathBuf>,
    /// Fit the twin again even if the file matches; needs a twin.
    #[arg(long)]
    pub rebuild_baseline: bool,
    /// Make this share of the MPC's solves fail on purpose (fallback applied), 0..1.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    pub inject_solver_failures: f64,
    /// Replace this share of the measurements by NaN (the filter rejects them), 0..1.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    pub inject_nan_measurements: f64,
    /// Take the twin out of the loop at this time.
    #[arg(long, value_name = "SECONDS")]
    pub stop_twin_at: Option<f64>,
    /// Offset-free MPC: the disturbance observer on from the start (the classical adaptive
    /// remedy). With --twin adapt the twin's policy adapts on top of it (e.g. --policy
    /// cause-routed, the study's cause-routed-observer); not with --policy gated-offset-free.
    #[arg(long)]
    pub offset_free: bool,
}

/// Subcommands.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Command {
    /// The validation study.
    Validate(crate::cli::ValidateArgs),
}

/// What the twin does during a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TwinMode {
    /// No twin.
    Off,
    /// The twin's channels compute and log ψ, Λψ, μψ; no detection.
    Metrics,
    /// Metrics, detection and diagnosis.
    Monitor,
    /// Monitor, and adapt the MPC and the Kalman filter through the policy.
    Adapt,
}

impl TwinMode {
    /// The flag's value.
    pub fn name(self) -> &'static str {
        match self {
            TwinMode::Off => "off",
            TwinMode::Metrics => "metrics",
            TwinMode::Monitor => "monitor",
            TwinMode::Adapt => "adapt",
        }
    }
}

/// The twin-gated offset-free policy: not a parameter law, the controller's disturbance
/// observer switched on at the twin's first alarm.
pub const GATED: &str = "gated-offset-free";
/// The paper's laws on any alarm.
pub const PAPER_ANY_ALARM: &str = "paper-any-alarm";
/// The cause-routed policy.
pub const CAUSE_ROUTED: &str = "cause-routed";
/// The adaptation policy without `--policy`.
pub const DEFAULT_POLICY: &str = "paper";
/// Seeds of the injected faults are the run's seed XOR these, so that they draw apart from
/// the plant's own noise.
const NAN_SEED: u64 = 0x6e61_6e00;
/// See [`NAN_SEED`].
const SOLVER_SEED: u64 = 0x736f_6c76;

/// Per-example help texts of the command line.
pub struct Help {
    /// The command's name (`uav`).
    pub name: &'static str,
    /// One line about it.
    pub about: &'static str,
    /// `--seed`.
    pub seed: &'static str,
    /// `--duration`: help, value name, default.
    pub duration: (&'static str, &'static str, &'static str),
    /// `--out`.
    pub out: &'static str,
    /// `--twin`.
    pub twin: &'static str,
    /// `--baseline`.
    pub baseline: &'static str,
    /// `--stop-twin-at`.
    pub stop_twin_at: &'static str,
    /// `validate`.
    pub validate: &'static str,
}

/// A reference plant as the run mode sees it.
pub trait RunPlant: Sized {
    /// The plant inside the NaN injector.
    type Plant: Plant;
    /// Its controller.
    type Controller: Controller;
    /// Its scenarios.
    type Scenario: Copy + Send + Sync + 'static;
    /// What the log keeps of the plant before each cycle.
    type Snap;
    /// The time series of a run.
    type Log;

    /// Help texts.
    const HELP: Help;
    /// Seconds per unit of `--duration`.
    const UNIT_S: f64;
    /// `--duration`'s unit as printed (`s`, `min`).
    const UNIT: &'static str;
    /// Nominal control period, s.
    const DT_S: f64;
    /// The grid a shorter control period lies on (eq. 11), s: `DT_S` is a whole number of
    /// these.
    const BASE_S: f64;
    /// Optimizer inputs, actions and innovations per cycle.
    const SIZES: (usize, usize, usize);
    /// Disturbance-observer gain of the classical adaptive baseline.
    const DOB_GAIN: f64;
    /// Cycles between the feedback stage's updates.
    const FEEDBACK_EVERY: u32;
    /// Progress every this many seconds on stderr (`None`: no progress).
    const PROGRESS_S: Option<f64>;
    /// Seeds of the held-out runs the thresholds are verified on (after [`FIT_SEEDS`]).
    const VERIFICATION_SEEDS: std::ops::RangeInclusive<u64>;
    /// Length of each fleet run, in the unit of `--duration`.
    const FLEET_LENGTH: f64;
    /// The nominal scenario (the fleet's).
    const NOMINAL: Self::Scenario;

    /// Every scenario.
    fn scenarios() -> &'static [Self::Scenario];
    /// A scenario's name.
    fn scenario_name(s: Self::Scenario) -> &'static str;
    /// A scenario's one-line description.
    fn scenario_description(s: Self::Scenario) -> &'static str;
    /// When its fault starts, s.
    fn fault_time_s(s: Self::Scenario) -> Option<f64>;
    /// What the re-identification policy re-identifies, for `--list-policies`' neighbours.
    const REIDENT: &'static str;
    /// The event-triggered re-identification policy.
    fn reident() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>>;
    /// The cause-routed policy (with the plant's regressor, if it re-identifies on a model
    /// mismatch).
    fn cause_routed() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>>;
    /// Largest rate of the Kalman filter's process-noise scale, per second.
    const NOISE_RATE_PER_S: f64;
    /// The twin's channels: name, the optimizer input `S` watches, the action `A`.
    const CHANNELS: &'static [(&'static str, usize, usize)];
    /// What one fleet run is called in the fit's data tag (`flights`, `runs`).
    const RUN_WORD: &'static str;
    /// The summary's controller, before the twin (`linear MPC …, Kalman filter`).
    fn controller() -> String;
    /// The twin's lag and window, cycles.
    const TWIN: (usize, usize);
    /// The tracking error's unit (`m`) and printed decimals.
    const ERROR_UNIT: (&'static str, usize);
    /// The summary's `tracking_units`.
    const TRACKING_UNITS: &'static str;
    /// Decimals of a detection's printed time (in the unit of `--duration`).
    const TIME_DECIMALS: usize;

    /// The plant (seeded), the Kalman filter, the controller (with a disturbance observer of
    /// `dob_gain`) and the initial action, if not zero.
    #[allow(clippy::type_complexity)]
    fn build(
        scenario: Self::Scenario,
        seed: u64,
        dob_gain: f64,
    ) -> Result<
        (
            Self::Plant,
            KalmanFilter,
            Self::Controller,
            Option<Vec<f64>>,
        ),
        Box<dyn Error>,
    >;
    /// The scenario's fault and disturbance at time `t_s`, scaled by `severity`.
    fn apply(scenario: Self::Scenario, t_s: f64, severity: f64, plant: &mut Self::Plant);
    /// Writes the reference at `t_s`; returns the snapshot the log keeps of this cycle's start.
    fn reference(
        scenario: Self::Scenario,
        t_s: f64,
        plant: &Self::Plant,
        ctrl: &Self::Controller,
        r: &mut Vec<f64>,
    ) -> Self::Snap;
    /// An empty time series for these twin channels.
    fn new_log(channels: &[String]) -> Result<Self::Log, Box<dyn Error>>;
    /// Logs one cycle; returns the tracking error.
    fn log(
        log: &mut Self::Log,
        t_s: f64,
        snap: Self::Snap,
        cycle: &Cycle<'_>,
        channels: usize,
    ) -> Result<f64, Box<dyn Error>>;
    /// Writes timeseries.csv and metrics.svg into `out`.
    fn write(
        out: &Path,
        log: &Self::Log,
        channels: &[String],
        fault_time_s: Option<f64>,
        markers: &[Marker],
    ) -> Result<(), ReportError>;
    /// The controller's MPC.
    fn mpc(ctrl: &Self::Controller) -> &LinearMpc;
    /// The controller's MPC, to inject solver failures.
    fn mpc_mut(ctrl: &mut Self::Controller) -> &mut LinearMpc;
    /// Switch the controller's disturbance observer to `gain`.
    fn set_disturbance_observer(ctrl: &mut Self::Controller, gain: f64);
}

/// A plant's balance linear in the MPC's adaptable model parameter (its
/// [`Parameter::DragCoefficient`] slot): the equations `y = θ·φ` one cycle's transition
/// `x → x_next` under `u` gives (none when the slices are too short).
pub trait Balance {
    /// Passes the transition's equations to `sink`.
    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation));
}

/// A [`Balance`] as the re-identification policy's [`Regressor`] of the drag slot.
pub struct DragSlot<B>(pub B);

impl<B: Balance> Regressor for DragSlot<B> {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }

    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        self.0.equations(x, u, x_next, sink);
    }
}

/// The event-triggered re-identification policy of the MPC's drag slot on `balance`
/// ([`RunPlant::reident`]).
pub fn reident<B: Balance + Send + 'static>(
    balance: B,
    settings: ReidentSettings,
) -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
    Ok(Box::new(ReidentificationPolicy::new(
        DragSlot(balance),
        settings,
    )?))
}

/// The forwarding part of a [`RunPlant`] impl, for a plant whose `Scenario` has `all`,
/// `name`, `description` and `fault_time_s`, whose controller has `mpc`, `mpc_mut` and
/// `set_disturbance_observer`.
macro_rules! forward {
    () => {
        fn scenarios() -> &'static [Self::Scenario] {
            Self::Scenario::all()
        }
        fn scenario_name(s: Self::Scenario) -> &'static str {
            s.name()
        }
        fn scenario_description(s: Self::Scenario) -> &'static str {
            s.description()
        }
        fn fault_time_s(s: Self::Scenario) -> Option<f64> {
            s.fault_time_s()
        }
        fn mpc(ctrl: &Self::Controller) -> &infotwin::mpc::LinearMpc {
            ctrl.mpc()
        }
        fn mpc_mut(ctrl: &mut Self::Controller) -> &mut infotwin::mpc::LinearMpc {
            ctrl.mpc_mut()
        }
        fn set_disturbance_observer(ctrl: &mut Self::Controller, gain: f64) {
            ctrl.set_disturbance_observer(gain);
        }
    };
}
pub(crate) use forward;

/// How to run: what to run, the twin, what to inject and how to adapt.
pub struct Setup<X: RunPlant> {
    /// What to run.
    pub trial: Trial<X::Scenario>,
    /// The twin to run (it comes back in [`Run::twin`]).
    pub twin: Option<Twin>,
    /// The twin on its own thread.
    pub parallel: bool,
    /// Faults injected into the loop's own parts.
    pub faults: Faults,
    /// How to adapt (nothing by default).
    pub adapt: Adaptation,
    /// Progress on stderr.
    pub progress: bool,
    /// Record every optimizer input, the action and the whitened innovation.
    pub record: bool,
}

impl<X: RunPlant> Setup<X> {
    /// A run without twin, progress, adaptation or injected faults.
    pub fn bare(scenario: X::Scenario, seed: u64, duration: f64) -> Self {
        Setup {
            trial: Trial {
                scenario,
                seed,
                duration,
                severity: 1.0,
            },
            twin: None,
            parallel: false,
            faults: Faults::default(),
            adapt: Adaptation::default(),
            progress: false,
            record: false,
        }
    }
}

/// What to run: one scenario at one seed and severity for a duration.
#[derive(Clone, Copy, Debug)]
pub struct Trial<S> {
    /// The scenario.
    pub scenario: S,
    /// Its seed.
    pub seed: u64,
    /// Length, in the unit of `--duration`.
    pub duration: f64,
    /// Scale of the scenario's fault (1 = as described).
    pub severity: f64,
}

/// How the loop adapts: a twin-driven policy, a disturbance observer, or both off.
#[derive(Clone, Debug, Default)]
pub struct Adaptation {
    /// Adapt with this policy.
    pub policy: Option<String>,
    /// Disturbance-observer gain (0: off; the classical adaptive baseline).
    pub dob_gain: f64,
    /// Switch the disturbance observer on (at [`RunPlant::DOB_GAIN`]) at the twin's first
    /// alarm: the twin-gated offset-free policy.
    pub dob_on_alarm: bool,
    /// The paper policies' `γ` (eq. 10), when not [`PaperSettings`]' default.
    pub paper_gamma: Option<f64>,
}

/// Faults injected into the loop's own parts (not the plant's).
#[derive(Clone, Copy, Debug, Default)]
pub struct Faults {
    /// Share of MPC solves that fail on purpose.
    pub solver_failures: f64,
    /// Share of measurements replaced by NaN.
    pub nan_measurements: f64,
    /// Time at which the twin is taken out of the loop, s.
    pub stop_twin_at_s: Option<f64>,
}

impl Faults {
    /// Solves failing and measurements lost at these shares; the twin stays in the loop.
    pub fn at_rates(solver_failures: f64, nan_measurements: f64) -> Self {
        Faults {
            solver_failures,
            nan_measurements,
            stop_twin_at_s: None,
        }
    }

    /// These faults, and the twin taken out of the loop at `t_s`.
    #[allow(dead_code)] // the uav's and the cstr's tests use it
    pub fn stopping_twin_at(self, t_s: f64) -> Self {
        Faults {
            stop_twin_at_s: Some(t_s),
            ..self
        }
    }
}

/// What a run leaves behind.
pub struct Run<X: RunPlant> {
    /// The time series.
    pub log: X::Log,
    /// The twin's channel names.
    pub channels: Vec<String>,
    /// Detections, adaptations, alerts, timings.
    pub rec: RunRecorder,
    /// When the plant diverged, s.
    pub diverged_at_s: Option<f64>,
    /// The MPC's failed solves.
    pub solver_failures: u64,
    /// Samples the twin's queue dropped.
    pub dropped: u64,
    /// Why the twin stopped (`requested`, `panicked`, `stopped`).
    pub twin_stop_reason: Option<String>,
    /// The twin, back from the run.
    #[allow(dead_code)] // the uav's tests read it
    pub twin: Option<Twin>,
    /// Degenerate-channel warnings from the final window.
    pub warnings: Vec<String>,
    /// `(t, tracking error)` per cycle.
    pub errors: Vec<(f64, f64)>,
    /// With `record`: optimizer inputs, actions, whitened innovations, cycle after cycle.
    pub recorded: [Vec<f64>; 3],
}

impl<X: RunPlant> Run<X> {
    /// The recording of this run (it must have been run with `record`).
    pub fn recording(&self, labels: Labels) -> Result<Recording, String> {
        let (ni, na, nw) = X::SIZES;
        let mut r = Recording::new(X::DT_S, ni, na, nw, labels).map_err(|e| e.to_string())?;
        r.inputs = self.recorded[0].clone();
        r.actions = self.recorded[1].clone();
        r.innovations = self.recorded[2].clone();
        r.error = self.errors.iter().map(|e| e.1).collect();
        r.validate().map_err(|e| e.to_string())?;
        Ok(r)
    }

    /// Tracking statistics, the fault at `fault_time_s`.
    pub fn stats(&self, fault_time_s: Option<f64>) -> TrackingStats {
        TrackingStats::from_pairs(self.errors.iter().copied(), fault_time_s)
    }
}

/// Runs a scenario in the library's closed-loop runner: each cycle, the twin stopped when
/// asked, the scenario's fault applied, the reference set, one step, the cycle recorded.
pub fn fly<X: RunPlant>(mut setup: Setup<X>) -> Result<Run<X>, Box<dyn Error>> {
    let Trial {
        scenario,
        seed,
        duration,
        severity,
    } = setup.trial;
    let (plant, estimator, ctrl, initial) = X::build(scenario, seed, setup.adapt.dob_gain)?;
    let plant = NanMeasurements::new(plant, setup.faults.nan_measurements, seed ^ NAN_SEED)?;
    let mut lp =
        ClosedLoop::with_base_step(plant, estimator, ctrl, Vec::new(), X::DT_S, X::BASE_S)?;
    if let Some(a) = initial {
        lp.set_initial_action(&a)?;
    }
    // the twin is moved in for the run and handed back at the end
    let twin = setup.twin.take();
    let channels: Vec<String> = twin
        .as_ref()
        .map(|t| t.channels().iter().map(|c| c.name().to_string()).collect())
        .unwrap_or_default();
    if let Some(t) = twin {
        lp.set_twin(t);
    }
    // parameter values as the controller and estimator start, for the adaptation log
    let mut values: Vec<(Parameter, f64)> = lp
        .controller()
        .parameters()
        .iter()
        .map(|p| (p.parameter, p.nominal))
        .collect();
    values.push((Parameter::EstimatorNoiseScale, 1.0));
    values.push((Parameter::MeasurementNoiseScale, 1.0));
    if let Some(name) = &setup.adapt.policy {
        let fb = feedback::<X>(lp.controller())?;
        lp.set_feedback(fb, tuned_policy::<X>(name, setup.adapt.paper_gamma)?);
    }
    if setup.parallel {
        lp.go_parallel(256)?;
    }
    X::mpc_mut(lp.controller_mut())
        .inject_solve_failures(setup.faults.solver_failures, seed ^ SOLVER_SEED)?;
    // one adaptation entry per continuous ramp of a parameter (the feedback stage steps once
    // every FEEDBACK_EVERY cycles)
    let ramp_gap_s = (f64::from(X::FEEDBACK_EVERY) + 1.5) * X::DT_S;
    let mut rec = RunRecorder::new(channels.clone(), values, ramp_gap_s);
    let mut log = X::new_log(&channels)?;
    let duration_s = duration * X::UNIT_S;
    let n = (duration_s / X::DT_S).round() as usize;
    // time on the control grid: whole nominal periods plus base steps (at the nominal period
    // exactly `k·DT_S`, as for a fixed period)
    let per_period = (X::DT_S / X::BASE_S).round() as u64;
    let grid_end = n as u64 * per_period;
    let mut grid = 0u64;
    let mut errors = Vec::with_capacity(n);
    let mut recorded: [Vec<f64>; 3] = Default::default();
    let nw = X::SIZES.2;
    let mut whiten =
        infotwin::classical::InnovationCusum::new(nw, 0.5, f64::INFINITY, 0.5, f64::INFINITY)?;
    let mut diverged_at_s = None;
    let mut r = Vec::new();
    let mut next_report = 0.0;
    let mut engage_dob = false;
    let progress = setup.progress.then_some(X::PROGRESS_S).flatten();
    while grid < grid_end {
        let t = (grid / per_period) as f64 * X::DT_S + (grid % per_period) as f64 * X::BASE_S;
        // in the loop or on its thread, the twin stops as if it died; the loop runs on
        if setup.faults.stop_twin_at_s.is_some_and(|at| t >= at) && lp.stop_twin() {
            rec.twin_stopped(t);
        }
        X::apply(scenario, t, severity, lp.plant_mut().inner_mut());
        let snap = X::reference(scenario, t, lp.plant().inner(), lp.controller(), &mut r);
        if engage_dob {
            X::set_disturbance_observer(lp.controller_mut(), X::DOB_GAIN);
        }
        let cycle = match lp.step(&r) {
            Ok(c) => c,
            Err(RunnerError::Plant(PlantError::Diverged { time_s })) => {
                diverged_at_s = Some(time_s);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        rec.record(&cycle);
        // the next cycle starts one control period later (eq. 11 may have shortened it)
        grid += ((cycle.period_s / X::BASE_S).round() as u64).max(1);
        // the twin-gated policy: the observer runs from the cycle after the first alarm
        engage_dob = setup.adapt.dob_on_alarm && !rec.detections().is_empty();
        let measured = cycle.estimator_error.is_none();
        errors.push((t, X::log(&mut log, t, snap, &cycle, channels.len())?));
        if setup.record {
            recorded[0].extend_from_slice(cycle.optimizer_inputs);
            recorded[1].extend_from_slice(cycle.action);
            let kf = lp.estimator();
            // the bank's thresholds are infinite: it only whitens (and counts rejections)
            let before = whiten.rejected();
            let _ = whiten.update(kf.innovation(), kf.innovation_covariance());
            if measured && whiten.rejected() == before {
                recorded[2].extend_from_slice(whiten.whitened());
            } else {
                recorded[2].extend(std::iter::repeat_n(f64::NAN, nw));
            }
        }
        if let Some(every) = progress {
            if t >= next_report {
                eprint!("\r  t = {t:5.1} s / {duration_s} s");
                next_report += every;
            }
        }
    }
    if progress.is_some() {
        eprintln!("\r  t = {duration_s:5.1} s / {duration_s} s");
    }
    let twin_stop_reason = lp.twin_stop().map(|s| s.reason.name().to_string());
    let twin = lp.take_twin();
    let warnings = twin
        .as_ref()
        .map(|t| health_warnings(t, 200, seed))
        .unwrap_or_default();
    Ok(Run {
        log,
        channels,
        rec,
        diverged_at_s,
        solver_failures: X::mpc(lp.controller()).solver_failures(),
        dropped: lp.dropped_samples(),
        twin_stop_reason,
        twin,
        warnings,
        errors,
        recorded,
    })
}

/// One recorded nominal run of the fleet (no twin in the loop).
pub fn record_nominal<X: RunPlant>(nominal: X::Scenario, seed: u64) -> Result<Recording, String> {
    let mut setup = Setup::<X>::bare(nominal, seed, X::FLEET_LENGTH);
    setup.record = true;
    let r = fly(setup).map_err(|e| format!("nominal run, seed {seed}: {e}"))?;
    r.recording(Labels::nominal(Some(seed)))
        .map_err(|e| format!("seed {seed}: {e}"))
}

/// The fitted twin at `path` if it matches this build's spec, else fitted on the nominal
/// fleet (recorded in parallel, each run from its own seed) and saved there; says which, and
/// why.
pub fn fitted<X: RunPlant>(
    path: &Path,
    refit: bool,
    progress: bool,
) -> Result<FittedTwin, Box<dyn Error>> {
    let nominal = X::NOMINAL;
    let [edges, learning, calibration, verification] = fit_seeds::<X>();
    let data = || -> Result<FitData, String> {
        if progress {
            println!(
                "fitting the twin on {} runs ({})",
                edges.clone().count()
                    + learning.clone().count()
                    + calibration.clone().count()
                    + verification.clone().count(),
                fit_spec::<X>().data_tag
            );
        }
        let all = |seeds: std::ops::RangeInclusive<u64>| -> Result<Vec<Recording>, String> {
            let seeds: Vec<u64> = seeds.collect();
            seeds
                .into_par_iter()
                .map(|s| record_nominal::<X>(nominal, s))
                .collect()
        };
        Ok(FitData {
            edges: all(edges.clone())?,
            learning: all(learning.clone())?,
            calibration: all(calibration.clone())?,
            verification: all(verification.clone())?,
        })
    };
    let (f, origin) = load_or_fit(path, &fit_spec::<X>(), refit, data)?;
    if progress {
        match &origin {
            FitOrigin::Loaded => println!("fitted twin: {} (reused)", path.display()),
            FitOrigin::Fitted(why) => println!("fitted twin saved to {} ({why})", path.display()),
        }
        let v = &f.verification;
        println!(
            "twin fitted on {} runs; thresholds verified on {} held-out runs ({:.2} h): factor {:.3}, {} merged false alarms ({} allowed at {} per hour; {} before the factor)",
            f.learning.runs,
            v.runs,
            v.hours,
            v.factor,
            v.alarms,
            v.allowed_alarms,
            f.far_per_hour,
            v.alarms_at_calibration
        );
    }
    Ok(f)
}

/// Bins per feature.
pub const BINS: u32 = 6;
/// Target false alarms per hour of operation, over all channels and statistics.
pub const FALSE_ALARMS_PER_HOUR: f64 = 1.0;
/// Add-α smoothing of the frozen distribution.
pub const SMOOTHING: f64 = 0.5;

/// Seeds of the fit's nominal runs: the edges', the baseline's and the calibration's (none
/// of them a scenario's reference seed or the study's), then the plant's verification seeds.
pub const FIT_SEEDS: [std::ops::RangeInclusive<u64>; 3] = [1000..=1000, 1001..=1010, 1011..=1020];

/// [`FIT_SEEDS`] and the plant's verification seeds.
fn fit_seeds<X: RunPlant>() -> [std::ops::RangeInclusive<u64>; 4] {
    let [e, l, c] = FIT_SEEDS;
    [e, l, c, X::VERIFICATION_SEEDS]
}

/// The plant's twin channels: one S and one A feature each, its lag and window, Miller–Madow.
pub fn channel_specs<X: RunPlant>() -> Vec<ChannelSpec> {
    X::CHANNELS
        .iter()
        .map(|&(name, s, a)| ChannelSpec {
            name: name.to_string(),
            s_features: vec![s],
            a_features: vec![a],
            lag: X::TWIN.0,
            window: X::TWIN.1,
            estimator: infotwin::metrics::EntropyEstimator::MillerMadow,
        })
        .collect()
}

/// What the library fits: the plant's channels, [`BINS`] quantile bins, one false alarm per
/// hour, verified on the held-out seeds.
pub fn fit_spec<X: RunPlant>() -> FitSpec {
    let mut spec = FitSpec::new(X::DT_S, channel_specs::<X>(), BINS);
    spec.far_per_hour = FALSE_ALARMS_PER_HOUR;
    spec.smoothing = SMOOTHING;
    let [e, l, c, v] = fit_seeds::<X>();
    spec.data_tag = format!(
        "{} nominal {} {} {}: edges seed {}, learning {}-{}, calibration {}-{}, verification {}-{}",
        X::HELP.name,
        X::FLEET_LENGTH,
        X::UNIT,
        X::RUN_WORD,
        e.start(),
        l.start(),
        l.end(),
        c.start(),
        c.end(),
        v.start(),
        v.end()
    );
    spec
}

/// The adaptation policies a plant offers.
pub fn policies<X: RunPlant>() -> [(&'static str, &'static str); 5] {
    [
        (
            "paper",
            "the paper's laws, eq. 8-12 (eq. 11 shortens the control period), and the cost-weight rebalancing, each on its own metric's threshold crossing",
        ),
        (
            PAPER_ANY_ALARM,
            "the same laws, every one on any alarm whatever the metric (for comparison)",
        ),
        (
            CAUSE_ROUTED,
            "the diagnosed cause picks the remedy: disturbance observer (and re-identification where the plant has a regressor, unless the observer already runs: --offset-free), measurement noise, robustness, input bounds, or an alert",
        ),
        ("reident", X::REIDENT),
        (
            GATED,
            "the twin times the classical remedy: offset-free MPC (disturbance observer) from the first alarm on",
        ),
    ]
}

/// The parameter policy named `name`.
pub fn policy<X: RunPlant>(name: &str) -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
    tuned_policy::<X>(name, None)
}

/// The parameter policy named `name`, the paper policies with eq. 10's `γ` at `paper_gamma`
/// when given (else [`PaperSettings`]' default).
pub fn tuned_policy<X: RunPlant>(
    name: &str,
    paper_gamma: Option<f64>,
) -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
    let paper = |when: AdaptWhen| -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
        let d = PaperSettings::default();
        Ok(Box::new(PaperPolicy::new(PaperSettings {
            when,
            gamma: paper_gamma.unwrap_or(d.gamma),
            ..d
        })?))
    };
    match name {
        "paper" => paper(PaperSettings::default().when),
        PAPER_ANY_ALARM => paper(AdaptWhen::AnyAlarm),
        CAUSE_ROUTED => X::cause_routed(),
        "reident" => X::reident(),
        GATED => {
            Err(format!("'{GATED}' switches the controller, it is not a parameter policy").into())
        }
        other => {
            let names: Vec<&str> = policies::<X>().iter().map(|p| p.0).collect();
            Err(format!("unknown policy '{other}'; one of: {}", names.join(", ")).into())
        }
    }
}

/// The envelopes the feedback stage enforces: the controller's adjustable parameters (the
/// MPC's, its sampling time (eq. 11) among them, and the disturbance observer's gain) and the
/// Kalman filter's process-noise scale (eq. 12) and measurement-noise scale. The stage updates
/// every [`RunPlant::FEEDBACK_EVERY`] twin ticks (nominal periods), and at once when an alarm
/// is raised or clears.
pub fn feedback<X: RunPlant>(ctrl: &dyn Controller) -> Result<Feedback, Box<dyn Error>> {
    let mut specs: Vec<ParameterSpec> = ctrl.parameters().to_vec();
    specs.push(ParameterSpec {
        parameter: Parameter::EstimatorNoiseScale,
        nominal: 1.0,
        min: 0.5,
        max: 4.0,
        max_rate_per_s: X::NOISE_RATE_PER_S,
    });
    specs.push(ParameterSpec {
        parameter: Parameter::MeasurementNoiseScale,
        nominal: 1.0,
        min: 1.0,
        max: 16.0,
        max_rate_per_s: 4.0 * X::NOISE_RATE_PER_S,
    });
    let settings = FeedbackSettings {
        update_every: X::FEEDBACK_EVERY,
        ..FeedbackSettings::default()
    };
    Ok(Feedback::new(&specs, settings)?)
}

/// The summary's `controller` line.
fn controller_line<X: RunPlant>(twin: TwinMode, policy: Option<&str>, parallel: bool) -> String {
    let names: Vec<&str> = X::CHANNELS.iter().map(|c| c.0).collect();
    format!(
        "{}; twin {} (channels {}, lag {} cycles, window {}{}{})",
        X::controller(),
        twin.name(),
        names.join(", "),
        X::TWIN.0,
        X::TWIN.1,
        policy.map_or(String::new(), |p| format!(", policy {p}")),
        if parallel { ", parallel" } else { "" }
    )
}

/// The command line with this plant's names, units and defaults.
pub fn command<X: RunPlant>() -> clap::Command {
    let h = X::HELP;
    Args::command()
        .name(h.name)
        .about(h.about)
        .mut_arg("seed", |a| a.help(h.seed))
        .mut_arg("duration", |a| {
            a.help(h.duration.0)
                .value_name(h.duration.1)
                .default_value(h.duration.2)
        })
        .mut_arg("out", |a| a.help(h.out))
        .mut_arg("twin", |a| a.help(h.twin))
        .mut_arg("baseline", |a| a.help(h.baseline))
        .mut_arg("stop_twin_at", |a| a.help(h.stop_twin_at))
        .mut_subcommand("validate", |s| s.about(h.validate))
}

/// Parses `argv` with this plant's command line.
#[cfg_attr(not(test), allow(dead_code))]
pub fn parse_from<X: RunPlant, I, T>(argv: I) -> Result<Args, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let m = command::<X>().try_get_matches_from(argv)?;
    Args::from_arg_matches(&m)
}

/// Refuses a flag that would do nothing, naming the flag it needs.
pub fn check_flags<X: RunPlant>(args: &Args) -> Result<(), String> {
    if let Some(p) = &args.policy {
        if args.twin != TwinMode::Adapt {
            return Err(format!(
                "--policy {p} needs --twin adapt (the twin is {}: nothing adapts)",
                args.twin.name()
            ));
        }
    }
    if args.offset_free && args.twin == TwinMode::Adapt && args.policy.as_deref() == Some(GATED) {
        return Err(format!(
            "--offset-free runs the disturbance observer from the start; --policy {GATED} switches it on at the first alarm: choose one"
        ));
    }
    if args.twin == TwinMode::Off {
        for (flag, given) in [
            ("--parallel", args.parallel),
            ("--stop-twin-at", args.stop_twin_at.is_some()),
            ("--baseline", args.baseline.is_some()),
            ("--rebuild-baseline", args.rebuild_baseline),
        ] {
            if given {
                return Err(format!(
                    "{flag} needs a twin: --twin metrics, monitor or adapt (it is off)"
                ));
            }
        }
    }
    if let Some(at) = args.stop_twin_at {
        if !(at.is_finite() && at >= 0.0) {
            return Err(format!(
                "--stop-twin-at must be a time of at least 0 s, got {at}"
            ));
        }
        if args.duration.is_finite() && at >= args.duration * X::UNIT_S {
            return Err(format!(
                "--stop-twin-at {at} s is not before the end of the run (--duration {} {}): the twin would never be stopped",
                args.duration,
                X::UNIT
            ));
        }
    }
    Ok(())
}

/// The scenario named `name`.
pub fn scenario<X: RunPlant>(name: &str) -> Option<X::Scenario> {
    X::scenarios()
        .iter()
        .copied()
        .find(|s| X::scenario_name(*s) == name)
}

/// Runs the command line: simulates, writes the three files, returns the summary.
pub fn run<X: RunPlant>(args: &Args) -> Result<RunSummary, Box<dyn Error>> {
    check_flags::<X>(args)?;
    let scenario = scenario::<X>(&args.scenario).ok_or_else(|| {
        let names: Vec<&str> = X::scenarios()
            .iter()
            .map(|s| X::scenario_name(*s))
            .collect();
        format!(
            "unknown scenario '{}'; one of: {}",
            args.scenario,
            names.join(", ")
        )
    })?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!(
            "--duration must be positive ({}), got {}",
            X::UNIT,
            args.duration
        )
        .into());
    }
    for (flag, p) in [
        ("--inject-solver-failures", args.inject_solver_failures),
        ("--inject-nan-measurements", args.inject_nan_measurements),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(format!("{flag} must be in [0, 1], got {p}").into());
        }
    }
    let name = X::HELP.name;
    let sc_name = X::scenario_name(scenario);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/{name}/{sc_name}-seed{}", args.seed)));
    std::fs::create_dir_all(&out)?;
    if !args.quiet {
        println!(
            "scenario {sc_name} ({}), seed {}, {} {}",
            X::scenario_description(scenario),
            args.seed,
            args.duration,
            X::UNIT
        );
        println!("writing to {}", out.display());
    }
    let policy = args.policy.as_deref().unwrap_or(DEFAULT_POLICY);
    let gated = args.twin == TwinMode::Adapt && policy == GATED;
    if args.twin == TwinMode::Adapt && !gated {
        self::policy::<X>(policy)?;
    }
    let twin = match args.twin {
        TwinMode::Off => None,
        _ => {
            let file = args
                .baseline
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("out/{name}/fitted_twin.json")));
            let f = fitted::<X>(&file, args.rebuild_baseline, !args.quiet)?;
            Some(if args.twin == TwinMode::Metrics {
                f.bare_twin()?
            } else {
                Twin::from_fitted(&f)?
            })
        }
    };
    let adapting = args.twin == TwinMode::Adapt;
    let mut setup = Setup::<X>::bare(scenario, args.seed, args.duration);
    setup.twin = twin;
    setup.parallel = args.parallel;
    setup.faults = Faults {
        stop_twin_at_s: args.stop_twin_at,
        ..Faults::at_rates(args.inject_solver_failures, args.inject_nan_measurements)
    };
    setup.adapt.policy = (adapting && !gated).then(|| policy.to_string());
    setup.adapt.dob_on_alarm = gated;
    setup.adapt.dob_gain = if args.offset_free { X::DOB_GAIN } else { 0.0 };
    setup.progress = !args.quiet;
    let r = fly::<X>(setup)?;
    let fault_time_s = X::fault_time_s(scenario);
    let stats = r.stats(fault_time_s);
    let summary = RunSummary {
        scenario: sc_name.to_string(),
        seed: args.seed,
        duration_s: args.duration * X::UNIT_S,
        fault_time_s,
        controller: controller_line::<X>(args.twin, adapting.then_some(policy), args.parallel)
            + if args.offset_free {
                "; offset-free (disturbance observer on)"
            } else {
                ""
            },
        rmse_tracking: stats.rmse,
        rmse_tracking_after_fault: stats.rmse_after_fault,
        max_tracking_error: stats.max,
        tracking_units: X::TRACKING_UNITS.to_string(),
        diverged: r.diverged_at_s.is_some(),
        diverged_at_s: r.diverged_at_s,
        solver_failures: r.solver_failures,
        rejected_measurements: r.rec.rejected_measurements(),
        twin_stopped_at_s: r.rec.twin_stopped_at_s(),
        twin_stop_reason: r.twin_stop_reason.clone(),
        mpc_solve_us: Percentiles::from_samples(r.rec.controller_us()),
        twin_update_us: Percentiles::from_samples(r.rec.twin_us()),
        feedback_update_us: Percentiles::from_samples(r.rec.feedback_us()),
        twin_overhead_ratio: r.rec.overhead_ratio(),
        twin_cost: r.rec.cost(),
        detections: r.rec.detections().to_vec(),
        adaptations: r.rec.adaptations().to_vec(),
        alerts: r.rec.alerts().to_vec(),
        dropped_twin_samples: r.dropped,
        warnings: r.warnings.clone(),
    };
    infotwin::report::write_json(out.join("summary.json"), &summary)?;
    let markers: Vec<Marker> = summary
        .detections
        .iter()
        .map(Marker::from)
        .chain(summary.adaptations.iter().map(Marker::from))
        .collect();
    X::write(&out, &r.log, &r.channels, fault_time_s, &markers)?;
    if !args.quiet {
        print_summary::<X>(&summary, args.twin);
    }
    Ok(summary)
}

/// Prints the result, the twin's first detection, its adaptations and warnings.
fn print_summary<X: RunPlant>(summary: &RunSummary, twin: TwinMode) {
    let (unit, d) = X::ERROR_UNIT;
    let after = summary
        .rmse_tracking_after_fault
        .map_or("-".to_string(), |v| format!("{v:.d$}"));
    println!(
        "rmse {:.d$} {unit}, after fault {after} {unit}, max {:.d$} {unit}{}",
        summary.rmse_tracking,
        summary.max_tracking_error,
        if summary.diverged { ", DIVERGED" } else { "" }
    );
    if twin == TwinMode::Off {
        return;
    }
    match summary.detections.first() {
        Some(d) => println!(
            "twin: {} detection(s); first at {:.*} {}: channel {}, {} {} (z = {:.1}), cause {}",
            summary.detections.len(),
            X::TIME_DECIMALS,
            d.time_s / X::UNIT_S,
            X::UNIT,
            d.channel,
            d.metric,
            d.direction,
            d.z,
            d.cause
        ),
        None => println!("twin: no detection"),
    }
    if twin == TwinMode::Adapt {
        println!(
            "twin: {} adaptation(s), {} alert(s)",
            summary.adaptations.len(),
            summary.alerts.len()
        );
    }
    for w in &summary.warnings {
        println!("twin warning: {w}");
    }
}

/// `main` of a reference plant: `validate`, the listings, or one run.
pub fn main<X: RunPlant>(
    validate: impl Fn(&crate::cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>>,
) {
    let m = command::<X>().get_matches();
    let args = Args::from_arg_matches(&m).unwrap_or_else(|e| e.exit());
    if let Some(Command::Validate(v)) = &args.command {
        if let Err(e) = validate(v) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
        return;
    }
    if args.list_scenarios {
        for s in X::scenarios() {
            println!("{}", X::scenario_name(*s));
        }
        return;
    }
    if args.list_policies {
        for (name, _) in policies::<X>() {
            println!("{name}");
        }
        return;
    }
    if let Err(e) = run::<X>(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// [`Plan::record`](infotwin::study::Plan::record) for a reference plant: one recorded run of
/// `length` (in the unit of `--duration`).
pub fn study_record<X: RunPlant>(
    sc: &str,
    sv: f64,
    seed: u64,
    length: f64,
) -> Result<infotwin::study::Recorded, String> {
    let scenario = scenario::<X>(sc).ok_or(format!("unknown scenario {sc}"))?;
    let mut setup = Setup::<X>::bare(scenario, seed, length);
    setup.trial.severity = sv;
    setup.record = true;
    let r = fly(setup).map_err(|e| e.to_string())?;
    let fault = X::fault_time_s(scenario);
    let stats = r.stats(fault);
    let n = r.errors.len().max(1) as f64;
    let labels = Labels {
        scenario: sc.to_string(),
        severity: sv,
        fault_onset_s: fault,
        cause: None,
        seed: Some(seed),
    };
    Ok(infotwin::study::Recorded {
        recording: r.recording(labels)?,
        outcome: infotwin::study::Outcome {
            diverged: r.diverged_at_s.is_some(),
            rmse_after_fault: stats.rmse_after_fault,
            max_error: stats.max,
            controller_us: r.rec.controller_us().iter().sum::<f64>() / n,
        },
    })
}

/// [`Plan::adapt`](infotwin::study::Plan::adapt) for a reference plant: one closed loop of
/// `length` with the twin and the remedy `how` (a twin policy by its `--policy` name, the
/// offset-free MPC, or the fixed MPC); a nominal run reports the RMSE of the whole run.
pub fn study_adapt<X: RunPlant>(
    sc: &str,
    seed: u64,
    length: f64,
    (how, candidate): (infotwin::study::Adapt, usize),
    twin: Option<Twin>,
) -> Result<infotwin::study::AdaptOutcome, String> {
    use infotwin::study::Adapt;
    let scenario = scenario::<X>(sc).ok_or(format!("unknown scenario {sc}"))?;
    let mut setup = Setup::<X>::bare(scenario, seed, length);
    setup.twin = twin;
    if matches!(how, Adapt::Paper | Adapt::PaperAnyAlarm) {
        setup.adapt.paper_gamma = PAPER_GAMMAS.get(candidate).map(|c| c.0);
    }
    match how {
        Adapt::Fixed => {}
        Adapt::OffsetFree => setup.adapt.dob_gain = X::DOB_GAIN,
        // the observer on from the start (its nominal gain), the cause-routed policy on top
        Adapt::CauseRoutedObserver => {
            setup.adapt.dob_gain = X::DOB_GAIN;
            setup.adapt.policy = Some(CAUSE_ROUTED.into());
        }
        twin => setup.adapt.policy = Some(twin.policy_name().into()),
    }
    let r = fly(setup).map_err(|e| e.to_string())?;
    let fault = X::fault_time_s(scenario);
    let stats = r.stats(fault);
    let mut adaptations: Vec<(String, usize)> = Vec::new();
    for a in r.rec.adaptations() {
        match adaptations.iter_mut().find(|x| x.0 == a.parameter) {
            Some(x) => x.1 += 1,
            None => adaptations.push((a.parameter.clone(), 1)),
        }
    }
    Ok(infotwin::study::AdaptOutcome {
        // a nominal run has no fault: its whole run
        rmse_after_fault: if fault.is_some() {
            stats.rmse_after_fault
        } else {
            Some(stats.rmse).filter(|x| x.is_finite())
        },
        max_error: stats.max,
        diverged: r.diverged_at_s.is_some(),
        error: r.errors.iter().map(|p| p.1).collect(),
        adaptations,
    })
}

/// The paper policies' settings candidates in the study (protocol version 5): eq. 10's `γ`
/// (the drag/model-parameter law) at [`PaperSettings`]' default, or off. The study keeps the
/// one that tracks better on the tuning faults among those that leave the nominal tuning runs
/// within the protocol's no-harm bound ([`Plan::candidates`](infotwin::study::Plan::candidates)).
pub const PAPER_GAMMAS: [(f64, &str); 2] = [
    (0.5, "eq. 10 at γ = 0.5 (the default)"),
    (0.0, "eq. 10 off (γ = 0)"),
];

/// The validation study's view of a reference plant: its [`Spec`](infotwin::study::Spec) and
/// runs of `length` (in the unit of `--duration`).
pub struct StudyPlan<X> {
    length: f64,
    spec: infotwin::study::Spec,
    plant: std::marker::PhantomData<fn() -> X>,
}

impl<X> StudyPlan<X> {
    /// The plan of `spec`, runs of `length`.
    pub fn new(length: f64, spec: infotwin::study::Spec) -> Self {
        StudyPlan {
            length,
            spec,
            plant: std::marker::PhantomData,
        }
    }
}

impl<X: RunPlant> infotwin::study::Plan for StudyPlan<X> {
    fn spec(&self) -> &infotwin::study::Spec {
        &self.spec
    }

    fn record(&self, sc: &str, sv: f64, seed: u64) -> Result<infotwin::study::Recorded, String> {
        study_record::<X>(sc, sv, seed, self.length)
    }

    fn adapt(
        &self,
        sc: &str,
        seed: u64,
        how: infotwin::study::Adapt,
        candidate: usize,
        twin: Option<Twin>,
    ) -> Result<infotwin::study::AdaptOutcome, String> {
        study_adapt::<X>(sc, seed, self.length, (how, candidate), twin)
    }

    /// The paper policies: eq. 10 at the paper's default `γ`, or off ([`PAPER_GAMMAS`]).
    fn candidates(&self, how: infotwin::study::Adapt) -> Vec<String> {
        use infotwin::study::Adapt;
        match how {
            Adapt::Paper | Adapt::PaperAnyAlarm => {
                PAPER_GAMMAS.iter().map(|c| c.1.to_string()).collect()
            }
            _ => Vec::new(),
        }
    }

    fn run_length_s(&self) -> Option<f64> {
        Some(self.length * X::UNIT_S)
    }
}

/// Checks of the shared command line, run by each plant's tests (every assertion holds for
/// both plants).
#[cfg(test)]
pub mod checks {
    use super::*;
    use infotwin::twin::TwinChannel;

    /// The plant's channels on fixed `(S edges, A edges)` (a metrics-only twin, nothing to
    /// learn).
    pub fn channels<X: RunPlant>(edges: &[(Vec<f64>, Vec<f64>)]) -> Vec<TwinChannel> {
        channel_specs::<X>()
            .into_iter()
            .zip(edges)
            .map(|(c, (s, a))| {
                TwinChannel::from_edges(c, vec![s.clone()], vec![a.clone()]).unwrap()
            })
            .collect()
    }

    /// A plant's `validate`.
    pub type Validate = fn(&crate::cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>>;

    /// Every flag that would do nothing is refused, naming the flag it needs; `end` is a
    /// `--stop-twin-at` at the default run's end.
    pub fn flags_that_would_do_nothing_are_refused<X: RunPlant>(end: &str) {
        let name = X::HELP.name;
        let parse = |argv: &[&str]| parse_from::<X, _, _>(argv);
        let refused = |argv: &[&str], needle: &str| {
            let a = parse(argv).unwrap();
            let e = check_flags::<X>(&a).unwrap_err();
            assert!(e.contains(needle), "{argv:?}: {e}");
            // `run` refuses before it writes anything
            assert!(run::<X>(&a).unwrap_err().to_string().contains(needle));
        };
        for (argv, needle) in [
            (
                &[name, "--twin", "monitor", "--policy", "reident"][..],
                "--policy reident needs --twin adapt",
            ),
            (
                &[name, "--twin", "metrics", "--policy", "paper"],
                "--policy paper needs --twin adapt",
            ),
            (
                &[name, "--twin", "off", "--policy", "paper"],
                "needs --twin adapt",
            ),
            (
                &[name, "--twin", "off", "--stop-twin-at", "20"],
                "--stop-twin-at needs a twin",
            ),
            (
                &[name, "--twin", "off", "--baseline", "b.json"],
                "--baseline needs a twin",
            ),
            (
                &[name, "--twin", "adapt", "--offset-free", "--policy", GATED],
                "--offset-free runs the disturbance observer from the start",
            ),
        ] {
            refused(argv, needle);
        }
        for flag in ["--parallel", "--rebuild-baseline"] {
            refused(
                &[name, "--twin", "off", flag],
                &format!("{flag} needs a twin: --twin metrics, monitor or adapt"),
            );
        }
        // a stop at or after the end, or before the start, would never happen
        refused(&[name, "--stop-twin-at", end], "--duration");
        refused(&[name, "--stop-twin-at=-1"], "--stop-twin-at");
        refused(&[name, "--stop-twin-at", "NaN"], "--stop-twin-at");
        // the listings take no other flag, and the study none of the single run's
        for argv in [
            &[name, "--list-scenarios", "--seed", "3"][..],
            &[name, "--list-policies", "--twin", "off"],
            &[name, "--list-scenarios", "--list-policies"],
            &[name, "--seed", "3", "validate"],
            &[name, "--twin", "off", "validate", "--seeds", "2"],
        ] {
            let e = parse(argv).unwrap_err().to_string();
            assert!(e.contains("cannot be used with"), "{argv:?}: {e}");
        }
        // what does something is accepted
        for argv in [
            &[name][..],
            &[name, "--twin", "adapt", "--policy", "reident", "--parallel"],
            &[name, "--parallel", "--stop-twin-at", "20"],
            &[
                name,
                "--twin",
                "monitor",
                "--parallel",
                "--baseline",
                "b.json",
            ],
            &[name, "--twin", "metrics", "--rebuild-baseline"],
            &[name, "--twin", "off", "--inject-solver-failures", "0.1"],
            &[name, "--twin", "monitor", "--offset-free"],
            &[
                name,
                "--twin",
                "adapt",
                "--offset-free",
                "--policy",
                CAUSE_ROUTED,
            ],
            &[name, "--list-scenarios"],
        ] {
            let a = parse(argv).unwrap();
            assert!(check_flags::<X>(&a).is_ok(), "{argv:?}");
        }
        assert!(parse(&[name, "validate", "--seeds", "2"]).is_ok());
    }

    /// `validate` takes a shard, `--no-timing` and the `merge` subcommand.
    pub fn validate_takes_a_shard_no_timing_and_merge<X: RunPlant>(validate: Validate) {
        let name = X::HELP.name;
        let parse = |argv: &[&str]| parse_from::<X, _, _>(argv);
        let parse_v = |argv: &[&str]| match parse(argv).map(|a| a.command) {
            Ok(Some(Command::Validate(v))) => Ok(v),
            Ok(None) => panic!("no subcommand"),
            Err(e) => Err(e.to_string()),
        };
        let v = parse_v(&[
            name,
            "validate",
            "--shard",
            "1/4",
            "--no-timing",
            "--out",
            "p",
        ])
        .unwrap();
        let s = v.shard.unwrap();
        assert_eq!((s.index(), s.count(), v.no_timing), (1, 4, true));
        assert!(parse_v(&[name, "validate", "--shard", "4/4"]).is_err());
        let v = parse_v(&[
            name,
            "validate",
            "merge",
            "a",
            "b",
            "--out",
            "m",
            "--no-timing",
        ])
        .unwrap();
        match v.command {
            Some(crate::cli::ValidateCommand::Merge(m)) => {
                assert_eq!(m.dirs.len(), 2);
                assert!(m.no_timing);
            }
            None => panic!("no merge"),
        }
        // merge takes no study flag, and needs its parts
        assert!(parse_v(&[name, "validate", "--seeds", "2", "merge", "a", "--out", "m"]).is_err());
        assert!(parse_v(&[name, "validate", "merge", "--out", "m"]).is_err());
        // a shard cannot write the document (only the merge sees the whole study)
        let v = parse_v(&[name, "validate", "--shard", "0/2", "--write-doc"]).unwrap();
        assert!(validate(&v)
            .unwrap_err()
            .to_string()
            .contains("--write-doc"));
    }

    /// `validate` refuses no seeds and a bad failure share.
    pub fn validate_refuses_no_seeds_and_a_bad_failure_share<X: RunPlant>(validate: Validate) {
        let name = X::HELP.name;
        let parse = |argv: &[&str]| parse_from::<X, _, _>(argv);
        let v = |argv: &[&str]| match parse(argv).unwrap().command {
            Some(Command::Validate(v)) => validate(&v).unwrap_err().to_string(),
            None => panic!("no subcommand"),
        };
        // `--seeds 0 --seed-start 0` used to underflow a u64
        assert!(v(&[name, "validate", "--seeds", "0", "--seed-start", "0"])
            .contains("--seeds must be at least 1"));
        assert!(
            v(&[name, "validate", "--seed-start", "18446744073709551615"]).contains("--seed-start")
        );
        assert!(v(&[name, "validate", "--max-failed-share", "1.5"]).contains("--max-failed-share"));
        assert!(v(&[name, "validate", "--duration", "0"]).contains("--duration"));
    }

    /// In a plant's test module (`use super::*`): its `parse` and `channels` helpers and the
    /// three tests of the shared command line, for the plant `$x` whose default run ends at
    /// `--stop-twin-at $end` and whose `validate` is in scope.
    /// The observer's registered nominal is the gain the controller was built with: 0 for
    /// the fixed MPC, the classical remedy's for the offset-free MPC, so that a policy on top
    /// of it (the study's `cause-routed-observer`) returns toward an observer that is on.
    pub fn the_observer_nominal_is_the_built_gain<X: RunPlant>() {
        use infotwin::traits::{Controller, Parameter};
        for gain in [0.0, X::DOB_GAIN] {
            let (_, _, ctrl, _) = X::build(X::NOMINAL, 1, gain).unwrap();
            let spec = ctrl
                .parameters()
                .iter()
                .find(|s| s.parameter == Parameter::DisturbanceObserverGain)
                .copied()
                .unwrap();
            assert_eq!(spec.nominal, gain);
            assert_eq!((spec.min, spec.max), (0.0, 2.0 * X::DOB_GAIN));
            assert_eq!(
                ctrl.parameter_value(Parameter::DisturbanceObserverGain),
                Some(gain)
            );
        }
    }

    macro_rules! shared_tests {
        ($x:ty, $end:literal) => {
            /// The command line, parsed as the example parses it.
            fn parse<I: IntoIterator<Item = T>, T: Into<std::ffi::OsString> + Clone>(
                argv: I,
            ) -> Result<run::Args, clap::Error> {
                run::parse_from::<$x, _, _>(argv)
            }

            /// The channels on fixed edges.
            fn channels(edges: &[(Vec<f64>, Vec<f64>)]) -> Vec<infotwin::twin::TwinChannel> {
                run::checks::channels::<$x>(edges)
            }

            #[test]
            fn flags_that_would_do_nothing_are_refused_naming_the_flag_they_need() {
                run::checks::flags_that_would_do_nothing_are_refused::<$x>($end);
            }

            #[test]
            fn validate_takes_a_shard_no_timing_and_the_merge_subcommand() {
                run::checks::validate_takes_a_shard_no_timing_and_merge::<$x>(validate);
            }

            #[test]
            fn the_observer_nominal_is_the_built_gain() {
                run::checks::the_observer_nominal_is_the_built_gain::<$x>();
            }

            #[test]
            fn validate_refuses_no_seeds_and_a_bad_failure_share() {
                run::checks::validate_refuses_no_seeds_and_a_bad_failure_share::<$x>(validate);
            }
        };
    }
    pub(crate) use shared_tests;
}

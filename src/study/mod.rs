//! The Monte-Carlo study (feature `study`): record closed loops once, then train, calibrate,
//! verify and score every twin configuration and the classical monitors on the recordings,
//! and compare adapting controllers in closed loop — over a user [`Plan`].
//!
//! What is plant-specific comes in through [`Plan`]: its [`Spec`] (plant name, control
//! period, fault scenarios, feature sets, lag and window, safety tube) and two closures of the
//! user's loop, [`Plan::record`] (one monitor-free closed loop, recorded as a
//! [`Recording`]) and [`Plan::adapt`] (one adapting loop). Seeds come
//! in disjoint roles ([`SeedRoles`]); every choice the study makes (the configurations'
//! thresholds, the best configuration, the learned diagnosis) depends on the training and
//! tuning seeds only, so a study splits into [`Shard`]s that each score a share of the test
//! seeds and write a [`Part`]; [`merge`] joins the parts into the same [`Validation`] the
//! one-process [`run`] gives, byte for byte once written without timing
//! ([`write_validation`] with `timing = false`).
//!
//! Writers: [`write_validation`] (JSON), [`markdown`], [`write_doc_study`] and
//! [`write_doc_section`] (the
//! validation document), and the SVG figures written by [`run`] and [`merge`].
//!
//! The controllers compared are a fixed set ([`Adapt`]): the fixed MPC, the twin with the
//! paper's laws (on their own triggers, and all on any alarm), the twin's cause-routed
//! policy, and the classical remedy alone (the offset-free MPC) — the plan says how to run
//! each. Each twin policy also runs on nominal runs, beside the fixed MPC, for the no-harm
//! check.

mod error;
mod figures;
mod markdown;
mod matched;
mod merge;
mod part;
mod protocol;
mod results;
mod run;
mod seeds;
mod shard;
mod train;
mod verdicts;

pub use error::{MergeError, StudyError};
pub use markdown::{
    doc_figures_dir, include_real_data, markdown, verdict, write_doc_section, write_doc_study,
    HEADER,
};
pub use merge::merge;
pub use part::{read_part, write_part, Part};
pub use protocol::{
    rate_key, AdaptationGoals, Goals, PlantProtocol, Protocol, ProtocolError, ProtocolSeeds,
    SeedSpan, PROTOCOL_VERSION,
};
pub use results::{
    seconds_outside, spearman, AdaptationRatios, AdaptationResult, ByDetector, CandidateResult,
    ConfigResult, Detectors, Estimate, MeanStd, MeasureResult, PolicyCandidates, Quartiles, Rmse,
    ScenarioDetails, ScenarioResult, Validation, VerdictRecord,
};
pub use run::{run, write_validation, Settings};
pub use seeds::{SeedError, SeedRoles, SeedSpans, Shard, TrainSeeds};
pub use shard::run_shard;
pub use train::TwinConfig;
pub use verdicts::{delay_at_most, earlier_than, Side};

use crate::fit::Recording;
use crate::twin::Twin;

/// Severities of the study's fault runs.
pub const SEVERITIES: [f64; 3] = [1.0, 0.5, 0.25];

/// A fault scenario of the plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Fault {
    /// Scenario name, as [`Plan::record`] knows it.
    pub name: String,
    /// `"abrupt"` or `"gradual"`.
    pub kind: String,
    /// The cause a diagnosis should name (`"model_mismatch"`, …).
    pub cause: String,
}

impl Fault {
    /// A fault scenario.
    pub fn new(name: &str, kind: &str, cause: &str) -> Self {
        Fault {
            name: name.into(),
            kind: kind.into(),
            cause: cause.into(),
        }
    }
}

/// A feature set of the twin's channels: `(name, S feature, A feature)` per channel, indices
/// into the recorded optimizer inputs and actions.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// Name in the report.
    pub name: String,
    /// Channels.
    pub channels: Vec<(String, usize, usize)>,
    /// Whether a feature is an innovation (a model's prediction residual) rather than an
    /// optimizer input or action: the information-only twin (the paper's hypothesis) uses
    /// only feature sets without.
    pub innovations: bool,
}

impl Features {
    /// A feature set of optimizer inputs and actions.
    pub fn new(name: &str, channels: &[(&str, usize, usize)]) -> Self {
        Features {
            name: name.into(),
            channels: channels
                .iter()
                .map(|&(n, s, a)| (n.to_string(), s, a))
                .collect(),
            innovations: false,
        }
    }

    /// The same set, marked as using innovation features.
    pub fn with_innovations(mut self) -> Self {
        self.innovations = true;
        self
    }
}

/// What a plan is: everything but its loops.
#[derive(Clone, Debug, PartialEq)]
pub struct Spec {
    /// Plant name (`"uav"`), used in file names and headings.
    pub plant: String,
    /// Control period, s.
    pub dt_s: f64,
    /// Fault scenarios.
    pub faults: Vec<Fault>,
    /// Feature sets; the first is the default.
    pub features: Vec<Features>,
    /// Default lag, cycles.
    pub lag: usize,
    /// Default window, cycles.
    pub window: usize,
    /// Lags tried.
    pub lags: Vec<usize>,
    /// A per-run baseline is learned on the first this many seconds of each run (before any
    /// fault onset), then the run is monitored from there on.
    pub per_run_learn_s: f64,
    /// The safety tube: a tracking error above this is a state-constraint violation.
    pub tube: f64,
    /// Unit of the tracking error (`"m"`, `"K"`).
    pub error_unit: String,
}

/// The small spec the crate's own tests plan with: plant `"toy"` at a 0.1 s period with
/// `faults`, one feature set (`error`: feature 0 at lag 0, as `x`), lag 1, window 32, lags
/// `[1]`, a 30 s per-run learning span and a 1 m tube.
#[doc(hidden)]
pub fn toy_spec(faults: Vec<Fault>) -> Spec {
    Spec {
        plant: "toy".into(),
        dt_s: 0.1,
        faults,
        features: vec![Features::new("error", &[("x", 0, 0)])],
        lag: 1,
        window: 32,
        lags: vec![1],
        per_run_learn_s: 30.0,
        tube: 1.0,
        error_unit: "m".into(),
    }
}

/// How a recorded (fixed-controller) loop ended, beside its [`Recording`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Whether the loop diverged.
    pub diverged: bool,
    /// Tracking RMSE from the fault on.
    pub rmse_after_fault: Option<f64>,
    /// Largest tracking error.
    pub max_error: f64,
    /// Mean controller time per cycle, µs (wall clock).
    pub controller_us: f64,
}

/// One recorded loop: the recording (its labels name the scenario, severity, onset, seed) and
/// how it ended.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recorded {
    /// Per-cycle inputs, actions, tracking error, whitened innovations, labels.
    pub recording: Recording,
    /// How it ended.
    pub outcome: Outcome,
}

/// Which closed loop an adaptation comparison runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Adapt {
    /// No twin, no remedy: the fixed MPC. On fault runs the study reads it from the recorded
    /// test runs; it runs as an adapting loop only on the nominal runs of the no-harm check.
    Fixed,
    /// The twin with the paper's laws, each on its own metric's trigger (eq. 8–12).
    Paper,
    /// The twin with the paper's laws, all of them on any alarm (the earlier variant).
    PaperAnyAlarm,
    /// The twin's own cause-routed policy: the diagnosed cause picks the remedy.
    CauseRouted,
    /// The cause-routed policy on the offset-free MPC: the disturbance observer runs from the
    /// start (its gain's nominal is the classical remedy's), and the diagnosed cause adds its
    /// remedy on top (re-identification, measurement noise, robustness, input bounds). A
    /// [`Plan`] runs it as [`OffsetFree`](Adapt::OffsetFree) with the
    /// [`CauseRouted`](Adapt::CauseRouted) policy.
    CauseRoutedObserver,
    /// No twin; the classical remedy (the offset-free MPC, its disturbance observer on) from
    /// the start.
    OffsetFree,
}

impl Adapt {
    /// The adapting loops of every fault run, in the report's order.
    pub const ALL: [Adapt; 5] = [
        Adapt::Paper,
        Adapt::PaperAnyAlarm,
        Adapt::CauseRouted,
        Adapt::CauseRoutedObserver,
        Adapt::OffsetFree,
    ];

    /// The twin policies, among which the tuning seeds choose.
    pub const TWIN_POLICIES: [Adapt; 4] = [
        Adapt::Paper,
        Adapt::PaperAnyAlarm,
        Adapt::CauseRouted,
        Adapt::CauseRoutedObserver,
    ];

    /// The loops of the no-harm check on nominal runs: the fixed MPC and every twin policy.
    pub const NOMINAL: [Adapt; 5] = [
        Adapt::Fixed,
        Adapt::Paper,
        Adapt::PaperAnyAlarm,
        Adapt::CauseRouted,
        Adapt::CauseRoutedObserver,
    ];

    /// Its key in the report (`"paper_policy"`, …).
    pub fn label(self) -> &'static str {
        match self {
            Adapt::Fixed => "fixed",
            Adapt::Paper => "paper_policy",
            Adapt::PaperAnyAlarm => "paper_any_alarm",
            Adapt::CauseRouted => "cause_routed",
            Adapt::CauseRoutedObserver => "cause_routed_observer",
            Adapt::OffsetFree => "offset_free",
        }
    }

    /// Its name on the command line (`--policy paper`, …).
    pub fn policy_name(self) -> &'static str {
        match self {
            Adapt::Fixed => "fixed",
            Adapt::Paper => "paper",
            Adapt::PaperAnyAlarm => "paper-any-alarm",
            Adapt::CauseRouted => "cause-routed",
            Adapt::CauseRoutedObserver => "cause-routed-observer",
            Adapt::OffsetFree => "offset-free",
        }
    }

    /// Its column title in the report's adaptation table.
    pub fn title(self) -> &'static str {
        match self {
            Adapt::Fixed => "fixed MPC",
            Adapt::Paper => "twin + paper (own triggers)",
            Adapt::PaperAnyAlarm => "twin + paper (any alarm)",
            Adapt::CauseRouted => "twin + cause-routed",
            Adapt::CauseRoutedObserver => "offset-free MPC + twin + cause-routed",
            Adapt::OffsetFree => "offset-free MPC",
        }
    }

    /// Its short name in the report's ratio columns.
    pub fn short(self) -> &'static str {
        match self {
            Adapt::PaperAnyAlarm => "any-alarm",
            Adapt::CauseRoutedObserver => "cause-routed + observer",
            a => a.policy_name(),
        }
    }

    /// Whether the loop runs the twin.
    pub fn uses_twin(self) -> bool {
        !matches!(self, Adapt::Fixed | Adapt::OffsetFree)
    }
}

/// What an adapting loop reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdaptOutcome {
    /// Tracking RMSE from the fault on (over the whole run for a nominal run).
    pub rmse_after_fault: Option<f64>,
    /// Largest tracking error.
    pub max_error: f64,
    /// Whether the loop diverged.
    pub diverged: bool,
    /// The tracking error magnitude, cycle after cycle (for the safety-tube count).
    pub error: Vec<f64>,
    /// Changes the policy applied, per parameter name (`("sampling_time_s", 2)`), in the
    /// order first applied.
    pub adaptations: Vec<(String, usize)>,
}

/// The user's side of a study.
pub trait Plan: Sync {
    /// The plan's description.
    fn spec(&self) -> &Spec;

    /// Runs one monitor-free loop of `scenario` (`"nominal"` or a fault name) at `severity`
    /// (0 for nominal) with `seed`, and records it.
    ///
    /// # Errors
    /// Any failure of the loop, as text: the run is listed as failed and left out.
    fn record(&self, scenario: &str, severity: f64, seed: u64) -> Result<Recorded, String>;

    /// Runs one adapting loop of `scenario` (a fault at severity 1, or `"nominal"` for the
    /// no-harm check) with `seed`. `twin` is the study's fitted twin (baseline, verified
    /// thresholds and the learned diagnosis fitted on the tuning runs installed) for the loops
    /// that use one ([`Adapt::uses_twin`]), `None` for the others.
    /// [`CauseRoutedObserver`](Adapt::CauseRoutedObserver) is the controller of
    /// [`OffsetFree`](Adapt::OffsetFree) with the policy of
    /// [`CauseRouted`](Adapt::CauseRouted): the observer's gain registered with the classical
    /// remedy's as its nominal, so the policy's return toward nominal keeps it on.
    ///
    /// `candidate` indexes [`candidates`](Self::candidates)`(how)`: the settings of the twin
    /// policy to run (0 when the plan offers none, and for the loops without a twin policy).
    ///
    /// # Errors
    /// As [`record`](Self::record).
    fn adapt(
        &self,
        scenario: &str,
        seed: u64,
        how: Adapt,
        candidate: usize,
        twin: Option<Twin>,
    ) -> Result<AdaptOutcome, String>;

    /// The settings candidates the plan offers for the twin policy `how`, each described in a
    /// few words (`"γ = 0.5"`), among which the study chooses on the tuning seeds: every
    /// candidate flies the tuning faults and the nominal tuning runs, and the study keeps the
    /// one with the lowest post-fault RMSE relative to the fixed MPC's among those whose
    /// nominal RMSE stays within the protocol's no-harm bound
    /// ([`AdaptationGoals::nominal_rmse_increase_at_most`]) of
    /// the fixed MPC's; when none does, the least harmful one. The test seeds then fly the
    /// chosen candidate only. Empty (the default): the policy has one setting, candidate 0.
    fn candidates(&self, how: Adapt) -> Vec<String> {
        let _ = how;
        Vec::new()
    }

    /// The length of each recorded run, s, when known: the study then checks before it
    /// starts that its nominal test runs hold the protocol's hours per test seed.
    fn run_length_s(&self) -> Option<f64> {
        None
    }
}

/// Progress of a study's stages, reported from worker threads. `()` reports nothing.
pub trait Progress: Sync {
    /// A stage of `total` items starts (`"uav: recording loops"`).
    fn start(&self, _stage: &str, _total: usize) {}
    /// One item of the current stage is done.
    fn inc(&self) {}
    /// The current stage is done.
    fn finish(&self) {}
}

impl Progress for () {}

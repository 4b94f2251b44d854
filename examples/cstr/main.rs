//! Second domain: the exothermic CSTR (A → B) held at its unstable operating point by the
//! library's linear MPC on Clarabel, with a Kalman filter, watched (and adapted) by the
//! Information Digital Twin — the same library, unchanged in kind, as the quadrotor's. See
//! `examples/cstr/README.md`.
//!
//! ```text
//! cargo run --release --example cstr -- [--scenario S] [--seed N] [--duration MINUTES] [--out DIR] [--quiet]
//!                                       [--twin off|metrics|monitor|adapt] [--policy NAME] [--parallel]
//!                                       [--baseline FILE] [--rebuild-baseline]
//!                                       [--inject-solver-failures P] [--inject-nan-measurements P] [--stop-twin-at SECONDS]
//! cargo run --release --example cstr -- --list-scenarios
//! cargo run --release --example cstr -- --list-policies
//! ```

#[path = "../common/cli.rs"]
mod cli;
mod controller;
mod output;
#[allow(dead_code)]
mod plant;
#[allow(dead_code)]
mod scenario;
mod twin_setup;

use std::error::Error;
use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use infotwin::report::{
    health_warnings, Marker, Percentiles, RunRecorder, RunSummary, TrackingStats,
};
use infotwin::runner::faults::NanMeasurements;
use infotwin::runner::{ClosedLoop, RunnerError};
use infotwin::traits::{Controller, Parameter, PlantError, StateEstimator};
use infotwin::twin::Twin;

use controller::{CstrEstimator, CstrMpc, CONTROL_DT_S, OPERATING_POINT};
use plant::{Cstr, CstrParams};
use scenario::Scenario;

/// Command line.
#[derive(Parser, Debug, Clone)]
#[command(
    name = "cstr",
    about = "Exothermic CSTR at its unstable operating point, under faults",
    args_conflicts_with_subcommands = true
)]
struct Args {
    /// `validate`: the Monte-Carlo validation study (see `validate --help`).
    #[command(subcommand)]
    command: Option<Command>,
    /// Scenario (see --list-scenarios).
    #[arg(long, value_name = "S", default_value = "nominal")]
    scenario: String,
    /// Seed of the feed disturbances and the measurement noise.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    /// Simulated time, in minutes (the model's own unit; summary.json reports seconds).
    #[arg(long, value_name = "MINUTES", default_value_t = 120.0)]
    duration: f64,
    /// Output directory [default: out/cstr/<scenario>-seed<N>/].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print nothing.
    #[arg(long)]
    quiet: bool,
    /// Print the scenario names, one per line, and exit (alone: no other flag).
    #[arg(long, exclusive = true)]
    list_scenarios: bool,
    /// What the twin does: nothing, compute metrics, watch, or watch and adapt the MPC.
    #[arg(long, value_enum, default_value_t = TwinMode::Adapt)]
    twin: TwinMode,
    /// Adaptation policy (see --list-policies) [default: paper]; needs --twin adapt.
    #[arg(long, value_name = "NAME")]
    policy: Option<String>,
    /// Print the policy names, one per line, and exit (alone: no other flag).
    #[arg(long, exclusive = true)]
    list_policies: bool,
    /// Run the twin on its own thread behind a bounded queue; needs a twin (--twin metrics,
    /// monitor or adapt).
    #[arg(long)]
    parallel: bool,
    /// The fitted twin (edges, baseline, verified thresholds): loaded if present and matching,
    /// else fitted and saved here [default: out/cstr/fitted_twin.json]; needs a twin.
    #[arg(long, value_name = "FILE")]
    baseline: Option<PathBuf>,
    /// Fit the twin again even if the file matches; needs a twin.
    #[arg(long)]
    rebuild_baseline: bool,
    /// Make this share of the MPC's solves fail on purpose (fallback applied), 0..1.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    inject_solver_failures: f64,
    /// Replace this share of the measurements by NaN (the filter rejects them), 0..1.
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    inject_nan_measurements: f64,
    /// Take the twin out of the loop at this time (seconds); the run goes on unmonitored.
    #[arg(long, value_name = "SECONDS")]
    stop_twin_at: Option<f64>,
}

/// Subcommands.
#[derive(clap::Subcommand, Debug, Clone)]
enum Command {
    /// Seeds × scenarios × severities, every detector scored on the recorded runs, the
    /// adaptation compared in closed loop; writes DIR/validation.json and DIR/validation.md.
    Validate(cli::ValidateArgs),
}

/// What the twin does during a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum TwinMode {
    /// No twin.
    Off,
    /// The channels compute and log ψ, Λψ, μψ; no detection.
    Metrics,
    /// Metrics, detection and diagnosis.
    Monitor,
    /// Monitor, and adapt the MPC and the filter through the policy.
    Adapt,
}

impl TwinMode {
    fn name(self) -> &'static str {
        match self {
            TwinMode::Off => "off",
            TwinMode::Metrics => "metrics",
            TwinMode::Monitor => "monitor",
            TwinMode::Adapt => "adapt",
        }
    }
}

/// Faults injected into the loop's own parts.
#[derive(Clone, Copy, Debug, Default)]
pub struct Faults {
    solver_failures: f64,
    nan_measurements: f64,
    stop_twin_at_s: Option<f64>,
}

/// How to run.
pub struct RunSetup {
    scenario: Scenario,
    seed: u64,
    duration_min: f64,
    twin: Option<Twin>,
    policy: Option<String>,
    parallel: bool,
    faults: Faults,
    /// Scale of the scenario's fault (1 = as described).
    severity: f64,
    /// Disturbance-observer gain (0: off; the classical adaptive baseline).
    dob_gain: f64,
    /// Switch the disturbance observer on (at [`DOB_GAIN`]) at the twin's first alarm: the
    /// twin-gated offset-free policy.
    dob_on_alarm: bool,
    /// Record every optimizer input, the action and the whitened innovation.
    record: bool,
}

impl RunSetup {
    /// A run without twin, adaptation or injected faults.
    pub fn bare(scenario: Scenario, seed: u64, duration_min: f64) -> Self {
        RunSetup {
            scenario,
            seed,
            duration_min,
            twin: None,
            policy: None,
            parallel: false,
            faults: Faults::default(),
            severity: 1.0,
            dob_gain: 0.0,
            dob_on_alarm: false,
            record: false,
        }
    }
}

/// What a run leaves behind.
pub struct Run {
    log: infotwin::report::TimeSeries,
    channels: Vec<String>,
    rec: RunRecorder,
    diverged_at_s: Option<f64>,
    solver_failures: u64,
    dropped: u64,
    /// Why the twin stopped (`requested`, `panicked`, `stopped`).
    twin_stop_reason: Option<String>,
    /// Per cycle: the MPC's optimizer inputs (6) and the coolant command.
    #[allow(dead_code)] // kept for experiments; the fit works on recordings
    features: Vec<[f64; 7]>,
    #[allow(dead_code)]
    twin: Option<Twin>,
    warnings: Vec<String>,
    /// `(t, |T − T_sp|)` per cycle.
    errors: Vec<(f64, f64)>,
    /// With `record`: optimizer inputs, actions, whitened innovations, cycle after cycle.
    recorded: [Vec<f64>; 3],
}

/// Seeds of the injected faults are the run's seed XOR these.
const NAN_SEED: u64 = 0x6e61_6e00;
/// See [`NAN_SEED`].
const SOLVER_SEED: u64 = 0x736f_6c76;

/// Runs a scenario in the library's closed-loop runner, one cycle every 3 s.
pub fn fly(mut setup: RunSetup) -> Result<Run, Box<dyn Error>> {
    let params = CstrParams::default();
    let (ca0, t0, tc0) = OPERATING_POINT;
    let plant = NanMeasurements::new(
        Cstr::new(params, ca0, t0, tc0, setup.seed),
        setup.faults.nan_measurements,
        setup.seed ^ NAN_SEED,
    )?;
    let estimator = CstrEstimator::new(params, [ca0, t0], tc0)?;
    let mpc =
        CstrMpc::new(controller::mpc(&params)?, params).with_disturbance_observer(setup.dob_gain);
    let mut lp = ClosedLoop::new(plant, estimator, mpc, Vec::new(), CONTROL_DT_S)?;
    // the jacket starts at the operating point's coolant temperature
    lp.set_initial_action(&[tc0])?;
    let twin = setup.twin.take();
    let channels: Vec<String> = twin
        .as_ref()
        .map(|t| t.channels().iter().map(|c| c.name().to_string()).collect())
        .unwrap_or_default();
    if let Some(t) = twin {
        lp.set_twin(t);
    }
    let mut values: Vec<(Parameter, f64)> = lp
        .controller()
        .parameters()
        .iter()
        .map(|p| (p.parameter, p.nominal))
        .collect();
    values.push((Parameter::EstimatorNoiseScale, 1.0));
    if let Some(name) = &setup.policy {
        let fb = twin_setup::feedback(lp.controller())?;
        lp.set_feedback(fb, twin_setup::policy(name)?);
    }
    if setup.parallel {
        lp.go_parallel(256)?;
    }
    lp.controller_mut()
        .mpc_mut()
        .inject_solve_failures(setup.faults.solver_failures, setup.seed ^ SOLVER_SEED)?;
    // one adaptation entry per ramp (the feedback stage steps once every FEEDBACK_EVERY cycles)
    let ramp_gap_s = (f64::from(twin_setup::FEEDBACK_EVERY) + 1.5) * CONTROL_DT_S;
    let mut rec = RunRecorder::new(channels.clone(), values, ramp_gap_s);
    let mut log = output::timeseries(&channels)?;
    let n = (setup.duration_min * 60.0 / CONTROL_DT_S).round() as usize;
    let mut features = Vec::with_capacity(n);
    let mut errors = Vec::with_capacity(n);
    let mut diverged_at_s = None;
    let mut recorded: [Vec<f64>; 3] = Default::default();
    let mut whiten =
        infotwin::classical::InnovationCusum::new(2, 0.5, f64::INFINITY, 0.5, f64::INFINITY)?;
    let mut engage_dob = false;
    for k in 0..n {
        let t = k as f64 * CONTROL_DT_S;
        // in the loop or on its thread, the twin stops as if it died; the loop flies on
        if setup.faults.stop_twin_at_s.is_some_and(|at| t >= at) && lp.stop_twin() {
            rec.twin_stopped(t);
        }
        setup
            .scenario
            .apply_scaled(t, setup.severity, lp.plant_mut().inner_mut());
        let t_sp = scenario::set_point(t);
        let x = lp.plant().inner().state();
        let ca_ref = lp.controller().feed_forward(t_sp).0;
        if engage_dob {
            lp.controller_mut().set_disturbance_observer(DOB_GAIN);
        }
        let cycle = match lp.step(&[t_sp]) {
            Ok(c) => c,
            Err(RunnerError::Plant(PlantError::Diverged { time_s })) => {
                diverged_at_s = Some(time_s);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        rec.record(&cycle);
        // the twin-gated policy: the observer runs from the cycle after the first alarm
        engage_dob = setup.dob_on_alarm && !rec.detections().is_empty();
        let mut f = [0.0; 7];
        f[..6].copy_from_slice(&cycle.optimizer_inputs[..6]);
        f[6] = cycle.action[0];
        features.push(f);
        let err = (x[1] - t_sp).abs();
        errors.push((t, err));
        let mut row = vec![t, x[0], x[1], t_sp, ca_ref, cycle.action[0], err];
        for i in 0..channels.len() {
            match cycle.twin.get(i) {
                Some(m) => row.extend([m.psi, m.asymmetry, m.memory]),
                None => row.extend([f64::NAN; 3]),
            }
        }
        let measured = cycle.estimator_error.is_none();
        if setup.record {
            recorded[0].extend_from_slice(cycle.optimizer_inputs);
            recorded[1].extend_from_slice(cycle.action);
        }
        log.push(row)?;
        if setup.record {
            let kf = lp.estimator().kalman();
            let before = whiten.rejected();
            let _ = whiten.update(kf.innovation(), kf.innovation_covariance());
            if measured && whiten.rejected() == before {
                recorded[2].extend_from_slice(whiten.whitened());
            } else {
                recorded[2].extend([f64::NAN; 2]);
            }
        }
    }
    let dropped = lp.dropped_samples();
    let solver_failures = lp.controller().mpc().solver_failures();
    let twin_stop_reason = lp.twin_stop().map(|s| s.reason.name().to_string());
    let twin = lp.take_twin();
    let warnings = twin
        .as_ref()
        .map(|t| health_warnings(t, 200, setup.seed))
        .unwrap_or_default();
    Ok(Run {
        log,
        channels,
        rec,
        diverged_at_s,
        solver_failures,
        dropped,
        twin_stop_reason,
        features,
        twin,
        warnings,
        errors,
        recorded,
    })
}

/// The adaptation policy without `--policy`.
const DEFAULT_POLICY: &str = "paper";
/// The baseline file without `--baseline`.
const DEFAULT_BASELINE: &str = "out/cstr/fitted_twin.json";

/// Refuses a flag that would do nothing, naming the flag it needs.
fn check_flags(args: &Args) -> Result<(), String> {
    if let Some(p) = &args.policy {
        if args.twin != TwinMode::Adapt {
            return Err(format!(
                "--policy {p} needs --twin adapt (the twin is {}: nothing adapts)",
                args.twin.name()
            ));
        }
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
        if args.duration.is_finite() && at >= args.duration * 60.0 {
            return Err(format!(
                "--stop-twin-at {at} s is not before the end of the run (--duration {} min): the twin would never be stopped",
                args.duration
            ));
        }
    }
    Ok(())
}

/// Runs the command line: simulates, writes the three files, returns the summary.
fn run(args: &Args) -> Result<RunSummary, Box<dyn Error>> {
    check_flags(args)?;
    let scenario = Scenario::from_name(&args.scenario).ok_or_else(|| {
        let names: Vec<&str> = Scenario::all().iter().map(|s| s.name()).collect();
        format!(
            "unknown scenario '{}'; one of: {}",
            args.scenario,
            names.join(", ")
        )
    })?;
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(format!(
            "--duration must be positive (minutes), got {}",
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
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!("out/cstr/{}-seed{}", scenario.name(), args.seed))
    });
    std::fs::create_dir_all(&out)?;
    if !args.quiet {
        println!(
            "scenario {} ({}), seed {}, {} min",
            scenario.name(),
            scenario.description(),
            args.seed,
            args.duration
        );
        println!("writing to {}", out.display());
    }
    let policy = args.policy.as_deref().unwrap_or(DEFAULT_POLICY);
    let gated = args.twin == TwinMode::Adapt && policy == twin_setup::GATED;
    if args.twin == TwinMode::Adapt && !gated {
        twin_setup::policy(policy)?;
    }
    let twin = match args.twin {
        TwinMode::Off => None,
        _ => {
            let file = args
                .baseline
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULT_BASELINE));
            let f = twin_setup::fitted(&file, args.rebuild_baseline, !args.quiet)?;
            Some(if args.twin == TwinMode::Metrics {
                Twin::new(twin_setup::channels_of(&f)?, CONTROL_DT_S)
            } else {
                Twin::from_fitted(&f)?
            })
        }
    };
    let r = fly(RunSetup {
        scenario,
        seed: args.seed,
        duration_min: args.duration,
        twin,
        policy: (args.twin == TwinMode::Adapt && !gated).then(|| policy.to_string()),
        parallel: args.parallel,
        faults: Faults {
            solver_failures: args.inject_solver_failures,
            nan_measurements: args.inject_nan_measurements,
            stop_twin_at_s: args.stop_twin_at,
        },
        severity: 1.0,
        dob_gain: 0.0,
        dob_on_alarm: gated,
        record: false,
    })?;
    let fault_time_s = scenario.fault_time_s();
    let stats = TrackingStats::from_pairs(r.errors.iter().copied(), fault_time_s);
    let summary = RunSummary {
        scenario: scenario.name().to_string(),
        seed: args.seed,
        duration_s: args.duration * 60.0,
        fault_time_s,
        controller: format!(
            "linear MPC (Clarabel) on the linearisation at (0.5 mol/L, 350 K), 3 s cycle, horizon {} steps, re-linearised Kalman filter; twin {} (channels T, CA, T_resid, lag {} cycles, window {}{}{})",
            controller::HORIZON,
            args.twin.name(),
            controller::TWIN_LAG,
            controller::TWIN_WINDOW,
            if args.twin == TwinMode::Adapt { format!(", policy {policy}") } else { String::new() },
            if args.parallel { ", parallel" } else { "" }
        ),
        rmse_tracking: stats.rmse,
        rmse_tracking_after_fault: stats.rmse_after_fault,
        max_tracking_error: stats.max,
        tracking_units: "K (reactor temperature)".to_string(),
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
    r.log.write_csv(out.join("timeseries.csv"))?;
    infotwin::report::write_json(out.join("summary.json"), &summary)?;
    let markers: Vec<Marker> = summary
        .detections
        .iter()
        .map(Marker::from)
        .chain(summary.adaptations.iter().map(Marker::from))
        .collect();
    output::write_metrics_svg(
        &out.join("metrics.svg"),
        &r.log,
        &r.channels,
        fault_time_s,
        &markers,
    )?;
    if !args.quiet {
        println!(
            "rmse {:.3} K, after fault {} K, max {:.3} K{}",
            summary.rmse_tracking,
            summary
                .rmse_tracking_after_fault
                .map_or("-".to_string(), |v| format!("{v:.3}")),
            summary.max_tracking_error,
            if summary.diverged { ", DIVERGED" } else { "" }
        );
        if args.twin != TwinMode::Off {
            match summary.detections.first() {
                Some(d) => println!(
                    "twin: {} detection(s); first at {:.1} min: channel {}, {} {} (z = {:.1}), cause {}",
                    summary.detections.len(),
                    d.time_s / 60.0,
                    d.channel,
                    d.metric,
                    d.direction,
                    d.z,
                    d.cause
                ),
                None => println!("twin: no detection"),
            }
            if args.twin == TwinMode::Adapt {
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
    }
    Ok(summary)
}

/// Disturbance-observer gain of the classical adaptive baseline (per cycle: a 1 min time
/// constant at 3 s).
const DOB_GAIN: f64 = 0.05;

/// The validation study's view of this example: runs of `duration_min` minutes.
struct CstrPlan {
    duration_min: f64,
    spec: infotwin::study::Spec,
}

/// The study's plan of this example.
fn plan(duration_min: f64) -> CstrPlan {
    use infotwin::study::{Fault, Features, Spec};
    CstrPlan {
        duration_min,
        spec: Spec {
            plant: "cstr".into(),
            dt_s: CONTROL_DT_S,
            faults: vec![
                Fault::new("catalyst-decay", "gradual", "model_mismatch"),
                Fault::new("fouling", "gradual", "model_mismatch"),
                Fault::new("feed-temp", "abrupt", "environment_change"),
                Fault::new("feed-conc", "abrupt", "environment_change"),
            ],
            features: vec![
                Features::new(
                    "error+residual",
                    &[("T", 1, 0), ("CA", 0, 0), ("T_resid", 3, 0)],
                ),
                Features::new("error", &[("T", 1, 0), ("CA", 0, 0)]),
            ],
            lag: controller::TWIN_LAG,
            window: controller::TWIN_WINDOW,
            lags: vec![1, 2, 5, 10],
            // the faults start at 40 min
            per_run_learn_s: 36.0 * 60.0,
            tube: TUBE_K,
            error_unit: "K".into(),
        },
    }
}

impl infotwin::study::Plan for CstrPlan {
    fn spec(&self) -> &infotwin::study::Spec {
        &self.spec
    }

    fn record(&self, sc: &str, sv: f64, seed: u64) -> Result<infotwin::study::Recorded, String> {
        use infotwin::fit::{Labels, Recording};
        let scenario = Scenario::from_name(sc).ok_or(format!("unknown scenario {sc}"))?;
        let mut setup = RunSetup::bare(scenario, seed, self.duration_min);
        setup.severity = sv;
        setup.record = true;
        let r = fly(setup).map_err(|e| e.to_string())?;
        let fault = scenario.fault_time_s();
        let stats = TrackingStats::from_pairs(r.errors.iter().copied(), fault);
        let n = r.errors.len().max(1) as f64;
        let [inputs, actions, innovations] = r.recorded;
        let labels = Labels {
            scenario: sc.to_string(),
            severity: sv,
            fault_onset_s: fault,
            cause: None,
            seed: Some(seed),
        };
        let mut recording =
            Recording::new(CONTROL_DT_S, 6, 1, 2, labels).map_err(|e| e.to_string())?;
        recording.inputs = inputs;
        recording.actions = actions;
        recording.error = r.errors.iter().map(|e| e.1).collect();
        recording.innovations = innovations;
        recording.validate().map_err(|e| e.to_string())?;
        Ok(infotwin::study::Recorded {
            recording,
            outcome: infotwin::study::Outcome {
                diverged: r.diverged_at_s.is_some(),
                rmse_after_fault: stats.rmse_after_fault,
                max_error: stats.max,
                controller_us: r.rec.controller_us().iter().sum::<f64>() / n,
            },
        })
    }

    fn adapt(
        &self,
        sc: &str,
        seed: u64,
        how: infotwin::study::Adapt,
        twin: Option<Twin>,
    ) -> Result<infotwin::study::AdaptOutcome, String> {
        use infotwin::study::Adapt;
        let scenario = Scenario::from_name(sc).ok_or(format!("unknown scenario {sc}"))?;
        let mut setup = RunSetup::bare(scenario, seed, self.duration_min);
        setup.twin = twin;
        match how {
            Adapt::Paper => setup.policy = Some("paper".into()),
            Adapt::Reident => setup.policy = Some("reident".into()),
            Adapt::Gated => setup.dob_on_alarm = true,
            Adapt::Classical => setup.dob_gain = DOB_GAIN,
        }
        let r = fly(setup).map_err(|e| e.to_string())?;
        let stats = TrackingStats::from_pairs(r.errors.iter().copied(), scenario.fault_time_s());
        Ok(infotwin::study::AdaptOutcome {
            rmse_after_fault: stats.rmse_after_fault,
            max_error: stats.max,
            diverged: r.diverged_at_s.is_some(),
            error: r.errors.iter().map(|p| p.1).collect(),
        })
    }
}

/// The validation study's safety tube: a temperature error above this is a state-constraint
/// violation (about ten times the nominal RMSE of 0.34 K).
const TUBE_K: f64 = 3.0;

/// `cstr validate`.
fn validate(v: &cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>> {
    let ex = cli::Example {
        name: "cstr",
        default_duration: 120.0,
        far_per_hour: twin_setup::FALSE_ALARMS_PER_HOUR,
    };
    cli::validate(v, &ex, plan)
}

fn main() {
    let args = Args::parse();
    if let Some(Command::Validate(v)) = &args.command {
        if let Err(e) = validate(v) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
        return;
    }
    if args.list_scenarios {
        for s in Scenario::all() {
            println!("{}", s.name());
        }
        return;
    }
    if args.list_policies {
        for (name, _) in twin_setup::POLICIES {
            println!("{name}");
        }
        return;
    }
    if let Err(e) = run(&args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics_twin() -> Twin {
        let s = vec![-5.0, -0.5, -0.1, 0.1, 0.5, 5.0];
        let a = vec![250.0, 290.0, 298.0, 302.0, 310.0, 350.0];
        Twin::new(
            twin_setup::channels(&vec![(s, a); 3]).unwrap(),
            CONTROL_DT_S,
        )
    }

    #[test]
    fn short_closed_loop_holds_the_unstable_point_and_follows_a_set_point_change() {
        // 30 min: the first set-point change (350 -> 355 K from 20 min) is under way
        let mut setup = RunSetup::bare(Scenario::Nominal, 1, 30.0);
        setup.twin = Some(metrics_twin());
        let r = fly(setup).unwrap();
        assert!(r.diverged_at_s.is_none());
        assert_eq!(r.solver_failures, 0);
        assert_eq!(r.errors.len(), 600);
        let max = r.errors.iter().map(|e| e.1).fold(0.0, f64::max);
        let rms = (r.errors.iter().map(|e| e.1 * e.1).sum::<f64>() / 600.0).sqrt();
        eprintln!("30 min CSTR: tracking rms {rms:.3} K, max {max:.3} K");
        assert!(max < 3.0 && rms < 1.0, "rms {rms} K, max {max} K");
        let psi = r.log.column("psi_T").unwrap();
        assert!(psi.last().unwrap().is_finite() && *psi.last().unwrap() > 0.0);
    }

    #[test]
    fn faults_are_survived_counted_and_reproducible() {
        let go = || {
            let mut setup = RunSetup::bare(Scenario::FeedTemp, 4, 10.0);
            setup.twin = Some(metrics_twin());
            setup.faults = Faults {
                solver_failures: 0.05,
                nan_measurements: 0.01,
                stop_twin_at_s: Some(300.0),
            };
            fly(setup).unwrap()
        };
        let (a, b) = (go(), go());
        assert!(a.diverged_at_s.is_none());
        assert!(a.solver_failures > 0 && a.rec.rejected_measurements() > 0);
        assert_eq!(a.rec.twin_stopped_at_s(), Some(300.0));
        let mut ca = Vec::new();
        let mut cb = Vec::new();
        a.log.write_csv_to(&mut ca).unwrap();
        b.log.write_csv_to(&mut cb).unwrap();
        assert!(ca == cb, "same seed, same bytes");
    }

    /// About 3 s in release but over a minute in a debug build: `.ci/run` runs it with
    /// `cargo test --release --example cstr -- --ignored`.
    #[test]
    #[ignore = "slow in debug builds; CI runs it in release"]
    fn validation_study_runs_end_to_end_on_one_seed() {
        let dir = std::env::temp_dir().join(format!("cstr-validation-{}", std::process::id()));
        let st = infotwin::study::Settings {
            seeds: infotwin::study::SeedRoles::standard(1, 1, true).unwrap(),
            far_per_hour: 1.0,
            quick: true,
            failure: infotwin::batch::FailurePolicy::default(),
        };
        let v = infotwin::study::run(&plan(70.0), &st, &dir, &()).unwrap();
        infotwin::study::write_validation(&dir, &v, true).unwrap();
        assert_eq!(v.scenarios.len(), 4);
        assert_eq!(v.configs.len(), 2);
        for s in &v.scenarios {
            for r in [
                s.detection_rate.twin,
                s.detection_rate.error_cusum,
                s.detection_rate.innovation_cusum,
            ] {
                assert!((0.0..=1.0).contains(&r));
            }
            assert_eq!(s.details.by_severity.len(), 3);
            assert!(s.rmse_after_fault.fixed.is_some(), "{s:?}");
        }
        let text = std::fs::read_to_string(dir.join("validation.json")).unwrap();
        let json: serde_json::Value = serde_json::from_str(&text).unwrap();
        for key in ["plant", "seeds", "far_per_hour", "scenarios"] {
            assert!(json.get(key).is_some(), "{key}");
        }
        let sc = &json["scenarios"][0];
        for key in [
            "name",
            "kind",
            "detection_rate",
            "median_delay_s",
            "lead_time_s",
            "spearman_psi_vs_error",
            "diagnosis_accuracy",
            "rmse_after_fault",
        ] {
            assert!(sc.get(key).is_some(), "{key}");
        }
        for key in ["fixed", "paper_policy", "best_policy", "baseline_adaptive"] {
            assert!(sc["rmse_after_fault"].get(key).is_some(), "{key}");
        }
        // every controller has its safety-tube count, and the thresholds were verified on
        // held-out runs (a factor of at least 1)
        for s in &v.scenarios {
            assert_eq!(s.details.tube_violation_s.len(), 5, "{s:?}");
            assert_eq!(s.details.runs_outside_tube.len(), 5, "{s:?}");
            // fixed, paper, reident, twin-gated offset-free, offset-free: each ran
            let names: Vec<&str> = s.details.rmse.iter().map(|r| r.0.as_str()).collect();
            assert_eq!(
                names,
                [
                    "fixed",
                    "paper_policy",
                    "reident_policy",
                    "gated_offset_free",
                    "baseline_adaptive"
                ]
            );
            assert!(s.details.rmse.iter().all(|r| r.1.is_some()), "{s:?}");
        }
        assert!(v.twin_threshold_factor >= 1.0 && v.classical_threshold_factors[0] >= 1.0);
        assert_eq!(
            v.nominal_runs[4],
            infotwin::study::NOMINAL_TEST_FACTOR as usize
        );
        // the figures exist and are SVG
        assert_eq!(v.figures.len(), 4, "{:?}", v.figures);
        for f in &v.figures {
            let svg = std::fs::read_to_string(dir.join(f)).unwrap();
            assert!(svg.starts_with("<svg") || svg.contains("<svg"), "{f}");
        }
        let md = infotwin::study::markdown(&v, "test");
        assert!(md.contains("### Verdict") && md.contains("| catalyst-decay |"));
        assert!(md.contains("![figures/cstr-sensitivity.svg]"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn cli_interface() {
        let a = Args::try_parse_from([
            "cstr",
            "--scenario",
            "fouling",
            "--duration",
            "30",
            "--quiet",
        ])
        .unwrap();
        assert_eq!(
            (a.scenario.as_str(), a.duration, a.quiet),
            ("fouling", 30.0, true)
        );
        let d = Args::try_parse_from(["cstr"]).unwrap();
        assert_eq!((d.seed, d.duration, d.twin), (1, 120.0, TwinMode::Adapt));
    }

    #[test]
    fn flags_that_would_do_nothing_are_refused_naming_the_flag_they_need() {
        let refused = |argv: &[&str], needle: &str| {
            let a = Args::try_parse_from(argv).unwrap();
            let e = check_flags(&a).unwrap_err();
            assert!(e.contains(needle), "{argv:?}: {e}");
            // `run` refuses before it writes anything
            assert!(run(&a).unwrap_err().to_string().contains(needle));
        };
        refused(
            &["cstr", "--twin", "monitor", "--policy", "reident"],
            "--policy reident needs --twin adapt",
        );
        refused(
            &["cstr", "--twin", "metrics", "--policy", "paper"],
            "--policy paper needs --twin adapt",
        );
        refused(
            &["cstr", "--twin", "off", "--policy", "paper"],
            "needs --twin adapt",
        );
        for flag in ["--parallel", "--rebuild-baseline"] {
            refused(
                &["cstr", "--twin", "off", flag],
                &format!("{flag} needs a twin: --twin metrics, monitor or adapt"),
            );
        }
        refused(
            &["cstr", "--twin", "off", "--stop-twin-at", "20"],
            "--stop-twin-at needs a twin",
        );
        refused(
            &["cstr", "--twin", "off", "--baseline", "b.json"],
            "--baseline needs a twin",
        );
        // a stop at or after the end, or before the start, would never happen
        refused(&["cstr", "--stop-twin-at", "7200"], "--duration");
        refused(&["cstr", "--stop-twin-at=-1"], "--stop-twin-at");
        refused(&["cstr", "--stop-twin-at", "NaN"], "--stop-twin-at");
        // the listings take no other flag, and the study none of the single run's
        for argv in [
            &["cstr", "--list-scenarios", "--seed", "3"][..],
            &["cstr", "--list-policies", "--twin", "off"],
            &["cstr", "--list-scenarios", "--list-policies"],
            &["cstr", "--seed", "3", "validate"],
            &["cstr", "--twin", "off", "validate", "--seeds", "2"],
        ] {
            let e = Args::try_parse_from(argv).unwrap_err().to_string();
            assert!(e.contains("cannot be used with"), "{argv:?}: {e}");
        }
        // what does something is accepted
        for argv in [
            &["cstr"][..],
            &[
                "cstr",
                "--twin",
                "adapt",
                "--policy",
                "reident",
                "--parallel",
            ],
            &["cstr", "--parallel", "--stop-twin-at", "20"],
            &[
                "cstr",
                "--twin",
                "monitor",
                "--parallel",
                "--baseline",
                "b.json",
            ],
            &["cstr", "--twin", "metrics", "--rebuild-baseline"],
            &["cstr", "--twin", "off", "--inject-solver-failures", "0.1"],
            &["cstr", "--list-scenarios"],
        ] {
            let a = Args::try_parse_from(argv).unwrap();
            assert!(check_flags(&a).is_ok(), "{argv:?}");
        }
        assert!(Args::try_parse_from(["cstr", "validate", "--seeds", "2"]).is_ok());
    }

    #[test]
    fn validate_takes_a_shard_no_timing_and_the_merge_subcommand() {
        let parse = |argv: &[&str]| match Args::try_parse_from(argv).map(|a| a.command) {
            Ok(Some(Command::Validate(v))) => Ok(v),
            Ok(None) => panic!("no subcommand"),
            Err(e) => Err(e.to_string()),
        };
        let v = parse(&[
            "cstr",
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
        assert!(parse(&["cstr", "validate", "--shard", "4/4"]).is_err());
        let v = parse(&[
            "cstr",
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
            Some(cli::ValidateCommand::Merge(m)) => {
                assert_eq!(m.dirs.len(), 2);
                assert!(m.no_timing);
            }
            None => panic!("no merge"),
        }
        // merge takes no study flag, and needs its parts
        assert!(parse(&["cstr", "validate", "--seeds", "2", "merge", "a", "--out", "m"]).is_err());
        assert!(parse(&["cstr", "validate", "merge", "--out", "m"]).is_err());
        // a shard cannot write the document (only the merge sees the whole study)
        let v = parse(&["cstr", "validate", "--shard", "0/2", "--write-doc"]).unwrap();
        assert!(validate(&v)
            .unwrap_err()
            .to_string()
            .contains("--write-doc"));
    }

    #[test]
    fn validate_refuses_no_seeds_and_a_bad_failure_share() {
        let v = |argv: &[&str]| match Args::try_parse_from(argv).unwrap().command {
            Some(Command::Validate(v)) => validate(&v).unwrap_err().to_string(),
            None => panic!("no subcommand"),
        };
        // `--seeds 0 --seed-start 0` used to underflow a u64
        assert!(
            v(&["cstr", "validate", "--seeds", "0", "--seed-start", "0"])
                .contains("--seeds must be at least 1")
        );
        assert!(
            v(&["cstr", "validate", "--seed-start", "18446744073709551615"])
                .contains("--seed-start")
        );
        assert!(
            v(&["cstr", "validate", "--max-failed-share", "1.5"]).contains("--max-failed-share")
        );
        assert!(v(&["cstr", "validate", "--duration", "0"]).contains("--duration"));
    }
}

//! UAV reference plant: a nonlinear 6-DOF quadrotor (AscTec Hummingbird) flying a figure-eight
//! under faults, flown by a linear MPC on Clarabel with a Kalman filter, watched (and adapted)
//! by the Information Digital Twin. See `examples/uav/README.md`.
//!
//! ```text
//! cargo run --release --example uav -- [--scenario S] [--seed N] [--duration SECONDS] [--out DIR] [--quiet]
//!                                      [--twin off|monitor|adapt] [--policy NAME] [--parallel]
//!                                      [--baseline FILE] [--rebuild-baseline]
//! cargo run --release --example uav -- --list-scenarios
//! cargo run --release --example uav -- --list-policies
//! ```

// The plant modules expose more than this program uses (hooks for other experiments and for
// logging), hence `allow(dead_code)`.
#[allow(dead_code)]
mod attitude;
#[path = "../common/cli.rs"]
mod cli;
mod controller;
#[allow(dead_code)]
mod output;
#[allow(dead_code)]
mod plant;
#[allow(dead_code)]
mod scenario;
#[allow(dead_code)]
mod sensors;
mod twin_setup;
#[allow(dead_code)]
mod wind;

use std::error::Error;
use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use infotwin::report::{health_warnings, Adaptation, Detection, Marker, RunRecorder};
use infotwin::runner::faults::NanMeasurements;
use infotwin::runner::{ClosedLoop, RunnerError};
use infotwin::traits::{Controller, Parameter, PlantError, StateEstimator};
use infotwin::twin::Twin;

use attitude::{Vehicle, VehicleConfig};
use output::{Summary, Timeseries, TimeseriesRow, TwinValues};
use scenario::Scenario;

/// Command line.
#[derive(Parser, Debug, Clone)]
#[command(
    name = "uav",
    about = "Quadrotor reference plant flying a figure-eight under faults",
    args_conflicts_with_subcommands = true
)]
struct Args {
    /// `validate`: the Monte-Carlo validation study (see `validate --help`).
    #[command(subcommand)]
    command: Option<Command>,
    /// Scenario (see --list-scenarios).
    #[arg(long, value_name = "S", default_value = "nominal")]
    scenario: String,
    /// Seed of the wind and sensor noise.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    /// Simulated flight time.
    #[arg(long, value_name = "SECONDS", default_value_t = 60.0)]
    duration: f64,
    /// Output directory [default: out/uav/<scenario>-seed<N>/].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print nothing.
    #[arg(long)]
    quiet: bool,
    /// Print the scenario names, one per line, and exit (alone: no other flag).
    #[arg(long, exclusive = true)]
    list_scenarios: bool,
    /// What the twin does: nothing, watch, or watch and adapt the MPC.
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
    /// else fitted on a nominal fleet and saved here [default: out/uav/fitted_twin.json];
    /// needs a twin.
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
    /// Take the twin out of the loop at this time; the flight goes on unmonitored.
    #[arg(long, value_name = "SECONDS")]
    stop_twin_at: Option<f64>,
}

/// Subcommands.
#[derive(clap::Subcommand, Debug, Clone)]
enum Command {
    /// Seeds × scenarios × severities, every detector scored on the recorded flights, the
    /// adaptation compared in closed loop; writes DIR/validation.json and DIR/validation.md.
    Validate(cli::ValidateArgs),
}

/// What the twin does during a flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum TwinMode {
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
    fn name(self) -> &'static str {
        match self {
            TwinMode::Off => "off",
            TwinMode::Metrics => "metrics",
            TwinMode::Monitor => "monitor",
            TwinMode::Adapt => "adapt",
        }
    }
}

/// Seeds of the injected faults are the flight's seed XOR these, so that they draw apart from
/// the wind and sensor noise.
const NAN_SEED: u64 = 0x6e61_6e00;
/// See [`NAN_SEED`].
const SOLVER_SEED: u64 = 0x736f_6c76;

/// How to fly.
pub struct FlightSetup {
    scenario: Scenario,
    seed: u64,
    duration_s: f64,
    progress: bool,
    /// The twin to run (it comes back in [`Flight::twin`]).
    twin: Option<Twin>,
    /// Adapt with this policy.
    policy: Option<String>,
    parallel: bool,
    /// Injected faults.
    faults: Faults,
    /// Scale of the scenario's fault (1 = as described).
    severity: f64,
    /// Disturbance-observer gain (0: off; the classical adaptive baseline).
    dob_gain: f64,
    /// Switch the disturbance observer on (at [`DOB_GAIN`]) at the twin's first alarm: the
    /// twin-gated offset-free policy.
    dob_on_alarm: bool,
    /// Record every optimizer input and the whitened innovation (for the validation study).
    record: bool,
}

/// Faults injected into the loop's own parts (not the vehicle's).
#[derive(Clone, Copy, Debug, Default)]
pub struct Faults {
    /// Share of MPC solves that fail on purpose.
    solver_failures: f64,
    /// Share of measurements replaced by NaN.
    nan_measurements: f64,
    /// Time at which the twin is taken out of the loop, s.
    stop_twin_at_s: Option<f64>,
}

impl FlightSetup {
    /// A flight without twin, progress or adaptation.
    pub fn bare(scenario: Scenario, seed: u64, duration_s: f64) -> Self {
        FlightSetup {
            scenario,
            seed,
            duration_s,
            progress: false,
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

/// What a flight leaves behind.
struct Flight {
    log: Timeseries,
    diverged_at_s: Option<f64>,
    solver_failures: u64,
    /// Wall time of each `Controller::compute` (the MPC's QP update and solve), µs.
    mpc_us: Vec<f64>,
    /// Wall time of each twin update (all channels: gather, bin, push, read metrics, and the
    /// feedback stage; in parallel mode: queueing the cycle), µs.
    twin_us: Vec<f64>,
    /// Per cycle: the MPC's tracking error (x, y, z) and the acceleration command (x, y, z).
    #[allow(dead_code)] // kept for experiments; the fit works on recordings
    features: Vec<[f64; 6]>,
    /// The twin, back from the flight.
    #[allow(dead_code)]
    twin: Option<Twin>,
    detections: Vec<Detection>,
    adaptations: Vec<Adaptation>,
    alerts: Vec<String>,
    dropped: u64,
    rejected_measurements: u64,
    twin_stopped_at_s: Option<f64>,
    /// Why the twin stopped (`requested`, `panicked`, `stopped`).
    twin_stop_reason: Option<String>,
    /// With `record`: every optimizer input, the action, and the whitened innovation, cycle
    /// after cycle.
    recorded: Recorded,
    /// Total twin time over total controller time.
    overhead_ratio: Option<f64>,
    /// Wall time of each feedback-stage update, µs (0 where not timed).
    feedback_us: Vec<f64>,
    /// The twin's cost against the MPC's, the clock's own cost removed.
    cost: Option<infotwin::report::TwinCost>,
    /// Degenerate-channel warnings from the final window.
    warnings: Vec<String>,
}

/// What a recording flight keeps.
#[derive(Default)]
struct Recorded {
    inputs: Vec<f64>,
    actions: Vec<f64>,
    whitened: Vec<f64>,
}

/// Flies a scenario: the MPC, the Kalman filter and (optionally) the twin with its feedback in
/// the library's closed-loop runner, stepped at 50 Hz.
fn fly(mut setup: FlightSetup) -> Result<Flight, Box<dyn Error>> {
    let (scenario, duration_s, progress) = (setup.scenario, setup.duration_s, setup.progress);
    let reference = scenario.reference();
    let p0 = reference.sample(0.0).p;
    let config = VehicleConfig::default();
    let mass_kg = config.params.mass_kg;
    let estimator =
        controller::TranslationalEstimator::new(&config.params, &config.sensor_noise, p0)?;
    let mpc = controller::TrackingMpc::new(controller::mpc(&config.params)?, mass_kg)
        .with_disturbance_observer(setup.dob_gain);
    let vehicle = NanMeasurements::new(
        Vehicle::new(config, p0, setup.seed),
        setup.faults.nan_measurements,
        setup.seed ^ NAN_SEED,
    )?;
    let mut lp = ClosedLoop::new(
        vehicle,
        estimator,
        mpc,
        Vec::new(),
        controller::CONTROL_DT_S,
    )?;
    // the twin is moved in for the flight and handed back at the end
    let twin = setup.twin.take();
    let names: Vec<String> = twin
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
    if let Some(name) = &setup.policy {
        let fb = twin_setup::feedback(lp.controller())?;
        lp.set_feedback(fb, twin_setup::policy(name, mass_kg)?);
    }
    if setup.parallel {
        lp.go_parallel(256)?;
    }
    lp.controller_mut()
        .mpc_mut()
        .inject_solve_failures(setup.faults.solver_failures, setup.seed ^ SOLVER_SEED)?;
    // one adaptation entry per continuous ramp of a parameter (the feedback stage steps once
    // every FEEDBACK_EVERY cycles)
    let ramp_gap_s = (f64::from(twin_setup::FEEDBACK_EVERY) + 1.5) * controller::CONTROL_DT_S;
    let mut rec = RunRecorder::new(names.clone(), values, ramp_gap_s);
    let mut features = Vec::new();
    let mut recorded = Recorded::default();
    let mut whiten = infotwin::classical::InnovationCusum::new(
        controller::NX,
        0.5,
        f64::INFINITY,
        0.5,
        f64::INFINITY,
    )?;
    let fault_t = scenario.fault_time_s().unwrap_or(f64::INFINITY);

    let mut log = Timeseries::new(names.clone());
    let n = (duration_s / controller::CONTROL_DT_S).round() as usize;
    let mut diverged_at_s = None;
    let mut r = [0.0; controller::NX + controller::NU];
    let mut next_report = 0.0;
    let mut engage_dob = false;
    for k in 0..n {
        let t = k as f64 * controller::CONTROL_DT_S;
        // in the loop or on its thread, the twin stops as if it died; the loop flies on
        if setup.faults.stop_twin_at_s.is_some_and(|at| t >= at) && lp.stop_twin() {
            rec.twin_stopped(t);
        }
        scenario.apply_scaled(t, fault_t, setup.severity, lp.plant_mut().inner_mut());
        let rp = reference.sample(t);
        r[..3].copy_from_slice(&rp.p);
        r[3..6].copy_from_slice(&rp.v);
        r[6..].copy_from_slice(&rp.a);
        // the true state at the start of the cycle, for the log
        let p = lp.plant().inner().state().p;
        let motors = lp.plant().inner().motor_speeds();
        let wind = lp.plant().inner().wind_velocity();
        if engage_dob {
            lp.controller_mut().set_disturbance_observer(DOB_GAIN);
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
        // the twin-gated policy: the observer runs from the cycle after the first alarm
        engage_dob = setup.dob_on_alarm && !rec.detections().is_empty();
        let measured = cycle.estimator_error.is_none();
        if setup.record {
            recorded.inputs.extend_from_slice(cycle.optimizer_inputs);
            recorded.actions.extend_from_slice(cycle.action);
        }
        let e = cycle.optimizer_inputs;
        features.push([
            e[0],
            e[1],
            e[2],
            cycle.action[0],
            cycle.action[1],
            cycle.action[2],
        ]);
        let mut a_cmd = [0.0; 3];
        a_cmd.copy_from_slice(cycle.action);
        log.push(TimeseriesRow {
            t_s: t,
            position: p,
            reference: rp.p,
            tracking_error: plant::norm(&plant::sub(&p, &rp.p)),
            a_cmd,
            motors,
            wind,
            twin: (0..names.len())
                .map(|i| match cycle.twin.get(i) {
                    Some(m) => TwinValues {
                        psi: m.psi,
                        asymmetry: m.asymmetry,
                        memory: m.memory,
                    },
                    // parallel mode: the metrics live on the twin's thread
                    None => TwinValues {
                        psi: f64::NAN,
                        asymmetry: f64::NAN,
                        memory: f64::NAN,
                    },
                })
                .collect(),
        });
        if setup.record {
            let kf = lp.estimator().kalman();
            // the bank's thresholds are infinite: it only whitens (and counts rejections)
            let before = whiten.rejected();
            let _ = whiten.update(kf.innovation(), kf.innovation_covariance());
            if measured && whiten.rejected() == before {
                recorded.whitened.extend_from_slice(whiten.whitened());
            } else {
                recorded.whitened.extend([f64::NAN; controller::NX]);
            }
        }
        if progress && t >= next_report {
            eprint!("\r  t = {t:5.1} s / {duration_s} s");
            next_report += 5.0;
        }
    }
    if progress {
        eprintln!("\r  t = {duration_s:5.1} s / {duration_s} s");
    }
    let dropped = lp.dropped_samples();
    let solver_failures = lp.controller().mpc().solver_failures();
    let twin_stop_reason = lp.twin_stop().map(|s| s.reason.name().to_string());
    let twin = lp.take_twin();
    let warnings = twin
        .as_ref()
        .map(|t| health_warnings(t, 200, setup.seed))
        .unwrap_or_default();
    Ok(Flight {
        log,
        diverged_at_s,
        solver_failures,
        mpc_us: rec.controller_us().to_vec(),
        twin_us: rec.twin_us().to_vec(),
        features,
        twin,
        warnings,
        detections: rec.detections().to_vec(),
        adaptations: rec.adaptations().to_vec(),
        alerts: rec.alerts().to_vec(),
        dropped,
        rejected_measurements: rec.rejected_measurements(),
        twin_stopped_at_s: rec.twin_stopped_at_s(),
        twin_stop_reason,
        recorded,
        overhead_ratio: rec.overhead_ratio(),
        feedback_us: rec.feedback_us().to_vec(),
        cost: rec.cost(),
    })
}

/// The adaptation policy without `--policy`.
const DEFAULT_POLICY: &str = "paper";
/// The baseline file without `--baseline`.
const DEFAULT_BASELINE: &str = "out/uav/fitted_twin.json";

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
        if args.duration.is_finite() && at >= args.duration {
            return Err(format!(
                "--stop-twin-at {at} s is not before the end of the run (--duration {} s): the twin would never be stopped",
                args.duration
            ));
        }
    }
    Ok(())
}

/// Runs the command line: flies, writes the three files, returns the summary.
fn run(args: &Args) -> Result<Summary, Box<dyn Error>> {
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
        return Err(format!("--duration must be positive, got {}", args.duration).into());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/uav/{}-seed{}", scenario.name(), args.seed)));
    std::fs::create_dir_all(&out)?;
    if !args.quiet {
        println!(
            "scenario {} ({}), seed {}, {} s",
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
        twin_setup::policy(policy, VehicleConfig::default().params.mass_kg)?;
    }
    let twin = match args.twin {
        TwinMode::Off => None,
        TwinMode::Metrics | TwinMode::Monitor | TwinMode::Adapt => {
            let file = args
                .baseline
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULT_BASELINE));
            let f = twin_setup::fitted(&file, args.rebuild_baseline, !args.quiet)?;
            Some(if args.twin == TwinMode::Metrics {
                Twin::new(twin_setup::channels_of(&f)?, controller::CONTROL_DT_S)
            } else {
                Twin::from_fitted(&f)?
            })
        }
    };
    let flight = fly(FlightSetup {
        scenario,
        seed: args.seed,
        duration_s: args.duration,
        progress: !args.quiet,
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
    let stats = output::tracking_stats(flight.log.rows(), fault_time_s);
    let summary = Summary {
        scenario: scenario.name().to_string(),
        seed: args.seed,
        duration_s: args.duration,
        fault_time_s,
        controller: format!(
            "linear MPC (Clarabel), 50 Hz, horizon {} steps, Kalman filter; twin {} (channels x, y, z, lag {} cycles, window {}{}{})",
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
        tracking_units: "m".to_string(),
        diverged: flight.diverged_at_s.is_some(),
        diverged_at_s: flight.diverged_at_s,
        solver_failures: flight.solver_failures,
        rejected_measurements: flight.rejected_measurements,
        twin_stopped_at_s: flight.twin_stopped_at_s,
        twin_stop_reason: flight.twin_stop_reason.clone(),
        mpc_solve_us: output::Percentiles::from_samples(&flight.mpc_us),
        twin_update_us: output::Percentiles::from_samples(&flight.twin_us),
        feedback_update_us: output::Percentiles::from_samples(&flight.feedback_us),
        twin_overhead_ratio: flight.overhead_ratio,
        twin_cost: flight.cost,
        detections: flight.detections.clone(),
        adaptations: flight.adaptations.clone(),
        alerts: flight.alerts.clone(),
        warnings: flight.warnings.clone(),
        dropped_twin_samples: flight.dropped,
    };
    output::write_timeseries_csv(&out.join("timeseries.csv"), &flight.log)?;
    infotwin::report::write_json(out.join("summary.json"), &summary)?;
    let markers: Vec<Marker> = summary
        .detections
        .iter()
        .map(Marker::from)
        .chain(summary.adaptations.iter().map(Marker::from))
        .collect();
    output::write_metrics_svg(
        &out.join("metrics.svg"),
        &flight.log,
        fault_time_s,
        &markers,
    )?;
    if !args.quiet {
        let after = summary
            .rmse_tracking_after_fault
            .map_or("-".to_string(), |v| format!("{v:.4}"));
        println!(
            "rmse {:.4} m, after fault {} m, max {:.4} m{}",
            summary.rmse_tracking,
            after,
            summary.max_tracking_error,
            if summary.diverged { ", DIVERGED" } else { "" }
        );
        if args.twin != TwinMode::Off {
            match summary.detections.first() {
                Some(d) => println!(
                    "twin: {} detection(s); first at {:.2} s: channel {}, {} {} (z = {:.1}), cause {}",
                    summary.detections.len(),
                    d.time_s,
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

/// Disturbance-observer gain of the classical adaptive baseline (per cycle: a 1 s time
/// constant at 50 Hz).
const DOB_GAIN: f64 = 0.02;

/// The validation study's safety tube: a position error above this is a state-constraint
/// violation (ten times the nominal RMSE of about 0.02 m).
const TUBE_M: f64 = 0.2;

/// The validation study's view of this example: flights of `duration_s` seconds.
struct UavPlan {
    duration_s: f64,
    spec: infotwin::study::Spec,
}

/// The study's plan of this example.
fn plan(duration_s: f64) -> UavPlan {
    use infotwin::study::{Fault, Features, Spec};
    const NX: usize = controller::NX;
    UavPlan {
        duration_s,
        spec: Spec {
            plant: "uav".into(),
            dt_s: controller::CONTROL_DT_S,
            faults: vec![
                Fault::new("wind-gust", "abrupt", "environment_change"),
                Fault::new("turbulence", "abrupt", "environment_change"),
                Fault::new("payload", "abrupt", "model_mismatch"),
                Fault::new("motor-fault", "abrupt", "model_mismatch"),
                Fault::new("battery-sag", "gradual", "model_mismatch"),
                Fault::new("sensor-degradation", "gradual", "sensor_degradation"),
            ],
            features: vec![
                Features::new("error", &[("x", 0, 0), ("y", 1, 1), ("z", 2, 2)]),
                Features::new(
                    "residual",
                    &[("x", NX + 3, 0), ("y", NX + 4, 1), ("z", NX + 5, 2)],
                ),
            ],
            lag: controller::TWIN_LAG,
            window: controller::TWIN_WINDOW,
            lags: vec![1, 5, 10, 20],
            // the faults start at 20 s
            per_run_learn_s: 18.0,
            tube: TUBE_M,
            error_unit: "m".into(),
        },
    }
}

impl infotwin::study::Plan for UavPlan {
    fn spec(&self) -> &infotwin::study::Spec {
        &self.spec
    }

    fn record(&self, sc: &str, sv: f64, seed: u64) -> Result<infotwin::study::Recorded, String> {
        use infotwin::fit::{Labels, Recording};
        const NX: usize = controller::NX;
        let scenario = Scenario::from_name(sc).ok_or(format!("unknown scenario {sc}"))?;
        let mut setup = FlightSetup::bare(scenario, seed, self.duration_s);
        setup.severity = sv;
        setup.record = true;
        let f = fly(setup).map_err(|e| e.to_string())?;
        let fault = scenario.fault_time_s();
        let rows = f.log.rows();
        let stats = output::tracking_stats(rows, fault);
        let n = rows.len().max(1) as f64;
        let labels = Labels {
            scenario: sc.to_string(),
            severity: sv,
            fault_onset_s: fault,
            cause: None,
            seed: Some(seed),
        };
        let mut recording = Recording::new(
            controller::CONTROL_DT_S,
            2 * NX + 2,
            controller::NU,
            NX,
            labels,
        )
        .map_err(|e| e.to_string())?;
        recording.error = rows.iter().map(|r| r.tracking_error).collect();
        recording.inputs = f.recorded.inputs;
        recording.actions = f.recorded.actions;
        recording.innovations = f.recorded.whitened;
        recording.validate().map_err(|e| e.to_string())?;
        Ok(infotwin::study::Recorded {
            recording,
            outcome: infotwin::study::Outcome {
                diverged: f.diverged_at_s.is_some(),
                rmse_after_fault: stats.rmse_after_fault,
                max_error: stats.max,
                controller_us: f.mpc_us.iter().sum::<f64>() / n,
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
        let mut setup = FlightSetup::bare(scenario, seed, self.duration_s);
        setup.twin = twin;
        match how {
            Adapt::Paper => setup.policy = Some("paper".into()),
            Adapt::Reident => setup.policy = Some("reident".into()),
            Adapt::Gated => setup.dob_on_alarm = true,
            Adapt::Classical => setup.dob_gain = DOB_GAIN,
        }
        let f = fly(setup).map_err(|e| e.to_string())?;
        let stats = output::tracking_stats(f.log.rows(), scenario.fault_time_s());
        Ok(infotwin::study::AdaptOutcome {
            rmse_after_fault: stats.rmse_after_fault,
            max_error: stats.max,
            diverged: f.diverged_at_s.is_some(),
            error: f.log.rows().iter().map(|r| r.tracking_error).collect(),
        })
    }
}

/// `uav validate`.
fn validate(v: &cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>> {
    let ex = cli::Example {
        name: "uav",
        default_duration: 60.0,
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

    #[test]
    fn short_mpc_flight_tracks_the_reference() {
        // a twin without baseline: metrics only
        let mut setup = FlightSetup::bare(Scenario::Nominal, 1, 5.0);
        setup.twin = Some(metrics_twin());
        let f = fly(setup).unwrap();
        assert!(f.twin.is_some() && f.detections.is_empty());
        assert!(f.diverged_at_s.is_none());
        assert_eq!(f.log.rows().len(), 250);
        let max = f
            .log
            .rows()
            .iter()
            .map(|r| r.tracking_error)
            .fold(0.0, f64::max);
        eprintln!("5 s MPC flight: max tracking error {max:.4} m");
        assert_eq!(f.solver_failures, 0);
        assert_eq!(f.mpc_us.len(), 250);
        // the twin's windows filled and produced finite metrics
        let last = f.log.rows().last().unwrap();
        assert_eq!(last.twin.len(), 3);
        assert!(last.twin.iter().all(|m| m.psi.is_finite() && m.psi > 0.0));
        assert!(max < 0.3, "max tracking error {max} m");
    }

    /// A metrics-only twin on fixed edges (no baseline to learn).
    fn metrics_twin() -> Twin {
        let e = vec![-1.0, -0.05, -0.01, 0.01, 0.05, 1.0];
        let a = vec![-6.0, -1.0, -0.2, 0.2, 1.0, 6.0];
        Twin::new(
            twin_setup::channels(&vec![(e, a); 3]).unwrap(),
            controller::CONTROL_DT_S,
        )
    }

    #[test]
    fn injected_faults_are_survived_and_counted() {
        let mut setup = FlightSetup::bare(Scenario::Nominal, 2, 4.0);
        setup.twin = Some(metrics_twin());
        setup.faults = Faults {
            solver_failures: 0.2,
            nan_measurements: 0.1,
            stop_twin_at_s: Some(2.0),
        };
        let f = fly(setup).unwrap();
        assert!(f.diverged_at_s.is_none());
        // 200 cycles: about 40 failed solves and 20 lost measurements
        assert!(
            (20..70).contains(&f.solver_failures),
            "{}",
            f.solver_failures
        );
        assert!(
            (5..40).contains(&f.rejected_measurements),
            "{}",
            f.rejected_measurements
        );
        assert_eq!(f.twin_stopped_at_s, Some(2.0));
        assert!(f.twin.is_none());
        // the twin's columns are NaN once it is gone, finite before
        let rows = f.log.rows();
        assert!(rows[90].twin.iter().all(|m| m.psi.is_finite()));
        assert!(rows[150].twin.iter().all(|m| m.psi.is_nan()));
        let max = rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max);
        assert!(max < 0.3, "max tracking error {max} m");
    }

    #[test]
    fn same_seed_gives_a_byte_identical_timeseries() {
        let dir = std::env::temp_dir().join(format!("uav-determinism-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut files = Vec::new();
        for run in 0..2 {
            let mut setup = FlightSetup::bare(Scenario::Turbulence, 5, 2.0);
            setup.twin = Some(metrics_twin());
            setup.faults = Faults {
                solver_failures: 0.05,
                nan_measurements: 0.01,
                stop_twin_at_s: None,
            };
            let f = fly(setup).unwrap();
            let path = dir.join(format!("timeseries-{run}.csv"));
            output::write_timeseries_csv(&path, &f.log).unwrap();
            files.push(std::fs::read(&path).unwrap());
        }
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(files[0].len() > 10_000);
        assert!(files[0] == files[1], "timeseries.csv differs between runs");
    }

    #[test]
    fn same_seed_same_flight() {
        let a = fly(FlightSetup::bare(Scenario::Turbulence, 3, 1.0)).unwrap();
        let b = fly(FlightSetup::bare(Scenario::Turbulence, 3, 1.0)).unwrap();
        assert_eq!(a.log, b.log);
    }

    #[test]
    fn cli_interface() {
        let a = Args::try_parse_from([
            "uav",
            "--scenario",
            "payload",
            "--seed",
            "7",
            "--duration",
            "5",
            "--out",
            "x",
            "--quiet",
        ])
        .unwrap();
        assert_eq!(
            (a.scenario.as_str(), a.seed, a.duration, a.quiet),
            ("payload", 7, 5.0, true)
        );
        let d = Args::try_parse_from(["uav"]).unwrap();
        assert_eq!(
            (d.scenario.as_str(), d.seed, d.duration, d.out),
            ("nominal", 1, 60.0, None)
        );
        assert!(
            Args::try_parse_from(["uav", "--list-scenarios"])
                .unwrap()
                .list_scenarios
        );
        // every listed policy but the gated one is a parameter policy; the gated one
        // switches the controller instead
        for (name, _) in twin_setup::POLICIES {
            assert_eq!(
                twin_setup::policy(name, 1.0).is_ok(),
                name != twin_setup::GATED,
                "{name}"
            );
        }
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
            &["uav", "--twin", "monitor", "--policy", "reident"],
            "--policy reident needs --twin adapt",
        );
        refused(
            &["uav", "--twin", "metrics", "--policy", "paper"],
            "--policy paper needs --twin adapt",
        );
        refused(
            &["uav", "--twin", "off", "--policy", "paper"],
            "needs --twin adapt",
        );
        for flag in ["--parallel", "--rebuild-baseline"] {
            refused(
                &["uav", "--twin", "off", flag],
                &format!("{flag} needs a twin: --twin metrics, monitor or adapt"),
            );
        }
        refused(
            &["uav", "--twin", "off", "--stop-twin-at", "20"],
            "--stop-twin-at needs a twin",
        );
        refused(
            &["uav", "--twin", "off", "--baseline", "b.json"],
            "--baseline needs a twin",
        );
        // a stop at or after the end, or before the start, would never happen
        refused(&["uav", "--stop-twin-at", "60"], "--duration");
        refused(&["uav", "--stop-twin-at=-1"], "--stop-twin-at");
        refused(&["uav", "--stop-twin-at", "NaN"], "--stop-twin-at");
        // the listings take no other flag, and the study none of the single run's
        for argv in [
            &["uav", "--list-scenarios", "--seed", "3"][..],
            &["uav", "--list-policies", "--twin", "off"],
            &["uav", "--list-scenarios", "--list-policies"],
            &["uav", "--seed", "3", "validate"],
            &["uav", "--twin", "off", "validate", "--seeds", "2"],
        ] {
            let e = Args::try_parse_from(argv).unwrap_err().to_string();
            assert!(e.contains("cannot be used with"), "{argv:?}: {e}");
        }
        // what does something is accepted
        for argv in [
            &["uav"][..],
            &[
                "uav",
                "--twin",
                "adapt",
                "--policy",
                "reident",
                "--parallel",
            ],
            &["uav", "--parallel", "--stop-twin-at", "20"],
            &[
                "uav",
                "--twin",
                "monitor",
                "--parallel",
                "--baseline",
                "b.json",
            ],
            &["uav", "--twin", "metrics", "--rebuild-baseline"],
            &["uav", "--twin", "off", "--inject-solver-failures", "0.1"],
            &["uav", "--list-scenarios"],
        ] {
            let a = Args::try_parse_from(argv).unwrap();
            assert!(check_flags(&a).is_ok(), "{argv:?}");
        }
        assert!(Args::try_parse_from(["uav", "validate", "--seeds", "2"]).is_ok());
    }

    #[test]
    fn validate_takes_a_shard_no_timing_and_the_merge_subcommand() {
        let parse = |argv: &[&str]| match Args::try_parse_from(argv).map(|a| a.command) {
            Ok(Some(Command::Validate(v))) => Ok(v),
            Ok(None) => panic!("no subcommand"),
            Err(e) => Err(e.to_string()),
        };
        let v = parse(&[
            "uav",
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
        assert!(parse(&["uav", "validate", "--shard", "4/4"]).is_err());
        let v = parse(&[
            "uav",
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
        assert!(parse(&["uav", "validate", "--seeds", "2", "merge", "a", "--out", "m"]).is_err());
        assert!(parse(&["uav", "validate", "merge", "--out", "m"]).is_err());
        // a shard cannot write the document (only the merge sees the whole study)
        let v = parse(&["uav", "validate", "--shard", "0/2", "--write-doc"]).unwrap();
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
        assert!(v(&["uav", "validate", "--seeds", "0", "--seed-start", "0"])
            .contains("--seeds must be at least 1"));
        assert!(
            v(&["uav", "validate", "--seed-start", "18446744073709551615"])
                .contains("--seed-start")
        );
        assert!(v(&["uav", "validate", "--max-failed-share", "1.5"]).contains("--max-failed-share"));
        assert!(v(&["uav", "validate", "--duration", "0"]).contains("--duration"));
    }
}

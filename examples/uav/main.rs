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
use infotwin::report::{Adaptation, Detection, Marker};
use infotwin::runner::{ClosedLoop, RunnerError};
use infotwin::traits::{Controller, Parameter, PlantError};
use infotwin::twin::Twin;

use attitude::{Vehicle, VehicleConfig};
use output::{Summary, Timeseries, TimeseriesRow, TwinValues};
use scenario::Scenario;

/// Command line.
#[derive(Parser, Debug, Clone)]
#[command(
    name = "uav",
    about = "Quadrotor reference plant flying a figure-eight under faults"
)]
struct Args {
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
    /// Print the scenario names, one per line, and exit.
    #[arg(long)]
    list_scenarios: bool,
    /// What the twin does: nothing, watch, or watch and adapt the MPC.
    #[arg(long, value_enum, default_value_t = TwinMode::Adapt)]
    twin: TwinMode,
    /// Adaptation policy (see --list-policies).
    #[arg(long, value_name = "NAME", default_value = "paper")]
    policy: String,
    /// Print the policy names, one per line, and exit.
    #[arg(long)]
    list_policies: bool,
    /// Run the twin on its own thread behind a bounded queue.
    #[arg(long)]
    parallel: bool,
    /// The twin's baseline: loaded if present and matching, else learned from a nominal fleet
    /// and saved here.
    #[arg(long, value_name = "FILE", default_value = "out/uav/baseline.json")]
    baseline: PathBuf,
    /// Learn the baseline again even if the file exists.
    #[arg(long)]
    rebuild_baseline: bool,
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
    features: Vec<[f64; 6]>,
    /// The twin, back from the flight.
    twin: Option<Twin>,
    detections: Vec<Detection>,
    adaptations: Vec<Adaptation>,
    alerts: Vec<String>,
    dropped: u64,
    /// Degenerate-channel warnings from the final window.
    warnings: Vec<String>,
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
    let mpc = controller::TrackingMpc::new(controller::mpc(&config.params)?, mass_kg);
    let vehicle = Vehicle::new(config, p0, setup.seed);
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
    let mut detections: Vec<Detection> = Vec::new();
    let mut adaptations: Vec<Adaptation> = Vec::new();
    // time of the last step of each adaptation's ramp
    let mut ramp_end: Vec<f64> = Vec::new();
    let mut alerts: Vec<String> = Vec::new();
    let mut features = Vec::new();

    let mut log = Timeseries::new(names.clone());
    let n = (duration_s / controller::CONTROL_DT_S).round() as usize;
    let (mut mpc_us, mut twin_us) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut diverged_at_s = None;
    let mut r = [0.0; controller::NX + controller::NU];
    let mut next_report = 0.0;
    for k in 0..n {
        let t = k as f64 * controller::CONTROL_DT_S;
        scenario.apply(t, lp.plant_mut());
        let rp = reference.sample(t);
        r[..3].copy_from_slice(&rp.p);
        r[3..6].copy_from_slice(&rp.v);
        r[6..].copy_from_slice(&rp.a);
        // the true state at the start of the cycle, for the log
        let p = lp.plant().state().p;
        let motors = lp.plant().motor_speeds();
        let wind = lp.plant().wind_velocity();
        let cycle = match lp.step(&r) {
            Ok(c) => c,
            Err(RunnerError::Plant(PlantError::Diverged { time_s })) => {
                diverged_at_s = Some(time_s);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        mpc_us.push(cycle.controller_ns as f64 * 1e-3);
        twin_us.push(cycle.twin_ns as f64 * 1e-3);
        let e = cycle.optimizer_inputs;
        features.push([
            e[0],
            e[1],
            e[2],
            cycle.action[0],
            cycle.action[1],
            cycle.action[2],
        ]);
        for d in cycle.detections {
            let dev = d.deviation;
            detections.push(Detection {
                time_s: dev.time_s,
                channel: names.get(dev.channel).cloned().unwrap_or_default(),
                metric: dev.metric.name().to_string(),
                direction: dev.direction.name().to_string(),
                z: dev.z,
                cause: d.cause.name().to_string(),
            });
        }
        for a in cycle.applied {
            let Some(slot) = values.iter_mut().find(|v| v.0 == a.parameter) else {
                continue;
            };
            let from = slot.1;
            slot.1 = a.value;
            // one entry per continuous ramp of a parameter
            let last = adaptations
                .iter()
                .rposition(|x| x.parameter == a.parameter.name());
            match last {
                Some(i) if t - ramp_end[i] <= 2.5 * controller::CONTROL_DT_S => {
                    adaptations[i].to = a.value;
                    ramp_end[i] = t;
                }
                _ => {
                    adaptations.push(Adaptation {
                        time_s: t,
                        parameter: a.parameter.name().to_string(),
                        from,
                        to: a.value,
                    });
                    ramp_end.push(t);
                }
            }
        }
        for a in cycle.alerts {
            alerts.push(a.to_string());
        }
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
    let twin = lp.take_twin();
    let mut warnings = Vec::new();
    if let Some(t) = &twin {
        for h in t.health(200, setup.seed) {
            let name = names.get(h.channel).map_or("?", String::as_str);
            if h.action_determined_by_state {
                warnings.push(format!(
                    "channel {name}: the binned action is a function of the binned state (I(S;A) = H(A)): psi = memory by construction"
                ));
            }
            if h.action_at_null {
                warnings.push(format!(
                    "channel {name}: I(A;S'|S) = {:.4} bits is within its shuffled null (95th percentile {:.4} bits) over the final window: psi is memory plus estimator bias",
                    h.i_a_s_next_given_s, h.null_p95
                ));
            }
        }
    }
    Ok(Flight {
        log,
        diverged_at_s,
        solver_failures,
        mpc_us,
        twin_us,
        features,
        twin,
        warnings,
        detections,
        adaptations,
        alerts,
        dropped,
    })
}

/// Runs the command line: flies, writes the three files, returns the summary.
fn run(args: &Args) -> Result<Summary, Box<dyn Error>> {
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

    if args.twin == TwinMode::Adapt {
        twin_setup::policy(&args.policy, VehicleConfig::default().params.mass_kg)?;
    }
    let twin = match args.twin {
        TwinMode::Off => None,
        TwinMode::Metrics | TwinMode::Monitor | TwinMode::Adapt => {
            let b = twin_setup::baseline(&args.baseline, args.rebuild_baseline, !args.quiet)?;
            let mut t = Twin::new(twin_setup::channels_of(&b)?, controller::CONTROL_DT_S);
            if args.twin != TwinMode::Metrics {
                t.set_baseline(b)?;
            }
            Some(t)
        }
    };
    let flight = fly(FlightSetup {
        scenario,
        seed: args.seed,
        duration_s: args.duration,
        progress: !args.quiet,
        twin,
        policy: (args.twin == TwinMode::Adapt).then(|| args.policy.clone()),
        parallel: args.parallel,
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
            match args.twin {
                TwinMode::Off => "off",
                TwinMode::Metrics => "metrics",
                TwinMode::Monitor => "monitor",
                TwinMode::Adapt => "adapt",
            },
            controller::TWIN_LAG,
            controller::TWIN_WINDOW,
            if args.twin == TwinMode::Adapt { format!(", policy {}", args.policy) } else { String::new() },
            if args.parallel { ", parallel" } else { "" }
        ),
        rmse_tracking: stats.rmse,
        rmse_tracking_after_fault: stats.rmse_after_fault,
        max_tracking_error: stats.max,
        tracking_units: "m".to_string(),
        diverged: flight.diverged_at_s.is_some(),
        diverged_at_s: flight.diverged_at_s,
        solver_failures: flight.solver_failures,
        mpc_solve_us: output::Percentiles::from_samples(&flight.mpc_us),
        twin_update_us: output::Percentiles::from_samples(&flight.twin_us),
        twin_overhead_ratio: overhead_ratio(&flight.twin_us, &flight.mpc_us),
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

/// Total twin time over total controller time (`None` without cycles).
fn overhead_ratio(twin_us: &[f64], mpc_us: &[f64]) -> Option<f64> {
    let mpc: f64 = mpc_us.iter().sum();
    (mpc > 0.0).then(|| twin_us.iter().sum::<f64>() / mpc)
}

fn main() {
    let args = Args::parse();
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
        let e = vec![-1.0, -0.05, -0.01, 0.01, 0.05, 1.0];
        let a = vec![-6.0, -1.0, -0.2, 0.2, 1.0, 6.0];
        let channels = twin_setup::channels(&vec![(e, a); 3]).unwrap();
        let mut setup = FlightSetup::bare(Scenario::Nominal, 1, 5.0);
        setup.twin = Some(Twin::new(channels, controller::CONTROL_DT_S));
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
    }
}

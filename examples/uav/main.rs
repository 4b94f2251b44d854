//! UAV reference plant: a nonlinear 6-DOF quadrotor (AscTec Hummingbird) flying a figure-eight
//! under faults. See `examples/uav/README.md`.
//!
//! ```text
//! cargo run --release --example uav -- [--scenario S] [--seed N] [--duration SECONDS] [--out DIR] [--quiet]
//! cargo run --release --example uav -- --list-scenarios
//! ```
//!
//! For now the outer loop is a PD acceleration controller on the noisy measurements
//! (`a_cmd = a_ref + Kp (p_ref − p̂) + Kd (v_ref − v̂)`); it will be replaced by the MPC, the
//! state estimator and the twin.

// The modules expose more than this placeholder loop uses (hooks for the MPC, the state
// estimator and the twin, and for logging), hence `allow(dead_code)`.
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
#[allow(dead_code)]
mod wind;

use std::error::Error;
use std::path::PathBuf;

use clap::Parser;
use infotwin::runner::{ClosedLoop, RunnerError};
use infotwin::traits::PlantError;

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
}

/// What a flight leaves behind.
struct Flight {
    log: Timeseries,
    diverged_at_s: Option<f64>,
    solver_failures: u64,
    /// Wall time of each `Controller::compute` (the MPC's QP update and solve), µs.
    mpc_us: Vec<f64>,
    /// Wall time of each twin update (all channels: gather, bin, push, read metrics), µs.
    twin_us: Vec<f64>,
}

/// Flies `scenario` for `duration_s` seconds: the MPC, the Kalman filter and the twin's
/// channels in the library's closed-loop runner, stepped at 50 Hz.
fn fly(
    scenario: Scenario,
    seed: u64,
    duration_s: f64,
    progress: bool,
) -> Result<Flight, Box<dyn Error>> {
    let reference = scenario.reference();
    let p0 = reference.sample(0.0).p;
    let config = VehicleConfig::default();
    let estimator =
        controller::TranslationalEstimator::new(&config.params, &config.sensor_noise, p0)?;
    let mpc = controller::TrackingMpc::new(controller::mpc(&config.params)?, config.params.mass_kg);
    let channels = controller::twin_channels()?;
    let names = channels.iter().map(|c| c.name().to_string()).collect();
    let vehicle = Vehicle::new(config, p0, seed);
    let mut lp = ClosedLoop::new(vehicle, estimator, mpc, channels, controller::CONTROL_DT_S)?;

    let mut log = Timeseries::new(names);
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
            twin: cycle
                .twin
                .iter()
                .map(|m| TwinValues {
                    psi: m.psi,
                    asymmetry: m.asymmetry,
                    memory: m.memory,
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
    Ok(Flight {
        log,
        diverged_at_s,
        solver_failures: lp.controller().mpc().solver_failures(),
        mpc_us,
        twin_us,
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

    let flight = fly(scenario, args.seed, args.duration, !args.quiet)?;
    let fault_time_s = scenario.fault_time_s();
    let stats = output::tracking_stats(flight.log.rows(), fault_time_s);
    let summary = Summary {
        scenario: scenario.name().to_string(),
        seed: args.seed,
        duration_s: args.duration,
        fault_time_s,
        controller: format!(
            "linear MPC (Clarabel), 50 Hz, horizon {} steps, Kalman filter; twin channels x, y, z (lag {} cycles, window {})",
            controller::HORIZON,
            controller::TWIN_LAG,
            controller::TWIN_WINDOW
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
        detections: Vec::new(),
        adaptations: Vec::new(),
    };
    output::write_timeseries_csv(&out.join("timeseries.csv"), &flight.log)?;
    infotwin::report::write_json(out.join("summary.json"), &summary)?;
    output::write_metrics_svg(&out.join("metrics.svg"), &flight.log, fault_time_s, &[])?;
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
        let f = fly(Scenario::Nominal, 1, 5.0, false).unwrap();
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
        let a = fly(Scenario::Turbulence, 3, 1.0, false).unwrap();
        let b = fly(Scenario::Turbulence, 3, 1.0, false).unwrap();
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

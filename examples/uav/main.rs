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
use infotwin::traits::{Plant, PlantError};

use attitude::{Vehicle, VehicleConfig};
use output::{Summary, Timeseries, TimeseriesRow};
use scenario::{RefPoint, Scenario};
use sensors::MEASUREMENT_DIM;

/// Outer-loop period, s (50 Hz).
const OUTER_DT_S: f64 = 0.02;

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

/// Placeholder outer controller: PD on position and velocity with acceleration feed-forward.
#[derive(Clone, Copy, Debug)]
struct PdController {
    kp: f64,
    kd: f64,
}

impl Default for PdController {
    /// ω_n = 3 rad/s, ζ = 0.9 per axis.
    fn default() -> Self {
        Self { kp: 9.0, kd: 5.4 }
    }
}

impl PdController {
    /// `y` = measured position, velocity, roll-pitch-yaw.
    fn command(&self, r: &RefPoint, y: &[f64]) -> [f64; 3] {
        let mut a = [0.0; 3];
        for k in 0..3 {
            a[k] = r.a[k] + self.kp * (r.p[k] - y[k]) + self.kd * (r.v[k] - y[3 + k]);
        }
        a
    }
}

/// What a flight leaves behind.
struct Flight {
    log: Timeseries,
    diverged_at_s: Option<f64>,
}

/// Flies `scenario` for `duration_s` seconds.
fn fly(scenario: Scenario, seed: u64, duration_s: f64) -> Result<Flight, Box<dyn Error>> {
    let reference = scenario.reference();
    let mut vehicle = Vehicle::new(VehicleConfig::default(), reference.sample(0.0).p, seed);
    let controller = PdController::default();
    let mut log = Timeseries::new(Vec::new());
    let mut y = [0.0; MEASUREMENT_DIM];
    let mut diverged_at_s = None;
    let n = (duration_s / OUTER_DT_S).round() as usize;
    for k in 0..n {
        let t = k as f64 * OUTER_DT_S;
        scenario.apply(t, &mut vehicle);
        vehicle.measure(&mut y)?;
        let r = reference.sample(t);
        let a_cmd = controller.command(&r, &y);
        let p = vehicle.state().p;
        let e = plant::norm(&plant::sub(&p, &r.p));
        log.push(TimeseriesRow {
            t_s: t,
            position: p,
            reference: r.p,
            tracking_error: e,
            a_cmd,
            motors: vehicle.motor_speeds(),
            wind: vehicle.wind_velocity(),
            twin: Vec::new(),
        });
        match vehicle.step(&a_cmd, OUTER_DT_S) {
            Ok(()) => {}
            Err(PlantError::Diverged { time_s }) => {
                diverged_at_s = Some(time_s);
                break;
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(Flight { log, diverged_at_s })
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

    let flight = fly(scenario, args.seed, args.duration)?;
    let fault_time_s = scenario.fault_time_s();
    let stats = output::tracking_stats(flight.log.rows(), fault_time_s);
    let summary = Summary {
        scenario: scenario.name().to_string(),
        seed: args.seed,
        duration_s: args.duration,
        fault_time_s,
        controller: "pd (placeholder for the MPC)".to_string(),
        rmse_tracking: stats.rmse,
        rmse_tracking_after_fault: stats.rmse_after_fault,
        max_tracking_error: stats.max,
        tracking_units: "m".to_string(),
        diverged: flight.diverged_at_s.is_some(),
        diverged_at_s: flight.diverged_at_s,
        solver_failures: 0,
        mpc_solve_us: output::Percentiles::default(),
        twin_update_us: output::Percentiles::default(),
        twin_overhead_ratio: None,
        detections: Vec::new(),
        adaptations: Vec::new(),
    };
    output::write_timeseries_csv(&out.join("timeseries.csv"), &flight.log)?;
    output::write_summary_json(&out.join("summary.json"), &summary)?;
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
    fn short_pd_flight_tracks_the_reference() {
        let f = fly(Scenario::Nominal, 1, 5.0).unwrap();
        assert!(f.diverged_at_s.is_none());
        assert_eq!(f.log.rows().len(), 250);
        let max = f
            .log
            .rows()
            .iter()
            .map(|r| r.tracking_error)
            .fold(0.0, f64::max);
        eprintln!("5 s PD flight: max tracking error {max:.4} m");
        assert!(max < 0.3, "max tracking error {max} m");
    }

    #[test]
    fn same_seed_same_flight() {
        let a = fly(Scenario::Turbulence, 3, 1.0).unwrap();
        let b = fly(Scenario::Turbulence, 3, 1.0).unwrap();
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

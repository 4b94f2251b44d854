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
//!
//! Wiring into the shared run mode (`../common/run.rs`) and study (`../common/cli.rs`); the
//! twin's channels, fit and policies are in `controller.rs`.

// The plant modules expose more than this program uses (hooks for other experiments and for
// logging), hence `allow(dead_code)`.
#[allow(dead_code)]
mod attitude;
#[path = "../common/cli.rs"]
mod cli;
mod controller;
#[path = "../common/offset_free.rs"]
mod offset_free;
#[allow(dead_code)]
mod output;
#[allow(dead_code)]
mod plant;
#[path = "../common/run.rs"]
mod run;
#[allow(dead_code)]
mod scenario;
#[allow(dead_code)]
mod sensors;
#[cfg(test)]
mod tests;
#[allow(dead_code)]
mod wind;

use std::error::Error;
use std::path::Path;

use infotwin::adapt::{AdaptationPolicy, CauseRoutedPolicy, CauseRoutedSettings, ReidentSettings};
use infotwin::estimate::KalmanFilter;
use infotwin::report::{Marker, ReportError};
use infotwin::runner::Cycle;

use attitude::{Vehicle, VehicleConfig};
use controller::{TrackingMpc, CONTROL_DT_S, NU, NX};
use output::Timeseries;
use run::{Help, RunPlant};
use scenario::Scenario;

/// The quadrotor in the shared run mode.
pub struct Uav;

impl RunPlant for Uav {
    type Plant = Vehicle;
    type Controller = TrackingMpc;
    type Scenario = Scenario;
    /// Position, motor speeds, wind, reference position.
    type Snap = ([f64; 3], [f64; 4], [f64; 3], [f64; 3]);
    type Log = Timeseries;

    const HELP: Help = Help {
        name: "uav",
        about: "Quadrotor reference plant flying a figure-eight under faults",
        seed: "Seed of the wind and sensor noise",
        duration: ("Simulated flight time", "SECONDS", "60"),
        out: "Output directory [default: out/uav/<scenario>-seed<N>/]",
        twin: "What the twin does: nothing, watch, or watch and adapt the MPC",
        baseline: "The fitted twin (edges, baseline, verified thresholds): loaded if present and matching, else fitted on a nominal fleet and saved here [default: out/uav/fitted_twin.json]; needs a twin",
        stop_twin_at: "Take the twin out of the loop at this time; the flight goes on unmonitored",
        validate: "Seeds × scenarios × severities, every detector scored on the recorded flights, the adaptation compared in closed loop; writes DIR/validation.json and DIR/validation.md",
    };
    const UNIT_S: f64 = 1.0;
    const UNIT: &'static str = "s";
    const DT_S: f64 = CONTROL_DT_S;
    const BASE_S: f64 = controller::CONTROL_GRID_S;
    const SIZES: (usize, usize, usize) = (2 * NX + 2, NU, NX);
    /// Per cycle: a 1 s time constant at 50 Hz.
    const DOB_GAIN: f64 = 0.02;
    /// and short against the seconds an adaptation takes; each step it emits makes the MPC
    /// re-derive its QP, so fewer, larger steps (same rate per second) cost the loop less.
    const FEEDBACK_EVERY: u32 = 5;
    const PROGRESS_S: Option<f64> = Some(5.0);
    const VERIFICATION_SEEDS: std::ops::RangeInclusive<u64> = 1021..=1200;
    const FLEET_LENGTH: f64 = 60.0;
    const NOMINAL: Scenario = Scenario::Nominal;

    // scenarios, MPC and Kalman filter through the plant's own accessors
    run::forward!();
    const REIDENT: &'static str =
        "event-triggered re-identification: the twin says when and which, least squares how much";
    fn reident() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
        let mass_kg = VehicleConfig::default().params.mass_kg;
        run::reident(
            controller::DragRegressor { mass_kg },
            ReidentSettings::default(),
        )
    }
    /// No regressor: the drag the re-identification fits is not what a payload or a motor
    /// fault changes; the disturbance observer answers a model mismatch.
    fn cause_routed() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
        Ok(Box::new(CauseRoutedPolicy::new(
            CauseRoutedSettings::default(),
        )?))
    }
    const NOISE_RATE_PER_S: f64 = 1.0;
    const CHANNELS: &'static [(&'static str, usize, usize)] =
        &[("x", 0, 0), ("y", 1, 1), ("z", 2, 2)];
    const RUN_WORD: &'static str = "flights";
    fn controller() -> String {
        format!(
            "linear MPC (Clarabel), 50 Hz, horizon {} steps, Kalman filter",
            controller::HORIZON
        )
    }
    const TWIN: (usize, usize) = (controller::TWIN_LAG, controller::TWIN_WINDOW);
    const ERROR_UNIT: (&'static str, usize) = ("m", 4);
    const TRACKING_UNITS: &'static str = "m";
    const TIME_DECIMALS: usize = 2;

    fn build(
        scenario: Scenario,
        seed: u64,
        dob_gain: f64,
    ) -> Result<(Vehicle, KalmanFilter, TrackingMpc, Option<Vec<f64>>), Box<dyn Error>> {
        let p0 = scenario.reference().sample(0.0).p;
        let config = VehicleConfig::default();
        let mass_kg = config.params.mass_kg;
        let estimator = controller::estimator(&config.params, &config.sensor_noise, p0)?;
        let mpc = TrackingMpc::new(controller::mpc(&config.params)?, mass_kg)
            .with_disturbance_observer(dob_gain)
            .observer_envelope(Self::DOB_GAIN);
        Ok((Vehicle::new(config, p0, seed), estimator, mpc, None))
    }
    fn apply(scenario: Scenario, t_s: f64, severity: f64, plant: &mut Vehicle) {
        let fault_t = scenario.fault_time_s().unwrap_or(f64::INFINITY);
        scenario.apply_scaled(t_s, fault_t, severity, plant);
    }
    fn reference(
        scenario: Scenario,
        t_s: f64,
        plant: &Vehicle,
        _: &TrackingMpc,
        r: &mut Vec<f64>,
    ) -> Self::Snap {
        let rp = scenario.reference().sample(t_s);
        r.clear();
        r.extend(rp.p.iter().chain(&rp.v).chain(&rp.a));
        let p = plant.state().p;
        (p, plant.motor_speeds(), plant.wind_velocity(), rp.p)
    }
    fn new_log(channels: &[String]) -> Result<Timeseries, Box<dyn Error>> {
        Ok(Timeseries::new(channels.to_vec()))
    }
    fn log(
        log: &mut Timeseries,
        t_s: f64,
        snap: Self::Snap,
        cycle: &Cycle<'_>,
        channels: usize,
    ) -> Result<f64, Box<dyn Error>> {
        Ok(output::push_cycle(log, t_s, snap, cycle, channels))
    }
    fn write(
        out: &Path,
        log: &Timeseries,
        _: &[String],
        fault_time_s: Option<f64>,
        markers: &[Marker],
    ) -> Result<(), ReportError> {
        output::write_timeseries_csv(&out.join("timeseries.csv"), log)?;
        output::write_metrics_svg(&out.join("metrics.svg"), log, fault_time_s, markers)
    }
}

/// The validation study's safety tube: a position error above this is a state-constraint
/// violation (ten times the nominal RMSE of about 0.02 m).
const TUBE_M: f64 = 0.2;

/// The study's plan of this example.
fn plan(duration_s: f64) -> run::StudyPlan<Uav> {
    use infotwin::study::{Fault, Features, Spec};
    const NX: usize = controller::NX;
    run::StudyPlan::new(
        duration_s,
        Spec {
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
                )
                .with_innovations(),
            ],
            lag: controller::TWIN_LAG,
            window: controller::TWIN_WINDOW,
            lags: vec![1, 5, 10, 20],
            // the faults start at 20 s
            per_run_learn_s: 18.0,
            tube: TUBE_M,
            error_unit: "m".into(),
        },
    )
}

/// `uav validate`.
fn validate(v: &cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>> {
    let ex = cli::Example {
        name: "uav",
        default_duration: 60.0,
    };
    cli::validate(v, &ex, plan)
}

fn main() {
    run::main::<Uav>(validate);
}

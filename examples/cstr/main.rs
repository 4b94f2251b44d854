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
//!
//! Wiring into the shared run mode (`../common/run.rs`) and study (`../common/cli.rs`); the
//! twin's channels, fit and policies are in `controller.rs`.

#[path = "../common/cli.rs"]
mod cli;
mod controller;
#[path = "../common/offset_free.rs"]
mod offset_free;
mod output;
#[allow(dead_code)]
mod plant;
#[path = "../common/run.rs"]
mod run;
#[allow(dead_code)]
mod scenario;
#[cfg(test)]
mod tests;

use std::error::Error;
use std::path::Path;

use infotwin::adapt::{AdaptationPolicy, ReidentSettings};
use infotwin::estimate::KalmanFilter;
use infotwin::report::{Marker, ReportError, TimeSeries};
use infotwin::runner::Cycle;

use controller::{CstrMpc, CONTROL_DT_S, OPERATING_POINT};
use plant::{Cstr, CstrParams};
use run::{Help, RunPlant};
use scenario::Scenario;

/// The reactor in the shared run mode.
pub struct Reactor;

impl RunPlant for Reactor {
    type Plant = Cstr;
    type Controller = CstrMpc;
    type Scenario = Scenario;
    /// The state `(C_A, T)`, the set point and the concentration's feed-forward at the start
    /// of the cycle.
    type Snap = ([f64; 2], f64, f64);
    type Log = TimeSeries;

    const HELP: Help = Help {
        name: "cstr",
        about: "Exothermic CSTR at its unstable operating point, under faults",
        seed: "Seed of the feed disturbances and the measurement noise",
        duration: (
            "Simulated time, in minutes (the model's own unit; summary.json reports seconds)",
            "MINUTES",
            "120",
        ),
        out: "Output directory [default: out/cstr/<scenario>-seed<N>/]",
        twin: "What the twin does: nothing, compute metrics, watch, or watch and adapt the MPC",
        baseline: "The fitted twin (edges, baseline, verified thresholds): loaded if present and matching, else fitted and saved here [default: out/cstr/fitted_twin.json]; needs a twin",
        stop_twin_at: "Take the twin out of the loop at this time (seconds); the run goes on unmonitored",
        validate: "Seeds × scenarios × severities, every detector scored on the recorded runs, the adaptation compared in closed loop; writes DIR/validation.json and DIR/validation.md",
    };
    const UNIT_S: f64 = 60.0;
    const UNIT: &'static str = "min";
    const DT_S: f64 = CONTROL_DT_S;
    const BASE_S: f64 = controller::CONTROL_GRID_S;
    const SIZES: (usize, usize, usize) = (6, 1, 2);
    /// Per cycle: a 1 min time constant at 3 s.
    const DOB_GAIN: f64 = 0.05;
    /// cut the stage's cost fivefold but its fewer, larger steps (same rate per second) ran the
    /// reactor away under the feed-temperature step (seed 1: RMSE 0.80 → 31.8 K) and worsened
    /// fouling (7.9 → 30.0 K): on this plant the rate limits were tuned for one step per cycle.
    const FEEDBACK_EVERY: u32 = 1;
    const PROGRESS_S: Option<f64> = None;
    const VERIFICATION_SEEDS: std::ops::RangeInclusive<u64> = 1021..=1025;
    const FLEET_LENGTH: f64 = 120.0;
    const NOMINAL: Scenario = Scenario::Nominal;

    // scenarios, MPC and Kalman filter through the plant's own accessors
    run::forward!();
    const REIDENT: &'static str =
        "event-triggered re-identification of the catalyst activity by least squares";
    fn reident() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
        let (activity, settings) = activity_fit();
        run::reident(activity, settings)
    }
    /// The catalyst activity's regressor beside the disturbance observer.
    fn cause_routed() -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
        let (activity, settings) = activity_fit();
        run::cause_routed(activity, settings)
    }
    const NOISE_RATE_PER_S: f64 = 0.02;
    const CHANNELS: &'static [(&'static str, usize, usize)] =
        &[("T", 1, 0), ("CA", 0, 0), ("T_resid", 3, 0)];
    const RUN_WORD: &'static str = "runs";
    fn controller() -> String {
        format!("linear MPC (Clarabel) on the linearisation at (0.5 mol/L, 350 K), 3 s cycle, horizon {} steps, re-linearised Kalman filter", controller::HORIZON)
    }
    const TWIN: (usize, usize) = (controller::TWIN_LAG, controller::TWIN_WINDOW);
    const ERROR_UNIT: (&'static str, usize) = ("K", 3);
    const TRACKING_UNITS: &'static str = "K (reactor temperature)";
    const TIME_DECIMALS: usize = 1;

    fn build(
        _: Scenario,
        seed: u64,
        dob_gain: f64,
    ) -> Result<(Cstr, KalmanFilter, CstrMpc, Option<Vec<f64>>), Box<dyn Error>> {
        let params = CstrParams::default();
        let (ca0, t0, tc0) = OPERATING_POINT;
        let estimator = controller::estimator(params, [ca0, t0], tc0)?;
        let mpc = CstrMpc::new(controller::mpc(&params)?, params)
            .with_disturbance_observer(dob_gain)
            .observer_envelope(Self::DOB_GAIN);
        // the jacket starts at the operating point's coolant temperature
        Ok((
            Cstr::new(params, ca0, t0, tc0, seed),
            estimator,
            mpc,
            Some(vec![tc0]),
        ))
    }
    fn apply(scenario: Scenario, t_s: f64, severity: f64, plant: &mut Cstr) {
        scenario.apply_scaled(t_s, severity, plant);
    }
    fn reference(
        _: Scenario,
        t_s: f64,
        plant: &Cstr,
        ctrl: &CstrMpc,
        r: &mut Vec<f64>,
    ) -> Self::Snap {
        let t_sp = scenario::set_point(t_s);
        r.clear();
        r.push(t_sp);
        (plant.state(), t_sp, ctrl.feed_forward(t_sp).0)
    }
    fn new_log(channels: &[String]) -> Result<TimeSeries, Box<dyn Error>> {
        Ok(output::timeseries(channels)?)
    }
    fn log(
        log: &mut TimeSeries,
        t_s: f64,
        snap: Self::Snap,
        cycle: &Cycle<'_>,
        channels: usize,
    ) -> Result<f64, Box<dyn Error>> {
        Ok(output::push_cycle(log, t_s, snap, cycle, channels)?)
    }
    fn write(
        out: &Path,
        log: &TimeSeries,
        channels: &[String],
        fault_time_s: Option<f64>,
        markers: &[Marker],
    ) -> Result<(), ReportError> {
        log.write_csv(out.join("timeseries.csv"))?;
        output::write_metrics_svg(
            &out.join("metrics.svg"),
            log,
            channels,
            fault_time_s,
            markers,
        )
    }
}

/// The study's plan of this example.
fn plan(duration_min: f64) -> run::StudyPlan<Reactor> {
    use infotwin::study::{Fault, Features, Spec};
    run::StudyPlan::new(
        duration_min,
        Spec {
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
                )
                .with_innovations(),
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
    )
}

/// The validation study's safety tube: a temperature error above this is a state-constraint
/// violation (about ten times the nominal RMSE of 0.34 K).
const TUBE_K: f64 = 3.0;

/// `cstr validate`.
fn validate(v: &cli::ValidateArgs) -> Result<(), Box<dyn Error + Send + Sync>> {
    let ex = cli::Example {
        name: "cstr",
        default_duration: 120.0,
    };
    cli::validate(v, &ex, plan)
}

fn main() {
    run::main::<Reactor>(validate);
}

/// The catalyst activity's regressor and its fit settings (200 equations: 10 min at 3 s).
fn activity_fit() -> (controller::ActivityRegressor, ReidentSettings) {
    let activity = controller::ActivityRegressor {
        params: CstrParams::default(),
    };
    let settings = ReidentSettings {
        capacity: 200,
        ..ReidentSettings::default()
    };
    (activity, settings)
}

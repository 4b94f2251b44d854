//! The twin for the quadrotor: its channels, the fleet baseline, the feedback envelope, and
//! the drag regressor of the re-identification policy.
//!
//! * **Channels** — one per axis (x, y, z): `S` = the axis' position tracking error (the
//!   MPC's optimizer input), `A` = the axis' acceleration command, `S' = S(t + 10 cycles)`
//!   (0.2 s), window 250 cycles (5 s), Miller–Madow. Bin edges are quantiles (6 bins) of a
//!   nominal flight, so that each bin holds about a sixth of nominal operation.
//! * **Fit** — the library's fit (`infotwin::fit`) on nominal flights: edges from seed 1000,
//!   the fleet baseline from seeds 1001–1010, thresholds calibrated to one false alarm per
//!   hour on seeds 1011–1020, then verified on the held-out seeds 1021–1200 (180 one-minute
//!   flights: the 3 h the rule of three asks for at 1/h), which must raise at most 3 merged
//!   alarms. None of these seeds is used for the scenarios' reference runs (seed 1) or the
//!   validation study's. Saved as one fitted-twin JSON file and reused while it matches.

use std::error::Error;
use std::path::Path;

use infotwin::adapt::{
    AdaptationPolicy, Equation, Feedback, FeedbackSettings, PaperPolicy, Regressor,
    ReidentSettings, ReidentificationPolicy,
};
use infotwin::fit::{load_or_fit, FitData, FitOrigin, FitSpec, FittedTwin, Labels, Recording};
use infotwin::metrics::Estimator;
use infotwin::traits::{Controller, Parameter, ParameterSpec};
use infotwin::twin::{ChannelSpec, TwinChannel};
use rayon::prelude::*;

use crate::controller::{CONTROL_DT_S, TWIN_LAG, TWIN_WINDOW};
use crate::scenario::Scenario;

/// Bins per feature.
pub const BINS: u32 = 6;
/// Target false alarms per hour of operation, over all channels and statistics.
pub const FALSE_ALARMS_PER_HOUR: f64 = 1.0;
/// Add-α smoothing of the frozen distribution.
pub const SMOOTHING: f64 = 0.5;
/// Seed of the flight the bin edges are fitted on.
pub const EDGE_SEED: u64 = 1000;
/// Seeds of the flights the baseline is learned on.
pub const LEARN_SEEDS: std::ops::RangeInclusive<u64> = 1001..=1010;
/// Seeds of the flights the thresholds are calibrated on.
pub const CALIBRATION_SEEDS: std::ops::RangeInclusive<u64> = 1011..=1020;
/// Seeds of the held-out flights the thresholds are verified on (3 h of one-minute flights).
pub const VERIFICATION_SEEDS: std::ops::RangeInclusive<u64> = 1021..=1200;
/// Duration of each fleet flight, s.
pub const FLEET_FLIGHT_S: f64 = 60.0;

/// Axis names, in channel order.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// The twin-gated offset-free policy: not a parameter law, the controller's disturbance
/// observer switched on at the twin's first alarm.
pub const GATED: &str = "gated-offset-free";

/// The adaptation policies the example offers.
pub const POLICIES: [(&str, &str); 3] = [
    (
        "paper",
        "the paper's laws, eq. 8-12, with the cost-weight rebalancing",
    ),
    (
        "reident",
        "event-triggered re-identification: the twin says when and which, least squares how much",
    ),
    (
        GATED,
        "the twin times the classical remedy: offset-free MPC (disturbance observer) from the first alarm on",
    ),
];

/// The channel of axis `k`.
fn spec_of(k: usize) -> ChannelSpec {
    ChannelSpec {
        name: AXES[k].to_string(),
        s_features: vec![k],
        a_features: vec![k],
        lag: TWIN_LAG,
        window: TWIN_WINDOW,
        estimator: Estimator::MillerMadow,
    }
}

/// What the library fits: the three axis channels, 6 quantile bins, one false alarm per hour.
pub fn fit_spec() -> FitSpec {
    let mut spec = FitSpec::new(CONTROL_DT_S, (0..3).map(spec_of).collect(), BINS);
    spec.far_per_hour = FALSE_ALARMS_PER_HOUR;
    spec.smoothing = SMOOTHING;
    spec.data_tag = format!(
        "uav nominal {FLEET_FLIGHT_S} s flights: edges seed {EDGE_SEED}, learning {}-{}, calibration {}-{}, verification {}-{}",
        LEARN_SEEDS.start(),
        LEARN_SEEDS.end(),
        CALIBRATION_SEEDS.start(),
        CALIBRATION_SEEDS.end(),
        VERIFICATION_SEEDS.start(),
        VERIFICATION_SEEDS.end()
    );
    spec
}

/// One recorded nominal flight (no twin in the loop).
pub fn record_nominal(seed: u64) -> Result<Recording, String> {
    let mut setup = crate::FlightSetup::bare(Scenario::Nominal, seed, FLEET_FLIGHT_S);
    setup.record = true;
    let f = crate::fly(setup).map_err(|e| format!("nominal flight, seed {seed}: {e}"))?;
    let nx = crate::controller::NX;
    let mut r = Recording::new(
        CONTROL_DT_S,
        2 * nx + 2,
        crate::controller::NU,
        nx,
        Labels::nominal(Some(seed)),
    )
    .map_err(|e| e.to_string())?;
    r.inputs = f.recorded.inputs;
    r.actions = f.recorded.actions;
    r.innovations = f.recorded.whitened;
    r.error = f.log.rows().iter().map(|row| row.tracking_error).collect();
    r.validate().map_err(|e| format!("seed {seed}: {e}"))?;
    Ok(r)
}

/// The nominal flights of the fit, recorded in parallel (each from its own seed).
pub fn fit_data(progress: bool) -> Result<FitData, String> {
    if progress {
        println!(
            "fitting the twin: {} nominal flights of {FLEET_FLIGHT_S} s (edges seed {EDGE_SEED}, learning {}-{}, calibration {}-{}, verification {}-{})",
            1 + LEARN_SEEDS.count() + CALIBRATION_SEEDS.count() + VERIFICATION_SEEDS.count(),
            LEARN_SEEDS.start(),
            LEARN_SEEDS.end(),
            CALIBRATION_SEEDS.start(),
            CALIBRATION_SEEDS.end(),
            VERIFICATION_SEEDS.start(),
            VERIFICATION_SEEDS.end()
        );
    }
    let all = |seeds: Vec<u64>| -> Result<Vec<Recording>, String> {
        seeds.into_par_iter().map(record_nominal).collect()
    };
    Ok(FitData {
        edges: all(vec![EDGE_SEED])?,
        learning: all(LEARN_SEEDS.collect())?,
        calibration: all(CALIBRATION_SEEDS.collect())?,
        verification: all(VERIFICATION_SEEDS.collect())?,
    })
}

/// The fitted twin at `path` if it matches this build's spec, else fitted on the nominal fleet
/// and saved there; says which, and why.
pub fn fitted(path: &Path, refit: bool, progress: bool) -> Result<FittedTwin, Box<dyn Error>> {
    let (f, origin) = load_or_fit(path, &fit_spec(), refit, || fit_data(progress))?;
    if progress {
        match &origin {
            FitOrigin::Loaded => println!("fitted twin: {} (reused)", path.display()),
            FitOrigin::Fitted(why) => println!("fitted twin saved to {} ({why})", path.display()),
        }
        let v = &f.verification;
        println!(
            "twin fitted on {} flights; thresholds verified on {} held-out flights ({:.2} h): factor {:.3}, {} merged false alarms ({} allowed at {} per hour; {} before the factor)",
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

/// The channels, from per-axis `(S edges, A edges)`.
#[cfg_attr(not(test), allow(dead_code))] // the tests build a metrics-only twin on fixed edges
pub fn channels(edges: &[(Vec<f64>, Vec<f64>)]) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let mut out = Vec::new();
    for (k, (s, a)) in edges.iter().enumerate() {
        out.push(TwinChannel::from_edges(
            spec_of(k),
            vec![s.clone()],
            vec![a.clone()],
        )?);
    }
    Ok(out)
}

/// The channels of a fitted twin, without its baseline (a metrics-only twin).
pub fn channels_of(f: &FittedTwin) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let mut out = Vec::new();
    for c in &f.channels {
        out.push(TwinChannel::from_edges(
            c.spec(),
            c.edges.s.clone(),
            c.edges.a.clone(),
        )?);
    }
    Ok(out)
}

/// The envelopes the feedback stage enforces: the MPC's adjustable parameters and the Kalman
/// filter's process-noise scale (eq. 12). The sampling time (eq. 11) is not adapted: the runner
/// keeps a fixed 50 Hz cycle. The stage runs on a 0.1 s clock ([`FEEDBACK_EVERY`] cycles) and
/// at once when an alarm is raised or clears.
pub fn feedback(ctrl: &dyn Controller) -> Result<Feedback, Box<dyn Error>> {
    let mut specs: Vec<ParameterSpec> = ctrl.parameters().to_vec();
    specs.push(ParameterSpec {
        parameter: Parameter::EstimatorNoiseScale,
        nominal: 1.0,
        min: 0.5,
        max: 4.0,
        max_rate_per_s: 1.0,
    });
    let settings = FeedbackSettings {
        update_every: FEEDBACK_EVERY,
        ..FeedbackSettings::default()
    };
    Ok(Feedback::new(&specs, settings)?)
}

/// Cycles between full updates of the feedback stage: 0.1 s at 50 Hz, a tenth of the hold time
/// and short against the seconds an adaptation takes; each step it emits makes the MPC
/// re-derive its QP, so fewer, larger steps (same rate per second) cost the loop less.
pub const FEEDBACK_EVERY: u32 = 5;

/// Drag seen through the translational model: per axis i,
/// `v⁺ − v − Ts·u = −Ts·(e_i/m)·v · c` (first order in `Ts`), one equation `y = c·φ` per axis.
#[derive(Clone, Copy, Debug)]
pub struct DragRegressor {
    /// Nominal mass, kg.
    pub mass_kg: f64,
}

impl Regressor for DragRegressor {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }

    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if x.len() < 6 || x_next.len() < 6 || u.len() < 3 {
            return;
        }
        let axis = [1.0, 1.0, 2.0];
        for i in 0..3 {
            let v = x[3 + i];
            sink(Equation {
                phi: -CONTROL_DT_S * axis[i] / self.mass_kg * v,
                y: x_next[3 + i] - v - CONTROL_DT_S * u[i],
            });
        }
    }
}

/// The policy named `name`.
pub fn policy(
    name: &str,
    mass_kg: f64,
) -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
    match name {
        "paper" => Ok(Box::new(PaperPolicy::default())),
        "reident" => Ok(Box::new(ReidentificationPolicy::new(
            Box::new(DragRegressor { mass_kg }) as Box<dyn Regressor + Send>,
            ReidentSettings::default(),
        )?)),
        GATED => {
            Err(format!("'{GATED}' switches the controller, it is not a parameter policy").into())
        }
        other => {
            let names: Vec<&str> = POLICIES.iter().map(|p| p.0).collect();
            Err(format!("unknown policy '{other}'; one of: {}", names.join(", ")).into())
        }
    }
}

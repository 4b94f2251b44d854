//! The twin for the reactor: channels, the fleet baseline, the feedback envelope, and the
//! catalyst-activity regressor of the re-identification policy.
//!
//! * **Channels** — `T`: `S` = the temperature tracking error (the MPC's optimizer input),
//!   `A` = the coolant temperature; `CA`: the concentration error and the coolant;
//!   `T_resid`: the MPC's one-step prediction residual of `T` (what its model failed to
//!   predict) and the coolant. `S' = S(t + 5 cycles)` (15 s), window 200 cycles (10 min),
//!   Miller–Madow, 6 quantile bins per feature from a nominal run.
//! * **Fit** — the library's fit (`infotwin::fit`) on nominal runs: edges from seed 1000,
//!   distribution and metric statistics from seeds 1001–1010, thresholds for one false alarm
//!   per hour from seeds 1011–1020, verified on the held-out seeds 1021–1025 (five two-hour
//!   runs: 10 h, above the 3 h the rule of three asks for at 1/h). None of them is a
//!   scenario's reference seed. Saved as one fitted-twin JSON file and reused while it
//!   matches.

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

use crate::controller::{CONTROL_DT_S, TWIN_LAG, TWIN_WINDOW};
use crate::plant::CstrParams;
use crate::scenario::Scenario;

/// Bins per feature.
pub const BINS: u32 = 6;
/// Target false alarms per hour, over all channels and statistics.
pub const FALSE_ALARMS_PER_HOUR: f64 = 1.0;
/// Add-α smoothing of the frozen distribution.
pub const SMOOTHING: f64 = 0.5;
/// Seed of the run the bin edges are fitted on.
pub const EDGE_SEED: u64 = 1000;
/// Seeds of the runs the baseline is learned on.
pub const LEARN_SEEDS: std::ops::RangeInclusive<u64> = 1001..=1010;
/// Seeds of the runs the thresholds are calibrated on.
pub const CALIBRATION_SEEDS: std::ops::RangeInclusive<u64> = 1011..=1020;
/// Seeds of the held-out runs the thresholds are verified on.
pub const VERIFICATION_SEEDS: std::ops::RangeInclusive<u64> = 1021..=1025;
/// Length of each fleet run, min.
pub const FLEET_RUN_MIN: f64 = 120.0;

/// Channels: name and the optimizer input each watches (the action is always the coolant).
pub const CHANNELS: [(&str, usize); 3] = [("T", 1), ("CA", 0), ("T_resid", 3)];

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
        "event-triggered re-identification of the catalyst activity by least squares",
    ),
    (
        GATED,
        "the twin times the classical remedy: offset-free MPC (disturbance observer) from the first alarm on",
    ),
];

/// The channel `i` of [`CHANNELS`].
fn spec_of(i: usize) -> ChannelSpec {
    let (name, feature) = CHANNELS[i];
    ChannelSpec {
        name: name.to_string(),
        s_features: vec![feature],
        a_features: vec![0],
        lag: TWIN_LAG,
        window: TWIN_WINDOW,
        estimator: Estimator::MillerMadow,
    }
}

/// The channels, from per-channel `(S edges, A edges)`.
#[cfg_attr(not(test), allow(dead_code))] // the tests build a metrics-only twin on fixed edges
pub fn channels(edges: &[(Vec<f64>, Vec<f64>)]) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let mut out = Vec::new();
    for (i, (s, a)) in edges.iter().enumerate().take(CHANNELS.len()) {
        out.push(TwinChannel::from_edges(
            spec_of(i),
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

/// What the library fits: the three channels, 6 quantile bins, one false alarm per hour.
pub fn fit_spec() -> FitSpec {
    let mut spec = FitSpec::new(
        CONTROL_DT_S,
        (0..CHANNELS.len()).map(spec_of).collect(),
        BINS,
    );
    spec.far_per_hour = FALSE_ALARMS_PER_HOUR;
    spec.smoothing = SMOOTHING;
    spec.data_tag = format!(
        "cstr nominal {FLEET_RUN_MIN} min runs: edges seed {EDGE_SEED}, learning {}-{}, calibration {}-{}, verification {}-{}",
        LEARN_SEEDS.start(),
        LEARN_SEEDS.end(),
        CALIBRATION_SEEDS.start(),
        CALIBRATION_SEEDS.end(),
        VERIFICATION_SEEDS.start(),
        VERIFICATION_SEEDS.end()
    );
    spec
}

/// One recorded nominal run (no twin in the loop).
pub fn record_nominal(seed: u64) -> Result<Recording, String> {
    let mut setup = crate::RunSetup::bare(Scenario::Nominal, seed, FLEET_RUN_MIN);
    setup.record = true;
    let r = crate::fly(setup).map_err(|e| format!("nominal run, seed {seed}: {e}"))?;
    let mut rec = Recording::new(CONTROL_DT_S, 6, 1, 2, Labels::nominal(Some(seed)))
        .map_err(|e| e.to_string())?;
    let [inputs, actions, whitened] = r.recorded;
    rec.inputs = inputs;
    rec.actions = actions;
    rec.innovations = whitened;
    rec.error = r.errors.iter().map(|e| e.1).collect();
    rec.validate().map_err(|e| format!("seed {seed}: {e}"))?;
    Ok(rec)
}

/// The nominal runs of the fit.
pub fn fit_data(progress: bool) -> Result<FitData, String> {
    if progress {
        println!(
            "fitting the twin: edges from seed {EDGE_SEED}, baseline from seeds {}-{}, thresholds from seeds {}-{}, verified on seeds {}-{}",
            LEARN_SEEDS.start(),
            LEARN_SEEDS.end(),
            CALIBRATION_SEEDS.start(),
            CALIBRATION_SEEDS.end(),
            VERIFICATION_SEEDS.start(),
            VERIFICATION_SEEDS.end()
        );
    }
    let all = |seeds: std::ops::RangeInclusive<u64>| -> Result<Vec<Recording>, String> {
        seeds.map(record_nominal).collect()
    };
    Ok(FitData {
        edges: all(EDGE_SEED..=EDGE_SEED)?,
        learning: all(LEARN_SEEDS)?,
        calibration: all(CALIBRATION_SEEDS)?,
        verification: all(VERIFICATION_SEEDS)?,
    })
}

/// The fitted twin at `path` if it matches this build's spec, else fitted on the nominal runs
/// and saved there; says which, and why.
pub fn fitted(path: &Path, refit: bool, progress: bool) -> Result<FittedTwin, Box<dyn Error>> {
    let (f, origin) = load_or_fit(path, &fit_spec(), refit, || fit_data(progress))?;
    if progress {
        match &origin {
            FitOrigin::Loaded => println!("fitted twin: {} (reused)", path.display()),
            FitOrigin::Fitted(why) => {
                println!("fitted twin saved to {} ({why})", path.display())
            }
        }
        let v = &f.verification;
        println!(
            "twin fitted on {} runs; thresholds verified on {} held-out runs ({:.1} h): factor {:.3}, {} merged false alarms ({} allowed; {} before the factor)",
            f.learning.runs, v.runs, v.hours, v.factor, v.alarms, v.allowed_alarms, v.alarms_at_calibration
        );
    }
    Ok(f)
}

/// The envelopes the feedback stage enforces: the MPC's parameters and the filter's
/// process-noise scale (eq. 12). The sampling time (eq. 11) is not adapted: the runner keeps
/// a fixed 3 s cycle. The stage runs every cycle ([`FEEDBACK_EVERY`]).
pub fn feedback(ctrl: &dyn Controller) -> Result<Feedback, Box<dyn Error>> {
    let mut specs: Vec<ParameterSpec> = ctrl.parameters().to_vec();
    specs.push(ParameterSpec {
        parameter: Parameter::EstimatorNoiseScale,
        nominal: 1.0,
        min: 0.5,
        max: 4.0,
        max_rate_per_s: 0.02,
    });
    let settings = FeedbackSettings {
        update_every: FEEDBACK_EVERY,
        ..FeedbackSettings::default()
    };
    Ok(Feedback::new(&specs, settings)?)
}

/// Cycles between full updates of the feedback stage: 1, every 3 s cycle. A 15 s clock (5)
/// cut the stage's cost fivefold but its fewer, larger steps (same rate per second) ran the
/// reactor away under the feed-temperature step (seed 1: RMSE 0.80 → 31.8 K) and worsened
/// fouling (7.9 → 30.0 K): on this plant the rate limits were tuned for one step per cycle.
pub const FEEDBACK_EVERY: u32 = 1;

/// The catalyst activity seen through the concentration balance: over one cycle (trapezoid),
/// `ΔC_A/Δt − q/V (C_Af − C̄_A) = α · (−k̄ C_A)` with `k` at the nominal `k₀`.
#[derive(Clone, Copy, Debug)]
pub struct ActivityRegressor {
    /// Nominal constants.
    pub params: CstrParams,
}

impl Regressor for ActivityRegressor {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }

    fn equations(&self, x: &[f64], _u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if x.len() < 2 || x_next.len() < 2 {
            return;
        }
        let p = &self.params;
        let dt_min = CONTROL_DT_S / 60.0;
        let ca_mean = 0.5 * (x[0] + x_next[0]);
        let r = 0.5 * (p.k(x[1]) * x[0] + p.k(x_next[1]) * x_next[0]);
        sink(Equation {
            phi: -r,
            y: (x_next[0] - x[0]) / dt_min - p.q / p.v * (p.caf - ca_mean),
        });
    }
}

/// The policy named `name`.
pub fn policy(name: &str) -> Result<Box<dyn AdaptationPolicy + Send>, Box<dyn Error>> {
    match name {
        "paper" => Ok(Box::new(PaperPolicy::default())),
        "reident" => Ok(Box::new(ReidentificationPolicy::new(
            Box::new(ActivityRegressor {
                params: CstrParams::default(),
            }) as Box<dyn Regressor + Send>,
            ReidentSettings {
                capacity: 200,
                ..ReidentSettings::default()
            },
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

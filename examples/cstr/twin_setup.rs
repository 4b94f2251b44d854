//! The twin for the reactor: channels, the fleet baseline, the feedback envelope, and the
//! catalyst-activity regressor of the re-identification policy.
//!
//! * **Channels** — `T`: `S` = the temperature tracking error (the MPC's optimizer input),
//!   `A` = the coolant temperature; `CA`: the concentration error and the coolant;
//!   `T_resid`: the MPC's one-step prediction residual of `T` (what its model failed to
//!   predict) and the coolant. `S' = S(t + 5 cycles)` (15 s), window 200 cycles (10 min),
//!   Miller–Madow, 6 quantile bins per feature from a nominal run.
//! * **Baseline** — pooled over nominal runs: edges from seed 1000, distribution and metric
//!   statistics from seeds 1001–1010, thresholds for one false alarm per hour from seeds
//!   1011–1020 (none of them is a scenario's reference seed). Saved as JSON and reused while it
//!   fits.

use std::error::Error;
use std::path::Path;

use infotwin::adapt::{
    AdaptationPolicy, Equation, Feedback, FeedbackSettings, PaperPolicy, Regressor,
    ReidentSettings, ReidentificationPolicy,
};
use infotwin::discretize::NonUniform;
use infotwin::metrics::Estimator;
use infotwin::traits::{Controller, Parameter, ParameterSpec};
use infotwin::twin::{Baseline, ChannelSpec, Twin, TwinChannel};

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

/// The channels, from per-channel `(S edges, A edges)`.
pub fn channels(edges: &[(Vec<f64>, Vec<f64>)]) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let mut out = Vec::new();
    for (&(name, feature), (s, a)) in CHANNELS.iter().zip(edges) {
        let spec = ChannelSpec {
            name: name.to_string(),
            s_features: vec![feature],
            a_features: vec![0],
            lag: TWIN_LAG,
            window: TWIN_WINDOW,
            estimator: Estimator::MillerMadow,
        };
        out.push(TwinChannel::from_edges(
            spec,
            vec![s.clone()],
            vec![a.clone()],
        )?);
    }
    Ok(out)
}

/// The channels a saved baseline was learned with.
pub fn channels_of(baseline: &Baseline) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let e: Vec<(Vec<f64>, Vec<f64>)> = baseline
        .channels
        .iter()
        .map(|c| {
            (
                c.s_edges.first().cloned().unwrap_or_default(),
                c.a_edges.first().cloned().unwrap_or_default(),
            )
        })
        .collect();
    channels(&e)
}

/// Loads the baseline at `path` if it fits this build's channels, else learns one from the
/// nominal fleet and saves it there.
pub fn baseline(path: &Path, rebuild: bool, progress: bool) -> Result<Baseline, Box<dyn Error>> {
    if !rebuild {
        if let Ok(text) = std::fs::read_to_string(path) {
            if let Ok(b) = serde_json::from_str::<Baseline>(&text) {
                let fits = channels_of(&b)
                    .ok()
                    .map(|c| Twin::new(c, CONTROL_DT_S))
                    .is_some_and(|mut t| {
                        b.dt_s == CONTROL_DT_S && t.set_baseline(b.clone()).is_ok()
                    });
                if fits {
                    if progress {
                        println!(
                            "baseline: {} (pooled over {} nominal runs)",
                            path.display(),
                            b.runs
                        );
                    }
                    return Ok(b);
                }
            }
            if progress {
                println!(
                    "baseline {} does not fit this build: learning a new one",
                    path.display()
                );
            }
        }
    }
    if progress {
        println!(
            "learning the twin's baseline: edges from seed {EDGE_SEED}, baseline from seeds {}-{}, thresholds from seeds {}-{}",
            LEARN_SEEDS.start(),
            LEARN_SEEDS.end(),
            CALIBRATION_SEEDS.start(),
            CALIBRATION_SEEDS.end()
        );
    }
    let probe = crate::fly(crate::RunSetup::bare(
        Scenario::Nominal,
        EDGE_SEED,
        FLEET_RUN_MIN,
    ))?;
    let mut edges = Vec::new();
    for &(_, feature) in &CHANNELS {
        let s: Vec<f64> = probe.features.iter().map(|f| f[feature]).collect();
        let a: Vec<f64> = probe.features.iter().map(|f| f[6]).collect();
        edges.push((
            NonUniform::from_quantiles(&s, BINS)?.edges().to_vec(),
            NonUniform::from_quantiles(&a, BINS)?.edges().to_vec(),
        ));
    }
    let mut twin = Twin::new(channels(&edges)?, CONTROL_DT_S);
    let fleet =
        |mut twin: Twin, seeds: std::ops::RangeInclusive<u64>| -> Result<Twin, Box<dyn Error>> {
            for seed in seeds {
                let mut setup = crate::RunSetup::bare(Scenario::Nominal, seed, FLEET_RUN_MIN);
                setup.twin = Some(twin);
                twin = crate::fly(setup)?
                    .twin
                    .ok_or("the twin was lost during a fleet run")?;
                twin.end_run();
            }
            Ok(twin)
        };
    twin.start_learning();
    twin = fleet(twin, LEARN_SEEDS)?;
    twin.finish_learning(SMOOTHING)?;
    twin.start_calibration()?;
    twin = fleet(twin, CALIBRATION_SEEDS)?;
    let b = twin.finish_calibration(FALSE_ALARMS_PER_HOUR)?.clone();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    infotwin::report::write_json(path, &b)?;
    if progress {
        println!(
            "baseline learned from {} runs, saved to {}",
            b.runs,
            path.display()
        );
    }
    Ok(b)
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

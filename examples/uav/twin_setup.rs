//! The twin for the quadrotor: its channels, the fleet baseline, the feedback envelope, and
//! the drag regressor of the re-identification policy.
//!
//! * **Channels** — one per axis (x, y, z): `S` = the axis' position tracking error (the
//!   MPC's optimizer input), `A` = the axis' acceleration command, `S' = S(t + 10 cycles)`
//!   (0.2 s), window 250 cycles (5 s), Miller–Madow. Bin edges are quantiles (6 bins) of a
//!   nominal flight, so that each bin holds about a sixth of nominal operation.
//! * **Baseline** — pooled over a fleet of nominal flights: edges from seed 1000, the
//!   distribution and metric statistics from seeds 1001–1010, thresholds calibrated to one
//!   false alarm per hour on seeds 1011–1020. None of these seeds is used for the scenarios'
//!   reference runs (seed 1). Saved as JSON and reused while its layout matches.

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

/// Quantile edges of one feature.
fn edges(values: &[f64]) -> Result<Vec<f64>, Box<dyn Error>> {
    Ok(NonUniform::from_quantiles(values, BINS)?.edges().to_vec())
}

/// The channels, from per-axis `(S edges, A edges)`.
pub fn channels(edges: &[(Vec<f64>, Vec<f64>)]) -> Result<Vec<TwinChannel>, Box<dyn Error>> {
    let mut out = Vec::new();
    for (k, (s, a)) in edges.iter().enumerate() {
        let spec = ChannelSpec {
            name: AXES[k].to_string(),
            s_features: vec![k],
            a_features: vec![k],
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

/// Loads the baseline at `path` if it exists and fits this build's channels, else learns a new
/// one from the nominal fleet and saves it there.
pub fn baseline(path: &Path, rebuild: bool, progress: bool) -> Result<Baseline, Box<dyn Error>> {
    if !rebuild && path.exists() {
        let text = std::fs::read_to_string(path)?;
        match serde_json::from_str::<Baseline>(&text) {
            Ok(b) => {
                let mut probe = Twin::new(channels_of(&b)?, CONTROL_DT_S);
                if b.dt_s == CONTROL_DT_S && probe.set_baseline(b.clone()).is_ok() {
                    if progress {
                        println!(
                            "baseline: {} (pooled over {} nominal flights)",
                            path.display(),
                            b.runs
                        );
                    }
                    return Ok(b);
                }
                if progress {
                    println!(
                        "baseline {} does not fit this build: learning a new one",
                        path.display()
                    );
                }
            }
            Err(e) => {
                if progress {
                    println!(
                        "baseline {} unreadable ({e}): learning a new one",
                        path.display()
                    );
                }
            }
        }
    }
    let b = learn(progress)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    infotwin::report::write_json(path, &b)?;
    if progress {
        println!("baseline saved to {}", path.display());
    }
    Ok(b)
}

/// Learns the fleet baseline (about 21 one-minute nominal flights).
pub fn learn(progress: bool) -> Result<Baseline, Box<dyn Error>> {
    let say = |m: String| {
        if progress {
            println!("{m}");
        }
    };
    say(format!(
        "learning the twin's baseline: edges from seed {EDGE_SEED}, baseline from seeds {}-{}, thresholds from seeds {}-{}",
        LEARN_SEEDS.start(),
        LEARN_SEEDS.end(),
        CALIBRATION_SEEDS.start(),
        CALIBRATION_SEEDS.end()
    ));
    let probe = crate::fly(crate::FlightSetup::bare(
        Scenario::Nominal,
        EDGE_SEED,
        FLEET_FLIGHT_S,
    ))?;
    let mut per_axis = Vec::new();
    for k in 0..3 {
        let s: Vec<f64> = probe.features.iter().map(|f| f[k]).collect();
        let a: Vec<f64> = probe.features.iter().map(|f| f[3 + k]).collect();
        per_axis.push((edges(&s)?, edges(&a)?));
    }
    let mut twin = Twin::new(channels(&per_axis)?, CONTROL_DT_S);
    twin.start_learning();
    for seed in LEARN_SEEDS {
        let mut setup = crate::FlightSetup::bare(Scenario::Nominal, seed, FLEET_FLIGHT_S);
        setup.twin = Some(twin);
        let flight = crate::fly(setup)?;
        twin = flight
            .twin
            .ok_or("the twin was lost during a learning flight")?;
        twin.end_run();
    }
    twin.finish_learning(SMOOTHING)?;
    twin.start_calibration()?;
    for seed in CALIBRATION_SEEDS {
        let mut setup = crate::FlightSetup::bare(Scenario::Nominal, seed, FLEET_FLIGHT_S);
        setup.twin = Some(twin);
        let flight = crate::fly(setup)?;
        twin = flight
            .twin
            .ok_or("the twin was lost during a calibration flight")?;
        twin.end_run();
    }
    let b = twin.finish_calibration(FALSE_ALARMS_PER_HOUR)?.clone();
    say(format!("baseline learned from {} flights", b.runs));
    Ok(b)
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

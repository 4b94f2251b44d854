//! Your own plant and controller, watched by the twin: a PI level controller on a
//! gravity-drained water tank. Fit the twin on nominal runs, check its false-alarm rate on
//! held-out runs, watch pump-wear faults, score them. The last line printed is a JSON summary:
//! `cargo run --release --example own_controller`
use std::error::Error;
use std::ops::Range;

use infotwin::estimate::PassThrough;
use infotwin::fit::{self, FitData, FitSpec, FittedTwin, Labels, Recording};
use infotwin::metrics::EntropyEstimator;
use infotwin::runner::{ClosedLoop, Cycle};
use infotwin::score::{self, RunScore, TwinAlarms};
use infotwin::traits::{ControlReport, ControlResult, Controller, Plant, PlantError};
use infotwin::twin::{ChannelSpec, Twin};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

type Res<T> = Result<T, Box<dyn Error>>;

const DT_S: f64 = 0.1; // control period
const RUN_S: f64 = 600.0; // every run lasts 10 min
const CYCLES: u64 = (RUN_S / DT_S) as u64;
const H_REF: f64 = 0.5; // level set-point, m
const ONSET_S: f64 = 300.0; // a fault run's pump loses 40 % of its gain here
const DEADLINE_S: f64 = 60.0; // an alarm counts as a detection up to this long after the onset
const GAP_S: f64 = 10.0; // alarms closer than this are one event, in the fit and the scores
const AREA: f64 = 0.01; // tank cross-section, m²
const OUTLET: f64 = 5e-5; // outlet cross-section, m²
const K_PUMP: f64 = 5e-5; // pump gain, m³/s per V
const KP: f64 = 20.0; // proportional gain, V/m
const KI: f64 = 1.0; // integral gain, V/(m·s)

/// The plant: AREA·dh/dt = gain·K_PUMP·u − OUTLET·sqrt(2 g h) + q, with q an inflow
/// disturbance (Ornstein–Uhlenbeck, 20 s) and the level measured with 2 mm of noise.
struct Tank {
    h: f64,
    q: f64,
    t: f64,
    gain: f64,
    rng: ChaCha8Rng,
}

impl Plant for Tank {
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, u: &[f64], dt_s: f64) -> Result<(), PlantError> {
        let w: f64 = StandardNormal.sample(&mut self.rng);
        self.q += -self.q * dt_s / 20.0 + 3e-6 * (dt_s / 10.0).sqrt() * w;
        let inflow = self.gain * K_PUMP * u[0].clamp(0.0, 10.0) + self.q;
        self.h = (self.h + dt_s / AREA * (inflow - OUTLET * (19.62 * self.h).sqrt())).max(0.0);
        self.t += dt_s;
        Ok(())
    }
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        let v: f64 = StandardNormal.sample(&mut self.rng);
        y[0] = self.h + 0.002 * v;
        Ok(())
    }
}

/// The controller: u = u_hold(h_ref) + KP·e + KI·∫e dt on e = h_ref − h, clamped to the pump's
/// 0..10 V (the integral holds while clamped). Its optimizer inputs, the twin's S: e and ∫e dt.
#[derive(Default)]
struct Pi {
    e: f64,
    integral: f64,
}

impl Controller for Pi {
    fn state_dim(&self) -> usize {
        1
    }
    fn reference_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn compute(&mut self, x: &[f64], r: &[f64], u: &mut [f64]) -> ControlResult {
        self.e = r[0] - x[0];
        let hold = OUTLET * (19.62 * r[0]).sqrt() / K_PUMP; // feedforward: the volts that hold r
        let raw = hold + KP * self.e + KI * (self.integral + self.e * DT_S);
        if (0.0..=10.0).contains(&raw) {
            self.integral += self.e * DT_S;
        }
        u[0] = raw.clamp(0.0, 10.0);
        Ok(ControlReport::plain()) // no optimizer: no solver status, cost or constraints
    }
    fn optimizer_input_dim(&self) -> usize {
        2
    }
    fn optimizer_inputs(&self, out: &mut [f64]) {
        out.copy_from_slice(&[self.e, self.integral]);
    }
}

/// One closed-loop run from `seed`, starting at rest at the set-point: its recording, and its
/// score with the twin of `fitted` (if given) watching in the loop.
fn run(seed: u64, fault: bool, fitted: Option<&FittedTwin>) -> Res<(Recording, RunScore)> {
    let tank = Tank {
        h: H_REF,
        q: 0.0,
        t: 0.0,
        gain: 1.0,
        rng: ChaCha8Rng::seed_from_u64(seed),
    };
    let mut lp = ClosedLoop::new(tank, PassThrough::new(1), Pi::default(), vec![], DT_S)?;
    if let Some(f) = fitted {
        lp.set_twin(Twin::from_fitted(f)?);
    }
    let mut labels = Labels::nominal(Some(seed));
    if fault {
        (labels.scenario, labels.severity, labels.fault_onset_s) =
            ("pump_wear".into(), 0.4, Some(ONSET_S));
    }
    let (mut rec, mut alarms) = (
        Recording::new(DT_S, 2, 1, 0, labels)?,
        TwinAlarms::new(GAP_S)?,
    );
    let mut observe = |c: &Cycle<'_>| {
        alarms.observe_events(c.detections, c.diagnoses); // alarms, merged into events
        let error = (c.reference[0] - c.estimate[0]).abs(); // the tracking error, per cycle
        rec.push(c.optimizer_inputs, c.action, error, &[]).is_ok()
    };
    // the pre-cycle hook injects the fault
    let hook = |t: f64, tank: &mut Tank, _: &mut PassThrough, _: &mut Pi| {
        tank.gain = if fault && t >= ONSET_S { 0.6 } else { 1.0 }
    };
    lp.run(CYCLES, |_, r| r[0] = H_REF, hook, &mut observe)?;
    let score = score::score_recording(alarms.alarms(), &rec, DEADLINE_S)?;
    Ok((rec, score))
}

fn main() -> Res<()> {
    // 1. What the twin watches: e → e' and ∫e → ∫e' under u, 1 s apart, in 10 s windows.
    let channel = |name: &str, s: usize| ChannelSpec {
        name: name.into(),
        s_features: vec![s],
        a_features: vec![0],
        lag: 10,
        window: 100,
        estimator: EntropyEstimator::MillerMadow,
    };
    let mut spec = FitSpec::new(DT_S, vec![channel("error", 0), channel("integral", 1)], 6);
    spec.far_per_hour = 1.0; // the target rate: verification needs 3 / rate hours
    spec.merge_gap_cycles = (GAP_S / DT_S).round() as usize;
    let need = spec.need();
    let n_verify = (need.verification_hours * 3600.0 / RUN_S).ceil() as u64;
    println!("need: {need:?}\n  = {n_verify} verification runs of {RUN_S} s");

    // 2. Nominal runs by role, disjoint seeds; the fit raises the thresholds until the held-out
    //    verification runs hold the rate. (The disturbance, window and lag were chosen on seeds
    //    1–9019; every seed below is fresh.)
    let nominal = |seeds: Range<u64>| -> Res<Vec<Recording>> {
        seeds.map(|s| Ok(run(s, false, None)?.0)).collect()
    };
    let data = FitData {
        edges: nominal(20_001..20_003)?,
        learning: nominal(20_100..20_110)?,
        calibration: nominal(20_200..20_210)?,
        verification: nominal(20_300..20_300 + n_verify)?,
    };
    let fitted = fit::fit(&spec, &data)?;
    let (l, c, v) = (fitted.learning, fitted.calibration, fitted.verification);
    println!("fit used:\n  learning {l:?}\n  calibration {c:?}\n  verification {v:?}");

    // 3. Score runs with the fitted twin in the loop: nominal runs no fit has seen, then faults.
    let watch = |seeds: Range<u64>, fault: bool| -> Res<Vec<RunScore>> {
        seeds.map(|s| Ok(run(s, fault, Some(&fitted))?.1)).collect()
    };
    let far = score::false_alarm_rate(&watch(50_000..50_000 + 2 * n_verify, false)?);
    println!("held-out nominal runs: {far:?}");
    let faults = watch(70_000..70_020, true)?;
    let det = score::detection_summary(&faults);
    println!("fault runs (deadline {DEADLINE_S} s): {det:?}");
    let f = faults[0].fault.clone().expect("a fault run");
    println!("fault run seed 70000: {f:?}");

    // 4. The summary, as JSON, on the last line.
    let summary = serde_json::json!({
        "far_per_hour": far.per_hour, "detected": f.detected, "delay_s": f.delay_s, "cause": f.cause,
        "held_out_hours": far.hours, "held_out_alarms": far.alarms, "target_far_per_hour": spec.far_per_hour,
        "verification_hours": v.hours, "verification_factor": v.factor, "deadline_s": DEADLINE_S,
        "fault_runs": det.runs, "fault_runs_detected": det.detected, "median_delay_s": det.median_delay_s,
    });
    println!("{summary}");
    Ok(())
}

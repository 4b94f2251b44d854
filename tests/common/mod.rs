//! Fixtures shared by the integration tests: the toy loop of the closed-loop tests
//! (`tests/runner.rs`, `tests/parallel.rs`) — an integrator plant, the library's pass-through
//! estimator and a proportional controller with one adaptable gain — plus a seeded random
//! source (also the noise of `tests/study.rs`) and the one-feature twin channels of
//! `tests/twin.rs`, `tests/parallel.rs`, `tests/diagnosis.rs` and `tests/fit.rs`.
#![allow(dead_code)]

use infotwin::discretize::Uniform;
use infotwin::metrics::EntropyEstimator;
use infotwin::runner::{no_hook, ClosedLoop};
use infotwin::traits::{
    Adjustment, ControlReport, ControlResult, Controller, ControllerError, InputError, Parameter,
    ParameterSpec, Plant, PlantError,
};
use infotwin::twin::{ChannelError, ChannelSpec, TwinChannel};

/// A seeded LCG with Box–Muller normals.
pub struct Rng(pub u64);

impl Rng {
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Fine edges for a unit-scale signal.
pub const FINE_EDGES: [f64; 8] = [-3.0, -1.0, -0.4, -0.1, 0.1, 0.4, 1.0, 3.0];
/// Coarse edges for a signal within ±1.
pub const COARSE_EDGES: [f64; 5] = [-1.0, -0.3, 0.0, 0.3, 1.0];

/// Channel "x" with S = A = feature 0, lag `lag`, and the same `edges` for S and A.
pub fn scalar_channel_lag(
    edges: &[f64],
    lag: usize,
    window: usize,
    estimator: EntropyEstimator,
) -> TwinChannel {
    TwinChannel::from_edges(
        ChannelSpec {
            name: "x".into(),
            s_features: vec![0],
            a_features: vec![0],
            lag,
            window,
            estimator,
        },
        vec![edges.to_vec()],
        vec![edges.to_vec()],
    )
    .unwrap()
}

/// [`scalar_channel_lag`] at lag 1.
pub fn scalar_channel(edges: &[f64], window: usize, estimator: EntropyEstimator) -> TwinChannel {
    scalar_channel_lag(edges, 1, window, estimator)
}

/// The toy loop's channel: S = feature `s_feature` in 6 bins over ±0.3, A = the action in 6
/// bins over ±2, Miller–Madow.
pub fn loop_channel(
    lag: usize,
    window: usize,
    s_feature: usize,
) -> Result<TwinChannel, ChannelError> {
    TwinChannel::new(
        ChannelSpec {
            name: "x".into(),
            s_features: vec![s_feature],
            a_features: vec![0],
            lag,
            window,
            estimator: EntropyEstimator::MillerMadow,
        },
        Box::new(Uniform::new(-0.3, 0.3, 6).unwrap()),
        Box::new(Uniform::new(-2.0, 2.0, 6).unwrap()),
    )
}

/// An [`Integrator`] at `x`, time 0, whose disturbance switches on at `fault_s`.
pub fn integrator(x: f64, fault_s: f64) -> Integrator {
    Integrator { x, t: 0.0, fault_s }
}

/// The toy loop's controller: gain 2, action within ±2, gain adaptable as the state-weight scale within [1, 4].
pub fn proportional() -> Proportional {
    Proportional {
        gain: 2.0,
        limit: 2.0,
        error: 0.0,
        spec: [ParameterSpec {
            parameter: Parameter::StateWeightScale,
            nominal: 2.0,
            min: 1.0,
            max: 4.0,
            max_rate_per_s: 1.0,
        }],
    }
}

/// The toy loop: an [`integrator`] at `x` faulted at `fault_s`, the pass-through estimator,
/// [`proportional`] and `channels`, at 0.02 s.
pub fn toy_loop(
    x: f64,
    fault_s: f64,
    channels: Vec<TwinChannel>,
) -> ClosedLoop<Integrator, PassThrough, Proportional> {
    ClosedLoop::new(
        integrator(x, fault_s),
        PassThrough::new(1),
        proportional(),
        channels,
        0.02,
    )
    .unwrap()
}

/// A loop whose twin has learned a baseline with every threshold at 0 (every cycle alarms),
/// with `controller` and the feedback `policy`.
pub fn alarmed_loop(
    controller: Proportional,
    policy: Box<dyn infotwin::adapt::AdaptationPolicy + Send>,
) -> ClosedLoop<Integrator, PassThrough, Proportional> {
    let spec = controller.spec;
    let mut lp = ClosedLoop::new(
        integrator(0.5, f64::INFINITY),
        PassThrough::new(1),
        controller,
        vec![loop_channel(1, 50, 0).unwrap()],
        0.02,
    )
    .unwrap();
    lp.twin_mut().unwrap().start_learning();
    lp.run(300, |t, r| r[0] = 0.2 * (t * 0.7).sin(), no_hook, &mut ())
        .unwrap();
    let mut b = lp.twin_mut().unwrap().finish_learning(0.5).unwrap().clone();
    for row in b.channels[0].thresholds.iter_mut() {
        row.fill(Some(0.0));
    }
    lp.twin_mut().unwrap().set_baseline(b).unwrap();
    let feedback = infotwin::adapt::Feedback::new(&spec, Default::default()).unwrap();
    lp.set_feedback(feedback, policy);
    lp
}

/// x' = x + dt·(u + d) plus a small deterministic wobble, measured exactly; d = 0.5 from
/// `fault_s` on. It refuses what a plant may refuse (a wrong length, a non-finite action or
/// step) and reports a blow-up past 10⁶ as a divergence.
pub struct Integrator {
    pub x: f64,
    pub t: f64,
    pub fault_s: f64,
}

impl Plant for Integrator {
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, u: &[f64], dt: f64) -> Result<(), PlantError> {
        PlantError::check_step(u, 1, dt)?;
        let d = if self.t >= self.fault_s { 0.5 } else { 0.0 };
        self.x += dt * (u[0] + d) + 0.01 * (self.t * 37.0).sin();
        self.t += dt;
        if self.x.abs() > 1e6 {
            return Err(PlantError::Diverged { time_s: self.t });
        }
        Ok(())
    }
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        match y {
            [v] => {
                *v = self.x;
                Ok(())
            }
            _ => Err(PlantError::DimensionMismatch {
                what: "measurement",
                expected: 1,
                got: y.len(),
            }),
        }
    }
}

/// The library's pass-through estimator (the measurement is the state).
pub use infotwin::estimate::PassThrough;

/// u = −k (x − r), clamped to ±`limit`; the gain `k` is the one adjustable parameter, within
/// its spec's envelope. No solver (no status), but a cost `e²` and the saturation to report;
/// its optimizer inputs are `e` and `e²`.
pub struct Proportional {
    pub gain: f64,
    pub limit: f64,
    pub error: f64,
    pub spec: [ParameterSpec; 1],
}

impl Controller for Proportional {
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
        if x.len() != 1 || r.len() != 1 || u.len() != 1 {
            return Err(ControllerError::Input(InputError::DimensionMismatch {
                what: "slices",
                expected: 1,
                got: x.len(),
            }));
        }
        if !r[0].is_finite() {
            return Err(ControllerError::Input(InputError::NonFinite {
                what: "reference",
                index: 0,
            }));
        }
        self.error = x[0] - r[0];
        let raw = -self.gain * self.error;
        u[0] = raw.clamp(-self.limit, self.limit);
        Ok(ControlReport {
            status: None,
            cost: Some(self.error * self.error),
            active_constraints: Some(u32::from(raw.abs() > self.limit)),
        })
    }
    fn optimizer_input_dim(&self) -> usize {
        2
    }
    fn optimizer_inputs(&self, out: &mut [f64]) {
        out[0] = self.error;
        out[1] = self.error.powi(2);
    }
    fn parameters(&self) -> &[ParameterSpec] {
        &self.spec
    }
    fn parameter_value(&self, p: Parameter) -> Option<f64> {
        (p == self.spec[0].parameter).then_some(self.gain)
    }
    fn apply(&mut self, adj: &Adjustment) -> Result<(), ControllerError> {
        let s = self.spec[0];
        if adj.parameter != s.parameter {
            return Err(ControllerError::UnsupportedParameter(adj.parameter));
        }
        if !(adj.value >= s.min && adj.value <= s.max) {
            return Err(ControllerError::OutOfBounds {
                parameter: s.parameter,
                value: adj.value,
                min: s.min,
                max: s.max,
            });
        }
        self.gain = adj.value;
        Ok(())
    }
}

/// Proposes `parameter = value` whenever any channel is alarmed, under the name `name`.
pub struct RaiseOnAlarm {
    pub name: &'static str,
    pub parameter: Parameter,
    pub value: f64,
}

/// Proposes a state-weight scale of 3 whenever any channel is alarmed.
#[allow(non_upper_case_globals)]
pub const RaiseGain: RaiseOnAlarm = RaiseOnAlarm {
    name: "raise-gain",
    parameter: Parameter::StateWeightScale,
    value: 3.0,
};

impl infotwin::adapt::AdaptationPolicy for RaiseOnAlarm {
    fn name(&self) -> &str {
        self.name
    }
    fn propose(
        &mut self,
        signal: &infotwin::signal::TwinSignal,
        _params: &[infotwin::traits::ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        if signal.alarm {
            out.push(Adjustment {
                parameter: self.parameter,
                value: self.value,
            });
        }
    }
}

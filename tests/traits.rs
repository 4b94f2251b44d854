//! The trait shapes, shown by toy implementations driven through `dyn` objects.

use infotwin::adapt::AdaptationPolicy;
use infotwin::adapt::BoundedParameter;
use infotwin::discretize::Uniform;
use infotwin::metrics::{EntropyEstimator, WindowedEntropies};
use infotwin::signal::{Cause, TwinSignal};
use infotwin::traits::{
    Adjustment, ControlReport, Controller, ControllerError, Discretizer, Parameter, ParameterSpec,
    ParameterState, Plant, PlantError,
};

/// x' = x + dt·(u + d): a first-order plant with a constant disturbance.
struct Integrator {
    x: f64,
    t: f64,
    disturbance: f64,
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
    fn step(&mut self, action: &[f64], dt_s: f64) -> Result<(), PlantError> {
        if action.len() != 1 {
            return Err(PlantError::DimensionMismatch {
                what: "action",
                expected: 1,
                got: action.len(),
            });
        }
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return Err(PlantError::InvalidTimeStep { dt_s });
        }
        if !action[0].is_finite() {
            return Err(PlantError::NonFiniteAction { index: 0 });
        }
        self.x += dt_s * (action[0] + self.disturbance);
        self.t += dt_s;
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

/// u = −k (x − r), clamped to ±1; the gain is adjustable within [0.5, 4].
struct Proportional {
    spec: [ParameterSpec; 1],
    gain: f64,
    last_error: f64,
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
    fn compute(
        &mut self,
        x: &[f64],
        r: &[f64],
        u: &mut [f64],
    ) -> Result<ControlReport, ControllerError> {
        if x.len() != 1 || r.len() != 1 || u.len() != 1 {
            return Err(ControllerError::DimensionMismatch {
                what: "slices",
                expected: 1,
                got: x.len(),
            });
        }
        self.last_error = x[0] - r[0];
        let raw = -self.gain * self.last_error;
        u[0] = raw.clamp(-1.0, 1.0);
        // no solver (no status), but a cost and a saturation to report
        Ok(ControlReport {
            status: None,
            cost: Some(self.last_error * self.last_error),
            active_constraints: Some(u32::from(raw.abs() > 1.0)),
        })
    }
    fn optimizer_input_dim(&self) -> usize {
        1
    }
    fn optimizer_inputs(&self, out: &mut [f64]) {
        out[0] = self.last_error;
    }
    fn parameters(&self) -> &[ParameterSpec] {
        &self.spec
    }
    fn parameter_value(&self, p: Parameter) -> Option<f64> {
        (p == Parameter::StateWeightScale).then_some(self.gain)
    }
    fn apply(&mut self, adj: &Adjustment) -> Result<(), ControllerError> {
        let s = &self.spec[0];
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

/// Raises the gain while entanglement is below baseline, by a fixed factor.
struct RaiseGainWhenLoose;

impl AdaptationPolicy for RaiseGainWhenLoose {
    fn name(&self) -> &str {
        "raise-gain"
    }
    fn propose(
        &mut self,
        signal: &TwinSignal,
        params: &[ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        if signal.alarm {
            for p in params {
                out.push(Adjustment {
                    parameter: p.spec.parameter,
                    value: p.value * 10.0,
                });
            }
        }
    }
}

#[test]
fn toy_loop_through_trait_objects() {
    let mut plant: Box<dyn Plant> = Box::new(Integrator {
        x: 1.0,
        t: 0.0,
        disturbance: 0.0,
    });
    let spec = ParameterSpec {
        parameter: Parameter::StateWeightScale,
        nominal: 1.0,
        min: 0.5,
        max: 4.0,
        max_rate_per_s: 0.5,
    };
    let mut ctrl: Box<dyn Controller> = Box::new(Proportional {
        spec: [spec],
        gain: 1.0,
        last_error: 0.0,
    });
    let mut policy: Box<dyn AdaptationPolicy> = Box::new(RaiseGainWhenLoose);
    let mut gain = BoundedParameter::new(spec).unwrap();
    let mut bins: Box<dyn Discretizer> = Box::new(Uniform::new(-1.0, 1.0, 5).unwrap());
    let mut twin = WindowedEntropies::new(5, 5, 5, 50).unwrap();
    let baseline = twin.metrics(EntropyEstimator::PlugIn);

    let dt = 0.05;
    let (mut y, mut u, mut feat) = ([0.0], [0.0], [0.0]);
    let mut prev: Option<(u32, u32)> = None;
    let mut proposals = Vec::new();
    // the controller's gain after each cycle
    let mut gains = Vec::with_capacity(400);
    for k in 0..400 {
        if k == 200 {
            // a disturbance appears halfway
            plant = Box::new(Integrator {
                x: y[0],
                t: plant.time_s(),
                disturbance: 0.3,
            });
        }
        plant.measure(&mut y).unwrap();
        ctrl.compute(&y, &[0.0], &mut u).unwrap();
        assert!(u[0].abs() <= 1.0);
        ctrl.optimizer_inputs(&mut feat);
        let s = bins.discretize_scalar(feat[0]).unwrap();
        let a = bins.discretize_scalar(u[0]).unwrap();
        if let Some((s0, a0)) = prev {
            twin.push(s0, a0, s).unwrap();
        }
        prev = Some((s, a));
        let signal = TwinSignal {
            time_s: plant.time_s(),
            channel: 0,
            current: twin.metrics(EntropyEstimator::PlugIn),
            baseline,
            alarm: k >= 200,
            cause: (k >= 200).then_some(Cause::Unknown),
            crossings: infotwin::signal::Crossings::NONE,
        };
        proposals.clear();
        let state = [ParameterState {
            spec,
            value: gain.value(),
        }];
        policy.propose(&signal, &state, &mut proposals);
        for p in &proposals {
            let bounded = gain.step_toward(p.value, dt);
            ctrl.apply(&Adjustment {
                parameter: p.parameter,
                value: bounded,
            })
            .unwrap();
        }
        plant.step(&u, dt).unwrap();
        gains.push(ctrl.parameter_value(Parameter::StateWeightScale).unwrap());
    }
    // the policy asked for 10x; the envelope held it at max, reached at the rate limit:
    // nominal until the alarm at cycle 200, then up by max_rate_per_s·dt = 0.025 every cycle
    // until 4.0 (3.0/0.025 = 120 steps: cycle 319, up to rounding of the sum), then held there
    assert!(
        gains[..200].iter().all(|&g| g == 1.0),
        "moved before the alarm"
    );
    let step = spec.max_rate_per_s * dt;
    for (k, &g) in gains.iter().enumerate().skip(200) {
        let expected = (1.0 + step * (k - 199) as f64).min(4.0);
        assert!(
            (g - expected).abs() < 1e-12,
            "cycle {k}: {g}, expected {expected}"
        );
        assert!(
            g - gains[k - 1] <= step + 1e-12,
            "cycle {k}: faster than the rate limit"
        );
    }
    let reached = gains
        .iter()
        .position(|&g| g == 4.0)
        .expect("max never reached");
    assert!((319..=320).contains(&reached), "{reached}");
    assert!(gains[reached..].iter().all(|&g| g == 4.0));
    assert_eq!(ctrl.parameter_value(Parameter::StateWeightScale), Some(4.0));
    // an out-of-envelope request is refused and changes nothing
    let refused = ctrl.apply(&Adjustment {
        parameter: Parameter::StateWeightScale,
        value: 9.0,
    });
    assert!(matches!(refused, Err(ControllerError::OutOfBounds { .. })));
    assert_eq!(ctrl.parameter_value(Parameter::StateWeightScale), Some(4.0));
    assert!(matches!(
        ctrl.apply(&Adjustment {
            parameter: Parameter::PredictionHorizon,
            value: 3.0
        }),
        Err(ControllerError::UnsupportedParameter(
            Parameter::PredictionHorizon
        ))
    ));
    assert_eq!(twin.len(), 50);
    assert!(plant.step(&[f64::NAN], dt).is_err());
}

#[test]
fn bounded_parameter_rejects_bad_envelopes() {
    let mut spec = ParameterSpec {
        parameter: Parameter::SamplingTime,
        nominal: 0.02,
        min: 0.01,
        max: 0.05,
        max_rate_per_s: 0.01,
    };
    assert!(BoundedParameter::new(spec).is_ok());
    spec.nominal = 0.1;
    assert!(BoundedParameter::new(spec).is_err());
    spec.nominal = 0.02;
    spec.max_rate_per_s = 0.0;
    assert!(BoundedParameter::new(spec).is_err());
    spec.max_rate_per_s = f64::INFINITY;
    let mut p = BoundedParameter::new(spec).unwrap();
    assert_eq!(p.step_toward(1.0, 0.02), 0.05);
    assert_eq!(p.relax(0.02), 0.02);
}

//! The trait shapes, shown by the shared toy implementations (`tests/common`) and a toy policy
//! driven through `dyn` objects.

use infotwin::adapt::AdaptationPolicy;
use infotwin::adapt::BoundedParameter;
use infotwin::discretize::Uniform;
use infotwin::metrics::{EntropyEstimator, WindowedEntropies};
use infotwin::signal::{Cause, TwinSignal};
use infotwin::traits::{
    Adjustment, Controller, ControllerError, Discretizer, Parameter, ParameterSpec, ParameterState,
    Plant,
};

mod common;
use common::{integrator, Proportional};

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
    let dt = 0.05;
    // the toy plant: a disturbance appears halfway (cycle 200)
    let mut plant: Box<dyn Plant> = Box::new(integrator(1.0, 200.0 * dt));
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
        limit: 1.0,
        error: 0.0,
    });
    let mut policy: Box<dyn AdaptationPolicy> = Box::new(RaiseGainWhenLoose);
    let mut gain = BoundedParameter::new(spec).unwrap();
    let mut bins: Box<dyn Discretizer> = Box::new(Uniform::new(-1.0, 1.0, 5).unwrap());
    let mut twin = WindowedEntropies::new(5, 5, 5, 50).unwrap();
    let baseline = twin.metrics(EntropyEstimator::PlugIn);

    let (mut y, mut u, mut feat) = ([0.0], [0.0], [0.0; 2]);
    let mut prev: Option<(u32, u32)> = None;
    let mut proposals = Vec::new();
    // the controller's gain after each cycle
    let mut gains = Vec::with_capacity(400);
    for k in 0..400 {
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

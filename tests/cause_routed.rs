//! The cause-routed policy: each diagnosed cause picks its remedy, on signals and in the toy
//! closed loop of tests/common through the traits only (a user's controller with one
//! parameter of its own); alert ranking by impact × urgency.

use infotwin::adapt::{
    AdaptationPolicy, Alert, AlertKind, AlertRanker, CauseRoutedPolicy, CauseRoutedSettings,
    Equation, RankSettings, Regressor, ReidentSettings, SettingsError,
};
use infotwin::metrics::{EntanglementMetrics, Entropies};
use infotwin::runner::{no_hook, Cycle};
use infotwin::signal::{Cause, Crossings, TwinSignal};
use infotwin::traits::{Adjustment, CustomParameter, Parameter, ParameterSpec, ParameterState};
use infotwin::twin::{CycleEvidence, Deviation, Diagnose, LateDiagnosis};

mod common;

/// An envelope changing by at most 1 per second.
fn spec(parameter: Parameter, nominal: f64, min: f64, max: f64) -> ParameterSpec {
    ParameterSpec::new(parameter, nominal, min, max, 1.0)
}

/// Every parameter a remedy may ask for, at nominal.
fn all() -> Vec<ParameterState> {
    [
        spec(Parameter::DragCoefficient, 0.02, 0.0, 0.2),
        spec(Parameter::DisturbanceObserverGain, 0.0, 0.0, 0.05),
        spec(Parameter::MeasurementNoiseScale, 1.0, 1.0, 16.0),
        spec(Parameter::PredictionHorizon, 30.0, 10.0, 60.0),
        spec(Parameter::EstimatorNoiseScale, 1.0, 0.5, 4.0),
        spec(Parameter::InputBoundScale, 1.0, 0.5, 1.5),
        spec(Parameter::StateWeightScale, 1.0, 0.25, 4.0),
        spec(Parameter::TubeMargin, 0.0, 0.0, 2.0),
    ]
    .into_iter()
    .map(|spec| ParameterState {
        spec,
        value: spec.nominal,
    })
    .collect()
}

fn metrics(h_s: f64, psi: f64, asymmetry: f64, memory: f64) -> EntanglementMetrics {
    EntanglementMetrics {
        n: 250,
        entropies: Entropies {
            h_s,
            ..Default::default()
        },
        psi,
        asymmetry,
        memory,
        ..Default::default()
    }
}

/// An alarmed signal on channel `channel` with `cause`; the current metrics are off baseline
/// on every metric a remedy reads.
fn alarm(channel: usize, cause: Option<Cause>) -> TwinSignal {
    TwinSignal {
        time_s: 1.0,
        channel,
        // H(S) +0.5 bit, ψ −25 %, Λψ +0.4 bit, μψ −20 %
        current: metrics(2.5, 1.5, -0.6, 0.8),
        baseline: metrics(2.0, 2.0, -1.0, 1.0),
        alarm: true,
        cause,
        crossings: Crossings::NONE,
    }
}

fn quiet(channel: usize) -> TwinSignal {
    TwinSignal {
        alarm: false,
        cause: None,
        ..alarm(channel, None)
    }
}

fn propose(
    policy: &mut dyn AdaptationPolicy,
    s: &TwinSignal,
    p: &[ParameterState],
) -> Vec<Adjustment> {
    let mut out = Vec::new();
    policy.propose(s, p, &mut out);
    out
}

/// Pairs of parameter and value, in the order proposed.
fn pairs(out: &[Adjustment]) -> Vec<(Parameter, f64)> {
    out.iter().map(|a| (a.parameter, a.value)).collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

fn assert_pairs(got: &[Adjustment], want: &[(Parameter, f64)]) {
    let got = pairs(got);
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for ((p, v), (q, w)) in got.iter().zip(want) {
        assert!(p == q && close(*v, *w), "{got:?} vs {want:?}");
    }
}

/// y = θ·φ with θ = the plant's input gain: `x' − x = Ts·b·u` for the toy integrator.
struct InputGain {
    parameter: Parameter,
    dt_s: f64,
}

impl Regressor for InputGain {
    fn parameter(&self) -> Parameter {
        self.parameter
    }
    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        sink(Equation {
            phi: self.dt_s * u[0],
            y: x_next[0] - x[0],
        });
    }
}

#[test]
fn each_cause_routes_to_its_own_remedy() {
    use Parameter as P;
    let p = all();
    let mut policy = CauseRoutedPolicy::new(CauseRoutedSettings::default()).unwrap();
    assert_eq!(policy.name(), "cause-routed");
    let cases: [(Cause, Vec<(Parameter, f64)>); 6] = [
        // no regressor: the observer, half way into its envelope
        (
            Cause::ModelMismatch,
            vec![(P::DisturbanceObserverGain, 0.025)],
        ),
        (
            Cause::PredictionModelError,
            vec![(P::DisturbanceObserverGain, 0.025)],
        ),
        // R·2^(2·0.5) = 2
        (
            Cause::SensorDegradation,
            vec![(P::MeasurementNoiseScale, 2.0)],
        ),
        // Np = 30·(1 − 0.25); tube margin 0 + 1·0.25 widths; Q = 1 + 0.2
        (
            Cause::EnvironmentChange,
            vec![
                (P::PredictionHorizon, 22.5),
                (P::TubeMargin, 0.25),
                (P::EstimatorNoiseScale, 1.2),
            ],
        ),
        // 1 + 0.5·0.4
        (Cause::ConstraintsTooTight, vec![(P::InputBoundScale, 1.2)]),
        (Cause::Unknown, vec![]),
    ];
    for (cause, want) in &cases {
        let mut fresh = CauseRoutedPolicy::new(CauseRoutedSettings::default()).unwrap();
        assert_pairs(&propose(&mut fresh, &alarm(0, Some(*cause)), &p), want);
    }
    // no cause, or no alarm: nothing
    assert!(propose(&mut policy, &alarm(0, None), &p).is_empty());
    assert!(propose(&mut policy, &quiet(0), &p).is_empty());
    assert!(policy.skipped().is_empty());
}

#[test]
fn missing_parameters_are_skipped_and_counted() {
    // a user's controller with a single parameter of its own
    let kp = Parameter::Custom(CustomParameter {
        name: "kp",
        unit: "",
    });
    let only = [ParameterState {
        spec: spec(kp, 2.0, 1.0, 4.0),
        value: 2.0,
    }];
    let mut policy = CauseRoutedPolicy::new(CauseRoutedSettings::default()).unwrap();
    for cause in [
        Cause::ModelMismatch,
        Cause::ModelMismatch,
        Cause::SensorDegradation,
        Cause::EnvironmentChange,
        Cause::ConstraintsTooTight,
    ] {
        assert!(propose(&mut policy, &alarm(0, Some(cause)), &only).is_empty());
    }
    assert_eq!(
        policy.skipped(),
        &[
            (Parameter::DisturbanceObserverGain, 2),
            (Parameter::MeasurementNoiseScale, 1),
            (Parameter::PredictionHorizon, 1),
            (Parameter::TubeMargin, 1),
            (Parameter::EstimatorNoiseScale, 1),
            (Parameter::InputBoundScale, 1),
        ]
    );
    policy.reset();
    assert!(policy.skipped().is_empty());
}

#[test]
fn the_learned_cause_routes_until_the_episode_ends() {
    let p = all();
    let mut policy = CauseRoutedPolicy::new(CauseRoutedSettings::default()).unwrap();
    // the rules say unknown: nothing; the learned diagnosis names sensor degradation
    assert!(propose(&mut policy, &alarm(0, Some(Cause::Unknown)), &p).is_empty());
    policy.observe_cause(1.5, Cause::SensorDegradation);
    assert_eq!(policy.learned_cause(), Some(Cause::SensorDegradation));
    let out = propose(&mut policy, &alarm(0, Some(Cause::Unknown)), &p);
    assert_pairs(&out, &[(Parameter::MeasurementNoiseScale, 2.0)]);
    // channel 1 quiet, channel 0 still alarmed: the episode goes on
    propose(&mut policy, &quiet(1), &p);
    assert_eq!(policy.learned_cause(), Some(Cause::SensorDegradation));
    // every channel quiet: forgotten, the rules route the next alarm
    propose(&mut policy, &quiet(0), &p);
    assert_eq!(policy.learned_cause(), None);
    let out = propose(&mut policy, &alarm(0, Some(Cause::ConstraintsTooTight)), &p);
    assert_pairs(&out, &[(Parameter::InputBoundScale, 1.2)]);
    // the rules' cause first when asked
    let mut rules_first = CauseRoutedPolicy::new(CauseRoutedSettings {
        prefer_learned: false,
        ..CauseRoutedSettings::default()
    })
    .unwrap();
    rules_first.observe_cause(1.5, Cause::SensorDegradation);
    let out = propose(
        &mut rules_first,
        &alarm(0, Some(Cause::ConstraintsTooTight)),
        &p,
    );
    assert_pairs(&out, &[(Parameter::InputBoundScale, 1.2)]);
}

#[test]
fn the_model_remedy_is_kept_after_the_alarm_only_when_asked() {
    let p = all();
    for keep in [true, false] {
        let mut policy = CauseRoutedPolicy::new(CauseRoutedSettings {
            keep_model_remedy: keep,
            ..CauseRoutedSettings::default()
        })
        .unwrap();
        propose(&mut policy, &alarm(0, Some(Cause::ModelMismatch)), &p);
        // a robustness remedy is never kept; the observer is, when asked
        propose(&mut policy, &alarm(0, Some(Cause::EnvironmentChange)), &p);
        let out = propose(&mut policy, &quiet(0), &p);
        let want: &[(Parameter, f64)] = if keep {
            &[(Parameter::DisturbanceObserverGain, 0.025)]
        } else {
            &[]
        };
        assert_pairs(&out, want);
    }
}

/// The rules say `Unknown`; an online diagnosis names `cause` at the first cycle of each
/// alarm.
struct NamesAtOnce(Cause);

impl Diagnose for NamesAtOnce {
    fn diagnose(&self, _: &[Deviation]) -> Cause {
        Cause::Unknown
    }
    fn on_cycle(&mut self, cycle: &CycleEvidence<'_>) -> Option<LateDiagnosis> {
        cycle.detections.first().map(|_| LateDiagnosis {
            alarm_time_s: cycle.time_s,
            time_s: cycle.time_s,
            cause: self.0,
        })
    }
}

/// The toy loop, alarmed every cycle, with `policy`, the diagnosis `names` and the toy
/// controller's one parameter `parameter` in `[min, 4]` (nominal 2): 300 cycles. Returns the
/// controller's final gain, the alerts raised, and the least-squares input gain over the 100
/// transitions the policy had seen when it made the proposal applied at the last cycle
/// (`Σφy/Σφ²` with `φ = Ts·u`, `y = x' − x`, summed here from the cycles).
fn toy_run(
    policy: Box<dyn AdaptationPolicy + Send>,
    names: Cause,
    parameter: Parameter,
    min: f64,
) -> (f64, Vec<Alert>, f64) {
    let mut ctrl = common::proportional();
    // no rate limit: the gain is the last fit applied
    ctrl.spec[0] = ParameterSpec {
        max_rate_per_s: f64::INFINITY,
        ..spec(parameter, 2.0, min, 4.0)
    };
    let mut lp = common::alarmed_loop(ctrl, policy);
    let twin = lp
        .take_twin()
        .unwrap()
        .with_diagnosis(Box::new(NamesAtOnce(names)));
    lp.set_twin(twin);
    let mut alerts = Vec::new();
    let mut transitions: Vec<(f64, f64)> = Vec::new();
    let mut prev: Option<(f64, f64)> = None;
    lp.run(
        300,
        // steps of ±0.5 every 0.5 s: an exciting reference
        |t, r| r[0] = if (2.0 * t) as u64 % 2 == 0 { 0.5 } else { -0.5 },
        no_hook,
        &mut |c: &Cycle<'_>| {
            alerts.extend_from_slice(c.alerts);
            if let Some((x, u)) = prev {
                transitions.push((0.02 * u, c.estimate[0] - x));
            }
            prev = Some((c.estimate[0], c.action[0]));
            true
        },
    )
    .unwrap();
    // the last cycle applied what the one before proposed, from transitions up to its estimate
    let n = transitions.len();
    let last = &transitions[n - 101..n - 1];
    let sxy: f64 = last.iter().map(|(p, y)| p * y).sum();
    let sxx: f64 = last.iter().map(|(p, _)| p * p).sum();
    (lp.controller().gain, alerts, sxy / sxx)
}

#[test]
fn in_a_users_loop_the_learned_model_mismatch_re_identifies_its_own_parameter() {
    // the user's controller registers one parameter of its own: an estimate of the plant's
    // input gain (the integrator's is 1); the regressor fits it from the loop's transitions
    let b_hat = Parameter::Custom(CustomParameter {
        name: "b_hat",
        unit: "",
    });
    let policy = || {
        let regressor = InputGain {
            parameter: b_hat,
            dt_s: 0.02,
        };
        let reident = ReidentSettings {
            capacity: 100,
            ..ReidentSettings::default()
        };
        CauseRoutedPolicy::with_regressor(regressor, reident, CauseRoutedSettings::default())
            .unwrap()
    };
    let (gain, _, fit) = toy_run(Box::new(policy()), Cause::ModelMismatch, b_hat, 0.5);
    // the gain is the least-squares fit; the fit is near the plant's unit gain (the toy
    // plant's small per-step disturbance, comparable to the weak excitation, biases it)
    assert!((gain - fit).abs() < 1e-9, "b_hat = {gain}, fit {fit}");
    assert!((fit - 1.0).abs() < 0.2, "fit {fit}");

    // the same loop, the diagnosis naming sensor degradation: the controller has no
    // measurement-noise scale, nothing moves and the feedback stage says the alarm is
    // unanswered
    let (gain, alerts, _) = toy_run(Box::new(policy()), Cause::SensorDegradation, b_hat, 0.5);
    assert_eq!(gain, 2.0);
    assert!(
        alerts
            .iter()
            .any(|a| matches!(a.kind, AlertKind::UnhandledAlarm { .. })),
        "{alerts:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// alert ranking
// ---------------------------------------------------------------------------------------------

fn at(channel: usize, time_s: f64) -> Alert {
    Alert {
        channel,
        time_s,
        ..Alert::twin_stopped(time_s)
    }
}

#[test]
fn alerts_rank_by_impact_times_urgency() {
    let settings = RankSettings {
        tube: 1.0,
        horizon_s: 4.0,
        window: 50,
    };
    let mut r = AlertRanker::new(4, settings).unwrap();
    for k in 0..200 {
        let t = k as f64 * 0.02;
        r.observe(0, t, 0.1); // flat: no impact
        r.observe(1, t, 0.1 + 0.05 * t); // slow growth, far from the tube
        r.observe(2, t, -(0.5 + 0.1 * t)); // faster growth, closer (sign ignored)
        r.observe(3, t, f64::NAN); // never a finite error
    }
    assert_eq!(r.rejected(), 200);
    let o = |c| r.outlook(c).unwrap();
    // channel 2 at t = 3.98: |e| = 0.898, growth 0.1/s; time to tube 1.02 s
    let o2 = o(2);
    assert!((o2.growth_per_s - 0.1).abs() < 1e-9);
    assert!((o2.time_to_tube_s - (1.0 - 0.898) / 0.1).abs() < 1e-6);
    // impact 0.1·4/1, urgency 4/(4 + 1.02)
    assert!((o2.impact - 0.4).abs() < 1e-9);
    assert!((o2.urgency - 4.0 / (4.0 + o2.time_to_tube_s)).abs() < 1e-12);
    assert!((o2.score - o2.impact * o2.urgency).abs() < 1e-12);
    // channel 1: |e| = 0.299, growth 0.05: impact 0.2, time to tube 14.02 s
    let o1 = o(1);
    assert!((o1.impact - 0.2).abs() < 1e-9 && (o1.time_to_tube_s - 14.02).abs() < 1e-6);
    assert_eq!((o(0).impact, o(0).urgency, o(0).score), (0.0, 0.0, 0.0));
    assert!(o(0).time_to_tube_s.is_infinite());
    assert!(r.outlook(3).is_none() && r.outlook(9).is_none());
    // ranked: 2, 1, 0, then 3 (no outlook); the input order and times do not matter
    let ranked = r.rank(&[at(3, 0.0), at(0, 1.0), at(1, 2.0), at(2, 3.0)]);
    let order: Vec<usize> = ranked.iter().map(|a| a.alert.channel).collect();
    assert_eq!(order, vec![2, 1, 0, 3]);
    // outside the tube: urgency 1
    let mut out = AlertRanker::new(1, settings).unwrap();
    for k in 0..10 {
        out.observe(0, k as f64, 1.5 + 0.1 * k as f64);
    }
    let oo = out.outlook(0).unwrap();
    assert_eq!((oo.time_to_tube_s, oo.urgency), (0.0, 1.0));
    // settings are checked: each refusal names the setting it refuses
    for (bad, name) in [
        (
            RankSettings {
                tube: 0.0,
                ..settings
            },
            "tube",
        ),
        (
            RankSettings {
                horizon_s: f64::NAN,
                ..settings
            },
            "horizon_s",
        ),
        (
            RankSettings {
                window: 1,
                ..settings
            },
            "window",
        ),
    ] {
        match AlertRanker::new(1, bad) {
            Err(SettingsError::Invalid { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

/// A regressor whose every equation says `θ = 0.1` (`y = 0.1·φ`, `φ = 1`).
struct Fixed;

impl Regressor for Fixed {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }
    fn equations(&self, _: &[f64], _: &[f64], _: &[f64], sink: &mut dyn FnMut(Equation)) {
        sink(Equation { phi: 1.0, y: 0.1 });
    }
}

#[test]
fn a_nominal_observer_is_not_doubled_by_re_identification_unless_asked() {
    use Parameter as P;
    // the observer off at nominal (the plain controller), and on at nominal (offset-free)
    let off = all();
    let on: Vec<ParameterState> = all()
        .into_iter()
        .map(|mut s| {
            if s.spec.parameter == P::DisturbanceObserverGain {
                s.spec.nominal = 0.025;
                s.value = 0.025;
            }
            s
        })
        .collect();
    let fed = |settings: CauseRoutedSettings| {
        let mut policy =
            CauseRoutedPolicy::with_regressor(Fixed, ReidentSettings::default(), settings).unwrap();
        for _ in 0..30 {
            policy.observe_transition(&[0.0], &[0.0], &[0.0]);
        }
        policy
    };
    let mismatch = alarm(0, Some(Cause::ModelMismatch));
    let default = CauseRoutedSettings::default();
    assert!(!default.reident_with_nominal_observer);
    // observer off at nominal: the fit (θ = 0.1) and the observer half way (0.025)
    let mut policy = fed(default);
    let both = [
        (P::DragCoefficient, 0.1),
        (P::DisturbanceObserverGain, 0.025),
    ];
    assert_pairs(&propose(&mut policy, &mismatch, &off), &both);
    assert_pairs(&propose(&mut policy, &quiet(0), &off), &both);
    // observer on at nominal: the observer alone, and nothing identified is kept after
    let mut policy = fed(default);
    let observer = [(P::DisturbanceObserverGain, 0.025)];
    assert_pairs(&propose(&mut policy, &mismatch, &on), &observer);
    assert_pairs(&propose(&mut policy, &quiet(0), &on), &observer);
    // asked to: the fit on top of the running observer
    let mut policy = fed(CauseRoutedSettings {
        reident_with_nominal_observer: true,
        ..default
    });
    assert_pairs(&propose(&mut policy, &mismatch, &on), &both);
    // the other remedies are unchanged by the setting
    let mut policy = fed(default);
    assert_pairs(
        &propose(&mut policy, &alarm(0, Some(Cause::SensorDegradation)), &on),
        &[(P::MeasurementNoiseScale, 2.0)],
    );
}

//! Adaptation: the paper's laws on known numbers, re-identification on synthetic data, and the
//! feedback stage's envelope, rate limit, hysteresis and alerts for every input.

use infotwin::adapt::AdaptationPolicy;
use infotwin::adapt::{
    AdaptWhen, AlertKind, AsymmetryReference, Bound, Equation, Feedback, FeedbackError,
    FeedbackSettings, PaperPolicy, PaperSettings, Regressor, ReidentSettings,
    ReidentificationPolicy, SettingsError, Severity, SpecError,
};
use infotwin::metrics::EntanglementMetrics;
use infotwin::signal::{Cause, CoreMetric, Crossings, TwinSignal};
use infotwin::traits::{Adjustment, Parameter, ParameterSpec, ParameterState};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const TOL: f64 = 1e-12;

/// `Settings::with(|s| ...)`: the default settings changed by `set` (one entry of a table).
trait With: Default {
    fn with(set: impl FnOnce(&mut Self)) -> Self {
        let mut t = Self::default();
        set(&mut t);
        t
    }
}

impl<T: Default> With for T {}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= TOL * (1.0 + b.abs())
}

fn metrics(psi: f64, asymmetry: f64, memory: f64) -> EntanglementMetrics {
    EntanglementMetrics {
        psi,
        asymmetry,
        memory,
        ..Default::default()
    }
}

fn signal(
    time_s: f64,
    channel: usize,
    current: EntanglementMetrics,
    baseline: EntanglementMetrics,
    alarm: bool,
    cause: Option<Cause>,
) -> TwinSignal {
    TwinSignal {
        time_s,
        channel,
        current,
        baseline,
        alarm,
        cause,
        crossings: Crossings::NONE,
    }
}

fn spec(parameter: Parameter, nominal: f64, min: f64, max: f64, rate: f64) -> ParameterSpec {
    ParameterSpec::new(parameter, nominal, min, max, rate)
}

/// One envelope for each of the seven parameters.
fn all_specs() -> Vec<ParameterSpec> {
    vec![
        spec(Parameter::PredictionHorizon, 20.0, 5.0, 30.0, 5.0),
        spec(Parameter::InputBoundScale, 1.0, 0.5, 2.0, 0.25),
        spec(Parameter::DragCoefficient, 0.3, 0.0, 2.0, 0.2),
        spec(Parameter::SamplingTime, 0.02, 0.005, 0.05, 0.01),
        spec(
            Parameter::EstimatorNoiseScale,
            1.0,
            0.1,
            10.0,
            f64::INFINITY,
        ),
        spec(Parameter::StateWeightScale, 1.0, 0.25, 4.0, 0.5),
        spec(Parameter::InputWeightScale, 1.0, 0.25, 4.0, 0.5),
    ]
}

fn at_nominal(specs: &[ParameterSpec]) -> Vec<ParameterState> {
    specs
        .iter()
        .map(|&spec| ParameterState {
            spec,
            value: spec.nominal,
        })
        .collect()
}

fn proposal(out: &[Adjustment], parameter: Parameter) -> Option<f64> {
    let mut found = out.iter().filter(|a| a.parameter == parameter);
    let first = found.next().map(|a| a.value);
    assert!(found.next().is_none(), "{parameter} proposed twice");
    first
}

fn propose_all(policy: &mut dyn AdaptationPolicy, s: &TwinSignal) -> Vec<Adjustment> {
    let mut out = Vec::new();
    policy.propose(s, &at_nominal(&all_specs()), &mut out);
    out
}

/// The paper policy's proposals for one alarmed signal (t = 1 s, channel 0, no cause).
fn paper_on_alarm(
    settings: PaperSettings,
    current: EntanglementMetrics,
    baseline: EntanglementMetrics,
) -> Vec<Adjustment> {
    let s = signal(1.0, 0, current, baseline, true, None);
    propose_all(&mut paper(settings), &s)
}

/// `parameter` was proposed, at `value` (to [`close`]).
fn assert_proposed(out: &[Adjustment], parameter: Parameter, value: f64) {
    let got = proposal(out, parameter);
    assert!(
        got.is_some_and(|v| close(v, value)),
        "{parameter:?}: {got:?}, expected {value}"
    );
}

/// The paper's laws on any alarm (the signals of these tests carry no crossings).
fn any_alarm() -> PaperSettings {
    PaperSettings {
        when: AdaptWhen::AnyAlarm,
        ..PaperSettings::default()
    }
}

fn paper(settings: PaperSettings) -> PaperPolicy {
    PaperPolicy::new(settings).unwrap()
}

fn tuned() -> PaperSettings {
    PaperSettings {
        beta: 0.5,
        alpha: 0.5,
        gamma: 0.25,
        delta: 0.5,
        epsilon: 2.0,
        eta: 1.0,
        ..any_alarm()
    }
}

// ---------------------------------------------------------------------------------------------
// PaperPolicy: eq. 8–12 and the rebalancing on known numbers
// ---------------------------------------------------------------------------------------------

#[test]
fn paper_laws_on_known_numbers_positive_asymmetry() {
    let baseline = metrics(2.0, 0.1, 1.0);
    let current = metrics(1.5, 0.4, 0.8);
    let out = paper_on_alarm(tuned(), current, baseline);
    assert_eq!(out.len(), 7);
    let get = |p| proposal(&out, p).unwrap();
    // eq. 8: 20·(1 − 0.5·(2 − 1.5)/2) = 20·0.875
    assert!(close(get(Parameter::PredictionHorizon), 17.5));
    // eq. 9: (1 + 0.5·max(0, 0.4))·1
    assert!(close(get(Parameter::InputBoundScale), 1.2));
    // eq. 10: 0.3·(1 − 0.25·min(0, 0.4)) = 0.3
    assert!(close(get(Parameter::DragCoefficient), 0.3));
    // eq. 11: max(0.005, 0.02·(1 − 0.5·(1 − 0.8)/1)) = 0.018
    assert!(close(get(Parameter::SamplingTime), 0.018));
    // eq. 12: 1·(1 + 2·0.2)
    assert!(close(get(Parameter::EstimatorNoiseScale), 1.4));
    // rebalancing: d = 0.25, r_S = 0.8, r_A = (1.5 − 0.8)/(2 − 1) = 0.7, k = 0.25·0.1
    assert!(close(get(Parameter::StateWeightScale), 1.025));
    assert!(close(get(Parameter::InputWeightScale), 1.0 / 1.025));
}

#[test]
fn paper_laws_on_known_numbers_negative_asymmetry() {
    let baseline = metrics(2.0, 0.1, 1.0);
    // the state share collapses, the action share is kept (clamped to 1)
    let current = metrics(1.5, -0.6, 0.3);
    let out = paper_on_alarm(tuned(), current, baseline);
    let get = |p| proposal(&out, p).unwrap();
    // eq. 9: max(0, −0.6) = 0
    assert!(close(get(Parameter::InputBoundScale), 1.0));
    // eq. 10: 0.3·(1 − 0.25·(−0.6)) = 0.345
    assert!(close(get(Parameter::DragCoefficient), 0.345));
    // eq. 11: 0.02·(1 − 0.5·0.7) = 0.013; eq. 12: 1 + 2·0.7
    assert!(close(get(Parameter::SamplingTime), 0.013));
    assert!(close(get(Parameter::EstimatorNoiseScale), 2.4));
    // rebalancing: r_S = 0.3, r_A = min(1, 1.2) = 1, k = 0.25·(−0.7), g = 1/(1 + 0.175)
    assert!(close(get(Parameter::StateWeightScale), 1.0 / 1.175));
    assert!(close(get(Parameter::InputWeightScale), 1.175));
}

/// Each law acts on its own metric's crossing, in the paper's direction, and on no other
/// (section V.B: eq. 8 and the rebalancing on ψ down, eq. 9 on Λψ up, eq. 10 on Λψ down,
/// eq. 11 and 12 on μψ down).
#[test]
fn paper_each_law_fires_on_its_own_trigger_only() {
    use Parameter as P;
    let own = PaperSettings {
        when: AdaptWhen::OwnTrigger,
        ..tuned()
    };
    let baseline = metrics(2.0, 0.1, 1.0);
    // every law away from nominal here (eq. 10 needs Λψ < 0, so it gets its own current)
    let current = metrics(1.5, 0.4, 0.8);
    let negative = metrics(1.5, -0.6, 0.8);
    /// The crossing, the proposals it must give, the current metrics.
    type Case = (CoreMetric, bool, &'static [(P, f64)], EntanglementMetrics);
    let cases: [Case; 6] = [
        (
            CoreMetric::Psi,
            false,
            &[
                (P::PredictionHorizon, 17.5),
                (P::StateWeightScale, 1.025),
                (P::InputWeightScale, 1.0 / 1.025),
            ],
            current,
        ),
        (
            CoreMetric::Asymmetry,
            true,
            &[(P::InputBoundScale, 1.2)],
            current,
        ),
        (
            CoreMetric::Asymmetry,
            false,
            &[(P::DragCoefficient, 0.345)],
            negative,
        ),
        (
            CoreMetric::Memory,
            false,
            &[(P::SamplingTime, 0.018), (P::EstimatorNoiseScale, 1.4)],
            current,
        ),
        // the directions the paper gives no law for
        (CoreMetric::Psi, true, &[], current),
        (CoreMetric::Memory, true, &[], current),
    ];
    for (metric, up, expected, current) in cases {
        let mut s = signal(1.0, 0, current, baseline, true, None);
        s.crossings = Crossings::NONE.with(metric, up);
        let out = propose_all(&mut paper(own), &s);
        let got: Vec<P> = out.iter().map(|a| a.parameter).collect();
        let want: Vec<P> = expected.iter().map(|e| e.0).collect();
        assert_eq!(got, want, "{metric:?} up = {up}");
        for &(p, v) in expected {
            assert_proposed(&out, p, v);
        }
        // the same crossing without an alarm: nothing
        s.alarm = false;
        assert!(propose_all(&mut paper(own), &s).is_empty());
        // AnyAlarm ignores the crossings: every law acts
        s.alarm = true;
        s.crossings = Crossings::NONE;
        assert_eq!(propose_all(&mut paper(tuned()), &s).len(), 7);
    }
    // an alarm with no core metric crossing (e.g. raised by the cross-entropy): nothing
    let s = signal(1.0, 0, current, baseline, true, None);
    assert!(propose_all(&mut paper(own), &s).is_empty());
    // the trigger table, as documented
    assert_eq!(
        PaperPolicy::trigger(P::SamplingTime),
        Some((CoreMetric::Memory, false))
    );
    assert_eq!(PaperPolicy::trigger(P::ActuatorGain), None);
    assert_eq!(paper(own).name(), "paper");
}

#[test]
fn paper_asymmetry_relative_to_baseline() {
    let settings = PaperSettings {
        asymmetry: AsymmetryReference::DeviationFromBaseline,
        ..tuned()
    };
    let baseline = metrics(2.0, -1.0, 1.0);
    // Λψ = −0.2 is negative, but 0.8 bits above baseline
    let out = paper_on_alarm(settings, metrics(2.0, -0.2, 1.0), baseline);
    assert_proposed(&out, Parameter::InputBoundScale, 1.4);
    assert_proposed(&out, Parameter::DragCoefficient, 0.3);
    let out = paper_on_alarm(settings, metrics(2.0, -1.4, 1.0), baseline);
    assert_proposed(&out, Parameter::DragCoefficient, 0.3 * (1.0 + 0.25 * 0.4));
    // the same numbers as written (absolute Λψ = −1.4)
    let out = paper_on_alarm(tuned(), metrics(2.0, -1.4, 1.0), baseline);
    assert_proposed(&out, Parameter::DragCoefficient, 0.3 * (1.0 + 0.25 * 1.4));
}

#[test]
fn paper_minimums_and_rises_as_written() {
    let baseline = metrics(2.0, 0.0, 1.0);
    let settings = PaperSettings {
        beta: 2.0,
        delta: 3.0,
        ..tuned()
    };
    // ψ = 0 and μψ = 0: eq. 8 gives 20·(1 − 2) < 5, eq. 11 gives 0.02·(1 − 3) < 0.005
    let out = paper_on_alarm(settings, metrics(0.0, 0.0, 0.0), baseline);
    assert_eq!(proposal(&out, Parameter::PredictionHorizon), Some(5.0));
    assert_eq!(proposal(&out, Parameter::SamplingTime), Some(0.005));
    // ψ and μψ above baseline lengthen horizon and sampling time (the laws as written)
    let out = paper_on_alarm(tuned(), metrics(2.5, 0.0, 1.2), baseline);
    assert_proposed(&out, Parameter::PredictionHorizon, 22.5);
    assert_proposed(&out, Parameter::SamplingTime, 0.022);
    assert_proposed(&out, Parameter::EstimatorNoiseScale, 0.6);
    // ψ above baseline: no rebalancing, both weights at nominal
    assert_eq!(proposal(&out, Parameter::StateWeightScale), Some(1.0));
    assert_eq!(proposal(&out, Parameter::InputWeightScale), Some(1.0));
}

#[test]
fn paper_guards() {
    let mut policy = paper(any_alarm());
    let good = metrics(1.5, 0.2, 0.8);
    // no alarm: nothing under AnyAlarm
    assert!(propose_all(
        &mut policy,
        &signal(1.0, 0, good, metrics(2.0, 0.0, 1.0), false, None)
    )
    .is_empty());
    // Always: the laws act without an alarm
    let mut always = paper(PaperSettings {
        when: AdaptWhen::Always,
        ..any_alarm()
    });
    assert_eq!(
        propose_all(
            &mut always,
            &signal(1.0, 0, good, metrics(2.0, 0.0, 1.0), false, None)
        )
        .len(),
        7
    );
    // zero baseline ψ: no eq. 8 and no rebalancing; μψ laws still act
    let out = propose_all(
        &mut policy,
        &signal(1.0, 0, good, metrics(0.0, 0.0, 1.0), true, None),
    );
    for p in [
        Parameter::PredictionHorizon,
        Parameter::StateWeightScale,
        Parameter::InputWeightScale,
    ] {
        assert_eq!(proposal(&out, p), None, "{p}");
    }
    assert!(proposal(&out, Parameter::SamplingTime).is_some());
    // zero baseline μψ: no eq. 11, 12
    let out = propose_all(
        &mut policy,
        &signal(1.0, 0, good, metrics(2.0, 0.0, 0.0), true, None),
    );
    assert_eq!(proposal(&out, Parameter::SamplingTime), None);
    assert_eq!(proposal(&out, Parameter::EstimatorNoiseScale), None);
    // no action share at baseline (ψ_b = μψ_b): no rebalancing
    let out = propose_all(
        &mut policy,
        &signal(1.0, 0, good, metrics(1.0, 0.0, 1.0), true, None),
    );
    assert_eq!(proposal(&out, Parameter::StateWeightScale), None);
    assert!(proposal(&out, Parameter::PredictionHorizon).is_some());
    // NaN / ∞ metrics: only laws with finite inputs propose, and all proposals are finite
    let out = propose_all(
        &mut policy,
        &signal(
            1.0,
            0,
            metrics(f64::NAN, f64::INFINITY, 0.5),
            metrics(2.0, 0.0, 1.0),
            true,
            None,
        ),
    );
    let got: Vec<_> = out.iter().map(|a| a.parameter).collect();
    assert_eq!(
        got,
        vec![Parameter::SamplingTime, Parameter::EstimatorNoiseScale]
    );
    assert!(out.iter().all(|a| a.value.is_finite()));
    // only parameters present are proposed for
    let only = [ParameterState {
        spec: spec(Parameter::SamplingTime, 0.02, 0.01, 0.05, 1.0),
        value: 0.03,
    }];
    let mut out = Vec::new();
    policy.propose(
        &signal(1.0, 0, good, metrics(2.0, 0.0, 1.0), true, None),
        &only,
        &mut out,
    );
    assert_eq!(out.len(), 1);
    assert!(close(out[0].value, 0.016)); // from the nominal 0.02, not the value 0.03
    assert_eq!(policy.name(), "paper-any-alarm");
}

#[test]
fn paper_settings_validated() {
    for bad in [
        PaperSettings::with(|s| s.beta = -1.0),
        PaperSettings::with(|s| s.alpha = f64::NAN),
        PaperSettings::with(|s| s.eta = f64::INFINITY),
        PaperSettings::with(|s| s.min_baseline_bits = 0.0),
    ] {
        assert!(matches!(
            PaperPolicy::new(bad),
            Err(SettingsError::Invalid { .. })
        ));
    }
}

// ---------------------------------------------------------------------------------------------
// ReidentificationPolicy
// ---------------------------------------------------------------------------------------------

/// State `[v]`, action `[u]` (specific force): `v⁺ = v + Ts·(u − (c/m)·v)`, linear in `c`.
struct ToyDrag {
    ts_s: f64,
    mass_kg: f64,
}

impl Regressor for ToyDrag {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }
    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if let (Some(&v), Some(&u), Some(&v_next)) = (x.first(), u.first(), x_next.first()) {
            sink(Equation {
                phi: -self.ts_s * v / self.mass_kg,
                y: v_next - v - self.ts_s * u,
            });
        }
    }
}

const TS: f64 = 0.02;
const MASS: f64 = 1.5;

fn reident(settings: ReidentSettings) -> ReidentificationPolicy<ToyDrag> {
    ReidentificationPolicy::new(
        ToyDrag {
            ts_s: TS,
            mass_kg: MASS,
        },
        settings,
    )
    .unwrap()
}

/// Feeds `n` transitions of the toy plant with drag `c`, a sinusoidal command and Gaussian
/// process noise; returns the final velocity.
fn feed(
    policy: &mut dyn AdaptationPolicy,
    rng: &mut ChaCha8Rng,
    v0: f64,
    c: f64,
    n: usize,
    t0: usize,
) -> f64 {
    let noise = Normal::new(0.0, 1e-3).unwrap();
    let mut v = v0;
    for k in t0..t0 + n {
        let t = k as f64 * TS;
        let u = 2.0 * (0.7 * t).sin() + 0.5 * (3.1 * t).cos();
        let v_next = v + TS * (u - c / MASS * v) + noise.sample(rng);
        policy.observe_transition(&[v], &[u], &[v_next]);
        v = v_next;
    }
    v
}

fn model_alarm(t: f64) -> TwinSignal {
    signal(
        t,
        0,
        metrics(1.0, -0.5, 0.8),
        metrics(2.0, 0.0, 1.0),
        true,
        Some(Cause::PredictionModelError),
    )
}

#[test]
fn reident_recovers_a_known_drag_coefficient() {
    let mut policy = reident(ReidentSettings::default());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    feed(&mut policy, &mut rng, 0.0, 0.6, 2_000, 0);
    assert_eq!(policy.len(), 500);
    let fit = policy.estimate().unwrap();
    assert!(
        (fit.theta - 0.6).abs() < 4.0 * fit.std_error && (fit.theta - 0.6).abs() < 0.05,
        "theta = {} ± {}",
        fit.theta,
        fit.std_error
    );
    let out = propose_all(&mut policy, &model_alarm(1.0));
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].parameter, Parameter::DragCoefficient);
    assert_eq!(out[0].value, fit.theta);
    assert_eq!(policy.identified(), Some(fit.theta));
    assert_eq!(policy.name(), "reident");

    // noiseless data: exact
    let mut exact = reident(ReidentSettings::default());
    let mut v = 0.5;
    for k in 0..100 {
        let u = (k as f64 * 0.3).sin();
        let v_next = v + TS * (u - 0.45 / MASS * v);
        exact.observe_transition(&[v], &[u], &[v_next]);
        v = v_next;
    }
    assert!((exact.estimate().unwrap().theta - 0.45).abs() < 1e-9);
}

#[test]
fn reident_ring_forgets_old_data() {
    let mut policy = reident(ReidentSettings {
        capacity: 300,
        ..ReidentSettings::default()
    });
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let v = feed(&mut policy, &mut rng, 0.0, 0.2, 1_000, 0);
    assert!((policy.estimate().unwrap().theta - 0.2).abs() < 0.05);
    // the plant's drag changes; after a full ring of new data only the new value is seen
    feed(&mut policy, &mut rng, v, 0.9, 300, 1_000);
    assert_eq!(policy.len(), 300);
    assert!((policy.estimate().unwrap().theta - 0.9).abs() < 0.05);
}

#[test]
fn reident_needs_excitation_and_data() {
    let mut policy = reident(ReidentSettings::default());
    // at rest: φ = 0, no excitation
    for _ in 0..100 {
        policy.observe_transition(&[0.0], &[0.0], &[0.0]);
    }
    assert!(propose_all(&mut policy, &model_alarm(1.0)).is_empty());
    // too few equations
    let mut few = reident(ReidentSettings::default());
    for _ in 0..5 {
        few.observe_transition(&[1.0], &[0.0], &[1.0 - TS * 0.3 / MASS]);
    }
    assert!(few.estimate().is_some());
    assert!(propose_all(&mut few, &model_alarm(1.0)).is_empty());
    // a standard-error limit refuses a noisy fit
    let mut strict = reident(ReidentSettings {
        max_std_error: 1e-6,
        ..ReidentSettings::default()
    });
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    feed(&mut strict, &mut rng, 0.0, 0.6, 600, 0);
    assert!(propose_all(&mut strict, &model_alarm(1.0)).is_empty());
    // non-finite transitions are discarded and counted
    let mut policy = reident(ReidentSettings::default());
    policy.observe_transition(&[f64::NAN], &[0.0], &[1.0]);
    policy.observe_transition(&[1.0], &[f64::INFINITY], &[1.0]);
    policy.observe_transition(&[], &[], &[]);
    assert_eq!((policy.len(), policy.rejected()), (0, 2));
    assert!(policy.estimate().is_none());
}

#[test]
fn reident_cause_mapping() {
    let mut policy = reident(ReidentSettings::default());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    feed(&mut policy, &mut rng, 0.0, 0.6, 600, 0);
    let baseline = metrics(2.0, -0.5, 1.0);
    let current = metrics(1.2, 0.3, 0.6);
    let params = at_nominal(&all_specs());
    let mut ask = |alarm: bool, cause: Option<Cause>| {
        let mut out = Vec::new();
        policy.propose(
            &signal(1.0, 0, current, baseline, alarm, cause),
            &params,
            &mut out,
        );
        out
    };
    // μψ fell by 40 %: Q = 1·(1 + 1·0.4)
    let out = ask(true, Some(Cause::EnvironmentChange));
    assert_eq!(out.len(), 1);
    assert_proposed(&out, Parameter::EstimatorNoiseScale, 1.4);
    // Λψ rose by 0.8 bits: u = 1·(1 + 0.5·0.8)
    let out = ask(true, Some(Cause::ConstraintsTooTight));
    assert_eq!(out.len(), 1);
    assert_proposed(&out, Parameter::InputBoundScale, 1.4);
    for cause in [None, Some(Cause::SensorDegradation), Some(Cause::Unknown)] {
        assert!(ask(true, cause).is_empty(), "{cause:?}");
    }
    assert!(ask(false, Some(Cause::ModelMismatch)).is_empty());
    // once identified, the model parameter is kept: proposed on signals without an alarm
    // (an alarm with another cause answers only that cause; the stage holds the rest)
    let theta = proposal(
        &ask(true, Some(Cause::ModelMismatch)),
        Parameter::DragCoefficient,
    )
    .unwrap();
    assert!((theta - 0.6).abs() < 0.05);
    assert_eq!(
        proposal(&ask(false, None), Parameter::DragCoefficient),
        Some(theta)
    );
    let out = ask(true, Some(Cause::EnvironmentChange));
    assert_eq!(out.len(), 1);
    assert_eq!(proposal(&out, Parameter::DragCoefficient), None);
    // reset forgets it all
    policy.reset();
    assert!(policy.is_empty() && policy.identified().is_none());
    let mut out = Vec::new();
    policy.propose(
        &signal(1.0, 0, current, baseline, false, None),
        &params,
        &mut out,
    );
    assert!(out.is_empty());
}

#[test]
fn reident_settings_validated() {
    let toy = || ToyDrag {
        ts_s: TS,
        mass_kg: MASS,
    };
    for bad in [
        ReidentSettings::with(|s| s.capacity = 0),
        ReidentSettings::with(|s| s.min_equations = 501),
        ReidentSettings::with(|s| s.min_excitation = f64::NAN),
        ReidentSettings::with(|s| s.max_std_error = 0.0),
        ReidentSettings::with(|s| {
            s.capacity = usize::MAX;
            s.min_equations = 1;
        }),
    ] {
        assert!(ReidentificationPolicy::new(toy(), bad).is_err(), "{bad:?}");
    }
    // boxed, as a runner would hold it
    let boxed: Box<dyn Regressor + Send> = Box::new(toy());
    let policy: Box<dyn AdaptationPolicy + Send> =
        Box::new(ReidentificationPolicy::new(boxed, ReidentSettings::default()).unwrap());
    assert_eq!(policy.name(), "reident");
}

// ---------------------------------------------------------------------------------------------
// Feedback
// ---------------------------------------------------------------------------------------------

/// Proposes, while its channel is alarmed, `value_for[channel]` for one parameter.
struct Fixed {
    parameter: Parameter,
    value_for: Vec<f64>,
    when_alarm_only: bool,
}

impl AdaptationPolicy for Fixed {
    fn name(&self) -> &str {
        "fixed"
    }
    fn propose(&mut self, s: &TwinSignal, _: &[ParameterState], out: &mut Vec<Adjustment>) {
        if s.alarm || !self.when_alarm_only {
            if let Some(&value) = self.value_for.get(s.channel) {
                out.push(Adjustment {
                    parameter: self.parameter,
                    value,
                });
            }
        }
    }
}

/// Proposes `value_for[channel]` for the prediction horizon while the channel is alarmed.
fn horizon_policy(value_for: Vec<f64>) -> Fixed {
    Fixed {
        parameter: Parameter::PredictionHorizon,
        value_for,
        when_alarm_only: true,
    }
}

/// A stage adapting the prediction horizon (20 in [5, 30], at `rate` per second), with the
/// default settings changed by `set`.
fn horizon_feedback_with(rate: f64, set: impl FnOnce(&mut FeedbackSettings)) -> Feedback {
    Feedback::new(
        &[spec(Parameter::PredictionHorizon, 20.0, 5.0, 30.0, rate)],
        FeedbackSettings::with(set),
    )
    .unwrap()
}

fn horizon_feedback(rate: f64) -> Feedback {
    horizon_feedback_with(rate, |_| ())
}

fn alarmed(t: f64, channel: usize, alarm: bool) -> TwinSignal {
    let b = metrics(2.0, 0.0, 1.0);
    signal(
        t,
        channel,
        b,
        b,
        alarm,
        alarm.then_some(Cause::ModelMismatch),
    )
}

#[test]
fn feedback_rate_limits_and_emits_only_changes() {
    let mut fb = horizon_feedback(2.0);
    let mut policy = horizon_policy(vec![10.0]);
    let mut out = Vec::new();
    fb.update(0.25, 0.25, &[alarmed(0.25, 0, true)], &mut policy, &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].value, 19.5);
    for k in 2..=30 {
        let t = k as f64 * 0.25;
        fb.update(t, 0.25, &[alarmed(t, 0, true)], &mut policy, &mut out);
    }
    // 20 → 10 at 0.5 per step: 20 steps, then nothing more to emit
    assert_eq!(out.len(), 20);
    assert_eq!(out.last().unwrap().value, 10.0);
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(10.0));
    assert_eq!(fb.states()[0].value, 10.0);
    // NaN time: a no-op
    out.clear();
    fb.update(
        f64::NAN,
        0.1,
        &[alarmed(0.0, 0, false)],
        &mut policy,
        &mut out,
    );
    assert!(out.is_empty());
    assert_eq!(fb.last_alarm_s(), Some(7.5));
}

/// The slower clock (`update_every = 4`): the stage acts on the first call, at once when an alarm
/// is raised or clears, and otherwise every 4th call, moving by the rate limit times the time
/// since its previous full update. Expected values are worked out by hand from that rule.
#[test]
fn feedback_slow_clock_acts_on_alarm_edges_and_every_k_calls_at_the_same_rate() {
    let mut fb = horizon_feedback_with(2.0, |s| (s.update_every, s.hold_s) = (4, 1.0));
    let mut policy = horizon_policy(vec![10.0]);
    let dt = 0.25;
    // (call, alarm) -> the value emitted at that call, if any
    let mut emitted = Vec::new();
    for call in 1..=40u32 {
        let t = f64::from(call) * dt;
        let alarm = (4..=13).contains(&call);
        let mut out = Vec::new();
        fb.update(t, dt, &[alarmed(t, 0, alarm)], &mut policy, &mut out);
        assert!(out.len() <= 1);
        if let Some(a) = out.first() {
            emitted.push((call, a.value));
        }
    }
    // call 1: first full update, quiet, at nominal: nothing to emit; calls 2-3 skipped.
    // call 4: the alarm is raised -> full update at once, 0.75 s since call 1: 20 - 1.5.
    // calls 8 and 12: the clock (4 calls, 1 s each time): 18.5 - 2, 16.5 - 2.
    // call 14: the alarm clears -> full update at once, held (hold 1 s from the last alarm
    // at call 13); calls 18, 22: the clock; at call 18 (t = 4.5 s) the hold has run out
    // (last alarm 3.25 s): relax by 2 per second over the 1 s since call 14: 14.5 -> 16.5;
    // call 22: 18.5; call 26: 20 (capped at nominal), then nothing.
    assert_eq!(
        emitted,
        vec![
            (4, 18.5),
            (8, 16.5),
            (12, 14.5),
            (18, 16.5),
            (22, 18.5),
            (26, 20.0)
        ]
    );
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(20.0));
    assert_eq!(fb.last_alarm_s(), Some(13.0 * dt));
    // the same stage updated on every call reaches 10 at the rate limit, one step per call
    let mut every = horizon_feedback(2.0);
    let mut out = Vec::new();
    for call in 1..=8u32 {
        let t = f64::from(call) * dt;
        every.update(t, dt, &[alarmed(t, 0, true)], &mut policy, &mut out);
    }
    assert_eq!(out.len(), 8);
    assert!(out
        .iter()
        .zip(1..)
        .all(|(a, k)| a.value == 20.0 - 0.5 * f64::from(k)));
    // update_every = 0 is refused
    assert!(matches!(
        Feedback::new(
            &[],
            FeedbackSettings {
                update_every: 0,
                ..FeedbackSettings::default()
            }
        ),
        Err(FeedbackError::Settings(SettingsError::Invalid {
            name: "update_every",
            ..
        }))
    ));
}

#[test]
fn feedback_largest_move_wins_across_channels() {
    let mut fb = horizon_feedback(f64::INFINITY);
    let mut policy = horizon_policy(vec![15.0, 28.0, 12.0]);
    let mut out = Vec::new();
    let signals = [
        alarmed(0.1, 0, true),
        alarmed(0.1, 1, true),
        alarmed(0.1, 2, true),
    ];
    fb.update(0.1, 0.1, &signals, &mut policy, &mut out);
    // from 20: moves of 5, 8 and 8; the first of the two largest wins
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(28.0));
    // channel 1 not alarmed: its proposal is not made, 12 (a move of 16) beats 15
    fb.update(
        0.2,
        0.1,
        &[
            alarmed(0.2, 0, true),
            alarmed(0.2, 1, false),
            alarmed(0.2, 2, true),
        ],
        &mut policy,
        &mut out,
    );
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(12.0));
    assert_eq!(
        out.iter().map(|a| a.value).collect::<Vec<_>>(),
        vec![28.0, 12.0]
    );
}

#[test]
fn feedback_hysteresis_holds_before_returning() {
    let mut fb = horizon_feedback(1.0);
    let mut policy = paper(any_alarm());
    let baseline = metrics(2.0, 0.0, 1.0);
    let low = metrics(1.0, 0.0, 1.0);
    let dt = 0.05;
    // one call at time `t` with the metrics `current` on channel 0
    let mut step = |fb: &mut Feedback,
                    t: f64,
                    current: EntanglementMetrics,
                    alarm: bool,
                    out: &mut Vec<Adjustment>| {
        let s = signal(t, 0, current, baseline, alarm, None);
        fb.update(t, dt, &[s], &mut policy, out);
    };
    let mut out = Vec::new();
    let mut t = 0.0;
    // 3 s of alarm: 20 → 17
    for _ in 0..60 {
        t += dt;
        step(&mut fb, t, low, true, &mut out);
    }
    let held = fb.value(Parameter::PredictionHorizon).unwrap();
    assert!((held - 17.0).abs() < 1e-9, "{held}");
    let last_alarm = t;
    // alarm gone: held for hold_s = 2 s (even with the metrics still low)
    let mut returned_at = None;
    for _ in 0..200 {
        t += dt;
        out.clear();
        step(&mut fb, t, low, false, &mut out);
        let v = fb.value(Parameter::PredictionHorizon).unwrap();
        if t - last_alarm < 2.0 - 1e-9 {
            assert_eq!(v, held, "moved at t = {t}");
            assert!(out.is_empty());
        } else if returned_at.is_none() && v != held {
            returned_at = Some(t);
        }
    }
    let returned_at = returned_at.unwrap();
    assert!(returned_at - last_alarm >= 2.0 - 1e-9 && returned_at - last_alarm <= 2.0 + dt + 1e-9);
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(20.0));

    // a new alarm during the hold restarts it
    let mut fb = horizon_feedback(1.0);
    let mut t = 0.0;
    for _ in 0..20 {
        t += dt;
        step(&mut fb, t, low, true, &mut Vec::new());
    }
    for k in 0..80 {
        t += dt;
        let alarm = k == 30; // one blip of alarm after 1.5 s
        let current = if alarm { low } else { baseline };
        step(&mut fb, t, current, alarm, &mut Vec::new());
    }
    // 4 s after the first clear, 2.5 s after the blip: returning, not back yet
    let v = fb.value(Parameter::PredictionHorizon).unwrap();
    assert!(v < 20.0 && v > 19.0 - 1e-9, "{v}");
}

#[test]
fn feedback_alerts_when_pinned_and_clamped() {
    let mut fb = horizon_feedback(10.0);
    let mut policy = horizon_policy(vec![100.0]);
    let mut out = Vec::new();
    let dt = 0.1;
    let mut pinned_at = None;
    for k in 1..=100 {
        let t = k as f64 * dt;
        fb.update(t, dt, &[alarmed(t, 0, true)], &mut policy, &mut out);
        if pinned_at.is_none() && fb.value(Parameter::PredictionHorizon) == Some(30.0) {
            pinned_at = Some(t);
        }
        let critical = fb
            .alerts()
            .iter()
            .filter(|a| a.severity == Severity::Critical)
            .count();
        // Critical only once pinned for 5 s, and only once
        let pinned_for = pinned_at.map_or(0.0, |p| t - p);
        assert_eq!(critical, usize::from(pinned_for >= 5.0 - 1e-9), "t = {t}");
    }
    let alerts: Vec<_> = fb.drain_alerts().collect();
    assert!(fb.alerts().is_empty());
    assert_eq!(alerts.len(), 2);
    // 100 is 70 beyond max, more than half the range of 25: clamped, at once
    assert_eq!(alerts[0].severity, Severity::Warning);
    assert_eq!(
        alerts[0].kind,
        AlertKind::ProposalClamped {
            parameter: Parameter::PredictionHorizon,
            requested: 100.0,
            allowed: 30.0
        }
    );
    assert!(matches!(
        alerts[1].kind,
        AlertKind::PinnedAtBound {
            parameter: Parameter::PredictionHorizon,
            bound: Bound::Max,
            ..
        }
    ));
    assert_eq!(
        (alerts[1].cause, alerts[1].channel),
        (Cause::ModelMismatch, 0)
    );
    assert!(!alerts[1].message().is_empty());
    assert!(alerts[1].to_string().contains("prediction_horizon"));

    // the alarm clears: back to nominal after the hold time, with one Info
    for k in 101..=200 {
        let t = k as f64 * dt;
        fb.update(t, dt, &[alarmed(t, 0, false)], &mut policy, &mut out);
    }
    assert_eq!(fb.value(Parameter::PredictionHorizon), Some(20.0));
    let alerts: Vec<_> = fb.drain_alerts().collect();
    assert_eq!(alerts.len(), 1);
    assert_eq!(
        (alerts[0].kind, alerts[0].severity),
        (AlertKind::Restored, Severity::Info)
    );
}

#[test]
fn feedback_alerts_an_unanswered_alarm() {
    let mut fb = horizon_feedback(1.0);
    let mut policy = reident(ReidentSettings::default()); // no answer to sensor degradation
    let b = metrics(2.0, 0.0, 1.0);
    let mut out = Vec::new();
    for k in 1..=80 {
        let t = k as f64 * 0.1;
        let s = signal(t, 3, b, b, true, Some(Cause::SensorDegradation));
        fb.update(t, 0.1, &[s], &mut policy, &mut out);
        assert_eq!(fb.alerts().len(), usize::from(t >= 5.1 - 1e-9), "t = {t}");
    }
    let a = fb.alerts()[0];
    assert_eq!(a.kind, AlertKind::UnhandledAlarm { since_s: 0.1 });
    assert_eq!(
        (a.severity, a.cause, a.channel),
        (Severity::Warning, Cause::SensorDegradation, 3)
    );
    assert!(out.is_empty());
}

#[test]
fn feedback_alert_capacity() {
    let mut fb = horizon_feedback_with(1.0, |s| (s.alert_capacity, s.unhandled_alarm_s) = (1, 0.0));
    let mut policy = horizon_policy(vec![]);
    let mut out = Vec::new();
    // two separate unanswered alarms: the second alert does not fit
    fb.update(1.0, 0.1, &[alarmed(1.0, 0, true)], &mut policy, &mut out);
    fb.update(2.0, 0.1, &[alarmed(2.0, 0, false)], &mut policy, &mut out);
    fb.update(3.0, 0.1, &[alarmed(3.0, 0, true)], &mut policy, &mut out);
    assert_eq!((fb.alerts().len(), fb.dropped_alerts()), (1, 1));
    fb.reset();
    assert_eq!((fb.alerts().len(), fb.dropped_alerts()), (0, 0));
    assert_eq!(fb.last_alarm_s(), None);
}

#[test]
fn feedback_construction_errors() {
    let s = spec(Parameter::PredictionHorizon, 20.0, 5.0, 30.0, 1.0);
    assert_eq!(
        Feedback::new(&[s, s], FeedbackSettings::default()).unwrap_err(),
        FeedbackError::DuplicateParameter(Parameter::PredictionHorizon)
    );
    assert!(matches!(
        Feedback::new(
            &[spec(Parameter::PredictionHorizon, 40.0, 5.0, 30.0, 1.0)],
            FeedbackSettings::default()
        ),
        Err(FeedbackError::Spec(SpecError::InvalidEnvelope { .. }))
    ));
    assert!(matches!(
        Feedback::new(
            &[spec(Parameter::PredictionHorizon, 20.0, 5.0, 30.0, 0.0)],
            FeedbackSettings::default()
        ),
        Err(FeedbackError::Spec(SpecError::InvalidRate { .. }))
    ));
    for bad in [
        FeedbackSettings::with(|s| s.hold_s = -1.0),
        FeedbackSettings::with(|s| s.change_tolerance = f64::NAN),
        FeedbackSettings::with(|s| s.alert_capacity = usize::MAX),
    ] {
        assert!(matches!(
            Feedback::new(&[s], bad),
            Err(FeedbackError::Settings(_))
        ));
    }
    // no parameters: a valid, idle stage
    let mut fb = Feedback::new(&[], FeedbackSettings::default()).unwrap();
    let mut out = Vec::new();
    fb.update(
        1.0,
        0.1,
        &[alarmed(1.0, 0, true)],
        &mut paper(any_alarm()),
        &mut out,
    );
    assert!(out.is_empty() && fb.states().is_empty());
}

#[test]
fn reident_through_feedback_converges_and_keeps_the_model() {
    let drag = spec(Parameter::DragCoefficient, 0.2, 0.0, 2.0, 0.1);
    let run = |keep_identified: bool| {
        let mut fb = Feedback::new(&[drag], FeedbackSettings::default()).unwrap();
        let mut policy = reident(ReidentSettings {
            keep_identified,
            ..ReidentSettings::default()
        });
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut v = feed(&mut policy, &mut rng, 0.0, 0.6, 600, 0);
        let mut out = Vec::new();
        let dt = 0.1;
        let mut t = 0.0;
        for k in 0..200 {
            t += dt;
            v = feed(&mut policy, &mut rng, v, 0.6, 5, 600 + 5 * k);
            let alarm = k < 100;
            let s = TwinSignal {
                alarm,
                cause: alarm.then_some(Cause::PredictionModelError),
                ..model_alarm(t)
            };
            fb.update(t, dt, &[s], &mut policy, &mut out);
            if k == 99 {
                // 10 s at 0.1 per second: the whole way from 0.2 to about 0.6
                let c = fb.value(Parameter::DragCoefficient).unwrap();
                assert!((c - 0.6).abs() < 0.05, "{c}");
            }
        }
        fb.value(Parameter::DragCoefficient).unwrap()
    };
    assert!((run(true) - 0.6).abs() < 0.05);
    assert_eq!(run(false), 0.2);
}

// ---------------------------------------------------------------------------------------------
// Properties: every input, both policies, through Feedback
// ---------------------------------------------------------------------------------------------

/// Any float, weighted toward the awkward ones.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -3.0..3.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(1e-300),
        1 => any::<f64>(),
    ]
}

fn cause() -> impl Strategy<Value = Option<Cause>> {
    prop_oneof![
        Just(None),
        Just(Some(Cause::ModelMismatch)),
        Just(Some(Cause::ConstraintsTooTight)),
        Just(Some(Cause::PredictionModelError)),
        Just(Some(Cause::EnvironmentChange)),
        Just(Some(Cause::SensorDegradation)),
        Just(Some(Cause::Unknown)),
    ]
}

/// One channel's (ψ, Λψ, μψ, alarm, cause) at one instant.
type Reading = (f64, f64, f64, bool, Option<Cause>);

fn reading() -> impl Strategy<Value = Reading> {
    (wild(), wild(), wild(), any::<bool>(), cause())
}

/// One cycle: a time step (sometimes invalid), one to three channel readings and a transition.
type Cycle = (f64, Vec<Reading>, [f64; 3]);

fn cycles(max_len: usize) -> impl Strategy<Value = Vec<Cycle>> {
    let dt = prop_oneof![
        8 => 0.001..0.5f64,
        1 => Just(0.0),
        1 => Just(-0.1),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
    ];
    prop::collection::vec(
        (
            dt,
            prop::collection::vec(reading(), 1..4),
            [wild(), wild(), wild()],
        ),
        1..max_len,
    )
}

fn baseline() -> impl Strategy<Value = EntanglementMetrics> {
    prop_oneof![
        3 => (0.5..4.0f64, -2.0..2.0f64, 0.1..2.0f64).prop_map(|(p, a, m)| metrics(p, a, m)),
        1 => (wild(), wild(), wild()).prop_map(|(p, a, m)| metrics(p, a, m)),
    ]
}

/// Which policy a property runs.
#[derive(Clone, Copy, Debug)]
enum Which {
    Paper,
    PaperAlwaysRelative,
    Reident,
    ReidentKeep,
}

fn which() -> impl Strategy<Value = Which> {
    prop::sample::select(vec![
        Which::Paper,
        Which::PaperAlwaysRelative,
        Which::Reident,
        Which::ReidentKeep,
    ])
}

fn make(which: Which) -> Box<dyn AdaptationPolicy> {
    let small_ring = ReidentSettings {
        capacity: 16,
        min_equations: 4,
        ..ReidentSettings::default()
    };
    match which {
        Which::Paper => Box::new(paper(any_alarm())),
        Which::PaperAlwaysRelative => Box::new(paper(PaperSettings {
            when: AdaptWhen::Always,
            asymmetry: AsymmetryReference::DeviationFromBaseline,
            ..any_alarm()
        })),
        Which::Reident => Box::new(reident(ReidentSettings {
            keep_identified: false,
            ..small_ring
        })),
        Which::ReidentKeep => Box::new(reident(small_ring)),
    }
}

/// Runs `cycles` through a Feedback, checking envelope and rate limit at every step.
fn run_checked(
    fb: &mut Feedback,
    policy: &mut dyn AdaptationPolicy,
    base: EntanglementMetrics,
    cycles: &[Cycle],
    t: &mut f64,
) -> Result<(), TestCaseError> {
    let mut out = Vec::new();
    let mut signals = Vec::new();
    for (dt, readings, x) in cycles {
        *t += 0.05;
        policy.observe_transition(&x[..1], &x[1..2], &x[2..]);
        signals.clear();
        for (ch, &(psi, asym, mem, alarm, cause)) in readings.iter().enumerate() {
            signals.push(signal(*t, ch, metrics(psi, asym, mem), base, alarm, cause));
        }
        let before: Vec<f64> = fb.states().iter().map(|s| s.value).collect();
        out.clear();
        fb.update(*t, *dt, &signals, policy, &mut out);
        let step_ok = dt.is_finite() && *dt > 0.0;
        for (state, &b) in fb.states().iter().zip(&before) {
            let s = state.spec;
            let v = state.value;
            prop_assert!(
                v.is_finite() && s.min <= v && v <= s.max,
                "{v} outside {s:?}"
            );
            let limit = if step_ok { s.max_rate_per_s * dt } else { 0.0 };
            prop_assert!(
                (v - b).abs() <= limit * (1.0 + 1e-12) + 1e-15,
                "{}: {b} -> {v} in dt = {dt} (limit {limit})",
                s.parameter
            );
        }
        for adj in &out {
            let state = fb
                .states()
                .iter()
                .find(|s| s.spec.parameter == adj.parameter)
                .unwrap();
            prop_assert_eq!(adj.value, state.value);
            prop_assert!(state.spec.min <= adj.value && adj.value <= state.spec.max);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(192))]

    #[test]
    fn never_outside_envelope_nor_faster_than_rate(
        which in which(),
        base in baseline(),
        cycles in cycles(120),
    ) {
        let mut fb = Feedback::new(&all_specs(), FeedbackSettings::default()).unwrap();
        let mut policy = make(which);
        let mut t = 0.0;
        run_checked(&mut fb, policy.as_mut(), base, &cycles, &mut t)?;
    }

    #[test]
    fn at_baseline_without_alarm_parameters_return_to_nominal_and_stay(
        which in prop_oneof![
            Just(Which::Paper),
            Just(Which::PaperAlwaysRelative),
            Just(Which::Reident),
        ],
        base in baseline(),
        cycles in cycles(80),
    ) {
        let specs = all_specs();
        let mut fb = Feedback::new(&specs, FeedbackSettings::default()).unwrap();
        let mut policy = make(which);
        let mut t = 0.0;
        run_checked(&mut fb, policy.as_mut(), base, &cycles, &mut t)?;
        // at baseline, no alarm: the slowest (drag, from 2.0 back to 0.3 at 0.2/s) needs
        // hold 2 s + 8.5 s; give it 15 s
        let quiet: Vec<Cycle> = (0..400)
            .map(|_| (0.05, vec![(base.psi, base.asymmetry, base.memory, false, None)], [0.0; 3]))
            .collect();
        let (settle, stay) = quiet.split_at(300);
        run_checked(&mut fb, policy.as_mut(), base, settle, &mut t)?;
        for s in fb.states() {
            prop_assert_eq!(s.value, s.spec.nominal, "{}", s.spec.parameter);
        }
        let mut out = Vec::new();
        for (dt, readings, _) in stay {
            t += 0.05;
            let (psi, asym, mem, alarm, cause) = readings[0];
            let sig = signal(t, 0, metrics(psi, asym, mem), base, alarm, cause);
            fb.update(t, *dt, &[sig], policy.as_mut(), &mut out);
        }
        prop_assert!(out.is_empty(), "{:?}", out);
        for s in fb.states() {
            prop_assert_eq!(s.value, s.spec.nominal);
        }
    }

    #[test]
    fn proposals_are_finite_for_any_input(
        which in which(),
        base in baseline(),
        cycles in cycles(40),
        values in prop::collection::vec(wild(), 7),
    ) {
        let mut policy = make(which);
        let params: Vec<ParameterState> = all_specs()
            .into_iter()
            .zip(values)
            .map(|(spec, value)| ParameterState { spec, value })
            .collect();
        let mut out = Vec::new();
        for (_, readings, x) in &cycles {
            policy.observe_transition(&x[..1], &x[1..2], &x[2..]);
            for &(psi, asym, mem, alarm, cause) in readings {
                out.clear();
                policy.propose(&signal(0.0, 0, metrics(psi, asym, mem), base, alarm, cause), &params, &mut out);
                prop_assert!(out.iter().all(|a| a.value.is_finite()), "{:?}", out);
            }
        }
    }
}

#[test]
fn paper_saturating_at_its_minimum_alerts() {
    let mut fb = horizon_feedback(10.0);
    let mut policy = paper(PaperSettings {
        beta: 2.0,
        ..any_alarm()
    });
    let baseline = metrics(2.0, 0.0, 1.0);
    let collapsed = signal(
        0.0,
        1,
        metrics(0.0, 0.0, 1.0),
        baseline,
        true,
        Some(Cause::ModelMismatch),
    );
    let mut out = Vec::new();
    for k in 1..=80 {
        let t = k as f64 * 0.1;
        fb.update(
            t,
            0.1,
            &[TwinSignal {
                time_s: t,
                ..collapsed
            }],
            &mut policy,
            &mut out,
        );
    }
    // eq. 8 asks for max(5, 20·(1 − 2)) = 5 = min: reached at t = 1.5 s, alert 5 s later;
    // the proposal itself is inside the envelope, so no clamp warning
    let alerts: Vec<_> = fb.drain_alerts().collect();
    assert_eq!(alerts.len(), 1, "{alerts:?}");
    assert_eq!(
        alerts[0].kind,
        AlertKind::PinnedAtBound {
            parameter: Parameter::PredictionHorizon,
            bound: Bound::Min,
            since_s: 1.5
        }
    );
    assert_eq!(
        (alerts[0].channel, alerts[0].severity),
        (1, Severity::Critical)
    );
    assert!((alerts[0].time_s - 6.5).abs() < 1e-9);
}

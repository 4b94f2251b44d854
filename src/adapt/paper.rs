use alloc::vec::Vec;

use super::error::{non_negative, positive, SettingsError};
use super::AdaptationPolicy;
use crate::metrics::EntanglementMetrics;
use crate::signal::{CoreMetric, TwinSignal};
use crate::traits::{Adjustment, Parameter, ParameterState};

/// When a policy acts on a signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum AdaptWhen {
    /// The paper's triggers (default): each law acts only while its own metric crosses its own
    /// detection threshold in the direction the paper states ([`TwinSignal::crossings`]; see
    /// [`PaperPolicy::trigger`]). Section V.B: eq. 8 "when base entanglement decreases below
    /// established thresholds" (ψ down; the cost-weight rebalancing beside it likewise);
    /// eq. 9 "when asymmetry exceeds certain thresholds … positive asymmetry might trigger
    /// constraint relaxation" (Λψ up); eq. 10 "negative asymmetry could prompt updates to the
    /// dynamic model parameters" (Λψ down); eq. 11 and 12 "when entanglement memory values
    /// decline below established thresholds" (μψ down). A law whose metric does not cross
    /// proposes nothing, so the feedback stage holds its parameter during the alarm and
    /// returns it to nominal after the alarm's hold time.
    #[default]
    OwnTrigger,
    /// Every law on every alarm of the signal's channel, whatever metric raised it (the
    /// behaviour before the paper's triggers were honoured, kept for comparison: the laws are
    /// then applied in both directions, e.g. eq. 8 lengthens the horizon when ψ happens to
    /// be above baseline while another metric alarms). Outside an alarm the feedback stage
    /// ([`Feedback`](super::Feedback)) returns parameters to nominal after its hold time, so
    /// proposing there would fight that return.
    AnyAlarm,
    /// On every signal, as the paper's laws read (continuous adaptation). The laws then keep
    /// parameters off nominal whenever the metrics are off baseline, and the feedback stage's
    /// return to nominal applies only to parameters no law proposes for.
    Always,
}

/// Which asymmetry eq. 9 and eq. 10 use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum AsymmetryReference {
    /// `Λψ` itself, exactly as the paper writes eq. 9 and 10 (default).
    ///
    /// Beware: with a deterministic controller `I(S;A) = H(A) ≥ I(A;S')`, so `Λψ ≤ 0` even at
    /// baseline, and eq. 10 then raises the drag on *every* alarm, whatever its cause.
    #[default]
    Absolute,
    /// `Λψ_current − Λψ_baseline`: the laws see only the change of asymmetry, so at baseline
    /// eq. 9 and 10 give the nominal values.
    DeviationFromBaseline,
}

/// Sensitivities and switches of [`PaperPolicy`].
///
/// The paper names the sensitivities but gives no values; every default below is ours, chosen
/// as stated, and meant to be tuned by the validation study. Whatever a law asks, the feedback
/// stage keeps the parameter inside its envelope and rate limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperSettings {
    /// `β` of eq. 8 (prediction horizon), dimensionless. Default `1.0`: unit elasticity, a
    /// 10 % loss of `ψ` shortens the horizon by 10 %.
    pub beta: f64,
    /// `α` of eq. 9 (input bounds), per bit of asymmetry. Default `0.5`: `Λψ` is in bits and,
    /// on the small alphabets where the estimate means something (3–5 bins, at most
    /// `log2 5 ≈ 2.3` bits), a whole bit of asymmetry is a large deviation; it widens the
    /// bounds by half.
    pub alpha: f64,
    /// `γ` of eq. 10 (drag coefficient), per bit of asymmetry. Default `0.5`, for the same
    /// reason as [`alpha`](Self::alpha). Where the "drag" is a model parameter that false
    /// alarms must not move, check the law on nominal runs: the validation study (protocol
    /// version 5, docs/VALIDATION.md) chooses `γ` on its tuning seeds between this default
    /// and 0 under its no-harm bound. On the CSTR, whose drag slot is the catalyst activity,
    /// the default left the nominal tuning runs at 1.92 (own triggers) and 7.04 (any alarm)
    /// times the fixed MPC's RMSE, so both paper policies run with `γ = 0` there (test
    /// nominal runs 0.999 and 0.996); on the UAV the two tie on the nominal runs.
    pub gamma: f64,
    /// `δ` of eq. 11 (sampling time), dimensionless. Default `1.0` (unit elasticity).
    pub delta: f64,
    /// `ε` of eq. 12 (estimator process-noise scale), dimensionless. Default `1.0` (unit
    /// elasticity).
    pub epsilon: f64,
    /// `η` of the cost-weight rebalancing beside eq. 8 (see [`PaperPolicy`]), dimensionless.
    /// Default `1.0` (unit elasticity: a 10 % loss of `ψ` with one part of it fully kept and
    /// the other fully lost changes the favoured weight by 10 %).
    pub eta: f64,
    /// When to act. Default [`AdaptWhen::OwnTrigger`] (the paper's triggers).
    pub when: AdaptWhen,
    /// Which asymmetry eq. 9 and 10 use. Default [`AsymmetryReference::Absolute`] (as
    /// written).
    pub asymmetry: AsymmetryReference,
    /// A baseline `ψ`, `μψ` or action share `ψ − μψ` at or below this many bits is treated as
    /// zero: the law that divides by it makes no proposal. Default `1e-6` bits, far below any
    /// meaningful windowed estimate and far above rounding.
    pub min_baseline_bits: f64,
}

impl Default for PaperSettings {
    fn default() -> Self {
        PaperSettings {
            beta: 1.0,
            alpha: 0.5,
            gamma: 0.5,
            delta: 1.0,
            epsilon: 1.0,
            eta: 1.0,
            when: AdaptWhen::OwnTrigger,
            asymmetry: AsymmetryReference::Absolute,
            min_baseline_bits: 1e-6,
        }
    }
}

impl PaperSettings {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`SettingsError::Invalid`] when a sensitivity is negative or not finite, or
    /// `min_baseline_bits` is not finite and positive.
    pub fn validate(&self) -> Result<(), SettingsError> {
        non_negative("beta", self.beta)?;
        non_negative("alpha", self.alpha)?;
        non_negative("gamma", self.gamma)?;
        non_negative("delta", self.delta)?;
        non_negative("epsilon", self.epsilon)?;
        non_negative("eta", self.eta)?;
        positive("min_baseline_bits", self.min_baseline_bits)
    }
}

/// The paper's adaptation laws, eq. 8–12, and the cost-weight rebalancing beside eq. 8
/// (name `"paper"`, or `"paper-any-alarm"` under [`AdaptWhen::AnyAlarm`]).
///
/// For each parameter present in the `parameters` slice, with `x_nom = spec.nominal` and
/// `x_min = spec.min`:
///
/// | parameter | law |
/// |---|---|
/// | [`PredictionHorizon`](Parameter::PredictionHorizon) | eq. 8: `Np = max(Np_min, Np_nom·(1 − β·(ψ_b − ψ)/ψ_b))` |
/// | [`InputBoundScale`](Parameter::InputBoundScale) | eq. 9: `u = (1 + α·max(0, Λψ))·u_nom` |
/// | [`DragCoefficient`](Parameter::DragCoefficient) | eq. 10: `c = c_nom·(1 − γ·min(0, Λψ))` |
/// | [`SamplingTime`](Parameter::SamplingTime) | eq. 11: `Ts = max(Ts_min, Ts_nom·(1 − δ·(μψ_b − μψ)/μψ_b))` |
/// | [`EstimatorNoiseScale`](Parameter::EstimatorNoiseScale) | eq. 12: `Q = Q_nom·(1 + ε·(μψ_b − μψ)/μψ_b)` |
/// | [`StateWeightScale`](Parameter::StateWeightScale) | rebalancing: `q = q_nom·g` |
/// | [`InputWeightScale`](Parameter::InputWeightScale) | rebalancing: `r = r_nom / g` |
///
/// (`_b`: the signal's baseline; unsubscripted: its current window; `Λψ` is replaced by
/// `Λψ − Λψ_b` under [`AsymmetryReference::DeviationFromBaseline`].) The laws are applied as
/// written: eq. 8 and 11 also *lengthen* the horizon and sampling time when `ψ` or `μψ` rise
/// above baseline. The horizon is proposed unrounded (the controller rounds it).
///
/// **Cost-weight rebalancing.** Beside eq. 8 the paper says that when `ψ` falls the cost
/// weights "could be rebalanced to emphasize more reliable control aspects, temporarily
/// prioritizing objectives that maintain higher mutual information with system responses". By
/// the chain rule `ψ = I(S,A;S') = I(S;S') + I(A;S'|S) = μψ + (ψ − μψ)`: the information the
/// outcome keeps about the state (the state term of the cost) and what the action adds beyond
/// it (the input term). The law compares how much of its baseline share each part kept:
///
/// ```text
/// d   = max(0, (ψ_b − ψ)/ψ_b)                       (ψ's relative loss, as in eq. 8)
/// r_S = clamp(μψ / μψ_b, 0, 1)                      (state share kept)
/// r_A = clamp((ψ − μψ) / (ψ_b − μψ_b), 0, 1)        (action share kept)
/// k   = η · d · (r_S − r_A)
/// g   = 1 + k          if k ≥ 0
///     = 1 / (1 − k)    if k < 0
/// ```
///
/// so the weight of the more reliable part rises by the factor `g` and the other falls by the
/// same factor (`q·r` is kept, the ratio `q/r` that shapes an MPC's solution moves by `g²`).
/// When `ψ` has not fallen both weights are proposed at nominal. With no action share at
/// baseline (`ψ_b − μψ_b ≤ min_baseline_bits`, as for a deterministic controller whose whole
/// input is `S`) there is nothing to compare and neither weight is proposed.
///
/// **Triggers.** Under [`AdaptWhen::OwnTrigger`] (the default) each law acts only while its
/// own metric crosses its threshold in the paper's direction ([`PaperPolicy::trigger`]):
///
/// | law | trigger ([`TwinSignal::crossings`]) |
/// |---|---|
/// | eq. 8, rebalancing | `ψ` down |
/// | eq. 9 | `Λψ` up |
/// | eq. 10 | `Λψ` down |
/// | eq. 11, eq. 12 | `μψ` down |
///
/// [`AdaptWhen::AnyAlarm`] applies every law on any alarm, [`AdaptWhen::Always`] on every
/// signal.
///
/// **Guards.** A law makes no proposal when a metric it reads is NaN or infinite, when a
/// baseline it divides by is at or below [`min_baseline_bits`](PaperSettings::min_baseline_bits),
/// when the parameter's nominal or min is not finite, or when its result is not finite. Under
/// [`AdaptWhen::OwnTrigger`] and [`AdaptWhen::AnyAlarm`] a signal without an alarm gets no
/// proposal at all.
///
/// ```
/// use infotwin::adapt::PaperPolicy;
/// use infotwin::metrics::EntanglementMetrics;
/// use infotwin::adapt::AdaptationPolicy;
/// use infotwin::signal::{CoreMetric, Crossings, TwinSignal};
/// use infotwin::traits::{Parameter, ParameterSpec, ParameterState};
///
/// let horizon = ParameterSpec {
///     parameter: Parameter::PredictionHorizon,
///     nominal: 20.0, min: 5.0, max: 30.0, max_rate_per_s: 4.0,
/// };
/// let params = [ParameterState { spec: horizon, value: 20.0 }];
/// let baseline = EntanglementMetrics { psi: 2.0, memory: 1.0, ..Default::default() };
/// let current = EntanglementMetrics { psi: 1.5, memory: 1.0, ..Default::default() };
/// // an alarm raised by μψ alone: not eq. 8's trigger
/// let mut signal = TwinSignal {
///     time_s: 3.0, channel: 0, current, baseline, alarm: true, cause: None,
///     crossings: Crossings::NONE.with(CoreMetric::Memory, false),
/// };
///
/// let mut policy = PaperPolicy::default(); // β = 1, the paper's triggers
/// let mut out = Vec::new();
/// policy.propose(&signal, &params, &mut out);
/// assert!(out.is_empty());
///
/// // ψ crosses its threshold downward: eq. 8 acts
/// signal.crossings = Crossings::NONE.with(CoreMetric::Psi, false);
/// policy.propose(&signal, &params, &mut out);
/// // eq. 8: 20·(1 − 1·(2.0 − 1.5)/2.0) = 15
/// assert_eq!(out.len(), 1);
/// assert_eq!(out[0].parameter, Parameter::PredictionHorizon);
/// assert!((out[0].value - 15.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PaperPolicy {
    settings: PaperSettings,
}

impl PaperPolicy {
    /// A policy with the given settings.
    ///
    /// # Errors
    /// [`SettingsError`] from [`PaperSettings::validate`].
    pub fn new(settings: PaperSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        Ok(PaperPolicy { settings })
    }

    /// The settings in force.
    pub fn settings(&self) -> &PaperSettings {
        &self.settings
    }

    /// The value the laws propose for `state.spec.parameter` under `current` and `baseline`
    /// metrics, or `None` when the law's guards refuse (see the type's docs). This ignores
    /// [`PaperSettings::when`]: it is the law alone.
    pub fn law(
        &self,
        state: &ParameterState,
        current: &EntanglementMetrics,
        baseline: &EntanglementMetrics,
    ) -> Option<f64> {
        let s = &self.settings;
        let nominal = state.spec.nominal;
        let min = state.spec.min;
        if !nominal.is_finite() {
            return None;
        }
        let value = match state.spec.parameter {
            Parameter::PredictionHorizon => {
                let d = relative_loss(baseline.psi, current.psi, s.min_baseline_bits)?;
                finite(min)?.max(nominal * (1.0 - s.beta * d))
            }
            Parameter::InputBoundScale => {
                let lambda = self.asymmetry(current, baseline)?;
                (1.0 + s.alpha * lambda.max(0.0)) * nominal
            }
            Parameter::DragCoefficient => {
                let lambda = self.asymmetry(current, baseline)?;
                nominal * (1.0 - s.gamma * lambda.min(0.0))
            }
            Parameter::SamplingTime => {
                let d = relative_loss(baseline.memory, current.memory, s.min_baseline_bits)?;
                finite(min)?.max(nominal * (1.0 - s.delta * d))
            }
            Parameter::EstimatorNoiseScale => {
                let d = relative_loss(baseline.memory, current.memory, s.min_baseline_bits)?;
                nominal * (1.0 + s.epsilon * d)
            }
            Parameter::StateWeightScale => nominal * self.rebalance(current, baseline)?,
            Parameter::InputWeightScale => nominal / self.rebalance(current, baseline)?,
            // no law in the paper: left to other policies (re-identification, the user's)
            _ => return None,
        };
        finite(value)
    }

    /// The paper's trigger of the law for `parameter`: the core metric and whether it must
    /// cross upward (`true`) or downward, or `None` for a parameter without a law (see the
    /// type's docs and [`AdaptWhen::OwnTrigger`]).
    pub fn trigger(parameter: Parameter) -> Option<(CoreMetric, bool)> {
        match parameter {
            Parameter::PredictionHorizon
            | Parameter::StateWeightScale
            | Parameter::InputWeightScale => Some((CoreMetric::Psi, false)),
            Parameter::InputBoundScale => Some((CoreMetric::Asymmetry, true)),
            Parameter::DragCoefficient => Some((CoreMetric::Asymmetry, false)),
            Parameter::SamplingTime | Parameter::EstimatorNoiseScale => {
                Some((CoreMetric::Memory, false))
            }
            _ => None,
        }
    }

    /// `Λψ` as eq. 9 and 10 read it.
    fn asymmetry(
        &self,
        current: &EntanglementMetrics,
        baseline: &EntanglementMetrics,
    ) -> Option<f64> {
        let lambda = finite(current.asymmetry)?;
        match self.settings.asymmetry {
            AsymmetryReference::Absolute => Some(lambda),
            AsymmetryReference::DeviationFromBaseline => finite(lambda - baseline.asymmetry),
        }
    }

    /// The rebalancing factor `g` (see the type's docs).
    fn rebalance(
        &self,
        current: &EntanglementMetrics,
        baseline: &EntanglementMetrics,
    ) -> Option<f64> {
        let eps = self.settings.min_baseline_bits;
        let d = relative_loss(baseline.psi, current.psi, eps)?.max(0.0);
        let r_state = relative_kept(baseline.memory, current.memory, eps)?;
        let r_action = relative_kept(
            baseline.psi - baseline.memory,
            current.psi - current.memory,
            eps,
        )?;
        let k = self.settings.eta * d * (r_state - r_action);
        let g = if k >= 0.0 { 1.0 + k } else { 1.0 / (1.0 - k) };
        finite(g)
    }
}

/// `Some(x)` when `x` is finite.
pub(crate) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `(baseline − current) / baseline`, or `None` when either is not finite or the baseline is
/// at or below `min_baseline`.
pub(crate) fn relative_loss(baseline: f64, current: f64, min_baseline: f64) -> Option<f64> {
    if !(baseline.is_finite() && current.is_finite()) || baseline <= min_baseline {
        return None;
    }
    finite((baseline - current) / baseline)
}

/// `clamp(current / baseline, 0, 1)`, with the guards of [`relative_loss`].
fn relative_kept(baseline: f64, current: f64, min_baseline: f64) -> Option<f64> {
    relative_loss(baseline, current, min_baseline)?;
    Some((current / baseline).clamp(0.0, 1.0))
}

impl AdaptationPolicy for PaperPolicy {
    fn name(&self) -> &str {
        match self.settings.when {
            AdaptWhen::AnyAlarm => "paper-any-alarm",
            AdaptWhen::OwnTrigger | AdaptWhen::Always => "paper",
        }
    }

    fn propose(
        &mut self,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        let when = self.settings.when;
        if when != AdaptWhen::Always && !signal.alarm {
            return;
        }
        for state in parameters {
            if when == AdaptWhen::OwnTrigger {
                let fires = Self::trigger(state.spec.parameter).is_some_and(|(m, up)| {
                    if up {
                        signal.crossings.up(m)
                    } else {
                        signal.crossings.down(m)
                    }
                });
                if !fires {
                    continue;
                }
            }
            if let Some(value) = self.law(state, &signal.current, &signal.baseline) {
                out.push(Adjustment {
                    parameter: state.spec.parameter,
                    value,
                });
            }
        }
    }
}

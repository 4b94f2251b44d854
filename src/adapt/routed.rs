use alloc::boxed::Box;
use alloc::vec::Vec;

use super::error::{all_non_negative, positive, require, reserve_exact, SettingsError};
use super::paper::{finite, relative_loss};
use super::regressor::Regressor;
use super::reident::{ReidentSettings, ReidentificationPolicy};
use super::AdaptationPolicy;
use crate::signal::{Cause, TwinSignal};
use crate::traits::{Adjustment, Parameter, ParameterState};

/// Settings of [`CauseRoutedPolicy`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CauseRoutedSettings {
    /// Route on the cause an online diagnosis named for the alarm under way
    /// ([`AdaptationPolicy::observe_cause`], e.g. the learned
    /// [`SignatureDiagnosis`](crate::twin::SignatureDiagnosis)) once it is named, instead of
    /// the rules' cause carried by the signal (default `true`). Before it is named, and with
    /// `false`, the signal's [`cause`](TwinSignal::cause) routes.
    pub prefer_learned: bool,
    /// On a model mismatch, engage the disturbance observer
    /// ([`Parameter::DisturbanceObserverGain`], see
    /// [`observer_level`](Self::observer_level)) beside
    /// re-identifying the model parameter (default `true`). With `false` the observer is
    /// engaged only when no model parameter can be re-identified (no regressor, its parameter
    /// not registered, or too little data for a fit).
    pub observer_with_reident: bool,
    /// Re-identify the model parameter on a model mismatch also when the controller's
    /// disturbance observer already runs at nominal (its
    /// [`DisturbanceObserverGain`](Parameter::DisturbanceObserverGain) registered with a
    /// `nominal` above zero: an offset-free controller). Default `false`: such an observer
    /// already absorbs the mismatch as an offset, while the regressor fits the parameter to
    /// transitions read through the nominal model, so the fit takes up the same mismatch a
    /// second time, and on a disturbance that is not a model change (a feed step) it
    /// "corrects" a model that is not wrong. With `false` the model remedy on such a
    /// controller is the observer alone (kept at its nominal). Protocol version 4 of the
    /// validation study (docs/VALIDATION.md) measures the difference.
    pub reident_with_nominal_observer: bool,
    /// Where in its envelope an engaged observer's gain is proposed:
    /// `min + level·(max − min)` of [`Parameter::DisturbanceObserverGain`], in `[0, 1]`.
    /// Default `0.5`: half way, so that an engaged observer (a remedy in force, not a
    /// saturation) is not reported as pinned at its bound; give the envelope a `max` of twice
    /// the gain meant.
    pub observer_level: f64,
    /// Keep the model remedy (the re-identified value, the engaged observer) once the alarm
    /// clears (default `true`): a corrected model is a correction, not a detour, and returning
    /// to a nominal that no longer matches the plant would bring the alarm back.
    /// [`reset`](AdaptationPolicy::reset) forgets it.
    pub keep_model_remedy: bool,
    /// Gain of the measurement-noise law on sensor degradation, per bit of state-entropy
    /// rise: `R = R_nom·2^(gain·max(0, H(S) − H_b(S)))`. Default `2.0`: noise that widens a
    /// signal's spread by a factor `k` raises its entropy by about `log2 k` bits and its
    /// variance by `k²`, so gain 2 scales `R` with the variance.
    pub measurement_gain: f64,
    /// `β` of the horizon law on environment change (eq. 8 made one-sided: only shortened).
    /// Default `1.0`.
    pub horizon_gain: f64,
    /// `ε` of the process-noise law on environment change (eq. 12 made one-sided: only
    /// raised). Default `1.0`.
    pub process_noise_gain: f64,
    /// Gain of the tube-margin law on environment change, in tube widths per unit of relative
    /// ψ loss: `m = m_nom + gain·max(0, (ψ_b − ψ)/ψ_b)` ([`Parameter::TubeMargin`]; only
    /// widened). Default `1.0`: a channel that has lost all its binding keeps the predicted
    /// states one more tube width inside their bounds.
    pub tube_gain: f64,
    /// Gain of the input-bound law on constraints too tight, per bit of asymmetry rise above
    /// baseline: `u = u_nom·(1 + gain·max(0, Λψ − Λψ_b))`. Default `0.5`.
    pub bound_gain: f64,
    /// A baseline metric at or below this many bits is treated as zero (its law makes no
    /// proposal). Default `1e-6`.
    pub min_baseline_bits: f64,
}

impl CauseRoutedSettings {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`SettingsError::Invalid`] when a gain is negative or not finite, `observer_level` is
    /// outside `[0, 1]`, or `min_baseline_bits` is not finite and positive.
    pub fn validate(&self) -> Result<(), SettingsError> {
        all_non_negative(&[
            ("measurement_gain", self.measurement_gain),
            ("horizon_gain", self.horizon_gain),
            ("process_noise_gain", self.process_noise_gain),
            ("tube_gain", self.tube_gain),
            ("bound_gain", self.bound_gain),
        ])?;
        require(
            (0.0..=1.0).contains(&self.observer_level),
            "observer_level",
            self.observer_level,
            "in [0, 1]",
        )?;
        positive("min_baseline_bits", self.min_baseline_bits)
    }
}

impl Default for CauseRoutedSettings {
    fn default() -> Self {
        CauseRoutedSettings {
            prefer_learned: true,
            observer_with_reident: true,
            reident_with_nominal_observer: false,
            observer_level: 0.5,
            keep_model_remedy: true,
            measurement_gain: 2.0,
            horizon_gain: 1.0,
            process_noise_gain: 1.0,
            tube_gain: 1.0,
            bound_gain: 0.5,
            min_baseline_bits: 1e-6,
        }
    }
}

/// Most distinct parameters [`CauseRoutedPolicy::skipped`] counts.
const SKIP_SLOTS: usize = 8;

/// The twin's own policy (name `"cause-routed"`): the diagnosed cause picks the remedy.
///
/// On a signal with an alarm, by the cause (the learned one once named, see
/// [`prefer_learned`](CauseRoutedSettings::prefer_learned); else the signal's):
///
/// | cause | remedy | parameter(s) and proposal |
/// |---|---|---|
/// | [`ModelMismatch`](Cause::ModelMismatch), [`PredictionModelError`](Cause::PredictionModelError) | re-identify the mismatched parameter; engage the disturbance observer | the regressor's [`parameter`](Regressor::parameter) at the least-squares `θ̂` (as [`ReidentificationPolicy`]); [`DisturbanceObserverGain`](Parameter::DisturbanceObserverGain) engaged ([`observer_level`](CauseRoutedSettings::observer_level) of its envelope) |
/// | [`SensorDegradation`](Cause::SensorDegradation) | trust the measurements less | [`MeasurementNoiseScale`](Parameter::MeasurementNoiseScale) `= nom·2^(gain·max(0, H(S) − H_b(S)))` |
/// | [`EnvironmentChange`](Cause::EnvironmentChange) | robustness | [`PredictionHorizon`](Parameter::PredictionHorizon) `= nom·(1 − β·max(0, (ψ_b − ψ)/ψ_b))`; [`TubeMargin`](Parameter::TubeMargin) `= nom + gain·max(0, (ψ_b − ψ)/ψ_b)`; [`EstimatorNoiseScale`](Parameter::EstimatorNoiseScale) `= nom·(1 + ε·max(0, (μψ_b − μψ)/μψ_b))` |
/// | [`ConstraintsTooTight`](Cause::ConstraintsTooTight) | relax the input bounds inside the envelope | [`InputBoundScale`](Parameter::InputBoundScale) `= nom·(1 + gain·max(0, Λψ − Λψ_b))` |
/// | [`Unknown`](Cause::Unknown), none | alert only | nothing (the feedback stage raises [`UnhandledAlarm`](super::AlertKind::UnhandledAlarm)) |
///
/// (`nom`: the parameter's `spec.nominal`; `_b`: the signal's baseline.) Every proposal goes
/// through the [`Feedback`](super::Feedback) stage, which keeps it inside the parameter's
/// envelope and rate limit. Parameters without a proposal hold during the alarm and return
/// toward nominal once the twin's deviation has cleared (the stage's hold time); the model
/// remedy is kept with [`keep_model_remedy`](CauseRoutedSettings::keep_model_remedy).
///
/// **A user's own controller.** The policy proposes only for parameters present in the
/// `parameters` slice (the controller's and the estimator's registered envelopes). A remedy
/// whose parameter is missing is skipped and counted per parameter ([`skipped`](Self::skipped)),
/// and when no remedy applies the feedback stage's unhandled-alarm alert says so. So a PI loop
/// exposing only a gain gets the re-identification of that gain (with a regressor for it) and
/// alerts for the rest; an MPC without state constraints has no tube to tighten, so its
/// environment remedy is the horizon and the process noise alone.
///
/// **On an offset-free controller.** Where the controller's disturbance observer already runs
/// at nominal (its [`DisturbanceObserverGain`](Parameter::DisturbanceObserverGain) registered
/// with the gain in force as `nominal`, and an envelope whose
/// [`observer_level`](CauseRoutedSettings::observer_level) point is that gain), a model
/// mismatch's observer proposal changes nothing, the return toward nominal keeps the observer
/// on, and the policy's other remedies (measurement noise, robustness, input bounds) act on
/// top of the classical remedy. The model parameter is not re-identified there unless
/// [`reident_with_nominal_observer`](CauseRoutedSettings::reident_with_nominal_observer) says
/// so. The validation study runs this as `cause-routed-observer` (docs/VALIDATION.md).
/// Under protocol version 3, which re-identified beside the running observer, it tracked
/// 0.1–1.1 % better than the offset-free MPC alone on every UAV fault (whose policy has no
/// regressor); on the CSTR it was better on two faults, 8.5 % worse on feed concentration
/// (the catalyst activity re-identified in 49 of 50 feed-concentration runs, a disturbance
/// taken for a model change) and diverged more on feed temperature. Under version 4, without
/// that re-identification, the UAV result held on a fresh range (0.1–0.9 % better on every
/// fault); on the CSTR it is within 0.3 % of the offset-free MPC on three faults (catalyst
/// decay to 13 digits) and 2.2 % better on fouling with an interval reaching 1, because the
/// twin names 48 of 50 feed steps a model mismatch there and the model remedy on this
/// controller is the observer it already has. Version 5 (the same policy; only the paper
/// policies' eq. 10 gain chosen on the tuning seeds) replicated both on seeds 4001–4050:
/// 0.1–1.1 % better than the offset-free MPC on every UAV fault, and on the CSTR equal to
/// it on all four faults (ratios within 4·10⁻⁶ of 1, the same divergences). A fit of the
/// parameter beside an unknown offset (`y = θ·φ + d`, what the observer takes) was tried on
/// development seeds and dropped: near the operating point `φ` barely varies, `θ̂` scattered
/// by ±0.2 and ran to its bounds in transients, and the CSTR tracked 4.5 times (catalyst
/// decay) to 19 times (feed concentration) worse than the offset-free MPC.
///
/// The learned cause is forgotten once no channel is alarmed (the episode is over). The
/// regressor's ring and the skip counts are allocated at construction: nothing on the
/// per-cycle path allocates.
#[derive(Clone, Debug)]
pub struct CauseRoutedPolicy<R = Box<dyn Regressor + Send>> {
    settings: CauseRoutedSettings,
    reident: Option<ReidentificationPolicy<R>>,
    /// The learned cause of the alarm under way, if named.
    learned: Option<Cause>,
    /// Per channel seen: alarmed at its last signal.
    alarmed: Vec<bool>,
    /// The model remedy in force: the identified value, whether the observer is engaged.
    identified: Option<f64>,
    observer_engaged: bool,
    skipped: Vec<(Parameter, u64)>,
}

impl CauseRoutedPolicy {
    /// A policy without a regressor: a model mismatch engages the disturbance observer only.
    ///
    /// # Errors
    /// [`SettingsError`] from [`CauseRoutedSettings::validate`].
    pub fn new(settings: CauseRoutedSettings) -> Result<Self, SettingsError> {
        Self::build(settings, None)
    }
}

impl<R: Regressor> CauseRoutedPolicy<R> {
    /// A policy that re-identifies `regressor`'s parameter on a model mismatch (fit settings
    /// `reident`; its `keep_identified` is ignored: see
    /// [`keep_model_remedy`](CauseRoutedSettings::keep_model_remedy)).
    ///
    /// # Errors
    /// [`SettingsError`] from either settings' `validate`, or when a buffer cannot be
    /// allocated.
    pub fn with_regressor(
        regressor: R,
        reident: ReidentSettings,
        settings: CauseRoutedSettings,
    ) -> Result<Self, SettingsError> {
        let fit = ReidentificationPolicy::new(regressor, reident)?;
        Self::build(settings, Some(fit))
    }

    fn build(
        settings: CauseRoutedSettings,
        reident: Option<ReidentificationPolicy<R>>,
    ) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut skipped = Vec::new();
        reserve_exact(&mut skipped, SKIP_SLOTS, "skip slots")?;
        let mut alarmed = Vec::new();
        reserve_exact(&mut alarmed, SKIP_SLOTS, "channels")?;
        Ok(CauseRoutedPolicy {
            settings,
            reident,
            learned: None,
            alarmed,
            identified: None,
            observer_engaged: false,
            skipped,
        })
    }

    /// The settings in force.
    pub fn settings(&self) -> &CauseRoutedSettings {
        &self.settings
    }

    /// The re-identification part, if the policy has a regressor.
    pub fn reidentification(&self) -> Option<&ReidentificationPolicy<R>> {
        self.reident.as_ref()
    }

    /// The learned cause of the alarm under way, once an online diagnosis has named it.
    pub fn learned_cause(&self) -> Option<Cause> {
        self.learned
    }

    /// How many times a remedy wanted each parameter the controller does not register
    /// (first wanted first; at most 8 parameters are counted).
    pub fn skipped(&self) -> &[(Parameter, u64)] {
        &self.skipped
    }

    /// The cause that routes `signal`.
    fn cause(&self, signal: &TwinSignal) -> Option<Cause> {
        match (self.settings.prefer_learned, self.learned) {
            (true, Some(c)) => Some(c),
            _ => signal.cause,
        }
    }

    /// Counts a remedy's missing parameter.
    fn skip(&mut self, parameter: Parameter) {
        if let Some(slot) = self.skipped.iter_mut().find(|s| s.0 == parameter) {
            slot.1 = slot.1.saturating_add(1);
        } else if self.skipped.len() < SKIP_SLOTS {
            self.skipped.push((parameter, 1));
        }
    }

    /// `parameter`'s state when it is registered, else counted as skipped.
    fn find(
        &mut self,
        parameters: &[ParameterState],
        parameter: Parameter,
    ) -> Option<ParameterState> {
        let found = parameters
            .iter()
            .find(|p| p.spec.parameter == parameter)
            .copied();
        if found.is_none() {
            self.skip(parameter);
        }
        found
    }

    /// Pushes `parameter = value` when `value` is finite.
    fn push(out: &mut Vec<Adjustment>, parameter: Parameter, value: Option<f64>) {
        if let Some(value) = value.and_then(finite) {
            out.push(Adjustment { parameter, value });
        }
    }

    /// The engaged observer's gain (see
    /// [`observer_level`](CauseRoutedSettings::observer_level)).
    fn observer(&self, p: &ParameterState) -> Adjustment {
        let (min, max) = (p.spec.min, p.spec.max);
        Adjustment {
            parameter: Parameter::DisturbanceObserverGain,
            value: min + self.settings.observer_level * (max - min),
        }
    }

    /// The model remedy: re-identification and/or the observer.
    fn model_remedy(&mut self, parameters: &[ParameterState], out: &mut Vec<Adjustment>) {
        let mut identified = false;
        let observer_at_nominal = parameters.iter().any(|p| {
            p.spec.parameter == Parameter::DisturbanceObserverGain && p.spec.nominal > 0.0
        });
        let fit = self.settings.reident_with_nominal_observer || !observer_at_nominal;
        if let Some(model) = self
            .reident
            .as_ref()
            .filter(|_| fit)
            .map(|r| r.regressor().parameter())
        {
            if self.find(parameters, model).is_some() {
                let theta = self
                    .reident
                    .as_mut()
                    .and_then(|r| r.usable_estimate())
                    .map(|f| f.theta)
                    .and_then(finite);
                if let Some(theta) = theta {
                    self.identified = Some(theta);
                    identified = true;
                    out.push(Adjustment {
                        parameter: model,
                        value: theta,
                    });
                }
            }
        }
        if identified && !self.settings.observer_with_reident {
            return;
        }
        if let Some(p) = self.find(parameters, Parameter::DisturbanceObserverGain) {
            self.observer_engaged = true;
            out.push(self.observer(&p));
        }
    }

    /// The proposals for an alarmed `signal` routed on `cause`.
    fn remedy(
        &mut self,
        cause: Cause,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        let s = self.settings;
        let (cur, base) = (&signal.current, &signal.baseline);
        let eps = s.min_baseline_bits;
        match cause {
            Cause::ModelMismatch | Cause::PredictionModelError => {
                self.model_remedy(parameters, out);
            }
            Cause::SensorDegradation => {
                if let Some(p) = self.find(parameters, Parameter::MeasurementNoiseScale) {
                    let rise = finite(cur.h_s - base.h_s).map(|d| d.max(0.0));
                    let value = rise.map(|d| p.spec.nominal * libm::exp2(s.measurement_gain * d));
                    Self::push(out, Parameter::MeasurementNoiseScale, value);
                }
            }
            Cause::EnvironmentChange => {
                if let Some(p) = self.find(parameters, Parameter::PredictionHorizon) {
                    let loss = relative_loss(base.psi, cur.psi, eps).map(|d| d.max(0.0));
                    let value =
                        loss.map(|d| (p.spec.nominal * (1.0 - s.horizon_gain * d)).max(p.spec.min));
                    Self::push(out, Parameter::PredictionHorizon, value);
                }
                if let Some(p) = self.find(parameters, Parameter::TubeMargin) {
                    let loss = relative_loss(base.psi, cur.psi, eps).map(|d| d.max(0.0));
                    let value = loss.map(|d| p.spec.nominal + s.tube_gain * d);
                    Self::push(out, Parameter::TubeMargin, value);
                }
                if let Some(p) = self.find(parameters, Parameter::EstimatorNoiseScale) {
                    let loss = relative_loss(base.memory, cur.memory, eps).map(|d| d.max(0.0));
                    let value = loss.map(|d| p.spec.nominal * (1.0 + s.process_noise_gain * d));
                    Self::push(out, Parameter::EstimatorNoiseScale, value);
                }
            }
            Cause::ConstraintsTooTight => {
                if let Some(p) = self.find(parameters, Parameter::InputBoundScale) {
                    let rise = finite(cur.asymmetry - base.asymmetry).map(|d| d.max(0.0));
                    let value = rise.map(|d| p.spec.nominal * (1.0 + s.bound_gain * d));
                    Self::push(out, Parameter::InputBoundScale, value);
                }
            }
            _ => {}
        }
    }

    /// Outside an alarm: keep the model remedy in force (see
    /// [`keep_model_remedy`](CauseRoutedSettings::keep_model_remedy)).
    fn keep(&self, parameters: &[ParameterState], out: &mut Vec<Adjustment>) {
        if !self.settings.keep_model_remedy {
            return;
        }
        let has = |q: Parameter| parameters.iter().find(|p| p.spec.parameter == q);
        if let (Some(value), Some(r)) = (self.identified, &self.reident) {
            let model = r.regressor().parameter();
            if has(model).is_some() {
                out.push(Adjustment {
                    parameter: model,
                    value,
                });
            }
        }
        if self.observer_engaged {
            if let Some(p) = has(Parameter::DisturbanceObserverGain) {
                out.push(self.observer(p));
            }
        }
    }
}

impl<R: Regressor> AdaptationPolicy for CauseRoutedPolicy<R> {
    fn name(&self) -> &str {
        "cause-routed"
    }

    fn propose(
        &mut self,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        // the episode: which channels are alarmed (a new channel index grows the list once)
        if let Some(a) = self.alarmed.get_mut(signal.channel) {
            *a = signal.alarm;
        } else if signal.channel < 1024 {
            self.alarmed.resize(signal.channel + 1, false);
            self.alarmed[signal.channel] = signal.alarm;
        }
        if !self.alarmed.iter().any(|&a| a) {
            self.learned = None;
        }
        if !signal.alarm {
            self.keep(parameters, out);
            return;
        }
        if let Some(cause) = self.cause(signal) {
            self.remedy(cause, signal, parameters, out);
        }
    }

    fn observe_transition(&mut self, estimate: &[f64], action: &[f64], next_estimate: &[f64]) {
        if let Some(r) = &mut self.reident {
            r.observe_transition(estimate, action, next_estimate);
        }
    }

    fn observe_cause(&mut self, time_s: f64, cause: Cause) {
        let _ = time_s;
        self.learned = Some(cause);
    }

    fn reset(&mut self) {
        if let Some(r) = &mut self.reident {
            r.reset();
        }
        self.learned = None;
        self.alarmed.clear();
        self.identified = None;
        self.observer_engaged = false;
        self.skipped.clear();
    }
}

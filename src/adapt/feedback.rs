use alloc::vec::Vec;

use super::alert::{Alert, AlertKind, Bound};
use super::bounded::{BoundedParameter, SpecError};
use super::error::{at_least_one, non_negative, reserve_exact, SettingsError};
use super::AdaptationPolicy;
use crate::signal::{Cause, TwinSignal};
use crate::traits::{Adjustment, Parameter, ParameterSpec, ParameterState};

/// Settings of [`Feedback`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedbackSettings {
    /// Hysteresis: parameters no policy proposes for return toward nominal only once no
    /// channel has raised an alarm for this long, in seconds. Default `2.0` s: longer than
    /// the flicker of a debounced detector around its threshold, short against the
    /// tens-of-seconds episodes of a wind or payload change.
    pub hold_s: f64,
    /// A parameter held at a bound of its envelope, with the policy asking for that bound or
    /// beyond, for this long while an alarm persists raises [`AlertKind::PinnedAtBound`], in seconds.
    /// Default `5.0` s: several times the hold time, so a bound touched in passing is not
    /// reported.
    pub pinned_alert_s: f64,
    /// A proposal outside the envelope by more than this fraction of `max − min` raises
    /// [`AlertKind::ProposalClamped`], dimensionless. Default `0.5`: the policy asked for half
    /// a range more than the envelope allows.
    pub clamp_alert_fraction: f64,
    /// An alarm persisting this long with no proposal for any alarmed channel raises
    /// [`AlertKind::UnhandledAlarm`], in seconds. Default `5.0` s.
    pub unhandled_alarm_s: f64,
    /// A value change smaller than this fraction of `max − min` is not emitted (unless it
    /// lands exactly on the value the parameter is heading for), dimensionless. Default `1e-9`.
    pub change_tolerance: f64,
    /// Most alerts kept until [`Feedback::drain_alerts`]; later ones are counted in
    /// [`Feedback::dropped_alerts`]. Allocated once. Default `64`.
    pub alert_capacity: usize,
    /// The slower clock of the stage, in calls of [`Feedback::update`] (cycles, when it is
    /// called once per control cycle): the full update — the policy's proposals, the moves,
    /// the alerts — runs on the first call, on every call where the alarm state of the
    /// signals changes (an alarm raised, or the last one cleared: the stage reacts at once),
    /// and otherwise once every `update_every` calls. A call in between only notes whether an
    /// alarm is up and the time elapsed; the next full update moves each parameter by at most
    /// its rate limit times the time elapsed since the previous full update, so rates per
    /// second hold while a controller sees fewer, larger steps (each step may cost it a
    /// re-derivation). Default `1`: every call is a full update.
    pub update_every: u32,
}

impl Default for FeedbackSettings {
    fn default() -> Self {
        FeedbackSettings {
            hold_s: 2.0,
            pinned_alert_s: 5.0,
            clamp_alert_fraction: 0.5,
            unhandled_alarm_s: 5.0,
            change_tolerance: 1e-9,
            alert_capacity: 64,
            update_every: 1,
        }
    }
}

impl FeedbackSettings {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`SettingsError::Invalid`] when a time, the clamp fraction or the tolerance is
    /// negative or not finite, or `update_every` is 0.
    pub fn validate(&self) -> Result<(), SettingsError> {
        at_least_one("update_every", self.update_every.into())?;
        non_negative("hold_s", self.hold_s)?;
        non_negative("pinned_alert_s", self.pinned_alert_s)?;
        non_negative("clamp_alert_fraction", self.clamp_alert_fraction)?;
        non_negative("unhandled_alarm_s", self.unhandled_alarm_s)?;
        non_negative("change_tolerance", self.change_tolerance)
    }
}

/// Errors building a [`Feedback`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FeedbackError {
    /// A parameter envelope is inconsistent.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A setting is invalid.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// The same parameter appears twice among the specs.
    #[error("parameter {0} is listed twice")]
    DuplicateParameter(Parameter),
}

/// The winning proposal of one cycle for one parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Target {
    value: f64,
    channel: usize,
    cause: Cause,
}

/// Per-parameter bookkeeping (the value itself lives in `Feedback::params`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Slot {
    /// The last value emitted (the value the controller holds).
    emitted: f64,
    /// This cycle's winning proposal.
    target: Option<Target>,
    /// When the parameter started being held at a bound during an alarm.
    pinned_since_s: Option<f64>,
    pinned_reported: bool,
    clamp_reported: bool,
}

/// The enforcement stage of the twin (section VI, module 6): turns a policy's proposals into
/// adjustments that never leave a parameter's envelope or its rate limit, returns parameters
/// to nominal once the alarms have cleared, and raises [`Alert`]s for deviations adaptation
/// cannot absorb.
///
/// Each full [`update`](Self::update) (every call by default; see
/// [`update_every`](FeedbackSettings::update_every) for the slower clock):
///
/// 1. asks the policy for proposals on every signal, showing it the current
///    [`states`](Self::states);
/// 2. keeps, per parameter, the proposal with the **largest move from the current value**
///    among all channels (the most demanding channel wins: a smaller move would leave its
///    deviation unanswered; ties go to the earlier signal); proposals that are not finite or
///    name a parameter not built in are ignored;
/// 3. moves each proposed parameter toward its proposal with
///    [`BoundedParameter::step_toward`] (clamped to `[min, max]`, at most
///    `max_rate_per_s · dt_s`, `dt_s` summed over the calls since the previous full update
///    when [`update_every`](FeedbackSettings::update_every) > 1); a parameter without a proposal holds its value while any
///    channel is alarmed and for [`hold_s`](FeedbackSettings::hold_s) after the last alarm,
///    then returns toward nominal at its rate limit ([`BoundedParameter::relax`]);
/// 4. pushes an [`Adjustment`] into `out` for each parameter whose value moved by more than
///    [`change_tolerance`](FeedbackSettings::change_tolerance) of its range since it was last
///    emitted, or landed exactly on where it was heading;
/// 5. raises alerts ([`AlertKind`]): pinned at a bound during an alarm, proposal clamped far
///    outside the envelope, alarm without any proposal, and all restored after an episode.
///    Each is raised once per occurrence, not every cycle.
///
/// It assumes the controller starts with every parameter at nominal. After construction no
/// call allocates except the pushes into the caller's `out` (reuse it) and a proposal buffer
/// that grows only if a policy proposes more per signal than ever before.
///
/// ```
/// use infotwin::adapt::{Feedback, FeedbackSettings, PaperPolicy};
/// use infotwin::metrics::EntanglementMetrics;
/// use infotwin::signal::{CoreMetric, Crossings, TwinSignal};
/// use infotwin::traits::{Parameter, ParameterSpec};
///
/// let horizon = ParameterSpec {
///     parameter: Parameter::PredictionHorizon,
///     nominal: 20.0, min: 5.0, max: 30.0, max_rate_per_s: 2.0,
/// };
/// let mut feedback = Feedback::new(&[horizon], FeedbackSettings::default())?; // hold 2 s
/// let mut policy = PaperPolicy::default();
/// let baseline = EntanglementMetrics { psi: 2.0, memory: 1.0, ..Default::default() };
/// let low = EntanglementMetrics { psi: 1.0, ..baseline }; // eq. 8 asks for Np = 10
/// // eq. 8's trigger: ψ crosses its threshold downward while the alarm is up
/// let psi_down = Crossings::NONE.with(CoreMetric::Psi, false);
/// let signal = |t: f64, current, alarm: bool| TwinSignal {
///     time_s: t, channel: 0, current, baseline, alarm, cause: None,
///     crossings: if alarm { psi_down } else { Crossings::NONE },
/// };
///
/// let mut out = Vec::new();
/// let dt = 0.5;
/// for k in 1..=4 {
///     out.clear();
///     let t = k as f64 * dt;
///     feedback.update(t, dt, &[signal(t, low, true)], &mut policy, &mut out);
/// }
/// // four steps of at most 2/s · 0.5 s
/// assert_eq!(feedback.value(Parameter::PredictionHorizon), Some(16.0));
/// assert_eq!(out[0].value, 16.0);
///
/// // the last alarm is at t = 2 s: held for 2 s, then back toward 20 at 2 per second
/// for k in 5..=20 {
///     out.clear();
///     let t = k as f64 * dt;
///     feedback.update(t, dt, &[signal(t, baseline, false)], &mut policy, &mut out);
///     if t < 4.0 {
///         assert_eq!(feedback.value(Parameter::PredictionHorizon), Some(16.0));
///     }
/// }
/// assert_eq!(feedback.value(Parameter::PredictionHorizon), Some(20.0));
/// assert!(feedback.alerts().iter().any(|a| a.message() == "all parameters back at nominal"));
/// # Ok::<(), infotwin::adapt::FeedbackError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Feedback {
    settings: FeedbackSettings,
    params: Vec<BoundedParameter>,
    /// The states shown to the policy (kept equal to `params`).
    states: Vec<ParameterState>,
    slots: Vec<Slot>,
    /// Proposal buffer, reused.
    proposals: Vec<Adjustment>,
    /// Time of the last update with an alarm.
    last_alarm_s: Option<f64>,
    /// Start of the current stretch of updates with an alarm.
    alarm_since_s: Option<f64>,
    /// Channel and cause of the last alarmed signal.
    last_source: (usize, Cause),
    /// Some proposal answered an alarmed signal in the current alarm stretch.
    alarm_answered: bool,
    unhandled_reported: bool,
    /// Some parameter has left nominal since the last `Restored`.
    displaced: bool,
    alerts: Vec<Alert>,
    dropped_alerts: u64,
    /// The slower clock: calls since the last full update, the time they covered, and whether
    /// an alarm was up at the last call (`None` before the first call).
    clock: Clock,
}

/// State of the stage's slower clock ([`FeedbackSettings::update_every`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Clock {
    calls: u32,
    elapsed_s: f64,
    alarmed: Option<bool>,
}

impl Feedback {
    /// One [`BoundedParameter`] per spec, each at its nominal value.
    ///
    /// # Errors
    /// [`FeedbackError::Spec`] for an inconsistent envelope,
    /// [`FeedbackError::DuplicateParameter`], or [`FeedbackError::Settings`] from
    /// [`FeedbackSettings::validate`] (also when the alert buffer cannot be allocated).
    pub fn new(specs: &[ParameterSpec], settings: FeedbackSettings) -> Result<Self, FeedbackError> {
        settings.validate()?;
        let mut params = Vec::with_capacity(specs.len());
        for (i, spec) in specs.iter().enumerate() {
            if specs[..i].iter().any(|o| o.parameter == spec.parameter) {
                return Err(FeedbackError::DuplicateParameter(spec.parameter));
            }
            params.push(BoundedParameter::new(*spec)?);
        }
        let states = params.iter().map(BoundedParameter::state).collect();
        let slots = params
            .iter()
            .map(|p| Slot {
                emitted: p.value(),
                target: None,
                pinned_since_s: None,
                pinned_reported: false,
                clamp_reported: false,
            })
            .collect();
        let mut alerts = Vec::new();
        reserve_exact(&mut alerts, settings.alert_capacity, "alert_capacity")?;
        Ok(Feedback {
            settings,
            proposals: Vec::with_capacity(2 * params.len() + 8),
            params,
            states,
            slots,
            last_alarm_s: None,
            alarm_since_s: None,
            last_source: (0, Cause::Unknown),
            alarm_answered: false,
            unhandled_reported: false,
            displaced: false,
            alerts,
            dropped_alerts: 0,
            clock: Clock::default(),
        })
    }

    /// The settings in force.
    pub fn settings(&self) -> &FeedbackSettings {
        &self.settings
    }

    /// Envelope and current value of every parameter, in the order of the specs.
    pub fn states(&self) -> &[ParameterState] {
        &self.states
    }

    /// Current value of `parameter`, or `None` when it was not built in.
    pub fn value(&self, parameter: Parameter) -> Option<f64> {
        self.states
            .iter()
            .find(|s| s.spec.parameter == parameter)
            .map(|s| s.value)
    }

    /// Time of the last update in which some channel raised an alarm.
    pub fn last_alarm_s(&self) -> Option<f64> {
        self.last_alarm_s
    }

    /// Alerts raised and not yet drained, oldest first.
    pub fn alerts(&self) -> &[Alert] {
        &self.alerts
    }

    /// Removes and returns the alerts raised so far, oldest first.
    pub fn drain_alerts(&mut self) -> alloc::vec::Drain<'_, Alert> {
        self.alerts.drain(..)
    }

    /// Alerts not kept because [`alert_capacity`](FeedbackSettings::alert_capacity) were
    /// waiting to be drained.
    pub fn dropped_alerts(&self) -> u64 {
        self.dropped_alerts
    }

    /// Back to the state after construction: every parameter at nominal, no alarm history,
    /// no alerts. Emits nothing: reset the controller (and the policy) too.
    pub fn reset(&mut self) {
        for ((p, state), slot) in self
            .params
            .iter_mut()
            .zip(&mut self.states)
            .zip(&mut self.slots)
        {
            if let Ok(fresh) = BoundedParameter::new(*p.spec()) {
                *p = fresh;
            }
            *state = p.state();
            *slot = Slot {
                emitted: p.value(),
                target: None,
                pinned_since_s: None,
                pinned_reported: false,
                clamp_reported: false,
            };
        }
        self.proposals.clear();
        self.last_alarm_s = None;
        self.alarm_since_s = None;
        self.last_source = (0, Cause::Unknown);
        self.alarm_answered = false;
        self.unhandled_reported = false;
        self.displaced = false;
        self.alerts.clear();
        self.dropped_alerts = 0;
        self.clock = Clock::default();
    }

    /// One feedback cycle at `time_s`, `dt_s` seconds after the previous one: collects the
    /// policy's proposals for `signals`, moves the parameters and pushes the adjustments that
    /// changed a value into `out` (which it does not clear). See the type's docs.
    ///
    /// With [`update_every`](FeedbackSettings::update_every) above 1, most calls only note the
    /// alarm state and the time (see the setting); the policy is then asked, and parameters
    /// move, on the slower clock and whenever the alarm state changes.
    ///
    /// A non-finite `time_s` makes the call a no-op; a non-positive or non-finite `dt_s`
    /// adds no time to move by (alarm bookkeeping still runs).
    pub fn update(
        &mut self,
        time_s: f64,
        dt_s: f64,
        signals: &[TwinSignal],
        policy: &mut dyn AdaptationPolicy,
        out: &mut Vec<Adjustment>,
    ) {
        if !time_s.is_finite() {
            return;
        }
        let alarmed = signals.iter().find(|s| s.alarm);
        let any_alarm = alarmed.is_some();
        let clock = &mut self.clock;
        if dt_s.is_finite() && dt_s > 0.0 {
            clock.elapsed_s += dt_s;
        }
        clock.calls = clock.calls.saturating_add(1);
        let due = clock.alarmed != Some(any_alarm) || clock.calls >= self.settings.update_every;
        if !due {
            // between full updates: keep the time of the last alarm exact (the hold runs
            // from it); an alarm raised or cleared makes the call due, so `alarm_since_s`
            // needs nothing here
            if let Some(s) = alarmed {
                self.last_alarm_s = Some(time_s);
                self.last_source = (s.channel, s.cause.unwrap_or(Cause::Unknown));
            }
            return;
        }
        let dt_s = clock.elapsed_s;
        *clock = Clock {
            calls: 0,
            elapsed_s: 0.0,
            alarmed: Some(any_alarm),
        };
        if let Some(s) = alarmed {
            self.last_alarm_s = Some(time_s);
            self.last_source = (s.channel, s.cause.unwrap_or(Cause::Unknown));
            if self.alarm_since_s.is_none() {
                self.alarm_since_s = Some(time_s);
                self.alarm_answered = false;
                self.unhandled_reported = false;
            }
        } else {
            self.alarm_since_s = None;
        }

        self.collect(signals, policy);
        let relax = self
            .last_alarm_s
            .is_none_or(|t| time_s - t >= self.settings.hold_s);

        let mut all_nominal = true;
        for i in 0..self.params.len() {
            self.move_one(i, time_s, dt_s, any_alarm, relax, out);
            let p = &self.params[i];
            all_nominal &= p.value() == p.spec().nominal;
        }

        if let (true, Some(since)) = (any_alarm, self.alarm_since_s) {
            if !self.alarm_answered
                && !self.unhandled_reported
                && time_s - since >= self.settings.unhandled_alarm_s
            {
                self.unhandled_reported = true;
                self.raise(time_s, AlertKind::UnhandledAlarm { since_s: since });
            }
        }
        if all_nominal && !any_alarm && self.displaced {
            self.displaced = false;
            self.raise(time_s, AlertKind::Restored);
        } else if !all_nominal {
            self.displaced = true;
        }
    }

    /// Asks the policy about every signal and keeps each parameter's winning proposal.
    fn collect(&mut self, signals: &[TwinSignal], policy: &mut dyn AdaptationPolicy) {
        for slot in &mut self.slots {
            slot.target = None;
        }
        let mut proposals = core::mem::take(&mut self.proposals);
        for s in signals {
            proposals.clear();
            policy.propose(s, &self.states, &mut proposals);
            for adj in &proposals {
                if !adj.value.is_finite() {
                    continue;
                }
                let Some(i) = self
                    .states
                    .iter()
                    .position(|st| st.spec.parameter == adj.parameter)
                else {
                    continue;
                };
                if s.alarm {
                    self.alarm_answered = true;
                }
                let current = self.states[i].value;
                let slot = &mut self.slots[i];
                let wins = slot
                    .target
                    .is_none_or(|t| (adj.value - current).abs() > (t.value - current).abs());
                if wins {
                    slot.target = Some(Target {
                        value: adj.value,
                        channel: s.channel,
                        cause: s.cause.unwrap_or(Cause::Unknown),
                    });
                }
            }
        }
        proposals.clear();
        self.proposals = proposals;
    }

    /// Moves parameter `i`, emits its adjustment and raises its alerts.
    fn move_one(
        &mut self,
        i: usize,
        time_s: f64,
        dt_s: f64,
        any_alarm: bool,
        relax: bool,
        out: &mut Vec<Adjustment>,
    ) {
        let settings = self.settings;
        let p = &mut self.params[i];
        let spec = *p.spec();
        let slot = self.slots[i];
        let range = spec.max - spec.min;
        let tol = settings.change_tolerance * range;
        let tol = if tol.is_finite() { tol } else { 0.0 };

        let goal = match slot.target {
            Some(t) => {
                p.step_toward(t.value, dt_s);
                Some(t.value.clamp(spec.min, spec.max))
            }
            None if relax => {
                p.relax(dt_s);
                Some(spec.nominal)
            }
            None => None,
        };
        let value = p.value();
        self.states[i].value = value;

        let moved = value != slot.emitted;
        if moved && ((value - slot.emitted).abs() > tol || goal == Some(value)) {
            self.slots[i].emitted = value;
            out.push(Adjustment {
                parameter: spec.parameter,
                value,
            });
        }

        let Some(t) = slot.target else {
            if !any_alarm {
                self.slots[i].clamp_reported = false;
            }
            self.slots[i].pinned_since_s = None;
            self.slots[i].pinned_reported = false;
            return;
        };

        // Proposal far outside the envelope.
        let allowed = t.value.clamp(spec.min, spec.max);
        let excess = (t.value - allowed).abs();
        if excess > settings.clamp_alert_fraction * range && excess > tol {
            if !self.slots[i].clamp_reported {
                self.slots[i].clamp_reported = true;
                self.raise_from(
                    time_s,
                    t,
                    AlertKind::ProposalClamped {
                        parameter: spec.parameter,
                        requested: t.value,
                        allowed,
                    },
                );
            }
        } else {
            self.slots[i].clamp_reported = false;
        }

        // Held at a bound while the alarm persists and the policy asks for it or beyond (a
        // proposal of the nominal value is no adaptation, even where the nominal is a bound).
        let asks_away = t.value != spec.nominal;
        let bound = if asks_away && t.value >= spec.max - tol && value >= spec.max - tol {
            Some(Bound::Max)
        } else if asks_away && t.value <= spec.min + tol && value <= spec.min + tol {
            Some(Bound::Min)
        } else {
            None
        };
        match (bound, any_alarm) {
            (Some(bound), true) => {
                let since = *self.slots[i].pinned_since_s.get_or_insert(time_s);
                if !self.slots[i].pinned_reported && time_s - since >= settings.pinned_alert_s {
                    self.slots[i].pinned_reported = true;
                    self.raise_from(
                        time_s,
                        t,
                        AlertKind::PinnedAtBound {
                            parameter: spec.parameter,
                            bound,
                            since_s: since,
                        },
                    );
                }
            }
            _ => {
                self.slots[i].pinned_since_s = None;
                self.slots[i].pinned_reported = false;
            }
        }
    }

    /// Raises an alert attributed to the last alarmed signal.
    fn raise(&mut self, time_s: f64, kind: AlertKind) {
        let (channel, cause) = self.last_source;
        self.push_alert(Alert {
            time_s,
            severity: kind.severity(),
            cause,
            channel,
            kind,
        });
    }

    /// Raises an alert attributed to the signal behind `target`.
    fn raise_from(&mut self, time_s: f64, target: Target, kind: AlertKind) {
        self.push_alert(Alert {
            time_s,
            severity: kind.severity(),
            cause: target.cause,
            channel: target.channel,
            kind,
        });
    }

    fn push_alert(&mut self, alert: Alert) {
        if self.alerts.len() < self.settings.alert_capacity {
            self.alerts.push(alert);
        } else {
            self.dropped_alerts = self.dropped_alerts.saturating_add(1);
        }
    }
}

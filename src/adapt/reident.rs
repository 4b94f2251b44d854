use alloc::boxed::Box;
use alloc::vec::Vec;

use super::error::{at_least_one, non_negative, positive, require, reserve_exact, SettingsError};
use super::paper::{finite, relative_loss};
use super::regressor::{Equation, Regressor};
use super::AdaptationPolicy;
use crate::signal::{Cause, TwinSignal};
use crate::traits::{Adjustment, Parameter, ParameterState};

/// Settings of [`ReidentificationPolicy`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReidentSettings {
    /// Number of recent equations kept for the least-squares fit (a ring, allocated once).
    /// Default `500`: 10 s of one equation per cycle at 50 Hz — long enough to average sensor
    /// noise, short enough that after a change most of the ring holds post-change data by the
    /// time a windowed detector raises its alarm.
    pub capacity: usize,
    /// Fewest equations in the ring for a fit. Default `20`.
    pub min_equations: usize,
    /// Smallest excitation `Σφ²` over the ring for a fit, in the regressor's units squared.
    /// The standard error of `θ̂` is `σ_y / √(Σφ²)` for equation noise `σ_y`, so
    /// `σ_y² / se²` is the threshold for a target standard error `se`. Default `1e-9`: it only
    /// refuses data without excitation (a vehicle at rest, a regressor that passed zeros).
    pub min_excitation: f64,
    /// Largest standard error of `θ̂`, in `θ`'s units, for a proposal; the error is estimated
    /// from the fit's residuals. Default `f64::INFINITY` (off).
    pub max_std_error: f64,
    /// Gain of the estimator-noise law, dimensionless. Default `1.0` (unit elasticity).
    pub noise_gain: f64,
    /// Gain of the input-bound law, per bit of asymmetry. Default `0.5` (as
    /// [`PaperSettings::alpha`](super::PaperSettings::alpha)).
    pub bound_gain: f64,
    /// Keep proposing the last identified model parameter on signals without an alarm
    /// (default `true`): a re-identified model is a correction, not a temporary detour, and returning
    /// to a nominal that no longer matches the plant would bring the alarm back. With `false`
    /// the feedback stage returns it to nominal after its hold time, like every other
    /// parameter. [`reset`](AdaptationPolicy::reset) forgets the identified value.
    pub keep_identified: bool,
    /// A baseline `μψ` at or below this many bits is treated as zero (no estimator-noise
    /// proposal). Default `1e-6` bits.
    pub min_baseline_bits: f64,
}

impl Default for ReidentSettings {
    fn default() -> Self {
        ReidentSettings {
            capacity: 500,
            min_equations: 20,
            min_excitation: 1e-9,
            max_std_error: f64::INFINITY,
            noise_gain: 1.0,
            bound_gain: 0.5,
            keep_identified: true,
            min_baseline_bits: 1e-6,
        }
    }
}

impl ReidentSettings {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`SettingsError::Invalid`] when `capacity` is 0, `min_equations` is 0 or above
    /// `capacity`, `min_excitation`, `noise_gain` or `bound_gain` is negative or not finite,
    /// `max_std_error` is NaN or not positive, or `min_baseline_bits` is not finite and
    /// positive.
    pub fn validate(&self) -> Result<(), SettingsError> {
        at_least_one("capacity", self.capacity as u64)?;
        require(
            self.min_equations != 0 && self.min_equations <= self.capacity,
            "min_equations",
            self.min_equations as f64,
            "between 1 and capacity",
        )?;
        non_negative("min_excitation", self.min_excitation)?;
        require(
            !(self.max_std_error.is_nan() || self.max_std_error <= 0.0),
            "max_std_error",
            self.max_std_error,
            "positive (it may be +inf)",
        )?;
        non_negative("noise_gain", self.noise_gain)?;
        non_negative("bound_gain", self.bound_gain)?;
        positive("min_baseline_bits", self.min_baseline_bits)
    }
}

/// A least-squares fit of `y = θ·φ` over the ring of a [`ReidentificationPolicy`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeastSquaresEstimate {
    /// `θ̂ = Σφy / Σφ²`.
    pub theta: f64,
    /// The excitation `Σφ²`.
    pub excitation: f64,
    /// Number of equations fitted.
    pub equations: usize,
    /// Standard error of `θ̂`, `√(s² / Σφ²)` with `s² = Σ(y − θ̂φ)² / (n − 1)`; `+∞` for one
    /// equation.
    pub std_error: f64,
}

/// Event-triggered re-identification (name `"reident"`): the twin decides *when* (an alarm)
/// and *which* parameter (the diagnosed cause), the data decide *how much*.
///
/// On a signal with an alarm, by [`TwinSignal::cause`]:
///
/// | cause | parameter | proposal |
/// |---|---|---|
/// | [`PredictionModelError`](Cause::PredictionModelError), [`ModelMismatch`](Cause::ModelMismatch) | the regressor's [`parameter`](Regressor::parameter) | the least-squares `θ̂ = Σφy / Σφ²` over the ring |
/// | [`EnvironmentChange`](Cause::EnvironmentChange) | [`EstimatorNoiseScale`](Parameter::EstimatorNoiseScale) | `Q_nom·(1 + noise_gain·max(0, (μψ_b − μψ)/μψ_b))` |
/// | [`ConstraintsTooTight`](Cause::ConstraintsTooTight) | [`InputBoundScale`](Parameter::InputBoundScale) | `u_nom·(1 + bound_gain·max(0, Λψ − Λψ_b))` |
/// | [`SensorDegradation`](Cause::SensorDegradation), [`Unknown`](Cause::Unknown), none | — | nothing (retuning the controller does not mend a sensor; the feedback stage alerts on an alarm nothing answers) |
///
/// (`_nom`: the parameter's `spec.nominal`; `_b`: the signal's baseline.) The two metric laws
/// are eq. 12 and eq. 9 made one-sided and referenced to the baseline: an environment change
/// never warrants trusting the model *more*, and a deterministic controller's asymmetry is
/// negative at baseline, so only its rise means tighter constraints.
///
/// The fit uses the last [`capacity`](ReidentSettings::capacity) equations the
/// [`Regressor`] made from transitions given to
/// [`observe_transition`](AdaptationPolicy::observe_transition) (a ring allocated at
/// construction: nothing is allocated per transition). It proposes only with at least
/// [`min_equations`](ReidentSettings::min_equations) equations, an excitation `Σφ²` above
/// [`min_excitation`](ReidentSettings::min_excitation) and a standard error at most
/// [`max_std_error`](ReidentSettings::max_std_error); otherwise it proposes nothing (the
/// feedback stage then holds the parameter). On signals without an alarm it proposes nothing
/// but, with [`keep_identified`](ReidentSettings::keep_identified), the last identified value.
/// Equations with NaN or infinite terms are discarded and counted.
///
/// Compared with [`PaperPolicy`](super::PaperPolicy), only the parameter the diagnosis points
/// to moves, and the model parameter's new value comes from data in the model's own units
/// instead of a sensitivity times a number of bits.
#[derive(Clone, Debug)]
pub struct ReidentificationPolicy<R = Box<dyn Regressor + Send>> {
    regressor: R,
    settings: ReidentSettings,
    ring: Vec<Equation>,
    /// Next slot to overwrite once the ring is full.
    head: usize,
    /// Equations accepted since construction or reset (identifies the ring's content).
    accepted: u64,
    rejected: u64,
    /// The last fit and the value of `accepted` it was made at.
    cached: Option<(u64, Option<LeastSquaresEstimate>)>,
    identified: Option<f64>,
}

impl<R: Regressor> ReidentificationPolicy<R> {
    /// A policy fitting the equations of `regressor`.
    ///
    /// # Errors
    /// [`SettingsError`] from [`ReidentSettings::validate`], or when the ring of `capacity`
    /// equations cannot be allocated.
    pub fn new(regressor: R, settings: ReidentSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        let mut ring = Vec::new();
        reserve_exact(&mut ring, settings.capacity, "capacity")?;
        Ok(ReidentificationPolicy {
            regressor,
            settings,
            ring,
            head: 0,
            accepted: 0,
            rejected: 0,
            cached: None,
            identified: None,
        })
    }

    /// The settings in force.
    pub fn settings(&self) -> &ReidentSettings {
        &self.settings
    }

    /// The regressor.
    pub fn regressor(&self) -> &R {
        &self.regressor
    }

    /// The regressor, to keep it in step with the plant (e.g. a new sampling time). The
    /// equations already in the ring are kept.
    pub fn regressor_mut(&mut self) -> &mut R {
        &mut self.regressor
    }

    /// Number of equations in the ring.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// True when the ring holds no equation.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Equations discarded because a term was NaN or infinite.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The last model-parameter value proposed from a fit, if any.
    pub fn identified(&self) -> Option<f64> {
        self.identified
    }

    /// The least-squares fit over the ring, or `None` when the ring is empty, `Σφ² = 0` or a
    /// sum overflows. This ignores the proposal thresholds (see the type's docs). `O(len)`.
    pub fn estimate(&self) -> Option<LeastSquaresEstimate> {
        let n = self.ring.len();
        let (mut sxx, mut sxy) = (0.0, 0.0);
        for e in &self.ring {
            sxx += e.phi * e.phi;
            sxy += e.phi * e.y;
        }
        if n == 0 || !(sxx.is_finite() && sxx > 0.0) {
            return None;
        }
        let theta = finite(sxy / sxx)?;
        let rss: f64 = self
            .ring
            .iter()
            .map(|e| {
                let r = e.y - theta * e.phi;
                r * r
            })
            .sum();
        let std_error = if n > 1 {
            libm::sqrt(rss / ((n - 1) as f64) / sxx)
        } else {
            f64::INFINITY
        };
        Some(LeastSquaresEstimate {
            theta,
            excitation: sxx,
            equations: n,
            std_error,
        })
    }

    /// The fit when it passes the proposal thresholds (cached while the ring is unchanged).
    pub(crate) fn usable_estimate(&mut self) -> Option<LeastSquaresEstimate> {
        let fit = match self.cached {
            Some((at, fit)) if at == self.accepted => fit,
            _ => {
                let fit = self.estimate();
                self.cached = Some((self.accepted, fit));
                fit
            }
        }?;
        let s = &self.settings;
        let ok = fit.equations >= s.min_equations
            && fit.excitation > s.min_excitation
            && fit.std_error <= s.max_std_error;
        ok.then_some(fit)
    }
    /// The proposal for an alarmed `signal`, by its cause (see the type's docs).
    fn answer(
        &mut self,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        model: Parameter,
    ) -> Option<Adjustment> {
        let s = self.settings;
        let (parameter, value) = match signal.cause? {
            Cause::PredictionModelError | Cause::ModelMismatch => {
                find(parameters, model)?;
                let theta = self.usable_estimate()?.theta;
                self.identified = Some(theta);
                (model, theta)
            }
            Cause::EnvironmentChange => {
                let p = find(parameters, Parameter::EstimatorNoiseScale)?;
                let loss = relative_loss(
                    signal.baseline.memory,
                    signal.current.memory,
                    s.min_baseline_bits,
                )?;
                (
                    Parameter::EstimatorNoiseScale,
                    p.spec.nominal * (1.0 + s.noise_gain * loss.max(0.0)),
                )
            }
            Cause::ConstraintsTooTight => {
                let p = find(parameters, Parameter::InputBoundScale)?;
                let rise = finite(signal.current.asymmetry - signal.baseline.asymmetry)?;
                (
                    Parameter::InputBoundScale,
                    p.spec.nominal * (1.0 + s.bound_gain * rise.max(0.0)),
                )
            }
            _ => return None,
        };
        Some(Adjustment {
            parameter,
            value: finite(value)?,
        })
    }
}

/// Whether `parameter` is in `parameters`, and its state.
fn find(parameters: &[ParameterState], parameter: Parameter) -> Option<&ParameterState> {
    parameters.iter().find(|p| p.spec.parameter == parameter)
}

impl<R: Regressor> AdaptationPolicy for ReidentificationPolicy<R> {
    fn name(&self) -> &str {
        "reident"
    }

    fn propose(
        &mut self,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        let model = self.regressor.parameter();
        if signal.alarm {
            if let Some(adj) = self.answer(signal, parameters, model) {
                out.push(adj);
            }
        } else if self.settings.keep_identified {
            // Outside an alarm the feedback stage would return the model to nominal; keep the
            // correction instead. (During an alarm an unproposed parameter is held anyway.)
            if let (Some(value), Some(_)) = (self.identified, find(parameters, model)) {
                out.push(Adjustment {
                    parameter: model,
                    value,
                });
            }
        }
    }

    fn observe_transition(&mut self, estimate: &[f64], action: &[f64], next_estimate: &[f64]) {
        let ReidentificationPolicy {
            regressor,
            settings,
            ring,
            head,
            accepted,
            rejected,
            ..
        } = self;
        let capacity = settings.capacity;
        regressor.equations(estimate, action, next_estimate, &mut |e: Equation| {
            if !(e.phi.is_finite() && e.y.is_finite()) {
                *rejected += 1;
                return;
            }
            if ring.len() < capacity {
                ring.push(e);
            } else if let Some(slot) = ring.get_mut(*head) {
                *slot = e;
                *head = (*head + 1) % capacity;
            }
            *accepted += 1;
        });
    }

    fn reset(&mut self) {
        self.ring.clear();
        self.head = 0;
        self.accepted = 0;
        self.rejected = 0;
        self.cached = None;
        self.identified = None;
    }
}

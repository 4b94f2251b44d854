//! The reference plants' controller shell (included with `#[path]`): the library's linear MPC
//! in error coordinates with a disturbance observer (offset-free MPC, the classical adaptive
//! baseline), each plant giving its own [`Law`] — how the error, the feed-forward and the
//! observer's correction form the action. Everything else delegates to the MPC.

use infotwin::mpc::LinearMpc;
use infotwin::traits::{
    Adjustment, ControlResult, Controller, ControllerError, InputError, Parameter, ParameterSpec,
};

/// The envelope of the MPC's sampling time (eq. 11): nominal `nominal_s`, shortened down to
/// `min_s`, never lengthened, by at most 0.01 s per second.
pub const fn sampling_time_envelope(nominal_s: f64, min_s: f64) -> ParameterSpec {
    ParameterSpec::new(Parameter::SamplingTime, nominal_s, min_s, nominal_s, 0.01)
}

/// What a plant adds around the MPC; [`OffsetFree`] does the rest (the slices' checks, the
/// solve, the observer's update).
pub trait Law {
    /// Estimate, reference and action sizes.
    const DIMS: (usize, usize, usize);
    /// Indices into the MPC's optimizer inputs of the one-step residuals the observer
    /// integrates, one per disturbance it estimates: `d̂ ← d̂ + g·r/Ts` (`Ts` the MPC's
    /// sampling time in force).
    const RESIDUALS: &'static [usize];
    /// The MPC's error input (its target is 0) from a checked `estimate` and finite
    /// `reference`.
    fn error(&mut self, mpc: &LinearMpc, estimate: &[f64], reference: &[f64], error: &mut [f64]);
    /// The action from the MPC's correction in `action`, the feed-forward of `reference` and
    /// the observer's disturbance estimate `d_hat` (zeros while it is off).
    fn action(&mut self, mpc: &LinearMpc, reference: &[f64], d_hat: &[f64], action: &mut [f64]);
}

/// The MPC, the plant's [`Law`] and the disturbance observer.
pub struct OffsetFree<L> {
    mpc: LinearMpc,
    law: L,
    /// Disturbance-observer gain per cycle (0: off).
    dob_gain: f64,
    /// The observer's estimates, one per [`Law::RESIDUALS`].
    d_hat: Vec<f64>,
    /// The MPC's error input and its (zero) target.
    error: Vec<f64>,
    target: Vec<f64>,
    /// The MPC's optimizer inputs, read for the residuals.
    inputs: Vec<f64>,
    /// The MPC's adjustable parameters and, once [`observer_envelope`](Self::observer_envelope)
    /// set it, the observer's gain.
    specs: Vec<ParameterSpec>,
}

impl<L: Law> OffsetFree<L> {
    /// Wraps `mpc` with `law`, the observer off.
    pub fn wrap(mpc: LinearMpc, law: L) -> Self {
        OffsetFree {
            d_hat: vec![0.0; L::RESIDUALS.len()],
            error: vec![0.0; mpc.state_dim()],
            target: vec![0.0; mpc.reference_dim()],
            inputs: vec![0.0; mpc.optimizer_input_dim()],
            specs: mpc.parameters().to_vec(),
            mpc,
            law,
            dob_gain: 0.0,
        }
    }
}

impl<L> OffsetFree<L> {
    /// The wrapped MPC.
    pub fn mpc(&self) -> &LinearMpc {
        &self.mpc
    }

    /// The wrapped MPC, mutably (for fault injection).
    pub fn mpc_mut(&mut self) -> &mut LinearMpc {
        &mut self.mpc
    }

    /// The plant's law.
    #[allow(dead_code)] // the reactor's feed-forward reads it, the quadrotor's does not
    pub fn law(&self) -> &L {
        &self.law
    }

    /// Offset-free MPC: the disturbance observer at `gain` per cycle in (0, 1]; 0 turns it
    /// off (what it estimates and how the action cancels it is the [`Law`]'s).
    pub fn with_disturbance_observer(mut self, gain: f64) -> Self {
        self.set_disturbance_observer(gain);
        self
    }

    /// Makes the observer's gain adjustable by the twin
    /// ([`Parameter::DisturbanceObserverGain`]): nominal the gain set so far (0, off, unless
    /// [`with_disturbance_observer`](Self::with_disturbance_observer) turned it on: then the
    /// policy's return toward nominal keeps it on), envelope `[0, 2·gain]` so that the
    /// cause-routed policy engages it at `gain` (half way), changing by at most `gain` per
    /// second.
    pub fn observer_envelope(mut self, gain: f64) -> Self {
        self.specs
            .retain(|s| s.parameter != Parameter::DisturbanceObserverGain);
        self.specs.push(ParameterSpec {
            parameter: Parameter::DisturbanceObserverGain,
            nominal: self.dob_gain.min(2.0 * gain),
            min: 0.0,
            max: 2.0 * gain,
            max_rate_per_s: gain,
        });
        self
    }

    /// Sets the disturbance observer's gain during a run (see
    /// [`with_disturbance_observer`](Self::with_disturbance_observer)); its estimate starts
    /// from where it is (zero if it was off).
    pub fn set_disturbance_observer(&mut self, gain: f64) {
        self.dob_gain = gain.clamp(0.0, 1.0);
    }
}

impl<L: Law> Controller for OffsetFree<L> {
    fn state_dim(&self) -> usize {
        L::DIMS.0
    }

    fn reference_dim(&self) -> usize {
        L::DIMS.1
    }

    fn action_dim(&self) -> usize {
        L::DIMS.2
    }

    fn compute(
        &mut self,
        estimate: &[f64],
        reference: &[f64],
        action: &mut [f64],
    ) -> ControlResult {
        self.check_compute_lengths(estimate, reference, action)?;
        InputError::check_finite("reference", reference)?;
        self.law
            .error(&self.mpc, estimate, reference, &mut self.error);
        let report = self.mpc.compute(&self.error, &self.target, action)?;
        if self.dob_gain > 0.0 {
            let ts = self.mpc.sampling_time_s();
            self.mpc.optimizer_inputs(&mut self.inputs);
            for (d, &i) in self.d_hat.iter_mut().zip(L::RESIDUALS) {
                let r = self.inputs[i];
                if r.is_finite() {
                    *d += self.dob_gain * r / ts;
                }
            }
        }
        self.law.action(&self.mpc, reference, &self.d_hat, action);
        Ok(report)
    }

    fn optimizer_input_dim(&self) -> usize {
        self.mpc.optimizer_input_dim()
    }

    fn optimizer_inputs(&self, out: &mut [f64]) {
        self.mpc.optimizer_inputs(out);
    }

    fn parameters(&self) -> &[ParameterSpec] {
        &self.specs
    }

    fn parameter_value(&self, parameter: Parameter) -> Option<f64> {
        match parameter {
            Parameter::DisturbanceObserverGain => self
                .specs
                .iter()
                .any(|s| s.parameter == parameter)
                .then_some(self.dob_gain),
            _ => self.mpc.parameter_value(parameter),
        }
    }

    fn apply(&mut self, adjustment: &Adjustment) -> Result<(), ControllerError> {
        let p = adjustment.parameter;
        if p != Parameter::DisturbanceObserverGain {
            return self.mpc.apply(adjustment);
        }
        let Some(s) = self.specs.iter().find(|s| s.parameter == p) else {
            return Err(ControllerError::UnsupportedParameter(p));
        };
        let v = adjustment.value;
        if !(v >= s.min && v <= s.max) {
            return Err(ControllerError::OutOfBounds {
                parameter: p,
                value: v,
                min: s.min,
                max: s.max,
            });
        }
        self.dob_gain = v;
        Ok(())
    }
}

//! The reference plants' controller shell (included with `#[path]`): the library's linear MPC
//! in error coordinates with a disturbance observer (offset-free MPC, the classical adaptive
//! baseline), each plant giving its own [`Law`] — how the error, the feed-forward and the
//! observer's correction form the action. Everything else delegates to the MPC.

use infotwin::mpc::LinearMpc;
use infotwin::traits::{
    Adjustment, ControlReport, Controller, ControllerError, Parameter, ParameterSpec,
};

/// What a plant adds around the MPC.
pub trait Law {
    /// Estimate, reference and action sizes.
    const DIMS: (usize, usize, usize);
    /// One cycle: the MPC's error input from `estimate` and `reference`, its solve, the
    /// observer's update at `dob_gain` (0: off), and the action.
    fn compute(
        &mut self,
        mpc: &mut LinearMpc,
        dob_gain: f64,
        estimate: &[f64],
        reference: &[f64],
        action: &mut [f64],
    ) -> Result<ControlReport, ControllerError>;
}

/// The MPC, the plant's [`Law`] and the disturbance observer's gain.
pub struct OffsetFree<L> {
    mpc: LinearMpc,
    law: L,
    /// Disturbance-observer gain per cycle (0: off).
    dob_gain: f64,
    /// The MPC's adjustable parameters and, once [`observer_envelope`](Self::observer_envelope)
    /// set it, the observer's gain.
    specs: Vec<ParameterSpec>,
}

impl<L> OffsetFree<L> {
    /// Wraps `mpc` with `law`, the observer off.
    pub fn wrap(mpc: LinearMpc, law: L) -> Self {
        OffsetFree {
            specs: mpc.parameters().to_vec(),
            mpc,
            law,
            dob_gain: 0.0,
        }
    }

    /// Makes the observer's gain adjustable by the twin
    /// ([`Parameter::DisturbanceObserverGain`]): nominal 0 (off), envelope `[0, 2·gain]` so
    /// that the cause-routed policy engages it at `gain` (half way), changing by at most
    /// `gain` per second.
    pub fn observer_envelope(mut self, gain: f64) -> Self {
        self.specs
            .retain(|s| s.parameter != Parameter::DisturbanceObserverGain);
        self.specs.push(ParameterSpec {
            parameter: Parameter::DisturbanceObserverGain,
            nominal: 0.0,
            min: 0.0,
            max: 2.0 * gain,
            max_rate_per_s: gain,
        });
        self
    }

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
    ) -> Result<ControlReport, ControllerError> {
        self.law
            .compute(&mut self.mpc, self.dob_gain, estimate, reference, action)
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

/// The part of a plant's `StateEstimator` impl that its Kalman filter `self.kf` answers: the
/// innovation, the process-noise scale (eq. 12) and the measurement-noise scale.
macro_rules! kalman_parts {
    () => {
        fn innovation(&self) -> &[f64] {
            self.kf.innovation()
        }

        fn noise_scale(&self) -> f64 {
            self.kf.noise_scale()
        }

        fn set_noise_scale(&mut self, scale: f64) -> bool {
            self.kf.set_noise_scale(scale)
        }

        fn measurement_noise_scale(&self) -> f64 {
            self.kf.measurement_noise_scale()
        }

        fn set_measurement_noise_scale(&mut self, scale: f64) -> bool {
            self.kf.set_measurement_noise_scale(scale)
        }
    };
}
pub(crate) use kalman_parts;

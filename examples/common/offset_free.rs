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
}

impl<L> OffsetFree<L> {
    /// Wraps `mpc` with `law`, the observer off.
    pub fn wrap(mpc: LinearMpc, law: L) -> Self {
        OffsetFree {
            mpc,
            law,
            dob_gain: 0.0,
        }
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
        self.mpc.parameters()
    }

    fn parameter_value(&self, parameter: Parameter) -> Option<f64> {
        self.mpc.parameter_value(parameter)
    }

    fn apply(&mut self, adjustment: &Adjustment) -> Result<(), ControllerError> {
        self.mpc.apply(adjustment)
    }
}

/// The part of a plant's `StateEstimator` impl that its Kalman filter `self.kf` answers: the
/// innovation and the process-noise scale (eq. 12).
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
    };
}
pub(crate) use kalman_parts;

//! The reference plants' controller shell (included with `#[path]`): the library's linear MPC
//! in error coordinates with a disturbance observer (offset-free MPC, the classical adaptive
//! baseline), each plant giving its own [`Law`] — how the error, the feed-forward and the
//! observer's correction form the action. Everything else delegates to the MPC.

use infotwin::mpc::LinearMpc;
use infotwin::traits::{
    Adjustment, ControlResult, Controller, ControllerError, InputError, Parameter, ParameterSpec,
};

/// What a plant adds around the MPC; [`OffsetFree`] does the rest (the slices' checks, the
/// solve, the observer's update).
pub trait Law {
    /// Estimate, reference and action sizes.
    const DIMS: (usize, usize, usize);
    /// Indices into the MPC's optimizer inputs of the one-step residuals the observer
    /// integrates, one per disturbance it estimates: `d̂ ← d̂ + g·r/DT_S`.
    const RESIDUALS: &'static [usize];
    /// Control period, s.
    const DT_S: f64;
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
}

impl<L: Law> OffsetFree<L> {
    /// Wraps `mpc` with `law`, the observer off.
    pub fn wrap(mpc: LinearMpc, law: L) -> Self {
        OffsetFree {
            d_hat: vec![0.0; L::RESIDUALS.len()],
            error: vec![0.0; mpc.state_dim()],
            target: vec![0.0; mpc.reference_dim()],
            inputs: vec![0.0; mpc.optimizer_input_dim()],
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
        let (nx, nr, nu) = L::DIMS;
        InputError::check_len("estimate", estimate, nx)?;
        InputError::check_len("reference", reference, nr)?;
        InputError::check_len("action", action, nu)?;
        InputError::check_finite("reference", reference)?;
        self.law
            .error(&self.mpc, estimate, reference, &mut self.error);
        let report = self.mpc.compute(&self.error, &self.target, action)?;
        if self.dob_gain > 0.0 {
            self.mpc.optimizer_inputs(&mut self.inputs);
            for (d, &i) in self.d_hat.iter_mut().zip(L::RESIDUALS) {
                let r = self.inputs[i];
                if r.is_finite() {
                    *d += self.dob_gain * r / L::DT_S;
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
        self.mpc.parameters()
    }

    fn parameter_value(&self, parameter: Parameter) -> Option<f64> {
        self.mpc.parameter_value(parameter)
    }

    fn apply(&mut self, adjustment: &Adjustment) -> Result<(), ControllerError> {
        self.mpc.apply(adjustment)
    }
}

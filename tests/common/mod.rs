//! The toy loop shared by the closed-loop tests (`tests/runner.rs`, `tests/parallel.rs`): an
//! integrator plant, the library's pass-through estimator and a proportional controller with one adaptable
//! gain.
#![allow(dead_code)]

use infotwin::traits::{
    Adjustment, ControlReport, Controller, ControllerError, ParameterSpec, Plant, PlantError,
};

/// x' = x + dt·(u + d), measured exactly; d switches on at `fault_s`.
pub struct Integrator {
    pub x: f64,
    pub t: f64,
    pub fault_s: f64,
}

impl Plant for Integrator {
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, u: &[f64], dt: f64) -> Result<(), PlantError> {
        let d = if self.t >= self.fault_s { 0.5 } else { 0.0 };
        self.x += dt * (u[0] + d) + 0.01 * (self.t * 37.0).sin();
        self.t += dt;
        if self.x.abs() > 1e6 {
            return Err(PlantError::Diverged { time_s: self.t });
        }
        Ok(())
    }
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        y[0] = self.x;
        Ok(())
    }
}

/// The library's pass-through estimator (the measurement is the state).
pub use infotwin::estimate::PassThrough;

pub struct Proportional {
    pub gain: f64,
    pub error: f64,
    pub spec: [ParameterSpec; 1],
}

impl Controller for Proportional {
    fn state_dim(&self) -> usize {
        1
    }
    fn reference_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn compute(
        &mut self,
        x: &[f64],
        r: &[f64],
        u: &mut [f64],
    ) -> Result<ControlReport, ControllerError> {
        if !r[0].is_finite() {
            return Err(ControllerError::NonFinite {
                what: "reference",
                index: 0,
            });
        }
        self.error = x[0] - r[0];
        u[0] = (-self.gain * self.error).clamp(-2.0, 2.0);
        // no optimizer: no status, cost or constraints to report
        Ok(ControlReport::plain())
    }
    fn optimizer_input_dim(&self) -> usize {
        2
    }
    fn optimizer_inputs(&self, out: &mut [f64]) {
        out[0] = self.error;
        out[1] = self.error.powi(2);
    }
    fn parameters(&self) -> &[ParameterSpec] {
        &self.spec
    }
    fn apply(&mut self, adj: &Adjustment) -> Result<(), ControllerError> {
        let s = self.spec[0];
        if adj.parameter != s.parameter {
            return Err(ControllerError::UnsupportedParameter(adj.parameter));
        }
        if adj.value < s.min || adj.value > s.max {
            return Err(ControllerError::OutOfBounds {
                parameter: s.parameter,
                value: adj.value,
                min: s.min,
                max: s.max,
            });
        }
        self.gain = adj.value;
        Ok(())
    }
}

/// Proposes a state-weight scale of 3 whenever any channel is alarmed.
pub struct RaiseGain;

impl infotwin::adapt::AdaptationPolicy for RaiseGain {
    fn name(&self) -> &str {
        "raise-gain"
    }
    fn propose(
        &mut self,
        signal: &infotwin::signal::TwinSignal,
        _params: &[infotwin::traits::ParameterState],
        out: &mut Vec<Adjustment>,
    ) {
        if signal.alarm {
            out.push(Adjustment {
                parameter: infotwin::traits::Parameter::StateWeightScale,
                value: 3.0,
            });
        }
    }
}

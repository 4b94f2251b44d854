//! Fault injection for closed-loop tests: parts of the loop failing on purpose.
//!
//! * [`NanMeasurements`] wraps any [`Plant`] and replaces a seeded random share of its
//!   measurements with NaN (a dropped sensor packet). The estimator rejects them (the runner
//!   reports [`InputError::NonFinite`](crate::traits::InputError::NonFinite) in
//!   [`Cycle::estimator_error`](super::Cycle::estimator_error)) and propagates its estimate.
//! * Solver failures are injected inside the MPC, where the fallback lives:
//!   [`LinearMpc::inject_solve_failures`](crate::mpc::LinearMpc::inject_solve_failures).
//! * Stopping the twin is [`ClosedLoop::take_twin`](super::ClosedLoop::take_twin) (the loop
//!   runs on unmonitored).
//!
//! Every draw comes from a seeded generator: the same seed fails the same cycles.
//!
//! ```
//! use infotwin::runner::faults::NanMeasurements;
//! use infotwin::traits::{Plant, PlantError};
//!
//! struct Constant;
//! impl Plant for Constant {
//!     fn input_dim(&self) -> usize { 1 }
//!     fn output_dim(&self) -> usize { 1 }
//!     fn time_s(&self) -> f64 { 0.0 }
//!     fn step(&mut self, _: &[f64], _: f64) -> Result<(), PlantError> { Ok(()) }
//!     fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> { y[0] = 1.0; Ok(()) }
//! }
//!
//! let mut p = NanMeasurements::new(Constant, 0.5, 7)?;
//! let mut y = [0.0];
//! let nan = (0..1000).filter(|_| { p.measure(&mut y).unwrap(); y[0].is_nan() }).count();
//! assert_eq!(nan as u64, p.injected());
//! assert!((400..600).contains(&nan));
//! # Ok::<(), infotwin::runner::faults::InjectionError>(())
//! ```

use crate::rng::Draws;
use crate::traits::{Plant, PlantError};

/// A fault-injection setting outside its range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{what} = {value} is invalid: must be in [0, 1]")]
pub struct InjectionError {
    /// Which setting.
    pub what: &'static str,
    /// The rejected value.
    pub value: f64,
}

/// Checks a probability.
fn probability(what: &'static str, value: f64) -> Result<f64, InjectionError> {
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(InjectionError { what, value })
    }
}

/// A plant whose measurements are lost (all values NaN) with probability `p` per call.
#[derive(Clone, Debug)]
pub struct NanMeasurements<P> {
    inner: P,
    draws: Draws,
    injected: u64,
}

impl<P: Plant> NanMeasurements<P> {
    /// Wraps `inner`; `probability` in `[0, 1]` (0: never), draws seeded by `seed`.
    ///
    /// # Errors
    /// [`InjectionError`] for a probability outside `[0, 1]` (or NaN).
    pub fn new(inner: P, probability: f64, seed: u64) -> Result<Self, InjectionError> {
        Ok(NanMeasurements {
            inner,
            draws: Draws::new(
                self::probability("NaN measurement probability", probability)?,
                seed,
            ),
            injected: 0,
        })
    }

    /// The wrapped plant.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// The wrapped plant, mutably (to apply scenario faults).
    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.inner
    }

    /// Measurements replaced by NaN so far.
    pub fn injected(&self) -> u64 {
        self.injected
    }
}

impl<P: Plant> Plant for NanMeasurements<P> {
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }

    fn output_dim(&self) -> usize {
        self.inner.output_dim()
    }

    fn time_s(&self) -> f64 {
        self.inner.time_s()
    }

    fn step(&mut self, action: &[f64], dt_s: f64) -> Result<(), PlantError> {
        self.inner.step(action, dt_s)
    }

    /// The inner plant measures first (its noise generator advances as without injection),
    /// then the whole measurement is replaced by NaN on a hit.
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        self.inner.measure(y)?;
        if self.draws.hit() {
            y.iter_mut().for_each(|v| *v = f64::NAN);
            self.injected += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_probabilities_are_refused() {
        #[derive(Debug)]
        struct P;
        impl Plant for P {
            fn input_dim(&self) -> usize {
                0
            }
            fn output_dim(&self) -> usize {
                1
            }
            fn time_s(&self) -> f64 {
                0.0
            }
            fn step(&mut self, _: &[f64], _: f64) -> Result<(), PlantError> {
                Ok(())
            }
            fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
                y[0] = 2.0;
                Ok(())
            }
        }
        for bad in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
            let e = NanMeasurements::new(P, bad, 1).unwrap_err();
            assert!(e.to_string().contains("must be in [0, 1]"), "{e}");
        }
        let mut never = NanMeasurements::new(P, 0.0, 1).unwrap();
        let mut always = NanMeasurements::new(P, 1.0, 1).unwrap();
        let mut y = [0.0];
        for _ in 0..100 {
            never.measure(&mut y).unwrap();
            assert_eq!(y[0], 2.0);
            always.measure(&mut y).unwrap();
            assert!(y[0].is_nan());
        }
        assert_eq!((never.injected(), always.injected()), (0, 100));
    }
}

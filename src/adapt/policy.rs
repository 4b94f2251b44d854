use alloc::vec::Vec;

use crate::signal::TwinSignal;
use crate::traits::{Adjustment, ParameterState};

/// Turns twin signals into parameter adjustments.
///
/// A policy proposes; it does not enforce. The caller (the twin's feedback stage) clamps every
/// proposal into the parameter's envelope and rate limit before
/// [`Controller::apply`](crate::traits::Controller::apply) sees it.
///
/// Object safe: the twin holds `Box<dyn AdaptationPolicy + Send>`.
pub trait AdaptationPolicy {
    /// Short `kebab-case` name, as given on command lines.
    fn name(&self) -> &str;

    /// Appends proposed adjustments for `signal` to `out`, given the current `parameters`.
    fn propose(
        &mut self,
        signal: &TwinSignal,
        parameters: &[ParameterState],
        out: &mut Vec<Adjustment>,
    );

    /// Sees one control cycle's state estimate, applied action and the next estimate, for
    /// policies that learn from data (re-identification). No-op by default.
    fn observe_transition(&mut self, estimate: &[f64], action: &[f64], next_estimate: &[f64]) {
        let _ = (estimate, action, next_estimate);
    }

    /// Forgets any internal state (called when a run restarts). No-op by default.
    fn reset(&mut self) {}
}

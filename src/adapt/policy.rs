use alloc::vec::Vec;

use crate::signal::{Cause, TwinSignal};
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

    /// Sees a cause an online diagnosis named at `time_s` for the alarm under way (the twin's
    /// [`TwinReport::diagnoses`](crate::twin::TwinReport::diagnoses), e.g. the learned
    /// [`SignatureDiagnosis`](crate::twin::SignatureDiagnosis)), for policies that route on
    /// the cause; the runner calls it before the cycle's proposals. No-op by default.
    fn observe_cause(&mut self, time_s: f64, cause: Cause) {
        let _ = (time_s, cause);
    }

    /// Forgets any internal state (called when a run restarts). No-op by default.
    fn reset(&mut self) {}
}

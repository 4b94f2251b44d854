use alloc::vec::Vec;

use super::{Adjustment, ParameterState};
use crate::metrics::EntanglementMetrics;

/// What the twin tells a policy about one channel at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwinSignal {
    /// Time of the signal, in seconds.
    pub time_s: f64,
    /// Metrics of the current window.
    pub current: EntanglementMetrics,
    /// Baseline (nominal) metrics.
    pub baseline: EntanglementMetrics,
    /// True while the detector raises an alarm on this channel.
    pub alarm: bool,
}

/// Turns twin signals into parameter adjustments.
///
/// A policy proposes; it does not enforce. The caller (the twin's feedback stage) clamps every
/// proposal into the parameter's envelope and rate limit before
/// [`Controller::apply`](super::Controller::apply) sees it.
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

    /// Forgets any internal state (called when a run restarts). No-op by default.
    fn reset(&mut self) {}
}

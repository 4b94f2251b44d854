use crate::signal::Cause;
use crate::traits::Parameter;

/// How urgent an [`Alert`] is (ordered: `Info < Warning < Critical`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Severity {
    /// For the record; nothing to do.
    Info,
    /// Adaptation is straining; an operator should look.
    Warning,
    /// Adaptation has run out of room while the deviation persists: a system-level update
    /// (re-identification, re-design) is needed.
    Critical,
}

impl Severity {
    /// `snake_case` name, as written in reports.
    pub fn name(self) -> &'static str {
        match self {
            Severity::Info => "info",
            Severity::Warning => "warning",
            Severity::Critical => "critical",
        }
    }
}

crate::signal::display_by_name!(Severity);

/// Which end of a parameter's envelope.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bound {
    /// `spec.min`.
    Min,
    /// `spec.max`.
    Max,
}

/// What an [`Alert`] reports, with its evidence.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum AlertKind {
    /// The parameter has sat at a bound of its envelope, with the policy asking for that bound
    /// or beyond (and not for the nominal value), for at least [`FeedbackSettings::pinned_alert_s`](super::FeedbackSettings::pinned_alert_s)
    /// while an alarm persisted ([`Severity::Critical`]).
    PinnedAtBound {
        /// Which parameter.
        parameter: Parameter,
        /// Which bound.
        bound: Bound,
        /// When it reached the bound, in seconds.
        since_s: f64,
    },
    /// A proposal lay outside the envelope by more than
    /// [`FeedbackSettings::clamp_alert_fraction`](super::FeedbackSettings::clamp_alert_fraction)
    /// of its range ([`Severity::Warning`]).
    ProposalClamped {
        /// Which parameter.
        parameter: Parameter,
        /// The value the policy asked for.
        requested: f64,
        /// The nearest value inside the envelope.
        allowed: f64,
    },
    /// An alarm has persisted for
    /// [`FeedbackSettings::unhandled_alarm_s`](super::FeedbackSettings::unhandled_alarm_s)
    /// without the policy proposing anything for an alarmed channel ([`Severity::Warning`]).
    UnhandledAlarm {
        /// When the alarm began, in seconds.
        since_s: f64,
    },
    /// After an episode every parameter is back at nominal and no alarm is raised
    /// ([`Severity::Info`]).
    Restored,
    /// The twin stopped (its thread panicked or ended): the control loop runs on unmonitored
    /// ([`Severity::Critical`]).
    TwinStopped,
}

impl AlertKind {
    /// The severity this kind of alert is raised with.
    pub fn severity(&self) -> Severity {
        match self {
            AlertKind::PinnedAtBound { .. } | AlertKind::TwinStopped => Severity::Critical,
            AlertKind::ProposalClamped { .. } | AlertKind::UnhandledAlarm { .. } => {
                Severity::Warning
            }
            AlertKind::Restored => Severity::Info,
        }
    }

    /// One line for an operator.
    pub fn message(&self) -> &'static str {
        match self {
            AlertKind::PinnedAtBound { .. } => {
                "parameter pinned at its bound while the alarm persists: beyond what adaptation can handle"
            }
            AlertKind::ProposalClamped { .. } => {
                "proposal far outside the parameter's envelope: the deviation exceeds the adaptation range"
            }
            AlertKind::UnhandledAlarm { .. } => {
                "alarm persists and the policy proposes no adaptation for it"
            }
            AlertKind::Restored => "all parameters back at nominal",
            AlertKind::TwinStopped => "the twin stopped: the control loop runs unmonitored",
        }
    }

    /// The parameter the alert is about, if any.
    pub fn parameter(&self) -> Option<Parameter> {
        match self {
            AlertKind::PinnedAtBound { parameter, .. }
            | AlertKind::ProposalClamped { parameter, .. } => Some(*parameter),
            AlertKind::UnhandledAlarm { .. } | AlertKind::Restored | AlertKind::TwinStopped => None,
        }
    }
}

/// A deviation the feedback stage reports instead of (or beside) adapting: the paper's
/// "detailed alerts for significant issues requiring system-level updates" (section VI,
/// module 6). Raised by [`Feedback`](super::Feedback).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alert {
    /// When it was raised, in seconds.
    pub time_s: f64,
    /// How urgent it is.
    pub severity: Severity,
    /// The diagnosed cause of the alarm behind it ([`Cause::Unknown`] when none was given).
    pub cause: Cause,
    /// The channel whose signal it stems from.
    pub channel: usize,
    /// What happened, with the evidence.
    pub kind: AlertKind,
}

impl Alert {
    /// The alert raised when the twin stops at `time_s`.
    pub fn twin_stopped(time_s: f64) -> Self {
        Alert {
            time_s,
            severity: Severity::Critical,
            cause: Cause::Unknown,
            channel: 0,
            kind: AlertKind::TwinStopped,
        }
    }

    /// One line for an operator (see [`AlertKind::message`]).
    pub fn message(&self) -> &'static str {
        self.kind.message()
    }
}

impl core::fmt::Display for Alert {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "t = {:.3} s [{}] channel {} ({}): {}",
            self.time_s,
            self.severity,
            self.channel,
            self.cause,
            self.kind.message()
        )?;
        match self.kind {
            AlertKind::PinnedAtBound {
                parameter,
                bound,
                since_s,
            } => write!(f, "; {parameter} at {bound:?} since t = {since_s:.3} s"),
            AlertKind::ProposalClamped {
                parameter,
                requested,
                allowed,
            } => write!(f, "; {parameter}: asked {requested}, allowed {allowed}"),
            AlertKind::UnhandledAlarm { since_s } => write!(f, "; since t = {since_s:.3} s"),
            AlertKind::Restored | AlertKind::TwinStopped => Ok(()),
        }
    }
}

//! Feedback: adaptation policies, and the stage that keeps every adjustment inside its safe
//! envelope (section VI, module 6 of the paper).
//!
//! Policies ([`AdaptationPolicy`]) propose from the twin's
//! [`TwinSignal`](crate::signal::TwinSignal); [`Feedback`] enforces.
//!
//! | type | role |
//! |---|---|
//! | [`PaperPolicy`] | the paper's laws, eq. 8–12, and the cost-weight rebalancing beside eq. 8, each on its own trigger (`"paper"`) or on any alarm (`"paper-any-alarm"`) |
//! | [`ReidentificationPolicy`] | event-triggered re-identification: the diagnosed cause picks the parameter, least squares over recent transitions ([`Regressor`]) sets the model parameter (`"reident"`) |
//! | [`CauseRoutedPolicy`] | the twin's own policy: the diagnosed cause (learned, or the paper's rules) picks the remedy — re-identification or the disturbance observer, measurement noise, robustness, input bounds, or an alert (`"cause-routed"`) |
//! | [`Feedback`] | one [`BoundedParameter`] per parameter: combines proposals across channels, rate-limits and clamps them, returns to nominal after a hold time, raises [`Alert`]s |
//! | [`AlertRanker`] | ranks alerts by impact (predicted growth of the tracking error) × urgency (predicted time to leaving the safety tube) |
//! | [`BoundedParameter`] | one tunable parameter that moves toward a requested value without ever leaving `[min, max]` or changing faster than its rate limit |
//!
//! Everything here builds without the standard library (`no_std` + `alloc`), and nothing on
//! the per-cycle path allocates after construction.

mod alert;
mod bounded;
mod error;
mod feedback;
mod paper;
mod policy;
mod rank;
mod regressor;
mod reident;
mod routed;

pub use alert::{Alert, AlertKind, Bound, Severity};
pub use bounded::{BoundedParameter, SpecError};
pub use error::SettingsError;
pub use feedback::{Feedback, FeedbackError, FeedbackSettings};
pub use paper::{AdaptWhen, AsymmetryReference, PaperPolicy, PaperSettings};
pub use policy::AdaptationPolicy;
pub use rank::{AlertRanker, Outlook, RankSettings, RankedAlert};
pub use regressor::{Equation, Regressor};
pub use reident::{LeastSquaresEstimate, ReidentSettings, ReidentificationPolicy};
pub use routed::{CauseRoutedPolicy, CauseRoutedSettings};

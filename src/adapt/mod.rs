//! Feedback: keeping every adjustment inside its safe envelope.
//!
//! Policies ([`AdaptationPolicy`](crate::traits::AdaptationPolicy)) propose; this module
//! enforces. [`BoundedParameter`] holds one tunable parameter and moves it toward a requested
//! value without ever leaving `[min, max]` or changing faster than its rate limit.

mod bounded;

pub use bounded::{BoundedParameter, SpecError};

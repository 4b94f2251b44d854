//! The twin's input processing: channels that turn what the controller sees and does into
//! `(S, A, S')` triples and stream their entanglement.
//!
//! A [`TwinChannel`] picks features of the controller's optimizer inputs to form `S` and
//! features of the action to form `A`, bins them with its own discretizers, and pairs each
//! cycle's `(s, a)` with the state `lag` cycles later: `S' = S(t + lag)`. With `lag = 1` this is
//! the paper's reading (eq. 7); at fast control rates a larger lag lets the action's effect show
//! above the estimator's bias floor.

mod channel;

pub use channel::{ChannelError, ChannelSpec, TwinChannel, MAX_FEATURES};

//! Is a channel able to say anything? Two degeneracies that make the metrics collapse.

use alloc::vec::Vec;

use super::channel::TwinChannel;
use crate::metrics::{conditional_mutual_information, entropy, mutual_information};

/// The largest number of shuffles [`channel_health`] accepts (each one costs a batch
/// evaluation of the window; 10 000 resolve the null's 95th percentile to well under a
/// percentage point).
pub const MAX_SHUFFLES: usize = 10_000;

/// A health check that cannot run as asked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum HealthError {
    /// The number of shuffles is 0 or above [`MAX_SHUFFLES`].
    #[error("shuffles = {0} is invalid: it must be in 1..={MAX_SHUFFLES}")]
    Shuffles(usize),
}

/// The health of one channel's current window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelHealth {
    /// Channel index.
    pub channel: usize,
    /// Triples in the window.
    pub n: usize,
    /// `I(A;S'|S)` of the window (plug-in), bits: what the action adds about the next state.
    pub i_a_s_next_given_s: f64,
    /// Mean of `I(A;S'|S)` with `S'` shuffled (the estimator's bias floor), bits.
    pub null_mean: f64,
    /// 95th percentile of the shuffled values, bits.
    pub null_p95: f64,
    /// `H(A) − I(S;A)`, bits: 0 when the binned action is a function of the binned state.
    pub h_a_given_s: f64,
    /// True when `I(A;S'|S)` does not exceed its shuffled null's 95th percentile: ψ is then μψ
    /// plus estimator bias, and Λψ and ψ cannot separate action effects from state memory.
    pub action_at_null: bool,
    /// True when `I(S;A) = H(A)` (to 1e-9 bits): the action is determined by the state as binned,
    /// so `I(A;S'|S) = 0` and `ψ = μψ` by construction.
    pub action_determined_by_state: bool,
}

impl ChannelHealth {
    /// True when either degeneracy holds.
    pub fn is_degenerate(&self) -> bool {
        self.action_at_null || self.action_determined_by_state
    }
}

/// Checks a channel's window against `shuffles` permutations of `S'` (seeded: the same seed
/// gives the same answer). `Ok(None)` when the window holds fewer than 2 triples.
///
/// Cost: `shuffles + 1` batch evaluations of the window (sorting), so call it occasionally,
/// not every cycle.
///
/// # Errors
/// [`HealthError::Shuffles`] unless `1 ≤ shuffles ≤ MAX_SHUFFLES`.
pub fn channel_health(
    index: usize,
    channel: &TwinChannel,
    shuffles: usize,
    seed: u64,
) -> Result<Option<ChannelHealth>, HealthError> {
    if shuffles == 0 || shuffles > MAX_SHUFFLES {
        return Err(HealthError::Shuffles(shuffles));
    }
    Ok(window_health(index, channel, shuffles, seed))
}

fn window_health(
    index: usize,
    channel: &TwinChannel,
    shuffles: usize,
    seed: u64,
) -> Option<ChannelHealth> {
    let (mut s, mut a, mut sn) = (Vec::new(), Vec::new(), Vec::new());
    for (x, y, z) in channel.estimator().samples() {
        s.push(x);
        a.push(y);
        sn.push(z);
    }
    let n = s.len();
    if n < 2 {
        return None;
    }
    let observed = conditional_mutual_information(&a, &sn, &s).ok()?;
    let h_a = entropy(&a).ok()?;
    let i_sa = mutual_information(&s, &a).ok()?;
    let mut state = seed ^ 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        state >> 33
    };
    let mut null = Vec::with_capacity(shuffles);
    let mut perm = sn.clone();
    for _ in 0..shuffles {
        for i in (1..n).rev() {
            let j = (next() % (i as u64 + 1)) as usize;
            perm.swap(i, j);
        }
        null.push(conditional_mutual_information(&a, &perm, &s).ok()?);
    }
    null.sort_unstable_by(f64::total_cmp);
    let null_mean = null.iter().sum::<f64>() / shuffles as f64;
    let rank = ((0.95 * shuffles as f64) as usize).min(shuffles - 1);
    let null_p95 = null[rank];
    let h_a_given_s = h_a - i_sa;
    Some(ChannelHealth {
        channel: index,
        n,
        i_a_s_next_given_s: observed,
        null_mean,
        null_p95,
        h_a_given_s,
        action_at_null: observed <= null_p95,
        action_determined_by_state: h_a > 0.0 && h_a_given_s.abs() <= 1e-9,
    })
}

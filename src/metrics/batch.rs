//! Batch entropies and mutual informations over symbol slices, in bits.
//!
//! These are the reference computations: counts are built by sorting the (packed) symbol
//! tuples, then `H = log2 N − (1/N) Σ c log2 c` in `f64`. Cost is `O(N log N)` per call; for a
//! per-sample monitor use [`WindowedEntropies`](super::WindowedEntropies).
//!
//! Every function returns [`MetricsError::Empty`] for empty input and
//! [`MetricsError::LengthMismatch`] when paired slices differ in length.

use alloc::vec::Vec;

use super::{EntanglementMetrics, Entropies, EntropyEstimator, MetricsError};
use crate::math::log2;

/// Plug-in entropy and occupied-cell count of a multiset of packed keys (sorted in place).
fn sorted_entropy(keys: &mut [u128]) -> (f64, u64) {
    keys.sort_unstable();
    let n = keys.len();
    let mut sum = 0.0;
    let mut cells = 0u64;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && keys[j] == keys[i] {
            j += 1;
        }
        let c = (j - i) as f64;
        sum += c * log2(c);
        cells += 1;
        i = j;
    }
    if cells <= 1 {
        return (0.0, cells); // exactly, not up to rounding
    }
    let nf = n as f64;
    ((log2(nf) - sum / nf).max(0.0), cells)
}

fn check_len(first: usize, second: usize) -> Result<(), MetricsError> {
    if first != second {
        Err(MetricsError::LengthMismatch { first, second })
    } else if first == 0 {
        Err(MetricsError::Empty)
    } else {
        Ok(())
    }
}

fn pack1(x: &[u32]) -> Vec<u128> {
    x.iter().map(|&v| v as u128).collect()
}

fn pack2(x: &[u32], y: &[u32]) -> Vec<u128> {
    x.iter()
        .zip(y)
        .map(|(&a, &b)| ((a as u128) << 32) | b as u128)
        .collect()
}

fn pack3(x: &[u32], y: &[u32], z: &[u32]) -> Vec<u128> {
    x.iter()
        .zip(y)
        .zip(z)
        .map(|((&a, &b), &c)| ((a as u128) << 64) | ((b as u128) << 32) | c as u128)
        .collect()
}

fn estimate(keys: &mut [u128], estimator: EntropyEstimator) -> f64 {
    let n = keys.len() as u64;
    let (h, k) = sorted_entropy(keys);
    estimator.correct(h, n, k)
}

/// Plug-in entropy `H(X)` in bits.
///
/// # Errors
/// [`MetricsError::Empty`] when `x` is empty.
///
/// # Example
/// ```
/// let h = infotwin::metrics::entropy(&[0, 1, 0, 1])?;
/// assert!((h - 1.0).abs() < 1e-12);
/// # Ok::<(), infotwin::metrics::MetricsError>(())
/// ```
pub fn entropy(x: &[u32]) -> Result<f64, MetricsError> {
    entropy_with(x, EntropyEstimator::PlugIn)
}

/// Entropy `H(X)` in bits with the chosen estimator.
///
/// # Errors
/// [`MetricsError::Empty`] when `x` is empty.
pub fn entropy_with(x: &[u32], estimator: EntropyEstimator) -> Result<f64, MetricsError> {
    if x.is_empty() {
        return Err(MetricsError::Empty);
    }
    Ok(estimate(&mut pack1(x), estimator))
}

/// Plug-in joint entropy `H(X,Y)` in bits.
///
/// # Errors
/// [`MetricsError::Empty`] or [`MetricsError::LengthMismatch`].
pub fn joint_entropy(x: &[u32], y: &[u32]) -> Result<f64, MetricsError> {
    check_len(x.len(), y.len())?;
    Ok(estimate(&mut pack2(x, y), EntropyEstimator::PlugIn))
}

/// Plug-in mutual information `I(X;Y) = H(X) + H(Y) − H(X,Y)` in bits.
///
/// # Errors
/// [`MetricsError::Empty`] or [`MetricsError::LengthMismatch`].
///
/// # Example
/// ```
/// // Y is a copy of X: I(X;Y) = H(X) = 1 bit.
/// let i = infotwin::metrics::mutual_information(&[0, 1, 0, 1], &[0, 1, 0, 1])?;
/// assert!((i - 1.0).abs() < 1e-12);
/// # Ok::<(), infotwin::metrics::MetricsError>(())
/// ```
pub fn mutual_information(x: &[u32], y: &[u32]) -> Result<f64, MetricsError> {
    check_len(x.len(), y.len())?;
    let hx = estimate(&mut pack1(x), EntropyEstimator::PlugIn);
    let hy = estimate(&mut pack1(y), EntropyEstimator::PlugIn);
    let hxy = estimate(&mut pack2(x, y), EntropyEstimator::PlugIn);
    Ok(hx + hy - hxy)
}

/// Plug-in conditional mutual information
/// `I(X;Y|Z) = H(X,Z) + H(Y,Z) − H(X,Y,Z) − H(Z)` in bits.
///
/// # Errors
/// [`MetricsError::Empty`] or [`MetricsError::LengthMismatch`].
pub fn conditional_mutual_information(
    x: &[u32],
    y: &[u32],
    z: &[u32],
) -> Result<f64, MetricsError> {
    check_len(x.len(), y.len())?;
    check_len(x.len(), z.len())?;
    let hxz = estimate(&mut pack2(x, z), EntropyEstimator::PlugIn);
    let hyz = estimate(&mut pack2(y, z), EntropyEstimator::PlugIn);
    let hxyz = estimate(&mut pack3(x, y, z), EntropyEstimator::PlugIn);
    let hz = estimate(&mut pack1(z), EntropyEstimator::PlugIn);
    Ok(hxz + hyz - hxyz - hz)
}

/// The seven entropies of the triples `(s[i], a[i], s_next[i])`.
///
/// # Errors
/// [`MetricsError::Empty`] or [`MetricsError::LengthMismatch`].
pub fn triple_entropies(
    s: &[u32],
    a: &[u32],
    s_next: &[u32],
    estimator: EntropyEstimator,
) -> Result<Entropies, MetricsError> {
    check_len(s.len(), a.len())?;
    check_len(s.len(), s_next.len())?;
    Ok(Entropies {
        h_s: estimate(&mut pack1(s), estimator),
        h_a: estimate(&mut pack1(a), estimator),
        h_s_next: estimate(&mut pack1(s_next), estimator),
        h_sa: estimate(&mut pack2(s, a), estimator),
        h_a_s_next: estimate(&mut pack2(a, s_next), estimator),
        h_s_s_next: estimate(&mut pack2(s, s_next), estimator),
        h_sa_s_next: estimate(&mut pack3(s, a, s_next), estimator),
    })
}

/// Entropies and entanglement metrics (ψ, Λψ, μψ, P) of the triples
/// `(s[i], a[i], s_next[i])`.
///
/// # Errors
/// [`MetricsError::Empty`] or [`MetricsError::LengthMismatch`].
///
/// # Example
/// ```
/// use infotwin::metrics::{triple_metrics, EntropyEstimator};
/// // S and A independent fair bits, S' = S xor A: psi = 1 bit, memory = 0.
/// let s = [0, 0, 1, 1];
/// let a = [0, 1, 0, 1];
/// let s_next = [0, 1, 1, 0];
/// let m = triple_metrics(&s, &a, &s_next, EntropyEstimator::PlugIn)?;
/// assert!((m.psi - 1.0).abs() < 1e-12 && m.memory.abs() < 1e-12);
/// # Ok::<(), infotwin::metrics::MetricsError>(())
/// ```
pub fn triple_metrics(
    s: &[u32],
    a: &[u32],
    s_next: &[u32],
    estimator: EntropyEstimator,
) -> Result<EntanglementMetrics, MetricsError> {
    let e = triple_entropies(s, a, s_next, estimator)?;
    Ok(EntanglementMetrics::from_entropies(s.len() as u64, &e))
}

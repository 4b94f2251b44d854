//! Entropies and the entanglement metrics, in bits.
//!
//! Two ways to compute them:
//!
//! * [`batch`] — functions over symbol slices ([`entropy`], [`joint_entropy`],
//!   [`mutual_information`], [`conditional_mutual_information`], [`triple_metrics`]). Plain
//!   `f64` arithmetic, the reference against which everything else is checked.
//! * [`WindowedEntropies`] — a streaming estimator over a sliding window of `W` triples
//!   `(s, a, s')` (or a growing, cumulative window). Each push costs a fixed number of count
//!   updates, independent of `W` and of the alphabet sizes, and allocates nothing.
//!
//! # Definitions
//!
//! With plug-in probabilities `p = c / N` over a window of `N` samples,
//! `H(X) = −Σ p log2 p = log2 N − (1/N) Σ c log2 c` (eq. 1 of the paper). From the seven
//! entropies `H(S), H(A), H(S'), H(S,A), H(A,S'), H(S,S'), H(S,A,S')`:
//!
//! * entanglement `ψ = I(S,A;S') = H(S,A) + H(S') − H(S,A,S')` (eq. 2),
//! * asymmetry `Λψ = I(A;S') − I(S;A)` (eq. 3),
//! * memory `μψ = I(S;S') = H(S) + H(S') − H(S,S')` (eq. 4),
//! * bipredictability `P = ψ / (H(S) + H(A) + H(S'))` (0 when the denominator is 0).
//!
//! # Bias
//!
//! Plug-in mutual information is biased upward by roughly `(K_x − 1)(K_y − 1) / (2 N ln 2)` bits
//! for `K_x`, `K_y` occupied cells. [`EntropyEstimator::MillerMadow`] adds `(K − 1) / (2 N ln 2)` to
//! every entropy (`K` the occupied cells of that distribution), and [`Saturation`] tells how
//! many occupied joint cells hold a single sample: when most do, the window is too short for
//! the alphabet and the metrics mostly count cells.

pub mod batch;
mod clogc;
mod count_table;
mod window;

pub use batch::{
    conditional_mutual_information, entropy, entropy_with, joint_entropy, mutual_information,
    triple_entropies, triple_metrics,
};
pub use window::{
    WindowMode, WindowedEntropies, WindowedEntropiesSettings, MAX_ALPHABET, MAX_CUMULATIVE,
    MAX_WINDOW,
};

use crate::math::LOG2_E;

/// Which entropy estimate to report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "snake_case")
)]
#[non_exhaustive]
pub enum EntropyEstimator {
    /// Maximum-likelihood ("plug-in") estimate `−Σ p̂ log2 p̂`.
    #[default]
    PlugIn,
    /// Plug-in plus the Miller–Madow correction `(K − 1) / (2 N ln 2)` bits, `K` the number of
    /// occupied cells. Never smaller than the plug-in value.
    MillerMadow,
}

impl EntropyEstimator {
    /// Entropy in bits from the sample count `n`, the occupied cell count `k` and the plug-in
    /// entropy `h_plugin`.
    #[inline]
    pub(crate) fn correct(self, h_plugin: f64, n: u64, k: u64) -> f64 {
        match self {
            EntropyEstimator::PlugIn => h_plugin,
            EntropyEstimator::MillerMadow => {
                if n == 0 || k <= 1 {
                    h_plugin
                } else {
                    h_plugin + (k - 1) as f64 * LOG2_E / (2.0 * n as f64)
                }
            }
        }
    }
}

/// The seven entropies of a set of `(s, a, s')` triples, in bits.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Entropies {
    /// `H(S)`.
    pub h_s: f64,
    /// `H(A)`.
    pub h_a: f64,
    /// `H(S')`.
    pub h_s_next: f64,
    /// `H(S,A)`.
    pub h_sa: f64,
    /// `H(A,S')`.
    pub h_a_s_next: f64,
    /// `H(S,S')`.
    pub h_s_s_next: f64,
    /// `H(S,A,S')`.
    pub h_sa_s_next: f64,
}

/// Entropies and entanglement metrics of one window, in bits.
///
/// The entropies' names (read through [`Deref`](core::ops::Deref): `m.h_s`) and the other
/// field names match the JSON keys of the `infotwin metrics` command.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EntanglementMetrics {
    /// Number of triples the metrics were computed from.
    pub n: u64,
    /// The seven entropies the metrics derive from.
    pub entropies: Entropies,
    /// Entanglement `ψ = I(S,A;S')` (eq. 2).
    pub psi: f64,
    /// Asymmetry `Λψ = I(A;S') − I(S;A)` (eq. 3).
    pub asymmetry: f64,
    /// Memory `μψ = I(S;S')` (eq. 4).
    pub memory: f64,
    /// Bipredictability `P = ψ / (H(S) + H(A) + H(S'))`; 0 when all three marginal entropies
    /// are 0. With the plug-in estimate it lies in `[0, ½]` up to rounding (`ψ ≤ H(S')` and
    /// `ψ ≤ H(S,A) ≤ H(S) + H(A)`; `½` is reached when `S' = S` and `A` is constant). With
    /// Miller–Madow it is at most 1 but can exceed `½` or be negative (the corrected ψ can be).
    pub bipredictability: f64,
}

impl EntanglementMetrics {
    /// Derives ψ, Λψ, μψ and P from the seven entropies of `n` triples.
    #[inline]
    pub fn from_entropies(n: u64, e: &Entropies) -> Self {
        let psi = e.h_sa + e.h_s_next - e.h_sa_s_next;
        let i_a_snext = e.h_a + e.h_s_next - e.h_a_s_next;
        let i_s_a = e.h_s + e.h_a - e.h_sa;
        let memory = e.h_s + e.h_s_next - e.h_s_s_next;
        let denom = e.h_s + e.h_a + e.h_s_next;
        let bipredictability = if denom > 0.0 { psi / denom } else { 0.0 };
        EntanglementMetrics {
            n,
            entropies: *e,
            psi,
            asymmetry: i_a_snext - i_s_a,
            memory,
            bipredictability,
        }
    }

    /// `I(A;S') = H(A) + H(S') − H(A,S')`.
    pub fn i_a_s_next(&self) -> f64 {
        self.h_a + self.h_s_next - self.h_a_s_next
    }

    /// `I(S;A) = H(S) + H(A) − H(S,A)`.
    pub fn i_s_a(&self) -> f64 {
        self.h_s + self.h_a - self.h_sa
    }

    /// `I(A;S'|S) = ψ − μψ`: what the action adds about the next state beyond the state.
    pub fn i_a_s_next_given_s(&self) -> f64 {
        self.psi - self.memory
    }

    /// The seven entropies.
    pub fn entropies(&self) -> Entropies {
        self.entropies
    }
}

impl core::ops::Deref for EntanglementMetrics {
    type Target = Entropies;

    fn deref(&self) -> &Entropies {
        &self.entropies
    }
}

/// How saturated a window's joint histograms are.
///
/// A cell is *occupied* when it holds at least one sample and a *singleton* when it holds
/// exactly one. When the singleton share of the `(S,A,S')` histogram is high, the window is too
/// short for the number of bins: the plug-in ψ then mostly counts occupied cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Saturation {
    /// Samples in the window.
    pub n: u64,
    /// Occupied cells of `(S,A)`.
    pub occupied_sa: u64,
    /// Occupied cells of `(A,S')`.
    pub occupied_a_s_next: u64,
    /// Occupied cells of `(S,S')`.
    pub occupied_s_s_next: u64,
    /// Occupied cells of `(S,A,S')`.
    pub occupied_sa_s_next: u64,
    /// Cells of `(S,A,S')` holding exactly one sample.
    pub singletons_sa_s_next: u64,
}

impl Saturation {
    /// Share of occupied `(S,A,S')` cells that hold a single sample, in `[0, 1]` (0 when empty).
    pub fn singleton_fraction(&self) -> f64 {
        if self.occupied_sa_s_next == 0 {
            0.0
        } else {
            self.singletons_sa_s_next as f64 / self.occupied_sa_s_next as f64
        }
    }

    /// Mean samples per occupied `(S,A,S')` cell (0 when empty). Below about 5 the plug-in
    /// estimate is dominated by its bias.
    pub fn samples_per_cell(&self) -> f64 {
        if self.occupied_sa_s_next == 0 {
            0.0
        } else {
            self.n as f64 / self.occupied_sa_s_next as f64
        }
    }
}

/// Which variable of a triple a symbol belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variable {
    /// The state (optimizer input) `S`.
    S,
    /// The action `A`.
    A,
    /// The next state `S'`.
    SNext,
}

impl core::fmt::Display for Variable {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Variable::S => "S",
            Variable::A => "A",
            Variable::SNext => "S'",
        })
    }
}

/// Errors of the metric functions and the streaming estimator.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// Slices that must have one entry per sample have different lengths.
    #[error("length mismatch: {first} samples in one sequence, {second} in another")]
    LengthMismatch {
        /// Length of the first sequence.
        first: usize,
        /// Length of the mismatched sequence.
        second: usize,
    },
    /// No samples: entropies of an empty sample are undefined.
    #[error("no samples")]
    Empty,
    /// A sliding window of zero samples was asked for.
    #[error("window = 0 is invalid: it must be in 1..={}", window::MAX_WINDOW)]
    ZeroWindow,
    /// A window longer than the estimator supports.
    #[error("window = {window} is invalid: it must be in 1..={max}")]
    WindowTooLong {
        /// The requested window.
        window: u64,
        /// The largest window supported.
        max: u64,
    },
    /// An alphabet of zero symbols was declared.
    #[error("alphabet size of {variable} = 0 is invalid: it must be at least 1")]
    ZeroAlphabet {
        /// Which variable.
        variable: Variable,
    },
    /// An alphabet larger than [`MAX_ALPHABET`] was declared (its dense marginal counters would
    /// ask for unbounded memory).
    #[error("alphabet size of {variable} = {size} is invalid: it must be at most {max}")]
    AlphabetTooLarge {
        /// Which variable.
        variable: Variable,
        /// The declared size.
        size: u32,
        /// The largest size accepted ([`MAX_ALPHABET`]).
        max: u32,
    },
    /// The joint alphabet `|S|·|A|·|S'|` does not fit the estimator's packed keys.
    #[error(
        "joint alphabet {n_s}x{n_a}x{n_s_next} is too large to pack (at most 2^{max_bits} cells \
         at this window); use fewer bins"
    )]
    AlphabetOverflow {
        /// Alphabet size of `S`.
        n_s: u32,
        /// Alphabet size of `A`.
        n_a: u32,
        /// Alphabet size of `S'`.
        n_s_next: u32,
        /// Number of key bits available.
        max_bits: u32,
    },
    /// A symbol outside its declared alphabet was pushed; the sample was rejected.
    #[error("symbol {symbol} of {variable} is outside its alphabet of {alphabet} symbols")]
    SymbolOutOfRange {
        /// Which variable.
        variable: Variable,
        /// The offending symbol.
        symbol: u32,
        /// The declared alphabet size.
        alphabet: u32,
    },
    /// A cumulative estimator reached its maximum sample count; the sample was rejected.
    #[error("cumulative estimator is full ({max} samples); reset it or use a sliding window")]
    CapacityExceeded {
        /// Maximum number of samples.
        max: u64,
    },
}

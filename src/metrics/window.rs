//! The streaming estimator: seven histograms over a sliding (or growing) window of triples.

use alloc::vec;
use alloc::vec::Vec;

use super::clogc::{CLogC, FixedSum};
use super::count_table::{CountTable, Word};
use super::{EntanglementMetrics, Entropies, EntropyEstimator, MetricsError, Saturation, Variable};
use crate::math::{log2, LOG2_E};

/// Longest sliding window supported (`2^22` samples, about 70 minutes at 1 kHz).
pub const MAX_WINDOW: usize = 1 << 22;

/// Largest alphabet of one variable (`2^24` symbols): each marginal is a dense array of
/// counters, so this bounds the memory an estimator asks for (a discretizer with more symbols
/// than this is better relabelled to the symbols it actually emits, or given fewer bins).
pub const MAX_ALPHABET: u32 = 1 << 24;

/// Most samples a cumulative estimator accepts (`2^32 − 1`).
pub const MAX_CUMULATIVE: u64 = u32::MAX as u64;

/// How the estimator forgets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WindowMode {
    /// The last `window` triples: each push beyond the first `window` evicts the oldest.
    Sliding {
        /// Window length in samples, `1 ..= MAX_WINDOW`.
        window: usize,
    },
    /// Every triple since construction or the last [`WindowedEntropies::clear`], up to
    /// [`MAX_CUMULATIVE`]. Tables grow as needed (amortised `O(1)`; this mode allocates when
    /// a table doubles).
    Cumulative,
}

/// Configuration of a [`WindowedEntropies`] estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct WindowedEntropiesSettings {
    /// Alphabet size of `S` (symbols `0 .. n_s`).
    pub n_s: u32,
    /// Alphabet size of `A`.
    pub n_a: u32,
    /// Alphabet size of `S'`.
    pub n_s_next: u32,
    /// Sliding or cumulative.
    pub mode: WindowMode,
}

/// A dense counter: `u8`, `u16` or `u32`, counting modulo its range (see
/// [`count_table`](super::count_table)).
trait Counter: Copy + Default + core::fmt::Debug {
    /// Largest sliding window whose counts this counter holds (modulo its range).
    const MAX_WINDOW: u64;
    fn get(self) -> u64;
    fn inc(self) -> Self;
    fn dec(self) -> Self;
}

macro_rules! counter {
    ($t:ty) => {
        impl Counter for $t {
            const MAX_WINDOW: u64 = 1 << <$t>::BITS;
            #[inline(always)]
            fn get(self) -> u64 {
                self as u64
            }
            #[inline(always)]
            fn inc(self) -> Self {
                self.wrapping_add(1)
            }
            #[inline(always)]
            fn dec(self) -> Self {
                self.wrapping_sub(1)
            }
        }
    };
}
counter!(u8);
counter!(u16);
counter!(u32);

/// Division by a constant through a precomputed reciprocal (Lemire, Kaser & Kurz 2019,
/// "Faster remainder by direct computation"): exact for 32-bit dividends, which is every key of
/// the compact storage; wider dividends fall back to the hardware division.
#[derive(Clone, Copy, Debug)]
struct Divider {
    d: u64,
    m: u64,
}

impl Divider {
    fn new(d: u32) -> Self {
        let d = d.max(1) as u64;
        Divider {
            d,
            m: if d == 1 { 0 } else { u64::MAX / d + 1 },
        }
    }

    /// `(n / d, n % d)`.
    #[inline(always)]
    fn divmod(self, n: u64) -> (u64, u64) {
        if self.d == 1 {
            (n, 0)
        } else if n >> 32 == 0 {
            let q = ((self.m as u128 * n as u128) >> 64) as u64;
            (q, n - q * self.d)
        } else {
            (n / self.d, n % self.d)
        }
    }
}

const D_S: usize = 0;
const D_A: usize = 1;
const D_SN: usize = 2;
const D_SA: usize = 3;
const D_ASN: usize = 4;
const D_SSN: usize = 5;
const D_SASN: usize = 6;

/// Memory a sliding estimator may spend to make joint tables dense, in bytes: the larger of
/// this and [`DENSE_BUDGET_PER_SAMPLE`] per window sample, for the whole estimator (see
/// [`Core::new`]).
const DENSE_BUDGET_MIN: u64 = 10_000;
/// See [`DENSE_BUDGET_MIN`].
const DENSE_BUDGET_PER_SAMPLE: u64 = 40;

/// The estimator for one slot word `W` (ring and sparse tables), one sum type `S` and one
/// dense counter `C`.
///
/// The seven distributions, indexed by `D_*`, are `S, A, S', (S,A), (A,S'), (S,S'), (S,A,S')`.
/// The marginals are dense; each joint is dense or sparse. All dense tables share one array
/// (`counts`, table `i` from `offset[i]`); a sparse joint `i` lives in `sparse[i − 3]`.
#[derive(Clone, Debug)]
struct Core<W: Word, S: FixedSum, C: Counter> {
    n_a: u64,
    n_sn: u64,
    div_a: Divider,
    div_sn: Divider,
    counts: Vec<C>,
    offset: [usize; 7],
    sparse: [Option<CountTable<W>>; 4],
    tally: Tally<S>,
    /// Packed `(s, a, s')` keys of the window, oldest at `head` once full. Empty when cumulative.
    ring: Vec<W>,
    head: usize,
    len: u64,
    /// `log2 N`, `1 / N` and `2^-k / N` for the current `N` (0 when empty).
    log2_len: f64,
    inv_len: f64,
    sum_scale: f64,
    cumulative: bool,
    f: CLogC,
}

/// Running sums and cell counts of the seven distributions.
#[derive(Clone, Copy, Debug, Default)]
struct Tally<S: FixedSum> {
    /// Exact fixed-point `Σ c log2 c` per distribution.
    sum: [S; 7],
    /// Occupied cells per distribution.
    occupied: [u32; 7],
    /// Cells of `(S,A,S')` holding one sample.
    singletons: u32,
}

/// Sizes a joint table for at most `max_cells` occupied cells: load at most 1/2 for small
/// tables (up to 128 cells, a few hundred bytes), at most 3/4 above, which keeps a 256-sample
/// window at 50 bins under 10 KB.
fn table_capacity(max_cells: u64) -> usize {
    if max_cells <= 128 {
        (2 * max_cells + 1) as usize
    } else {
        (max_cells + max_cells / 3 + 1) as usize
    }
}

impl<W: Word, S: FixedSum, C: Counter> Core<W, S, C> {
    /// Storage for alphabets `n_s, n_a, n_sn` over a sliding `window` (`≤ C::MAX_WINDOW`), or
    /// cumulative (`None`).
    ///
    /// A joint table is dense when that costs no more memory than a sparse table sized for the
    /// window. Beyond that, a sliding window makes further joints dense, cheapest first, while
    /// the whole estimator stays within `max(DENSE_BUDGET_MIN, DENSE_BUDGET_PER_SAMPLE · W)`
    /// bytes: with 16 bins every table is dense at W = 256 and 1024; with 50 bins at W = 256
    /// the joints stay sparse and the estimator under 10 KB. A cumulative estimator keeps
    /// sparse joints, which grow.
    fn new(n_s: u32, n_a: u32, n_sn: u32, window: Option<usize>, count_bits: u32) -> Self {
        let (n_s, n_a, n_sn) = (n_s as u64, n_a as u64, n_sn as u64);
        let sizes = [
            n_s,
            n_a,
            n_sn,
            n_s * n_a,
            n_a * n_sn,
            n_s * n_sn,
            n_s * n_a * n_sn,
        ];
        let (ring, f) = match window {
            Some(w) => (vec![W::default(); w], CLogC::new(w as u64, true)),
            None => (Vec::new(), CLogC::new(MAX_CUMULATIVE, false)),
        };
        let counter = core::mem::size_of::<C>() as u64;
        let word = core::mem::size_of::<W>() as u64;
        let mut dense = [true; 7];
        let mut sparse_cap = [table_capacity(48); 4];
        if let Some(w) = window {
            let w = w as u64;
            let dense_bytes = sizes.map(|c| c.saturating_mul(counter));
            let mut sparse_bytes = [0u64; 7];
            for j in 0..4 {
                sparse_cap[j] = table_capacity(w.min(sizes[3 + j]));
                sparse_bytes[3 + j] = sparse_cap[j] as u64 * word;
                dense[3 + j] = dense_bytes[3 + j] <= sparse_bytes[3 + j];
            }
            let mut total = core::mem::size_of::<WindowedEntropies>() as u64
                + (ring.capacity() as u64) * word
                + f.heap_bytes() as u64;
            for i in 0..7 {
                total += if dense[i] {
                    dense_bytes[i]
                } else {
                    sparse_bytes[i]
                };
            }
            let budget = DENSE_BUDGET_MIN.max(DENSE_BUDGET_PER_SAMPLE.saturating_mul(w));
            let extra = |i: usize| dense_bytes[i].saturating_sub(sparse_bytes[i]);
            let mut order = [D_SA, D_ASN, D_SSN, D_SASN];
            order.sort_by_key(|&i| extra(i));
            for i in order {
                if !dense[i] && total.saturating_add(extra(i)) <= budget {
                    dense[i] = true;
                    total += extra(i);
                }
            }
        } else {
            dense[D_SA..].fill(false);
        }
        let mut offset = [0usize; 7];
        let mut n_counts = 0usize;
        for i in 0..7 {
            offset[i] = n_counts;
            if dense[i] {
                n_counts += sizes[i] as usize;
            }
        }
        let sparse = core::array::from_fn(|j| {
            (!dense[3 + j]).then(|| CountTable::new(sparse_cap[j], count_bits))
        });
        Core {
            n_a,
            n_sn,
            div_a: Divider::new(n_a as u32),
            div_sn: Divider::new(n_sn as u32),
            counts: vec![C::default(); n_counts],
            offset,
            sparse,
            tally: Tally::default(),
            ring,
            head: 0,
            len: 0,
            log2_len: 0.0,
            inv_len: 0.0,
            sum_scale: 0.0,
            cumulative: window.is_none(),
            f,
        }
    }

    /// True when distribution `i` is stored densely.
    #[cfg(test)]
    fn is_dense(&self, i: usize) -> bool {
        i < 3 || self.sparse[i - 3].is_none()
    }

    /// The cell of each distribution that triple `(s, a, s')` (packed as `key`) falls in.
    #[inline(always)]
    fn cells_of(&self, s: u64, a: u64, sn: u64, sa: u64, key: u64) -> [u64; 7] {
        [s, a, sn, sa, a * self.n_sn + sn, s * self.n_sn + sn, key]
    }

    /// Changes cell `key` of distribution `i` by `sparse` when the distribution is stored in a
    /// sparse table, by `dense` on its dense counter otherwise; returns what they return.
    #[inline(always)]
    fn count_cell(
        &mut self,
        i: usize,
        key: u64,
        sparse: impl FnOnce(&mut CountTable<W>, u64) -> u64,
        dense: impl FnOnce(&mut C) -> u64,
    ) -> u64 {
        let table = if i >= 3 {
            self.sparse[i - 3].as_mut()
        } else {
            None
        };
        match table {
            Some(table) => sparse(table, key),
            None => dense(&mut self.counts[self.offset[i] + key as usize]),
        }
    }

    /// Cell `key` of distribution `i` goes up by one. Branch-free bookkeeping: on a saturated
    /// window whether a cell was empty or a singleton is a coin toss, which a branch would
    /// mispredict.
    #[inline(always)]
    fn up(&mut self, i: usize, key: u64) {
        let c = self.count_cell(i, key, CountTable::increment, |slot| {
            let c = *slot;
            *slot = c.inc();
            c.get()
        });
        let t = &mut self.tally;
        t.sum[i] = t.sum[i].plus(&self.f, c);
        let was_empty = (c == 0) as u32;
        t.occupied[i] += was_empty;
        if i == D_SASN {
            let was_single = (c == 1) as u32;
            t.singletons = t
                .singletons
                .wrapping_add(was_empty)
                .wrapping_sub(was_single);
        }
    }

    /// Cell `key` of distribution `i`, which holds at least one sample, goes down by one.
    #[inline(always)]
    fn down(&mut self, i: usize, key: u64) {
        let c = self.count_cell(i, key, CountTable::decrement, |slot| {
            let c = slot.dec();
            *slot = c;
            c.get() + 1
        });
        let t = &mut self.tally;
        t.sum[i] = t.sum[i].minus(&self.f, c - 1);
        let was_single = (c == 1) as u32;
        t.occupied[i] -= was_single;
        if i == D_SASN {
            let was_pair = (c == 2) as u32;
            t.singletons = t.singletons.wrapping_add(was_pair).wrapping_sub(was_single);
        }
    }

    /// `change(self, i, at[i])` for each of the seven distributions, unrolled (each call sees
    /// a constant `i`, so whether the distribution is dense folds away).
    #[inline(always)]
    fn each_cell(&mut self, at: [u64; 7], change: impl Fn(&mut Self, usize, u64)) {
        change(self, D_S, at[D_S]);
        change(self, D_A, at[D_A]);
        change(self, D_SN, at[D_SN]);
        change(self, D_SA, at[D_SA]);
        change(self, D_ASN, at[D_ASN]);
        change(self, D_SSN, at[D_SSN]);
        change(self, D_SASN, at[D_SASN]);
    }

    #[inline(always)]
    fn add(&mut self, at: [u64; 7]) {
        self.each_cell(at, Self::up);
    }

    #[inline(always)]
    fn remove(&mut self, key: u64) {
        let (sa, sn) = self.div_sn.divmod(key);
        let (s, a) = self.div_a.divmod(sa);
        let at = self.cells_of(s, a, sn, sa, key);
        self.each_cell(at, Self::down);
    }

    /// Sets the sample count and the values derived from it (outside the steady state only).
    fn set_len(&mut self, len: u64) {
        self.len = len;
        if len == 0 {
            (self.log2_len, self.inv_len, self.sum_scale) = (0.0, 0.0, 0.0);
        } else {
            let n = len as f64;
            self.log2_len = log2(n);
            self.inv_len = 1.0 / n;
            // `inv_scale` is a power of two: the product is exact, so `sum · sum_scale` rounds
            // exactly as `(sum · inv_scale) · inv_len` does
            self.sum_scale = self.f.inv_scale() * self.inv_len;
        }
    }

    /// Pushes a validated triple.
    #[inline]
    fn push(&mut self, s: u64, a: u64, sn: u64) {
        let sa = s * self.n_a + a;
        let key = sa * self.n_sn + sn;
        let at = self.cells_of(s, a, sn, sa, key);
        if self.cumulative {
            for t in self.sparse.iter_mut().flatten() {
                if t.needs_growth() {
                    t.grow();
                }
            }
            self.add(at);
            self.set_len(self.len + 1);
            return;
        }
        let w = self.ring.len();
        let Some(slot) = self.ring.get_mut(self.head) else {
            return; // unreachable: `head < W` and the ring holds `W ≥ 1` keys
        };
        let old = core::mem::replace(slot, W::from_u64(key)).get();
        self.head += 1;
        if self.head == w {
            self.head = 0;
        }
        if self.len == w as u64 {
            self.remove(old);
        } else {
            self.set_len(self.len + 1);
        }
        self.add(at);
    }

    /// Entropy of distribution `i`; `mm` is the Miller–Madow term per extra cell,
    /// `log2(e) / (2N)` (0 for the plug-in estimate).
    #[inline(always)]
    fn entropy(&self, i: usize, mm: f64) -> f64 {
        let occupied = self.tally.occupied[i];
        if occupied <= 1 {
            return 0.0; // exactly, not up to rounding
        }
        let h = (self.log2_len - self.tally.sum[i].as_f64() * self.sum_scale).max(0.0);
        h + (occupied - 1) as f64 * mm
    }

    #[inline]
    fn entropies(&self, e: EntropyEstimator) -> Entropies {
        if self.len == 0 {
            return Entropies::default();
        }
        // the same correction as `EntropyEstimator::correct`, with the division hoisted out
        let mm = match e {
            EntropyEstimator::PlugIn => 0.0,
            EntropyEstimator::MillerMadow => 0.5 * LOG2_E * self.inv_len,
        };
        Entropies {
            h_s: self.entropy(D_S, mm),
            h_a: self.entropy(D_A, mm),
            h_s_next: self.entropy(D_SN, mm),
            h_sa: self.entropy(D_SA, mm),
            h_a_s_next: self.entropy(D_ASN, mm),
            h_s_s_next: self.entropy(D_SSN, mm),
            h_sa_s_next: self.entropy(D_SASN, mm),
        }
    }

    fn saturation(&self) -> Saturation {
        Saturation {
            n: self.len,
            occupied_sa: self.tally.occupied[D_SA] as u64,
            occupied_a_s_next: self.tally.occupied[D_ASN] as u64,
            occupied_s_s_next: self.tally.occupied[D_SSN] as u64,
            occupied_sa_s_next: self.tally.occupied[D_SASN] as u64,
            singletons_sa_s_next: self.tally.singletons as u64,
        }
    }

    fn clear(&mut self) {
        self.counts.fill(C::default());
        for t in self.sparse.iter_mut().flatten() {
            t.clear();
        }
        self.tally = Tally::default();
        self.head = 0;
        self.set_len(0);
    }

    /// Triple key at window position `i` (0 = oldest).
    fn key_at(&self, i: usize) -> u64 {
        debug_assert!(!self.cumulative);
        let w = self.ring.len();
        let start = if self.len == w as u64 { self.head } else { 0 };
        self.ring[(start + i) % w].get()
    }

    fn heap_bytes(&self) -> usize {
        self.counts.capacity() * core::mem::size_of::<C>()
            + self
                .sparse
                .iter()
                .flatten()
                .map(CountTable::heap_bytes)
                .sum::<usize>()
            + self.ring.capacity() * core::mem::size_of::<W>()
            + self.f.heap_bytes()
    }
}

/// The estimator's storage: slot word, sum type and dense counter width, chosen at
/// construction from the alphabets and the window.
#[derive(Clone, Debug)]
enum Storage {
    /// 32-bit slots, byte counters: windows up to 256 with small alphabets.
    Compact8(Core<u32, i64, u8>),
    /// 32-bit slots, 16-bit counters: windows up to 65 535 with small alphabets.
    Compact16(Core<u32, i64, u16>),
    /// 64-bit slots, byte counters.
    Wide8(Core<u64, i64, u8>),
    /// 64-bit slots, 16-bit counters.
    Wide16(Core<u64, i64, u16>),
    /// 64-bit slots, 32-bit counters.
    Wide32(Core<u64, i64, u32>),
    /// 64-bit slots, `i128` sums, 32-bit counters and growing sparse joints.
    Cumulative(Core<u64, i128, u32>),
}

macro_rules! dispatch {
    ($self:expr, $c:ident => $e:expr) => {
        match $self {
            Storage::Compact8($c) => $e,
            Storage::Compact16($c) => $e,
            Storage::Wide8($c) => $e,
            Storage::Wide16($c) => $e,
            Storage::Wide32($c) => $e,
            Storage::Cumulative($c) => $e,
        }
    };
}

/// Streaming estimator of the seven entropies of `(S, A, S')` over a sliding window.
///
/// Each [`push`](Self::push) changes at most 14 histogram counts (7 for the new triple, 7 for
/// the evicted one) and updates each distribution's `Σ c log2 c` by a difference of two entries
/// of a precomputed fixed-point table: `O(1)` work, independent of the window and the
/// alphabets, and no allocation after construction (sliding mode). The sums are exact integers,
/// so there is no floating drift: the streamed entropies equal a recomputation on the same
/// window to within about `2^-30` bits, however long the stream.
///
/// Storage: dense counters for the three marginals; for each joint either a dense counter
/// array (when it costs no more than a hash table, or fits the estimator's memory budget of
/// `max(10 000, 40·W)` bytes) or an open-addressing table sized for the most cells a window
/// can occupy (`≤ W`); and a ring of `W` packed triples. Counters are bytes up to W = 256 and
/// 16-bit up to W = 65 536 (counting modulo their range, which is exact). Sparse joints keep
/// the memory growing with `W` and the marginal alphabets, never with `bins³`
/// ([`footprint_bytes`](Self::footprint_bytes) reports it).
///
/// # Example
/// ```
/// use infotwin::metrics::{EntropyEstimator, WindowedEntropies};
///
/// let mut w = WindowedEntropies::new(2, 2, 2, 64)?;
/// for t in 0..200u32 {
///     let (s, a) = (t % 2, (t / 2) % 2);
///     w.push(s, a, s ^ a)?; // S' = S xor A
/// }
/// let m = w.metrics(EntropyEstimator::PlugIn);
/// assert_eq!(m.n, 64);
/// assert!((m.psi - 1.0).abs() < 1e-9); // A and S together determine S'
/// # Ok::<(), infotwin::metrics::MetricsError>(())
/// ```
#[derive(Clone, Debug)]
pub struct WindowedEntropies {
    config: WindowedEntropiesSettings,
    storage: Storage,
    pushed: u64,
    rejected: u64,
}

fn bit_len(x: u64) -> u32 {
    64 - x.leading_zeros()
}

impl WindowedEntropies {
    /// A sliding window of `window` triples over alphabets of `n_s`, `n_a`, `n_s_next` symbols.
    ///
    /// # Errors
    /// [`MetricsError::ZeroWindow`], [`MetricsError::WindowTooLong`],
    /// [`MetricsError::ZeroAlphabet`], [`MetricsError::AlphabetTooLarge`] for an alphabet
    /// above [`MAX_ALPHABET`], or [`MetricsError::AlphabetOverflow`] when
    /// `n_s · n_a · n_s_next` cannot be packed.
    pub fn new(n_s: u32, n_a: u32, n_s_next: u32, window: usize) -> Result<Self, MetricsError> {
        Self::with_config(WindowedEntropiesSettings {
            n_s,
            n_a,
            n_s_next,
            mode: WindowMode::Sliding { window },
        })
    }

    /// A cumulative (growing) estimator over all triples pushed since the last
    /// [`clear`](Self::clear).
    ///
    /// # Errors
    /// As [`new`](Self::new), without the window errors.
    pub fn cumulative(n_s: u32, n_a: u32, n_s_next: u32) -> Result<Self, MetricsError> {
        Self::with_config(WindowedEntropiesSettings {
            n_s,
            n_a,
            n_s_next,
            mode: WindowMode::Cumulative,
        })
    }

    /// Builds an estimator from a configuration.
    ///
    /// # Errors
    /// See [`new`](Self::new).
    pub fn with_config(config: WindowedEntropiesSettings) -> Result<Self, MetricsError> {
        for (n, variable) in [
            (config.n_s, Variable::S),
            (config.n_a, Variable::A),
            (config.n_s_next, Variable::SNext),
        ] {
            if n == 0 {
                return Err(MetricsError::ZeroAlphabet { variable });
            }
            if n > MAX_ALPHABET {
                return Err(MetricsError::AlphabetTooLarge {
                    variable,
                    size: n,
                    max: MAX_ALPHABET,
                });
            }
        }
        let cells = config.n_s as u128 * config.n_a as u128 * config.n_s_next as u128;
        let key_bits = if cells <= 1 {
            1
        } else {
            128 - (cells - 1).leading_zeros()
        };
        let overflow = |max_bits: u32| MetricsError::AlphabetOverflow {
            n_s: config.n_s,
            n_a: config.n_a,
            n_s_next: config.n_s_next,
            max_bits,
        };
        let storage = match config.mode {
            WindowMode::Sliding { window } => {
                if window == 0 {
                    return Err(MetricsError::ZeroWindow);
                }
                if window > MAX_WINDOW {
                    return Err(MetricsError::WindowTooLong {
                        window: window as u64,
                        max: MAX_WINDOW as u64,
                    });
                }
                let count_bits = bit_len(window as u64);
                let (n_s, n_a, n_sn) = (config.n_s, config.n_a, config.n_s_next);
                let w = Some(window);
                let small = window as u64 <= u8::MAX_WINDOW;
                if window <= u16::MAX as usize && key_bits + count_bits <= 32 {
                    if small {
                        Storage::Compact8(Core::new(n_s, n_a, n_sn, w, count_bits))
                    } else {
                        Storage::Compact16(Core::new(n_s, n_a, n_sn, w, count_bits))
                    }
                } else if key_bits + count_bits <= 64 {
                    if small {
                        Storage::Wide8(Core::new(n_s, n_a, n_sn, w, count_bits))
                    } else if window as u64 <= u16::MAX_WINDOW {
                        Storage::Wide16(Core::new(n_s, n_a, n_sn, w, count_bits))
                    } else {
                        Storage::Wide32(Core::new(n_s, n_a, n_sn, w, count_bits))
                    }
                } else {
                    return Err(overflow(64 - count_bits));
                }
            }
            WindowMode::Cumulative => {
                let count_bits = bit_len(MAX_CUMULATIVE);
                if key_bits + count_bits > 64 {
                    return Err(overflow(64 - count_bits));
                }
                Storage::Cumulative(Core::new(
                    config.n_s,
                    config.n_a,
                    config.n_s_next,
                    None,
                    count_bits,
                ))
            }
        };
        Ok(WindowedEntropies {
            config,
            storage,
            pushed: 0,
            rejected: 0,
        })
    }

    /// The configuration this estimator was built with.
    pub fn config(&self) -> &WindowedEntropiesSettings {
        &self.config
    }

    /// Window length, or `None` in cumulative mode.
    pub fn window(&self) -> Option<usize> {
        match self.config.mode {
            WindowMode::Sliding { window } => Some(window),
            WindowMode::Cumulative => None,
        }
    }

    /// Adds the triple `(s, a, s_next)`, evicting the oldest one when the window is full.
    ///
    /// # Errors
    /// [`MetricsError::SymbolOutOfRange`] when a symbol is outside its alphabet, or
    /// [`MetricsError::CapacityExceeded`] when a cumulative estimator is full. A rejected triple
    /// changes nothing but the [`rejected`](Self::rejected) count.
    #[inline]
    pub fn push(&mut self, s: u32, a: u32, s_next: u32) -> Result<(), MetricsError> {
        let c = &self.config;
        let bad = if s >= c.n_s {
            Some((Variable::S, s, c.n_s))
        } else if a >= c.n_a {
            Some((Variable::A, a, c.n_a))
        } else if s_next >= c.n_s_next {
            Some((Variable::SNext, s_next, c.n_s_next))
        } else {
            None
        };
        if let Some((variable, symbol, alphabet)) = bad {
            self.rejected += 1;
            return Err(MetricsError::SymbolOutOfRange {
                variable,
                symbol,
                alphabet,
            });
        }
        if c.mode == WindowMode::Cumulative && self.len() as u64 >= MAX_CUMULATIVE {
            self.rejected += 1;
            return Err(MetricsError::CapacityExceeded {
                max: MAX_CUMULATIVE,
            });
        }
        let (s, a, sn) = (s as u64, a as u64, s_next as u64);
        dispatch!(&mut self.storage, core => core.push(s, a, sn));
        self.pushed += 1;
        Ok(())
    }

    /// Triples currently in the window.
    pub fn len(&self) -> usize {
        dispatch!(&self.storage, core => core.len as usize)
    }

    /// True when the window holds no triple.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True when a sliding window holds `window` triples (never for cumulative mode).
    pub fn is_full(&self) -> bool {
        self.window() == Some(self.len())
    }

    /// Triples accepted since construction (not reset by [`clear`](Self::clear)).
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Triples rejected since construction.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The seven entropies of the current window, in bits (all 0 when empty).
    pub fn entropies(&self, estimator: EntropyEstimator) -> Entropies {
        dispatch!(&self.storage, core => core.entropies(estimator))
    }

    /// Entropies and ψ, Λψ, μψ, P of the current window, in bits.
    #[inline]
    pub fn metrics(&self, estimator: EntropyEstimator) -> EntanglementMetrics {
        dispatch!(&self.storage, core => {
            EntanglementMetrics::from_entropies(core.len, &core.entropies(estimator))
        })
    }

    /// Occupied and singleton cell counts of the current window.
    pub fn saturation(&self) -> Saturation {
        dispatch!(&self.storage, core => core.saturation())
    }

    /// Forgets every triple, keeping the allocation.
    pub fn clear(&mut self) {
        dispatch!(&mut self.storage, core => core.clear());
    }

    /// The window's triples, oldest first (sliding mode; empty for cumulative mode, which keeps
    /// no samples).
    pub fn samples(&self) -> impl Iterator<Item = (u32, u32, u32)> + '_ {
        let n = match self.config.mode {
            WindowMode::Sliding { .. } => self.len(),
            WindowMode::Cumulative => 0,
        };
        let (n_a, n_sn) = (self.config.n_a as u64, self.config.n_s_next as u64);
        (0..n).map(move |i| {
            let k = dispatch!(&self.storage, core => core.key_at(i));
            let (sa, sn) = (k / n_sn, k % n_sn);
            ((sa / n_a) as u32, (sa % n_a) as u32, sn as u32)
        })
    }

    /// Memory used by this estimator in bytes: the struct itself plus every heap allocation.
    pub fn footprint_bytes(&self) -> usize {
        core::mem::size_of::<Self>() + dispatch!(&self.storage, core => core.heap_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::batch::triple_entropies;

    fn lcg(state: &mut u64) -> u32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 33) as u32
    }

    #[test]
    fn streaming_matches_batch_on_long_random_stream() {
        for &(bins, w) in &[(3u32, 17usize), (16, 64), (50, 256)] {
            let mut est = WindowedEntropies::new(bins, bins, bins, w).unwrap();
            let mut st = 7u64;
            for t in 0..5_000 {
                let s = lcg(&mut st) % bins;
                let a = lcg(&mut st) % bins;
                let sn = lcg(&mut st) % bins;
                est.push(s, a, sn).unwrap();
                if t % 997 == 0 || t == 4_999 {
                    assert_entropies_close(
                        &est.entropies(EntropyEstimator::PlugIn),
                        &batch_of(&est),
                        &format!("bins {bins} w {w} t {t}"),
                    );
                }
            }
        }
    }

    #[test]
    fn divider_is_exact() {
        let mut st = 3u64;
        for d in [1u32, 2, 3, 7, 16, 50, 1000, 65_521, u32::MAX] {
            let div = Divider::new(d);
            for n in [
                0u64,
                1,
                d as u64 - 1,
                d as u64,
                u32::MAX as u64,
                1 << 40,
                u64::MAX,
            ] {
                assert_eq!(div.divmod(n), (n / d as u64, n % d as u64), "{n} / {d}");
            }
            for _ in 0..1000 {
                let n = lcg(&mut st) as u64 * 2 + (lcg(&mut st) & 1) as u64;
                assert_eq!(div.divmod(n), (n / d as u64, n % d as u64), "{n} / {d}");
            }
        }
    }

    #[test]
    fn footprint_at_50_bins_and_256_window_is_under_10_kb() {
        let est = WindowedEntropies::new(50, 50, 50, 256).unwrap();
        let Storage::Compact8(core) = &est.storage else {
            panic!("{:?}", est.storage)
        };
        // the 10 KB budget leaves the four joints sparse
        assert!((D_SA..=D_SASN).all(|i| !core.is_dense(i)));
        assert!(est.footprint_bytes() < 10_000, "{}", est.footprint_bytes());
    }

    #[test]
    fn sixteen_bins_are_dense_at_the_benchmarked_windows() {
        for w in [256, 1024] {
            let est = WindowedEntropies::new(16, 16, 16, w).unwrap();
            let dense = dispatch!(&est.storage, c => (0..7).all(|i| c.is_dense(i)));
            assert!(dense, "W = {w}");
            let budget = DENSE_BUDGET_MIN.max(DENSE_BUDGET_PER_SAMPLE * w as u64);
            assert!(
                est.footprint_bytes() as u64 <= budget,
                "{}",
                est.footprint_bytes()
            );
        }
        assert!(matches!(
            WindowedEntropies::new(16, 16, 16, 256).unwrap().storage,
            Storage::Compact8(_)
        ));
        assert!(matches!(
            WindowedEntropies::new(16, 16, 16, 1024).unwrap().storage,
            Storage::Compact16(_)
        ));
    }

    /// Batch entropies of the window, through the samples the estimator reports.
    fn batch_of(est: &WindowedEntropies) -> Entropies {
        let (vs, rest): (Vec<u32>, Vec<(u32, u32)>) =
            est.samples().map(|(s, a, sn)| (s, (a, sn))).unzip();
        let (va, vsn): (Vec<u32>, Vec<u32>) = rest.into_iter().unzip();
        triple_entropies(&vs, &va, &vsn, EntropyEstimator::PlugIn).unwrap()
    }

    fn assert_entropies_close(e: &Entropies, b: &Entropies, what: &str) {
        macro_rules! each_close {
            ($($field:ident),*) => {$(
                let (x, y) = (e.$field, b.$field);
                assert!((x - y).abs() < 1e-9, "{what}, {}: {x} vs {y}", stringify!($field));
            )*};
        }
        each_close!(
            h_s,
            h_a,
            h_s_next,
            h_sa,
            h_a_s_next,
            h_s_s_next,
            h_sa_s_next
        );
    }

    /// A window whose every sample sits in one cell holds a count of `W` = 2^b, stored as 0 in
    /// a `b`-bit counter: evicting from it must still be exact (byte counters at W = 256,
    /// 16-bit counters at W = 65 536).
    #[test]
    fn a_full_window_in_one_cell_wraps_its_counter_exactly() {
        for (bins, w) in [(2u32, 256usize), (16, 256), (2, 65_536)] {
            let mut est = WindowedEntropies::new(bins, bins, bins, w).unwrap();
            for _ in 0..w {
                est.push(1, 0, 1).unwrap();
            }
            let e = est.entropies(EntropyEstimator::PlugIn);
            assert_eq!(e, Entropies::default(), "bins {bins} W {w}: one cell");
            assert_eq!(est.saturation().occupied_sa_s_next, 1);
            let mut st = 5u64;
            let checks = [1usize, 2, w / 2, w - 1, w, w + 3];
            for t in 1..=w + 3 {
                let s = lcg(&mut st) % bins;
                let a = lcg(&mut st) % bins;
                est.push(s, a, (s + a) % bins).unwrap();
                if checks.contains(&t) {
                    let what = format!("bins {bins} W {w} after {t} evictions");
                    assert_entropies_close(
                        &est.entropies(EntropyEstimator::PlugIn),
                        &batch_of(&est),
                        &what,
                    );
                    // the saturation counts follow the same cells
                    let mut cells: Vec<_> = est.samples().collect();
                    cells.sort_unstable();
                    let mut runs = Vec::new();
                    for c in &cells {
                        match runs.last_mut() {
                            Some((k, n)) if k == c => *n += 1,
                            _ => runs.push((*c, 1usize)),
                        }
                    }
                    let sat = est.saturation();
                    assert_eq!(sat.occupied_sa_s_next, runs.len() as u64, "{what}");
                    let singles = runs.iter().filter(|r| r.1 == 1).count() as u64;
                    assert_eq!(sat.singletons_sa_s_next, singles, "{what}");
                }
            }
        }
    }

    #[test]
    fn wide_storage_is_used_for_large_alphabets() {
        let est = WindowedEntropies::new(5000, 5000, 5000, 100).unwrap();
        assert!(matches!(est.storage, Storage::Wide8(_)));
        let est = WindowedEntropies::new(5000, 5000, 5000, 1000).unwrap();
        assert!(matches!(est.storage, Storage::Wide16(_)));
        let est = WindowedEntropies::new(5000, 5000, 5000, 70_000).unwrap();
        assert!(matches!(est.storage, Storage::Wide32(_)));
        assert!(matches!(
            WindowedEntropies::new(1 << 24, 1 << 24, 1 << 20, 100),
            Err(MetricsError::AlphabetOverflow { .. })
        ));
    }
}

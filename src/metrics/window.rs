//! The streaming estimator: seven histograms over a sliding (or growing) window of triples.

use alloc::vec;
use alloc::vec::Vec;

use super::clogc::CLogC;
use super::count_table::{CountTable, Word};
use super::{EntanglementMetrics, Entropies, Estimator, MetricsError, Saturation, Variable};
use crate::math::{log2, LOG2_E};

/// Longest sliding window supported (`2^22` samples, about 70 minutes at 1 kHz).
pub const MAX_WINDOW: usize = 1 << 22;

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
pub struct WindowedEntropiesConfig {
    /// Alphabet size of `S` (symbols `0 .. n_s`).
    pub n_s: u32,
    /// Alphabet size of `A`.
    pub n_a: u32,
    /// Alphabet size of `S'`.
    pub n_s_next: u32,
    /// Sliding or cumulative.
    pub mode: WindowMode,
}

/// Per-distribution running state: exact fixed-point `Σ c log2 c` and cell counts.
#[derive(Clone, Copy, Debug, Default)]
struct Dist {
    sum: i128,
    occupied: u32,
    singletons: u32,
}

impl Dist {
    /// A cell of this distribution went from `c` to `c + 1`.
    #[inline(always)]
    fn added(&mut self, c: u64, f: &CLogC) {
        self.sum += f.delta(c);
        match c {
            0 => {
                self.occupied += 1;
                self.singletons += 1;
            }
            1 => self.singletons -= 1,
            _ => {}
        }
    }

    /// A cell of this distribution went from `c ≥ 1` to `c − 1`.
    #[inline(always)]
    fn removed(&mut self, c: u64, f: &CLogC) {
        self.sum -= f.delta(c - 1);
        match c {
            1 => {
                self.occupied -= 1;
                self.singletons -= 1;
            }
            2 => self.singletons += 1,
            _ => {}
        }
    }
}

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

/// The estimator for one slot word size.
#[derive(Clone, Debug)]
struct Core<W: Word> {
    n_a: u64,
    n_sn: u64,
    div_a: Divider,
    div_sn: Divider,
    m_s: Vec<W::Half>,
    m_a: Vec<W::Half>,
    m_sn: Vec<W::Half>,
    sa: Joint<W>,
    asn: Joint<W>,
    ssn: Joint<W>,
    sasn: Joint<W>,
    dist: [Dist; 7],
    /// Packed `(s, a, s')` keys of the window, oldest at `head` once full. Empty when cumulative.
    ring: Vec<W>,
    head: usize,
    len: u64,
    log2_len: f64,
    cumulative: bool,
    f: CLogC,
}

/// Counts of one joint distribution: a dense array when the joint alphabet is small enough to
/// cost no more memory than a hash table sized for the window, else a sparse table.
#[derive(Clone, Debug)]
enum Joint<W: Word> {
    Dense(Vec<W::Half>),
    Sparse(CountTable<W>),
}

impl<W: Word> Joint<W> {
    /// Storage for a joint of `cells` symbols holding at most `max_cells` occupied cells.
    fn new(cells: u64, max_cells: u64, count_bits: u32, growable: bool) -> Self {
        let cap = table_capacity(max_cells);
        let dense_bytes = cells.saturating_mul(core::mem::size_of::<W::Half>() as u64);
        let sparse_bytes = (cap * core::mem::size_of::<W>()) as u64;
        if !growable && dense_bytes <= sparse_bytes {
            Joint::Dense(vec![W::Half::default(); cells as usize])
        } else {
            Joint::Sparse(CountTable::new(cap, count_bits))
        }
    }

    #[inline(always)]
    fn increment(&mut self, key: u64) -> u64 {
        match self {
            Joint::Dense(v) => {
                let c = W::half_get(v[key as usize]);
                v[key as usize] = W::half_from(c + 1);
                c
            }
            Joint::Sparse(t) => t.increment(key),
        }
    }

    #[inline(always)]
    fn decrement(&mut self, key: u64) -> u64 {
        match self {
            Joint::Dense(v) => {
                let c = W::half_get(v[key as usize]);
                v[key as usize] = W::half_from(c.saturating_sub(1));
                c
            }
            Joint::Sparse(t) => t.decrement(key),
        }
    }

    fn grow_if_needed(&mut self) {
        if let Joint::Sparse(t) = self {
            if t.needs_growth() {
                t.grow();
            }
        }
    }

    fn clear(&mut self) {
        match self {
            Joint::Dense(v) => v.fill(W::Half::default()),
            Joint::Sparse(t) => t.clear(),
        }
    }

    fn heap_bytes(&self) -> usize {
        match self {
            Joint::Dense(v) => v.capacity() * core::mem::size_of::<W::Half>(),
            Joint::Sparse(t) => t.heap_bytes(),
        }
    }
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

impl<W: Word> Core<W> {
    fn new(n_s: u32, n_a: u32, n_sn: u32, window: Option<usize>, count_bits: u32) -> Self {
        let (n_s, n_a, n_sn) = (n_s as u64, n_a as u64, n_sn as u64);
        let cells = [n_s * n_a, n_a * n_sn, n_s * n_sn, n_s * n_a * n_sn];
        let (max_cells, ring, f) = match window {
            Some(w) => {
                let w = w as u64;
                (
                    cells.map(|c| w.min(c)),
                    vec![W::default(); w as usize],
                    CLogC::new(w, true),
                )
            }
            None => ([48; 4], Vec::new(), CLogC::new(MAX_CUMULATIVE, false)),
        };
        let growable = window.is_none();
        let joint = |i: usize| Joint::new(cells[i], max_cells[i], count_bits, growable);
        Core {
            n_a,
            n_sn,
            div_a: Divider::new(n_a as u32),
            div_sn: Divider::new(n_sn as u32),
            m_s: vec![W::Half::default(); n_s as usize],
            m_a: vec![W::Half::default(); n_a as usize],
            m_sn: vec![W::Half::default(); n_sn as usize],
            sa: joint(0),
            asn: joint(1),
            ssn: joint(2),
            sasn: joint(3),
            dist: [Dist::default(); 7],
            ring,
            head: 0,
            len: 0,
            log2_len: 0.0,
            cumulative: window.is_none(),
            f,
        }
    }

    #[inline(always)]
    fn bump_marginal(m: &mut [W::Half], i: usize, up: bool) -> u64 {
        let c = W::half_get(m[i]);
        m[i] = W::half_from(if up { c + 1 } else { c - 1 });
        c
    }

    #[inline(always)]
    fn add(&mut self, s: u64, a: u64, sn: u64) {
        let f = &self.f;
        let d = &mut self.dist;
        d[D_S].added(Self::bump_marginal(&mut self.m_s, s as usize, true), f);
        d[D_A].added(Self::bump_marginal(&mut self.m_a, a as usize, true), f);
        d[D_SN].added(Self::bump_marginal(&mut self.m_sn, sn as usize, true), f);
        let sa = s * self.n_a + a;
        d[D_SA].added(self.sa.increment(sa), f);
        d[D_ASN].added(self.asn.increment(a * self.n_sn + sn), f);
        d[D_SSN].added(self.ssn.increment(s * self.n_sn + sn), f);
        d[D_SASN].added(self.sasn.increment(sa * self.n_sn + sn), f);
    }

    #[inline(always)]
    fn remove(&mut self, key: u64) {
        let (sa, sn) = self.div_sn.divmod(key);
        let (s, a) = self.div_a.divmod(sa);
        let f = &self.f;
        let d = &mut self.dist;
        d[D_S].removed(Self::bump_marginal(&mut self.m_s, s as usize, false), f);
        d[D_A].removed(Self::bump_marginal(&mut self.m_a, a as usize, false), f);
        d[D_SN].removed(Self::bump_marginal(&mut self.m_sn, sn as usize, false), f);
        d[D_SA].removed(self.sa.decrement(sa), f);
        d[D_ASN].removed(self.asn.decrement(a * self.n_sn + sn), f);
        d[D_SSN].removed(self.ssn.decrement(s * self.n_sn + sn), f);
        d[D_SASN].removed(self.sasn.decrement(key), f);
    }

    /// Pushes a validated triple.
    #[inline]
    fn push(&mut self, s: u64, a: u64, sn: u64) {
        let key = (s * self.n_a + a) * self.n_sn + sn;
        if self.cumulative {
            for t in [&mut self.sa, &mut self.asn, &mut self.ssn, &mut self.sasn] {
                t.grow_if_needed();
            }
            self.add(s, a, sn);
            self.len += 1;
            self.log2_len = log2(self.len as f64);
            return;
        }
        let w = self.ring.len();
        if self.len == w as u64 {
            let old = self.ring[self.head].get();
            self.remove(old);
        } else {
            self.len += 1;
            self.log2_len = log2(self.len as f64);
        }
        self.add(s, a, sn);
        self.ring[self.head] = W::from_u64(key);
        self.head += 1;
        if self.head == w {
            self.head = 0;
        }
    }

    /// Entropy of distribution `i`; `mm` is the Miller–Madow term per extra cell,
    /// `log2(e) / (2N)` (0 for the plug-in estimate).
    #[inline(always)]
    fn entropy(&self, i: usize, inv_len: f64, mm: f64) -> f64 {
        let d = &self.dist[i];
        if d.occupied <= 1 {
            return 0.0; // exactly, not up to rounding
        }
        let h = (self.log2_len - self.f.to_f64(d.sum) * inv_len).max(0.0);
        h + (d.occupied - 1) as f64 * mm
    }

    #[inline]
    fn entropies(&self, e: Estimator) -> Entropies {
        if self.len == 0 {
            return Entropies::default();
        }
        let inv = 1.0 / self.len as f64;
        // the same correction as `Estimator::correct`, with the division hoisted out
        let mm = match e {
            Estimator::PlugIn => 0.0,
            Estimator::MillerMadow => 0.5 * LOG2_E * inv,
        };
        Entropies {
            h_s: self.entropy(D_S, inv, mm),
            h_a: self.entropy(D_A, inv, mm),
            h_s_next: self.entropy(D_SN, inv, mm),
            h_sa: self.entropy(D_SA, inv, mm),
            h_a_s_next: self.entropy(D_ASN, inv, mm),
            h_s_s_next: self.entropy(D_SSN, inv, mm),
            h_sa_s_next: self.entropy(D_SASN, inv, mm),
        }
    }

    fn saturation(&self) -> Saturation {
        Saturation {
            n: self.len,
            occupied_sa: self.dist[D_SA].occupied as u64,
            occupied_a_s_next: self.dist[D_ASN].occupied as u64,
            occupied_s_s_next: self.dist[D_SSN].occupied as u64,
            occupied_sa_s_next: self.dist[D_SASN].occupied as u64,
            singletons_sa_s_next: self.dist[D_SASN].singletons as u64,
        }
    }

    fn clear(&mut self) {
        self.m_s.fill(W::Half::default());
        self.m_a.fill(W::Half::default());
        self.m_sn.fill(W::Half::default());
        self.sa.clear();
        self.asn.clear();
        self.ssn.clear();
        self.sasn.clear();
        self.dist = [Dist::default(); 7];
        self.head = 0;
        self.len = 0;
        self.log2_len = 0.0;
    }

    /// Triple key at window position `i` (0 = oldest).
    fn key_at(&self, i: usize) -> u64 {
        debug_assert!(!self.cumulative);
        let w = self.ring.len();
        let start = if self.len == w as u64 { self.head } else { 0 };
        self.ring[(start + i) % w].get()
    }

    fn heap_bytes(&self) -> usize {
        let h = core::mem::size_of::<W::Half>();
        (self.m_s.capacity() + self.m_a.capacity() + self.m_sn.capacity()) * h
            + self.sa.heap_bytes()
            + self.asn.heap_bytes()
            + self.ssn.heap_bytes()
            + self.sasn.heap_bytes()
            + self.ring.capacity() * core::mem::size_of::<W>()
            + self.f.heap_bytes()
    }
}

#[derive(Clone, Debug)]
enum Storage {
    /// 32-bit slots, 16-bit marginal counters: windows up to 65 535 with small alphabets.
    Compact(Core<u32>),
    /// 64-bit slots, 32-bit marginal counters.
    Wide(Core<u64>),
}

macro_rules! dispatch {
    ($self:expr, $c:ident => $e:expr) => {
        match $self {
            Storage::Compact($c) => $e,
            Storage::Wide($c) => $e,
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
/// Storage: dense counters for the three marginals; open-addressing tables for the four
/// joints, each sized for the most cells a window can occupy (`≤ W`), and a ring of `W` packed
/// triples. Memory grows with `W` and the marginal alphabets, never with `bins³`
/// ([`footprint_bytes`](Self::footprint_bytes) reports it).
///
/// # Example
/// ```
/// use infotwin::metrics::{Estimator, WindowedEntropies};
///
/// let mut w = WindowedEntropies::new(2, 2, 2, 64)?;
/// for t in 0..200u32 {
///     let (s, a) = (t % 2, (t / 2) % 2);
///     w.push(s, a, s ^ a)?; // S' = S xor A
/// }
/// let m = w.metrics(Estimator::PlugIn);
/// assert_eq!(m.n, 64);
/// assert!((m.psi - 1.0).abs() < 1e-9); // A and S together determine S'
/// # Ok::<(), infotwin::metrics::MetricsError>(())
/// ```
#[derive(Clone, Debug)]
pub struct WindowedEntropies {
    config: WindowedEntropiesConfig,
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
    /// [`MetricsError::ZeroAlphabet`], or [`MetricsError::AlphabetOverflow`] when
    /// `n_s · n_a · n_s_next` cannot be packed.
    pub fn new(n_s: u32, n_a: u32, n_s_next: u32, window: usize) -> Result<Self, MetricsError> {
        Self::with_config(WindowedEntropiesConfig {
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
        Self::with_config(WindowedEntropiesConfig {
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
    pub fn with_config(config: WindowedEntropiesConfig) -> Result<Self, MetricsError> {
        for (n, variable) in [
            (config.n_s, Variable::S),
            (config.n_a, Variable::A),
            (config.n_s_next, Variable::SNext),
        ] {
            if n == 0 {
                return Err(MetricsError::ZeroAlphabet { variable });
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
                if window <= u16::MAX as usize && key_bits + count_bits <= 32 {
                    Storage::Compact(Core::new(
                        config.n_s,
                        config.n_a,
                        config.n_s_next,
                        Some(window),
                        count_bits,
                    ))
                } else if key_bits + count_bits <= 64 {
                    Storage::Wide(Core::new(
                        config.n_s,
                        config.n_a,
                        config.n_s_next,
                        Some(window),
                        count_bits,
                    ))
                } else {
                    return Err(overflow(64 - count_bits));
                }
            }
            WindowMode::Cumulative => {
                let count_bits = bit_len(MAX_CUMULATIVE);
                if key_bits + count_bits > 64 {
                    return Err(overflow(64 - count_bits));
                }
                Storage::Wide(Core::new(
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
    pub fn config(&self) -> &WindowedEntropiesConfig {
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
    pub fn entropies(&self, estimator: Estimator) -> Entropies {
        dispatch!(&self.storage, core => core.entropies(estimator))
    }

    /// Entropies and ψ, Λψ, μψ, P of the current window, in bits.
    #[inline]
    pub fn metrics(&self, estimator: Estimator) -> EntanglementMetrics {
        EntanglementMetrics::from_entropies(self.len() as u64, &self.entropies(estimator))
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
                    let (vs, rest): (Vec<u32>, Vec<(u32, u32)>) =
                        est.samples().map(|(s, a, sn)| (s, (a, sn))).unzip();
                    let (va, vsn): (Vec<u32>, Vec<u32>) = rest.into_iter().unzip();
                    let b = triple_entropies(&vs, &va, &vsn, Estimator::PlugIn).unwrap();
                    let e = est.entropies(Estimator::PlugIn);
                    for (x, y) in [
                        (e.h_s, b.h_s),
                        (e.h_a, b.h_a),
                        (e.h_s_next, b.h_s_next),
                        (e.h_sa, b.h_sa),
                        (e.h_a_s_next, b.h_a_s_next),
                        (e.h_s_s_next, b.h_s_s_next),
                        (e.h_sa_s_next, b.h_sa_s_next),
                    ] {
                        assert!((x - y).abs() < 1e-9, "bins {bins} w {w} t {t}: {x} vs {y}");
                    }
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
        assert!(matches!(est.storage, Storage::Compact(_)));
        assert!(est.footprint_bytes() < 10_000, "{}", est.footprint_bytes());
    }

    #[test]
    fn wide_storage_is_used_for_large_alphabets() {
        let est = WindowedEntropies::new(5000, 5000, 5000, 100).unwrap();
        assert!(matches!(est.storage, Storage::Wide(_)));
        assert!(matches!(
            WindowedEntropies::new(u32::MAX, u32::MAX, 1 << 20, 100),
            Err(MetricsError::AlphabetOverflow { .. })
        ));
    }
}

//! Fixed-point table of `c · log2 c`.
//!
//! The streaming estimator keeps, for each distribution, `Σ c log2 c` over its cells. Summing
//! rounded `f64` terms and subtracting them again as samples leave the window would drift;
//! instead each term is rounded once to a multiple of `2^-k` and the sums are exact integers
//! (`i64` for a sliding window, `i128` for a cumulative estimator). The streamed sum therefore
//! equals, bit for bit, a fresh sum over the window's counts, whatever the history, and the only
//! error is the one-time rounding of each term: at most `cells · 2^-(k+1) / N ≤ 2^-(k+1)` bits
//! on an entropy. For a tabulated (sliding-window) table `k` is chosen so that
//! `max_count · log2(max_count) · 2^k < 2^62`; since `Σ c log2 c ≤ N log2 N` for counts summing
//! to `N ≤ max_count`, a sum of rounded terms stays below `2^62 + N/2 < 2^63` and fits in `i64`.

use alloc::vec::Vec;

use crate::math::{log2, round};

/// Fractional bits never exceed this: `f64` cannot resolve `c log2 c` more finely than about
/// `2^-40` at the counts a window reaches.
const MAX_SCALE_BITS: u32 = 40;

#[derive(Clone, Debug)]
pub(crate) struct CLogC {
    scale: f64,
    inv_scale: f64,
    /// `delta[c] = F(c + 1) − F(c)` with `F(c) = round(c log2 c · 2^k)`, for `c < max_count`;
    /// empty when computed on the fly.
    delta: Vec<i64>,
}

impl CLogC {
    /// A table for counts up to `max_count`. With `tabulate`, all differences are precomputed
    /// (`8 · max_count` bytes); otherwise each is computed when needed.
    pub(crate) fn new(max_count: u64, tabulate: bool) -> Self {
        let m = max_count.max(2) as f64;
        let top = m * log2(m); // ≥ 2
                               // bits needed for the integer part of the largest term (and of any sum)
        let int_bits = 64 - (top as u64).leading_zeros();
        let k = if tabulate {
            (62u32.saturating_sub(int_bits)).min(MAX_SCALE_BITS)
        } else {
            MAX_SCALE_BITS
        };
        let scale = (1u64 << k) as f64;
        let mut me = CLogC {
            scale,
            inv_scale: 1.0 / scale,
            delta: Vec::new(),
        };
        if tabulate {
            let len = max_count as usize;
            let mut delta = Vec::with_capacity(len);
            for c in 0..len as u64 {
                // fits: c log2 c · 2^k < 2^62 by the choice of k
                delta.push((me.compute(c + 1) - me.compute(c)) as i64);
            }
            me.delta = delta;
        }
        me
    }

    #[inline]
    fn compute(&self, c: u64) -> i128 {
        if c < 2 {
            0
        } else {
            let cf = c as f64;
            round(cf * log2(cf) * self.scale) as i128
        }
    }

    /// `F(c) = round(c log2 c · 2^k)`.
    #[cfg(test)]
    pub(crate) fn get(&self, c: u64) -> i128 {
        self.compute(c)
    }

    /// `F(c + 1) − F(c)`: the change of the sum when a cell goes from `c` to `c + 1`.
    #[inline(always)]
    pub(crate) fn delta(&self, c: u64) -> i128 {
        match self.delta.get(c as usize) {
            Some(&v) => v as i128,
            None => self.compute(c + 1) - self.compute(c),
        }
    }

    /// `F(c + 1) − F(c)` from the table. The caller guarantees `c < max_count` of a tabulated
    /// table (a sliding window: a cell holds fewer than `W` samples before an increment).
    #[inline(always)]
    pub(crate) fn delta_tabulated(&self, c: u64) -> i64 {
        self.delta[c as usize]
    }

    /// The scale `2^-k` of one unit of a fixed-point sum.
    #[inline(always)]
    pub(crate) fn inv_scale(&self) -> f64 {
        self.inv_scale
    }

    pub(crate) fn heap_bytes(&self) -> usize {
        self.delta.capacity() * core::mem::size_of::<i64>()
    }
}

/// A running fixed-point `Σ c log2 c` of one distribution.
///
/// A sliding window's sums fit in `i64` (the table's scale is chosen for that: see the module
/// documentation) and use the tabulated differences; a cumulative estimator's sums need
/// `i128` and compute differences on the fly.
pub(crate) trait FixedSum: Copy + Default + core::fmt::Debug {
    /// The sum after a cell went from `c` to `c + 1`.
    fn plus(self, f: &CLogC, c: u64) -> Self;
    /// The sum after a cell went from `c + 1` to `c`.
    fn minus(self, f: &CLogC, c: u64) -> Self;
    /// The fixed-point integer as a float (multiply by [`CLogC::inv_scale`] for `Σ c log2 c`).
    fn as_f64(self) -> f64;
}

/// `FixedSum` for an integer type whose steps are `CLogC::$delta`.
macro_rules! fixed_sum {
    ($($t:ty => $delta:ident),*) => {$(
        impl FixedSum for $t {
            #[inline(always)]
            fn plus(self, f: &CLogC, c: u64) -> Self {
                self + f.$delta(c)
            }
            #[inline(always)]
            fn minus(self, f: &CLogC, c: u64) -> Self {
                self - f.$delta(c)
            }
            #[inline(always)]
            fn as_f64(self) -> f64 {
                self as f64
            }
        }
    )*};
}

fixed_sum!(i64 => delta_tabulated, i128 => delta);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_match_float() {
        let t = CLogC::new(1024, true);
        for c in [0u64, 1, 2, 3, 10, 1000, 1024] {
            let exact = if c < 2 {
                0.0
            } else {
                c as f64 * (c as f64).log2()
            };
            assert!(
                (t.get(c) as f64 * t.inv_scale() - exact).abs() < 1e-9,
                "c = {c}"
            );
        }
        // differences, tabulated and beyond the table
        for c in [0u64, 1, 7, 1023, 1024, 5000] {
            assert_eq!(t.delta(c), t.get(c + 1) - t.get(c), "c = {c}");
        }
    }

    #[test]
    fn sums_cannot_overflow_at_the_largest_count() {
        let max = u32::MAX as u64;
        let t = CLogC::new(max, false);
        let top = t.get(max);
        assert!(top > 0 && top < i128::MAX / 4);
    }
}

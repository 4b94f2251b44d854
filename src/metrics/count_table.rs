//! Count tables for the streaming histograms: dense counter arrays, and open-addressing tables
//! for joint alphabets too large to store densely.
//!
//! **Dense** (in the estimator's counter array): one `u8`, `u16` or `u32` counter per symbol of
//! the (joint) alphabet, as narrow as the window allows. A sliding window of `W ≤ 2^b`
//! samples stores each count modulo `2^b`: an increment always sees a true count `≤ W − 1 <
//! 2^b` (the oldest sample has been evicted first), and a decrement sees a true count `c` in
//! `1 ..= W`, recovered as `((stored − 1) mod 2^b) + 1`. So a 256-sample window counts in bytes
//! although one cell may hold all 256 samples.
//!
//! **Sparse** ([`CountTable`]): each slot is one machine word holding `key << count_bits |
//! count`; a zero word is an empty slot (a stored cell always has `count ≥ 1`). Linear probing
//! with backward-shift deletion: no tombstones, so a sliding window can run forever without
//! degrading. The capacity need not be a power of two (the home slot is `hash · capacity >> 32`),
//! which lets the table be sized to `4/3` of the most cells a window can occupy.

use alloc::vec;
use alloc::vec::Vec;

/// A packed slot word of a sparse table and of the window's ring: `u32` or `u64`.
pub(crate) trait Word: Copy + Eq + Default + core::fmt::Debug {
    fn from_u64(v: u64) -> Self;
    fn get(self) -> u64;
}

/// `Word` for an unsigned integer type: a plain cast.
macro_rules! word {
    ($($t:ty),*) => {$(
        impl Word for $t {
            #[inline(always)]
            fn from_u64(v: u64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn get(self) -> u64 {
                self as u64
            }
        }
    )*};
}

word!(u32, u64);

#[derive(Clone, Debug)]
pub(crate) struct CountTable<W: Word> {
    slots: Vec<W>,
    count_bits: u32,
    count_mask: u64,
    len: usize,
}

impl<W: Word> CountTable<W> {
    /// A table of `capacity ≥ 2` slots whose counts need `count_bits` bits.
    pub(crate) fn new(capacity: usize, count_bits: u32) -> Self {
        CountTable {
            slots: vec![W::default(); capacity.max(2)],
            count_bits,
            count_mask: (1u64 << count_bits) - 1,
            len: 0,
        }
    }

    #[inline(always)]
    fn home(&self, key: u64) -> usize {
        let h = key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32;
        ((h * self.slots.len() as u64) >> 32) as usize
    }

    #[inline(always)]
    fn next(&self, i: usize) -> usize {
        let j = i + 1;
        if j == self.slots.len() {
            0
        } else {
            j
        }
    }

    /// The slot of `key` and its word, or the empty slot (word 0) where `key` would go: the
    /// linear probe from `key`'s home. The caller keeps the load below 1, so a probe ends.
    #[inline(always)]
    fn probe(&self, key: u64) -> (usize, u64) {
        let mut i = self.home(key);
        loop {
            let v = self.slots[i].get();
            if v == 0 || v >> self.count_bits == key {
                return (i, v);
            }
            i = self.next(i);
        }
    }

    /// Occupied cells.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    #[cfg(test)]
    pub(crate) fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Adds one to the count of `key`; returns the count before.
    ///
    /// The caller keeps the load below 1 (a sliding window sizes the table for its maximum,
    /// a cumulative one calls [`grow`](Self::grow)).
    #[inline]
    pub(crate) fn increment(&mut self, key: u64) -> u64 {
        let (i, v) = self.probe(key);
        if v == 0 {
            self.slots[i] = W::from_u64((key << self.count_bits) | 1);
            self.len += 1;
            0
        } else {
            self.slots[i] = W::from_u64(v + 1);
            v & self.count_mask
        }
    }

    /// Removes one from the count of `key`; returns the count before (0 if `key` is absent,
    /// in which case nothing changes).
    #[inline]
    pub(crate) fn decrement(&mut self, key: u64) -> u64 {
        let (i, v) = self.probe(key);
        let c = v & self.count_mask;
        if c == 1 {
            self.remove_at(i);
        } else if v != 0 {
            self.slots[i] = W::from_u64(v - 1);
        }
        c
    }

    /// Backward-shift deletion of slot `hole`.
    fn remove_at(&mut self, mut hole: usize) {
        let mut j = hole;
        loop {
            j = self.next(j);
            let v = self.slots[j].get();
            if v == 0 {
                break;
            }
            let h = self.home(v >> self.count_bits);
            // the entry at j may fill the hole unless its home lies cyclically in (hole, j]
            let stays = if hole <= j {
                hole < h && h <= j
            } else {
                hole < h || h <= j
            };
            if !stays {
                self.slots[hole] = self.slots[j];
                hole = j;
            }
        }
        self.slots[hole] = W::default();
        self.len -= 1;
    }

    /// Count of `key` (0 when absent).
    #[cfg(test)]
    pub(crate) fn count(&self, key: u64) -> u64 {
        self.probe(key).1 & self.count_mask
    }

    /// Empties the table, keeping its capacity.
    pub(crate) fn clear(&mut self) {
        self.slots.fill(W::default());
        self.len = 0;
    }

    /// True when one more distinct key would push the load above 0.7.
    #[inline]
    pub(crate) fn needs_growth(&self) -> bool {
        (self.len + 1) * 10 > self.slots.len() * 7
    }

    /// Doubles the capacity and re-inserts every cell (amortised `O(1)` per insert).
    pub(crate) fn grow(&mut self) {
        let doubled = vec![W::default(); self.slots.len() * 2];
        let old = core::mem::replace(&mut self.slots, doubled);
        for w in old {
            let v = w.get();
            if v != 0 {
                // keys are distinct: the probe ends on an empty slot
                let (i, _) = self.probe(v >> self.count_bits);
                self.slots[i] = w;
            }
        }
    }

    pub(crate) fn heap_bytes(&self) -> usize {
        self.slots.capacity() * core::mem::size_of::<W>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn increments_and_backward_shift_deletes() {
        // A tiny table forces collisions and wrap-around.
        let mut t = CountTable::<u32>::new(7, 4);
        let keys = [0u64, 7, 14, 21, 3, 10];
        for &k in &keys {
            assert_eq!(t.increment(k), 0);
        }
        assert_eq!(t.increment(7), 1);
        assert_eq!(t.len(), 6);
        assert_eq!(t.decrement(0), 1);
        assert_eq!(t.decrement(14), 1);
        for &k in &[7u64, 21, 3, 10] {
            assert!(t.count(k) >= 1, "lost key {k}");
        }
        assert_eq!(t.count(7), 2);
        assert_eq!(t.decrement(99), 0);
        assert_eq!(t.len(), 4);
    }

    #[test]
    fn grows_without_losing_counts() {
        let mut t = CountTable::<u64>::new(4, 32);
        for k in 0..100u64 {
            if t.needs_growth() {
                t.grow();
            }
            t.increment(k * 31);
            t.increment(k * 31);
        }
        for k in 0..100u64 {
            assert_eq!(t.count(k * 31), 2);
        }
        assert!(t.capacity() >= 143);
    }
}

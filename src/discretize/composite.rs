use alloc::boxed::Box;
use alloc::vec::Vec;

use super::DiscretizeError;
use crate::traits::{BinCounters, Discretizer, Placement};

/// Several discretizers packed into one symbol by mixed radix.
///
/// With parts of alphabet sizes `n_0, n_1, …` and part symbols `b_0, b_1, …`, the symbol is
/// `b_0 + n_0·(b_1 + n_1·(b_2 + …))`: the first part is the least significant digit. A sample is
/// the concatenation of the parts' inputs (`dim` is the sum of the parts' `dim`).
pub struct Composite {
    parts: Vec<Box<dyn Discretizer + Send + Sync>>,
    dim: usize,
    alphabet: u32,
    counters: BinCounters,
}

impl core::fmt::Debug for Composite {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Composite")
            .field("parts", &self.radices().collect::<Vec<_>>())
            .field("dim", &self.dim)
            .field("alphabet", &self.alphabet)
            .field("counters", &self.counters)
            .finish()
    }
}

impl Composite {
    /// Packs `parts` into one alphabet.
    ///
    /// # Errors
    /// [`DiscretizeError::EmptyComposite`], or [`DiscretizeError::AlphabetOverflow`] when the
    /// product of the part alphabets exceeds `u32::MAX`.
    pub fn new(parts: Vec<Box<dyn Discretizer + Send + Sync>>) -> Result<Self, DiscretizeError> {
        if parts.is_empty() {
            return Err(DiscretizeError::EmptyComposite);
        }
        let mut alphabet: u32 = 1;
        for p in &parts {
            alphabet = alphabet
                .checked_mul(p.alphabet_size())
                .ok_or(DiscretizeError::AlphabetOverflow)?;
        }
        if alphabet == 0 {
            return Err(DiscretizeError::ZeroBins);
        }
        let dim = parts.iter().map(|p| p.dim()).sum();
        Ok(Composite {
            parts,
            dim,
            alphabet,
            counters: BinCounters::default(),
        })
    }

    /// The alphabet sizes of the parts, least significant first.
    pub fn radices(&self) -> impl Iterator<Item = u32> + '_ {
        self.parts.iter().map(|p| p.alphabet_size())
    }

    /// Splits a composite symbol into the part symbols, least significant first.
    pub fn decode(&self, mut symbol: u32, out: &mut Vec<u32>) {
        out.clear();
        for r in self.radices() {
            out.push(symbol % r);
            symbol /= r;
        }
    }

    /// The parts.
    pub fn parts(&self) -> &[Box<dyn Discretizer + Send + Sync>] {
        &self.parts
    }
}

impl Discretizer for Composite {
    fn dim(&self) -> usize {
        self.dim
    }

    fn alphabet_size(&self) -> u32 {
        self.alphabet
    }

    fn locate(&self, x: &[f64], on_place: &mut dyn FnMut(Placement)) -> u32 {
        let mut symbol = 0u32;
        let mut radix = 1u32;
        let mut offset = 0;
        for p in &self.parts {
            let d = p.dim();
            let b = p.locate(&x[offset..offset + d], on_place);
            // cannot overflow: b < alphabet_size and the product was checked
            symbol += b * radix;
            radix = radix.wrapping_mul(p.alphabet_size());
            offset += d;
        }
        symbol
    }

    fn counters(&self) -> &BinCounters {
        &self.counters
    }

    fn counters_mut(&mut self) -> &mut BinCounters {
        &mut self.counters
    }
}

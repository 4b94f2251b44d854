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
    /// [`DiscretizeError::EmptyComposite`], [`DiscretizeError::AlphabetOverflow`] when the
    /// product of the part alphabets exceeds `u32::MAX`, [`DiscretizeError::DimensionOverflow`]
    /// when the sum of the part dimensions exceeds `usize::MAX`.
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
        let dim = parts
            .iter()
            .try_fold(0usize, |sum, p| sum.checked_add(p.dim()))
            .ok_or(DiscretizeError::DimensionOverflow)?;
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

    fn locate(
        &self,
        x: &[f64],
        on_place: &mut dyn FnMut(Placement),
    ) -> Result<u32, DiscretizeError> {
        if x.len() != self.dim {
            return Err(DiscretizeError::DimensionMismatch {
                expected: self.dim,
                got: x.len(),
            });
        }
        let mut symbol = 0u32;
        let mut radix = 1u32;
        let mut offset = 0usize;
        for p in &self.parts {
            let d = p.dim();
            // the parts' dims sum to `self.dim == x.len()`; checked all the same, since a part's
            // `dim` is foreign code
            let part_x = offset
                .checked_add(d)
                .and_then(|end| x.get(offset..end))
                .ok_or(DiscretizeError::DimensionMismatch {
                    expected: self.dim,
                    got: x.len(),
                })?;
            let b = p.locate(part_x, on_place).map_err(|e| match e {
                DiscretizeError::NonFinite { index, value } => DiscretizeError::NonFinite {
                    index: offset + index,
                    value,
                },
                e => e,
            })?;
            // a part answering a symbol outside its alphabet would break the packing
            if b >= p.alphabet_size() {
                return Err(DiscretizeError::PartSymbolOutOfRange {
                    symbol: b,
                    alphabet: p.alphabet_size(),
                });
            }
            // cannot overflow (b < alphabet_size and the product was checked) unless a part's
            // alphabet changed since construction: checked all the same
            symbol = b
                .checked_mul(radix)
                .and_then(|v| symbol.checked_add(v))
                .ok_or(DiscretizeError::AlphabetOverflow)?;
            radix = radix.wrapping_mul(p.alphabet_size());
            offset += d;
        }
        Ok(symbol)
    }

    fn counters(&self) -> &BinCounters {
        &self.counters
    }

    fn counters_mut(&mut self) -> &mut BinCounters {
        &mut self.counters
    }
}

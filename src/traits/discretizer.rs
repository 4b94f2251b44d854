/// Errors of discretizer construction and use.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DiscretizeError {
    /// A discretizer with zero bins was requested.
    #[error("bins = 0 is invalid: the number of bins must be at least 1")]
    ZeroBins,
    /// The range is empty, reversed or not finite.
    #[error(
        "range [lo, hi] = [{lo:?}, {hi:?}] is invalid: lo and hi must be finite, with lo < hi \
         and hi - lo finite"
    )]
    InvalidRange {
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// More bins than [`MAX_QUANTILE_BINS`](crate::discretize::MAX_QUANTILE_BINS) were asked of a quantile fit.
    #[error("bins = {bins} is invalid: a quantile fit takes at most {max} bins")]
    TooManyBins {
        /// The bins asked for.
        bins: u32,
        /// [`MAX_QUANTILE_BINS`](crate::discretize::MAX_QUANTILE_BINS).
        max: u32,
    },
    /// Fewer than two edges (one bin needs two).
    #[error("edges: {got} given, at least 2 are needed (one bin has two edges)")]
    TooFewEdges {
        /// Number of edges given.
        got: usize,
    },
    /// Edge `index` is not strictly greater than edge `index − 1`, or not finite.
    #[error("edges[{index}] = {value:?} is invalid: edges must be finite and strictly increasing")]
    UnsortedEdges {
        /// Index of the offending edge.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The fitting sample holds no finite value.
    #[error("fitting sample has no finite value: it needs at least 2 distinct finite values")]
    EmptySample,
    /// The fitting sample's finite values are all equal: no range to split.
    #[error("fitting sample is constant ({value:?}): it needs at least 2 distinct finite values")]
    DegenerateSample {
        /// The constant value.
        value: f64,
    },
    /// The product of the part alphabets exceeds `u32::MAX`.
    #[error(
        "composite alphabet (the product of the part alphabets) is invalid: it must be at \
         most 2^32 - 1 symbols"
    )]
    AlphabetOverflow,
    /// The sum of the part dimensions of a composite exceeds `usize::MAX`.
    #[error("composite dimension (the sum of the part dimensions) overflows usize")]
    DimensionOverflow,
    /// A part of a composite answered a symbol outside its own alphabet (a faulty
    /// [`Discretizer`] implementation); the sample was refused.
    #[error("a composite part answered symbol {symbol} outside its alphabet of {alphabet}")]
    PartSymbolOutOfRange {
        /// The symbol the part answered.
        symbol: u32,
        /// The part's alphabet size.
        alphabet: u32,
    },
    /// A composite with no part.
    #[error("composite needs at least one part")]
    EmptyComposite,
    /// A sample has the wrong number of values.
    #[error("expected {expected} values per sample, got {got}")]
    DimensionMismatch {
        /// Expected number of values.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// Value `index` of the sample is NaN or ±∞; the sample was rejected and counted.
    #[error("value {index} = {value:?} is not finite: every value must be finite")]
    NonFinite {
        /// Index of the value within the sample.
        index: usize,
        /// The value.
        value: f64,
    },
}

/// Counts of what a discretizer did with the values it was given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BinCounters {
    /// Samples mapped to a symbol (clipped ones included).
    pub accepted: u64,
    /// Values below the range, mapped to the first bin.
    pub clipped_low: u64,
    /// Values above the range, mapped to the last bin.
    pub clipped_high: u64,
    /// Samples rejected because a value was NaN or ±∞ (never binned).
    pub rejected_non_finite: u64,
}

impl BinCounters {
    /// Values that fell outside the range (both sides).
    pub fn clipped(&self) -> u64 {
        self.clipped_low + self.clipped_high
    }
}

/// Where a value fell relative to a discretizer's range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Placement {
    /// Inside the range.
    Inside,
    /// Below the range: mapped to the first bin.
    Below,
    /// Above the range: mapped to the last bin.
    Above,
}

/// Maps a sample of `dim()` real values to a symbol in `0 .. alphabet_size()`.
///
/// Implementors provide [`locate`](Discretizer::locate) (pure: where does each value fall) and
/// access to their [`BinCounters`]; the provided [`discretize`](Discretizer::discretize) checks
/// the input, counts clipping and rejections, and returns the symbol. NaN and ±∞ are rejected
/// and counted, never binned; `locate` itself also refuses them (and a wrong length) with an
/// error rather than a symbol, so no input reaches a bin unchecked.
///
/// Object safe: the composite discretizer holds `Box<dyn Discretizer + Send + Sync>`.
pub trait Discretizer {
    /// Number of real values per sample.
    fn dim(&self) -> usize;

    /// Number of distinct symbols.
    fn alphabet_size(&self) -> u32;

    /// The symbol of a finite sample `x` (`x.len() == dim()`), and for each value whether it
    /// was clipped. `on_place` is called once per value, in order, until a value is refused
    /// (on an error, the placements reported so far are to be ignored). Pure: no counter
    /// changes; use [`discretize`](Discretizer::discretize) to count.
    ///
    /// # Errors
    /// [`DiscretizeError::DimensionMismatch`] when `x.len() != dim()`,
    /// [`DiscretizeError::NonFinite`] when a value is NaN or ±∞. Implementations must check
    /// both: a wrong length or a non-finite value never gets a symbol.
    fn locate(
        &self,
        x: &[f64],
        on_place: &mut dyn FnMut(Placement),
    ) -> Result<u32, DiscretizeError>;

    /// Counters accumulated by [`discretize`](Discretizer::discretize).
    fn counters(&self) -> &BinCounters;

    /// Mutable counters.
    fn counters_mut(&mut self) -> &mut BinCounters;

    /// Checks and bins one sample, updating the counters.
    ///
    /// # Errors
    /// [`DiscretizeError::DimensionMismatch`] when `x.len() != dim()` (not counted: it is a
    /// programming error), [`DiscretizeError::NonFinite`] when a value is NaN or ±∞ (counted in
    /// [`BinCounters::rejected_non_finite`]).
    fn discretize(&mut self, x: &[f64]) -> Result<u32, DiscretizeError> {
        if x.len() != self.dim() {
            return Err(DiscretizeError::DimensionMismatch {
                expected: self.dim(),
                got: x.len(),
            });
        }
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            self.counters_mut().rejected_non_finite += 1;
            return Err(DiscretizeError::NonFinite {
                index,
                value: x[index],
            });
        }
        let (mut low, mut high) = (0u64, 0u64);
        let located = self.locate(x, &mut |p| match p {
            Placement::Inside => {}
            Placement::Below => low += 1,
            Placement::Above => high += 1,
        });
        let symbol = match located {
            Ok(s) => s,
            Err(e) => {
                // only reachable through an implementation that refuses more than the checks
                // above: a refused value is still a counted rejection
                if matches!(e, DiscretizeError::NonFinite { .. }) {
                    self.counters_mut().rejected_non_finite += 1;
                }
                return Err(e);
            }
        };
        let c = self.counters_mut();
        c.accepted += 1;
        c.clipped_low += low;
        c.clipped_high += high;
        Ok(symbol)
    }

    /// Bins a scalar (shorthand for `discretize(&[x])` on one-dimensional discretizers).
    ///
    /// # Errors
    /// As [`discretize`](Discretizer::discretize).
    fn discretize_scalar(&mut self, x: f64) -> Result<u32, DiscretizeError> {
        self.discretize(core::slice::from_ref(&x))
    }
}

//! Discretizers: real values to symbols.
//!
//! | type | bins |
//! |---|---|
//! | [`Uniform`] | `n` equal bins over `[lo, hi]` |
//! | [`NonUniform`] | explicit edges: fine where precision matters, wide at the extremes |
//! | [`NonUniform::from_quantiles`] | edges at the quantiles of a baseline sample (equal-occupancy bins) |
//! | [`Composite`] | several per-dimension discretizers packed into one symbol (mixed radix) |
//!
//! All implement [`Discretizer`](crate::traits::Discretizer). Values outside the range go to
//! the edge bins and are counted as clipped; NaN and ±∞ are rejected and counted, never binned.
//! Bad configuration (0 bins, `lo ≥ hi`, unsorted or repeated edges, an empty fitting sample)
//! is a [`DiscretizeError`].
//!
//! ```
//! use infotwin::discretize::{Composite, NonUniform, Uniform};
//! use infotwin::traits::Discretizer;
//!
//! let mut err = Uniform::new(-0.5, 0.5, 5)?;                     // tracking error, m
//! let vel = NonUniform::new(&[-5.0, -1.0, -0.2, 0.2, 1.0, 5.0])?; // velocity, m/s
//! assert_eq!(err.discretize_scalar(0.05)?, 2);
//! assert_eq!(err.discretize_scalar(9.0)?, 4); // clipped into the last bin and counted
//! assert_eq!(err.counters().clipped_high, 1);
//!
//! let mut s = Composite::new(vec![Box::new(err), Box::new(vel)])?;
//! assert_eq!(s.alphabet_size(), 25);
//! assert_eq!(s.discretize(&[0.05, 0.0])?, 2 + 5 * 2);
//! assert!(s.discretize(&[f64::NAN, 0.0]).is_err()); // rejected and counted
//! assert_eq!(s.counters().rejected_non_finite, 1);
//! # Ok::<(), infotwin::discretize::DiscretizeError>(())
//! ```

/// The [`Discretizer`](crate::traits::Discretizer) impl of a one-value discretizer: a type with
/// a `counters: BinCounters` field and a `bin_of(f64) -> Option<(u32, Placement)>` method, whose
/// alphabet size is `$alphabet` (an expression of `$this`, the discretizer).
macro_rules! scalar_discretizer {
    ($ty:ty, |$this:ident| $alphabet:expr) => {
        impl $crate::traits::Discretizer for $ty {
            fn dim(&self) -> usize {
                1
            }

            fn alphabet_size(&self) -> u32 {
                let $this = self;
                $alphabet
            }

            fn locate(
                &self,
                x: &[f64],
                on_place: &mut dyn FnMut($crate::traits::Placement),
            ) -> Result<u32, $crate::discretize::DiscretizeError> {
                let (b, p) = $crate::discretize::locate_scalar(x, |v| self.bin_of(v))?;
                on_place(p);
                Ok(b)
            }

            fn counters(&self) -> &$crate::traits::BinCounters {
                &self.counters
            }

            fn counters_mut(&mut self) -> &mut $crate::traits::BinCounters {
                &mut self.counters
            }
        }
    };
}

mod composite;
mod edges;
mod quantile;
mod uniform;

pub use composite::Composite;
pub use edges::NonUniform;
pub use uniform::Uniform;

/// The most bins [`NonUniform::from_quantiles`] fits (`2^20`: 8 MiB of edges). Edges given
/// explicitly to [`NonUniform::new`] are bounded by the caller's slice instead, and
/// [`Uniform`] allocates nothing per bin.
pub const MAX_QUANTILE_BINS: u32 = 1 << 20;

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
    /// More bins than [`MAX_QUANTILE_BINS`] were asked of a quantile fit.
    #[error("bins = {bins} is invalid: a quantile fit takes at most {max} bins")]
    TooManyBins {
        /// The bins asked for.
        bins: u32,
        /// [`MAX_QUANTILE_BINS`].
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
    /// [`Discretizer`](crate::traits::Discretizer) implementation); the sample was refused.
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

/// The one value of a one-dimensional sample, binned by `bin_of`: the checks every scalar
/// [`Discretizer::locate`](crate::traits::Discretizer::locate) makes (one value, finite).
pub(crate) fn locate_scalar(
    x: &[f64],
    bin_of: impl FnOnce(f64) -> Option<(u32, crate::traits::Placement)>,
) -> Result<(u32, crate::traits::Placement), DiscretizeError> {
    match *x {
        [v] => bin_of(v).ok_or(DiscretizeError::NonFinite { index: 0, value: v }),
        _ => Err(DiscretizeError::DimensionMismatch {
            expected: 1,
            got: x.len(),
        }),
    }
}

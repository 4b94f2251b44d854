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

/// Errors of discretizer construction and use (defined beside the
/// [`Discretizer`](crate::traits::Discretizer) trait, whose methods return it).
pub use crate::traits::DiscretizeError;

/// The most bins [`NonUniform::from_quantiles`] fits (`2^20`: 8 MiB of edges). Edges given
/// explicitly to [`NonUniform::new`] are bounded by the caller's slice instead, and
/// [`Uniform`] allocates nothing per bin.
pub const MAX_QUANTILE_BINS: u32 = 1 << 20;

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

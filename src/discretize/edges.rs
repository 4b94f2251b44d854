use alloc::vec::Vec;

use super::DiscretizeError;
use crate::traits::{BinCounters, Placement};

/// Bins between explicit, strictly increasing edges `e_0 < e_1 < … < e_n` (`n` bins).
///
/// Bin `i` holds `e_i ≤ x < e_{i+1}`; `e_n` falls in the last bin. Values below `e_0` go to bin
/// 0, values above `e_n` to bin `n − 1`, and both are counted as clipped. Use it for bins that
/// are fine where precision matters and wide at the extremes (section V.C of the paper), or
/// fit the edges to the quantiles of a baseline sample with
/// [`from_quantiles`](NonUniform::from_quantiles).
#[derive(Clone, Debug, PartialEq)]
pub struct NonUniform {
    pub(super) edges: Vec<f64>,
    pub(super) counters: BinCounters,
}

impl NonUniform {
    /// Bins between `edges` (at least two, finite, strictly increasing).
    ///
    /// # Errors
    /// [`DiscretizeError::TooFewEdges`], or [`DiscretizeError::UnsortedEdges`] naming the first
    /// edge that is not finite or not greater than its predecessor.
    pub fn new(edges: &[f64]) -> Result<Self, DiscretizeError> {
        if edges.len() < 2 {
            return Err(DiscretizeError::TooFewEdges { got: edges.len() });
        }
        for (i, &e) in edges.iter().enumerate() {
            if !e.is_finite() || (i > 0 && e <= edges[i - 1]) {
                return Err(DiscretizeError::UnsortedEdges { index: i, value: e });
            }
        }
        if edges.len() - 1 > u32::MAX as usize {
            return Err(DiscretizeError::AlphabetOverflow);
        }
        Ok(NonUniform {
            edges: edges.to_vec(),
            counters: BinCounters::default(),
        })
    }

    /// The edges `e_0 … e_n`.
    pub fn edges(&self) -> &[f64] {
        &self.edges
    }

    /// Symbol of a finite value, and where it fell; `None` for NaN and ±∞, which never get a
    /// bin (a value outside `[e_0, e_n]` is clipped into an edge bin only when it is finite).
    ///
    /// ```
    /// use infotwin::discretize::NonUniform;
    /// use infotwin::traits::Placement;
    /// let d = NonUniform::new(&[0.0, 1.0, 10.0])?;
    /// assert_eq!(d.bin_of(10.0), Some((1, Placement::Inside)));
    /// assert_eq!(d.bin_of(-3.0), Some((0, Placement::Below)));
    /// assert_eq!(d.bin_of(f64::NAN), None);
    /// assert_eq!(d.bin_of(f64::INFINITY), None);
    /// # Ok::<(), infotwin::discretize::DiscretizeError>(())
    /// ```
    #[inline]
    pub fn bin_of(&self, x: f64) -> Option<(u32, Placement)> {
        // n ≥ 1: `new` requires two edges and `edges` is never shrunk
        let n = self.edges.len() - 1;
        if !x.is_finite() {
            None
        } else if x < self.edges[0] {
            Some((0, Placement::Below))
        } else if x > self.edges[n] {
            Some((n as u32 - 1, Placement::Above))
        } else {
            // e_0 ≤ x, so at least one edge is ≤ x (k ≥ 1); e_n maps to the last bin
            let k = self.edges.partition_point(|&e| e <= x);
            Some((k.saturating_sub(1).min(n - 1) as u32, Placement::Inside))
        }
    }
}

scalar_discretizer!(NonUniform, |this| (this.edges.len() - 1) as u32);

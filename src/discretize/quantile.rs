use alloc::vec::Vec;

use super::{DiscretizeError, NonUniform, MAX_QUANTILE_BINS};
use crate::traits::BinCounters;

impl NonUniform {
    /// Edges at the `i/bins` quantiles of the finite values of a baseline `sample`
    /// (`i = 0 … bins`, linear interpolation between order statistics: the crate's one
    /// convention, [`stats`](crate::stats), at position `(n − 1)·i/bins`), so that each bin holds
    /// about the same share of the baseline.
    ///
    /// Non-finite values of the sample are skipped and counted in
    /// [`BinCounters::rejected_non_finite`]. When ties make quantiles coincide, the repeated
    /// edges are merged, so the result may have fewer than `bins` bins
    /// ([`alphabet_size`](crate::traits::Discretizer::alphabet_size) tells).
    ///
    /// # Errors
    /// [`DiscretizeError::ZeroBins`], [`DiscretizeError::TooManyBins`] above
    /// [`MAX_QUANTILE_BINS`] (the edges are allocated: 8 bytes per bin),
    /// [`DiscretizeError::EmptySample`] when no value is finite,
    /// [`DiscretizeError::DegenerateSample`] when all finite values are equal.
    ///
    /// # Example
    /// ```
    /// use infotwin::discretize::NonUniform;
    /// use infotwin::traits::Discretizer;
    /// let sample: Vec<f64> = (0..100).map(|i| i as f64).collect();
    /// let q = NonUniform::from_quantiles(&sample, 4)?;
    /// assert_eq!(q.edges(), &[0.0, 24.75, 49.5, 74.25, 99.0]);
    /// assert_eq!(q.alphabet_size(), 4);
    /// # Ok::<(), infotwin::discretize::DiscretizeError>(())
    /// ```
    pub fn from_quantiles(sample: &[f64], bins: u32) -> Result<Self, DiscretizeError> {
        if bins == 0 {
            return Err(DiscretizeError::ZeroBins);
        }
        if bins > MAX_QUANTILE_BINS {
            return Err(DiscretizeError::TooManyBins {
                bins,
                max: MAX_QUANTILE_BINS,
            });
        }
        let mut v: Vec<f64> = sample.iter().copied().filter(|x| x.is_finite()).collect();
        let rejected = (sample.len() - v.len()) as u64;
        if v.is_empty() {
            return Err(DiscretizeError::EmptySample);
        }
        v.sort_unstable_by(f64::total_cmp);
        let (lo, hi) = (v[0], v[v.len() - 1]);
        if lo == hi {
            return Err(DiscretizeError::DegenerateSample { value: lo });
        }
        let last = (v.len() - 1) as f64;
        let mut edges: Vec<f64> = Vec::with_capacity(bins as usize + 1);
        for i in 0..=bins {
            let pos = last * i as f64 / bins as f64;
            let q = crate::stats::interpolate_sorted(&v, pos);
            // merge ties; the final edge is exactly the maximum
            if edges.last().is_none_or(|&e| q > e) {
                edges.push(q);
            }
        }
        let top = edges.len() - 1;
        edges[top] = hi;
        let mut d = NonUniform::new(&edges)?;
        d.counters = BinCounters {
            rejected_non_finite: rejected,
            ..BinCounters::default()
        };
        Ok(d)
    }
}

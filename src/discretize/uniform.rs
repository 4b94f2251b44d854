use super::DiscretizeError;
use crate::math::floor;
use crate::traits::{BinCounters, Placement};

/// `bins` equal-width bins over `[lo, hi]`.
///
/// Bin `i` holds `lo + i·w ≤ x < lo + (i+1)·w` with `w = (hi − lo)/bins`; `hi` itself falls in
/// the last bin. Values below `lo` go to bin 0 and values above `hi` to the last bin, and both
/// are counted as clipped.
#[derive(Clone, Debug, PartialEq)]
pub struct Uniform {
    lo: f64,
    hi: f64,
    bins: u32,
    /// A power of two applied to values before binning (1 unless `hi − lo` is so small that
    /// `bins / (hi − lo)` overflows, as with subnormal ranges).
    prescale: f64,
    /// `lo · prescale`.
    lo_scaled: f64,
    /// `bins / ((hi − lo) · prescale)`.
    scale: f64,
    counters: BinCounters,
}

/// `2^600`: lifts a subnormal-width range into the normal range, exactly.
const TINY_RANGE_PRESCALE: f64 = 4.149_515_568_880_993e180;

impl Uniform {
    /// `bins` equal bins over `[lo, hi]`.
    ///
    /// # Errors
    /// [`DiscretizeError::ZeroBins`], or [`DiscretizeError::InvalidRange`] unless
    /// `lo < hi` are both finite and `(hi − lo)` is finite.
    pub fn new(lo: f64, hi: f64, bins: u32) -> Result<Self, DiscretizeError> {
        if bins == 0 {
            return Err(DiscretizeError::ZeroBins);
        }
        let width = hi - lo;
        if !(lo.is_finite() && hi.is_finite() && width.is_finite() && lo < hi) {
            return Err(DiscretizeError::InvalidRange { lo, hi });
        }
        // a width below about `bins · 2^-1024` would make the scale infinite; binning the
        // values times 2^600 (exact for such small numbers) keeps every bin reachable
        let prescale = if (bins as f64 / width).is_finite() {
            1.0
        } else {
            TINY_RANGE_PRESCALE
        };
        Ok(Uniform {
            lo,
            hi,
            bins,
            prescale,
            lo_scaled: lo * prescale,
            scale: bins as f64 / (hi * prescale - lo * prescale),
            counters: BinCounters::default(),
        })
    }

    /// Fits the range to the finite values of `sample` (its minimum and maximum).
    ///
    /// # Errors
    /// [`DiscretizeError::ZeroBins`], [`DiscretizeError::EmptySample`] when no value is finite,
    /// [`DiscretizeError::DegenerateSample`] when all finite values are equal.
    pub fn fit(sample: &[f64], bins: u32) -> Result<Self, DiscretizeError> {
        if bins == 0 {
            return Err(DiscretizeError::ZeroBins);
        }
        let mut range: Option<(f64, f64)> = None;
        for &v in sample.iter().filter(|v| v.is_finite()) {
            range = Some(match range {
                None => (v, v),
                Some((lo, hi)) => (lo.min(v), hi.max(v)),
            });
        }
        let (lo, hi) = range.ok_or(DiscretizeError::EmptySample)?;
        if lo == hi {
            return Err(DiscretizeError::DegenerateSample { value: lo });
        }
        Self::new(lo, hi, bins)
    }

    /// Lower end of the range.
    pub fn lo(&self) -> f64 {
        self.lo
    }

    /// Upper end of the range.
    pub fn hi(&self) -> f64 {
        self.hi
    }

    /// Symbol of a finite value, and where it fell; `None` for NaN and ±∞, which never get a
    /// bin (a value outside `[lo, hi]` is clipped into an edge bin only when it is finite).
    ///
    /// ```
    /// use infotwin::discretize::Uniform;
    /// use infotwin::traits::Placement;
    /// let u = Uniform::new(0.0, 1.0, 4)?;
    /// assert_eq!(u.bin_of(0.3), Some((1, Placement::Inside)));
    /// assert_eq!(u.bin_of(7.0), Some((3, Placement::Above)));
    /// assert_eq!(u.bin_of(f64::NAN), None);
    /// assert_eq!(u.bin_of(f64::NEG_INFINITY), None);
    /// # Ok::<(), infotwin::discretize::DiscretizeError>(())
    /// ```
    #[inline]
    pub fn bin_of(&self, x: f64) -> Option<(u32, Placement)> {
        if !x.is_finite() {
            None
        } else if x < self.lo {
            Some((0, Placement::Below))
        } else if x > self.hi {
            Some((self.bins - 1, Placement::Above))
        } else {
            let i = floor((x * self.prescale - self.lo_scaled) * self.scale);
            // i ≥ 0 here; the cast saturates and the min keeps `hi` in the last bin
            Some(((i as u32).min(self.bins - 1), Placement::Inside))
        }
    }
}

scalar_discretizer!(Uniform, |this| this.bins);

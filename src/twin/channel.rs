use alloc::boxed::Box;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::baseline::ChannelLayout;
use crate::discretize::{Composite, DiscretizeError, NonUniform};
use crate::metrics::{
    EntanglementMetrics, EntropyEstimator, MetricsError, Saturation, WindowedEntropies,
};
use crate::traits::Discretizer;

/// Most features one side (`S` or `A`) of a channel may gather.
pub const MAX_FEATURES: usize = 16;

/// Longest lag a channel accepts, in cycles (the same bound as the longest window).
pub const MAX_LAG: usize = crate::metrics::MAX_WINDOW;

/// What a channel watches.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChannelSpec {
    /// Name used in reports (`"x"`, `"z"`, `"yaw"`, …).
    pub name: String,
    /// Indices into the controller's optimizer inputs forming `S`, in the order the `S`
    /// discretizer expects them.
    pub s_features: Vec<usize>,
    /// Indices into the action forming `A`.
    pub a_features: Vec<usize>,
    /// Cycles between a state and its next state: `S' = S(t + lag)`, `1 ≤ lag ≤ MAX_LAG`.
    pub lag: usize,
    /// Sliding window, in triples.
    pub window: usize,
    /// Entropy estimator used for the reported metrics.
    pub estimator: EntropyEstimator,
}

/// Errors of channel construction and use.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ChannelError {
    /// `lag` is 0.
    #[error("channel '{0}': lag = 0 is invalid: it must be in 1..={MAX_LAG}")]
    ZeroLag(String),
    /// `lag` exceeds [`MAX_LAG`].
    #[error("channel '{channel}': lag = {lag} is invalid: it must be in 1..={MAX_LAG}")]
    LagTooLong {
        /// Channel name.
        channel: String,
        /// The rejected lag.
        lag: usize,
    },
    /// A side has no feature, or more than [`MAX_FEATURES`].
    #[error("channel '{channel}': {side} needs 1..={MAX_FEATURES} features, got {got}")]
    FeatureCount {
        /// Channel name.
        channel: String,
        /// `"S"` or `"A"`.
        side: &'static str,
        /// Number of features given.
        got: usize,
    },
    /// The discretizer's dimension differs from the number of features.
    #[error("channel '{channel}': {side} discretizer takes {dim} values but {features} features are selected")]
    DiscretizerDimension {
        /// Channel name.
        channel: String,
        /// `"S"` or `"A"`.
        side: &'static str,
        /// The discretizer's dimension.
        dim: usize,
        /// Number of selected features.
        features: usize,
    },
    /// A feature index is beyond the vector handed to [`TwinChannel::observe`]; the cycle was
    /// rejected and counted.
    #[error(
        "channel '{channel}': feature index {index} is out of range for {side} of length {len}"
    )]
    FeatureIndex {
        /// Channel name.
        channel: String,
        /// `"S"` or `"A"`.
        side: &'static str,
        /// The offending index.
        index: usize,
        /// Length of the vector given.
        len: usize,
    },
    /// The channel's bin edges are invalid.
    #[error("channel '{channel}': {source}")]
    Discretizer {
        /// Channel name.
        channel: String,
        /// Cause.
        source: DiscretizeError,
    },
    /// The estimator could not be built.
    #[error("channel '{channel}': {source}")]
    Metrics {
        /// Channel name.
        channel: String,
        /// Cause.
        source: MetricsError,
    },
}

/// One stream of `(S, A, S')` triples and its sliding-window entanglement.
///
/// Per cycle, [`observe`](Self::observe) gathers the selected features (no allocation), bins
/// them, and pushes the triple `(s_{t−lag}, a_{t−lag}, s_t)`. A cycle whose features contain
/// NaN or ±∞ is rejected and counted; the triples that would involve it are skipped, and
/// nothing already in the window is lost.
///
/// ```
/// use infotwin::discretize::Uniform;
/// use infotwin::metrics::EntropyEstimator;
/// use infotwin::twin::{ChannelSpec, TwinChannel};
///
/// let spec = ChannelSpec {
///     name: "x".into(),
///     s_features: vec![0],
///     a_features: vec![0],
///     lag: 1,
///     window: 128,
///     estimator: EntropyEstimator::PlugIn,
/// };
/// let mut ch = TwinChannel::new(
///     spec,
///     Box::new(Uniform::new(-1.0, 1.0, 4)?),
///     Box::new(Uniform::new(-1.0, 1.0, 4)?),
/// )?;
/// for t in 0..300 {
///     let e = ((t as f64) * 0.3).sin();
///     ch.observe(&[e], &[-e])?;
/// }
/// assert_eq!(ch.metrics().n, 128);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct TwinChannel {
    spec: ChannelSpec,
    s_disc: Box<dyn Discretizer + Send + Sync>,
    a_disc: Box<dyn Discretizer + Send + Sync>,
    /// `(s, a)` of the last `lag` cycles (None for a rejected cycle); `pos` is the oldest.
    history: Vec<Option<(u32, u32)>>,
    pos: usize,
    seen: u64,
    est: WindowedEntropies,
    rejected: u64,
    last: Option<(u32, u32, u32)>,
    /// Bin edges per feature, when the channel was built from edges.
    edges: Option<FeatureEdges>,
}

/// Bin edges of each `S` feature and of each `A` feature.
type FeatureEdges = (Vec<Vec<f64>>, Vec<Vec<f64>>);

impl core::fmt::Debug for TwinChannel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TwinChannel")
            .field("spec", &self.spec)
            .field("window_len", &self.est.len())
            .field("rejected", &self.rejected)
            .finish()
    }
}

impl TwinChannel {
    /// A channel with its discretizers (`s_disc` for the `S` features, also used for `S'`).
    ///
    /// # Errors
    /// [`ChannelError`] when the spec and the discretizers disagree.
    pub fn new(
        spec: ChannelSpec,
        s_disc: Box<dyn Discretizer + Send + Sync>,
        a_disc: Box<dyn Discretizer + Send + Sync>,
    ) -> Result<Self, ChannelError> {
        let name = || spec.name.clone();
        if spec.lag == 0 {
            return Err(ChannelError::ZeroLag(name()));
        }
        if spec.lag > MAX_LAG {
            return Err(ChannelError::LagTooLong {
                channel: name(),
                lag: spec.lag,
            });
        }
        for (side, n, dim) in [
            ("S", spec.s_features.len(), s_disc.dim()),
            ("A", spec.a_features.len(), a_disc.dim()),
        ] {
            if n == 0 || n > MAX_FEATURES {
                return Err(ChannelError::FeatureCount {
                    channel: name(),
                    side,
                    got: n,
                });
            }
            if dim != n {
                return Err(ChannelError::DiscretizerDimension {
                    channel: name(),
                    side,
                    dim,
                    features: n,
                });
            }
        }
        let ns = s_disc.alphabet_size();
        let est = WindowedEntropies::new(ns, a_disc.alphabet_size(), ns, spec.window).map_err(
            |source| ChannelError::Metrics {
                channel: name(),
                source,
            },
        )?;
        Ok(TwinChannel {
            history: vec![None; spec.lag],
            pos: 0,
            seen: 0,
            spec,
            s_disc,
            a_disc,
            est,
            rejected: 0,
            last: None,
            edges: None,
        })
    }

    /// A channel whose `S` and `A` features are each binned between explicit edges (one
    /// [`NonUniform`] per feature, packed by a [`Composite`]). The edges are kept, so that a
    /// [`Baseline`](super::Baseline) can store them and rebuild the channel later.
    ///
    /// # Errors
    /// [`ChannelError::Discretizer`] for bad edges, else as [`new`](Self::new).
    pub fn from_edges(
        spec: ChannelSpec,
        s_edges: Vec<Vec<f64>>,
        a_edges: Vec<Vec<f64>>,
    ) -> Result<Self, ChannelError> {
        type Part = Box<dyn Discretizer + Send + Sync>;
        let build = |edges: &[Vec<f64>]| -> Result<Part, ChannelError> {
            let err = |source| ChannelError::Discretizer {
                channel: spec.name.clone(),
                source,
            };
            let mut parts: Vec<Part> = Vec::with_capacity(edges.len());
            for e in edges {
                parts.push(Box::new(NonUniform::new(e).map_err(err)?));
            }
            // one feature needs no packing: skip the composite's indirection
            if parts.len() == 1 {
                return Ok(parts.remove(0));
            }
            Ok(Box::new(Composite::new(parts).map_err(err)?))
        };
        let s = build(&s_edges)?;
        let a = build(&a_edges)?;
        let mut ch = Self::new(spec, s, a)?;
        ch.edges = Some((s_edges, a_edges));
        Ok(ch)
    }

    /// What a baseline records about this channel.
    pub fn layout(&self) -> ChannelLayout {
        let (n_s, n_a) = self.alphabets();
        let (s_edges, a_edges) = self.edges.clone().unwrap_or_default();
        ChannelLayout {
            name: self.spec.name.clone(),
            lag: self.spec.lag,
            window: self.spec.window,
            n_s,
            n_a,
            s_edges,
            a_edges,
        }
    }

    fn gather(
        &self,
        side: &'static str,
        idx: &[usize],
        from: &[f64],
        buf: &mut [f64; MAX_FEATURES],
    ) -> Result<(), ChannelError> {
        for (slot, &i) in buf.iter_mut().zip(idx) {
            *slot = *from.get(i).ok_or_else(|| ChannelError::FeatureIndex {
                channel: self.spec.name.clone(),
                side,
                index: i,
                len: from.len(),
            })?;
        }
        Ok(())
    }

    /// Feeds one cycle: the controller's optimizer inputs and its action.
    ///
    /// Returns whether a triple was pushed (false while the first `lag` cycles fill the
    /// history, and around rejected cycles).
    ///
    /// # Errors
    /// [`ChannelError::FeatureIndex`] when a selected feature is beyond the given vectors (the
    /// cycle is counted as rejected). Non-finite features are not errors: the cycle is counted
    /// in [`rejected`](Self::rejected) and skipped.
    pub fn observe(
        &mut self,
        optimizer_inputs: &[f64],
        action: &[f64],
    ) -> Result<bool, ChannelError> {
        let mut sbuf = [0.0; MAX_FEATURES];
        let mut abuf = [0.0; MAX_FEATURES];
        let gathered = self
            .gather("S", &self.spec.s_features, optimizer_inputs, &mut sbuf)
            .and_then(|()| self.gather("A", &self.spec.a_features, action, &mut abuf));
        if let Err(e) = gathered {
            self.rejected += 1;
            self.record(None);
            return Err(e);
        }
        let ns = self.spec.s_features.len();
        let na = self.spec.a_features.len();
        // dimensions were checked at construction: the only failure left is a non-finite value
        let binned = match (
            self.s_disc.discretize(&sbuf[..ns]),
            self.a_disc.discretize(&abuf[..na]),
        ) {
            (Ok(s), Ok(a)) => Some((s, a)),
            _ => None,
        };
        if binned.is_none() {
            self.rejected += 1;
        }
        Ok(self.record(binned))
    }

    /// Stores this cycle's `(s, a)` and pushes the triple completed by its `s`.
    fn record(&mut self, now: Option<(u32, u32)>) -> bool {
        let oldest = self.history[self.pos];
        let full = self.seen >= self.spec.lag as u64;
        let mut pushed = false;
        self.last = None;
        if let (true, Some((s0, a0)), Some((s, _))) = (full, oldest, now) {
            // symbols come from the channel's own discretizers: always in range
            pushed = self.est.push(s0, a0, s).is_ok();
            if pushed {
                self.last = Some((s0, a0, s));
            }
        }
        self.history[self.pos] = now;
        self.pos = (self.pos + 1) % self.spec.lag;
        self.seen += 1;
        pushed
    }

    /// The triple `(s, a, s')` pushed by the last [`observe`](Self::observe), if any.
    pub fn last_triple(&self) -> Option<(u32, u32, u32)> {
        self.last
    }

    /// Alphabet sizes `(|S|, |A|)` of the channel's discretizers (`S'` shares `S`'s).
    pub fn alphabets(&self) -> (u32, u32) {
        (self.s_disc.alphabet_size(), self.a_disc.alphabet_size())
    }

    /// Metrics of the current window, with the channel's estimator.
    #[inline]
    pub fn metrics(&self) -> EntanglementMetrics {
        self.est.metrics(self.spec.estimator)
    }

    /// Saturation of the current window.
    pub fn saturation(&self) -> Saturation {
        self.est.saturation()
    }

    /// The channel's specification.
    pub fn spec(&self) -> &ChannelSpec {
        &self.spec
    }

    /// Channel name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// Cycles rejected (non-finite or missing features).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The streaming estimator (read-only).
    pub fn estimator(&self) -> &WindowedEntropies {
        &self.est
    }

    /// Forgets the window and the lag history (discretizers and counters are kept).
    pub fn reset(&mut self) {
        self.est.clear();
        self.history.fill(None);
        self.pos = 0;
        self.seen = 0;
        self.last = None;
    }

    /// Memory of the channel's estimator and history, in bytes (discretizers not included).
    pub fn footprint_bytes(&self) -> usize {
        core::mem::size_of::<Self>()
            + self.est.footprint_bytes()
            + self.history.capacity() * core::mem::size_of::<Option<(u32, u32)>>()
    }
}

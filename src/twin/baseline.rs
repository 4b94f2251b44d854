//! The nominal reference: metric statistics, thresholds and the frozen distribution
//! `p_base(s, a, s')`, learned from one run's nominal period or pooled over a fleet of runs.

use alloc::collections::BTreeMap;
use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::deviation::{Metric, Test};
use crate::math::{log2, sqrt};
use crate::metrics::EntanglementMetrics;

/// Format version written into every saved baseline; loading another version is an error.
pub const BASELINE_VERSION: u32 = 1;

/// Number of monitored metrics ([`Metric::ALL`]).
pub const N_METRICS: usize = Metric::ALL.len();
/// Number of tests ([`Test::ALL`]).
pub const N_TESTS: usize = Test::ALL.len();

/// Errors of baseline learning, loading and use.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BaselineError {
    /// A channel saw no triple or no full window during learning.
    #[error("channel '{0}': no nominal data to learn from (need at least two full windows)")]
    NotEnoughData(String),
    /// The saved baseline has another format version.
    #[error("baseline format version {found}, this build reads version {expected}")]
    Version {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The baseline's channels do not match the twin's.
    #[error("baseline channel layout mismatch: {0}")]
    Layout(String),
    /// A channel index outside the learner's channels.
    #[error("channel index {index} out of range ({channels} channels)")]
    ChannelIndex {
        /// The index.
        index: usize,
        /// Number of channels.
        channels: usize,
    },
    /// A threshold scale factor that is not finite and positive.
    #[error("threshold factor = {0} is invalid: it must be finite and > 0")]
    Factor(f64),
    /// The smoothing constant is not positive and finite.
    #[error("smoothing alpha = {0} is invalid: it must be finite and > 0")]
    Smoothing(f64),
    /// A channel layout field, or a symbol of an observed triple, is outside its allowed range.
    #[error("channel '{channel}': {field} = {value} is invalid: it must be {allowed}")]
    InvalidLayout {
        /// Channel name.
        channel: String,
        /// The field (`"window"`, `"n_s"`, `"n_a"`, `"n_s * n_a * n_s"`) or triple symbol
        /// (`"s"`, `"a"`, `"s_next"`).
        field: &'static str,
        /// The rejected value.
        value: u128,
        /// The allowed range.
        allowed: String,
    },
}

impl ChannelLayout {
    /// Checks what a learner needs: a window of at least 1, non-empty alphabets, and a joint
    /// alphabet `n_s · n_a · n_s` that packs into a `u64` key.
    ///
    /// # Errors
    /// [`BaselineError::InvalidLayout`] naming the field.
    pub fn validate(&self) -> Result<(), BaselineError> {
        let bad = |field: &'static str, value: u128, allowed: &str| {
            Err(BaselineError::InvalidLayout {
                channel: self.name.clone(),
                field,
                value,
                allowed: allowed.into(),
            })
        };
        if self.window == 0 {
            return bad("window", 0, ">= 1");
        }
        if self.n_s == 0 {
            return bad("n_s", 0, ">= 1");
        }
        if self.n_a == 0 {
            return bad("n_a", 0, ">= 1");
        }
        let cells = self.n_s as u128 * self.n_a as u128 * self.n_s as u128;
        if cells > u64::MAX as u128 {
            return bad("n_s * n_a * n_s", cells, "<= 2^64 - 1");
        }
        Ok(())
    }

    /// Checks that a triple lies in this layout's alphabets.
    fn check_triple(&self, s: u32, a: u32, s_next: u32) -> Result<(), BaselineError> {
        for (field, v, n) in [
            ("s", s, self.n_s),
            ("a", a, self.n_a),
            ("s_next", s_next, self.n_s),
        ] {
            if v >= n {
                return Err(BaselineError::InvalidLayout {
                    channel: self.name.clone(),
                    field,
                    value: v as u128,
                    allowed: format!("< {n} (the alphabet size)"),
                });
            }
        }
        Ok(())
    }
}

/// Mean and spread of one metric under nominal operation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MetricStats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (at least a small floor, so that `z` stays finite).
    pub std: f64,
    /// Number of (roughly independent) samples the figures come from.
    pub samples: u64,
}

impl MetricStats {
    /// Smallest spread used, bits: below this a metric is treated as constant.
    pub const STD_FLOOR: f64 = 1e-6;

    fn from_moments(n: u64, sum: f64, sum_sq: f64) -> Self {
        if n == 0 {
            return MetricStats {
                mean: 0.0,
                std: Self::STD_FLOOR,
                samples: 0,
            };
        }
        let mean = sum / n as f64;
        let var = if n > 1 {
            ((sum_sq - n as f64 * mean * mean) / (n - 1) as f64).max(0.0)
        } else {
            0.0
        };
        MetricStats {
            mean,
            std: sqrt(var).max(Self::STD_FLOOR),
            samples: n,
        }
    }

    /// `(value − mean) / std`.
    #[inline]
    pub fn z(&self, value: f64) -> f64 {
        (value - self.mean) / self.std
    }
}

/// The frozen baseline distribution `p_base(s, a, s')` with add-α smoothing.
///
/// `p(s'|s,a) = (c(s,a,s') + α) / (c(s,a) + α·|S'|)` and
/// `p(s') = (c(s') + α) / (N + α·|S'|)`: a cell never seen in the baseline gets probability
/// `α / (c(s,a) + α|S'|)`, so its cross-entropy is large but finite.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FrozenDistribution {
    n_s: u32,
    n_a: u32,
    n_s_next: u32,
    alpha: f64,
    total: u64,
    /// `(packed (s, a, s'), count)`, sorted by key.
    triples: Vec<(u64, u32)>,
    /// `(packed (s, a), count)`, sorted by key.
    pairs: Vec<(u64, u32)>,
    /// `c(s')`, dense.
    s_next: Vec<u32>,
}

fn lookup(table: &[(u64, u32)], key: u64) -> u32 {
    table
        .binary_search_by_key(&key, |&(k, _)| k)
        .map_or(0, |i| table[i].1)
}

impl FrozenDistribution {
    fn from_counts(
        n_s: u32,
        n_a: u32,
        n_s_next: u32,
        alpha: f64,
        counts: &BTreeMap<u64, u32>,
    ) -> Self {
        let mut pairs: BTreeMap<u64, u32> = BTreeMap::new();
        let mut s_next = vec![0u32; n_s_next as usize];
        let mut total = 0u64;
        for (&k, &c) in counts {
            *pairs.entry(k / n_s_next as u64).or_insert(0) += c;
            s_next[(k % n_s_next as u64) as usize] += c;
            total += c as u64;
        }
        FrozenDistribution {
            n_s,
            n_a,
            n_s_next,
            alpha,
            total,
            triples: counts.iter().map(|(&k, &c)| (k, c)).collect(),
            pairs: pairs.into_iter().collect(),
            s_next,
        }
    }

    /// The packed key of a triple; `None` when it does not fit a `u64` (only possible for a
    /// hand-made or deserialised distribution, whose alphabets a learner would have refused:
    /// such a triple cannot be in the table).
    fn key(&self, s: u32, a: u32, s_next: u32) -> Option<u64> {
        // s·n_a + a < 2^64 always; the product with n_s_next may not fit
        (s as u64 * self.n_a as u64 + a as u64)
            .checked_mul(self.n_s_next as u64)?
            .checked_add(s_next as u64)
    }

    /// Alphabet sizes `(|S|, |A|, |S'|)`.
    pub fn alphabets(&self) -> (u32, u32, u32) {
        (self.n_s, self.n_a, self.n_s_next)
    }

    /// Number of baseline triples.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// `p_base(s'|s,a)`, smoothed. Out-of-range symbols get the unseen-cell probability.
    pub fn conditional(&self, s: u32, a: u32, s_next: u32) -> f64 {
        let (c, c_sa) = if s < self.n_s && a < self.n_a && s_next < self.n_s_next {
            (
                self.key(s, a, s_next)
                    .map_or(0, |k| lookup(&self.triples, k)),
                lookup(&self.pairs, s as u64 * self.n_a as u64 + a as u64),
            )
        } else {
            (0, 0)
        };
        (c as f64 + self.alpha) / (c_sa as f64 + self.alpha * self.n_s_next as f64)
    }

    /// `p_base(s')`, smoothed.
    pub fn marginal_next(&self, s_next: u32) -> f64 {
        let c = self.s_next.get(s_next as usize).copied().unwrap_or(0);
        (c as f64 + self.alpha) / (self.total as f64 + self.alpha * self.n_s_next as f64)
    }

    /// Conditional cross-entropy of one triple, `−log2 p_base(s'|s,a)`, bits.
    pub fn cross_entropy(&self, s: u32, a: u32, s_next: u32) -> f64 {
        -log2(self.conditional(s, a, s_next))
    }

    /// Both per-sample scores of one triple, `(cross-entropy, local entanglement)`, bits, with
    /// one lookup of `p_base(s'|s,a)`.
    pub fn scores(&self, s: u32, a: u32, s_next: u32) -> (f64, f64) {
        let lc = log2(self.conditional(s, a, s_next));
        (-lc, lc - log2(self.marginal_next(s_next)))
    }

    /// Local entanglement of one triple, `log2 p_base(s'|s,a) / p_base(s')`, bits.
    pub fn local_entanglement(&self, s: u32, a: u32, s_next: u32) -> f64 {
        log2(self.conditional(s, a, s_next)) - log2(self.marginal_next(s_next))
    }
}

/// Everything the twin knows about one channel's nominal behaviour.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChannelBaseline {
    /// Channel name (checked against the twin's channel on load).
    pub name: String,
    /// The channel's lag (checked on load).
    pub lag: usize,
    /// The channel's window (checked on load).
    pub window: usize,
    /// Bin edges of each `S` feature (for channels built from edges; empty otherwise).
    pub s_edges: Vec<Vec<f64>>,
    /// Bin edges of each `A` feature.
    pub a_edges: Vec<Vec<f64>>,
    /// Statistics per metric, in [`Metric::ALL`] order.
    pub stats: [MetricStats; N_METRICS],
    /// Detection thresholds per metric and test ([`Metric::ALL`] × [`Test::ALL`]); `None`
    /// disables a test (not calibrated, or not applicable).
    pub thresholds: [[Option<f64>; N_TESTS]; N_METRICS],
    /// The frozen distribution.
    pub distribution: FrozenDistribution,
}

impl ChannelBaseline {
    /// Statistics of one metric.
    pub fn stats(&self, metric: Metric) -> &MetricStats {
        &self.stats[metric.index()]
    }

    /// Threshold of one metric and test (NaN when disabled).
    pub fn threshold(&self, metric: Metric, test: Test) -> f64 {
        self.thresholds[metric.index()][test.index()].unwrap_or(f64::NAN)
    }

    /// The baseline metrics as an [`EntanglementMetrics`] (means; entropies other than `H(S)`
    /// are not tracked and are 0).
    pub fn mean_metrics(&self) -> EntanglementMetrics {
        EntanglementMetrics {
            n: self.window as u64,
            entropies: crate::metrics::Entropies {
                h_s: self.stats(Metric::EntropyS).mean,
                ..Default::default()
            },
            psi: self.stats(Metric::Psi).mean,
            asymmetry: self.stats(Metric::Asymmetry).mean,
            memory: self.stats(Metric::Memory).mean,
            bipredictability: self.stats(Metric::Bipredictability).mean,
        }
    }
}

/// A twin's baseline: one [`ChannelBaseline`] per channel, with a format version.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Baseline {
    /// Format version ([`BASELINE_VERSION`]).
    pub version: u32,
    /// Number of runs pooled.
    pub runs: u32,
    /// Control period the baseline was learned at, s.
    pub dt_s: f64,
    /// Per channel.
    pub channels: Vec<ChannelBaseline>,
}

impl Baseline {
    /// Checks the format version (use after deserialising).
    ///
    /// # Errors
    /// [`BaselineError::Version`].
    pub fn check_version(&self) -> Result<(), BaselineError> {
        if self.version != BASELINE_VERSION {
            return Err(BaselineError::Version {
                found: self.version,
                expected: BASELINE_VERSION,
            });
        }
        Ok(())
    }

    /// Multiplies every detection threshold by `factor` (a margin learned on nominal runs
    /// held out of the threshold fit, for instance). Disabled tests stay disabled.
    ///
    /// # Errors
    /// [`BaselineError::Factor`] unless `factor` is finite and positive; the thresholds are
    /// then unchanged.
    pub fn scale_thresholds(&mut self, factor: f64) -> Result<(), BaselineError> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(BaselineError::Factor(factor));
        }
        for t in self
            .channels
            .iter_mut()
            .flat_map(|c| c.thresholds.iter_mut().flatten())
            .flatten()
        {
            *t *= factor;
        }
        Ok(())
    }

    /// Copies the detection thresholds of `other` (same channels, by name and order) into
    /// this baseline, leaving its statistics and distribution as they are: thresholds
    /// calibrated once on a fleet of runs, applied to a baseline learned on one run.
    ///
    /// # Errors
    /// [`BaselineError::Layout`] when the channel counts or names differ; nothing is copied.
    pub fn copy_thresholds_from(&mut self, other: &Baseline) -> Result<(), BaselineError> {
        if self.channels.len() != other.channels.len() {
            return Err(BaselineError::Layout(format!(
                "{} channels, thresholds from {} channels",
                self.channels.len(),
                other.channels.len()
            )));
        }
        if let Some((a, b)) = self
            .channels
            .iter()
            .zip(&other.channels)
            .find(|(a, b)| a.name != b.name)
        {
            return Err(BaselineError::Layout(format!(
                "channel '{}' cannot take the thresholds of channel '{}'",
                a.name, b.name
            )));
        }
        for (a, b) in self.channels.iter_mut().zip(&other.channels) {
            a.thresholds = b.thresholds;
        }
        Ok(())
    }
}

/// What a baseline must know about a channel: identity, alphabets and bin edges.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelLayout {
    /// Channel name.
    pub name: String,
    /// Lag of `S'`, cycles.
    pub lag: usize,
    /// Window, triples.
    pub window: usize,
    /// Alphabet size of `S` (and `S'`).
    pub n_s: u32,
    /// Alphabet size of `A`.
    pub n_a: u32,
    /// Bin edges of each `S` feature (empty when the discretizer is not edge-based).
    pub s_edges: Vec<Vec<f64>>,
    /// Bin edges of each `A` feature.
    pub a_edges: Vec<Vec<f64>>,
}

/// Accumulators of one channel during learning.
#[derive(Clone, Debug, Default)]
struct ChannelLearning {
    counts: BTreeMap<u64, u32>,
    /// This run's triples (for out-of-run cross-entropy statistics).
    run_triples: Vec<u64>,
    /// Every run's triples, one vector per run.
    runs: Vec<Vec<u64>>,
    moments: [(u64, f64, f64); N_METRICS],
    pushed_in_run: u64,
}

/// Learns a [`Baseline`] from nominal data: one run's nominal period, or many runs pooled.
///
/// Feed it, per channel and cycle, the triple the channel pushed and the channel's metrics
/// ([`observe`](Self::observe)); call [`end_run`](Self::end_run) between runs, then
/// [`finish`](Self::finish).
///
/// Metric spreads come from non-overlapping windows (one sample per `window` triples, after the
/// first full window of each run), since overlapping windows are strongly correlated. Statistics
/// of the per-sample cross-entropy and local entanglement are computed *out of run*: each run's
/// triples are scored under the distribution of the other runs, so they are not biased low by
/// scoring data the distribution was fitted on (with a single run, in-sample scores are used and
/// the spread is optimistic).
#[derive(Clone, Debug)]
pub struct BaselineLearner {
    specs: Vec<ChannelLayout>,
    channels: Vec<ChannelLearning>,
    runs: u32,
    dt_s: f64,
}

impl BaselineLearner {
    /// A learner for channels with these layouts, at control period `dt_s`.
    pub fn new(channels: Vec<ChannelLayout>, dt_s: f64) -> Self {
        let n = channels.len();
        BaselineLearner {
            specs: channels,
            channels: vec![ChannelLearning::default(); n],
            runs: 0,
            dt_s,
        }
    }

    /// Records one cycle of channel `channel`: the triple it pushed (if any) and its metrics.
    ///
    /// # Errors
    /// [`BaselineError::ChannelIndex`], or [`BaselineError::InvalidLayout`] when the channel's
    /// layout is unusable or a symbol of `triple` is outside its alphabet (nothing is recorded
    /// then).
    pub fn observe(
        &mut self,
        channel: usize,
        triple: Option<(u32, u32, u32)>,
        metrics: &EntanglementMetrics,
    ) -> Result<(), BaselineError> {
        let channels = self.channels.len();
        let (spec, ch) = match (self.specs.get(channel), self.channels.get_mut(channel)) {
            (Some(s), Some(c)) => (s, c),
            _ => {
                return Err(BaselineError::ChannelIndex {
                    index: channel,
                    channels,
                })
            }
        };
        spec.validate()?;
        let Some((s, a, sn)) = triple else {
            return Ok(());
        };
        spec.check_triple(s, a, sn)?;
        let (n_a, n_sn) = (spec.n_a as u64, spec.n_s as u64);
        let key = (s as u64 * n_a + a as u64) * n_sn + sn as u64;
        *ch.counts.entry(key).or_insert(0) += 1;
        ch.run_triples.push(key);
        ch.pushed_in_run += 1;
        let window = spec.window as u64;
        if metrics.n == window && ch.pushed_in_run % window == 0 {
            let values = windowed_values(metrics);
            for (i, v) in values.iter().enumerate() {
                if let Some(v) = v {
                    if v.is_finite() {
                        let m = &mut ch.moments[i];
                        m.0 += 1;
                        m.1 += v;
                        m.2 += v * v;
                    }
                }
            }
        }
        Ok(())
    }

    /// Marks the end of a run (the next observations start a new one).
    pub fn end_run(&mut self) {
        for ch in &mut self.channels {
            let run = core::mem::take(&mut ch.run_triples);
            if !run.is_empty() {
                ch.runs.push(run);
            }
            ch.pushed_in_run = 0;
        }
        self.runs += 1;
    }

    /// Builds the baseline with add-`alpha` smoothing of the frozen distribution. Thresholds
    /// are left `None` (uncalibrated); see [`Calibrator`](super::Calibrator).
    ///
    /// # Errors
    /// [`BaselineError::NotEnoughData`], [`BaselineError::Smoothing`],
    /// [`BaselineError::InvalidLayout`].
    pub fn finish(mut self, alpha: f64) -> Result<Baseline, BaselineError> {
        if !(alpha.is_finite() && alpha > 0.0) {
            return Err(BaselineError::Smoothing(alpha));
        }
        for spec in &self.specs {
            spec.validate()?;
        }
        if self.channels.iter().any(|c| !c.run_triples.is_empty()) {
            self.end_run();
        }
        let mut out = Vec::with_capacity(self.channels.len());
        for (spec, ch) in self.specs.iter().zip(&self.channels) {
            if ch.counts.is_empty() || ch.moments[Metric::Psi.index()].0 < 2 {
                return Err(BaselineError::NotEnoughData(spec.name.clone()));
            }
            let dist =
                FrozenDistribution::from_counts(spec.n_s, spec.n_a, spec.n_s, alpha, &ch.counts);
            let mut stats = [MetricStats::from_moments(0, 0.0, 0.0); N_METRICS];
            for m in Metric::ALL {
                if !m.is_per_sample()
                    && !matches!(m, Metric::CrossEntropyMean | Metric::LocalEntanglementMean)
                {
                    let (n, s, q) = ch.moments[m.index()];
                    stats[m.index()] = MetricStats::from_moments(n, s, q);
                }
            }
            let (ce, le, ce_mean, le_mean) =
                out_of_run_scores(ch, spec.n_s, spec.n_a, alpha, spec.window, &dist);
            stats[Metric::CrossEntropy.index()] = ce;
            stats[Metric::LocalEntanglement.index()] = le;
            stats[Metric::CrossEntropyMean.index()] = ce_mean;
            stats[Metric::LocalEntanglementMean.index()] = le_mean;
            out.push(ChannelBaseline {
                name: spec.name.clone(),
                lag: spec.lag,
                window: spec.window,
                s_edges: spec.s_edges.clone(),
                a_edges: spec.a_edges.clone(),
                stats,
                thresholds: [[None; N_TESTS]; N_METRICS],
                distribution: dist,
            });
        }
        Ok(Baseline {
            version: BASELINE_VERSION,
            runs: self.runs,
            dt_s: self.dt_s,
            channels: out,
        })
    }
}

/// The windowed metric values in [`Metric::ALL`] order (`None` for per-sample measures and the
/// window means, which the detector computes itself).
pub(crate) fn windowed_values(m: &EntanglementMetrics) -> [Option<f64>; N_METRICS] {
    let mut v = [None; N_METRICS];
    v[Metric::Psi.index()] = Some(m.psi);
    v[Metric::Asymmetry.index()] = Some(m.asymmetry);
    v[Metric::Memory.index()] = Some(m.memory);
    v[Metric::Bipredictability.index()] = Some(m.bipredictability);
    v[Metric::EntropyS.index()] = Some(m.h_s);
    v
}

/// Statistics of the per-sample scores and of their non-overlapping window means, each run
/// scored under the counts of the other runs (in sample when there is one run).
fn out_of_run_scores(
    ch: &ChannelLearning,
    n_s: u32,
    n_a: u32,
    alpha: f64,
    window: usize,
    all: &FrozenDistribution,
) -> (MetricStats, MetricStats, MetricStats, MetricStats) {
    let mut acc = [(0u64, 0.0f64, 0.0f64); 4];
    let mut add = |i: usize, v: f64| {
        if v.is_finite() {
            acc[i].0 += 1;
            acc[i].1 += v;
            acc[i].2 += v * v;
        }
    };
    let n_sn = n_s as u64;
    let decode = |k: u64| {
        let sn = (k % n_sn) as u32;
        let sa = k / n_sn;
        ((sa / n_a as u64) as u32, (sa % n_a as u64) as u32, sn)
    };
    for run in &ch.runs {
        let dist = if ch.runs.len() > 1 {
            let mut counts = ch.counts.clone();
            for k in run {
                if let Some(c) = counts.get_mut(k) {
                    *c -= 1;
                    if *c == 0 {
                        counts.remove(k);
                    }
                }
            }
            FrozenDistribution::from_counts(n_s, n_a, n_s, alpha, &counts)
        } else {
            all.clone()
        };
        let (mut ce_sum, mut le_sum, mut in_block) = (0.0, 0.0, 0usize);
        for &k in run {
            let (s, a, sn) = decode(k);
            let ce = dist.cross_entropy(s, a, sn);
            let le = dist.local_entanglement(s, a, sn);
            add(0, ce);
            add(1, le);
            ce_sum += ce;
            le_sum += le;
            in_block += 1;
            if in_block == window {
                add(2, ce_sum / window as f64);
                add(3, le_sum / window as f64);
                ce_sum = 0.0;
                le_sum = 0.0;
                in_block = 0;
            }
        }
    }
    let st = |i: usize| MetricStats::from_moments(acc[i].0, acc[i].1, acc[i].2);
    (st(0), st(1), st(2), st(3))
}

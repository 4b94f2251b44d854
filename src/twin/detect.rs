//! Two-sided detection against a baseline, and calibration of its thresholds to a false-alarm
//! rate on nominal data.

use alloc::collections::BinaryHeap;
use alloc::vec;
use alloc::vec::Vec;
use core::cmp::Reverse;

use super::baseline::{windowed_values, Baseline, ChannelBaseline, N_METRICS, N_TESTS};
use super::deviation::{Deviation, Direction, Metric, Test};
use crate::math::ln;
use crate::metrics::EntanglementMetrics;

/// Points in the gradient test's regression.
const GRADIENT_POINTS: usize = 8;

/// Settings of a [`Detector`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DetectorConfig {
    /// CUSUM reference value `k`, in baseline standard deviations (default 0.5: tuned to a
    /// shift of one standard deviation, the textbook choice).
    pub cusum_drift: f64,
    /// An alarm clears when no test has fired for this long, s (default 2).
    pub clear_after_s: f64,
    /// Rate at which the windowed metrics' baseline mean and spread follow the data while no
    /// alarm is raised, per window-end sample (default 0: frozen). The frozen distribution never
    /// evolves.
    pub evolve_rate: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            cusum_drift: 0.5,
            clear_after_s: 2.0,
            evolve_rate: 0.0,
        }
    }
}

/// What a channel produced in one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Time, s.
    pub time_s: f64,
    /// The channel's windowed metrics.
    pub metrics: EntanglementMetrics,
    /// The triple pushed this cycle, if any.
    pub triple: Option<(u32, u32, u32)>,
}

/// Per-metric running state.
#[derive(Clone, Debug)]
struct Track {
    up: f64,
    down: f64,
    up_since: f64,
    down_since: f64,
    /// Gradient samples (ring) and how many were taken.
    grad: [f64; GRADIENT_POINTS],
    grad_len: usize,
    grad_pos: usize,
}

impl Track {
    fn new() -> Self {
        Track {
            up: 0.0,
            down: 0.0,
            up_since: 0.0,
            down_since: 0.0,
            grad: [0.0; GRADIENT_POINTS],
            grad_len: 0,
            grad_pos: 0,
        }
    }

    /// Least-squares change over the gradient span, in the units of the samples.
    fn gradient(&self) -> Option<f64> {
        if self.grad_len < GRADIENT_POINTS {
            return None;
        }
        let mid = (GRADIENT_POINTS as f64 - 1.0) / 2.0;
        let (mut sxy, mut sxx, mut mean) = (0.0, 0.0, 0.0);
        for i in 0..GRADIENT_POINTS {
            mean += self.grad[(self.grad_pos + i) % GRADIENT_POINTS];
        }
        mean /= GRADIENT_POINTS as f64;
        for i in 0..GRADIENT_POINTS {
            let x = i as f64 - mid;
            sxy += x * (self.grad[(self.grad_pos + i) % GRADIENT_POINTS] - mean);
            sxx += x * x;
        }
        Some(sxy / sxx * (GRADIENT_POINTS as f64 - 1.0))
    }
}

/// Two-sided detection on one channel against its [`ChannelBaseline`].
///
/// Each cycle, for every metric (ψ, Λψ, μψ, P, `H(S)` on the full window; the baseline
/// cross-entropy and local entanglement per sample and as window means):
/// * **magnitude** — `|z|` with `z = (value − mean) / std` (windowed metrics);
/// * **persistence** — a two-sided CUSUM on `z` with reference `k`
///   (`S⁺ = max(0, S⁺ + z − k)`, `S⁻ = max(0, S⁻ − z − k)`), all metrics;
/// * **gradient** — the least-squares change over the last two windows (8 points, one every
///   quarter window), in baseline standard deviations (windowed metrics).
///
/// A test fires when its statistic reaches its threshold from the baseline (`None`: disabled).
/// The first firing raises the channel's alarm and is reported as a [`Deviation`]; further
/// firings while the alarm is up are folded into it. The alarm clears when no test has fired for
/// [`DetectorConfig::clear_after_s`]; the CUSUMs then restart from zero.
#[derive(Clone, Debug)]
pub struct Detector {
    channel: usize,
    dt_s: f64,
    base: ChannelBaseline,
    config: DetectorConfig,
    tracks: Vec<Track>,
    /// Rings of the per-sample scores for the window means.
    ce_ring: Vec<f64>,
    le_ring: Vec<f64>,
    ring_pos: usize,
    ring_len: usize,
    ce_sum: f64,
    le_sum: f64,
    pushes: u64,
    alarm: bool,
    alarm_onset_s: f64,
    last_fire_s: f64,
    active: Vec<Deviation>,
    /// The statistic of every (metric, test) in this cycle (NaN when not computed).
    stats: [[f64; N_TESTS]; N_METRICS],
}

impl Detector {
    /// A detector for channel `channel` against `baseline`, at control period `dt_s`.
    pub fn new(
        channel: usize,
        baseline: ChannelBaseline,
        dt_s: f64,
        config: DetectorConfig,
    ) -> Self {
        let w = baseline.window.max(1);
        Detector {
            channel,
            dt_s,
            config,
            tracks: vec![Track::new(); N_METRICS],
            ce_ring: vec![0.0; w],
            le_ring: vec![0.0; w],
            ring_pos: 0,
            ring_len: 0,
            ce_sum: 0.0,
            le_sum: 0.0,
            pushes: 0,
            alarm: false,
            alarm_onset_s: 0.0,
            last_fire_s: f64::NEG_INFINITY,
            active: Vec::with_capacity(N_METRICS * N_TESTS),
            stats: [[f64::NAN; N_TESTS]; N_METRICS],
            base: baseline,
        }
    }

    /// Detectors for every channel of a baseline.
    pub fn for_baseline(baseline: &Baseline, config: DetectorConfig) -> Vec<Detector> {
        baseline
            .channels
            .iter()
            .enumerate()
            .map(|(i, b)| Detector::new(i, b.clone(), baseline.dt_s, config))
            .collect()
    }

    /// The baseline in use (its statistics evolve if [`DetectorConfig::evolve_rate`] > 0).
    pub fn baseline(&self) -> &ChannelBaseline {
        &self.base
    }

    /// True while the alarm is raised.
    pub fn alarm(&self) -> bool {
        self.alarm
    }

    /// Start of the current (or last) alarm, s.
    pub fn alarm_onset_s(&self) -> f64 {
        self.alarm_onset_s
    }

    /// The deviations firing in the last cycle (the evidence of the current alarm).
    pub fn active(&self) -> &[Deviation] {
        &self.active
    }

    /// Each (metric, test) statistic of the last cycle, NaN where not computed: `|z|` for
    /// magnitude, `max(S⁺, S⁻)` for CUSUM, `|change|/std` for gradient.
    pub fn statistics(&self) -> &[[f64; N_TESTS]; N_METRICS] {
        &self.stats
    }

    /// Processes one cycle. Returns the deviation that raised a new alarm, if one did.
    pub fn observe(&mut self, obs: &Observation) -> Option<Deviation> {
        self.active.clear();
        self.stats = [[f64::NAN; N_TESTS]; N_METRICS];
        let t = obs.time_s;
        let window = self.base.window;
        let mut values = [None; N_METRICS];
        if let Some((s, a, sn)) = obs.triple {
            self.pushes += 1;
            let d = &self.base.distribution;
            let ce = d.cross_entropy(s, a, sn);
            let le = d.local_entanglement(s, a, sn);
            values[Metric::CrossEntropy.index()] = Some(ce);
            values[Metric::LocalEntanglement.index()] = Some(le);
            if self.ring_len == window {
                self.ce_sum -= self.ce_ring[self.ring_pos];
                self.le_sum -= self.le_ring[self.ring_pos];
            } else {
                self.ring_len += 1;
            }
            self.ce_ring[self.ring_pos] = ce;
            self.le_ring[self.ring_pos] = le;
            self.ce_sum += ce;
            self.le_sum += le;
            self.ring_pos = (self.ring_pos + 1) % window;
            if self.ring_len == window {
                values[Metric::CrossEntropyMean.index()] = Some(self.ce_sum / window as f64);
                values[Metric::LocalEntanglementMean.index()] = Some(self.le_sum / window as f64);
            }
        }
        let full = obs.metrics.n == window as u64;
        if full {
            for (slot, v) in values.iter_mut().zip(windowed_values(&obs.metrics)) {
                if v.is_some() {
                    *slot = v;
                }
            }
        }
        let grad_every = (window / 4).max(1) as u64;
        let take_grad = obs.triple.is_some() && self.pushes % grad_every == 0;
        let mut first: Option<Deviation> = None;
        for m in Metric::ALL {
            let Some(v) = values[m.index()] else { continue };
            if !v.is_finite() {
                continue;
            }
            let st = self.base.stats[m.index()];
            let z = st.z(v);
            let thresholds = self.base.thresholds[m.index()].map(|t| t.unwrap_or(f64::NAN));
            let k = self.config.cusum_drift;
            let tr = &mut self.tracks[m.index()];
            // persistence
            if tr.up == 0.0 {
                tr.up_since = t;
            }
            if tr.down == 0.0 {
                tr.down_since = t;
            }
            tr.up = (tr.up + z - k).max(0.0);
            tr.down = (tr.down - z - k).max(0.0);
            let mut fired: [Option<(Direction, f64)>; N_TESTS] = [None; N_TESTS];
            let cusum = tr.up.max(tr.down);
            self.stats[m.index()][Test::Cusum.index()] = cusum;
            if cusum >= thresholds[Test::Cusum.index()] {
                let (dir, onset) = if tr.up >= tr.down {
                    (Direction::Up, tr.up_since)
                } else {
                    (Direction::Down, tr.down_since)
                };
                fired[Test::Cusum.index()] = Some((dir, onset));
            }
            if !m.is_per_sample() {
                // magnitude
                self.stats[m.index()][Test::Magnitude.index()] = z.abs();
                if z.abs() >= thresholds[Test::Magnitude.index()] {
                    fired[Test::Magnitude.index()] = Some((dir_of(z), t));
                }
                // gradient
                if take_grad {
                    tr.grad[tr.grad_pos] = v;
                    tr.grad_pos = (tr.grad_pos + 1) % GRADIENT_POINTS;
                    tr.grad_len = (tr.grad_len + 1).min(GRADIENT_POINTS);
                }
                if let Some(g) = tr.gradient() {
                    let gz = g / st.std;
                    self.stats[m.index()][Test::Gradient.index()] = gz.abs();
                    if gz.abs() >= thresholds[Test::Gradient.index()] {
                        let span = (GRADIENT_POINTS as u64 * grad_every) as f64;
                        fired[Test::Gradient.index()] = Some((dir_of(gz), t - span * self.dt_s));
                    }
                }
            }
            for test in Test::ALL {
                if let Some((direction, onset_s)) = fired[test.index()] {
                    let d = Deviation {
                        channel: self.channel,
                        metric: m,
                        direction,
                        z,
                        test,
                        time_s: t,
                        onset_s,
                    };
                    self.active.push(d);
                    if first.is_none() {
                        first = Some(d);
                    }
                }
            }
        }
        // slow evolution of the windowed statistics while quiet
        if !self.alarm && self.active.is_empty() && self.config.evolve_rate > 0.0 && full {
            let l = self.config.evolve_rate.min(1.0);
            for m in Metric::ALL {
                if let (Some(v), false) = (values[m.index()], m.is_per_sample()) {
                    if v.is_finite()
                        && !matches!(m, Metric::CrossEntropyMean | Metric::LocalEntanglementMean)
                    {
                        let st = &mut self.base.stats[m.index()];
                        let d = v - st.mean;
                        st.mean += l * d;
                        let var = (1.0 - l) * (st.std * st.std + l * d * d);
                        st.std = crate::math::sqrt(var).max(super::MetricStats::STD_FLOOR);
                    }
                }
            }
        }
        if !self.active.is_empty() {
            self.last_fire_s = t;
            if !self.alarm {
                self.alarm = true;
                self.alarm_onset_s = t;
                return first;
            }
        } else if self.alarm && t - self.last_fire_s >= self.config.clear_after_s {
            self.alarm = false;
            for tr in &mut self.tracks {
                tr.up = 0.0;
                tr.down = 0.0;
            }
        }
        None
    }
}

fn dir_of(z: f64) -> Direction {
    if z >= 0.0 {
        Direction::Up
    } else {
        Direction::Down
    }
}

/// Largest values of one statistic seen on nominal data (a bounded min-heap on the bit
/// patterns of non-negative floats, which order like the floats).
#[derive(Clone, Debug, Default)]
struct TopK {
    heap: BinaryHeap<Reverse<u64>>,
    n: u64,
}

impl TopK {
    fn push(&mut self, v: f64, cap: usize) {
        if !(v.is_finite() && v >= 0.0) {
            return;
        }
        self.n += 1;
        let bits = v.to_bits();
        if self.heap.len() < cap {
            self.heap.push(Reverse(bits));
        } else if let Some(&Reverse(min)) = self.heap.peek() {
            if bits > min {
                self.heap.pop();
                self.heap.push(Reverse(bits));
            }
        }
    }

    /// The threshold exceeded with per-sample probability `p`: the empirical quantile when the
    /// data reach it, else a peaks-over-threshold extrapolation with exponential excesses (a
    /// generalised Pareto tail of shape 0) fitted to the largest values.
    fn threshold(&self, p: f64) -> f64 {
        let mut top: Vec<f64> = self.heap.iter().map(|r| f64::from_bits(r.0)).collect();
        if top.is_empty() || p.is_nan() || p <= 0.0 {
            return f64::NAN;
        }
        top.sort_unstable_by(|a, b| b.total_cmp(a)); // descending
        let n = self.n as f64;
        let expected = n * p; // exceedances wanted on this much data
        if expected >= 20.0 && (expected as usize) < top.len() {
            return top[expected as usize];
        }
        let m = top.len().min(((n / 50.0) as usize).max(20)).min(top.len());
        if m < 2 {
            return top[0];
        }
        let u = top[m - 1];
        let beta = top[..m - 1].iter().map(|x| x - u).sum::<f64>() / (m - 1) as f64;
        u + beta * ln(m as f64 / expected).max(0.0)
    }
}

/// Calibrates detection thresholds to a target false-alarm rate on nominal data.
///
/// Run the twin with an uncalibrated baseline (no thresholds: nothing fires) over nominal
/// runs different from those the baseline was learned on, [`record`](Self::record) each
/// detector's [`statistics`](Detector::statistics) every cycle, then [`apply`](Self::apply).
/// Each of the `T` statistics in use gets the threshold exceeded with per-sample probability
/// `rate · dt / 3600 / T` (Bonferroni over statistics and channels), so the total false-alarm
/// rate stays below `rate` per hour: a statistic's upcrossings are never more than its
/// exceedances. Where the nominal data are too short to reach that quantile, the tail is
/// extrapolated (see the method notes in `docs/`).
#[derive(Clone, Debug)]
pub struct Calibrator {
    tops: Vec<[[TopK; N_TESTS]; N_METRICS]>,
    cap: usize,
}

impl Calibrator {
    /// A calibrator for `channels` channels, keeping the `keep` largest values of each
    /// statistic (default choice: 2000).
    pub fn new(channels: usize, keep: usize) -> Self {
        Calibrator {
            tops: vec![Default::default(); channels],
            cap: keep.max(20),
        }
    }

    /// Records one cycle's statistics of every detector.
    pub fn record(&mut self, detectors: &[Detector]) {
        for (tops, d) in self.tops.iter_mut().zip(detectors) {
            for (mi, row) in d.statistics().iter().enumerate() {
                for (ti, &v) in row.iter().enumerate() {
                    tops[mi][ti].push(v, self.cap);
                }
            }
        }
    }

    /// Writes thresholds for a false-alarm rate of `rate_per_hour` into `baseline`, for
    /// control period `dt_s`.
    pub fn apply(&self, baseline: &mut Baseline, rate_per_hour: f64, dt_s: f64) {
        let used: usize = self
            .tops
            .iter()
            .map(|t| t.iter().flatten().filter(|k| k.n > 0).count())
            .sum();
        let p = rate_per_hour * dt_s / 3600.0 / used.max(1) as f64;
        for (ch, tops) in baseline.channels.iter_mut().zip(&self.tops) {
            for (mi, row) in tops.iter().enumerate() {
                for (ti, k) in row.iter().enumerate() {
                    ch.thresholds[mi][ti] = if k.n > 0 {
                        Some(k.threshold(p)).filter(|t| t.is_finite())
                    } else {
                        None
                    };
                }
            }
        }
    }
}

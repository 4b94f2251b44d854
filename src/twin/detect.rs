//! Two-sided detection against a baseline, and calibration of its thresholds to a false-alarm
//! rate on nominal data.

use alloc::vec;
use alloc::vec::Vec;

use super::baseline::{windowed_values, Baseline, ChannelBaseline, N_METRICS, N_TESTS};
use super::deviation::{Deviation, Direction, Metric, Test};
use crate::metrics::EntanglementMetrics;

/// Fewest block maxima a threshold's Gumbel law is fitted from
/// ([`gumbel_level`](crate::classical::gumbel_level)): a [`Calibrator`] with fewer complete
/// blocks sets no threshold, and [`Twin::finish_calibration`](super::Twin::finish_calibration)
/// refuses.
pub const MIN_CALIBRATION_BLOCKS: usize = crate::classical::MIN_GUMBEL_MAXIMA;

/// Points in the gradient test's regression.
const GRADIENT_POINTS: usize = 8;

/// Settings of a [`Detector`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DetectorSettings {
    /// CUSUM reference value `k`, in baseline standard deviations (default 0.5: tuned to a
    /// shift of one standard deviation, the textbook choice).
    pub cusum_drift: f64,
    /// An alarm clears when no test has fired for this long, s (default 2).
    pub clear_after_s: f64,
    /// Rate at which the windowed metrics' baseline mean and spread follow the data while no
    /// alarm is raised, per window-end sample (default 0: frozen). The frozen distribution never
    /// evolves. Evolution stops while this channel's alarm is up, while any of its tests fires,
    /// and, inside a [`Twin`](super::Twin), while any channel's alarm is up (see
    /// [`Detector::freeze_evolution`]): a fault never becomes the new normal. Keep it slow
    /// against the fastest fault the twin must see: with rate `λ` per cycle the baseline mean
    /// follows a change with time constant `dt_s/λ` (e.g. `λ = 1e-4` at 50 Hz: 200 s).
    pub evolve_rate: f64,
}

impl Default for DetectorSettings {
    fn default() -> Self {
        DetectorSettings {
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

/// Per-metric running state read every cycle (kept small and together: the detector runs
/// right after the controller's solve, with cold caches).
#[derive(Clone, Copy, Debug)]
struct Track {
    up: f64,
    down: f64,
    up_since: f64,
    down_since: f64,
    /// The gradient of the current samples (recomputed when a sample is taken).
    grad_value: Option<f64>,
}

impl Track {
    const NEW: Track = Track {
        up: 0.0,
        down: 0.0,
        up_since: 0.0,
        down_since: 0.0,
        grad_value: None,
    };
}

/// Per-metric gradient samples (ring), touched only when a sample is taken.
#[derive(Clone, Copy, Debug)]
struct GradRing {
    grad: [f64; GRADIENT_POINTS],
    grad_len: usize,
    grad_pos: usize,
}

impl GradRing {
    const NEW: GradRing = GradRing {
        grad: [0.0; GRADIENT_POINTS],
        grad_len: 0,
        grad_pos: 0,
    };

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
/// [`DetectorSettings::clear_after_s`]; the CUSUMs then restart from zero.
#[derive(Clone, Debug)]
pub struct Detector {
    channel: usize,
    dt_s: f64,
    base: ChannelBaseline,
    config: DetectorSettings,
    tracks: [Track; N_METRICS],
    /// The baseline's thresholds, NaN where disabled (they never change after construction).
    thresholds: [[f64; N_TESTS]; N_METRICS],
    grads: [GradRing; N_METRICS],
    /// Rings of the per-sample scores for the window means.
    /// `(cross-entropy, local entanglement)` per slot: one cache line per cycle, not two.
    score_ring: Vec<(f64, f64)>,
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
    /// Evolution held from outside (another channel's alarm).
    frozen: bool,
    /// Both per-sample scores of every `(s, a, s')` cell, tabulated once from the frozen
    /// distribution (empty when it has more than [`SCORE_TABLE_CELLS`] cells): a cycle then
    /// reads one entry instead of two binary searches and two logarithms.
    score_table: Vec<(f64, f64)>,
}

/// Most cells of a tabulated score table (16 bytes each: 16 KiB).
const SCORE_TABLE_CELLS: u64 = 1024;

impl Detector {
    /// A detector for channel `channel` against `baseline`, at control period `dt_s`.
    ///
    /// Never fails: a baseline window outside `1..=MAX_WINDOW` (only possible for a hand-made
    /// or deserialised baseline) sizes the score rings as the nearest bound, and non-finite
    /// settings make the affected tests never fire.
    pub fn new(
        channel: usize,
        baseline: ChannelBaseline,
        dt_s: f64,
        config: DetectorSettings,
    ) -> Self {
        // a hostile (deserialised) window is clamped to what a channel can have
        let w = baseline.window.clamp(1, crate::metrics::MAX_WINDOW);
        let d = &baseline.distribution;
        let (n_s, n_a, n_sn) = d.alphabets();
        // saturating: the alphabets of a deserialised baseline can be anything up to u32::MAX
        let cells = u64::from(n_s)
            .saturating_mul(u64::from(n_a))
            .saturating_mul(u64::from(n_sn));
        let mut score_table = Vec::new();
        if cells <= SCORE_TABLE_CELLS {
            score_table.reserve_exact(cells as usize);
            for s in 0..n_s {
                for a in 0..n_a {
                    for sn in 0..n_sn {
                        score_table.push(d.scores(s, a, sn));
                    }
                }
            }
        }
        Detector {
            score_table,
            channel,
            dt_s,
            config,
            tracks: [Track::NEW; N_METRICS],
            thresholds: baseline
                .thresholds
                .map(|row| row.map(|t| t.unwrap_or(f64::NAN))),
            grads: [GradRing::NEW; N_METRICS],
            score_ring: vec![(0.0, 0.0); w],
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
            frozen: false,
            base: baseline,
        }
    }

    /// Detectors for every channel of a baseline.
    pub fn for_baseline(baseline: &Baseline, config: DetectorSettings) -> Vec<Detector> {
        baseline
            .channels
            .iter()
            .enumerate()
            .map(|(i, b)| Detector::new(i, b.clone(), baseline.dt_s, config))
            .collect()
    }

    /// The baseline in use (its statistics evolve if [`DetectorSettings::evolve_rate`] > 0).
    pub fn baseline(&self) -> &ChannelBaseline {
        &self.base
    }

    /// Holds (`true`) or releases the slow evolution of the baseline statistics
    /// ([`DetectorSettings::evolve_rate`]) from outside, e.g. while another channel is alarmed.
    /// [`Twin::push`](super::Twin::push) sets it every cycle to "some channel is alarmed".
    pub fn freeze_evolution(&mut self, frozen: bool) {
        self.frozen = frozen;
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

    /// The per-sample scores of a triple: from the table when there is one and the symbols
    /// are in range, else from the frozen distribution (the same values either way).
    fn scores(&self, s: u32, a: u32, sn: u32) -> (f64, f64) {
        let d = &self.base.distribution;
        let (n_s, n_a, n_sn) = d.alphabets();
        if !self.score_table.is_empty() && s < n_s && a < n_a && sn < n_sn {
            let i = (s as usize * n_a as usize + a as usize) * n_sn as usize + sn as usize;
            if let Some(&v) = self.score_table.get(i) {
                return v;
            }
        }
        d.scores(s, a, sn)
    }

    /// Processes one cycle. Returns the deviation that raised a new alarm, if one did.
    pub fn observe(&mut self, obs: &Observation) -> Option<Deviation> {
        self.active.clear();
        self.stats = [[f64::NAN; N_TESTS]; N_METRICS];
        let t = obs.time_s;
        let window = self.base.window;
        // the rings hold `max(window, 1)` scores: a (hostile) zero window must not divide by 0
        let ring = self.score_ring.len();
        let mut values = [None; N_METRICS];
        if let Some((s, a, sn)) = obs.triple {
            self.pushes += 1;
            let (ce, le) = self.scores(s, a, sn);
            values[Metric::CrossEntropy.index()] = Some(ce);
            values[Metric::LocalEntanglement.index()] = Some(le);
            if self.ring_len == ring {
                let (ce0, le0) = self.score_ring[self.ring_pos];
                self.ce_sum -= ce0;
                self.le_sum -= le0;
            } else {
                self.ring_len += 1;
            }
            self.score_ring[self.ring_pos] = (ce, le);
            self.ce_sum += ce;
            self.le_sum += le;
            self.ring_pos = (self.ring_pos + 1) % ring;
            if self.ring_len == ring {
                values[Metric::CrossEntropyMean.index()] = Some(self.ce_sum / ring as f64);
                values[Metric::LocalEntanglementMean.index()] = Some(self.le_sum / ring as f64);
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
            let thresholds = self.thresholds[m.index()];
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
                    let g = &mut self.grads[m.index()];
                    g.grad[g.grad_pos] = v;
                    g.grad_pos = (g.grad_pos + 1) % GRADIENT_POINTS;
                    g.grad_len = (g.grad_len + 1).min(GRADIENT_POINTS);
                    tr.grad_value = g.gradient();
                }
                if let Some(g) = tr.grad_value {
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
        if !self.alarm
            && !self.frozen
            && self.active.is_empty()
            && self.config.evolve_rate > 0.0
            && full
        {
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

/// Maxima of one statistic over consecutive blocks of nominal data.
#[derive(Clone, Debug, Default)]
struct BlockMaxima {
    current: f64,
    in_block: usize,
    maxima: Vec<f64>,
}

impl BlockMaxima {
    fn push(&mut self, v: f64, block: usize) {
        if !(v.is_finite() && v >= 0.0) {
            return;
        }
        self.current = if self.in_block == 0 {
            v
        } else {
            self.current.max(v)
        };
        self.in_block += 1;
        if self.in_block == block {
            self.maxima.push(self.current);
            self.in_block = 0;
        }
    }

    /// Drops an unfinished block (at the end of a run).
    fn end_run(&mut self) {
        self.in_block = 0;
    }

    /// The level a block maximum exceeds with probability `q`, from a Gumbel law fitted to the
    /// block maxima by the method of moments (`β = s·√6/π`, `μ = m − γβ`): `μ − β ln(−ln(1 − q))`.
    /// With fewer than [`MIN_CALIBRATION_BLOCKS`] blocks: NaN (not calibrated).
    fn threshold(&self, q: f64) -> f64 {
        crate::classical::gumbel_level(&self.maxima, q).unwrap_or(f64::NAN)
    }
}

/// Calibrates detection thresholds to a target false-alarm rate on nominal data.
///
/// Run the twin with an uncalibrated baseline (no thresholds: nothing fires) over nominal
/// runs different from those the baseline was learned on, [`record`](Self::record) each
/// detector's [`statistics`](Detector::statistics) every cycle (calling
/// [`end_run`](Self::end_run) between runs), then [`apply`](Self::apply).
///
/// The statistics are strongly autocorrelated (windows overlap, CUSUMs accumulate), so
/// per-sample quantiles would misstate the alarm rate. Instead each statistic's maxima over
/// blocks of `block` cycles are fitted with a Gumbel law, and its threshold is the level a
/// block maximum exceeds with probability `rate · block_hours / T`, `T` the number of statistics
/// in use (Bonferroni over statistics and channels): the expected number of blocks with any
/// exceedance, hence of false alarms, is then at most `rate` per hour. A threshold is never
/// below the largest value seen on the calibration data.
#[derive(Clone, Debug)]
pub struct Calibrator {
    /// Per channel, grown as [`record`](Self::record) sees detectors (never beyond `channels`).
    maxima: Vec<[[BlockMaxima; N_TESTS]; N_METRICS]>,
    channels: usize,
    block: usize,
}

impl Calibrator {
    /// A calibrator for `channels` channels with blocks of `block` cycles (choose several
    /// windows, so that block maxima are nearly independent; a `block` of 0 is taken as 1).
    ///
    /// Never fails: memory per channel is taken when [`record`](Self::record) first sees that
    /// channel's detector, so any `channels` is accepted.
    pub fn new(channels: usize, block: usize) -> Self {
        Calibrator {
            maxima: Vec::new(),
            channels,
            block: block.max(1),
        }
    }

    /// Records one cycle's statistics of every detector (the first `channels` of them).
    pub fn record(&mut self, detectors: &[Detector]) {
        let n = detectors.len().min(self.channels);
        if self.maxima.len() < n {
            self.maxima.resize_with(n, Default::default);
        }
        for (maxima, d) in self.maxima.iter_mut().zip(detectors) {
            for (mi, row) in d.statistics().iter().enumerate() {
                for (ti, &v) in row.iter().enumerate() {
                    maxima[mi][ti].push(v, self.block);
                }
            }
        }
    }

    /// Ends a run: unfinished blocks are dropped.
    pub fn end_run(&mut self) {
        for m in self.maxima.iter_mut().flatten().flatten() {
            m.end_run();
        }
    }

    /// Number of complete blocks recorded (per statistic, at most).
    pub fn blocks(&self) -> usize {
        self.maxima
            .iter()
            .flatten()
            .flatten()
            .map(|m| m.maxima.len())
            .max()
            .unwrap_or(0)
    }

    /// Writes thresholds for a false-alarm rate of `rate_per_hour` into `baseline`, for
    /// control period `dt_s`.
    pub fn apply(&self, baseline: &mut Baseline, rate_per_hour: f64, dt_s: f64) {
        let used: usize = self
            .maxima
            .iter()
            .map(|t| t.iter().flatten().filter(|k| !k.maxima.is_empty()).count())
            .sum();
        let block_hours = self.block as f64 * dt_s / 3600.0;
        let q = rate_per_hour * block_hours / used.max(1) as f64;
        // a channel never recorded has no maxima: its thresholds become `None`, as before
        let none = Default::default();
        for (i, ch) in baseline.channels.iter_mut().take(self.channels).enumerate() {
            let maxima: &[[BlockMaxima; N_TESTS]; N_METRICS] = self.maxima.get(i).unwrap_or(&none);
            for (mi, row) in maxima.iter().enumerate() {
                for (ti, k) in row.iter().enumerate() {
                    ch.thresholds[mi][ti] = Some(k.threshold(q)).filter(|t| t.is_finite());
                }
            }
        }
    }
}

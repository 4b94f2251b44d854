/// A quantity the twin monitors on each channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum Metric {
    /// Windowed entanglement ψ.
    Psi,
    /// Windowed asymmetry Λψ.
    Asymmetry,
    /// Windowed memory μψ.
    Memory,
    /// Windowed bipredictability P.
    Bipredictability,
    /// Windowed entropy of the state, `H(S)`.
    EntropyS,
    /// Per-sample conditional cross-entropy `−log2 p_base(s'|s,a)` under the frozen baseline.
    CrossEntropy,
    /// Per-sample local entanglement `log2 p_base(s'|s,a) / p_base(s')`.
    LocalEntanglement,
    /// Window mean of the cross-entropy.
    CrossEntropyMean,
    /// Window mean of the local entanglement.
    LocalEntanglementMean,
}

impl Metric {
    /// All monitored metrics, in a fixed order (the index of a metric in this array is its
    /// index in per-metric tables).
    pub const ALL: [Metric; 9] = [
        Metric::Psi,
        Metric::Asymmetry,
        Metric::Memory,
        Metric::Bipredictability,
        Metric::EntropyS,
        Metric::CrossEntropy,
        Metric::LocalEntanglement,
        Metric::CrossEntropyMean,
        Metric::LocalEntanglementMean,
    ];

    /// Position in [`Metric::ALL`].
    #[inline]
    pub fn index(self) -> usize {
        // the declaration order is the order of `ALL` (checked by `metric_index_matches_all`)
        self as usize
    }

    /// True for the per-sample measures (tested by CUSUM only).
    pub fn is_per_sample(self) -> bool {
        matches!(self, Metric::CrossEntropy | Metric::LocalEntanglement)
    }

    /// `snake_case` name, as written in reports.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Psi => "psi",
            Metric::Asymmetry => "asymmetry",
            Metric::Memory => "memory",
            Metric::Bipredictability => "bipredictability",
            Metric::EntropyS => "entropy_s",
            Metric::CrossEntropy => "cross_entropy",
            Metric::LocalEntanglement => "local_entanglement",
            Metric::CrossEntropyMean => "cross_entropy_mean",
            Metric::LocalEntanglementMean => "local_entanglement_mean",
        }
    }
}

crate::signal::display_by_name!(Metric);

/// Which way a metric moved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Direction {
    /// Above the baseline.
    Up,
    /// Below the baseline.
    Down,
}

impl Direction {
    /// `"up"` or `"down"`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Up => "up",
            Direction::Down => "down",
        }
    }
}

/// Which test raised a deviation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Test {
    /// Standardised deviation `|z|` beyond its threshold.
    Magnitude,
    /// Two-sided CUSUM of `z` beyond its threshold (persistence).
    Cusum,
    /// Change over the last window, in baseline standard deviations, beyond its threshold.
    Gradient,
}

impl Test {
    /// All tests, in table order.
    pub const ALL: [Test; 3] = [Test::Magnitude, Test::Cusum, Test::Gradient];

    /// Position in [`Test::ALL`].
    #[inline]
    pub fn index(self) -> usize {
        match self {
            Test::Magnitude => 0,
            Test::Cusum => 1,
            Test::Gradient => 2,
        }
    }

    /// `snake_case` name.
    pub fn name(self) -> &'static str {
        match self {
            Test::Magnitude => "magnitude",
            Test::Cusum => "cusum",
            Test::Gradient => "gradient",
        }
    }
}

/// One deviation from the baseline, with its evidence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deviation {
    /// Channel index.
    pub channel: usize,
    /// The metric.
    pub metric: Metric,
    /// Which way it moved.
    pub direction: Direction,
    /// Its standardised deviation `(value − baseline mean) / baseline spread` when the test
    /// fired.
    pub z: f64,
    /// The test that fired.
    pub test: Test,
    /// Time the test fired, s.
    pub time_s: f64,
    /// Estimated onset of the change, s (for CUSUM: when the statistic last left zero).
    pub onset_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_index_matches_all() {
        for (i, m) in Metric::ALL.iter().enumerate() {
            assert_eq!(m.index(), i, "{m}");
        }
        for (i, t) in Test::ALL.iter().enumerate() {
            assert_eq!(t.index(), i, "{}", t.name());
        }
    }
}

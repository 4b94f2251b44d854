//! Hostile input, library: every public constructor and update path is fed arbitrary `f64`
//! (NaN, ±∞, subnormals, ±f64::MAX, ...), arbitrary symbols and arbitrary configurations. Each
//! call must answer with a value, a typed error or a counted rejection — never a panic — and a
//! rejected sample must leave what was already recorded untouched.
//!
//! Case counts: each property names its default count (`cases(n)`); the environment variable
//! `INFOTWIN_HOSTILE_CASES` scales them all by `INFOTWIN_HOSTILE_CASES / 1024` (unset: 1024,
//! the defaults). At the defaults the properties run 110 752 cases in total (the per-property
//! counts are listed in `docs/RELIABILITY.md`); `INFOTWIN_HOSTILE_CASES=10240` runs ten times as
//! many.

use std::sync::OnceLock;

use infotwin::adapt::AdaptationPolicy;
use infotwin::adapt::{
    Alert, BoundedParameter, Equation, Feedback, FeedbackSettings, PaperPolicy, PaperSettings,
    Regressor, ReidentSettings, ReidentificationPolicy,
};
use infotwin::batch::{run_item, BatchError, FailurePolicy, Outcomes};
use infotwin::classical::{
    calibrate_gumbel, calibrate_threshold, gumbel_level, ClassicalError, Cusum, CusumSettings,
    InnovationCusum, MAX_INNOVATION_DIM,
};
use infotwin::discretize::{Composite, DiscretizeError, NonUniform, Uniform, MAX_QUANTILE_BINS};
use infotwin::estimate::KalmanFilter;
use infotwin::metrics::{
    conditional_mutual_information, entropy, entropy_with, joint_entropy, mutual_information,
    triple_entropies, triple_metrics, EntanglementMetrics, Entropies, EntropyEstimator,
    MetricsError, WindowedEntropies, MAX_ALPHABET, MAX_WINDOW,
};
use infotwin::mpc::{dare, expm, ContinuousModel, LinearModel, LinearMpc, RiccatiSettings};
use infotwin::report::{
    health_warnings, percentile, to_json_pretty, AdaptationRecord,
    DetectionRecord as ReportDetection, Figure, Marker, Panel, Percentiles, ReportError,
    RunRecorder, RunSummary, Series, TimeSeries, TrackingStats,
};
use infotwin::runner::faults::NanMeasurements;
use infotwin::runner::stats::{median_p99, quantile_sorted, rms};
use infotwin::runner::{no_hook, ClosedLoop, Cycle, RunnerError, StopReason, TwinStopReason};
use infotwin::signal::{Cause, TwinSignal};
use infotwin::traits::{
    Adjustment, BinCounters, ControlReport, Controller, Discretizer, EstimatorError, InputError,
    Parameter, ParameterSpec, Placement, Plant, PlantError, StateEstimator,
};
use infotwin::twin::{
    channel_health, Baseline, BaselineLearner, Calibrator, ChannelLayout, ChannelSpec, Detector,
    DetectorSettings, Deviation, Direction, FeedbackFn, HealthError, Metric, Mode, Observation,
    ParallelTwin, PushOutcome, Test, Twin, TwinChannel, TwinError, TwinMessage, MAX_ACTION,
    MAX_INPUTS, MAX_QUEUE_CAPACITY, MAX_SHUFFLES,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm};

/// The value of `INFOTWIN_HOSTILE_CASES` at which every property runs its default count.
const DEFAULT_BASE: u64 = 1024;

/// `default × INFOTWIN_HOSTILE_CASES / 1024` cases (at least 1): `default` when unset.
fn cases(default: u32) -> Config {
    let base = std::env::var("INFOTWIN_HOSTILE_CASES")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(DEFAULT_BASE);
    let n = (default as u64 * base / DEFAULT_BASE).clamp(1, u32::MAX as u64) as u32;
    Config {
        cases: n,
        failure_persistence: None,
        // the default ChaCha generator dominates the run time of a debug build
        rng_algorithm: RngAlgorithm::XorShift,
        ..Config::default()
    }
}

/// Arbitrary `f64`, with the hostile values drawn often.
fn hostile_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => any::<f64>(),
        2 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MIN_POSITIVE / 4.0),
        1 => Just(-f64::MIN_POSITIVE / 4.0),
        1 => Just(5e-324),
        1 => Just(1e308),
        1 => Just(-1e308),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(0.0),
        1 => Just(-0.0),
    ]
}

/// Arbitrary `u32`, small values and the extremes drawn often.
fn hostile_u32() -> impl Strategy<Value = u32> {
    prop_oneof![
        3 => 0..8u32,
        1 => any::<u32>(),
        1 => Just(u32::MAX),
        1 => Just(u32::MAX - 1),
        1 => Just(1u32 << 16),
    ]
}

/// Arbitrary `usize`, small values and the extremes drawn often.
fn hostile_usize() -> impl Strategy<Value = usize> {
    prop_oneof![
        4 => 0..8usize,
        1 => any::<usize>(),
        1 => Just(usize::MAX),
        1 => Just(usize::MAX / 2 + 1),
        1 => Just(1usize << 32),
    ]
}

fn vec_f64(max: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(hostile_f64(), 0..max)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 || (a.is_nan() && b.is_nan())
}

/// The eleven values of a metrics record (seven entropies, ψ, Λψ, μψ, P), in a fixed order.
fn fields(m: &EntanglementMetrics) -> [f64; 11] {
    [
        m.h_s,
        m.h_a,
        m.h_s_next,
        m.h_sa,
        m.h_a_s_next,
        m.h_s_s_next,
        m.h_sa_s_next,
        m.psi,
        m.asymmetry,
        m.memory,
        m.bipredictability,
    ]
}

/// All eleven values within 1e-9 bits of each other (and the same `n`): for a streamed window
/// against a batch recomputation of its contents, which sums in another order.
fn metrics_eq(a: &EntanglementMetrics, b: &EntanglementMetrics) -> bool {
    a.n == b.n && fields(a).iter().zip(fields(b)).all(|(&x, y)| close(x, y))
}

/// Bit-for-bit the same record (all eleven values and `n`): what a rejected push must leave.
fn metrics_identical(a: &EntanglementMetrics, b: &EntanglementMetrics) -> bool {
    a.n == b.n
        && fields(a)
            .iter()
            .zip(fields(b))
            .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Equal answers of `locate` and `discretize` (a NaN in an error compared by its bits).
fn same_answer(a: &Result<u32, DiscretizeError>, b: &Result<u32, DiscretizeError>) -> bool {
    match (a, b) {
        (
            Err(DiscretizeError::NonFinite { index: i, value: v }),
            Err(DiscretizeError::NonFinite { index: j, value: w }),
        ) => i == j && v.to_bits() == w.to_bits(),
        _ => a == b,
    }
}

/// Checks one checked discretization: finite samples get an in-range symbol, others a counted
/// rejection.
fn check_discretize(d: &mut dyn Discretizer, x: &[f64]) -> Result<(), TestCaseError> {
    let before = *d.counters();
    // the pure `locate`: the same answer as `discretize`, no counter moved
    let mut placed = 0;
    let located = d.locate(x, &mut |_| placed += 1);
    prop_assert_eq!(before, *d.counters());
    let r = d.discretize(x);
    let after = *d.counters();
    prop_assert!(
        same_answer(&located, &r),
        "locate {located:?}, discretize {r:?}"
    );
    if located.is_ok() {
        prop_assert_eq!(placed, x.len());
    }
    if x.len() != d.dim() {
        prop_assert!(
            matches!(r, Err(DiscretizeError::DimensionMismatch { .. })),
            "{:?}",
            r
        );
        prop_assert_eq!(before, after);
    } else if x.iter().any(|v| !v.is_finite()) {
        match r {
            Err(DiscretizeError::NonFinite { index, value }) => {
                prop_assert!(!x[index].is_finite() && value.to_bits() == x[index].to_bits());
            }
            other => prop_assert!(false, "{:?}", other),
        }
        prop_assert_eq!(after.rejected_non_finite, before.rejected_non_finite + 1);
        prop_assert_eq!(after.accepted, before.accepted);
    } else {
        let s = r.map_err(|e| TestCaseError::fail(format!("{e}")))?;
        prop_assert!(s < d.alphabet_size(), "{s} >= {}", d.alphabet_size());
        prop_assert_eq!(after.accepted, before.accepted + 1);
    }
    Ok(())
}

// ---------------------------------------------------------------- discretizers (weight 24)

proptest! {
    #![proptest_config(cases(2048))]

    /// `Uniform::new` / `fit` on any range and bin count; binning any value.
    #[test]
    fn uniform_any_config_any_value(
        lo in hostile_f64(), hi in hostile_f64(), bins in hostile_u32(),
        xs in vec_f64(5), fit in vec_f64(6),
    ) {
        match Uniform::new(lo, hi, bins) {
            Ok(mut u) => {
                prop_assert!(lo.is_finite() && hi.is_finite() && lo < hi && bins >= 1);
                let mut finite: Vec<f64> = Vec::new();
                for &x in &xs {
                    check_discretize(&mut u, &[x])?;
                    if x.is_finite() { finite.push(x); }
                }
                // binning is monotone in the value
                finite.sort_by(f64::total_cmp);
                let syms: Vec<u32> = finite.iter().map(|&x| u.bin_of(x).unwrap().0).collect();
                prop_assert!(syms.windows(2).all(|w| w[0] <= w[1]), "{finite:?} -> {syms:?}");
                check_discretize(&mut u, &[1.0, 2.0])?;
            }
            Err(DiscretizeError::ZeroBins) => prop_assert_eq!(bins, 0),
            Err(DiscretizeError::InvalidRange { .. }) => {
                prop_assert!(!(lo.is_finite() && hi.is_finite() && (hi - lo).is_finite() && lo < hi));
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
        match Uniform::fit(&fit, bins) {
            Ok(u) => prop_assert!(u.lo() < u.hi()),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// `NonUniform::new` on any edges (also sorted ones, to reach the binning path).
    #[test]
    fn non_uniform_any_edges_any_value(edges in vec_f64(10), sort in any::<bool>(), xs in vec_f64(8)) {
        let mut edges = edges;
        if sort {
            edges.retain(|e| e.is_finite());
            edges.sort_by(f64::total_cmp);
            edges.dedup();
        }
        match NonUniform::new(&edges) {
            Ok(mut d) => {
                prop_assert_eq!(d.alphabet_size() as usize, edges.len() - 1);
                for &x in &xs {
                    check_discretize(&mut d, &[x])?;
                    if x.is_finite() {
                        let (b, _) = d.bin_of(x).unwrap();
                        let e = d.edges();
                        // the bin holds x, or x was clipped into an edge bin
                        prop_assert!(x < e[0] || x > e[e.len() - 1]
                            || (e[b as usize] <= x && x <= e[b as usize + 1]));
                    }
                }
            }
            Err(DiscretizeError::TooFewEdges { got }) => prop_assert!(got < 2),
            Err(DiscretizeError::UnsortedEdges { index, .. }) => prop_assert!(index < edges.len()),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    /// `NonUniform::from_quantiles` on any sample (bins bounded: edges cost memory per bin).
    #[test]
    fn quantiles_any_sample(
        sample in vec_f64(24),
        bins in prop_oneof![16 => 0..300u32, 1 => (MAX_QUANTILE_BINS + 1)..=u32::MAX],
        xs in vec_f64(6),
    ) {
        match NonUniform::from_quantiles(&sample, bins) {
            Ok(mut d) => {
                let finite = sample.iter().filter(|v| v.is_finite()).count() as u64;
                prop_assert_eq!(d.counters().rejected_non_finite, sample.len() as u64 - finite);
                prop_assert!(d.alphabet_size() >= 1 && d.alphabet_size() <= bins);
                let e = d.edges();
                prop_assert!(e.windows(2).all(|w| w[0] < w[1]) && e.iter().all(|v| v.is_finite()));
                for &x in &xs {
                    check_discretize(&mut d, &[x])?;
                }
            }
            Err(DiscretizeError::ZeroBins) => prop_assert_eq!(bins, 0),
            Err(DiscretizeError::TooManyBins { bins: b, max }) => {
                prop_assert!(b == bins && bins > max && max == MAX_QUANTILE_BINS);
            }
            Err(DiscretizeError::EmptySample) => {
                prop_assert!(sample.iter().all(|v| !v.is_finite()));
            }
            Err(DiscretizeError::DegenerateSample { .. }) => {}
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    /// `Composite::new` on any parts (alphabet overflow included), binning samples of any
    /// length.
    #[test]
    fn composite_any_parts_any_sample(
        parts in prop::collection::vec((hostile_f64(), hostile_f64(), hostile_u32()), 0..5),
        x in vec_f64(6),
    ) {
        let parts: Vec<Box<dyn Discretizer + Send + Sync>> = parts
            .into_iter()
            .filter_map(|(lo, hi, b)| Uniform::new(lo, hi, b).ok())
            .map(|u| Box::new(u) as Box<dyn Discretizer + Send + Sync>)
            .collect();
        let n = parts.len();
        let product: u128 = parts.iter().map(|p| p.alphabet_size() as u128).product();
        match Composite::new(parts) {
            Ok(mut c) => {
                prop_assert_eq!(c.alphabet_size() as u128, product);
                check_discretize(&mut c, &x)?;
                let mut digits = Vec::new();
                c.decode(u32::MAX, &mut digits);
                prop_assert_eq!(digits.len(), n);
            }
            Err(DiscretizeError::EmptyComposite) => prop_assert_eq!(n, 0),
            Err(DiscretizeError::AlphabetOverflow) => prop_assert!(product > u32::MAX as u128),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

proptest! {
    #![proptest_config(cases(49152))]

    /// One value into a freshly built uniform or edge discretizer (the cheapest case: many of
    /// them).
    #[test]
    fn one_value_any_discretizer(
        lo in hostile_f64(), hi in hostile_f64(), mid in hostile_f64(), bins in hostile_u32(),
        x in hostile_f64(),
    ) {
        if let Ok(mut u) = Uniform::new(lo, hi, bins) {
            prop_assert_eq!(u.bin_of(x).is_none(), !x.is_finite());
            check_discretize(&mut u, &[x])?;
        }
        if let Ok(mut d) = NonUniform::new(&[lo, mid, hi]) {
            prop_assert_eq!(d.bin_of(x).is_none(), !x.is_finite());
            check_discretize(&mut d, &[x])?;
        }
    }
}

#[test]
fn subnormal_ranges_reach_every_bin() {
    // bins / (hi - lo) overflows here; every bin must still be reachable
    let tiny = 5e-324;
    let mut u = Uniform::new(0.0, 4.0 * tiny, 4).unwrap();
    let syms: Vec<u32> = (0..=4)
        .map(|k| u.discretize_scalar(k as f64 * tiny).unwrap())
        .collect();
    assert_eq!(syms, [0, 1, 2, 3, 3]);
    let mut u = Uniform::new(-f64::MIN_POSITIVE, f64::MIN_POSITIVE, 2).unwrap();
    assert_eq!(u.discretize_scalar(-f64::MIN_POSITIVE / 2.0).unwrap(), 0);
    assert_eq!(u.discretize_scalar(f64::MIN_POSITIVE / 2.0).unwrap(), 1);
}

#[test]
fn quantiles_of_values_near_the_float_limits() {
    // the gap between the order statistics overflows: interpolation must still be finite
    let q = NonUniform::from_quantiles(&[-f64::MAX, f64::MAX], 4).unwrap();
    assert_eq!(q.alphabet_size(), 4);
    assert!(q.edges().iter().all(|e| e.is_finite()));
    assert_eq!(q.edges()[2], 0.0);
}

// ---------------------------------------------------------------- batch metrics (weight 16)

proptest! {
    #![proptest_config(cases(8192))]

    /// Batch functions on any symbols (u32::MAX included), any lengths.
    #[test]
    fn batch_metrics_any_symbols(
        x in prop::collection::vec(hostile_u32(), 0..12),
        y in prop::collection::vec(hostile_u32(), 0..12),
        z in prop::collection::vec(hostile_u32(), 0..12),
        mm in any::<bool>(),
    ) {
        let est = if mm { EntropyEstimator::MillerMadow } else { EntropyEstimator::PlugIn };
        let bound = |n: usize| (n.max(1) as f64).log2() + 1e-9;
        match entropy(&x) {
            Ok(h) => prop_assert!(h >= 0.0 && h <= bound(x.len())),
            Err(e) => prop_assert_eq!(e, MetricsError::Empty),
        }
        match entropy_with(&x, est) {
            Ok(h) => prop_assert!(h.is_finite() && h >= 0.0),
            Err(e) => prop_assert_eq!(e, MetricsError::Empty),
        }
        let same = x.len() == y.len() && !x.is_empty();
        for r in [joint_entropy(&x, &y), mutual_information(&x, &y)] {
            match r {
                Ok(v) => prop_assert!(same && v.is_finite() && v > -1e-9),
                Err(MetricsError::LengthMismatch { first, second }) => prop_assert_ne!(first, second),
                Err(MetricsError::Empty) => prop_assert!(x.is_empty()),
                Err(e) => prop_assert!(false, "unexpected {e}"),
            }
        }
        let all = same && x.len() == z.len();
        match conditional_mutual_information(&x, &y, &z) {
            Ok(v) => prop_assert!(all && v.is_finite() && v > -1e-9),
            Err(_) => prop_assert!(!all),
        }
        match (triple_entropies(&x, &y, &z, est), triple_metrics(&x, &y, &z, est)) {
            (Ok(_), Ok(m)) => {
                prop_assert!(all);
                prop_assert!(m.psi.is_finite() && m.bipredictability.is_finite());
            }
            (Err(a), Err(b)) => { prop_assert!(!all); prop_assert_eq!(a, b); }
            _ => prop_assert!(false, "triple_entropies and triple_metrics disagree"),
        }
    }
}

// ---------------------------------------------------------------- streaming (weight 16)

/// Alphabet sizes the estimator is asked for: dense marginals cost `4 · n` bytes each, so
/// sizes stay below 2^17 here; the huge ones are in `huge_alphabets_are_typed_errors`.
fn alphabet() -> impl Strategy<Value = u32> {
    prop_oneof![8 => 0..6u32, 1 => 0..(1u32 << 17)]
}

fn window() -> impl Strategy<Value = usize> {
    prop_oneof![
        16 => 0..40usize,
        1 => 65_000..66_000usize, // past the compact storage
        1 => Just(MAX_WINDOW + 1),
        1 => Just(usize::MAX),
    ]
}

proptest! {
    #![proptest_config(cases(2048))]

    /// Any configuration, then a stream of arbitrary symbols: out-of-range triples are counted
    /// rejections that leave the window (its samples and its metrics) exactly as it was; the
    /// accepted ones match a batch recomputation.
    #[test]
    fn windowed_any_config_any_symbols(
        n_s in alphabet(), n_a in alphabet(), n_sn in alphabet(), w in window(),
        cumulative in any::<bool>(),
        stream in prop::collection::vec((hostile_u32(), hostile_u32(), hostile_u32()), 0..40),
    ) {
        let built = if cumulative {
            WindowedEntropies::cumulative(n_s, n_a, n_sn)
        } else {
            WindowedEntropies::new(n_s, n_a, n_sn, w)
        };
        let mut est = match built {
            Ok(e) => e,
            Err(MetricsError::ZeroAlphabet { .. }) => {
                prop_assert!(n_s == 0 || n_a == 0 || n_sn == 0);
                return Ok(());
            }
            Err(MetricsError::ZeroWindow) => { prop_assert_eq!(w, 0); return Ok(()); }
            Err(MetricsError::WindowTooLong { window, max }) => {
                prop_assert!(window > max);
                return Ok(());
            }
            Err(MetricsError::AlphabetTooLarge { size, max, .. }) => {
                prop_assert!(size > max && [n_s, n_a, n_sn].iter().any(|&n| n > MAX_ALPHABET));
                return Ok(());
            }
            Err(e) => { prop_assert!(matches!(e, MetricsError::AlphabetOverflow { .. }), "{}", e); return Ok(()); }
        };
        let mut accepted: Vec<(u32, u32, u32)> = Vec::new();
        let mut rejected = 0;
        for &(s, a, sn) in &stream {
            let before = est.metrics(EntropyEstimator::MillerMadow);
            let before_samples: Vec<_> = est.samples().collect();
            match est.push(s, a, sn) {
                Ok(()) => {
                    prop_assert!(s < n_s && a < n_a && sn < n_sn);
                    accepted.push((s, a, sn));
                }
                Err(MetricsError::SymbolOutOfRange { symbol, alphabet, .. }) => {
                    prop_assert!(symbol >= alphabet);
                    rejected += 1;
                    prop_assert!(metrics_identical(&before, &est.metrics(EntropyEstimator::MillerMadow)));
                    prop_assert_eq!(before_samples, est.samples().collect::<Vec<_>>());
                }
                Err(e) => prop_assert!(false, "unexpected {e}"),
            }
        }
        prop_assert_eq!(est.rejected(), rejected);
        prop_assert_eq!(est.pushed(), accepted.len() as u64);
        let keep = if cumulative { accepted.len() } else { accepted.len().min(w) };
        let tail = &accepted[accepted.len() - keep..];
        prop_assert_eq!(est.len(), keep);
        if !tail.is_empty() {
            let s: Vec<u32> = tail.iter().map(|t| t.0).collect();
            let a: Vec<u32> = tail.iter().map(|t| t.1).collect();
            let sn: Vec<u32> = tail.iter().map(|t| t.2).collect();
            let b = triple_metrics(&s, &a, &sn, EntropyEstimator::PlugIn).unwrap();
            prop_assert!(metrics_eq(&b, &est.metrics(EntropyEstimator::PlugIn)));
        }
        est.clear();
        prop_assert!(est.is_empty());
        prop_assert_eq!(est.metrics(EntropyEstimator::PlugIn).psi, 0.0);
    }
}

proptest! {
    #![proptest_config(cases(24576))]

    /// A small estimator and a few pushes of arbitrary symbols: a rejection changes nothing.
    #[test]
    fn few_pushes_small_window(
        k in 1..5u32, w in 1..6usize,
        stream in prop::collection::vec((hostile_u32(), hostile_u32(), hostile_u32()), 1..5),
    ) {
        let mut est = WindowedEntropies::new(k, k, k, w).unwrap();
        for (s, a, sn) in stream {
            let before = est.metrics(EntropyEstimator::PlugIn);
            let len = est.len();
            match est.push(s, a, sn) {
                Ok(()) => prop_assert_eq!(est.len(), (len + 1).min(w)),
                Err(_) => {
                    prop_assert!(s >= k || a >= k || sn >= k);
                    prop_assert!(metrics_identical(&before, &est.metrics(EntropyEstimator::PlugIn)));
                    prop_assert_eq!(est.len(), len);
                }
            }
        }
    }
}

#[test]
fn huge_alphabets_are_typed_errors() {
    for (n, w) in [(1 << 24, 100), (1 << 24, MAX_WINDOW), (1 << 22, 1 << 20)] {
        assert!(matches!(
            WindowedEntropies::new(n, n, n, w),
            Err(MetricsError::AlphabetOverflow { .. })
        ));
    }
    assert!(matches!(
        WindowedEntropies::cumulative(1 << 24, 1 << 24, 1 << 24),
        Err(MetricsError::AlphabetOverflow { .. })
    ));
    // one huge alphabet alone: its dense marginal counters would ask for gigabytes
    for (n_s, n_a, n_sn) in [(u32::MAX, 1, 1), (1, MAX_ALPHABET + 1, 1), (1, 1, u32::MAX)] {
        for built in [
            WindowedEntropies::new(n_s, n_a, n_sn, 100),
            WindowedEntropies::cumulative(n_s, n_a, n_sn),
        ] {
            assert!(matches!(
                built,
                Err(MetricsError::AlphabetTooLarge { size, max: MAX_ALPHABET, .. }) if size > MAX_ALPHABET
            ));
        }
    }
    // the bound itself is accepted
    assert!(WindowedEntropies::new(MAX_ALPHABET, 1, 1, 100).is_ok());
}

// ---------------------------------------------------------------- twin channel (weight 16)

fn spec(lag: usize, window: usize, s: Vec<usize>, a: Vec<usize>) -> ChannelSpec {
    ChannelSpec {
        name: "h".into(),
        s_features: s,
        a_features: a,
        lag,
        window,
        estimator: EntropyEstimator::MillerMadow,
    }
}

/// A twin of one channel (lag 1, S and A one feature each, both binned by `edges`) at `dt`.
fn scalar_twin(window: usize, edges: Vec<f64>, dt: f64) -> Twin {
    let ch = TwinChannel::from_edges(
        spec(1, window, vec![0], vec![0]),
        vec![edges.clone()],
        vec![edges],
    )
    .unwrap();
    Twin::new(vec![ch], dt)
}

proptest! {
    #![proptest_config(cases(1024))]

    /// Channel construction with any spec and edges, then cycles of any values and lengths:
    /// a rejected or failed cycle never removes a triple from the window.
    #[test]
    fn channel_any_spec_any_cycle(
        lag in hostile_usize(), w in prop_oneof![4 => 0..20usize, 1 => hostile_usize()],
        s_feat in prop::collection::vec(hostile_usize(), 0..3),
        a_feat in prop::collection::vec(hostile_usize(), 0..3),
        s_edges in prop::collection::vec(vec_f64(5), 0..3),
        a_edges in prop::collection::vec(vec_f64(5), 0..3),
        sorted in any::<bool>(),
        cycles in prop::collection::vec((vec_f64(4), vec_f64(4)), 0..24),
    ) {
        let fix = |mut e: Vec<Vec<f64>>| {
            if sorted {
                for v in &mut e {
                    v.retain(|x| x.is_finite());
                    v.sort_by(f64::total_cmp);
                    v.dedup();
                }
            }
            e
        };
        let (s_edges, a_edges) = (fix(s_edges), fix(a_edges));
        let sp = spec(lag, w, s_feat.clone(), a_feat.clone());
        let mut ch = match TwinChannel::from_edges(sp, s_edges, a_edges) {
            Ok(ch) => ch,
            Err(e) => { prop_assert!(e.to_string().contains("'h'")); return Ok(()); }
        };
        prop_assert!(lag >= 1 && w >= 1);
        for (x, u) in &cycles {
            let before: Vec<_> = ch.estimator().samples().collect();
            let m_before = ch.metrics();
            let rejected = ch.rejected();
            match ch.observe(x, u) {
                Ok(true) => {
                    let after: Vec<_> = ch.estimator().samples().collect();
                    // one new triple, the oldest evicted once full
                    prop_assert_eq!(after.len(), (before.len() + 1).min(w));
                    prop_assert_eq!(&after[..after.len() - 1], &before[before.len() + 1 - after.len()..]);
                }
                Ok(false) | Err(_) => {
                    prop_assert_eq!(before, ch.estimator().samples().collect::<Vec<_>>());
                    prop_assert!(metrics_identical(&m_before, &ch.metrics()));
                    let bad = s_feat.iter().map(|&i| x.get(i)).chain(a_feat.iter().map(|&i| u.get(i)))
                        .any(|v| v.is_none_or(|v| !v.is_finite()));
                    if bad { prop_assert_eq!(ch.rejected(), rejected + 1); }
                }
            }
        }
        let m = ch.metrics();
        prop_assert!(m.psi.is_finite() && m.memory.is_finite());
    }
}

// ---------------------------------------------------------------- baseline and detector (weight 12)

/// A small learned baseline to corrupt.
fn learned_baseline() -> &'static Baseline {
    static B: OnceLock<Baseline> = OnceLock::new();
    B.get_or_init(|| {
        let edges = vec![-1.0, -0.3, 0.3, 1.0];
        let mut twin = scalar_twin(20, edges, 0.01);
        twin.start_learning();
        for run in 0..2 {
            for k in 0..400 {
                let e = ((k + 31 * run) as f64 * 0.37).sin();
                twin.push(k as f64 * 0.01, &[e], &[-0.8 * e]).unwrap();
            }
            twin.end_run();
        }
        twin.finish_learning(0.5).unwrap().clone()
    })
}

/// Alphabets for the learner (its frozen distribution keeps a dense `|S'|` vector, cloned
/// per run).
fn small_alphabet() -> impl Strategy<Value = u32> {
    prop_oneof![16 => 0..6u32, 1 => 0..(1u32 << 17)]
}

fn any_metrics() -> impl Strategy<Value = EntanglementMetrics> {
    (
        hostile_u32(),
        hostile_f64(),
        hostile_f64(),
        hostile_f64(),
        hostile_f64(),
    )
        .prop_map(|(n, psi, asym, mem, h)| EntanglementMetrics {
            n: n as u64 % 40,
            entropies: Entropies {
                h_s: h,
                ..Entropies::default()
            },
            psi,
            asymmetry: asym,
            memory: mem,
            bipredictability: psi / 3.0,
        })
}

proptest! {
    #![proptest_config(cases(512))]

    /// A learner over any layout, fed any triples and metrics, finished with any smoothing.
    #[test]
    fn learner_any_layout_any_data(
        window in hostile_usize(), n_s in small_alphabet(), n_a in small_alphabet(),
        data in prop::collection::vec((prop::option::of((hostile_u32(), hostile_u32(), hostile_u32())), any_metrics()), 0..60),
        channel in 0..3usize, alpha in hostile_f64(),
    ) {
        let layout = ChannelLayout {
            name: "h".into(), lag: 1, window, n_s, n_a, s_edges: vec![], a_edges: vec![],
        };
        let valid = layout.validate().is_ok();
        let mut l = BaselineLearner::new(vec![layout], 0.01);
        for (triple, m) in &data {
            match l.observe(channel, *triple, m) {
                Ok(()) => prop_assert!(channel == 0 && (valid || triple.is_none())),
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
            if triple.is_some_and(|t| t.0 == 3) { l.end_run(); }
        }
        match l.finish(alpha) {
            Ok(b) => {
                prop_assert!(valid && alpha.is_finite() && alpha > 0.0);
                prop_assert_eq!(b.channels.len(), 1);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// A detector over a corrupted baseline (any window, spreads, thresholds, settings), fed
    /// any observations: it answers every cycle.
    #[test]
    fn detector_any_baseline_any_observation(
        window in 0..50usize,
        stat in (hostile_f64(), hostile_f64()),
        threshold in prop::option::of(hostile_f64()),
        cfg in (hostile_f64(), hostile_f64(), hostile_f64()),
        obs in prop::collection::vec((hostile_f64(), any_metrics(), prop::option::of((hostile_u32(), hostile_u32(), hostile_u32()))), 0..40),
    ) {
        let mut b = learned_baseline().channels[0].clone();
        b.window = window;
        for s in &mut b.stats { s.mean = stat.0; s.std = stat.1; }
        for row in &mut b.thresholds { for t in row.iter_mut() { *t = threshold; } }
        let config = DetectorSettings { cusum_drift: cfg.0, clear_after_s: cfg.1, evolve_rate: cfg.2 };
        let mut d = Detector::new(0, b, 0.01, config);
        for (t, m, triple) in obs {
            let dev = d.observe(&Observation { time_s: t, metrics: m, triple });
            if let Some(dev) = dev {
                prop_assert!(d.alarm());
                prop_assert_eq!(dev.channel, 0);
            }
            prop_assert!(d.active().len() <= 27);
        }
    }
}

// ---------------------------------------------------------------- the twin (weight 8)

proptest! {
    #![proptest_config(cases(512))]

    /// The push API with any inputs, and the lifecycle calls in any order.
    #[test]
    fn twin_any_push_any_lifecycle(
        steps in prop::collection::vec((0..8u8, hostile_f64(), vec_f64(3), vec_f64(3)), 0..60),
        shuffles in prop_oneof![4 => 0..40usize, 1 => hostile_usize()],
    ) {
        let edges = vec![-1.0, 0.0, 1.0];
        let ch = TwinChannel::from_edges(spec(2, 8, vec![0, 1], vec![0]), vec![edges.clone(), edges.clone()], vec![edges]).unwrap();
        let mut twin = Twin::new(vec![ch], 0.01);
        for (op, t, x, u) in steps {
            match op {
                0 => twin.start_learning(),
                1 => { let _ = twin.finish_learning(t); }
                2 => { let _ = twin.start_calibration(); }
                3 => { let _ = twin.finish_calibration(t); }
                4 => twin.end_run(),
                5 => { let _ = twin.set_baseline(learned_baseline().clone()); }
                _ => {
                    let before: Vec<_> = twin.channels()[0].estimator().samples().collect();
                    let ok = x.len() >= 2 && !u.is_empty();
                    match twin.push(t, &x, &u) {
                        Ok(r) => {
                            prop_assert!(ok);
                            prop_assert_eq!(r.metrics.len(), 1);
                            prop_assert_eq!(r.signals.len(), 1);
                        }
                        Err(e) => {
                            // a learned but uncalibrated twin refuses to monitor
                            let uncalibrated = matches!(e, TwinError::Uncalibrated)
                                && twin.mode() == Mode::Monitoring
                                && !twin.is_calibrated();
                            prop_assert!(!ok || uncalibrated, "{e}");
                            prop_assert_eq!(before, twin.channels()[0].estimator().samples().collect::<Vec<_>>());
                        }
                    }
                }
            }
        }
        // the degeneracy check with any number of shuffles: bounded, or a typed error
        match twin.health(shuffles, 1) {
            Ok(h) => {
                prop_assert!((1..=MAX_SHUFFLES).contains(&shuffles));
                prop_assert!(h.len() <= 1);
                for c in &h {
                    prop_assert!(c.null_p95.is_finite() && c.i_a_s_next_given_s.is_finite());
                }
            }
            Err(HealthError::Shuffles(n)) => {
                prop_assert_eq!(n, shuffles);
                prop_assert!(shuffles == 0 || shuffles > MAX_SHUFFLES);
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

// ---------------------------------------------------------------- adaptation (weight 16)

fn any_parameter() -> impl Strategy<Value = Parameter> {
    prop_oneof![
        Just(Parameter::PredictionHorizon),
        Just(Parameter::InputBoundScale),
        Just(Parameter::DragCoefficient),
        Just(Parameter::SamplingTime),
        Just(Parameter::EstimatorNoiseScale),
        Just(Parameter::StateWeightScale),
        Just(Parameter::InputWeightScale),
    ]
}

fn any_spec() -> impl Strategy<Value = ParameterSpec> {
    (
        any_parameter(),
        hostile_f64(),
        hostile_f64(),
        hostile_f64(),
        hostile_f64(),
    )
        .prop_map(
            |(parameter, nominal, min, max, max_rate_per_s)| ParameterSpec {
                parameter,
                nominal,
                min,
                max,
                max_rate_per_s,
            },
        )
}

proptest! {
    #![proptest_config(cases(8192))]

    /// A bounded parameter from any envelope, stepped toward any target over any time step,
    /// never leaves its envelope.
    #[test]
    fn bounded_parameter_any_spec_any_step(
        spec in any_spec(), steps in prop::collection::vec((hostile_f64(), hostile_f64()), 0..6),
    ) {
        match BoundedParameter::new(spec) {
            Ok(mut p) => {
                for (target, dt) in steps {
                    let v = p.step_toward(target, dt);
                    prop_assert!(v >= spec.min && v <= spec.max, "{v} outside [{}, {}]", spec.min, spec.max);
                    let v = p.relax(dt);
                    prop_assert!(v >= spec.min && v <= spec.max);
                }
            }
            Err(e) => prop_assert!(e.to_string().contains(spec.parameter.name())),
        }
    }
}

proptest! {
    #![proptest_config(cases(512))]

    /// The feedback stage from any envelopes and settings, updated with any signals.
    #[test]
    fn feedback_any_settings_any_signals(
        specs in prop::collection::vec(any_spec(), 0..3),
        settings in (hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), 0..4usize),
        signals in prop::collection::vec((hostile_f64(), hostile_f64(), any::<bool>(), any_metrics(), any_metrics()), 0..12),
    ) {
        let s = FeedbackSettings {
            hold_s: settings.0, pinned_alert_s: settings.1, clamp_alert_fraction: settings.2,
            unhandled_alarm_s: settings.3, change_tolerance: settings.4, alert_capacity: settings.5,
            update_every: settings.5 as u32,
        };
        let mut fb = match Feedback::new(&specs, s) {
            Ok(fb) => fb,
            Err(e) => { prop_assert!(!e.to_string().is_empty()); return Ok(()); }
        };
        let mut policy = PaperPolicy::new(PaperSettings::default()).unwrap();
        let mut out = Vec::new();
        for (t, dt, alarm, current, baseline) in signals {
            let sig = TwinSignal { time_s: t, channel: 0, current, baseline, alarm, cause: alarm.then_some(Cause::Unknown), crossings: infotwin::signal::Crossings::NONE };
            fb.update(t, dt, &[sig], &mut policy, &mut out);
            for st in fb.states() {
                prop_assert!(st.value >= st.spec.min && st.value <= st.spec.max);
            }
        }
        for a in &out {
            prop_assert!(a.value.is_finite());
        }
    }
}

// ---------------------------------------------------------------- models, Kalman, MPC (weight 4)

fn small_matrix(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        3 => prop::collection::vec(-2.0..2.0f64, n),
        1 => prop::collection::vec(hostile_f64(), n),
        1 => prop::collection::vec(hostile_f64(), 0..n + 2),
    ]
}

proptest! {
    #![proptest_config(cases(512))]

    /// Models, the matrix exponential and the Riccati solver with any dimensions (overflowing
    /// products included) and any entries.
    #[test]
    fn models_any_dims_any_matrices(
        nx in hostile_usize(), nu in hostile_usize(), a in small_matrix(4), b in small_matrix(2),
        ts in hostile_f64(), drag in hostile_f64(),
    ) {
        if let Ok(m) = LinearModel::new(nx, nu, &a, &b, ts) {
            prop_assert!(m.nx() * m.nx() == a.len() && ts > 0.0);
            let mut next = vec![0.0; m.nx()];
            m.step(&a[..m.nx()], &b[..m.nu()], &mut next);
            m.step(&[], &[], &mut next); // short slices: ignored
        }
        if let Ok(c) = ContinuousModel::new(nx, nu, &a, &b) {
            let _ = c.discretize(ts);
            if let Ok(c) = c.clone().with_drag_sensitivity(&a, drag) {
                let _ = c.discretize(ts);
            }
        }
        let _ = expm(&a, nx);
        let q = vec![1.0; nx.min(4)];
        let _ = dare(&a, &b, &a, &q, nx, nu, &RiccatiSettings::default());
    }

    /// Kalman filter construction and updates with any matrices, measurements, actions and
    /// time steps.
    #[test]
    fn kalman_any_config_any_update(
        a in small_matrix(4), c in small_matrix(2), ny in hostile_usize(),
        q in small_matrix(2), r in small_matrix(1), p0 in small_matrix(2), scale in hostile_f64(),
        updates in prop::collection::vec((vec_f64(2), vec_f64(2), hostile_f64()), 0..10),
    ) {
        let model = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.0, 0.1], 0.1).unwrap();
        let cont = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0]).unwrap();
        for builder in [
            KalmanFilter::builder(model, &c, ny),
            KalmanFilter::builder_continuous(cont, 0.1, &c, ny),
        ] {
            let built = builder.process_noise(&q).measurement_noise(&r)
                .initial_covariance(&p0).initial_state(&a[..a.len().min(2)]).noise_scale(scale).build();
            let mut kf = match built {
                Ok(kf) => kf,
                Err(e) => { prop_assert!(!e.to_string().is_empty()); continue; }
            };
            let mut x = vec![0.0; 2];
            for (y, u, dt) in &updates {
                let before = kf.state().to_vec();
                match kf.update(y, u, *dt, &mut x) {
                    Ok(()) => prop_assert!(y.len() == kf.measurement_dim() && u.len() == 1),
                    Err(e) => {
                        prop_assert!(!e.to_string().is_empty());
                        if y.len() != kf.measurement_dim() || u.len() != 1 {
                            prop_assert_eq!(&before, kf.state()); // nothing changes
                        }
                    }
                }
                let _ = kf.set_noise_scale(*dt);
            }
            let _ = kf.reset(&a, &p0);
        }
    }

    /// The MPC from any horizon, bounds and weights; then solves and adjustments with any
    /// values.
    #[test]
    fn mpc_any_config_any_cycle(
        horizon in prop_oneof![3 => 0..12usize, 1 => hostile_usize()],
        lo in hostile_f64(), hi in hostile_f64(), qw in small_matrix(2), rw in small_matrix(1),
        tol in hostile_f64(), x_lo in small_matrix(2),
        cycles in prop::collection::vec((vec_f64(3), vec_f64(3), any_parameter(), hostile_f64()), 0..4),
    ) {
        let model = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.005, 0.1], 0.1).unwrap();
        let x_hi: Vec<f64> = x_lo.iter().map(|v| v + 1.0).collect();
        let built = LinearMpc::builder(model)
            .horizon(horizon).input_bounds(&[lo], &[hi]).state_weight(&qw).input_weight(&rw)
            .solver_tolerance(if tol > 0.0 && tol < 1.0 { tol } else { 1e-8 })
            .state_bounds(&x_lo, &x_hi)
            .build();
        let mut mpc = match built {
            Ok(m) => m,
            Err(e) => { prop_assert!(!e.to_string().is_empty()); return Ok(()); }
        };
        let mut u = [0.0];
        for (x, r, p, v) in cycles {
            let before = u;
            match mpc.compute(&x, &r, &mut u) {
                Ok(_) => prop_assert!(u[0].is_finite()),
                Err(e) => {
                    prop_assert!(!e.to_string().is_empty());
                    prop_assert_eq!(before, u);
                }
            }
            let _ = mpc.apply(&Adjustment { parameter: p, value: v });
        }
    }
}

#[test]
fn overflowing_dimensions_are_typed_errors() {
    for (nx, nu) in [(usize::MAX, 1), (1 << 32, 1 << 32), (usize::MAX / 2 + 1, 2)] {
        let e = LinearModel::new(nx, nu, &[], &[], 0.1).unwrap_err();
        assert!(e.to_string().contains("too large"), "{e}");
        assert!(ContinuousModel::new(nx, nu, &[], &[]).is_err());
        assert!(expm(&[], nx).is_err());
        assert!(dare(&[], &[], &[], &[], nx, nu, &RiccatiSettings::default()).is_err());
    }
    let model = LinearModel::new(2, 1, &[1.0, 0.0, 0.0, 1.0], &[1.0, 0.0], 0.1).unwrap();
    let e = KalmanFilter::builder(model, &[], usize::MAX)
        .build()
        .unwrap_err();
    assert!(e.to_string().contains("too large"), "{e}");
}

#[test]
fn extreme_lags_and_zero_windows_are_typed_errors() {
    let edges = vec![vec![0.0, 1.0]];
    for lag in [0, usize::MAX, infotwin::twin::MAX_LAG + 1] {
        let e = TwinChannel::from_edges(
            spec(lag, 10, vec![0], vec![0]),
            edges.clone(),
            edges.clone(),
        )
        .unwrap_err();
        assert!(e.to_string().contains(&format!("lag = {lag}")), "{e}");
    }
    // a baseline whose window was corrupted to 0 (e.g. a hand-edited file): the detector
    // still answers
    let mut b = learned_baseline().channels[0].clone();
    b.window = 0;
    let mut d = Detector::new(0, b, 0.01, DetectorSettings::default());
    for k in 0..10u32 {
        d.observe(&Observation {
            time_s: k as f64,
            metrics: EntanglementMetrics::default(),
            triple: Some((k % 3, 0, 1)),
        });
    }
    assert!(d.statistics().iter().flatten().any(|v| v.is_finite()));
    // and one corrupted to more than any channel can have: rings are clamped, not allocated
    let mut b = learned_baseline().channels[0].clone();
    b.window = usize::MAX;
    let mut d = Detector::new(0, b, 0.01, DetectorSettings::default());
    let obs = Observation {
        time_s: 0.0,
        metrics: EntanglementMetrics::default(),
        triple: Some((0, 0, 0)),
    };
    assert!(d.observe(&obs).is_none());
}

// ---------------------------------------------------------------- the panics of issue 12

/// `runner::stats::quantile_sorted(&[], q)` clamped the rank with inverted bounds
/// (`usize::clamp(1, 0)`, a panic); a NaN or out-of-range `q` was silently clamped.
#[test]
fn quantile_sorted_of_an_empty_sample_is_none() {
    for q in [0.0, 0.5, 1.0, f64::NAN, -1.0, 2.0, f64::INFINITY] {
        assert_eq!(quantile_sorted(&[], q), None, "q = {q}");
    }
    assert_eq!(median_p99(&mut []), None);
    for q in [f64::NAN, -0.01, 1.01, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(quantile_sorted(&[1.0, 2.0], q), None, "q = {q}");
    }
    assert_eq!(quantile_sorted(&[1.0, 2.0], 0.0), Some(1.0));
    assert_eq!(quantile_sorted(&[1.0, 2.0], 0.5), Some(1.5));
    assert_eq!(quantile_sorted(&[1.0, 2.0], 1.0), Some(2.0));
}

/// `NonUniform::bin_of(NaN)` underflowed `k − 1` (a panic in debug, the last bin in release)
/// and `Uniform::bin_of(NaN)` answered bin 0: NaN and ±∞ never get a bin, through any entry.
#[test]
fn nan_into_a_discretizer_never_gets_a_bin() {
    let mut u = Uniform::new(-1.0, 1.0, 4).unwrap();
    let mut e = NonUniform::new(&[-1.0, 0.0, 1.0]).unwrap();
    let bad = [f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    for x in bad {
        assert_eq!(u.bin_of(x), None, "{x}");
        assert_eq!(e.bin_of(x), None, "{x}");
        for d in [&mut u as &mut dyn Discretizer, &mut e] {
            let mut placed = 0;
            assert!(matches!(
                d.locate(&[x], &mut |_| placed += 1),
                Err(DiscretizeError::NonFinite { index: 0, .. })
            ));
            assert_eq!(placed, 0);
            assert!(matches!(
                d.discretize(&[x]),
                Err(DiscretizeError::NonFinite { index: 0, .. })
            ));
        }
    }
    for d in [&u as &dyn Discretizer, &e] {
        assert_eq!(d.counters().rejected_non_finite, bad.len() as u64);
        assert_eq!(d.counters().accepted, 0);
    }
    // in a composite, the index names the value of the whole sample
    let mut c = Composite::new(vec![Box::new(u), Box::new(e)]).unwrap();
    assert!(matches!(
        c.locate(&[0.5, f64::NAN], &mut |_| {}),
        Err(DiscretizeError::NonFinite { index: 1, .. })
    ));
    assert!(c.discretize(&[0.5, f64::NAN]).is_err());
    assert_eq!(c.counters().rejected_non_finite, 1);
}

/// `Discretizer::locate(&[], …)` indexed `x[0]` out of bounds: a wrong length is an error.
#[test]
fn locate_of_an_empty_sample_is_an_error() {
    let u = Uniform::new(0.0, 1.0, 3).unwrap();
    let e = NonUniform::new(&[0.0, 1.0]).unwrap();
    let c = Composite::new(vec![Box::new(u.clone()), Box::new(e.clone())]).unwrap();
    for (d, dim) in [
        (&u as &dyn Discretizer, 1),
        (&e as &dyn Discretizer, 1),
        (&c as &dyn Discretizer, 2),
    ] {
        for x in [&[][..], &[0.5, 0.5, 0.5][..]] {
            let mut placed = 0;
            assert_eq!(
                d.locate(x, &mut |_| placed += 1),
                Err(DiscretizeError::DimensionMismatch {
                    expected: dim,
                    got: x.len()
                })
            );
            assert_eq!(placed, 0);
        }
    }
}

/// A foreign discretizer that misbehaves: a dimension it announces (and may change later), a
/// symbol it answers (possibly outside its alphabet).
struct Faulty {
    dim: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    symbol: u32,
    counters: BinCounters,
}

impl Discretizer for Faulty {
    fn dim(&self) -> usize {
        self.dim.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn alphabet_size(&self) -> u32 {
        2
    }
    fn locate(&self, _: &[f64], _: &mut dyn FnMut(Placement)) -> Result<u32, DiscretizeError> {
        Ok(self.symbol)
    }
    fn counters(&self) -> &BinCounters {
        &self.counters
    }
    fn counters_mut(&mut self) -> &mut BinCounters {
        &mut self.counters
    }
}

/// A composite over faulty parts refuses rather than slicing out of bounds, overflowing its
/// dimension or packing a symbol outside the alphabet.
#[test]
fn composite_of_faulty_parts_refuses() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    let faulty = |dim: &Arc<AtomicUsize>, symbol| {
        Box::new(Faulty {
            dim: Arc::clone(dim),
            symbol,
            counters: BinCounters::default(),
        }) as Box<dyn Discretizer + Send + Sync>
    };
    let huge = Arc::new(AtomicUsize::new(usize::MAX));
    assert_eq!(
        Composite::new(vec![faulty(&huge, 0), faulty(&huge, 0)]).unwrap_err(),
        DiscretizeError::DimensionOverflow
    );
    let one = Arc::new(AtomicUsize::new(1));
    let mut c = Composite::new(vec![faulty(&one, 1), faulty(&one, 2)]).unwrap();
    assert_eq!(
        c.discretize(&[0.0, 0.0]),
        Err(DiscretizeError::PartSymbolOutOfRange {
            symbol: 2,
            alphabet: 2
        })
    );
    assert_eq!(c.counters().accepted, 0);
    // the parts grow after construction: their slices no longer fit the sample
    one.store(5, Ordering::Relaxed);
    assert!(matches!(
        c.locate(&[0.0, 0.0], &mut |_| {}),
        Err(DiscretizeError::DimensionMismatch { .. })
    ));
}

/// `Twin::health(usize::MAX, _)` overflowed the capacity of the shuffled null sample.
#[test]
fn twin_health_with_huge_shuffles_is_an_error() {
    let edges = vec![-1.0, 0.0, 1.0];
    let mut twin = scalar_twin(16, edges, 0.01);
    for k in 0..40 {
        let x = (k as f64 * 0.7).sin();
        twin.push(k as f64 * 0.01, &[x], &[-x]).unwrap();
    }
    for shuffles in [usize::MAX, MAX_SHUFFLES + 1, 0] {
        assert_eq!(
            twin.health(shuffles, 7),
            Err(HealthError::Shuffles(shuffles))
        );
        assert_eq!(
            channel_health(0, &twin.channels()[0], shuffles, 7),
            Err(HealthError::Shuffles(shuffles))
        );
        let w = health_warnings(&twin, shuffles, 7);
        assert_eq!(w.len(), 1);
        assert!(w[0].contains(&format!("shuffles = {shuffles}")), "{w:?}");
    }
    assert_eq!(twin.health(8, 7).unwrap().len(), 1);
}

/// `InnovationCusum::new` with a huge `dim` allocated `dim` CUSUMs without bound and
/// overflowed `m · m` in debug.
#[test]
fn innovation_cusum_with_a_huge_dim_is_an_error() {
    for dim in [
        usize::MAX,
        usize::MAX / 2 + 1,
        1usize << 32,
        MAX_INNOVATION_DIM + 1,
        0,
    ] {
        match InnovationCusum::new(dim, 0.5, 5.0, 0.5, 5.0) {
            Err(ClassicalError::Invalid { what, value, .. }) => {
                assert_eq!(what, "innovation dimension");
                assert_eq!(value, dim as f64);
            }
            other => panic!("dim {dim}: {other:?}"),
        }
    }
    // the largest accepted: an identity covariance whitens to the innovation itself
    let m = MAX_INNOVATION_DIM;
    let mut b = InnovationCusum::new(m, 0.5, 5.0, 0.5, 5.0).unwrap();
    let mut s = vec![0.0; m * m];
    for i in 0..m {
        s[i * m + i] = 1.0;
    }
    let nu: Vec<f64> = (0..m).map(|i| (i % 3) as f64 * 0.1).collect();
    b.update(&nu, &s);
    assert_eq!(b.rejected(), 0);
    assert_eq!(b.whitened(), &nu[..]);
    b.update(&nu, &s[1..]);
    assert_eq!(b.rejected(), 1);
}

// ---------------------------------------------------------------- classical detectors

fn any_cusum_config() -> impl Strategy<Value = CusumSettings> {
    (hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64()).prop_map(
        |(mean, std, drift, threshold)| CusumSettings {
            mean,
            std,
            drift,
            threshold,
        },
    )
}

/// The ranges of a CUSUM's settings, written out here rather than taken from `validate`.
fn cusum_config_ok(c: &CusumSettings) -> bool {
    c.mean.is_finite()
        && c.std.is_finite()
        && c.std > 0.0
        && c.drift.is_finite()
        && c.drift >= 0.0
        && c.threshold > 0.0
}

/// A covariance for an innovation bank: diagonal (any entries), or arbitrary entries of any
/// length.
fn any_covariance() -> impl Strategy<Value = (Vec<f64>, bool)> {
    prop_oneof![
        2 => prop::collection::vec(hostile_f64(), 0..4).prop_map(|d| (d, true)),
        1 => prop::collection::vec(hostile_f64(), 0..17).prop_map(|s| (s, false)),
    ]
}

proptest! {
    #![proptest_config(cases(1024))]

    /// A CUSUM from any settings (or fitted on any sample), fed any values: non-finite values
    /// are counted rejections, the sums stay in `[0, ∞]`.
    #[test]
    fn cusum_any_config_any_values(
        cfg in any_cusum_config(), xs in vec_f64(24), upper in any::<bool>(),
        fit in vec_f64(12), drift in hostile_f64(),
    ) {
        match Cusum::new(cfg) {
            Ok(mut c) => {
                prop_assert!(cusum_config_ok(&cfg));
                let mut alarms = 0;
                for &x in &xs {
                    let before = (c.statistic(), c.rejected());
                    let alarm = if upper { c.update_upper(x) } else { c.update(x) };
                    if x.is_finite() {
                        prop_assert_eq!(c.rejected(), before.1);
                    } else {
                        prop_assert!(!alarm);
                        prop_assert_eq!((c.statistic(), c.rejected()), (before.0, before.1 + 1));
                    }
                    alarms += alarm as u64;
                    prop_assert!(c.statistic() >= 0.0, "{}", c.statistic());
                }
                prop_assert_eq!(c.alarms(), alarms);
                prop_assert_eq!(c.rejected(), xs.iter().filter(|x| !x.is_finite()).count() as u64);
            }
            Err(ClassicalError::Invalid { .. }) => prop_assert!(!cusum_config_ok(&cfg)),
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
        let finite: Vec<f64> = fit.iter().copied().filter(|v| v.is_finite()).collect();
        match CusumSettings::fit(&fit, drift) {
            Ok(c) => {
                prop_assert!(cusum_config_ok(&c) && c.threshold == f64::INFINITY);
                let (lo, hi) = finite.iter().fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
                prop_assert!(c.mean >= lo && c.mean <= hi);
            }
            Err(ClassicalError::Empty { .. }) => prop_assert!(finite.is_empty()),
            Err(ClassicalError::Invalid { .. }) => {}
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    /// An innovation bank of any dimension, fed innovations and covariances of any lengths and
    /// values: a refused update is counted and changes nothing; with a diagonal covariance the
    /// whitened innovation is `ν_i / √S_ii`, computed here.
    #[test]
    fn innovation_cusum_any_dim_any_update(
        dim in prop_oneof![4 => 0..4usize, 1 => hostile_usize()],
        settings in (hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64()),
        updates in prop::collection::vec((vec_f64(4), any_covariance()), 0..12),
    ) {
        let built = InnovationCusum::new(dim, settings.0, settings.1, settings.2, settings.3);
        let mut b = match built {
            Ok(b) => b,
            Err(ClassicalError::Invalid { .. }) => return Ok(()),
            Err(e) => { prop_assert!(false, "unexpected {e}"); return Ok(()); }
        };
        prop_assert!((1..=MAX_INNOVATION_DIM).contains(&dim));
        for (nu, (entries, diagonal)) in updates {
            let s: Vec<f64> = if diagonal {
                let m = entries.len();
                (0..m * m).map(|k| if k % (m + 1) == 0 { entries[k / (m + 1)] } else { 0.0 }).collect()
            } else {
                entries.clone()
            };
            let before = (b.whitened().to_vec(), b.rejected(), b.alarms());
            b.update(&nu, &s);
            let expected: Option<Vec<f64>> = (diagonal && nu.len() == dim && entries.len() == dim
                && entries.iter().all(|d| d.is_finite() && *d > 0.0))
                .then(|| nu.iter().zip(&entries).map(|(v, d)| v / d.sqrt()).collect());
            let usable = expected.as_ref().is_some_and(|w| {
                w.iter().map(|v| v * v).sum::<f64>().is_finite()
            });
            if b.rejected() == before.1 {
                // accepted: lengths right, everything finite
                prop_assert!(nu.len() == dim && s.len() == dim * dim);
                prop_assert!(nu.iter().chain(&s).all(|v| v.is_finite()));
                if let (true, Some(w)) = (usable, &expected) {
                    for (got, want) in b.whitened().iter().zip(w) {
                        prop_assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
                    }
                }
            } else {
                prop_assert_eq!(b.rejected(), before.1 + 1);
                prop_assert!(!usable, "a diagonal SPD update was refused: {:?} {:?}", nu, entries);
                prop_assert_eq!(b.whitened(), &before.0[..]);
                prop_assert_eq!(b.alarms(), before.2);
            }
            prop_assert!(b.statistic() >= 0.0);
        }
    }

    /// Threshold calibration (Gumbel fit and bisection) from any runs, blocks, rates, steps and
    /// brackets: a typed error or a threshold inside the bracket.
    #[test]
    fn calibration_any_inputs(
        runs in prop::collection::vec(vec_f64(30), 0..4), block in hostile_usize(),
        dt in hostile_f64(), rate in hostile_f64(), q in hostile_f64(),
        lo in hostile_f64(), hi in hostile_f64(), max_alarms in 0..4u64,
    ) {
        let maxima: Vec<f64> = runs.iter().flatten().copied().collect();
        let finite: Vec<f64> = maxima.iter().copied().filter(|v| v.is_finite()).collect();
        match gumbel_level(&maxima, q) {
            Some(level) => {
                prop_assert!(finite.len() >= 5 && q > 0.0 && q < 1.0);
                let top = finite.iter().copied().fold(f64::MIN, f64::max);
                prop_assert!(level >= top, "{level} < {top}");
            }
            None => prop_assert!(finite.len() < 5 || !(q > 0.0 && q < 1.0)),
        }
        match calibrate_gumbel(&runs, block, dt, rate) {
            Ok(h) => prop_assert!(!h.is_nan() && block >= 1 && dt > 0.0 && rate > 0.0),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        // alarms(h): values above h, non-increasing in h
        let count = |h: f64| finite.iter().filter(|&&v| v > h).count() as u64;
        match calibrate_threshold(count, max_alarms, lo, hi) {
            Ok(h) => prop_assert!(h.is_finite() && h >= lo && h <= hi, "{h} outside [{lo}, {hi}]"),
            Err(ClassicalError::Invalid { .. }) => {
                prop_assert!(!(lo.is_finite() && lo > 0.0 && hi.is_finite() && hi > lo));
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

// ---------------------------------------------------------------- run statistics, report helpers

proptest! {
    #![proptest_config(cases(1024))]

    /// The run statistics (`runner::stats`) and the report's percentiles, tracking statistics
    /// and time-series log on any samples, quantiles, lengths and decimals.
    #[test]
    fn run_statistics_any_sample(
        sample in vec_f64(20), q in prop_oneof![2 => 0.0..=1.0f64, 1 => hostile_f64()],
        p in hostile_f64(), times in vec_f64(20), fault in prop::option::of(hostile_f64()),
        decimals in prop_oneof![4 => 0..20usize, 1 => hostile_usize()],
    ) {
        let mut sorted = sample.clone();
        sorted.sort_by(f64::total_cmp);
        match quantile_sorted(&sorted, q) {
            Some(v) => {
                prop_assert!(!sorted.is_empty() && (0.0..=1.0).contains(&q));
                // linear between the order statistics around position q·(n − 1)
                let pos = q * (sorted.len() - 1) as f64;
                let (lo, hi) = (sorted[pos.floor() as usize], sorted[pos.ceil() as usize]);
                if v.is_nan() {
                    prop_assert!(
                        lo.is_nan() || hi.is_nan() || (lo == f64::NEG_INFINITY && hi == f64::INFINITY),
                        "NaN between {lo} and {hi}"
                    );
                } else {
                    prop_assert!(lo <= v && v <= hi, "{v} outside [{lo}, {hi}] of {sorted:?}");
                }
            }
            None => prop_assert!(sorted.is_empty() || !(0.0..=1.0).contains(&q)),
        }
        let mut scratch = sample.clone();
        prop_assert_eq!(median_p99(&mut scratch).is_none(), sample.is_empty());
        match rms(sample.iter().copied()) {
            Some(v) => prop_assert!(!sample.is_empty() && (v >= 0.0 || v.is_nan())),
            None => prop_assert!(sample.is_empty()),
        }
        let numbers: Vec<f64> = sample.iter().copied().filter(|v| !v.is_nan()).collect();
        match percentile(&sample, p) {
            Some(v) => {
                prop_assert!(!numbers.is_empty() && !p.is_nan());
                let lo = numbers.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = numbers.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                prop_assert!(v.is_nan() || (v >= lo && v <= hi), "{v} outside [{lo}, {hi}]");
            }
            None => prop_assert!(numbers.is_empty() || p.is_nan()),
        }
        let pc = Percentiles::from_samples(&sample);
        prop_assert_eq!(pc.median.is_none(), numbers.is_empty());
        match TrackingStats::from_series(&sample, &times, fault) {
            Ok(t) => {
                prop_assert_eq!(sample.len(), times.len());
                prop_assert!(t.rmse.is_nan() || t.rmse >= 0.0);
            }
            Err(ReportError::LengthMismatch { expected, found, .. }) => {
                prop_assert!(expected == times.len() && found == sample.len() && expected != found);
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
        let log = TimeSeries::new(vec!["t".into(), "x,\"y\"".into()]).with_decimals("t", decimals);
        match log {
            Ok(mut log) => {
                prop_assert!(decimals <= TimeSeries::MAX_DECIMALS);
                for (&a, &b) in sample.iter().zip(&times) {
                    log.push([a, b]).map_err(|e| TestCaseError::fail(e.to_string()))?;
                }
                prop_assert!(log.push(&sample[..sample.len().min(1)]).is_err());
                let mut out = Vec::new();
                log.write_csv_to(&mut out).map_err(|e| TestCaseError::fail(e.to_string()))?;
                prop_assert_eq!(out.iter().filter(|&&c| c == b'\n').count(), log.len() + 1);
            }
            Err(ReportError::Decimals { decimals: d, max }) => {
                prop_assert!(d == decimals && d > max && max == TimeSeries::MAX_DECIMALS);
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

// ---------------------------------------------------------------- calibrator, policies, faults

/// A regressor passing one equation per transition, straight from the values it is given
/// (hostile ones included): `φ = x[0]`, `y = x'[0] − u[0]`.
struct Raw;

impl Regressor for Raw {
    fn parameter(&self) -> Parameter {
        Parameter::DragCoefficient
    }
    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        if let (Some(&x), Some(&u), Some(&xn)) = (x.first(), u.first(), x_next.first()) {
            sink(Equation { phi: x, y: xn - u });
        }
    }
}

proptest! {
    #![proptest_config(cases(256))]

    /// The threshold calibrator for any channel count (`usize::MAX` included: memory is taken
    /// per detector recorded, not per channel announced) and block, applied with any rate and
    /// step: thresholds are finite or disabled.
    #[test]
    fn calibrator_any_channels_any_rate(
        channels in hostile_usize(), block in hostile_usize(), rate in hostile_f64(),
        dt in hostile_f64(), cycles in prop::collection::vec((hostile_f64(), prop::option::of((0..4u32, 0..4u32, 0..4u32))), 0..40),
    ) {
        let baseline = learned_baseline();
        let mut detectors = Detector::for_baseline(baseline, DetectorSettings::default());
        let mut cal = Calibrator::new(channels, block);
        for (k, (t, triple)) in cycles.iter().enumerate() {
            let obs = Observation { time_s: *t, metrics: EntanglementMetrics::default(), triple: *triple };
            for d in &mut detectors {
                d.observe(&obs);
            }
            cal.record(&detectors);
            if k % 17 == 16 {
                cal.end_run();
            }
        }
        prop_assert!(cal.blocks() <= cycles.len());
        let mut b = baseline.clone();
        cal.apply(&mut b, rate, dt);
        for t in b.channels.iter().flat_map(|c| c.thresholds.iter().flatten()) {
            prop_assert!(t.is_none_or(|t| t.is_finite()));
        }
    }

    /// The paper's laws and the re-identification policy from any settings, asked for any
    /// signal over any envelopes, fed any transitions: proposals are finite, non-finite
    /// equations are counted rejections.
    #[test]
    fn policies_any_settings_any_signal(
        paper in (hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64()),
        reident in (hostile_usize(), hostile_usize(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64(), hostile_f64()),
        specs in prop::collection::vec(any_spec(), 0..4),
        signals in prop::collection::vec((any_metrics(), any_metrics(), any::<bool>(), 0..7u8), 0..6),
        transitions in prop::collection::vec((vec_f64(2), vec_f64(2), vec_f64(2)), 0..12),
    ) {
        let ps = PaperSettings {
            beta: paper.0, alpha: paper.1, gamma: paper.2, delta: paper.3, epsilon: paper.4,
            eta: paper.5, min_baseline_bits: paper.6, ..PaperSettings::default()
        };
        let rs = ReidentSettings {
            capacity: reident.0, min_equations: reident.1, min_excitation: reident.2,
            max_std_error: reident.3, noise_gain: reident.4, bound_gain: reident.5,
            min_baseline_bits: reident.6, ..ReidentSettings::default()
        };
        let mut policies: Vec<Box<dyn AdaptationPolicy>> = Vec::new();
        match PaperPolicy::new(ps) {
            Ok(p) => policies.push(Box::new(p)),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        match ReidentificationPolicy::new(Raw, rs) {
            Ok(mut p) => {
                let mut rejected = 0;
                for (x, u, xn) in &transitions {
                    if let (Some(&x0), Some(&u0), Some(&n0)) = (x.first(), u.first(), xn.first()) {
                        rejected += !(x0.is_finite() && (n0 - u0).is_finite()) as u64;
                    }
                    p.observe_transition(x, u, xn);
                }
                prop_assert_eq!(p.rejected(), rejected);
                prop_assert!(p.len() <= rs.capacity);
                if let Some(fit) = p.estimate() {
                    prop_assert!(fit.theta.is_finite() && fit.excitation > 0.0);
                }
                policies.push(Box::new(p));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        let states: Vec<_> = specs.iter().filter_map(|s| BoundedParameter::new(*s).ok()).map(|b| b.state()).collect();
        let causes = [Cause::Unknown, Cause::PredictionModelError, Cause::ModelMismatch,
            Cause::EnvironmentChange, Cause::ConstraintsTooTight, Cause::Unknown, Cause::Unknown];
        for (current, baseline, alarm, cause) in signals {
            let sig = TwinSignal { time_s: 0.0, channel: 0, current, baseline, alarm, cause: alarm.then_some(causes[cause as usize]), crossings: infotwin::signal::Crossings::NONE };
            for p in &mut policies {
                let mut out = Vec::new();
                p.propose(&sig, &states, &mut out);
                for a in &out {
                    prop_assert!(a.value.is_finite(), "{} proposed {:?}", p.name(), a);
                    prop_assert!(states.iter().any(|s| s.spec.parameter == a.parameter));
                }
            }
        }
        for p in &mut policies {
            p.reset();
        }
    }
}

/// `NanMeasurements::new` with any probability outside `[0, 1]` (NaN included) is a typed
/// error; inside, the draws inject (or not) as asked.
#[test]
fn nan_measurement_probability_outside_the_unit_interval_is_an_error() {
    // a cart at rest, measuring 0
    let still = || Cart {
        x: [0.0; 2],
        t: 0.0,
        offset: 0.0,
    };
    for p in [f64::NAN, -0.1, 1.1, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(NanMeasurements::new(still(), p, 1).is_err(), "{p}");
    }
    for p in [0.0, 0.5, 1.0] {
        let mut m = NanMeasurements::new(still(), p, 1).unwrap();
        let mut y = [1.0];
        for _ in 0..10 {
            m.measure(&mut y).unwrap();
        }
        assert_eq!(m.injected() == 0, p == 0.0);
    }
}

/// A baseline file whose frozen distribution was edited to alphabets whose joint key does not
/// fit a `u64` (the learner refuses such layouts; a file can still say so): every query and
/// the detector answer without overflow. The triples fed to the detector were never seen, so
/// their scores are known in closed form (`p(s'|s,a) = 1/|S'|`, `p(s') = α/(N + α|S'|)`):
/// the detector's statistics are finite, NaN only where not computed, and equal the CUSUM of
/// those scores; with no calibrated threshold it raises no alarm.
#[test]
fn baseline_file_with_huge_alphabets_answers_every_query() {
    use infotwin::twin::{Metric, Test};
    let mut v = serde_json::to_value(learned_baseline()).unwrap();
    let d = &mut v["channels"][0]["distribution"];
    for k in ["n_s", "n_a", "n_s_next"] {
        d[k] = serde_json::json!(u32::MAX);
    }
    let alpha = d["alpha"].as_f64().unwrap();
    let b: Baseline = serde_json::from_value(v).unwrap();
    let dist = &b.channels[0].distribution;
    for (s, a, sn) in [
        (u32::MAX - 1, u32::MAX - 1, u32::MAX - 1),
        (0, 0, 0),
        (1, 2, 3),
    ] {
        assert!(dist.conditional(s, a, sn).is_finite());
        let (ce, le) = dist.scores(s, a, sn);
        assert!(!ce.is_nan() && !le.is_nan());
    }
    // an unseen triple: p(s'|s,a) = α/(α|S'|), p(s') = α/(N + α|S'|)
    let n = f64::from(u32::MAX);
    let ce = n.log2();
    let le = (1.0 + dist.total() as f64 / (alpha * n)).log2();
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs().max(1.0);
    let (ce_s, le_s) = dist.scores(u32::MAX - 1, 7, u32::MAX - 1);
    assert!(
        close(ce_s, ce) && close(le_s, le),
        "{ce_s} {le_s}, expected {ce} {le}"
    );

    let config = DetectorSettings::default();
    let mut det = Detector::new(0, b.channels[0].clone(), 0.01, config);
    let z = |m: Metric, v: f64| {
        let st = b.channels[0].stats(m);
        (v - st.mean) / st.std
    };
    let (z_ce, z_le) = (
        z(Metric::CrossEntropy, ce),
        z(Metric::LocalEntanglement, le),
    );
    let window = b.channels[0].window;
    for k in 0..30u32 {
        let fired = det.observe(&Observation {
            time_s: k as f64 * 0.01,
            metrics: EntanglementMetrics::default(),
            triple: Some((u32::MAX - 1 - k, k, u32::MAX - 1)),
        });
        assert_eq!(fired, None, "observation {k}: no threshold is calibrated");
        assert!(!det.alarm());
        let st = det.statistics();
        for m in Metric::ALL {
            for t in Test::ALL {
                let x = st[m.index()][t.index()];
                assert!(x.is_finite() || x.is_nan(), "{m:?} {t:?}: {x}");
            }
        }
        // the per-sample scores' CUSUM, up for the cross-entropy, down for the local
        // entanglement (both far from their baseline)
        let steps = f64::from(k + 1);
        let cusum = |m: Metric| st[m.index()][Test::Cusum.index()];
        let drift = config.cusum_drift;
        let (up, down) = (steps * (z_ce - drift), steps * (-z_le - drift));
        assert!(
            close(cusum(Metric::CrossEntropy), up),
            "observation {k}: {st:?}, {up}"
        );
        assert!(
            close(cusum(Metric::LocalEntanglement), down),
            "observation {k}: {st:?}, {down}"
        );
        // the window means exist once the window is full, never the windowed metrics (n = 0)
        let full = k as usize + 1 >= window;
        let mean_mag = st[Metric::CrossEntropyMean.index()][Test::Magnitude.index()];
        if full {
            let expected = z(Metric::CrossEntropyMean, ce).abs();
            assert!(
                close(mean_mag, expected),
                "observation {k}: {mean_mag}, {expected}"
            );
        } else {
            assert!(mean_mag.is_nan());
        }
        assert!(st[Metric::Psi.index()].iter().all(|x| x.is_nan()));
    }
}

proptest! {
    #![proptest_config(cases(64))]

    /// A figure of any times, values, lower bound, markers, fault time and size: an SVG or a
    /// typed error (a series whose length differs from the times).
    #[test]
    fn figure_any_series(
        points in prop::collection::vec((hostile_f64(), hostile_f64()), 0..10),
        extra in prop_oneof![3 => Just(0usize), 1 => 1..3usize],
        y_min in prop::option::of(hostile_f64()),
        markers in prop::collection::vec(hostile_f64(), 0..3), fault in prop::option::of(hostile_f64()),
        size in prop::option::of((hostile_u32(), hostile_u32())),
    ) {
        let time: Vec<f64> = points.iter().map(|p| p.0).collect();
        let mut values: Vec<f64> = points.iter().map(|p| p.1).collect();
        values.extend(std::iter::repeat_n(1.0, extra));
        let mut panel = Panel::new("p", "y").series(Series::new("s", values.clone()));
        if let Some(y) = y_min {
            panel = panel.y_min(y);
        }
        let mut fig = Figure::new(time.clone())
            .panel(panel)
            .fault_time_s(fault)
            .markers(markers.iter().map(|&t| Marker::detection(t)));
        if let Some((w, h)) = size {
            fig = fig.size(w, h);
        }
        match fig.render_svg() {
            Ok(svg) => {
                prop_assert_eq!(extra, 0);
                prop_assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
            }
            Err(ReportError::LengthMismatch { expected, found, .. }) => {
                prop_assert!(expected == time.len() && found == values.len() && expected != found);
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }
}

// ---------------------------------------------------------------- the closed loop, its recorder, the twin's thread, batches

/// A double integrator (`x'' = u`) measuring its position plus an offset the test sets
/// (hostile values included). It refuses what a plant may refuse (a wrong length, a
/// non-finite action or step) and reports a blow-up as a divergence.
struct Cart {
    x: [f64; 2],
    t: f64,
    offset: f64,
}

impl Plant for Cart {
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, u: &[f64], dt_s: f64) -> Result<(), PlantError> {
        PlantError::check_step(u, 1, dt_s)?;
        self.x = [self.x[0] + dt_s * self.x[1], self.x[1] + dt_s * u[0]];
        self.t += dt_s;
        if !(self.x[0].abs() < 1e12 && self.x[1].abs() < 1e12) {
            return Err(PlantError::Diverged { time_s: self.t });
        }
        Ok(())
    }
    fn measure(&mut self, y: &mut [f64]) -> Result<(), PlantError> {
        if let Some(y) = y.first_mut() {
            *y = self.x[0] + self.offset;
        }
        Ok(())
    }
}

type HostileLoop = ClosedLoop<NanMeasurements<Cart>, KalmanFilter, LinearMpc>;

/// The crate's Kalman filter and MPC on the cart (horizon 3: a debug build solves it fast),
/// NaN measurements injected with probability `p_nan` (which must be in `[0, 1]`).
fn hostile_loop(
    channels: Vec<TwinChannel>,
    dt_s: f64,
    p_nan: f64,
) -> Result<HostileLoop, RunnerError> {
    let model = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.005, 0.1], 0.1).unwrap();
    let kf = KalmanFilter::builder(model.clone(), &[1.0, 0.0], 1)
        .build()
        .unwrap();
    let spec = |parameter, nominal, min, max| ParameterSpec {
        parameter,
        nominal,
        min,
        max,
        max_rate_per_s: 20.0,
    };
    let mpc = LinearMpc::builder(model)
        .horizon(3)
        .input_bounds(&[-1.0], &[1.0])
        .parameter(spec(Parameter::PredictionHorizon, 3.0, 2.0, 5.0))
        .parameter(spec(Parameter::StateWeightScale, 1.0, 0.25, 4.0))
        .parameter(spec(Parameter::InputBoundScale, 1.0, 0.5, 1.5))
        .build()
        .unwrap();
    let cart = Cart {
        x: [0.5, 0.0],
        t: 0.0,
        offset: 0.0,
    };
    ClosedLoop::new(
        NanMeasurements::new(cart, p_nan, 7).unwrap(),
        kf,
        mpc,
        channels,
        dt_s,
    )
}

/// Channels reading features at any index (the MPC provides 6 optimizer inputs and 1 action:
/// indices beyond them are the caller's configuration error): `(S features, A features, lag)`.
type ChannelPlan = Vec<(Vec<usize>, Vec<usize>, usize)>;

fn hostile_channels() -> impl Strategy<Value = ChannelPlan> {
    let s_index = prop_oneof![24 => 0..6usize, 1 => 6..8usize, 1 => Just(usize::MAX)];
    let a_index = prop_oneof![24 => Just(0usize), 1 => 1..3usize, 1 => Just(usize::MAX)];
    prop::collection::vec(
        (
            prop::collection::vec(s_index, 1..3),
            prop::collection::vec(a_index, 1..2),
            1..3usize,
        ),
        0..3,
    )
}

fn build_channels(plan: &ChannelPlan) -> Vec<TwinChannel> {
    plan.iter()
        .map(|(s, a, lag)| {
            let e = vec![-1.0, 0.0, 1.0];
            TwinChannel::from_edges(
                spec(*lag, 8, s.clone(), a.clone()),
                vec![e.clone(); s.len()],
                vec![e; a.len()],
            )
            .unwrap()
        })
        .collect()
}

/// Queue capacities: small ones, and the extremes.
fn capacity() -> impl Strategy<Value = usize> {
    prop_oneof![
        6 => 0..6usize,
        1 => Just(MAX_QUEUE_CAPACITY),
        1 => Just(MAX_QUEUE_CAPACITY + 1),
        1 => Just(usize::MAX),
    ]
}

/// One call on a closed loop.
#[derive(Clone, Debug)]
enum LoopCall {
    Step(Vec<f64>),
    /// Cycles, the reference (padded or cut to the controller's length), the cycle the
    /// observer stops the run at.
    Run(u64, Vec<f64>, u64),
    InitialAction(Vec<f64>),
    Adjust(Parameter, f64),
    MeasurementOffset(f64),
    Feedback(Vec<ParameterSpec>, f64, usize),
    SetTwin(ChannelPlan, f64),
    /// A twin with a baseline whose thresholds are all 0: every cycle can raise an alarm.
    AlarmedTwin,
    TakeTwin,
    StopTwin,
    GoParallel(usize),
    /// The MPC's injected solve failures, with any probability.
    SolveFailures(f64),
}

fn loop_call() -> impl Strategy<Value = LoopCall> {
    // the MPC's reference has 3 values (2 states, 1 input): that length is drawn often
    let reference = || {
        prop_oneof![
            6 => prop::collection::vec(-2.0..2.0f64, 3),
            2 => prop::collection::vec(hostile_f64(), 3),
            1 => vec_f64(5),
        ]
    };
    prop_oneof![
        12 => reference().prop_map(LoopCall::Step),
        1 => (0..4u64, reference(), 0..5u64).prop_map(|(n, r, k)| LoopCall::Run(n, r, k)),
        1 => prop_oneof![2 => prop::collection::vec(hostile_f64(), 1), 1 => vec_f64(3)]
            .prop_map(LoopCall::InitialAction),
        2 => (any_parameter(), hostile_f64()).prop_map(|(p, v)| LoopCall::Adjust(p, v)),
        1 => prop_oneof![2 => -1.0..1.0f64, 1 => hostile_f64()].prop_map(LoopCall::MeasurementOffset),
        1 => (prop::collection::vec(any_spec(), 0..3), hostile_f64(), 0..4usize)
            .prop_map(|(s, h, c)| LoopCall::Feedback(s, h, c)),
        // the controller's own envelopes, a short hold: the policy acts on the alarms
        1 => (prop_oneof![Just(0.0), Just(0.2), hostile_f64()], 0..4usize)
            .prop_map(|(h, c)| LoopCall::Feedback(Vec::new(), h, c)),
        1 => (hostile_channels(), prop_oneof![3 => Just(0.1), 1 => hostile_f64()])
            .prop_map(|(c, dt)| LoopCall::SetTwin(c, dt)),
        1 => Just(LoopCall::AlarmedTwin),
        1 => Just(LoopCall::TakeTwin),
        1 => Just(LoopCall::StopTwin),
        1 => capacity().prop_map(LoopCall::GoParallel),
        1 => prop_oneof![Just(0.5), hostile_f64()].prop_map(LoopCall::SolveFailures),
    ]
}

/// What one `step` answered.
struct Answer {
    /// `None` for a cycle, `Some(what failed)` for an error: `"plant"`, `"twin"` (a channel
    /// reads a feature the controller does not provide) or `"other"`.
    failed: Option<&'static str>,
    /// Adjustments the cycle applied or refused.
    settled: usize,
    /// The cycle's sample was dropped by the twin's queue.
    dropped: bool,
}

/// Checks one answer of `step`: a cycle consistent with the loop's counters, or a typed
/// error.
fn check_cycle(
    r: Result<Cycle<'_>, RunnerError>,
    reference: &[f64],
    before: (u64, f64),
    recorder: &mut RunRecorder,
    rejected: &mut u64,
) -> Result<Answer, TestCaseError> {
    match r {
        Ok(c) => {
            // the controller (and the estimator) accept only values they can use
            for a in c.applied {
                prop_assert!(a.value.is_finite(), "applied {:?}", a);
            }
            prop_assert_eq!(c.step, before.0);
            prop_assert_eq!(c.time_s.to_bits(), before.1.to_bits());
            prop_assert_eq!(c.reference, reference);
            prop_assert!(c.action.len() == 1 && c.action[0].is_finite());
            prop_assert!(c.estimate.len() == 2);
            prop_assert!(c.twin.len() <= 2);
            if matches!(
                c.estimator_error,
                Some(EstimatorError::Input(InputError::NonFinite {
                    what: "measurement",
                    ..
                }))
            ) {
                *rejected += 1;
            }
            recorder.record(&c);
            Ok(Answer {
                failed: None,
                settled: c.applied.len() + c.refused_adjustments as usize,
                dropped: c.dropped,
            })
        }
        Err(e) => {
            prop_assert!(!e.to_string().is_empty());
            if reference.len() != 3 || reference.iter().any(|v| !v.is_finite()) {
                prop_assert!(matches!(e, RunnerError::Controller(_)), "{e}");
            }
            Ok(Answer {
                failed: Some(match e {
                    RunnerError::Plant(_) => "plant",
                    RunnerError::Channel(_) => "twin",
                    _ => "other",
                }),
                settled: 0,
                dropped: false,
            })
        }
    }
}

proptest! {
    #![proptest_config(cases(48))]

    /// A closed loop of the crate's Kalman filter and MPC from any period, twin channels that
    /// read any feature, then any calls in any order: references, measurements, initial
    /// actions and adjustments of any value, the twin replaced, taken, stopped (twice) and
    /// moved to its thread (twice, with any capacity), steps after any of them. Each call
    /// answers; an error leaves the cycle count and the plant's time as they were; the
    /// recorder's counts follow the cycles it saw.
    #[test]
    fn closed_loop_any_calls_in_any_order(
        dt in prop_oneof![4 => Just(0.1), 1 => hostile_f64()],
        p_nan in prop_oneof![2 => Just(0.0), 2 => Just(0.3), 1 => hostile_f64()],
        channels in hostile_channels(),
        calls in prop::collection::vec(loop_call(), 0..28),
    ) {
        let channels = build_channels(&channels);
        let names: Vec<String> = channels.iter().map(|c| c.name().to_string()).collect();
        if let Err(e) = NanMeasurements::new(Cart { x: [0.0; 2], t: 0.0, offset: 0.0 }, p_nan, 7) {
            prop_assert!(!(0.0..=1.0).contains(&p_nan) && e.value.to_bits() == p_nan.to_bits());
            return Ok(());
        }
        let mut lp = match hostile_loop(channels, dt, p_nan) {
            Ok(lp) => lp,
            Err(e) => {
                prop_assert!(matches!(e, RunnerError::InvalidPeriod(v) if v.to_bits() == dt.to_bits()));
                prop_assert!(!(dt.is_finite() && dt > 0.0));
                return Ok(());
            }
        };
        let initial: Vec<(Parameter, f64)> = lp.controller().parameters().iter().map(|p| (p.parameter, p.nominal)).collect();
        let mut recorder = RunRecorder::new(names, initial, 0.05);
        let (mut recorded, mut rejected) = (0usize, 0u64);
        let mut stopped_once = false;
        // adjustments queued and not yet applied or refused (exact while no feedback stage
        // adds its own)
        let (mut queued, mut feedback_set, mut exact) = (0usize, false, true);
        // cycles that may have reached the controller
        let mut attempts = 0u64;
        for call in calls {
            let before = (lp.cycles(), lp.plant().time_s());
            let dropped_before = lp.dropped_samples();
            match call {
                LoopCall::Step(r) => {
                    attempts += 1;
                    let estimate: Vec<u64> = lp.estimator().state().iter().map(|v| v.to_bits()).collect();
                    let refused = r.len() != 3 || r.iter().any(|v| !v.is_finite());
                    let answer = check_cycle(lp.step(&r), &r, before, &mut recorder, &mut rejected)?;
                    match answer.failed {
                        None => {
                            recorded += 1;
                            prop_assert_eq!(lp.cycles(), before.0 + 1);
                            if feedback_set || !exact {
                                prop_assert!(answer.settled >= queued);
                            } else {
                                prop_assert_eq!(answer.settled, queued);
                            }
                            (queued, exact) = (0, true);
                            if lp.twin_running() && lp.twin().is_none() {
                                prop_assert_eq!(lp.dropped_samples(), dropped_before + answer.dropped as u64);
                            }
                        }
                        Some(failed) => {
                            prop_assert_eq!(lp.cycles(), before.0);
                            // only the plant's own failure (a step it diverged in) moves it
                            if failed != "plant" {
                                prop_assert_eq!(lp.plant().time_s().to_bits(), before.1.to_bits());
                            }
                            // a refused reference, or a twin whose channels do not fit the
                            // controller, moves nothing, not even the estimate (and the queued
                            // adjustments wait for the next cycle)
                            if refused || failed == "twin" {
                                let now: Vec<u64> = lp.estimator().state().iter().map(|v| v.to_bits()).collect();
                                prop_assert_eq!(now, estimate);
                            } else {
                                queued = 0;
                            }
                        }
                    }
                }
                LoopCall::Run(n, r, stop_at) => {
                    attempts += n;
                    let stop_at = stop_at.max(1);
                    let mut seen = 0u64;
                    let mut obs = |_: &Cycle<'_>| {
                        seen += 1;
                        seen < stop_at
                    };
                    let fixed = r.clone();
                    match lp.run(n, |_, out| {
                        for (o, v) in out.iter_mut().zip(fixed.iter().chain(std::iter::repeat(&0.0))) {
                            *o = *v;
                        }
                    }, no_hook, &mut obs) {
                        Ok(StopReason::Completed) => prop_assert!(seen == n && n < stop_at && lp.cycles() == before.0 + n),
                        Ok(StopReason::Observer) => prop_assert!(seen == stop_at && stop_at <= n && lp.cycles() == before.0 + seen),
                        Err(e) => prop_assert!(!e.to_string().is_empty() && seen < n),
                    }
                    if n > 0 {
                        // whether its first cycle took the queue is the reference's business
                        (queued, exact) = (0, false);
                    }
                }
                LoopCall::InitialAction(u) => match lp.set_initial_action(&u) {
                    Ok(()) => prop_assert_eq!(u.len(), 1),
                    Err(RunnerError::Mismatch { left_dim, right_dim, .. }) => {
                        prop_assert!(left_dim == u.len() && right_dim == 1 && u.len() != 1);
                    }
                    Err(e) => prop_assert!(false, "unexpected {e}"),
                },
                LoopCall::Adjust(parameter, value) => {
                    lp.queue_adjustment(Adjustment { parameter, value });
                    queued += 1;
                }
                LoopCall::MeasurementOffset(v) => lp.plant_mut().inner_mut().offset = v,
                LoopCall::Feedback(specs, hold_s, alert_capacity) => {
                    let specs = if specs.is_empty() { lp.controller().parameters().to_vec() } else { specs };
                    let s = FeedbackSettings { hold_s, alert_capacity, ..FeedbackSettings::default() };
                    match Feedback::new(&specs, s) {
                        Ok(fb) => {
                            lp.set_feedback(fb, Box::new(PaperPolicy::new(PaperSettings::default()).unwrap()));
                            feedback_set = true;
                        }
                        Err(e) => prop_assert!(!e.to_string().is_empty()),
                    }
                }
                LoopCall::SetTwin(chs, twin_dt) => {
                    let n = chs.len();
                    lp.set_twin(Twin::new(build_channels(&chs), twin_dt));
                    prop_assert!(lp.twin_running() && lp.channels().len() == n);
                }
                LoopCall::AlarmedTwin => {
                    let mut b = learned_baseline().clone();
                    b.dt_s = 0.1; // the twin's period (a baseline at another one is refused)
                    for row in b.channels[0].thresholds.iter_mut() {
                        row.iter_mut().for_each(|t| *t = Some(0.0));
                    }
                    let e = vec![-1.0, -0.3, 0.3, 1.0];
                    let mut twin = scalar_twin(20, e, 0.1);
                    twin.set_baseline(b).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    lp.set_twin(twin);
                    prop_assert!(lp.twin().is_some_and(|t| t.baseline().is_some()));
                }
                LoopCall::TakeTwin => {
                    let running = lp.twin_running();
                    let t = lp.take_twin();
                    prop_assert_eq!(t.is_some(), running);
                    prop_assert!(!lp.twin_running() && lp.twin().is_none() && lp.take_twin().is_none());
                }
                LoopCall::StopTwin => {
                    let running = lp.twin_running();
                    prop_assert_eq!(lp.stop_twin(), running);
                    if running {
                        // what was queued is discarded with the twin
                        queued = 0;
                    } else if feedback_set {
                        // a twin that had died kept what its feedback stage queued
                        exact = false;
                    }
                    feedback_set = false;
                    prop_assert!(!lp.stop_twin() && !lp.twin_running());
                    if running && !stopped_once {
                        stopped_once = true;
                        let stop = lp.twin_stop().unwrap();
                        prop_assert_eq!(stop.reason, TwinStopReason::Requested);
                        prop_assert_eq!(stop.time_s.to_bits(), before.1.to_bits());
                    }
                }
                LoopCall::SolveFailures(p) => {
                    let before = lp.controller().injected_failures();
                    match lp.controller_mut().inject_solve_failures(p, 3) {
                        Ok(()) => prop_assert!((0.0..=1.0).contains(&p)),
                        Err(e) => {
                            prop_assert!(!(0.0..=1.0).contains(&p), "{e}");
                            prop_assert_eq!(lp.controller().injected_failures(), before);
                        }
                    }
                }
                LoopCall::GoParallel(cap) => {
                    let serial = lp.twin().is_some();
                    match lp.go_parallel(cap) {
                        Ok(()) => {
                            prop_assert!(cap <= MAX_QUEUE_CAPACITY || !serial);
                            prop_assert!(lp.twin().is_none());
                            if serial { prop_assert!(lp.twin_running()); }
                        }
                        Err(e) => {
                            prop_assert!(cap > MAX_QUEUE_CAPACITY && serial, "{e}");
                            // the twin stays in the loop
                            prop_assert!(lp.twin().is_some());
                        }
                    }
                    // a second call changes nothing: a twin on its thread stays alive there
                    let running = lp.twin_running();
                    let serial = lp.twin().is_some();
                    prop_assert!(lp.go_parallel(cap).is_ok() || serial);
                    prop_assert_eq!(lp.twin_running(), running);
                    if !serial {
                        prop_assert!(lp.go_parallel(usize::MAX).is_ok());
                        prop_assert_eq!(lp.twin_running(), running);
                    }
                }
            }
        }
        prop_assert!(lp.controller().injected_failures() <= attempts);
        prop_assert_eq!(recorder.controller_us().len(), recorded);
        prop_assert_eq!(recorder.rejected_measurements(), rejected);
        prop_assert!(recorder.adaptations().iter().all(|a| a.to.is_finite() || a.parameter != "prediction_horizon"));
        let _ = lp.take_twin();
    }
}

/// A cycle of the runner built by hand, with any values (a foreign loop can hand the recorder
/// anything).
#[allow(clippy::too_many_arguments)]
fn hand_cycle<'a>(
    step: u64,
    time_s: f64,
    values: &'a [f64],
    detections: &'a [infotwin::twin::Detection],
    applied: &'a [Adjustment],
    alerts: &'a [Alert],
    unmonitored: bool,
    estimator_error: Option<EstimatorError>,
    ns: (u64, u64),
) -> Cycle<'a> {
    Cycle {
        step,
        time_s,
        measurement: values,
        estimate: values,
        reference: values,
        action: values,
        report: ControlReport::plain(),
        optimizer_inputs: values,
        twin: &[],
        detections,
        diagnoses: &[],
        applied,
        alerts,
        unmonitored,
        dropped: false,
        period_s: 0.02,
        twin_tick: true,
        estimator_error,
        refused_adjustments: 0,
        controller_ns: ns.0,
        twin_ns: ns.1,
        feedback_ns: 0,
        timer_ns: 0,
        adjust_ns: 0,
    }
}

fn any_detection() -> impl Strategy<Value = infotwin::twin::Detection> {
    (hostile_usize(), hostile_f64(), hostile_f64(), any::<bool>()).prop_map(
        |(channel, z, t, up)| infotwin::twin::Detection {
            deviation: Deviation {
                channel,
                metric: Metric::Psi,
                direction: if up { Direction::Up } else { Direction::Down },
                z,
                test: Test::Cusum,
                time_s: t,
                onset_s: t,
            },
            cause: Cause::Unknown,
        },
    )
}

proptest! {
    #![proptest_config(cases(256))]

    /// The run recorder from any channel names, initial values and ramp gap, fed cycles of
    /// any time, detections naming any channel, adjustments of any parameter and value, any
    /// timings: its counts follow the cycles, a ramp ends on the last value applied, the twin's
    /// stop is the first unmonitored cycle.
    #[test]
    fn run_recorder_any_cycles(
        names in prop::collection::vec("[a-z]{0,3}", 0..3),
        initial in prop::collection::vec((any_parameter(), hostile_f64()), 0..3),
        gap in hostile_f64(),
        cycles in prop::collection::vec((
            hostile_f64(), vec_f64(3), prop::collection::vec(any_detection(), 0..2),
            prop::collection::vec((any_parameter(), hostile_f64()), 0..3),
            any::<bool>(), any::<bool>(), (any::<u64>(), any::<u64>()),
        ), 0..12),
    ) {
        let mut rec = RunRecorder::new(names.clone(), initial.clone(), gap);
        let (mut detections, mut rejected, mut first_unmonitored) = (0usize, 0u64, None);
        // the value each logged parameter was last set to (the first entry of a parameter
        // named twice is the one logged)
        let mut last: Vec<(Parameter, f64)> = Vec::new();
        for &(p, v) in &initial {
            if !last.iter().any(|l| l.0 == p) { last.push((p, v)); }
        }
        for (k, (t, values, dets, applied, unmonitored, bad, ns)) in cycles.iter().enumerate() {
            let applied: Vec<Adjustment> = applied.iter().map(|&(parameter, value)| Adjustment { parameter, value }).collect();
            let alerts = [Alert::twin_stopped(*t)];
            let err = bad.then_some(EstimatorError::Input(InputError::NonFinite { what: "measurement", index: 0 }));
            let c = hand_cycle(k as u64, *t, values, dets, &applied, &alerts[..*unmonitored as usize], *unmonitored, err, *ns);
            rec.record(&c);
            detections += dets.len();
            rejected += *bad as u64;
            if *unmonitored && first_unmonitored.is_none() { first_unmonitored = Some(*t); }
            for a in &applied {
                if let Some(slot) = last.iter_mut().find(|v| v.0 == a.parameter) { slot.1 = a.value; }
            }
        }
        prop_assert_eq!(rec.controller_us().len(), cycles.len());
        prop_assert_eq!(rec.twin_us().len(), cycles.len());
        prop_assert_eq!(rec.detections().len(), detections);
        for d in rec.detections() {
            prop_assert!(d.channel.is_empty() || names.contains(&d.channel));
        }
        prop_assert_eq!(rec.rejected_measurements(), rejected);
        prop_assert_eq!(rec.alerts().len(), cycles.iter().filter(|c| c.4).count());
        let expected_stop = if names.is_empty() { None } else { first_unmonitored };
        prop_assert_eq!(rec.twin_stopped_at_s().map(f64::to_bits), expected_stop.map(f64::to_bits));
        // the last ramp of each parameter ends on the last value applied to it
        for (p, v) in &last {
            if let Some(a) = rec.adaptations().iter().rev().find(|a| a.parameter == p.name()) {
                prop_assert_eq!(a.to.to_bits(), v.to_bits());
            }
        }
        let total: f64 = cycles.iter().map(|c| c.6 .0 as f64 * 1e-3).sum();
        prop_assert_eq!(rec.overhead_ratio().is_some(), total > 0.0);
    }
}

/// One call on a parallel twin.
#[derive(Clone, Debug)]
enum ThreadCall {
    Push(f64, Vec<f64>, Vec<f64>),
    PushWithEstimate(f64, Vec<f64>, Vec<f64>, Vec<f64>),
    Poll,
    Kill,
    Paused(bool),
}

fn thread_call() -> impl Strategy<Value = ThreadCall> {
    let values = |n: usize| prop_oneof![6 => prop::collection::vec(hostile_f64(), 0..n), 1 => prop::collection::vec(hostile_f64(), 33..40)];
    prop_oneof![
        6 => (hostile_f64(), values(8), values(3)).prop_map(|(t, x, u)| ThreadCall::Push(t, x, u)),
        2 => (hostile_f64(), values(8), values(3), values(4)).prop_map(|(t, x, u, e)| ThreadCall::PushWithEstimate(t, x, u, e)),
        2 => Just(ThreadCall::Poll),
        1 => Just(ThreadCall::Kill),
        1 => any::<bool>().prop_map(ThreadCall::Paused),
    ]
}

proptest! {
    #![proptest_config(cases(48))]

    /// The twin's thread from channels reading any feature, any period and any capacity, with
    /// or without a feedback stage that floods the return queue (more alerts per cycle than it
    /// holds), then pushes of any time, length and value, polls, kills (twice) and pauses in
    /// any order, and a final stop: every push answers at once and is counted, a killed twin
    /// reports its stop once, a message beyond the return queue is counted as lost.
    #[test]
    fn parallel_twin_any_calls_in_any_order(
        channels in hostile_channels(), cap in capacity(), dt in prop_oneof![3 => Just(0.01), 1 => hostile_f64()],
        flood in prop::option::of(0..100usize),
        calls in prop::collection::vec(thread_call(), 0..40),
    ) {
        let feedback = flood.map(|k| -> FeedbackFn {
            Box::new(move |report, _, _, out| {
                out.extend((0..k).map(|_| TwinMessage::Alert(Alert::twin_stopped(report.time_s))));
            })
        });
        let mut pt = match ParallelTwin::spawn(Twin::new(build_channels(&channels), dt), cap, feedback) {
            Ok(pt) => { prop_assert!(cap <= MAX_QUEUE_CAPACITY); pt }
            Err(e) => {
                prop_assert!(cap > MAX_QUEUE_CAPACITY && e.kind() == std::io::ErrorKind::InvalidInput, "{e}");
                return Ok(());
            }
        };
        let (mut killed, mut dropped, mut stops) = (false, 0u64, 0usize);
        let mut msgs = Vec::new();
        for call in calls {
            let outcome = match call {
                ThreadCall::Push(t, x, u) => Some((pt.push(t, &x, &u), x.len(), u.len(), 0)),
                ThreadCall::PushWithEstimate(t, x, u, e) => {
                    Some((pt.push_with_estimate(t, &x, &u, &e), x.len(), u.len(), e.len()))
                }
                ThreadCall::Poll => {
                    msgs.clear();
                    pt.poll(&mut msgs);
                    for m in &msgs {
                        match m {
                            TwinMessage::Stopped { reason } => {
                                stops += 1;
                                prop_assert!(killed && *reason == "killed", "{reason}");
                            }
                            TwinMessage::Detection(_) => prop_assert!(!killed),
                            TwinMessage::Alert(_) => prop_assert!(!killed && flood.is_some_and(|k| k > 0)),
                            other => prop_assert!(false, "the feedback stage sends alerts only, yet {other:?}"),
                        }
                    }
                    None
                }
                ThreadCall::Kill => {
                    pt.kill();
                    killed = true;
                    prop_assert!(!pt.is_alive());
                    None
                }
                ThreadCall::Paused(p) => { pt.set_paused(p); None }
            };
            if let Some((o, nx, nu, ne)) = outcome {
                match o {
                    PushOutcome::Unmonitored => prop_assert!(killed),
                    PushOutcome::TooLarge => {
                        prop_assert!(!killed && (nx > MAX_INPUTS || nu > MAX_ACTION || ne > MAX_INPUTS));
                        dropped += 1;
                    }
                    PushOutcome::Dropped => { prop_assert!(!killed); dropped += 1; }
                    PushOutcome::Queued => prop_assert!(!killed && nx <= MAX_INPUTS && nu <= MAX_ACTION),
                }
            }
            prop_assert_eq!(pt.dropped(), dropped);
        }
        prop_assert!(stops <= 1);
        msgs.clear();
        pt.poll(&mut msgs);
        pt.poll(&mut msgs);
        let later = msgs.iter().filter(|m| matches!(m, TwinMessage::Stopped { .. })).count();
        prop_assert_eq!(stops + later, killed as usize);
        // the return queue holds at least 64 messages: a flood beyond it is counted
        let k = flood.unwrap_or(0) as u64;
        prop_assert!(pt.lost_messages() <= pt.processed() * k);
        // stop drains the queue and hands the twin back, unless it was killed
        prop_assert_eq!(pt.stop().is_some(), !killed);
    }
}

/// `ParallelTwin::spawn` and `ClosedLoop::go_parallel` with a capacity of `usize::MAX` asked
/// the queue for that many slots (an overflow in the queue's constructor, or an allocation
/// that aborts the process): a capacity beyond `MAX_QUEUE_CAPACITY` is an error, and the loop
/// keeps its twin.
#[test]
fn huge_queue_capacities_are_errors() {
    for cap in [
        usize::MAX,
        usize::MAX / 2 + 1,
        1 << 40,
        MAX_QUEUE_CAPACITY + 1,
    ] {
        let e = ParallelTwin::spawn(Twin::new(vec![], 0.01), cap, None).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput, "{e}");
        assert!(e.to_string().contains(&cap.to_string()), "{e}");
        let mut lp = hostile_loop(vec![], 0.1, 0.0).unwrap();
        assert!(lp.go_parallel(cap).is_err());
        assert!(lp.twin().is_some());
        lp.step(&[0.0; 3]).unwrap();
    }
    let pt = ParallelTwin::spawn(Twin::new(vec![], 0.01), MAX_QUEUE_CAPACITY, None).unwrap();
    assert!(pt.stop().is_some());
}

proptest! {
    #![proptest_config(cases(512))]

    /// A batch of any results (labels, seeds, errors) under any share (NaN and ±∞ included,
    /// through the constructor and the public field): the counts add up, every failed item
    /// points at an empty slot in plan order, and the verdict is the share's.
    #[test]
    fn batch_any_results_any_share(
        items in prop::collection::vec(("[a-z]{0,4}", prop::option::of(any::<u64>()), prop::result::maybe_ok(any::<u32>(), "[a-z ]{0,6}")), 0..24),
        share in prop_oneof![2 => 0.0..=1.0f64, 1 => hostile_f64()],
    ) {
        let out = Outcomes::from_results(items.iter().cloned());
        let failed: Vec<usize> = items.iter().enumerate().filter(|(_, i)| i.2.is_err()).map(|(k, _)| k).collect();
        prop_assert_eq!(out.len(), items.len());
        prop_assert_eq!(out.succeeded() + out.failed().len(), items.len());
        prop_assert_eq!(out.failed().iter().map(|f| f.index).collect::<Vec<_>>(), failed.clone());
        for f in out.failed() {
            prop_assert!(out.get(f.index).is_none() && out.slots()[f.index].is_none());
            prop_assert_eq!(&f.label, &items[f.index].0);
            prop_assert_eq!(f.seed, items[f.index].1);
        }
        prop_assert!(out.get(usize::MAX).is_none());
        let share_failed = out.failed_share();
        prop_assert!((0.0..=1.0).contains(&share_failed));
        let policies = match FailurePolicy::new(share) {
            Ok(p) => { prop_assert!((0.0..=1.0).contains(&share)); vec![p] }
            Err(BatchError::InvalidShare(v)) => {
                prop_assert!(!(0.0..=1.0).contains(&share) && v.to_bits() == share.to_bits());
                vec![]
            }
            Err(e) => { prop_assert!(false, "unexpected {e}"); vec![] }
        };
        // a share outside [0, 1] written into the public field still answers
        for p in policies.into_iter().chain([FailurePolicy { max_failed_share: share }]) {
            // the verdict from the counts of the plan itself (not through `Outcomes`):
            // failed ≤ share · items, up to rounding; a NaN share allows only an empty batch
            let (f, n, share) = (failed.len() as f64, items.len() as f64, p.max_failed_share);
            let slack = 1e-9 * n;
            match out.check(&p) {
                Ok(()) => prop_assert!(items.is_empty() || f <= share * n + slack, "{f} of {n} at {share}"),
                Err(e) => {
                    prop_assert!(!items.is_empty(), "an empty batch failed");
                    prop_assert!(share.is_nan() || f >= share * n - slack, "{f} of {n} at {share}");
                    match &e {
                        BatchError::TooManyFailed { failed: n, items: m, failures, .. } => {
                            prop_assert!(*n == failed.len() && *m == items.len() && failures.len() == failed.len());
                        }
                        other => prop_assert!(false, "unexpected {other}"),
                    }
                    prop_assert!(!e.to_string().is_empty());
                }
            }
            let s = out.summary(&p);
            prop_assert!(s.items == items.len() && s.failed == failed.len());
        }
    }
}

/// `run_item` turns any panic payload (a `&str`, a `String`, anything else) into an error and
/// passes values and errors through.
#[test]
fn run_item_answers_every_kind_of_end() {
    assert_eq!(run_item(|| Ok::<_, String>(3)), Ok(3));
    assert_eq!(run_item(|| Err::<u8, _>("no")), Err("no".to_string()));
    let e = run_item::<u8, String>(|| panic!("boom {}", 1)).unwrap_err();
    assert_eq!(e, "panicked: boom 1");
    let e = run_item::<u8, String>(|| std::panic::panic_any(42u32)).unwrap_err();
    assert_eq!(e, "panicked: a panic without a message");
    let mut out = Outcomes::<u8>::new();
    out.push("x", None, run_item::<u8, String>(|| panic!("static")));
    assert_eq!(out.failed()[0].error, "panicked: static");
    assert_eq!(out.failed()[0].to_string(), "x: panicked: static");
}

proptest! {
    #![proptest_config(cases(256))]

    /// The `summary.json` schema with any values (a diverged run has a NaN or infinite
    /// tracking error): it is written, and it reads back with every count and text as written
    /// and every float as written or, where JSON has no number for it (NaN, ±∞ are written as
    /// `null`), as NaN.
    #[test]
    fn run_summary_any_values_writes_and_reads_back(
        floats in prop::collection::vec(hostile_f64(), 12),
        options in prop::collection::vec(prop::option::of(hostile_f64()), 5),
        counts in (any::<u64>(), any::<u64>(), any::<u64>(), any::<u64>()),
        texts in prop::collection::vec("[a-z\"\\\\ ]{0,5}", 4),
        diverged in any::<bool>(),
    ) {
        let f = &floats;
        let summary = RunSummary {
            scenario: texts[0].clone(),
            seed: counts.0,
            duration_s: f[0],
            fault_time_s: options[0],
            controller: texts[1].clone(),
            rmse_tracking: f[1],
            rmse_tracking_after_fault: options[1],
            max_tracking_error: f[2],
            tracking_units: texts[2].clone(),
            diverged,
            diverged_at_s: options[2],
            solver_failures: counts.1,
            rejected_measurements: counts.2,
            twin_stopped_at_s: options[3],
            twin_stop_reason: Some(texts[3].clone()),
            mpc_solve_us: Percentiles { median: options[4], p99: Some(f[3]) },
            twin_update_us: Percentiles::from_samples(f),
            feedback_update_us: Percentiles::from_samples(&f[5..]),
            twin_overhead_ratio: Some(f[4]),
            twin_cost: None,
            detections: vec![ReportDetection {
                time_s: f[5], channel: texts[0].clone(), metric: "psi".into(),
                direction: "up".into(), z: f[6], cause: texts[1].clone(),
            }],
            adaptations: vec![AdaptationRecord { time_s: f[7], parameter: texts[2].clone(), from: f[8], to: f[9] }],
            alerts: texts.clone(),
            dropped_twin_samples: counts.3,
            warnings: vec![],
        };
        let text = to_json_pretty(&summary).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(text.ends_with("}\n"), "no final newline");
        let back: RunSummary = serde_json::from_str(&text).map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        // as written, or NaN where JSON had null
        let same = |a: f64, b: f64| if a.is_finite() { a.to_bits() == b.to_bits() || a == b } else { b.is_nan() };
        let same_opt = |a: Option<f64>, b: Option<f64>| match a {
            Some(a) if a.is_finite() => b.is_some_and(|b| a == b),
            _ => b.is_none(),
        };
        prop_assert!(same(summary.duration_s, back.duration_s) && same(summary.rmse_tracking, back.rmse_tracking));
        prop_assert!(same(summary.max_tracking_error, back.max_tracking_error));
        prop_assert!(same(f[5], back.detections[0].time_s) && same(f[6], back.detections[0].z));
        prop_assert!(same(f[7], back.adaptations[0].time_s) && same(f[8], back.adaptations[0].from) && same(f[9], back.adaptations[0].to));
        for (a, b) in summary.fault_time_s.into_iter().zip(back.fault_time_s) { prop_assert!(same_opt(Some(a), Some(b))); }
        prop_assert!(same_opt(summary.rmse_tracking_after_fault, back.rmse_tracking_after_fault));
        prop_assert!(same_opt(summary.twin_overhead_ratio, back.twin_overhead_ratio));
        prop_assert_eq!((back.seed, back.solver_failures, back.rejected_measurements, back.dropped_twin_samples), counts);
        prop_assert_eq!(&back.scenario, &summary.scenario);
        prop_assert_eq!(&back.alerts, &summary.alerts);
        prop_assert_eq!(&back.detections[0].channel, &summary.detections[0].channel);
    }
}

/// `ClosedLoop::go_parallel` called on a loop whose twin already ran on its thread replaced the
/// running twin by nothing: the handle was dropped, which kills the thread, and the loop flew
/// on unmonitored with no stop recorded. A second call now changes nothing.
#[test]
fn go_parallel_twice_keeps_the_twin_alive() {
    let mut lp = hostile_loop(build_channels(&vec![(vec![0], vec![0], 1)]), 0.1, 0.0).unwrap();
    lp.go_parallel(4).unwrap();
    for cap in [4, 0, usize::MAX] {
        lp.go_parallel(cap).unwrap();
        assert!(lp.twin_running());
    }
    for _ in 0..3 {
        let c = lp.step(&[0.0; 3]).unwrap();
        assert!(!c.unmonitored);
    }
    assert_eq!(lp.twin_stop(), None);
    let twin = lp.take_twin().expect("the twin comes back from its thread");
    assert_eq!(twin.channels().len(), 1);
}

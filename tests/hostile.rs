//! Hostile input, library: every public constructor and update path is fed arbitrary `f64`
//! (NaN, ±∞, subnormals, ±f64::MAX, ...), arbitrary symbols and arbitrary configurations. Each
//! call must answer with a value, a typed error or a counted rejection — never a panic — and a
//! rejected sample must leave what was already recorded untouched.
//!
//! Case counts: each property names its default count (`cases(n)`); the environment variable
//! `INFOTWIN_HOSTILE_CASES` scales them all by `INFOTWIN_HOSTILE_CASES / 1024` (unset: 1024,
//! the defaults). At the defaults the properties run 104 960 cases in total (the per-property
//! counts are listed in `docs/RELIABILITY.md`); `INFOTWIN_HOSTILE_CASES=10240` runs ten times as
//! many.

use std::sync::OnceLock;

use infotwin::adapt::{BoundedParameter, Feedback, FeedbackSettings, PaperPolicy, PaperSettings};
use infotwin::discretize::{Composite, DiscretizeError, NonUniform, Uniform};
use infotwin::estimate::KalmanFilter;
use infotwin::metrics::{
    conditional_mutual_information, entropy, entropy_with, joint_entropy, mutual_information,
    triple_entropies, triple_metrics, EntanglementMetrics, Estimator, MetricsError,
    WindowedEntropies, MAX_WINDOW,
};
use infotwin::mpc::{dare, expm, ContinuousModel, LinearModel, LinearMpc, RiccatiOptions};
use infotwin::traits::{
    Adjustment, Cause, Controller, Discretizer, Parameter, ParameterSpec, StateEstimator,
    TwinSignal,
};
use infotwin::twin::{
    Baseline, BaselineLearner, ChannelLayout, ChannelSpec, Detector, DetectorConfig, Observation,
    Twin, TwinChannel,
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

fn metrics_eq(a: &EntanglementMetrics, b: &EntanglementMetrics) -> bool {
    a.n == b.n
        && close(a.psi, b.psi)
        && close(a.asymmetry, b.asymmetry)
        && close(a.memory, b.memory)
        && close(a.h_sa_s_next, b.h_sa_s_next)
        && close(a.bipredictability, b.bipredictability)
}

/// Checks one checked discretization: finite samples get an in-range symbol, others a counted
/// rejection.
fn check_discretize(d: &mut dyn Discretizer, x: &[f64]) -> Result<(), TestCaseError> {
    let before = *d.counters();
    let r = d.discretize(x);
    let after = *d.counters();
    if x.len() != d.dim() {
        prop_assert!(
            matches!(r, Err(DiscretizeError::DimensionMismatch { .. })),
            "{:?}",
            r
        );
        prop_assert_eq!(before, after);
    } else if x.iter().any(|v| !v.is_finite()) {
        prop_assert!(matches!(r, Err(DiscretizeError::NonFinite { .. })), "{r:?}");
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
                let syms: Vec<u32> = finite.iter().map(|&x| u.bin_of(x).0).collect();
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
                        let (b, _) = d.bin_of(x);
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
    fn quantiles_any_sample(sample in vec_f64(24), bins in 0..300u32, xs in vec_f64(6)) {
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
            check_discretize(&mut u, &[x])?;
        }
        if let Ok(mut d) = NonUniform::new(&[lo, mid, hi]) {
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
        let est = if mm { Estimator::MillerMadow } else { Estimator::PlugIn };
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
            Err(e) => { prop_assert!(matches!(e, MetricsError::AlphabetOverflow { .. }), "{}", e); return Ok(()); }
        };
        let mut accepted: Vec<(u32, u32, u32)> = Vec::new();
        let mut rejected = 0;
        for &(s, a, sn) in &stream {
            let before = est.metrics(Estimator::MillerMadow);
            let before_samples: Vec<_> = est.samples().collect();
            match est.push(s, a, sn) {
                Ok(()) => {
                    prop_assert!(s < n_s && a < n_a && sn < n_sn);
                    accepted.push((s, a, sn));
                }
                Err(MetricsError::SymbolOutOfRange { symbol, alphabet, .. }) => {
                    prop_assert!(symbol >= alphabet);
                    rejected += 1;
                    prop_assert!(metrics_eq(&before, &est.metrics(Estimator::MillerMadow)));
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
            let b = triple_metrics(&s, &a, &sn, Estimator::PlugIn).unwrap();
            prop_assert!(metrics_eq(&b, &est.metrics(Estimator::PlugIn)));
        }
        est.clear();
        prop_assert!(est.is_empty());
        prop_assert_eq!(est.metrics(Estimator::PlugIn).psi, 0.0);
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
            let before = est.metrics(Estimator::PlugIn);
            let len = est.len();
            match est.push(s, a, sn) {
                Ok(()) => prop_assert_eq!(est.len(), (len + 1).min(w)),
                Err(_) => {
                    prop_assert!(s >= k || a >= k || sn >= k);
                    prop_assert!(metrics_eq(&before, &est.metrics(Estimator::PlugIn)));
                    prop_assert_eq!(est.len(), len);
                }
            }
        }
    }
}

#[test]
fn huge_alphabets_are_typed_errors() {
    for (n, w) in [(u32::MAX, 100), (u32::MAX, MAX_WINDOW), (1 << 22, 1 << 20)] {
        assert!(matches!(
            WindowedEntropies::new(n, n, n, w),
            Err(MetricsError::AlphabetOverflow { .. })
        ));
    }
    assert!(matches!(
        WindowedEntropies::cumulative(u32::MAX, u32::MAX, u32::MAX),
        Err(MetricsError::AlphabetOverflow { .. })
    ));
}

// ---------------------------------------------------------------- twin channel (weight 16)

fn spec(lag: usize, window: usize, s: Vec<usize>, a: Vec<usize>) -> ChannelSpec {
    ChannelSpec {
        name: "h".into(),
        s_features: s,
        a_features: a,
        lag,
        window,
        estimator: Estimator::MillerMadow,
    }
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
                    prop_assert!(metrics_eq(&m_before, &ch.metrics()));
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
        let ch = TwinChannel::from_edges(
            spec(1, 20, vec![0], vec![0]),
            vec![edges.clone()],
            vec![edges],
        )
        .unwrap();
        let mut twin = Twin::new(vec![ch], 0.01);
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
            h_s: h,
            psi,
            asymmetry: asym,
            memory: mem,
            bipredictability: psi / 3.0,
            ..EntanglementMetrics::default()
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
        let config = DetectorConfig { cusum_drift: cfg.0, clear_after_s: cfg.1, evolve_rate: cfg.2 };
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
                            prop_assert!(!ok, "{e}");
                            prop_assert_eq!(before, twin.channels()[0].estimator().samples().collect::<Vec<_>>());
                        }
                    }
                }
            }
        }
        let h = twin.health(4, 1);
        prop_assert!(h.len() <= 1);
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
            let sig = TwinSignal { time_s: t, channel: 0, current, baseline, alarm, cause: alarm.then_some(Cause::Unknown) };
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
        let _ = dare(&a, &b, &a, &q, nx, nu, &RiccatiOptions::default());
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
        assert!(dare(&[], &[], &[], &[], nx, nu, &RiccatiOptions::default()).is_err());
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
    let mut d = Detector::new(0, b, 0.01, DetectorConfig::default());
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
    let mut d = Detector::new(0, b, 0.01, DetectorConfig::default());
    let obs = Observation {
        time_s: 0.0,
        metrics: EntanglementMetrics::default(),
        triple: Some((0, 0, 0)),
    };
    assert!(d.observe(&obs).is_none());
}

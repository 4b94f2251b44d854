//! Known values of the entanglement metrics, batch and streaming.

use infotwin::metrics::{
    triple_metrics, EntanglementMetrics, EntropyEstimator, MetricsError, WindowedEntropies,
};

/// All four combinations of two fair bits, `reps` times.
fn fair_bits(reps: usize) -> (Vec<u32>, Vec<u32>) {
    let mut s = Vec::new();
    let mut a = Vec::new();
    for _ in 0..reps {
        for (x, y) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            s.push(x);
            a.push(y);
        }
    }
    (s, a)
}

fn streamed(s: &[u32], a: &[u32], sn: &[u32]) -> EntanglementMetrics {
    let mut w = WindowedEntropies::new(2, 2, 2, s.len()).unwrap();
    for i in 0..s.len() {
        w.push(s[i], a[i], sn[i]).unwrap();
    }
    w.metrics(EntropyEstimator::PlugIn)
}

/// The plug-in metrics of the triples, computed in batch and streamed through a window.
fn batch_and_streamed(s: &[u32], a: &[u32], sn: &[u32]) -> [EntanglementMetrics; 2] {
    [
        triple_metrics(s, a, sn, EntropyEstimator::PlugIn).unwrap(),
        streamed(s, a, sn),
    ]
}

fn assert_close(x: f64, y: f64, what: &str) {
    assert!((x - y).abs() < 1e-12, "{what}: {x} != {y}");
}

/// A metric of a record, its expected value and its name.
type Expected<'a> = (fn(&EntanglementMetrics) -> f64, f64, &'a str);

/// `S' = next(S, A)` over 25 copies of the four pairs of fair bits: the plug-in metrics,
/// batch and streamed, have the `expected` values.
fn assert_on_fair_bits(next: fn(u32, u32) -> u32, expected: &[Expected]) {
    let (s, a) = fair_bits(25);
    let sn: Vec<u32> = s.iter().zip(&a).map(|(&x, &y)| next(x, y)).collect();
    for m in batch_and_streamed(&s, &a, &sn) {
        for &(metric, want, what) in expected {
            assert_close(metric(&m), want, what);
        }
    }
}

#[test]
fn xor_binds_only_jointly() {
    assert_on_fair_bits(
        |s, a| s ^ a,
        &[
            (|m| m.psi, 1.0, "psi"),
            (|m| m.memory, 0.0, "memory"),
            (|m| m.i_a_s_next(), 0.0, "I(A;S')"),
            (|m| m.i_s_a(), 0.0, "I(S;A)"),
            (|m| m.asymmetry, 0.0, "asymmetry"),
            (|m| m.bipredictability, 1.0 / 3.0, "P"),
        ],
    );
}

/// `S' = S` gives ψ = μψ = H(S) = 1 bit; `S' = A` gives Λψ = ψ = 1 bit and μψ = 0.
#[test]
fn copying_the_state_or_the_action() {
    let copy_state: &[Expected] = &[
        (|m| m.psi, 1.0, "psi"),
        (|m| m.memory, 1.0, "memory"),
        (|m| m.h_s, 1.0, "H(S)"),
    ];
    assert_on_fair_bits(|s, _| s, copy_state);
    let copy_action: &[Expected] = &[
        (|m| m.asymmetry, 1.0, "asymmetry"),
        (|m| m.psi, 1.0, "psi"),
        (|m| m.memory, 0.0, "memory"),
    ];
    assert_on_fair_bits(|_, a| a, copy_action);
}

#[test]
fn a_biased_coin_has_its_textbook_entropy() {
    // p = 1/4: H = -(1/4)log2(1/4) - (3/4)log2(3/4) = 0.811278124459...
    let x = [1, 0, 0, 0];
    let h = infotwin::metrics::entropy(&x).unwrap();
    assert_close(h, 0.811_278_124_459_132_9, "H");
}

#[test]
fn miller_madow_adds_the_cell_correction() {
    let x = [0, 1, 2, 3]; // 4 cells, N = 4: +3 / (2·4·ln 2)
    let plug = infotwin::metrics::entropy(&x).unwrap();
    let mm = infotwin::metrics::entropy_with(&x, EntropyEstimator::MillerMadow).unwrap();
    assert_close(plug, 2.0, "plug-in");
    assert_close(
        mm - plug,
        3.0 / (8.0 * std::f64::consts::LN_2),
        "correction",
    );
}

#[test]
fn saturation_counts_singletons() {
    let mut w = WindowedEntropies::new(4, 1, 1, 8).unwrap();
    for s in [0, 0, 1, 2, 3, 3, 3, 1] {
        w.push(s, 0, 0).unwrap();
    }
    let sat = w.saturation();
    assert_eq!(sat.occupied_sa_s_next, 4);
    assert_eq!(sat.singletons_sa_s_next, 1); // only symbol 2 appears once
    assert!((sat.singleton_fraction() - 0.25).abs() < 1e-15);
    assert!((sat.samples_per_cell() - 2.0).abs() < 1e-15);
}

#[test]
fn bad_input_is_a_typed_error() {
    use infotwin::metrics::{entropy, mutual_information};
    assert_eq!(entropy(&[]), Err(MetricsError::Empty));
    assert!(matches!(
        mutual_information(&[1, 2], &[1]),
        Err(MetricsError::LengthMismatch {
            first: 2,
            second: 1
        })
    ));
    assert_eq!(
        WindowedEntropies::new(2, 2, 2, 0).unwrap_err(),
        MetricsError::ZeroWindow
    );
    assert!(matches!(
        WindowedEntropies::new(0, 2, 2, 5),
        Err(MetricsError::ZeroAlphabet { .. })
    ));
    assert!(matches!(
        WindowedEntropies::new(2, 2, 2, usize::MAX),
        Err(MetricsError::WindowTooLong { .. })
    ));
    let mut w = WindowedEntropies::new(2, 2, 2, 4).unwrap();
    w.push(1, 1, 1).unwrap();
    assert!(matches!(
        w.push(2, 0, 0),
        Err(MetricsError::SymbolOutOfRange { symbol: 2, .. })
    ));
    assert_eq!((w.len(), w.rejected(), w.pushed()), (1, 1, 1));
    let empty = WindowedEntropies::new(2, 2, 2, 4)
        .unwrap()
        .metrics(EntropyEstimator::MillerMadow);
    assert_eq!(empty.psi, 0.0);
}

#[test]
fn clear_forgets_and_reuses() {
    let mut w = WindowedEntropies::new(3, 3, 3, 5).unwrap();
    for i in 0..12u32 {
        w.push(i % 3, (i / 3) % 3, (i + 1) % 3).unwrap();
    }
    w.clear();
    assert!(w.is_empty());
    w.push(1, 2, 0).unwrap();
    assert_eq!(w.samples().collect::<Vec<_>>(), vec![(1, 2, 0)]);
    assert_eq!(w.metrics(EntropyEstimator::PlugIn).h_sa_s_next, 0.0);
}

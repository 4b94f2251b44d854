//! Property tests: the information identities hold for every input.

use std::collections::VecDeque;

use infotwin::discretize::{Composite, NonUniform, Uniform};
use infotwin::metrics::{
    conditional_mutual_information, entropy, entropy_with, joint_entropy, mutual_information,
    triple_entropies, triple_metrics, EntanglementMetrics, Estimator, WindowedEntropies,
};
use infotwin::traits::Discretizer;
use proptest::prelude::*;

const TOL: f64 = 1e-9;

/// A symbol sequence over an alphabet of 1..=`max_k` symbols.
fn symbols(max_k: u32, max_len: usize) -> impl Strategy<Value = Vec<u32>> {
    (1..=max_k).prop_flat_map(move |k| prop::collection::vec(0..k, 1..max_len))
}

/// Triples of equal-length sequences.
fn triples(max_k: u32, max_len: usize) -> impl Strategy<Value = (Vec<u32>, Vec<u32>, Vec<u32>)> {
    (1..max_len, 1..=max_k, 1..=max_k, 1..=max_k).prop_flat_map(|(n, ks, ka, kn)| {
        (
            prop::collection::vec(0..ks, n),
            prop::collection::vec(0..ka, n),
            prop::collection::vec(0..kn, n),
        )
    })
}

fn distinct(x: &[u32]) -> usize {
    let mut v = x.to_vec();
    v.sort_unstable();
    v.dedup();
    v.len()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= TOL
}

fn metrics_close(a: &EntanglementMetrics, b: &EntanglementMetrics) -> bool {
    a.n == b.n
        && [
            (a.h_s, b.h_s),
            (a.h_a, b.h_a),
            (a.h_s_next, b.h_s_next),
            (a.h_sa, b.h_sa),
            (a.h_a_s_next, b.h_a_s_next),
            (a.h_s_s_next, b.h_s_s_next),
            (a.h_sa_s_next, b.h_sa_s_next),
            (a.psi, b.psi),
            (a.asymmetry, b.asymmetry),
            (a.memory, b.memory),
            (a.bipredictability, b.bipredictability),
        ]
        .iter()
        .all(|&(x, y)| close(x, y))
}

proptest! {
    #[test]
    fn entropy_is_between_zero_and_log_distinct(x in symbols(12, 300)) {
        let h = entropy(&x).unwrap();
        prop_assert!(h >= 0.0);
        prop_assert!(h <= (distinct(&x) as f64).log2() + TOL);
    }

    #[test]
    fn mutual_information_is_symmetric_nonnegative_and_bounded((x, y, _) in triples(8, 200)) {
        let ixy = mutual_information(&x, &y).unwrap();
        let iyx = mutual_information(&y, &x).unwrap();
        prop_assert!(close(ixy, iyx));
        prop_assert!(ixy >= -TOL);
        let (hx, hy) = (entropy(&x).unwrap(), entropy(&y).unwrap());
        prop_assert!(ixy <= hx.min(hy) + TOL);
        prop_assert!(joint_entropy(&x, &y).unwrap() <= hx + hy + TOL);
    }

    #[test]
    fn conditional_mutual_information_is_nonnegative((x, y, z) in triples(6, 200)) {
        prop_assert!(conditional_mutual_information(&x, &y, &z).unwrap() >= -TOL);
    }

    #[test]
    fn chain_rule_for_psi((s, a, sn) in triples(6, 250)) {
        let m = triple_metrics(&s, &a, &sn, Estimator::PlugIn).unwrap();
        // psi = I(A;S') + I(S;S'|A)
        let via_action = mutual_information(&a, &sn).unwrap()
            + conditional_mutual_information(&s, &sn, &a).unwrap();
        // psi = mu_psi + I(A;S'|S)
        let via_memory = m.memory + conditional_mutual_information(&a, &sn, &s).unwrap();
        prop_assert!(close(m.psi, via_action), "{} vs {}", m.psi, via_action);
        prop_assert!(close(m.psi, via_memory), "{} vs {}", m.psi, via_memory);
        // and the metric definitions agree with the pairwise informations
        prop_assert!(close(m.memory, mutual_information(&s, &sn).unwrap()));
        prop_assert!(close(
            m.asymmetry,
            mutual_information(&a, &sn).unwrap() - mutual_information(&s, &a).unwrap()
        ));
        prop_assert!(m.psi >= m.memory - TOL);
        prop_assert!(m.bipredictability >= -TOL && m.bipredictability <= 1.0 + TOL);
    }

    #[test]
    fn metrics_are_invariant_under_relabelling(
        (s, a, sn) in triples(6, 200),
        perm in Just((0u32..6).collect::<Vec<u32>>()).prop_shuffle(),
        offset in 0u32..1_000_000,
    ) {
        let relabel = |v: &[u32]| v.iter().map(|&x| perm[x as usize] * 7 + offset).collect::<Vec<_>>();
        let m = triple_metrics(&s, &a, &sn, Estimator::PlugIn).unwrap();
        let r = triple_metrics(&relabel(&s), &relabel(&a), &relabel(&sn), Estimator::PlugIn).unwrap();
        prop_assert!(metrics_close(&m, &r));
    }

    #[test]
    fn miller_madow_is_never_below_plug_in(x in symbols(20, 200)) {
        prop_assert!(entropy_with(&x, Estimator::MillerMadow).unwrap() >= entropy(&x).unwrap());
    }

    #[test]
    fn streaming_equals_batch_after_any_pushes(
        window in 1usize..40,
        alphabets in (1u32..6, 1u32..6, 1u32..6),
        // symbols up to 6 so that some pushes fall outside the alphabet and are rejected
        pushes in prop::collection::vec((0u32..7, 0u32..7, 0u32..7), 1..200),
        estimator in prop_oneof![Just(Estimator::PlugIn), Just(Estimator::MillerMadow)],
    ) {
        let (ns, na, nn) = alphabets;
        let mut est = WindowedEntropies::new(ns, na, nn, window).unwrap();
        let mut reference: VecDeque<(u32, u32, u32)> = VecDeque::new();
        let mut rejected = 0;
        for &(s, a, sn) in &pushes {
            let valid = s < ns && a < na && sn < nn;
            let before = est.metrics(estimator);
            let r = est.push(s, a, sn);
            prop_assert_eq!(r.is_ok(), valid);
            if valid {
                if reference.len() == window {
                    reference.pop_front();
                }
                reference.push_back((s, a, sn));
            } else {
                rejected += 1;
                // a rejected sample loses nothing already recorded
                prop_assert_eq!(est.metrics(estimator), before);
            }
            prop_assert_eq!(est.len(), reference.len());
            prop_assert!(est.samples().eq(reference.iter().copied()));
            if !reference.is_empty() {
                let s: Vec<u32> = reference.iter().map(|t| t.0).collect();
                let a: Vec<u32> = reference.iter().map(|t| t.1).collect();
                let sn: Vec<u32> = reference.iter().map(|t| t.2).collect();
                let batch = triple_metrics(&s, &a, &sn, estimator).unwrap();
                prop_assert!(metrics_close(&est.metrics(estimator), &batch),
                    "stream {:?}\nbatch {:?}", est.metrics(estimator), batch);
                let sat = est.saturation();
                prop_assert!(sat.singletons_sa_s_next <= sat.occupied_sa_s_next);
                prop_assert!(sat.occupied_sa_s_next <= reference.len() as u64);
            }
        }
        prop_assert_eq!(est.rejected(), rejected);
    }

    #[test]
    fn cumulative_equals_batch((s, a, sn) in triples(9, 400)) {
        let mut est = WindowedEntropies::cumulative(9, 9, 9).unwrap();
        for i in 0..s.len() {
            est.push(s[i], a[i], sn[i]).unwrap();
        }
        let e = est.entropies(Estimator::PlugIn);
        let b = triple_entropies(&s, &a, &sn, Estimator::PlugIn).unwrap();
        prop_assert!(close(e.h_sa_s_next, b.h_sa_s_next) && close(e.h_s, b.h_s)
            && close(e.h_sa, b.h_sa) && close(e.h_s_s_next, b.h_s_s_next));
    }

    #[test]
    fn uniform_is_monotone_and_in_range(
        lo in -1e6f64..1e6, width in 1e-6f64..1e6, bins in 1u32..200,
        mut xs in prop::collection::vec(-3e6f64..3e6, 2..50),
    ) {
        let mut d = Uniform::new(lo, lo + width, bins).unwrap();
        xs.sort_by(f64::total_cmp);
        let b: Vec<u32> = xs.iter().map(|&x| d.discretize_scalar(x).unwrap()).collect();
        prop_assert!(b.iter().all(|&v| v < bins));
        prop_assert!(b.windows(2).all(|w| w[0] <= w[1]));
        let c = d.counters();
        prop_assert_eq!(c.accepted, xs.len() as u64);
        let outside = xs.iter().filter(|&&x| x < lo || x > lo + width).count() as u64;
        prop_assert_eq!(c.clipped(), outside);
    }

    #[test]
    fn edges_and_quantiles_are_monotone_and_in_range(
        sample in prop::collection::vec(-100f64..100.0, 2..200),
        bins in 1u32..30,
        mut xs in prop::collection::vec(-300f64..300.0, 2..50),
    ) {
        prop_assume!(sample.iter().any(|&v| v != sample[0]));
        let mut q = NonUniform::from_quantiles(&sample, bins).unwrap();
        let k = q.alphabet_size();
        prop_assert!(k >= 1 && k <= bins);
        prop_assert!(q.edges().windows(2).all(|w| w[0] < w[1]));
        xs.sort_by(f64::total_cmp);
        let b: Vec<u32> = xs.iter().map(|&x| q.discretize_scalar(x).unwrap()).collect();
        prop_assert!(b.iter().all(|&v| v < k));
        prop_assert!(b.windows(2).all(|w| w[0] <= w[1]));
        // the fitting sample itself is never clipped
        let mut q2 = NonUniform::new(q.edges()).unwrap();
        for &v in &sample {
            q2.discretize_scalar(v).unwrap();
        }
        prop_assert_eq!(q2.counters().clipped(), 0);
    }

    #[test]
    fn composite_symbols_are_in_range_and_decode(
        bins in prop::collection::vec(1u32..12, 1..4),
        xs in prop::collection::vec(-2f64..2.0, 4),
    ) {
        let parts: Vec<Box<dyn Discretizer + Send + Sync>> = bins
            .iter()
            .map(|&b| Box::new(Uniform::new(-1.0, 1.0, b).unwrap()) as Box<dyn Discretizer + Send + Sync>)
            .collect();
        let singles: Vec<Uniform> = bins.iter().map(|&b| Uniform::new(-1.0, 1.0, b).unwrap()).collect();
        let mut c = Composite::new(parts).unwrap();
        let x = &xs[..bins.len()];
        let sym = c.discretize(x).unwrap();
        prop_assert!(sym < c.alphabet_size());
        let mut digits = Vec::new();
        c.decode(sym, &mut digits);
        for (i, d) in singles.iter().enumerate() {
            prop_assert_eq!(digits[i], d.bin_of(x[i]).unwrap().0);
        }
    }
}

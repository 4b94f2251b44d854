//! Discretizer configuration errors, clipping and rejection counting.

use infotwin::discretize::{Composite, DiscretizeError, NonUniform, Uniform};
use infotwin::traits::Discretizer;

#[test]
fn bad_configuration_is_a_typed_error() {
    assert_eq!(Uniform::new(0.0, 1.0, 0), Err(DiscretizeError::ZeroBins));
    assert!(matches!(
        Uniform::new(1.0, 1.0, 4),
        Err(DiscretizeError::InvalidRange { .. })
    ));
    assert!(matches!(
        Uniform::new(2.0, 1.0, 4),
        Err(DiscretizeError::InvalidRange { .. })
    ));
    assert!(matches!(
        Uniform::new(f64::NAN, 1.0, 4),
        Err(DiscretizeError::InvalidRange { .. })
    ));
    assert!(matches!(
        Uniform::new(-f64::MAX, f64::MAX, 4),
        Err(DiscretizeError::InvalidRange { .. })
    ));
    assert_eq!(
        NonUniform::new(&[1.0]),
        Err(DiscretizeError::TooFewEdges { got: 1 })
    );
    assert_eq!(
        NonUniform::new(&[0.0, 2.0, 1.0]),
        Err(DiscretizeError::UnsortedEdges {
            index: 2,
            value: 1.0
        })
    );
    assert_eq!(
        NonUniform::new(&[0.0, 1.0, 1.0]),
        Err(DiscretizeError::UnsortedEdges {
            index: 2,
            value: 1.0
        })
    );
    assert!(matches!(
        NonUniform::new(&[0.0, f64::INFINITY]),
        Err(DiscretizeError::UnsortedEdges { index: 1, .. })
    ));
    assert_eq!(
        NonUniform::from_quantiles(&[], 4),
        Err(DiscretizeError::EmptySample)
    );
    assert_eq!(
        NonUniform::from_quantiles(&[f64::NAN], 4),
        Err(DiscretizeError::EmptySample)
    );
    assert_eq!(
        NonUniform::from_quantiles(&[3.0, 3.0], 4),
        Err(DiscretizeError::DegenerateSample { value: 3.0 })
    );
    assert_eq!(
        NonUniform::from_quantiles(&[1.0, 2.0], 0),
        Err(DiscretizeError::ZeroBins)
    );
    assert_eq!(Uniform::fit(&[], 3), Err(DiscretizeError::EmptySample));
    assert!(matches!(
        Composite::new(vec![]),
        Err(DiscretizeError::EmptyComposite)
    ));
    let big: Vec<Box<dyn Discretizer + Send + Sync>> = (0..3)
        .map(|_| {
            Box::new(Uniform::new(0.0, 1.0, 5000).unwrap()) as Box<dyn Discretizer + Send + Sync>
        })
        .collect();
    assert!(matches!(
        Composite::new(big),
        Err(DiscretizeError::AlphabetOverflow)
    ));
}

#[test]
fn non_finite_values_are_rejected_and_counted_never_binned() {
    let mut d = Uniform::new(0.0, 1.0, 4).unwrap();
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            d.discretize_scalar(v),
            Err(DiscretizeError::NonFinite { index: 0, .. })
        ));
    }
    assert_eq!(d.discretize_scalar(0.3).unwrap(), 1);
    let c = d.counters();
    assert_eq!((c.rejected_non_finite, c.accepted), (3, 1));
    assert!(matches!(
        d.discretize(&[0.1, 0.2]),
        Err(DiscretizeError::DimensionMismatch {
            expected: 1,
            got: 2
        })
    ));
}

#[test]
fn outside_values_go_to_edge_bins_and_are_counted() {
    let mut d = NonUniform::new(&[-10.0, -1.0, -0.1, 0.1, 1.0, 10.0]).unwrap();
    assert_eq!(d.discretize_scalar(-100.0).unwrap(), 0);
    assert_eq!(d.discretize_scalar(100.0).unwrap(), 4);
    assert_eq!(d.discretize_scalar(10.0).unwrap(), 4); // the top edge is inside
    assert_eq!(d.discretize_scalar(0.0).unwrap(), 2);
    assert_eq!(d.discretize_scalar(-0.1).unwrap(), 2); // bins are [e_i, e_{i+1})
    let c = d.counters();
    assert_eq!((c.clipped_low, c.clipped_high, c.accepted), (1, 1, 5));
}

#[test]
fn uniform_bins_are_equal_width() {
    let d = Uniform::new(-1.0, 1.0, 4).unwrap();
    let bins: Vec<u32> = [-1.0, -0.51, -0.49, 0.0, 0.49, 0.51, 1.0]
        .iter()
        .map(|&x| d.bin_of(x).unwrap().0)
        .collect();
    assert_eq!(bins, vec![0, 0, 1, 2, 2, 3, 3]);
}

#[test]
fn quantile_edges_balance_occupancy_and_merge_ties() {
    let sample: Vec<f64> = (0..1000)
        .map(|i| ((i * 7919) % 1000) as f64 / 10.0)
        .collect();
    let mut q = NonUniform::from_quantiles(&sample, 10).unwrap();
    let mut counts = [0u32; 10];
    for &v in &sample {
        counts[q.discretize_scalar(v).unwrap() as usize] += 1;
    }
    assert!(
        counts.iter().all(|&c| (95..=105).contains(&c)),
        "{counts:?}"
    );
    // heavy ties: most of the sample is zero
    let mut tied = vec![0.0; 90];
    tied.extend((1..=10).map(|i| i as f64));
    tied.push(f64::NAN);
    let q = NonUniform::from_quantiles(&tied, 10).unwrap();
    assert!(q.alphabet_size() < 10);
    assert_eq!(q.edges()[0], 0.0);
    assert_eq!(*q.edges().last().unwrap(), 10.0);
    assert_eq!(q.counters().rejected_non_finite, 1);
}

#[test]
fn composite_packs_mixed_radix() {
    let parts: Vec<Box<dyn Discretizer + Send + Sync>> = vec![
        Box::new(Uniform::new(0.0, 3.0, 3).unwrap()),
        Box::new(Uniform::new(0.0, 2.0, 2).unwrap()),
        Box::new(NonUniform::new(&[0.0, 1.0, 2.0, 3.0, 4.0]).unwrap()),
    ];
    let mut c = Composite::new(parts).unwrap();
    assert_eq!((c.dim(), c.alphabet_size()), (3, 24));
    // digits (2, 1, 3): 2 + 3·(1 + 2·3) = 23
    assert_eq!(c.discretize(&[2.5, 1.5, 3.5]).unwrap(), 23);
    assert_eq!(c.discretize(&[0.0, 0.0, 0.0]).unwrap(), 0);
    assert!(c.discretize(&[0.0, f64::NAN, 0.0]).is_err());
    assert!(c.discretize(&[0.0, 0.0]).is_err());
    let k = c.counters();
    assert_eq!((k.accepted, k.rejected_non_finite), (2, 1));
    let mut digits = Vec::new();
    c.decode(23, &mut digits);
    assert_eq!(digits, vec![2, 1, 3]);
}

/// The quantile edges before the crate had one quantile function (`stats`), as written in
/// `discretize/quantile.rs` then: the reference the shared interpolation must reproduce bit
/// for bit, since the edges feed every fitted baseline.
fn edges_before_unification(sample: &[f64], bins: u32) -> Vec<f64> {
    let mut v: Vec<f64> = sample.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_unstable_by(f64::total_cmp);
    let hi = v[v.len() - 1];
    let last = (v.len() - 1) as f64;
    let mut edges: Vec<f64> = Vec::new();
    for i in 0..=bins {
        let pos = last * i as f64 / bins as f64;
        let j = pos as usize;
        let frac = pos - j as f64;
        let q = if j + 1 < v.len() {
            let gap = v[j + 1] - v[j];
            if gap.is_finite() {
                v[j] + frac * gap
            } else {
                (v[j] * (1.0 - frac) + v[j + 1] * frac).clamp(v[j], v[j + 1])
            }
        } else {
            v[j]
        };
        if edges.last().is_none_or(|&e| q > e) {
            edges.push(q);
        }
    }
    let top = edges.len() - 1;
    edges[top] = hi;
    edges
}

#[test]
fn quantile_edges_are_bit_identical_to_the_former_formula() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for case in 0..400 {
        let n = rng.random_range(2..3000);
        let scale = 10f64.powi(rng.random_range(-300..300));
        let sample: Vec<f64> = (0..n)
            .map(|_| match case % 4 {
                0 => rng.random::<f64>() * scale,
                1 => (rng.random::<f64>() - 0.5) * scale,
                // ties
                2 => (rng.random_range(0..8) as f64) * 0.1,
                // heavy tails up to the float limit
                _ => (rng.random::<f64>() - 0.5) * f64::MAX * rng.random::<f64>().powi(8),
            })
            .collect();
        let bins = rng.random_range(1..200);
        let Ok(q) = NonUniform::from_quantiles(&sample, bins) else {
            continue;
        };
        let reference = edges_before_unification(&sample, bins);
        let same = q.edges().len() == reference.len()
            && q.edges()
                .iter()
                .zip(&reference)
                .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "case {case}: {:?} vs {reference:?}", q.edges());
    }
}

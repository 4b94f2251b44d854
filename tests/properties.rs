//! Property tests of the information measures against an independent reference.
//!
//! No property here compares the crate with itself. Every entropy and information the crate
//! reports is compared with the [`reference`] module below, which works from joint counts:
//!
//! * the sample tuples are counted in a `BTreeMap` keyed by the tuple itself (the crate sorts
//!   bit-packed keys in batch mode and keeps fixed-point `Σ c log2 c` sums in streaming mode);
//! * entropies are `H = −Σ p log2 p` with `p = c / n` (the crate uses
//!   `log2 n − (1/n) Σ c log2 c`, and clamps it at 0);
//! * mutual informations are Kullback–Leibler sums over the joint cells,
//!   `I(X;Y) = Σ p(x,y) log2 [p(x,y) / (p(x) p(y))]` and
//!   `I(X;Y|Z) = Σ p(x,y,z) log2 [p(z) p(x,y,z) / (p(x,z) p(y,z))]`, not differences of
//!   entropies (the crate computes every information as a difference of entropies);
//! * Miller–Madow, with the crate's convention (`EntropyEstimator::correct` in src/metrics/mod.rs,
//!   and the streaming `entropy` in src/metrics/window.rs): every entropy, marginal or joint,
//!   gets `+ (m − 1) / (2 n ln 2)` bits, `m` the occupied cells of that distribution and `n`
//!   the sample count (so nothing is added when `m = 1`); ψ, Λψ, μψ and P under Miller–Madow
//!   are the same combinations of the corrected entropies as under plug-in.
//!
//! Bounds and inequalities are checked twice: on the reference values (what the mathematics
//! says) and on the crate's values against bounds built from the reference entropies.

use std::collections::VecDeque;

use infotwin::discretize::{Composite, NonUniform, Uniform};
use infotwin::metrics::{
    conditional_mutual_information, entropy, entropy_with, joint_entropy, mutual_information,
    triple_entropies, triple_metrics, EntanglementMetrics, Entropies, EntropyEstimator,
    WindowedEntropies,
};
use infotwin::traits::Discretizer;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Crate value against reference value, in bits. The streaming estimator rounds each
/// `c log2 c` term once to `2^-41`; the rest is `f64` rounding (about `1e-15 · log2 n`).
const TOL: f64 = 1e-9;
/// Slack for inequalities between reference values (pure `f64` rounding).
const REF_TOL: f64 = 1e-12;

/// The independent computation the crate is checked against.
mod reference {
    use std::collections::BTreeMap;
    use std::f64::consts::LN_2;

    use infotwin::metrics::EntropyEstimator;

    /// Occurrences of each distinct key.
    pub fn counts<K: Ord + Clone>(keys: &[K]) -> BTreeMap<K, u64> {
        let mut m = BTreeMap::new();
        for k in keys {
            *m.entry(k.clone()).or_insert(0u64) += 1;
        }
        m
    }

    /// Occupied cells (distinct keys).
    pub fn cells<K: Ord + Clone>(keys: &[K]) -> usize {
        counts(keys).len()
    }

    /// `−Σ p log2 p`, `p = c / n`, over the counts of `n` samples.
    fn plug_in_of_counts<K>(counts: &BTreeMap<K, u64>, n: usize) -> f64 {
        let n = n as f64;
        -counts
            .values()
            .map(|&c| {
                let p = c as f64 / n;
                p * p.log2()
            })
            .sum::<f64>()
    }

    /// Plug-in entropy `−Σ p log2 p`, `p = c / n`, in bits.
    pub fn plug_in<K: Ord + Clone>(keys: &[K]) -> f64 {
        plug_in_of_counts(&counts(keys), keys.len())
    }

    /// Miller–Madow entropy: plug-in plus `(m − 1) / (2 n ln 2)` bits, `m` occupied cells.
    pub fn miller_madow<K: Ord + Clone>(keys: &[K]) -> f64 {
        let c = counts(keys);
        let (m, n) = (c.len() as f64, keys.len() as f64);
        plug_in_of_counts(&c, keys.len()) + (m - 1.0) / (2.0 * n * LN_2)
    }

    /// Entropy with the given estimator.
    pub fn entropy<K: Ord + Clone>(keys: &[K], estimator: EntropyEstimator) -> f64 {
        match estimator {
            EntropyEstimator::PlugIn => plug_in(keys),
            EntropyEstimator::MillerMadow => miller_madow(keys),
            other => panic!("no reference for {other:?}"),
        }
    }

    /// `I(X;Y) = Σ p(x,y) log2 [p(x,y) / (p(x) p(y))] = Σ (c/n) log2 (n c / (c_x c_y))`.
    pub fn mi<X: Ord + Clone, Y: Ord + Clone>(x: &[X], y: &[Y]) -> f64 {
        assert_eq!(x.len(), y.len());
        let n = x.len() as f64;
        let (cx, cy) = (counts(x), counts(y));
        let pairs: Vec<(X, Y)> = x.iter().cloned().zip(y.iter().cloned()).collect();
        counts(&pairs)
            .iter()
            .map(|((a, b), &c)| {
                let c = c as f64;
                c / n * (n * c / (cx[a] as f64 * cy[b] as f64)).log2()
            })
            .sum()
    }

    /// `I(X;Y|Z) = Σ p(x,y,z) log2 [p(z) p(x,y,z) / (p(x,z) p(y,z))]`.
    pub fn cmi<X: Ord + Clone, Y: Ord + Clone, Z: Ord + Clone>(x: &[X], y: &[Y], z: &[Z]) -> f64 {
        assert!(x.len() == y.len() && y.len() == z.len());
        let n = x.len() as f64;
        let xz: Vec<(X, Z)> = x.iter().cloned().zip(z.iter().cloned()).collect();
        let yz: Vec<(Y, Z)> = y.iter().cloned().zip(z.iter().cloned()).collect();
        let xyz: Vec<(X, Y, Z)> = x
            .iter()
            .cloned()
            .zip(y.iter().cloned())
            .zip(z.iter().cloned())
            .map(|((a, b), c)| (a, b, c))
            .collect();
        let (cz, cxz, cyz) = (counts(z), counts(&xz), counts(&yz));
        counts(&xyz)
            .iter()
            .map(|((a, b, c), &k)| {
                let k = k as f64;
                let num = cz[c] as f64 * k;
                let den = cxz[&(a.clone(), c.clone())] as f64 * cyz[&(b.clone(), c.clone())] as f64;
                k / n * (num / den).log2()
            })
            .sum()
    }

    /// The columns of a set of triples, and the pairs the seven entropies need.
    pub struct Columns {
        pub s: Vec<u32>,
        pub a: Vec<u32>,
        pub sn: Vec<u32>,
        pub sa: Vec<(u32, u32)>,
        pub a_sn: Vec<(u32, u32)>,
        pub s_sn: Vec<(u32, u32)>,
    }

    impl Columns {
        pub fn new(t: &[(u32, u32, u32)]) -> Self {
            Columns {
                s: t.iter().map(|x| x.0).collect(),
                a: t.iter().map(|x| x.1).collect(),
                sn: t.iter().map(|x| x.2).collect(),
                sa: t.iter().map(|x| (x.0, x.1)).collect(),
                a_sn: t.iter().map(|x| (x.1, x.2)).collect(),
                s_sn: t.iter().map(|x| (x.0, x.2)).collect(),
            }
        }
    }

    /// Reference entropies and informations of a non-empty set of triples.
    #[derive(Debug, Clone, Copy)]
    pub struct Reference {
        pub n: u64,
        /// `H(S), H(A), H(S'), H(S,A), H(A,S'), H(S,S'), H(S,A,S')`.
        pub h: [f64; 7],
        pub psi: f64,
        pub asymmetry: f64,
        pub memory: f64,
        pub bipredictability: f64,
        /// Plug-in only (KL sums; NaN under Miller–Madow): `I(A;S')`, `I(S;A)`, `I(A;S'|S)`,
        /// `I(S;S'|A)`.
        pub i_a_sn: f64,
        pub i_s_a: f64,
        pub i_a_sn_given_s: f64,
        pub i_s_sn_given_a: f64,
    }

    /// Occupied cells of `(S,A)`, `(A,S')`, `(S,S')`, `(S,A,S')` and singleton `(S,A,S')` cells.
    pub fn occupancy(t: &[(u32, u32, u32)]) -> [u64; 5] {
        let c = Columns::new(t);
        let full = counts(t);
        [
            cells(&c.sa) as u64,
            cells(&c.a_sn) as u64,
            cells(&c.s_sn) as u64,
            full.len() as u64,
            full.values().filter(|&&k| k == 1).count() as u64,
        ]
    }

    /// The reference for `t` (non-empty). Under plug-in, ψ, Λψ and μψ are KL sums; under
    /// Miller–Madow they are the crate's combinations of the corrected reference entropies
    /// (src/metrics/mod.rs, `EntanglementMetrics::from_entropies`).
    pub fn of(t: &[(u32, u32, u32)], estimator: EntropyEstimator) -> Reference {
        assert!(!t.is_empty());
        let c = Columns::new(t);
        let h = [
            entropy(&c.s, estimator),
            entropy(&c.a, estimator),
            entropy(&c.sn, estimator),
            entropy(&c.sa, estimator),
            entropy(&c.a_sn, estimator),
            entropy(&c.s_sn, estimator),
            entropy(t, estimator),
        ];
        let mut r = Reference {
            n: t.len() as u64,
            h,
            psi: h[3] + h[2] - h[6],
            asymmetry: (h[1] + h[2] - h[4]) - (h[0] + h[1] - h[3]),
            memory: h[0] + h[2] - h[5],
            bipredictability: 0.0,
            i_a_sn: f64::NAN,
            i_s_a: f64::NAN,
            i_a_sn_given_s: f64::NAN,
            i_s_sn_given_a: f64::NAN,
        };
        if estimator == EntropyEstimator::PlugIn {
            r.i_a_sn = mi(&c.a, &c.sn);
            r.i_s_a = mi(&c.s, &c.a);
            r.psi = mi(&c.sa, &c.sn);
            r.asymmetry = r.i_a_sn - r.i_s_a;
            r.memory = mi(&c.s, &c.sn);
            r.i_a_sn_given_s = cmi(&c.a, &c.sn, &c.s);
            r.i_s_sn_given_a = cmi(&c.s, &c.sn, &c.a);
        }
        let denom = h[0] + h[1] + h[2];
        r.bipredictability = if denom > 0.0 { r.psi / denom } else { 0.0 };
        r
    }
}

use reference::Reference;

/// The reference's and the crate's metrics of the triples `t` under `e`.
fn reference_and_crate(
    t: &[(u32, u32, u32)],
    e: EntropyEstimator,
) -> (Reference, EntanglementMetrics) {
    let (s, a, sn) = columns(t);
    (reference::of(t, e), triple_metrics(&s, &a, &sn, e).unwrap())
}

fn entropies_array(e: &Entropies) -> [f64; 7] {
    [
        e.h_s,
        e.h_a,
        e.h_s_next,
        e.h_sa,
        e.h_a_s_next,
        e.h_s_s_next,
        e.h_sa_s_next,
    ]
}

const NAMES: [&str; 7] = [
    "H(S)",
    "H(A)",
    "H(S')",
    "H(S,A)",
    "H(A,S')",
    "H(S,S')",
    "H(S,A,S')",
];

fn check(got: f64, want: f64, what: &str) -> Result<(), TestCaseError> {
    prop_assert!(
        (got - want).abs() <= TOL,
        "{}: crate {} vs reference {} (diff {:e})",
        what,
        got,
        want,
        got - want
    );
    Ok(())
}

fn check_entropies(got: &Entropies, want: &Reference, ctx: &str) -> Result<(), TestCaseError> {
    for (i, g) in entropies_array(got).iter().enumerate() {
        check(*g, want.h[i], &format!("{ctx} {}", NAMES[i]))?;
    }
    Ok(())
}

/// All seven entropies, n, ψ, Λψ, μψ and P against the reference.
fn check_metrics(
    got: &EntanglementMetrics,
    want: &Reference,
    ctx: &str,
) -> Result<(), TestCaseError> {
    prop_assert_eq!(got.n, want.n, "{} n", ctx);
    check_entropies(&got.entropies(), want, ctx)?;
    check(got.psi, want.psi, &format!("{ctx} psi"))?;
    check(got.asymmetry, want.asymmetry, &format!("{ctx} asymmetry"))?;
    check(got.memory, want.memory, &format!("{ctx} memory"))?;
    check(
        got.bipredictability,
        want.bipredictability,
        &format!("{ctx} bipredictability"),
    )?;
    Ok(())
}

/// `lo ≤ x ≤ hi` up to `tol`.
fn within(x: f64, lo: f64, hi: f64, tol: f64, what: &str) -> Result<(), TestCaseError> {
    prop_assert!(
        x >= lo - tol && x <= hi + tol,
        "{} = {} outside [{}, {}]",
        what,
        x,
        lo,
        hi
    );
    Ok(())
}

fn columns(t: &[(u32, u32, u32)]) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
    (
        t.iter().map(|x| x.0).collect(),
        t.iter().map(|x| x.1).collect(),
        t.iter().map(|x| x.2).collect(),
    )
}

/// A symbol sequence over 1..=`max_k` symbols; with `spread`, the symbols are mapped by an
/// odd multiplier (a bijection of u32) so they use the high bits too.
fn symbols(max_k: u32, max_len: usize) -> impl Strategy<Value = Vec<u32>> {
    (1..=max_k, any::<bool>()).prop_flat_map(move |(k, spread)| {
        prop::collection::vec(0..k, 1..max_len).prop_map(move |v| {
            if spread {
                v.into_iter().map(|x| x.wrapping_mul(0x9E37_79B9)).collect()
            } else {
                v
            }
        })
    })
}

/// Non-empty triples `(s, a, s')` over alphabets of up to `max_k` symbols, with a tunable
/// dependence so that the informations range from 0 to their bounds: each `a` is a function of
/// `s` with probability `pa / 4`, each `s'` a function of `(s, a)` with probability `pn / 4`,
/// otherwise uniform.
fn triples(max_k: u32, max_len: usize) -> impl Strategy<Value = Vec<(u32, u32, u32)>> {
    (
        1..max_len,
        (1..=max_k, 1..=max_k, 1..=max_k),
        0u32..=4,
        0u32..=4,
        1u32..50,
    )
        .prop_flat_map(|(n, (ks, ka, kn), pa, pn, mult)| {
            prop::collection::vec((0..ks, 0..ka, 0..kn, 0u32..4, 0u32..4), n).prop_map(move |raw| {
                raw.into_iter()
                    .map(|(s, a0, n0, ua, un)| {
                        let a = if ua < pa { (s * mult + 1) % ka } else { a0 };
                        let sn = if un < pn { (s + mult * a) % kn } else { n0 };
                        (s, a, sn)
                    })
                    .collect()
            })
        })
}

proptest! {
    // entropy / entropy_with vs the reference `−Σ p log2 p` and `+ (m − 1)/(2 n ln 2)` over a
    // BTreeMap of counts; the reference itself lies in [0, log2 m].
    #[test]
    fn entropy_plug_in_and_miller_madow_match_their_formulas(x in symbols(20, 300)) {
        let plug = reference::plug_in(&x);
        let mm = reference::miller_madow(&x);
        let m = reference::cells(&x) as f64;
        check(entropy(&x).unwrap(), plug, "entropy")?;
        check(entropy_with(&x, EntropyEstimator::PlugIn).unwrap(), plug, "entropy_with(PlugIn)")?;
        check(entropy_with(&x, EntropyEstimator::MillerMadow).unwrap(), mm, "entropy_with(MillerMadow)")?;
        within(plug, 0.0, m.log2(), REF_TOL, "reference H")?;
    }

    // joint_entropy(x, y) and joint_entropy(y, x) vs the reference entropy of the pairs;
    // the reference satisfies max(H(X), H(Y)) ≤ H(X,Y) ≤ H(X) + H(Y).
    #[test]
    fn joint_entropy_matches_reference_in_both_orders(t in triples(8, 200)) {
        let (x, y, _) = columns(&t);
        let c = reference::Columns::new(&t);
        let hxy = reference::plug_in(&c.sa);
        check(joint_entropy(&x, &y).unwrap(), hxy, "H(X,Y)")?;
        check(joint_entropy(&y, &x).unwrap(), hxy, "H(Y,X)")?;
        let (hx, hy) = (reference::plug_in(&x), reference::plug_in(&y));
        within(hxy, hx.max(hy), hx + hy, REF_TOL, "reference H(X,Y)")?;
    }

    // mutual_information(x, y) and (y, x) vs the reference KL sum (symmetry through the API);
    // 0 ≤ I(X;Y) ≤ min(H(X), H(Y)) on the reference, and the crate's value is ≥ −TOL without
    // any clamp; I(X;X) = H(X).
    #[test]
    fn mutual_information_matches_reference_and_is_symmetric(t in triples(8, 200)) {
        let (x, y, _) = columns(&t);
        let want = reference::mi(&x, &y);
        let ixy = mutual_information(&x, &y).unwrap();
        check(ixy, want, "I(X;Y)")?;
        check(mutual_information(&y, &x).unwrap(), want, "I(Y;X)")?;
        let (hx, hy) = (reference::plug_in(&x), reference::plug_in(&y));
        within(want, 0.0, hx.min(hy), REF_TOL, "reference I(X;Y)")?;
        within(ixy, 0.0, hx.min(hy), TOL, "crate I(X;Y)")?;
        check(mutual_information(&x, &x).unwrap(), hx, "I(X;X) = H(X)")?;
    }

    // conditional_mutual_information(x, y, z) and (y, x, z) vs the reference KL sum;
    // 0 ≤ I(X;Y|Z) ≤ min(H(X|Z), H(Y|Z)) with H(X|Z) = H(X,Z) − H(Z) from the reference.
    // Z is either the triples' third column (a function of X and Y in part of the cases, so
    // conditioning can raise the information) or independent noise.
    #[test]
    fn conditional_mutual_information_matches_reference((t, noise) in triples(6, 200)
        .prop_flat_map(|t| {
            let n = t.len();
            (Just(t), prop::option::of(prop::collection::vec(0u32..4, n)))
        }))
    {
        let (x, y, third) = columns(&t);
        let z = noise.unwrap_or(third);
        let want = reference::cmi(&x, &y, &z);
        let got = conditional_mutual_information(&x, &y, &z).unwrap();
        check(got, want, "I(X;Y|Z)")?;
        check(conditional_mutual_information(&y, &x, &z).unwrap(), want, "I(Y;X|Z)")?;
        let xz: Vec<(u32, u32)> = x.iter().copied().zip(z.iter().copied()).collect();
        let yz: Vec<(u32, u32)> = y.iter().copied().zip(z.iter().copied()).collect();
        let hz = reference::plug_in(&z);
        let bound = (reference::plug_in(&xz) - hz).min(reference::plug_in(&yz) - hz);
        within(want, 0.0, bound, REF_TOL, "reference I(X;Y|Z)")?;
        within(got, 0.0, bound, TOL, "crate I(X;Y|Z)")?;
    }

    // triple_entropies and triple_metrics (both estimators) vs the reference: the seven
    // entropies, n, ψ, Λψ, μψ, P; under plug-in also the EntanglementMetrics helpers
    // i_a_s_next, i_s_a, i_a_s_next_given_s against the KL sums.
    #[test]
    fn triple_entropies_and_metrics_match_reference(t in triples(9, 250)) {
        let (s, a, sn) = columns(&t);
        for est in [EntropyEstimator::PlugIn, EntropyEstimator::MillerMadow] {
            let want = reference::of(&t, est);
            let ctx = format!("{est:?}");
            check_entropies(&triple_entropies(&s, &a, &sn, est).unwrap(), &want, &ctx)?;
            let m = triple_metrics(&s, &a, &sn, est).unwrap();
            check_metrics(&m, &want, &ctx)?;
            if est == EntropyEstimator::PlugIn {
                check(m.i_a_s_next(), want.i_a_sn, "I(A;S')")?;
                check(m.i_s_a(), want.i_s_a, "I(S;A)")?;
                check(m.i_a_s_next_given_s(), want.i_a_sn_given_s, "I(A;S'|S)")?;
            }
        }
    }

    // Bounds of the plug-in metrics, on the reference values and on the crate's values, with
    // the bounds built from the reference entropies:
    //   0 ≤ ψ = I(S,A;S') ≤ min(H(S'), H(S,A));   0 ≤ I(A;S') ≤ min(H(A), H(S'));
    //   0 ≤ I(S;A) ≤ min(H(S), H(A)), hence −min(H(S),H(A)) ≤ Λψ ≤ min(H(A), H(S'));
    //   0 ≤ μψ = I(S;S') ≤ min(H(S), H(S'));
    //   0 ≤ P ≤ ½: P = ψ / (H(S) + H(A) + H(S')) (src/metrics/mod.rs), and ψ ≤ H(S') and
    //   ψ ≤ H(S,A) ≤ H(S) + H(A) give 2ψ ≤ H(S) + H(A) + H(S'). The bound is attained (see
    //   `bipredictability_half_is_attained`), so ½ is the true bound, not 1.
    #[test]
    fn plug_in_metrics_respect_their_bounds(t in triples(8, 250)) {
        let (r, m) = reference_and_crate(&t, EntropyEstimator::PlugIn);
        let [hs, ha, hsn, hsa, ..] = r.h;
        for (tol, who, psi, i_a_sn, i_s_a, asym, mem, p) in [
            (REF_TOL, "reference", r.psi, r.i_a_sn, r.i_s_a, r.asymmetry, r.memory, r.bipredictability),
            (TOL, "crate", m.psi, m.i_a_s_next(), m.i_s_a(), m.asymmetry, m.memory, m.bipredictability),
        ] {
            within(psi, 0.0, hsn.min(hsa), tol, &format!("{who} psi"))?;
            within(i_a_sn, 0.0, ha.min(hsn), tol, &format!("{who} I(A;S')"))?;
            within(i_s_a, 0.0, hs.min(ha), tol, &format!("{who} I(S;A)"))?;
            within(asym, -hs.min(ha), ha.min(hsn), tol, &format!("{who} asymmetry"))?;
            within(mem, 0.0, hs.min(hsn), tol, &format!("{who} memory"))?;
            within(p, 0.0, 0.5, tol, &format!("{who} bipredictability"))?;
        }
    }

    // Under Miller–Madow the plug-in bounds do not all survive (ψ can be negative and P can
    // exceed ½, see `miller_madow_bipredictability_leaves_zero_half`), but these do, since each
    // correction grows with the occupied cells and a joint has at least as many cells as
    // each of its marginals: ψ_MM ≤ min(H_MM(S'), H_MM(S,A)), μψ_MM ≤ min(H_MM(S), H_MM(S')),
    // P_MM ≤ 1. Checked on the reference and on the crate.
    #[test]
    fn miller_madow_metrics_respect_their_bounds(t in triples(8, 250)) {
        let (r, m) = reference_and_crate(&t, EntropyEstimator::MillerMadow);
        let [hs, _, hsn, hsa, ..] = r.h;
        for (tol, who, psi, mem, p) in [
            (REF_TOL, "reference", r.psi, r.memory, r.bipredictability),
            (TOL, "crate", m.psi, m.memory, m.bipredictability),
        ] {
            prop_assert!(psi <= hsn.min(hsa) + tol, "{} psi_MM {} > min(H(S'), H(S,A))", who, psi);
            prop_assert!(mem <= hs.min(hsn) + tol, "{} memory_MM {} > min(H(S), H(S'))", who, mem);
            prop_assert!(p <= 1.0 + tol, "{} P_MM {} > 1", who, p);
        }
    }

    // Data-processing inequalities, each on the reference and on the crate:
    //   I(S;S') ≤ I(S,A;S') = ψ and I(A;S') ≤ ψ (dropping a variable loses information);
    //   I(S,A;f(S')) ≤ I(S,A;S') and I(S;f(S')) ≤ I(S;S') for f a random merge of S' symbols;
    //   I(g(S);S') ≤ I(S;S') for g a random merge of S symbols.
    #[test]
    fn data_processing_inequalities_hold(
        t in triples(8, 250),
        f in prop::collection::vec(0u32..8, 8),
        g in prop::collection::vec(0u32..8, 8),
    ) {
        let (s, a, sn) = columns(&t);
        let (r, m) = reference_and_crate(&t, EntropyEstimator::PlugIn);
        let ia = mutual_information(&a, &sn).unwrap();
        for (tol, who, psi, mem, i_a_sn) in [
            (REF_TOL, "reference", r.psi, r.memory, r.i_a_sn),
            (TOL, "crate", m.psi, m.memory, ia),
        ] {
            prop_assert!(mem <= psi + tol, "{} I(S;S') {} > psi {}", who, mem, psi);
            prop_assert!(i_a_sn <= psi + tol, "{} I(A;S') {} > psi {}", who, i_a_sn, psi);
        }
        let fsn: Vec<u32> = sn.iter().map(|&x| f[x as usize]).collect();
        let gs: Vec<u32> = s.iter().map(|&x| g[x as usize]).collect();
        let tf: Vec<(u32, u32, u32)> = t.iter().map(|&(x, y, z)| (x, y, f[z as usize])).collect();
        let rf = reference::of(&tf, EntropyEstimator::PlugIn);
        let mf = triple_metrics(&s, &a, &fsn, EntropyEstimator::PlugIn).unwrap();
        let r_gs = reference::mi(&gs, &sn);
        let m_gs = mutual_information(&gs, &sn).unwrap();
        check(mf.psi, rf.psi, "I(S,A;f(S'))")?;
        check(m_gs, r_gs, "I(g(S);S')")?;
        for (tol, who, psi, psi_f, mem, mem_f, mem_g) in [
            (REF_TOL, "reference", r.psi, rf.psi, r.memory, rf.memory, r_gs),
            (TOL, "crate", m.psi, mf.psi, m.memory, mf.memory, m_gs),
        ] {
            prop_assert!(psi_f <= psi + tol, "{} I(S,A;f(S')) {} > I(S,A;S') {}", who, psi_f, psi);
            prop_assert!(mem_f <= mem + tol, "{} I(S;f(S')) {} > I(S;S') {}", who, mem_f, mem);
            prop_assert!(mem_g <= mem + tol, "{} I(g(S);S') {} > I(S;S') {}", who, mem_g, mem);
        }
    }

    // Chain rule: the crate's ψ (triple_metrics) equals I(S;S') + I(A;S'|S) and
    // I(A;S') + I(S;S'|A) with the right-hand terms from the reference KL sums.
    #[test]
    fn chain_rule_for_psi(t in triples(6, 250)) {
        let (r, m) = reference_and_crate(&t, EntropyEstimator::PlugIn);
        check(m.psi, r.memory + r.i_a_sn_given_s, "psi = I(S;S') + I(A;S'|S)")?;
        check(m.psi, r.i_a_sn + r.i_s_sn_given_a, "psi = I(A;S') + I(S;S'|A)")?;
    }

    // Relabelling each variable by an injective map into the whole u32 range (high bits
    // included) changes nothing: the crate's metrics of the relabelled triples against the
    // reference of the original ones.
    #[test]
    fn metrics_are_invariant_under_relabelling(
        t in triples(6, 200),
        perm in Just((0u32..6).collect::<Vec<u32>>()).prop_shuffle(),
        offset in 0u32..(u32::MAX / 8),
        est in prop_oneof![Just(EntropyEstimator::PlugIn), Just(EntropyEstimator::MillerMadow)],
    ) {
        let relabel = |v: &[u32]| {
            v.iter().map(|&x| perm[x as usize] * (u32::MAX / 8) + offset).collect::<Vec<_>>()
        };
        let (s, a, sn) = columns(&t);
        let m = triple_metrics(&relabel(&s), &relabel(&a), &relabel(&sn), est).unwrap();
        check_metrics(&m, &reference::of(&t, est), "relabelled")?;
    }

    // The sliding window against the reference on the same window contents, kept here in a
    // VecDeque: after every push (valid, out of range, or a clear) the seven entropies, ψ, Λψ,
    // μψ, P for both estimators, the samples, len, the rejection count and the saturation
    // counts (occupied and singleton cells counted from the reference's BTreeMaps), for small
    // and large alphabets.
    #[test]
    fn streaming_window_matches_reference_after_any_pushes(
        window in 1usize..40,
        alphabets in (1u32..6, 1u32..6, 1u32..6),
        // symbols up to 6 so that some pushes fall outside the alphabet and are rejected;
        // None clears the window
        ops in prop::collection::vec(
            prop_oneof![30 => (0u32..7, 0u32..7, 0u32..7).prop_map(Some), 1 => Just(None)],
            1..200,
        ),
        // alphabets and symbols scaled by 4099: up to 2^44 joint cells, so the estimator
        // packs its keys in 64-bit words instead of 32-bit ones
        scale in prop_oneof![Just(1u32), Just(4099u32)],
    ) {
        let (ns, na, nn) = (alphabets.0 * scale, alphabets.1 * scale, alphabets.2 * scale);
        let mut est = WindowedEntropies::new(ns, na, nn, window).unwrap();
        let mut contents: VecDeque<(u32, u32, u32)> = VecDeque::new();
        let mut rejected = 0;
        for op in &ops {
            match *op {
                None => {
                    est.clear();
                    contents.clear();
                }
                Some((s, a, sn)) => {
                    let (s, a, sn) = (s * scale, a * scale, sn * scale);
                    let valid = s < ns && a < na && sn < nn;
                    prop_assert_eq!(est.push(s, a, sn).is_ok(), valid);
                    if valid {
                        if contents.len() == window {
                            contents.pop_front();
                        }
                        contents.push_back((s, a, sn));
                    } else {
                        rejected += 1;
                    }
                }
            }
            prop_assert_eq!(est.len(), contents.len());
            prop_assert_eq!(est.is_full(), contents.len() == window);
            prop_assert!(est.samples().eq(contents.iter().copied()));
            prop_assert_eq!(est.rejected(), rejected);
            let t: Vec<(u32, u32, u32)> = contents.iter().copied().collect();
            check_window(&est, &t)?;
        }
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

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    // The cumulative estimator against the reference over everything pushed since the last
    // clear: the seven entropies, ψ, Λψ, μψ, P (both estimators) and the saturation counts,
    // after each of the first 20 pushes, every 50th push and the last one (64 cases: each
    // checks up to 300 samples about 25 times).
    #[test]
    fn cumulative_matches_reference(
        t in triples(9, 300),
        clear_at in prop::option::of(0usize..300),
    ) {
        let mut est = WindowedEntropies::cumulative(9, 9, 9).unwrap();
        let mut since_clear = 0;
        for (i, &(s, a, sn)) in t.iter().enumerate() {
            if clear_at == Some(i) {
                est.clear();
                since_clear = i;
            }
            est.push(s, a, sn).unwrap();
            if i < 20 || i % 50 == 0 || i + 1 == t.len() {
                check_window(&est, &t[since_clear..=i])?;
            }
        }
        prop_assert_eq!(est.pushed(), t.len() as u64);
    }
}

/// A streaming estimator against the reference on its contents `t`: both estimators' metrics
/// and the saturation counts; all zeros when `t` is empty.
fn check_window(est: &WindowedEntropies, t: &[(u32, u32, u32)]) -> Result<(), TestCaseError> {
    if t.is_empty() {
        prop_assert_eq!(
            est.metrics(EntropyEstimator::PlugIn),
            EntanglementMetrics::default()
        );
        prop_assert_eq!(
            est.metrics(EntropyEstimator::MillerMadow),
            EntanglementMetrics::default()
        );
        return Ok(());
    }
    for e in [EntropyEstimator::PlugIn, EntropyEstimator::MillerMadow] {
        let want = reference::of(t, e);
        check_entropies(&est.entropies(e), &want, &format!("stream {e:?}"))?;
        check_metrics(&est.metrics(e), &want, &format!("stream {e:?}"))?;
    }
    let sat = est.saturation();
    let [sa, asn, ssn, sasn, single] = reference::occupancy(t);
    prop_assert_eq!(sat.n, t.len() as u64);
    prop_assert_eq!(
        (
            sat.occupied_sa,
            sat.occupied_a_s_next,
            sat.occupied_s_s_next,
            sat.occupied_sa_s_next,
            sat.singletons_sa_s_next
        ),
        (sa, asn, ssn, sasn, single)
    );
    Ok(())
}

fn metrics_of(t: &[(u32, u32, u32)], est: EntropyEstimator) -> EntanglementMetrics {
    let (s, a, sn) = columns(t);
    triple_metrics(&s, &a, &sn, est).unwrap()
}

/// P = ½ is reached, so the bound of `plug_in_metrics_respect_their_bounds` is the least one:
/// S' = S with a constant A (ψ = H(S), denominator 2 H(S)), and S' = (S, A) for independent
/// uniform S and A (ψ = H(S) + H(A) = H(S'), denominator 2 ψ).
#[test]
fn bipredictability_half_is_attained() {
    let copy: Vec<(u32, u32, u32)> = (0..64).map(|i| (i % 4, 0, i % 4)).collect();
    let pair: Vec<(u32, u32, u32)> = (0..64)
        .map(|i| (i % 4, (i / 4) % 4, 4 * (i % 4) + (i / 4) % 4))
        .collect();
    for (name, t) in [("S' = S", copy), ("S' = (S, A)", pair)] {
        let m = metrics_of(&t, EntropyEstimator::PlugIn);
        let r = reference::of(&t, EntropyEstimator::PlugIn);
        assert!(
            (r.bipredictability - 0.5).abs() < 1e-12,
            "{name}: reference {}",
            r.bipredictability
        );
        assert!(
            (m.bipredictability - 0.5).abs() < TOL,
            "{name}: crate {}",
            m.bipredictability
        );
    }
}

/// Under Miller–Madow, P leaves [0, ½] on both sides, so the ½ bound (and ψ ≥ 0) is a plug-in
/// property only. S, A independent uniform bits, each (S, A) once, S' = (S, A): n = 4,
/// c = log2(e)/8; H_MM(S) = H_MM(A) = 1 + c, H_MM(S') = ψ_MM = 2 + 3c, so
/// P = (2 + 3c) / (4 + 5c) ≈ 0.518. S a bit, A constant, S' a bit independent of S, each
/// (S, S') once: ψ_MM = (1 + c) + (1 + c) − (2 + 3c) = −c < 0.
#[test]
fn miller_madow_bipredictability_leaves_zero_half() {
    let c = std::f64::consts::LOG2_E / 8.0;
    let pair = [(0, 0, 0), (0, 1, 1), (1, 0, 2), (1, 1, 3)];
    let m = metrics_of(&pair, EntropyEstimator::MillerMadow);
    let want = (2.0 + 3.0 * c) / (4.0 + 5.0 * c);
    assert!((m.bipredictability - want).abs() < TOL, "{m:?}");
    assert!(m.bipredictability > 0.5);
    let indep = [(0, 0, 0), (0, 0, 1), (1, 0, 0), (1, 0, 1)];
    let m = metrics_of(&indep, EntropyEstimator::MillerMadow);
    assert!((m.psi + c).abs() < TOL, "{m:?}");
    assert!(m.bipredictability < 0.0);
}

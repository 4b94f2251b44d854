//! The matrix exponential by scaling and squaring with Padé approximants (Higham, *The
//! scaling and squaring method for the matrix exponential revisited*, SIAM J. Matrix Anal.
//! Appl. 26(4), 2005), used for the exact zero-order-hold discretisation.

use faer::prelude::*;
use faer::Mat;

use super::dense::{check_vec, from_mat, to_mat};
use super::ModelError;

/// `θ_m` of Higham (2005), table 2.3: the largest 1-norm for which the degree-`m` Padé
/// approximant is accurate to double precision.
const THETA: [(usize, f64); 5] = [
    (3, 1.495_585_217_958_292e-2),
    (5, 2.539_398_330_063_23e-1),
    (7, 9.504_178_996_162_932e-1),
    (9, 2.097_847_961_257_068e0),
    (13, 5.371_920_351_148_152e0),
];

const B3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const B5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const B7: [f64; 8] = [
    17_297_280.0,
    8_648_640.0,
    1_995_840.0,
    277_200.0,
    25_200.0,
    1_512.0,
    56.0,
    1.0,
];
const B9: [f64; 10] = [
    17_643_225_600.0,
    8_821_612_800.0,
    2_075_673_600.0,
    302_702_400.0,
    30_270_240.0,
    2_162_160.0,
    110_880.0,
    3_960.0,
    90.0,
    1.0,
];
const B13: [f64; 14] = [
    64_764_752_532_480_000.0,
    32_382_376_266_240_000.0,
    7_771_770_303_897_600.0,
    1_187_353_796_428_800.0,
    129_060_195_264_000.0,
    10_559_470_521_600.0,
    670_442_572_800.0,
    33_522_128_640.0,
    1_323_241_920.0,
    40_840_800.0,
    960_960.0,
    16_380.0,
    182.0,
    1.0,
];

/// Largest number of squarings attempted (a 1-norm above `θ13 · 2^60` is treated as an
/// overflow).
const MAX_SQUARINGS: i32 = 60;

/// `e^M` of a square row-major `n × n` matrix, accurate to about double precision.
///
/// Scaling and squaring with a Padé approximant of degree 3, 5, 7, 9 or 13 chosen from the
/// 1-norm of `M` (Higham 2005).
///
/// # Errors
/// [`ModelError::DimensionMismatch`] / [`ModelError::NonFinite`] on a bad input,
/// [`ModelError::DiscretizationFailed`] when the result overflows.
///
/// # Example
/// ```
/// // e^[[0, t], [0, 0]] = [[1, t], [0, 1]]
/// let e = infotwin::model::expm(&[0.0, 0.3, 0.0, 0.0], 2)?;
/// assert!((e[0] - 1.0).abs() < 1e-15 && (e[1] - 0.3).abs() < 1e-15);
/// # Ok::<(), infotwin::model::ModelError>(())
/// ```
pub fn expm(m: &[f64], n: usize) -> Result<Vec<f64>, ModelError> {
    if n == 0 {
        return Err(ModelError::EmptyDimension { what: "expm" });
    }
    check_vec("expm", m, super::dense::area("expm", n, n)?)?;
    let e = expm_mat(&to_mat(m, n, n))?;
    Ok(from_mat(&e))
}

fn norm1(m: &Mat<f64>) -> f64 {
    (0..m.ncols())
        .map(|j| (0..m.nrows()).map(|i| m[(i, j)].abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// `Σ c_i M_i` (all `n × n`), plus `c_id · I`.
fn lin_comb(n: usize, c_id: f64, terms: &[(f64, &Mat<f64>)]) -> Mat<f64> {
    Mat::from_fn(n, n, |i, j| {
        let mut v = if i == j { c_id } else { 0.0 };
        for (c, m) in terms {
            v += c * m[(i, j)];
        }
        v
    })
}

/// `e^M` of a square `faer` matrix.
pub(crate) fn expm_mat(a: &Mat<f64>) -> Result<Mat<f64>, ModelError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(ModelError::DimensionMismatch {
            what: "expm",
            expected: n,
            got: a.ncols(),
        });
    }
    let norm = norm1(a);
    if !norm.is_finite() {
        return Err(ModelError::DiscretizationFailed);
    }

    // Low degrees: no scaling needed.
    for &(m, theta) in &THETA[..4] {
        if norm <= theta {
            return pade(a, m, 0);
        }
    }
    // Degree 13 with scaling by 2^-s.
    let theta13 = THETA[4].1;
    let s = if norm <= theta13 {
        0
    } else {
        let s = (norm / theta13).log2().ceil();
        if s > f64::from(MAX_SQUARINGS) {
            return Err(ModelError::DiscretizationFailed);
        }
        s as i32
    };
    pade(a, 13, s)
}

/// Degree-`m` Padé approximant of `e^(A / 2^s)`, squared `s` times.
fn pade(a: &Mat<f64>, m: usize, s: i32) -> Result<Mat<f64>, ModelError> {
    let n = a.nrows();
    let scale = 0.5_f64.powi(s);
    let a = lin_comb(n, 0.0, &[(scale, a)]);
    let a2 = &a * &a;
    let (u, v) = if m == 13 {
        let b = &B13;
        let a4 = &a2 * &a2;
        let a6 = &a4 * &a2;
        // c₀I + c₂A² + c₄A⁴ + c₆A⁶ + A⁶(c₈A² + c₁₀A⁴ + c₁₂A⁶), from the coefficients
        // c₀, c₂, …, c₁₂ (the odd ones for U, which is then multiplied by A)
        let half = |c: [f64; 7]| {
            let inner = lin_comb(n, 0.0, &[(c[6], &a6), (c[5], &a4), (c[4], &a2)]);
            let tail = &a6 * &inner;
            lin_comb(
                n,
                c[0],
                &[(1.0, &tail), (c[3], &a6), (c[2], &a4), (c[1], &a2)],
            )
        };
        let u = &a * &half([b[1], b[3], b[5], b[7], b[9], b[11], b[13]]);
        let v = half([b[0], b[2], b[4], b[6], b[8], b[10], b[12]]);
        (u, v)
    } else {
        let b: &[f64] = match m {
            3 => &B3,
            5 => &B5,
            7 => &B7,
            _ => &B9,
        };
        // powers A^2, A^4, … up to A^(m-1)
        let mut powers: Vec<Mat<f64>> = Vec::with_capacity(m / 2);
        powers.push(a2);
        while powers.len() < m / 2 {
            let next = powers[powers.len() - 1].as_ref() * powers[0].as_ref();
            powers.push(next);
        }
        // b[first] A² + b[first + 2] A⁴ + …
        let terms = |first: usize| -> Vec<(f64, &Mat<f64>)> {
            powers
                .iter()
                .enumerate()
                .map(|(k, p)| (b[2 * k + first], p))
                .collect()
        };
        let u_sum = lin_comb(n, b[1], &terms(3));
        let u = &a * &u_sum;
        let v = lin_comb(n, b[0], &terms(2));
        (u, v)
    };
    // (V − U) R = (V + U)
    let p = lin_comb(n, 0.0, &[(1.0, &v), (1.0, &u)]);
    let q = lin_comb(n, 0.0, &[(1.0, &v), (-1.0, &u)]);
    let mut r = q.partial_piv_lu().solve(&p);
    for _ in 0..s {
        r = &r * &r;
    }
    if r.col_iter().any(|c| c.iter().any(|x| !x.is_finite())) {
        return Err(ModelError::DiscretizationFailed);
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(a: &[f64], n: usize, expected: &[f64], tol: f64) {
        let e = expm(a, n).unwrap();
        for (x, y) in e.iter().zip(expected) {
            assert!(
                (x - y).abs() <= tol * y.abs().max(1.0),
                "{e:?} vs {expected:?}"
            );
        }
    }

    #[test]
    fn scalar_exponentials_at_every_degree() {
        for &x in &[1e-3, 0.1, 0.5, 1.5, 4.0, 10.0, 40.0, -7.0] {
            check(&[x], 1, &[f64::exp(x)], 1e-13);
        }
    }

    #[test]
    fn rotation() {
        let t = 2.5_f64;
        check(
            &[0.0, t, -t, 0.0],
            2,
            &[t.cos(), t.sin(), -t.sin(), t.cos()],
            1e-13,
        );
    }

    #[test]
    fn zero_is_identity() {
        check(
            &[0.0; 9],
            3,
            &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            0.0,
        );
    }

    #[test]
    fn overflow_is_an_error() {
        assert_eq!(expm(&[1e6], 1), Err(ModelError::DiscretizationFailed));
        assert!(expm(&[f64::NAN], 1).is_err());
    }
}

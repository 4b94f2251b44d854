//! Small dense helpers on row-major `f64` slices: validation, conversion to and from
//! `faer`, and allocation-free kernels for the per-cycle paths.

use faer::{Mat, Side};

use super::ModelError;

/// Relative tolerance of the symmetry check.
const SYMMETRY_TOL: f64 = 1e-9;
/// Relative tolerance of the positive-semidefiniteness check.
const PSD_TOL: f64 = 1e-10;

pub(crate) fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), ModelError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(ModelError::DimensionMismatch {
            what,
            expected,
            got: v.len(),
        })
    }
}

/// `rows · cols`, or [`ModelError::DimensionTooLarge`] when the product overflows `usize`.
pub(crate) fn area(what: &'static str, rows: usize, cols: usize) -> Result<usize, ModelError> {
    rows.checked_mul(cols)
        .ok_or(ModelError::DimensionTooLarge { what, rows, cols })
}

/// Both dimensions positive.
pub(crate) fn check_dims_nonzero(nx: usize, nu: usize) -> Result<(), ModelError> {
    if nx == 0 {
        return Err(ModelError::EmptyDimension { what: "nx" });
    }
    if nu == 0 {
        return Err(ModelError::EmptyDimension { what: "nu" });
    }
    Ok(())
}

pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), ModelError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ModelError::NonFinite { what, index }),
    }
}

/// Length and finiteness.
pub(crate) fn check_vec(what: &'static str, v: &[f64], expected: usize) -> Result<(), ModelError> {
    check_len(what, v, expected)?;
    check_finite(what, v)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

pub(crate) fn check_symmetric(what: &'static str, m: &[f64], n: usize) -> Result<(), ModelError> {
    let tol = SYMMETRY_TOL * max_abs(m).max(1.0);
    for i in 0..n {
        for j in (i + 1)..n {
            if (m[i * n + j] - m[j * n + i]).abs() > tol {
                return Err(ModelError::NotSymmetric { what });
            }
        }
    }
    Ok(())
}

/// Symmetric, finite and square `n × n`, as a `faer` matrix.
fn checked_sym_mat(what: &'static str, m: &[f64], n: usize) -> Result<Mat<f64>, ModelError> {
    check_vec(what, m, n * n)?;
    check_symmetric(what, m, n)?;
    Ok(sym_mat(m, n))
}

/// Symmetric, finite, square `n × n`, positive semidefinite.
pub(crate) fn check_psd(what: &'static str, m: &[f64], n: usize) -> Result<(), ModelError> {
    let mat = checked_sym_mat(what, m, n)?;
    let eig = mat
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| ModelError::NotPositiveSemidefinite { what })?;
    let scale = eig.iter().fold(1.0_f64, |s, e| s.max(e.abs()));
    if eig.iter().any(|&e| !e.is_finite() || e < -PSD_TOL * scale) {
        return Err(ModelError::NotPositiveSemidefinite { what });
    }
    Ok(())
}

/// Symmetric, finite, square `n × n`, positive definite.
pub(crate) fn check_pd(what: &'static str, m: &[f64], n: usize) -> Result<(), ModelError> {
    let mat = checked_sym_mat(what, m, n)?;
    mat.llt(Side::Lower)
        .map(|_| ())
        .map_err(|_| ModelError::NotPositiveDefinite { what })
}

/// Row-major slice to a `faer` matrix.
pub(crate) fn to_mat(v: &[f64], rows: usize, cols: usize) -> Mat<f64> {
    Mat::from_fn(rows, cols, |i, j| v[i * cols + j])
}

/// Row-major slice of a (nearly) symmetric matrix to its exactly symmetric part.
pub(crate) fn sym_mat(v: &[f64], n: usize) -> Mat<f64> {
    Mat::from_fn(n, n, |i, j| 0.5 * (v[i * n + j] + v[j * n + i]))
}

/// `faer` matrix to a row-major vector.
pub(crate) fn from_mat(m: &Mat<f64>) -> Vec<f64> {
    let (r, c) = (m.nrows(), m.ncols());
    let mut out = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// Replaces `m` by `(m + mᵀ)/2`.
pub(crate) fn symmetrize_mat(m: &mut Mat<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// Replaces the row-major `n × n` `m` by `(m + mᵀ)/2`.
pub(crate) fn symmetrize(m: &mut [f64], n: usize) {
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[i * n + j] + m[j * n + i]);
            m[i * n + j] = v;
            m[j * n + i] = v;
        }
    }
}

/// `out = M x` for a row-major `rows × cols` `M`.
pub(crate) fn mat_vec(out: &mut [f64], m: &[f64], x: &[f64], rows: usize, cols: usize) {
    for i in 0..rows {
        let row = &m[i * cols..(i + 1) * cols];
        out[i] = row.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

/// `out += M x` for a row-major `rows × cols` `M`.
pub(crate) fn mat_vec_add(out: &mut [f64], m: &[f64], x: &[f64], rows: usize, cols: usize) {
    for i in 0..rows {
        let row = &m[i * cols..(i + 1) * cols];
        out[i] += row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
    }
}

/// `(x − r)ᵀ M (x − r)` for a row-major `n × n` `M`.
#[cfg(feature = "mpc")]
pub(crate) fn quad_form_diff(m: &[f64], x: &[f64], r: &[f64], n: usize) -> f64 {
    let mut acc = 0.0;
    for i in 0..n {
        let di = x[i] - r[i];
        if di == 0.0 {
            continue;
        }
        let mut row = 0.0;
        for j in 0..n {
            row += m[i * n + j] * (x[j] - r[j]);
        }
        acc += di * row;
    }
    acc
}

/// `C = A B` for row-major `A: m × k`, `B: k × n`, `C: m × n`.
pub(crate) fn matmul(c: &mut [f64], a: &[f64], b: &[f64], m: usize, k: usize, n: usize) {
    for i in 0..m {
        let crow = &mut c[i * n..(i + 1) * n];
        crow.iter_mut().for_each(|x| *x = 0.0);
        for p in 0..k {
            let aip = a[i * k + p];
            if aip == 0.0 {
                continue;
            }
            let brow = &b[p * n..(p + 1) * n];
            for (cx, bx) in crow.iter_mut().zip(brow) {
                *cx += aip * bx;
            }
        }
    }
}

/// `C = A Bᵀ` for row-major `A: m × k`, `B: n × k`, `C: m × n`.
pub(crate) fn matmul_bt(c: &mut [f64], a: &[f64], b: &[f64], m: usize, k: usize, n: usize) {
    for i in 0..m {
        let arow = &a[i * k..(i + 1) * k];
        for j in 0..n {
            let brow = &b[j * k..(j + 1) * k];
            c[i * n + j] = arow.iter().zip(brow).map(|(x, y)| x * y).sum();
        }
    }
}

/// In-place Cholesky `M = L Lᵀ` of a row-major symmetric `n × n` matrix; the lower triangle
/// of `m` receives `L` (the strict upper triangle is left as is). Returns false when `M` is
/// not (numerically) positive definite.
pub(crate) fn cholesky_in_place(m: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || d.is_infinite() {
            return false;
        }
        let l = d.sqrt();
        m[j * n + j] = l;
        for i in (j + 1)..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / l;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place with the factor from [`cholesky_in_place`].
pub(crate) fn cholesky_solve_in_place(l: &[f64], n: usize, x: &mut [f64]) {
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in (i + 1)..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves() {
        let mut m = vec![4.0, 2.0, 2.0, 3.0];
        assert!(cholesky_in_place(&mut m, 2));
        let mut x = vec![2.0, 1.0];
        cholesky_solve_in_place(&m, 2, &mut x);
        // [4 2; 2 3] x = [2; 1] → x = [0.5, 0]
        assert!((x[0] - 0.5).abs() < 1e-14 && x[1].abs() < 1e-14);
        let mut bad = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut bad, 2));
    }

    #[test]
    fn psd_checks() {
        assert!(check_psd("Q", &[1.0, 0.0, 0.0, 0.0], 2).is_ok());
        assert!(check_psd("Q", &[1.0, 2.0, 2.0, 1.0], 2).is_err());
        assert!(check_pd("R", &[1.0, 0.0, 0.0, 0.0], 2).is_err());
        assert!(check_symmetric("Q", &[1.0, 0.5, 0.4, 1.0], 2).is_err());
    }
}

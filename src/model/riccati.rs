use faer::prelude::*;
use faer::{Mat, Side};

use super::dense::{
    check_dims_nonzero, check_pd, check_psd, check_vec, from_mat, sym_mat, symmetrize_mat, to_mat,
};
use super::ModelError;

/// Settings of the discrete algebraic Riccati solver [`dare`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RiccatiSettings {
    /// Convergence tolerance on the relative change of the iterate (Frobenius norm),
    /// dimensionless. Default `1e-12`.
    pub tolerance: f64,
    /// Iteration cap. The doubling iteration converges quadratically, so a few dozen
    /// iterations suffice for any well-posed problem. Default `100`.
    pub max_iterations: usize,
    /// Largest accepted relative residual of the Riccati equation at the returned solution,
    /// dimensionless. Default `1e-8`.
    pub residual_tolerance: f64,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            max_iterations: 100,
            residual_tolerance: 1e-8,
        }
    }
}

/// The stabilising solution of a discrete algebraic Riccati equation and its LQR gain.
#[derive(Clone, Debug, PartialEq)]
pub struct RiccatiSolution {
    /// `P`, row-major `nx × nx`, symmetric positive semidefinite.
    pub p: Vec<f64>,
    /// The LQR gain `K = (R + BᵀPB)⁻¹ BᵀPA`, row-major `nu × nx`; the optimal
    /// infinite-horizon control is `u = −K x`.
    pub k: Vec<f64>,
    /// Doubling iterations performed.
    pub iterations: usize,
    /// Relative residual `‖AᵀPA − AᵀPB K + Q − P‖_F / max(1, ‖P‖_F)`.
    pub residual: f64,
    /// Spectral radius of the closed loop `A − B K` (below 1 for a stabilising solution).
    pub closed_loop_spectral_radius: f64,
}

/// Solves the discrete algebraic Riccati equation
/// `P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q` for its stabilising solution.
///
/// Uses the structure-preserving doubling iteration (Chu, Fan & Lin, 2005): with
/// `A₀ = A`, `G₀ = B R⁻¹ Bᵀ`, `H₀ = Q`,
/// `A₊ = A (I + G H)⁻¹ A`, `G₊ = G + A (I + G H)⁻¹ G Aᵀ`, `H₊ = H + Aᵀ H (I + G H)⁻¹ A`;
/// `H` converges quadratically to `P`. Each iterate is checked for finiteness, the loop
/// stops when the relative change of `H` falls below
/// [`RiccatiSettings::tolerance`], and the result is accepted only if its residual is below
/// [`RiccatiSettings::residual_tolerance`] and the closed loop is stable. Requires `(A, B)`
/// stabilisable and `(Q^½, A)` detectable.
///
/// Matrices are row-major: `a` is `nx × nx`, `b` is `nx × nu`, `q` (`nx × nx`, symmetric
/// positive semidefinite), `r` (`nu × nu`, symmetric positive definite).
///
/// # Errors
/// Shape and value errors ([`ModelError::DimensionMismatch`], [`ModelError::NonFinite`],
/// [`ModelError::NotSymmetric`], [`ModelError::NotPositiveSemidefinite`],
/// [`ModelError::NotPositiveDefinite`], [`ModelError::InvalidSetting`]) and
/// [`ModelError::RiccatiNotConverged`].
///
/// # Example
/// ```
/// use infotwin::model::{dare, RiccatiSettings};
/// // scalar x⁺ = x + u, Q = R = 1: P = (1 + √5)/2
/// let s = dare(&[1.0], &[1.0], &[1.0], &[1.0], 1, 1, &RiccatiSettings::default())?;
/// assert!((s.p[0] - (1.0 + 5f64.sqrt()) / 2.0).abs() < 1e-12);
/// # Ok::<(), infotwin::model::ModelError>(())
/// ```
pub fn dare(
    a: &[f64],
    b: &[f64],
    q: &[f64],
    r: &[f64],
    nx: usize,
    nu: usize,
    options: &RiccatiSettings,
) -> Result<RiccatiSolution, ModelError> {
    check_dims_nonzero(nx, nu)?;
    check_vec("A", a, super::dense::area("A", nx, nx)?)?;
    check_vec("B", b, super::dense::area("B", nx, nu)?)?;
    check_psd("Q", q, nx)?;
    check_pd("R", r, nu)?;
    if !(options.tolerance.is_finite() && options.tolerance > 0.0) {
        return Err(ModelError::InvalidSetting {
            what: "riccati tolerance",
            value: options.tolerance,
            reason: "must be positive and finite",
        });
    }
    if !(options.residual_tolerance.is_finite() && options.residual_tolerance > 0.0) {
        return Err(ModelError::InvalidSetting {
            what: "riccati residual tolerance",
            value: options.residual_tolerance,
            reason: "must be positive and finite",
        });
    }
    let a = to_mat(a, nx, nx);
    let b = to_mat(b, nx, nu);
    let q = sym_mat(q, nx);
    let r = sym_mat(r, nu);
    let not_converged = |iterations: usize, residual: f64| ModelError::RiccatiNotConverged {
        iterations,
        residual: if residual.is_finite() {
            residual
        } else {
            f64::NAN
        },
    };

    let r_llt = r
        .llt(Side::Lower)
        .map_err(|_| ModelError::NotPositiveDefinite { what: "R" })?;
    // G = B R⁻¹ Bᵀ
    let r_inv_bt = r_llt.solve(b.transpose());
    let mut g = &b * &r_inv_bt;
    symmetrize_mat(&mut g);
    let mut h = q.clone();
    let mut ak = a.clone();
    let identity = Mat::<f64>::identity(nx, nx);

    let mut iterations = 0;
    let mut change = f64::INFINITY;
    while iterations < options.max_iterations {
        iterations += 1;
        let w = &identity + &g * &h;
        let lu = w.partial_piv_lu();
        let w_inv_a = lu.solve(&ak);
        let w_inv_g = lu.solve(&g);
        let a_next = &ak * &w_inv_a;
        let mut g_next = &g + &ak * &w_inv_g * ak.transpose();
        let mut h_next = &h + ak.transpose() * &h * &w_inv_a;
        symmetrize_mat(&mut g_next);
        symmetrize_mat(&mut h_next);
        let h_norm = h_next.norm_l2();
        if !h_norm.is_finite() || !a_next.norm_l2().is_finite() || !g_next.norm_l2().is_finite() {
            return Err(not_converged(iterations, f64::NAN));
        }
        change = (&h_next - &h).norm_l2() / h_norm.max(1.0);
        h = h_next;
        g = g_next;
        ak = a_next;
        if change <= options.tolerance {
            break;
        }
    }
    if change > options.tolerance {
        return Err(not_converged(iterations, change));
    }

    // K = (R + BᵀPB)⁻¹ BᵀPA
    let p = h;
    let bt_p = b.transpose() * &p;
    let s = &r + &bt_p * &b;
    let s_llt = s
        .llt(Side::Lower)
        .map_err(|_| not_converged(iterations, f64::NAN))?;
    let k = s_llt.solve(&bt_p * &a);
    // residual AᵀPA − AᵀPB K + Q − P
    let ap = a.transpose() * &p;
    let res = &ap * &a - &ap * &b * &k + &q - &p;
    let residual = res.norm_l2() / p.norm_l2().max(1.0);
    if !residual.is_finite() || residual > options.residual_tolerance {
        return Err(not_converged(iterations, residual));
    }
    let closed = &a - &b * &k;
    let rho = closed
        .eigenvalues()
        .map_err(|_| not_converged(iterations, residual))?
        .iter()
        .map(|z| z.re.hypot(z.im))
        .fold(0.0, f64::max);
    if rho.is_nan() || rho >= 1.0 {
        return Err(not_converged(iterations, residual));
    }
    Ok(RiccatiSolution {
        p: from_mat(&p),
        k: from_mat(&k),
        iterations,
        residual,
        closed_loop_spectral_radius: rho,
    })
}

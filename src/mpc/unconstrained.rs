//! The MPC's quadratic program without its inequality constraints, solved exactly.
//!
//! With the dynamics as the only constraints, the MPC problem is a finite-horizon linear
//! quadratic tracking problem. Its minimiser follows from a backward Riccati recursion: with
//! the cost-to-go `V_k(x) = xᵀ S_k x + 2 s_kᵀ x + const`, `S_Np = P`, `s_Np = −P x_ref`,
//!
//! ```text
//! H_k  = R + Bᵀ S_{k+1} B                       (positive definite: R ≻ 0, S ⪰ 0)
//! K_k  = H_k⁻¹ Bᵀ S_{k+1} A,   A_k = A − B K_k
//! S_k  = Q + K_kᵀ R K_k + A_kᵀ S_{k+1} A_k       (k ≥ 1; x₀ carries no cost)
//! f_k  = H_k⁻¹ (R u_ref − Bᵀ (S_{k+1} d + s_{k+1}))
//! s_k  = −Q x_ref − K_kᵀ R (f_k − u_ref) + A_kᵀ (S_{k+1} (B f_k + d) + s_{k+1})
//! ```
//!
//! and the optimal plan `u_k = −K_k x_k + f_k`, `x_{k+1} = A x_k + B u_k + d` from `x₀`.
//! `H_k`'s Cholesky factors, `K_k`, `A_k` and `S_k` depend on the model and the weights only
//! and are computed once per QP; each cycle costs `O(Np·(nx² + nx·nu + nu²))` flops.
//!
//! The problem is convex, so if this minimiser of the relaxed problem satisfies every
//! inequality of the full one it is also the full problem's minimiser: the QP is then
//! solved exactly without an interior-point iteration (see
//! [`LinearMpcBuilder::unconstrained_shortcut`](super::LinearMpcBuilder::unconstrained_shortcut)).

use crate::model::dense::{
    cholesky_in_place, cholesky_solve_in_place, mat_vec, mat_vec_add, matmul, symmetrize,
};

use super::qp::Tuned;

/// The recursion's fixed part and its per-cycle workspace.
pub(super) struct Unconstrained {
    nx: usize,
    nu: usize,
    horizon: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    d: Vec<f64>,
    q: Vec<f64>,
    r: Vec<f64>,
    p: Vec<f64>,
    /// Per step `k`: the Cholesky factor of `H_k` (`nu × nu`, lower triangle).
    chol: Vec<f64>,
    /// Per step `k`: `K_k` (`nu × nx`).
    gain: Vec<f64>,
    /// Per step `k`: `A_k = A − B K_k` (`nx × nx`).
    closed: Vec<f64>,
    /// `S_k` for `k = 0 … Np` (`nx × nx` each; `S_0` is not used).
    s_mat: Vec<f64>,
    /// Per-cycle: `f_k` (`nu` per step).
    feed: Vec<f64>,
    /// Per-cycle: `s_k` (`nx` per step, `k = 0 … Np`).
    s_vec: Vec<f64>,
    /// Scratch vectors.
    tmp_x: Vec<f64>,
    tmp_x2: Vec<f64>,
    tmp_u: Vec<f64>,
    tmp_u2: Vec<f64>,
    q_xref: Vec<f64>,
}

/// `out = Mᵀ x` for a row-major `rows × cols` `M` (`out` has `cols` values).
fn mat_t_vec(out: &mut [f64], m: &[f64], x: &[f64], rows: usize, cols: usize) {
    out.iter_mut().for_each(|o| *o = 0.0);
    for (i, xi) in x.iter().enumerate().take(rows) {
        if *xi == 0.0 {
            continue;
        }
        for (o, mij) in out.iter_mut().zip(&m[i * cols..(i + 1) * cols]) {
            *o += mij * xi;
        }
    }
}

/// `Mᵀ` of a row-major `rows × cols` `M`.
fn transpose(m: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    let mut t = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            t[j * rows + i] = m[i * cols + j];
        }
    }
    t
}

impl Unconstrained {
    /// Runs the backward recursion of the fixed part. `None` if some `H_k` is not
    /// numerically positive definite or a value is not finite (the caller then always uses
    /// the interior-point solver).
    pub(super) fn new(tuned: &Tuned, horizon: usize) -> Option<Self> {
        let (nx, nu, np) = (tuned.model.nx(), tuned.model.nu(), horizon);
        let (a, b) = (tuned.model.a(), tuned.model.b());
        let bt = transpose(b, nx, nu);
        let mut chol = vec![0.0; np * nu * nu];
        let mut gain = vec![0.0; np * nu * nx];
        let mut closed = vec![0.0; np * nx * nx];
        let mut s_mat = vec![0.0; (np + 1) * nx * nx];
        s_mat[np * nx * nx..].copy_from_slice(&tuned.p);
        let (mut bts, mut btsa) = (vec![0.0; nu * nx], vec![0.0; nu * nx]);
        let mut bk = vec![0.0; nx * nx];
        let mut tmp = vec![0.0; nx * nx];
        let mut tmp_u = vec![0.0; nu * nx];
        for k in (0..np).rev() {
            let (head, tail) = s_mat.split_at_mut((k + 1) * nx * nx);
            let s_next = &tail[..nx * nx];
            // H = R + Bᵀ S B, then its Cholesky factor
            matmul(&mut bts, &bt, s_next, nu, nx, nx);
            let h = &mut chol[k * nu * nu..(k + 1) * nu * nu];
            matmul(h, &bts, b, nu, nx, nu);
            for (hi, ri) in h.iter_mut().zip(&tuned.r) {
                *hi += ri;
            }
            symmetrize(h, nu);
            if !cholesky_in_place(h, nu) {
                return None;
            }
            // K = H⁻¹ Bᵀ S A, column by column of Bᵀ S A
            matmul(&mut btsa, &bts, a, nu, nx, nx);
            let g = &mut gain[k * nu * nx..(k + 1) * nu * nx];
            let mut col = vec![0.0; nu];
            for j in 0..nx {
                for i in 0..nu {
                    col[i] = btsa[i * nx + j];
                }
                cholesky_solve_in_place(h, nu, &mut col);
                for i in 0..nu {
                    g[i * nx + j] = col[i];
                }
            }
            // A_k = A − B K
            matmul(&mut bk, b, g, nx, nu, nx);
            let ak = &mut closed[k * nx * nx..(k + 1) * nx * nx];
            for ((o, ai), bki) in ak.iter_mut().zip(a).zip(&bk) {
                *o = ai - bki;
            }
            if k == 0 {
                break;
            }
            // S_k = Q + Kᵀ R K + A_kᵀ S A_k
            let s_k = &mut head[k * nx * nx..(k + 1) * nx * nx];
            matmul(&mut tmp, s_next, ak, nx, nx, nx);
            let akt = transpose(ak, nx, nx);
            matmul(s_k, &akt, &tmp, nx, nx, nx);
            matmul(&mut tmp_u, &tuned.r, g, nu, nu, nx);
            let gt = transpose(g, nu, nx);
            matmul(&mut tmp, &gt, &tmp_u, nx, nu, nx);
            for ((o, t), qi) in s_k.iter_mut().zip(&tmp).zip(&tuned.q) {
                *o += t + qi;
            }
            symmetrize(s_k, nx);
        }
        let all_finite = chol
            .iter()
            .chain(&gain)
            .chain(&closed)
            .chain(&s_mat)
            .all(|v| v.is_finite());
        if !all_finite {
            return None;
        }
        Some(Self {
            nx,
            nu,
            horizon: np,
            a: a.to_vec(),
            b: b.to_vec(),
            d: tuned.model.d().to_vec(),
            q: tuned.q.clone(),
            r: tuned.r.clone(),
            p: tuned.p.clone(),
            chol,
            gain,
            closed,
            s_mat,
            feed: vec![0.0; np * nu],
            s_vec: vec![0.0; (np + 1) * nx],
            tmp_x: vec![0.0; nx],
            tmp_x2: vec![0.0; nx],
            tmp_u: vec![0.0; nu],
            tmp_u2: vec![0.0; nu],
            q_xref: vec![0.0; nx],
        })
    }

    /// Writes the minimiser into `z` (the QP's layout `[u₀, x₁, u₁, x₂, …]`). Returns false
    /// if a value is not finite. Allocation-free.
    pub(super) fn solve(
        &mut self,
        x0: &[f64],
        x_ref: &[f64],
        u_ref: &[f64],
        z: &mut [f64],
    ) -> bool {
        let (nx, nu, np) = (self.nx, self.nu, self.horizon);
        // s_Np = −P x_ref
        {
            let last = &mut self.s_vec[np * nx..(np + 1) * nx];
            mat_vec(last, &self.p, x_ref, nx, nx);
            last.iter_mut().for_each(|v| *v = -*v);
        }
        mat_vec(&mut self.q_xref, &self.q, x_ref, nx, nx);
        for k in (0..np).rev() {
            let s_next = &self.s_mat[(k + 1) * nx * nx..(k + 2) * nx * nx];
            let (head, tail) = self.s_vec.split_at_mut((k + 1) * nx);
            let sv_next = &tail[..nx];
            // tmp_x = S d + s'
            mat_vec(&mut self.tmp_x, s_next, &self.d, nx, nx);
            for (t, s) in self.tmp_x.iter_mut().zip(sv_next) {
                *t += s;
            }
            // f = H⁻¹ (R u_ref − Bᵀ tmp_x)
            let f = &mut self.feed[k * nu..(k + 1) * nu];
            mat_t_vec(f, &self.b, &self.tmp_x, nx, nu);
            mat_vec(&mut self.tmp_u, &self.r, u_ref, nu, nu);
            for (fi, ri) in f.iter_mut().zip(&self.tmp_u) {
                *fi = ri - *fi;
            }
            cholesky_solve_in_place(&self.chol[k * nu * nu..(k + 1) * nu * nu], nu, f);
            if k == 0 {
                break;
            }
            // s_k = −Q x_ref − Kᵀ R (f − u_ref) + A_kᵀ (S (B f + d) + s')
            mat_vec(&mut self.tmp_x2, &self.b, f, nx, nu);
            for (t, di) in self.tmp_x2.iter_mut().zip(&self.d) {
                *t += di;
            }
            mat_vec(&mut self.tmp_x, s_next, &self.tmp_x2, nx, nx);
            for (t, s) in self.tmp_x.iter_mut().zip(sv_next) {
                *t += s;
            }
            let s_k = &mut head[k * nx..(k + 1) * nx];
            mat_t_vec(
                s_k,
                &self.closed[k * nx * nx..(k + 1) * nx * nx],
                &self.tmp_x,
                nx,
                nx,
            );
            for (i, t) in self.tmp_u.iter_mut().enumerate() {
                *t = f[i] - u_ref[i];
            }
            mat_vec(&mut self.tmp_u2, &self.r, &self.tmp_u, nu, nu);
            mat_t_vec(
                &mut self.tmp_x2,
                &self.gain[k * nu * nx..(k + 1) * nu * nx],
                &self.tmp_u2,
                nu,
                nx,
            );
            for ((s, t), qx) in s_k.iter_mut().zip(&self.tmp_x2).zip(&self.q_xref) {
                *s -= t + qx;
            }
        }
        self.forward(x0, z)
    }

    /// The forward pass from `x₀` with the step's feed-forward `f_k` computed.
    fn forward(&mut self, x0: &[f64], z: &mut [f64]) -> bool {
        let (nx, nu, np) = (self.nx, self.nu, self.horizon);
        let w = nx + nu;
        self.tmp_x.copy_from_slice(x0);
        for k in 0..np {
            let (uk, xk) = z[k * w..(k + 1) * w].split_at_mut(nu);
            mat_vec(
                uk,
                &self.gain[k * nu * nx..(k + 1) * nu * nx],
                &self.tmp_x,
                nu,
                nx,
            );
            for (u, f) in uk.iter_mut().zip(&self.feed[k * nu..(k + 1) * nu]) {
                *u = f - *u;
            }
            mat_vec(xk, &self.a, &self.tmp_x, nx, nx);
            mat_vec_add(xk, &self.b, uk, nx, nu);
            for (x, di) in xk.iter_mut().zip(&self.d) {
                *x += di;
            }
            self.tmp_x.copy_from_slice(xk);
        }
        z.iter().all(|v| v.is_finite())
    }
}

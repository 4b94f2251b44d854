//! The sparse MPC quadratic program on Clarabel.
//!
//! Decision vector `z = [u₀, x₁, u₁, x₂, …, u_{Np−1}, x_Np]` (`Np·(nu + nx)` values).
//! Objective `½ zᵀ H z + qᵀ z` with block-diagonal `H = diag(R, Q, R, Q, …, R, P)` and
//! `q = −[R u_ref, Q x_ref, …, R u_ref, P x_ref]`: half the MPC cost up to a constant.
//! Constraints `A z + s = b`:
//!
//! * `Np·nx` equality rows (zero cone): `x_{k+1} − A x_k − B u_k = d`, with `A x₀` moved to
//!   the right-hand side of the first block;
//! * `2·Np·nu` inequality rows (non-negative cone): `u_k ≤ u_hi`, `−u_k ≤ −u_lo`;
//! * two inequality rows per finite state bound component and step `k = 1..Np`.
//!
//! All blocks are stored with their structural zeros, so the sparsity pattern depends only
//! on `(nx, nu, Np)` and which state bounds are finite; the per-cycle `x₀` and references
//! enter `b` and `q` only and are written with Clarabel's in-place `update_b` / `update_q`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use std::time::Instant;

use crate::model::dense::mat_vec;
use crate::model::{LinearModel, ModelError};
use crate::traits::SolveStatus;

use super::unconstrained::Unconstrained;

/// The problem data that follow from the design and the tuning: the model and the scaled
/// weights and input bounds (all checked).
pub(super) struct Tuned {
    /// The prediction model: `A`, `B`, the offset `d` and the sizes.
    pub(super) model: LinearModel,
    /// State weight `Q` (`nx × nx`, row-major).
    pub(super) q: Vec<f64>,
    /// Input weight `R` (`nu × nu`).
    pub(super) r: Vec<f64>,
    /// Terminal weight `P` (`nx × nx`).
    pub(super) p: Vec<f64>,
    /// Input bounds `(u_lo, u_hi)`.
    pub(super) u_bounds: (Vec<f64>, Vec<f64>),
}

/// Everything needed to assemble the QP.
pub(crate) struct QpSpec<'a> {
    /// The model, weights and input bounds.
    pub tuned: &'a Tuned,
    pub horizon: usize,
    /// Lower state bounds (may contain `−∞`), if any.
    pub x_lo: Option<&'a [f64]>,
    /// Upper state bounds (may contain `+∞`), if any.
    pub x_hi: Option<&'a [f64]>,
    pub max_iter: u32,
    pub time_limit_s: f64,
    pub tolerance: f64,
    pub iterative_refinement: bool,
    /// Try the exact unconstrained minimiser before Clarabel.
    pub shortcut: bool,
}

/// One state-bound row per step: component and sign (`+1` for `x ≤ hi`, `−1` for `−x ≤ −lo`).
#[derive(Clone, Copy, Debug)]
struct StateRow {
    component: usize,
    upper: bool,
    value: f64,
}

pub(crate) struct SparseQp {
    nx: usize,
    nu: usize,
    horizon: usize,
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    m_eq: usize,
    state_rows: Vec<StateRow>,
    /// The exact solver of the problem without inequalities, if enabled and well posed.
    shortcut: Option<Unconstrained>,
    /// The cycle's `x₀`, `x_ref`, `u_ref` (for the shortcut).
    cycle: Vec<f64>,
    /// The shortcut's primal, in the layout of `z`.
    z: Vec<f64>,
    /// Whether the last solve was the shortcut's, and its time (s).
    used_shortcut: bool,
    shortcut_time_s: f64,
    /// Whether Clarabel holds this cycle's `b` and `q`.
    clarabel_current: bool,
    /// Copies of the data `q` and `b₀` are computed from.
    a: Vec<f64>,
    d: Vec<f64>,
    q_w: Vec<f64>,
    r_w: Vec<f64>,
    p_w: Vec<f64>,
}

fn settings(spec: &QpSpec<'_>) -> Result<DefaultSettings<f64>, ModelError> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(spec.max_iter)
        .time_limit(spec.time_limit_s)
        .tol_gap_abs(spec.tolerance)
        .tol_gap_rel(spec.tolerance)
        .tol_feas(spec.tolerance)
        .max_threads(1)
        .iterative_refinement_enable(spec.iterative_refinement)
        .build()
        .map_err(|e| ModelError::SolverSetup(e.to_string()))
}

impl SparseQp {
    pub(crate) fn new(spec: &QpSpec<'_>) -> Result<Self, ModelError> {
        let (nx, nu, np) = (spec.tuned.model.nx(), spec.tuned.model.nu(), spec.horizon);
        let w = nx + nu;
        let n = np * w;
        let m_eq = np * nx;
        let m_u = 2 * np * nu;

        let mut state_rows = Vec::new();
        for i in 0..nx {
            // the upper bound of a component first, then its lower bound
            for (bounds, upper) in [(spec.x_hi, true), (spec.x_lo, false)] {
                if let Some(value) = bounds.map(|b| b[i]).filter(|v| v.is_finite()) {
                    state_rows.push(StateRow {
                        component: i,
                        upper,
                        value,
                    });
                }
            }
        }
        let ns = state_rows.len();
        let m = m_eq + m_u + np * ns;

        // Hessian (upper triangle, CSC).
        let mut p_colptr = Vec::with_capacity(n + 1);
        let mut p_rowval = Vec::new();
        let mut p_nzval = Vec::new();
        // Constraint matrix (CSC).
        let mut a_colptr = Vec::with_capacity(n + 1);
        let mut a_rowval = Vec::new();
        let mut a_nzval = Vec::new();
        p_colptr.push(0);
        a_colptr.push(0);
        for k in 0..np {
            let base = k * w;
            // columns of u_k
            for j in 0..nu {
                for i in 0..=j {
                    p_rowval.push(base + i);
                    p_nzval.push(spec.tuned.r[i * nu + j]);
                }
                p_colptr.push(p_rowval.len());
                for i in 0..nx {
                    a_rowval.push(k * nx + i);
                    a_nzval.push(-spec.tuned.model.b()[i * nu + j]);
                }
                let row = m_eq + 2 * (k * nu + j);
                a_rowval.push(row);
                a_nzval.push(1.0);
                a_rowval.push(row + 1);
                a_nzval.push(-1.0);
                a_colptr.push(a_rowval.len());
            }
            // columns of x_{k+1}
            let weight = if k + 1 < np {
                &spec.tuned.q
            } else {
                &spec.tuned.p
            };
            for j in 0..nx {
                for i in 0..=j {
                    p_rowval.push(base + nu + i);
                    p_nzval.push(weight[i * nx + j]);
                }
                p_colptr.push(p_rowval.len());
                a_rowval.push(k * nx + j);
                a_nzval.push(1.0);
                if k + 1 < np {
                    for i in 0..nx {
                        a_rowval.push((k + 1) * nx + i);
                        a_nzval.push(-spec.tuned.model.a()[i * nx + j]);
                    }
                }
                for (r, sr) in state_rows.iter().enumerate() {
                    if sr.component == j {
                        a_rowval.push(m_eq + m_u + k * ns + r);
                        a_nzval.push(if sr.upper { 1.0 } else { -1.0 });
                    }
                }
                a_colptr.push(a_rowval.len());
            }
        }
        let p_mat = CscMatrix::new(n, n, p_colptr, p_rowval, p_nzval);
        let a_mat = CscMatrix::new(m, n, a_colptr, a_rowval, a_nzval);

        let mut b = vec![0.0; m];
        for k in 0..np {
            b[k * nx..(k + 1) * nx].copy_from_slice(spec.tuned.model.d());
        }
        Self::write_state_bounds(&mut b, m_eq + m_u, np, &state_rows);
        let q = vec![0.0; n];
        let mut qp_b = b;
        Self::write_input_bounds(
            &mut qp_b,
            m_eq,
            np,
            nu,
            &spec.tuned.u_bounds.0,
            &spec.tuned.u_bounds.1,
        );

        let cones = [
            SupportedConeT::ZeroConeT(m_eq),
            SupportedConeT::NonnegativeConeT(m - m_eq),
        ];
        let solver = DefaultSolver::new(&p_mat, &q, &a_mat, &qp_b, &cones, settings(spec)?)
            .map_err(|e| ModelError::SolverSetup(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(ModelError::SolverSetup(
                "in-place data updates are not allowed".into(),
            ));
        }
        let shortcut = if spec.shortcut {
            Unconstrained::new(spec.tuned, np)
        } else {
            None
        };
        Ok(Self {
            nx,
            nu,
            horizon: np,
            solver,
            q,
            b: qp_b,
            m_eq,
            state_rows,
            shortcut,
            cycle: vec![0.0; 2 * nx + nu],
            z: vec![0.0; n],
            used_shortcut: false,
            shortcut_time_s: 0.0,
            clarabel_current: false,
            a: spec.tuned.model.a().to_vec(),
            d: spec.tuned.model.d().to_vec(),
            q_w: spec.tuned.q.to_vec(),
            r_w: spec.tuned.r.to_vec(),
            p_w: spec.tuned.p.to_vec(),
        })
    }

    fn write_input_bounds(
        b: &mut [f64],
        m_eq: usize,
        np: usize,
        nu: usize,
        lo: &[f64],
        hi: &[f64],
    ) {
        for k in 0..np {
            for j in 0..nu {
                let row = m_eq + 2 * (k * nu + j);
                b[row] = hi[j];
                b[row + 1] = -lo[j];
            }
        }
    }

    /// Writes the state-bound rows (`x ≤ hi` as `hi`, `−x ≤ −lo` as `−lo`) of every step,
    /// from `first` on.
    fn write_state_bounds(b: &mut [f64], first: usize, horizon: usize, rows: &[StateRow]) {
        let ns = rows.len();
        for k in 0..horizon {
            for (r, sr) in rows.iter().enumerate() {
                b[first + k * ns + r] = if sr.upper { sr.value } else { -sr.value };
            }
        }
    }

    /// Replaces the state bounds in place (`nx` values each). The bounded components and
    /// sides are the QP's own: a side built unbounded stays unbounded, and a bounded side
    /// given a non-finite value is refused. Nothing changes on an error or if Clarabel
    /// refuses.
    pub(crate) fn set_state_bounds(&mut self, lo: &[f64], hi: &[f64]) -> Result<(), ModelError> {
        let mut rows = self.state_rows.clone();
        for sr in &mut rows {
            sr.value = if sr.upper { hi } else { lo }[sr.component];
            if !sr.value.is_finite() {
                return Err(ModelError::NonFinite {
                    what: if sr.upper { "x_hi" } else { "x_lo" },
                    index: sr.component,
                });
            }
        }
        let mut b = self.b.clone();
        let first = self.m_eq + 2 * self.horizon * self.nu;
        Self::write_state_bounds(&mut b, first, self.horizon, &rows);
        self.solver
            .update_b(&b)
            .map_err(|e| ModelError::SolverSetup(e.to_string()))?;
        self.b = b;
        self.state_rows = rows;
        Ok(())
    }

    /// Number of inequality rows.
    pub(crate) fn inequality_rows(&self) -> usize {
        self.b.len() - self.m_eq
    }

    /// Replaces the input bounds in place; nothing changes if Clarabel refuses.
    pub(crate) fn set_input_bounds(&mut self, lo: &[f64], hi: &[f64]) -> Result<(), ModelError> {
        let mut b = self.b.clone();
        Self::write_input_bounds(&mut b, self.m_eq, self.horizon, self.nu, lo, hi);
        self.solver
            .update_b(&b)
            .map_err(|e| ModelError::SolverSetup(e.to_string()))?;
        self.b = b;
        Ok(())
    }

    /// Writes the cycle's data, `b₀ = A x₀ + d` and `q` from the references. Allocation-free.
    /// Returns false if a value is not finite (huge finite inputs can overflow); non-finite
    /// data are never handed to a solver. Clarabel receives the data in
    /// [`solve`](Self::solve), and only if the shortcut does not settle the cycle.
    pub(crate) fn set_cycle(&mut self, x0: &[f64], x_ref: &[f64], u_ref: &[f64]) -> bool {
        let (nx, nu, np) = (self.nx, self.nu, self.horizon);
        let w = nx + nu;
        self.clarabel_current = false;
        self.used_shortcut = false;
        mat_vec(&mut self.b[..nx], &self.a, x0, nx, nx);
        for (bi, di) in self.b[..nx].iter_mut().zip(&self.d) {
            *bi += di;
        }
        for k in 0..np {
            let base = k * w;
            mat_vec(&mut self.q[base..base + nu], &self.r_w, u_ref, nu, nu);
            let weight = if k + 1 < np { &self.q_w } else { &self.p_w };
            mat_vec(&mut self.q[base + nu..base + w], weight, x_ref, nx, nx);
        }
        for v in &mut self.q {
            *v = -*v;
        }
        if self.b[..nx].iter().chain(&self.q).any(|v| !v.is_finite()) {
            return false;
        }
        self.cycle[..nx].copy_from_slice(x0);
        self.cycle[nx..2 * nx].copy_from_slice(x_ref);
        self.cycle[2 * nx..].copy_from_slice(u_ref);
        true
    }

    /// Whether `z` satisfies every inequality row (`slack = b − a·z ≥ 0`).
    fn feasible(&self, z: &[f64]) -> bool {
        (0..self.b.len() - self.m_eq).all(|i| self.slack(z, i) >= 0.0)
    }

    /// The slack `b_i − a_i·z` of inequality row `i` (counted from the first inequality).
    fn slack(&self, z: &[f64], i: usize) -> f64 {
        let (nx, nu) = (self.nx, self.nu);
        let w = nx + nu;
        let m_u = 2 * self.horizon * nu;
        let b = self.b[self.m_eq + i];
        if i < m_u {
            let (k, j) = ((i / 2) / nu, (i / 2) % nu);
            let u = z[k * w + j];
            if i % 2 == 0 {
                b - u
            } else {
                b + u
            }
        } else {
            let ns = self.state_rows.len();
            let (k, r) = ((i - m_u) / ns, (i - m_u) % ns);
            let sr = self.state_rows[r];
            let x = z[k * w + nu + sr.component];
            if sr.upper {
                b - x
            } else {
                b + x
            }
        }
    }

    /// Runs Clarabel and maps its status. A `Solved` / `AlmostSolved` status with a
    /// non-finite primal is reported as a numerical error.
    ///
    /// With the shortcut enabled, the exact minimiser under the dynamics alone is computed
    /// first; if it satisfies every inequality it is the QP's solution (the problem is
    /// convex) and Clarabel does not run.
    pub(crate) fn solve(&mut self) -> SolveStatus {
        self.used_shortcut = false;
        if let Some(sc) = self.shortcut.as_mut() {
            let t0 = Instant::now();
            let (nx, nu) = (self.nx, self.nu);
            let (x0, rest) = self.cycle.split_at(nx);
            let (x_ref, u_ref) = rest.split_at(nx);
            debug_assert_eq!(u_ref.len(), nu);
            let solved = sc.solve(x0, x_ref, u_ref, &mut self.z);
            if solved && self.feasible(&self.z) {
                self.used_shortcut = true;
                self.shortcut_time_s = t0.elapsed().as_secs_f64();
                return SolveStatus::Solved;
            }
        }
        if !self.clarabel_current {
            if self.solver.update_b(&self.b).is_err() || self.solver.update_q(&self.q).is_err() {
                return SolveStatus::NumericalError;
            }
            self.clarabel_current = true;
        }
        self.solver.solve();
        let status = match self.solver.solution.status {
            SolverStatus::Solved => SolveStatus::Solved,
            SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => SolveStatus::Infeasible,
            SolverStatus::MaxIterations => SolveStatus::IterationLimit,
            SolverStatus::MaxTime => SolveStatus::TimeLimit,
            SolverStatus::NumericalError
            | SolverStatus::InsufficientProgress
            | SolverStatus::Unsolved
            | SolverStatus::CallbackTerminated => SolveStatus::NumericalError,
        };
        if status.is_solved() && self.solver.solution.x.iter().any(|v| !v.is_finite()) {
            return SolveStatus::NumericalError;
        }
        status
    }

    /// Primal solution `z`.
    pub(crate) fn primal(&self) -> &[f64] {
        if self.used_shortcut {
            &self.z
        } else {
            &self.solver.solution.x
        }
    }

    /// Whether the last solve was settled by the unconstrained shortcut.
    pub(crate) fn used_shortcut(&self) -> bool {
        self.used_shortcut
    }

    /// Solve time (s) and iterations of the last solve.
    pub(crate) fn stats(&self) -> (f64, u32) {
        if self.used_shortcut {
            return (self.shortcut_time_s, 0);
        }
        (
            self.solver.solution.solve_time,
            self.solver.solution.iterations,
        )
    }

    /// Counts inequality rows with slack `≤ tol·(1 + |b|)` or dual `≥ tol`.
    /// After a shortcut solve every dual is zero and the slack is computed from `z`.
    pub(crate) fn active_constraints(&self, tol: f64) -> u32 {
        if self.used_shortcut {
            let rows = self.b.len() - self.m_eq;
            let count = (0..rows)
                .filter(|&i| self.slack(&self.z, i) <= tol * (1.0 + self.b[self.m_eq + i].abs()))
                .count();
            return u32::try_from(count).unwrap_or(u32::MAX);
        }
        let sol = &self.solver.solution;
        let mut count = 0u32;
        for i in self.m_eq..self.b.len() {
            let s = sol.s.get(i).copied().unwrap_or(f64::INFINITY);
            let z = sol.z.get(i).copied().unwrap_or(0.0);
            if s <= tol * (1.0 + self.b[i].abs()) || z >= tol {
                count = count.saturating_add(1);
            }
        }
        count
    }
}

use crate::traits::{
    Adjustment, ControlReport, ControlResult, Controller, ControllerError, InputError, Parameter,
    ParameterSpec, SolveStatus,
};

use super::qp::{QpSpec, SparseQp, Tuned};
use crate::model::dense::{check_pd, check_psd, check_vec, quad_form_diff};
use crate::model::{dare, RiccatiSettings};
use crate::model::{ContinuousModel, LinearModel, ModelError, MAX_HORIZON};

/// Terminal weight `P` of the MPC cost.
#[derive(Clone, Debug, PartialEq, Default)]
#[non_exhaustive]
pub enum TerminalCost {
    /// The stabilising solution of the discrete algebraic Riccati equation of the model and
    /// the (scaled) weights `Q`, `R`, recomputed whenever they change. With it, the
    /// unconstrained MPC equals the infinite-horizon LQR. The default.
    #[default]
    Riccati,
    /// A fixed symmetric positive-semidefinite `nx × nx` matrix (row-major), scaled by
    /// [`Parameter::StateWeightScale`] like `Q`.
    Matrix(Vec<f64>),
}

#[derive(Clone, Debug)]
enum ModelSource {
    Discrete(LinearModel),
    Continuous(ContinuousModel),
}

/// Configuration of a [`LinearMpc`], validated by [`build`](LinearMpcBuilder::build).
///
/// Matrices are row-major `f64` slices. Weights may be given either as their diagonal
/// (`n` values) or in full (`n·n` values, symmetric). Every setting has a default except
/// the input bounds, which are required.
///
/// See [`LinearMpc`] for an example.
#[derive(Clone, Debug)]
pub struct LinearMpcBuilder {
    source: ModelSource,
    ts_s: f64,
    horizon: usize,
    state_weight: Option<Vec<f64>>,
    input_weight: Option<Vec<f64>>,
    terminal: TerminalCost,
    input_bounds: Option<(Vec<f64>, Vec<f64>)>,
    state_bounds: Option<(Vec<f64>, Vec<f64>)>,
    tube_widths: Option<Vec<f64>>,
    max_iter: u32,
    time_limit_s: Option<f64>,
    tolerance: f64,
    iterative_refinement: bool,
    active_tolerance: f64,
    unconstrained_shortcut: bool,
    riccati: RiccatiSettings,
    parameters: Vec<ParameterSpec>,
}

/// Builder methods `fn name(mut self, arg: T) -> Self` storing `arg` in `field`.
macro_rules! value_setters {
    ($($(#[$doc:meta])* $name:ident($arg:ident: $t:ty) => $field:ident;)+) => {$(
        $(#[$doc])*
        pub fn $name(mut self, $arg: $t) -> Self {
            self.$field = $arg;
            self
        }
    )+};
}

impl LinearMpcBuilder {
    fn with_source(source: ModelSource, ts_s: f64) -> Self {
        Self {
            source,
            ts_s,
            horizon: 20,
            state_weight: None,
            input_weight: None,
            terminal: TerminalCost::Riccati,
            input_bounds: None,
            state_bounds: None,
            tube_widths: None,
            max_iter: 100,
            time_limit_s: None,
            tolerance: 1e-8,
            iterative_refinement: true,
            active_tolerance: 1e-6,
            unconstrained_shortcut: false,
            riccati: RiccatiSettings::default(),
            parameters: Vec::new(),
        }
    }

    /// A controller on a fixed discrete-time model (its sampling time cannot be adjusted).
    pub fn new(model: LinearModel) -> Self {
        let ts = model.sampling_time_s();
        Self::with_source(ModelSource::Discrete(model), ts)
    }

    /// A controller on a continuous-time model, discretised by zero-order hold with sampling
    /// time `ts_s` (seconds); it supports [`Parameter::SamplingTime`] and, if the model
    /// carries a drag sensitivity, [`Parameter::DragCoefficient`]. `ts_s` is validated by
    /// [`build`](Self::build).
    pub fn from_continuous(model: ContinuousModel, ts_s: f64) -> Self {
        Self::with_source(ModelSource::Continuous(model), ts_s)
    }

    /// Prediction horizon `Np`, in steps, `1..=MAX_HORIZON`. Default `20`.
    pub fn horizon(mut self, steps: usize) -> Self {
        self.horizon = steps;
        self
    }

    /// State weight `Q` (symmetric positive semidefinite, in cost units per squared state
    /// unit): `nx` diagonal values or `nx·nx` row-major. Default identity.
    pub fn state_weight(mut self, q: &[f64]) -> Self {
        self.state_weight = Some(q.to_vec());
        self
    }

    /// Input weight `R` (symmetric positive definite, in cost units per squared input unit):
    /// `nu` diagonal values or `nu·nu` row-major. Default identity.
    pub fn input_weight(mut self, r: &[f64]) -> Self {
        self.input_weight = Some(r.to_vec());
        self
    }

    /// Terminal weight `P`. Default [`TerminalCost::Riccati`].
    pub fn terminal_cost(mut self, terminal: TerminalCost) -> Self {
        self.terminal = terminal;
        self
    }

    /// Nominal input box `u_lo ≤ u_k ≤ u_hi` (`nu` finite values each, in input units,
    /// `u_lo ≤ u_hi`). Required.
    pub fn input_bounds(mut self, u_lo: &[f64], u_hi: &[f64]) -> Self {
        self.input_bounds = Some((u_lo.to_vec(), u_hi.to_vec()));
        self
    }

    /// State box `x_lo ≤ x_k ≤ x_hi` on the predicted states `x_1 … x_Np` (`nx` values each,
    /// in state units; `±∞` leaves a component unbounded on that side). Default none.
    pub fn state_bounds(mut self, x_lo: &[f64], x_hi: &[f64]) -> Self {
        self.state_bounds = Some((x_lo.to_vec(), x_hi.to_vec()));
        self
    }

    /// Per-state tube widths `w` (`nx` finite values `≥ 0`, in state units) of a
    /// constraint-tightened MPC: with tube margin `m` ([`Parameter::TubeMargin`], in widths,
    /// `0` at build) the state box becomes `[x_lo + m·w, x_hi − m·w]`, keeping the predicted
    /// states that much inside their bounds — the constraint tightening of tube MPC, with
    /// `m·w` standing in for the disturbance-invariant set. A width of `0` leaves a component
    /// untightened; an unbounded side stays unbounded. Requires
    /// [`state_bounds`](Self::state_bounds); registering [`Parameter::TubeMargin`] requires
    /// the widths. Default none.
    pub fn tube_widths(mut self, widths: &[f64]) -> Self {
        self.tube_widths = Some(widths.to_vec());
        self
    }

    value_setters! {
        /// Clarabel iteration cap per solve. Default `100` (these QPs typically need 8–20).
        max_iterations(max_iter: u32) => max_iter;

        /// Wall-clock limit per solve, in seconds (`None` for none). Default `None`.
        time_limit_s(seconds: Option<f64>) => time_limit_s;

        /// Clarabel's absolute and relative duality-gap and feasibility tolerances,
        /// dimensionless, in `(0, 1)`. Default `1e-8`.
        solver_tolerance(tolerance: f64) => tolerance;

        /// Whether Clarabel refines each KKT solve iteratively. Refinement removes the effect of
        /// the KKT regularisation and makes the late interior-point iterations more robust; it
        /// costs roughly a third of the solve time on these problems (measured for `nx = 6`,
        /// `nu = 3`, `Np = 20`). Default `true` (Clarabel's default).
        iterative_refinement(enable: bool) => iterative_refinement;

        /// An inequality counts as active when its slack is at most `tol·(1 + |bound|)` or its
        /// dual is at least `tol`. Dimensionless, positive. Default `1e-6`.
        active_tolerance(tol: f64) => active_tolerance;

        /// Solve each cycle's QP exactly without Clarabel when no inequality binds. Default
        /// `false`.
        ///
        /// When enabled, every cycle first computes the minimiser of the MPC cost under the
        /// dynamics alone, by a backward Riccati recursion whose gains are computed once per
        /// configuration (`O(Np·(nx² + nx·nu + nu²))` flops a cycle, a few microseconds for
        /// `nx = 6`, `nu = 3`, `Np = 30`). The problem is convex, so if that minimiser
        /// satisfies every input and state bound it is the solution of the full QP; it is
        /// then applied with status [`SolveStatus::Solved`], zero iterations and every dual
        /// zero (active constraints are the bounds it touches, by
        /// [`active_tolerance`](Self::active_tolerance)'s slack rule). Otherwise Clarabel
        /// solves the QP as usual, so the controller's behaviour is the same problem's
        /// solution either way: the two differ by Clarabel's tolerance only
        /// ([`solver_tolerance`](Self::solver_tolerance)). It is off by default so that
        /// results recorded without it reproduce bit for bit; a controller whose bounds are
        /// rarely active should turn it on. [`LinearMpc::unconstrained_solves`] counts the
        /// cycles it settled.
        unconstrained_shortcut(enable: bool) => unconstrained_shortcut;

        /// Settings of the Riccati solver for the terminal weight. Default
        /// [`RiccatiSettings::default`].
        riccati_options(options: RiccatiSettings) => riccati;
    }

    /// Declares an adjustable parameter and its envelope (see
    /// [`Controller::apply`] on [`LinearMpc`]). Default: none adjustable.
    ///
    /// The controller starts at its configured value (horizon, sampling time, drag
    /// coefficient, and 1 for the scales and the actuator gain), which must lie in `[min, max]`; `nominal` is the
    /// envelope's design value for adaptation policies. The rate limit is enforced by the
    /// adaptation layer ([`BoundedParameter`](crate::adapt::BoundedParameter)), not here.
    pub fn parameter(mut self, spec: ParameterSpec) -> Self {
        self.parameters.push(spec);
        self
    }

    /// Declares several adjustable parameters, as [`parameter`](Self::parameter) each in turn.
    pub fn parameters(mut self, specs: &[ParameterSpec]) -> Self {
        self.parameters.extend_from_slice(specs);
        self
    }

    /// Validates the configuration, computes the terminal weight and sets up the QP.
    ///
    /// # Errors
    /// Any [`ModelError`] describing the first invalid setting, a failed Riccati iteration
    /// ([`ModelError::RiccatiNotConverged`]) or a refused QP setup.
    pub fn build(self) -> Result<LinearMpc, ModelError> {
        let (nx, nu, drag, has_drag) = match &self.source {
            ModelSource::Discrete(m) => (m.nx(), m.nu(), 0.0, false),
            ModelSource::Continuous(c) => (c.nx(), c.nu(), c.drag(), c.has_drag_sensitivity()),
        };
        if !(self.ts_s.is_finite() && self.ts_s > 0.0) {
            return Err(ModelError::InvalidSamplingTime(self.ts_s));
        }
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return Err(ModelError::InvalidHorizon(self.horizon));
        }
        let q_nom = expand_weight("Q", self.state_weight.as_deref(), nx)?;
        check_psd("Q", &q_nom, nx)?;
        let r_nom = expand_weight("R", self.input_weight.as_deref(), nu)?;
        check_pd("R", &r_nom, nu)?;
        let terminal_nom = match self.terminal {
            TerminalCost::Riccati => None,
            TerminalCost::Matrix(p) => {
                check_psd("P", &p, nx)?;
                Some(p)
            }
        };
        let (u_lo, u_hi) = self.input_bounds.ok_or(ModelError::InvalidSetting {
            what: "input bounds",
            value: f64::NAN,
            reason: "input bounds are required",
        })?;
        check_vec("u_lo", &u_lo, nu)?;
        check_vec("u_hi", &u_hi, nu)?;
        if let Some(index) = (0..nu).find(|&i| u_lo[i] > u_hi[i]) {
            return Err(ModelError::InvertedBounds {
                what: "input bounds",
                index,
                lo: u_lo[index],
                hi: u_hi[index],
            });
        }
        let (x_lo, x_hi) = match self.state_bounds {
            None => (None, None),
            Some((lo, hi)) => {
                crate::model::dense::check_len("x_lo", &lo, nx)?;
                crate::model::dense::check_len("x_hi", &hi, nx)?;
                if let Some(index) = lo.iter().position(|v| v.is_nan()) {
                    return Err(ModelError::NonFinite {
                        what: "x_lo",
                        index,
                    });
                }
                if let Some(index) = hi.iter().position(|v| v.is_nan()) {
                    return Err(ModelError::NonFinite {
                        what: "x_hi",
                        index,
                    });
                }
                if let Some(index) = (0..nx).find(|&i| {
                    lo[i] > hi[i] || lo[i] == f64::INFINITY || hi[i] == f64::NEG_INFINITY
                }) {
                    return Err(ModelError::InvertedBounds {
                        what: "state bounds",
                        index,
                        lo: lo[index],
                        hi: hi[index],
                    });
                }
                (Some(lo), Some(hi))
            }
        };
        let tube_widths = match self.tube_widths {
            None => None,
            Some(w) => {
                crate::model::dense::check_len("tube_widths", &w, nx)?;
                if let Some(index) = w.iter().position(|v| !v.is_finite()) {
                    return Err(ModelError::NonFinite {
                        what: "tube_widths",
                        index,
                    });
                }
                if let Some(v) = w.iter().find(|v| **v < 0.0) {
                    return Err(ModelError::InvalidSetting {
                        what: "tube_widths",
                        value: *v,
                        reason: "must be non-negative",
                    });
                }
                if x_lo.is_none() {
                    return Err(ModelError::InvalidSetting {
                        what: "tube_widths",
                        value: w.iter().fold(0.0, |m: f64, v| m.max(*v)),
                        reason: "tightens state bounds: set state_bounds too",
                    });
                }
                Some(w)
            }
        };
        if self.max_iter == 0 {
            return Err(ModelError::InvalidSetting {
                what: "max_iterations",
                value: 0.0,
                reason: "must be positive",
            });
        }
        let time_limit_s = match self.time_limit_s {
            None => f64::INFINITY,
            Some(t) if t > 0.0 && !t.is_nan() => t,
            Some(t) => {
                return Err(ModelError::InvalidSetting {
                    what: "time_limit",
                    value: t,
                    reason: "must be positive",
                })
            }
        };
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(ModelError::InvalidSetting {
                what: "solver_tolerance",
                value: self.tolerance,
                reason: "must be in (0, 1)",
            });
        }
        if !(self.active_tolerance > 0.0 && self.active_tolerance.is_finite()) {
            return Err(ModelError::InvalidSetting {
                what: "active_tolerance",
                value: self.active_tolerance,
                reason: "must be positive and finite",
            });
        }

        let continuous = matches!(self.source, ModelSource::Continuous(_));
        let tuning = Tuning {
            horizon: self.horizon,
            ts: self.ts_s,
            drag,
            q_scale: 1.0,
            r_scale: 1.0,
            u_scale: 1.0,
            input_gain: 1.0,
            tube_margin: 0.0,
        };
        let tube = TubeData {
            widths: tube_widths.as_deref(),
            x_lo: x_lo.as_deref(),
            x_hi: x_hi.as_deref(),
        };
        validate_specs(&self.parameters, &tuning, continuous, has_drag, &tube)?;

        let design = Design {
            source: self.source,
            nx,
            nu,
            q_nom,
            r_nom,
            terminal_nom,
            u_lo_nom: u_lo,
            u_hi_nom: u_hi,
            x_lo,
            x_hi,
            tube_widths,
            max_iter: self.max_iter,
            time_limit_s,
            tolerance: self.tolerance,
            iterative_refinement: self.iterative_refinement,
            active_tol: self.active_tolerance,
            shortcut: self.unconstrained_shortcut,
            riccati: self.riccati,
            specs: self.parameters,
        };
        let derived = derive(&design, &tuning)?;
        let np = tuning.horizon;
        Ok(LinearMpc {
            design,
            tuning,
            derived,
            plan: vec![0.0; np * nu],
            plan_steps: 0,
            plan_age: 0,
            predicted: vec![0.0; (np + 1) * nx],
            predicted_valid: false,
            next_prediction: vec![0.0; nx],
            has_prediction: false,
            tracking_error: vec![0.0; nx],
            residual: vec![0.0; nx],
            last_status: None,
            last_cost: f64::NAN,
            last_active: 0,
            failures: 0,
            cycles: 0,
            shortcut_solves: 0,
            last_solve_time_s: f64::NAN,
            last_iterations: 0,
            injection: FailureInjection::default(),
        })
    }
}

/// A weight given as a diagonal or in full, expanded to a full row-major matrix.
fn expand_weight(what: &'static str, w: Option<&[f64]>, n: usize) -> Result<Vec<f64>, ModelError> {
    match w {
        None => Ok(identity(n)),
        Some(v) if v.len() == n => {
            check_vec(what, v, n)?;
            let mut m = vec![0.0; n * n];
            for (i, x) in v.iter().enumerate() {
                m[i * n + i] = *x;
            }
            Ok(m)
        }
        Some(v) => {
            check_vec(what, v, n * n)?;
            Ok(v.to_vec())
        }
    }
}

fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

fn spec_error(parameter: Parameter, reason: &'static str) -> ModelError {
    ModelError::InvalidParameterSpec { parameter, reason }
}

/// What [`Parameter::TubeMargin`]'s envelope is checked against.
struct TubeData<'a> {
    widths: Option<&'a [f64]>,
    x_lo: Option<&'a [f64]>,
    x_hi: Option<&'a [f64]>,
}

impl TubeData<'_> {
    /// Whether a margin of `m` widths leaves every doubly bounded component a non-empty box.
    fn fits(&self, m: f64) -> bool {
        match (self.widths, self.x_lo, self.x_hi) {
            (Some(w), Some(lo), Some(hi)) => {
                (0..w.len()).all(|i| lo[i] + m * w[i] <= hi[i] - m * w[i])
            }
            _ => false,
        }
    }
}

fn validate_specs(
    specs: &[ParameterSpec],
    t: &Tuning,
    continuous: bool,
    has_drag: bool,
    tube: &TubeData<'_>,
) -> Result<(), ModelError> {
    for (i, s) in specs.iter().enumerate() {
        let p = s.parameter;
        if specs[..i].iter().any(|o| o.parameter == p) {
            return Err(spec_error(p, "listed twice"));
        }
        if !(s.min.is_finite() && s.max.is_finite() && s.nominal.is_finite()) {
            return Err(spec_error(p, "min, nominal and max must be finite"));
        }
        if !(s.min <= s.nominal && s.nominal <= s.max) {
            return Err(spec_error(p, "must satisfy min <= nominal <= max"));
        }
        if s.max_rate_per_s.is_nan() || s.max_rate_per_s <= 0.0 {
            return Err(spec_error(p, "rate limit must be positive"));
        }
        let current = match p {
            Parameter::PredictionHorizon => {
                if s.min < 1.0 || s.max > MAX_HORIZON as f64 {
                    return Err(spec_error(
                        p,
                        "horizon envelope must lie in [1, MAX_HORIZON]",
                    ));
                }
                t.horizon as f64
            }
            Parameter::InputBoundScale
            | Parameter::StateWeightScale
            | Parameter::InputWeightScale
            | Parameter::ActuatorGain => {
                if s.min <= 0.0 {
                    return Err(spec_error(p, "a scale envelope must be positive"));
                }
                1.0
            }
            Parameter::SamplingTime => {
                if !continuous {
                    return Err(ModelError::UnsupportedParameter(p));
                }
                if s.min <= 0.0 {
                    return Err(spec_error(p, "sampling time envelope must be positive"));
                }
                t.ts
            }
            Parameter::DragCoefficient => {
                if !has_drag {
                    return Err(ModelError::UnsupportedParameter(p));
                }
                t.drag
            }
            Parameter::TubeMargin => {
                if tube.widths.is_none() {
                    return Err(ModelError::UnsupportedParameter(p));
                }
                if s.min < 0.0 {
                    return Err(spec_error(p, "a tube margin envelope must be non-negative"));
                }
                if !tube.fits(s.max) {
                    return Err(spec_error(
                        p,
                        "the largest margin would empty a state bound's box",
                    ));
                }
                t.tube_margin
            }
            _ => return Err(ModelError::UnsupportedParameter(p)),
        };
        if !(s.min <= current && current <= s.max) {
            return Err(spec_error(
                p,
                "the configured value lies outside [min, max]",
            ));
        }
    }
    Ok(())
}

/// The fixed part of the configuration.
#[derive(Clone, Debug)]
struct Design {
    source: ModelSource,
    nx: usize,
    nu: usize,
    q_nom: Vec<f64>,
    r_nom: Vec<f64>,
    terminal_nom: Option<Vec<f64>>,
    u_lo_nom: Vec<f64>,
    u_hi_nom: Vec<f64>,
    x_lo: Option<Vec<f64>>,
    x_hi: Option<Vec<f64>>,
    /// Per-state tube widths ([`Parameter::TubeMargin`]), if set.
    tube_widths: Option<Vec<f64>>,
    max_iter: u32,
    time_limit_s: f64,
    tolerance: f64,
    iterative_refinement: bool,
    active_tol: f64,
    shortcut: bool,
    riccati: RiccatiSettings,
    specs: Vec<ParameterSpec>,
}

/// The adjustable values.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Tuning {
    horizon: usize,
    ts: f64,
    drag: f64,
    q_scale: f64,
    r_scale: f64,
    u_scale: f64,
    /// Scale on the model's `B` ([`Parameter::ActuatorGain`]).
    input_gain: f64,
    /// Tube margin in widths ([`Parameter::TubeMargin`]).
    tube_margin: f64,
}

/// What follows from the design and the tuning.
struct Derived {
    tuned: Tuned,
    /// The Riccati gain, when `P` came from the DARE.
    k: Option<Vec<f64>>,
    qp: SparseQp,
}

/// Input bounds scaled by `scale` about their midpoint.
fn scaled_input_bounds(design: &Design, scale: f64) -> (Vec<f64>, Vec<f64>) {
    let mut lo = Vec::with_capacity(design.nu);
    let mut hi = Vec::with_capacity(design.nu);
    for (l, h) in design.u_lo_nom.iter().zip(&design.u_hi_nom) {
        let mid = 0.5 * (l + h);
        let half = 0.5 * (h - l) * scale;
        lo.push(mid - half);
        hi.push(mid + half);
    }
    (lo, hi)
}

/// The state bounds tightened by `margin` tube widths (`[x_lo + m·w, x_hi − m·w]`; the
/// nominal bounds without widths).
fn tightened_state_bounds(design: &Design, margin: f64) -> (Option<Vec<f64>>, Option<Vec<f64>>) {
    match (&design.tube_widths, &design.x_lo, &design.x_hi) {
        (Some(w), Some(lo), Some(hi)) => (
            Some(lo.iter().zip(w).map(|(l, w)| l + margin * w).collect()),
            Some(hi.iter().zip(w).map(|(h, w)| h - margin * w).collect()),
        ),
        _ => (design.x_lo.clone(), design.x_hi.clone()),
    }
}

fn derive(design: &Design, t: &Tuning) -> Result<Derived, ModelError> {
    let (nx, nu) = (design.nx, design.nu);
    let model = match &design.source {
        ModelSource::Discrete(m) => m.clone(),
        ModelSource::Continuous(c) => c.clone().with_drag(t.drag)?.discretize(t.ts)?,
    };
    // exact for the zero-order hold too: B_d = ∫ e^{A s} ds · (g·B_c) = g·B_d
    let model = if t.input_gain == 1.0 {
        model
    } else {
        model.with_input_gain(t.input_gain)?
    };
    let q: Vec<f64> = design.q_nom.iter().map(|v| v * t.q_scale).collect();
    let r: Vec<f64> = design.r_nom.iter().map(|v| v * t.r_scale).collect();
    check_vec("Q (scaled)", &q, nx * nx)?;
    check_vec("R (scaled)", &r, nu * nu)?;
    let (p, k) = match &design.terminal_nom {
        None => {
            let s = dare(model.a(), model.b(), &q, &r, nx, nu, &design.riccati)?;
            (s.p, Some(s.k))
        }
        Some(p) => {
            let p: Vec<f64> = p.iter().map(|v| v * t.q_scale).collect();
            check_vec("P (scaled)", &p, nx * nx)?;
            (p, None)
        }
    };
    let (x_lo, x_hi) = tightened_state_bounds(design, t.tube_margin);
    let (u_lo, u_hi) = scaled_input_bounds(design, t.u_scale);
    check_vec("u_lo (scaled)", &u_lo, nu)?;
    check_vec("u_hi (scaled)", &u_hi, nu)?;
    let tuned = Tuned {
        model,
        q,
        r,
        p,
        u_bounds: (u_lo, u_hi),
    };
    let qp = SparseQp::new(&QpSpec {
        tuned: &tuned,
        horizon: t.horizon,
        x_lo: x_lo.as_deref(),
        x_hi: x_hi.as_deref(),
        max_iter: design.max_iter,
        time_limit_s: design.time_limit_s,
        tolerance: design.tolerance,
        iterative_refinement: design.iterative_refinement,
        shortcut: design.shortcut,
    })?;
    Ok(Derived { tuned, k, qp })
}

/// Linear model predictive control on Clarabel, implementing [`Controller`].
///
/// # Problem
///
/// With the model `x_{k+1} = A x_k + B u_k + d` and the cycle's estimate `x₀`, each
/// [`compute`](Controller::compute) solves
///
/// ```text
/// min  Σ_{k=0}^{Np−1} (x_k − x_ref)ᵀ Q (x_k − x_ref) + (u_k − u_ref)ᵀ R (u_k − u_ref)
///      + (x_Np − x_ref)ᵀ P (x_Np − x_ref)
/// s.t. u_lo ≤ u_k ≤ u_hi            (k = 0 … Np−1)
///      x_lo ≤ x_k ≤ x_hi            (k = 1 … Np, optional, per component)
/// ```
///
/// and applies `u₀`. `Q` and `R` may be full symmetric matrices (diagonal ones are given as
/// their diagonal); `P` solves the discrete algebraic Riccati equation of `(A, B, Q, R)`
/// ([`dare`](crate::model::dare)) unless a fixed [`TerminalCost::Matrix`] is given. The reference
/// is `[x_ref (nx values), u_ref (nu values)]`, so `reference_dim() = nx + nu`.
///
/// # Formulation: sparse
///
/// The QP keeps the states as decision variables with the dynamics as equality constraints
/// (`Np·(nx + nu)` variables) rather than condensing them out (`Np·nu` variables with a
/// dense Hessian). Clarabel is a sparse interior-point solver whose cost per iteration is
/// one sparse `LDLᵀ` factorisation of the KKT matrix: the sparse formulation's KKT matrix
/// is block-banded and factorises in `O(Np·(nx + nu)³)`, the condensed one carries a dense
/// `Np·nu` block (`O(Np³·nu³)`), and state bounds would become dense rows in `u`. Measured
/// with Clarabel 0.11 (release build, a busy 2-core machine) for `nx = 6`, `nu = 3`,
/// `Np = 20` and input bounds only, the sparse
/// form solved in a median of about 455 µs per cycle (5.3 iterations), the condensed one in
/// about 585 µs (6.1 iterations); with velocity bounds on all predicted states the sparse
/// form still took about 525 µs. The sparse form is also numerically safer for unstable or
/// marginally stable models (no powers of `A` in the data) and its structure does not
/// change with the model. The sparsity pattern is fixed by `(nx, nu, Np)` and which state
/// bounds are finite, so the problem is set up once; each cycle only `b` (through
/// `A x₀ + d`) and `q` (through the references) change and are written with Clarabel's
/// in-place `update_b` / `update_q` (presolve is disabled and structural zeros are kept, as
/// these updates require). The solver is rebuilt when the horizon, the model (sampling
/// time, drag) or the weights change; input-bound changes are again in-place `b` updates.
///
/// # Unconstrained shortcut
///
/// With [`LinearMpcBuilder::unconstrained_shortcut`] on, each cycle first computes the exact
/// minimiser under the dynamics alone (a backward Riccati recursion whose gains are computed
/// with the QP); if it satisfies every bound it is the QP's solution and Clarabel does not run.
/// On the quadrotor example, whose feedback bound rarely binds, this took a 60 s flight from
/// 2.8 s to 0.1 s of CPU (`uav --seed 9001 --twin off`, one run each way on the development
/// machine).
///
/// # Failures and fallback
///
/// Clarabel's status is reported in [`ControlReport::status`]. When a solve fails
/// (infeasible, iteration or time limit, numerical error), the controller applies the
/// *shifted previous plan*: `u_{1|t−1}` after one failure, `u_{2|t−1}` after two in a row,
/// and so on; once the plan is exhausted, or if there is none, it applies the **fallback
/// `u_ref` clamped into the input bounds**. Every action is clamped into the current input
/// bounds. Failures are counted ([`solver_failures`](Self::solver_failures)).
///
/// # Adjustments
///
/// [`Controller::apply`] accepts the parameters declared with
/// [`LinearMpcBuilder::parameter`], within their `[min, max]` (else
/// [`ControllerError::OutOfBounds`], controller unchanged):
///
/// * [`Parameter::PredictionHorizon`] (steps; rounded to the nearest integer),
/// * [`Parameter::InputBoundScale`]: the nominal box is scaled **about its midpoint**,
///   `u_lo,hi = m ∓ s·(u_hi − u_lo)/2` with `m` the nominal midpoint (for symmetric bounds
///   this is plain scaling),
/// * [`Parameter::StateWeightScale`] (`Q ← s·Q`, also scales a fixed terminal matrix),
///   [`Parameter::InputWeightScale`] (`R ← s·R`),
/// * [`Parameter::DragCoefficient`] (continuous model with a drag sensitivity),
///   [`Parameter::SamplingTime`] (continuous model; re-discretised),
/// * [`Parameter::ActuatorGain`] `g` (any model; starts at 1): the prediction model's input
///   matrix becomes `g·B` — an actuator delivering `g` times its command, as re-identified
///   after an actuator fault. The Riccati terminal weight, the QP and the one-step prediction
///   behind the residual follow; the input bounds stay the commanded ones.
/// * [`Parameter::TubeMargin`] `m` (with [`tube_widths`](LinearMpcBuilder::tube_widths);
///   starts at 0): the state box becomes `[x_lo + m·w, x_hi − m·w]`; the envelope's `max` may
///   not empty a doubly bounded component's box (checked at build).
///
/// `P` and the QP are rebuilt as needed; if that fails the previous configuration stays
/// ([`ControllerError::RebuildFailed`]). Adjustments take effect at the next `compute`.
///
/// # What the twin watches
///
/// [`optimizer_inputs`](Controller::optimizer_inputs) writes `2·nx + 2` values:
/// the tracking error `x̂ − x_ref` (`nx`), the one-step prediction residual
/// `x̂_t − x̂_{1|t−1}` (`nx`; `x̂_{1|t−1} = A x̂_{t−1} + B u_{t−1} + d` with the model and
/// action of the previous cycle; zeros on the first cycle), the optimal cost (NaN on a
/// fallback cycle), and the number of active inequality constraints.
///
/// # Allocation
///
/// `compute` performs no allocation of its own (all buffers are sized at build or on a
/// horizon change). Clarabel's `solve` runs on its preallocated workspace but, in 0.11,
/// makes one small heap allocation per solve (it clears and refills a nested map of its
/// internal timers); that is outside this crate's control. `apply` may allocate (it
/// rebuilds matrices).
///
/// # Example
///
/// ```
/// use infotwin::mpc::{LinearModel, LinearMpc};
/// use infotwin::traits::Controller;
///
/// // double integrator, Ts = 0.1 s, |u| ≤ 1
/// let model = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.005, 0.1], 0.1)?;
/// let mut mpc = LinearMpc::builder(model)
///     .horizon(15)
///     .state_weight(&[10.0, 1.0])
///     .input_weight(&[0.1])
///     .input_bounds(&[-1.0], &[1.0])
///     .build()?;
///
/// let mut u = [0.0];
/// let report = mpc.compute(&[2.0, 0.0], &[0.0, 0.0, 0.0], &mut u)?;
/// assert!(report.action_is_solution());
/// assert!((u[0] + 1.0).abs() < 1e-6); // far from the origin: saturated braking
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct LinearMpc {
    design: Design,
    tuning: Tuning,
    derived: Derived,
    plan: Vec<f64>,
    plan_steps: usize,
    plan_age: usize,
    predicted: Vec<f64>,
    predicted_valid: bool,
    next_prediction: Vec<f64>,
    has_prediction: bool,
    tracking_error: Vec<f64>,
    residual: Vec<f64>,
    last_status: Option<SolveStatus>,
    last_cost: f64,
    last_active: u32,
    failures: u64,
    cycles: u64,
    shortcut_solves: u64,
    last_solve_time_s: f64,
    last_iterations: u32,
    injection: FailureInjection,
}

/// Deliberate solve failures, for testing the fallback path (see
/// [`LinearMpc::inject_solve_failures`]).
#[derive(Clone, Copy, Debug, Default)]
struct FailureInjection {
    draws: crate::rng::Draws,
    injected: u64,
}

impl FailureInjection {
    /// Draws whether this solve fails.
    fn draw(&mut self) -> bool {
        let fail = self.draws.hit();
        self.injected += u64::from(fail);
        fail
    }
}

impl core::fmt::Debug for LinearMpc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LinearMpc")
            .field("nx", &self.design.nx)
            .field("nu", &self.design.nu)
            .field("horizon", &self.tuning.horizon)
            .field("sampling_time_s", &self.tuning.ts)
            .field("last_status", &self.last_status)
            .field("last_cost", &self.last_cost)
            .field("solver_failures", &self.failures)
            .finish_non_exhaustive()
    }
}

fn clamp_into(out: &mut [f64], v: &[f64], lo: &[f64], hi: &[f64]) {
    for i in 0..out.len() {
        out[i] = v[i].max(lo[i]).min(hi[i]);
    }
}

impl LinearMpc {
    /// A builder on a fixed discrete-time model; see [`LinearMpcBuilder::new`].
    pub fn builder(model: LinearModel) -> LinearMpcBuilder {
        LinearMpcBuilder::new(model)
    }

    /// A builder on a continuous-time model discretised with `ts_s` seconds; see
    /// [`LinearMpcBuilder::from_continuous`].
    pub fn builder_continuous(model: ContinuousModel, ts_s: f64) -> LinearMpcBuilder {
        LinearMpcBuilder::from_continuous(model, ts_s)
    }

    /// The discrete-time model in force.
    pub fn model(&self) -> &LinearModel {
        &self.derived.tuned.model
    }

    /// Prediction horizon `Np`, in steps.
    pub fn horizon(&self) -> usize {
        self.tuning.horizon
    }

    /// Sampling time, in seconds.
    pub fn sampling_time_s(&self) -> f64 {
        self.tuning.ts
    }

    /// Drag coefficient in force (`None` unless the model has a drag sensitivity).
    pub fn drag_coefficient(&self) -> Option<f64> {
        match &self.design.source {
            ModelSource::Continuous(c) if c.has_drag_sensitivity() => Some(self.tuning.drag),
            _ => None,
        }
    }

    /// State weight `Q` in force (scaled), row-major `nx × nx`.
    pub fn state_weight(&self) -> &[f64] {
        &self.derived.tuned.q
    }

    /// Input weight `R` in force (scaled), row-major `nu × nu`.
    pub fn input_weight(&self) -> &[f64] {
        &self.derived.tuned.r
    }

    /// Terminal weight `P` in force, row-major `nx × nx`.
    pub fn terminal_weight(&self) -> &[f64] {
        &self.derived.tuned.p
    }

    /// The LQR gain `K` (row-major `nu × nx`, `u = −K x`) of the Riccati terminal weight, or
    /// `None` with a fixed [`TerminalCost::Matrix`].
    pub fn lqr_gain(&self) -> Option<&[f64]> {
        self.derived.k.as_deref()
    }

    /// Input bounds in force `(u_lo, u_hi)`.
    pub fn input_bounds(&self) -> (&[f64], &[f64]) {
        (
            &self.derived.tuned.u_bounds.0,
            &self.derived.tuned.u_bounds.1,
        )
    }

    /// Status of the last solve (`None` before the first [`compute`](Controller::compute)).
    pub fn last_status(&self) -> Option<SolveStatus> {
        self.last_status
    }

    /// Optimal cost of the last cycle (NaN before the first cycle and on fallback cycles).
    pub fn last_cost(&self) -> f64 {
        self.last_cost
    }

    /// Active inequality constraints at the last solution (0 on fallback cycles).
    pub fn last_active_constraints(&self) -> u32 {
        self.last_active
    }

    /// Predicted states `[x₀, x₁, …, x_Np]` (row-major `(Np + 1) × nx`) of the last cycle,
    /// or `None` when the last cycle fell back (or before the first).
    pub fn predicted_trajectory(&self) -> Option<&[f64]> {
        self.predicted_valid.then_some(&self.predicted[..])
    }

    /// The input plan `[u₀, …, u_{Np−1}]` (row-major `Np × nu`, clamped into the bounds) of
    /// the last successful solve, or `None` if no plan is held.
    pub fn planned_inputs(&self) -> Option<&[f64]> {
        (self.plan_steps > 0).then(|| &self.plan[..self.plan_steps * self.design.nu])
    }

    /// Number of cycles whose solve failed (fallback applied) since the controller was built.
    pub fn solver_failures(&self) -> u64 {
        self.failures
    }

    /// Number of completed [`compute`](Controller::compute) calls.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Clarabel's solve time of the last cycle, in seconds (NaN before the first).
    pub fn last_solve_time_s(&self) -> f64 {
        self.last_solve_time_s
    }

    /// Clarabel's iteration count of the last cycle.
    pub fn last_iterations(&self) -> u32 {
        self.last_iterations
    }

    /// Number of inequality rows of the QP (`2·Np·nu` plus two per finite state bound
    /// component and step).
    pub fn inequality_constraints(&self) -> usize {
        self.derived.qp.inequality_rows()
    }

    /// Makes a share `probability` of the following solves fail on purpose, drawn from a
    /// seeded generator (the same seed gives the same failing cycles): on such a cycle the QP
    /// is not solved, the status is [`SolveStatus::NumericalError`] and the action comes from
    /// the fallback (the shifted previous plan, else `u_ref` clamped to the bounds), exactly as
    /// on a real failure. Injected failures count in [`solver_failures`](Self::solver_failures)
    /// and in [`injected_failures`](Self::injected_failures). `probability = 0` turns it off.
    ///
    /// # Errors
    /// [`ModelError::InvalidSetting`] unless `0 ≤ probability ≤ 1` (nothing changes).
    pub fn inject_solve_failures(&mut self, probability: f64, seed: u64) -> Result<(), ModelError> {
        if !(0.0..=1.0).contains(&probability) {
            return Err(ModelError::InvalidSetting {
                what: "solve failure probability",
                value: probability,
                reason: "must be in [0, 1]",
            });
        }
        self.injection = FailureInjection {
            draws: crate::rng::Draws::new(probability, seed),
            injected: 0,
        };
        Ok(())
    }

    /// Cycles whose QP the unconstrained shortcut solved without Clarabel (see
    /// [`LinearMpcBuilder::unconstrained_shortcut`]; always 0 when it is off).
    pub fn unconstrained_solves(&self) -> u64 {
        self.shortcut_solves
    }

    /// Solves failed on purpose by [`inject_solve_failures`](Self::inject_solve_failures).
    pub fn injected_failures(&self) -> u64 {
        self.injection.injected
    }

    /// Forgets the plan and the one-step prediction (e.g. after a discontinuity in the
    /// estimate); configuration and counters stay.
    pub fn reset(&mut self) {
        self.plan_steps = 0;
        self.plan_age = 0;
        self.predicted_valid = false;
        self.has_prediction = false;
        self.residual.iter_mut().for_each(|v| *v = 0.0);
    }

    fn resize_buffers(&mut self) {
        let (nx, nu, np) = (self.design.nx, self.design.nu, self.tuning.horizon);
        self.plan.resize(np * nu, 0.0);
        self.plan_steps = self.plan_steps.min(np);
        self.predicted.resize((np + 1) * nx, 0.0);
        self.predicted_valid = false;
    }

    /// The cost of the solved plan, from `x₀` and the QP's primal.
    fn plan_cost(&self, x0: &[f64], x_ref: &[f64], u_ref: &[f64]) -> f64 {
        let (nx, nu, np) = (self.design.nx, self.design.nu, self.tuning.horizon);
        let d = &self.derived;
        let z = self.derived.qp.primal();
        let w = nx + nu;
        let mut cost = quad_form_diff(&d.tuned.q, x0, x_ref, nx);
        for k in 0..np {
            let u = &z[k * w..k * w + nu];
            let x = &z[k * w + nu..(k + 1) * w];
            cost += quad_form_diff(&d.tuned.r, u, u_ref, nu);
            let weight = if k + 1 < np { &d.tuned.q } else { &d.tuned.p };
            cost += quad_form_diff(weight, x, x_ref, nx);
        }
        cost
    }
}

impl Controller for LinearMpc {
    fn state_dim(&self) -> usize {
        self.design.nx
    }

    fn reference_dim(&self) -> usize {
        self.design.nx + self.design.nu
    }

    fn action_dim(&self) -> usize {
        self.design.nu
    }

    fn compute(
        &mut self,
        estimate: &[f64],
        reference: &[f64],
        action: &mut [f64],
    ) -> ControlResult {
        let (nx, nu, np) = (self.design.nx, self.design.nu, self.tuning.horizon);
        self.check_compute_lengths(estimate, reference, action)?;
        InputError::check_finite("estimate", estimate)?;
        InputError::check_finite("reference", reference)?;
        let (x_ref, u_ref) = reference.split_at(nx);

        for i in 0..nx {
            self.tracking_error[i] = estimate[i] - x_ref[i];
            self.residual[i] = if self.has_prediction {
                estimate[i] - self.next_prediction[i]
            } else {
                0.0
            };
        }

        let (status, (time, iters)) = if self.injection.draw() {
            (SolveStatus::NumericalError, (0.0, 0))
        } else {
            let updated = self.derived.qp.set_cycle(estimate, x_ref, u_ref);
            let status = if updated {
                self.derived.qp.solve()
            } else {
                SolveStatus::NumericalError
            };
            self.shortcut_solves += u64::from(self.derived.qp.used_shortcut());
            (status, self.derived.qp.stats())
        };
        self.last_solve_time_s = time;
        self.last_iterations = iters;

        let (cost, active) = if status.is_solved() {
            let w = nx + nu;
            {
                let z = self.derived.qp.primal();
                let (lo, hi) = (
                    &self.derived.tuned.u_bounds.0,
                    &self.derived.tuned.u_bounds.1,
                );
                for k in 0..np {
                    clamp_into(
                        &mut self.plan[k * nu..(k + 1) * nu],
                        &z[k * w..k * w + nu],
                        lo,
                        hi,
                    );
                    self.predicted[(k + 1) * nx..(k + 2) * nx]
                        .copy_from_slice(&z[k * w + nu..(k + 1) * w]);
                }
            }
            self.predicted[..nx].copy_from_slice(estimate);
            self.predicted_valid = true;
            self.plan_steps = np;
            self.plan_age = 0;
            action.copy_from_slice(&self.plan[..nu]);
            (
                self.plan_cost(estimate, x_ref, u_ref),
                self.derived.qp.active_constraints(self.design.active_tol),
            )
        } else {
            self.failures += 1;
            self.predicted_valid = false;
            self.plan_age += 1;
            let (lo, hi) = (
                &self.derived.tuned.u_bounds.0,
                &self.derived.tuned.u_bounds.1,
            );
            if self.plan_steps > 0 && self.plan_age < self.plan_steps {
                let j = self.plan_age;
                clamp_into(action, &self.plan[j * nu..(j + 1) * nu], lo, hi);
            } else {
                self.plan_steps = 0;
                clamp_into(action, u_ref, lo, hi);
            }
            (f64::NAN, 0)
        };

        self.derived
            .tuned
            .model
            .step(estimate, action, &mut self.next_prediction);
        self.has_prediction = true;
        self.last_status = Some(status);
        self.last_cost = cost;
        self.last_active = active;
        self.cycles += 1;
        Ok(if status.is_solved() {
            ControlReport::from_solver(status, Some(cost), Some(active))
        } else {
            ControlReport::from_solver(status, None, None)
        })
    }

    fn optimizer_input_dim(&self) -> usize {
        2 * self.design.nx + 2
    }

    fn optimizer_inputs(&self, out: &mut [f64]) {
        let nx = self.design.nx;
        let values = self
            .tracking_error
            .iter()
            .chain(&self.residual)
            .copied()
            .chain([self.last_cost, f64::from(self.last_active)]);
        for (o, v) in out.iter_mut().zip(values.take(2 * nx + 2)) {
            *o = v;
        }
    }

    fn parameters(&self) -> &[ParameterSpec] {
        &self.design.specs
    }

    fn parameter_value(&self, parameter: Parameter) -> Option<f64> {
        if !self.design.specs.iter().any(|s| s.parameter == parameter) {
            return None;
        }
        let t = &self.tuning;
        match parameter {
            Parameter::PredictionHorizon => Some(t.horizon as f64),
            Parameter::InputBoundScale => Some(t.u_scale),
            Parameter::StateWeightScale => Some(t.q_scale),
            Parameter::InputWeightScale => Some(t.r_scale),
            Parameter::DragCoefficient => Some(t.drag),
            Parameter::SamplingTime => Some(t.ts),
            Parameter::ActuatorGain => Some(t.input_gain),
            Parameter::TubeMargin => Some(t.tube_margin),
            _ => None,
        }
    }

    fn apply(&mut self, adjustment: &Adjustment) -> Result<(), ControllerError> {
        let parameter = adjustment.parameter;
        let value = adjustment.value;
        let spec = self
            .design
            .specs
            .iter()
            .find(|s| s.parameter == parameter)
            .copied()
            .ok_or(ControllerError::UnsupportedParameter(parameter))?;
        if !value.is_finite() || value < spec.min || value > spec.max {
            return Err(ControllerError::OutOfBounds {
                parameter,
                value,
                min: spec.min,
                max: spec.max,
            });
        }
        let mut t = self.tuning;
        match parameter {
            Parameter::PredictionHorizon => t.horizon = value.round() as usize,
            Parameter::InputBoundScale => t.u_scale = value,
            Parameter::StateWeightScale => t.q_scale = value,
            Parameter::InputWeightScale => t.r_scale = value,
            Parameter::DragCoefficient => t.drag = value,
            Parameter::SamplingTime => t.ts = value,
            Parameter::ActuatorGain => t.input_gain = value,
            Parameter::TubeMargin => t.tube_margin = value,
            _ => return Err(ControllerError::UnsupportedParameter(parameter)),
        }
        if t == self.tuning {
            return Ok(());
        }
        let failed = ControllerError::RebuildFailed { parameter, value };
        if parameter == Parameter::InputBoundScale {
            // Only `b` changes: update in place (a full rebuild below if Clarabel refuses).
            let (lo, hi) = scaled_input_bounds(&self.design, t.u_scale);
            if lo.iter().chain(&hi).any(|v| !v.is_finite()) {
                return Err(failed);
            }
            if self.derived.qp.set_input_bounds(&lo, &hi).is_ok() {
                self.derived.tuned.u_bounds = (lo, hi);
                self.tuning = t;
                return Ok(());
            }
        }
        if parameter == Parameter::TubeMargin {
            // Only the state-bound rows of `b` change: in place, as for the input bounds.
            if let (Some(lo), Some(hi)) = tightened_state_bounds(&self.design, t.tube_margin) {
                if self.derived.qp.set_state_bounds(&lo, &hi).is_ok() {
                    self.tuning = t;
                    return Ok(());
                }
            }
        }
        let derived = derive(&self.design, &t).map_err(|_| failed)?;
        let horizon_changed = t.horizon != self.tuning.horizon;
        self.derived = derived;
        self.tuning = t;
        if horizon_changed {
            self.resize_buffers();
        }
        Ok(())
    }
}

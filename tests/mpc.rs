//! Linear MPC: discretisation, Riccati terminal cost, QP solutions, fallback and adjustments.
#![cfg(feature = "mpc")]

mod common;

use infotwin::mpc::{
    dare, expm, ContinuousModel, LinearModel, LinearMpc, LinearMpcBuilder, ModelError,
    RiccatiSettings, TerminalCost,
};
use infotwin::traits::{
    Adjustment, Controller, ControllerError, InputError, Parameter, ParameterSpec, SolveStatus,
};

// ------------------------------------------------ allocation counter (this thread only)

struct Counting;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised
// thread-local `Cell` without destructor, so touching it does not allocate.
unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(std::cell::Cell::get)
}

const TS: f64 = 0.1;

fn double_integrator(ts: f64) -> LinearModel {
    LinearModel::new(2, 1, &[1.0, ts, 0.0, 1.0], &[0.5 * ts * ts, ts], ts).unwrap()
}

/// An envelope without a rate limit.
fn spec(parameter: Parameter, nominal: f64, min: f64, max: f64) -> ParameterSpec {
    ParameterSpec::new(parameter, nominal, min, max, f64::INFINITY)
}

fn assert_close(a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * y.abs().max(1.0),
            "index {i}: {x} vs {y} (tol {tol})\n{a:?}\n{b:?}"
        );
    }
}

// ---------------------------------------------------------------- discretisation

#[test]
fn zoh_of_double_integrator_matches_closed_form() {
    let g = -9.81;
    let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0])
        .unwrap()
        .with_affine(&[0.0, g])
        .unwrap();
    for &t in &[0.01, 0.1, 0.5, 2.0] {
        let m = cm.discretize(t).unwrap();
        assert_close(m.a(), &[1.0, t, 0.0, 1.0], 1e-14);
        assert_close(m.b(), &[0.5 * t * t, t], 1e-14);
        assert_close(m.d(), &[0.5 * g * t * t, g * t], 1e-13);
        assert_eq!(m.sampling_time_s(), t);
    }
}

#[test]
fn zoh_with_drag_matches_closed_form() {
    // ṗ = v, v̇ = −c v + u
    let c = 0.7;
    let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0])
        .unwrap()
        .with_drag_sensitivity(&[0.0, 0.0, 0.0, -1.0], c)
        .unwrap();
    let t = 0.3;
    let m = cm.discretize(t).unwrap();
    let e = (-c * t).exp();
    let phi = (1.0 - e) / c;
    assert_close(m.a(), &[1.0, phi, 0.0, e], 1e-13);
    assert_close(m.b(), &[(t - phi) / c, phi], 1e-13);
    // changing the coefficient changes the model
    let m2 = cm.clone().with_drag(0.0).unwrap().discretize(t).unwrap();
    assert_close(m2.a(), &[1.0, t, 0.0, 1.0], 1e-14);
}

#[test]
fn expm_of_nilpotent_and_diagonal() {
    let e = expm(&[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 3).unwrap();
    assert_close(&e, &[1.0, 1.0, 0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0], 1e-14);
    let e = expm(&[-3.0, 0.0, 0.0, 12.0], 2).unwrap();
    assert_close(&e, &[(-3.0f64).exp(), 0.0, 0.0, 12.0f64.exp()], 1e-12);
}

#[test]
fn model_validation() {
    assert!(matches!(
        LinearModel::new(2, 1, &[1.0, 0.0, 0.0], &[0.0, 1.0], 0.1),
        Err(ModelError::DimensionMismatch { what: "A", .. })
    ));
    assert!(matches!(
        LinearModel::new(1, 1, &[f64::NAN], &[1.0], 0.1),
        Err(ModelError::NonFinite {
            what: "A",
            index: 0
        })
    ));
    assert_eq!(
        LinearModel::new(1, 1, &[1.0], &[1.0], 0.0),
        Err(ModelError::InvalidSamplingTime(0.0))
    );
    assert!(matches!(
        LinearModel::new(0, 1, &[], &[], 0.1),
        Err(ModelError::EmptyDimension { .. })
    ));
    let cm = ContinuousModel::new(1, 1, &[0.0], &[1.0]).unwrap();
    assert!(cm.discretize(-1.0).is_err());
    assert!(matches!(
        ContinuousModel::new(1, 1, &[1e6], &[1.0])
            .unwrap()
            .discretize(1.0),
        Err(ModelError::DiscretizationFailed)
    ));
}

// ---------------------------------------------------------------- Riccati / LQR

#[test]
fn dare_scalar_closed_form() {
    // x⁺ = a x + b u: b²P² + (r(1 − a²) − q b²) P − q r = 0
    let (a, b, q, r) = (1.2, 0.5, 1.0, 0.1);
    let s = dare(&[a], &[b], &[q], &[r], 1, 1, &RiccatiSettings::default()).unwrap();
    let bb = r * (1.0 - a * a) - q * b * b;
    let p = (-bb + (bb * bb + 4.0 * b * b * q * r).sqrt()) / (2.0 * b * b);
    assert!((s.p[0] - p).abs() < 1e-10 * p);
    assert!((s.k[0] - p * b * a / (r + p * b * b)).abs() < 1e-10);
    assert!(s.closed_loop_spectral_radius < 1.0);
}

#[test]
fn dare_rejects_unstabilizable() {
    // unstable mode not reachable by u
    let r = dare(
        &[1.5, 0.0, 0.0, 0.5],
        &[0.0, 1.0],
        &[1.0, 0.0, 0.0, 1.0],
        &[1.0],
        2,
        1,
        &RiccatiSettings::default(),
    );
    assert!(
        matches!(r, Err(ModelError::RiccatiNotConverged { .. })),
        "{r:?}"
    );
}

#[test]
fn unconstrained_mpc_equals_lqr() {
    let q = [1.0, 0.5];
    let r = [0.1];
    let model = double_integrator(TS);
    let ric = dare(
        model.a(),
        model.b(),
        &[1.0, 0.0, 0.0, 0.5],
        &r,
        2,
        1,
        &RiccatiSettings::default(),
    )
    .unwrap();
    for &np in &[1usize, 10] {
        let mut mpc = LinearMpc::builder(model.clone())
            .horizon(np)
            .state_weight(&q)
            .input_weight(&r)
            .input_bounds(&[-1e4], &[1e4])
            .build()
            .unwrap();
        assert_close(mpc.lqr_gain().unwrap(), &ric.k, 1e-12);
        for x0 in [[1.0, 0.0], [-2.0, 0.5], [0.3, -1.7], [10.0, 3.0]] {
            let mut u = [0.0];
            let rep = mpc.compute(&x0, &[0.0; 3], &mut u).unwrap();
            assert_eq!(rep.status, Some(SolveStatus::Solved));
            let lqr = -(ric.k[0] * x0[0] + ric.k[1] * x0[1]);
            assert!(
                (u[0] - lqr).abs() < 1e-6,
                "Np={np} x0={x0:?}: {} vs {lqr}",
                u[0]
            );
            assert_eq!(rep.active_constraints, Some(0));
            // the optimal cost of the unconstrained problem is x0ᵀ P x0
            let p = &ric.p;
            let v = x0[0] * (p[0] * x0[0] + p[1] * x0[1]) + x0[1] * (p[2] * x0[0] + p[3] * x0[1]);
            assert!(
                (rep.cost.unwrap() - v).abs() < 1e-6 * v.max(1.0),
                "{:?} vs {v}",
                rep.cost
            );
        }
    }
}

#[test]
fn tracking_a_reference_is_lqr_about_it() {
    let mut mpc = di_builder(5, 1e4).build().unwrap();
    let k = mpc.lqr_gain().unwrap().to_vec();
    let mut u = [0.0];
    // x_ref = (3, 0) is an equilibrium with u_ref = 0
    mpc.compute(&[1.0, 0.2], &[3.0, 0.0, 0.0], &mut u).unwrap();
    let lqr = -(k[0] * (1.0 - 3.0) + k[1] * 0.2);
    assert!((u[0] - lqr).abs() < 1e-6);
}

#[test]
fn affine_term_shifts_the_equilibrium() {
    // x⁺ = x + u + 0.5: equilibrium at u_ref = −0.5; about it the MPC is the LQR
    let model = LinearModel::new(1, 1, &[1.0], &[1.0], 1.0)
        .unwrap()
        .with_affine(&[0.5])
        .unwrap();
    let mut mpc = LinearMpc::builder(model)
        .horizon(3)
        .input_bounds(&[-100.0], &[100.0])
        .build()
        .unwrap();
    let k = mpc.lqr_gain().unwrap()[0];
    let mut u = [0.0];
    mpc.compute(&[2.0], &[0.0, -0.5], &mut u).unwrap();
    assert!(
        (u[0] - (-0.5 - k * 2.0)).abs() < 1e-6,
        "{} vs {}",
        u[0],
        -0.5 - k * 2.0
    );
    let traj = mpc.predicted_trajectory().unwrap();
    assert!((traj[1] - (2.0 + u[0] + 0.5)).abs() < 1e-7);
}

// ---------------------------------------------------------------- constrained solutions

#[test]
fn input_bounds_hold_in_closed_loop() {
    let model = double_integrator(TS);
    let mut mpc = LinearMpc::builder(model.clone())
        .horizon(10)
        .state_weight(&[1.0, 1.0])
        .input_weight(&[0.01])
        .input_bounds(&[-1.0], &[0.5])
        .build()
        .unwrap();
    for x0 in [[20.0, 5.0], [-15.0, -3.0]] {
        mpc.reset();
        let mut x = x0;
        let mut saturated = 0;
        for _ in 0..40 {
            let mut u = [0.0];
            let rep = mpc.compute(&x, &[0.0; 3], &mut u).unwrap();
            assert!(rep.action_is_solution(), "{rep:?}");
            assert!((-1.0..=0.5).contains(&u[0]), "u = {}", u[0]);
            if rep.active_constraints.unwrap() > 0 {
                saturated += 1;
            }
            let plan = mpc.planned_inputs().unwrap();
            assert!(plan.iter().all(|v| (-1.0..=0.5).contains(v)));
            let mut next = [0.0; 2];
            model.step(&x, &u, &mut next);
            x = next;
        }
        assert!(
            saturated > 0,
            "large initial states must saturate the input"
        );
    }
    assert_eq!(mpc.solver_failures(), 0);
}

/// Scalar x⁺ = a x + b u, Np = 1, terminal P from the scalar Riccati equation.
fn scalar_case(x_lo: f64, x_hi: f64, u_max: f64) -> (LinearMpc, f64) {
    let (a, b, q, r) = (1.2, 0.5, 1.0, 0.1);
    let model = LinearModel::new(1, 1, &[a], &[b], 1.0).unwrap();
    let bb = r * (1.0 - a * a) - q * b * b;
    let p = (-bb + (bb * bb + 4.0 * b * b * q * r).sqrt()) / (2.0 * b * b);
    let mpc = LinearMpc::builder(model)
        .horizon(1)
        .state_weight(&[q])
        .input_weight(&[r])
        .input_bounds(&[-u_max], &[u_max])
        .state_bounds(&[x_lo], &[x_hi])
        .build()
        .unwrap();
    (mpc, p)
}

#[test]
fn analytic_qp_with_active_input_bound() {
    let (a, b, q, r) = (1.2, 0.5, 1.0, 0.1);
    let (mut mpc, p) = scalar_case(f64::NEG_INFINITY, f64::INFINITY, 1.0);
    let x0 = 5.0;
    // unconstrained optimum −P b a x0 / (r + P b²) ≈ −10 ⇒ the bound u = −1 is active
    let unconstrained = -p * b * a * x0 / (r + p * b * b);
    assert!(unconstrained < -1.0);
    let mut u = [0.0];
    let rep = mpc.compute(&[x0], &[0.0, 0.0], &mut u).unwrap();
    assert_eq!(rep.status, Some(SolveStatus::Solved));
    assert!((u[0] + 1.0).abs() < 1e-7, "{}", u[0]);
    let x1 = a * x0 - b;
    let cost = q * x0 * x0 + r + p * x1 * x1;
    assert!(
        (rep.cost.unwrap() - cost).abs() < 1e-6 * cost,
        "{:?} vs {cost}",
        rep.cost
    );
    assert_eq!(rep.active_constraints, Some(1));
    assert_close(mpc.predicted_trajectory().unwrap(), &[x0, x1], 1e-7);

    // small x0: interior solution
    mpc.compute(&[0.1], &[0.0, 0.0], &mut u).unwrap();
    assert!((u[0] + p * b * a * 0.1 / (r + p * b * b)).abs() < 1e-7);
    assert_eq!(mpc.last_active_constraints(), 0);
}

#[test]
fn analytic_qp_with_active_state_bound() {
    let (a, b) = (1.2, 0.5);
    let (mut mpc, p) = scalar_case(-100.0, 2.0, 100.0);
    // reference x = 10 pulls x1 above the bound 2 ⇒ x1 = 2, u = (2 − a x0)/b
    let x0 = 1.0;
    let unconstrained = p * b * (10.0 - a * x0) / (0.1 + p * b * b);
    assert!(a * x0 + b * unconstrained > 2.0);
    let mut u = [0.0];
    let rep = mpc.compute(&[x0], &[10.0, 0.0], &mut u).unwrap();
    assert_eq!(rep.status, Some(SolveStatus::Solved));
    assert!((u[0] - (2.0 - a * x0) / b).abs() < 1e-6, "{}", u[0]);
    assert_eq!(rep.active_constraints, Some(1));
    assert_eq!(mpc.inequality_constraints(), 4);
}

// ---------------------------------------------------------------- failures and fallback

/// The double integrator over `horizon` steps with `|u| ≤ u_max`.
fn di_builder(horizon: usize, u_max: f64) -> LinearMpcBuilder {
    LinearMpc::builder(double_integrator(TS))
        .horizon(horizon)
        .input_bounds(&[-u_max], &[u_max])
}

/// The double integrator over 10 steps, `|u| ≤ 1`, `x₁ ≤ 10`, `|x₂| ≤ 5`.
fn bounded_double_integrator() -> LinearMpc {
    di_builder(10, 1.0)
        .state_bounds(&[f64::NEG_INFINITY, -5.0], &[10.0, 5.0])
        .build()
        .unwrap()
}

#[test]
fn infeasible_state_bounds_fall_back_safely() {
    let mut mpc = bounded_double_integrator();
    let mut u = [0.0];

    // no plan yet: fallback is u_ref clamped into the bounds
    let rep = mpc.compute(&[50.0, 0.0], &[0.0, 0.0, 3.0], &mut u).unwrap();
    assert_eq!(rep.status, Some(SolveStatus::Infeasible));
    assert_eq!(u, [1.0]);
    // a failed solve reports no cost and no active set (no NaN stand-ins)
    assert_eq!((rep.cost, rep.active_constraints), (None, None));
    assert_eq!(mpc.solver_failures(), 1);
    assert!(mpc.predicted_trajectory().is_none());
    let mut s = vec![0.0; mpc.optimizer_input_dim()];
    mpc.optimizer_inputs(&mut s);
    assert!(s[4].is_nan());

    // a feasible cycle gives a plan …
    let rep = mpc.compute(&[0.0, 0.0], &[5.0, 0.0, 0.0], &mut u).unwrap();
    assert!(rep.action_is_solution());
    let plan = mpc.planned_inputs().unwrap().to_vec();
    assert_eq!(plan.len(), 10);
    // … which is shifted on the next failures
    for (j, &expected) in plan.iter().enumerate().skip(1) {
        let rep = mpc.compute(&[50.0, 0.0], &[0.0, 0.0, 0.0], &mut u).unwrap();
        assert_eq!(rep.status, Some(SolveStatus::Infeasible));
        assert_eq!(u[0], expected, "step {j}");
    }
    // exhausted: fallback again
    mpc.compute(&[50.0, 0.0], &[0.0, 0.0, -7.0], &mut u)
        .unwrap();
    assert_eq!(u, [-1.0]);
    assert_eq!(mpc.solver_failures(), 11);
    assert_eq!(mpc.last_status(), Some(SolveStatus::Infeasible));
}

#[test]
fn iteration_limit_is_reported() {
    let mut mpc = di_builder(10, 1.0).max_iterations(1).build().unwrap();
    let mut u = [0.0];
    let rep = mpc.compute(&[3.0, 1.0], &[0.0, 0.0, 0.5], &mut u).unwrap();
    assert_eq!(rep.status, Some(SolveStatus::IterationLimit));
    assert_eq!(u, [0.5]);
}

#[test]
fn time_limit_is_reported() {
    let mut mpc = di_builder(10, 1.0)
        .time_limit_s(Some(1e-12))
        .build()
        .unwrap();
    let mut u = [0.0];
    let rep = mpc.compute(&[3.0, 1.0], &[0.0, 0.0, -4.0], &mut u).unwrap();
    assert_eq!(rep.status, Some(SolveStatus::TimeLimit));
    assert_eq!(u, [-1.0]);
    assert_eq!(mpc.solver_failures(), 1);
}

#[test]
fn extreme_finite_inputs_do_not_panic() {
    let mut mpc = di_builder(5, 1.0)
        .state_bounds(&[-10.0, -10.0], &[10.0, 10.0])
        .build()
        .unwrap();
    let mut u = [0.0];
    for x in [
        [1e300, -1e300],
        [f64::MAX, f64::MAX],
        [1e150, 0.0],
        [1e-300, 0.0],
    ] {
        for r in [[0.0, 0.0, 0.0], [f64::MAX, 0.0, -f64::MAX]] {
            let rep = mpc.compute(&x, &r, &mut u).unwrap();
            assert!(
                (-1.0..=1.0).contains(&u[0]),
                "{x:?} {r:?}: {rep:?} u = {}",
                u[0]
            );
        }
    }
    // and it recovers
    let rep = mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert!(rep.action_is_solution());
}

#[test]
fn bad_inputs_are_errors_and_change_nothing() {
    let mut mpc = LinearMpc::builder(double_integrator(TS))
        .input_bounds(&[-1.0], &[1.0])
        .build()
        .unwrap();
    let mut u = [42.0];
    assert_eq!(
        mpc.compute(&[f64::NAN, 0.0], &[0.0; 3], &mut u),
        Err(ControllerError::Input(InputError::NonFinite {
            what: "estimate",
            index: 0
        }))
    );
    assert_eq!(
        mpc.compute(&[0.0, 0.0], &[0.0, f64::INFINITY, 0.0], &mut u),
        Err(ControllerError::Input(InputError::NonFinite {
            what: "reference",
            index: 1
        }))
    );
    assert!(matches!(
        mpc.compute(&[0.0], &[0.0; 3], &mut u),
        Err(ControllerError::Input(InputError::DimensionMismatch {
            what: "estimate",
            ..
        }))
    ));
    assert!(matches!(
        mpc.compute(&[0.0; 2], &[0.0; 2], &mut u),
        Err(ControllerError::Input(InputError::DimensionMismatch {
            what: "reference",
            ..
        }))
    ));
    assert_eq!(u, [42.0]);
    assert_eq!(mpc.cycles(), 0);
    assert_eq!(mpc.last_status(), None);
}

// ---------------------------------------------------------------- what the twin watches

#[test]
fn optimizer_inputs_layout() {
    let model = double_integrator(TS);
    let mut mpc = LinearMpc::builder(model.clone())
        .input_bounds(&[-1.0], &[1.0])
        .build()
        .unwrap();
    assert_eq!(mpc.state_dim(), 2);
    assert_eq!(mpc.reference_dim(), 3);
    assert_eq!(mpc.action_dim(), 1);
    assert_eq!(mpc.optimizer_input_dim(), 6);
    let reference = [1.0, 0.0, 0.0];
    let x0 = [3.0, -1.0];
    let mut u = [0.0];
    let rep = mpc.compute(&x0, &reference, &mut u).unwrap();
    let mut s = [0.0; 6];
    mpc.optimizer_inputs(&mut s);
    assert_eq!(&s[..4], &[2.0, -1.0, 0.0, 0.0]);
    assert_eq!(Some(s[4]), rep.cost);
    assert_eq!(Some(s[5]), rep.active_constraints.map(f64::from));
    assert_eq!(s[4], mpc.last_cost());

    // second cycle: residual against A x0 + B u
    let mut pred = [0.0; 2];
    model.step(&x0, &u, &mut pred);
    let x1 = [pred[0] + 0.01, pred[1] - 0.02];
    mpc.compute(&x1, &reference, &mut u).unwrap();
    mpc.optimizer_inputs(&mut s);
    assert!((s[2] - 0.01).abs() < 1e-12 && (s[3] + 0.02).abs() < 1e-12);
    let traj = mpc.predicted_trajectory().unwrap();
    assert_eq!(traj.len(), 21 * 2);
    assert_eq!(&traj[..2], &x1);
}

/// At most one allocation per `compute` call, each call measured: Clarabel 0.11 makes one
/// small allocation per solve (it clears and refills a nested map of its internal timers).
/// `compute`'s own code around the solve allocates nothing: measured on cycles whose solve is
/// skipped (injected failures, which take the fallback path). That the one allocation of a
/// solved cycle is Clarabel's is not separated here.
#[test]
fn compute_allocates_at_most_once_per_solve() {
    let mut mpc = bounded_double_integrator();
    let mut u = [0.0];
    mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u).unwrap();
    let mut per_call = Vec::with_capacity(50);
    let mut statuses = Vec::with_capacity(50);
    for k in 0..50 {
        let x = if k % 10 == 9 {
            [50.0, 0.0]
        } else {
            [1.0 + 0.1 * k as f64, 0.0]
        };
        let before = allocations();
        let rep = mpc.compute(&x, &[0.0; 3], &mut u).unwrap();
        per_call.push(allocations() - before);
        statuses.push(rep.status.unwrap());
    }
    println!("allocations per compute call: {per_call:?}");
    // solved and infeasible cycles both call the solver
    assert!(statuses.iter().any(|s| s.is_solved()));
    assert!(statuses.contains(&SolveStatus::Infeasible));
    for (k, &n) in per_call.iter().enumerate() {
        assert!(n <= 1, "call {k} ({:?}): {n} allocations", statuses[k]);
    }

    // the solve skipped: compute's own work (residual, fallback, prediction, report)
    mpc.inject_solve_failures(1.0, 7).unwrap();
    for k in 0..20 {
        let before = allocations();
        let rep = mpc
            .compute(&[1.0 + 0.1 * k as f64, 0.0], &[0.0; 3], &mut u)
            .unwrap();
        let n = allocations() - before;
        assert_eq!(rep.status, Some(SolveStatus::NumericalError));
        assert_eq!(n, 0, "call {k} without a solve: {n} allocations");
    }
    assert_eq!(mpc.injected_failures(), 20);
}

#[test]
fn shortcut_cycles_do_not_allocate() {
    let mut mpc = di_builder(20, 1.0)
        .unconstrained_shortcut(true)
        .build()
        .unwrap();
    let mut u = [0.0];
    mpc.compute(&[0.1, 0.0], &[0.0; 3], &mut u).unwrap();
    for k in 0..30 {
        let before = allocations();
        let settled = mpc.unconstrained_solves();
        mpc.compute(&[0.1 + 0.01 * k as f64, 0.0], &[0.0; 3], &mut u)
            .unwrap();
        let n = allocations() - before;
        assert_eq!(mpc.unconstrained_solves(), settled + 1, "call {k}");
        assert_eq!(n, 0, "call {k}: {n} allocations");
    }
}

// ---------------------------------------------------------------- adjustments

fn adjustable() -> LinearMpcBuilder {
    let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0])
        .unwrap()
        .with_drag_sensitivity(&[0.0, 0.0, 0.0, -1.0], 0.2)
        .unwrap();
    LinearMpc::builder_continuous(cm, TS)
        .horizon(20)
        .input_bounds(&[-1.0], &[3.0])
        .parameter(spec(Parameter::PredictionHorizon, 20.0, 5.0, 30.0))
        .parameter(spec(Parameter::SamplingTime, TS, 0.02, 0.2))
        .parameter(spec(Parameter::DragCoefficient, 0.2, 0.0, 1.0))
        .parameter(spec(Parameter::InputBoundScale, 1.0, 0.25, 2.0))
        .parameter(spec(Parameter::StateWeightScale, 1.0, 0.1, 10.0))
        .parameter(spec(Parameter::InputWeightScale, 1.0, 0.1, 10.0))
}

fn adj(parameter: Parameter, value: f64) -> Adjustment {
    Adjustment { parameter, value }
}

#[test]
fn out_of_bounds_adjustment_is_refused_and_changes_nothing() {
    let mut mpc = adjustable().build().unwrap();
    let a_before = mpc.model().a().to_vec();
    for (p, v) in [
        (Parameter::PredictionHorizon, 50.0),
        (Parameter::PredictionHorizon, f64::NAN),
        (Parameter::SamplingTime, 0.5),
        (Parameter::DragCoefficient, -0.1),
        (Parameter::InputBoundScale, 0.0),
    ] {
        let e = mpc.apply(&adj(p, v)).unwrap_err();
        assert!(
            matches!(e, ControllerError::OutOfBounds { parameter, .. } if parameter == p),
            "{e:?}"
        );
    }
    assert_eq!(
        mpc.apply(&adj(Parameter::EstimatorNoiseScale, 1.0)),
        Err(ControllerError::UnsupportedParameter(
            Parameter::EstimatorNoiseScale
        ))
    );
    assert_eq!(mpc.horizon(), 20);
    assert_eq!(mpc.sampling_time_s(), TS);
    assert_eq!(mpc.drag_coefficient(), Some(0.2));
    assert_eq!(mpc.model().a(), &a_before[..]);
    assert_eq!(
        mpc.parameter_value(Parameter::PredictionHorizon),
        Some(20.0)
    );
    assert_eq!(mpc.parameter_value(Parameter::InputBoundScale), Some(1.0));
    assert_eq!(mpc.parameters().len(), 6);
}

#[test]
fn horizon_change_takes_effect() {
    let mut mpc = adjustable().build().unwrap();
    let mut u = [0.0];
    mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert_eq!(mpc.planned_inputs().unwrap().len(), 20);
    mpc.apply(&adj(Parameter::PredictionHorizon, 7.4)).unwrap();
    assert_eq!(mpc.horizon(), 7);
    assert_eq!(mpc.parameter_value(Parameter::PredictionHorizon), Some(7.0));
    let rep = mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert!(rep.action_is_solution());
    assert_eq!(mpc.planned_inputs().unwrap().len(), 7);
    assert_eq!(mpc.predicted_trajectory().unwrap().len(), 8 * 2);
    mpc.apply(&adj(Parameter::PredictionHorizon, 30.0)).unwrap();
    mpc.compute(&[1.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert_eq!(mpc.planned_inputs().unwrap().len(), 30);
}

#[test]
fn sampling_time_and_drag_changes_rediscretise() {
    let mut mpc = adjustable().build().unwrap();
    let p_before = mpc.terminal_weight().to_vec();
    mpc.apply(&adj(Parameter::SamplingTime, 0.05)).unwrap();
    let (c, t) = (0.2_f64, 0.05_f64);
    let e = (-c * t).exp();
    assert_close(mpc.model().a(), &[1.0, (1.0 - e) / c, 0.0, e], 1e-13);
    assert_eq!(mpc.model().sampling_time_s(), 0.05);
    assert_eq!(mpc.sampling_time_s(), 0.05);
    assert_ne!(mpc.terminal_weight(), &p_before[..]);

    mpc.apply(&adj(Parameter::DragCoefficient, 0.9)).unwrap();
    let e = (-0.9_f64 * t).exp();
    assert_close(mpc.model().a(), &[1.0, (1.0 - e) / 0.9, 0.0, e], 1e-13);
    assert_eq!(mpc.drag_coefficient(), Some(0.9));
    let mut u = [0.0];
    assert!(mpc
        .compute(&[1.0, 0.0], &[0.0; 3], &mut u)
        .unwrap()
        .action_is_solution());
}

#[test]
fn failed_rebuild_leaves_the_controller_unchanged() {
    // ẋ = 400 x + u: fine at Ts = 0.01 s, e^(400·2) overflows at Ts = 2 s
    let cm = ContinuousModel::new(1, 1, &[400.0], &[1.0]).unwrap();
    let mut mpc = LinearMpc::builder_continuous(cm, 0.01)
        .horizon(5)
        .input_bounds(&[-1e3], &[1e3])
        .parameter(spec(Parameter::SamplingTime, 0.01, 0.001, 2.0))
        .build()
        .unwrap();
    let a = mpc.model().a().to_vec();
    assert_eq!(
        mpc.apply(&adj(Parameter::SamplingTime, 2.0)),
        Err(ControllerError::RebuildFailed {
            parameter: Parameter::SamplingTime,
            value: 2.0
        })
    );
    assert_eq!(mpc.sampling_time_s(), 0.01);
    assert_eq!(mpc.model().a(), &a[..]);
    let mut u = [0.0];
    assert!(mpc
        .compute(&[0.1], &[0.0, 0.0], &mut u)
        .unwrap()
        .action_is_solution());
}

#[test]
fn bound_scale_is_about_the_midpoint() {
    let mut mpc = adjustable().build().unwrap();
    mpc.apply(&adj(Parameter::InputBoundScale, 0.5)).unwrap();
    let (lo, hi) = mpc.input_bounds();
    assert_eq!((lo[0], hi[0]), (0.0, 2.0));
    let mut u = [0.0];
    // far above the reference: wants to brake hard, limited by the scaled lower bound 0
    mpc.compute(&[10.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert!(u[0].abs() < 1e-7, "{}", u[0]);
    mpc.apply(&adj(Parameter::InputBoundScale, 2.0)).unwrap();
    let (lo, hi) = mpc.input_bounds();
    assert_eq!((lo[0], hi[0]), (-3.0, 5.0));
    mpc.compute(&[10.0, 0.0], &[0.0; 3], &mut u).unwrap();
    assert!((u[0] + 3.0).abs() < 1e-7, "{}", u[0]);
}

#[test]
fn weight_scales_rebuild_the_terminal_cost() {
    let mut mpc = adjustable().build().unwrap();
    let p1 = mpc.terminal_weight().to_vec();
    mpc.apply(&adj(Parameter::StateWeightScale, 4.0)).unwrap();
    mpc.apply(&adj(Parameter::InputWeightScale, 4.0)).unwrap();
    // P(sQ, sR) = s·P(Q, R)
    let scaled: Vec<f64> = p1.iter().map(|v| 4.0 * v).collect();
    assert_close(mpc.terminal_weight(), &scaled, 1e-9);
    assert_eq!(mpc.state_weight()[0], 4.0);
    assert_eq!(mpc.input_weight()[0], 4.0);
}

#[test]
fn parameter_specs_are_validated_at_build() {
    let base = || {
        LinearMpc::builder(double_integrator(TS))
            .input_bounds(&[-1.0], &[1.0])
            .horizon(10)
    };
    assert_eq!(
        base()
            .parameter(spec(Parameter::SamplingTime, TS, 0.05, 0.2))
            .build()
            .unwrap_err(),
        ModelError::UnsupportedParameter(Parameter::SamplingTime)
    );
    assert_eq!(
        base()
            .parameter(spec(Parameter::DragCoefficient, 0.0, 0.0, 1.0))
            .build()
            .unwrap_err(),
        ModelError::UnsupportedParameter(Parameter::DragCoefficient)
    );
    for bad in [
        spec(Parameter::PredictionHorizon, 20.0, 15.0, 30.0), // configured 10 outside
        spec(Parameter::PredictionHorizon, 10.0, 0.0, 30.0),  // min < 1
        spec(Parameter::InputBoundScale, 1.0, 2.0, 1.0),      // min > max
        spec(Parameter::InputBoundScale, 1.0, 0.0, 2.0),      // zero scale
        spec(Parameter::StateWeightScale, 1.0, 0.5, f64::INFINITY),
    ] {
        assert!(
            matches!(
                base().parameter(bad).build(),
                Err(ModelError::InvalidParameterSpec { .. })
            ),
            "{bad:?}"
        );
    }
    let twice = base()
        .parameter(spec(Parameter::InputBoundScale, 1.0, 0.5, 2.0))
        .parameter(spec(Parameter::InputBoundScale, 1.0, 0.5, 2.0))
        .build();
    assert!(matches!(
        twice,
        Err(ModelError::InvalidParameterSpec { .. })
    ));
}

#[test]
fn builder_validation() {
    let m = || double_integrator(TS);
    assert!(matches!(
        LinearMpc::builder(m()).build(),
        Err(ModelError::InvalidSetting { .. })
    ));
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[1.0], &[-1.0])
            .build(),
        Err(ModelError::InvertedBounds { .. })
    ));
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[f64::INFINITY])
            .build(),
        Err(ModelError::NonFinite { .. })
    ));
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[1.0])
            .state_weight(&[1.0, 2.0, 3.0, 1.0])
            .build(),
        Err(ModelError::NotSymmetric { what: "Q" })
    ));
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[1.0])
            .state_weight(&[1.0, -1.0])
            .build(),
        Err(ModelError::NotPositiveSemidefinite { what: "Q" })
    ));
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[1.0])
            .input_weight(&[0.0])
            .build(),
        Err(ModelError::NotPositiveDefinite { what: "R" })
    ));
    assert_eq!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[1.0])
            .horizon(0)
            .build()
            .unwrap_err(),
        ModelError::InvalidHorizon(0)
    );
    assert!(matches!(
        LinearMpc::builder(m())
            .input_bounds(&[-1.0], &[1.0])
            .state_bounds(&[1.0, 0.0], &[0.0, 1.0])
            .build(),
        Err(ModelError::InvertedBounds { .. })
    ));
    // full weights and a fixed terminal matrix are accepted
    let mpc = LinearMpc::builder(m())
        .input_bounds(&[-1.0], &[1.0])
        .state_weight(&[2.0, 0.5, 0.5, 1.0])
        .terminal_cost(TerminalCost::Matrix(vec![5.0, 0.0, 0.0, 5.0]))
        .build()
        .unwrap();
    assert!(mpc.lqr_gain().is_none());
    assert_eq!(mpc.terminal_weight(), &[5.0, 0.0, 0.0, 5.0]);
}

#[test]
fn injected_solve_failures_take_the_fallback_and_are_reproducible() {
    let build = || {
        LinearMpc::builder(double_integrator(TS))
            .horizon(10)
            .input_bounds(&[-1.0], &[1.0])
            .build()
            .unwrap()
    };
    let mut mpc = build();
    for bad in [-0.01, 1.01, f64::NAN] {
        assert!(mpc.inject_solve_failures(bad, 1).is_err());
    }
    mpc.inject_solve_failures(0.3, 42).unwrap();
    let mut twin = build();
    twin.inject_solve_failures(0.3, 42).unwrap();
    let mut u = [0.0];
    let mut v = [0.0];
    let mut statuses = Vec::new();
    // the plan of the last solved cycle and the failures in a row since, kept by the test
    let mut last_plan: Option<Vec<f64>> = None;
    let mut in_a_row = 0;
    let (mut from_plan, mut exhausted) = (0, 0);
    for k in 0..1000 {
        let x = [(k as f64 * 0.01).sin(), 0.0];
        let rep = mpc.compute(&x, &[0.0, 0.0, 0.0], &mut u).unwrap();
        twin.compute(&x, &[0.0, 0.0, 0.0], &mut v).unwrap();
        assert_eq!(u, v, "same seed, same actions");
        if rep.action_is_solution() {
            let plan = mpc.planned_inputs().unwrap().to_vec();
            assert_eq!(plan.len(), 10);
            assert_eq!(
                u[0], plan[0],
                "cycle {k}: a solved cycle applies the plan's first move"
            );
            last_plan = Some(plan);
            in_a_row = 0;
        } else {
            assert_eq!(rep.status, Some(SolveStatus::NumericalError));
            in_a_row += 1;
            // the fallback is the next move of the shifted plan: move j after j failures in a
            // row; u_ref = 0 (inside the bounds) once the plan is exhausted or if there is none
            match &last_plan {
                Some(p) if in_a_row < p.len() => {
                    assert_eq!(u[0], p[in_a_row], "cycle {k}: failure {in_a_row} in a row");
                    from_plan += 1;
                }
                _ => {
                    assert_eq!(u[0], 0.0, "cycle {k}: failure {in_a_row} in a row");
                    exhausted += 1;
                }
            }
        }
        statuses.push(rep.action_is_solution());
    }
    eprintln!("fallbacks from the shifted plan: {from_plan}, to u_ref: {exhausted}");
    assert!(from_plan > 0);
    let failed = statuses.iter().filter(|s| !**s).count() as u64;
    assert_eq!(failed, mpc.injected_failures());
    assert_eq!(failed, mpc.solver_failures());
    assert!((240..360).contains(&failed), "{failed} of 1000 at p = 0.3");
    mpc.inject_solve_failures(0.0, 0).unwrap();
    let rep = mpc.compute(&[0.5, 0.0], &[0.0, 0.0, 0.0], &mut u).unwrap();
    assert!(rep.action_is_solution());
}

// ------------------------------------------------ actuator gain (input effectiveness)

/// RMS tracking error of a first-order plant `x⁺ = 0.9 x + b_true u + w` (seeded noise `w`)
/// toward `x_ref = 1` under the MPC, after a 50-cycle transient. The input reference is the
/// steady state of the controller's own model, `u_ref = (1 − a)/b_model`.
fn tracking_rms(mpc: &mut LinearMpc, b_true: f64, seed: u64) -> f64 {
    let (a, x_ref) = (0.9, 1.0);
    // uniform in (−0.01, 0.01)
    let mut rng = common::Rng(seed);
    let mut noise = || (rng.uniform() - 0.5) * 0.02;
    let u_ref = (1.0 - a) / mpc.model().b()[0] * x_ref;
    let (mut x, mut u, mut sq, mut n) = (0.0, [0.0], 0.0, 0);
    for k in 0..300 {
        let rep = mpc.compute(&[x], &[x_ref, u_ref], &mut u).unwrap();
        assert!(rep.action_is_solution(), "{rep:?}");
        x = a * x + b_true * u[0] + noise();
        if k >= 50 {
            sq += (x - x_ref) * (x - x_ref);
            n += 1;
        }
    }
    (sq / n as f64).sqrt()
}

fn first_order(with_gain: bool) -> LinearMpc {
    let model = LinearModel::new(1, 1, &[0.9], &[0.1], 0.1).unwrap();
    let mut b = LinearMpc::builder(model)
        .horizon(15)
        .state_weight(&[10.0])
        .input_weight(&[0.1])
        .input_bounds(&[-10.0], &[10.0]);
    if with_gain {
        b = b.parameter(spec(Parameter::ActuatorGain, 1.0, 0.2, 1.5));
    }
    b.build().unwrap()
}

#[test]
fn actuator_gain_rescales_b_and_restores_tracking_after_an_actuator_fault() {
    // not declared: not exposed, and refused
    let mut plain = first_order(false);
    assert!(plain
        .parameters()
        .iter()
        .all(|s| s.parameter != Parameter::ActuatorGain));
    assert_eq!(plain.parameter_value(Parameter::ActuatorGain), None);
    assert_eq!(
        plain.apply(&adj(Parameter::ActuatorGain, 0.5)),
        Err(ControllerError::UnsupportedParameter(
            Parameter::ActuatorGain
        ))
    );
    // declared: exposed at 1, and setting it rescales B (A untouched)
    let mut fitted = first_order(true);
    assert!(fitted
        .parameters()
        .iter()
        .any(|s| s.parameter == Parameter::ActuatorGain));
    assert_eq!(fitted.parameter_value(Parameter::ActuatorGain), Some(1.0));
    fitted.apply(&adj(Parameter::ActuatorGain, 0.5)).unwrap();
    assert_eq!(fitted.parameter_value(Parameter::ActuatorGain), Some(0.5));
    assert_eq!(fitted.model().b(), &[0.05]);
    assert_eq!(fitted.model().a(), &[0.9]);
    // the Riccati terminal weight follows B: it equals the DARE of the rescaled model
    let p = dare(
        &[0.9],
        &[0.05],
        &[10.0],
        &[0.1],
        1,
        1,
        &RiccatiSettings::default(),
    )
    .unwrap();
    assert_close(fitted.terminal_weight(), &p.p, 1e-9);
    assert!(fitted
        .apply(&adj(Parameter::ActuatorGain, 0.1))
        .is_err_and(|e| matches!(e, ControllerError::OutOfBounds { .. })));

    // the plant's actuator delivers half its command
    let b_true = 0.05;
    let mut unfitted = first_order(true);
    let seed = 2026;
    let rms_fault = tracking_rms(&mut unfitted, b_true, seed);
    let rms_fitted = tracking_rms(&mut fitted, b_true, seed);
    // and with a healthy actuator, the nominal model, for scale
    let rms_nominal = tracking_rms(&mut first_order(false), 0.1, seed);
    println!(
        "tracking RMS: nominal {rms_nominal:.4}, fault {rms_fault:.4}, gain set {rms_fitted:.4}"
    );
    assert!(rms_fitted < 0.25 * rms_fault, "{rms_fitted} vs {rms_fault}");
    assert!(
        rms_fitted < 2.0 * rms_nominal,
        "{rms_fitted} vs {rms_nominal}"
    );
}

// ---------------------------------------------------------------- tube margin

/// [`scalar_case`]'s problem (Np = 1) with state box `[x_lo, x_hi]`, tube width `w` and a
/// tube-margin envelope `[0, 2]`.
fn scalar_tube(x_lo: f64, x_hi: f64, w: f64) -> LinearMpc {
    let model = LinearModel::new(1, 1, &[1.2], &[0.5], 1.0).unwrap();
    LinearMpc::builder(model)
        .horizon(1)
        .state_weight(&[1.0])
        .input_weight(&[0.1])
        .input_bounds(&[-1000.0], &[1000.0])
        .state_bounds(&[x_lo], &[x_hi])
        .tube_widths(&[w])
        .parameter(spec(Parameter::TubeMargin, 0.0, 0.0, 2.0))
        .build()
        .unwrap()
}

#[test]
fn tube_margin_tightens_the_state_box_by_margin_times_width() {
    let (a, b) = (1.2, 0.5);
    let mut mpc = scalar_tube(-100.0, 2.0, 0.5);
    assert_eq!(mpc.parameter_value(Parameter::TubeMargin), Some(0.0));
    let x0 = 1.0;
    let mut u = [0.0];
    // as in analytic_qp_with_active_state_bound: the reference 10 drives x1 onto its bound
    let active_at = |mpc: &mut LinearMpc, bound: f64| {
        let mut u = [0.0];
        let rep = mpc.compute(&[x0], &[10.0, 0.0], &mut u).unwrap();
        assert_eq!(rep.status, Some(SolveStatus::Solved));
        assert!(
            (u[0] - (bound - a * x0) / b).abs() < 1e-6,
            "u = {} for the bound {bound}",
            u[0]
        );
    };
    active_at(&mut mpc, 2.0);
    // margin 1.5 widths of 0.5: x1 ≤ 2 − 0.75
    mpc.apply(&adj(Parameter::TubeMargin, 1.5)).unwrap();
    assert_eq!(mpc.parameter_value(Parameter::TubeMargin), Some(1.5));
    active_at(&mut mpc, 1.25);
    // the lower bound moved up by the same 0.75: a reference far below lands on −99.25
    mpc.compute(&[x0], &[-1000.0, 0.0], &mut u).unwrap();
    assert!((u[0] - (-99.25 - a * x0) / b).abs() < 1e-5, "{}", u[0]);
    // back to nominal
    mpc.apply(&adj(Parameter::TubeMargin, 0.0)).unwrap();
    active_at(&mut mpc, 2.0);
    // outside the envelope: refused, nothing changes
    assert!(matches!(
        mpc.apply(&adj(Parameter::TubeMargin, 2.5)),
        Err(ControllerError::OutOfBounds { .. })
    ));
    assert_eq!(mpc.parameter_value(Parameter::TubeMargin), Some(0.0));
}

#[test]
fn tube_margin_leaves_unbounded_sides_and_zero_widths_alone() {
    // x ≤ 2 only: one inequality per step before and after tightening
    let mut mpc = scalar_tube(f64::NEG_INFINITY, 2.0, 0.5);
    let rows = mpc.inequality_constraints();
    mpc.apply(&adj(Parameter::TubeMargin, 2.0)).unwrap();
    assert_eq!(mpc.inequality_constraints(), rows);
    let mut u = [0.0];
    mpc.compute(&[1.0], &[10.0, 0.0], &mut u).unwrap();
    assert!((u[0] - (1.0 - 1.2) / 0.5).abs() < 1e-6, "{}", u[0]);
    // width 0: the margin changes nothing
    let mut untouched = scalar_tube(-100.0, 2.0, 0.0);
    untouched.apply(&adj(Parameter::TubeMargin, 2.0)).unwrap();
    untouched.compute(&[1.0], &[10.0, 0.0], &mut u).unwrap();
    assert!((u[0] - (2.0 - 1.2) / 0.5).abs() < 1e-6, "{}", u[0]);
}

#[test]
fn tube_settings_are_validated_at_build() {
    let model = || LinearModel::new(1, 1, &[1.2], &[0.5], 1.0).unwrap();
    let base = || {
        LinearMpc::builder(model())
            .horizon(1)
            .input_bounds(&[-1.0], &[1.0])
    };
    let boxed = || base().state_bounds(&[-1.0], &[1.0]);
    // widths need state bounds, one finite non-negative value per state
    for (builder, what) in [
        (base().tube_widths(&[0.1]), "tube_widths"),
        (boxed().tube_widths(&[-0.1]), "tube_widths"),
    ] {
        match builder.build() {
            Err(ModelError::InvalidSetting { what: w, .. }) => assert_eq!(w, what),
            other => panic!("{other:?}"),
        }
    }
    assert!(matches!(
        boxed().tube_widths(&[f64::NAN]).build(),
        Err(ModelError::NonFinite {
            what: "tube_widths",
            index: 0
        })
    ));
    assert!(boxed().tube_widths(&[0.1, 0.2]).build().is_err());
    // the parameter needs the widths
    assert_eq!(
        boxed()
            .parameter(spec(Parameter::TubeMargin, 0.0, 0.0, 1.0))
            .build()
            .unwrap_err(),
        ModelError::UnsupportedParameter(Parameter::TubeMargin)
    );
    // the largest margin may shrink the box [−1, 1] with width 1 to a point, not past it
    let with = |min: f64, max: f64| {
        boxed()
            .tube_widths(&[1.0])
            .parameter(spec(Parameter::TubeMargin, 0.0, min, max))
            .build()
    };
    assert!(with(0.0, 1.0).is_ok());
    for (min, max) in [(0.0, 1.5), (-0.5, 1.0)] {
        assert!(
            matches!(
                with(min, max),
                Err(ModelError::InvalidParameterSpec {
                    parameter: Parameter::TubeMargin,
                    ..
                })
            ),
            "[{min}, {max}]"
        );
    }
}

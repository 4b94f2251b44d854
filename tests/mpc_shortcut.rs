//! The MPC's unconstrained shortcut (`LinearMpcBuilder::unconstrained_shortcut`): whenever it
//! settles a cycle its plan must be the QP's solution, checked against Clarabel solving the same
//! QP (the shortcut off) and against closed forms; whenever a bound binds Clarabel must run.
#![cfg(feature = "mpc")]

use infotwin::mpc::{ContinuousModel, LinearModel, LinearMpc, LinearMpcBuilder};
use infotwin::traits::{Adjustment, Controller, Parameter, ParameterSpec, SolveStatus};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random system: `A` with spectral radius near 1 (some unstable), a full `B`, an affine
/// term, a full positive semidefinite `Q` and a positive definite `R`.
struct Problem {
    nx: usize,
    nu: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    d: Vec<f64>,
    q: Vec<f64>,
    r: Vec<f64>,
}

fn gram(rng: &mut ChaCha8Rng, n: usize, ridge: f64) -> Vec<f64> {
    let m: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut g = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            g[i * n + j] = (0..n).map(|k| m[i * n + k] * m[j * n + k]).sum::<f64>();
        }
        g[i * n + i] += ridge;
    }
    g
}

/// With `stable`, `A` is scaled to an ∞-norm of 0.95 (bounded inputs then keep the state
/// bounded); otherwise it is typically open-loop unstable.
fn problem(seed: u64, nx: usize, nu: usize, stable: bool) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut a: Vec<f64> = (0..nx * nx).map(|_| rng.random_range(-0.4..0.4)).collect();
    for i in 0..nx {
        a[i * nx + i] += rng.random_range(0.7..1.1);
    }
    let norm = (0..nx)
        .map(|i| a[i * nx..(i + 1) * nx].iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if stable && norm > 0.95 {
        a.iter_mut().for_each(|v| *v *= 0.95 / norm);
    }
    Problem {
        nx,
        nu,
        a,
        b: (0..nx * nu).map(|_| rng.random_range(-1.0..1.0)).collect(),
        d: (0..nx).map(|_| rng.random_range(-0.05..0.05)).collect(),
        q: gram(&mut rng, nx, 0.0),
        r: gram(&mut rng, nu, 0.1),
    }
}

fn builder(p: &Problem, horizon: usize, u_max: f64) -> LinearMpcBuilder {
    let model = LinearModel::new(p.nx, p.nu, &p.a, &p.b, 0.1)
        .unwrap()
        .with_affine(&p.d)
        .unwrap();
    LinearMpc::builder(model)
        .horizon(horizon)
        .state_weight(&p.q)
        .input_weight(&p.r)
        .input_bounds(&vec![-u_max; p.nu], &vec![u_max; p.nu])
        .solver_tolerance(1e-10)
}

/// `|a − b| ≤ tol·max(1, |b|)` componentwise.
fn assert_close(what: &str, a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * y.abs().max(1.0),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

/// Flies `shortcut` and `clarabel` side by side on the same states (the plant follows
/// Clarabel's action plus a disturbance), comparing everything each cycle reports. Returns how
/// many cycles the shortcut settled.
fn fly_pair(
    p: &Problem,
    shortcut: &mut LinearMpc,
    clarabel: &mut LinearMpc,
    seed: u64,
    steps: usize,
    kick: f64,
) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (nx, nu) = (p.nx, p.nu);
    let mut x: Vec<f64> = (0..nx).map(|_| rng.random_range(-0.3..0.3)).collect();
    let mut reference: Vec<f64> = (0..nx + nu).map(|_| rng.random_range(-0.3..0.3)).collect();
    let mut settled = 0;
    for k in 0..steps {
        if k % 15 == 0 {
            reference = (0..nx + nu).map(|_| rng.random_range(-1.0..1.0)).collect();
        }
        let (mut u_s, mut u_c) = (vec![0.0; nu], vec![0.0; nu]);
        let before = shortcut.unconstrained_solves();
        let rs = shortcut.compute(&x, &reference, &mut u_s).unwrap();
        let rc = clarabel.compute(&x, &reference, &mut u_c).unwrap();
        let used = shortcut.unconstrained_solves() - before;
        assert!(used <= 1);
        assert_eq!(clarabel.unconstrained_solves(), 0);
        assert_eq!(rs.status, rc.status, "cycle {k}");
        assert_eq!(rs.status, Some(SolveStatus::Solved), "cycle {k}");
        if used == 1 {
            settled += 1;
            assert_eq!(shortcut.last_iterations(), 0, "cycle {k}");
            // nothing binds at the optimum Clarabel found either
            assert_eq!(rc.active_constraints, Some(0), "cycle {k}");
        } else {
            assert!(shortcut.last_iterations() > 0, "cycle {k}");
        }
        assert_eq!(rs.active_constraints, rc.active_constraints, "cycle {k}");
        assert_close(&format!("cycle {k} action"), &u_s, &u_c, 1e-6);
        assert_close(
            &format!("cycle {k} plan"),
            shortcut.planned_inputs().unwrap(),
            clarabel.planned_inputs().unwrap(),
            1e-6,
        );
        assert_close(
            &format!("cycle {k} predicted states"),
            shortcut.predicted_trajectory().unwrap(),
            clarabel.predicted_trajectory().unwrap(),
            1e-6,
        );
        let (cs, cc) = (rs.cost.unwrap(), rc.cost.unwrap());
        assert!(
            (cs - cc).abs() <= 1e-6 * cc.abs().max(1.0),
            "cycle {k}: {cs} vs {cc}"
        );
        // the exact minimiser can only be cheaper than the interior-point one
        assert!(
            cs <= cc + 1e-9 * cc.abs().max(1.0),
            "cycle {k}: {cs} vs {cc}"
        );
        let mut next = vec![0.0; nx];
        clarabel.model().step(&x, &u_c, &mut next);
        for v in &mut next {
            *v += kick * rng.random_range(-1.0..1.0);
        }
        x = next;
    }
    settled
}

#[test]
fn the_shortcut_solves_the_same_qp_as_clarabel() {
    // cycles the shortcut settled under tight bounds, and cycles flown there
    let (mut tight_settled, mut tight_cycles) = (0, 0);
    for seed in 0..4u64 {
        let (nx, nu) = (3 + (seed as usize % 3), 1 + (seed as usize % 2));
        for (u_max, kick, stable) in [(1e3, 0.05, false), (0.3, 0.3, true)] {
            let p = problem(seed, nx, nu, stable);
            let mut s = builder(&p, 12, u_max)
                .unconstrained_shortcut(true)
                .build()
                .unwrap();
            let mut c = builder(&p, 12, u_max).build().unwrap();
            let settled = fly_pair(&p, &mut s, &mut c, 100 + seed, 45, kick);
            assert_eq!(s.unconstrained_solves() as usize, settled);
            if u_max > 100.0 {
                // bounds that never bind (open-loop unstable A): every cycle is the shortcut's
                assert_eq!(settled, 45, "seed {seed}");
            } else {
                tight_settled += settled;
                tight_cycles += 45;
            }
        }
    }
    // tight bounds: both paths were compared
    assert!(
        tight_settled > 0 && tight_settled < tight_cycles,
        "{tight_settled} of {tight_cycles}"
    );
}

#[test]
fn state_bounds_send_the_cycle_to_clarabel() {
    let p = problem(11, 4, 2, true);
    let (lo, hi) = (vec![-1.2; 4], vec![1.2; 4]);
    let mut s = builder(&p, 10, 1e3)
        .state_bounds(&lo, &hi)
        .unconstrained_shortcut(true)
        .build()
        .unwrap();
    let mut c = builder(&p, 10, 1e3).state_bounds(&lo, &hi).build().unwrap();
    let settled = fly_pair(&p, &mut s, &mut c, 12, 50, 0.2);
    assert!(settled > 0 && settled < 50, "settled {settled} of 50");
}

#[test]
fn the_shortcut_matches_the_scalar_closed_form() {
    // x⁺ = a x + b u, Np = 1, P from the scalar Riccati equation: u = −P b a x₀ / (r + P b²)
    let (a, b, q, r): (f64, f64, f64, f64) = (1.2, 0.5, 1.0, 0.1);
    let bb = r * (1.0 - a * a) - q * b * b;
    let pr = (-bb + (bb * bb + 4.0 * b * b * q * r).sqrt()) / (2.0 * b * b);
    let model = LinearModel::new(1, 1, &[a], &[b], 1.0).unwrap();
    let mut mpc = LinearMpc::builder(model)
        .horizon(1)
        .state_weight(&[q])
        .input_weight(&[r])
        .input_bounds(&[-1.0], &[1.0])
        .unconstrained_shortcut(true)
        .build()
        .unwrap();
    let mut u = [0.0];
    for x0 in [0.1, -0.2, 0.05] {
        let rep = mpc.compute(&[x0], &[0.0, 0.0], &mut u).unwrap();
        let exact = -pr * b * a * x0 / (r + pr * b * b);
        assert!((u[0] - exact).abs() < 1e-12, "{} vs {exact}", u[0]);
        assert_eq!(rep.active_constraints, Some(0));
        let x1 = a * x0 + b * exact;
        let cost = q * x0 * x0 + r * exact * exact + pr * x1 * x1;
        assert!((rep.cost.unwrap() - cost).abs() < 1e-12);
    }
    assert_eq!(mpc.unconstrained_solves(), 3);
    // x₀ = 5: the unconstrained optimum (≈ −10) violates u ≥ −1; Clarabel finds u = −1
    let rep = mpc.compute(&[5.0], &[0.0, 0.0], &mut u).unwrap();
    assert_eq!(mpc.unconstrained_solves(), 3);
    assert!((u[0] + 1.0).abs() < 1e-7, "{}", u[0]);
    assert_eq!(rep.active_constraints, Some(1));
}

#[test]
fn the_shortcut_follows_every_adjustment() {
    let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, -0.3], &[0.0, 1.0])
        .unwrap()
        .with_drag_sensitivity(&[0.0, 0.0, 0.0, -1.0], 0.1)
        .unwrap();
    let specs = [
        ParameterSpec::new(Parameter::PredictionHorizon, 15.0, 5.0, 40.0, f64::INFINITY),
        ParameterSpec::new(Parameter::InputBoundScale, 1.0, 0.2, 2.0, f64::INFINITY),
        ParameterSpec::new(Parameter::StateWeightScale, 1.0, 0.1, 10.0, f64::INFINITY),
        ParameterSpec::new(Parameter::SamplingTime, 0.1, 0.02, 0.2, f64::INFINITY),
        ParameterSpec::new(Parameter::DragCoefficient, 0.1, 0.0, 1.0, f64::INFINITY),
        ParameterSpec::new(Parameter::ActuatorGain, 1.0, 0.2, 2.0, f64::INFINITY),
    ];
    let make = |on: bool| {
        LinearMpc::builder_continuous(cm.clone(), 0.1)
            .horizon(15)
            .state_weight(&[4.0, 0.5])
            .input_weight(&[0.2])
            .input_bounds(&[-1.0], &[1.0])
            .solver_tolerance(1e-10)
            .parameters(&specs)
            .unconstrained_shortcut(on)
            .build()
            .unwrap()
    };
    let (mut s, mut c) = (make(true), make(false));
    let adjustments = [
        (Parameter::PredictionHorizon, 30.0),
        (Parameter::InputBoundScale, 0.3),
        (Parameter::StateWeightScale, 3.0),
        (Parameter::SamplingTime, 0.05),
        (Parameter::DragCoefficient, 0.6),
        (Parameter::ActuatorGain, 0.5),
    ];
    for (parameter, value) in adjustments {
        let adj = Adjustment { parameter, value };
        s.apply(&adj).unwrap();
        c.apply(&adj).unwrap();
        let (mut shortcut_used, mut clarabel_used) = (false, false);
        for x0 in [[0.002, 0.0], [0.01, -0.005], [3.0, 1.0], [-4.0, 0.5]] {
            let (mut us, mut uc) = ([0.0], [0.0]);
            let before = s.unconstrained_solves();
            s.compute(&x0, &[0.0; 3], &mut us).unwrap();
            c.compute(&x0, &[0.0; 3], &mut uc).unwrap();
            if s.unconstrained_solves() > before {
                shortcut_used = true;
            } else {
                clarabel_used = true;
            }
            assert!(
                (us[0] - uc[0]).abs() < 1e-6,
                "after {parameter:?} = {value}, x0 {x0:?}: {} vs {}",
                us[0],
                uc[0]
            );
            assert_close(
                "plan",
                s.planned_inputs().unwrap(),
                c.planned_inputs().unwrap(),
                1e-6,
            );
        }
        assert!(
            shortcut_used && clarabel_used,
            "after {parameter:?}: small states take the shortcut, large ones saturate"
        );
    }
}

#[test]
fn off_by_default() {
    let p = problem(3, 3, 1, false);
    let mut mpc = builder(&p, 8, 1e3).build().unwrap();
    let mut u = [0.0];
    for _ in 0..5 {
        mpc.compute(&[0.1, 0.0, 0.0], &[0.0; 4], &mut u).unwrap();
        assert!(mpc.last_iterations() > 0);
    }
    assert_eq!(mpc.unconstrained_solves(), 0);
}

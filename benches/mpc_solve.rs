//! Cost of one `LinearMpc::compute` (QP update + Clarabel solve) on the quadrotor's
//! translational model: nx = 6 (position, velocity), nu = 3 (acceleration), Np = 20.
//!
//! Ids: `mpc_solve/input_bounds`, `mpc_solve/state_bounds` (velocity bounds on every step),
//! `mpc_solve/no_refinement` (input bounds, Clarabel's iterative refinement off),
//! `mpc_solve/shortcut` (as `no_refinement`, with `unconstrained_shortcut` on: cycles where no
//! bound binds are solved by the Riccati recursion, the others by Clarabel).
//! Run: `cargo bench --bench mpc_solve`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use infotwin::mpc::{ContinuousModel, LinearMpc};
use infotwin::traits::Controller;

fn mpc(state_bounds: bool, refinement: bool, shortcut: bool) -> LinearMpc {
    let (nx, nu) = (6, 3);
    let mut ac = vec![0.0; nx * nx];
    let mut bc = vec![0.0; nx * nu];
    for i in 0..3 {
        ac[i * nx + 3 + i] = 1.0;
        ac[(3 + i) * nx + 3 + i] = -0.3;
        bc[(3 + i) * nu + i] = 1.0;
    }
    let cm = ContinuousModel::new(nx, nu, &ac, &bc).unwrap();
    let mut builder = LinearMpc::builder_continuous(cm, 0.02)
        .horizon(20)
        .state_weight(&[10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
        .input_weight(&[0.1, 0.1, 0.1])
        .input_bounds(&[-5.0; 3], &[5.0; 3])
        .iterative_refinement(refinement)
        .unconstrained_shortcut(shortcut);
    if state_bounds {
        let inf = f64::INFINITY;
        builder = builder.state_bounds(
            &[-inf, -inf, -inf, -2.0, -2.0, -2.0],
            &[inf, inf, inf, 2.0, 2.0, 2.0],
        );
    }
    builder.build().unwrap()
}

fn mpc_solve(c: &mut Criterion) {
    let mut group = c.benchmark_group("mpc_solve");
    for (id, state_bounds, refinement, shortcut) in [
        ("input_bounds", false, true, false),
        ("state_bounds", true, true, false),
        ("no_refinement", false, false, false),
        ("shortcut", false, false, true),
    ] {
        group.bench_function(id, |b| {
            let mut ctrl = mpc(state_bounds, refinement, shortcut);
            let model = ctrl.model().clone();
            let reference = [0.0; 9];
            let mut x = [2.0, -1.0, 0.5, 0.0, 0.0, 0.0];
            let (mut u, mut next) = ([0.0; 3], [0.0; 6]);
            let mut k = 0u64;
            b.iter(|| {
                // a closed loop that is re-excited every 200 cycles, so constraints come and go
                k += 1;
                if k % 200 == 0 {
                    x = [2.0, -1.0, 0.5, 0.0, 0.0, 0.0];
                }
                let report = ctrl.compute(&x, &reference, &mut u).unwrap();
                model.step(&x, &u, &mut next);
                x = next;
                black_box(report)
            });
        });
    }
    group.finish();
}

criterion_group!(benches, mpc_solve);
criterion_main!(benches);

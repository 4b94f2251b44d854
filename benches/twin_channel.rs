//! Cost of one twin-channel update as the closed-loop runner does it: gather the features,
//! bin them (non-uniform edges, 7 bins each), push the lagged triple and read the metrics.
//!
//! Ids: `twin_channel/observe_and_read` (one channel), `twin_channel/three_channels`.
//! Run: `cargo bench --bench twin_channel`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use infotwin::discretize::NonUniform;
use infotwin::metrics::EntropyEstimator;
use infotwin::twin::{ChannelSpec, TwinChannel};

const ERROR_EDGES: [f64; 8] = [-5.0, -0.08, -0.03, -0.01, 0.01, 0.03, 0.08, 5.0];
const ACCEL_EDGES: [f64; 8] = [-6.0, -2.0, -0.75, -0.25, 0.25, 0.75, 2.0, 6.0];

fn channel(k: usize) -> TwinChannel {
    TwinChannel::new(
        ChannelSpec {
            name: format!("c{k}"),
            s_features: vec![k],
            a_features: vec![k],
            lag: 10,
            window: 250,
            estimator: EntropyEstimator::MillerMadow,
        },
        Box::new(NonUniform::new(&ERROR_EDGES).unwrap()),
        Box::new(NonUniform::new(&ACCEL_EDGES).unwrap()),
    )
    .unwrap()
}

/// A smooth closed-loop-like signal: error and command in phase opposition plus a slow drift.
fn signals(n: usize) -> Vec<([f64; 3], [f64; 3])> {
    (0..n)
        .map(|t| {
            let t = t as f64 * 0.02;
            let e = [
                0.05 * (1.3 * t).sin(),
                0.04 * (0.9 * t).cos(),
                0.01 * (2.1 * t).sin(),
            ];
            let u = [
                -8.0 * e[0] + 0.5 * (0.3 * t).sin(),
                -8.0 * e[1],
                -8.0 * e[2],
            ];
            (e, u)
        })
        .collect()
}

fn twin_channel(c: &mut Criterion) {
    let data = signals(4096);
    let mut group = c.benchmark_group("twin_channel");
    group.bench_function("observe_and_read", |b| {
        let mut ch = channel(0);
        let mut i = 0;
        b.iter(|| {
            let (e, u) = &data[i & 4095];
            i += 1;
            ch.observe(e, u).unwrap();
            black_box(ch.metrics().psi)
        });
    });
    group.bench_function("three_channels", |b| {
        let mut chs: Vec<TwinChannel> = (0..3).map(channel).collect();
        let mut i = 0;
        b.iter(|| {
            let (e, u) = &data[i & 4095];
            i += 1;
            let mut acc = 0.0;
            for ch in &mut chs {
                ch.observe(e, u).unwrap();
                acc += ch.metrics().psi;
            }
            black_box(acc)
        });
    });
    group.finish();
}

criterion_group!(benches, twin_channel);
criterion_main!(benches);

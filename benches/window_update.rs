//! Cost of one window update: push a sample and read ψ, Λψ, μψ.
//!
//! * `streaming/W` — [`WindowedEntropies::push`] (evicting the oldest sample) + `metrics`.
//! * `recompute/W` — the same window, histograms rebuilt from scratch for every sample: the
//!   estimator is cleared and the `W` samples of the window are pushed again (same data
//!   structures, no eviction), then `metrics`.
//!
//! 16 bins per variable, uniformly random symbols (a saturated worst case for the joint tables).
//! Run: `cargo bench --bench window_update`.

use std::collections::VecDeque;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use infotwin::metrics::{EntropyEstimator, WindowedEntropies};
use rand::{Rng as _, SeedableRng};
use rand_chacha::ChaCha8Rng;

const BINS: u32 = 16;

/// A pre-generated stream, so the benchmark measures the estimator, not the generator.
fn stream(n: usize) -> Vec<(u32, u32, u32)> {
    let mut g = ChaCha8Rng::seed_from_u64(0x5eed);
    let mut symbol = move || g.random_range(0..BINS);
    (0..n).map(|_| (symbol(), symbol(), symbol())).collect()
}

fn window_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("window_update");
    group.throughput(Throughput::Elements(1));
    let data = stream(1 << 16);
    for &w in &[64usize, 256, 1024] {
        group.bench_with_input(BenchmarkId::new("streaming", w), &w, |b, &w| {
            let mut est = WindowedEntropies::new(BINS, BINS, BINS, w).unwrap();
            for &(s, a, sn) in &data[..w] {
                est.push(s, a, sn).unwrap();
            }
            let mut i = w;
            b.iter(|| {
                let (s, a, sn) = data[i & (data.len() - 1)];
                i += 1;
                est.push(s, a, sn).unwrap();
                let m = est.metrics(EntropyEstimator::PlugIn);
                black_box((m.psi, m.asymmetry, m.memory))
            });
        });
        group.bench_with_input(BenchmarkId::new("recompute", w), &w, |b, &w| {
            let mut est = WindowedEntropies::new(BINS, BINS, BINS, w).unwrap();
            let mut window: VecDeque<(u32, u32, u32)> = data[..w].iter().copied().collect();
            let mut i = w;
            b.iter(|| {
                window.pop_front();
                window.push_back(data[i & (data.len() - 1)]);
                i += 1;
                est.clear();
                for &(s, a, sn) in &window {
                    est.push(s, a, sn).unwrap();
                }
                let m = est.metrics(EntropyEstimator::PlugIn);
                black_box((m.psi, m.asymmetry, m.memory))
            });
        });
    }
    group.finish();
}

criterion_group!(benches, window_update);
criterion_main!(benches);

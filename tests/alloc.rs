//! The streaming hot paths allocate nothing after warm-up: `WindowedEntropies::push` with the
//! metric reads, `TwinChannel::observe` with the metric reads, and `Twin::push` of a twin that
//! learned a baseline, calibrated its thresholds and is monitoring (alarms included).
//!
//! A counting global allocator (this test binary only) counts every allocation, reallocation
//! and deallocation made by a thread while that thread has armed it; the harness's other threads
//! and everything outside the measured sections are not counted.
//!
//! Run: `cargo test --test alloc`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::hint::black_box;

use infotwin::discretize::Uniform;
use infotwin::metrics::{EntropyEstimator, MetricsError, WindowedEntropies};
use infotwin::twin::{ChannelSpec, Mode, Twin, TwinChannel};
use rand::{Rng as _, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

// ------------------------------------------------ allocation counter (armed threads only)

struct Counting;

thread_local! {
    /// True while this thread's allocations are counted.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    /// Allocations and reallocations made by this thread while armed.
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    /// Deallocations made by this thread while armed.
    static FREES: Cell<u64> = const { Cell::new(0) };
}

fn bump(counter: &'static std::thread::LocalKey<Cell<u64>>) {
    // `try_with`: a thread being torn down may allocate after its locals are gone
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = counter.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every method forwards to the system allocator with the caller's arguments; the
// counters are const-initialised thread-local `Cell`s without destructors, so touching them
// neither allocates nor re-enters the allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump(&ALLOCS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump(&ALLOCS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump(&ALLOCS);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        bump(&FREES);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Heap operations made by this thread while running `f`: `(allocations + reallocations,
/// deallocations)`, and `f`'s result.
fn heap_ops<R>(f: impl FnOnce() -> R) -> ((u64, u64), R) {
    let (a0, f0) = (ALLOCS.with(Cell::get), FREES.with(Cell::get));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    ((ALLOCS.with(Cell::get) - a0, FREES.with(Cell::get) - f0), r)
}

// ------------------------------------------------ deterministic data

/// The seeded generator of the test data.
fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A standard normal draw.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

// ------------------------------------------------ the counter itself

#[test]
fn the_counter_sees_allocations_and_frees_of_the_armed_thread() {
    let ((allocs, frees), ()) = heap_ops(|| {
        let v: Vec<u64> = black_box(Vec::with_capacity(16));
        drop(black_box(v));
    });
    assert_eq!((allocs, frees), (1, 1));
    let ((allocs, _), ()) = heap_ops(|| {
        let mut v: Vec<u64> = black_box(Vec::with_capacity(1));
        v.extend(0..100); // grows: reallocations are counted
        black_box(v);
    });
    assert!(allocs >= 2, "{allocs}");
    // not armed: nothing counted
    let a0 = ALLOCS.with(Cell::get);
    black_box(Vec::<u64>::with_capacity(16));
    assert_eq!(ALLOCS.with(Cell::get), a0);
}

// ------------------------------------------------ WindowedEntropies

#[test]
fn windowed_push_and_reads_allocate_nothing() {
    // (alphabets, window): dense and sparse joints, compact and wide storage
    let configs: [((u32, u32, u32), usize); 6] = [
        ((2, 2, 2), 1),
        ((16, 16, 16), 64),
        ((16, 16, 16), 256),
        ((16, 16, 16), 1024),
        ((50, 50, 50), 256),
        ((5000, 5000, 5000), 100),
    ];
    for ((n_s, n_a, n_sn), w) in configs {
        let mut est = WindowedEntropies::new(n_s, n_a, n_sn, w).unwrap();
        let mut rng = rng(u64::from(n_s) * 1_000 + w as u64);
        let mut triple = move || {
            (
                rng.random_range(0..n_s),
                rng.random_range(0..n_a),
                rng.random_range(0..n_sn),
            )
        };
        // warm-up: fill the window twice over
        for _ in 0..2 * w {
            let (s, a, sn) = triple();
            est.push(s, a, sn).unwrap();
        }
        let ((allocs, frees), acc) = heap_ops(|| {
            let mut acc = 0.0;
            for t in 0..20_000u32 {
                let (s, a, sn) = triple();
                est.push(s, a, sn).unwrap();
                if t % 97 == 0 {
                    // a rejected push is counted, not allocated
                    let e = est.push(n_s, a, sn);
                    assert!(matches!(e, Err(MetricsError::SymbolOutOfRange { .. })));
                }
                let m = est.metrics(EntropyEstimator::PlugIn);
                let mm = est.metrics(EntropyEstimator::MillerMadow);
                let sat = est.saturation();
                acc += m.psi + m.asymmetry + mm.memory + sat.singleton_fraction();
            }
            acc
        });
        assert!(acc.is_finite());
        assert_eq!(est.len(), w);
        assert!(est.rejected() > 0);
        assert_eq!(
            (allocs, frees),
            (0, 0),
            "{n_s}x{n_a}x{n_sn}, W = {w}: allocations and frees in 20 000 pushes"
        );
    }
}

// ------------------------------------------------ TwinChannel

fn spec(name: &str, s: Vec<usize>, a: Vec<usize>, lag: usize, window: usize) -> ChannelSpec {
    ChannelSpec {
        name: name.into(),
        s_features: s,
        a_features: a,
        lag,
        window,
        estimator: EntropyEstimator::MillerMadow,
    }
}

#[test]
fn channel_observe_and_reads_allocate_nothing() {
    let mut uniform = TwinChannel::new(
        spec("uniform", vec![0], vec![0], 3, 128),
        Box::new(Uniform::new(-2.0, 2.0, 8).unwrap()),
        Box::new(Uniform::new(-2.0, 2.0, 8).unwrap()),
    )
    .unwrap();
    let edges = vec![-2.0, -0.5, -0.1, 0.1, 0.5, 2.0];
    let mut composite = TwinChannel::from_edges(
        spec("composite", vec![0, 1], vec![0, 1], 1, 250),
        vec![edges.clone(), edges.clone()],
        vec![edges.clone(), edges],
    )
    .unwrap();
    let mut rng = rng(11);
    let mut cycle = |t: usize| {
        let x = [normal(&mut rng), 0.5 * normal(&mut rng)];
        // a non-finite cycle now and then: a counted rejection
        let x = if t % 101 == 50 { [f64::NAN, x[1]] } else { x };
        let u = [-0.8 * x[0] + 0.2 * normal(&mut rng), 3.0 * normal(&mut rng)];
        (x, u)
    };
    for t in 0..1_000 {
        let (x, u) = cycle(t);
        uniform.observe(&x, &u).unwrap();
        composite.observe(&x, &u).unwrap();
    }
    let ((allocs, frees), acc) = heap_ops(|| {
        let mut acc = 0.0;
        for t in 1_000..21_000 {
            let (x, u) = cycle(t);
            for ch in [&mut uniform, &mut composite] {
                ch.observe(&x, &u).unwrap();
                let m = ch.metrics();
                acc += m.psi + m.bipredictability + ch.saturation().samples_per_cell();
                if let Some((s, a, sn)) = ch.last_triple() {
                    acc += f64::from(s + a + sn);
                }
            }
        }
        acc
    });
    assert!(acc.is_finite());
    assert!(uniform.rejected() > 0 && composite.rejected() > 0);
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations and frees in 20 000 observe cycles of two channels"
    );
}

// ------------------------------------------------ Twin in monitor mode

const DT: f64 = 0.02;

/// x⁺ = 0.9 x + b u + w, u = −0.8 x + v, plus a second, independent axis; the gain `b` of
/// the first axis drops from 0.5 to 0.1 at step `fault_at`.
struct Plant {
    rng: ChaCha8Rng,
    x: [f64; 2],
}

impl Plant {
    fn new(seed: u64) -> Self {
        Plant {
            rng: rng(seed),
            x: [0.0; 2],
        }
    }
    fn cycle(&mut self, k: usize, fault_at: usize) -> ([f64; 2], [f64; 2]) {
        let x = self.x;
        let u = [
            -0.8 * x[0] + 0.3 * normal(&mut self.rng),
            -0.5 * x[1] + 0.3 * normal(&mut self.rng),
        ];
        let b = if k >= fault_at { 0.1 } else { 0.5 };
        self.x = [
            0.9 * x[0] + b * u[0] + 0.2 * normal(&mut self.rng),
            0.8 * x[1] + 0.4 * u[1] + 0.2 * normal(&mut self.rng),
        ];
        (x, u)
    }
}

fn twin_channels() -> Vec<TwinChannel> {
    let e = vec![-3.0, -1.0, -0.4, -0.1, 0.1, 0.4, 1.0, 3.0];
    vec![
        TwinChannel::from_edges(
            spec("x0", vec![0], vec![0], 1, 100),
            vec![e.clone()],
            vec![e.clone()],
        )
        .unwrap(),
        TwinChannel::from_edges(
            spec("x01", vec![0, 1], vec![1], 2, 150),
            vec![e.clone(), e.clone()],
            vec![e],
        )
        .unwrap(),
    ]
}

/// A twin that learned a baseline on 4 nominal runs and calibrated its thresholds on 4 others.
fn monitoring_twin() -> Twin {
    const RUN: usize = 1_500;
    let mut twin = Twin::new(twin_channels(), DT);
    // one nominal run of the plant per seed, each closed by `end_run`
    let feed = |twin: &mut Twin, seeds: std::ops::Range<u64>| {
        for seed in seeds {
            let mut p = Plant::new(seed);
            for k in 0..RUN {
                let (x, u) = p.cycle(k, usize::MAX);
                twin.push(k as f64 * DT, &x, &u).unwrap();
            }
            twin.end_run();
        }
    };
    twin.start_learning();
    feed(&mut twin, 100..104);
    twin.finish_learning(0.5).unwrap();
    twin.start_calibration().unwrap();
    feed(&mut twin, 200..204);
    twin.finish_calibration(1.0).unwrap();
    twin
}

#[test]
fn monitoring_twin_push_allocates_nothing() {
    let mut twin = monitoring_twin();
    assert_eq!(twin.mode(), Mode::Monitoring);
    let thresholds = twin.baseline().unwrap().channels[0].thresholds;
    assert!(
        thresholds.iter().flatten().any(Option::is_some),
        "calibration set no threshold"
    );
    let mut plant = Plant::new(300);
    const WARM: usize = 600;
    const STEPS: usize = 6_000;
    let fault_at = WARM + 2_000;
    for k in 0..WARM {
        let (x, u) = plant.cycle(k, fault_at);
        twin.push(k as f64 * DT, &x, &u).unwrap();
    }
    let ((allocs, frees), (detections, alarm_cycles)) = heap_ops(|| {
        let (mut detections, mut alarm_cycles) = (0usize, 0usize);
        for k in WARM..STEPS {
            let (mut x, u) = plant.cycle(k, fault_at);
            if k % 211 == 0 {
                x[1] = f64::INFINITY; // a rejected cycle on the second channel
            }
            let r = twin.push(k as f64 * DT, &x, &u).unwrap();
            detections += r.detections.len();
            alarm_cycles += r.signals.iter().filter(|s| s.alarm).count();
            black_box(r.metrics[0].psi + r.signals[1].current.memory);
        }
        (detections, alarm_cycles)
    });
    // the measured section went through the alarm paths, not only the quiet one
    assert!(
        detections > 0 && alarm_cycles > 0,
        "no alarm in the measured section ({detections} detections)"
    );
    assert!(twin.channels()[1].rejected() > 0);
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations and frees in {} monitored cycles ({detections} detections)",
        STEPS - WARM
    );
}

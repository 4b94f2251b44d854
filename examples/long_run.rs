//! Long run of the streaming estimator: `N` pushes into a sliding window, with the streamed
//! entropies and metrics checked against a batch recomputation of the same window every
//! `--check-every` pushes (and at the end). Prints the largest difference seen and the
//! throughput; exits with status 1 if the difference exceeds `--tolerance` (default 1e-9 bits).
//!
//! ```sh
//! cargo run --release --example long_run -- [--updates 100000000] [--window 256] [--bins 16] \
//!     [--check-every 1000000] [--seed 1] [--tolerance 1e-9]
//! ```

use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use infotwin::metrics::{
    triple_metrics, EntanglementMetrics, EntropyEstimator, MetricsError, WindowedEntropies,
};

/// Command-line flags.
#[derive(Parser, Debug, Clone)]
#[command(about = "Streaming vs batch entropies over a very long run")]
struct Args {
    /// Number of pushes.
    #[arg(long, default_value_t = 100_000_000)]
    updates: u64,
    /// Sliding window, in triples.
    #[arg(long, default_value_t = 256)]
    window: usize,
    /// Symbols per variable (S, A, S').
    #[arg(long, default_value_t = 16)]
    bins: u32,
    /// Pushes between two batch recomputations.
    #[arg(long, default_value_t = 1_000_000)]
    check_every: u64,
    /// Seed of the symbol stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Largest allowed difference, bits.
    #[arg(long, default_value_t = 1e-9)]
    tolerance: f64,
}

/// What a run measured.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    /// Pushes performed.
    updates: u64,
    /// Batch recomputations performed.
    checks: u64,
    /// Largest |streamed − batch| over every entropy and metric, both estimators, bits.
    max_diff: f64,
    /// Index of the push after which `max_diff` was seen.
    worst_at: u64,
    /// Pushes per second, including one metrics read per push.
    updates_per_s: f64,
    /// Sum of the streamed ψ (keeps the per-push read from being optimised away).
    psi_sum: f64,
}

/// splitmix64: a small, seedable generator with a full-period stream.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Largest difference between two sets of metrics, over every field.
fn diff(a: &EntanglementMetrics, b: &EntanglementMetrics) -> f64 {
    [
        (a.h_s, b.h_s),
        (a.h_a, b.h_a),
        (a.h_s_next, b.h_s_next),
        (a.h_sa, b.h_sa),
        (a.h_a_s_next, b.h_a_s_next),
        (a.h_s_s_next, b.h_s_s_next),
        (a.h_sa_s_next, b.h_sa_s_next),
        (a.psi, b.psi),
        (a.asymmetry, b.asymmetry),
        (a.memory, b.memory),
        (a.bipredictability, b.bipredictability),
    ]
    .iter()
    .map(|&(x, y)| (x - y).abs())
    .fold(if a.n == b.n { 0.0 } else { f64::INFINITY }, f64::max)
}

/// The streamed metrics against a batch recomputation of the window, both estimators.
fn check(est: &WindowedEntropies) -> f64 {
    let n = est.len();
    let (mut s, mut a, mut sn) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for (x, y, z) in est.samples() {
        s.push(x);
        a.push(y);
        sn.push(z);
    }
    [EntropyEstimator::PlugIn, EntropyEstimator::MillerMadow]
        .iter()
        .map(|&e| match triple_metrics(&s, &a, &sn, e) {
            Ok(batch) => diff(&est.metrics(e), &batch),
            Err(_) => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Runs the stream. The symbols are a structured loop, not noise: `S'` follows `S` and `A`
/// most of the time (so that ψ and μψ are far from 0), with random jumps.
fn run(args: &Args) -> Result<Outcome, MetricsError> {
    let k = args.bins.max(1);
    let mut est = WindowedEntropies::new(k, k, k, args.window)?;
    let mut state = args.seed;
    let mut s = 0u32;
    let (mut checks, mut max_diff, mut worst_at, mut psi_sum) = (0u64, 0.0f64, 0u64, 0.0);
    let every = args.check_every.max(1);
    let start = Instant::now();
    for t in 0..args.updates {
        let r = next(&mut state);
        let a = ((r >> 8) % k as u64) as u32;
        let s_next = if r % 4 == 0 {
            ((r >> 40) % k as u64) as u32
        } else {
            (s + a / 2 + 1) % k
        };
        est.push(s, a, s_next)?;
        psi_sum += est.metrics(EntropyEstimator::PlugIn).psi;
        s = s_next;
        if (t + 1) % every == 0 || t + 1 == args.updates {
            let d = check(&est);
            checks += 1;
            if d > max_diff {
                max_diff = d;
                worst_at = t;
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    Ok(Outcome {
        updates: args.updates,
        checks,
        max_diff,
        worst_at,
        updates_per_s: args.updates as f64 / secs.max(1e-9),
        psi_sum,
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    let out = match run(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    println!(
        "updates {}  window {}  bins {}  checks {}  max diff {:.3e} bits (after push {})  \
         throughput {:.1} M updates/s  (mean psi {:.4} bits)",
        out.updates,
        args.window,
        args.bins,
        out.checks,
        out.max_diff,
        out.worst_at,
        out.updates_per_s / 1e6,
        out.psi_sum / out.updates.max(1) as f64
    );
    if out.max_diff <= args.tolerance {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "drift {:.3e} bits exceeds the tolerance {:.1e}",
            out.max_diff, args.tolerance
        );
        ExitCode::from(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(updates: u64, window: usize, bins: u32, check_every: u64) -> Args {
        Args {
            updates,
            window,
            bins,
            check_every,
            seed: 7,
            tolerance: 1e-9,
        }
    }

    #[test]
    fn short_runs_stay_within_1e9_bits_of_batch() {
        // compact storage, wide storage (window past 65 535), and a window longer than the run
        for a in [
            args(200_000, 256, 16, 9_973),
            args(150_000, 70_000, 8, 50_000),
            args(5_000, 10_000, 50, 777),
        ] {
            let o = run(&a).unwrap();
            assert_eq!(o.updates, a.updates);
            assert!(o.checks >= a.updates / a.check_every);
            assert!(o.max_diff <= 1e-9, "{a:?}: {o:?}");
            assert!(o.psi_sum > 0.0);
        }
    }

    #[test]
    fn a_bad_configuration_is_an_error() {
        assert!(run(&args(10, 0, 4, 1)).is_err());
    }
}

//! Times the streaming push on a given stream of `(s, a, s')` triples: each triple is pushed
//! into a sliding window and ψ, Λψ, μψ are read, as `benches/window_update.rs` does, and the
//! mean cost per update is printed as one JSON line. `scripts/peer_bench.py` runs it on the
//! same stream as its Python peers.
//!
//! ```sh
//! cargo run --release --example stream_push -- --bins 16 --window 256 --input triples.u32
//! cargo run --release --example stream_push -- --bins 16 --window 1024 --generate 1000000
//! ```
//!
//! `--input` is a file of little-endian `u32` values, three per triple (`s, a, s'`), as numpy's
//! `array.astype('<u4').tofile(path)` writes it; `--generate N` makes `N` uniformly random
//! triples from `--seed` instead. `--passes P` (default 1) pushes the stream `P` times into the
//! same window (the window keeps sliding). The output reports the mean over all pushes of one
//! push plus one metrics read, and the metrics of the final window (to compare with a
//! recomputation by another implementation).

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

use infotwin::metrics::{EntropyEstimator, WindowedEntropies};

struct Args {
    bins: u32,
    window: usize,
    input: Option<String>,
    generate: usize,
    seed: u64,
    passes: usize,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        bins: 16,
        window: 256,
        input: None,
        generate: 0,
        seed: 1,
        passes: 1,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--bins" => a.bins = value()?.parse().map_err(|e| format!("--bins: {e}"))?,
            "--window" => a.window = value()?.parse().map_err(|e| format!("--window: {e}"))?,
            "--input" => a.input = Some(value()?),
            "--generate" => {
                a.generate = value()?.parse().map_err(|e| format!("--generate: {e}"))?
            }
            "--seed" => a.seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--passes" => a.passes = value()?.parse().map_err(|e| format!("--passes: {e}"))?,
            other => return Err(format!("unknown flag {other}")),
        }
    }
    if a.input.is_some() == (a.generate > 0) {
        return Err("give exactly one of --input FILE and --generate N".into());
    }
    if a.passes == 0 {
        return Err("--passes must be at least 1".into());
    }
    Ok(a)
}

/// splitmix64.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn load(a: &Args) -> Result<Vec<(u32, u32, u32)>, String> {
    if let Some(path) = &a.input {
        let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
        if bytes.len() % 12 != 0 {
            return Err(format!(
                "{path}: {} bytes is not a whole number of u32 triples",
                bytes.len()
            ));
        }
        let word = |c: &[u8]| u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        Ok(bytes
            .chunks_exact(12)
            .map(|t| (word(&t[0..4]), word(&t[4..8]), word(&t[8..12])))
            .collect())
    } else {
        let mut st = a.seed;
        let b = a.bins.max(1) as u64;
        Ok((0..a.generate)
            .map(|_| {
                let s = (next(&mut st) % b) as u32;
                let act = (next(&mut st) % b) as u32;
                let sn = (next(&mut st) % b) as u32;
                (s, act, sn)
            })
            .collect())
    }
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let data = match load(&args) {
        Ok(d) if !d.is_empty() => d,
        Ok(_) => {
            eprintln!("error: empty stream");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut est = match WindowedEntropies::new(args.bins, args.bins, args.bins, args.window) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut psi_sum = 0.0;
    let start = Instant::now();
    for _ in 0..args.passes {
        for &(s, a, sn) in &data {
            if est.push(s, a, sn).is_err() {
                continue; // counted in `rejected`
            }
            let m = est.metrics(EntropyEstimator::PlugIn);
            psi_sum += black_box(m.psi + m.asymmetry + m.memory);
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let updates = (data.len() * args.passes) as f64;
    let m = est.metrics(EntropyEstimator::PlugIn);
    println!(
        "{{\"bins\":{},\"window\":{},\"updates\":{},\"rejected\":{},\"ns_per_update\":{:.2},\
         \"final_psi\":{:.12},\"final_asymmetry\":{:.12},\"final_memory\":{:.12},\
         \"final_h_s\":{:.12},\"final_h_sa_s_next\":{:.12},\"psi_sum\":{:.6}}}",
        args.bins,
        args.window,
        updates as u64,
        est.rejected(),
        secs * 1e9 / updates,
        m.psi,
        m.asymmetry,
        m.memory,
        m.h_s,
        m.h_sa_s_next,
        psi_sum
    );
    ExitCode::SUCCESS
}

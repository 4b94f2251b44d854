//! Determinism across processes: each example, in its default mode (the twin learns its
//! baseline, detects and adapts the MPC), run twice as separate processes with the same seed,
//! writes a byte-identical `timeseries.csv` and `metrics.svg` and the same `summary.json` apart
//! from its wall-clock fields.
//!
//! The examples are built in release (`cargo build --release --example NAME`, into this test's
//! target directory: a debug build would take minutes to learn a baseline), so after a change
//! to the crate the first run pays a release build and the baseline learning (about 90 s on 2
//! cores); the tests are `#[ignore]`d to keep `cargo test` fast. Run them with
//!
//! ```text
//! cargo test --release --test determinism -- --ignored
//! ```
//!
//! The first two load a baseline learned once, by the examples themselves, into
//! `<target>/infotwin-determinism/` (6 s when it and the build are there); the third has the
//! first process learn a fresh baseline (`--rebuild-baseline`) and the second load the saved
//! file — the two ways a user's runs get their baseline.
#![cfg(all(feature = "mpc", feature = "report"))]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The `summary.json` fields measured with the wall clock (controller, twin and feedback
/// timings in µs, their ratios, and the `twin_cost` breakdown): everything else must be
/// identical.
const WALL_CLOCK_FIELDS: [&str; 5] = [
    "mpc_solve_us",
    "twin_update_us",
    "feedback_update_us",
    "twin_overhead_ratio",
    "twin_cost",
];

/// The target directory this test was built into (`<target>/<profile>/deps/<test>`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().nth(3).unwrap().to_path_buf()
}

/// The example's release binary, built if needed.
fn example(name: &str) -> PathBuf {
    let target = target_dir();
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet", "--example", name])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("CARGO_TARGET_DIR", &target)
        .status()
        .unwrap();
    assert!(status.success(), "cargo build --release --example {name}");
    let bin = target.join("release").join("examples").join(name);
    assert!(bin.is_file(), "{}", bin.display());
    bin
}

/// Runs `bin` with `args` into `out`.
fn run(bin: &Path, args: &[&str], out: &Path) {
    let o = Command::new(bin)
        .args(args)
        .arg("--quiet")
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} {args:?}: {}",
        bin.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `summary.json` without its wall-clock fields.
fn summary(dir: &Path) -> serde_json::Map<String, serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    let mut v: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text).unwrap();
    for f in WALL_CLOCK_FIELDS {
        assert!(v.remove(f).is_some(), "summary.json has no {f}");
    }
    v
}

/// Two processes of `example` with `args`. With `learn`, the first learns and saves a fresh
/// baseline and the second loads it; without, both load the one cached in the target
/// directory (learned by the first process when it is missing or does not fit the build).
/// Returns the summary.
fn twice(
    example_name: &str,
    args: &[&str],
    learn: bool,
) -> serde_json::Map<String, serde_json::Value> {
    let bin = example(example_name);
    let dir = std::env::temp_dir().join(format!(
        "infotwin-determinism-{example_name}-{learn}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let baseline = if learn {
        dir.join("baseline.json")
    } else {
        target_dir()
            .join("infotwin-determinism")
            .join(format!("{example_name}-baseline.json"))
    };
    let b = baseline.to_str().unwrap();
    let (a_out, b_out) = (dir.join("a"), dir.join("b"));
    let mut first = args.to_vec();
    first.extend(["--baseline", b]);
    if learn {
        first.push("--rebuild-baseline");
    }
    run(&bin, &first, &a_out);
    assert!(baseline.is_file());
    let mut second = args.to_vec();
    second.extend(["--baseline", b]);
    run(&bin, &second, &b_out);
    for file in ["timeseries.csv", "metrics.svg"] {
        let (x, y) = (
            std::fs::read(a_out.join(file)).unwrap(),
            std::fs::read(b_out.join(file)).unwrap(),
        );
        assert!(x.len() > 1000, "{file}: {} bytes", x.len());
        assert!(
            x == y,
            "{example_name} {args:?}: {file} differs between two processes"
        );
    }
    let (sa, sb) = (summary(&a_out), summary(&b_out));
    assert_eq!(
        sa, sb,
        "{example_name} {args:?}: summary.json differs between two processes"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    sa
}

/// The run did what the default mode does: the twin detected the fault and adapted the MPC.
fn detected_and_adapted(s: &serde_json::Map<String, serde_json::Value>) {
    assert_eq!(s["diverged"], false);
    assert!(s["controller"].as_str().unwrap().contains("twin adapt"));
    assert!(!s["detections"].as_array().unwrap().is_empty(), "{s:?}");
    assert!(!s["adaptations"].as_array().unwrap().is_empty(), "{s:?}");
}

/// A UAV flight with a fault the twin detects and adapts to within 60 s. (The default paper
/// policy moves a law only while that law's own metric crosses its threshold, so the flight
/// must run past the first detections: at 30 s this one has detected but not yet adapted.)
const UAV: [&str; 6] = ["--scenario", "payload", "--seed", "3", "--duration", "60"];
/// A CSTR run with a fault the twin detects and adapts to within 120 min (at 60 min it has
/// detected but not yet adapted, for the same reason).
const CSTR: [&str; 6] = [
    "--scenario",
    "feed-temp",
    "--seed",
    "3",
    "--duration",
    "120",
];

#[test]
#[ignore = "builds the examples in release: cargo test --release --test determinism -- --ignored"]
fn uav_default_mode_is_identical_across_processes() {
    detected_and_adapted(&twice("uav", &UAV, false));
}

#[test]
#[ignore = "builds the examples in release: cargo test --release --test determinism -- --ignored"]
fn cstr_default_mode_is_identical_across_processes() {
    detected_and_adapted(&twice("cstr", &CSTR, false));
}

#[test]
#[ignore = "learns two baselines (a minute or two in release)"]
fn a_learned_baseline_and_its_saved_copy_give_identical_runs() {
    detected_and_adapted(&twice("uav", &UAV, true));
    detected_and_adapted(&twice("cstr", &CSTR, true));
}

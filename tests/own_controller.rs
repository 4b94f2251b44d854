//! The tutorial `examples/own_controller.rs`, run as a user runs it: its last line of output
//! is one JSON object with `far_per_hour` (a finite rate), `detected`, `delay_s` and `cause`,
//! consistent with each other, and two processes print the same output byte for byte.
//!
//! The example is built in release into this test's target directory (`cargo build --release
//! --example own_controller`; the run itself takes about a second, a debug build of the fit
//! far longer), so after a change to the crate the first run pays a release build; the test is
//! `#[ignore]`d to keep `cargo test` fast. Run it with
//!
//! ```text
//! cargo test --release --test own_controller -- --ignored
//! ```
#![cfg(all(feature = "std", feature = "report"))]

use std::path::PathBuf;
use std::process::Command;

/// The target directory this test was built into (`<target>/<profile>/deps/<test>`).
fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.ancestors().nth(3).unwrap().to_path_buf()
}

/// The example's standard output, building it first if needed.
fn run_example() -> String {
    let target = target_dir();
    let status = Command::new(env!("CARGO"))
        .args([
            "build",
            "--release",
            "--quiet",
            "--example",
            "own_controller",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("CARGO_TARGET_DIR", &target)
        .status()
        .unwrap();
    assert!(
        status.success(),
        "cargo build --release --example own_controller"
    );
    let bin = target
        .join("release")
        .join("examples")
        .join("own_controller");
    let out = Command::new(&bin).output().unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        bin.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
#[ignore = "builds the example in release; run with --release -- --ignored"]
fn the_tutorial_ends_with_its_json_summary_and_is_deterministic() {
    let first = run_example();
    let last = first.lines().last().expect("the example printed nothing");
    let v: serde_json::Value = serde_json::from_str(last).expect("the last line is not JSON");
    let far = v["far_per_hour"]
        .as_f64()
        .expect("far_per_hour is a number");
    assert!(far.is_finite() && far >= 0.0, "far_per_hour = {far}");
    let detected = v["detected"].as_bool().expect("detected is a bool");
    let (delay, cause) = (&v["delay_s"], &v["cause"]);
    assert!(
        v.get("delay_s").is_some() && v.get("cause").is_some(),
        "{last}"
    );
    if detected {
        // a detection has a delay within the deadline and the cause named at the alarm
        let d = delay.as_f64().expect("a detection has a delay");
        assert!(d >= 0.0 && d <= v["deadline_s"].as_f64().unwrap(), "{last}");
        assert!(cause.is_string(), "{last}");
    } else {
        assert!(delay.is_null() && cause.is_null(), "{last}");
    }
    // the held-out rate was measured on at least the hours the verification needed
    assert!(v["held_out_hours"].as_f64().unwrap() >= v["verification_hours"].as_f64().unwrap());
    // same seeds, same output, in another process
    assert_eq!(
        first,
        run_example(),
        "two processes printed different output"
    );
}

//! Failure bookkeeping of batch jobs: a plan whose runs fail on purpose keeps the others'
//! results, lists the failures with label, seed and error, and fails as a whole exactly when
//! the share of failures exceeds the policy.
#![cfg(feature = "std")]

use infotwin::batch::{
    run_item, BatchError, FailedItem, FailurePolicy, Outcomes, DEFAULT_MAX_FAILED_SHARE,
};
use rayon::prelude::*;

/// One "closed loop" of the plan: a random walk with gain `g` from a seed. It fails when its
/// state stops being finite (g = 10 runs away), returns an error on seed 13, and panics on
/// seed 17 (a bug inside a run).
fn simulate(label: &str, seed: u64) -> Result<f64, String> {
    let g = if label == "runaway" { 10.0 } else { 0.5 };
    if seed == 17 {
        panic!("index out of bounds in run {seed} (on purpose)");
    }
    if seed == 13 {
        return Err("solver failed (on purpose)".into());
    }
    let mut st = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut x = 0.0f64;
    for _ in 0..400 {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        let w = (st >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        x = g * x + w;
    }
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("estimate value {x} is not finite"))
    }
}

/// The plan: 40 seeds of a stable loop, and 2 seeds of a runaway one.
fn plan() -> Vec<(&'static str, u64)> {
    let mut p: Vec<(&'static str, u64)> = (0..40).map(|s| ("nominal", s)).collect();
    p.extend([("runaway", 100), ("runaway", 101)]);
    p
}

#[test]
fn failed_runs_are_listed_and_the_others_kept() {
    let plan = plan();
    // run in parallel like the examples, collect in plan order
    let results: Vec<Result<f64, String>> = plan
        .par_iter()
        .map(|&(label, seed)| run_item(|| simulate(label, seed)))
        .collect();
    let out = Outcomes::from_results(
        plan.iter()
            .zip(results)
            .map(|(&(label, seed), r)| (label, Some(seed), r)),
    );
    assert_eq!(out.len(), 42);
    // seeds 13 (error), 17 (panic), and both runaways failed; nothing else
    let failed: Vec<(usize, &str, Option<u64>)> = out
        .failed()
        .iter()
        .map(|f| (f.index, f.label.as_str(), f.seed))
        .collect();
    assert_eq!(
        failed,
        [
            (13, "nominal", Some(13)),
            (17, "nominal", Some(17)),
            (40, "runaway", Some(100)),
            (41, "runaway", Some(101))
        ]
    );
    assert_eq!(out.failed()[0].error, "solver failed (on purpose)");
    assert_eq!(
        out.failed()[1].error,
        "panicked: index out of bounds in run 17 (on purpose)"
    );
    assert!(
        out.failed()[2].error.ends_with("is not finite"),
        "{}",
        out.failed()[2].error
    );
    // the others' results are kept, each equal to a run of its own, in plan order
    assert_eq!(out.succeeded(), 38);
    for (i, &(label, seed)) in plan.iter().enumerate() {
        match out.get(i) {
            Some(&v) => assert_eq!(Ok(v), simulate(label, seed), "item {i}"),
            None => assert!(out.failed().iter().any(|f| f.index == i), "item {i}"),
        }
    }
    let kept: Vec<f64> = out.successes().copied().collect();
    assert_eq!(kept.len(), 38);
    assert_eq!(kept[13], simulate("nominal", 14).unwrap());
    assert!((out.failed_share() - 4.0 / 42.0).abs() < 1e-15);
    // 4 of 42 is 9.5 %: over the default 5 %, within 10 %
    match out.check(&FailurePolicy::default()) {
        Err(BatchError::TooManyFailed {
            failed,
            items,
            failures,
            ..
        }) => {
            assert_eq!((failed, items), (4, 42));
            assert_eq!(failures, out.failed());
        }
        other => panic!("{other:?}"),
    }
    assert!(out.check(&FailurePolicy::new(0.1).unwrap()).is_ok());
    // the message names every failed item with its seed
    let msg = out
        .check(&FailurePolicy::default())
        .unwrap_err()
        .to_string();
    for needle in [
        "4 of 42",
        "nominal seed 13: solver failed",
        "nominal seed 17: panicked",
        "runaway seed 100",
        "runaway seed 101",
    ] {
        assert!(msg.contains(needle), "{needle} not in: {msg}");
    }
}

#[test]
fn the_policy_fails_the_job_exactly_when_the_share_is_exceeded() {
    assert_eq!(
        FailurePolicy::default().max_failed_share,
        DEFAULT_MAX_FAILED_SHARE
    );
    assert_eq!(DEFAULT_MAX_FAILED_SHARE, 0.05);
    for items in [1usize, 7, 20, 40, 100, 333] {
        for share in [0.0, 0.05, 0.1, 0.29, 0.5, 1.0] {
            let policy = FailurePolicy::new(share).unwrap();
            for failed in 0..=items {
                let mut out: Outcomes<()> = Outcomes::new();
                for i in 0..items {
                    let r: Result<(), &str> = if i < failed { Err("boom") } else { Ok(()) };
                    out.push("item", Some(i as u64), r);
                }
                // the rule in exact rationals: failed / items > share, share = p / q
                let (p, q) = rational(share);
                let exceeded = (failed as u128) * q > p * items as u128;
                assert_eq!(
                    out.check(&policy).is_err(),
                    exceeded,
                    "{failed} of {items} at {share}"
                );
            }
        }
    }
    // an empty batch fails nothing; a bad share is refused
    assert!(Outcomes::<()>::new()
        .check(&FailurePolicy::new(0.0).unwrap())
        .is_ok());
    for bad in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            FailurePolicy::new(bad),
            Err(BatchError::InvalidShare(_))
        ));
    }
}

/// The shares above as exact fractions.
fn rational(share: f64) -> (u128, u128) {
    let q = 100u128;
    let p = (share * 100.0).round() as u128;
    assert_eq!(p as f64 / 100.0, share);
    (p, q)
}

#[test]
fn failed_items_display_their_label_seed_and_error() {
    let f = FailedItem {
        index: 3,
        label: "payload severity 0.5".into(),
        seed: Some(7011),
        error: "controller: estimate value 0 is not finite".into(),
    };
    assert_eq!(
        f.to_string(),
        "payload severity 0.5 seed 7011: controller: estimate value 0 is not finite"
    );
    let g = FailedItem { seed: None, ..f };
    assert_eq!(
        g.to_string(),
        "payload severity 0.5: controller: estimate value 0 is not finite"
    );
}

#[cfg(feature = "serde")]
#[test]
fn the_summary_round_trips_through_json() {
    let mut out = Outcomes::new();
    out.push("a", Some(1), Ok::<u8, String>(1));
    out.push("b", None, Err::<u8, String>("bad file".into()));
    let s = out.summary(&FailurePolicy::default());
    assert_eq!((s.items, s.failed), (2, 1));
    let text = serde_json::to_string(&s).unwrap();
    let back: infotwin::batch::BatchSummary = serde_json::from_str(&text).unwrap();
    assert_eq!(back, s);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["failures"][0]["label"], "b");
    assert_eq!(v["failures"][0]["seed"], serde_json::Value::Null);
    assert_eq!(v["failures"][0]["error"], "bad file");
    assert_eq!(v["failures"][0]["index"], 1);
}

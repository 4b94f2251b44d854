//! The example's tests: short runs, injected faults, determinism, the validation study on one
//! seed, and the command line.

use super::*;
use infotwin::twin::Twin;
use run::{Setup, TwinMode};

run::checks::shared_tests!(Reactor, "7200");

fn metrics_twin() -> Twin {
    let s = vec![-5.0, -0.5, -0.1, 0.1, 0.5, 5.0];
    let a = vec![250.0, 290.0, 298.0, 302.0, 310.0, 350.0];
    Twin::new(channels(&vec![(s, a); 3]), CONTROL_DT_S)
}

#[test]
fn short_closed_loop_holds_the_unstable_point_and_follows_a_set_point_change() {
    // 30 min: the first set-point change (350 -> 355 K from 20 min) is under way
    let mut setup = Setup::<Reactor>::bare(Scenario::Nominal, 1, 30.0);
    setup.twin = Some(metrics_twin());
    let r = run::fly(setup).unwrap();
    assert!(r.diverged_at_s.is_none());
    assert_eq!(r.solver_failures, 0);
    assert_eq!(r.errors.len(), 600);
    let max = r.errors.iter().map(|e| e.1).fold(0.0, f64::max);
    let rms = (r.errors.iter().map(|e| e.1 * e.1).sum::<f64>() / 600.0).sqrt();
    eprintln!("30 min CSTR: tracking rms {rms:.3} K, max {max:.3} K");
    assert!(max < 3.0 && rms < 1.0, "rms {rms} K, max {max} K");
    let psi = r.log.column("psi_T").unwrap();
    assert!(psi.last().unwrap().is_finite() && *psi.last().unwrap() > 0.0);
}

#[test]
fn faults_are_survived_counted_and_reproducible() {
    let go = || {
        let mut setup = Setup::<Reactor>::bare(Scenario::FeedTemp, 4, 10.0);
        setup.twin = Some(metrics_twin());
        setup.faults = run::Faults::at_rates(0.05, 0.01).stopping_twin_at(300.0);
        run::fly(setup).unwrap()
    };
    let (a, b) = (go(), go());
    assert!(a.diverged_at_s.is_none());
    assert!(a.solver_failures > 0 && a.rec.rejected_measurements() > 0);
    assert_eq!(a.rec.twin_stopped_at_s(), Some(300.0));
    let mut ca = Vec::new();
    let mut cb = Vec::new();
    a.log.write_csv_to(&mut ca).unwrap();
    b.log.write_csv_to(&mut cb).unwrap();
    assert!(ca == cb, "same seed, same bytes");
}

/// About 3 s in release but over a minute in a debug build: `.ci/run` runs it with
/// `cargo test --release --example cstr -- --ignored`.
#[test]
#[ignore = "slow in debug builds; CI runs it in release"]
fn validation_study_runs_end_to_end_on_one_seed() {
    let dir = std::env::temp_dir().join(format!("cstr-validation-{}", std::process::id()));
    let st = cli::settings(std::path::Path::new(cli::PROTOCOL), "cstr", 1, 1, true).unwrap();
    let v = infotwin::study::run(&plan(70.0), &st, &dir, &()).unwrap();
    infotwin::study::write_validation(&dir, &v, true).unwrap();
    assert_eq!(v.scenarios.len(), 4);
    // the quick sweep, and the information-only twin's configuration
    assert_eq!(v.configs.len(), 3);
    for s in &v.scenarios {
        for r in [
            s.detection_rate.twin,
            s.detection_rate.error_cusum,
            s.detection_rate.innovation_cusum,
        ] {
            assert!((0.0..=1.0).contains(&r));
        }
        assert_eq!(s.details.by_severity.len(), 3);
        assert!(s.rmse_after_fault.fixed.is_some(), "{s:?}");
    }
    let text = std::fs::read_to_string(dir.join("validation.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in ["plant", "seeds", "far_per_hour", "scenarios"] {
        assert!(json.get(key).is_some(), "{key}");
    }
    let sc = &json["scenarios"][0];
    for key in [
        "name",
        "kind",
        "detection_rate",
        "median_delay_s",
        "lead_time_s",
        "spearman_psi_vs_error",
        "diagnosis_accuracy",
        "rmse_after_fault",
    ] {
        assert!(sc.get(key).is_some(), "{key}");
    }
    for key in [
        "fixed",
        "paper_policy",
        "paper_any_alarm",
        "cause_routed",
        "cause_routed_observer",
        "best_policy",
        "offset_free",
    ] {
        assert!(sc["rmse_after_fault"].get(key).is_some(), "{key}");
    }
    // every controller has its safety-tube count, and the thresholds were verified on
    // held-out runs (a factor of at least 1)
    for s in &v.scenarios {
        assert_eq!(s.details.tube_violation_s.len(), 6, "{s:?}");
        assert_eq!(s.details.runs_outside_tube.len(), 6, "{s:?}");
        // fixed, paper (own triggers and any alarm), cause-routed (alone and on the
        // offset-free MPC), offset-free: each ran
        let names: Vec<&str> = s.details.rmse.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(
            names,
            [
                "fixed",
                "paper_policy",
                "paper_any_alarm",
                "cause_routed",
                "cause_routed_observer",
                "offset_free"
            ]
        );
        assert!(s.details.rmse.iter().all(|r| r.1.is_some()), "{s:?}");
    }
    assert!(v.twin_threshold_factor >= 1.0 && v.classical_threshold_factors[0] >= 1.0);
    assert_eq!(v.nominal_runs[4], 4);
    // the figures exist and are SVG
    // sensitivity, severity, a delay-vs-false-alarms figure per fault, two runs
    assert_eq!(v.figures.len(), 8, "{:?}", v.figures);
    for f in &v.figures {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(svg.starts_with("<svg") || svg.contains("<svg"), "{f}");
    }
    let md = infotwin::study::markdown(&v, "test");
    assert!(md.contains("### Verdict") && md.contains("| catalyst-decay |"));
    assert!(md.contains("![figures/cstr-sensitivity.svg]"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_interface() {
    let a = parse([
        "cstr",
        "--scenario",
        "fouling",
        "--duration",
        "30",
        "--quiet",
    ])
    .unwrap();
    assert_eq!(
        (a.scenario.as_str(), a.duration, a.quiet),
        ("fouling", 30.0, true)
    );
    let d = parse(["cstr"]).unwrap();
    assert_eq!((d.seed, d.duration, d.twin), (1, 120.0, TwinMode::Adapt));
}

//! The example's tests: short flights, injected faults, determinism, and the command line.

use super::*;
use infotwin::twin::Twin;
use run::Setup;

run::checks::shared_tests!(Uav, "60");

#[test]
fn short_mpc_flight_tracks_the_reference() {
    // a twin without baseline: metrics only
    let mut setup = Setup::<Uav>::bare(Scenario::Nominal, 1, 5.0);
    setup.twin = Some(metrics_twin());
    let f = run::fly(setup).unwrap();
    assert!(f.twin.is_some() && f.rec.detections().is_empty());
    assert!(f.diverged_at_s.is_none());
    assert_eq!(f.log.rows().len(), 250);
    let max = f
        .log
        .rows()
        .iter()
        .map(|r| r.tracking_error)
        .fold(0.0, f64::max);
    eprintln!("5 s MPC flight: max tracking error {max:.4} m");
    assert_eq!(f.solver_failures, 0);
    assert_eq!(f.rec.controller_us().len(), 250);
    // the twin's windows filled and produced finite metrics
    let last = f.log.rows().last().unwrap();
    assert_eq!(last.twin.len(), 3);
    assert!(last.twin.iter().all(|m| m.psi.is_finite() && m.psi > 0.0));
    assert!(max < 0.3, "max tracking error {max} m");
}

/// A metrics-only twin on fixed edges (no baseline to learn).
fn metrics_twin() -> Twin {
    let e = vec![-1.0, -0.05, -0.01, 0.01, 0.05, 1.0];
    let a = vec![-6.0, -1.0, -0.2, 0.2, 1.0, 6.0];
    Twin::new(channels(&vec![(e, a); 3]), controller::CONTROL_DT_S)
}

#[test]
fn injected_faults_are_survived_and_counted() {
    let mut setup = Setup::<Uav>::bare(Scenario::Nominal, 2, 4.0);
    setup.twin = Some(metrics_twin());
    setup.faults = run::Faults::at_rates(0.2, 0.1).stopping_twin_at(2.0);
    let f = run::fly(setup).unwrap();
    assert!(f.diverged_at_s.is_none());
    // 200 cycles: about 40 failed solves and 20 lost measurements
    assert!(
        (20..70).contains(&f.solver_failures),
        "{}",
        f.solver_failures
    );
    assert!(
        (5..40).contains(&f.rec.rejected_measurements()),
        "{}",
        f.rec.rejected_measurements()
    );
    assert_eq!(f.rec.twin_stopped_at_s(), Some(2.0));
    assert!(f.twin.is_none());
    // the twin's columns are NaN once it is gone, finite before
    let rows = f.log.rows();
    assert!(rows[90].twin.iter().all(|m| m.psi.is_finite()));
    assert!(rows[150].twin.iter().all(|m| m.psi.is_nan()));
    let max = rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max);
    assert!(max < 0.3, "max tracking error {max} m");
}

#[test]
fn same_seed_gives_a_byte_identical_timeseries() {
    let dir = std::env::temp_dir().join(format!("uav-determinism-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut files = Vec::new();
    for run in 0..2 {
        let mut setup = Setup::<Uav>::bare(Scenario::Turbulence, 5, 2.0);
        setup.twin = Some(metrics_twin());
        setup.faults = run::Faults::at_rates(0.05, 0.01);
        let f = run::fly(setup).unwrap();
        let path = dir.join(format!("timeseries-{run}.csv"));
        output::write_timeseries_csv(&path, &f.log).unwrap();
        files.push(std::fs::read(&path).unwrap());
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(files[0].len() > 10_000);
    assert!(files[0] == files[1], "timeseries.csv differs between runs");
}

#[test]
fn same_seed_same_flight() {
    let a = run::fly(Setup::<Uav>::bare(Scenario::Turbulence, 3, 1.0)).unwrap();
    let b = run::fly(Setup::<Uav>::bare(Scenario::Turbulence, 3, 1.0)).unwrap();
    assert_eq!(a.log, b.log);
}

#[test]
fn cli_interface() {
    let a = parse([
        "uav",
        "--scenario",
        "payload",
        "--seed",
        "7",
        "--duration",
        "5",
        "--out",
        "x",
        "--quiet",
    ])
    .unwrap();
    assert_eq!(
        (a.scenario.as_str(), a.seed, a.duration, a.quiet),
        ("payload", 7, 5.0, true)
    );
    let d = parse(["uav"]).unwrap();
    assert_eq!(
        (d.scenario.as_str(), d.seed, d.duration, d.out),
        ("nominal", 1, 60.0, None)
    );
    assert!(parse(["uav", "--list-scenarios"]).unwrap().list_scenarios);
    // every listed policy but the gated one is a parameter policy; the gated one
    // switches the controller instead
    for (name, _) in run::policies::<Uav>() {
        assert_eq!(
            run::policy::<Uav>(name).is_ok(),
            name != run::GATED,
            "{name}"
        );
    }
}

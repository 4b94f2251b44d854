//! Eq. 11 in closed loop: a control period that changes at run time
//! (`ClosedLoop::with_base_step`) — the solve cadence, the plant's clock, the twin kept on the
//! nominal grid, and the linear MPC (on the toy integrator of tests/common) re-discretised by
//! the loop's own adjustment.
#![cfg(all(feature = "mpc", feature = "report"))]

use infotwin::estimate::PassThrough;
use infotwin::mpc::{ContinuousModel, LinearMpc};
use infotwin::report::RunRecorder;
use infotwin::runner::{no_hook, ClosedLoop, Cycle, RunnerError};
use infotwin::traits::{Adjustment, Parameter, ParameterSpec, Plant};

mod common;

/// The linear MPC on the toy integrator's model `ẋ = u` (input within ±2), built at the
/// nominal `ts_s` and registering the sampling time down to `min_s` (it re-discretises when
/// told another).
fn mpc(ts_s: f64, min_s: f64) -> LinearMpc {
    let model = ContinuousModel::new(1, 1, &[0.0], &[1.0]).unwrap();
    LinearMpc::builder_continuous(model, ts_s)
        .horizon(20)
        .input_bounds(&[-2.0], &[2.0])
        .parameter(ParameterSpec::new(
            Parameter::SamplingTime,
            ts_s,
            min_s,
            ts_s,
            f64::INFINITY,
        ))
        .build()
        .unwrap()
}

/// Nominal period 0.02 s on a base step of 0.005 s (4 base steps per cycle), one channel
/// with a window longer than the run (its triple count is the number of pushes minus the
/// lag).
fn multirate_loop() -> ClosedLoop<common::Integrator, PassThrough, LinearMpc> {
    ClosedLoop::with_base_step(
        common::integrator(0.3, f64::INFINITY),
        PassThrough::new(1),
        mpc(0.02, 0.005),
        vec![common::loop_channel(1, 2000, 0).unwrap()],
        0.02,
        0.005,
    )
    .unwrap()
}

/// Per cycle: time, period, twin tick, and the twin's triple count.
fn record(
    lp: &mut ClosedLoop<common::Integrator, PassThrough, LinearMpc>,
    cycles: u64,
    log: &mut Vec<(f64, f64, bool, u64)>,
) {
    lp.run(cycles, |_, r| r.fill(0.0), no_hook, &mut |c: &Cycle<'_>| {
        log.push((c.time_s, c.period_s, c.twin_tick, c.twin[0].n));
        true
    })
    .unwrap();
}

#[test]
fn a_shorter_period_mid_run_doubles_the_solves_and_keeps_the_twin_on_its_grid() {
    let mut lp = multirate_loop();
    let mut log = Vec::new();
    record(&mut lp, 100, &mut log); // 2 s at the nominal 0.02 s
    assert!(
        log.iter().all(|e| e.1 == 0.02 && e.2),
        "every nominal cycle ticks"
    );
    // eq. 11 asks for 0.011 s: 2 base steps, 0.01 s
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::SamplingTime,
        value: 0.011,
    });
    let mut after = Vec::new();
    lp.run(1, |_, r| r.fill(0.0), no_hook, &mut |c: &Cycle<'_>| {
        assert_eq!(c.applied.len(), 1);
        assert_eq!(c.applied[0].parameter, Parameter::SamplingTime);
        assert!((c.applied[0].value - 0.01).abs() < 1e-15);
        after.push((c.time_s, c.period_s, c.twin_tick, c.twin[0].n));
        true
    })
    .unwrap();
    record(&mut lp, 199, &mut after); // 2 s more at 0.01 s
    assert_eq!(lp.control_period_s(), 0.01);
    // the MPC predicts at the new period: x⁺ = x + Ts·u
    assert_eq!(lp.controller().sampling_time_s(), 0.01);
    assert!((lp.controller().model().b()[0] - 0.01).abs() < 1e-15);
    assert_eq!((lp.dt_s(), lp.base_step_s()), (0.02, 0.005));
    // the solve cadence: 200 cycles in the 2 s that took 100 before
    assert!(after.iter().all(|e| (e.1 - 0.01).abs() < 1e-15));
    let span = after.last().unwrap().0 - after[0].0;
    assert!((span - 1.99).abs() < 1e-9, "{span}");
    assert!((lp.plant().time_s() - 4.0).abs() < 1e-9);
    // the twin: fed every other cycle (every 0.02 s, as before), so it saw 100 + 100 cycles
    let ticks: Vec<f64> = after.iter().filter(|e| e.2).map(|e| e.0).collect();
    assert_eq!(ticks.len(), 100);
    assert!(ticks.windows(2).all(|w| (w[1] - w[0] - 0.02).abs() < 1e-9));
    // its triple count is the pushes minus the lag of 1: only the ticks were pushed
    assert_eq!(after.last().unwrap().3, 200 - 1);
    // the run's record (summary.json's `adaptations`): one change of sampling_time_s
    let mut fresh = multirate_loop();
    let mut rec = RunRecorder::new(
        vec!["x".into()],
        vec![(Parameter::SamplingTime, 0.02)],
        0.05,
    );
    fresh.queue_adjustment(Adjustment {
        parameter: Parameter::SamplingTime,
        value: 0.01,
    });
    fresh
        .run(50, |_, r| r.fill(0.0), no_hook, &mut rec)
        .unwrap();
    let a = rec.adaptations();
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(
        (a[0].parameter.as_str(), a[0].from, a[0].to, a[0].time_s),
        ("sampling_time_s", 0.02, 0.01, 0.0)
    );
    // stable: the integrator regulated from 0.3 to the band its disturbance forces (0.01·sin(37 t)
    // per plant step, one per cycle: about 1·sin(37 t) per second at 0.01 s, an amplitude near
    // 1/37 ≈ 0.027)
    assert!(lp.plant().x.abs() < 0.08, "x = {}", lp.plant().x);
}

#[test]
fn a_period_off_the_grid_keeps_the_twin_rate_on_average() {
    let mut lp = multirate_loop();
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::SamplingTime,
        value: 0.015, // 3 base steps: not a divisor of the nominal 4
    });
    let mut log = Vec::new();
    record(&mut lp, 400, &mut log); // 6 s
    let ticks: Vec<f64> = log.iter().filter(|e| e.2).map(|e| e.0).collect();
    // 6 s / 0.02 s = 300 ticks, each at most one control period after its grid point
    assert_eq!(ticks.len(), 300);
    for (i, t) in ticks.iter().enumerate() {
        let grid = i as f64 * 0.02;
        assert!(*t >= grid - 1e-9 && *t < grid + 0.015, "tick {i} at {t}");
    }
    // a period above the nominal or below the base step is clamped into 1..=4 base steps
    for (asked, got) in [(0.5, 0.02), (1e-9, 0.005)] {
        lp.queue_adjustment(Adjustment {
            parameter: Parameter::SamplingTime,
            value: asked,
        });
        lp.step(&[0.0, 0.0]).unwrap();
        assert!((lp.control_period_s() - got).abs() < 1e-15, "{asked}");
    }
    // a request that rounds to the period in force is absorbed: neither applied nor refused
    lp.queue_adjustment(Adjustment {
        parameter: Parameter::SamplingTime,
        value: 0.0055,
    });
    let c = lp.step(&[0.0, 0.0]).unwrap();
    assert_eq!((c.applied.len(), c.refused_adjustments), (0, 0));
    assert_eq!(c.period_s, 0.005);
}

#[test]
fn a_base_step_that_does_not_divide_the_period_is_refused() {
    let build = |dt: f64, base: f64| {
        ClosedLoop::with_base_step(
            common::integrator(0.0, f64::INFINITY),
            PassThrough::new(1),
            mpc(0.02, 0.005),
            vec![],
            dt,
            base,
        )
        .err()
    };
    for (dt, base) in [(0.02, 0.003), (0.02, 0.0), (0.02, f64::NAN), (0.02, 0.05)] {
        assert!(
            matches!(build(dt, base), Some(RunnerError::InvalidPeriod(_))),
            "{dt} / {base}"
        );
    }
    // the controller's nominal sampling time must be the loop's period
    assert!(matches!(
        build(0.04, 0.005),
        Some(RunnerError::InvalidPeriod(p)) if p == 0.02
    ));
}

//! The fit pipeline on synthetic recordings (seeded): the fitted file round-trips and holds the
//! required keys, the verification factor is the smallest that holds the rate (against a
//! brute-force scan), `load_or_fit` reuses or refits with a reason, and every formerly silent
//! case of the twin is a typed error.
#![cfg(feature = "report")]

use std::path::PathBuf;
use std::sync::OnceLock;

use infotwin::fit::{
    fit, load_or_fit, nominal_hours_needed, replay, verification_factor, FitData, FitError,
    FitOrigin, FitSpec, FittedTwin, Labels, Recording, RefitReason, FITTED_VERSION,
};
use infotwin::metrics::EntropyEstimator;
use infotwin::twin::{
    ChannelSpec, DetectorSettings, Mode, Twin, TwinChannel, TwinError, MIN_CALIBRATION_BLOCKS,
};

const DT: f64 = 0.02;
const CYCLES: usize = 3000; // 60 s
/// A high target rate keeps the verification short: 3 / 60 h = 3 min, three runs.
const FAR: f64 = 60.0;

mod common;
use common::Rng;

/// x⁺ = 0.9 x + b u + w, u = −0.8 x + v, and an independent AR(1) y; inputs `[x, y]`, action
/// `[u]`. The actuator gain b drops from 0.5 to 0.05 at `fault_s` (none when infinite).
fn record(seed: u64, cycles: usize, dt: f64, fault_s: Option<f64>) -> Recording {
    let labels = match fault_s {
        None => Labels::nominal(Some(seed)),
        Some(t) => Labels {
            scenario: "actuator".into(),
            severity: 1.0,
            fault_onset_s: Some(t),
            cause: Some("model_mismatch".into()),
            seed: Some(seed),
        },
    };
    let mut r = Recording::new(dt, 2, 1, 0, labels).unwrap();
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5eed);
    let (mut x, mut y) = (0.0, 0.0);
    for k in 0..cycles {
        let t = k as f64 * dt;
        let u = -0.8 * x + 0.3 * rng.normal();
        r.push(&[x, y], &[u], x.abs(), &[]).unwrap();
        let b = if fault_s.is_some_and(|f| t >= f) {
            0.05
        } else {
            0.5
        };
        x = 0.9 * x + b * u + 0.2 * rng.normal();
        y = 0.8 * y + 0.3 * rng.normal();
    }
    r
}

fn nominal(seeds: std::ops::Range<u64>) -> Vec<Recording> {
    seeds.map(|s| record(s, CYCLES, DT, None)).collect()
}

fn spec() -> FitSpec {
    let ch = |name: &str, s: Vec<usize>| ChannelSpec {
        name: name.into(),
        s_features: s,
        a_features: vec![0],
        lag: 1,
        window: 100,
        estimator: EntropyEstimator::MillerMadow,
    };
    let mut s = FitSpec::new(DT, vec![ch("x", vec![0]), ch("xy", vec![0, 1])], 4);
    s.far_per_hour = FAR;
    s.data_tag = "tests/fit.rs seeds 1|10-13|20-23|30-32".into();
    s
}

fn data() -> FitData {
    FitData {
        edges: nominal(1..2),
        learning: nominal(10..14),
        calibration: nominal(20..24),
        verification: nominal(30..33),
    }
}

fn fitted() -> &'static FittedTwin {
    static F: OnceLock<FittedTwin> = OnceLock::new();
    F.get_or_init(|| fit(&spec(), &data()).unwrap())
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("infotwin-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Per cycle: every channel's ψ and memory, and the alarms raised (channel, metric, test, time).
type Trace = Vec<(
    Vec<(f64, f64)>,
    Vec<(usize, &'static str, &'static str, f64)>,
)>;

fn trace(twin: &mut Twin, rec: &Recording) -> Trace {
    let mut out = Vec::new();
    replay(twin, rec, |_, t| {
        let r = t.report();
        out.push((
            r.metrics.iter().map(|m| (m.psi, m.memory)).collect(),
            r.detections
                .iter()
                .map(|d| {
                    (
                        d.deviation.channel,
                        d.deviation.metric.name(),
                        d.deviation.test.name(),
                        d.deviation.time_s,
                    )
                })
                .collect(),
        ));
    })
    .unwrap();
    out
}

/// Merged alarms (closer than 100 cycles count as one), counted here apart from the library.
fn merged_alarms(twin: &mut Twin, rec: &Recording) -> u64 {
    let mut times = Vec::new();
    replay(twin, rec, |_, t| {
        times.extend(t.report().detections.iter().map(|d| d.deviation.time_s))
    })
    .unwrap();
    let mut n = 0;
    let mut last = f64::NEG_INFINITY;
    for t in times {
        if t - last > 100.0 * DT {
            n += 1;
            last = t;
        }
    }
    n
}

#[test]
fn a_fitted_file_round_trips_to_identical_reports() {
    let f = fitted();
    let path = temp("round-trip.json");
    f.save(&path).unwrap();
    let back = FittedTwin::load(&path).unwrap();
    assert_eq!(&back, f);
    let fault = record(99, CYCLES, DT, Some(30.0));
    let a = trace(&mut Twin::from_fitted(f).unwrap(), &fault);
    let b = trace(&mut Twin::from_fitted(&back).unwrap(), &fault);
    assert_eq!(a.len(), CYCLES);
    assert_eq!(a, b);
    // the reports compared are not empty: the fault is detected, after its onset
    let alarms: Vec<f64> = a.iter().flat_map(|c| c.1.iter().map(|d| d.3)).collect();
    assert!(!alarms.is_empty(), "the fault was not detected");
    assert!(alarms.iter().all(|&t| t >= 30.0), "{alarms:?}");
    // the rebuilt twin monitors with the file's channels
    let twin = Twin::from_fitted(&back).unwrap();
    assert_eq!(twin.mode(), Mode::Monitoring);
    assert!(twin.is_calibrated());
    assert_eq!(twin.channels()[1].spec().s_features, vec![0, 1]);
}

#[test]
fn the_file_holds_the_required_keys() {
    let v = serde_json::to_value(fitted()).unwrap();
    for k in [
        "version",
        "dt_s",
        "far_per_hour",
        "channels",
        "verification",
        "learning",
        "calibration",
        "edges_from",
    ] {
        assert!(v.get(k).is_some(), "top-level key {k} missing");
    }
    assert_eq!(v["version"], FITTED_VERSION);
    assert_eq!(v["dt_s"], DT);
    assert_eq!(v["far_per_hour"], FAR);
    let chans = v["channels"].as_array().unwrap();
    assert_eq!(chans.len(), 2);
    for c in chans {
        for k in [
            "s_features",
            "a_features",
            "lag",
            "window",
            "estimator",
            "edges",
            "thresholds",
            "stats",
            "distribution",
        ] {
            assert!(c.get(k).is_some(), "channel key {k} missing");
        }
        assert_eq!(c["estimator"], "miller_madow");
        assert!(c["thresholds"]["psi"]["magnitude"].is_number());
    }
    assert_eq!(chans[1]["s_features"], serde_json::json!([0, 1]));
    for k in ["runs", "hours", "alarms", "factor"] {
        assert!(
            v["verification"].get(k).is_some(),
            "verification.{k} missing"
        );
    }
    for role in ["learning", "calibration", "edges_from"] {
        assert!(v[role]["runs"].is_number() && v[role]["hours"].is_number());
    }
    assert_eq!(v["learning"]["runs"], 4);
    assert_eq!(v["verification"]["runs"], 3);
    assert_eq!(v["verification"]["skipped"], false);
}

#[test]
fn the_verification_holds_the_rate_with_the_smallest_factor() {
    let f = fitted();
    let v = f.verification;
    let hours = 3.0 * CYCLES as f64 * DT / 3600.0;
    assert!((v.hours - hours).abs() < 1e-12);
    assert_eq!(v.allowed_alarms, (FAR * hours).floor() as u64);
    assert!(v.factor >= 1.0 && v.alarms <= v.allowed_alarms);
    // recount at the final thresholds, here
    let runs = nominal(30..33);
    let count = |f: &FittedTwin| -> u64 {
        runs.iter()
            .map(|r| merged_alarms(&mut Twin::from_fitted(f).unwrap(), r))
            .sum()
    };
    assert_eq!(count(f), v.alarms);
    // the calibrated thresholds (factor 1) raised what the file says
    let mut unscaled = f.clone();
    let mut scaled_down = f.clone();
    for (u, d) in unscaled.channels.iter_mut().zip(&mut scaled_down.channels) {
        for t in u.thresholds.iter_mut().flatten().flatten() {
            *t /= v.factor;
        }
        for t in d.thresholds.iter_mut().flatten().flatten() {
            *t /= 1.002;
        }
    }
    assert_eq!(count(&unscaled), v.alarms_at_calibration);
    eprintln!(
        "verification: factor {}, {} alarms at the calibration, {} after, {} allowed",
        v.factor, v.alarms_at_calibration, v.alarms, v.allowed_alarms
    );
    if v.factor > 1.0 {
        // smallest: 0.2 % lower and the verification runs raise too many
        assert!(count(&scaled_down) > v.allowed_alarms);
    } else {
        assert!(v.alarms_at_calibration <= v.allowed_alarms);
    }
}

/// Run `i` has alarm peaks; at factor `c` it raises one alarm per peak `≥ c` (its maximum is
/// its largest peak), so the count does not increase with `c`.
fn peaks(seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Rng(seed);
    (0..12)
        .map(|_| {
            let n = (rng.uniform() * 4.0) as usize;
            (0..n).map(|_| 0.3 + 3.0 * rng.uniform()).collect()
        })
        .collect()
}

#[test]
fn verification_factor_matches_a_brute_force_scan() {
    for seed in 1..30u64 {
        let p = peaks(seed);
        let maxima: Vec<f64> = p
            .iter()
            .map(|v| v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            .collect();
        let total = |c: f64| -> u64 { p.iter().flatten().filter(|&&x| x >= c).count() as u64 };
        let count = |c: f64, runs: &[usize]| -> u64 {
            runs.iter()
                .map(|&i| p[i].iter().filter(|&&x| x >= c).count() as u64)
                .sum()
        };
        for allowed in [0u64, 1, 3, 8, 100] {
            let c = verification_factor(&maxima, allowed, count);
            // brute force: the smallest c on a fine grid from 1 with at most `allowed` alarms
            let mut g = 1.0f64;
            let mut prev = None;
            while total(g) > allowed {
                prev = Some(g);
                g *= 1.0 + 1e-4;
            }
            assert!(
                total(c) <= allowed,
                "seed {seed} allowed {allowed}: c = {c}"
            );
            assert!(c >= 1.0);
            if let Some(prev) = prev {
                assert!(c > prev, "seed {seed} allowed {allowed}: {c} <= {prev}");
            } else {
                assert_eq!(c, 1.0, "seed {seed} allowed {allowed}");
            }
            assert!(
                c <= g * (1.0 + 2e-3),
                "seed {seed} allowed {allowed}: {c} vs {g}"
            );
        }
    }
}

#[test]
fn load_or_fit_reuses_a_matching_file_and_refits_a_mismatched_one() {
    let path = temp("load-or-fit.json");
    let _ = std::fs::remove_file(&path);
    let never = || -> Result<FitData, String> { Err("must not be called".into()) };
    let (a, how) = load_or_fit(&path, &spec(), false, || Ok::<_, String>(data())).unwrap();
    assert_eq!(how, FitOrigin::Fitted(RefitReason::Missing));
    assert_eq!(&a, fitted());
    let (b, how) = load_or_fit(&path, &spec(), false, never).unwrap();
    assert_eq!(how, FitOrigin::Loaded);
    assert_eq!(a, b);

    // another period, other bins, another rate, another data tag: refit, saying why
    let mut other = spec();
    other.dt_s = 0.01;
    let err = load_or_fit(&path, &other, false, never).unwrap_err();
    assert!(err.to_string().contains("must not be called"), "{err}");
    let refit = |s: &FitSpec| -> RefitReason {
        match fitted().mismatch(s) {
            Some(r) => r,
            None => panic!("no mismatch found"),
        }
    };
    assert!(matches!(refit(&other), RefitReason::Dt { .. }));
    let mut other = spec();
    other.bins = 5;
    assert!(matches!(refit(&other), RefitReason::Layout(_)));
    let mut other = spec();
    other.channels[1].window = 50;
    assert!(matches!(refit(&other), RefitReason::Layout(_)));
    let mut other = spec();
    other.far_per_hour = 30.0;
    assert!(matches!(refit(&other), RefitReason::Settings(ref s) if s.contains("far_per_hour")));
    let mut other = spec();
    other.data_tag = "other seeds".into();
    assert!(matches!(refit(&other), RefitReason::Settings(ref s) if s.contains("data_tag")));

    // a file of another version, or not a fitted twin at all: refit with that reason
    let text = std::fs::read_to_string(&path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["version"] = serde_json::json!(FITTED_VERSION + 1);
    std::fs::write(&path, v.to_string()).unwrap();
    let (_, how) = load_or_fit(&path, &spec(), false, || Ok::<_, String>(data())).unwrap();
    assert_eq!(
        how,
        FitOrigin::Fitted(RefitReason::Version {
            found: FITTED_VERSION + 1,
            expected: FITTED_VERSION
        })
    );
    std::fs::write(&path, "{ not json").unwrap();
    let (_, how) = load_or_fit(&path, &spec(), false, || Ok::<_, String>(data())).unwrap();
    assert!(matches!(how, FitOrigin::Fitted(RefitReason::Unreadable(_))));
    assert!(how.to_string().contains("unreadable"), "{how}");
    // and the refit file is reused again
    let (_, how) = load_or_fit(&path, &spec(), false, never).unwrap();
    assert_eq!(how, FitOrigin::Loaded);
    let (_, how) = load_or_fit(&path, &spec(), true, || Ok::<_, String>(data())).unwrap();
    assert_eq!(how, FitOrigin::Fitted(RefitReason::Forced));
}

#[test]
fn the_fit_refuses_too_little_or_wrong_data_naming_the_need() {
    // one 60 s calibration run: 2999 triples give 9 blocks of 300 cycles — enough; a 20 s
    // run gives 3
    let mut d = data();
    d.calibration = vec![record(20, 1000, DT, None)];
    match fit(&spec(), &d) {
        Err(FitError::TooLittleCalibration {
            runs: 1,
            blocks,
            blocks_needed,
            runs_needed,
            ..
        }) => {
            assert_eq!(blocks_needed, MIN_CALIBRATION_BLOCKS);
            assert!(blocks < MIN_CALIBRATION_BLOCKS);
            assert_eq!(runs_needed, Some(3), "(1000 − 101) / 300 = 2 blocks a run");
        }
        other => panic!("{other:?}"),
    }
    // verification: 3 / rate hours needed
    assert_eq!(nominal_hours_needed(1.0), 3.0);
    assert!(nominal_hours_needed(0.0).is_nan());
    let mut d = data();
    d.verification.truncate(2);
    let e = fit(&spec(), &d).unwrap_err();
    match &e {
        FitError::TooLittleVerification {
            runs: 2,
            hours_needed,
            runs_needed: Some(3),
            ..
        } => assert!((hours_needed - 3.0 / FAR).abs() < 1e-12),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("3 runs"), "{e}");
    // an explicit lower minimum is accepted and recorded
    let mut s = spec();
    s.min_verification_hours = Some(0.01);
    let f = fit(&s, &d).unwrap();
    assert_eq!(f.verification.min_hours, Some(0.01));
    assert_eq!(f.verification.runs, 2);
    // skipping the verification is recorded
    let mut s = spec();
    s.verify = false;
    d.verification.clear();
    let f = fit(&s, &d).unwrap();
    assert!(f.verification.skipped);
    assert_eq!(f.verification.factor, 1.0);
    assert_eq!(f.spec(), s);

    // a recording at another period, a fault run, a missing feature, no data
    let mut d = data();
    d.learning[2] = record(12, CYCLES, 0.01, None);
    assert!(matches!(
        fit(&spec(), &d),
        Err(FitError::DtMismatch {
            role: "learning",
            index: 2,
            ..
        })
    ));
    let mut d = data();
    d.calibration[0] = record(20, CYCLES, DT, Some(10.0));
    assert!(matches!(
        fit(&spec(), &d),
        Err(FitError::NotNominal {
            role: "calibration",
            ..
        })
    ));
    let mut s = spec();
    s.channels[0].s_features = vec![2];
    assert!(matches!(
        fit(&s, &data()),
        Err(FitError::FeatureIndex {
            feature: 2,
            width: 2,
            ..
        })
    ));
    let mut d = data();
    d.learning.clear();
    assert!(matches!(
        fit(&spec(), &d),
        Err(FitError::NoData("learning"))
    ));
    let mut s = spec();
    s.far_per_hour = f64::NAN;
    assert!(matches!(
        fit(&s, &data()),
        Err(FitError::Spec {
            field: "far_per_hour",
            ..
        })
    ));
}

fn channel(window: usize) -> TwinChannel {
    common::scalar_channel(&common::COARSE_EDGES, window, EntropyEstimator::PlugIn)
}

fn feed(twin: &mut Twin, rec: &Recording) {
    let inputs: Vec<f64> = rec.input_series(0);
    for (k, &x) in inputs.iter().enumerate() {
        let u = rec.actions_at(k).unwrap();
        twin.push(k as f64 * rec.dt_s, &[x], u).unwrap();
    }
    twin.end_run();
}

fn learned(dt: f64) -> Twin {
    let mut twin = Twin::new(vec![channel(100)], dt);
    twin.start_learning();
    for seed in 10..12 {
        feed(&mut twin, &record(seed, CYCLES, dt, None));
    }
    twin.finish_learning(0.5).unwrap();
    twin
}

#[test]
fn monitoring_without_thresholds_is_an_error_unless_chosen() {
    let mut twin = learned(DT);
    assert_eq!(twin.mode(), Mode::Monitoring);
    assert!(!twin.is_calibrated());
    let before = twin.channels()[0].estimator().len();
    assert!(matches!(
        twin.push(0.0, &[0.1], &[0.0]),
        Err(TwinError::Uncalibrated)
    ));
    assert_eq!(
        twin.channels()[0].estimator().len(),
        before,
        "the cycle is not processed"
    );
    twin.allow_uncalibrated(true);
    assert!(twin
        .push(0.0, &[0.1], &[0.0])
        .unwrap()
        .detections
        .is_empty());
}

#[test]
fn too_little_calibration_is_an_error_and_calibration_goes_on() {
    let mut twin = learned(DT);
    assert_eq!(twin.calibration_blocks(), None);
    twin.start_calibration().unwrap();
    // one 20 s run: 999 triples, blocks of 3 windows = 300 cycles: 3 blocks
    feed(&mut twin, &record(20, 1000, DT, None));
    assert_eq!(twin.calibration_blocks(), Some(3));
    match twin.finish_calibration(1.0) {
        Err(TwinError::TooLittleCalibration {
            blocks: 3,
            needed,
            block_cycles: 300,
            ..
        }) => assert_eq!(needed, MIN_CALIBRATION_BLOCKS),
        other => panic!("{other:?}"),
    }
    assert_eq!(twin.mode(), Mode::Calibrating);
    assert!(matches!(
        twin.finish_calibration(f64::NAN),
        Err(TwinError::BadRate(_))
    ));
    // what was recorded is kept: one more run is enough
    feed(&mut twin, &record(21, 1000, DT, None));
    assert_eq!(twin.calibration_blocks(), Some(6));
    twin.finish_calibration(1.0).unwrap();
    assert!(twin.is_calibrated());
    assert!(twin.push(0.0, &[0.1], &[0.0]).is_ok());
    // a rate every block would exceed sets no threshold
    let mut twin = learned(DT);
    twin.start_calibration().unwrap();
    feed(&mut twin, &record(20, CYCLES, DT, None));
    assert!(matches!(
        twin.finish_calibration(1e9),
        Err(TwinError::NoThresholds { .. })
    ));
}

#[test]
fn a_baseline_at_another_period_or_layout_is_refused() {
    let b = learned(0.01).baseline().unwrap().clone();
    let mut twin = Twin::new(vec![channel(100)], DT);
    assert!(matches!(
        twin.set_baseline(b.clone()),
        Err(TwinError::DtMismatch {
            baseline_dt_s,
            twin_dt_s
        }) if baseline_dt_s == 0.01 && twin_dt_s == DT
    ));
    assert_eq!(twin.mode(), Mode::Metrics);
    let mut two = Twin::new(vec![channel(100), channel(100)], 0.01);
    assert!(matches!(
        two.set_baseline(b.clone()),
        Err(TwinError::ChannelCount {
            baseline: 1,
            twin: 2
        })
    ));
    let mut wide = Twin::new(vec![channel(50)], 0.01);
    assert!(matches!(
        wide.set_baseline(b.clone()),
        Err(TwinError::Layout { .. })
    ));
    let mut same = Twin::new(vec![channel(100)], 0.01);
    same.set_baseline(b).unwrap();
}

#[test]
fn every_lifecycle_misuse_has_its_error() {
    let mut twin = Twin::new(vec![channel(100)], DT);
    assert!(matches!(
        twin.finish_learning(0.5),
        Err(TwinError::NotLearning(Mode::Metrics))
    ));
    assert!(matches!(
        twin.start_calibration(),
        Err(TwinError::NoBaseline)
    ));
    assert!(matches!(
        twin.finish_calibration(1.0),
        Err(TwinError::NotCalibrating(Mode::Metrics))
    ));
    twin.start_learning();
    assert!(matches!(
        twin.start_calibration(),
        Err(TwinError::LearningInProgress("start_calibration"))
    ));
    let b = learned(DT).baseline().unwrap().clone();
    assert!(matches!(
        twin.set_baseline(b.clone()),
        Err(TwinError::LearningInProgress("set_baseline"))
    ));
    let mut twin = learned(DT);
    twin.start_calibration().unwrap();
    assert!(matches!(
        twin.start_calibration(),
        Err(TwinError::CalibrationInProgress("start_calibration"))
    ));
    assert!(matches!(
        twin.set_baseline(b),
        Err(TwinError::CalibrationInProgress("set_baseline"))
    ));
    // every message names what to do
    for e in [
        TwinError::NotLearning(Mode::Metrics),
        TwinError::NoBaseline,
        TwinError::Uncalibrated,
    ] {
        assert!(
            e.to_string().contains("call") || e.to_string().contains("learn"),
            "{e}"
        );
    }
}

#[test]
fn the_twin_baseline_follows_the_evolving_detectors() {
    let f = fitted();
    let mut twin = Twin::from_fitted(f)
        .unwrap()
        .with_detector_settings(DetectorSettings {
            evolve_rate: 0.05,
            ..DetectorSettings::default()
        });
    // the config takes effect at the next baseline
    twin.set_baseline(f.baseline()).unwrap();
    let start = twin.baseline().unwrap().channels[0].stats;
    // a slightly different loop: the windowed statistics drift while quiet
    feed_two(&mut twin, &record(77, CYCLES, DT, None));
    let b = twin.baseline().unwrap();
    assert_ne!(b.channels[0].stats, start, "nothing evolved");
    for (c, d) in b.channels.iter().zip(twin.detectors()) {
        assert_eq!(c.stats, d.baseline().stats);
    }
}

fn feed_two(twin: &mut Twin, rec: &Recording) {
    replay(twin, rec, |_, _| {}).unwrap();
}

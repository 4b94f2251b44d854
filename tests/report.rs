//! The `report` writers: CSV round trip, typed errors, summary pieces, SVG figures.
#![cfg(feature = "report")]

use std::path::PathBuf;

use infotwin::report::{
    median, percentile, to_json_pretty, write_json, AdaptationRecord, DetectionRecord, Figure,
    Marker, Panel, Percentiles, ReportError, Series, TimeSeries, TrackingStats,
};

/// A fresh directory for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("infotwin-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sample_log() -> TimeSeries {
    let mut log = TimeSeries::new(vec!["t_s".into(), "error".into(), "u, \"cmd\"".into()])
        .with_decimals("t_s", 3)
        .unwrap();
    for k in 0..200 {
        let t = k as f64 * 0.02;
        log.push([t, (t * 0.9).sin() * 0.125, -3.5 + 0.001 * k as f64])
            .unwrap();
    }
    log.push([4.0, f64::NAN, f64::INFINITY]).unwrap();
    log.push([4.02, f64::NEG_INFINITY, -0.0]).unwrap();
    log
}

#[test]
fn csv_round_trip() {
    let dir = temp_dir("csv");
    let log = sample_log();
    let path = dir.join("ts.csv");
    log.write_csv(&path).unwrap();

    let mut rd = csv::Reader::from_path(&path).unwrap();
    let header: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(header, log.columns());
    let mut n = 0;
    for (rec, row) in rd.records().zip(log.rows()) {
        let rec = rec.unwrap();
        assert_eq!(rec.len(), row.len());
        for ((field, &v), &d) in rec.iter().zip(row).zip(log.decimals()) {
            let back: f64 = field.parse().unwrap();
            if v.is_nan() {
                assert!(back.is_nan(), "{field}");
            } else if v.is_infinite() {
                assert_eq!(back, v);
            } else {
                let tol = 0.5 * 10f64.powi(-(d as i32)) + 1e-12;
                assert!((back - v).abs() <= tol, "{field} vs {v}");
                // the fixed format: exactly `d` decimals, no exponent
                assert_eq!(field.split('.').nth(1).map(str::len), Some(d), "{field}");
                assert!(!field.contains(['e', 'E']));
            }
        }
        n += 1;
    }
    assert_eq!(n, log.len());

    // the documented bytes
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t_s,error,\"u, \"\"cmd\"\"\""));
    assert_eq!(lines.next(), Some("0.000,0.000000,-3.500000"));
    assert!(text.ends_with("\n4.000,NaN,inf\n4.020,-inf,-0.000000\n"));

    // the same data, the same bytes (file and in-memory writer)
    let mut buf = Vec::new();
    log.write_csv_to(&mut buf).unwrap();
    assert_eq!(buf, std::fs::read(&path).unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn empty_log_is_a_header() {
    let log = TimeSeries::new(vec!["a".into(), "b".into()]);
    let mut buf = Vec::new();
    log.write_csv_to(&mut buf).unwrap();
    assert_eq!(buf, b"a,b\n");
    let mut buf = Vec::new();
    TimeSeries::new(Vec::new()).write_csv_to(&mut buf).unwrap();
    assert_eq!(buf, b"\n");
}

#[test]
fn wrong_row_length_is_an_error() {
    let mut log = TimeSeries::new(vec!["t".into(), "x".into(), "y".into()]);
    log.push([0.0, 1.0, 2.0]).unwrap();
    let e = log.push([1.0, 2.0]).unwrap_err();
    assert!(matches!(
        e,
        ReportError::RowLength {
            expected: 3,
            found: 2
        }
    ));
    assert!(matches!(
        log.push(vec![0.0; 4]),
        Err(ReportError::RowLength {
            expected: 3,
            found: 4
        })
    ));
    assert_eq!(log.len(), 1); // unchanged
    assert!(e.to_string().contains("expected 3"));

    assert!(matches!(
        TimeSeries::new(vec!["t".into()]).with_decimals("nope", 2),
        Err(ReportError::UnknownColumn(c)) if c == "nope"
    ));
    assert_eq!(log.column("y"), Some(vec![2.0]));
    assert_eq!(log.column("z"), None);
}

#[test]
fn percentiles_on_known_data() {
    assert_eq!(median(&[]), None);
    assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
    assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
    assert_eq!(median(&[f64::NAN, 5.0]), Some(5.0));
    assert_eq!(median(&[f64::NAN]), None);
    let v: Vec<f64> = (0..=100).map(f64::from).collect();
    assert_eq!(percentile(&v, 99.0), Some(99.0));
    assert_eq!(percentile(&v, 0.0), Some(0.0));
    assert_eq!(percentile(&v, 150.0), Some(100.0)); // clamped
    assert_eq!(percentile(&v, f64::NAN), None);
    // NumPy: np.percentile([1, 2, 3, 4, 10], 99) = 9.76
    let p = percentile(&[10.0, 1.0, 3.0, 2.0, 4.0], 99.0).unwrap();
    assert!((p - 9.76).abs() < 1e-12, "{p}");
    assert_eq!(Percentiles::from_samples(&[]), Percentiles::default());
    assert_eq!(
        Percentiles::from_samples(&[2.0, 1.0, 3.0]),
        Percentiles {
            median: Some(2.0),
            p99: Some(2.0 + 0.98)
        }
    );
}

#[test]
fn tracking_stats_on_known_series() {
    let t: Vec<f64> = (0..10).map(|k| k as f64 * 0.1).collect();
    let e: Vec<f64> = t.iter().map(|&t| if t < 0.5 { 1.0 } else { 3.0 }).collect();
    // fault at 0.5 s: t = 5 · 0.1 is 0.5000000000000001 or so; the tolerance keeps it "after"
    let s = TrackingStats::from_series(&e, &t, Some(0.5)).unwrap();
    assert!((s.rmse - 5.0_f64.sqrt()).abs() < 1e-12); // (5·1 + 5·9) / 10 = 5
    assert_eq!(s.rmse_after_fault, Some(3.0));
    assert_eq!(s.max, 3.0);

    let s = TrackingStats::from_series(&e, &t, None).unwrap();
    assert_eq!(s.rmse_after_fault, None);
    let s = TrackingStats::from_series(&e, &t, Some(5.0)).unwrap();
    assert_eq!(s.rmse_after_fault, None); // fault after the end

    let s = TrackingStats::from_series(&[], &[], Some(0.0)).unwrap();
    assert!(s.rmse.is_nan());
    assert_eq!((s.rmse_after_fault, s.max), (None, 0.0));

    assert!(matches!(
        TrackingStats::from_series(&e[..3], &t, None),
        Err(ReportError::LengthMismatch {
            expected: 10,
            found: 3,
            ..
        })
    ));
    let pairs = TrackingStats::from_pairs(t.iter().copied().zip(e.iter().copied()), Some(0.5));
    assert_eq!(
        pairs,
        TrackingStats::from_series(&e, &t, Some(0.5)).unwrap()
    );
}

#[test]
fn json_is_pretty_with_a_final_newline() {
    #[derive(serde::Serialize)]
    struct Summary {
        scenario: &'static str,
        fault_time_s: Option<f64>,
        solve_us: Percentiles,
        detections: Vec<DetectionRecord>,
        adaptations: Vec<AdaptationRecord>,
    }
    let s = Summary {
        scenario: "gust",
        fault_time_s: None,
        solve_us: Percentiles::from_samples(&[1.0, 2.0]),
        detections: vec![DetectionRecord {
            time_s: 21.0,
            channel: "x".into(),
            metric: "psi".into(),
            direction: "down".into(),
            z: -4.0,
            cause: "disturbance".into(),
        }],
        adaptations: vec![AdaptationRecord {
            time_s: 22.0,
            parameter: "q".into(),
            from: 1.0,
            to: 2.0,
        }],
    };
    let dir = temp_dir("json");
    let path = dir.join("summary.json");
    write_json(&path, &s).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text, to_json_pretty(&s).unwrap());
    assert!(text.starts_with("{\n  \"scenario\": \"gust\",\n  \"fault_time_s\": null,\n"));
    assert!(text.ends_with("}\n") && !text.ends_with("\n\n"));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["solve_us"]["median"], 1.5);
    assert_eq!(v["detections"][0]["direction"], "down");
    assert_eq!(v["adaptations"][0]["to"], 2.0);
    let back: DetectionRecord = serde_json::from_value(v["detections"][0].clone()).unwrap();
    assert_eq!(back, s.detections[0]);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn svg_ok(fig: &Figure, dir: &std::path::Path, name: &str) -> String {
    let path = dir.join(name);
    fig.write_svg(&path).unwrap();
    let s = std::fs::read_to_string(&path).unwrap();
    assert!(
        s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
        "{name}"
    );
    s
}

#[test]
fn svg_for_normal_and_degenerate_input() {
    let dir = temp_dir("svg");
    let t: Vec<f64> = (0..300).map(|k| k as f64 * 0.1).collect();
    let e: Vec<f64> = t.iter().map(|t| 0.1 + 0.05 * t.sin()).collect();
    let psi: Vec<f64> = t
        .iter()
        .map(|&t| {
            if (10.0..12.0).contains(&t) {
                f64::NAN
            } else {
                1.0 + 0.1 * t.cos()
            }
        })
        .collect();
    let fig = Figure::new(t.clone())
        .panel(
            Panel::new("Tracking error", "|e| [m]")
                .series(Series::new("error", e.clone()))
                .y_min(0.0),
        )
        .panel(
            Panel::new("Twin channel x", "bits")
                .series(Series::new("psi", psi))
                .series(Series::new("memory", vec![0.5; 300]).colour([10, 200, 10])),
        )
        .fault_time_s(Some(15.0))
        .marker(Marker::detection(16.0))
        .markers([Marker::adaptation(17.0), Marker::detection(f64::NAN)]);
    let s = svg_ok(&fig, &dir, "normal.svg");
    for text in [
        "Tracking error",
        "Twin channel x",
        "fault",
        "detection",
        "adaptation",
        "memory",
    ] {
        assert!(s.contains(text), "{text}");
    }
    assert!(s.contains("height=\"520\"")); // two panels of 260 px
                                           // deterministic
    assert_eq!(fig.render_svg().unwrap(), s);

    // empty rows: no times, empty series
    let empty = Figure::new(Vec::new())
        .panel(Panel::new("Empty", "y").series(Series::new("nothing", Vec::new())))
        .fault_time_s(Some(3.0))
        .marker(Marker::detection(1.0));
    svg_ok(&empty, &dir, "empty.svg");

    // all-NaN series, a panel without series, non-finite times
    let nan = Figure::new(vec![f64::NAN, 1.0, f64::INFINITY])
        .panel(
            Panel::new("NaN", "y")
                .series(Series::new("nan", vec![f64::NAN; 3]))
                .y_min(0.0),
        )
        .panel(Panel::new("No series", "y"))
        .fault_time_s(Some(f64::NAN));
    svg_ok(&nan, &dir, "nan.svg");

    // no panels at all: a blank figure
    svg_ok(&Figure::new(t.clone()), &dir, "blank.svg");

    // extreme values and a tiny size
    let huge = Figure::new(vec![0.0, 1.0, 2.0])
        .panel(Panel::new("Huge", "y").series(Series::new("h", vec![-f64::MAX, 0.0, f64::MAX])))
        .panel(
            Panel::new("Flat", "y")
                .series(Series::new("c", vec![1e-300; 3]))
                .y_min(5.0),
        )
        .size(0, 0);
    svg_ok(&huge, &dir, "huge.svg");
    let far = Figure::new(vec![-f64::MAX, f64::MAX])
        .panel(Panel::new("Far", "y").series(Series::new("f", vec![1.0, 2.0])))
        .fault_time_s(Some(0.0));
    svg_ok(&far, &dir, "far.svg");
    let flat_far = Figure::new(vec![-1e20; 3])
        .panel(Panel::new("Flat far", "y").series(Series::new("f", vec![1e20; 3])));
    svg_ok(&flat_far, &dir, "flat_far.svg");

    // a series of the wrong length: typed error, nothing written
    let bad =
        Figure::new(t).panel(Panel::new("Bad", "y").series(Series::new("short", e[..5].to_vec())));
    let path = dir.join("bad.svg");
    assert!(matches!(
        bad.write_svg(&path),
        Err(ReportError::LengthMismatch {
            expected: 300,
            found: 5,
            ..
        })
    ));
    assert!(!path.exists());

    // an unwritable path is an i/o error
    assert!(matches!(
        fig.write_svg(dir.join("missing").join("x.svg")),
        Err(ReportError::Io(_))
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `RunRecorder::cost` against sums worked out by hand: every timed interval loses the median
/// empty interval once; an untimed one (0) loses nothing; the median ratio uses the raw times.
#[test]
fn recorder_cost_removes_the_clock_once_per_timed_interval() {
    use infotwin::report::RunRecorder;
    use infotwin::runner::Cycle;
    use infotwin::traits::ControlReport;

    let mut rec = RunRecorder::new(vec!["x".into()], vec![], 0.05);
    assert!(rec.cost().is_none());
    // (controller, twin, feedback, timer, adjust) in ns
    let cycles = [
        (1_000_050, 550, 0, 50, 0),
        (2_000_050, 450, 2_050, 40, 10_050),
        (1_000_050, 350, 0, 60, 0),
        (1_000_050, 650, 0, 50, 0),
    ];
    for (i, &(c, t, f, timer, adj)) in cycles.iter().enumerate() {
        rec.record(&Cycle {
            step: i as u64,
            time_s: i as f64 * 0.02,
            measurement: &[],
            estimate: &[],
            reference: &[],
            action: &[],
            report: ControlReport::plain(),
            optimizer_inputs: &[],
            twin: &[],
            detections: &[],
            diagnoses: &[],
            applied: &[],
            alerts: &[],
            unmonitored: false,
            dropped: false,
            period_s: 0.02,
            twin_tick: true,
            estimator_error: None,
            refused_adjustments: 0,
            controller_ns: c,
            twin_ns: t,
            feedback_ns: f,
            timer_ns: timer,
            adjust_ns: adj,
        });
    }
    let cost = rec.cost().unwrap();
    // median empty interval: (50 + 50) / 2 = 50 ns
    assert_eq!(cost.cycles, 4);
    assert!((cost.timer_ns - 50.0).abs() < 1e-9);
    // controller: (5 000 200 − 4·50) / 4 ns = 1250 µs
    assert!((cost.controller_us - 1250.0).abs() < 1e-9);
    // twin: (2000 − 4·50) / 4 = 450 ns; feedback: (2050 − 50) / 4 = 500 ns; adjust: 2500 ns
    assert!((cost.twin_us - 0.45).abs() < 1e-9);
    assert!((cost.feedback_us - 0.5).abs() < 1e-9);
    assert!((cost.adjust_us - 2.5).abs() < 1e-9);
    assert!((cost.twin_ratio - 0.45 / 1250.0).abs() < 1e-15);
    assert!((cost.total_ratio - 0.95 / 1250.0).abs() < 1e-15);
    assert!((cost.adjust_ratio - 2.5 / 1250.0).abs() < 1e-15);
    // raw per-cycle twin + feedback: 550, 2500, 350, 650 -> median 600; controller median
    // 1 000 050
    assert!((cost.median_ratio.unwrap() - 600.0 / 1_000_050.0).abs() < 1e-15);
    // the as-timed ratio of sums keeps the clock in
    let raw = (2000.0 + 2050.0) / 5_000_200.0;
    assert!((rec.overhead_ratio().unwrap() - raw).abs() < 1e-15);
}

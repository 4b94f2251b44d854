//! `infotwin fit` and `infotwin detect` on logs: the four outputs, the HTML page's structure
//! (parsed), a PX4 ULog file, every bad input named by file, row and column, and the help
//! texts' worked examples.
#![cfg(feature = "cli")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_infotwin"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh scratch folder for one test, removed when dropped.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scratch(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("infotwin-cli-logs-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A scratch folder with a log and a twin fitted on it ([`fitted`]), and an output folder.
fn fitted_case(name: &str) -> (Scratch, PathBuf, PathBuf, PathBuf) {
    let dir = scratch(name);
    let (log, twin) = fitted(&dir);
    let out = dir.join("out");
    (dir, log, twin, out)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

mod common;

/// Uniform noise in (-0.5, 0.5) from the tests' seeded source (the same log every run).
struct Noise(common::Rng);

impl Noise {
    fn new(seed: u64) -> Self {
        Noise(common::Rng(seed))
    }

    fn next(&mut self) -> f64 {
        self.0.uniform() - 0.5
    }
}

/// A 10 Hz loop `e' = 0.6 e + g u + noise`, `u = −0.8 e`, setpoint `sp`, measured `y = sp − e`;
/// from `fault_s` on the actuator gain `g` drops from 0.5 to 0. Columns `t_s,sp,y,u`.
fn loop_csv(rows: usize, fault_s: f64, seed: u64) -> String {
    let mut n = Noise::new(seed);
    let mut out = String::from("t_s,sp,y,u\n");
    let mut e = 0.0;
    for k in 0..rows {
        let t = k as f64 * 0.1;
        let u = -0.8 * e + 0.3 * n.next();
        let sp = 1.0;
        out.push_str(&format!("{t:.1},{sp},{},{u}\n", sp - e));
        let g = if t < fault_s { 0.5 } else { 0.0 };
        e = 0.6 * e + g * u + n.next();
    }
    out
}

const CHANNEL: &str = "loop:s=sp-y:a=u:lag=1";

/// `infotwin fit` on `log` with `channel`, 3 bins, 50-cycle windows and one-window blocks.
fn fit_with<'a>(log: &'a str, channel: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut a = vec!["fit", "--nominal", log, "--channel", channel];
    a.extend([
        "--bins",
        "3",
        "--window",
        "50",
        "--block-windows",
        "1",
        "--out",
        out,
    ]);
    a
}

/// [`fit_with`] on a CSV log of [`loop_csv`] (time column `t_s`).
fn fit_args<'a>(log: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut a = fit_with(log, CHANNEL, out);
    a.extend(["--time", "t_s"]);
    a
}

/// Fits on 0–600 s (verified on its last 30 %, accepting the 0.05 h it holds) and writes
/// the twin to `dir/twin.json`.
fn fitted(dir: &Path) -> (PathBuf, PathBuf) {
    let log = dir.join("flight.csv");
    std::fs::write(&log, loop_csv(9000, 700.0, 7)).unwrap();
    let twin = dir.join("twin.json");
    let seg = format!("{}@0:600", s(&log));
    let mut a = fit_args(&seg, &s(&twin))
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
    a.extend(["--min-verification-hours", "0.04"].map(String::from));
    let o = run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    (log, twin)
}

#[test]
fn fit_and_detect_write_the_four_outputs() {
    let (dir, log, twin, out) = fitted_case("outputs");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&twin).unwrap()).unwrap();
    // beside the fitted twin's keys (tests/fit.rs), the error CUSUM and the log section
    for k in ["error_cusum", "log"] {
        assert!(file.get(k).is_some(), "no '{k}' in the twin file");
    }
    assert_eq!(file["verification"]["skipped"], false);
    assert!(file["verification"]["hours"].as_f64().unwrap() >= 0.04);
    assert_eq!(file["error_cusum"]["verification"]["skipped"], false);
    assert_eq!(file["log"]["layout"]["inputs"][0], "sp-y");
    // the library reads the same file as a plain fitted twin
    assert!(infotwin::fit::FittedTwin::load(&twin).is_ok());

    let events = dir.join("events.csv");
    std::fs::write(&events, "time_s,event\n100,nothing\n").unwrap();
    let o = run(&[
        "detect",
        &s(&twin),
        &s(&log),
        "--event",
        "actuator_loss@700",
        "--events",
        &s(&events),
        "--out",
        &s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["alarms.jsonl", "summary.json", "report.svg", "report.html"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let alarms: Vec<Value> = std::fs::read_to_string(out.join("alarms.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(!alarms.is_empty());
    for a in &alarms {
        for k in [
            "time_s",
            "channel",
            "measure",
            "direction",
            "z",
            "cause",
            "detector",
        ] {
            assert!(a.get(k).is_some(), "alarm without '{k}': {a}");
        }
        let d = a["detector"].as_str().unwrap();
        assert!(d == "twin" || d == "error_cusum", "{d}");
    }
    let sum: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sum["rows"], 9000);
    assert_eq!(sum["rejected_rows"], 0);
    assert_eq!(sum["time_base"], "t_s");
    let twin_alarms = alarms.iter().filter(|a| a["detector"] == "twin").count();
    assert!(sum["alarms"].as_u64().unwrap() as usize <= twin_alarms);
    assert!(sum["classical_alarms"].as_u64().is_some());
    assert!(sum["fitted"]["data_tag"]
        .as_str()
        .unwrap()
        .ends_with("@0:600"));
    // the actuator loss is seen by both detectors, after it
    // the file's events first, then the command line's
    assert_eq!(sum["events"][0]["event"]["name"], "nothing");
    let ev = &sum["events"][1];
    assert_eq!(ev["event"]["name"], "actuator_loss");
    for det in ["twin", "error_cusum"] {
        let t = ev[det]["time_s"].as_f64().unwrap_or(f64::NAN);
        assert!(t >= 700.0, "{det}: {t}");
    }
}

#[test]
fn the_html_report_holds_every_table_and_the_figure() {
    use scraper::{Html, Selector};
    let (_dir, log, twin, out) = fitted_case("html");
    let o = run(&[
        "detect",
        &s(&twin),
        &s(&log),
        "--event",
        "loss@700",
        "--out",
        &s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = Html::parse_document(&std::fs::read_to_string(out.join("report.html")).unwrap());
    let sel = |q: &str| Selector::parse(q).unwrap();
    let ids: Vec<String> = page
        .select(&sel("table"))
        .map(|t| t.value().attr("id").unwrap_or_default().to_string())
        .collect();
    assert_eq!(
        ids,
        [
            "summary",
            "events--first-alarm-of-each-detector-at-or-after",
            "channels",
            "fitted-twin",
            "data-quality-per-expression",
            "alarms"
        ]
    );
    for t in page.select(&sel("table")) {
        let head = t.select(&sel("thead th")).count();
        assert!(head >= 2, "table without a header");
        for r in t.select(&sel("tbody tr")) {
            assert_eq!(r.select(&sel("td")).count(), head, "a ragged row");
        }
    }
    let events: Vec<String> = page
        .select(&sel(
            "table#events--first-alarm-of-each-detector-at-or-after tbody td",
        ))
        .map(|c| c.text().collect())
        .collect();
    assert_eq!(events[0], "loss");
    let n_alarms = std::fs::read_to_string(out.join("alarms.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(page.select(&sel("table#alarms tbody tr")).count(), n_alarms);
    // the figure is inline SVG, with the channel's panels
    let svg = page
        .select(&sel("figure#figure > svg"))
        .next()
        .expect("inline SVG");
    let text: String = svg.text().collect();
    assert!(
        text.contains("loop: metrics") && text.contains("error CUSUM"),
        "{text}"
    );
    // nothing is loaded from elsewhere
    for q in ["script", "link", "img", "iframe", "object", "embed"] {
        assert_eq!(page.select(&sel(q)).count(), 0, "<{q}> in the page");
    }
    for el in page.select(&sel("*")) {
        for (k, v) in el.value().attrs() {
            assert!(
                !(k == "src" || k == "href") || !v.contains("://"),
                "external resource {k}={v}"
            );
        }
    }
}

#[test]
fn too_little_nominal_data_says_how_many_hours_verification_needs() {
    let dir = scratch("hours");
    let log = dir.join("l.csv");
    std::fs::write(&log, loop_csv(6000, 1e9, 3)).unwrap();
    let twin = dir.join("t.json");
    let o = run(&fit_args(&s(&log), &s(&twin)));
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("3.0000 h needed to verify 1 false alarms per hour"),
        "{e}"
    );
    assert!(
        e.contains("--no-verify") && e.contains("--min-verification-hours"),
        "{e}"
    );
    assert!(!twin.exists(), "a failed fit wrote its file");
    // --no-verify is recorded in the file
    let (log_s, twin_s) = (s(&log), s(&twin));
    let mut a = fit_args(&log_s, &twin_s);
    a.push("--no-verify");
    let o = run(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("unverified"));
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&twin).unwrap()).unwrap();
    assert_eq!(file["verification"]["skipped"], true);
    assert_eq!(file["error_cusum"]["verification"]["skipped"], true);
}

/// Fits on `csv` and returns stderr and whether it succeeded.
fn fit_on(dir: &Path, csv: &str, channel: &str) -> (bool, String) {
    let log = dir.join("bad.csv");
    std::fs::write(&log, csv).unwrap();
    let twin = dir.join("bad.json");
    let o = run(&[
        "fit",
        "--nominal",
        &s(&log),
        "--time",
        "t_s",
        "--channel",
        channel,
        "--bins",
        "2",
        "--window",
        "5",
        "--block-windows",
        "1",
        "--no-verify",
        "--out",
        &s(&twin),
    ]);
    (o.status.success(), stderr(&o))
}

#[test]
fn every_bad_input_names_the_file_row_and_column() {
    let dir = scratch("bad");
    let file = s(&dir.join("bad.csv"));
    let good = loop_csv(200, 1e9, 5);
    // (case, CSV text, channel, what stderr must contain besides the file name)
    let backwards = good.replacen("\n10.0,", "\n9.0,", 1);
    let not_a_number = good.replacen("\n10.0,1,", "\n10.0,x1,", 1);
    let cases: Vec<(&str, String, &str, Vec<&str>)> = vec![
        (
            "time going backwards",
            backwards,
            CHANNEL,
            vec!["row 101 (line 102), column 't_s'", "time goes backwards"],
        ),
        (
            "duplicated column",
            good.replacen("t_s,sp,y,u", "t_s,sp,y,y", 1),
            "c:s=sp-y:a=sp",
            vec![
                "line 1 (header)",
                "column 'y' appears more than once (columns 3 and 4)",
            ],
        ),
        (
            "missing column",
            good.clone(),
            "c:s=sp-q:a=u",
            vec!["column expression 'sp-q'", "no such column"],
        ),
        (
            "a cell that is not a number",
            not_a_number,
            CHANNEL,
            vec!["row 101 (line 102), column 'sp'", "'x1' is not a number"],
        ),
        ("an empty file", String::new(), CHANNEL, vec!["empty input"]),
        (
            "a ragged row",
            good.replacen("\n10.0,1,", "\n10.0,", 1),
            CHANNEL,
            vec!["row 101 (line 102)", "ragged row"],
        ),
    ];
    for (case, csv, channel, wanted) in cases {
        let (ok, e) = fit_on(&dir, &csv, channel);
        assert!(!ok, "{case}: accepted");
        assert!(e.contains(&file), "{case}: the file is not named: {e}");
        for w in wanted {
            assert!(e.contains(w), "{case}: '{w}' not in: {e}");
        }
        assert!(!e.contains("panicked"), "{case}: {e}");
    }
}

#[test]
fn nan_and_empty_cells_are_counted_and_skipped_per_expression() {
    let (dir, log, twin, out) = fitted_case("nan");
    // rows 2000.. of the monitored log: a NaN in y, an empty u, an empty time (row rejected)
    let mut text = std::fs::read_to_string(&log).unwrap();
    let line = |t: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("{t},")))
            .unwrap()
            .to_string()
    };
    let (a, b, c) = (line("200.0"), line("200.1"), line("200.2"));
    let nan_y = {
        let mut f: Vec<&str> = a.split(',').collect();
        f[2] = "NaN";
        f.join(",")
    };
    let empty_u = {
        let mut f: Vec<&str> = b.split(',').collect();
        f[3] = "";
        f.join(",")
    };
    let no_time = {
        let mut f: Vec<&str> = c.split(',').collect();
        f[0] = "";
        f.join(",")
    };
    text = text
        .replacen(&a, &nan_y, 1)
        .replacen(&b, &empty_u, 1)
        .replacen(&c, &no_time, 1);
    let bad = dir.join("holes.csv");
    std::fs::write(&bad, text).unwrap();
    let o = run(&["detect", &s(&twin), &s(&bad), "--out", &s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sum: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sum["rejected_rows"], 1);
    assert_eq!(sum["rejected_by_reason"]["time_empty"], 1);
    assert_eq!(sum["cycles"], 8999);
    let q = |e: &str| {
        sum["expressions"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["expr"] == e)
            .unwrap()
            .clone()
    };
    assert_eq!(q("sp-y")["non_finite_cells"], 1);
    assert_eq!(q("sp-y")["empty_cells"], 0);
    assert_eq!(q("u")["empty_cells"], 1);
    // each skipped cell is held over from the row before: one held sample each
    assert_eq!(q("sp-y")["held"], 1);
    assert_eq!(q("u")["held"], 1);
    assert_eq!(sum["held_samples"], 2);
}

#[test]
fn twin_files_of_another_version_or_other_channels_are_refused() {
    let (dir, log, twin, out) = fitted_case("twinfile");
    let text = std::fs::read_to_string(&twin).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["version"] = Value::from(99);
    let other = dir.join("v99.json");
    std::fs::write(&other, v.to_string()).unwrap();
    let o = run(&["detect", &s(&other), &s(&log), "--out", &s(&out)]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains(&s(&other)) && e.contains("version 99"), "{e}");
    // a log section of another version
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["log"]["version"] = Value::from(7);
    std::fs::write(&other, v.to_string()).unwrap();
    let e = stderr(&run(&["detect", &s(&other), &s(&log), "--out", &s(&out)]));
    assert!(e.contains("log section version 7"), "{e}");
    // channels asked for that are not the file's
    let o = run(&[
        "detect",
        &s(&twin),
        &s(&log),
        "--out",
        &s(&out),
        "--channel",
        "loop:s=y:a=u",
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains(&s(&twin)) && e.contains("not the fitted twin's"),
        "{e}"
    );
    // a log without a column the twin reads
    let short = dir.join("short.csv");
    std::fs::write(&short, "t_s,sp,u\n0,1,2\n").unwrap();
    let e = stderr(&run(&["detect", &s(&twin), &s(&short), "--out", &s(&out)]));
    assert!(e.contains(&s(&short)) && e.contains("'sp-y'"), "{e}");
    // a twin file edited so that its channels no longer match its log section
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["channels"][0]["lag"] = Value::from(3);
    std::fs::write(&other, v.to_string()).unwrap();
    let e = stderr(&run(&["detect", &s(&other), &s(&log), "--out", &s(&out)]));
    assert!(e.contains("do not match the file's log section"), "{e}");
    assert!(!out.exists(), "a failed detect wrote outputs");
}

#[test]
fn a_failed_detect_leaves_no_partial_output() {
    let (_dir, log, twin, out) = fitted_case("partial");
    // the last output cannot be written (a folder is in its place)
    std::fs::create_dir_all(out.join("report.html")).unwrap();
    let o = run(&["detect", &s(&twin), &s(&log), "--out", &s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("report.html"), "{}", stderr(&o));
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(left, ["report.html"], "left behind: {left:?}");
}

#[test]
fn the_help_texts_show_a_worked_example() {
    for (args, wanted) in [
        (
            vec!["--help"],
            vec!["infotwin fit --nominal", "infotwin detect log171_twin.json"],
        ),
        (
            vec!["fit", "--help"],
            vec!["Example", "log171_10hz.csv@90:150", "--no-verify"],
        ),
        (
            vec!["detect", "--help"],
            vec!["Example", "--event acro_switch@217.3", "report.html"],
        ),
        (
            vec!["metrics", "--help"],
            vec!["Example", "infotwin metrics --input"],
        ),
        (
            vec!["footprint", "--help"],
            vec!["Example", "infotwin footprint --bins 4"],
        ),
    ] {
        let o = run(&args);
        assert!(o.status.success());
        let text = String::from_utf8_lossy(&o.stdout);
        for w in wanted {
            assert!(text.contains(w), "{args:?}: '{w}' not in the help");
        }
    }
}

/// Fits `channel` on the first 400 s of a binary log (no time column: its own timestamps),
/// checks the fitted period (0.1 s) and monitors the whole log: the twin file, the output
/// folder and the summary.
#[cfg(any(feature = "ulog", feature = "dataflash"))]
fn fit_and_detect(dir: &Path, file: &Path, channel: &str) -> (PathBuf, PathBuf, Value) {
    let twin = dir.join("t.json");
    let seg = format!("{}@0:400", s(file));
    let (twin_s, mut a) = (s(&twin), vec![]);
    a.extend(fit_with(&seg, channel, &twin_s));
    a.push("--no-verify");
    let o = run(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&twin).unwrap()).unwrap();
    assert!(
        (t["dt_s"].as_f64().unwrap() - 0.1).abs() < 1e-9,
        "{}",
        t["dt_s"]
    );
    let out = dir.join("o");
    let o = run(&["detect", &s(&twin), &s(file), "--out", &s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sum = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap());
    (twin, out, sum.unwrap())
}

/// A minimal PX4 ULog writer (the documented format: header, flag bits, formats,
/// subscriptions, data messages), for a test file with two topics at different rates.
#[cfg(feature = "ulog")]
mod ulog_file {
    pub struct Writer(pub Vec<u8>);

    impl Writer {
        pub fn new(start_us: u64) -> Self {
            let mut b = vec![0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 0x01];
            b.extend_from_slice(&start_us.to_le_bytes());
            let mut w = Writer(b);
            w.message(b'B', &[0u8; 40]);
            w
        }

        fn message(&mut self, kind: u8, payload: &[u8]) {
            self.0
                .extend_from_slice(&(payload.len() as u16).to_le_bytes());
            self.0.push(kind);
            self.0.extend_from_slice(payload);
        }

        pub fn format(&mut self, spec: &str) {
            self.message(b'F', spec.as_bytes());
        }

        pub fn subscribe(&mut self, id: u16, name: &str) {
            let mut p = vec![0u8];
            p.extend_from_slice(&id.to_le_bytes());
            p.extend_from_slice(name.as_bytes());
            self.message(b'A', &p);
        }

        pub fn data(&mut self, id: u16, t_us: u64, floats: &[f32]) {
            let mut p = id.to_le_bytes().to_vec();
            p.extend_from_slice(&t_us.to_le_bytes());
            for f in floats {
                p.extend_from_slice(&f.to_le_bytes());
            }
            self.message(b'D', &p);
        }
    }
}

#[cfg(feature = "ulog")]
#[test]
fn a_ulog_file_is_read_with_topic_field_names_and_aligned() {
    let dir = scratch("ulog");
    let mut w = ulog_file::Writer::new(5_000_000);
    w.format("vehicle_attitude:uint64_t timestamp;float[4] q;");
    w.format("rate_ctrl:uint64_t timestamp;float sp;float out;");
    w.subscribe(0, "vehicle_attitude");
    w.subscribe(1, "rate_ctrl");
    // attitude at 20 Hz, the controller at 10 Hz; the loop as in the CSV tests
    let mut n = Noise::new(11);
    let (mut e, mut u) = (0.0f64, 0.0f64);
    for k in 0..12_000u64 {
        let t = 5_000_000 + k * 50_000;
        if k % 2 == 0 {
            u = -0.8 * e + 0.3 * n.next();
            w.data(1, t, &[1.0, u as f32]);
        }
        w.data(0, t, &[(1.0 - e) as f32, 0.0, 0.0, 0.0]);
        e = 0.8 * e + 0.25 * u + 0.5 * n.next();
    }
    let file = dir.join("flight.ulg");
    std::fs::write(&file, &w.0).unwrap();
    // the time base is the first S column's topic (rate_ctrl, 10 Hz)
    let (twin, out, sum) = fit_and_detect(
        &dir,
        &file,
        "att:s=rate_ctrl.sp-vehicle_attitude.q[0]:a=rate_ctrl.out",
    );
    assert_eq!(sum["time_base"], "rate_ctrl.sp");
    assert_eq!(sum["cycles"], 6000);
    // on the 10 Hz base the 20 Hz attitude is always fresh (same timestamps): nothing held
    assert_eq!(sum["held_samples"], 0);
    // the 20 Hz attitude topic as the base: another period than the fit's, refused
    let o = run(&[
        "detect",
        &s(&twin),
        &s(&file),
        "--out",
        &s(&out),
        "--time",
        "vehicle_attitude",
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "the 20 Hz base is not the fitted 10 Hz"
    );
    assert!(
        stderr(&o).contains("median interval of 0.05 s"),
        "{}",
        stderr(&o)
    );
}

/// A minimal ArduPilot DataFlash writer: FMT messages (type 128) and data messages, each
/// behind the 0xA3 0x95 header.
#[cfg(feature = "dataflash")]
fn dataflash_file(rows: usize) -> Vec<u8> {
    fn fixed(s: &str, n: usize) -> Vec<u8> {
        let mut b = s.as_bytes().to_vec();
        b.resize(n, 0);
        b
    }
    let mut out = Vec::new();
    let mut msg = |kind: u8, payload: &[u8]| {
        out.extend_from_slice(&[0xA3, 0x95, kind]);
        out.extend_from_slice(payload);
    };
    let mut fmt = vec![129u8, 3 + 8 + 12];
    fmt.extend(fixed("RATE", 4));
    fmt.extend(fixed("Qfff", 16));
    fmt.extend(fixed("TimeUS,RDes,R,ROut", 64));
    let mut first = vec![128u8, 89];
    first.extend(fixed("FMT", 4));
    first.extend(fixed("BBnNZ", 16));
    first.extend(fixed("Type,Length,Name,Format,Labels", 64));
    msg(128, &first);
    msg(128, &fmt);
    let mut n = Noise::new(21);
    let mut e = 0.0f64;
    for k in 0..rows {
        let u = -0.8 * e + 0.3 * n.next();
        let mut p = (1_000_000 + k as u64 * 100_000).to_le_bytes().to_vec();
        for v in [1.0f32, (1.0 - e) as f32, u as f32] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        msg(129, &p);
        e = 0.6 * e + 0.5 * u + n.next();
    }
    out
}

#[cfg(feature = "dataflash")]
#[test]
fn a_dataflash_file_is_read_with_message_field_names() {
    let dir = scratch("dataflash");
    let file = dir.join("flight.bin");
    std::fs::write(&file, dataflash_file(6000)).unwrap();
    let (_, _, sum) = fit_and_detect(&dir, &file, "rate:s=RATE.RDes-RATE.R:a=RATE.ROut");
    assert_eq!(sum["time_base"], "RATE.RDes");
    assert_eq!(sum["cycles"], 6000);
    // the two FMT messages have no time field
    assert_eq!(sum["rejected_by_reason"]["no_timestamp"], 2);
}

#[cfg(all(feature = "ulog", feature = "dataflash"))]
#[test]
fn garbage_binary_logs_are_errors_naming_the_file() {
    let dir = scratch("garbage");
    let mut n = Noise::new(5);
    let bytes: Vec<u8> = (0..5000)
        .map(|_| ((n.next() + 0.5) * 256.0) as u8)
        .collect();
    for (name, head) in [
        ("x.ulg", &b"ULog\x01\x12\x35\x01"[..]),
        ("x.bin", &[0xA3, 0x95][..]),
    ] {
        let f = dir.join(name);
        let mut b = head.to_vec();
        b.extend(&bytes);
        std::fs::write(&f, b).unwrap();
        let o = run(&fit_with(&s(&f), "c:s=A.x:a=A.y", &s(&dir.join("t.json"))));
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {e}");
        assert!(e.contains(&s(&f)) && !e.contains("panicked"), "{name}: {e}");
    }
}

//! The `infotwin` command line: output format, agreement with the library, and failures.
#![cfg(feature = "cli")]

use std::io::Write;
use std::process::{Command, Output, Stdio};

use infotwin::metrics::{triple_metrics, EntropyEstimator};

const KEYS: [&str; 13] = [
    "index",
    "n",
    "h_s",
    "h_a",
    "h_s_next",
    "h_sa",
    "h_a_s_next",
    "h_s_s_next",
    "h_sa_s_next",
    "psi",
    "asymmetry",
    "memory",
    "bipredictability",
];

fn run(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_infotwin"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the CLI may exit before reading its input (bad arguments): a broken pipe is fine
    let _ = child.stdin.take().unwrap().write_all(stdin.as_bytes());
    child.wait_with_output().unwrap()
}

fn lines(o: &Output) -> Vec<serde_json::Map<String, serde_json::Value>> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .unwrap()
                .as_object()
                .unwrap()
                .clone()
        })
        .collect()
}

fn lcg(state: &mut u64) -> u32 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 33) as u32
}

fn random_symbols(n: usize, k: u32, seed: u64) -> (Vec<u32>, Vec<u32>, Vec<u32>, String) {
    let mut st = seed;
    let (mut s, mut a, mut sn) = (vec![], vec![], vec![]);
    let mut csv = String::from("t,s,a,s_next\n");
    for t in 0..n {
        let x = (lcg(&mut st) % k, lcg(&mut st) % k, lcg(&mut st) % k);
        csv.push_str(&format!("{t},{},{},{}\n", x.0, x.1, x.2));
        s.push(x.0);
        a.push(x.1);
        sn.push(x.2);
    }
    (s, a, sn, csv)
}

#[test]
fn whole_input_and_windows_match_the_library() {
    let (s, a, sn, csv) = random_symbols(300, 5, 11);
    let o = run(&["metrics", "--input", "-"], &csv);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = lines(&o);
    assert_eq!(out.len(), 1);
    let keys: Vec<&str> = out[0].keys().map(String::as_str).collect();
    let mut expected = KEYS.to_vec();
    expected.sort_unstable();
    let mut got = keys.clone();
    got.sort_unstable();
    assert_eq!(got, expected);
    let m = triple_metrics(&s, &a, &sn, EntropyEstimator::PlugIn).unwrap();
    assert_eq!(out[0]["index"], 299);
    assert!((out[0]["psi"].as_f64().unwrap() - m.psi).abs() < 1e-12);

    let o = run(
        &[
            "metrics",
            "--input",
            "-",
            "--window",
            "64",
            "--step",
            "10",
            "--estimator",
            "miller-madow",
        ],
        &csv,
    );
    let out = lines(&o);
    assert_eq!(out.len(), (300 - 64) / 10 + 1);
    for obj in &out {
        let end = obj["index"].as_u64().unwrap() as usize;
        let r = end + 1 - 64..end + 1;
        let m = triple_metrics(
            &s[r.clone()],
            &a[r.clone()],
            &sn[r],
            EntropyEstimator::MillerMadow,
        )
        .unwrap();
        for (k, v) in [
            ("psi", m.psi),
            ("asymmetry", m.asymmetry),
            ("memory", m.memory),
            ("h_sa_s_next", m.h_sa_s_next),
        ] {
            assert!((obj[k].as_f64().unwrap() - v).abs() < 1e-9, "{k} at {end}");
        }
        assert_eq!(obj["n"], 64);
    }
}

#[test]
fn continuous_mode_bins_and_pairs_consecutive_rows() {
    // x ramps through 4 uniform bins; S' is the next row's x
    let mut csv = String::from("x,u\n");
    for i in 0..8 {
        csv.push_str(&format!("{},{}\n", i as f64, (i % 2) as f64));
    }
    let o = run(
        &[
            "metrics", "--input", "-", "--s", "x", "--a", "u", "--bins", "4",
        ],
        &csv,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = lines(&o);
    // bins of x over [0, 7]: 0,0,1,1,2,2,3,3 ; triples pair row i with row i+1 (7 triples)
    let s = [0, 0, 1, 1, 2, 2, 3];
    let a = [0, 1, 0, 1, 0, 1, 0];
    let sn = [0, 1, 1, 2, 2, 3, 3];
    let m = triple_metrics(&s, &a, &sn, EntropyEstimator::PlugIn).unwrap();
    assert_eq!(out[0]["n"], 7);
    assert!((out[0]["psi"].as_f64().unwrap() - m.psi).abs() < 1e-12);

    // an empty cell skips the row, and no triple is formed across it
    let csv = "x,u\n0,0\n1,\n2,1\n3,0\n";
    let o = run(
        &[
            "metrics", "--input", "-", "--s", "x", "--a", "u", "--bins", "2",
        ],
        csv,
    );
    assert!(o.status.success());
    assert_eq!(lines(&o)[0]["n"], 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 row(s) skipped"));

    // explicit S' columns and quantile fitting on the first rows
    let csv = "x,u,xn\n0,0,1\n1,1,2\n2,0,3\n3,1,4\n10,0,11\n";
    let o = run(
        &[
            "metrics", "--input", "-", "--s", "x", "--a", "u", "--s-next", "xn", "--bins", "2",
            "--fit", "4",
        ],
        csv,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(lines(&o)[0]["n"], 5);
    assert!(String::from_utf8_lossy(&o.stderr).contains("clipped"));
}

#[test]
fn malformed_input_exits_2_with_one_line_naming_row_and_column() {
    let cases: [(&[&str], &str, &str); 9] = [
        (&[], "s,a\n0,1\n", "column 's_next' not found"),
        (
            &[],
            "s,a,s_next\n0,1,1\n0,x,1\n",
            "row 2 (line 3), column 'a'",
        ),
        (&[], "s,a,s_next\n0,-1,1\n", "negative"),
        (&[], "s,a,s_next\n0,1.5,1\n", "fractional"),
        (&[], "s,a,s_next\n0,NaN,1\n", "NaN"),
        (&[], "", "empty input"),
        (&[], "s,a,s_next\n", "empty input"),
        (&["--window", "0"], "s,a,s_next\n0,1,1\n", "--window"),
        (
            &["--s", "x", "--a", "u", "--bins", "3"],
            "x,u\n1,nan\n",
            "row 1 (line 2), column 'u'",
        ),
    ];
    for (extra, input, needle) in cases {
        let mut args = vec!["metrics", "--input", "-"];
        args.extend_from_slice(extra);
        let o = run(&args, input);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{input:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{input:?}: {err}");
        assert!(o.stdout.is_empty());
    }
}

#[test]
fn footprint_reports_bytes() {
    let o = run(&["footprint", "--bins", "50", "--window", "256"], "");
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["bins"], 50);
    assert_eq!(v["window"], 256);
    assert!(v["bytes"].as_u64().unwrap() > 0);
    let o = run(&["footprint", "--bins", "0", "--window", "256"], "");
    assert_eq!(o.status.code(), Some(2));
}

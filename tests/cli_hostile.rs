//! Hostile input, CLI: a corpus of malformed and unusual CSV files, run end to end through the
//! built `infotwin` binary. Valid CSV (BOM, CRLF, quotes, padding, extra and reordered columns,
//! huge and subnormal numbers, ...) must exit 0 with the numbers of the same data in a clean
//! file; anything else must exit 2 with one line naming the row (line) and column; nothing may
//! exit 101 (a panic).
#![cfg(feature = "cli")]

use std::path::PathBuf;
use std::process::{Command, Output};

fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

/// A scratch directory for this test binary's files, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("infotwin-cli-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    fn write(&self, name: &str, bytes: &[u8]) -> String {
        let p = self.0.join(name);
        std::fs::write(&p, bytes).unwrap();
        p.to_string_lossy().into_owned()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run(file: &str, extra: &[&str]) -> Output {
    let mut args = vec!["metrics", "--input", file];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_infotwin"))
        .args(&args)
        .output()
        .unwrap()
}

fn json_lines(o: &Output) -> Vec<serde_json::Map<String, serde_json::Value>> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|v| v.as_object().unwrap().clone())
        .collect()
}

/// Asserts that two runs printed the same numbers (to 1e-12 bits: relabelled symbols sum in
/// another order).
fn same_numbers(name: &str, got: &Output, want: &Output) {
    let (g, w) = (json_lines(got), json_lines(want));
    assert_eq!(g.len(), w.len(), "{name}: {} vs {} lines", g.len(), w.len());
    assert!(!g.is_empty(), "{name}: no output");
    for (a, b) in g.iter().zip(&w) {
        assert_eq!(
            a.keys().collect::<Vec<_>>(),
            b.keys().collect::<Vec<_>>(),
            "{name}"
        );
        for (k, v) in a {
            let (x, y) = (v.as_f64().unwrap(), b[k].as_f64().unwrap());
            assert!((x - y).abs() <= 1e-12, "{name}: {k} = {x}, clean file {y}");
        }
    }
}

/// Exited 0 (without a panic), printing the same numbers as `want`.
fn succeeds_like(name: &str, got: &Output, want: &Output) {
    no_panic(name, got);
    let err = String::from_utf8_lossy(&got.stderr);
    assert!(got.status.success(), "{name}: {err}");
    same_numbers(name, got, want);
}

fn no_panic(name: &str, o: &Output) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(101), "{name} panicked: {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
}

/// `(s, a, s_next)` rows with some structure.
fn symbol_rows(n: usize, seed: u64) -> Vec<[u64; 3]> {
    let mut st = seed;
    (0..n)
        .map(|_| {
            let s = lcg(&mut st) % 4;
            let a = lcg(&mut st) % 3;
            let sn = if lcg(&mut st) % 3 == 0 {
                lcg(&mut st) % 4
            } else {
                (s + a) % 4
            };
            [s, a, sn]
        })
        .collect()
}

fn csv_of(header: &str, rows: impl Iterator<Item = String>, eol: &str) -> Vec<u8> {
    let mut out = String::from(header);
    out.push_str(eol);
    for r in rows {
        out.push_str(&r);
        out.push_str(eol);
    }
    out.into_bytes()
}

#[test]
fn valid_symbol_csv_variants_give_the_clean_numbers() {
    let dir = Scratch::new("sym");
    let rows = symbol_rows(120, 5);
    let plain = |r: &[u64; 3]| format!("{},{},{}", r[0], r[1], r[2]);
    let clean = dir.write(
        "clean.csv",
        &csv_of("s,a,s_next", rows.iter().map(plain), "\n"),
    );

    let mut bom = b"\xef\xbb\xbf".to_vec();
    bom.extend(csv_of("s,a,s_next", rows.iter().map(plain), "\n"));
    let mut no_final_newline = csv_of("s,a,s_next", rows.iter().map(plain), "\n");
    no_final_newline.pop();
    let mut blank_lines = csv_of("s,a,s_next", rows.iter().map(plain), "\n");
    blank_lines.extend(b"\n\n");
    // non-UTF-8 bytes and quoted separators in a column that is not used
    let mut junk = Vec::new();
    junk.extend(b"note,s_next,a,s\n");
    for (i, r) in rows.iter().enumerate() {
        if i % 7 == 0 {
            junk.extend(b"\xff\xfe caf\xe9");
        } else {
            junk.extend(format!("\"x, \"\"quoted\"\", {i}\"").as_bytes());
        }
        junk.extend(format!(",{},{},{}\n", r[2], r[1], r[0]).as_bytes());
    }
    let variants: Vec<(&str, Vec<u8>)> = vec![
        ("utf-8 BOM", bom),
        (
            "CRLF line ends",
            csv_of("s,a,s_next", rows.iter().map(plain), "\r\n"),
        ),
        (
            "every field quoted",
            csv_of(
                "\"s\",\"a\",\"s_next\"",
                rows.iter()
                    .map(|r| format!("\"{}\",\"{}\",\"{}\"", r[0], r[1], r[2])),
                "\n",
            ),
        ),
        (
            "padded fields",
            csv_of(
                " s , a ,s_next ",
                rows.iter()
                    .map(|r| format!("  {} ,\t{},{}  ", r[0], r[1], r[2])),
                "\n",
            ),
        ),
        ("no final newline", no_final_newline),
        ("trailing blank lines", blank_lines),
        ("reordered columns, junk in an unused one", junk),
        (
            "duplicated unused column",
            csv_of(
                "t,s,t,a,s_next",
                rows.iter()
                    .enumerate()
                    .map(|(i, r)| format!("{i},{},{i},{},{}", r[0], r[1], r[2])),
                "\n",
            ),
        ),
        (
            "huge symbols (relabelled)",
            csv_of(
                "s,a,s_next",
                rows.iter().map(|r| {
                    format!(
                        "{},{},{}",
                        u64::MAX - r[0],
                        1_000_000_000_000 + r[1],
                        u64::MAX / 2 + r[2]
                    )
                }),
                "\n",
            ),
        ),
        (
            "integer symbols written as floats",
            csv_of(
                "s,a,s_next",
                rows.iter()
                    .map(|r| format!("{}.0,{}e0,{:.1}", r[0], r[1], r[2] as f64)),
                "\n",
            ),
        ),
    ];
    for extra in [&[][..], &["--window", "25", "--step", "7"][..]] {
        let want = run(&clean, extra);
        assert!(want.status.success());
        for (name, bytes) in &variants {
            let f = dir.write("variant.csv", bytes);
            let got = run(&f, extra);
            succeeds_like(name, &got, &want);
        }
    }
}

#[test]
fn huge_and_subnormal_values_bin_like_the_clean_values() {
    // integers in [-100, 100] (both ends present) over 3 uniform bins: no value on a bin edge.
    // Scaling by a power of two is exact, so the bins — and the numbers — must not change,
    // even where the range is wider than f64::MAX or the bin width is subnormal.
    let dir = Scratch::new("float");
    let mut st = 9u64;
    let mut x: Vec<f64> = (0..150)
        .map(|_| (lcg(&mut st) % 201) as f64 - 100.0)
        .collect();
    x[3] = -100.0;
    x[77] = 100.0;
    let u: Vec<f64> = x
        .iter()
        .map(|v| {
            if (*v as i64).rem_euclid(3) == 0 {
                1.0
            } else {
                -1.0
            }
        })
        .collect();
    let file = |scale: f64, name: &str| {
        let rows = x
            .iter()
            .zip(&u)
            .map(|(a, b)| format!("{:e},{:e}", a * scale, b));
        dir.write(name, &csv_of("x,u", rows, "\n"))
    };
    let clean = file(1.0, "clean.csv");
    let args = ["--s", "x", "--a", "u", "--bins", "3"];
    let want = run(&clean, &args);
    assert!(
        want.status.success(),
        "{}",
        String::from_utf8_lossy(&want.stderr)
    );
    // 2^k, exactly (also for subnormal results)
    let pow2 = |k: i32| {
        let step = if k < 0 { 0.5 } else { 2.0 };
        (0..k.unsigned_abs()).fold(1.0f64, |v, _| v * step)
    };
    for (name, scale) in [
        ("huge values (2^1000)", pow2(1000)),
        ("range wider than f64::MAX (2^1017)", pow2(1017)),
        ("tiny values (2^-1000)", pow2(-1000)),
        ("subnormal values (2^-1060)", pow2(-1060)),
    ] {
        assert!((100.0 * scale).is_finite() && 100.0 * scale != 0.0);
        let got = run(&file(scale, "scaled.csv"), &args);
        succeeds_like(name, &got, &want);
    }
    // quantile edges over values near the float limits
    let rows = ["-1.7e308,1", "1.7e308,-1", "0,1", "1e308,1", "-1e308,-1"];
    let f = dir.write(
        "limits.csv",
        &csv_of("x,u", rows.iter().map(|r| r.to_string()), "\n"),
    );
    for fit in [&["--fit", "5"][..], &[][..]] {
        let mut a = args.to_vec();
        a.extend_from_slice(fit);
        let o = run(&f, &a);
        no_panic("limits", &o);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(json_lines(&o)[0]["n"], 4);
    }
}

#[test]
fn malformed_csv_exits_2_naming_row_and_column() {
    let dir = Scratch::new("bad");
    let sym: &[&str] = &[];
    let cont: &[&str] = &["--s", "x", "--a", "u", "--bins", "2"];
    // symbol mode: (name, file contents, what the message must contain)
    type Case<'a> = (&'a str, &'a [u8], &'a [&'a str]);
    let symbol_cases: &[Case] = &[
        ("empty file", b"", &["empty input"]),
        ("only a BOM", b"\xef\xbb\xbf", &["empty input"]),
        ("header only", b"s,a,s_next\n", &["empty input"]),
        (
            "no header",
            b"0,1,1\n1,0,1\n",
            &["line 1", "column 's' not found"],
        ),
        (
            "short ragged row",
            b"s,a,s_next\n0,1,1\n1,0\n",
            &["row 2 (line 3)", "2 field(s)", "header has 3"],
        ),
        (
            "long ragged row",
            b"s,a,s_next\n0,1,1,7\n",
            &["row 1 (line 2)", "4 field(s)"],
        ),
        (
            "unterminated quote",
            b"s,a,s_next\n0,1,1\n\"1,0,1\n",
            &["row 2 (line 3)"],
        ),
        (
            "non-UTF-8 in a used column",
            b"s,a,s_next\n0,1,1\n1,\xff,1\n",
            &["row 2 (line 3)", "column 'a'", "UTF-8"],
        ),
        (
            "non-UTF-8 header name",
            b"s,\xe1,s_next\n0,1,1\n",
            &["line 1", "column 'a' not found"],
        ),
        (
            "duplicated used column",
            b"s,a,s,s_next\n0,1,2,1\n",
            &["line 1", "column 's'", "columns 1 and 3"],
        ),
        (
            "text where a symbol belongs",
            b"s,a,s_next\n0,1,1\n1,0,1\nx,0,1\n",
            &["row 3 (line 4)", "column 's'"],
        ),
        (
            "symbol too large",
            b"s,a,s_next\n0,1,1\n1,1e300,1\n",
            &["row 2 (line 3)", "column 'a'", "too large"],
        ),
        (
            "negative zero point five",
            b"s,a,s_next\n0,1,-0.5\n",
            &["row 1 (line 2)", "column 's_next'"],
        ),
        (
            "CRLF file with a bad cell",
            b"s,a,s_next\r\n0,1,1\r\n1,?,1\r\n",
            &["row 2 (line 3)", "column 'a'"],
        ),
    ];
    // continuous mode: a valid row 1, then a bad row 2 (line 3) in column x or u, with what
    // the message must say about it
    let continuous_cases: &[(&str, &[u8], &str, &str)] = &[
        ("overflowing float", b"1e400,0", "x", "infinite"),
        ("NaN float", b"1,NaN", "u", "NaN"),
        (
            "quoted text in a float column",
            b"\"1,5\",0",
            "x",
            "not a number",
        ),
        ("non-UTF-8 in a float column", b"1,\xc3\x28", "u", "UTF-8"),
    ];
    let check = |name: &str, bytes: &[u8], args: &[&str], needles: &[&str]| {
        let f = dir.write("bad.csv", bytes);
        let o = run(&f, args);
        no_panic(name, &o);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert_eq!(err.lines().count(), 1, "{name}: {err}");
        for n in needles {
            assert!(err.contains(n), "{name}: '{n}' not in: {err}");
        }
        assert!(o.stdout.is_empty(), "{name}");
    };
    for &(name, bytes, needles) in symbol_cases {
        check(name, bytes, sym, needles);
    }
    for &(name, row, column, what) in continuous_cases {
        let bytes = [&b"x,u\n0,1\n"[..], row, b"\n"].concat();
        let column = format!("column '{column}'");
        check(name, &bytes, cont, &["row 2 (line 3)", &column, what]);
    }
}

#[test]
fn random_bytes_never_panic() {
    // arbitrary bytes (mostly CSV-ish): exit 0 or 2, never a panic
    let dir = Scratch::new("rand");
    let alphabet = b"0123456789,,,\n\n\r\"-.eE+ saxn_\xff\xef\xbb\xbfNaNinf";
    let mut st = 3u64;
    for i in 0..60 {
        let mut bytes = if i % 2 == 0 {
            b"s,a,s_next\n".to_vec()
        } else {
            b"x,u\n".to_vec()
        };
        for _ in 0..(lcg(&mut st) % 200) {
            bytes.push(alphabet[(lcg(&mut st) % alphabet.len() as u64) as usize]);
        }
        let f = dir.write("rand.csv", &bytes);
        let args: &[&str] = if i % 2 == 0 {
            &["--window", "3"]
        } else {
            &["--s", "x", "--a", "u", "--bins", "3"]
        };
        let o = run(&f, args);
        no_panic("random bytes", &o);
        assert!(
            matches!(o.status.code(), Some(0) | Some(2)),
            "{:?}: {}",
            String::from_utf8_lossy(&bytes),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

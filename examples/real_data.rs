//! The twin on real and benchmark data, against a simple error monitor.
//!
//! * **UAV** — a real ArduCopter 3.3 flight log (`dronekit-la-testdata`, `log171`), 10 Hz: one
//!   channel per body axis, `S` = rate setpoint − measured rate, `A` = rate-controller output.
//!   Bin edges and baseline from LOITER flight 90–150 s, thresholds calibrated on LOITER
//!   150 s – the ACRO switch (217.3 s); then the whole log is run and the ACRO switch and the
//!   flip (about 239.0 s) are scored.
//! * **TEP** — the Tennessee Eastman benchmark (Braatz), 3-minute samples: the reactor
//!   temperature loop and three level loops (`S` = setpoint − controlled variable, `A` = the
//!   manipulated variable). Edges and baseline from `d00_train.csv`, thresholds from
//!   `d00_te.csv`, then each `dNN_te.csv` (fault NN from sample 160) is run and scored.
//!
//! This file holds the datasets (files, columns, channels, segments, onsets, faults) and the
//! report; the rest is the library: each CSV segment becomes a [`fit::Recording`], the twin is
//! fitted by [`fit::fit`] and rebuilt by [`Twin::from_fitted`], runs are replayed by
//! [`fit::replay`] and scored by [`infotwin::score`]. Both datasets are compared with the
//! library's two-sided CUSUM ([`Cusum`]) on the standardised tracking errors (the "error
//! monitor") and on the errors and the actions together ("S+A monitor"), whose threshold
//! gives at most the twin's target false-alarm rate on the same calibration data.
//!
//! The data are not in the repository: they are read from `--data` (default `../shared/data`,
//! the folder with `uav_dronekit_log171/` and `tep_braatz/`).
//!
//! ```sh
//! cargo run --release --example real_data -- [--data ../shared/data] [--out out/real_data]
//! ```
//!
//! Writes `real_data.json` and `real_data.md` to `--out`. The output is deterministic.

use std::collections::HashMap;
use std::error::Error;
use std::fmt::Write as _;
use std::io::Read;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use infotwin::batch::{run_item, FailurePolicy, Outcomes};
use infotwin::classical::{calibrate_threshold_to, Cusum, CusumSettings};
use infotwin::fit::{self, nominal_hours_needed, FitData, FitSpec, FittedTwin, Labels, Recording};
use infotwin::metrics::EntropyEstimator;
use infotwin::score::{
    detection_summary, score_fault, score_recording, AlarmEvent, Alarms, FaultScore, RunScore,
    TwinAlarms,
};
use infotwin::twin::{ChannelSpec, Twin};
use serde_json::{json, Value};

type Res<T> = Result<T, Box<dyn Error>>;

/// Alarms closer than this (s) are one event: only alarms of the same cycle (several tests or
/// channels firing at once) are merged.
const MERGE_GAP_S: f64 = 0.0;

/// The JSON key prefix of the twin, the error CUSUM and the S+A CUSUM.
const DETECTOR_KEYS: [&str; 3] = ["twin", "monitor", "monitor_sa"];

/// Command-line flags.
#[derive(Parser, Debug, Clone)]
#[command(about = "The twin on real flight data (dronekit log171) and on the TEP benchmark")]
struct Args {
    /// Folder holding `uav_dronekit_log171/` and `tep_braatz/`.
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// Output folder for `real_data.json` and `real_data.md`.
    #[arg(long, default_value = "out/real_data")]
    out: PathBuf,
}

// ------------------------------------------------------------------------------------------
// CSV → recordings
// ------------------------------------------------------------------------------------------

/// Columns read from a CSV file with a header row.
#[derive(Debug, Default)]
struct Columns {
    numeric: HashMap<String, Vec<f64>>,
    text: HashMap<String, Vec<String>>,
    rows: usize,
}

impl Columns {
    fn num(&self, name: &str) -> Res<&[f64]> {
        Ok(self
            .numeric
            .get(name)
            .ok_or_else(|| format!("column '{name}' was not read"))?)
    }

    fn text(&self, name: &str) -> Res<&[String]> {
        Ok(self
            .text
            .get(name)
            .ok_or_else(|| format!("column '{name}' was not read"))?)
    }
}

/// Reads the `numeric` columns (an empty cell is NaN: "no record yet") and the `text` columns
/// of a CSV with a header row. A missing column, a ragged row or a cell that is not a number
/// is an error naming the row (1-based, the header is row 1) and the column.
fn parse_csv<R: Read>(input: R, numeric: &[&str], text: &[&str]) -> Res<Columns> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(input);
    let headers = rdr.headers()?.clone();
    let find = |name: &str| -> Res<usize> {
        Ok(headers
            .iter()
            .position(|h| h.trim() == name)
            .ok_or_else(|| format!("column '{name}' not found in the header"))?)
    };
    let num_idx = numeric.iter().map(|n| find(n)).collect::<Res<Vec<_>>>()?;
    let text_idx = text.iter().map(|n| find(n)).collect::<Res<Vec<_>>>()?;
    let mut c = Columns::default();
    for (r, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| format!("row {}: {e}", r + 2))?;
        for (name, &i) in numeric.iter().zip(&num_idx) {
            let cell = rec.get(i).unwrap_or("").trim();
            let v = match cell {
                "" => f64::NAN,
                _ => cell.parse::<f64>().map_err(|e| {
                    format!(
                        "row {} column '{name}': '{cell}' is not a number ({e})",
                        r + 2
                    )
                })?,
            };
            c.numeric.entry(name.to_string()).or_default().push(v);
        }
        for (name, &i) in text.iter().zip(&text_idx) {
            let cell = rec.get(i).unwrap_or("").to_string();
            c.text.entry(name.to_string()).or_default().push(cell);
        }
        c.rows += 1;
    }
    Ok(c)
}

fn read_csv(path: &Path, numeric: &[&str], text: &[&str]) -> Res<Columns> {
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_csv(std::io::BufReader::new(f), numeric, text)
        .map_err(|e| format!("{}: {e}", path.display()).into())
}

/// The first term of a tracking error: a logged setpoint or a constant one.
#[derive(Clone, Copy, Debug)]
enum Setpoint {
    Column(&'static str),
    Constant(f64),
}

/// One channel: `S = setpoint − measured`, `A = action`.
#[derive(Clone, Copy, Debug)]
struct ChannelDef {
    name: &'static str,
    setpoint: Setpoint,
    measured: &'static str,
    action: &'static str,
    why: &'static str,
}

impl ChannelDef {
    fn s_text(&self) -> String {
        match self.setpoint {
            Setpoint::Column(c) => format!("{c} − {}", self.measured),
            Setpoint::Constant(v) => format!("{v} − {}", self.measured),
        }
    }

    fn columns(&self) -> Vec<&'static str> {
        let mut c = vec![self.measured, self.action];
        if let Setpoint::Column(s) = self.setpoint {
            c.push(s);
        }
        c
    }

    fn json(&self) -> Value {
        json!({"name": self.name, "s": self.s_text(), "a": self.action,
               "s_next": "S at t + lag", "why": self.why})
    }
}

/// A segment of a file: the recording (input and action `i` are channel `i`'s `S` and `A`;
/// the recording's clock is cycle × dt) and the file's own time of each cycle, s, on which
/// alarms are reported and scored.
struct Run {
    rec: Recording,
    clock: Vec<f64>,
}

/// Rows `rows` of `cols` as a [`Run`]. The error magnitude is not recorded (NaN): the loops
/// share no unit and nothing here uses it.
fn segment(
    cols: &Columns,
    defs: &[ChannelDef],
    set: &Settings,
    time_s: &[f64],
    rows: Range<usize>,
    labels: Labels,
) -> Res<Run> {
    let mut s_cols = Vec::with_capacity(defs.len());
    let mut a_cols = Vec::with_capacity(defs.len());
    for d in defs {
        let meas = cols.num(d.measured)?;
        s_cols.push(match d.setpoint {
            Setpoint::Column(c) => cols.num(c)?.iter().zip(meas).map(|(x, y)| x - y).collect(),
            Setpoint::Constant(v) => meas.iter().map(|y| v - y).collect::<Vec<f64>>(),
        });
        a_cols.push(cols.num(d.action)?);
    }
    let mut rec = Recording::new(set.dt_s, defs.len(), defs.len(), 0, labels)?;
    for k in rows.clone() {
        let s: Vec<f64> = s_cols.iter().map(|c| c[k]).collect();
        let a: Vec<f64> = a_cols.iter().map(|c| c[k]).collect();
        rec.push(&s, &a, f64::NAN, &[])?;
    }
    Ok(Run {
        rec,
        clock: time_s[rows].to_vec(),
    })
}

// ------------------------------------------------------------------------------------------
// The twin (infotwin::fit) and the CUSUM monitors (infotwin::classical)
// ------------------------------------------------------------------------------------------

/// Twin settings of one dataset, fixed before any test data was run.
#[derive(Clone, Copy, Debug)]
struct Settings {
    bins: u32,
    window: usize,
    lag: usize,
    dt_s: f64,
    far_per_hour: f64,
    smoothing: f64,
    cusum_k: f64,
}

impl Settings {
    fn json(&self) -> Value {
        json!({"bins": self.bins, "window": self.window, "lag": self.lag, "dt_s": self.dt_s,
               "estimator": "miller_madow", "false_alarms_per_hour": self.far_per_hour,
               "smoothing": self.smoothing, "calibration_block": self.window,
               "monitor_cusum_k_sigma": self.cusum_k})
    }

    /// The fit: one channel per definition, calibration on blocks of one window (the nominal
    /// segments hold only 6–9 windows; the default three-window blocks would give fewer than
    /// the five a threshold needs) and no verification: neither dataset has nominal data left
    /// over for it (see [`verification_note`]).
    fn spec(&self, defs: &[ChannelDef], data_tag: &str) -> FitSpec {
        let channels = (0..defs.len())
            .map(|i| ChannelSpec {
                name: defs[i].name.to_string(),
                s_features: vec![i],
                a_features: vec![i],
                lag: self.lag,
                window: self.window,
                estimator: EntropyEstimator::MillerMadow,
            })
            .collect();
        FitSpec {
            smoothing: self.smoothing,
            far_per_hour: self.far_per_hour,
            block_windows: 1,
            verify: false,
            data_tag: data_tag.to_string(),
            ..FitSpec::new(self.dt_s, channels, self.bins)
        }
    }
}

/// Edges and baseline from `learn`, thresholds for `set.far_per_hour` from `calibration`.
fn fit_twin(
    defs: &[ChannelDef],
    set: &Settings,
    tag: &str,
    learn: &Recording,
    calibration: &Recording,
) -> Res<FittedTwin> {
    let data = FitData {
        edges: vec![learn.clone()],
        learning: vec![learn.clone()],
        calibration: vec![calibration.clone()],
        verification: Vec::new(),
    };
    Ok(fit::fit(&set.spec(defs, tag), &data)?)
}

/// The sentence on verification: what the library's fit would need, and what there is.
fn verification_note(fitted: &FittedTwin, set: &Settings, held_out: &str) -> String {
    format!(
        "Verification skipped (`FitSpec::verify = false`, recorded in the fit): the library \
         verifies thresholds on held-out nominal runs, and at {} false alarm(s) per hour that \
         needs {:.1} h (the rule of three); {held_out} The thresholds are the calibration's \
         ({:.3} h, {} blocks), unverified, and the false alarms below are their only test.",
        set.far_per_hour,
        nominal_hours_needed(set.far_per_hour),
        fitted.calibration.hours,
        fitted.calibration.blocks,
    )
}

/// One test that fired: its cycle in the run and what it was.
#[derive(Clone, Debug)]
struct Fired {
    k: usize,
    channel: usize,
    metric: &'static str,
    test: &'static str,
    direction: &'static str,
}

/// A run of the fitted twin: its alarm events on the run's clock, every test that fired, and
/// per cycle whether any channel's alarm was raised.
struct TwinRun {
    alarms: Alarms,
    fired: Vec<Fired>,
    active: Vec<bool>,
}

/// A fresh twin from `fitted` over `run`. The twin runs on the recording's clock (cycle × dt,
/// as [`fit::replay`] feeds it); its alarms are then placed on the file's clock.
fn run_twin(fitted: &FittedTwin, run: &Run) -> Res<TwinRun> {
    let mut twin = Twin::from_fitted(fitted)?;
    let mut events = TwinAlarms::new(MERGE_GAP_S)?;
    let (mut fired, mut active) = (Vec::new(), Vec::with_capacity(run.rec.len()));
    fit::replay(&mut twin, &run.rec, |k, t| {
        let r = t.report();
        events.observe(r);
        fired.extend(r.detections.iter().map(|d| Fired {
            k,
            channel: d.deviation.channel,
            metric: d.deviation.metric.name(),
            test: d.deviation.test.name(),
            direction: d.deviation.direction.name(),
        }));
        active.push(r.signals.iter().any(|s| s.alarm));
    })?;
    // from the recording's clock (cycle × dt) to the file's
    let on_clock = events.alarms().events().iter().map(|e| AlarmEvent {
        time_s: (run.clock)
            .get((e.time_s / run.rec.dt_s).round() as usize)
            .map_or(f64::NAN, |&t| t),
        ..e.clone()
    });
    Ok(TwinRun {
        alarms: Alarms::merge(on_clock, MERGE_GAP_S)?,
        fired,
        active,
    })
}

/// The smallest threshold for which one CUSUM per signal raises at most `allowed` alarms (one
/// per signal crossing) on the calibration signals ([`calibrate_threshold_to`] run to
/// adjacent floats).
fn calibrate_threshold(signals: &[Vec<f64>], configs: &[CusumSettings], allowed: usize) -> f64 {
    // without restarts the statistic bounds the restarted one: above its maximum nothing fires
    let mut top: f64 = 0.0;
    for (sig, c) in signals.iter().zip(configs) {
        let mut c = Cusum::new(*c).expect("validated config");
        for &x in sig {
            c.update(x);
            top = top.max(c.statistic());
        }
    }
    let hi = top * (1.0 + 1e-12) + 1e-12;
    let alarms = |h: f64| cusum_alarms(signals, configs, h).len() as u64;
    calibrate_threshold_to(alarms, allowed as u64, f64::MIN_POSITIVE, hi, 0.0).unwrap_or(hi)
}

/// Alarms `(sample index, signal)` of one CUSUM per signal with a common threshold `h`.
fn cusum_alarms(signals: &[Vec<f64>], configs: &[CusumSettings], h: f64) -> Vec<(usize, usize)> {
    let mut bank: Vec<Cusum> = configs
        .iter()
        .map(|c| Cusum::new(CusumSettings { threshold: h, ..*c }).expect("validated config"))
        .collect();
    let n = signals.iter().map(Vec::len).max().unwrap_or(0);
    let mut out = Vec::new();
    for t in 0..n {
        for (j, (sig, c)) in signals.iter().zip(&mut bank).enumerate() {
            if sig.get(t).is_some_and(|&x| c.update(x)) {
                out.push((t, j));
            }
        }
    }
    out
}

/// A calibrated bank of the library's two-sided CUSUMs ([`Cusum`]: Page's test, Montgomery's
/// tabular form; reference `k = cusum_k` σ, restart after an alarm, non-finite samples
/// skipped) over some of the twin's variables, with one common threshold.
struct Monitor {
    /// Which variable of each cycle: `(channel, true for S / false for A)`.
    vars: Vec<(usize, bool)>,
    configs: Vec<CusumSettings>,
    h: f64,
    allowed: usize,
}

fn signals(rec: &Recording, vars: &[(usize, bool)]) -> Vec<Vec<f64>> {
    vars.iter()
        .map(|&(i, is_s)| match is_s {
            true => rec.input_series(i),
            false => rec.action_series(i),
        })
        .collect()
}

impl Monitor {
    /// Mean/σ from `learn` ([`CusumSettings::fit`]); `h` for at most `far_per_hour` alarms per
    /// hour on `calibration`.
    fn fit(
        vars: Vec<(usize, bool)>,
        set: &Settings,
        learn: &Recording,
        calibration: &Recording,
    ) -> Res<Self> {
        let configs = signals(learn, &vars)
            .iter()
            .zip(&vars)
            .map(|(s, v)| CusumSettings::fit(s, set.cusum_k).map_err(|e| format!("{v:?}: {e}")))
            .collect::<Result<Vec<_>, _>>()?;
        let allowed = (set.far_per_hour * fit::hours(std::slice::from_ref(calibration)) + 1e-9)
            .floor() as usize;
        let h = calibrate_threshold(&signals(calibration, &vars), &configs, allowed);
        Ok(Monitor {
            vars,
            configs,
            h,
            allowed,
        })
    }

    /// Alarm events on the run's clock.
    fn run(&self, run: &Run) -> Res<Alarms> {
        let times: Vec<f64> = cusum_alarms(&signals(&run.rec, &self.vars), &self.configs, self.h)
            .into_iter()
            .map(|(k, _)| run.clock[k])
            .collect();
        Ok(Alarms::from_times(&times, MERGE_GAP_S)?)
    }
}

/// The error monitor's and the S+A monitor's variables for `n` channels.
fn monitor_vars(n: usize) -> [Vec<(usize, bool)>; 2] {
    [
        (0..n).map(|i| (i, true)).collect(),
        (0..n).flat_map(|i| [(i, true), (i, false)]).collect(),
    ]
}

/// Events in `[from_s, to_s)`.
fn count_in(a: &Alarms, from_s: f64, to_s: f64) -> usize {
    a.count_before(to_s) - a.count_before(from_s)
}

// ------------------------------------------------------------------------------------------
// Report helpers
// ------------------------------------------------------------------------------------------

struct Report {
    json: Value,
    md: String,
    /// The dataset's bullet of the verdict.
    verdict: String,
}

/// The text of the sections of a SOURCE.md whose headings are `titles`, as a block quote.
fn quote_sections(source_md: &str, titles: &[&str]) -> String {
    let mut out = String::new();
    let mut on = false;
    for line in source_md.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            on = titles.contains(&h.trim());
        }
        if on {
            out.push_str(if line.is_empty() { ">" } else { "> " });
            out.push_str(line.trim_start_matches('#').trim_start());
            out.push('\n');
        }
    }
    out
}

/// The dataset's heading, its quoted SOURCE.md and its channel table.
fn source_and_channels(md: &mut String, dir: &Path, source: &str, head: &str, defs: &[ChannelDef]) {
    let _ = writeln!(md, "**Source** (quoted from `{source}/SOURCE.md`):\n");
    if let Ok(src) = std::fs::read_to_string(dir.join("SOURCE.md")) {
        md.push_str(&quote_sections(&src, &["Where it came from", "License"]));
        md.push('\n');
    }
    let _ = writeln!(md, "{head}\n");
    let _ = writeln!(md, "| channel | S | A | why |\n|---|---|---|---|");
    for d in defs {
        let _ = writeln!(
            md,
            "| {} | `{}` | `{}` | {} |",
            d.name,
            d.s_text(),
            d.action,
            d.why
        );
    }
    md.push('\n');
}

fn or_none(v: &[String]) -> String {
    if v.is_empty() {
        "none".to_string()
    } else {
        v.join(", ")
    }
}

// ------------------------------------------------------------------------------------------
// UAV: dronekit-la log171
// ------------------------------------------------------------------------------------------

const UAV_SETTINGS: Settings = Settings {
    bins: 4,
    window: 80,
    lag: 2,
    dt_s: 0.1,
    far_per_hour: 1.0,
    smoothing: 0.5,
    cusum_k: 0.5,
};

const UAV_CHANNELS: [ChannelDef; 3] = [
    ChannelDef {
        name: "roll_rate",
        setpoint: Setpoint::Column("RATE_RDes"),
        measured: "RATE_R",
        action: "RATE_ROut",
        why: "rate-loop tracking error and the rate controller's output (SOURCE.md: the suggested roll channel)",
    },
    ChannelDef {
        name: "pitch_rate",
        setpoint: Setpoint::Column("RATE_PDes"),
        measured: "RATE_P",
        action: "RATE_POut",
        why: "the same for pitch",
    },
    ChannelDef {
        name: "yaw_rate",
        setpoint: Setpoint::Column("RATE_YDes"),
        measured: "RATE_Y",
        action: "RATE_YOut",
        why: "the same for yaw (dronekit-la reports a yaw-axis motor imbalance)",
    },
];

/// Start and end of the learning segment (LOITER), s; calibration runs from the end to the
/// ACRO switch. SOURCE.md suggests LOITER 90–210 s as the baseline.
const UAV_LEARN_S: (f64, f64) = (90.0, 150.0);
/// Loss of control / flip, s (SOURCE.md: "About 239.0 s: loss of control").
const UAV_FLIP_S: f64 = 239.0;

fn uav(dir: &Path) -> Res<Report> {
    let set = UAV_SETTINGS;
    let defs = &UAV_CHANNELS;
    let mut numeric = vec!["t_s"];
    numeric.extend(defs.iter().flat_map(ChannelDef::columns));
    let cols = read_csv(&dir.join("log171_10hz.csv"), &numeric, &["mode", "event"])?;
    let t = cols.num("t_s")?;
    let idx_at = |time: f64| t.iter().position(|&x| x >= time).unwrap_or(t.len());
    let takeoff = cols
        .text("event")?
        .iter()
        .position(|e| e.split_whitespace().any(|w| w == "EV=28"))
        .ok_or("no takeoff event (EV=28) in the log")?;
    let acro = cols
        .text("mode")?
        .iter()
        .position(|m| m == "ACRO")
        .ok_or("no ACRO mode in the log")?;
    let (l0, l1, flip, end) = (
        idx_at(UAV_LEARN_S.0),
        idx_at(UAV_LEARN_S.1),
        idx_at(UAV_FLIP_S),
        t.len(),
    );
    let seg = |rows: Range<usize>, scenario: &str| {
        let labels = Labels {
            scenario: scenario.into(),
            ..Labels::default()
        };
        segment(&cols, defs, &set, t, rows, labels)
    };
    let learn = seg(l0..l1, "nominal")?.rec;
    let calibration = seg(l1..acro, "nominal")?.rec;
    let fitted = fit_twin(defs, &set, "log171_10hz.csv LOITER", &learn, &calibration)?;
    // The scored runs start at takeoff: on the ground (disarmed, then idling) nothing is
    // nominal flight, and a CUSUM charged there takes most of the flight to drain. The
    // whole-log run (from the first row) is reported alongside.
    let air = seg(takeoff..end, "flight from takeoff")?;
    let twin = run_twin(&fitted, &air)?;
    let whole = run_twin(&fitted, &seg(0..end, "whole log")?)?;
    let [err_mon, sa_mon] =
        monitor_vars(defs.len()).map(|v| Monitor::fit(v, &set, &learn, &calibration));
    let (err_mon, sa_mon) = (err_mon?, sa_mon?);
    let (err, sa) = (err_mon.run(&air)?, sa_mon.run(&air)?);
    let twin_active = |i: usize| i >= takeoff && twin.active[i - takeoff];
    let at = |i: usize| if i < end { t[i] } else { f64::INFINITY };

    let segments: [(&str, usize, usize); 5] = [
        ("LOITER: takeoff to learning", takeoff, l0),
        ("LOITER: learning segment (in sample)", l0, l1),
        ("LOITER: calibration segment (in sample)", l1, acro),
        ("ACRO before the flip", acro, flip),
        ("flip and after", flip, end),
    ];
    let mut runs = Vec::new();
    let mut event_rows = String::new();
    // per event: the first alarm at or after it of the twin, the error and the S+A CUSUM;
    // false alarms: those raised airborne in LOITER (before the ACRO switch)
    let first = |a: &Alarms, onset: usize| score_fault(a, t[onset], f64::INFINITY);
    let loiter_false = [&twin.alarms, &err, &sa].map(|a| a.count_before(t[acro]));
    let mut events: Vec<[FaultScore; 3]> = Vec::new();
    for (name, onset) in [("acro_switch", acro), ("flip", flip)] {
        let s = [
            first(&twin.alarms, onset)?,
            first(&err, onset)?,
            first(&sa, onset)?,
        ];
        // rounded to the millisecond of the log's time stamps
        let delay = |k: usize| s[k].delay_s.map(|d| (d * 1000.0).round() / 1000.0);
        let mut run = json!({
            "run": format!("log171 {name}"),
            "event": name,
            "event_s": t[onset],
            "false_alarm_span_s": [t[takeoff], t[acro]],
            "twin_alarm_raised_at_event": twin_active(onset),
        });
        for (k, p) in DETECTOR_KEYS.iter().enumerate() {
            run[format!("{p}_first_alarm_s")] = json!(s[k].alarm_time_s);
            run[format!("{p}_delay_s")] = json!(delay(k));
            run[format!("{p}_false_alarms")] = json!(loiter_false[k]);
        }
        runs.push(run);
        let cell = |f: &FaultScore| match (f.alarm_time_s, f.delay_s) {
            (Some(a), Some(d)) => format!("{a:.1} s (+{d:.1} s)"),
            _ => "none".to_string(),
        };
        let _ = writeln!(
            event_rows,
            "| {} | {:.1} | {} | {} | {} | {} |",
            if name == "flip" {
                "flip / loss of control"
            } else {
                "switch to ACRO (benign)"
            },
            t[onset],
            cell(&s[0]),
            if twin_active(onset) { "yes" } else { "no" },
            cell(&s[1]),
            cell(&s[2]),
        );
        events.push(s);
    }

    let mut md = String::new();
    let _ = writeln!(
        md,
        "### UAV: ArduCopter flight log `log171` (real flight)\n"
    );
    let _ =
        writeln!(
        md,
        "File `uav_dronekit_log171/log171_10hz.csv`: {} rows, {:.1}–{:.1} s. Takeoff (EV=28) at \
         {:.1} s, ACRO from {:.1} s, flip at about {:.1} s (SOURCE.md).\n",
        cols.rows, t[0], t[end - 1], t[takeoff], t[acro], UAV_FLIP_S
    );
    let head = format!(
        "**Channels** (one per body axis, `S′ = S(t + {} cycles)` = {:.1} s):",
        set.lag,
        set.lag as f64 * set.dt_s
    );
    source_and_channels(&mut md, dir, "uav_dronekit_log171", &head, defs);
    let _ = writeln!(
        md,
        "The 10 Hz file is used because it is the one with the rate setpoint, the measured rate \
         and the controller output side by side; the 50 Hz file has motor PWM and IMU but no \
         setpoints, hence no tracking error.\n"
    );
    let Settings {
        bins,
        window,
        smoothing,
        cusum_k,
        far_per_hour: far,
        ..
    } = set;
    let (learn_s, l_end, n_learn, n_cal) = (t[l0], UAV_LEARN_S.1, learn.len(), calibration.len());
    let (blocks, win_s) = (fitted.calibration.blocks, window as f64 * set.dt_s);
    let (err_h, allowed, sa_h) = (err_mon.h, err_mon.allowed, sa_mon.h);
    let note = verification_note(
        &fitted,
        &set,
        "this flight has no nominal segment left for it (the LOITER flight outside the \
         learning and calibration segments is the false-alarm test below).",
    );
    let _ = writeln!(
        md,
        "**Setup.** {bins} quantile bins per variable fitted on LOITER {learn_s:.0}–{l_end:.0} s \
         ({n_learn} cycles), which is also where the baseline is learned; thresholds for {far} \
         false alarm(s) per hour calibrated on LOITER {l_end:.0} s – ACRO switch ({n_cal} \
         cycles, {blocks} one-window blocks). Window {window} cycles ({win_s:.0} s), \
         Miller–Madow, smoothing {smoothing}; fitted by `infotwin::fit::fit`. {note} The twin \
         and the monitors then run from takeoff to the end of the log (a run from the first row \
         is reported below). Error monitor: two-sided CUSUM (k = {cusum_k} σ) on each axis' \
         standardised rate error, mean/σ from the learning segment, h = {err_h:.3} (at most \
         {allowed} alarm(s) on the calibration segment); S+A monitor: the same on the errors \
         and the controller outputs, h = {sa_h:.3}. Alarms of one cycle (several tests or \
         signals at once) count as one.\n"
    );
    let _ = writeln!(md, "Alarms raised per segment:\n");
    let _ = writeln!(
        md,
        "| segment | span (s) | twin | error CUSUM | S+A CUSUM |\n|---|---|---|---|---|"
    );
    let mut seg_json = Vec::new();
    for (name, a, b) in segments {
        let n = [&twin.alarms, &err, &sa].map(|x| count_in(x, t[a], at(b)));
        let span = format!("{:.1}–{:.1}", t[a.min(end - 1)], t[b.min(end - 1)]);
        let _ = writeln!(md, "| {name} | {span} | {} | {} | {} |", n[0], n[1], n[2]);
        seg_json.push(json!({"segment": name, "from_s": t[a.min(end - 1)],
            "twin_alarms": n[0], "monitor_alarms": n[1], "monitor_sa_alarms": n[2]}));
    }
    let _ = writeln!(
        md,
        "\nEvents (the twin and the monitors run from takeoff; first new alarm at or after \
         the event; false alarms are those raised airborne in LOITER, {:.1}–{:.1} s, most of \
         it in sample):\n",
        t[takeoff], t[acro]
    );
    let _ = writeln!(
        md,
        "| event | at (s) | twin first alarm | twin alarm already raised | error CUSUM first alarm | S+A CUSUM first alarm |\n|---|---|---|---|---|---|"
    );
    md.push_str(&event_rows);
    let whole_times: Vec<String> = whole
        .fired
        .iter()
        .map(|a| {
            format!(
                "{:.1} s ({}, {} {})",
                t[a.k], defs[a.channel].name, a.metric, a.test
            )
        })
        .collect();
    let raised = |on: bool| if on { "still raised" } else { "not raised" };
    let _ = writeln!(
        md,
        "\nRun instead from the log's first row (on the ground), the twin raises {} alarm(s) ({} \
         tests fired): {}. Its alarm is {} at the ACRO switch and {} at the flip.{}",
        whole.alarms.len(),
        whole.fired.len(),
        or_none(&whole_times),
        raised(whole.active[acro]),
        raised(whole.active[flip]),
        if whole.active[acro] {
            format!(
                " An alarm clears only after {} s in which no test fires, and a CUSUM charged \
                 on the ground drains by only about k = {} per cycle once z is back near 0: \
                 in this log the CUSUM tests charged on the ground keep firing through the \
                 LOITER flight, so that run says nothing about the events. That is why the \
                 scored runs above start at takeoff.",
                fitted.detector.clear_after_s, set.cusum_k
            )
        } else {
            String::new()
        }
    );
    let fired_row = |a: &Fired| {
        (
            t[takeoff + a.k],
            defs[a.channel].name,
            a.metric,
            a.test,
            a.direction,
        )
    };
    let after: Vec<&Fired> = twin
        .fired
        .iter()
        .filter(|a| takeoff + a.k >= acro)
        .collect();
    if !after.is_empty() {
        let _ = writeln!(md, "\nThe twin's alarms from the ACRO switch on:\n");
        let _ = writeln!(
            md,
            "| t (s) | channel | metric | test | direction |\n|---|---|---|---|---|"
        );
        for a in after {
            let (ts, ch, m, te, d) = fired_row(a);
            let _ = writeln!(md, "| {ts:.1} | {ch} | {m} | {te} | {d} |");
        }
    }
    md.push('\n');
    let json = json!({
        "dataset": "uav_dronekit_log171",
        "file": "uav_dronekit_log171/log171_10hz.csv",
        "settings": set.json(),
        "learn_s": [t[l0], t[l1]],
        "calibration_s": [t[l1], t[acro]],
        "calibration_blocks": fitted.calibration.blocks,
        "fit": fit_json(&fitted)?,
        "monitor_h": err_mon.h,
        "monitor_sa_h": sa_mon.h,
        "monitor_allowed_calibration_alarms": err_mon.allowed,
        "channels": defs.iter().map(ChannelDef::json).collect::<Vec<_>>(),
        "segments": seg_json,
        "scored_runs_start_s": t[takeoff],
        "whole_log_run": {
            "twin_alarms_s": whole.alarms.times(),
            "twin_tests_fired_s": whole.fired.iter().map(|a| t[a.k]).collect::<Vec<_>>(),
            "twin_alarm_raised_at_acro_switch": whole.active[acro],
            "twin_alarm_raised_at_flip": whole.active[flip],
        },
        "twin_alarms": twin.fired.iter().map(|a| {
            let (ts, ch, m, te, d) = fired_row(a);
            json!({"t_s": ts, "channel": ch, "metric": m, "test": te, "direction": d})
        }).collect::<Vec<_>>(),
        "runs": runs,
    });
    let after_of = |f: &FaultScore| match f.delay_s {
        Some(d) => format!("{d:.1} s after"),
        None => "no alarm".to_string(),
    };
    let [a0, a1, a2] = events[0].each_ref().map(after_of);
    let [f0, f1, f2] = events[1].each_ref().map(after_of);
    let state = match twin_active(flip) {
        true => "was already in alarm (raised during ACRO)",
        false => "was not in alarm",
    };
    let lead = match (events[1][0].alarm_time_s, events[1][1].alarm_time_s) {
        (Some(tw), Some(ew)) if ew < tw => {
            ": **for the loss of control the simple error monitor is the faster detector**"
        }
        (None, Some(_)) => ": **only the simple error monitor flags the loss of control**",
        _ => "",
    };
    let (t_off, t_acro, cal_s) = (t[takeoff], t[acro], t[acro] - t[l1]);
    let [lf0, lf1, lf2] = loiter_false;
    let (in_learn, windows) = (count_in(&twin.alarms, t[l0], t[l1]), n_learn / window);
    let verdict = format!(
        "* **UAV (one real flight, so one trial: an illustration, not a detection rate).** After \
         the switch to ACRO the twin's first alarm came {a0} (error CUSUM: {a1}, S+A CUSUM: \
         {a2}). At the flip the twin {state}; its first new alarm came {f0}, while the error \
         CUSUM fired {f1} and the S+A CUSUM {f2}{lead}. Airborne in LOITER \
         ({t_off:.1}–{t_acro:.1} s, almost all of it the learning and calibration data) the \
         twin raised {lf0} alarm(s) ({in_learn} inside its own learning segment), the error \
         CUSUM {lf1} and the S+A CUSUM {lf2}: with {windows} non-overlapping windows to learn \
         the baseline spreads from and {cal_s:.0} s to calibrate on, the twin's thresholds are \
         rough.\n"
    );
    Ok(Report { json, md, verdict })
}

/// What the fit used and recorded (calibration, verification).
fn fit_json(fitted: &FittedTwin) -> Res<Value> {
    Ok(json!({
        "edges_from": serde_json::to_value(fitted.edges_from)?,
        "learning": serde_json::to_value(fitted.learning)?,
        "calibration": serde_json::to_value(fitted.calibration)?,
        "verification": serde_json::to_value(fitted.verification)?,
        "verification_hours_needed": nominal_hours_needed(fitted.far_per_hour),
    }))
}

// ------------------------------------------------------------------------------------------
// TEP: Braatz benchmark
// ------------------------------------------------------------------------------------------

const TEP_SETTINGS: Settings = Settings {
    bins: 4,
    window: 100,
    lag: 1,
    dt_s: 180.0,
    far_per_hour: 0.02,
    smoothing: 0.5,
    cusum_k: 0.5,
};

const TEP_CHANNELS: [ChannelDef; 4] = [
    ChannelDef {
        name: "reactor_temperature",
        setpoint: Setpoint::Constant(120.40),
        measured: "XMEAS_9",
        action: "XMV_10",
        why: "reactor temperature loop via the cooling-water flow: the loop SOURCE.md ties to faults 4, 11, 13, 14",
    },
    ChannelDef {
        name: "reactor_level",
        setpoint: Setpoint::Constant(75.0),
        measured: "XMEAS_8",
        action: "XMV_4",
        why: "reactor level via the A+C feed (SOURCE.md level channel)",
    },
    ChannelDef {
        name: "separator_level",
        setpoint: Setpoint::Constant(50.0),
        measured: "XMEAS_12",
        action: "XMV_7",
        why: "separator level via the separator liquid flow (SOURCE.md level channel)",
    },
    ChannelDef {
        name: "stripper_level",
        setpoint: Setpoint::Constant(50.0),
        measured: "XMEAS_15",
        action: "XMV_8",
        why: "stripper level via the stripper liquid product flow (SOURCE.md level channel)",
    },
];

/// Sample at which every `dNN_te.csv` switches its fault on (SOURCE.md).
const TEP_ONSET: usize = 160;
/// "Within 8 h": the deadline of the second detection count, s (160 samples, inclusive).
const TEP_DEADLINE_S: f64 = 8.0 * 3600.0;

const TEP_FAULTS: [&str; 21] = [
    "A/C feed ratio step",
    "B composition step",
    "D feed temperature step",
    "reactor cooling-water inlet temperature step",
    "condenser cooling-water inlet temperature step",
    "A feed loss",
    "C header pressure loss",
    "A, B, C feed composition random",
    "D feed temperature random",
    "C feed temperature random",
    "reactor cooling-water inlet temperature random",
    "condenser cooling-water inlet temperature random",
    "reaction kinetics slow drift",
    "reactor cooling-water valve sticking",
    "condenser cooling-water valve sticking",
    "unknown",
    "unknown",
    "unknown",
    "unknown",
    "unknown",
    "stream 4 valve fixed",
];

/// A whole TEP file as a run; its clock is `sample × dt`.
fn tep_file(dir: &Path, name: &str, labels: Labels) -> Res<Run> {
    let (defs, set) = (&TEP_CHANNELS, &TEP_SETTINGS);
    let mut numeric = vec!["sample"];
    numeric.extend(defs.iter().flat_map(ChannelDef::columns));
    let cols = read_csv(&dir.join(name), &numeric, &[])?;
    let t: Vec<f64> = cols.num("sample")?.iter().map(|k| k * set.dt_s).collect();
    segment(&cols, defs, set, &t, 0..cols.rows, labels)
}

/// Runs fault `1..=n` with `run_one`, each on its own: a fault whose run errors or panics is
/// listed (labelled with its file, `tep_braatz/dNN_te.csv`) and the others go on.
fn fault_runs<T>(n: usize, mut run_one: impl FnMut(usize) -> Res<T>) -> Outcomes<T> {
    let mut out = Outcomes::new();
    for nn in 1..=n {
        let r = run_item(|| run_one(nn));
        out.push(format!("tep_braatz/d{nn:02}_te.csv"), None, r);
    }
    out
}

fn tep(dir: &Path) -> Res<Report> {
    let set = TEP_SETTINGS;
    let defs = &TEP_CHANNELS;
    let learn = tep_file(dir, "d00_train.csv", Labels::nominal(None))?;
    let calibration = tep_file(dir, "d00_te.csv", Labels::nominal(None))?;
    let fitted = fit_twin(defs, &set, "tep_braatz d00", &learn.rec, &calibration.rec)?;
    let [err_mon, sa_mon] =
        monitor_vars(defs.len()).map(|v| Monitor::fit(v, &set, &learn.rec, &calibration.rec));
    let (err_mon, sa_mon) = (err_mon?, sa_mon?);
    let minutes = set.dt_s / 60.0;
    let cal_twin = run_twin(&fitted, &calibration)?.alarms.len();
    let cal_err = err_mon.run(&calibration)?.len();
    let cal_sa = sa_mon.run(&calibration)?.len();

    // per fault and detector (twin, error CUSUM, S+A CUSUM): the score without a deadline
    // and within 8 h; a fault file that cannot be read or run is listed and left out
    let outcomes = fault_runs(TEP_FAULTS.len(), |nn| {
        let labels = Labels {
            scenario: format!("fault {nn}"),
            severity: 1.0,
            fault_onset_s: Some(TEP_ONSET as f64 * set.dt_s),
            ..Labels::default()
        };
        let run = tep_file(dir, &format!("d{nn:02}_te.csv"), labels)?;
        let alarms = [
            run_twin(&fitted, &run)?.alarms,
            err_mon.run(&run)?,
            sa_mon.run(&run)?,
        ];
        let mut out: [[RunScore; 2]; 3] = Default::default();
        for (o, a) in out.iter_mut().zip(&alarms) {
            *o = [
                score_recording(a, &run.rec, f64::INFINITY)?,
                score_recording(a, &run.rec, TEP_DEADLINE_S)?,
            ];
        }
        Ok(out)
    });
    outcomes.check(&FailurePolicy::default())?;
    let n_ok = outcomes.succeeded();
    let samples = |f: &FaultScore| f.delay_s.map(|d| (d / set.dt_s).round() as usize);
    // (false alarms, detected, detected within 8 h) per detector
    let tot: [[usize; 3]; 3] = std::array::from_fn(|k| {
        let all = detection_summary(outcomes.successes().map(|s| &s[k][0]));
        let in8 = detection_summary(outcomes.successes().map(|s| &s[k][1]));
        [all.false_alarms_before_onset, all.detected, in8.detected]
    });
    let mut runs = Vec::new();
    let mut rows = String::new();
    let mut twin_vs = [[0usize; 3]; 2]; // vs error, vs S+A: twin earlier, same, later
    let mut delays: Vec<Option<[Option<usize>; 3]>> = Vec::new(); // twin, error, S+A; None: failed
    for (f, what) in TEP_FAULTS.iter().enumerate() {
        let nn = f + 1;
        let Some(scored) = outcomes.get(f) else {
            delays.push(None);
            continue;
        };
        let sc: [&FaultScore; 3] =
            std::array::from_fn(|k| scored[k][0].fault.as_ref().expect("fault run"));
        let d: [Option<usize>; 3] = sc.map(samples);
        for (k, other) in [d[1], d[2]].iter().enumerate() {
            let slot = match (d[0], other) {
                (Some(a), Some(b)) if a < *b => 0,
                (Some(_), None) => 0,
                (Some(a), Some(b)) if a == *b => 1,
                (None, None) => 1,
                _ => 2,
            };
            twin_vs[k][slot] += 1;
        }
        let cell = |d: Option<usize>| match d {
            Some(i) => format!("{i} ({:.0} min)", i as f64 * minutes),
            None => "none".to_string(),
        };
        let _ = writeln!(
            rows,
            "| {nn} | {what} | {} | {} | {} | {} | {} | {} |",
            cell(d[0]),
            sc[0].false_alarms,
            cell(d[1]),
            sc[1].false_alarms,
            cell(d[2]),
            sc[2].false_alarms
        );
        delays.push(Some(d));
        let mut run = json!({
            "run": format!("d{nn:02}_te"),
            "fault": nn,
            "fault_description": what,
            "onset_sample": TEP_ONSET,
            "onset_s": sc[0].onset_s,
        });
        for (k, p) in DETECTOR_KEYS.iter().enumerate() {
            run[format!("{p}_first_alarm_s")] = json!(sc[k].alarm_time_s);
            run[format!("{p}_delay_samples")] = json!(d[k]);
            run[format!("{p}_false_alarms")] = json!(sc[k].false_alarms);
        }
        runs.push(run);
    }
    let pre_hours = (n_ok * TEP_ONSET) as f64 * set.dt_s / 3600.0;

    let mut md = String::new();
    let _ = writeln!(
        md,
        "### TEP: Tennessee Eastman benchmark (Braatz), simulated closed loop\n"
    );
    let head = format!(
        "**Channels** (`S′ = S(t + {} sample)`, 3-minute samples):",
        set.lag
    );
    source_and_channels(&mut md, dir, "tep_braatz", &head, defs);
    let Settings {
        bins,
        window,
        lag,
        smoothing,
        cusum_k,
        far_per_hour: far,
        ..
    } = set;
    let (n_learn, n_cal, blocks) = (
        learn.rec.len(),
        calibration.rec.len(),
        fitted.calibration.blocks,
    );
    let (per_h, win_h) = (1.0 / far, window as f64 * set.dt_s / 3600.0);
    let (err_h, allowed, sa_h) = (err_mon.h, err_mon.allowed, sa_mon.h);
    let note = verification_note(
        &fitted,
        &set,
        "the benchmark's nominal runs are `d00_train` and `d00_te`, both used (the 8 h before \
         each fault's onset are the false-alarm test below).",
    );
    let _ = writeln!(
        md,
        "**Setup.** {bins} quantile bins per variable and the baseline from `d00_train.csv` \
         ({n_learn} samples); thresholds for {far} false alarms per hour (about one per \
         {per_h:.0} h) calibrated on `d00_te.csv` ({n_cal} samples, {blocks} one-window \
         blocks). Window {window} samples ({win_h:.0} h), lag {lag}, Miller–Madow, smoothing \
         {smoothing}; fitted by `infotwin::fit::fit`. {note} Each `dNN_te.csv` is run from \
         sample 0 by a fresh twin with that baseline; the fault is on from sample {TEP_ONSET}. \
         Error monitor: two-sided CUSUM (k = {cusum_k} σ) on each loop's standardised error, \
         mean/σ from `d00_train`, h = {err_h:.3} (at most {allowed} alarm(s) on `d00_te`); S+A \
         monitor: the same on the four errors and the four manipulated variables, h = \
         {sa_h:.3}. Alarms of one sample (several tests or signals at once) count as one. In \
         sample, on `d00_te` itself: twin {cal_twin} alarm(s), error CUSUM {cal_err}, S+A CUSUM \
         {cal_sa}.\n"
    );
    let _ = writeln!(
        md,
        "Per fault: delay of the first alarm at or after sample {TEP_ONSET}, in samples \
         (minutes), and the number of alarms before it (false):\n"
    );
    let _ = writeln!(
        md,
        "| fault | what | twin delay | twin false | error CUSUM delay | error false | S+A CUSUM delay | S+A false |\n|---|---|---|---|---|---|---|---|"
    );
    md.push_str(&rows);
    let _ = writeln!(
        md,
        "\n| detector | faults with an alarm after onset | of them within 8 h (160 samples) | false alarms before onset ({pre_hours:.0} h nominal) | rate per hour |\n|---|---|---|---|---|"
    );
    let mut summary = Vec::new();
    for (k, name) in ["twin", "error CUSUM", "S+A CUSUM"].iter().enumerate() {
        let rate = tot[k][0] as f64 / pre_hours;
        let _ = writeln!(
            md,
            "| {name} | {} / {} | {} | {} | {:.3} |",
            tot[k][1], n_ok, tot[k][2], tot[k][0], rate
        );
        summary.push(json!({"detector": name, "detected": tot[k][1],
            "detected_within_160_samples": tot[k][2], "false_alarms_before_onset": tot[k][0],
            "false_alarms_per_hour": rate}));
    }
    let twin_rate = tot[0][0] as f64 / pre_hours;
    let _ = writeln!(
        md,
        "\nFirst alarm, twin against the error CUSUM: twin earlier on {} faults, tied on {}, \
         later (or missed) on {}; against the S+A CUSUM: earlier on {}, tied on {}, later on \
         {}. After 40 h of post-fault data a first alarm far from the onset can be chance: at \
         the twin's observed pre-onset rate of {:.3} per hour, P(alarm within 40 h by chance) \
         ≈ {:.2}.\n",
        twin_vs[0][0],
        twin_vs[0][1],
        twin_vs[0][2],
        twin_vs[1][0],
        twin_vs[1][1],
        twin_vs[1][2],
        twin_rate,
        1.0 - (-twin_rate * 40.0).exp()
    );
    let json = json!({
        "dataset": "tep_braatz",
        "files": {"learn": "tep_braatz/d00_train.csv", "calibration": "tep_braatz/d00_te.csv",
                  "runs": "tep_braatz/dNN_te.csv, NN = 01..21"},
        "settings": set.json(),
        "calibration_blocks": fitted.calibration.blocks,
        "fit": fit_json(&fitted)?,
        "monitor_h": err_mon.h,
        "monitor_sa_h": sa_mon.h,
        "monitor_allowed_calibration_alarms": err_mon.allowed,
        "calibration_in_sample_alarms": {"twin": cal_twin, "monitor": cal_err, "monitor_sa": cal_sa},
        "channels": defs.iter().map(ChannelDef::json).collect::<Vec<_>>(),
        "summary": summary,
        "runs": runs,
        "failed_runs": serde_json::to_value(outcomes.summary(&FailurePolicy::default()))?,
    });
    // the verdict: where the twin leads or trails the S+A CUSUM (the same variables), and how
    // likely a lead that long is by chance at the twin's own pre-onset false-alarm rate
    let hours = |d: usize| d as f64 * set.dt_s / 3600.0;
    let (mut leads, mut trails, mut credible) = (Vec::new(), Vec::new(), Vec::new());
    let show = |d: Option<usize>| d.map_or_else(|| "none".to_string(), |d| d.to_string());
    for (f, d) in delays.iter().enumerate() {
        let Some(d) = d else { continue };
        match (d[0], d[2]) {
            (Some(a), b) if b.is_none_or(|b| a < b) => {
                let chance = 1.0 - (-twin_rate * hours(a)).exp();
                leads.push(format!(
                    "{} ({a} vs {}, chance {chance:.2})",
                    f + 1,
                    show(b)
                ));
                if chance < 0.05 {
                    credible.push(format!(
                        "{} ({}: {a} vs {} samples)",
                        f + 1,
                        TEP_FAULTS[f],
                        show(b)
                    ));
                }
            }
            (a, Some(b)) if a.is_none_or(|a| a > b) => {
                trails.push(format!("{} ({} vs {b})", f + 1, show(a)));
            }
            _ => {}
        }
    }
    let fault4 = |k: usize| match delays.get(3) {
        Some(Some(d)) => show(d[k]),
        _ => "— (its run failed)".to_string(),
    };
    let failed_note = if outcomes.failed().is_empty() {
        String::new()
    } else {
        let list: Vec<String> = outcomes.failed().iter().map(ToString::to_string).collect();
        format!(
            "; {} of {} fault runs failed and are left out: {}",
            outcomes.failed().len(),
            outcomes.len(),
            list.join("; ")
        )
    };
    let (n_trail, trail, n_lead, lead) =
        (trails.len(), or_none(&trails), leads.len(), or_none(&leads));
    let (credible, ratio, sa_rate) = (
        or_none(&credible),
        twin_rate / far,
        tot[2][0] as f64 / pre_hours,
    );
    let ([tw_fa, tw_det, tw_8h], [sa_fa, sa_det, sa_8h]) = (tot[0], tot[2]);
    let (f4_err, f4_twin) = (fault4(1), fault4(0));
    let verdict = format!(
        "* **TEP ({n_ok} simulated faults, 48 h each{failed_note}).** Against the S+A CUSUM, \
         which watches the same eight variables, the twin is later on {n_trail} faults — \
         {trail} (delays in samples, twin vs CUSUM) — and earlier on {n_lead}: {lead} (chance: \
         the probability that the twin raises a false alarm within that delay anyway, at its \
         pre-onset rate of {twin_rate:.3} per hour). A lead whose chance is not small carries \
         little weight; the leads with chance below 0.05: {credible}. The twin raised {tw_fa} \
         false alarms in the {pre_hours:.0} h before onset ({twin_rate:.3} per hour, \
         {ratio:.1}× its {far} per hour target), the S+A CUSUM {sa_fa} ({sa_rate:.3} per \
         hour). The twin has an alarm after onset on {tw_det} of {n_ok} faults ({tw_8h} within \
         8 h), the S+A CUSUM on {sa_det} ({sa_8h} within 8 h), but those counts reward a \
         higher false-alarm rate. **The S+A CUSUM alarms first on {n_trail} of {n_ok} faults, \
         with {sa_fa} false alarms against the twin's {tw_fa}.** SOURCE.md points to fault 4 \
         (XMV_10 moves while XMEAS_9 stays at its setpoint) as the case for the twin: here the \
         error CUSUM caught it in {f4_err} sample(s), the twin in {f4_twin}.\n"
    );
    Ok(Report { json, md, verdict })
}

// ------------------------------------------------------------------------------------------
// main
// ------------------------------------------------------------------------------------------

fn run(args: &Args) -> Res<()> {
    let uav = uav(&args.data.join("uav_dronekit_log171"))?;
    let tep = tep(&args.data.join("tep_braatz"))?;
    let command = format!(
        "cargo run --release --example real_data -- --data {} --out {}",
        args.data.display(),
        args.out.display()
    );
    let mut md = String::new();
    let _ = writeln!(md, "## Real data\n");
    let _ = writeln!(
        md,
        "Produced by `{command}` (deterministic: the same data give the same file). The data \
         are not part of this repository: each folder's `SOURCE.md` gives the origin, license \
         and conversion. Channel choices, segments and settings were fixed from SOURCE.md \
         before any fault or event data was run; nothing was tuned on the test parts.\n"
    );
    md.push_str(&uav.md);
    md.push_str(&tep.md);
    let _ = writeln!(md, "### Verdict\n");
    md.push_str(&uav.verdict);
    md.push_str(&tep.verdict);
    let _ = writeln!(
        md,
        "* **Caveats.** Settings (bins, windows, lags, segments, false-alarm targets) were \
         fixed from SOURCE.md and the nominal data, not searched on the events or faults. One \
         change was made after a first run: the UAV runs were started at takeoff instead of \
         the log's first row, because the ground phase left the twin in alarm for the whole \
         flight (that run is still reported). Thresholds of twin and monitors are calibrated on one nominal segment each (UAV: \
         about a minute of LOITER; TEP: one 48-h run) and not verified on held-out nominal data \
         (the library's fit would need {:.0} h for the UAV's rate and {:.0} h for TEP's, which \
         the datasets do not hold), so all false-alarm rates are rough. TEP is a simulation, and the UAV \
         result is one flight.\n",
        nominal_hours_needed(UAV_SETTINGS.far_per_hour),
        nominal_hours_needed(TEP_SETTINGS.far_per_hour),
    );
    let json = json!({
        "command": command,
        "datasets": [uav.json, tep.json],
    });
    std::fs::create_dir_all(&args.out)?;
    let json_path = args.out.join("real_data.json");
    let md_path = args.out.join("real_data.md");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)? + "\n")?;
    std::fs::write(&md_path, &md)?;
    println!("{md}");
    println!("wrote {} and {}", json_path.display(), md_path.display());
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    let needed = [
        args.data
            .join("uav_dronekit_log171")
            .join("log171_10hz.csv"),
        args.data.join("tep_braatz").join("d00_train.csv"),
    ];
    if let Some(missing) = needed.iter().find(|p| !p.is_file()) {
        eprintln!(
            "real_data: data not found ({} is missing). Pass --data DIR with the folder that \
             holds uav_dronekit_log171/ and tep_braatz/ (default ../shared/data, relative to the \
             working directory). The data are not part of the repository.",
            missing.display()
        );
        return ExitCode::from(2);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("real_data: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_numbers_empty_cells_and_text() {
        let csv =
            "t_s,mode,event,x,y\n0.0,LOITER,MODE=LOITER,,2\n0.1,ACRO,EV=28 ERR=1.2,1.5,-3e2\n";
        let c = parse_csv(csv.as_bytes(), &["t_s", "x", "y"], &["mode", "event"]).unwrap();
        assert_eq!(c.rows, 2);
        assert!(c.num("x").unwrap()[0].is_nan());
        assert_eq!(c.num("x").unwrap()[1], 1.5);
        assert_eq!(c.num("y").unwrap(), &[2.0, -300.0]);
        assert_eq!(c.text("mode").unwrap(), &["LOITER", "ACRO"]);
        assert_eq!(c.text("event").unwrap()[1], "EV=28 ERR=1.2");
    }

    #[test]
    fn parse_errors_name_the_column_and_row() {
        let e = parse_csv("a,b\n1,2\n".as_bytes(), &["c"], &[]).unwrap_err();
        assert!(e.to_string().contains("'c'"), "{e}");
        let e = parse_csv("a,b\n1,2\n3,x\n".as_bytes(), &["a", "b"], &[]).unwrap_err();
        assert!(e.to_string().contains("row 3 column 'b'"), "{e}");
        assert!(parse_csv("a,b\n1,2\n3\n".as_bytes(), &["a"], &[]).is_err());
    }

    #[test]
    fn segments_form_setpoint_minus_measured() {
        let csv = "sp,y,u\n1,0.25,7\n2,1,8\n3,2,9\n";
        let cols = parse_csv(csv.as_bytes(), &["sp", "y", "u"], &[]).unwrap();
        let def = |name, setpoint, action| ChannelDef {
            name,
            setpoint,
            measured: "y",
            action,
            why: "",
        };
        let defs = [
            def("a", Setpoint::Column("sp"), "u"),
            def("b", Setpoint::Constant(10.0), "sp"),
        ];
        let clock = [5.0, 5.1, 5.25];
        let run = segment(
            &cols,
            &defs,
            &UAV_SETTINGS,
            &clock,
            1..3,
            Labels::nominal(None),
        )
        .unwrap();
        assert_eq!(
            (run.rec.len(), run.rec.n_inputs, run.rec.n_actions),
            (2, 2, 2)
        );
        assert_eq!(run.rec.inputs_at(0), Some(&[1.0, 9.0][..]));
        assert_eq!(run.rec.actions_at(1), Some(&[9.0, 3.0][..]));
        assert_eq!(run.clock, [5.1, 5.25]);
        assert_eq!(run.rec.dt_s, UAV_SETTINGS.dt_s);
        // a channel naming a column that was not read is an error
        let bad = [def("c", Setpoint::Column("nope"), "u")];
        assert!(segment(&cols, &bad, &UAV_SETTINGS, &clock, 0..3, Labels::default()).is_err());
    }

    fn unit(drift: f64) -> CusumSettings {
        CusumSettings {
            mean: 0.0,
            std: 1.0,
            drift,
            threshold: f64::INFINITY,
        }
    }

    #[test]
    fn cusum_bank_detects_a_step_with_the_textbook_delay() {
        let mut x = vec![0.0; 50];
        x.extend(vec![2.0; 20]); // +2σ from sample 50
        let neg: Vec<f64> = x.iter().map(|v| -v).collect();
        let alarms = cusum_alarms(&[x, neg], &[unit(0.5), unit(0.5)], 5.0);
        // S⁺ grows by 2 − 0.5 = 1.5 per sample: 1.5, 3, 4.5, 6 > 5 at the 4th sample; the
        // negative step fires the other signal's S⁻ in the same sample
        assert_eq!(alarms[..2], [(53, 0), (53, 1)]);
        // restarted, each fires again every 4 samples: 5 times in 20 samples
        assert_eq!(alarms.len(), 10);
        // as the monitor's events: the two signals' crossings of one sample count once
        let mut rec = Recording::new(1.0, 1, 1, 0, Labels::default()).unwrap();
        for k in 0..70 {
            let v = if k < 50 { 0.0 } else { 2.0 };
            rec.push(&[v], &[-v], 0.0, &[]).unwrap();
        }
        let clock: Vec<f64> = (0..70).map(|k| 100.0 + k as f64).collect();
        let mon = Monitor {
            vars: vec![(0, true), (0, false)],
            configs: vec![unit(0.5), unit(0.5)],
            h: 5.0,
            allowed: 0,
        };
        let events = mon.run(&Run { rec, clock }).unwrap();
        assert_eq!(events.times(), [153.0, 157.0, 161.0, 165.0, 169.0]);
    }

    #[test]
    fn threshold_calibration_allows_at_most_the_given_alarms() {
        // deterministic pseudo-noise (a Weyl sequence), mean 0
        let sig: Vec<f64> = (0..2000)
            .map(|i| ((i as f64 * 0.618_033_988_75).fract() - 0.5) * 3.0)
            .collect();
        let signals = vec![sig];
        let configs = vec![CusumSettings::fit(&signals[0], 0.5).unwrap()];
        for allowed in [0, 3] {
            let h = calibrate_threshold(&signals, &configs, allowed);
            assert!(cusum_alarms(&signals, &configs, h).len() <= allowed);
            assert!(cusum_alarms(&signals, &configs, h * 0.99).len() > allowed);
        }
    }

    /// `e' = 0.6 e + 0.5 u + noise`, `u = −0.8 e`; from cycle 2400 the action stops acting.
    fn broken_loop() -> Run {
        let mut state = 12345u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut rec = Recording::new(0.1, 1, 1, 0, Labels::default()).unwrap();
        let mut e = 0.0;
        for k in 0..3000 {
            let u = -0.8 * e + 0.3 * noise();
            rec.push(&[e], &[u], e.abs(), &[]).unwrap();
            let gain = if k < 2400 { 0.5 } else { 0.0 };
            e = 0.6 * e + gain * u + noise();
        }
        // a log clock that starts late and jitters: alarms are reported on it
        let clock = (0..3000).map(|k| 7.0 + k as f64 * 0.1 + 0.003 * (k % 3) as f64);
        Run {
            rec,
            clock: clock.collect(),
        }
    }

    fn part(run: &Run, rows: Range<usize>) -> Recording {
        let mut r = Recording::new(run.rec.dt_s, 1, 1, 0, Labels::nominal(None)).unwrap();
        for k in rows {
            let (x, u) = (
                run.rec.inputs_at(k).unwrap(),
                run.rec.actions_at(k).unwrap(),
            );
            r.push(x, u, run.rec.error[k], &[]).unwrap();
        }
        r
    }

    #[test]
    fn twin_fits_and_flags_a_broken_loop_on_synthetic_data() {
        let data = broken_loop();
        let (learn, calibration) = (part(&data, 0..1000), part(&data, 1000..1800));
        let defs = [ChannelDef {
            name: "e",
            setpoint: Setpoint::Constant(0.0),
            measured: "y",
            action: "u",
            why: "",
        }];
        let set = Settings {
            lag: 1,
            ..UAV_SETTINGS
        };
        let fitted = fit_twin(&defs, &set, "synthetic", &learn, &calibration).unwrap();
        // calibration on one-window blocks: 800 cycles give 9 blocks of 80 (after the lag)
        assert_eq!(fitted.calibration.blocks, 9);
        assert!(fitted.verification.skipped);
        assert_eq!((fitted.block_windows, fitted.far_per_hour), (1, 1.0));
        let twin = run_twin(&fitted, &data).unwrap();
        assert_eq!(twin.active.len(), data.rec.len());
        let onset_s = data.clock[2400];
        let first = score_fault(&twin.alarms, onset_s, f64::INFINITY).unwrap();
        assert!(first.detected, "the twin should notice the loop break");
        // every event stands on the log clock at the cycle of a test that fired
        for e in twin.alarms.events() {
            assert!(
                twin.fired.iter().any(|f| data.clock[f.k] == e.time_s),
                "{e:?}"
            );
        }
        assert!(twin.alarms.len() <= twin.fired.len());
        let mon = Monitor::fit(vec![(0, true)], &set, &learn, &calibration).unwrap();
        let cal_run = Run {
            rec: calibration.clone(),
            clock: data.clock[1000..1800].to_vec(),
        };
        assert!(mon.run(&cal_run).unwrap().len() <= mon.allowed);
        // a variable constant on the learning data cannot be standardised: an error naming it
        let flat = Run {
            rec: part(&data, 0..1000),
            clock: vec![],
        };
        let mut flat_rec = flat.rec.clone();
        flat_rec.actions.iter_mut().for_each(|a| *a = 3.0);
        let e = Monitor::fit(vec![(0, false)], &set, &flat_rec, &calibration)
            .err()
            .unwrap();
        assert!(e.to_string().contains("(0, false)"), "{e}");
    }

    #[test]
    fn a_failed_fault_run_is_listed_and_the_others_kept() {
        let out = fault_runs(21, |nn| -> Res<usize> {
            match nn {
                4 => Err("row 17 column 'xmv_10': 'x' is not a number".into()),
                9 => panic!("index out of bounds (on purpose)"),
                _ => Ok(nn * 10),
            }
        });
        assert_eq!((out.len(), out.succeeded()), (21, 19));
        let failed: Vec<String> = out.failed().iter().map(ToString::to_string).collect();
        assert_eq!(
            failed,
            [
                "tep_braatz/d04_te.csv: row 17 column 'xmv_10': 'x' is not a number",
                "tep_braatz/d09_te.csv: panicked: index out of bounds (on purpose)"
            ]
        );
        assert_eq!(
            (out.get(0), out.get(3), out.get(20)),
            (Some(&10), None, Some(&210))
        );
        // 2 of 21 is more than the default 5 %: the batch as a whole fails, naming both
        let e = out
            .check(&FailurePolicy::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("d04_te.csv") && e.contains("d09_te.csv"), "{e}");
        // one of 21 (4.8 %) is within it
        let one = fault_runs(21, |nn| -> Res<usize> {
            if nn == 21 {
                Err("missing".into())
            } else {
                Ok(nn)
            }
        });
        assert!(one.check(&FailurePolicy::default()).is_ok());
    }
}

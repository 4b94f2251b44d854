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
//! Both are compared with the library's two-sided CUSUM ([`Cusum`]) on the standardised
//! tracking errors (the "error monitor") and on the errors and the actions together ("S+A
//! monitor"), whose threshold gives at most the twin's target false-alarm rate on the same
//! calibration data.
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
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use infotwin::batch::{run_item, FailurePolicy, Outcomes};
use infotwin::classical::{calibrate_threshold_to, Cusum, CusumConfig};
use infotwin::discretize::NonUniform;
use infotwin::metrics::Estimator;
use infotwin::twin::{Baseline, Calibrator, ChannelSpec, Twin, TwinChannel};
use serde_json::{json, Value};

type Res<T> = Result<T, Box<dyn Error>>;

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
// CSV parsing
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
    let mut num_cols: Vec<Vec<f64>> = vec![Vec::new(); numeric.len()];
    let mut text_cols: Vec<Vec<String>> = vec![Vec::new(); text.len()];
    let mut rows = 0;
    for (r, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| format!("row {}: {e}", r + 2))?;
        for ((name, &i), col) in numeric.iter().zip(&num_idx).zip(&mut num_cols) {
            let cell = rec.get(i).unwrap_or("").trim();
            let v = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse::<f64>().map_err(|e| {
                    format!(
                        "row {} column '{name}': '{cell}' is not a number ({e})",
                        r + 2
                    )
                })?
            };
            col.push(v);
        }
        for (&i, col) in text_idx.iter().zip(&mut text_cols) {
            col.push(rec.get(i).unwrap_or("").to_string());
        }
        rows += 1;
    }
    Ok(Columns {
        numeric: numeric
            .iter()
            .map(|n| n.to_string())
            .zip(num_cols)
            .collect(),
        text: text.iter().map(|n| n.to_string()).zip(text_cols).collect(),
        rows,
    })
}

fn read_csv(path: &Path, numeric: &[&str], text: &[&str]) -> Res<Columns> {
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_csv(std::io::BufReader::new(f), numeric, text)
        .map_err(|e| format!("{}: {e}", path.display()).into())
}

// ------------------------------------------------------------------------------------------
// Channels
// ------------------------------------------------------------------------------------------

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

/// One cycle: time, and per channel its `S` and its `A` (channel `i` reads `s[i]`, `a[i]`).
#[derive(Clone, Debug, PartialEq)]
struct Cycle {
    time_s: f64,
    s: Vec<f64>,
    a: Vec<f64>,
}

fn cycles(cols: &Columns, defs: &[ChannelDef], time_s: &[f64]) -> Res<Vec<Cycle>> {
    let mut out = Vec::with_capacity(cols.rows);
    let mut s_cols = Vec::new();
    let mut a_cols = Vec::new();
    for d in defs {
        let meas = cols.num(d.measured)?;
        let s: Vec<f64> = match d.setpoint {
            Setpoint::Column(c) => cols.num(c)?.iter().zip(meas).map(|(x, y)| x - y).collect(),
            Setpoint::Constant(v) => meas.iter().map(|y| v - y).collect(),
        };
        s_cols.push(s);
        a_cols.push(cols.num(d.action)?.to_vec());
    }
    for (k, &t) in time_s.iter().enumerate() {
        out.push(Cycle {
            time_s: t,
            s: s_cols.iter().map(|c| c[k]).collect(),
            a: a_cols.iter().map(|c| c[k]).collect(),
        });
    }
    Ok(out)
}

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
}

/// Per channel, quantile edges of `S` and of `A` over the learning cycles.
type Edges = Vec<(Vec<f64>, Vec<f64>)>;

fn fit_edges(learn: &[Cycle], channels: usize, bins: u32) -> Res<Edges> {
    let mut out = Vec::with_capacity(channels);
    for i in 0..channels {
        let s: Vec<f64> = learn.iter().map(|c| c.s[i]).collect();
        let a: Vec<f64> = learn.iter().map(|c| c.a[i]).collect();
        out.push((
            NonUniform::from_quantiles(&s, bins)?.edges().to_vec(),
            NonUniform::from_quantiles(&a, bins)?.edges().to_vec(),
        ));
    }
    Ok(out)
}

fn channels(defs: &[ChannelDef], edges: &Edges, set: &Settings) -> Res<Vec<TwinChannel>> {
    let mut out = Vec::with_capacity(defs.len());
    for (i, (d, (s, a))) in defs.iter().zip(edges).enumerate() {
        let spec = ChannelSpec {
            name: d.name.to_string(),
            s_features: vec![i],
            a_features: vec![i],
            lag: set.lag,
            window: set.window,
            estimator: Estimator::MillerMadow,
        };
        out.push(TwinChannel::from_edges(
            spec,
            vec![s.clone()],
            vec![a.clone()],
        )?);
    }
    Ok(out)
}

/// A learned and calibrated twin.
struct Fitted {
    edges: Edges,
    baseline: Baseline,
    calibration_blocks: usize,
}

/// Edges and baseline from `learn`, thresholds for `set.far_per_hour` from `calibration`.
///
/// `Twin::start_calibration` takes block maxima over three windows; the nominal segments here
/// hold only 6–9 windows, which would give fewer than the five blocks a threshold needs. The
/// thresholds are therefore calibrated with the library's public [`Calibrator`] on blocks of
/// one window, fed with the uncalibrated twin's detector statistics (nothing fires meanwhile).
fn fit_twin(
    defs: &[ChannelDef],
    set: &Settings,
    learn: &[Cycle],
    calibration: &[Cycle],
) -> Res<Fitted> {
    let edges = fit_edges(learn, defs.len(), set.bins)?;
    let mut twin = Twin::new(channels(defs, &edges, set)?, set.dt_s);
    twin.start_learning();
    for c in learn {
        twin.push(c.time_s, &c.s, &c.a)?;
    }
    twin.end_run();
    twin.finish_learning(set.smoothing)?;
    // the statistics are recorded by the public Calibrator, not the twin's own calibration
    twin.allow_uncalibrated(true);
    let mut cal = Calibrator::new(defs.len(), set.window);
    for c in calibration {
        twin.push(c.time_s, &c.s, &c.a)?;
        cal.record(twin.detectors());
    }
    cal.end_run();
    let mut baseline = twin.baseline().ok_or("no baseline after learning")?.clone();
    cal.apply(&mut baseline, set.far_per_hour, set.dt_s);
    Ok(Fitted {
        edges,
        baseline,
        calibration_blocks: cal.blocks(),
    })
}

/// An alarm the twin raised.
#[derive(Clone, Debug)]
struct Alarm {
    index: usize,
    time_s: f64,
    channel: usize,
    metric: &'static str,
    test: &'static str,
    direction: &'static str,
}

/// A fresh twin with the fitted baseline over `data`: its new alarms, and per cycle whether any
/// channel's alarm was raised.
fn run_twin(
    defs: &[ChannelDef],
    set: &Settings,
    fitted: &Fitted,
    data: &[Cycle],
) -> Res<(Vec<Alarm>, Vec<bool>)> {
    let mut twin = Twin::new(channels(defs, &fitted.edges, set)?, set.dt_s);
    twin.set_baseline(fitted.baseline.clone())?;
    let mut alarms = Vec::new();
    let mut active = Vec::with_capacity(data.len());
    for (index, c) in data.iter().enumerate() {
        let r = twin.push(c.time_s, &c.s, &c.a)?;
        for d in &r.detections {
            alarms.push(Alarm {
                index,
                time_s: c.time_s,
                channel: d.deviation.channel,
                metric: d.deviation.metric.name(),
                test: d.deviation.test.name(),
                direction: d.deviation.direction.name(),
            });
        }
        active.push(r.signals.iter().any(|s| s.alarm));
    }
    Ok((alarms, active))
}

// ------------------------------------------------------------------------------------------
// The simple monitor
// ------------------------------------------------------------------------------------------

/// The library's two-sided CUSUM ([`Cusum`]: Page's test, Montgomery's tabular form) on each
/// standardised signal, with reference `k = 0.5` (a drift of half a standard deviation: tuned
/// to a one-σ shift): an alarm when `max(S⁺, S⁻) > h`, and both sums then restart from zero;
/// a non-finite sample is skipped (the sums keep their values). `h` comes from
/// [`calibrate_threshold`].
///
/// Mean and σ of each signal from [`CusumConfig::fit`] on the nominal segment, σ floored at
/// `1e-12` (a signal constant on it still gets a monitor).
fn fit_config(x: &[f64], k: f64) -> CusumConfig {
    match CusumConfig::fit(x, k) {
        Ok(c) => CusumConfig {
            std: c.std.max(1e-12),
            ..c
        },
        // constant (σ = 0) or without finite samples: the mean as `fit` computes it
        Err(_) => {
            let (n, sum) = x
                .iter()
                .filter(|v| v.is_finite())
                .fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
            CusumConfig {
                mean: sum / n.max(1) as f64,
                std: 1e-12,
                drift: k,
                threshold: f64::INFINITY,
            }
        }
    }
}

/// Alarms `(sample index, signal)` of one CUSUM per signal with a common threshold `h`.
fn cusum_alarms(signals: &[Vec<f64>], configs: &[CusumConfig], h: f64) -> Vec<(usize, usize)> {
    let mut bank: Vec<Cusum> = configs
        .iter()
        .map(|c| Cusum::new(CusumConfig { threshold: h, ..*c }).expect("validated config"))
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

/// The smallest threshold for which the bank raises at most `allowed` alarms on the
/// calibration signals ([`calibrate_threshold_to`] run to adjacent floats).
fn calibrate_threshold(signals: &[Vec<f64>], configs: &[CusumConfig], allowed: usize) -> f64 {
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

/// A calibrated bank of CUSUMs over some of the twin's variables.
struct Monitor {
    /// Which variable of each cycle: `(channel, true for S / false for A)`.
    vars: Vec<(usize, bool)>,
    configs: Vec<CusumConfig>,
    h: f64,
    allowed: usize,
}

fn signals(data: &[Cycle], vars: &[(usize, bool)]) -> Vec<Vec<f64>> {
    vars.iter()
        .map(|&(i, is_s)| {
            data.iter()
                .map(|c| if is_s { c.s[i] } else { c.a[i] })
                .collect()
        })
        .collect()
}

impl Monitor {
    /// Mean/σ from `learn`; `h` for at most `far_per_hour` alarms per hour on `calibration`.
    fn fit(
        vars: Vec<(usize, bool)>,
        set: &Settings,
        learn: &[Cycle],
        calibration: &[Cycle],
    ) -> Self {
        let configs: Vec<CusumConfig> = signals(learn, &vars)
            .iter()
            .map(|s| fit_config(s, set.cusum_k))
            .collect();
        let hours = calibration.len() as f64 * set.dt_s / 3600.0;
        let allowed = (set.far_per_hour * hours + 1e-9).floor() as usize;
        let h = calibrate_threshold(&signals(calibration, &vars), &configs, allowed);
        Monitor {
            vars,
            configs,
            h,
            allowed,
        }
    }

    /// Alarm sample indices (one per signal crossing).
    fn run(&self, data: &[Cycle]) -> Vec<usize> {
        cusum_alarms(&signals(data, &self.vars), &self.configs, self.h)
            .into_iter()
            .map(|(t, _)| t)
            .collect()
    }
}

// ------------------------------------------------------------------------------------------
// Scoring and formatting helpers
// ------------------------------------------------------------------------------------------

/// Alarms in `from..onset` (false) and the first alarm at or after `onset`.
fn score(alarms: &[usize], from: usize, onset: usize) -> (usize, Option<usize>) {
    let false_alarms = alarms.iter().filter(|&&i| i >= from && i < onset).count();
    let first = alarms.iter().copied().filter(|&i| i >= onset).min();
    (false_alarms, first)
}

fn count_in(alarms: &[usize], from: usize, to: usize) -> usize {
    alarms.iter().filter(|&&i| i >= from && i < to).count()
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

struct Report {
    json: Value,
    md: String,
    /// The dataset's bullet of the verdict.
    verdict: String,
}

fn uav(dir: &Path) -> Res<Report> {
    let set = UAV_SETTINGS;
    let defs = &UAV_CHANNELS;
    let file = dir.join("log171_10hz.csv");
    let mut numeric = vec!["t_s"];
    for d in defs {
        numeric.extend(d.columns());
    }
    let cols = read_csv(&file, &numeric, &["mode", "event"])?;
    let t = cols.num("t_s")?.to_vec();
    let mode = cols.text("mode")?;
    let event = cols.text("event")?;
    let data = cycles(&cols, defs, &t)?;
    let idx_at = |time: f64| t.iter().position(|&x| x >= time).unwrap_or(t.len());
    let takeoff = event
        .iter()
        .position(|e| e.split_whitespace().any(|w| w == "EV=28"))
        .ok_or("no takeoff event (EV=28) in the log")?;
    let acro = mode
        .iter()
        .position(|m| m == "ACRO")
        .ok_or("no ACRO mode in the log")?;
    let (l0, l1) = (idx_at(UAV_LEARN_S.0), idx_at(UAV_LEARN_S.1));
    let flip = idx_at(UAV_FLIP_S);
    let learn = &data[l0..l1];
    let calibration = &data[l1..acro];
    let fitted = fit_twin(defs, &set, learn, calibration)?;
    // The scored runs start at takeoff: on the ground (disarmed, then idling) nothing is
    // nominal flight, and a CUSUM charged there takes most of the flight to drain. The
    // whole-log run (from the first row) is reported alongside.
    let air = &data[takeoff..];
    let (mut twin_alarms, air_active) = run_twin(defs, &set, &fitted, air)?;
    for a in &mut twin_alarms {
        a.index += takeoff;
    }
    let mut twin_active = vec![false; takeoff];
    twin_active.extend(air_active);
    let twin_idx: Vec<usize> = twin_alarms.iter().map(|a| a.index).collect();
    let (whole_alarms, whole_active) = run_twin(defs, &set, &fitted, &data)?;
    let err_vars: Vec<(usize, bool)> = (0..defs.len()).map(|i| (i, true)).collect();
    let sa_vars: Vec<(usize, bool)> = (0..defs.len())
        .flat_map(|i| [(i, true), (i, false)])
        .collect();
    let err_mon = Monitor::fit(err_vars, &set, learn, calibration);
    let sa_mon = Monitor::fit(sa_vars, &set, learn, calibration);
    let shift = |v: Vec<usize>| v.into_iter().map(|i| i + takeoff).collect::<Vec<_>>();
    let err_idx = shift(err_mon.run(air));
    let sa_idx = shift(sa_mon.run(air));

    let end = data.len();
    let segments: [(&str, usize, usize); 5] = [
        ("LOITER: takeoff to learning", takeoff, l0),
        ("LOITER: learning segment (in sample)", l0, l1),
        ("LOITER: calibration segment (in sample)", l1, acro),
        ("ACRO before the flip", acro, flip),
        ("flip and after", flip, end),
    ];
    let span = |a: usize, b: usize| {
        let hi = if b < end { t[b] } else { t[end - 1] };
        format!("{:.1}–{:.1}", t[a.min(end - 1)], hi)
    };
    let time_of = |i: Option<usize>| i.map(|i| t[i]);
    let mut runs = Vec::new();
    let mut event_rows = String::new();
    // per event: (onset, twin, error CUSUM, S+A CUSUM first alarm) and the LOITER false alarms
    let mut events = Vec::new();
    let mut loiter_false = (0, 0, 0);
    for (name, onset) in [("acro_switch", acro), ("flip", flip)] {
        // false alarms: airborne in LOITER; first alarm: the first new one at or after the event
        let (tf, ef, sf) = (
            score(&twin_idx, takeoff, acro).0,
            score(&err_idx, takeoff, acro).0,
            score(&sa_idx, takeoff, acro).0,
        );
        let (tw, ew, sw) = (
            score(&twin_idx, onset, onset).1,
            score(&err_idx, onset, onset).1,
            score(&sa_idx, onset, onset).1,
        );
        events.push((onset, tw, ew, sw));
        loiter_false = (tf, ef, sf);
        // rounded to the millisecond of the log's time stamps
        let delay = |i: Option<usize>| i.map(|i| ((t[i] - t[onset]) * 1000.0).round() / 1000.0);
        runs.push(json!({
            "run": format!("log171 {name}"),
            "event": name,
            "event_s": t[onset],
            "false_alarm_span_s": [t[takeoff], t[acro]],
            "twin_first_alarm_s": time_of(tw),
            "twin_delay_s": delay(tw),
            "twin_false_alarms": tf,
            "twin_alarm_raised_at_event": twin_active[onset],
            "monitor_first_alarm_s": time_of(ew),
            "monitor_delay_s": delay(ew),
            "monitor_false_alarms": ef,
            "monitor_sa_first_alarm_s": time_of(sw),
            "monitor_sa_delay_s": delay(sw),
            "monitor_sa_false_alarms": sf,
        }));
        let cell = |i: Option<usize>| match i {
            Some(i) => format!("{:.1} s (+{:.1} s)", t[i], t[i] - t[onset]),
            None => "none".to_string(),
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
            cell(tw),
            if twin_active[onset] { "yes" } else { "no" },
            cell(ew),
            cell(sw),
        );
    }

    let mut md = String::new();
    let _ = writeln!(
        md,
        "### UAV: ArduCopter flight log `log171` (real flight)\n"
    );
    let _ = writeln!(
        md,
        "File `uav_dronekit_log171/log171_10hz.csv`: {} rows, {:.1}–{:.1} s. Takeoff (EV=28) at \
         {:.1} s, ACRO from {:.1} s, flip at about {:.1} s (SOURCE.md).\n",
        cols.rows,
        t[0],
        t[end - 1],
        t[takeoff],
        t[acro],
        UAV_FLIP_S
    );
    let _ = writeln!(
        md,
        "**Source** (quoted from `uav_dronekit_log171/SOURCE.md`):\n"
    );
    if let Ok(src) = std::fs::read_to_string(dir.join("SOURCE.md")) {
        md.push_str(&quote_sections(&src, &["Where it came from", "License"]));
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "**Channels** (one per body axis, `S′ = S(t + {} cycles)` = {:.1} s):\n",
        set.lag,
        set.lag as f64 * set.dt_s
    );
    channel_table(&mut md, defs);
    let _ = writeln!(
        md,
        "The 10 Hz file is used because it is the one with the rate setpoint, the measured rate \
         and the controller output side by side; the 50 Hz file has motor PWM and IMU but no \
         setpoints, hence no tracking error.\n"
    );
    let _ = writeln!(
        md,
        "**Setup.** {} quantile bins per variable fitted on LOITER {:.0}–{:.0} s ({} cycles), \
         which is also where the baseline is learned; thresholds for {} false alarm(s) per hour \
         calibrated on LOITER {:.0} s – ACRO switch ({} cycles, {} one-window blocks). Window {} \
         cycles ({:.0} s), Miller–Madow, smoothing {}. The twin and the monitors then run from \
         takeoff to the end of the log (a run from the first row is reported below). Error \
         monitor: two-sided CUSUM (k = {} σ) on each axis' \
         standardised rate error, mean/σ from the learning segment, h = {:.3} (at most {} \
         alarm(s) on the calibration segment); S+A monitor: the same on the errors and the \
         controller outputs, h = {:.3}.\n",
        set.bins,
        t[l0],
        UAV_LEARN_S.1,
        learn.len(),
        set.far_per_hour,
        UAV_LEARN_S.1,
        calibration.len(),
        fitted.calibration_blocks,
        set.window,
        set.window as f64 * set.dt_s,
        set.smoothing,
        set.cusum_k,
        err_mon.h,
        err_mon.allowed,
        sa_mon.h
    );
    let _ = writeln!(md, "Alarms raised per segment:\n");
    let _ = writeln!(
        md,
        "| segment | span (s) | twin | error CUSUM | S+A CUSUM |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let mut seg_json = Vec::new();
    for (name, a, b) in segments {
        let (n_t, n_e, n_s) = (
            count_in(&twin_idx, a, b),
            count_in(&err_idx, a, b),
            count_in(&sa_idx, a, b),
        );
        let _ = writeln!(md, "| {name} | {} | {n_t} | {n_e} | {n_s} |", span(a, b));
        seg_json.push(json!({"segment": name, "from_s": t[a.min(end - 1)],
            "twin_alarms": n_t, "monitor_alarms": n_e, "monitor_sa_alarms": n_s}));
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
        "| event | at (s) | twin first alarm | twin alarm already raised | error CUSUM first alarm | S+A CUSUM first alarm |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    md.push_str(&event_rows);
    let whole_times: Vec<String> = whole_alarms
        .iter()
        .map(|a| {
            format!(
                "{:.1} s ({}, {} {})",
                a.time_s, defs[a.channel].name, a.metric, a.test
            )
        })
        .collect();
    let _ = writeln!(
        md,
        "\nRun instead from the log's first row (on the ground), the twin raises {} alarm(s): \
         {}. Its alarm is {} at the ACRO switch and {} at the flip.{}",
        whole_alarms.len(),
        if whole_times.is_empty() {
            "none".to_string()
        } else {
            whole_times.join(", ")
        },
        if whole_active[acro] {
            "still raised"
        } else {
            "not raised"
        },
        if whole_active[flip] {
            "still raised"
        } else {
            "not raised"
        },
        if whole_active[acro] {
            format!(
                " An alarm clears only after {} s in which no test fires, and a CUSUM charged \
                 on the ground drains by only about k = {} per cycle once z is back near 0: \
                 in this log the CUSUM tests charged on the ground keep firing through the \
                 LOITER flight, so that run says nothing about the events. That is why the \
                 scored runs above start at takeoff.",
                infotwin::twin::DetectorConfig::default().clear_after_s,
                set.cusum_k
            )
        } else {
            String::new()
        }
    );
    let after: Vec<&Alarm> = twin_alarms.iter().filter(|a| a.index >= acro).collect();
    if !after.is_empty() {
        let _ = writeln!(md, "\nThe twin's alarms from the ACRO switch on:\n");
        let _ = writeln!(md, "| t (s) | channel | metric | test | direction |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        for a in &after {
            let _ = writeln!(
                md,
                "| {:.1} | {} | {} | {} | {} |",
                a.time_s, defs[a.channel].name, a.metric, a.test, a.direction
            );
        }
    }
    md.push('\n');
    let json = json!({
        "dataset": "uav_dronekit_log171",
        "file": "uav_dronekit_log171/log171_10hz.csv",
        "settings": set.json(),
        "learn_s": [t[l0], t[l1]],
        "calibration_s": [t[l1], t[acro]],
        "calibration_blocks": fitted.calibration_blocks,
        "monitor_h": err_mon.h,
        "monitor_sa_h": sa_mon.h,
        "monitor_allowed_calibration_alarms": err_mon.allowed,
        "channels": defs.iter().map(ChannelDef::json).collect::<Vec<_>>(),
        "segments": seg_json,
        "scored_runs_start_s": t[takeoff],
        "whole_log_run": {
            "twin_alarms_s": whole_alarms.iter().map(|a| a.time_s).collect::<Vec<_>>(),
            "twin_alarm_raised_at_acro_switch": whole_active[acro],
            "twin_alarm_raised_at_flip": whole_active[flip],
        },
        "twin_alarms": twin_alarms.iter().map(|a| json!({"t_s": a.time_s,
            "channel": defs[a.channel].name, "metric": a.metric, "test": a.test,
            "direction": a.direction})).collect::<Vec<_>>(),
        "runs": runs,
    });
    let after_of = |onset: usize, i: Option<usize>| {
        i.map_or_else(
            || "no alarm".to_string(),
            |i| format!("{:.1} s after", t[i] - t[onset]),
        )
    };
    let (acro_ev, flip_ev) = (events[0], events[1]);
    let learn_false = count_in(&twin_idx, l0, l1);
    let verdict = format!(
        "* **UAV (one real flight, so one trial: an illustration, not a detection rate).** After \
         the switch to ACRO the twin's first alarm came {} (error CUSUM: {}, S+A CUSUM: {}). At the flip the \
         twin {}; its first new alarm came {}, while the error CUSUM fired {} and the S+A \
         CUSUM {}{}. Airborne in LOITER ({:.1}–{:.1} s, almost all of it the learning and \
         calibration data) the twin raised {} alarm(s) ({} inside its own learning segment), \
         the error CUSUM {} and the S+A CUSUM {}: with {} non-overlapping windows to learn the \
         baseline spreads from and {:.0} s to calibrate on, the twin's thresholds are \
         rough.\n",
        after_of(acro_ev.0, acro_ev.1),
        after_of(acro_ev.0, acro_ev.2),
        after_of(acro_ev.0, acro_ev.3),
        if twin_active[flip] {
            "was already in alarm (raised during ACRO)"
        } else {
            "was not in alarm"
        },
        after_of(flip_ev.0, flip_ev.1),
        after_of(flip_ev.0, flip_ev.2),
        after_of(flip_ev.0, flip_ev.3),
        match (flip_ev.1, flip_ev.2) {
            (Some(tw), Some(ew)) if ew < tw => {
                ": **for the loss of control the simple error monitor is the faster detector**"
            }
            (None, Some(_)) => ": **only the simple error monitor flags the loss of control**",
            _ => "",
        },
        t[takeoff],
        t[acro],
        loiter_false.0,
        learn_false,
        loiter_false.1,
        loiter_false.2,
        learn.len() / set.window,
        t[acro] - t[l1]
    );
    Ok(Report { json, md, verdict })
}

fn channel_table(md: &mut String, defs: &[ChannelDef]) {
    let _ = writeln!(md, "| channel | S | A | why |");
    let _ = writeln!(md, "|---|---|---|---|");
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

fn tep_file(dir: &Path, name: &str, defs: &[ChannelDef], set: &Settings) -> Res<Vec<Cycle>> {
    let mut numeric = vec!["sample"];
    for d in defs {
        numeric.extend(d.columns());
    }
    let cols = read_csv(&dir.join(name), &numeric, &[])?;
    let t: Vec<f64> = cols.num("sample")?.iter().map(|k| k * set.dt_s).collect();
    cycles(&cols, defs, &t)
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
    let learn = tep_file(dir, "d00_train.csv", defs, &set)?;
    let calibration = tep_file(dir, "d00_te.csv", defs, &set)?;
    let fitted = fit_twin(defs, &set, &learn, &calibration)?;
    let err_vars: Vec<(usize, bool)> = (0..defs.len()).map(|i| (i, true)).collect();
    let sa_vars: Vec<(usize, bool)> = (0..defs.len())
        .flat_map(|i| [(i, true), (i, false)])
        .collect();
    let err_mon = Monitor::fit(err_vars, &set, &learn, &calibration);
    let sa_mon = Monitor::fit(sa_vars, &set, &learn, &calibration);
    let minutes = set.dt_s / 60.0;

    let cal_twin = run_twin(defs, &set, &fitted, &calibration)?.0.len();
    let cal_err = err_mon.run(&calibration).len();
    let cal_sa = sa_mon.run(&calibration).len();

    let mut runs = Vec::new();
    let mut rows = String::new();
    // (false alarms, detected, detected within 8 h, earlier than the twin) per detector
    let mut tot = [[0usize; 3]; 3];
    let mut twin_vs = [[0usize; 3]; 2]; // vs error, vs S+A: twin earlier, same, later
    let mut delays: Vec<Option<[Option<usize>; 3]>> = Vec::new(); // twin, error, S+A; None: failed
                                                                  // one fault file that cannot be read or run is listed and left out; the batch goes on
    let outcomes = fault_runs(TEP_FAULTS.len(), |nn| {
        let data = tep_file(dir, &format!("d{nn:02}_te.csv"), defs, &set)?;
        let twin_idx: Vec<usize> = run_twin(defs, &set, &fitted, &data)?
            .0
            .iter()
            .map(|a| a.index)
            .collect();
        Ok([
            score(&twin_idx, 0, TEP_ONSET),
            score(&err_mon.run(&data), 0, TEP_ONSET),
            score(&sa_mon.run(&data), 0, TEP_ONSET),
        ])
    });
    outcomes.check(&FailurePolicy::default())?;
    let n_ok = outcomes.succeeded();
    for (f, what) in TEP_FAULTS.iter().enumerate() {
        let nn = f + 1;
        let Some(&scored) = outcomes.get(f) else {
            delays.push(None);
            continue;
        };
        for (k, &(fa, first)) in scored.iter().enumerate() {
            tot[k][0] += fa;
            if let Some(i) = first {
                tot[k][1] += 1;
                if i - TEP_ONSET < 160 {
                    tot[k][2] += 1;
                }
            }
        }
        for (k, other) in [scored[1].1, scored[2].1].iter().enumerate() {
            let slot = match (scored[0].1, other) {
                (Some(a), Some(b)) if a < *b => 0,
                (Some(_), None) => 0,
                (Some(a), Some(b)) if a == *b => 1,
                (None, None) => 1,
                _ => 2,
            };
            twin_vs[k][slot] += 1;
        }
        let cell = |first: Option<usize>| match first {
            Some(i) => format!(
                "{} ({:.0} min)",
                i - TEP_ONSET,
                (i - TEP_ONSET) as f64 * minutes
            ),
            None => "none".to_string(),
        };
        let _ = writeln!(
            rows,
            "| {nn} | {what} | {} | {} | {} | {} | {} | {} |",
            cell(scored[0].1),
            scored[0].0,
            cell(scored[1].1),
            scored[1].0,
            cell(scored[2].1),
            scored[2].0
        );
        delays.push(Some(
            [scored[0].1, scored[1].1, scored[2].1].map(|f| f.map(|i| i - TEP_ONSET)),
        ));
        let s_of = |i: Option<usize>| i.map(|i| i as f64 * set.dt_s);
        let d_of = |i: Option<usize>| i.map(|i| i - TEP_ONSET);
        runs.push(json!({
            "run": format!("d{nn:02}_te"),
            "fault": nn,
            "fault_description": what,
            "onset_sample": TEP_ONSET,
            "onset_s": TEP_ONSET as f64 * set.dt_s,
            "twin_first_alarm_s": s_of(scored[0].1),
            "twin_delay_samples": d_of(scored[0].1),
            "twin_false_alarms": scored[0].0,
            "monitor_first_alarm_s": s_of(scored[1].1),
            "monitor_delay_samples": d_of(scored[1].1),
            "monitor_false_alarms": scored[1].0,
            "monitor_sa_first_alarm_s": s_of(scored[2].1),
            "monitor_sa_delay_samples": d_of(scored[2].1),
            "monitor_sa_false_alarms": scored[2].0,
        }));
    }
    let pre_hours = (n_ok * TEP_ONSET) as f64 * set.dt_s / 3600.0;

    let mut md = String::new();
    let _ = writeln!(
        md,
        "### TEP: Tennessee Eastman benchmark (Braatz), simulated closed loop\n"
    );
    let _ = writeln!(md, "**Source** (quoted from `tep_braatz/SOURCE.md`):\n");
    if let Ok(src) = std::fs::read_to_string(dir.join("SOURCE.md")) {
        md.push_str(&quote_sections(&src, &["Where it came from", "License"]));
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "**Channels** (`S′ = S(t + {} sample)`, 3-minute samples):\n",
        set.lag
    );
    channel_table(&mut md, defs);
    let _ = writeln!(
        md,
        "**Setup.** {} quantile bins per variable and the baseline from `d00_train.csv` ({} \
         samples); thresholds for {} false alarms per hour (about one per {:.0} h) calibrated \
         on `d00_te.csv` ({} samples, {} one-window blocks). Window {} samples ({:.0} h), lag \
         {}, Miller–Madow, smoothing {}. Each `dNN_te.csv` is run from sample 0 by a fresh twin \
         with that baseline; the fault is on from sample {TEP_ONSET}. Error monitor: two-sided \
         CUSUM (k = {} σ) on each loop's standardised error, mean/σ from `d00_train`, h = {:.3} \
         (at most {} alarm(s) on `d00_te`); S+A monitor: the same on the four errors and the \
         four manipulated variables, h = {:.3}. In sample, on `d00_te` itself: twin {} \
         alarm(s), error CUSUM {}, S+A CUSUM {}.\n",
        set.bins,
        learn.len(),
        set.far_per_hour,
        1.0 / set.far_per_hour,
        calibration.len(),
        fitted.calibration_blocks,
        set.window,
        set.window as f64 * set.dt_s / 3600.0,
        set.lag,
        set.smoothing,
        set.cusum_k,
        err_mon.h,
        err_mon.allowed,
        sa_mon.h,
        cal_twin,
        cal_err,
        cal_sa
    );
    let _ = writeln!(
        md,
        "Per fault: delay of the first alarm at or after sample {TEP_ONSET}, in samples \
         (minutes), and the number of alarms before it (false):\n"
    );
    let _ = writeln!(
        md,
        "| fault | what | twin delay | twin false | error CUSUM delay | error false | S+A CUSUM delay | S+A false |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    md.push_str(&rows);
    let names = ["twin", "error CUSUM", "S+A CUSUM"];
    let _ = writeln!(
        md,
        "\n| detector | faults with an alarm after onset | of them within 8 h (160 samples) | false alarms before onset ({:.0} h nominal) | rate per hour |",
        pre_hours
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let mut summary = Vec::new();
    for (k, name) in names.iter().enumerate() {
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
        tot[0][0] as f64 / pre_hours,
        1.0 - (-(tot[0][0] as f64 / pre_hours) * 40.0).exp()
    );
    let json = json!({
        "dataset": "tep_braatz",
        "files": {"learn": "tep_braatz/d00_train.csv", "calibration": "tep_braatz/d00_te.csv",
                  "runs": "tep_braatz/dNN_te.csv, NN = 01..21"},
        "settings": set.json(),
        "calibration_blocks": fitted.calibration_blocks,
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
    let twin_rate = tot[0][0] as f64 / pre_hours;
    let hours = |d: usize| d as f64 * set.dt_s / 3600.0;
    let (mut leads, mut trails, mut credible) = (Vec::new(), Vec::new(), Vec::new());
    for (f, d) in delays.iter().enumerate() {
        let Some(d) = d else { continue };
        match (d[0], d[2]) {
            (Some(a), b) if b.is_none_or(|b| a < b) => {
                let chance = 1.0 - (-twin_rate * hours(a)).exp();
                let b = b.map_or_else(|| "none".to_string(), |b| b.to_string());
                leads.push(format!("{} ({a} vs {b}, chance {chance:.2})", f + 1));
                if chance < 0.05 {
                    credible.push(format!("{} ({}: {a} vs {b} samples)", f + 1, TEP_FAULTS[f]));
                }
            }
            (a, Some(b)) if a.is_none_or(|a| a > b) => trails.push(format!(
                "{} ({} vs {b})",
                f + 1,
                a.map_or_else(|| "none".to_string(), |a| a.to_string()),
            )),
            _ => {}
        }
    }
    let fault4 = |k: usize| match delays.get(3) {
        Some(Some(d)) => d[k].map_or_else(|| "none".to_string(), |d| d.to_string()),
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
    let verdict = format!(
        "* **TEP ({n_ok} simulated faults, 48 h each{failed_note}).** Against the S+A CUSUM, which watches the \
         same eight variables, the twin is later on {} faults — {} (delays in samples, twin \
         vs CUSUM) — and earlier on {}: {} (chance: the probability that the twin raises a \
         false alarm within that delay anyway, at its pre-onset rate of {:.3} per hour). A \
         lead whose chance is not small carries little weight; the leads with chance below \
         0.05: {}. The twin raised {} false alarms in the {:.0} h before onset ({:.3} per \
         hour, {:.1}× its {} per hour target), the S+A CUSUM {} ({:.3} per hour). The twin \
         has an alarm after onset on {} of {n_ok} faults ({} within 8 h), the S+A CUSUM on {} \
         ({} within 8 h), but those counts reward a higher false-alarm rate. **The S+A \
         CUSUM alarms first on {} of {n_ok} faults, with {} false alarms against the twin's \
         {}.** SOURCE.md points to \
         fault 4 (XMV_10 moves while XMEAS_9 stays at its setpoint) as the case for the \
         twin: here the error CUSUM caught it in {} sample(s), the twin in {}.\n",
        trails.len(),
        if trails.is_empty() {
            "none".to_string()
        } else {
            trails.join(", ")
        },
        leads.len(),
        if leads.is_empty() {
            "none".to_string()
        } else {
            leads.join(", ")
        },
        twin_rate,
        if credible.is_empty() {
            "none".to_string()
        } else {
            credible.join(", ")
        },
        tot[0][0],
        pre_hours,
        twin_rate,
        twin_rate / set.far_per_hour,
        set.far_per_hour,
        tot[2][0],
        tot[2][0] as f64 / pre_hours,
        tot[0][1],
        tot[0][2],
        tot[2][1],
        tot[2][2],
        trails.len(),
        tot[2][0],
        tot[0][0],
        fault4(1),
        fault4(0),
    );
    Ok(Report { json, md, verdict })
}

// ------------------------------------------------------------------------------------------
// main
// ------------------------------------------------------------------------------------------

fn run(args: &Args) -> Res<()> {
    let uav_dir = args.data.join("uav_dronekit_log171");
    let tep_dir = args.data.join("tep_braatz");
    let uav = uav(&uav_dir)?;
    let tep = tep(&tep_dir)?;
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
         about a minute of LOITER; TEP: one 48-h run), so all false-alarm rates are rough. TEP is a simulation, and the UAV \
         result is one flight.\n"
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
    fn cycles_form_setpoint_minus_measured() {
        let csv = "sp,y,u\n1,0.25,7\n2,1,8\n";
        let cols = parse_csv(csv.as_bytes(), &["sp", "y", "u"], &[]).unwrap();
        let defs = [
            ChannelDef {
                name: "a",
                setpoint: Setpoint::Column("sp"),
                measured: "y",
                action: "u",
                why: "",
            },
            ChannelDef {
                name: "b",
                setpoint: Setpoint::Constant(10.0),
                measured: "y",
                action: "sp",
                why: "",
            },
        ];
        let c = cycles(&cols, &defs, &[0.0, 1.0]).unwrap();
        assert_eq!(c[0].s, vec![0.75, 9.75]);
        assert_eq!(c[1].a, vec![8.0, 2.0]);
    }

    #[test]
    fn cusum_detects_a_step_with_the_textbook_delay() {
        let unit = [fit_config(&[-1.0, 1.0], 0.5)];
        assert_eq!((unit[0].mean, unit[0].std), (0.0, 2f64.sqrt()));
        let unit = [CusumConfig {
            mean: 0.0,
            std: 1.0,
            drift: 0.5,
            threshold: f64::INFINITY,
        }];
        let mut x = vec![0.0; 50];
        x.extend(vec![2.0; 20]); // +2σ from sample 50
        let alarms = cusum_alarms(&[x.clone()], &unit, 5.0);
        // S⁺ grows by 2 − 0.5 = 1.5 per sample: 1.5, 3, 4.5, 6 > 5 at the 4th sample
        assert_eq!(alarms.first(), Some(&(53, 0)));
        // restarted, it fires again every 4 samples
        assert_eq!(alarms.len(), 5);
        // two-sided: a negative step fires too
        let neg: Vec<f64> = x.iter().map(|v| -v).collect();
        assert_eq!(cusum_alarms(&[neg], &unit, 5.0)[0], (53, 0));
        // a constant nominal signal still gets a monitor
        let flat = fit_config(&[3.0; 10], 0.5);
        assert_eq!((flat.mean, flat.std), (3.0, 1e-12));
    }

    #[test]
    fn threshold_calibration_allows_at_most_the_given_alarms() {
        // deterministic pseudo-noise (a Weyl sequence), mean 0
        let sig: Vec<f64> = (0..2000)
            .map(|i| ((i as f64 * 0.618_033_988_75).fract() - 0.5) * 3.0)
            .collect();
        let signals = vec![sig];
        let configs = vec![fit_config(&signals[0], 0.5)];
        for allowed in [0, 3] {
            let h = calibrate_threshold(&signals, &configs, allowed);
            assert!(cusum_alarms(&signals, &configs, h).len() <= allowed);
            assert!(cusum_alarms(&signals, &configs, h * 0.99).len() > allowed);
        }
    }

    #[test]
    fn twin_fits_and_flags_a_broken_loop_on_synthetic_data() {
        // e' = 0.6 e + 0.5 u + noise, u = −0.8 e; after the break the action stops acting
        let mut state = 12345u64;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut data = Vec::new();
        let mut e = 0.0;
        for k in 0..3000 {
            let u = -0.8 * e + 0.3 * noise();
            data.push(Cycle {
                time_s: k as f64 * 0.1,
                s: vec![e],
                a: vec![u],
            });
            let gain = if k < 2400 { 0.5 } else { 0.0 };
            e = 0.6 * e + gain * u + noise();
        }
        let defs = [ChannelDef {
            name: "e",
            setpoint: Setpoint::Constant(0.0),
            measured: "y",
            action: "u",
            why: "",
        }];
        let set = Settings {
            bins: 4,
            window: 80,
            lag: 1,
            dt_s: 0.1,
            far_per_hour: 1.0,
            smoothing: 0.5,
            cusum_k: 0.5,
        };
        let fitted = fit_twin(&defs, &set, &data[..1000], &data[1000..1800]).unwrap();
        assert!(fitted.calibration_blocks >= 5);
        let (alarms, active) = run_twin(&defs, &set, &fitted, &data).unwrap();
        assert_eq!(active.len(), data.len());
        assert!(
            alarms.iter().any(|a| a.index >= 2400),
            "the twin should notice the loop break: {alarms:?}"
        );
        let mon = Monitor::fit(vec![(0, true)], &set, &data[..1000], &data[1000..1800]);
        assert!(mon.run(&data[1000..1800]).len() <= mon.allowed);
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

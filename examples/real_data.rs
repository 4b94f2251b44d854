//! The twin on real and benchmark logs, beside the classical error CUSUM, through
//! [`infotwin::logs`] — the library calls `infotwin fit` and `infotwin detect` make.
//!
//! This file holds the datasets only: which files, segments, channels (column expressions),
//! settings and labelled events; and it writes their results as markdown. Everything else is
//! the library: [`logs::fit_logs`] (the fit with its error CUSUM), [`logs::detect_log`] and
//! [`logs::write_outputs`] (the four outputs of `infotwin detect` per run).
//!
//! * **UAV** — the ArduCopter flight `log171` (dronekit-la test data), 10 Hz: one channel per
//!   body axis, `S` = rate setpoint − measured rate, `A` = rate-controller output; learning
//!   on LOITER 90–150 s, calibration on LOITER 150 s to the ACRO switch (217.3 s); monitored
//!   from takeoff (82.9 s) and from the log's first row; events: the ACRO switch and the flip
//!   (about 239.0 s).
//! * **TEP** — the Tennessee Eastman benchmark (Braatz): four loops, learning on
//!   `d00_train.csv`, calibration on `d00_te.csv`; each `dNN_te.csv` monitored, its fault on
//!   from 8 h (sample 160).
//!
//! ```sh
//! cargo run --release --features logs --example real_data -- [--data ../shared/data] [--out out/real_data] [--write-doc]
//! ```
//!
//! Writes `real_data.md` (the short section of docs/VALIDATION.md) and `REAL_DATA.md` to
//! `--out`, with the outputs of every run beside them; with `--write-doc`, also
//! docs/REAL_DATA.md and the "Real data" section of docs/VALIDATION.md. Deterministic.

use std::error::Error;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use infotwin::batch::{run_item, FailurePolicy, Outcomes};
use infotwin::logs::{
    self, LogChannel, LogDetection, LogEvent, LogFitSettings, LogLayout, LogTwin, NominalLogs,
    Segment, TimeSpec,
};
use infotwin::score::Alarms;

type Res<T> = Result<T, Box<dyn Error>>;

/// Command-line flags.
#[derive(Parser, Debug)]
#[command(
    about = "The twin on the dronekit flight log171 and the TEP benchmark, via infotwin::logs"
)]
struct Args {
    /// Folder holding `uav_dronekit_log171/` and `tep_braatz/`.
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/real_data")]
    out: PathBuf,
    /// Also write docs/REAL_DATA.md and the real-data section of docs/VALIDATION.md.
    #[arg(long)]
    write_doc: bool,
}

// ------------------------------------------------------------------------------ datasets

/// One dataset's fit: the `infotwin fit` arguments, as data.
struct FitDef {
    nominal: &'static [&'static str],
    calibration: &'static [&'static str],
    time: &'static str,
    time_unit: &'static str,
    dt_s: f64,
    /// Channel specs and why each was chosen.
    channels: &'static [(&'static str, &'static str)],
    lag: usize,
    bins: u32,
    window: usize,
    far_per_hour: f64,
    block_windows: usize,
    /// Why no nominal data is left to verify on.
    no_verify_because: &'static str,
}

const UAV_DIR: &str = "uav_dronekit_log171";
const UAV_LOG: &str = "log171_10hz.csv";
const UAV: FitDef = FitDef {
    nominal: &["log171_10hz.csv@90:150"],
    calibration: &["log171_10hz.csv@150:217.3"],
    time: "t_s",
    time_unit: "s",
    dt_s: 0.1,
    channels: &[
        ("roll_rate:s=RATE_RDes-RATE_R:a=RATE_ROut", "rate-loop tracking error and the rate controller's output (SOURCE.md: the suggested roll channel)"),
        ("pitch_rate:s=RATE_PDes-RATE_P:a=RATE_POut", "the same for pitch"),
        ("yaw_rate:s=RATE_YDes-RATE_Y:a=RATE_YOut", "the same for yaw (dronekit-la reports a yaw-axis motor imbalance)"),
    ],
    lag: 2,
    bins: 4,
    window: 80,
    far_per_hour: 1.0,
    block_windows: 1,
    no_verify_because: "the flight's LOITER segment is all used for learning and calibration",
};
/// Takeoff (EV=28 at 82.945 s): the scored run starts there; on the ground nothing is
/// nominal flight.
const UAV_FLIGHT: &str = "log171_10hz.csv@82.9:";
const UAV_EVENTS: [(&str, f64); 2] = [("acro_switch", 217.3), ("flip", 239.0)];
/// Segments of the flight for the alarm counts: name, from, to (s).
const UAV_SEGMENTS: [(&str, f64, f64); 5] = [
    ("LOITER: takeoff to learning", 82.9, 90.0),
    ("LOITER: learning segment (in sample)", 90.0, 150.0),
    ("LOITER: calibration segment (in sample)", 150.0, 217.3),
    ("ACRO before the flip", 217.3, 239.0),
    ("flip and after", 239.0, f64::INFINITY),
];

const TEP_DIR: &str = "tep_braatz";
const TEP: FitDef = FitDef {
    nominal: &["d00_train.csv"],
    calibration: &["d00_te.csv"],
    time: "t_h",
    time_unit: "h",
    dt_s: 180.0,
    channels: &[
        ("reactor_temperature:s=120.40-XMEAS_9:a=XMV_10", "reactor temperature loop via the cooling-water flow: the loop SOURCE.md ties to faults 4, 11, 13, 14"),
        ("reactor_level:s=75.0-XMEAS_8:a=XMV_4", "reactor level via the A+C feed (SOURCE.md level channel)"),
        ("separator_level:s=50.0-XMEAS_12:a=XMV_7", "separator level via the separator liquid flow (SOURCE.md level channel)"),
        ("stripper_level:s=50.0-XMEAS_15:a=XMV_8", "stripper level via the stripper liquid product flow (SOURCE.md level channel)"),
    ],
    lag: 1,
    bins: 4,
    window: 100,
    far_per_hour: 0.02,
    block_windows: 1,
    no_verify_because: "the benchmark's nominal runs, d00_train and d00_te, are both used",
};
/// Every `dNN_te.csv` switches its fault on at sample 160 (8 h).
const TEP_ONSET_S: f64 = 160.0 * 180.0;
/// "Within 8 h" of the onset.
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

// ------------------------------------------------------------------ the library's calls

impl FitDef {
    fn seg(dir: &Path, s: &str) -> Res<Segment> {
        Ok(Segment::parse(&dir.join(s).display().to_string())?)
    }

    fn time(&self) -> Res<TimeSpec> {
        Ok(TimeSpec {
            column: Some(self.time.into()),
            unit_s: TimeSpec::unit(self.time_unit)?,
        })
    }

    /// `logs::fit_logs` with these arguments, on the files in `dir` (`verify`: without
    /// `--no-verify`).
    fn fit(&self, dir: &Path, verify: bool) -> Res<LogTwin> {
        let channels = (self.channels.iter())
            .map(|(c, _)| LogChannel::parse(c, self.lag))
            .collect::<Result<Vec<_>, _>>()?;
        let segs = |l: &[&str]| l.iter().map(|s| Self::seg(dir, s)).collect::<Res<Vec<_>>>();
        let logs = NominalLogs {
            nominal: segs(self.nominal)?,
            calibration: segs(self.calibration)?,
            verification: Vec::new(),
        };
        let mut s = LogFitSettings::new(self.bins, self.window);
        s.far_per_hour = self.far_per_hour;
        s.block_windows = self.block_windows;
        s.verify = verify;
        s.dt_s = Some(self.dt_s);
        Ok(logs::fit_logs(
            &LogLayout::new(channels)?,
            &logs,
            &self.time()?,
            &s,
        )?)
    }

    /// The same fit as an `infotwin fit` command line (files under `$DATA/{dir}`).
    fn command(&self, dir: &str, out: &str) -> String {
        let mut c = String::from("infotwin fit");
        for n in self.nominal {
            let _ = write!(c, " --nominal $DATA/{dir}/{n}");
        }
        for n in self.calibration {
            let _ = write!(c, " \\\n  --calibration $DATA/{dir}/{n}");
        }
        let _ = write!(
            c,
            " \\\n  --time {} --time-unit {} --dt {}",
            self.time, self.time_unit, self.dt_s
        );
        for (ch, _) in self.channels {
            let _ = write!(c, " \\\n  --channel {ch}");
        }
        let _ = write!(
            c,
            " \\\n  --lag {} --bins {} --window {} --far-per-hour {} --block-windows {} --no-verify --out {out}",
            self.lag, self.bins, self.window, self.far_per_hour, self.block_windows
        );
        c
    }
}

/// `logs::detect_log` on `dir/seg` and its four outputs in `out`.
fn detect(
    twin: &LogTwin,
    dir: &Path,
    seg: &str,
    events: &[LogEvent],
    out: &Path,
) -> Res<LogDetection> {
    let det = logs::detect_log(twin, &FitDef::seg(dir, seg)?, None, events, &mut |_, _| {})?;
    logs::write_outputs(out, &det, twin, "twin.json")?;
    Ok(det)
}

fn events(list: &[(&str, f64)]) -> Vec<LogEvent> {
    list.iter()
        .map(|(n, t)| LogEvent {
            name: n.to_string(),
            time_s: *t,
        })
        .collect()
}

// ------------------------------------------------------------------------------ markdown

/// The sections of a SOURCE.md whose headings are `titles`, as a block quote (attribution).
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

fn source_and_channels(md: &mut String, data: &Path, dir: &str, def: &FitDef) {
    let _ = writeln!(md, "**Source** (quoted from `{dir}/SOURCE.md`):\n");
    if let Ok(src) = std::fs::read_to_string(data.join(dir).join("SOURCE.md")) {
        md.push_str(&quote_sections(&src, &["Where it came from", "License"]));
        md.push('\n');
    }
    let _ = writeln!(md, "| channel (`--channel`) | why |\n|---|---|");
    for (c, why) in def.channels {
        let _ = writeln!(md, "| `{c}` | {why} |");
    }
    md.push('\n');
}

/// The fit's setup, and what the same fit says when asked to verify.
fn setup(md: &mut String, t: &LogTwin, def: &FitDef, dir: &Path) {
    let refusal = match def.fit(dir, true) {
        Err(e) => format!("without `--no-verify` the same command refuses: \"{e}\""),
        Ok(_) => "without `--no-verify` the same command verifies".into(),
    };
    let f = &t.twin;
    let ec = f.error_cusum.as_ref();
    let _ = writeln!(
        md,
        "**Fit.** {} quantile bins per feature, window {} cycles, lag {}, Miller–Madow; \
         learning on {} cycles ({:.3} h), thresholds for {} false alarm(s) per hour calibrated \
         on {:.3} h ({} one-window blocks). Verification skipped (`--no-verify`, recorded in \
         the file as unverified): {}, and {refusal}. Error CUSUM (the yardstick, stored in the same file): \
         two-sided, k = 0.5 σ, one per `S` expression, mean/σ from the learning data, h = \
         {:.3} σ (at most {} alarm(s) on the calibration data, {} raised).\n",
        def.bins,
        def.window,
        def.lag,
        t.log
            .segments
            .iter()
            .filter(|s| s.role == "learning")
            .map(|s| s.cycles)
            .sum::<usize>(),
        f.learning.hours,
        f.far_per_hour,
        f.calibration.hours,
        f.calibration.blocks,
        def.no_verify_because,
        ec.map_or(f64::NAN, |e| e.threshold),
        ec.map_or(0, |e| e.calibration.allowed_alarms),
        ec.map_or(0, |e| e.calibration.alarms),
    );
}

fn first(a: &Alarms, t: f64) -> Option<f64> {
    a.first_at_or_after(t).map(|(_, e)| e.time_s)
}

fn cell(at: Option<f64>, from: f64) -> String {
    at.map_or("none".into(), |a| format!("{a:.1} s (+{:.1} s)", a - from))
}

struct Uav {
    md: String,
    summary: String,
}

fn uav(data: &Path, out: &Path) -> Res<Uav> {
    let dir = data.join(UAV_DIR);
    let twin = UAV.fit(&dir, false)?;
    twin.save(&out.join("uav/twin.json"))?;
    let ev = events(&UAV_EVENTS);
    let flight = detect(&twin, &dir, UAV_FLIGHT, &ev, &out.join("uav/flight"))?;
    let whole = detect(&twin, &dir, UAV_LOG, &ev, &out.join("uav/whole_log"))?;
    let mut md = String::from("## UAV: ArduCopter flight log `log171` (real flight)\n\n");
    source_and_channels(&mut md, data, UAV_DIR, &UAV);
    let _ = writeln!(
        md,
        "**Commands** (`DATA=../shared/data`; the data are not in this repository):\n\n```sh\n{}\n\
         infotwin detect log171_twin.json $DATA/{UAV_DIR}/{UAV_FLIGHT} \\\n  \
         --event acro_switch@217.3 --event flip@239.0 --out log171_flight\n\
         infotwin detect log171_twin.json $DATA/{UAV_DIR}/{UAV_LOG} \\\n  \
         --event acro_switch@217.3 --event flip@239.0 --out log171_whole_log\n```\n",
        UAV.command(UAV_DIR, "log171_twin.json")
    );
    setup(&mut md, &twin, &UAV, &dir);
    let _ = writeln!(
        md,
        "The scored run starts at takeoff (`{UAV_FLIGHT}`, {} cycles): on the ground nothing \
         is nominal flight. Alarms per segment (alarms of one cycle count once):\n\n\
         | segment | span (s) | twin | error CUSUM |\n|---|---|---|---|",
        flight.time_s.len()
    );
    let count = |a: &Alarms, f: f64, t: f64| a.count_before(t) - a.count_before(f);
    for (name, f, t) in UAV_SEGMENTS {
        let to = if t.is_finite() {
            format!("{t}")
        } else {
            "end".into()
        };
        let _ = writeln!(
            md,
            "| {name} | {f}–{to} | {} | {} |",
            count(&flight.twin_events, f, t),
            count(&flight.error_cusum_events, f, t)
        );
    }
    let _ = writeln!(
        md,
        "\nEvents (first new alarm at or after the event):\n\n| event | at (s) | twin first alarm | \
         twin alarm already raised | twin cause | error CUSUM first alarm |\n|---|---|---|---|---|---|"
    );
    let mut rows = String::new();
    for e in &flight.events {
        let _ = writeln!(
            rows,
            "| {} | {} | {} | {} | {} | {} |",
            e.event.name,
            e.event.time_s,
            cell(e.twin.time_s, e.event.time_s),
            if e.twin_alarm_active_at_event {
                "yes"
            } else {
                "no"
            },
            e.twin.cause.as_deref().unwrap_or("none"),
            cell(e.error_cusum.time_s, e.event.time_s)
        );
    }
    md.push_str(&rows);
    let _ = writeln!(md, "\nThe twin's alarms from the ACRO switch on:\n\n| t (s) | channel | measure | test | direction | cause |\n|---|---|---|---|---|---|");
    for a in flight
        .alarms
        .iter()
        .filter(|a| a.detector == "twin" && a.time_s >= UAV_EVENTS[0].1)
    {
        let _ = writeln!(
            md,
            "| {:.1} | {} | {} | {} | {} | {} |",
            a.time_s,
            a.channel,
            a.measure,
            a.test,
            a.direction,
            a.cause.as_deref().unwrap_or("")
        );
    }
    let active = |d: &LogDetection, t: f64| {
        let k = d.time_s.partition_point(|&x| x < t);
        k > 0 && d.twin_active[k - 1]
    };
    let raised = |on: bool| if on { "still raised" } else { "not raised" };
    let whole_times: Vec<String> = whole
        .twin_events
        .times()
        .iter()
        .map(|t| format!("{t:.1} s"))
        .collect();
    let _ = writeln!(
        md,
        "\nRun from the log's first row instead (on the ground; `infotwin detect` on the whole \
         file), the twin raises {} alarm(s), at {}; its alarm is {} at the ACRO switch and {} \
         at the flip, and the error CUSUM raises {} alarm(s). An alarm clears only after {} s \
         in which no test fires: the tests charged on the ground keep firing through the LOITER \
         flight, which is why the scored run starts at takeoff.\n",
        whole.twin_events.len(),
        whole_times.join(", "),
        raised(active(&whole, UAV_EVENTS[0].1)),
        raised(active(&whole, UAV_EVENTS[1].1)),
        whole.error_cusum_events.len(),
        twin.twin.detector.clear_after_s,
    );
    let summary = format!(
        "**UAV, dronekit flight `log171`** (fit on LOITER 90–217.3 s, monitored from takeoff; \
         one flight, an illustration, not a detection rate):\n\n| event | at (s) | twin first \
         alarm | twin alarm already raised | twin cause | error CUSUM first alarm |\n\
         |---|---|---|---|---|---|\n{rows}\nAirborne in LOITER (82.9–217.3 s, most of it the fit's \
         own data) the twin raised {} alarm(s), the error CUSUM {}.\n",
        count(&flight.twin_events, 82.9, 217.3),
        count(&flight.error_cusum_events, 82.9, 217.3),
    );
    Ok(Uav { md, summary })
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

/// Per TEP fault and detector (twin, error CUSUM): the delay in samples (`None`: no alarm
/// after the onset) and the alarms before the onset.
type TepRow = [(Option<usize>, usize); 2];

fn tep(data: &Path, out: &Path) -> Res<(String, String)> {
    let dir = data.join(TEP_DIR);
    let twin = TEP.fit(&dir, false)?;
    twin.save(&out.join("tep/twin.json"))?;
    let ev = events(&[("fault_on", TEP_ONSET_S)]);
    // a fault file that cannot be read or run is listed and the others go on
    let outcomes = fault_runs(TEP_FAULTS.len(), |nn| -> Res<TepRow> {
        let file = format!("d{nn:02}_te.csv");
        let det = detect(&twin, &dir, &file, &ev, &out.join(format!("tep/d{nn:02}")))?;
        let score = |a: &Alarms| {
            let delay =
                first(a, TEP_ONSET_S).map(|t| ((t - TEP_ONSET_S) / TEP.dt_s).round() as usize);
            (delay, a.count_before(TEP_ONSET_S))
        };
        Ok([score(&det.twin_events), score(&det.error_cusum_events)])
    });
    outcomes.check(&FailurePolicy::default())?;
    let done: Vec<(usize, TepRow)> = (0..TEP_FAULTS.len())
        .filter_map(|f| outcomes.get(f).map(|r| (f, *r)))
        .collect();
    let rows: Vec<TepRow> = done.iter().map(|(_, r)| *r).collect();
    let failed: Vec<String> = outcomes.failed().iter().map(ToString::to_string).collect();
    let mut md =
        String::from("## TEP: Tennessee Eastman benchmark (Braatz), simulated closed loop\n\n");
    source_and_channels(&mut md, data, TEP_DIR, &TEP);
    let _ = writeln!(
        md,
        "**Commands** (`DATA=../shared/data`):\n\n```sh\n{}\n\
         for NN in $(seq -w 1 21); do\n  infotwin detect tep_twin.json $DATA/{TEP_DIR}/d${{NN}}_te.csv \
         --event fault_on@{TEP_ONSET_S} --out tep_d$NN\ndone\n```\n",
        TEP.command(TEP_DIR, "tep_twin.json")
    );
    setup(&mut md, &twin, &TEP, &dir);
    let _ = writeln!(
        md,
        "Per fault (on from sample 160, {TEP_ONSET_S} s): delay of the first alarm at or after \
         the onset in samples (minutes), and the alarms before it (false):\n\n\
         | fault | what | twin delay | twin false | error CUSUM delay | error CUSUM false |\n|---|---|---|---|---|---|"
    );
    let show = |d: Option<usize>| d.map_or("none".into(), |d| format!("{d} ({} min)", d * 3));
    for (f, r) in &done {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} |",
            f + 1,
            TEP_FAULTS[*f],
            show(r[0].0),
            r[0].1,
            show(r[1].0),
            r[1].1
        );
    }
    let pre_h = rows.len() as f64 * TEP_ONSET_S / 3600.0;
    let within = (TEP_DEADLINE_S / TEP.dt_s) as usize;
    let mut table = format!(
        "| detector | faults with an alarm after onset | of them within 8 h | false alarms before \
         onset ({pre_h:.0} h nominal) | rate per hour |\n|---|---|---|---|---|\n"
    );
    for (k, name) in ["twin", "error CUSUM"].iter().enumerate() {
        let det = rows.iter().filter(|r| r[k].0.is_some()).count();
        let in8 = rows
            .iter()
            .filter(|r| r[k].0.is_some_and(|d| d <= within))
            .count();
        let fa: usize = rows.iter().map(|r| r[k].1).sum();
        let _ = writeln!(
            table,
            "| {name} | {det} / {} | {in8} | {fa} | {:.3} |",
            rows.len(),
            fa as f64 / pre_h
        );
    }
    let (mut earlier, mut tied, mut later) = (0, 0, 0);
    for r in &rows {
        match (r[0].0, r[1].0) {
            (Some(a), Some(b)) if a < b => earlier += 1,
            (Some(_), None) => earlier += 1,
            (a, b) if a == b => tied += 1,
            _ => later += 1,
        }
    }
    let failed_note = match failed.is_empty() {
        true => String::new(),
        false => format!(
            " {} of {} fault runs failed and are left out: {}.",
            failed.len(),
            outcomes.len(),
            failed.join("; ")
        ),
    };
    let cmp = format!(
        "First alarm, twin against the error CUSUM: twin earlier on {earlier} faults, tied on \
         {tied}, later (or missed) on {later}.{failed_note}"
    );
    let _ = writeln!(md, "\n{table}\n{cmp}\n");
    let summary = format!(
        "**TEP, {} simulated faults** (fit on `d00_train`, calibrated on `d00_te`, 48 h runs, \
         fault from 8 h):\n\n{table}\n{cmp}\n",
        rows.len()
    );
    Ok((md, summary))
}

// ---------------------------------------------------------------------------------- main

fn run(args: &Args) -> Res<()> {
    let uav = uav(&args.data, &args.out)?;
    let (tep_md, tep_summary) = tep(&args.data, &args.out)?;
    let command = "cargo run --release --features logs --example real_data -- --write-doc";
    let caveats = "Settings, segments and events were fixed from each folder's SOURCE.md and \
        the nominal data, not searched on the events or faults. Thresholds of the twin and the \
        error CUSUM are calibrated on one nominal segment each and not verified on held-out \
        data (neither dataset holds the hours that needs), so all false-alarm rates are rough. \
        TEP is a simulation; the UAV result is one flight.";
    let page = format!(
        "# Real data: the shared logs through `infotwin fit` and `infotwin detect`\n\n\
         Written by `{command}` (deterministic), which makes the library calls the commands \
         below make (`infotwin::logs::fit_logs`, `detect_log`, `write_outputs`) with the \
         arguments shown, and writes every run's `alarms.jsonl`, `summary.json`, `report.svg` \
         and `report.html` under `out/real_data/`. The data are not part of this repository: \
         each folder's `SOURCE.md` gives the origin, license and conversion. Every table \
         compares the twin with the classical error CUSUM on the same `S` expressions, \
         calibrated to the same false-alarm rate on the same nominal data (the yardstick \
         stored in the same fitted-twin file).\n\n{}\n{tep_md}## Caveats\n\n{caveats}\n",
        uav.md
    );
    let section = format!(
        "## Real data\n\nThe shared logs (the dronekit flight and the TEP benchmark) run \
         through `infotwin fit` and `infotwin detect`: the commands, the setups and every \
         table are in [REAL_DATA.md](REAL_DATA.md), written with this section by `{command}`. \
         The twin is shown beside the error CUSUM on the same `S` expressions, calibrated to \
         the same rate on the same data.\n\n{}\n{tep_summary}\n{caveats}\n",
        uav.summary
    );
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("REAL_DATA.md"), &page)?;
    std::fs::write(args.out.join("real_data.md"), &section)?;
    if args.write_doc {
        std::fs::write("docs/REAL_DATA.md", &page)?;
        infotwin::study::write_doc_section(
            Path::new("docs/VALIDATION.md"),
            "real-data",
            section.trim_end(),
        )?;
    }
    println!("{section}");
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    let needed = [
        args.data.join(UAV_DIR).join(UAV_LOG),
        args.data.join(TEP_DIR).join("d00_train.csv"),
    ];
    if let Some(missing) = needed.iter().find(|p| !p.is_file()) {
        eprintln!(
            "real_data: data not found ({} is missing). Pass --data DIR with the folder that \
             holds uav_dronekit_log171/ and tep_braatz/. The data are not part of the repository.",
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
    fn the_dataset_definitions_parse_and_render_as_commands() {
        for def in [&UAV, &TEP] {
            let ch: Vec<LogChannel> = def
                .channels
                .iter()
                .map(|(c, _)| LogChannel::parse(c, def.lag).unwrap())
                .collect();
            assert!(LogLayout::new(ch).is_ok());
            let cmd = def.command("d", "t.json");
            for (c, _) in def.channels {
                assert!(cmd.contains(&format!("--channel {c}")), "{cmd}");
            }
            assert!(cmd.contains("--no-verify") && cmd.ends_with("--out t.json"));
        }
        assert!(Segment::parse(UAV_FLIGHT).unwrap().contains(82.945));
        assert!(!Segment::parse(UAV.calibration[0])
            .unwrap()
            .contains(217.302));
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
        // 2 of 21 is more than the default 5 %: the batch fails, naming both
        let e = out
            .check(&FailurePolicy::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("d04_te.csv") && e.contains("d09_te.csv"), "{e}");
        // a policy allowing 10 % lets 2 of 21 (9.5 %) through
        assert!(out.check(&FailurePolicy::new(0.10).unwrap()).is_ok());
    }
}

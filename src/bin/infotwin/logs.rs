//! `infotwin fit` and `infotwin detect`: argument parsing over [`infotwin::logs`].

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use clap::Args;
use infotwin::fit::FitError;
use infotwin::logs::{
    detect_log, fit_logs, verification_text, write_outputs, LogChannel, LogError, LogEvent,
    LogFitSettings, LogLayout, LogTwin, NominalLogs, Segment, TimeSpec,
};
use infotwin::metrics::EntropyEstimator;

use super::{EstimatorArg, Failure};

/// The dronekit `fit` command of the help texts.
macro_rules! fit_command {
    () => {
        "  infotwin fit --nominal ../shared/data/uav_dronekit_log171/log171_10hz.csv@90:150 \\
    --calibration ../shared/data/uav_dronekit_log171/log171_10hz.csv@150:217.3 \\
    --time t_s --dt 0.1 \\
    --channel roll_rate:s=RATE_RDes-RATE_R:a=RATE_ROut \\
    --channel pitch_rate:s=RATE_PDes-RATE_P:a=RATE_POut \\
    --channel yaw_rate:s=RATE_YDes-RATE_Y:a=RATE_YOut \\
    --lag 2 --bins 4 --window 80 --block-windows 1 --no-verify --out log171_twin.json"
    };
}

/// The dronekit `detect` command of the help texts.
macro_rules! detect_command {
    () => {
        "  infotwin detect log171_twin.json ../shared/data/uav_dronekit_log171/log171_10hz.csv@82.9: \\
    --event acro_switch@217.3 --event flip@239.0 --out log171_report"
    };
}

/// The top-level help's worked example: both dronekit commands.
pub const WORKED_EXAMPLE: &str = concat!(
    "Worked example (the dronekit flight log171; `infotwin fit --help` and `infotwin detect \
--help` explain it):\n\n",
    fit_command!(),
    "\n",
    detect_command!()
);

/// `fit --help`'s example.
const FIT_EXAMPLE: &str = concat!(
    "Example (the dronekit flight log171: learn on LOITER 90-150 s, calibrate on LOITER 150 s to the
ACRO switch at 217.3 s; 127 s of flight cannot verify a rate of 1 false alarm per hour, which
needs 3 h of held-out nominal flight, so the thresholds are recorded as unverified):\n\n",
    fit_command!()
);

/// `detect --help`'s example.
const DETECT_EXAMPLE: &str = concat!(
    "Example (the dronekit flight log171 from takeoff at 82.9 s to its end, against the twin fitted
by `infotwin fit --help`'s example; ACRO from 217.3 s, the flip at about 239.0 s):\n\n",
    detect_command!(),
    "\n\nwrites log171_report/alarms.jsonl, summary.json, report.svg and report.html."
);

/// `infotwin fit`.
#[derive(Args)]
#[command(after_help = FIT_EXAMPLE)]
pub struct FitArgs {
    /// Nominal log, or a time segment of it (FILE@FROM:TO, seconds); repeat for several. Each
    /// is cut in time by --split into learning, calibration and verification parts, unless
    /// --calibration is given (then they are all for learning).
    #[arg(long, required = true, value_name = "FILE[@FROM:TO]")]
    nominal: Vec<String>,
    /// Nominal log (segment) to calibrate the thresholds on, instead of a --split part.
    #[arg(long, value_name = "FILE[@FROM:TO]")]
    calibration: Vec<String>,
    /// Held-out nominal log (segment) to verify the rate on, instead of a --split part.
    #[arg(long, value_name = "FILE[@FROM:TO]")]
    verification: Vec<String>,
    /// CSV: the time column (required). ULog/DataFlash: the topic whose timestamps form the
    /// time base (default: the first S column's).
    #[arg(long, value_name = "COLUMN")]
    time: Option<String>,
    /// Unit of the time column: s, ms, us, min or h.
    #[arg(long, default_value = "s")]
    time_unit: String,
    /// A channel: NAME:s=EXPR[,EXPR]:a=EXPR[,EXPR][:lag=K]. EXPR is a column, or the
    /// difference of two (RATE_RDes-RATE_R), either side possibly a number (120.4-XMEAS_9).
    #[arg(long, required = true, value_name = "SPEC")]
    channel: Vec<String>,
    /// Quantile bins per feature.
    #[arg(long)]
    bins: u32,
    /// Window, cycles.
    #[arg(long)]
    window: usize,
    /// Lag of channels that do not give one (S' = S(t + lag)), cycles.
    #[arg(long, default_value_t = 1)]
    lag: usize,
    /// Target false alarms per hour, for the twin and for the error CUSUM.
    #[arg(long, default_value_t = 1.0)]
    far_per_hour: f64,
    /// Calibration block, in windows (5 complete blocks are needed).
    #[arg(long, default_value_t = 3)]
    block_windows: usize,
    /// Fractions of each nominal segment for learning, calibration and verification (in time
    /// order); default 0.4,0.3,0.3, and 0.5,0.5 with --no-verify.
    #[arg(long, value_delimiter = ',', value_name = "L,C[,V]")]
    split: Vec<f64>,
    /// Skip the verification on held-out data: the file records the thresholds as
    /// unverified.
    #[arg(long)]
    no_verify: bool,
    /// Accept fewer verification hours than the rule of three (3 / rate) asks (recorded).
    #[arg(long, value_name = "HOURS")]
    min_verification_hours: Option<f64>,
    /// Control period, s (default: the median interval of the nominal time base).
    #[arg(long, value_name = "SECONDS")]
    dt: Option<f64>,
    /// Entropy estimator.
    #[arg(long, value_enum, default_value_t = EstimatorArg::MillerMadow)]
    estimator: EstimatorArg,
    /// Reference value k of the error CUSUM, in σ.
    #[arg(long, default_value_t = 0.5)]
    cusum_drift: f64,
    /// The fitted-twin file to write.
    #[arg(long)]
    out: PathBuf,
}

/// `infotwin detect`.
#[derive(Args)]
#[command(after_help = DETECT_EXAMPLE)]
pub struct DetectArgs {
    /// The fitted-twin file (from `infotwin fit`).
    twin: PathBuf,
    /// The log to monitor, or a time segment of it (FILE@FROM:TO).
    log: String,
    /// Output folder for alarms.jsonl, summary.json, report.svg and report.html.
    #[arg(long)]
    out: PathBuf,
    /// The time column (default: the one the twin was fitted with).
    #[arg(long, value_name = "COLUMN")]
    time: Option<String>,
    /// Unit of --time: s, ms, us, min or h (default: the fit's).
    #[arg(long)]
    time_unit: Option<String>,
    /// Labelled events: a CSV with columns time_s and event.
    #[arg(long, value_name = "EVENTS.csv")]
    events: Option<PathBuf>,
    /// A labelled event, NAME@SECONDS; repeat for several.
    #[arg(long, value_name = "NAME@TIME")]
    event: Vec<String>,
    /// The channels expected (as for `fit`): an error if the twin file has others.
    #[arg(long, value_name = "SPEC")]
    channel: Vec<String>,
}

fn estimator(e: EstimatorArg) -> EntropyEstimator {
    match e {
        EstimatorArg::Plugin => EntropyEstimator::PlugIn,
        EstimatorArg::MillerMadow => EntropyEstimator::MillerMadow,
    }
}

fn segments(list: &[String]) -> Result<Vec<Segment>, LogError> {
    list.iter().map(|s| Segment::parse(s)).collect()
}

fn channels(list: &[String], lag: usize) -> Result<Vec<LogChannel>, LogError> {
    list.iter().map(|c| LogChannel::parse(c, lag)).collect()
}

/// The library's error with what the command line can do about it.
fn with_hint(e: LogError) -> Failure {
    let hint = match &e {
        LogError::Fit(FitError::TooLittleVerification { .. }) => {
            " — give more nominal data (--nominal, --verification), accept less with \
             --min-verification-hours H, or skip with --no-verify (the file then records the \
             thresholds as unverified)"
        }
        LogError::Fit(FitError::TooLittleCalibration { .. }) => {
            " — give more nominal data, a larger calibration share (--split), or shorter \
             blocks (--block-windows)"
        }
        _ => "",
    };
    Failure(format!("{e}{hint}"))
}

pub fn run_fit(a: &FitArgs) -> Result<(), Failure> {
    let layout = LogLayout::new(channels(&a.channel, a.lag)?)?;
    let logs = NominalLogs {
        nominal: segments(&a.nominal)?,
        calibration: segments(&a.calibration)?,
        verification: segments(&a.verification)?,
    };
    let time = TimeSpec {
        column: a.time.clone(),
        unit_s: TimeSpec::unit(&a.time_unit)?,
    };
    let mut s = LogFitSettings::new(a.bins, a.window);
    s.estimator = estimator(a.estimator);
    s.far_per_hour = a.far_per_hour;
    s.block_windows = a.block_windows;
    s.verify = !a.no_verify;
    s.min_verification_hours = a.min_verification_hours;
    s.dt_s = a.dt;
    s.cusum_drift = a.cusum_drift;
    match a.split.as_slice() {
        [] => {
            s.split = if s.verify {
                [0.4, 0.3, 0.3]
            } else {
                [0.5, 0.5, 0.0]
            }
        }
        [l, c] if !s.verify => s.split = [*l, *c, 0.0],
        [l, c, v] => s.split = [*l, *c, *v],
        _ => {
            return Err(Failure(
                "--split takes L,C,V (or L,C with --no-verify) fractions".into(),
            ))
        }
    }
    let fitted = fit_logs(&layout, &logs, &time, &s).map_err(with_hint)?;
    fitted.save(&a.out)?;
    let t = &fitted.twin;
    let verified = verification_text(&t.verification);
    eprintln!(
        "infotwin: fitted {} channel(s) at dt = {} s on {:.4} h of learning and {:.4} h of \
         calibration ({} blocks); {verified}; wrote {}",
        t.channels.len(),
        t.dt_s,
        t.learning.hours,
        t.calibration.hours,
        t.calibration.blocks,
        a.out.display()
    );
    Ok(())
}

pub fn run_detect(a: &DetectArgs) -> Result<(), Failure> {
    let fitted = LogTwin::load(&a.twin)?;
    let twin_file = a.twin.display().to_string();
    if !a.channel.is_empty() {
        let want = channels(&a.channel, 1)?;
        let have = &fitted.log.layout.channels;
        let same = want.len() == have.len()
            && want.iter().zip(have).all(|(w, h)| {
                // a channel given without lag= takes the file's
                w.name == h.name
                    && w.s == h.s
                    && w.a == h.a
                    && (w.lag == h.lag || !a.channel.iter().any(|c| c.contains(":lag=")))
            });
        if !same {
            let show =
                |c: &[LogChannel]| c.iter().map(LogChannel::text).collect::<Vec<_>>().join(" ");
            return Err(Failure(format!(
                "{twin_file}: the channels asked for ({}) are not the fitted twin's ({})",
                show(&want),
                show(have)
            )));
        }
    }
    let segment = Segment::parse(&a.log)?;
    let time = match (&a.time, &a.time_unit) {
        (None, None) => None,
        (c, u) => Some(TimeSpec {
            column: c.clone().or_else(|| fitted.log.time.column.clone()),
            unit_s: match u {
                Some(u) => TimeSpec::unit(u)?,
                None => fitted.log.time.unit_s,
            },
        }),
    };
    let mut events = match &a.events {
        Some(p) => LogEvent::read_csv(p)?,
        None => Vec::new(),
    };
    for e in &a.event {
        events.push(LogEvent::parse(e)?);
    }
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} cycles {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut progress = |done: usize, total: usize| {
        if let Some(b) = &bar {
            b.set_length(total as u64);
            b.set_position(done as u64);
        }
    };
    let det = detect_log(&fitted, &segment, time.as_ref(), &events, &mut progress)?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let summary = write_outputs(&a.out, &det, &fitted, &twin_file)?;
    let mut err = std::io::stderr();
    let _ = writeln!(
        err,
        "infotwin: {} cycles of {}: {} twin alarm(s), {} error CUSUM alarm(s); wrote {}",
        summary.cycles,
        summary.log,
        summary.alarms,
        summary.classical_alarms,
        Path::new(&a.out).join("report.html").display()
    );
    for e in &summary.events {
        let show = |t: Option<f64>| t.map_or("none".to_string(), |t| format!("{t:.3} s"));
        let _ = writeln!(
            err,
            "infotwin: event {} at {} s: twin first alarm {}, error CUSUM first alarm {}",
            e.event.name,
            e.event.time_s,
            show(e.twin.time_s),
            show(e.error_cusum.time_s)
        );
    }
    Ok(())
}

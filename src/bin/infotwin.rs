//! `infotwin` — entanglement metrics of logged data; fit a twin on nominal logs, monitor a
//! log with it.
//!
//! ```text
//! infotwin metrics --input FILE|- [--window W] [--step K] [--estimator plugin|miller-madow]
//!                  [--s COLS --a COLS [--s-next COLS] --bins N [--fit ROWS]]
//! infotwin footprint --bins N --window W
//! infotwin fit --nominal FILE[@FROM:TO]... --time COL --channel NAME:s=EXPR:a=EXPR[:lag=K]...
//!              --bins N --window W [--far-per-hour R] [--no-verify] --out twin.json
//! infotwin detect twin.json FILE[@FROM:TO] --out DIR [--events EVENTS.csv] [--event NAME@T]...
//! ```
//!
//! `fit` and `detect` are thin layers over [`infotwin::logs`]; `infotwin <command> --help`
//! shows a worked example on the dronekit flight log.
//!
//! Symbol mode (no `--s`): integer columns `s`, `a`, `s_next`. Continuous mode: float columns
//! named by `--s` / `--a` / `--s-next` (comma-separated lists are binned per column and packed
//! into one symbol), `--bins` per column, uniform over the observed range or quantile edges
//! from the first `--fit` rows. Without `--s-next`, `S'` is the next row's `S`.
//!
//! Output: one JSON object per line on stdout. Malformed input exits with status 2 and one line
//! on stderr naming the row and column.

use std::fmt::Write as _;
use std::io::{self, BufWriter, Read, Write};
use std::process::ExitCode;

#[path = "infotwin/logs.rs"]
mod logs;

use clap::{Args, Parser, Subcommand, ValueEnum};
use infotwin::discretize::{Composite, DiscretizeError, NonUniform, Uniform};
use infotwin::logs::CsvTable;
use infotwin::metrics::{triple_metrics, EntanglementMetrics, EntropyEstimator, WindowedEntropies};
use infotwin::traits::Discretizer;

const METRICS_EXAMPLE: &str = "\
Example (psi, asymmetry and memory of the dronekit roll rate loop over 80-row windows):

  infotwin metrics --input ../shared/data/uav_dronekit_log171/log171_10hz.csv \\
    --s RATE_RDes --a RATE_ROut --bins 4 --window 80 --step 10";

const FOOTPRINT_EXAMPLE: &str = "\
Example (the memory of one channel with 4 bins and an 80-cycle window, as for log171):

  infotwin footprint --bins 4 --window 80";

#[derive(Parser)]
#[command(
    name = "infotwin",
    version,
    about = "Entanglement metrics (psi, asymmetry, memory) of logged control data, in bits; \
             fit a twin on nominal logs and monitor a log with it",
    after_help = logs::WORKED_EXAMPLE
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Entropies and entanglement metrics of (S, A, S') triples from a CSV file.
    #[command(after_help = METRICS_EXAMPLE)]
    Metrics(MetricsArgs),
    /// Fit a twin (and the classical error CUSUM) on nominal logs; write one JSON file.
    Fit(logs::FitArgs),
    /// Monitor a log with a fitted twin: alarms.jsonl, summary.json, report.svg, report.html.
    Detect(logs::DetectArgs),
    /// Memory used by one streaming channel, in bytes.
    #[command(after_help = FOOTPRINT_EXAMPLE)]
    Footprint {
        /// Bins per variable (S, A and S' each).
        #[arg(long)]
        bins: u32,
        /// Sliding window length, in samples.
        #[arg(long)]
        window: usize,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum EstimatorArg {
    /// Plug-in (maximum likelihood).
    Plugin,
    /// Plug-in plus the Miller-Madow correction.
    MillerMadow,
}

#[derive(Args)]
struct MetricsArgs {
    /// CSV file with a header row, or `-` for standard input.
    #[arg(long)]
    input: String,
    /// Sliding window length in samples; without it, one result for the whole input.
    #[arg(long)]
    window: Option<usize>,
    /// Emit a result every K samples once the window is full.
    #[arg(long, default_value_t = 1)]
    step: usize,
    /// Entropy estimator.
    #[arg(long, value_enum, default_value_t = EstimatorArg::Plugin)]
    estimator: EstimatorArg,
    /// Continuous mode: float column(s) forming S (comma-separated).
    #[arg(long = "s", value_delimiter = ',')]
    s_cols: Vec<String>,
    /// Continuous mode: float column(s) forming A (comma-separated).
    #[arg(long = "a", value_delimiter = ',')]
    a_cols: Vec<String>,
    /// Continuous mode: float column(s) forming S' (as many as --s); default: the next row's S.
    #[arg(long = "s-next", value_delimiter = ',')]
    s_next_cols: Vec<String>,
    /// Continuous mode: bins per column.
    #[arg(long)]
    bins: Option<u32>,
    /// Continuous mode: fit quantile edges on the first ROWS valid rows (default: uniform bins
    /// over the observed range of all rows).
    #[arg(long)]
    fit: Option<usize>,
}

/// A user-facing failure: one line, exit status 2.
struct Failure(String);

impl<E: std::fmt::Display> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure(e.to_string())
    }
}

fn fail<T>(msg: impl Into<String>) -> Result<T, Failure> {
    Err(Failure(msg.into()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Metrics(args) => run_metrics(&args),
        Command::Fit(args) => logs::run_fit(&args),
        Command::Detect(args) => logs::run_detect(&args),
        Command::Footprint { bins, window } => run_footprint(bins, window),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
    }
}

fn run_footprint(bins: u32, window: usize) -> Result<(), Failure> {
    let est = WindowedEntropies::new(bins, bins, bins, window)?;
    // `writeln!`, not `println!`: a closed stdout is an error (status 2), not a panic
    writeln!(
        io::stdout(),
        "{{\"bins\":{bins},\"window\":{window},\"bytes\":{}}}",
        est.footprint_bytes()
    )?;
    Ok(())
}

/// Reads the used columns of a CSV file or of standard input (`-`).
fn read_table(input: &str, wanted: &[String]) -> Result<CsvTable, Failure> {
    // bytes, not a string: a non-UTF-8 byte is reported where it is (and ignored in a column
    // that is not used)
    let mut bytes = Vec::new();
    let name = if input == "-" {
        io::stdin()
            .read_to_end(&mut bytes)
            .map_err(|e| Failure(format!("cannot read standard input: {e}")))?;
        "standard input"
    } else {
        bytes = std::fs::read(input).map_err(|e| Failure(format!("cannot read {input}: {e}")))?;
        input
    };
    Ok(CsvTable::parse(name, &bytes, wanted)?)
}

fn where_(table: &CsvTable, row: usize, col: usize) -> String {
    format!("{}: {}", table.file, table.at(row, col))
}

fn parse_symbol(cell: &str) -> Result<u64, String> {
    if let Ok(v) = cell.parse::<u64>() {
        return Ok(v);
    }
    match cell.parse::<f64>() {
        Ok(v) if v.is_nan() => Err(format!("NaN where a symbol belongs ('{cell}')")),
        Ok(v) if v.is_infinite() => {
            Err(format!("infinite value where a symbol belongs ('{cell}')"))
        }
        Ok(v) if v < 0.0 => Err(format!("negative symbol '{cell}'")),
        Ok(v) if v.fract() != 0.0 => Err(format!("fractional symbol '{cell}'")),
        Ok(v) if v > u64::MAX as f64 => Err(format!("symbol '{cell}' too large")),
        Ok(v) => Ok(v as u64),
        Err(_) => Err(format!("'{cell}' is not a non-negative integer symbol")),
    }
}

fn parse_value(cell: &str) -> Result<f64, String> {
    match cell.parse::<f64>() {
        Ok(v) if v.is_nan() => Err(format!("NaN value ('{cell}')")),
        Ok(v) if v.is_infinite() => Err(format!("infinite value ('{cell}')")),
        Ok(v) => Ok(v),
        Err(_) => Err(format!("'{cell}' is not a number")),
    }
}

/// Relabels arbitrary non-negative integers to `0..k` in order of first appearance (entropies
/// are invariant under relabelling; this keeps the packed alphabet small).
#[derive(Default)]
struct Relabel {
    map: std::collections::HashMap<u64, u32>,
}

impl Relabel {
    fn get(&mut self, v: u64) -> u32 {
        let next = self.map.len() as u32;
        *self.map.entry(v).or_insert(next)
    }
    fn size(&self) -> u32 {
        (self.map.len() as u32).max(1)
    }
}

/// Samples extracted from the table: symbol triples and how many rows were skipped.
struct Samples {
    s: Vec<u32>,
    a: Vec<u32>,
    s_next: Vec<u32>,
    alphabets: (u32, u32, u32),
    skipped_rows: usize,
    notes: Vec<String>,
}

fn symbol_samples(args: &MetricsArgs) -> Result<Samples, Failure> {
    let cols = ["s", "a", "s_next"].map(String::from);
    let table = read_table(&args.input, &cols)?;
    let mut labels = [Relabel::default(), Relabel::default(), Relabel::default()];
    let (mut s, mut a, mut sn) = (Vec::new(), Vec::new(), Vec::new());
    let mut skipped = 0;
    for (r, (_, cells)) in table.rows.iter().enumerate() {
        if cells.iter().any(Option::is_none) {
            skipped += 1;
            continue;
        }
        let mut sym = [0u32; 3];
        for (c, cell) in cells.iter().enumerate() {
            let cell = cell.as_deref().unwrap_or_default();
            let v = parse_symbol(cell)
                .map_err(|m| Failure(format!("{}: {m}", where_(&table, r, c))))?;
            sym[c] = labels[c].get(v);
        }
        s.push(sym[0]);
        a.push(sym[1]);
        sn.push(sym[2]);
    }
    Ok(Samples {
        s,
        a,
        s_next: sn,
        alphabets: (labels[0].size(), labels[1].size(), labels[2].size()),
        skipped_rows: skipped,
        notes: Vec::new(),
    })
}

type Part = Box<dyn Discretizer + Send + Sync>;

/// Uniform bins over a range whose width overflows `f64` (values near ±`f64::MAX`): bins the
/// halved values over the halved range, which is exact (halving a normal number is) and puts
/// every value in the bin it has over the full range.
#[derive(Debug)]
struct HalvedUniform(Uniform);

impl Discretizer for HalvedUniform {
    fn dim(&self) -> usize {
        1
    }
    fn alphabet_size(&self) -> u32 {
        self.0.alphabet_size()
    }
    fn locate(
        &self,
        x: &[f64],
        on_place: &mut dyn FnMut(infotwin::traits::Placement),
    ) -> Result<u32, DiscretizeError> {
        let [v] = *x else {
            return Err(DiscretizeError::DimensionMismatch {
                expected: 1,
                got: x.len(),
            });
        };
        let (b, p) = self
            .0
            .bin_of(v * 0.5)
            .ok_or(DiscretizeError::NonFinite { index: 0, value: v })?;
        on_place(p);
        Ok(b)
    }
    fn counters(&self) -> &infotwin::traits::BinCounters {
        self.0.counters()
    }
    fn counters_mut(&mut self) -> &mut infotwin::traits::BinCounters {
        self.0.counters_mut()
    }
}

/// Uniform bins over the observed range of `values`, also when the range is wider than the
/// largest finite `f64`.
fn fit_uniform(values: &[f64], bins: u32) -> Result<Part, DiscretizeError> {
    match Uniform::fit(values, bins) {
        Err(DiscretizeError::InvalidRange { lo, hi }) if lo.is_finite() && hi.is_finite() => Ok(
            Box::new(HalvedUniform(Uniform::new(lo * 0.5, hi * 0.5, bins)?)),
        ),
        other => other.map(|d| Box::new(d) as Part),
    }
}

/// One discretizer per column, fitted on `fit_values` (the values of that column, and of its
/// `S'` twin where there is one).
fn fit_part(
    values: &[f64],
    bins: u32,
    quantile: bool,
    name: &str,
    notes: &mut Vec<String>,
) -> Result<Part, Failure> {
    let fitted = if quantile {
        NonUniform::from_quantiles(values, bins).map(|d| Box::new(d) as Part)
    } else {
        fit_uniform(values, bins)
    };
    match fitted {
        Ok(d) => Ok(d),
        Err(DiscretizeError::DegenerateSample { value }) => {
            notes.push(format!("column '{name}' is constant ({value}); one bin"));
            Ok(Box::new(Uniform::new(value - 0.5, value + 0.5, 1)?))
        }
        Err(DiscretizeError::EmptySample) => {
            fail(format!("column '{name}': no value to fit bins on"))
        }
        Err(e) => fail(format!("column '{name}': {e}")),
    }
}

fn continuous_samples(args: &MetricsArgs) -> Result<Samples, Failure> {
    let bins = match args.bins {
        Some(0) => return fail("--bins must be at least 1"),
        Some(b) => b,
        None => return fail("continuous mode (--s/--a) needs --bins N"),
    };
    if args.a_cols.is_empty() {
        return fail("continuous mode needs --a COL");
    }
    let ns = args.s_cols.len();
    let has_next = !args.s_next_cols.is_empty();
    if has_next && args.s_next_cols.len() != ns {
        return fail(format!(
            "--s-next names {} column(s) but --s names {ns}",
            args.s_next_cols.len()
        ));
    }
    if args.fit == Some(0) {
        return fail("--fit must be at least 1 row");
    }
    let mut cols: Vec<String> = args.s_cols.clone();
    cols.extend(args.a_cols.iter().cloned());
    cols.extend(args.s_next_cols.iter().cloned());
    let table = read_table(&args.input, &cols)?;

    // parse every used cell; rows with an empty cell are skipped
    let mut values: Vec<Option<Vec<f64>>> = Vec::with_capacity(table.rows.len());
    let mut skipped = 0;
    for (r, (_, cells)) in table.rows.iter().enumerate() {
        if cells.iter().any(Option::is_none) {
            skipped += 1;
            values.push(None);
            continue;
        }
        let mut v = Vec::with_capacity(cells.len());
        for (c, cell) in cells.iter().enumerate() {
            let cell = cell.as_deref().unwrap_or_default();
            v.push(
                parse_value(cell).map_err(|m| Failure(format!("{}: {m}", where_(&table, r, c))))?,
            );
        }
        values.push(Some(v));
    }
    let valid: Vec<&Vec<f64>> = values.iter().flatten().collect();
    if valid.is_empty() {
        return fail("no row has a value in every used column");
    }
    let fit_rows = args.fit.map_or(valid.len(), |f| f.min(valid.len()));
    let fit_set = &valid[..fit_rows];
    let quantile = args.fit.is_some();
    let mut notes = Vec::new();
    let column = |j: usize, also: Option<usize>| -> Vec<f64> {
        let mut out: Vec<f64> = fit_set.iter().map(|v| v[j]).collect();
        if let Some(k) = also {
            out.extend(fit_set.iter().map(|v| v[k]));
        }
        out
    };
    let mut s_parts: Vec<Part> = Vec::new();
    for j in 0..ns {
        let twin = has_next.then_some(ns + args.a_cols.len() + j);
        s_parts.push(fit_part(
            &column(j, twin),
            bins,
            quantile,
            &args.s_cols[j],
            &mut notes,
        )?);
    }
    let mut a_parts: Vec<Part> = Vec::new();
    for j in 0..args.a_cols.len() {
        a_parts.push(fit_part(
            &column(ns + j, None),
            bins,
            quantile,
            &args.a_cols[j],
            &mut notes,
        )?);
    }
    let mut s_disc = Composite::new(s_parts)?;
    let mut a_disc = Composite::new(a_parts)?;
    let na = args.a_cols.len();

    // bin every valid row: (S symbol, A symbol, S' symbol if given)
    let mut binned: Vec<Option<(u32, u32, Option<u32>)>> = Vec::with_capacity(values.len());
    for v in &values {
        binned.push(match v {
            None => None,
            Some(v) => {
                let s = s_disc.discretize(&v[..ns])?;
                let a = a_disc.discretize(&v[ns..ns + na])?;
                let sn = if has_next {
                    Some(s_disc.discretize(&v[ns + na..])?)
                } else {
                    None
                };
                Some((s, a, sn))
            }
        });
    }
    let clipped = s_disc.counters().clipped() + a_disc.counters().clipped();
    if clipped > 0 {
        notes.push(format!(
            "{clipped} value(s) outside the fitted bins were clipped into the edge bins"
        ));
    }
    let (mut s, mut a, mut sn) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..binned.len() {
        let Some((si, ai, next)) = binned[i] else {
            continue;
        };
        let s_next = match next {
            Some(x) => x,
            // S' is the next row's S; a skipped or missing next row forms no triple
            None => match binned.get(i + 1) {
                Some(Some((x, _, _))) => *x,
                _ => continue,
            },
        };
        s.push(si);
        a.push(ai);
        sn.push(s_next);
    }
    let n_s = s_disc.alphabet_size();
    Ok(Samples {
        s,
        a,
        s_next: sn,
        alphabets: (n_s, a_disc.alphabet_size(), n_s),
        skipped_rows: skipped,
        notes,
    })
}

fn json_line(out: &mut String, index: usize, m: &EntanglementMetrics) {
    out.clear();
    // `{}` on f64 prints the shortest representation that round-trips: valid JSON numbers
    let _ = write!(out, "{{\"index\":{index},\"n\":{}", m.n);
    for (key, value) in [
        ("h_s", m.h_s),
        ("h_a", m.h_a),
        ("h_s_next", m.h_s_next),
        ("h_sa", m.h_sa),
        ("h_a_s_next", m.h_a_s_next),
        ("h_s_s_next", m.h_s_s_next),
        ("h_sa_s_next", m.h_sa_s_next),
        ("psi", m.psi),
        ("asymmetry", m.asymmetry),
        ("memory", m.memory),
        ("bipredictability", m.bipredictability),
    ] {
        let _ = write!(out, ",\"{key}\":{value}");
    }
    out.push('}');
}

fn run_metrics(args: &MetricsArgs) -> Result<(), Failure> {
    if args.window == Some(0) {
        return fail("--window must be at least 1");
    }
    if args.step == 0 {
        return fail("--step must be at least 1");
    }
    let continuous = !args.s_cols.is_empty() || !args.a_cols.is_empty();
    if !continuous && (args.bins.is_some() || args.fit.is_some() || !args.s_next_cols.is_empty()) {
        return fail("--bins, --fit and --s-next need continuous mode (--s COL --a COL)");
    }
    if continuous && args.s_cols.is_empty() {
        return fail("continuous mode needs --s COL");
    }
    let samples = if continuous {
        continuous_samples(args)?
    } else {
        symbol_samples(args)?
    };
    let estimator = match args.estimator {
        EstimatorArg::Plugin => EntropyEstimator::PlugIn,
        EstimatorArg::MillerMadow => EntropyEstimator::MillerMadow,
    };
    let n = samples.s.len();
    if n == 0 {
        return fail("no complete (S, A, S') sample in the input");
    }
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let mut line = String::with_capacity(512);
    let mut emitted = 0usize;
    match args.window {
        None => {
            let m = triple_metrics(&samples.s, &samples.a, &samples.s_next, estimator)?;
            json_line(&mut line, n - 1, &m);
            writeln!(out, "{line}")?;
            emitted += 1;
        }
        Some(w) => {
            let (ns, na, nsn) = samples.alphabets;
            let mut est = WindowedEntropies::new(ns, na, nsn, w)?;
            for i in 0..n {
                est.push(samples.s[i], samples.a[i], samples.s_next[i])?;
                if i + 1 >= w && (i + 1 - w) % args.step == 0 {
                    json_line(&mut line, i, &est.metrics(estimator));
                    writeln!(out, "{line}")?;
                    emitted += 1;
                }
            }
        }
    }
    out.flush()?;
    let mut summary = Vec::new();
    if samples.skipped_rows > 0 {
        summary.push(format!(
            "{} row(s) skipped for an empty cell in a used column",
            samples.skipped_rows
        ));
    }
    if emitted == 0 {
        summary.push(format!("{n} sample(s), fewer than the window: no output"));
    }
    summary.extend(samples.notes);
    if !summary.is_empty() {
        eprintln!("infotwin: {}", summary.join("; "));
    }
    Ok(())
}

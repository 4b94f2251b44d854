//! The `validate` subcommand shared by the examples (included with `#[path]`): the flags, the
//! progress bars, and the dispatch to `infotwin::study` — one process, one shard, or the merge
//! of shards.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use infotwin::study::{self, Plan, Progress, Settings, Shard};

/// Flags of `validate`.
#[derive(clap::Args, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ValidateArgs {
    /// `merge DIR... --out DIR`: join the parts written by `--shard`.
    #[command(subcommand)]
    pub command: Option<ValidateCommand>,
    /// Test seeds per scenario and severity.
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub seeds: u64,
    /// First test seed.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub seed_start: u64,
    /// Output directory [default: out/<plant>-validation].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run length, in the example's unit (uav: s, default 60; cstr: min, default 120).
    #[arg(long, value_name = "LENGTH")]
    pub duration: Option<f64>,
    /// Also write this plant's section of docs/VALIDATION.md.
    #[arg(long)]
    pub write_doc: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// The study fails only when more than this share of its closed loops fail (each failed
    /// loop is listed with its seed and error and left out of the scores), 0..1.
    #[arg(long, value_name = "P", default_value_t = infotwin::batch::DEFAULT_MAX_FAILED_SHARE)]
    pub max_failed_share: f64,
    /// Run shard I of N (0 ≤ I < N): writes DIR/part-I-of-N.json (join with `validate merge`).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Leave the wall-clock fields out of validation.json (and the markdown): the file then
    /// depends on the seeds only.
    #[arg(long)]
    pub no_timing: bool,
    /// A smoke run: 3 learning, calibration and verification runs, 1 tuning seed, 2
    /// configurations.
    #[arg(long)]
    pub quick: bool,
    /// The pre-registered protocol (deadlines, matched rates, seed roles, goals); the study
    /// does not run without it.
    #[arg(long, value_name = "FILE", default_value = PROTOCOL)]
    pub protocol: PathBuf,
}

/// The committed protocol file.
pub const PROTOCOL: &str = "docs/validation-protocol.json";

/// The study's settings for `plant` under the protocol at `path`.
///
/// # Errors
/// The protocol's or the seed roles' error.
pub fn settings(
    path: &Path,
    plant: &str,
    seed_start: u64,
    seeds: u64,
    quick: bool,
) -> Result<Settings, Box<dyn Error + Send + Sync>> {
    let protocol = study::Protocol::load(path)?;
    Ok(Settings::new(protocol, plant, seed_start, seeds, quick)?)
}

/// Subcommands of `validate`.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum ValidateCommand {
    /// Join the parts (DIR/part-*.json) written by `validate --shard I/N` into one study.
    Merge(MergeArgs),
}

/// Flags of `validate merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Directories holding the parts.
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// As for `validate`.
    #[arg(long)]
    pub no_timing: bool,
    /// Also write this plant's section of docs/VALIDATION.md.
    #[arg(long)]
    pub write_doc: bool,
    /// Print nothing.
    #[arg(long)]
    pub quiet: bool,
}

/// What an example tells the CLI.
pub struct Example {
    /// `"uav"`.
    pub name: &'static str,
    /// Default run length, in the example's unit.
    pub default_duration: f64,
}

/// Indicatif bars for the study's stages.
struct Bars {
    quiet: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Progress for Bars {
    fn start(&self, stage: &str, total: usize) {
        if self.quiet {
            return;
        }
        let b = ProgressBar::new(total as u64);
        b.set_style(
            ProgressStyle::with_template("{msg:28} [{bar:40}] {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message(stage.to_string());
        if let Ok(mut g) = self.bar.lock() {
            *g = Some(b);
        }
    }
    fn inc(&self) {
        if let Ok(g) = self.bar.lock() {
            if let Some(b) = g.as_ref() {
                b.inc(1);
            }
        }
    }
    fn finish(&self) {
        if let Ok(mut g) = self.bar.lock() {
            if let Some(b) = g.take() {
                b.finish();
            }
        }
    }
}

/// `<example> validate ...`: the study in one process, one shard of it, or the merge of shards.
///
/// # Errors
/// A message naming the flag at fault, or the study's error.
pub fn validate<P: Plan>(
    v: &ValidateArgs,
    ex: &Example,
    plan: impl Fn(f64) -> P,
) -> Result<(), Box<dyn Error + Send + Sync>> {
    if let Some(ValidateCommand::Merge(m)) = &v.command {
        return merge(m, ex);
    }
    let failure = infotwin::batch::FailurePolicy::new(v.max_failed_share)
        .map_err(|e| format!("--max-failed-share: {e}"))?;
    let mut st = settings(&v.protocol, ex.name, v.seed_start, v.seeds, v.quick)?;
    st.failure = failure;
    let duration = v.duration.unwrap_or(ex.default_duration);
    if !(duration.is_finite() && duration > 0.0) {
        return Err(format!("--duration must be positive, got {duration}").into());
    }
    let out = v
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/{}-validation", ex.name)));
    let mut cmd = format!(
        "cargo run --release --example {} -- validate --seeds {} --seed-start {}",
        ex.name, v.seeds, v.seed_start
    );
    if duration != ex.default_duration {
        cmd.push_str(&format!(" --duration {duration}"));
    }
    if v.max_failed_share != infotwin::batch::DEFAULT_MAX_FAILED_SHARE {
        cmd.push_str(&format!(" --max-failed-share {}", v.max_failed_share));
    }
    if v.quick {
        cmd.push_str(" --quick");
    }
    if v.protocol != Path::new(PROTOCOL) {
        cmd.push_str(&format!(" --protocol {}", v.protocol.display()));
    }
    let bars = Bars {
        quiet: v.quiet,
        bar: Mutex::new(None),
    };
    let p = plan(duration);
    if let Some(shard) = v.shard {
        if v.write_doc {
            return Err("--write-doc needs the whole study: give it to `validate merge`".into());
        }
        std::fs::create_dir_all(&out)?;
        let part = study::run_shard(&p, &st, shard, &out, &bars)?;
        let path = study::write_part(&out, &part)?;
        if !v.quiet {
            println!("wrote {}", path.display());
        }
        return Ok(());
    }
    let result = study::run(&p, &st, &out, &bars)?;
    finish(&result, &out, &cmd, !v.no_timing, v.write_doc, v.quiet)
}

/// `<example> validate merge DIR... --out DIR`.
fn merge(m: &MergeArgs, ex: &Example) -> Result<(), Box<dyn Error + Send + Sync>> {
    let mut parts = Vec::new();
    let mut dirs = Vec::new();
    for d in &m.dirs {
        let mut files: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("{}: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("part-") && n.ends_with(".json"))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(format!("{}: no part-*.json", d.display()).into());
        }
        for f in files {
            parts.push(study::read_part(&f)?);
            dirs.push(d.clone());
        }
    }
    std::fs::create_dir_all(&m.out)?;
    let result = study::merge(&parts, &dirs, &m.out)?;
    let n = parts.first().map_or(0, |p| p.shard().count());
    let dirs_text: Vec<String> = m.dirs.iter().map(|d| d.display().to_string()).collect();
    let shards = if n == 1 {
        "0/1".to_string()
    } else {
        format!("I/{n}` for I = 0…{}, then `", n - 1)
    };
    let cmd = format!(
        "cargo run --release --example {name} -- validate --seeds {} --seed-start {} --shard {shards}{}cargo run --release --example {name} -- validate merge {} --out {}",
        result.seeds,
        result.seed_start,
        if n == 1 { "`, then `" } else { "" },
        dirs_text.join(" "),
        m.out.display(),
        name = ex.name,
    );
    finish(&result, &m.out, &cmd, !m.no_timing, m.write_doc, m.quiet)
}

/// Writes validation.json and validation.md, and with `write_doc` this plant's section (and
/// the real-data section, if present) of docs/VALIDATION.md.
fn finish(
    result: &study::Validation,
    out: &Path,
    cmd: &str,
    timing: bool,
    write_doc: bool,
    quiet: bool,
) -> Result<(), Box<dyn Error + Send + Sync>> {
    let path = study::write_validation(out, result, timing)?;
    let mut shown = result.clone();
    if !timing {
        shown.wall_s = None;
        shown.twin_us_per_cycle = None;
        shown.mpc_us_per_cycle = None;
    }
    let md = study::markdown(&shown, cmd);
    std::fs::write(out.join("validation.md"), &md)?;
    if write_doc {
        let doc = Path::new("docs/VALIDATION.md");
        let figures = Path::new("docs").join(study::doc_figures_dir(result));
        std::fs::create_dir_all(&figures)?;
        for f in &result.figures {
            let name = Path::new(f).file_name().ok_or("figure without a name")?;
            std::fs::copy(out.join(f), figures.join(name))?;
        }
        study::write_doc_study(doc, result, &md)?;
        study::include_real_data(doc)?;
    }
    if !quiet {
        println!("{}", study::verdict(result));
        println!("wrote {}", path.display());
    }
    Ok(())
}

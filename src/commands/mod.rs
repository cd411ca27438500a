//! One function per command; each returns the exit status it ends with.

/// `println!` that returns an error instead of panicking when stdout is closed, so that
/// `vln ... | head` ends quietly (main treats a broken pipe as done).
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!`, likewise.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `eprintln!` that never panics (a closed stderr loses the message, nothing else).
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

mod ablate;
mod bench;
mod cache;
mod compare;
mod episodes;
mod eval;
mod export;
mod fidelity;
mod import;
mod landmarks;
mod merge;
mod metrics;
mod models;
mod progress;
mod record;
mod regress;
mod report;
mod synth;
mod table;
mod train_data;
mod waypoints;

use crate::cli::{Cli, Command};
use std::path::Path;
use vln::exit_codes;
use vln::format::manifest::{Manifest, Selection};

/// How a command that ran ends: done, or its check failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitStatus {
    Success,
    /// The command ran and found what it checks for (exit 1).
    Failure,
}

impl ExitStatus {
    pub fn code(self) -> i32 {
        match self {
            ExitStatus::Success => exit_codes::SUCCESS,
            ExitStatus::Failure => exit_codes::CHECK_FAILED,
        }
    }
}

/// A command-line value that is out of range (exit 2, like clap's own usage errors).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// The exit code for an error a command returned (see `vln::exit_codes`).
pub fn exit_code_of(err: &anyhow::Error) -> i32 {
    use vln::run::eval::EvalError;
    for cause in err.chain() {
        if cause.downcast_ref::<UsageError>().is_some() {
            return exit_codes::USAGE;
        }
        // Errors the library boxes (an ablation variant's run) are boxed in the chain too.
        let eval = cause.downcast_ref::<EvalError>().or_else(|| cause.downcast_ref::<Box<EvalError>>().map(|b| &**b));
        if eval.is_some_and(EvalError::after_start) {
            return exit_codes::RUN_FAILED;
        }
    }
    exit_codes::BAD_INPUT
}

/// `--threads` and `--limit` in range, before anything is read (exit 2 otherwise).
pub fn check_run_overrides(threads: Option<usize>, limit: Option<usize>) -> Result<(), UsageError> {
    if let Some(t) = threads {
        vln::run::config::resolve_threads(t).map_err(|e| UsageError(format!("--threads {e}")))?;
    }
    if limit == Some(0) {
        return Err(UsageError("--limit must be at least 1 (leave it out to run every episode)".into()));
    }
    Ok(())
}

pub fn run(cli: Cli) -> anyhow::Result<ExitStatus> {
    match cli.command {
        Command::Synth(args) => synth::synth(args),
        Command::Record(args) => record::record(args),
        Command::Episodes(cmd) => episodes::episodes(cmd),
        Command::Bench(cmd) => bench::bench(cmd),
        Command::Eval(args) => eval::eval(args),
        Command::Merge(args) => merge::merge(args),
        Command::Metrics(args) => metrics::metrics(args),
        Command::Regress(args) => regress::regress(args),
        Command::Compare(args) => compare::compare(args),
        Command::Report(args) => report::report(args),
        Command::Fidelity(args) => fidelity::fidelity(args),
        Command::Export(cmd) => export::export(cmd),
        Command::Import(args) => import::import(args),
        Command::Models(cmd) => models::models(cmd),
        Command::Table(args) => table::table(args),
        Command::Ablate(args) => ablate::ablate(args),
        Command::Waypoints(args) => waypoints::waypoints(args),
        Command::Schemas(args) => schemas(args),
        Command::TrainData(cmd) => train_data::train_data(cmd),
        Command::Landmarks(cmd) => landmarks::landmarks(cmd),
        Command::Cache(cmd) => cache::cache(cmd),
        Command::Agents { name } => agents(name.as_deref()),
    }
}

/// Size rayon's global pool once per process (`vln synth`); 0 or absent: all cores.
pub fn init_threads(threads: Option<usize>) -> anyhow::Result<usize> {
    let n = vln::run::config::resolve_threads(threads.unwrap_or(0)).map_err(|e| UsageError(format!("--threads {e}")))?;
    // A second call (tests in one process) keeps the first pool; that only affects speed.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    Ok(n)
}

/// `vln agents`: each registered agent, what it is, and its options with their defaults.
fn agents(only: Option<&str>) -> anyhow::Result<ExitStatus> {
    use vln::agents::registry::{find, AGENTS};
    let list: Vec<_> = match only {
        Some(n) => vec![find(n).ok_or_else(|| UsageError(format!("unknown agent `{n}` (registered: {})", vln::agents::registry::names().join(", "))))?],
        None => AGENTS.to_vec(),
    };
    for a in list {
        outln!("{}: {}", a.name, a.about);
        for (i, group) in a.options.iter().enumerate() {
            if i > 0 {
                outln!("  (the backbone's options)");
            }
            for o in group.iter() {
                outln!("  {:<22} default {:<22} {}", o.key, o.default, o.about);
            }
        }
        outln!();
    }
    Ok(ExitStatus::Success)
}

/// `vln schemas`: write (or check) the JSON schemas of the results files.
fn schemas(args: crate::cli::SchemasArgs) -> anyhow::Result<ExitStatus> {
    let mut stale = Vec::new();
    for (name, schema) in vln::results::schemas() {
        let path = args.dir.join(name);
        let text = serde_json::to_string_pretty(&schema)? + "\n";
        if args.check {
            if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                stale.push(path.display().to_string());
            }
        } else {
            std::fs::create_dir_all(&args.dir).map_err(|e| anyhow::anyhow!("{}: {e}", args.dir.display()))?;
            vln::results::io::write_atomic(&path, text.as_bytes())?;
            outln!("wrote {}", path.display());
        }
    }
    if !stale.is_empty() {
        errln!("out of date (run `vln schemas --dir {}`): {}", args.dir.display(), stale.join(", "));
        return Ok(ExitStatus::Failure);
    }
    Ok(ExitStatus::Success)
}

/// `vln episodes verify` / `vln models verify`: check the files under `dir` against its
/// manifest of digests (exit 1 listing every mismatch), or write the manifest.
pub fn verify_manifest(dir: &Path, selection: Selection, write: bool) -> anyhow::Result<ExitStatus> {
    if write {
        let m = Manifest::build(dir, selection)?;
        m.save(dir)?;
        outln!("wrote {} ({} files)", Manifest::path(dir).display(), m.files.len());
        return Ok(ExitStatus::Success);
    }
    let bad = Manifest::load(dir)?.check(dir, selection)?;
    if bad.is_empty() {
        outln!("{}: every file matches the manifest", dir.display());
        Ok(ExitStatus::Success)
    } else {
        for m in &bad {
            errln!("{m}");
        }
        Ok(ExitStatus::Failure)
    }
}

use super::{ExitStatus, UsageError};
use crate::cli::ModelsCommand;
use std::path::PathBuf;
use vln::agents::{self, BuildContext};
use vln::models::check::{check_model, render_table, ModelReport};
use vln::models::runtime::{Runtime, RuntimeOptions};
use vln::run::EvalConfig;

pub fn models(cmd: ModelsCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        ModelsCommand::Check { dir, agent, config, ort_library } => check(dir, agent, config, ort_library),
        ModelsCommand::Verify { dir, write } => super::verify_manifest(&dir, vln::format::manifest::Selection::All, write),
    }
}

/// `vln models check`: build the agent on this folder (which loads every model it needs
/// against its contract: a missing file or a file that is another module fails here), run
/// each of its models once, and check every other `.onnx` of the folder as well.
fn check(dir: PathBuf, agent: Option<String>, config: Option<PathBuf>, ort_library: Option<PathBuf>) -> anyhow::Result<ExitStatus> {
    if !dir.is_dir() {
        return Err(UsageError(format!("{}: not a folder", dir.display())).into());
    }
    let (name, mut options, library) = match &config {
        Some(path) => {
            let cfg = EvalConfig::load(path)?;
            (cfg.agent_name().to_string(), cfg.agent_options(), ort_library.or(cfg.runtime.library.clone()))
        }
        None => (agent.unwrap_or_else(|| "etpnav".into()), toml::Table::new(), ort_library),
    };
    if matches!(name.as_str(), "oracle" | "random" | "forward") {
        return Err(UsageError(format!("agent `{name}` uses no models")).into());
    }
    options.insert("models".into(), toml::Value::String(dir.display().to_string()));
    let mut ctx = BuildContext::new(1, 0);
    ctx.ort_library = library.clone();
    let needed = agents::build(&name, &options, &ctx).map(|_| ctx.models.models());
    let rt = Runtime::new(RuntimeOptions { library, workers: 1, ..Default::default() })?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    files.sort();
    let known = vln::agents::registry::contracts();
    let reports: Vec<ModelReport> = files.iter().map(|p| check_model(&rt, p, &known, 0.2)).collect();
    if !reports.is_empty() {
        out!("{}", render_table(&reports));
    }
    let failed = reports.iter().filter(|r| r.error.is_some()).count();
    match needed {
        Ok(models) => {
            outln!("agent `{name}` loads {} models from {}: {}", models.len(), dir.display(), models.iter().map(|m| m.path.rsplit('/').next().unwrap_or("")).collect::<Vec<_>>().join(", "));
        }
        Err(e) => {
            errln!("{}: agent `{name}` cannot use this folder: {e}", dir.display());
            return Ok(ExitStatus::Failure);
        }
    }
    if failed > 0 {
        errln!("{failed} of {} models failed their check", reports.len());
        return Ok(ExitStatus::Failure);
    }
    Ok(ExitStatus::Success)
}

use super::ExitStatus;
use crate::cli::CompareArgs;
use vln::report::ablation::comparison_table;
use vln::results::io::{write_atomic, write_json};
use vln::run::compare::compare_runs;

/// `vln compare A B`: the paired table on stdout (or `--out`), the JSON with `--json`.
pub fn compare(args: CompareArgs) -> anyhow::Result<ExitStatus> {
    let c = compare_runs(&args.a, &args.b)?;
    let text = comparison_table(&c).markdown();
    match &args.out {
        Some(path) => write_atomic(path, text.as_bytes())?,
        None => out!("{text}"),
    }
    if let Some(path) = &args.json {
        write_json(path, &c)?;
    }
    Ok(ExitStatus::Success)
}

use super::ExitStatus;
use crate::cli::MergeArgs;
use vln::report::run_table;
use vln::run::merge::merge_runs;

pub fn merge(args: MergeArgs) -> anyhow::Result<ExitStatus> {
    let outcome = merge_runs(&args.runs, args.out.as_deref())?;
    outln!("{}", run_table(&outcome.summary).markdown());
    outln!("{} episodes from {} shards; results in {}", outcome.records.len(), args.runs.len(), outcome.dir.display());
    Ok(ExitStatus::Success)
}

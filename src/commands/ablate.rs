use super::progress::Progress;
use super::ExitStatus;
use crate::cli::AblateArgs;
use vln::run::ablate::{run_ablation, AblateOptions, AblationConfig};

/// `vln ablate`: run every variant of an ablation config and print its table.
pub fn ablate(args: AblateArgs) -> anyhow::Result<ExitStatus> {
    super::check_run_overrides(args.run.threads, args.run.limit)?;
    let cfg = AblationConfig::load(&args.config)?;
    let opts = AblateOptions { threads: args.run.threads, out: args.run.out, limit: args.run.limit };
    let outcome = run_ablation(&cfg, &args.config, &opts, &Progress::new(args.run.quiet))?;
    outln!("{}", outcome.table.markdown());
    if let Some(t) = &outcome.paper_table {
        outln!("{}", t.markdown());
    }
    if !outcome.summary.differences.is_empty() {
        outln!("{}", vln::report::ablation::difference_table(&outcome.summary).markdown());
    }
    outln!("{} variants; ablation in {}", outcome.summary.variants.len(), outcome.dir.display());
    Ok(ExitStatus::Success)
}

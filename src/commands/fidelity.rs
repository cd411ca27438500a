use super::progress::Progress;
use super::ExitStatus;
use crate::cli::FidelityArgs;
use vln::run::ablate::AblateOptions;
use vln::run::fidelity::{run_fidelity, FidelityConfig};

/// `vln fidelity`: the exact run and a run per lattice spacing, paired; prints the tables.
pub fn fidelity(args: FidelityArgs) -> anyhow::Result<ExitStatus> {
    super::check_run_overrides(args.run.threads, args.run.limit)?;
    let cfg = FidelityConfig::load(&args.config)?;
    let opts = AblateOptions { threads: args.run.threads, out: args.run.out, limit: args.run.limit };
    let outcome = run_fidelity(&cfg, &args.config, &opts, &Progress::new(args.run.quiet))?;
    outln!("{}", outcome.markdown);
    outln!("fidelity of {} over {} spacings in {}", outcome.report.agent, outcome.report.spacings.len(), outcome.dir.display());
    Ok(ExitStatus::Success)
}

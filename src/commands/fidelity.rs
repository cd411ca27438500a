use super::progress::Progress;
use super::ExitStatus;
use crate::cli::FidelityArgs;
use vln::run::ablate::AblateOptions;
use vln::run::fidelity::{fidelity_markdown, rewrite_outputs, run_fidelity, FidelityConfig};

/// `vln fidelity`: the exact run and a run per lattice spacing, paired; prints the tables.
pub fn fidelity(args: FidelityArgs) -> anyhow::Result<ExitStatus> {
    if let Some(dir) = &args.from {
        let report = rewrite_outputs(dir)?;
        outln!("{}", fidelity_markdown(&report));
        return Ok(ExitStatus::Success);
    }
    super::check_run_overrides(args.run.threads, args.run.limit)?;
    let path = args.config.unwrap_or_default(); // clap requires --config without --from
    let cfg = FidelityConfig::load(&path)?;
    let opts = AblateOptions { threads: args.run.threads, out: args.run.out, limit: args.run.limit };
    let outcome = run_fidelity(&cfg, &path, &opts, &Progress::new(args.run.quiet))?;
    outln!("{}", outcome.markdown);
    outln!("fidelity of {} over {} spacings in {}", outcome.report.agent, outcome.report.spacings.len(), outcome.dir.display());
    Ok(ExitStatus::Success)
}

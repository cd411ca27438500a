use super::progress::Progress;
use super::ExitStatus;
use crate::cli::EvalArgs;
use vln::report::run_table;
use vln::run::eval::{run_eval, RunOptions};
use vln::run::EvalConfig;

pub fn eval(args: EvalArgs) -> anyhow::Result<ExitStatus> {
    super::check_run_overrides(args.run.threads, args.run.limit)?;
    let cfg = EvalConfig::load(&args.config)?;
    let opts = RunOptions { resume: args.resume, threads: args.run.threads, out: args.run.out, limit: args.run.limit, shard: args.shard, feature_store: args.feature_store };
    let outcome = run_eval(&cfg, &opts, &Progress::new(args.run.quiet))?;
    let s = &outcome.summary;
    // a corrupt store entry was recomputed, not used; say so where a person will see it
    if let Some(store) = &outcome.feature_store {
        let n = store.stats().corrupt;
        if n > 0 {
            errln!("warning: the feature store had {n} corrupt entries; they were deleted and recomputed:");
            for p in store.problems() {
                errln!("  {p}");
            }
        }
    }
    if cfg.output.print_table {
        outln!("{}", run_table(s).markdown());
    }
    let shard = args.shard.map(|s| format!(" of shard {s}")).unwrap_or_default();
    // where the models ran, so a user sees a GPU run used the GPU (summary.json has it too)
    let on = s.runtime.as_ref().map(|r| format!(", models on {}", r.execution_provider)).unwrap_or_default();
    outln!(
        "{} episodes{shard} in {:.1} s ({:.1} episodes/s, {} threads{on}); results in {}",
        s.episodes_run,
        s.wall_seconds,
        s.episodes_per_second,
        s.threads,
        outcome.dir.display()
    );
    Ok(ExitStatus::Success)
}

use super::{ExitStatus, UsageError};
use crate::cli::RegressArgs;
use vln::results::{io::write_json, FormatVersion};
use vln::run::regress::{baseline_of_run, check_tolerance, compare, load_baseline, run_dir_of};

pub fn regress(args: RegressArgs) -> anyhow::Result<ExitStatus> {
    let tolerance = check_tolerance("--tolerance", args.tolerance).map_err(UsageError)?;
    let distance_tolerance = check_tolerance("--distance-tolerance", args.distance_tolerance).map_err(UsageError)?;
    let run_dir = run_dir_of(&args.run);
    // The run as a baseline: its summary and records, which must all be one run's.
    let run = baseline_of_run(&run_dir)?;
    if args.update {
        if let Some(dir) = args.baseline.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        }
        write_json(&args.baseline, &run)?;
        outln!("wrote baseline {} from {} (format {}, {} episodes)", args.baseline.display(), run_dir.display(), FormatVersion::CURRENT, run.success.len());
        return Ok(ExitStatus::Success);
    }
    let base = load_baseline(&args.baseline)?;
    let cmp = compare(&base, &run.summary, &run.success, tolerance, distance_tolerance);
    for f in &cmp.moved {
        outln!("MOVED    {} {}: baseline {:.4}, run {:.4}", f.row, f.metric, f.baseline, f.run);
    }
    for r in &cmp.missing_rows {
        outln!("MISSING  row {r}");
    }
    for (k, b, r) in &cmp.flipped {
        outln!("FLIPPED  episode {k}: success {b} -> {r}");
    }
    for k in &cmp.missing_episodes {
        outln!("MISSING  episode {k}: in the baseline, not scored in the run");
    }
    for k in &cmp.new_episodes {
        outln!("NEW      episode {k}: scored in the run, not in the baseline");
    }
    if cmp.passed() {
        outln!("regress: {} rows and {} episodes match {}", base.summary.rows.len(), base.success.len(), args.baseline.display());
        Ok(ExitStatus::Success)
    } else {
        outln!(
            "regress: FAILED against {}: {} metrics moved, {} rows missing, {} episodes flipped, {} missing, {} new",
            args.baseline.display(),
            cmp.moved.len(),
            cmp.missing_rows.len(),
            cmp.flipped.len(),
            cmp.missing_episodes.len(),
            cmp.new_episodes.len()
        );
        Ok(ExitStatus::Failure)
    }
}

use super::ExitStatus;
use crate::cli::ReportArgs;
use vln::report::{html, run_view};
use vln::results::io::write_atomic;
use vln::run::compare::compare_runs;

/// `vln report RUN`: the run's page, written atomically to `--out` or RUN/report.html.
pub fn report(args: ReportArgs) -> anyhow::Result<ExitStatus> {
    let started = std::time::Instant::now();
    let view = run_view::load_run(&args.run)?;
    let comparison = args.compare.as_deref().map(|other| compare_runs(&args.run, other)).transpose()?;
    let (page, stats) = html::render(&view, comparison.as_ref())?;
    let out = args.out.unwrap_or_else(|| args.run.join("report.html"));
    write_atomic(&out, page.as_bytes())?;
    let state = if view.complete() { "" } else { " (incomplete run)" };
    errln!(
        "wrote {}: {} episodes{state}, {} plots over {} scene maps, {:.1} MB, in {:.2} s",
        out.display(),
        stats.episodes,
        stats.plots,
        stats.scenes,
        page.len() as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    Ok(ExitStatus::Success)
}

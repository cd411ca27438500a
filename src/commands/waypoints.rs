use super::ExitStatus;
use crate::cli::WaypointsArgs;
use vln::run::waypoints::{markdown, run_waypoints, WaypointsOptions};
use vln::run::EvalConfig;

pub fn waypoints(args: WaypointsArgs) -> anyhow::Result<ExitStatus> {
    super::check_run_overrides(args.threads, args.limit)?;
    let cfg = EvalConfig::load(&args.config)?;
    let opts = WaypointsOptions { threads: args.threads, out: args.out, limit: args.limit };
    let (dir, report) = run_waypoints(&cfg, &opts)?;
    outln!("{}", markdown(&report));
    outln!("{} positions; results in {}", report.positions.len(), dir.display());
    Ok(ExitStatus::Success)
}

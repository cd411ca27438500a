use super::ExitStatus;
use crate::cli::ExportCommand;
use std::time::Instant;
use vln::run::export_foxglove::{export_run, ExportOptions};

/// `vln export foxglove RUN`: write the MCAP file, then what it holds.
pub fn export(cmd: ExportCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        ExportCommand::Foxglove { run, out, no_views } => {
            let start = Instant::now();
            let r = export_run(&run, out.as_deref(), ExportOptions { views: !no_views })?;
            for w in &r.warnings {
                errln!("warning: {w}");
            }
            let bytes = std::fs::metadata(&r.path).map(|m| m.len()).unwrap_or(0);
            outln!(
                "{} episodes{} ({} trajectory points, {} planning steps, {} views); {} messages, {:.1} MB in {:.1} s",
                r.episodes,
                if r.complete { String::new() } else { " of an unfinished run".into() },
                r.poses,
                r.planning_steps,
                r.views,
                r.messages.values().sum::<usize>(),
                bytes as f64 / 1e6,
                start.elapsed().as_secs_f64()
            );
            if r.skipped > 0 {
                outln!("left out {} excluded episodes (no trajectory)", r.skipped);
            }
            outln!("wrote {}", r.path.display());
            Ok(ExitStatus::Success)
        }
    }
}

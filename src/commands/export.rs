use super::{ExitStatus, UsageError};
use crate::cli::{ExportCommand, VlnceExportArgs};
use std::time::Instant;
use vln::format::episodes::EpisodeSet;
use vln::format::vlnce::{self, Layout};
use vln::run::export_foxglove::{export_run, ExportOptions};
use vln::run::export_vlnce::{export_vlnce, VlnceFormat};

/// `vln export foxglove|r2r-ce|rxr-ce|stats RUN` and `vln export episodes FILE`: write, then
/// say what was written.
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
        ExportCommand::R2rCe(args) => vlnce_export(args, VlnceFormat::R2r),
        ExportCommand::RxrCe(args) => vlnce_export(args, VlnceFormat::Rxr),
        ExportCommand::Stats(args) => vlnce_export(args, VlnceFormat::Stats),
        ExportCommand::Episodes { episodes, out, layout } => {
            let set = EpisodeSet::read(&episodes)?;
            let layout = match layout {
                Some(l) => Layout::parse(&l).ok_or_else(|| UsageError(format!("--layout `{l}`: expected r2r-ce or rxr-ce")))?,
                None => Layout::for_dataset(&set.info.dataset),
            };
            let (e, g) = layout.file_names(&set.info.split);
            let w = vlnce::write(&set, layout, &out.join(e), &out.join(g))?;
            outln!("{} episodes of {} / {} in the {} layout", set.episodes.len(), set.info.dataset, set.info.split, layout.name());
            outln!("wrote {}", w.episodes.display());
            outln!("wrote {}", w.gt.display());
            Ok(ExitStatus::Success)
        }
    }
}

fn vlnce_export(args: VlnceExportArgs, format: VlnceFormat) -> anyhow::Result<ExitStatus> {
    let r = export_vlnce(&args.run, format, args.out.as_deref(), args.split.as_deref())?;
    for w in &r.warnings {
        errln!("warning: {w}");
    }
    if !r.not_stopped.is_empty() {
        errln!("warning: {} episodes ended without STOP; RxR's format has no stop flag, so they read back (and score) as stopped at their last position", r.not_stopped.len());
    }
    if r.skipped > 0 {
        outln!("left out {} excluded episodes (no trajectory)", r.skipped);
    }
    for f in &r.files {
        outln!("{} / {}: {} episodes, wrote {}", f.dataset, f.split, f.episodes, f.path.display());
    }
    Ok(ExitStatus::Success)
}

use super::{ExitStatus, UsageError};
use crate::cli::ImportArgs;
use std::time::Instant;
use vln::format::validate::default_scenes_dir;
use vln::format::vlnce::Layout;
use vln::run::import_vlnce::{import as run_import, ImportOptions};

/// `vln import r2r-ce|rxr-ce FILE --out EPISODES.mcap`: read, check the scenes, write, and say
/// what was left out.
pub fn import(args: ImportArgs) -> anyhow::Result<ExitStatus> {
    let layout = Layout::parse(&args.layout).ok_or_else(|| UsageError(format!("layout `{}`: expected r2r-ce or rxr-ce", args.layout)))?;
    let scenes_dir = args.scenes.clone().unwrap_or_else(|| default_scenes_dir(&args.out));
    let opts = ImportOptions {
        layout,
        episodes: args.episodes,
        gt: args.gt,
        dataset: args.dataset,
        split: args.split,
        profile: args.profile,
        scenes_dir,
        languages: args.languages,
        skip_missing_scenes: args.skip_missing_scenes,
        out: args.out,
    };
    let start = Instant::now();
    let r = run_import(&opts)?;
    for (lang, n) in &r.filtered {
        outln!("left out {n} episodes in {lang} (not in --languages)");
    }
    if !r.skipped_scenes.is_empty() {
        outln!("skipped {} episodes of {} scenes without a capture in {}:", r.skipped_for_scenes(), r.skipped_scenes.len(), opts.scenes_dir.display());
        for m in &r.skipped_scenes {
            outln!("  {m}");
        }
    }
    if r.gt_unused > 0 {
        outln!("{}: {} entries belong to no episode of the file", r.gt.display(), r.gt_unused);
    }
    if r.non_finite > 0 {
        outln!("read {} Python NaN/Infinity values as null", r.non_finite);
    }
    outln!(
        "{} of {} episodes ({} / {}, {} scenes, languages {}){} in {:.2} s",
        r.info.episode_count,
        r.read,
        r.info.dataset,
        r.info.split,
        r.info.scenes.len(),
        r.info.languages.join(", "),
        if r.exported_by_vln { ", with the dataset info vln exported" } else { "" },
        start.elapsed().as_secs_f64()
    );
    outln!("wrote {}", r.path.display());
    Ok(ExitStatus::Success)
}

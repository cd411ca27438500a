use super::{ExitStatus, UsageError};
use crate::cli::MetricsArgs;
use vln::format::validate::default_scenes_dir;
use vln::metrics::{Convention, Scoring, SplReference};
use vln::report::{pct, Table, DASH};
use vln::run::rescore::rescore;

/// How many ids a message lists before it says "and N more".
const LIST: usize = 10;

fn listing(ids: &[String]) -> String {
    let shown: Vec<&str> = ids.iter().take(LIST).map(String::as_str).collect();
    if ids.len() > LIST {
        format!("{} and {} more", shown.join(", "), ids.len() - LIST)
    } else {
        shown.join(", ")
    }
}

pub fn metrics(args: MetricsArgs) -> anyhow::Result<ExitStatus> {
    let convention: Convention = args.convention.parse().map_err(|e| UsageError(format!("--convention: {e}")))?;
    let scenes = args.scenes.clone().unwrap_or_else(|| default_scenes_dir(&args.episodes));
    let spl_reference = match args.spl_reference.as_str() {
        "reset-distance" => SplReference::ResetDistance,
        "episode-info" => SplReference::EpisodeInfo,
        other => return Err(UsageError(format!("--spl-reference `{other}`: expected reset-distance or episode-info")).into()),
    };
    if !(args.success_distance.is_finite() && args.success_distance > 0.0) {
        return Err(UsageError(format!("--success-distance {}: must be a positive distance in metres", args.success_distance)).into());
    }
    let scoring = Scoring { convention, success_distance: args.success_distance, spl_reference };
    let r = rescore(&args.episodes, &scenes, &args.predictions, &scoring, 0, vln::metrics::aggregate::BOOTSTRAP_RESAMPLES)?;
    let mut t = Table::new(format!("{} ({} convention)", args.predictions.display(), convention), ["Split", "Episodes", "TL", "NE", "OSR", "SR", "SPL", "nDTW", "sDTW", "Collisions"]);
    for row in &r.rows {
        let s = &row.summary;
        let label = match &row.language {
            Some(l) => format!("{} {} ({l})", row.dataset, row.split),
            None => format!("{} {}", row.dataset, row.split),
        };
        let mut cells = vec![label, s.episodes.to_string()];
        if s.scored() {
            cells.extend([format!("{:.2}", s.tl), format!("{:.2}", s.ne), pct(s.osr), pct(s.sr), pct(s.spl), pct(s.ndtw), pct(s.sdtw)]);
            cells.push(s.collisions.map_or("n/a".into(), |c| format!("{c:.2}")));
        } else {
            cells.extend(std::iter::repeat_n(DASH.to_string(), 8));
        }
        t.push(cells);
    }
    if !r.missing.is_empty() {
        t.note(format!("{} episodes of {} have no prediction and are not scored: {}", r.missing.len(), args.episodes.display(), listing(&r.missing)));
    }
    if !r.unmatched.is_empty() {
        t.note(format!("{} predictions match no episode of {} (another split or dataset?): {}", r.unmatched.len(), args.episodes.display(), listing(&r.unmatched)));
    }
    t.note("Collisions: n/a, since a predictions file carries none.");
    outln!("{}", t.markdown());
    if let Some(out) = args.out {
        vln::results::io::write_json(&out, &r.rows)?;
    }
    if r.scored == 0 {
        anyhow::bail!("{}: no prediction matches an episode of {} ({} predictions, {} episodes)", args.predictions.display(), args.episodes.display(), r.unmatched.len(), r.missing.len());
    }
    Ok(ExitStatus::Success)
}

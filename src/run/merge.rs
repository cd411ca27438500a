//! `vln merge`: the shard folders of one run (`vln eval --shard i/n`) joined into the run folder
//! one process would have written: the same records in config order, the same summary rows
//! and tables. Everything is checked before anything is written: one identity (config, data,
//! models, vln version), shards 1..n each once, every episode of the config exactly once and
//! in its own shard.

use super::config::{ConfigError, EvalConfig};
use super::eval::{run_summary, select_episodes, utc_stamp, EvalError, RunOutcome};
use super::folder::{FolderError, RunFolder};
use crate::format::episodes::EpisodeSet;
use crate::results::inputs::{IfMissing, InputError, InputNote, InputReader};
use crate::results::{self, EpisodeKey, EpisodeRecord, ResultsError, RunManifest, RunSummary, Shard, EPISODES_FILE, MANIFEST_FILE, SUMMARY_FILE};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error("{}: not a run folder: {source}", dir.display())]
    NotARun { dir: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: the shard has not finished (no {SUMMARY_FILE}); continue it with `vln eval --config {} --shard {shard} --resume {}`", dir.display(), dir.join("config.toml").display(), dir.display())]
    Unfinished { dir: PathBuf, shard: String },
    #[error("{} and {} are not shards of one run; these differ:\n  {}", first.display(), other.display(), differences.join("\n  "))]
    Mismatch { first: PathBuf, other: PathBuf, differences: Vec<String> },
    #[error("{}: shard {shard}, but {} is a shard of {count}; merge the shards of one `--shard i/{count}` run", dir.display(), first.display())]
    ShardCount { dir: PathBuf, shard: Shard, first: PathBuf, count: usize },
    #[error("shard {shard} is given twice: {} and {}", a.display(), b.display())]
    ShardTwice { shard: Shard, a: PathBuf, b: PathBuf },
    #[error("shards missing from the merge: {}", missing.join(", "))]
    ShardsMissing { missing: Vec<String> },
    #[error("{}: episodes file {path} changed since the run (sha256 {found}, the run read {expected})", dir.display())]
    EpisodesChanged { dir: PathBuf, path: String, found: String, expected: String },
    #[error("{}: {count} episode(s) are not the run's, or not this shard's: {}", dir.display(), list(keys))]
    Foreign { dir: PathBuf, count: usize, keys: Vec<String> },
    #[error("{count} episode(s) are in more than one shard folder: {}", list(keys))]
    Duplicated { count: usize, keys: Vec<String> },
    #[error("{count} episode(s) of the run are in no shard folder: {}", list(keys))]
    Missing { count: usize, keys: Vec<String> },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Eval(#[from] Box<EvalError>),
    #[error(transparent)]
    Inputs(#[from] InputError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Folder(#[from] FolderError),
}

/// The first few keys of a list, and how many more.
fn list(keys: &[String]) -> String {
    const SHOWN: usize = 10;
    let mut s = keys.iter().take(SHOWN).cloned().collect::<Vec<_>>().join(", ");
    if keys.len() > SHOWN {
        s.push_str(&format!(" and {} more", keys.len() - SHOWN));
    }
    s
}

/// One shard folder, read and checked on its own.
struct ShardRun {
    dir: PathBuf,
    manifest: RunManifest,
    summary: RunSummary,
    shard: Shard,
}

fn read_shard(dir: &Path) -> Result<ShardRun, MergeError> {
    let manifest = results::io::load_manifest(dir).map_err(|source| MergeError::NotARun { dir: dir.to_path_buf(), source: Box::new(source) })?;
    let shard = manifest.shard.unwrap_or(Shard::WHOLE);
    let summary_path = dir.join(SUMMARY_FILE);
    if !summary_path.exists() {
        return Err(MergeError::Unfinished { dir: dir.to_path_buf(), shard: shard.to_string() });
    }
    let summary = results::io::load_summary(&summary_path)?;
    Ok(ShardRun { dir: dir.to_path_buf(), manifest, summary, shard })
}

/// Merge `dirs` into a new run folder under `out` (default: the config's output directory).
/// On any mismatch nothing is written.
pub fn merge_runs(dirs: &[PathBuf], out: Option<&Path>) -> Result<RunOutcome, MergeError> {
    let shards: Vec<ShardRun> = dirs.iter().map(|d| read_shard(d)).collect::<Result<_, _>>()?;
    let first = shards.first().ok_or(MergeError::ShardsMissing { missing: vec!["all (no run folders given)".into()] })?;

    // one run: identity (which holds the vln version) and shard count
    let mut by_index: BTreeMap<usize, &ShardRun> = BTreeMap::new();
    for s in &shards {
        if s.manifest.config_hash != first.manifest.config_hash || s.manifest.identity != first.manifest.identity {
            let mut differences = first.manifest.identity.differences(&s.manifest.identity);
            if differences.is_empty() {
                differences.push(format!("config_hash: {} vs {}", first.manifest.config_hash, s.manifest.config_hash));
            }
            // the identity's wording is resume's; here both sides are folders
            let differences = differences.into_iter().map(|d| d.replace("(run folder)", "(first)").replace("(this invocation)", "(second)")).collect();
            return Err(MergeError::Mismatch { first: first.dir.clone(), other: s.dir.clone(), differences });
        }
        if s.shard.count != first.shard.count {
            return Err(MergeError::ShardCount { dir: s.dir.clone(), shard: s.shard, first: first.dir.clone(), count: first.shard.count });
        }
        if let Some(other) = by_index.insert(s.shard.index, s) {
            return Err(MergeError::ShardTwice { shard: s.shard, a: other.dir.clone(), b: s.dir.clone() });
        }
    }
    let count = first.shard.count;
    let missing: Vec<String> = (1..=count).filter(|i| !by_index.contains_key(i)).map(|i| format!("{i}/{count}")).collect();
    if !missing.is_empty() {
        return Err(MergeError::ShardsMissing { missing });
    }

    // the episodes the config runs, from the files the run read (unchanged since)
    let cfg = EvalConfig::load(&first.dir.join("config.toml"))?;
    let reader = InputReader::new(&first.dir.join(MANIFEST_FILE), IfMissing::Fail);
    let mut notes = Vec::new();
    let read = reader.episodes(&first.manifest.identity.episodes_files, &mut notes)?;
    if let Some(InputNote::Changed { path, sha256, recorded, .. }) = notes.into_iter().next() {
        return Err(MergeError::EpisodesChanged { dir: first.dir.clone(), path: path.display().to_string(), found: sha256, expected: recorded });
    }
    let sets: Vec<(PathBuf, EpisodeSet, String)> = read
        .files
        .into_iter()
        .zip(&first.manifest.identity.episodes_files)
        .map(|(f, listed)| (f.path, EpisodeSet { info: f.info, episodes: f.episodes }, listed.sha256.clone()))
        .collect();
    let jobs = select_episodes(&cfg, &sets).map_err(Box::new)?;
    let order: BTreeMap<EpisodeKey, usize> = jobs.iter().map(|j| (j.key(), j.order)).collect();

    // every record in its own shard, none twice, none missing
    let hash = &first.manifest.config_hash;
    let mut seen: BTreeSet<EpisodeKey> = BTreeSet::new();
    let mut duplicated = Vec::new();
    let mut records: Vec<EpisodeRecord> = Vec::new();
    for s in &shards {
        let recs = results::io::read_records_checked(&s.dir.join(EPISODES_FILE), Some(hash))?;
        let foreign: Vec<String> = recs.iter().filter(|r| !order.contains_key(&r.key()) || !s.shard.contains(&r.dataset, &r.split, &r.episode_id)).map(EpisodeRecord::key_string).collect();
        if !foreign.is_empty() {
            return Err(MergeError::Foreign { dir: s.dir.clone(), count: foreign.len(), keys: foreign });
        }
        for r in recs {
            if seen.insert(r.key()) {
                records.push(r);
            } else {
                duplicated.push(r.key_string());
            }
        }
    }
    if !duplicated.is_empty() {
        return Err(MergeError::Duplicated { count: duplicated.len(), keys: duplicated });
    }
    let missing: Vec<String> = order.keys().filter(|k| !seen.contains(*k)).map(results::key_string).collect();
    if !missing.is_empty() {
        return Err(MergeError::Missing { count: missing.len(), keys: missing });
    }
    records.sort_by_key(|r| order[&r.key()]);

    // the merged folder: the whole run's manifest, records, summary and tables
    let mut manifest = first.manifest.clone();
    manifest.shard = None;
    manifest.created = jiff::Timestamp::now().to_string();
    let parent = out.map(Path::to_path_buf).unwrap_or_else(|| cfg.output.dir.clone());
    let folder = RunFolder::create(&parent, &format!("{}-{}", cfg.name, utc_stamp()), manifest)?;
    let dir = folder.dir.clone();
    std::fs::copy(first.dir.join("config.toml"), dir.join("config.toml")).map_err(ResultsError::io(&dir.join("config.toml")))?;
    let mut writer = results::RecordWriter::open(&dir.join(EPISODES_FILE))?;
    for r in &records {
        writer.append(r)?;
    }
    drop(writer);
    // agent_stats (timings, cache counters) describe a process: each shard's is kept
    let agent_stats = serde_json::json!({ "shards": shards.iter().map(|s| serde_json::json!({ "shard": s.shard.to_string(), "agent_stats": s.summary.agent_stats })).collect::<Vec<_>>() });
    let mut summary = run_summary(&cfg, &folder.manifest, &sets, &records, &first.summary.agent, agent_stats);
    let wall: f64 = shards.iter().map(|s| s.summary.wall_seconds).sum();
    summary.threads = first.summary.threads;
    summary.runtime = first.summary.runtime.clone();
    summary.wall_seconds = wall;
    summary.episodes_per_second = records.len() as f64 / wall.max(1e-9);
    summary.merged_from = by_index.values().map(|s| s.dir.display().to_string()).collect();
    results::io::write_json(&dir.join(SUMMARY_FILE), &summary)?;
    crate::report::write_run_tables(&dir, &summary)?;
    Ok(RunOutcome { dir, summary, records, feature_store: None })
}

//! A run in VLN-CE's result formats, one file per split (VLN-CE evaluates one split at a time):
//!
//! - R2R-CE's leaderboard predictions, `{episode_id: [{position, heading, stop}, ...]}`: the
//!   state after reset, then one per action, as VLN-CE's `BaseVLNCETrainer.inference` collects
//!   `VLNCEInferenceEnv.get_info` (`vlnce_baselines/common/base_il_trainer.py`,
//!   `vlnce_baselines/common/environments.py`); `stop` is `task.is_stop_called`, true only on
//!   the state after STOP.
//! - RxR-CE's JSON lines, `{"instruction_id", "path"}` sorted by instruction id, the path holding
//!   only the positions that changed (the same function's `rxr` format).
//! - `stats_ckpt`-style means with VLN-CE's measure names (`_eval_checkpoint` writes the mean
//!   of each measure in `vlnce_task.yaml`'s `MEASUREMENTS` order).
//!
//! `vln metrics` reads both prediction formats back (`run::rescore`).

use crate::env::EndReason;
use crate::format::vlnce::id_value;
use crate::results::inputs::{IfMissing, InputError, InputReader};
use crate::results::io::{self, ResultsError};
use crate::results::{self, EpisodeRecord};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the files go when `--out` is not given: `RUN/vlnce/`.
pub const DEFAULT_DIR: &str = "vlnce";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VlnceFormat {
    /// R2R-CE leaderboard JSON.
    R2r,
    /// RxR-CE JSON lines.
    Rxr,
    /// `stats_ckpt` means.
    Stats,
}

impl VlnceFormat {
    /// The file of one split.
    pub fn file_name(self, dataset: &str, split: &str) -> String {
        match self {
            VlnceFormat::R2r => format!("predictions_{dataset}_{split}.json"),
            VlnceFormat::Rxr => format!("predictions_{dataset}_{split}.jsonl"),
            VlnceFormat::Stats => format!("stats_{dataset}_{split}.json"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum VlnceExportError {
    #[error("{}: not a run folder (its run.json cannot be read)", dir.display())]
    NotARun { dir: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: the run's episode records cannot be read", path.display())]
    Records { path: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: no finished episode to export{}", path.display(), only.as_ref().map(|s| format!(" in split {s} (the run has {})", splits)).unwrap_or_default())]
    NoEpisodes { path: PathBuf, only: Option<String>, splits: String },
    #[error(transparent)]
    Inputs(#[from] InputError),
    #[error("{}: episode {key} is in none of the run's episodes files", records.display())]
    MissingEpisode { records: PathBuf, key: String },
    #[error("{}: instruction_id {id} is used by episodes {first} and {second}: RxR's predictions could not tell them apart", path.display())]
    SharedInstruction { path: PathBuf, id: String, first: String, second: String },
    #[error("{}: cannot be written", path.display())]
    Write { path: PathBuf, #[source] source: Box<ResultsError> },
}

/// One file written.
#[derive(Debug, Clone)]
pub struct WrittenFile {
    pub path: PathBuf,
    pub dataset: String,
    pub split: String,
    pub episodes: usize,
}

#[derive(Debug, Clone, Default)]
pub struct VlnceExport {
    pub files: Vec<WrittenFile>,
    /// Records without a trajectory (left out).
    pub skipped: usize,
    /// RxR lines of episodes that ended without STOP: the format has no stop flag, so they read
    /// back (and score on the leaderboard) as stopped at their last position.
    pub not_stopped: Vec<String>,
    pub warnings: Vec<String>,
}

/// One state of R2R-CE's predictions.
#[derive(Debug, Clone, Serialize)]
struct State {
    position: [f64; 3],
    heading: f64,
    stop: bool,
}

/// VLN-CE's stats file: the mean of each measure, in `MEASUREMENTS` order.
#[derive(Debug, Clone, Serialize)]
pub struct StatsCkpt {
    pub distance_to_goal: f64,
    pub success: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub path_length: f64,
    pub oracle_success: f64,
    pub steps_taken: f64,
}

fn stopped(r: &EpisodeRecord) -> bool {
    r.end_reason == Some(EndReason::Stopped)
}

/// Python's `json.dump(..., indent=n)` layout.
fn pretty(value: &impl Serialize, indent: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, serde_json::ser::PrettyFormatter::with_indent(indent));
    let _ = value.serialize(&mut ser);
    out.push(b'\n');
    out
}

/// Write the run's finished episodes in `format`, one file per split under `out` (default
/// `RUN/vlnce/`); `only` ("dataset/split") keeps one split.
pub fn export_vlnce(dir: &Path, format: VlnceFormat, out: Option<&Path>, only: Option<&str>) -> Result<VlnceExport, VlnceExportError> {
    let manifest = io::load_manifest(dir).map_err(|source| VlnceExportError::NotARun { dir: dir.to_path_buf(), source: Box::new(source) })?;
    let records_path = dir.join(results::EPISODES_FILE);
    let mut recs = io::read_records_checked(&records_path, Some(&manifest.config_hash)).map_err(|e| VlnceExportError::Records { path: records_path.clone(), source: Box::new(e) })?;
    recs.sort_by_key(|r| r.key());
    let mut report = VlnceExport::default();
    let mut groups: BTreeMap<(String, String), Vec<&EpisodeRecord>> = BTreeMap::new();
    for r in &recs {
        groups.entry((r.dataset.clone(), r.split.clone())).or_default().push(r);
    }
    let splits = groups.keys().map(|(d, s)| format!("{d}/{s}")).collect::<Vec<_>>().join(", ");
    if let Some(o) = only {
        groups.retain(|(d, s), _| format!("{d}/{s}") == o);
    }
    for v in groups.values_mut() {
        let before = v.len();
        v.retain(|r| !r.trajectory.is_empty());
        report.skipped += before - v.len();
    }
    groups.retain(|_, v| !v.is_empty());
    if groups.is_empty() {
        return Err(VlnceExportError::NoEpisodes { path: records_path, only: only.map(str::to_string), splits });
    }
    let out_dir = out.map(Path::to_path_buf).unwrap_or_else(|| dir.join(DEFAULT_DIR));
    let episodes = if format == VlnceFormat::Rxr {
        let run_json = dir.join(results::MANIFEST_FILE);
        let mut notes = Vec::new();
        let e = InputReader::new(&run_json, IfMissing::Fail).episodes(&manifest.identity.episodes_files, &mut notes)?;
        report.warnings.extend(notes.iter().map(|n| format!("{n}; the instruction ids are read from it as it is now")));
        Some(e)
    } else {
        None
    };
    let (seed, resamples) = results::bootstrap_settings(&manifest.config);
    for ((dataset, split), recs) in &groups {
        let path = out_dir.join(format.file_name(dataset, split));
        let bytes = match format {
            VlnceFormat::R2r => {
                let preds: BTreeMap<&str, Vec<State>> = recs
                    .iter()
                    .map(|r| {
                        let n = r.trajectory.len();
                        let states = r.trajectory.iter().enumerate().map(|(i, &p)| State { position: p, heading: r.headings.get(i).copied().unwrap_or(0.0), stop: i + 1 == n && stopped(r) }).collect();
                        (r.episode_id.as_str(), states)
                    })
                    .collect();
                pretty(&preds, b"  ")
            }
            VlnceFormat::Rxr => {
                let episodes = episodes.as_ref().expect("read for rxr");
                let mut lines: Vec<(String, Value)> = Vec::new();
                let mut by_instruction: BTreeMap<String, String> = BTreeMap::new();
                for r in recs {
                    let (ep, _) = episodes.get(&r.key()).ok_or_else(|| VlnceExportError::MissingEpisode { records: records_path.clone(), key: r.key_string() })?;
                    let iid = ep.instruction.instruction_id.clone();
                    if let Some(first) = by_instruction.insert(iid.clone(), r.episode_id.clone()) {
                        return Err(VlnceExportError::SharedInstruction { path: records_path.clone(), id: iid, first, second: r.episode_id.clone() });
                    }
                    if !stopped(r) {
                        report.not_stopped.push(r.key_string());
                    }
                    let mut path: Vec<[f64; 3]> = Vec::new();
                    for &p in &r.trajectory {
                        if path.last() != Some(&p) {
                            path.push(p);
                        }
                    }
                    lines.push((iid.clone(), serde_json::json!({"instruction_id": id_value(&iid), "path": path})));
                }
                // VLN-CE sorts by the integer id; ids that are not integers follow, by text.
                lines.sort_by(|a, b| (a.0.parse::<u64>().ok().map_or(1, |_| 0), a.0.parse::<u64>().unwrap_or(0), &a.0).cmp(&(b.0.parse::<u64>().ok().map_or(1, |_| 0), b.0.parse::<u64>().unwrap_or(0), &b.0)));
                let mut text = String::new();
                for (_, v) in &lines {
                    text.push_str(&v.to_string());
                    text.push('\n');
                }
                text.into_bytes()
            }
            VlnceFormat::Stats => {
                let owned: Vec<EpisodeRecord> = recs.iter().map(|r| (*r).clone()).collect();
                let rows = results::summarize(&owned, seed, resamples);
                let s = &rows.iter().find(|r| r.language.is_none()).expect("one row per split").summary;
                pretty(&StatsCkpt { distance_to_goal: s.ne, success: s.sr, spl: s.spl, ndtw: s.ndtw, path_length: s.tl, oracle_success: s.osr, steps_taken: s.steps }, b"    ")
            }
        };
        std::fs::create_dir_all(&out_dir).map_err(|e| VlnceExportError::Write { path: path.clone(), source: Box::new(ResultsError::Io { path: out_dir.clone(), source: e }) })?;
        io::write_atomic(&path, &bytes).map_err(|e| VlnceExportError::Write { path: path.clone(), source: Box::new(e) })?;
        report.files.push(WrittenFile { path, dataset: dataset.clone(), split: split.clone(), episodes: recs.len() });
    }
    Ok(report)
}

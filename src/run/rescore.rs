//! `vln metrics`: score trajectories made elsewhere (a Habitat run's VLN-CE predictions, or
//! vln's own JSON lines) against an episodes file, under any metric convention.
//!
//! Predictions are matched to episodes by what identifies an episode: vln's records carry
//! (dataset, split, episode id), so another split's records never score against this file;
//! VLN-CE's leaderboard files are per split and keyed by episode id alone, RxR-CE's JSON lines
//! by instruction id (`vln export r2r-ce` and `vln export rxr-ce` write both, see
//! `run::export_vlnce`).

use super::eval::EvalError;
use crate::format::capture::SceneCapture;
use crate::format::episodes::EpisodeSet;
use crate::format::validate::capture_for;
use crate::format::FormatError;
use crate::metrics::{score_episode, EpisodeTrace, MetricsError, Scoring};
use crate::nav::geodesic::DistanceField;
use crate::results::{self, EpisodeRecord, SummaryRow};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum PredictionsError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: holds no predictions", path.display())]
    Empty { path: PathBuf },
    #[error("{}: neither VLN-CE prediction JSON ({json}), RxR-CE prediction lines ({rxr}) nor vln JSON lines ({jsonl})", path.display())]
    Unreadable { path: PathBuf, json: String, rxr: String, jsonl: String },
    #[error("{}: episode {episode}: {reason}", path.display())]
    Bad { path: PathBuf, episode: String, reason: String },
}

/// One step of VLN-CE's leaderboard prediction format.
#[derive(Debug, Clone, Deserialize)]
pub struct PredictedStep {
    pub position: [f64; 3],
    #[serde(default)]
    pub heading: f64,
    #[serde(default)]
    pub stop: bool,
}

/// Predicted trajectories, keyed as their format identifies episodes.
pub enum Predictions {
    /// VLN-CE's `{episode_id: [{position, heading, stop}, ...]}`: one split, ids only.
    VlnCe(BTreeMap<String, EpisodeTrace>),
    /// vln's records: keyed by "dataset/split/episode_id".
    Vln(BTreeMap<String, EpisodeTrace>),
    /// RxR-CE's `{"instruction_id", "path"}` lines: keyed by instruction id. The format has no
    /// stop flag and keeps only the positions that changed: a path is read as ending in STOP
    /// (as the RxR-Habitat leaderboard scores it), its steps as its moves.
    Rxr(BTreeMap<String, EpisodeTrace>),
}

/// One line of RxR-CE's predictions.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RxrLine {
    instruction_id: serde_json::Value,
    path: Vec<[f64; 3]>,
}

fn rxr_lines(text: &str) -> Result<BTreeMap<String, EpisodeTrace>, String> {
    let mut out = BTreeMap::new();
    for (k, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let l: RxrLine = serde_json::from_str(line).map_err(|e| format!("line {}: {e}", k + 1))?;
        let id = match &l.instruction_id {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Number(n) if n.is_u64() || n.is_i64() => n.to_string(),
            other => return Err(format!("line {}: instruction_id {other} is neither an integer nor a string", k + 1)),
        };
        let trace = EpisodeTrace { steps: l.path.len().saturating_sub(1), positions: l.path, stop_called: true, collisions: None, snap_distances: Vec::new() };
        if out.insert(id.clone(), trace).is_some() {
            return Err(format!("line {}: instruction_id {id} has a path already", k + 1));
        }
    }
    Ok(out)
}

impl Predictions {
    pub fn len(&self) -> usize {
        match self {
            Predictions::VlnCe(m) | Predictions::Vln(m) | Predictions::Rxr(m) => m.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn key(&self, dataset: &str, split: &str, ep: &crate::format::episodes::Episode) -> String {
        match self {
            Predictions::VlnCe(_) => ep.episode_id.clone(),
            Predictions::Vln(_) => format!("{dataset}/{split}/{}", ep.episode_id),
            Predictions::Rxr(_) => ep.instruction.instruction_id.clone(),
        }
    }

    fn map(&self) -> &BTreeMap<String, EpisodeTrace> {
        match self {
            Predictions::VlnCe(m) | Predictions::Vln(m) | Predictions::Rxr(m) => m,
        }
    }
}

fn vlnce_trace(steps: &[PredictedStep]) -> EpisodeTrace {
    EpisodeTrace {
        positions: steps.iter().map(|s| s.position).collect(),
        stop_called: steps.last().is_some_and(|s| s.stop),
        steps: steps.len().saturating_sub(1),
        collisions: None,
        snap_distances: Vec::new(),
    }
}

fn record_trace(r: EpisodeRecord) -> EpisodeTrace {
    EpisodeTrace {
        stop_called: r.actions.last() == Some(&crate::env::Action::Stop),
        steps: r.actions.len(),
        // A record keeps its metrics under its own convention, not the raw count.
        collisions: None,
        snap_distances: Vec::new(),
        positions: r.trajectory,
    }
}

/// Read a predictions file in either supported format. An empty file, or one in neither
/// format, is an error.
pub fn read_predictions(path: &Path) -> Result<Predictions, PredictionsError> {
    let text = std::fs::read_to_string(path).map_err(|source| PredictionsError::Io { path: path.to_path_buf(), source })?;
    if text.trim().is_empty() {
        return Err(PredictionsError::Empty { path: path.to_path_buf() });
    }
    let json_err = match serde_json::from_str::<BTreeMap<String, Vec<PredictedStep>>>(&text) {
        Ok(preds) => {
            if preds.is_empty() {
                return Err(PredictionsError::Empty { path: path.to_path_buf() });
            }
            return Ok(Predictions::VlnCe(preds.iter().map(|(id, steps)| (id.clone(), vlnce_trace(steps))).collect()));
        }
        Err(e) => e.to_string(),
    };
    let rxr_err = match rxr_lines(&text) {
        Ok(m) => return Ok(Predictions::Rxr(m)),
        Err(e) => e,
    };
    match results::io::read_records(path) {
        Ok(recs) if recs.is_empty() => Err(PredictionsError::Empty { path: path.to_path_buf() }),
        Ok(recs) => Ok(Predictions::Vln(recs.into_iter().map(|r| (r.key_string(), record_trace(r))).collect())),
        Err(e) => Err(PredictionsError::Unreadable { path: path.to_path_buf(), json: json_err, rxr: rxr_err, jsonl: e.to_string() }),
    }
}

/// What re-scoring found.
pub struct Rescored {
    pub rows: Vec<SummaryRow>,
    /// The scored episodes, in the episodes file's order.
    pub records: Vec<EpisodeRecord>,
    pub scored: usize,
    /// Episodes of the file without a prediction (not scored).
    pub missing: Vec<String>,
    /// Predictions that match no episode of the file (another split or dataset, or a typo).
    pub unmatched: Vec<String>,
}

/// Score predictions; episodes without a prediction and predictions without an episode are
/// reported, not invented.
pub fn rescore(episodes_path: &Path, scenes_dir: &Path, predictions: &Path, scoring: &Scoring, seed: u64, resamples: usize) -> Result<Rescored, EvalError> {
    let set = EpisodeSet::read(episodes_path)?;
    let preds = read_predictions(predictions).map_err(|e| EvalError::Episodes { path: predictions.to_path_buf(), reason: e.to_string() })?;
    let mut captures: BTreeMap<String, SceneCapture> = BTreeMap::new();
    let mut records = Vec::new();
    let mut missing = Vec::new();
    let mut matched = std::collections::BTreeSet::new();
    for ep in &set.episodes {
        let key = preds.key(&set.info.dataset, &set.info.split, ep);
        let Some(trace) = preds.map().get(&key) else {
            missing.push(ep.episode_id.clone());
            continue;
        };
        matched.insert(key);
        if !captures.contains_key(&ep.scene_id) {
            let p = capture_for(scenes_dir, &ep.scene_id, &set.info.profile.name);
            captures.insert(ep.scene_id.clone(), SceneCapture::open(&p)?);
        }
        let cap = &captures[&ep.scene_id];
        cap.check_serves(episodes_path, &ep.episode_id, &ep.scene_id, &set.info.profile)?;
        let goal = ep.goal().ok_or_else(|| EvalError::Metrics { episode: ep.episode_id.clone(), source: MetricsError::NoGoal { episode_id: ep.episode_id.clone() } })?;
        let map = cap.navmap_at(goal.position).ok_or_else(|| EvalError::NoMap { scene: ep.scene_id.clone() })?;
        let mut rec = EpisodeRecord::new("rescored", &set.info.dataset, &set.info.split, ep);
        rec.trajectory = trace.positions.clone();
        let field = DistanceField::from_goal(map, goal.position).map_err(|e| FormatError::bad(episodes_path, format!("episode {}", ep.episode_id), format!("goal: {e}")))?;
        match score_episode(trace, ep, &field, scoring) {
            Ok(m) => rec.metrics = Some(m),
            Err(MetricsError::UnreachableGoal { .. }) => rec.excluded = Some("goal unreachable from the start".into()),
            Err(e) => return Err(EvalError::Episodes { path: predictions.to_path_buf(), reason: format!("episode {}: {e}", ep.episode_id) }),
        }
        records.push(rec);
    }
    let unmatched: Vec<String> = preds.map().keys().filter(|k| !matched.contains(*k)).cloned().collect();
    Ok(Rescored { rows: results::summarize(&records, seed, resamples), scored: records.len(), records, missing, unmatched })
}

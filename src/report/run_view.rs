//! A run folder as `vln report` sees it: its manifest, its records, its summary (or one made
//! from the records of an unfinished run), and, for the plots, each episode as its episodes
//! file gives it and each scene's navigability maps from its capture.
//!
//! Inputs the run read but that are gone or changed since do not stop a report: the tables
//! need only the run folder, so a missing episodes file or capture becomes a note on the page
//! (and plots without that layer). A file that is there but damaged is an error.

use crate::env::Action;
use crate::format::capture::SceneCapture;
use crate::format::episodes::{Episode, EpisodeSet};
use crate::format::FormatError;
use crate::geometry::Point3;
use crate::nav::NavMap;
use crate::results::{self, io, EpisodeKey, EpisodeRecord, ResultsError, RunManifest, RunSummary, SummaryRow};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Plot(#[from] super::plots::PlotError),
}

/// One scene's navigability maps (a map per floor).
pub struct SceneMaps {
    pub navmaps: Vec<NavMap>,
}

impl SceneMaps {
    /// The floor `p` stands on (nearest floor height), and its index.
    pub fn floor_at(&self, p: Point3) -> Option<(usize, &NavMap)> {
        self.navmaps.iter().enumerate().min_by(|a, b| (a.1.floor_y - p[1]).abs().total_cmp(&(b.1.floor_y - p[1]).abs()))
    }
}

pub struct RunView {
    pub dir: PathBuf,
    pub manifest: RunManifest,
    /// None for an unfinished run.
    pub summary: Option<RunSummary>,
    /// The summary's rows, or for an unfinished run rows made from its records.
    pub rows: Vec<SummaryRow>,
    pub records: Vec<EpisodeRecord>,
    /// Episodes the run's config selects (its files, `ids` and `limit`), when its files could
    /// be read: more than `records.len()` for an unfinished run.
    pub planned: Option<usize>,
    pub episodes: BTreeMap<EpisodeKey, Episode>,
    /// The forward step of each (dataset, split)'s sensor profile, for finding collisions.
    pub forward_step: BTreeMap<(String, String), f64>,
    /// By scene id.
    pub scenes: BTreeMap<String, SceneMaps>,
    /// What the page must say about inputs that are missing or changed.
    pub notes: Vec<String>,
}

impl RunView {
    pub fn complete(&self) -> bool {
        self.summary.is_some()
    }
}

/// Reads a run folder, its episodes files and its captures.
pub fn load_run(dir: &Path) -> Result<RunView, ReportError> {
    let manifest = io::load_manifest(dir)?;
    let mut records = io::read_records_checked(&dir.join(results::EPISODES_FILE), Some(&manifest.config_hash))?;
    // Shown by split, then episode id in numeric order where ids are numbers (VLN-CE's are).
    records.sort_by_cached_key(|r| (r.dataset.clone(), r.split.clone(), r.episode_id.parse::<u64>().unwrap_or(u64::MAX), r.episode_id.clone()));
    let summary_path = dir.join(results::SUMMARY_FILE);
    let summary = if summary_path.is_file() { Some(io::load_summary(&summary_path)?) } else { None };
    let rows = match &summary {
        Some(s) => s.rows.clone(),
        None => {
            let (seed, resamples) = results::bootstrap_settings(&manifest.config);
            results::summarize(&records, seed, resamples)
        }
    };
    let mut notes = Vec::new();
    let mut episodes = BTreeMap::new();
    let mut forward_step = BTreeMap::new();
    let mut planned = Some(0usize);
    let selection = &manifest.config["episodes"];
    let ids: Vec<&str> = selection.get("ids").and_then(|v| v.as_array()).map(|a| a.iter().filter_map(|s| s.as_str()).collect()).unwrap_or_default();
    let limit = selection.get("limit").and_then(|v| v.as_u64()).map_or(usize::MAX, |l| l as usize);
    for file in &manifest.identity.episodes_files {
        let path = PathBuf::from(&file.path);
        if !path.is_file() {
            notes.push(format!("episodes file {} is not there: its episodes are plotted without reference path and goal", file.path));
            planned = None;
            continue;
        }
        let (set, digest) = EpisodeSet::read_with_digest(&path)?;
        if digest != file.sha256 {
            notes.push(format!("episodes file {} has changed since the run (sha256 {digest}, the run read {}): reference paths are today's", file.path, file.sha256));
        }
        forward_step.insert((set.info.dataset.clone(), set.info.split.clone()), set.info.profile.forward_step);
        let chosen = set.episodes.iter().filter(|e| ids.is_empty() || ids.contains(&e.episode_id.as_str())).take(limit).count();
        planned = planned.map(|n| n + chosen);
        for ep in set.episodes {
            episodes.insert((set.info.dataset.clone(), set.info.split.clone(), ep.episode_id.clone()), ep);
        }
    }
    let mut scenes = BTreeMap::new();
    for file in &manifest.identity.captures {
        let path = PathBuf::from(&file.path);
        if !path.is_file() {
            notes.push(format!("scene capture {} is not there: its episodes are plotted without the navigability map", file.path));
            continue;
        }
        let capture = SceneCapture::open(&path)?;
        if capture.digest() != file.sha256 {
            notes.push(format!("scene capture {} has changed since the run (sha256 {}, the run read {})", file.path, capture.digest(), file.sha256));
        }
        scenes.insert(capture.scene_id().to_string(), SceneMaps { navmaps: capture.header.navmaps.clone() });
    }
    Ok(RunView { dir: dir.to_path_buf(), manifest, summary, rows, records, planned, episodes, forward_step, scenes, notes })
}

/// The positions where a MOVE_FORWARD moved the agent less than a full step: where it ran
/// into something (the replay environment's collision rule, seen from the trajectory).
pub fn collision_points(rec: &EpisodeRecord, forward_step: f64) -> Vec<Point3> {
    let mut out = Vec::new();
    for (i, a) in rec.actions.iter().enumerate() {
        let (Some(p), Some(q)) = (rec.trajectory.get(i), rec.trajectory.get(i + 1)) else { break };
        if *a == Action::MoveForward && ((q[0] - p[0]).hypot(q[2] - p[2])) < forward_step - 1e-6 {
            out.push(*q);
        }
    }
    out
}

/// The graph of a graph agent's trace (ETPNav and the pipelines on it) at its last planning
/// step; None for agents whose trace has no graph.
pub fn last_graph(agent: &serde_json::Value) -> Option<super::plots::GraphLayer> {
    let step = agent.get("steps")?.as_array()?.last()?;
    let point = |v: &serde_json::Value| -> Option<Point3> {
        let a = v.as_array()?;
        Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?, a.get(2)?.as_f64()?])
    };
    let nodes: Vec<Point3> = step.get("nodes")?.as_array()?.iter().filter_map(point).collect();
    let ghosts = step
        .get("ghosts")
        .and_then(|g| g.as_array())
        .map(|g| {
            g.iter()
                .filter_map(|g| {
                    let fronts = g.get("fronts")?.as_array()?.iter().filter_map(|f| f.as_u64().map(|f| f as usize)).collect();
                    Some((point(g.get("position")?)?, fronts))
                })
                .collect()
        })
        .unwrap_or_default();
    let edges = step
        .get("edges")
        .and_then(|e| e.as_array())
        .map(|e| e.iter().filter_map(|e| Some((e.get(0)?.as_u64()? as usize, e.get(1)?.as_u64()? as usize))).collect())
        .unwrap_or_default();
    Some(super::plots::GraphLayer { nodes, ghosts, edges })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_forward_step_is_a_collision() {
        let mut rec: EpisodeRecord = serde_json::from_value(serde_json::json!({
            "format_version": "1.1", "config_hash": "h", "dataset": "d", "split": "s", "episode_id": "1",
            "scene_id": "x", "language": "en-US", "metrics": null, "excluded": null, "end_reason": null,
            "trajectory": [[0.0, 0.0, 0.0], [0.0, 0.0, -0.25], [0.0, 0.0, -0.25], [0.0, 0.0, -0.35], [0.0, 0.0, -0.35]],
            "headings": [], "actions": ["MOVE_FORWARD", "TURN_LEFT", "MOVE_FORWARD", "STOP"]
        }))
        .unwrap();
        assert_eq!(collision_points(&rec, 0.25), vec![[0.0, 0.0, -0.35]]);
        rec.actions.clear();
        assert!(collision_points(&rec, 0.25).is_empty());
    }

    #[test]
    fn the_last_planning_steps_graph() {
        let trace = serde_json::json!({"steps": [
            {"nodes": [[0.0, 0.0, 0.0]], "ghosts": [], "edges": []},
            {"nodes": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "ghosts": [{"id": 3, "position": [2.0, 0.0, 0.0], "fronts": [1]}], "edges": [[0, 1, 1.0]]}
        ]});
        let g = last_graph(&trace).unwrap();
        assert_eq!(g.nodes.len(), 2);
        assert_eq!(g.ghosts, vec![([2.0, 0.0, 0.0], vec![1])]);
        assert_eq!(g.edges, vec![(0, 1)]);
        assert!(last_graph(&serde_json::Value::Null).is_none());
        assert!(last_graph(&serde_json::json!({"steps": []})).is_none());
    }
}

//! A run folder as `vln report` sees it: its manifest, its records, its summary (or one made
//! from the records of an unfinished run), and, for the plots, each episode as its episodes
//! file gives it, each scene's navigability maps from its capture, and each graph agent's
//! graph at its last planning step.
//!
//! Inputs the run read but that are gone or changed since do not stop a report: the tables
//! need only the run folder, so a missing episodes file or capture becomes a note on the page
//! (and plots without that layer). A file that is there but damaged is an error, and so is a
//! record whose agent trace is malformed (the record is the run's own output: a damaged one
//! is not a stale input).

use crate::agents::etpnav::trace::{EpisodeTrace, TraceError};
use crate::env::Action;
use crate::format::episodes::Episode;
use crate::format::FormatError;
use crate::geometry::Point3;
use crate::nav::NavMap;
use crate::results::inputs::{IfMissing, InputError, InputKind, InputNote, InputReader, RunEpisodes};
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
    Inputs(#[from] InputError),
    #[error("{}: episode {key}: its agent trace cannot be drawn", records.display())]
    Trace { records: PathBuf, key: String, #[source] source: TraceError },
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
    /// The graph at each record's last planning step (by index into `records`); None for
    /// agents without a graph.
    pub graphs: Vec<Option<super::plots::GraphLayer>>,
    /// Episodes the run's config selects (its files, `ids` and `limit`), when its files could
    /// be read: more than `records.len()` for an unfinished run.
    pub planned: Option<usize>,
    /// The episodes files that are there.
    pub episodes: RunEpisodes,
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

    /// The episode of a record, when its episodes file is there.
    pub fn episode(&self, key: &EpisodeKey) -> Option<&Episode> {
        self.episodes.get(key).map(|(e, _)| e)
    }
}

/// What a missing or changed input means for the page.
fn note_text(note: &InputNote) -> String {
    let means = match (note, note.kind()) {
        (InputNote::Missing { .. }, InputKind::EpisodesFile) => "its episodes are plotted without reference path and goal",
        (InputNote::Missing { .. }, InputKind::Capture) => "its episodes are plotted without the navigability map",
        (InputNote::Changed { .. }, InputKind::EpisodesFile) => "reference paths and goals are today's",
        (InputNote::Changed { .. }, InputKind::Capture) => "navigability maps are today's",
    };
    format!("{note}: {means}")
}

/// Reads a run folder, its episodes files and its captures.
pub fn load_run(dir: &Path) -> Result<RunView, ReportError> {
    let manifest = io::load_manifest(dir)?;
    let records_path = dir.join(results::EPISODES_FILE);
    let mut records = io::read_records_checked(&records_path, Some(&manifest.config_hash))?;
    // Shown by split, then episode id in numeric order where ids are numbers (VLN-CE's are).
    records.sort_by_cached_key(|r| (r.dataset.clone(), r.split.clone(), r.episode_id.parse::<u64>().unwrap_or(u64::MAX), r.episode_id.clone()));
    let graphs = records
        .iter()
        .map(|r| {
            let trace = EpisodeTrace::read(&r.agent).map_err(|source| ReportError::Trace { records: records_path.clone(), key: r.key_string(), source })?;
            Ok(trace.as_ref().and_then(last_graph))
        })
        .collect::<Result<Vec<_>, ReportError>>()?;
    let summary_path = dir.join(results::SUMMARY_FILE);
    let summary = if summary_path.is_file() { Some(io::load_summary(&summary_path)?) } else { None };
    let rows = match &summary {
        Some(s) => s.rows.clone(),
        None => {
            let (seed, resamples) = results::bootstrap_settings(&manifest.config);
            results::summarize(&records, seed, resamples)
        }
    };
    // Missing inputs are notes: the tables need only the run folder.
    let reader = InputReader::new(&dir.join(results::MANIFEST_FILE), IfMissing::Note);
    let mut notes = Vec::new();
    let listed = &manifest.identity.episodes_files;
    let episodes = reader.episodes(listed, &mut notes)?;
    let selection = &manifest.config["episodes"];
    let ids: Vec<&str> = selection.get("ids").and_then(|v| v.as_array()).map(|a| a.iter().filter_map(|s| s.as_str()).collect()).unwrap_or_default();
    let limit = selection.get("limit").and_then(|v| v.as_u64()).map_or(usize::MAX, |l| l as usize);
    let mut forward_step = BTreeMap::new();
    let mut chosen = 0;
    for file in &episodes.files {
        forward_step.insert((file.info.dataset.clone(), file.info.split.clone()), file.info.profile.forward_step);
        chosen += file.episodes.iter().filter(|e| ids.is_empty() || ids.contains(&e.episode_id.as_str())).take(limit).count();
    }
    let planned = (episodes.files.len() == listed.len()).then_some(chosen);
    let mut scenes = BTreeMap::new();
    for file in &manifest.identity.captures {
        // Only the maps are kept: a capture is read whole, and a run can list many.
        if let Some(capture) = reader.capture(file, &mut notes)? {
            scenes.insert(capture.scene_id().to_string(), SceneMaps { navmaps: capture.header.navmaps.clone() });
        }
    }
    let notes = notes.iter().map(note_text).collect();
    Ok(RunView { dir: dir.to_path_buf(), manifest, summary, rows, records, graphs, planned, episodes, forward_step, scenes, notes })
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
/// step; None for a trace without steps or whose last step has no graph (map-less agents).
pub fn last_graph(trace: &EpisodeTrace) -> Option<super::plots::GraphLayer> {
    let step = trace.steps.last().filter(|s| !s.nodes.is_empty())?;
    Some(super::plots::GraphLayer {
        nodes: step.nodes.clone(),
        ghosts: step.ghosts.iter().map(|g| (g.position, g.fronts.clone())).collect(),
        edges: step.edges.iter().map(|&(a, b, _)| (a, b)).collect(),
    })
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
        let read = |v: serde_json::Value| EpisodeTrace::read(&v).unwrap().unwrap();
        let trace = read(serde_json::json!({"steps": [
            {"position": [0.0, 0.0, 0.0], "heading": 0.0, "nodes": [[0.0, 0.0, 0.0]], "ghosts": [], "edges": []},
            {"position": [1.0, 0.0, 0.0], "heading": 0.0, "nodes": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "ghosts": [{"id": 3, "position": [2.0, 0.0, 0.0], "fronts": [1]}], "edges": [[0, 1, 1.0]]}
        ]}));
        let g = last_graph(&trace).unwrap();
        assert_eq!(g.nodes.len(), 2);
        assert_eq!(g.ghosts, vec![([2.0, 0.0, 0.0], vec![1])]);
        assert_eq!(g.edges, vec![(0, 1)]);
        assert!(last_graph(&read(serde_json::json!({"steps": []}))).is_none());
        // a map-less agent's steps: no graph to draw
        assert!(last_graph(&read(serde_json::json!({"steps": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "actions": 2}]}))).is_none());
    }
}

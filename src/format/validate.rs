//! `vln episodes validate`: every check a file can fail, each reported with the file, the
//! record and the problem.

use super::capture::SceneCapture;
use super::episodes::EpisodeSet;
use super::FormatError;
use crate::geometry::Point3;
use crate::synth::plan::capture_file_name;
use std::path::{Path, PathBuf};

/// What an MCAP file is, from its header profile.
pub enum FileKind {
    Capture,
    Episodes,
}

pub fn file_kind(path: &Path) -> Result<FileKind, FormatError> {
    let file = super::mcap_io::McapIn::open(path)?;
    if file.topic_id(super::channels::SCENE_METADATA).is_some() {
        Ok(FileKind::Capture)
    } else if file.topic_id(super::channels::DATASET_INFO).is_some() {
        Ok(FileKind::Episodes)
    } else {
        Err(FormatError::MissingChannel { path: path.to_path_buf(), topic: format!("{} or {}", super::channels::SCENE_METADATA, super::channels::DATASET_INFO) })
    }
}

/// Where an episodes file's scene captures live by default: `<dataset dir>/../scenes`.
pub fn default_scenes_dir(episodes_file: &Path) -> PathBuf {
    episodes_file.parent().and_then(Path::parent).unwrap_or(Path::new(".")).join("scenes")
}

/// A scene's capture under a sensor profile: `<scenes_dir>/<scene_id>.<profile>.mcap`. Files
/// are named by profile, not dataset, so datasets with equal sensors (Robo-VLN and R2R-CE)
/// share captures; the bundled datasets name their profiles (`r2r-ce`, `rxr-ce`).
pub fn capture_for(scenes_dir: &Path, scene_id: &str, profile: &str) -> PathBuf {
    scenes_dir.join(capture_file_name(scene_id, profile))
}

/// Decode every lattice node's observations and check their sizes.
pub fn validate_capture(capture: &SceneCapture) -> Result<usize, FormatError> {
    let lattice = &capture.header.lattice;
    for (k, node) in lattice.nodes.iter().enumerate() {
        let map = capture.navmap_at(node.position);
        if !map.is_some_and(|m| m.is_navigable(node.position)) {
            return Err(FormatError::bad(capture.path(), format!("lattice node {k}"), format!("position {:?} is not navigable", node.position)));
        }
        capture.cube(k)?;
    }
    // Edges naming missing viewpoints are refused when the capture is opened.
    for (k, vp) in capture.header.graph.viewpoints.iter().enumerate() {
        if !capture.navmap_at(vp.position).is_some_and(|m| m.is_navigable(vp.position)) {
            return Err(FormatError::bad(capture.path(), format!("viewpoint {k} ({})", vp.id), "not navigable"));
        }
    }
    Ok(lattice.nodes.len())
}

fn check_point(capture: &SceneCapture, path: &Path, record: &str, what: &str, p: Point3) -> Result<(), FormatError> {
    if !p.iter().all(|v| v.is_finite()) {
        return Err(FormatError::bad(path, record, format!("{what} {p:?} is not finite")));
    }
    if !capture.navmap_at(p).is_some_and(|m| m.is_navigable(p)) {
        return Err(FormatError::bad(path, record, format!("{what} {p:?} is not on the navigable area of scene {}", capture.scene_id())));
    }
    Ok(())
}

/// Check an episodes file against its scene captures. Returns (episodes, scenes) checked.
pub fn validate_episodes(path: &Path, scenes_dir: &Path, decode_observations: bool) -> Result<(usize, usize), FormatError> {
    let set = EpisodeSet::read(path)?;
    let mut captures: std::collections::BTreeMap<String, SceneCapture> = Default::default();
    for ep in &set.episodes {
        let record = format!("episode {}", ep.episode_id);
        if !captures.contains_key(&ep.scene_id) {
            let cpath = capture_for(scenes_dir, &ep.scene_id, &set.info.profile.name);
            if !cpath.exists() {
                return Err(FormatError::bad(path, record, format!("scene `{}` has no capture at {}", ep.scene_id, cpath.display())));
            }
            let capture = SceneCapture::open(&cpath)?;
            if decode_observations {
                validate_capture(&capture)?;
            }
            captures.insert(ep.scene_id.clone(), capture);
        }
        let capture = &captures[&ep.scene_id];
        capture.check_serves(path, &ep.episode_id, &ep.scene_id, &set.info.profile)?;
        check_point(capture, path, &record, "start_position", ep.start_position)?;
        let Some(goal) = ep.goal() else {
            return Err(FormatError::bad(path, record, "no goal"));
        };
        check_point(capture, path, &record, "goal", goal.position)?;
        for (i, p) in ep.reference_path.iter().enumerate() {
            check_point(capture, path, &record, &format!("reference_path[{i}]"), *p)?;
        }
        if ep.locations.is_empty() || ep.reference_path.is_empty() {
            return Err(FormatError::bad(path, record, "empty reference_path or locations"));
        }
        if !(ep.info.geodesic_distance.is_finite() && ep.info.geodesic_distance > 0.0) {
            return Err(FormatError::bad(path, record, format!("info.geodesic_distance {} is not a positive distance", ep.info.geodesic_distance)));
        }
        let q = ep.start_rotation;
        let norm = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(FormatError::bad(path, record, format!("start_rotation {q:?} is not a unit quaternion")));
        }
        if !set.info.languages.contains(&ep.instruction.language) {
            return Err(FormatError::bad(path, record, format!("language `{}` is not among the file's languages {:?}", ep.instruction.language, set.info.languages)));
        }
    }
    Ok((set.episodes.len(), captures.len()))
}

//! `vln export foxglove RUN_DIR`: a run's finished episodes as one MCAP file for Foxglove
//! (docs/foxglove.md): the agent's pose at every trajectory point, the episode's reference
//! path and goal, the graph agents' topological map at every planning step as scene entities,
//! and the panorama the agent saw at each planning step, each view an image on its own camera
//! frame with its calibration, and the scene's navigability maps on the floor, all under the
//! frame tree of `format::foxglove_frames`.
//!
//! Time: the episodes are laid one after another on one set of topics, in key order (dataset,
//! split, episode id). Episode `e` starts at `T_e` (the first at [`T0_NS`]); trajectory point
//! `i` (0 after reset, then one per action) is at `T_e + i * STEP_DT_NS`; the next episode
//! starts [`EPISODE_GAP_NS`] after the last point. `/run/episode` marks each episode's start
//! with its id, instruction, metrics and time range. A planning step is logged at the time of
//! the trajectory point it planned from.
//!
//! Only the run folder's files are read (run.json, episodes.jsonl; summary.json need not exist:
//! an unfinished run exports the episodes it finished), plus the episodes files and captures
//! its identity lists, found at the paths it recorded (`results::inputs`, as `vln report`
//! reads them, but a missing one is an error here: the file would lack what it is for).

use crate::agents::etpnav::trace::{EpisodeTrace, GoalTrace, StepTrace, TraceError};
use crate::agents::perception::NUM_VIEWS;
use crate::format::capture::SceneCapture;
use crate::format::channels::{EPISODE_GOAL, EPISODE_REFERENCE_PATH, SCENE_NAVMAP, STATIC_TIME_NS, TF, WORLD_FRAME};
use crate::format::cubemap::Channels;
use crate::format::episodes::Episode;
use crate::format::foxglove_frames as frames;
use crate::format::mcap_io::{foxglove_pose, timestamp, McapOut};
use crate::format::FormatError;
use crate::geometry::{heading_to_quaternion, wrap_angle, Point3};
use crate::profile::SensorProfile;
use crate::results::inputs::{IfMissing, InputError, InputKind, InputNote, InputReader, RunEpisodes};
use crate::results::{self, io, EpisodeRecord, ResultsError};
use foxglove::messages::{
    line_primitive, scene_entity_deletion, Color, CompressedImage, CylinderPrimitive, FrameTransforms, LinePrimitive, Pose, PoseInFrame, PosesInFrame, SceneEntity,
    SceneEntityDeletion, SceneUpdate, SpherePrimitive, Vector3,
};
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The MCAP header profile of an export.
pub const PROFILE: &str = "vln-run-foxglove";
/// The default file name, in the run folder.
pub const DEFAULT_FILE: &str = "foxglove.mcap";

pub const RUN_INFO: &str = "/run/info";
pub const RUN_EPISODE: &str = "/run/episode";
pub const AGENT_POSE: &str = "/agent/pose";
pub const AGENT_GRAPH: &str = "/agent/graph";
pub const EPISODE_MARKERS: &str = "/episode/markers";
pub const EPISODE_TRAJECTORY: &str = "/episode/trajectory";

/// The agent's base: its floor position and heading, Habitat's axes.
pub const AGENT_FRAME: &str = "agent";
/// The agent's forward camera (optical), the profile's sensor height above its base.
pub const AGENT_CAMERA_FRAME: &str = "agent_camera";
/// A planning step's panorama: the lattice node its views were rendered at, turned to the
/// heading of view 0.
pub const PANO_FRAME: &str = "pano";

pub const T0_NS: u64 = 1_000_000_000;
pub const STEP_DT_NS: u64 = 100_000_000;
pub const EPISODE_GAP_NS: u64 = 1_000_000_000;

/// View `i`'s optical frame: `pano_view_<ii>`, turned `i * 30` degrees clockwise from view 0.
pub fn view_frame(i: usize) -> String {
    format!("pano_view_{i:02}")
}

pub fn view_image_topic(i: usize) -> String {
    format!("/agent/view_{i:02}/image")
}

pub fn view_calibration_topic(i: usize) -> String {
    format!("/agent/view_{i:02}/calibration")
}

#[derive(Debug, Clone, Copy)]
pub struct ExportOptions {
    /// Render and write the panorama views (the captures must be readable).
    pub views: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self { views: true }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, Default)]
pub struct ExportReport {
    pub path: PathBuf,
    /// Episodes written, and records left out (no trajectory: excluded episodes).
    pub episodes: usize,
    pub skipped: usize,
    /// Trajectory points (one `/agent/pose` each), planning steps, view images.
    pub poses: usize,
    pub planning_steps: usize,
    pub views: usize,
    /// Messages per topic.
    pub messages: BTreeMap<String, usize>,
    /// Whether the run had finished (summary.json exists).
    pub complete: bool,
    /// Inputs that changed since the run (their digests differ from run.json's).
    pub warnings: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{}: not a run folder (its run.json cannot be read)", dir.display())]
    NotARun { dir: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: the run's episode records cannot be read", path.display())]
    Records { path: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: no finished episode to export", path.display())]
    NoEpisodes { path: PathBuf },
    #[error(transparent)]
    Inputs(#[from] InputError),
    #[error("{}: episode {key} is in none of the run's episodes files ({files})", records.display())]
    MissingEpisode { records: PathBuf, key: String, files: String },
    #[error("{}: episode {key}: scene `{scene}` has no capture among those run.json lists; export without the views (--no-views)", run_json.display())]
    NoCapture { run_json: PathBuf, key: String, scene: String },
    #[error("{}: the capture of episode {key} cannot be used for its views; export without them (--no-views)", path.display())]
    Capture { path: PathBuf, key: String, #[source] source: Box<FormatError> },
    #[error("episode {key}: its scene's capture cannot be read for the views; export without them (--no-views)")]
    CaptureInput { key: String, #[source] source: InputError },
    #[error("{}: episode {key}: its agent trace cannot be exported", records.display())]
    Trace { records: PathBuf, key: String, #[source] source: TraceError },
    #[error("{}: episode {key}: {reason}", records.display())]
    BadRecord { records: PathBuf, key: String, reason: String },
    #[error("cannot write the Foxglove file")]
    Write(#[source] FormatError),
}

/// `/run/info`: what the file holds.
#[derive(Debug, Serialize, JsonSchema)]
struct RunInfo {
    name: String,
    agent: String,
    config_hash: String,
    /// Whether the run had finished (summary.json exists); an unfinished run's finished episodes.
    complete: bool,
    episodes: usize,
    step_dt_ns: u64,
    /// Views per planning step (0: exported without the views).
    views_per_step: usize,
    vln_version: String,
}

/// `/run/episode`: one at each episode's start.
#[derive(Debug, Serialize, JsonSchema)]
struct EpisodeMarker {
    index: usize,
    dataset: String,
    split: String,
    episode_id: String,
    scene_id: String,
    language: String,
    instruction: String,
    start_ns: u64,
    end_ns: u64,
    points: usize,
    /// The trajectory point each planning step planned from.
    planning_step_points: Vec<usize>,
    success: Option<bool>,
    metrics: Option<crate::metrics::EpisodeMetrics>,
    end_reason: Option<crate::env::EndReason>,
}

const NODE_COLOR: Color = Color { r: 0.15, g: 0.45, b: 0.95, a: 1.0 };
const CURRENT_COLOR: Color = Color { r: 1.0, g: 0.85, b: 0.1, a: 1.0 };
const GHOST_COLOR: Color = Color { r: 1.0, g: 0.55, b: 0.1, a: 0.8 };
const EDGE_COLOR: Color = Color { r: 0.85, g: 0.85, b: 0.9, a: 1.0 };
const GOAL_COLOR: Color = Color { r: 0.1, g: 0.85, b: 0.3, a: 1.0 };
const REFERENCE_COLOR: Color = Color { r: 0.1, g: 0.8, b: 0.3, a: 1.0 };
const TRAJECTORY_COLOR: Color = Color { r: 0.95, g: 0.3, b: 0.3, a: 1.0 };
const CHOSEN_COLOR: Color = Color { r: 0.9, g: 0.1, b: 0.9, a: 1.0 };

fn identity_pose(p: Point3) -> Pose {
    foxglove_pose(p, [0.0, 0.0, 0.0, 1.0])
}

fn point(p: Point3) -> foxglove::messages::Point3 {
    foxglove::messages::Point3 { x: p[0], y: p[1], z: p[2] }
}

fn lifted(p: Point3, dy: f64) -> Point3 {
    [p[0], p[1] + dy, p[2]]
}

fn spheres(points: &[Point3], diameter: f64, color: Color) -> Vec<SpherePrimitive> {
    points.iter().map(|&p| SpherePrimitive { pose: Some(identity_pose(lifted(p, diameter / 2.0))), size: Some(Vector3 { x: diameter, y: diameter, z: diameter }), color: Some(color) }).collect()
}

fn line(kind: line_primitive::Type, points: Vec<Point3>, thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(identity_pose([0.0; 3])),
        thickness,
        scale_invariant: false,
        points: points.into_iter().map(point).collect(),
        color: Some(color),
        ..Default::default()
    }
}

fn entity(t: u64, id: &str) -> SceneEntity {
    SceneEntity { timestamp: Some(timestamp(t)), frame_id: WORLD_FRAME.into(), id: id.into(), ..Default::default() }
}

fn delete_all(t: u64) -> SceneEntityDeletion {
    SceneEntityDeletion { timestamp: Some(timestamp(t)), r#type: scene_entity_deletion::Type::All as i32, id: String::new() }
}

fn poses_in_frame(t: u64, poses: Vec<Pose>) -> PosesInFrame {
    PosesInFrame { timestamp: Some(timestamp(t)), frame_id: WORLD_FRAME.into(), poses }
}

/// A PNG of `width x height` rgb8 pixels.
fn png_rgb(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::with_capacity(rgb.len() / 4);
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(out)
}

/// Counts messages per topic as they are written.
struct Out {
    mcap: McapOut,
    counts: BTreeMap<String, usize>,
}

impl Out {
    fn proto<M: foxglove::Encode>(&mut self, topic: &str, t: u64, msg: &M) -> Result<(), ExportError> {
        self.mcap.write_proto(topic, t, msg).map_err(ExportError::Write)?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }

    fn json<T: Serialize + JsonSchema>(&mut self, topic: &str, schema: &str, t: u64, value: &T) -> Result<(), ExportError> {
        self.mcap.write_json(topic, schema, t, value).map_err(ExportError::Write)?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }
}

/// The warning an input changed since the run gives here (a missing one is an error).
fn warning(note: &InputNote) -> String {
    match note.kind() {
        InputKind::EpisodesFile => format!("{note}; the reference paths and goals are the file's as it is now"),
        InputKind::Capture => format!("{note}; the views are rendered from the file as it is now"),
    }
}

/// Captures opened on demand, by the path run.json lists, and kept: an episode's views and
/// floor plan are rendered from its scene's capture.
struct Captures {
    reader: InputReader,
    listed: Vec<results::InputFile>,
    open: HashMap<PathBuf, SceneCapture>,
}

impl Captures {
    fn get(&mut self, run_json: &Path, key: &str, scene: &str, profile: &SensorProfile, warnings: &mut Vec<String>) -> Result<&SceneCapture, ExportError> {
        let name = crate::synth::plan::capture_file_name(scene, &profile.name);
        let listed = self.listed.iter().find(|c| Path::new(&c.path).file_name().is_some_and(|n| n.to_string_lossy() == name));
        let Some(listed) = listed else {
            return Err(ExportError::NoCapture { run_json: run_json.to_path_buf(), key: key.into(), scene: scene.into() });
        };
        let path = PathBuf::from(&listed.path);
        if !self.open.contains_key(&path) {
            let mut notes = Vec::new();
            let opened = self.reader.capture(listed, &mut notes).map_err(|source| ExportError::CaptureInput { key: key.into(), source })?;
            warnings.extend(notes.iter().map(warning));
            // With IfMissing::Fail a capture that is not there is the error above, not None.
            let Some(capture) = opened else {
                return Err(ExportError::NoCapture { run_json: run_json.to_path_buf(), key: key.into(), scene: scene.into() });
            };
            self.open.insert(path.clone(), capture);
        }
        let capture = &self.open[&path];
        if capture.scene_id() != scene || capture.profile() != profile {
            let source = FormatError::bad(&path, "/scene/metadata", format!("holds scene `{}` with profile `{}`, the episode needs scene `{scene}` with profile `{}`", capture.scene_id(), capture.profile().name, profile.name));
            return Err(ExportError::Capture { path, key: key.into(), source: Box::new(source) });
        }
        Ok(capture)
    }
}

fn finite(p: &Point3) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The record's trace, checked (`EpisodeTrace::read`): None for agents without one.
fn trace_of(records: &Path, rec: &EpisodeRecord) -> Result<Option<EpisodeTrace>, ExportError> {
    EpisodeTrace::read(&rec.agent).map_err(|source| ExportError::Trace { records: records.to_path_buf(), key: rec.key_string(), source })
}

fn graph_update(t: u64, s: &StepTrace) -> SceneUpdate {
    let mut entities = Vec::new();
    let mut nodes = entity(t, "nodes");
    nodes.spheres = spheres(&s.nodes, 0.3, NODE_COLOR);
    if let Some(cur) = s.nodes.get(s.node) {
        nodes.spheres.extend(spheres(&[*cur], 0.45, CURRENT_COLOR));
    }
    entities.push(nodes);
    let mut ghosts = entity(t, "ghosts");
    let ghost_points: Vec<Point3> = s.ghosts.iter().map(|g| g.position).collect();
    ghosts.spheres = spheres(&ghost_points, 0.25, GHOST_COLOR);
    entities.push(ghosts);
    let lift = |p: Point3| lifted(p, 0.15);
    let mut edges = entity(t, "edges");
    let pts: Vec<Point3> = s.edges.iter().flat_map(|&(a, b, _)| [lift(s.nodes[a]), lift(s.nodes[b])]).collect();
    edges.lines.push(line(line_primitive::Type::LineList, pts, 0.04, EDGE_COLOR));
    let links: Vec<Point3> = s.ghosts.iter().flat_map(|g| g.fronts.iter().flat_map(move |&f| [lift(s.nodes[f]), lift(g.position)])).collect();
    edges.lines.push(line(line_primitive::Type::LineList, links, 0.02, GHOST_COLOR));
    entities.push(edges);
    let mut goal = entity(t, "chosen");
    match &s.goal {
        Some(GoalTrace::Ghost { id, position, .. }) => {
            goal.spheres = spheres(&[*position], 0.5, CHOSEN_COLOR);
            goal.metadata.push(foxglove::messages::KeyValuePair { key: "ghost".into(), value: id.to_string() });
        }
        Some(GoalTrace::Stop { node, position, .. }) => {
            goal.cylinders.push(CylinderPrimitive { pose: Some(foxglove_pose(lifted(*position, 0.5), UPRIGHT)), size: Some(Vector3 { x: 0.5, y: 0.5, z: 1.0 }), bottom_scale: 1.0, top_scale: 1.0, color: Some(CHOSEN_COLOR) });
            goal.metadata.push(foxglove::messages::KeyValuePair { key: "stop_at_node".into(), value: node.to_string() });
        }
        None => {}
    }
    entities.push(goal);
    SceneUpdate { deletions: Vec::new(), entities }
}

/// A cylinder's axis (its z) along Habitat's up (+y): -90 degrees about x.
const UPRIGHT: [f64; 4] = [-std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f64::consts::FRAC_1_SQRT_2];

fn episode_markers(t: u64, ep: &Episode, rec: &EpisodeRecord) -> SceneUpdate {
    let mut path = entity(t, "reference_path");
    path.lines.push(line(line_primitive::Type::LineStrip, ep.reference_path.iter().map(|&p| lifted(p, 0.05)).collect(), 0.06, REFERENCE_COLOR));
    path.spheres = spheres(&ep.reference_path, 0.15, REFERENCE_COLOR);
    let mut traj = entity(t, "trajectory");
    traj.lines.push(line(line_primitive::Type::LineStrip, rec.trajectory.iter().map(|&p| lifted(p, 0.08)).collect(), 0.04, TRAJECTORY_COLOR));
    let mut entities = vec![path, traj];
    if let Some(g) = ep.goal() {
        let mut goal = entity(t, "goal");
        goal.spheres = spheres(&[g.position], 0.4, GOAL_COLOR);
        // The success region: a disc of the goal's radius on the floor.
        let d = 2.0 * g.radius;
        goal.cylinders.push(CylinderPrimitive { pose: Some(foxglove_pose(lifted(g.position, 0.01), UPRIGHT)), size: Some(Vector3 { x: d, y: d, z: 0.02 }), bottom_scale: 1.0, top_scale: 1.0, color: Some(Color { a: 0.25, ..GOAL_COLOR }) });
        entities.push(goal);
    }
    SceneUpdate { deletions: vec![delete_all(t)], entities }
}

/// The trajectory point each planning step planned from: the actions of the steps before it.
fn step_points(trace: &EpisodeTrace, points: usize) -> Vec<usize> {
    let mut at = 0usize;
    trace
        .steps
        .iter()
        .map(|s| {
            let here = at.min(points.saturating_sub(1));
            at = at.saturating_add(s.actions);
            here
        })
        .collect()
}

/// The heading bucket size (degrees) the run's agent rendered its views at.
fn heading_bucket_deg(config: &serde_json::Value) -> f64 {
    let b = config.get("agent").and_then(|a| a.get("heading_bucket_deg")).and_then(|v| v.as_f64()).unwrap_or(1.0);
    if b.is_finite() && b > 0.0 { b } else { 1.0 }
}

/// Export the run in `dir` to `out` (default `dir/foxglove.mcap`).
pub fn export_run(dir: &Path, out: Option<&Path>, options: ExportOptions) -> Result<ExportReport, ExportError> {
    let manifest = io::load_manifest(dir).map_err(|source| ExportError::NotARun { dir: dir.to_path_buf(), source: Box::new(source) })?;
    let run_json = dir.join(results::MANIFEST_FILE);
    let records_path = dir.join(results::EPISODES_FILE);
    let mut recs = io::read_records_checked(&records_path, Some(&manifest.config_hash)).map_err(|e| ExportError::Records { path: records_path.clone(), source: Box::new(e) })?;
    recs.sort_by_key(|r| r.key());
    let mut report = ExportReport { complete: dir.join(results::SUMMARY_FILE).is_file(), ..Default::default() };
    let kept: Vec<&EpisodeRecord> = recs.iter().filter(|r| !r.trajectory.is_empty()).collect();
    report.skipped = recs.len() - kept.len();
    if kept.is_empty() {
        return Err(ExportError::NoEpisodes { path: records_path });
    }
    // Missing inputs are errors: the file would lack what it is for.
    let reader = InputReader::new(&run_json, IfMissing::Fail);
    let mut notes = Vec::new();
    let episodes = reader.episodes(&manifest.identity.episodes_files, &mut notes)?;
    report.warnings.extend(notes.iter().map(warning));
    let mut captures = Captures { reader, listed: manifest.identity.captures.clone(), open: HashMap::new() };
    let bucket_deg = heading_bucket_deg(&manifest.config);
    let path = out.map(Path::to_path_buf).unwrap_or_else(|| dir.join(DEFAULT_FILE));
    let mut o = Out { mcap: McapOut::create(&path, PROFILE, false).map_err(ExportError::Write)?, counts: BTreeMap::new() };
    let ctx = Ctx { run_json: &run_json, records_path: &records_path, path: &path, episodes: &episodes, bucket_deg, options };
    match write_all(&mut o, &ctx, &manifest, &kept, &mut captures, &mut report) {
        Ok(()) => {
            o.mcap.finish().map_err(ExportError::Write)?;
            report.path = path;
            report.messages = o.counts;
            Ok(report)
        }
        Err(e) => {
            o.mcap.abandon();
            Err(e)
        }
    }
}

struct Ctx<'a> {
    run_json: &'a Path,
    records_path: &'a Path,
    path: &'a Path,
    episodes: &'a RunEpisodes,
    bucket_deg: f64,
    options: ExportOptions,
}

fn write_all(o: &mut Out, ctx: &Ctx, manifest: &results::RunManifest, kept: &[&EpisodeRecord], captures: &mut Captures, report: &mut ExportReport) -> Result<(), ExportError> {
    let (run_json, records_path, path, episodes, bucket_deg, options) = (ctx.run_json, ctx.records_path, ctx.path, ctx.episodes, ctx.bucket_deg, ctx.options);

    let agent = manifest.config.get("agent").and_then(|a| a.get("name")).and_then(|n| n.as_str()).unwrap_or("").to_string();
    let info = RunInfo {
        name: manifest.name.clone(),
        agent,
        config_hash: manifest.config_hash.clone(),
        complete: report.complete,
        episodes: kept.len(),
        step_dt_ns: STEP_DT_NS,
        views_per_step: if options.views { NUM_VIEWS } else { 0 },
        vln_version: manifest.identity.vln_version.clone(),
    };
    o.json(RUN_INFO, "vln.ExportRunInfo", STATIC_TIME_NS, &info)?;
    o.proto(TF, STATIC_TIME_NS, &FrameTransforms { transforms: vec![frames::root_transform(STATIC_TIME_NS)] })?;

    let mut t_episode = T0_NS;
    for (index, rec) in kept.iter().enumerate() {
        let key = rec.key_string();
        let bad = |reason: String| ExportError::BadRecord { records: records_path.to_path_buf(), key: key.clone(), reason };
        let (ep, file) = episodes
            .get(&rec.key())
            .ok_or_else(|| ExportError::MissingEpisode { records: records_path.to_path_buf(), key: key.clone(), files: episodes.files.iter().map(|f| f.path.display().to_string()).collect::<Vec<_>>().join(", ") })?;
        let profile = &file.info.profile;
        let n = rec.trajectory.len();
        if rec.headings.len() != n {
            return Err(bad(format!("{} trajectory points but {} headings", n, rec.headings.len())));
        }
        if !rec.trajectory.iter().all(finite) || !rec.headings.iter().all(|h| h.is_finite()) {
            return Err(bad("a trajectory position or heading is not finite".into()));
        }
        let trace = trace_of(records_path, rec)?;
        let points = trace.as_ref().map(|tr| step_points(tr, n)).unwrap_or_default();
        let time = |i: usize| t_episode + i as u64 * STEP_DT_NS;
        let end = time(n - 1);

        let marker = EpisodeMarker {
            index,
            dataset: rec.dataset.clone(),
            split: rec.split.clone(),
            episode_id: rec.episode_id.clone(),
            scene_id: rec.scene_id.clone(),
            language: rec.language.clone(),
            instruction: ep.instruction.instruction_text.clone(),
            start_ns: t_episode,
            end_ns: end,
            points: n,
            planning_step_points: points.clone(),
            success: rec.succeeded(),
            metrics: rec.metrics.clone(),
            end_reason: rec.end_reason,
        };
        let t0 = t_episode;
        o.json(RUN_EPISODE, "vln.ExportEpisode", t0, &marker)?;
        o.proto(EPISODE_MARKERS, t0, &episode_markers(t0, ep, rec))?;
        o.proto(AGENT_GRAPH, t0, &SceneUpdate { deletions: vec![delete_all(t0)], entities: Vec::new() })?;
        if let Some(g) = ep.goal() {
            o.proto(EPISODE_GOAL, t0, &PoseInFrame { timestamp: Some(timestamp(t0)), frame_id: WORLD_FRAME.into(), pose: Some(identity_pose(g.position)) })?;
        }
        o.proto(EPISODE_REFERENCE_PATH, t0, &poses_in_frame(t0, ep.reference_path.iter().map(|&p| identity_pose(p)).collect()))?;
        o.proto(EPISODE_TRAJECTORY, t0, &poses_in_frame(t0, rec.trajectory.iter().zip(&rec.headings).map(|(&p, &h)| foxglove_pose(p, heading_to_quaternion(h))).collect()))?;

        if options.views {
            // The scene's floor plan under the episode: its navigability maps, drawn on the floor.
            let capture = captures.get(run_json, &key, &rec.scene_id, profile, &mut report.warnings)?;
            for map in &capture.header.navmaps {
                let mut grid = crate::format::capture::navmap_grid(map);
                grid.timestamp = Some(timestamp(t0));
                o.proto(SCENE_NAVMAP, t0, &grid)?;
            }
        }
        let camera = frames::yawed_camera_rotation(0.0);
        for (i, (&p, &h)) in rec.trajectory.iter().zip(&rec.headings).enumerate() {
            let t = time(i);
            let q = heading_to_quaternion(h);
            o.proto(AGENT_POSE, t, &PoseInFrame { timestamp: Some(timestamp(t)), frame_id: WORLD_FRAME.into(), pose: Some(foxglove_pose(p, q)) })?;
            let tf = vec![frames::transform(t, WORLD_FRAME, AGENT_FRAME, p, q), frames::transform(t, AGENT_FRAME, AGENT_CAMERA_FRAME, [0.0, profile.sensor_height, 0.0], camera)];
            o.proto(TF, t, &FrameTransforms { transforms: tf })?;
        }
        report.poses += n;

        if let Some(trace) = &trace {
            for (s, &point) in trace.steps.iter().zip(&points) {
                let t = time(point);
                o.proto(AGENT_GRAPH, t, &graph_update(t, s))?;
                report.planning_steps += 1;
                if !options.views {
                    continue;
                }
                let capture = captures.get(run_json, &key, &rec.scene_id, profile, &mut report.warnings)?;
                let (node, _) = capture.nearest_node(s.position).ok_or_else(|| bad(format!("no lattice node of {} near planning position {:?}", capture.path().display(), s.position)))?;
                let cube = capture.cube(node).map_err(|e| ExportError::Capture { path: capture.path().to_path_buf(), key: key.clone(), source: Box::new(e) })?;
                // As agents::perception::Panorama renders them: view 0 at the heading snapped to
                // the bucket, view i turned i x 30 degrees clockwise.
                let per_turn = (360.0 / bucket_deg).round();
                let bucket = (s.heading.to_degrees() / bucket_deg).round().rem_euclid(per_turn);
                let h0 = wrap_angle((bucket * bucket_deg).to_radians());
                let node_pos = capture.header.lattice.nodes[node].position;
                let mut tf = vec![frames::transform(t, WORLD_FRAME, PANO_FRAME, node_pos, heading_to_quaternion(h0))];
                let turn = std::f64::consts::TAU / NUM_VIEWS as f64;
                for i in 0..NUM_VIEWS {
                    tf.push(frames::transform(t, PANO_FRAME, &view_frame(i), [0.0, profile.sensor_height, 0.0], frames::yawed_camera_rotation(-(i as f64) * turn)));
                }
                o.proto(TF, t, &FrameTransforms { transforms: tf })?;
                for i in 0..NUM_VIEWS {
                    let view = capture.view_from_cube(&cube, wrap_angle(h0 - i as f64 * turn), Channels::Rgb);
                    let frame = view_frame(i);
                    o.proto(&view_calibration_topic(i), t, &frames::pinhole_calibration(t, &frame, view.width, view.height, profile.hfov()))?;
                    let data = png_rgb(&view.rgb, view.width, view.height).map_err(|e| ExportError::Write(FormatError::bad(path, view_image_topic(i), format!("png: {e}"))))?;
                    o.proto(&view_image_topic(i), t, &CompressedImage { timestamp: Some(timestamp(t)), frame_id: frame, data: data.into(), format: "png".into() })?;
                    report.views += 1;
                }
            }
        }
        report.episodes += 1;
        t_episode = end + EPISODE_GAP_NS;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planning_steps_start_where_the_previous_ones_ended() {
        let step = |actions: usize| serde_json::json!({"position": [0.0, 0.0, 0.0], "heading": 0.0, "actions": actions});
        let trace = EpisodeTrace::read(&serde_json::json!({"steps": [step(3), step(0), step(5), step(2)]})).unwrap().unwrap();
        assert_eq!(step_points(&trace, 20), vec![0, 3, 3, 8]);
        // clamped to the trajectory
        assert_eq!(step_points(&trace, 4), vec![0, 3, 3, 3]);
    }

    #[test]
    fn a_missing_run_folder_is_an_error_naming_run_json() {
        let d = tempfile::tempdir().unwrap();
        let err = export_run(d.path(), None, ExportOptions::default()).unwrap_err();
        let text = format!("{err}: {}", std::error::Error::source(&err).map(|s| s.to_string()).unwrap_or_default());
        assert!(text.contains("not a run folder") && text.contains("run.json"), "{text}");
    }

    #[test]
    fn a_trace_edge_to_a_missing_node_is_refused() {
        let rec_json = serde_json::json!({"steps": [{"position": [0.0, 0.0, 0.0], "heading": 0.0, "nodes": [[0.0, 0.0, 0.0]], "edges": [[0, 3, 1.0]], "ghosts": [], "actions": 1}]});
        let mut rec: EpisodeRecord = serde_json::from_value(serde_json::json!({
            "format_version": "1.0", "config_hash": "h", "dataset": "d", "split": "s", "episode_id": "1", "scene_id": "x", "language": "en-US",
            "metrics": null, "excluded": null, "end_reason": null, "trajectory": [[0.0, 0.0, 0.0]], "headings": [0.0], "actions": []
        }))
        .unwrap();
        rec.agent = rec_json;
        let err = trace_of(Path::new("episodes.jsonl"), &rec).unwrap_err();
        let cause = std::error::Error::source(&err).map(|s| s.to_string()).unwrap_or_default();
        assert!(err.to_string().contains("episodes.jsonl") && err.to_string().contains("d/s/1") && cause.contains("edge [0, 3]"), "{err}: {cause}");
    }
}

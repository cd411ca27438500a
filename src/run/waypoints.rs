//! `vln waypoints`: the waypoint stage alone, at lattice positions along the ground-truth
//! paths, scored with CWP's metrics (FILD-Nav Table 3: |Delta|, %Open, d_C, d_H).
//!
//! Positions: each episode's `locations` (its reference path where it has none) snapped to
//! their nearest lattice nodes (the views the captures hold), repeats dropped, in path order;
//! the agent faces the next position (the last one keeps the previous heading). Each episode's
//! positions run in order, so FILD-Nav's landmark tracker sees the path as an agent walking it
//! would.
//!
//! Targets (CWP's ground-truth waypoints): the scene's navigation-graph viewpoints on the
//! agent's floor at 0.25-3.25 m that are visible in a straight free line from the position,
//! binned into the 120 three-degree sectors of the heatmap (clockwise from the heading, as the
//! oracle bins them), keeping the farthest viewpoint of each sector.
//!
//! `waypoints = "oracle"` runs [`TargetOracle`] instead of the backbone's navigation oracle
//! (which adds the nearest viewpoint's graph neighbours and moves targets to where the
//! low-level control can reach): the targets turned into polar waypoints relative to the
//! panorama's heading and decoded back with the predictor's `waypoint_at`, so it checks
//! positions, frames and scoring end to end and must give |Delta| 0, %Open 100, d_C 0, d_H 0.

use super::config::EvalConfig;
use super::config::ConfigError;
use super::eval::{utc_stamp, EvalError};
use super::folder::create_unique;
use crate::results;
use crate::agents::perception::Panorama;
use crate::agents::etpnav::stages::{StepCtx, WaypointStage};
use crate::agents::etpnav::waypoints::{view_cc_of_row, view_cw_of_row, waypoint_at, Waypoint, NUM_ANGLES};
use crate::agents::etpnav::Pipeline;
use crate::agents::fild::scoring::LandmarkScorer;
use crate::agents::{AgentError, BuildContext, EpisodeContext, EpisodeState};
use crate::env::ReplayEnv;
use crate::format::capture::SceneCapture;
use crate::format::episodes::{Episode, EpisodeSet};
use crate::format::validate::{capture_for, default_scenes_dir};
use crate::format::FormatError;
use crate::geometry::{distance_xz, heading_to_quaternion, heading_towards, wrap_angle, Point3};
use crate::metrics::waypoints::{aggregate_waypoints, score_waypoints, WaypointScores, WaypointSummary};
use crate::nav::geodesic::DistanceField;
use crate::synth::plan::derive_seed;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::PathBuf;
use std::sync::Arc;

pub const TARGET_MIN: f64 = 0.25;
pub const TARGET_MAX: f64 = 3.25;
pub const WAYPOINTS_FILE: &str = "waypoints.json";

#[derive(Debug, Clone, Default)]
pub struct WaypointsOptions {
    pub threads: Option<usize>,
    pub out: Option<PathBuf>,
    pub limit: Option<usize>,
}

/// One scored position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositionRecord {
    pub dataset: String,
    pub split: String,
    pub episode_id: String,
    pub node: usize,
    pub position: Point3,
    pub heading: f64,
    /// World (x, z).
    pub predicted: Vec<[f64; 2]>,
    pub targets: Vec<[f64; 2]>,
    pub scores: WaypointScores,
    /// FILD-Nav: the effective landmark after this position's step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmark: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointsRow {
    pub dataset: String,
    pub split: String,
    pub episodes: usize,
    pub summary: WaypointSummary,
    /// Mean numbers of predicted and target waypoints per position.
    pub mean_predicted: Option<f64>,
    pub mean_targets: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointsReport {
    pub name: String,
    pub agent: String,
    /// The waypoint stage that ran.
    pub stage: String,
    pub models: Option<String>,
    pub data_sources: Vec<String>,
    pub targets: String,
    pub rows: Vec<WaypointsRow>,
    pub positions: Vec<PositionRecord>,
}

/// The waypoint stage of a config's agent, with FILD-Nav's landmark state where it has one.
pub struct Predictor {
    pub agent: String,
    pub pipeline: Arc<Pipeline>,
    pub landmarks: Option<Arc<LandmarkScorer>>,
    /// `waypoints = "oracle"`: the targets themselves instead of the pipeline's stage.
    pub targets: Option<TargetOracle>,
}

impl Predictor {
    pub fn stage(&self) -> &dyn WaypointStage {
        match &self.targets {
            Some(t) => t,
            None => &*self.pipeline.waypoints,
        }
    }
}

use crate::agents::options::opt_err;

impl Predictor {
    pub fn build(cfg: &EvalConfig, ctx: &BuildContext) -> Result<Self, AgentError> {
        let agent = cfg.agent_name().to_string();
        let mut o = cfg.agent_options();
        // only the waypoint stage runs: no planner models to load
        o.insert("planner".into(), toml::Value::String("oracle".into()));
        let oracle = o.get("waypoints").and_then(|v| v.as_str()) == Some("oracle");
        let (pipeline, landmarks) = match agent.as_str() {
            "etpnav" => (crate::agents::etpnav::EtpnavFactory::from_options(&o, ctx)?.pipeline, None),
            "mv-topo" => (crate::agents::mvtopo::MvTopoFactory::from_options(&o, ctx)?.pipeline, None),
            "fild-nav" => {
                let f = crate::agents::fild::FildFactory::from_options(&o, ctx)?;
                (f.pipeline, f.landmarks)
            }
            other => return Err(opt_err("name", format!("`vln waypoints` runs the waypoint stage of etpnav, mv-topo or fild-nav, not `{other}`"))),
        };
        Ok(Predictor { agent, pipeline, landmarks, targets: oracle.then_some(TargetOracle) })
    }
}

/// The targets as a waypoint stage (see the module doc).
pub struct TargetOracle;

impl WaypointStage for TargetOracle {
    fn name(&self) -> &str {
        "oracle (targets)"
    }
    fn predict(&self, step: &mut StepCtx, _ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        let env = &*step.env;
        let pose = env.pose();
        let heading = step.pano.heading;
        Ok(target_waypoints(env.capture(), env, pose.position, pose.heading)
            .into_iter()
            .map(|p| {
                let q = [p[0], pose.position[1], p[1]];
                let cw = (-wrap_angle(heading_towards(pose.position, q) - heading)).rem_euclid(TAU);
                let row = ((cw / TAU * NUM_ANGLES as f64).round() as usize) % NUM_ANGLES;
                waypoint_at(cw, distance_xz(pose.position, q), view_cw_of_row(row), view_cc_of_row(row), pose.position, heading)
            })
            .collect())
    }
}

/// CWP's targets at `here` (see the module doc).
pub fn target_waypoints(capture: &SceneCapture, env: &ReplayEnv, here: Point3, heading: f64) -> Vec<[f64; 2]> {
    targets_on_map(capture, env.map(), here, heading)
}

/// CWP's targets at `here` on one floor's map, as world (x, z).
pub fn targets_on_map(capture: &SceneCapture, map: &crate::nav::NavMap, here: Point3, heading: f64) -> Vec<[f64; 2]> {
    let h = [here[0], here[2]];
    let mut best: BTreeMap<usize, (f64, [f64; 2])> = BTreeMap::new();
    for vp in &capture.header.graph.viewpoints {
        if (vp.position[1] - map.floor_y).abs() > 0.5 {
            continue;
        }
        let d = distance_xz(here, vp.position);
        let p = [vp.position[0], vp.position[2]];
        if !(TARGET_MIN..=TARGET_MAX).contains(&d) || !map.segment_free(h, p) {
            continue;
        }
        let cw = (-wrap_angle(heading_towards(here, vp.position) - heading)).rem_euclid(TAU);
        let sector = ((cw / TAU * NUM_ANGLES as f64).round() as usize) % NUM_ANGLES;
        if best.get(&sector).is_none_or(|(bd, _)| d > *bd) {
            best.insert(sector, (d, p));
        }
    }
    best.into_values().map(|(_, p)| p).collect()
}

/// The deduplicated lattice nodes along an episode's path, with the heading at each.
pub fn path_positions(capture: &SceneCapture, ep: &Episode) -> Vec<(usize, Point3, f64)> {
    let path = if ep.locations.is_empty() { &ep.reference_path } else { &ep.locations };
    let mut nodes: Vec<usize> = Vec::new();
    for p in path {
        if let Some((k, _)) = capture.nearest_node(*p) {
            if !nodes.contains(&k) {
                nodes.push(k);
            }
        }
    }
    let pos: Vec<Point3> = nodes.iter().map(|&k| capture.header.lattice.nodes[k].position).collect();
    let mut heading = crate::geometry::quaternion_to_heading(ep.start_rotation);
    let mut out = Vec::with_capacity(nodes.len());
    for i in 0..nodes.len() {
        if let Some(next) = pos.get(i + 1) {
            heading = heading_towards(pos[i], *next);
        }
        out.push((nodes[i], pos[i], heading));
    }
    out
}

fn episode_positions(pred: &Predictor, capture: &SceneCapture, dataset: &str, split: &str, ep: &Episode, seed: u64) -> Result<Vec<PositionRecord>, EvalError> {
    let Some(goal) = ep.goal() else { return Ok(Vec::new()) };
    let Some(map) = capture.navmap_at(goal.position) else { return Ok(Vec::new()) };
    let Ok(field) = DistanceField::from_goal(map, goal.position) else { return Ok(Vec::new()) };
    let ctx = EpisodeContext { episode: ep, goal_field: &field, seed: derive_seed(seed, &format!("{dataset}/{split}/{}", ep.episode_id)) };
    let p = &*pred.pipeline;
    let mut out = Vec::new();
    // one episode's state across its positions (FILD-Nav's landmark tracker walks the path)
    let mut state = EpisodeState::default();
    match &pred.landmarks {
        Some(l) => l.begin(&mut state, ep)?,
        None => pred.stage().start_episode(&mut state, &ctx)?,
    }
    // the runner keeps no map: each position is a first planning step
    let empty = crate::maps::topo::TopoMap::new(p.options.loc_threshold);
    let result = (|| {
        for (node, here, heading) in path_positions(capture, ep) {
            let mut placed = ep.clone();
            placed.start_position = here;
            placed.start_rotation = heading_to_quaternion(heading);
            let mut env = ReplayEnv::reset(capture, &placed, usize::MAX)?;
            let mut pano = Panorama::new(&mut env, p.options.heading_bucket_deg)?;
            let wps = {
                let mut step = StepCtx { env: &mut env, pano: &mut pano, cache: &p.cache, timings: &p.timings, map: &empty, episode: &mut state };
                pred.stage().predict(&mut step, &ctx)?
            };
            let predicted: Vec<[f64; 2]> = wps.iter().map(|w| [w.position[0], w.position[2]]).collect();
            let pose = env.pose();
            let targets = target_waypoints(capture, &env, pose.position, pose.heading);
            let scores = score_waypoints(&predicted, &targets, [pose.position[0], pose.position[2]], env.map());
            let landmark = pred.landmarks.as_ref().and_then(|l| l.effective(&state));
            out.push(PositionRecord { dataset: dataset.into(), split: split.into(), episode_id: ep.episode_id.clone(), node, position: pose.position, heading: pose.heading, predicted, targets, scores, landmark });
        }
        Ok::<(), EvalError>(())
    })();
    result.map(|_| out)
}

/// Run a config's waypoint stage over its episodes; writes `waypoints.json` and `table.md`.
pub fn run_waypoints(cfg: &EvalConfig, opts: &WaypointsOptions) -> Result<(PathBuf, WaypointsReport), EvalError> {
    let cfg = &cfg.with_overrides(opts.threads, opts.out.as_deref(), opts.limit).map_err(ConfigError::Override)?;
    let threads = cfg.threads();
    let mut ctx = BuildContext::new(threads, cfg.seed);
    ctx.ort_library = cfg.runtime.library.clone();
    ctx.device = cfg.device();
    let pred = Predictor::build(cfg, &ctx)?;
    let mut sets = Vec::new();
    for file in &cfg.episodes.files {
        sets.push((file.clone(), EpisodeSet::read(file)?));
    }
    let mut captures: BTreeMap<(String, String), SceneCapture> = BTreeMap::new();
    let mut jobs: Vec<(&str, &str, &Episode)> = Vec::new();
    for (file, set) in &sets {
        let scenes_dir = cfg.episodes.scenes.clone().unwrap_or_else(|| default_scenes_dir(file));
        let limit = cfg.episodes.limit.unwrap_or(usize::MAX);
        for ep in set.episodes.iter().filter(|e| cfg.episodes.ids.is_empty() || cfg.episodes.ids.contains(&e.episode_id)).take(limit) {
            let key = (set.info.dataset.clone(), ep.scene_id.clone());
            if !captures.contains_key(&key) {
                let path = capture_for(&scenes_dir, &ep.scene_id, &set.info.profile.name);
                if !path.exists() {
                    return Err(FormatError::bad(file, format!("episode {}", ep.episode_id), format!("scene capture {} not found (run `bash scripts/setup.sh`)", path.display())).into());
                }
                captures.insert(key.clone(), SceneCapture::open(&path)?);
            }
            captures[&key].check_serves(file, &ep.episode_id, &ep.scene_id, &set.info.profile)?;
            jobs.push((&set.info.dataset, &set.info.split, ep));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let per_episode: Vec<Result<Vec<PositionRecord>, EvalError>> = pool.install(|| {
        jobs.par_iter().map(|(d, s, ep)| episode_positions(&pred, &captures[&(d.to_string(), ep.scene_id.clone())], d, s, ep, cfg.seed)).collect()
    });
    let mut positions = Vec::new();
    let mut episodes: BTreeMap<(String, String), usize> = BTreeMap::new();
    for (r, (d, s, _)) in per_episode.into_iter().zip(&jobs) {
        positions.extend(r?);
        *episodes.entry((d.to_string(), s.to_string())).or_default() += 1;
    }
    // rows in the order the splits first appear
    let mut order: Vec<(String, String)> = Vec::new();
    for (d, s, _) in &jobs {
        let k = (d.to_string(), s.to_string());
        if !order.contains(&k) {
            order.push(k);
        }
    }
    let rows = order
        .into_iter()
        .map(|(d, s)| {
            let recs: Vec<&PositionRecord> = positions.iter().filter(|p| p.dataset == d && p.split == s).collect();
            let scores: Vec<WaypointScores> = recs.iter().map(|p| p.scores).collect();
            let n = recs.len();
            let mean = |x: usize| (n > 0).then(|| x as f64 / n as f64);
            WaypointsRow {
                episodes: episodes.get(&(d.clone(), s.clone())).copied().unwrap_or(0),
                summary: aggregate_waypoints(&scores),
                mean_predicted: mean(recs.iter().map(|p| p.scores.n_predicted).sum()),
                mean_targets: mean(recs.iter().map(|p| p.scores.n_targets).sum()),
                dataset: d,
                split: s,
            }
        })
        .collect();
    let report = WaypointsReport {
        name: cfg.name.clone(),
        agent: pred.agent.clone(),
        stage: pred.stage().name().to_string(),
        models: pred.pipeline.models.as_ref().map(|m| m.dir.display().to_string()),
        data_sources: sets.iter().map(|(_, s)| s.info.source.clone()).collect(),
        targets: format!("navigation-graph viewpoints visible in a straight free line at {TARGET_MIN}-{TARGET_MAX} m, the farthest per 3-degree sector"),
        rows,
        positions,
    };
    let dir = create_unique(&cfg.output.dir, &format!("{}-waypoints-{}", cfg.name, utc_stamp()))?;
    results::io::write_json(&dir.join(WAYPOINTS_FILE), &report)?;
    results::io::write_atomic(&dir.join("table.md"), markdown(&report).as_bytes())?;
    Ok((dir, report))
}

fn cell(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{:.*}", digits, v * scale))
}

/// The per-split table: |Delta|, %Open, d_C, d_H as FILD-Nav Table 3 reports them.
pub fn markdown(r: &WaypointsReport) -> String {
    let mut s = format!("**{} ({} waypoints: {}{})**\n\n", r.name, r.agent, r.stage, r.models.as_ref().map_or(String::new(), |m| format!(", {m}")));
    s.push_str("| Split | Episodes | Positions | \\|Delta\\| | %Open | d_C | d_H | predicted/pos | targets/pos |\n");
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for row in &r.rows {
        let m = &row.summary;
        s.push_str(&format!(
            "| {} {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            row.dataset,
            row.split,
            row.episodes,
            m.positions,
            cell(m.delta, 1.0, 2),
            cell(m.open, 100.0, 2),
            cell(m.chamfer, 1.0, 2),
            cell(m.hausdorff, 1.0, 2),
            cell(row.mean_predicted, 1.0, 2),
            cell(row.mean_targets, 1.0, 2)
        ));
    }
    s.push_str(&format!("\n_Targets: {}._\n", r.targets));
    if r.data_sources.iter().any(|d| d.contains("synth")) {
        s.push_str("_Episodes from vln synth (procedural scenes); not comparable with Matterport3D results._\n");
    }
    s
}

/// Drive FILD-Nav's landmark scoring alone along `positions` of one episode (as an agent
/// walking them would see the views): the landmark trace, one entry per position.
pub fn landmark_walk(scorer: &LandmarkScorer, pipeline: &Pipeline, capture: &SceneCapture, ep: &Episode, positions: &[(usize, Point3, f64)]) -> Result<Vec<crate::agents::fild::scoring::LandmarkStepTrace>, EvalError> {
    let empty = crate::maps::topo::TopoMap::new(pipeline.options.loc_threshold);
    let mut state = EpisodeState::default();
    scorer.begin(&mut state, ep)?;
    let result = (|| {
        for &(_, here, heading) in positions {
            let mut placed = ep.clone();
            placed.start_position = here;
            placed.start_rotation = heading_to_quaternion(heading);
            let mut env = ReplayEnv::reset(capture, &placed, usize::MAX)?;
            let mut pano = Panorama::new(&mut env, pipeline.options.heading_bucket_deg)?;
            let mut step = StepCtx { env: &mut env, pano: &mut pano, cache: &pipeline.cache, timings: &pipeline.timings, map: &empty, episode: &mut state };
            scorer.step(&mut step, ep)?;
        }
        Ok::<(), EvalError>(())
    })();
    let trace = scorer.end(&mut state);
    result.map(|_| trace)
}


//! SMART (seed 003: "Self-Organizing Memory Based on Adaptive Resonance Theory for Vision and
//! Language Navigation"), the zero-shot two-stage agent, as a composition of shared parts:
//!
//! 1. exploration (`explore`): once per scene floor, a walk between sampled navigable points
//!    collecting CLIP embeddings (`perception::Panorama`, the shared feature cache), kept in
//!    the run folder so a resumed run reuses it; its steps never count toward an episode;
//! 2. memory (`art`, `memory`): fusion ART's EM-ART over the walk (Algorithm 1, I_pano or
//!    I_partial) and SM-ART's consolidation into the spatial memory graph (Algorithm 2);
//! 3. high-level planning: the instruction's landmarks (`landmarks`: the episode's annotations
//!    or a rule-based extractor standing in for GPT-3), matched to nodes with CLIP
//!    (`matcher`), or by the oracle matcher (the nodes geodesically nearest each viewpoint of
//!    the ground-truth path and the goal), then the path through the
//!    matched nodes in order over the graph (`memory::plan_through`);
//! 4. low-level control (`agents::control`): the DD-PPO point-goal policy, the baseline's
//!    orient-then-go (rotate-forward), or the geodesic oracle; STOP at the last node.

pub mod art;
pub mod explore;
pub mod landmarks;
pub mod matcher;
pub mod memory;

use super::control::{self, pointgoal::PointGoalController, Controller};
use super::options::{opt_err, Options};
use super::perception::{contracts as enc, model_err, ModelDir, ViewEncoder, ViewInput};
use super::registry::{AgentSpec, OptionSpec};
use super::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use crate::geometry::Point3;
use crate::models::{FeatureCache, Model, TextTokenizer};
use crate::nav::geodesic::DistanceField;
use art::{ChannelParams, EmArtConfig, InputPattern, SmArtConfig, SpatialMemory};
use explore::{ExploreConfig, Exploration};
use landmarks::LandmarkSource;
use memory::GraphStats;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "models", default: "\"models/synthetic\"", about: "the model folder (clip_image, clip_text, pointgoal_policy)" },
    OptionSpec { key: "matching", default: "\"clip\"", about: "\"clip\" (the Node-Landmark Matcher) or \"oracle\" (the nodes geodesically nearest the ground-truth path's viewpoints and the goal)" },
    OptionSpec { key: "landmarks", default: "\"annotations\"", about: "the landmark extractor: \"annotations\" (the episode's FILD-Nav landmarks) or \"rules\" (English noun phrases in order; stands in for GPT-3)" },
    OptionSpec { key: "pattern", default: "\"pano\"", about: "EM-ART's input: \"pano\" (I_pano = [O_pano], the paper's choice) or \"partial\" (I_partial = [O_partial, d])" },
    OptionSpec { key: "normalise", default: "\"minmax\"", about: "EM-ART's input scaling: \"minmax\" (per dimension over the scene's exploration) or \"unit\" ((1 + c) / 2 of the unit embedding)" },
    OptionSpec { key: "rho", default: "0.98", about: "EM-ART vigilance rho in [0, 1] (every channel)" },
    OptionSpec { key: "beta", default: "0.4", about: "EM-ART learning rate beta in [0, 1]" },
    OptionSpec { key: "gamma", default: "0.0001", about: "EM-ART contribution parameter gamma in [0, 1]" },
    OptionSpec { key: "alpha", default: "0.1", about: "fusion ART choice parameter alpha >= 0 (the paper gives none)" },
    OptionSpec { key: "decay", default: "0.1", about: "EM-ART's gradient-encoding decay tau in (0, 1) (the paper gives none)" },
    OptionSpec { key: "explore_steps", default: "500", about: "actions of the exploration of each scene (the paper: about 500)" },
    OptionSpec { key: "explore_points", default: "12", about: "navigable points per exploration tour (a new tour is drawn while steps are left); a scene with fewer is too small" },
    OptionSpec { key: "explore_min_separation", default: "1.0", about: "sampled points are at least this far apart, metres" },
    OptionSpec { key: "controller", default: "\"pointgoal\"", about: "\"pointgoal\" (DD-PPO), \"rotate-forward\" (orient-then-go, the baseline's) or \"geodesic\" (oracle follower)" },
    OptionSpec { key: "executor_max_actions", default: "40", about: "pointgoal: actions per node before giving up on it" },
    OptionSpec { key: "tryout", default: "\"auto\"", about: "rotate-forward's tryout on collisions: true, false or \"auto\"" },
    OptionSpec { key: "cache", default: "true", about: "the per-run feature cache of view embeddings" },
    OptionSpec { key: "heading_bucket_deg", default: "30.0", about: "panorama views are rendered at headings snapped to this (30: a node's panorama is the same at every heading)" },
];

pub const AGENT: AgentSpec = AgentSpec {
    name: "smart",
    about: "SMART: zero-shot; explores each scene, builds a fusion-ART (EM-ART, SM-ART) memory graph, matches the instruction's landmarks to nodes with CLIP and walks the planned path (DD-PPO, orient-then-go or oracle)",
    options: &[OPTIONS],
    // CLIP image and text are shared encoders; the point-goal policy is a controller's model.
    contracts: &[control::contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(SmartFactory { p: Arc::new(Smart::from_options(o, ctx)?) })),
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Matching {
    Clip,
    Oracle,
}

/// One scene floor's memory, shared by its episodes.
struct SceneMemory {
    exploration_steps: usize,
    /// Where the exploration went (for the coverage figures of the trace).
    explored: Vec<Point3>,
    observations: usize,
    events: usize,
    memory: SpatialMemory,
    stats: GraphStats,
    explore_seconds: f64,
    build_seconds: f64,
    /// Read from the run folder rather than explored in this invocation.
    reused: bool,
}

/// A scene the memory could not be built for: `too_small` is the per-episode error the issue
/// asks for (recorded, not a crash); anything else stops the run.
#[derive(Debug, Clone)]
struct SceneFailure {
    too_small: bool,
    message: String,
}

type SceneSlot = Arc<OnceLock<Result<Arc<SceneMemory>, SceneFailure>>>;

/// The pipeline's shared parts (models, options, the scenes' memories), built once per run.
pub struct Smart {
    clip: Arc<ViewEncoder>,
    clip_text: Option<(Arc<Model>, Arc<TextTokenizer>)>,
    matching: Matching,
    landmarks: LandmarkSource,
    em: EmArtConfig,
    sm: SmArtConfig,
    normalise: memory::Normalise,
    explore: ExploreConfig,
    controller: Box<dyn Controller>,
    controller_name: String,
    cache: FeatureCache,
    seed: u64,
    scenes: Mutex<BTreeMap<(String, u32), SceneSlot>>,
    run_dir: OnceLock<PathBuf>,
    /// What an exploration depends on besides the scene: a file made from anything else is
    /// refused when a resumed run reads it.
    made_from: String,
    nav_nanos: AtomicU64,
    nav_steps: AtomicU64,
    episodes: AtomicU64,
}

fn unit_param(o: &Options, key: &str, default: f64) -> Result<f64, AgentError> {
    let v = o.f64(key, default)?;
    if !(0.0..=1.0).contains(&v) {
        return Err(opt_err(key, format!("{v}: must lie in [0, 1]")));
    }
    Ok(v)
}

impl Smart {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let matching = match o.choice("matching", &["clip", "oracle"], "clip")? {
            "clip" => Matching::Clip,
            _ => Matching::Oracle,
        };
        let landmarks: LandmarkSource = o.choice("landmarks", &["annotations", "rules"], "annotations")?.parse().map_err(|e: landmarks::LandmarkError| opt_err("landmarks", e.to_string()))?;
        let pattern = match o.choice("pattern", &["pano", "partial"], "pano")? {
            "pano" => InputPattern::Pano,
            _ => InputPattern::Partial,
        };
        let normalise = match o.choice("normalise", &["minmax", "unit"], "minmax")? {
            "minmax" => memory::Normalise::MinMax,
            _ => memory::Normalise::Unit,
        };
        let (rho, beta, gamma) = (unit_param(&o, "rho", 0.98)?, unit_param(&o, "beta", 0.4)?, unit_param(&o, "gamma", 1e-4)?);
        let alpha = o.f64("alpha", ChannelParams::PAPER.alpha)?;
        if !(alpha.is_finite() && alpha >= 0.0) {
            return Err(opt_err("alpha", format!("{alpha}: must be finite and >= 0")));
        }
        let decay = o.f64("decay", 0.1)?;
        if !(decay > 0.0 && decay < 1.0) {
            return Err(opt_err("decay", format!("{decay}: must lie in (0, 1)")));
        }
        let channel = ChannelParams { alpha, beta, gamma, rho };
        let em = EmArtConfig { pattern, visual: channel, heading: channel, decay };
        let sm = SmArtConfig { alpha, gamma, ..SmArtConfig::default() };
        let bucket = o.f64("heading_bucket_deg", 30.0)?;
        if !(bucket > 0.0 && bucket <= 30.0 && (30.0 / bucket - (30.0 / bucket).round()).abs() < 1e-9) {
            return Err(opt_err("heading_bucket_deg", format!("{bucket}: must divide 30 degrees")));
        }
        let min_separation = o.f64("explore_min_separation", 1.0)?;
        if !(min_separation.is_finite() && min_separation >= 0.0) {
            return Err(opt_err("explore_min_separation", format!("{min_separation}: must be finite and >= 0")));
        }
        let explore = ExploreConfig { steps: o.positive("explore_steps")?.unwrap_or(500), points: o.positive("explore_points")?.unwrap_or(12), min_separation, seed: 0, heading_bucket_deg: bucket };
        let dir = PathBuf::from(o.str("models", "models/synthetic")?);
        let md = ModelDir::open(&dir, ctx)?;
        let clip = md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?;
        let clip_text = if matching == Matching::Clip {
            let m = md.load("clip_text", &enc::CLIP_TEXT)?;
            let tok = TextTokenizer::for_model(&m.path, "clip_text", crate::models::tokenize::CLIP_CONTEXT).map_err(model_err)?;
            Some((m, Arc::new(tok)))
        } else {
            None
        };
        let controller_name = o.choice("controller", &["pointgoal", "rotate-forward", "geodesic"], "pointgoal")?.to_string();
        let controller: Box<dyn Controller> = match controller_name.as_str() {
            "pointgoal" => Box::new(PointGoalController::new(md.load("pointgoal_policy", &control::contracts::POINTGOAL_POLICY)?, o.positive("executor_max_actions")?.unwrap_or(40), bucket)?),
            other => control::from_name(other, o.auto_bool("tryout")?)?,
        };
        let clip_digest = ctx.models.models().into_iter().find(|m| m.contract == "clip_image").map(|m| m.sha256).unwrap_or_default();
        let made_from = serde_json::json!({
            "explore_steps": explore.steps, "explore_points": explore.points, "explore_min_separation": explore.min_separation,
            "heading_bucket_deg": bucket, "seed": ctx.seed, "clip_image": clip_digest,
        })
        .to_string();
        Ok(Smart {
            clip,
            clip_text,
            matching,
            landmarks,
            em,
            sm,
            normalise,
            explore,
            controller,
            controller_name,
            cache: ctx.feature_cache(o.bool("cache", true)?),
            seed: ctx.seed,
            scenes: Mutex::new(BTreeMap::new()),
            run_dir: OnceLock::new(),
            made_from,
            nav_nanos: AtomicU64::new(0),
            nav_steps: AtomicU64::new(0),
            episodes: AtomicU64::new(0),
        })
    }

    fn exploration_path(&self, scene: &str, floor: u32) -> Option<PathBuf> {
        self.run_dir.get().map(|d| d.join("smart").join("exploration").join(exploration_file_name(scene, floor)))
    }

    /// The memory of the floor the agent stands on: built by the first episode that needs it.
    fn scene_memory(&self, env: &ReplayEnv) -> Result<Arc<SceneMemory>, SceneFailure> {
        let scene = env.capture().scene_id().to_string();
        let floor = env.map().floor;
        let slot = {
            let mut scenes = self.scenes.lock().unwrap_or_else(|e| e.into_inner());
            scenes.entry((scene.clone(), floor)).or_default().clone()
        };
        slot.get_or_init(|| self.build_memory(env, &scene, floor).map(Arc::new)).clone()
    }

    fn build_memory(&self, env: &ReplayEnv, scene: &str, floor: u32) -> Result<SceneMemory, SceneFailure> {
        let fail = |message: String| SceneFailure { too_small: false, message };
        let made_from = format!("{}|capture:{}", self.made_from, env.capture().digest());
        let path = self.exploration_path(scene, floor);
        let (ex, reused): (Exploration, bool) = match path.as_ref().filter(|p| p.exists()) {
            Some(p) => (explore::load(p, &made_from).map_err(|e| fail(e.to_string()))?, true),
            None => {
                let cfg = ExploreConfig { seed: crate::synth::plan::derive_seed(self.seed, &format!("smart-exploration/{scene}/{floor}")), ..self.explore.clone() };
                let ex = explore::explore(env.capture(), env.pose().position, &cfg, &self.clip, &self.cache).map_err(|e| {
                    let message = e.to_string();
                    SceneFailure { too_small: message.contains("too small to explore"), message }
                })?;
                if let Some(p) = &path {
                    explore::save(&ex, p, &made_from).map_err(|e| fail(e.to_string()))?;
                }
                (ex, false)
            }
        };
        let t = Instant::now();
        let (memory, events) = memory::build(&ex, self.em, &self.sm, self.normalise).map_err(|e| fail(format!("smart: memory of scene {scene}: {e}")))?;
        let stats = memory::stats(&memory);
        Ok(SceneMemory { exploration_steps: ex.steps, explored: ex.positions.clone(), observations: ex.len(), events, memory, stats, explore_seconds: ex.seconds, build_seconds: t.elapsed().as_secs_f64(), reused })
    }

    fn text_feature(&self, text: &str) -> Result<Vec<f32>, AgentError> {
        let (model, tok) = self.clip_text.as_ref().ok_or_else(|| AgentError::Failed("smart: CLIP matching without clip_text".into()))?;
        let (ids, _) = tok.encode_batch(&[text]).map_err(model_err)?;
        Ok(model.run_one(&[("input_ids", &ids)], "text_features").map_err(model_err)?.into_f32().unwrap_or_default())
    }
}

pub struct SmartFactory {
    pub p: Arc<Smart>,
}

impl AgentFactory for SmartFactory {
    fn name(&self) -> &str {
        "smart"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(SmartAgent { p: self.p.clone() }))
    }
    fn use_run_folder(&self, dir: &Path) {
        let _ = self.p.run_dir.set(dir.to_path_buf());
    }
    fn stats(&self) -> serde_json::Value {
        self.p.stats()
    }
}

impl Smart {
    fn stats(&self) -> serde_json::Value {
        let scenes = self.scenes.lock().unwrap_or_else(|e| e.into_inner());
        let mut per_scene = serde_json::Map::new();
        let (mut nodes, mut edges, mut len_sum, mut n_scenes, mut explore_s, mut build_s, mut explore_steps) = (0usize, 0usize, 0.0, 0usize, 0.0, 0.0, 0usize);
        for ((scene, floor), slot) in scenes.iter() {
            let Some(Ok(m)) = slot.get() else { continue };
            n_scenes += 1;
            nodes += m.stats.nodes;
            edges += m.stats.edges;
            len_sum += m.stats.edge_length * m.stats.edges as f64;
            explore_s += m.explore_seconds;
            build_s += m.build_seconds;
            explore_steps += m.exploration_steps;
            per_scene.insert(
                format!("{scene}/floor{floor}"),
                serde_json::json!({ "exploration_steps": m.exploration_steps, "observations": m.observations, "event_nodes": m.events, "graph": m.stats,
                    "explore_seconds": m.explore_seconds, "build_seconds": m.build_seconds, "reused": m.reused }),
            );
        }
        let per = |x: f64| if n_scenes == 0 { 0.0 } else { x / n_scenes as f64 };
        let steps = self.nav_steps.load(Ordering::Relaxed);
        serde_json::json!({
            "matching": if self.matching == Matching::Clip { "clip" } else { "oracle" },
            "landmarks": self.landmarks.name(),
            "pattern": if self.em.pattern == InputPattern::Pano { "pano" } else { "partial" },
            "rho": self.em.visual.rho,
            "controller": self.controller_name,
            "scenes_explored": n_scenes,
            "table_notes": [format!("SMART's TL, SR and SPL count navigation steps only: each scene's exploration ({:.0} steps per scene here) is not counted, as in the paper.", per(explore_steps as f64))],
            // Table 1's columns over the scenes this run explored (undirected edges), under the
            // paper's names (`vln table` reads them).
            "paper_metrics": {
                "nodes_total": nodes,
                "edges_per_scene": per(edges as f64),
                "nodes_per_scene": per(nodes as f64),
                "edge_length": if edges == 0 { 0.0 } else { len_sum / edges as f64 },
                "edges_per_node": if nodes == 0 { 0.0 } else { 2.0 * edges as f64 / nodes as f64 },
            },
            "exploration": { "steps_per_scene": per(explore_steps as f64), "seconds_per_scene": per(explore_s), "memory_build_seconds_per_scene": per(build_s) },
            "navigation": { "episodes": self.episodes.load(Ordering::Relaxed), "steps": steps, "seconds_per_step": self.nav_nanos.load(Ordering::Relaxed) as f64 / 1e9 / steps.max(1) as f64 },
            "scenes": per_scene,
            "feature_cache": self.cache.stats_json(),
        })
    }
}

/// The exploration file of a scene floor. Scene ids may be paths (VLN-CE's
/// `mp3d/<scan>/<scan>.glb`): every character but ASCII letters, digits, `-`, `_` and `.`
/// becomes `_`, so the file stays one name inside the run folder.
fn exploration_file_name(scene: &str, floor: u32) -> String {
    let safe: String = scene.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' }).collect();
    format!("{safe}-floor{floor}.safetensors")
}

#[derive(Debug, serde::Serialize)]
struct MatchTrace {
    landmark: String,
    node: usize,
    /// `P(v | l)` of the chosen node (None for the oracle matcher).
    probability: Option<f64>,
}

#[derive(Debug, Default, serde::Serialize)]
struct EpisodeTrace {
    /// Why the agent could not navigate (a scene too small to explore, an instruction the
    /// landmark extractor cannot read), else None.
    error: Option<String>,
    exploration_steps: usize,
    memory_nodes: usize,
    memory_edges: usize,
    landmarks: Vec<String>,
    matches: Vec<MatchTrace>,
    start_node: Option<usize>,
    path: Vec<usize>,
    path_positions: Vec<Point3>,
    /// Matched nodes the graph could not reach from the one before.
    skipped: Vec<usize>,
    navigation_steps: usize,
    /// Diagnostics, not used to act: geodesic distance from the goal to the nearest memory node
    /// and to the nearest explored position, metres (an oracle matcher cannot succeed
    /// where the exploration never came within the success radius).
    goal_to_memory_m: Option<f64>,
    goal_to_explored_m: Option<f64>,
}

pub struct SmartAgent {
    p: Arc<Smart>,
}

impl SmartAgent {
    /// The matched node sequence V and its trace.
    fn match_nodes(&self, env: &ReplayEnv, mem: &SpatialMemory, ctx: &EpisodeContext, trace: &mut EpisodeTrace) -> Result<Vec<usize>, AgentError> {
        let p = &self.p;
        match p.matching {
            Matching::Oracle => {
                // Geodesically nearest, as NE is geodesic: a node behind a wall is not near.
                let nearest = |field: &DistanceField| (0..mem.nodes.len()).map(|i| (i, field.distance(mem.nodes[i].position))).filter(|(_, d)| d.is_finite()).min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0))).map(|(i, _)| i);
                let mut v = Vec::new();
                for (i, pt) in ctx.episode.reference_path.iter().enumerate().skip(1) {
                    let Ok(field) = DistanceField::from_goal(env.map(), *pt) else { continue };
                    if let Some(n) = nearest(&field) {
                        trace.matches.push(MatchTrace { landmark: format!("viewpoint {i}"), node: n, probability: None });
                        v.push(n);
                    }
                }
                if let Some(n) = nearest(ctx.goal_field) {
                    trace.matches.push(MatchTrace { landmark: "goal".into(), node: n, probability: None });
                    v.push(n);
                }
                Ok(v)
            }
            Matching::Clip => {
                trace.landmarks = match landmarks::extract(ctx.episode, p.landmarks) {
                    Ok(l) => l,
                    Err(e) => {
                        // No landmarks to match (a non-English instruction for the rules, a file
                        // without annotations): recorded, and the agent stays where it is.
                        trace.error = Some(e.to_string());
                        return Ok(Vec::new());
                    }
                };
                let texts: Vec<Vec<f32>> = trace.landmarks.iter().map(|l| p.text_feature(&matcher::prompt(l))).collect::<Result<_, _>>()?;
                let nodes: Vec<Vec<f32>> = mem.nodes.iter().map(|n| n.embedding.clone()).collect();
                let dim = nodes.first().map_or(0, |n| n.len());
                let s = matcher::similarity(&nodes, &texts, dim).map_err(|e| AgentError::Failed(format!("smart: clip_text and clip_image disagree: {e}")))?;
                let probs = matcher::node_probabilities(&s, matcher::LOGIT_SCALE);
                let best = matcher::best_nodes(&probs);
                for (l, (n, pr)) in trace.landmarks.iter().zip(&best) {
                    trace.matches.push(MatchTrace { landmark: l.clone(), node: *n, probability: Some(*pr) });
                }
                Ok(best.into_iter().map(|(n, _)| n).collect())
            }
        }
    }
}

impl Agent for SmartAgent {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        let p = self.p.clone();
        p.episodes.fetch_add(1, Ordering::Relaxed);
        let mut trace = EpisodeTrace::default();
        let scene = match p.scene_memory(env) {
            Ok(m) => m,
            Err(f) if f.too_small => {
                // The per-episode error: recorded in the trace, the episode stopped.
                trace.error = Some(f.message);
                env.step(Action::Stop);
                return serde_json::to_value(&trace).map_err(|e| AgentError::Failed(format!("smart trace: {e}")));
            }
            Err(f) => return Err(AgentError::Failed(f.message)),
        };
        let t = Instant::now();
        let mem = &scene.memory;
        trace.exploration_steps = scene.exploration_steps;
        trace.memory_nodes = scene.stats.nodes;
        trace.memory_edges = scene.stats.edges;
        let d = |q: &Point3| ctx.goal_field.distance(*q);
        trace.goal_to_memory_m = mem.nodes.iter().map(|n| d(&n.position)).min_by(f64::total_cmp);
        trace.goal_to_explored_m = scene.explored.iter().map(d).min_by(f64::total_cmp);
        let targets = self.match_nodes(env, mem, ctx, &mut trace)?;
        let start = memory::nearest_node(mem, env.pose().position).ok_or_else(|| AgentError::Failed("smart: the memory has no node".into()))?;
        let (path, skipped) = memory::plan_through(mem, start, &targets);
        trace.start_node = Some(start);
        trace.skipped = skipped;
        trace.path_positions = path.iter().map(|&n| mem.nodes[n].position).collect();
        trace.path = path;
        let mut controller = p.controller.start(env, ctx)?;
        // The start node is where the agent already is; walk the rest.
        controller.follow(env, trace.path_positions.get(1..).unwrap_or(&[]))?;
        if !env.is_done() {
            env.step(Action::Stop);
        }
        trace.navigation_steps = env.steps();
        p.nav_steps.fetch_add(env.steps() as u64, Ordering::Relaxed);
        p.nav_nanos.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        serde_json::to_value(&trace).map_err(|e| AgentError::Failed(format!("smart trace: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exploration_files_are_one_name_whatever_the_scene_id() {
        assert_eq!(exploration_file_name("synth_s00", 0), "synth_s00-floor0.safetensors");
        assert_eq!(exploration_file_name("mp3d/1LXtFkjw3qL/1LXtFkjw3qL.glb", 2), "mp3d_1LXtFkjw3qL_1LXtFkjw3qL.glb-floor2.safetensors");
        assert_eq!(exploration_file_name("../x y", 1), ".._x_y-floor1.safetensors");
    }
}

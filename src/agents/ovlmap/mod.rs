//! OVL-MAP (seed 002: "OVL-MAP: An Online Visual Language Map Approach for Vision-and-Language
//! Navigation in Continuous Environments") as a composition of shared parts:
//!
//! 1. perception: the single forward RGB-D camera (`perception::ForwardView`); LSeg pixel
//!    embeddings of it (`lseg_image`), CLIP image and DD-PPO depth features of it;
//! 2. map: the online vision-language grid map (`maps::grid::GridMap`, Eq. 1-4), weighted by
//!    the instruction's CLIP text feature; or the fixed-label "semantic map" of Table IV;
//! 3. waypoints (`waypoints`): the waypoint module (instruction attention over the map, region
//!    pooling, the LSTM of Eq. 6-7, `ovl_waypoint`) or an oracle sub-goal on the shortest path;
//!    with optional noise y + alpha N(0, sigma^2) (Fig. 6);
//! 4. action decision (`agents::control`): the DD-PPO point-goal policy (`pointgoal`), ETPNav's
//!    rotate-then-forward, the geodesic (FMM-like) follower, or on Robo-VLN velocity commands.
//!
//! The map is updated once per planning step from the forward view (the paper updates it at
//! every time step; a planning step here is one sub-goal), which keeps LSeg to one call per
//! sub-goal.

pub mod contracts;
pub mod waypoints;

use super::control::{self, pointgoal::PointGoalController, velocity_lstm::VelocityLstm, Controller};
use super::options::{opt_err, Options};
use super::perception::{contracts as enc, model_err, ForwardView, ModelDir, ViewInput};
use super::registry::{AgentSpec, OptionSpec};
use super::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use crate::geometry::Point3;
use crate::maps::grid::{self, Camera, FeatureImage, GridConfig, GridMap, UpdateRule};
use crate::maps::SpatialMap;
use crate::models::{FeatureCache, Model, Tensor, TextTokenizer};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use waypoints::{ModelWaypoints, Noise, OracleWaypoints, SubGoal, WaypointSource};

pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "models", default: "\"models/synthetic\"", about: "the model folder (lseg_image, clip_image, clip_text, depth_encoder, text_encoder, ovl_waypoint*, pointgoal_policy, ovl_velocity)" },
    OptionSpec { key: "waypoints", default: "\"model\"", about: "\"model\" (the waypoint module, Eq. 6-7) or \"oracle\" (the point oracle_lookahead metres along the shortest path)" },
    OptionSpec { key: "waypoint_model", default: "\"ovl_waypoint\"", about: "the waypoint module's file stem: ovl_waypoint (full), ovl_waypoint_no_attention (Table III row 2), ovl_waypoint_rgbd (no map, row 1)" },
    OptionSpec { key: "executor", default: "\"pointgoal\"", about: "\"pointgoal\" (DD-PPO policy), \"rotate-forward\" (ETPNav), \"geodesic\" (oracle follower, the FMM executor's role), \"velocity-oracle\" or \"velocity-lstm\" (Robo-VLN, Eq. 10-11)" },
    OptionSpec { key: "map", default: "\"open-vocabulary\"", about: "\"open-vocabulary\" (LSeg features, the paper's OVL map), \"fixed-labels\" (each pixel as its nearest palette label: Table IV's semantic map) or \"none\"" },
    OptionSpec { key: "map_size", default: "20.0", about: "side of the square grid map, metres (Table V: 15, 20, 25)" },
    OptionSpec { key: "map_resolution", default: "0.05", about: "grid cell side, metres (Fig. 5: 0.03, 0.05, 0.10)" },
    OptionSpec { key: "map_update", default: "\"paper\"", about: "Eq. 3 as printed (\"paper\"), \"running-mean\" ((alpha M_hat + n M) / (n + 1)) or \"plain\" (alpha = 1)" },
    OptionSpec { key: "map_tokens", default: "24", about: "the waypoint module sees the map as G x G tokens around the agent" },
    OptionSpec { key: "map_pixel_stride", default: "2", about: "back-project every k-th depth pixel in each direction" },
    OptionSpec { key: "map_memory_limit_mb", default: "8192", about: "refuse a run whose maps could need more than this (worst case x concurrent episodes), MiB" },
    OptionSpec { key: "waypoint_noise", default: "0.0", about: "alpha of Fig. 6: the sub-goal becomes y + alpha N(0, sigma^2) per axis" },
    OptionSpec { key: "waypoint_noise_sigma", default: "1.0", about: "sigma of the sub-goal noise, metres" },
    OptionSpec { key: "stop_threshold", default: "0.5", about: "the waypoint module stops the episode when sigmoid(stop_logit) exceeds this" },
    OptionSpec { key: "oracle_lookahead", default: "2.0", about: "oracle waypoints: the sub-goal this far along the shortest path, metres" },
    OptionSpec { key: "oracle_stop_distance", default: "1.0", about: "oracle waypoints: STOP within this geodesic distance of the goal, metres" },
    OptionSpec { key: "max_planning_steps", default: "40", about: "sub-goals per episode" },
    OptionSpec { key: "executor_max_actions", default: "40", about: "low-level actions (or velocity commands) per sub-goal before the executor gives up on it" },
    OptionSpec { key: "tryout", default: "\"auto\"", about: "rotate-forward's tryout on collisions: true, false or \"auto\"" },
    OptionSpec { key: "cache", default: "true", about: "the per-run feature cache (CLIP and depth features of the forward view)" },
    OptionSpec { key: "heading_bucket_deg", default: "1.0", about: "the forward view is rendered at the heading snapped to this" },
];

pub const AGENT: AgentSpec = AgentSpec {
    name: "ovl-map",
    about: "OVL-MAP: online vision-language grid map from the forward view (LSeg, Eq. 1-4), waypoint LSTM with instruction attention (Eq. 6-7), DD-PPO point-goal executor or Robo-VLN velocities",
    options: &[OPTIONS],
    contracts: &[contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(OvlMapFactory { p: Arc::new(OvlMap::from_options(o, ctx)?) })),
};

/// What a planning step's time went to (the split: map update / waypoint / policy).
#[derive(Debug, Clone, Copy)]
enum Stage {
    Perception = 0,
    Text = 1,
    MapUpdate = 2,
    Waypoint = 3,
    Policy = 4,
}
const STAGES: [&str; 5] = ["perception", "text", "map_update", "waypoint", "policy"];

#[derive(Debug, Default)]
struct Timings {
    nanos: [AtomicU64; 5],
    planning_steps: AtomicU64,
    episodes: AtomicU64,
    map_bytes_max: AtomicU64,
    map_bytes_sum: AtomicU64,
}

impl Timings {
    fn add(&self, s: Stage, d: Duration) {
        self.nanos[s as usize].fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }
    fn json(&self) -> serde_json::Value {
        let steps = self.planning_steps.load(Ordering::Relaxed).max(1) as f64;
        let episodes = self.episodes.load(Ordering::Relaxed);
        let per_step: serde_json::Map<_, _> = STAGES.iter().enumerate().map(|(i, n)| (n.to_string(), serde_json::json!(self.nanos[i].load(Ordering::Relaxed) as f64 / 1e9 / steps))).collect();
        serde_json::json!({
            "planning_steps": self.planning_steps.load(Ordering::Relaxed),
            "episodes": episodes,
            "seconds_per_planning_step": per_step,
            "map_bytes_per_episode": {
                "max": self.map_bytes_max.load(Ordering::Relaxed),
                "mean": self.map_bytes_sum.load(Ordering::Relaxed) as f64 / episodes.max(1) as f64,
            },
        })
    }
}

/// What the map needs per episode besides the view.
struct MapParts {
    lseg: Arc<Model>,
    /// The instruction's feature I of Eq. 4: CLIP text, in LSeg's embedding space.
    clip_text: (Arc<Model>, Arc<TextTokenizer>),
    /// Table IV's semantic map: the fixed label set's text features (K x D, row-major).
    labels: Option<Vec<f32>>,
    config: GridConfig,
}

/// The pipeline's shared parts (models, options), built once per run.
pub struct OvlMap {
    map: Option<MapParts>,
    waypoints: Box<dyn WaypointSource>,
    controller: Box<dyn Controller>,
    noise: Noise,
    tokens: usize,
    max_planning_steps: usize,
    bucket: f64,
    cache: FeatureCache,
    timings: Arc<Timings>,
    models: Option<PathBuf>,
    executor: String,
}

/// LSeg's (and CLIP's) embedding width: the map's D.
pub const MAP_DIM: usize = 512;

impl OvlMap {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let wp = o.choice("waypoints", &["model", "oracle"], "model")?;
        let executor = o.choice("executor", &["pointgoal", "rotate-forward", "geodesic", "velocity-oracle", "velocity-lstm"], "pointgoal")?;
        let map_kind = o.choice("map", &["open-vocabulary", "fixed-labels", "none"], "open-vocabulary")?;
        let size_m = o.f64("map_size", 20.0)?;
        let resolution = o.f64("map_resolution", 0.05)?;
        if !(size_m > 0.0 && size_m <= 200.0) {
            return Err(opt_err("map_size", format!("{size_m}: must be in (0, 200] metres")));
        }
        if !(resolution >= 0.005 && resolution <= size_m) {
            return Err(opt_err("map_resolution", format!("{resolution}: must be in [0.005, map_size] metres")));
        }
        let rule = match o.choice("map_update", &["paper", "running-mean", "plain"], "paper")? {
            "paper" => UpdateRule::Paper,
            "running-mean" => UpdateRule::RunningMean,
            _ => UpdateRule::Plain,
        };
        let tokens = o.positive("map_tokens")?.unwrap_or(24);
        let stride = o.positive("map_pixel_stride")?.unwrap_or(2);
        let limit_mb = o.f64("map_memory_limit_mb", 8192.0)?;
        let alpha = o.f64("waypoint_noise", 0.0)?;
        let sigma = o.f64("waypoint_noise_sigma", 1.0)?;
        if !(alpha >= 0.0 && sigma >= 0.0 && alpha.is_finite() && sigma.is_finite()) {
            return Err(opt_err("waypoint_noise", "alpha and sigma must be finite and >= 0"));
        }
        let bucket = o.f64("heading_bucket_deg", 1.0)?;
        if !(bucket > 0.0 && bucket <= 30.0) {
            return Err(opt_err("heading_bucket_deg", "must be in (0, 30]"));
        }
        let max_planning_steps = o.positive("max_planning_steps")?.unwrap_or(40);
        let max_actions = o.positive("executor_max_actions")?.unwrap_or(40);
        let dir = PathBuf::from(o.str("models", "models/synthetic")?);
        let waypoint_stem = o.str("waypoint_model", "ovl_waypoint")?;
        let needs_models = wp == "model" || map_kind != "none" || executor == "pointgoal" || executor == "velocity-lstm";
        let md = if needs_models { Some(ModelDir::open(&dir, ctx)?) } else { None };
        let m = || md.as_ref().ok_or_else(|| AgentError::Failed("ovl-map: no model folder".into()));
        let timings = Arc::new(Timings::default());

        // The waypoint module first: a model without map inputs (Table III row 1) needs no map.
        let waypoints: Box<dyn WaypointSource> = if wp == "model" {
            let md = m()?;
            let model = md.load(waypoint_stem, &contracts::OVL_WAYPOINT)?;
            Box::new(ModelWaypoints::new(
                model,
                md.text("text_encoder", crate::models::tokenize::R2R_MAX_TOKENS)?,
                md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?,
                md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                o.f64("stop_threshold", 0.5)?,
            )?)
        } else {
            Box::new(OracleWaypoints { lookahead: o.f64("oracle_lookahead", 2.0)?, stop_distance: o.f64("oracle_stop_distance", 1.0)? })
        };
        let map = if map_kind == "none" || !waypoints.uses_map() {
            None
        } else {
            // Refuse before the run what the machine could not hold (the bad input).
            let config = GridConfig { size_m, resolution, dim: MAP_DIM, rule, stride, ..GridConfig::default() };
            config.check().map_err(|e| opt_err("map_resolution", e.to_string()))?;
            let worst = grid::dense_bytes(size_m, resolution, MAP_DIM);
            grid::check_budget_here(worst, ctx.workers.max(1), (limit_mb * 1024.0 * 1024.0) as u64).map_err(|e| opt_err("map_memory_limit_mb", e.to_string()))?;
            let md = m()?;
            let clip_text = md.load("clip_text", &enc::CLIP_TEXT)?;
            let tok = TextTokenizer::for_model(&clip_text.path, "clip_text", crate::models::tokenize::CLIP_CONTEXT).map_err(model_err)?;
            let clip_text = (clip_text, Arc::new(tok));
            let labels = if map_kind == "fixed-labels" { Some(label_features(&md.dir, &clip_text)?) } else { None };
            Some(MapParts { lseg: md.load("lseg_image", &contracts::LSEG_IMAGE)?, clip_text, labels, config })
        };
        let cache = o.bool("cache", true)?;
        let controller: Box<dyn Controller> = match executor {
            "pointgoal" => Box::new(PointGoalController::new(m()?.load("pointgoal_policy", &contracts::POINTGOAL_POLICY)?, max_actions, bucket)?),
            "velocity-lstm" => {
                let md = m()?;
                Box::new(VelocityLstm::new(
                    md.load("ovl_velocity", &contracts::OVL_VELOCITY)?,
                    md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?,
                    md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                    max_actions,
                    bucket,
                    cache,
                )?)
            }
            other => control::from_name(other, o.auto_bool("tryout")?)?,
        };
        Ok(OvlMap {
            map,
            waypoints,
            controller,
            noise: Noise { alpha, sigma },
            tokens,
            max_planning_steps,
            bucket,
            cache: ctx.feature_cache(cache),
            timings,
            models: md.map(|m| m.dir),
            executor: executor.to_string(),
        })
    }
}

/// The fixed label set of the semantic-map variant: the palette's concept names in the model
/// folder (`palette.json`, as the synthetic world's objects are named), through CLIP text.
fn label_features(dir: &std::path::Path, clip_text: &(Arc<Model>, Arc<TextTokenizer>)) -> Result<Vec<f32>, AgentError> {
    let path = dir.join("palette.json");
    let text = std::fs::read_to_string(&path).map_err(|e| opt_err("map", format!("\"fixed-labels\" needs the label set {}: {e}", path.display())))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| opt_err("map", format!("{}: {e}", path.display())))?;
    let names: Vec<String> = v["entries"].as_array().map(|a| a.iter().filter_map(|e| e["name"].as_str().map(String::from)).collect()).unwrap_or_default();
    if names.is_empty() {
        return Err(opt_err("map", format!("{}: no `entries[].name` labels", path.display())));
    }
    let mut out = Vec::with_capacity(names.len() * MAP_DIM);
    for n in &names {
        out.extend(text_feature(clip_text, n)?);
    }
    Ok(out)
}

fn text_feature(clip_text: &(Arc<Model>, Arc<TextTokenizer>), text: &str) -> Result<Vec<f32>, AgentError> {
    let (ids, _) = clip_text.1.encode_batch(&[text]).map_err(model_err)?;
    let f = clip_text.0.run_one(&[("input_ids", &ids)], "text_features").map_err(model_err)?.into_f32().unwrap_or_default();
    if f.len() != MAP_DIM {
        return Err(AgentError::Failed(format!("clip_text returned {} values, the map holds {MAP_DIM}", f.len())));
    }
    Ok(f)
}

pub struct OvlMapFactory {
    pub p: Arc<OvlMap>,
}

impl AgentFactory for OvlMapFactory {
    fn name(&self) -> &str {
        "ovl-map"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(OvlMapAgent { p: self.p.clone() }))
    }
    fn stats(&self) -> serde_json::Value {
        self.p.stats()
    }
}

impl OvlMap {
    fn stats(&self) -> serde_json::Value {
        serde_json::json!({
            "waypoints": self.waypoints.name(),
            "executor": self.executor,
            "map": self.map.as_ref().map(|m| serde_json::json!({
                "kind": if m.labels.is_some() { "fixed-labels" } else { "open-vocabulary" },
                "size_m": m.config.size_m, "resolution_m": m.config.resolution, "update": m.config.rule.name(), "dim": MAP_DIM, "pixel_stride": m.config.stride,
                "worst_case_bytes": grid::dense_bytes(m.config.size_m, m.config.resolution, MAP_DIM),
            })),
            "models": self.models.as_ref().map(|d| d.display().to_string()),
            "feature_cache": self.cache.stats_json(),
            "timings": self.timings.json(),
        })
    }
}

/// One episode's map: the grid and the instruction feature that weights its updates.
struct EpisodeMap {
    grid: GridMap,
    instruction: Vec<f32>,
}

#[derive(Debug, serde::Serialize)]
struct StepTrace {
    step: usize,
    position: Point3,
    heading: f64,
    /// The sub-goal in the agent's frame (forward, left), metres, after noise; None for STOP.
    subgoal: Option<[f64; 2]>,
    target: Option<Point3>,
    stop_prob: Option<f64>,
    /// Why the episode stopped at this step.
    stop: Option<&'static str>,
    actions: usize,
    map_cells: Option<usize>,
}

#[derive(Debug, serde::Serialize)]
struct EpisodeTraceOut {
    waypoints: String,
    executor: String,
    steps: Vec<StepTrace>,
    map: Option<serde_json::Value>,
}

pub struct OvlMapAgent {
    p: Arc<OvlMap>,
}

/// Salt of the waypoint-noise stream, so it never repeats another stage's draws.
const NOISE_SALT: u64 = 0x6f76_6c2d_6d61_7021;

impl Agent for OvlMapAgent {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        use rand::SeedableRng;
        let p = &*self.p;
        p.timings.episodes.fetch_add(1, Ordering::Relaxed);
        let mut controller = p.controller.start(env, ctx)?;
        let t = Instant::now();
        let mut source = p.waypoints.start_episode(env, ctx)?;
        let mut map = match &p.map {
            Some(m) => Some(EpisodeMap {
                grid: GridMap::new(m.config, env.pose().position).map_err(|e| AgentError::Failed(format!("ovl-map: {e}")))?,
                instruction: text_feature(&m.clip_text, &ctx.episode.instruction.instruction_text)?,
            }),
            None => None,
        };
        p.timings.add(Stage::Text, t.elapsed());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(ctx.seed ^ NOISE_SALT);
        let mut out = EpisodeTraceOut { waypoints: p.waypoints.name().into(), executor: p.executor.clone(), steps: Vec::new(), map: None };
        for step in 0..p.max_planning_steps {
            if env.is_done() {
                break;
            }
            p.timings.planning_steps.fetch_add(1, Ordering::Relaxed);
            let t0 = Instant::now();
            let view = ForwardView::new(env, p.bucket)?;
            let pixels = match (&p.map, &map) {
                (Some(m), Some(_)) => Some(view.pixel_embeddings(&m.lseg)?),
                _ => None,
            };
            p.timings.add(Stage::Perception, t0.elapsed());
            let t1 = Instant::now();
            let tokens = match (&p.map, map.as_mut(), pixels) {
                (Some(parts), Some(em), Some(px)) => {
                    update_map(parts, em, &view, &px, env)?;
                    Some(em.grid.egocentric_tokens(&view.pose, p.tokens).map_err(|e| AgentError::Failed(format!("ovl-map: {e}")))?)
                }
                _ => None,
            };
            p.timings.add(Stage::MapUpdate, t1.elapsed());
            let t2 = Instant::now();
            let input = waypoints::StepInput { env, view: &view, cache: &p.cache, map: tokens.as_ref(), grid: p.tokens };
            let goal = source.next(&input, ctx)?;
            p.timings.add(Stage::Waypoint, t2.elapsed());
            let pose = view.pose;
            let mut st = StepTrace { step, position: env.pose().position, heading: env.pose().heading, subgoal: None, target: None, stop_prob: None, stop: None, actions: 0, map_cells: map.as_ref().map(|m| m.grid.observed_cells()) };
            let t3 = Instant::now();
            let before = env.steps();
            match goal {
                SubGoal::Stop { stop_prob, reason } => {
                    st.stop_prob = stop_prob;
                    st.stop = Some(reason);
                }
                SubGoal::Go { forward, left, stop_prob } => {
                    let (forward, left) = p.noise.apply(forward, left, &mut rng);
                    let target = waypoints::to_world(&pose, forward, left);
                    st.subgoal = Some([forward, left]);
                    st.target = Some(target);
                    st.stop_prob = stop_prob;
                    controller.go_to(env, target)?;
                }
            }
            if st.stop.is_none() && step + 1 == p.max_planning_steps {
                st.stop = Some("max_planning_steps");
            }
            let stop = st.stop.is_some();
            if stop {
                stop_episode(env)?;
            }
            st.actions = env.steps() - before;
            p.timings.add(Stage::Policy, t3.elapsed());
            out.steps.push(st);
            if stop {
                break;
            }
        }
        if let Some(m) = &map {
            // the trace sees the map as any map: its kind, memory and summary
            let m: &dyn SpatialMap = &m.grid;
            let bytes = m.memory_bytes();
            p.timings.map_bytes_sum.fetch_add(bytes, Ordering::Relaxed);
            p.timings.map_bytes_max.fetch_max(bytes, Ordering::Relaxed);
            out.map = Some(serde_json::json!({ "kind": m.kind(), "memory_bytes": bytes, "summary": m.trace() }));
        }
        serde_json::to_value(&out).map_err(|e| AgentError::Failed(format!("ovl-map trace: {e}")))
    }
}

/// STOP in the episode's action space: the action, or habitat's zero velocity command.
fn stop_episode(env: &mut ReplayEnv) -> Result<(), AgentError> {
    match env.action_space().velocity().copied() {
        Some(v) => {
            let (l, a) = v.stop_command();
            env.step_velocity(l, a)?;
        }
        None => {
            env.step(Action::Stop);
        }
    }
    Ok(())
}

/// Eq. 1-4 for one view: the pixel embeddings (or their nearest fixed labels) back-projected
/// with the view's depth and pose into the grid, weighted by the instruction.
fn update_map(parts: &MapParts, em: &mut EpisodeMap, view: &ForwardView, pixels: &Tensor, env: &ReplayEnv) -> Result<(), AgentError> {
    let err = |e: grid::GridError| AgentError::Failed(format!("ovl-map: map update: {e}"));
    let [c, h, w] = pixels.shape[..] else {
        return Err(AgentError::Failed(format!("ovl-map: lseg_image gave shape {:?}, expected (C, H, W)", pixels.shape)));
    };
    let data = pixels.as_f32().ok_or_else(|| AgentError::Failed("ovl-map: lseg_image must give float32".into()))?;
    let image = FeatureImage { channels: c, height: h, width: w, data };
    let camera = Camera::depth_of(env.profile()).map_err(err)?;
    match &parts.labels {
        Some(labels) => {
            let (fixed, _) = grid::nearest_labels(&image, labels).map_err(err)?;
            let image = FeatureImage { data: &fixed, ..image };
            em.grid.update(&camera, &view.pose, &view.depth_m, &image, &em.instruction).map_err(err)?;
        }
        None => {
            em.grid.update(&camera, &view.pose, &view.depth_m, &image, &em.instruction).map_err(err)?;
        }
    }
    Ok(())
}

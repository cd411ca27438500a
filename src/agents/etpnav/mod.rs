//! ETPNav (An et al., "ETPNav: Evolving Topological Planning for Vision-Language Navigation
//! in Continuous Environments") as a pipeline of swappable stages:
//!
//! 1. observation: 12 views at 30 degrees (`perception::Panorama`, cached per view);
//! 2. waypoints (`stages::WaypointStage`): `model` (depth encoder -> waypoint predictor ->
//!    `waypoints::peaks`) or `oracle` (the scene's navigation graph);
//! 3. node encoding (`stages::NodeEncoderStage`): ETPNav's panorama encoder (or none for the
//!    oracle planner);
//! 4. topological map (`maps::topo::TopoMap`);
//! 5. planner (`planner::PlannerStage`): `model` (text encoder once per episode + graph
//!    planner) or `oracle` (ghost nearest the goal by geodesic distance); STOP rule in
//!    `planner::decide`;
//! 6. low-level control (`agents::control`: ETPNav's rotate-then-forward with tryout, or the
//!    geodesic follower).
//!
//! Variants (MV-Topo, FILD-Nav) start from the backbone's parts ([`Pipeline::from_options`]), replace the
//! stages they change, and run the same episode loop ([`EtpnavAgent`]). Per-episode state
//! lives in the episode's [`EpisodeState`], which the loop creates at reset.

pub mod contracts;
pub mod planner;
pub mod stages;
pub mod trace;
pub mod waypoints;

use super::control::{self, Controller};
use super::options::{opt_err, Options};
use super::perception::{ModelDir, Panorama, ViewInput};
use super::registry::{AgentSpec, OptionSpec};
use super::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext, EpisodeState};
use crate::env::{Action, ReplayEnv};
use crate::maps::topo::{Entry, TopoMap, LOC_THRESHOLD};
use crate::models::FeatureCache;
use planner::{decide, Decision, ModelPlanner, OraclePlanner, PlanInput, PlannerStage};
use stages::{ModelWaypoints, NoFeatures, NodeEncoderStage, OracleWaypoints, PanoramaNodeEncoder, StepCtx, WaypointStage};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Pipeline stages whose time the factory reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Per-view encoders (CLIP image, depth), cache lookups and view rendering on misses.
    Encoders = 0,
    /// Instruction encoder (once per episode).
    Text = 1,
    /// Waypoint predictor and heatmap post-processing.
    Waypoints = 2,
    /// Panorama encoder (node and ghost features).
    Panorama = 3,
    /// Topological map update and the planner's graph inputs.
    Map = 4,
    /// Graph planner.
    Planner = 5,
    /// Low-level control (all actions of a planning step).
    Control = 6,
}

const STAGE_NAMES: [&str; 7] = ["encoders", "text_encoder", "waypoint_prediction", "panorama_encoder", "map_update", "planner", "control"];

#[derive(Debug, Default)]
pub struct Timings {
    nanos: [AtomicU64; 7],
    pub planning_steps: AtomicU64,
    pub episodes: AtomicU64,
    pub tryouts: AtomicU64,
}

impl Timings {
    pub fn add(&self, s: Stage, d: Duration) {
        self.nanos[s as usize].fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }

    pub fn json(&self) -> serde_json::Value {
        let steps = self.planning_steps.load(Ordering::Relaxed).max(1) as f64;
        let mut per_step = serde_json::Map::new();
        let mut total = serde_json::Map::new();
        for (i, n) in STAGE_NAMES.iter().enumerate() {
            let s = self.nanos[i].load(Ordering::Relaxed) as f64 / 1e9;
            per_step.insert(n.to_string(), serde_json::json!(s / steps));
            total.insert(n.to_string(), serde_json::json!(s));
        }
        serde_json::json!({
            "planning_steps": self.planning_steps.load(Ordering::Relaxed),
            "episodes": self.episodes.load(Ordering::Relaxed),
            "tryouts": self.tryouts.load(Ordering::Relaxed),
            "seconds_per_planning_step": per_step,
            "seconds_total": total,
        })
    }
}

/// Options that are not a stage.
#[derive(Debug, Clone)]
pub struct PipelineOptions {
    pub heading_bucket_deg: f64,
    /// None: 15 for R2R-CE, 25 for RxR-CE (ETPNav's IL.max_traj_len), from the profile.
    pub max_traj_len: Option<usize>,
    pub loc_threshold: f64,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions { heading_bucket_deg: 1.0, max_traj_len: None, loc_threshold: LOC_THRESHOLD }
    }
}

/// ETPNav's own options: its model folder and which of its stages are models.
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "models", default: "\"models/synthetic\"", about: "the model folder (frozen encoders, waypoint predictor, text/panorama encoders, planner)" },
    OptionSpec { key: "waypoints", default: "\"model\"", about: "\"model\" (depth encoder + waypoint predictor + ETPNav's NMS) or \"oracle\" (the navigation graph)" },
    OptionSpec { key: "planner", default: "\"model\"", about: "\"model\" (text encoder + graph planner) or \"oracle\" (the ghost nearest the goal)" },
    OptionSpec { key: "cache", default: "true", about: "the per-run feature cache" },
];

/// The backbone's map, control and oracle options, shared by every pipeline built on it
/// (ETPNav, its variants, monoVLN) and read once by [`BackboneOptions::parse`].
pub const BACKBONE_OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "controller", default: "\"rotate-forward\"", about: "\"rotate-forward\" (ETPNav's control) or \"geodesic\" (an oracle follower of the planner's targets)" },
    OptionSpec { key: "tryout", default: "\"auto\"", about: "rotate-forward's tryout on collisions: true, false or \"auto\" (when the profile does not slide)" },
    OptionSpec { key: "heading_bucket_deg", default: "1.0", about: "views are rendered at headings snapped to this (must divide 30)" },
    OptionSpec { key: "max_traj_len", default: "15 / 25", about: "planning steps (R2R-CE / RxR-CE, ETPNav's IL.max_traj_len)" },
    OptionSpec { key: "loc_threshold", default: "0.5", about: "ETPNav's loc_noise: waypoints within it of a node or ghost merge, metres" },
    OptionSpec { key: "oracle_range", default: "3.5", about: "oracle waypoints: graph viewpoints within this, metres" },
    OptionSpec { key: "oracle_probes", default: "true", about: "oracle waypoints: also the control's executable end points in the 12 view directions" },
    OptionSpec { key: "oracle_stop_distance", default: "1.5", about: "oracle planner: STOP within this geodesic distance, metres" },
    OptionSpec { key: "text_encoder_rxr", default: "\"text_encoder_rxr\"", about: "the RxR-CE text encoder's file stem (used when present)" },
];

/// [`BACKBONE_OPTIONS`] as read from an agent's options.
pub struct BackboneOptions {
    pub controller: Box<dyn Controller>,
    pub pipeline: PipelineOptions,
    oracle_range: f64,
    oracle_probes: bool,
    oracle_stop_distance: f64,
    text_encoder_rxr: String,
}

impl BackboneOptions {
    pub fn parse(o: &Options) -> Result<Self, AgentError> {
        let bucket = o.f64("heading_bucket_deg", 1.0)?;
        let per_view = 30.0 / bucket;
        if !(bucket > 0.0 && bucket <= 30.0 && (per_view - per_view.round()).abs() < 1e-9) {
            return Err(opt_err("heading_bucket_deg", "must divide 30 degrees (e.g. 1, 3, 15)"));
        }
        let loc_threshold = o.f64("loc_threshold", LOC_THRESHOLD)?;
        if !(loc_threshold > 0.0) {
            return Err(opt_err("loc_threshold", "must be positive"));
        }
        Ok(BackboneOptions {
            controller: control::from_name(o.str("controller", "rotate-forward")?, o.auto_bool("tryout")?)?,
            pipeline: PipelineOptions { heading_bucket_deg: bucket, max_traj_len: o.positive("max_traj_len")?, loc_threshold },
            oracle_range: o.f64("oracle_range", 3.5)?,
            oracle_probes: o.bool("oracle_probes", true)?,
            oracle_stop_distance: o.f64("oracle_stop_distance", 1.5)?,
            text_encoder_rxr: o.str("text_encoder_rxr", "text_encoder_rxr")?.to_string(),
        })
    }

    /// The navigation graph's viewpoints as waypoints.
    pub fn oracle_waypoints(&self) -> OracleWaypoints {
        OracleWaypoints { range: self.oracle_range, min_distance: self.pipeline.loc_threshold, probes: self.oracle_probes }
    }

    /// The ghost nearest the goal.
    pub fn oracle_planner(&self) -> OraclePlanner {
        OraclePlanner { stop_distance: self.oracle_stop_distance }
    }

    /// The graph planner with its text encoders from `md` (the RxR-CE one when the folder has it).
    pub fn model_planner(&self, md: &ModelDir, timings: Arc<Timings>) -> Result<ModelPlanner, AgentError> {
        let text_rxr = if md.path(&self.text_encoder_rxr).is_file() { Some(md.text(&self.text_encoder_rxr, crate::models::tokenize::RXR_MAX_TOKENS)?) } else { None };
        Ok(ModelPlanner { planner: md.load("planner", &contracts::PLANNER)?, text_r2r: md.text("text_encoder", crate::models::tokenize::R2R_MAX_TOKENS)?, text_rxr, timings })
    }
}

pub const AGENT: AgentSpec = AgentSpec {
    name: "etpnav",
    about: "the ETPNav backbone: waypoint predictor, topological map with ghost nodes, graph-aware cross-modal planner, rotate-then-forward control",
    options: &[OPTIONS, BACKBONE_OPTIONS],
    contracts: &[contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(EtpnavFactory::from_options(o, ctx)?)),
};

/// The stages of one run, shared by all episodes: the backbone as its options give it
/// ([`Pipeline::from_options`]); a variant (MV-Topo, FILD-Nav) replaces the stages it changes.
pub struct Pipeline {
    pub waypoints: Box<dyn WaypointStage>,
    pub nodes: Box<dyn NodeEncoderStage>,
    pub planner: Box<dyn PlannerStage>,
    pub controller: Box<dyn Controller>,
    pub cache: FeatureCache,
    pub timings: Arc<Timings>,
    pub options: PipelineOptions,
    /// The model folder, when a stage uses models (a variant loads its own modules from it).
    pub models: Option<ModelDir>,
}

impl Pipeline {
    pub fn stats(&self) -> serde_json::Value {
        serde_json::json!({
            "waypoints": self.waypoints.name(),
            "planner": self.planner.name(),
            "node_encoder": self.nodes.name(),
            "controller": self.controller.name(),
            "models": self.models.as_ref().map(|m| m.dir.display().to_string()),
            "feature_cache": self.cache.stats_json(),
            "timings": self.timings.json(),
        })
    }
}

impl Pipeline {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let wp = o.choice("waypoints", &["model", "oracle"], "model")?;
        let pl = o.choice("planner", &["model", "oracle"], "model")?;
        let cache = o.bool("cache", true)?;
        let backbone = BackboneOptions::parse(&o)?;
        let timings = Arc::new(Timings::default());
        let needs_models = wp == "model" || pl == "model";
        let dir = PathBuf::from(o.str("models", "models/synthetic")?);
        let models = if needs_models { Some(ModelDir::open(&dir, ctx)?) } else { None };
        let m = || models.as_ref().ok_or_else(|| AgentError::Failed("etpnav: no model folder".into()));
        use super::perception::contracts as enc;
        let waypoints: Box<dyn WaypointStage> = if wp == "model" {
            Box::new(ModelWaypoints { depth: m()?.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?, predictor: m()?.load("waypoint_predictor", &contracts::WAYPOINT_PREDICTOR)? })
        } else {
            Box::new(backbone.oracle_waypoints())
        };
        let (nodes, planner): (Box<dyn NodeEncoderStage>, Box<dyn PlannerStage>) = if pl == "model" {
            let md = m()?;
            (
                Box::new(PanoramaNodeEncoder {
                    rgb: md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?,
                    depth: md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                    panorama: md.load("panorama_encoder", &contracts::PANORAMA_ENCODER)?,
                }),
                Box::new(backbone.model_planner(md, timings.clone())?),
            )
        } else {
            (Box::new(NoFeatures), Box::new(backbone.oracle_planner()))
        };
        Ok(Pipeline {
            waypoints,
            nodes,
            planner,
            controller: backbone.controller,
            cache: ctx.feature_cache(cache),
            timings,
            options: backbone.pipeline,
            models,
        })
    }
}

/// What carrying out a decision did: the controller's tryouts and, after a ghost, the front
/// node the next node connects to.
pub struct Executed {
    pub tryouts: usize,
    pub front: Option<usize>,
}

/// Carry out the planner's decision from node `cur`: walk the map to the stop node and STOP,
/// or walk to the ghost's front node and on to the ghost, which is consumed (ETPNav). Every
/// pipeline on the backbone (ETPNav and its variants, monoVLN) acts through this.
pub fn execute(env: &mut ReplayEnv, map: &mut TopoMap, controller: &mut dyn control::EpisodeController, cur: usize, decision: &Decision, agent: &str) -> Result<Executed, AgentError> {
    let walk = |env: &mut ReplayEnv, map: &TopoMap, controller: &mut dyn control::EpisodeController, to: usize| {
        let path = map.shortest_path(cur, to).unwrap_or_default();
        let pts: Vec<_> = path.iter().skip(1).map(|&i| map.nodes[i].position).collect();
        controller.follow(env, &pts)
    };
    match *decision {
        Decision::Stop { node, .. } => {
            let tryouts = walk(env, map, controller, node)?;
            env.step(Action::Stop);
            Ok(Executed { tryouts, front: None })
        }
        Decision::Ghost { id, .. } => {
            let Some(g) = map.ghost(id).cloned() else {
                return Err(AgentError::Failed(format!("{agent}: planner chose ghost {id}, which is not in the map")));
            };
            let (_, front) = map.front_of(&g);
            let mut tryouts = walk(env, map, controller, front)?;
            if !env.is_done() {
                tryouts += controller.go_to(env, g.mean)?;
            }
            // ETPNav: the next node connects to the front node, and the ghost is consumed
            map.remove_ghost(id);
            Ok(Executed { tryouts, front: Some(front) })
        }
    }
}

pub struct EtpnavFactory {
    pub pipeline: Arc<Pipeline>,
}

impl EtpnavFactory {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        Ok(EtpnavFactory { pipeline: Arc::new(Pipeline::from_options(options, ctx)?) })
    }
}

impl AgentFactory for EtpnavFactory {
    fn name(&self) -> &str {
        "etpnav"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(EtpnavAgent { pipeline: self.pipeline.clone() }))
    }
    fn stats(&self) -> serde_json::Value {
        self.pipeline.stats()
    }
}

/// One episode of the pipeline.
pub struct EtpnavAgent {
    pub pipeline: Arc<Pipeline>,
}

/// What a planning step looked like, for a [`StepObserver`] (the training-data recorder).
pub struct ObservedStep<'s, 'e, 'a> {
    pub env: &'e ReplayEnv<'a>,
    pub pano: &'s mut Panorama,
    pub cache: &'s FeatureCache,
    /// 0-based planning step.
    pub step: usize,
    /// The node the map update connected the new node to.
    pub prev: Option<usize>,
    /// The visited node added at this step.
    pub current: usize,
    pub waypoints: &'s [waypoints::Waypoint],
    /// The map after this step's update, and the planner's entries.
    pub map: &'s TopoMap,
    pub entries: &'s [Entry],
    pub plan: &'s planner::PlanOutput,
    pub decision: Decision,
    /// The planning-step limit (ETPNav's max_traj_len).
    pub max_len: usize,
}

/// Watches every planning step of an episode and may replace the decision the planner made
/// (DAgger executes the teacher's with some probability).
pub trait StepObserver {
    fn step(&mut self, obs: ObservedStep<'_, '_, '_>, ctx: &EpisodeContext) -> Result<Option<Decision>, AgentError>;
}

impl Agent for EtpnavAgent {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        self.run_observed(env, ctx, None)
    }
}

impl EtpnavAgent {
    /// The episode loop, with an observer of every planning step.
    pub fn run_observed(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext, mut observer: Option<&mut dyn StepObserver>) -> Result<serde_json::Value, AgentError> {
        let p = &*self.pipeline;
        let profile = env.profile().clone();
        let rxr = profile.name.starts_with("rxr");
        let max_len = p.options.max_traj_len.unwrap_or(if rxr { 25 } else { 15 });
        let mut episode = EpisodeState::default();
        p.waypoints.start_episode(&mut episode, ctx)?;
        let mut controller = p.controller.start(env, ctx)?;
        let mut planner = p.planner.start_episode(env, ctx)?;
        let mut map = TopoMap::new(p.options.loc_threshold);
        let mut prev: Option<usize> = None;
        let mut out = trace::EpisodeTrace { waypoints: p.waypoints.name().into(), planner: p.planner.name().into(), steps: Vec::new() };
        p.timings.episodes.fetch_add(1, Ordering::Relaxed);
        for stepk in 0..max_len {
            if env.is_done() {
                break;
            }
            p.timings.planning_steps.fetch_add(1, Ordering::Relaxed);
            let mut pano = Panorama::new(env, p.options.heading_bucket_deg)?;
            let (wps, node_embed, cand_embeds) = {
                let mut step = StepCtx { env, pano: &mut pano, cache: &p.cache, timings: &p.timings, map: &map, episode: &mut episode };
                let wps = p.waypoints.predict(&mut step, ctx)?;
                let (ne, ce) = if p.planner.needs_features() { p.nodes.encode(&mut step, &wps)? } else { (Vec::new(), vec![Vec::new(); wps.len()]) };
                (wps, ne, ce)
            };
            let t_map = Instant::now();
            let pose = env.pose();
            let cands: Vec<_> = wps.iter().zip(cand_embeds).map(|(w, e)| (w.position, e)).collect();
            let (cur, localised) = map.update(prev, stepk + 1, pose.position, node_embed, &cands);
            let entries = map.entries();
            p.timings.add(Stage::Map, t_map.elapsed());
            let t_plan = Instant::now();
            let input = PlanInput { map: &map, entries: &entries, current: cur, position: pose.position, heading: pose.heading, step: stepk };
            let plan = planner.plan(&input, ctx)?;
            p.timings.add(Stage::Planner, t_plan.elapsed());
            map.nodes[cur].stop_score = Some(plan.stop_score);
            let mut decision = decide(&map, &entries, &plan, stepk, max_len);
            if let Some(o) = observer.as_deref_mut() {
                let obs = ObservedStep { env, pano: &mut pano, cache: &p.cache, step: stepk, prev, current: cur, waypoints: &wps, map: &map, entries: &entries, plan: &plan, decision, max_len };
                if let Some(d) = o.step(obs, ctx)? {
                    decision = d;
                }
            }
            let mut st = trace::step_trace(stepk, cur, pose.position, pose.heading, &wps, &localised, &map, plan.stop_score, &decision);
            let t_ctl = Instant::now();
            let before = env.steps();
            let done = execute(env, &mut map, controller.as_mut(), cur, &decision, "etpnav")?;
            st.tryouts = done.tryouts;
            if done.front.is_some() {
                prev = done.front;
            }
            st.actions = env.steps() - before;
            p.timings.tryouts.fetch_add(st.tryouts as u64, Ordering::Relaxed);
            p.timings.add(Stage::Control, t_ctl.elapsed());
            let stopped = matches!(decision, Decision::Stop { .. });
            out.steps.push(st);
            if stopped {
                break;
            }
        }
        let mut value = serde_json::to_value(&out).map_err(|e| AgentError::Failed(format!("etpnav trace: {e}")))?;
        if let (Some((k, v)), Some(m)) = (p.waypoints.finish_episode(&mut episode, ctx), value.as_object_mut()) {
            m.insert(k, v);
        }
        Ok(value)
    }
}

//! ETPNav (An et al., "ETPNav: Evolving Topological Planning for Vision-Language Navigation
//! in Continuous Environments") as a pipeline of swappable stages:
//!
//! 1. observation: 12 views at 30 degrees (`observe::Panorama`, cached per view);
//! 2. waypoints (`stages::WaypointStage`): `model` (depth encoder -> waypoint predictor ->
//!    `waypoints::peaks`) or `oracle` (the scene's navigation graph);
//! 3. node encoding (`stages::NodeEncoderStage`): ETPNav's panorama encoder (or none for the
//!    oracle planner);
//! 4. topological map (`maps::topo::TopoMap`);
//! 5. planner (`planner::PlannerStage`): `model` (text encoder once per episode + graph
//!    planner) or `oracle` (ghost nearest the goal by geodesic distance); STOP rule in
//!    `planner::decide`;
//! 6. low-level control (`control`).
//!
//! Variants (MV-Topo, FILD-Nav) build a `Pipeline` with their own stage implementations and
//! reuse the episode loop (`EtpnavAgent`), the map and the control.

pub mod control;
pub mod observe;
pub mod planner;
pub mod stages;
pub mod trace;
pub mod waypoints;

use super::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use crate::maps::topo::{Entry, TopoMap, LOC_THRESHOLD};
use crate::models::{contract, FeatureCache, Model, Runtime, RuntimeOptions, TextTokenizer};
use observe::{model_err, Panorama, ViewEncoder, ViewInput};
use planner::{decide, Decision, ModelPlanner, OraclePlanner, PlanInput, PlannerStage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stages::{ModelWaypoints, NoFeatures, NodeEncoderStage, OracleWaypoints, PanoramaNodeEncoder, StepCtx, WaypointStage};
use std::path::{Path, PathBuf};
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
    /// None: when the profile does not allow sliding (ETPNav's `tryout and not ALLOW_SLIDING`).
    pub tryout: Option<bool>,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions { heading_bucket_deg: 1.0, max_traj_len: None, loc_threshold: LOC_THRESHOLD, tryout: None }
    }
}

/// The stages of one run, shared by all episodes.
pub struct Pipeline {
    pub waypoints: Box<dyn WaypointStage>,
    pub nodes: Box<dyn NodeEncoderStage>,
    pub planner: Box<dyn PlannerStage>,
    pub cache: FeatureCache,
    pub timings: Arc<Timings>,
    pub options: PipelineOptions,
    pub models_dir: Option<PathBuf>,
}

impl Pipeline {
    pub fn stats(&self) -> serde_json::Value {
        let c = self.cache.stats();
        serde_json::json!({
            "waypoints": self.waypoints.name(),
            "planner": self.planner.name(),
            "node_encoder": self.nodes.name(),
            "models": self.models_dir.as_ref().map(|p| p.display().to_string()),
            "feature_cache": {
                "enabled": self.cache.enabled(),
                "hits": c.hits, "misses": c.misses, "entries": c.entries, "hit_rate": c.hit_rate(),
            },
            "timings": self.timings.json(),
        })
    }
}

pub struct EtpnavFactory {
    pub pipeline: Arc<Pipeline>,
}

fn opt_err(key: &str, reason: impl Into<String>) -> AgentError {
    AgentError::Option { key: key.into(), reason: reason.into() }
}

fn get_str<'a>(o: &'a toml::Table, key: &str, default: &'a str) -> Result<&'a str, AgentError> {
    match o.get(key) {
        None => Ok(default),
        Some(toml::Value::String(s)) => Ok(s),
        Some(v) => Err(opt_err(key, format!("expected a string, got {v}"))),
    }
}

fn get_f64(o: &toml::Table, key: &str, default: f64) -> Result<f64, AgentError> {
    match o.get(key) {
        None => Ok(default),
        Some(toml::Value::Float(f)) => Ok(*f),
        Some(toml::Value::Integer(i)) => Ok(*i as f64),
        Some(v) => Err(opt_err(key, format!("expected a number, got {v}"))),
    }
}

fn get_bool(o: &toml::Table, key: &str) -> Result<Option<bool>, AgentError> {
    match o.get(key) {
        None => Ok(None),
        Some(toml::Value::Boolean(b)) => Ok(Some(*b)),
        Some(toml::Value::String(s)) if s == "auto" => Ok(None),
        Some(v) => Err(opt_err(key, format!("expected true, false or \"auto\", got {v}"))),
    }
}

pub const OPTION_KEYS: &[&str] = &["waypoints", "planner", "models", "cache", "heading_bucket_deg", "max_traj_len", "loc_threshold", "tryout", "oracle_range", "oracle_probes", "oracle_stop_distance", "text_encoder_rxr"];

/// Loads the model files a pipeline needs from one folder.
pub struct ModelDir {
    pub dir: PathBuf,
    pub runtime: Runtime,
    log: crate::agents::ModelLog,
}

impl ModelDir {
    pub fn open(dir: &Path, ctx: &BuildContext) -> Result<Self, AgentError> {
        if !dir.is_dir() {
            return Err(opt_err("models", format!("{} is not a folder (build it with `.venv/bin/python scripts/build_models.py --size tiny|synthetic|reference`)", dir.display())));
        }
        let runtime = Runtime::new(RuntimeOptions { library: ctx.ort_library.clone(), threads: ctx.threads.max(1), workers: ctx.workers.max(1), device: Default::default() }).map_err(model_err)?;
        Ok(ModelDir { dir: dir.to_path_buf(), runtime, log: ctx.models.clone() })
    }

    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.join(format!("{file}.onnx"))
    }

    /// `file`.onnx checked against contract `contract_name` (errors name the model).
    pub fn load(&self, file: &str, contract_name: &str) -> Result<Arc<Model>, AgentError> {
        let path = self.path(file);
        if !path.is_file() {
            return Err(opt_err("models", format!("{} not found", path.display())));
        }
        let model = Model::load(&self.runtime, &path, contract(contract_name)).map_err(model_err)?;
        self.log.record(&model);
        Ok(Arc::new(model))
    }

    pub fn encoder(&self, file: &str, contract_name: &str, input: ViewInput) -> Result<Arc<ViewEncoder>, AgentError> {
        let model = self.load(file, contract_name)?;
        let (input_name, output_name) = match input {
            ViewInput::Depth => ("depth", "depth_features"),
            ViewInput::ClipRgb | ViewInput::ImagenetRgb => ("rgb", if contract_name == "semantic_encoder" { "semantic_features" } else { "image_features" }),
        };
        Ok(Arc::new(ViewEncoder { name: file.to_string(), model, input, input_name, output_name }))
    }

    pub fn text(&self, file: &str, max_len: usize) -> Result<(Arc<Model>, Arc<TextTokenizer>), AgentError> {
        let m = self.load(file, "text_encoder")?;
        let tok = TextTokenizer::for_model(&m.path, "text_encoder", max_len).map_err(model_err)?;
        Ok((m, Arc::new(tok)))
    }
}

impl EtpnavFactory {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        for k in options.keys() {
            if !OPTION_KEYS.contains(&k.as_str()) {
                return Err(opt_err(k, format!("agent `etpnav` has no such option (options: {})", OPTION_KEYS.join(", "))));
            }
        }
        let wp = get_str(options, "waypoints", "model")?;
        let pl = get_str(options, "planner", "model")?;
        if !["model", "oracle"].contains(&wp) {
            return Err(opt_err("waypoints", format!("`{wp}`: expected \"model\" or \"oracle\"")));
        }
        if !["model", "oracle"].contains(&pl) {
            return Err(opt_err("planner", format!("`{pl}`: expected \"model\" or \"oracle\"")));
        }
        let bucket = get_f64(options, "heading_bucket_deg", 1.0)?;
        let per_view = 30.0 / bucket;
        if !(bucket > 0.0 && bucket <= 30.0 && (per_view - per_view.round()).abs() < 1e-9) {
            return Err(opt_err("heading_bucket_deg", "must divide 30 degrees (e.g. 1, 3, 15)"));
        }
        let max_traj_len = match options.get("max_traj_len") {
            None => None,
            Some(toml::Value::Integer(i)) if *i >= 1 => Some(*i as usize),
            Some(v) => return Err(opt_err("max_traj_len", format!("expected a positive integer, got {v}"))),
        };
        let loc_threshold = get_f64(options, "loc_threshold", LOC_THRESHOLD)?;
        if !(loc_threshold > 0.0) {
            return Err(opt_err("loc_threshold", "must be positive"));
        }
        let cache = match options.get("cache") {
            None => true,
            Some(toml::Value::Boolean(b)) => *b,
            Some(v) => return Err(opt_err("cache", format!("expected true or false, got {v}"))),
        };
        let oracle_range = get_f64(options, "oracle_range", 3.5)?;
        let oracle_stop = get_f64(options, "oracle_stop_distance", 1.5)?;
        let options_ = PipelineOptions { heading_bucket_deg: bucket, max_traj_len, loc_threshold, tryout: get_bool(options, "tryout")? };
        let timings = Arc::new(Timings::default());
        let needs_models = wp == "model" || pl == "model";
        let dir = PathBuf::from(get_str(options, "models", "models/synthetic")?);
        let models = if needs_models { Some(ModelDir::open(&dir, ctx)?) } else { None };
        let m = || models.as_ref().ok_or_else(|| AgentError::Failed("etpnav: no model folder".into()));
        let waypoints: Box<dyn WaypointStage> = if wp == "model" {
            Box::new(ModelWaypoints { depth: m()?.encoder("depth_encoder", "depth_encoder", ViewInput::Depth)?, predictor: m()?.load("waypoint_predictor", "waypoint_predictor")? })
        } else {
            Box::new(OracleWaypoints { range: oracle_range, min_distance: loc_threshold, probes: get_bool(options, "oracle_probes")?.unwrap_or(true) })
        };
        let (nodes, planner): (Box<dyn NodeEncoderStage>, Box<dyn PlannerStage>) = if pl == "model" {
            let md = m()?;
            let rxr_file = get_str(options, "text_encoder_rxr", "text_encoder_rxr")?;
            let text_rxr = if md.path(rxr_file).is_file() { Some(md.text(rxr_file, crate::models::tokenize::RXR_MAX_TOKENS)?) } else { None };
            (
                Box::new(PanoramaNodeEncoder {
                    rgb: md.encoder("clip_image", "clip_image", ViewInput::ClipRgb)?,
                    depth: md.encoder("depth_encoder", "depth_encoder", ViewInput::Depth)?,
                    panorama: md.load("panorama_encoder", "panorama_encoder")?,
                }),
                Box::new(ModelPlanner {
                    planner: md.load("planner", "planner")?,
                    text_r2r: md.text("text_encoder", crate::models::tokenize::R2R_MAX_TOKENS)?,
                    text_rxr,
                    timings: timings.clone(),
                }),
            )
        } else {
            (Box::new(NoFeatures), Box::new(OraclePlanner { stop_distance: oracle_stop }))
        };
        Ok(EtpnavFactory {
            pipeline: Arc::new(Pipeline {
                waypoints,
                nodes,
                planner,
                cache: FeatureCache::new(cache),
                timings,
                options: options_,
                models_dir: needs_models.then_some(dir),
            }),
        })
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
        let tryout = p.options.tryout.unwrap_or(!profile.allow_sliding);
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
        let mut planner = p.planner.start_episode(env, ctx)?;
        let mut map = TopoMap::new(p.options.loc_threshold);
        let mut prev: Option<usize> = None;
        let mut out = trace::EpisodeTraceOut { waypoints: p.waypoints.name().into(), planner: p.planner.name().into(), steps: Vec::new() };
        p.timings.episodes.fetch_add(1, Ordering::Relaxed);
        for stepk in 0..max_len {
            if env.is_done() {
                break;
            }
            p.timings.planning_steps.fetch_add(1, Ordering::Relaxed);
            let mut pano = Panorama::new(env, p.options.heading_bucket_deg)?;
            let (wps, node_embed, cand_embeds) = {
                let mut step = StepCtx { env, pano: &mut pano, cache: &p.cache, timings: &p.timings, map: &map };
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
            match decision {
                Decision::Stop { node, .. } => {
                    let path = map.shortest_path(cur, node).unwrap_or_default();
                    let pts: Vec<_> = path.iter().skip(1).map(|&i| map.nodes[i].position).collect();
                    st.tryouts = control::multi_step_control(env, &pts, tryout, &mut rng);
                    env.step(Action::Stop);
                }
                Decision::Ghost { id, .. } => {
                    let Some(g) = map.ghost(id).cloned() else {
                        return Err(AgentError::Failed(format!("etpnav: planner chose ghost {id}, which is not in the map")));
                    };
                    let (_, front) = map.front_of(&g);
                    let path = map.shortest_path(cur, front).unwrap_or_default();
                    let pts: Vec<_> = path.iter().skip(1).map(|&i| map.nodes[i].position).collect();
                    st.tryouts = control::multi_step_control(env, &pts, tryout, &mut rng);
                    if !env.is_done() {
                        st.tryouts += control::single_step_control(env, g.mean, tryout, &mut rng);
                    }
                    // ETPNav: the next node connects to the front node, and the ghost is consumed
                    prev = Some(front);
                    map.remove_ghost(id);
                }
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
        let _ = Entry::Stop;
        serde_json::to_value(&out).map_err(|e| AgentError::Failed(format!("etpnav trace: {e}")))
    }
}

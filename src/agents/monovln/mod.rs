//! monoVLN (seed 004: "monoVLN: Bridging the Observation Gap between Monocular and Panoramic
//! Vision and Language Navigation") as a composition of shared parts:
//!
//! 1. observation: one forward RGB-D camera (`profile::MonocularProfile`: the paper's HFOV per
//!    dataset), served from the captures as `perception::ForwardView`;
//! 2. feature field (`field`): MobileSAM's per-pixel features (`mobilesam_image`) back-projected
//!    into a point cloud of 2.5 cm Gaussians, rendered as 12 panorama feature maps and a BEV;
//! 3. waypoints: the BEV waypoint predictor (`mono_bev_waypoint`) through the backbone's NMS
//!    (`waypoints`), the backbone's oracle, or (panoramic observation only) ETPNav's predictor;
//! 4. views: IPC, the MAE view encoder over the rendered maps with masked tokens
//!    (`mono_view_encoder`; `mono_view_encoder_plain` without IPC), depth rendered from the
//!    field through the DD-PPO encoder, then the backbone's panorama encoder;
//! 5. topological map, planner (model or oracle), STOP rule and control: the backbone's;
//! 6. UAP (`uap`): when the planned node is in an unviewed direction and the planner is unsure,
//!    turn to it, add the view to the field, and plan again; Table 5's variants.
//!
//! Observations go into the field at each planning step and at each stop of a turn made to see
//! (UAP, the initial and per-step full turns); the paper does not say whether the views of the
//! control's own steps are added too, and they are not here.

pub mod contracts;
pub mod field;
pub mod uap;
pub mod waypoints;

use super::control::Controller;
use super::etpnav::planner::{decide, softmax64, Decision, PlanInput, PlannerStage};
use super::etpnav::stages::{encode_panorama, ModelWaypoints, StepCtx, WaypointStage};
use super::etpnav::waypoints::{cw_to_cc, cw_view_offset, Waypoint};
use super::etpnav::{self, trace, Timings as BackboneTimings};
use super::options::{opt_err, Options};
use super::perception::{contracts as enc, model_err, spatial_mean, ForwardView, ModelDir, Panorama, ViewInput, NUM_VIEWS};
use super::registry::{AgentSpec, OptionSpec};
use super::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext};
use crate::env::ReplayEnv;
use crate::geometry::{heading_towards, wrap_angle};
use crate::maps::topo::TopoMap;
use crate::models::{preprocess, FeatureCache, Model, Tensor};
use crate::profile::MonocularProfile;
use field::{CameraPose, DepthImage, FeatureField, FeatureImage, Intrinsics, Rendered};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use uap::ActivePerception;

pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "models", default: "\"models/synthetic\"", about: "the model folder (mobilesam_image, mono_bev_waypoint, mono_view_encoder[_plain], depth_encoder, panorama_encoder, text encoders, planner)" },
    OptionSpec { key: "observation", default: "\"monocular\"", about: "\"monocular\" (one forward camera, the paper's) or \"panorama\" (the 12 views of a panoramic camera go into the field at each step: the panorama gap)" },
    OptionSpec { key: "waypoints", default: "\"bev\"", about: "\"bev\" (BEV waypoint predictor, Sec. 3.4), \"oracle\" (the navigation graph) or \"panorama\" (ETPNav's depth predictor: panoramic observation only)" },
    OptionSpec { key: "views", default: "\"rendered\"", about: "the planner's 12 views: \"rendered\" from the field (the paper's) or \"real\" (the panoramic camera's own views through the same MobileSAM and view encoder, downsampled to the rendered size; panoramic observation only: the panorama gap)" },
    OptionSpec { key: "planner", default: "\"model\"", about: "\"model\" (the backbone's graph planner over the rendered views) or \"oracle\" (the ghost nearest the goal)" },
    OptionSpec { key: "ipc", default: "true", about: "implicit partial completion (Sec. 3.5): the MAE view encoder with masked tokens; false: mono_view_encoder_plain, nothing masked (Table 1)" },
    OptionSpec { key: "ipc_mask_ratio", default: "0.5", about: "share of tokens IPC masks at random (Sec. 4.1's MAE mask ratio), besides the never-observed ones" },
    OptionSpec { key: "active_perception", default: "\"uap\"", about: "\"uap\" (Sec. 3.7), \"none\", \"random-view\" (the rule, looking at a random unviewed direction) or \"rotate-360\" (a full turn at every step): Table 5" },
    OptionSpec { key: "initial_rotation", default: "true", about: "a full turn on the spot before navigating (3DFF's; Table 5, and the paper's other experiments)" },
    OptionSpec { key: "uap_tau", default: "0.75 / 0.5", about: "UAP's entropy threshold tau (Fig. 5's best: 0.75 with the initial rotation, 0.5 without)" },
    OptionSpec { key: "view_size", default: "32", about: "side of the rendered panorama feature maps (the view encoder's contract fixes 32)" },
    OptionSpec { key: "build_field", default: "\"auto\"", about: "keep the feature field: true, false or \"auto\" (when a BEV waypoint or model planner needs it)" },
];

pub const AGENT: AgentSpec = AgentSpec {
    name: "monovln",
    about: "monoVLN: monocular RGB-D into a 3DGS-style feature field (MobileSAM features), BEV waypoints, IPC view encoder over rendered panoramas, uncertainty-aware active perception, on the ETPNav backbone's map and planner",
    options: &[OPTIONS, etpnav::BACKBONE_OPTIONS],
    contracts: &[contracts::CONTRACTS, super::etpnav::contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(MonoVlnFactory { p: Arc::new(MonoVln::from_options(o, ctx)?) })),
};

/// Table 6's modules: backbone (MobileSAM), waypoint (BEV rendering and prediction), view
/// (panorama rendering and encoding), planner; and the rest of a step.
#[derive(Debug, Clone, Copy)]
enum Stage {
    Backbone = 0,
    Waypoint = 1,
    View = 2,
    Planner = 3,
    Text = 4,
    MapUpdate = 5,
    Control = 6,
}
const STAGES: [&str; 7] = ["backbone", "waypoint", "view", "planner", "text_encoder", "map_update", "control"];

#[derive(Debug, Default)]
struct Timings {
    nanos: [AtomicU64; 7],
    /// Planner calls (a UAP re-plan is one more): the per-step figures divide by these.
    plans: AtomicU64,
    planning_steps: AtomicU64,
    episodes: AtomicU64,
    observations: AtomicU64,
    empty_observations: AtomicU64,
    uap_looks: AtomicU64,
    perception_actions: AtomicU64,
    field_points_max: AtomicU64,
    field_bytes_max: AtomicU64,
    field_bytes_sum: AtomicU64,
}

impl Timings {
    fn add(&self, s: Stage, d: Duration) {
        self.nanos[s as usize].fetch_add(d.as_nanos() as u64, Ordering::Relaxed);
    }
    fn json(&self) -> serde_json::Value {
        let plans = self.plans.load(Ordering::Relaxed).max(1) as f64;
        let episodes = self.episodes.load(Ordering::Relaxed);
        let per: serde_json::Map<_, _> = STAGES.iter().enumerate().map(|(i, n)| (n.to_string(), serde_json::json!(self.nanos[i].load(Ordering::Relaxed) as f64 / 1e9 / plans))).collect();
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        serde_json::json!({
            "planning_steps": l(&self.planning_steps),
            "plans": l(&self.plans),
            "episodes": episodes,
            "observations": l(&self.observations),
            "empty_observations": l(&self.empty_observations),
            "uap_looks": l(&self.uap_looks),
            "perception_actions": l(&self.perception_actions),
            "seconds_per_plan": per,
            "field_per_episode": {
                "points_max": l(&self.field_points_max),
                "bytes_max": l(&self.field_bytes_max),
                "bytes_mean": l(&self.field_bytes_sum) as f64 / episodes.max(1) as f64,
            },
        })
    }
}

/// Where the panorama's views come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Observation {
    Monocular,
    Panorama,
}

/// Where the planner's 12 views come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ViewSource {
    /// Rendered from the feature field (the paper's).
    Rendered,
    /// The panoramic camera's own views (the other side of the panorama gap).
    Real,
}

/// The panoramic camera's views of one planning step, as MobileSAM saw them, kept so that the
/// real-view planner input does not run MobileSAM twice.
struct RealViews {
    position: [f64; 3],
    /// The bucket heading of view 0; the views go clockwise from it.
    heading: f64,
    /// Per view: MobileSAM's embedding (256 x 64 x 64) and the depth in metres.
    views: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
}

/// The models of the rendered views (absent with the oracle planner).
struct ViewModels {
    encoder: Arc<Model>,
    depth: Arc<Model>,
    panorama: Arc<Model>,
    ipc: bool,
}

enum WaypointSource {
    Bev(Arc<Model>),
    Backbone(Box<dyn WaypointStage>),
}

/// The pipeline's shared parts, built once per run.
pub struct MonoVln {
    observation: Observation,
    view_source: ViewSource,
    sam: Option<Arc<Model>>,
    waypoints: WaypointSource,
    waypoints_name: &'static str,
    views: Option<ViewModels>,
    planner: Box<dyn PlannerStage>,
    controller: Box<dyn Controller>,
    active: ActivePerception,
    initial_rotation: bool,
    tau: f64,
    mask_ratio: f64,
    view_size: usize,
    bucket: f64,
    max_traj_len: Option<usize>,
    loc_threshold: f64,
    cache: FeatureCache,
    backbone_timings: Arc<BackboneTimings>,
    timings: Arc<Timings>,
    models: Option<PathBuf>,
}

impl MonoVln {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let observation = match o.choice("observation", &["monocular", "panorama"], "monocular")? {
            "monocular" => Observation::Monocular,
            _ => Observation::Panorama,
        };
        let wp = o.choice("waypoints", &["bev", "oracle", "panorama"], "bev")?;
        if wp == "panorama" && observation == Observation::Monocular {
            // ETPNav's predictor reads 12 depth views a monocular camera never has
            return Err(opt_err("waypoints", "`waypoints = \"panorama\"` (ETPNav's predictor over the 12 depth views of a panorama) is a panorama-only module and cannot run with `observation = \"monocular\"`: use waypoints = \"bev\" or \"oracle\", or observation = \"panorama\""));
        }
        let view_source = match o.choice("views", &["rendered", "real"], "rendered")? {
            "rendered" => ViewSource::Rendered,
            _ => ViewSource::Real,
        };
        if view_source == ViewSource::Real && observation == Observation::Monocular {
            // one forward camera has no 12 real views to give
            return Err(opt_err("views", "`views = \"real\"` (the panoramic camera's 12 views into the planner) is a panorama-only module and cannot run with `observation = \"monocular\"`: use views = \"rendered\", or observation = \"panorama\""));
        }
        let pl = o.choice("planner", &["model", "oracle"], "model")?;
        let ipc = o.bool("ipc", true)?;
        let mask_ratio = o.f64("ipc_mask_ratio", 0.5)?;
        if !(0.0..1.0).contains(&mask_ratio) {
            return Err(opt_err("ipc_mask_ratio", format!("{mask_ratio}: must be in [0, 1)")));
        }
        let active = {
            let s = o.choice("active_perception", &["uap", "none", "random-view", "rotate-360"], "uap")?;
            ActivePerception::parse(s).ok_or_else(|| opt_err("active_perception", s))?
        };
        let initial_rotation = o.bool("initial_rotation", true)?;
        let tau = o.f64("uap_tau", if initial_rotation { uap::TAU_WITH_INITIAL_ROTATION } else { uap::TAU_WITHOUT_INITIAL_ROTATION })?;
        if !(0.0..=1.0).contains(&tau) {
            return Err(opt_err("uap_tau", format!("{tau}: the normalised entropy is in [0, 1]")));
        }
        let view_size = o.positive("view_size")?.unwrap_or(contracts::VIEW_SIDE);
        if view_size != contracts::VIEW_SIDE {
            return Err(opt_err("view_size", format!("{view_size}: the mono_view_encoder contract takes {0} x {0} maps", contracts::VIEW_SIDE)));
        }
        let backbone = etpnav::BackboneOptions::parse(&o)?;
        let (bucket, loc_threshold) = (backbone.pipeline.heading_bucket_deg, backbone.pipeline.loc_threshold);
        let field_wanted = o.auto_bool("build_field")?;
        let needs_field = wp == "bev" || pl == "model";
        if field_wanted == Some(false) && needs_field {
            return Err(opt_err("build_field", format!("false, but {} reads the field", if wp == "bev" { "waypoints = \"bev\"" } else { "planner = \"model\"" })));
        }
        let build_field = field_wanted.unwrap_or(needs_field);
        let needs_models = build_field || wp != "oracle" || pl == "model";
        let dir = PathBuf::from(o.str("models", "models/synthetic")?);
        let md = if needs_models { Some(ModelDir::open(&dir, ctx)?) } else { None };
        let m = || md.as_ref().ok_or_else(|| AgentError::Failed("monovln: no model folder".into()));
        let sam = if build_field { Some(m()?.load("mobilesam_image", &contracts::MOBILESAM_IMAGE)?) } else { None };
        let backbone_timings = Arc::new(BackboneTimings::default());
        let (waypoints, waypoints_name) = match wp {
            "bev" => (WaypointSource::Bev(m()?.load("mono_bev_waypoint", &contracts::MONO_BEV_WAYPOINT)?), "bev"),
            "panorama" => (
                WaypointSource::Backbone(Box::new(ModelWaypoints {
                    depth: m()?.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                    predictor: m()?.load("waypoint_predictor", &super::etpnav::contracts::WAYPOINT_PREDICTOR)?,
                })),
                "panorama",
            ),
            _ => (WaypointSource::Backbone(Box::new(backbone.oracle_waypoints())), "oracle"),
        };
        let (views, planner): (Option<ViewModels>, Box<dyn PlannerStage>) = if pl == "model" {
            let md = m()?;
            let views = ViewModels {
                encoder: md.load(if ipc { "mono_view_encoder" } else { "mono_view_encoder_plain" }, &contracts::MONO_VIEW_ENCODER)?,
                depth: md.load("depth_encoder", &enc::DEPTH_ENCODER)?,
                panorama: md.load("panorama_encoder", &super::etpnav::contracts::PANORAMA_ENCODER)?,
                ipc,
            };
            let planner = backbone.model_planner(md, backbone_timings.clone())?;
            (Some(views), Box::new(planner))
        } else {
            (None, Box::new(backbone.oracle_planner()))
        };
        Ok(MonoVln {
            observation,
            view_source,
            sam,
            waypoints,
            waypoints_name,
            views,
            planner,
            controller: backbone.controller,
            active,
            initial_rotation,
            tau,
            mask_ratio,
            view_size,
            bucket,
            max_traj_len: backbone.pipeline.max_traj_len,
            loc_threshold,
            cache: ctx.feature_cache(true),
            backbone_timings,
            timings: Arc::new(Timings::default()),
            models: md.map(|m| m.dir),
        })
    }

    fn stats(&self) -> serde_json::Value {
        serde_json::json!({
            "observation": match self.observation { Observation::Monocular => "monocular", Observation::Panorama => "panorama" },
            "views": match self.view_source { ViewSource::Rendered => "rendered", ViewSource::Real => "real" },
            "waypoints": self.waypoints_name,
            "planner": self.planner.name(),
            "ipc": self.views.as_ref().map(|v| v.ipc),
            "active_perception": self.active.name(),
            "initial_rotation": self.initial_rotation,
            "uap_tau": self.tau,
            "controller": self.controller.name(),
            "models": self.models.as_ref().map(|d| d.display().to_string()),
            "timings": self.timings.json(),
            "text_encoder_seconds_total": self.backbone_timings.json()["seconds_total"]["text_encoder"],
        })
    }
}

pub struct MonoVlnFactory {
    pub p: Arc<MonoVln>,
}

impl AgentFactory for MonoVlnFactory {
    fn name(&self) -> &str {
        "monovln"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(MonoVlnAgent { p: self.p.clone() }))
    }
    fn stats(&self) -> serde_json::Value {
        self.p.stats()
    }
}

pub struct MonoVlnAgent {
    p: Arc<MonoVln>,
}

/// One planning step of the trace: the backbone's, with what perception did.
#[derive(Debug, serde::Serialize)]
struct MonoStep {
    #[serde(flatten)]
    base: trace::StepTrace,
    /// UAP's turns to look at this step (each followed by a re-plan).
    uap_looks: usize,
    /// The planner's normalised entropy at the final plan of the step.
    entropy: f64,
    field_points: usize,
}

#[derive(Debug, serde::Serialize)]
struct MonoTrace {
    waypoints: String,
    planner: String,
    steps: Vec<MonoStep>,
    field: Option<FieldTrace>,
    /// Actions spent turning to see (initial turn, full turns, UAP), of the episode's steps.
    perception_actions: usize,
}

#[derive(Debug, serde::Serialize)]
struct FieldTrace {
    points: usize,
    bytes: u64,
    observations: usize,
    /// Observations whose depth had no valid pixel (they added nothing to the field).
    empty_observations: usize,
}

/// Salt of the IPC masking and random-view stream.
const MASK_SALT: u64 = 0x6d6f_6e6f_766c_6e21;

/// What one episode keeps.
struct Episode<'p> {
    p: &'p MonoVln,
    mono: MonocularProfile,
    field: Option<FeatureField>,
    rng: rand_chacha::ChaCha8Rng,
    perception_actions: usize,
    /// With `views = "real"`: this step's panoramic views.
    real: Option<RealViews>,
}

impl Episode<'_> {
    /// The forward view (at `offset` from the heading, for a panoramic camera) and MobileSAM's
    /// embedding of it (256 x 64 x 64).
    fn sense(&self, env: &mut ReplayEnv, offset: f64) -> Result<(ForwardView, Vec<f32>), AgentError> {
        let t0 = Instant::now();
        let view = ForwardView::at_offset(env, self.p.bucket, offset)?;
        let sam = self.p.sam.as_ref().ok_or_else(|| AgentError::Failed("monovln: the field needs mobilesam_image".into()))?;
        let x = preprocess::rgb_to_chw(&view.rgb.rgb, view.rgb.width as usize, view.rgb.height as usize, contracts::MOBILESAM_INPUT, preprocess::IMAGENET_MEAN, preprocess::IMAGENET_STD).map_err(model_err)?;
        let x = Tensor::f32(vec![1, 3, contracts::MOBILESAM_INPUT, contracts::MOBILESAM_INPUT], x).map_err(model_err)?;
        let out = sam.run_one(&[("rgb", &x)], "image_embeddings").map_err(model_err)?;
        let data = out.into_f32().ok_or_else(|| AgentError::Failed("monovln: mobilesam_image must give float32".into()))?;
        self.p.timings.add(Stage::Backbone, t0.elapsed());
        Ok((view, data))
    }

    /// The forward view (at `offset` from the heading, for a panoramic camera) into the field;
    /// the view and its embedding are given back for the real-view planner input.
    fn observe(&mut self, env: &mut ReplayEnv, offset: f64) -> Result<Option<(ForwardView, Vec<f32>)>, AgentError> {
        if self.field.is_none() {
            return Ok(None);
        }
        let (view, data) = self.sense(env, offset)?;
        let t1 = Instant::now();
        let profile = env.profile();
        let depth = DepthImage { width: view.depth_width, height: view.depth_height, metres: &view.depth_m, min: profile.min_depth, max: profile.max_depth };
        let feats = FeatureImage { channels: contracts::FEATURE_DIM, height: contracts::MOBILESAM_GRID, width: contracts::MOBILESAM_GRID, data: &data };
        let cam = CameraPose::of_agent(&view.pose, self.mono.sensor_height);
        let Some(field) = self.field.as_mut() else { return Ok(None) };
        let added = field.add_view(&cam, self.mono.hfov(), &depth, &feats).map_err(|e| AgentError::Failed(format!("monovln: field: {e}")))?;
        self.p.timings.observations.fetch_add(1, Ordering::Relaxed);
        if added.points == 0 {
            self.p.timings.empty_observations.fetch_add(1, Ordering::Relaxed);
        }
        self.p.timings.add(Stage::Waypoint, t1.elapsed());
        Ok(Some((view, data)))
    }

    /// The panoramic camera's 12 views at this pose (clockwise from the bucket heading), from
    /// this step's observations when they are of this pose, else sensed now.
    fn real_views(&mut self, env: &mut ReplayEnv) -> Result<&RealViews, AgentError> {
        let pose = env.pose();
        let heading = ForwardView::bucket_heading(pose.heading, self.p.bucket);
        let fresh = self.real.as_ref().is_some_and(|r| r.position == pose.position && r.heading == heading && r.views.len() == NUM_VIEWS);
        if !fresh {
            let mut views = Vec::with_capacity(NUM_VIEWS);
            for i in 0..NUM_VIEWS {
                let (v, data) = self.sense(env, cw_view_offset(i))?;
                views.push((data, v.depth_m, v.depth_width, v.depth_height));
            }
            self.real = Some(RealViews { position: pose.position, heading, views });
        }
        self.real.as_ref().ok_or_else(|| AgentError::Failed("monovln: no real views".into()))
    }

    /// Turn to `heading` with the action space's turns and observe there.
    fn look(&mut self, env: &mut ReplayEnv, heading: f64) -> Result<(), AgentError> {
        let before = env.steps();
        env.turn_to(heading);
        self.perception_actions += env.steps() - before;
        if !env.is_done() {
            self.observe(env, 0.0)?;
        }
        Ok(())
    }

    /// A full turn on the spot, observing every 30 degrees; back at the start heading.
    fn rotate_360(&mut self, env: &mut ReplayEnv, viewed: &mut Vec<f64>) -> Result<(), AgentError> {
        let start = env.pose().heading;
        for i in 1..=NUM_VIEWS {
            if env.is_done() {
                break;
            }
            let h = wrap_angle(start + cw_view_offset(i));
            if i == NUM_VIEWS {
                // back where it started: seen already
                let before = env.steps();
                env.turn_to(h);
                self.perception_actions += env.steps() - before;
            } else {
                self.look(env, h)?;
                viewed.push(env.pose().heading);
            }
        }
        Ok(())
    }

    /// Waypoints of this step.
    fn waypoints(&mut self, env: &mut ReplayEnv, map: &TopoMap, ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        let t0 = Instant::now();
        let pose = env.pose();
        let out = match &self.p.waypoints {
            WaypointSource::Bev(model) => {
                let field = self.field.as_ref().ok_or_else(|| AgentError::Failed("monovln: BEV waypoints need the field".into()))?;
                let bev = field.render_bev(&pose);
                let x = Tensor::f32(vec![1, bev.channels, bev.height, bev.width], bev.features).map_err(model_err)?;
                let heat = model.run_one(&[("bev_features", &x)], "heatmap").map_err(model_err)?;
                waypoints::waypoints(heat.as_f32().unwrap_or(&[]), pose.position, pose.heading)
            }
            WaypointSource::Backbone(stage) => {
                let mut pano = Panorama::new(env, self.p.bucket)?;
                let mut episode = super::EpisodeState::default();
                let mut step = StepCtx { env, pano: &mut pano, cache: &self.p.cache, timings: &self.p.backbone_timings, map, episode: &mut episode };
                stage.predict(&mut step, ctx)?
            }
        };
        self.p.timings.add(Stage::Waypoint, t0.elapsed());
        Ok(out)
    }

    /// Node and ghost features from the 12 views: rendered from the field, or with
    /// `views = "real"` the panoramic camera's own.
    fn encode(&mut self, env: &mut ReplayEnv, wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
        // the run's parts outlive this episode: borrowing them leaves `self` free for the masks' stream
        let p = self.p;
        let Some(vm) = &p.views else { return Ok((Vec::new(), vec![Vec::new(); wps.len()])) };
        let t0 = Instant::now();
        let (maps, masks, d) = match p.view_source {
            ViewSource::Rendered => {
                let field = self.field.as_ref().ok_or_else(|| AgentError::Failed("monovln: the planner needs the field".into()))?;
                let pose = env.pose();
                let profile = env.profile();
                let heading = ForwardView::bucket_heading(pose.heading, self.p.bucket);
                let cam = CameraPose { centre: [pose.position[0], pose.position[1] + self.mono.sensor_height, pose.position[2]], heading };
                let intr = Intrinsics { width: self.p.view_size, height: self.p.view_size, hfov: profile.hfov() };
                let views = field.render_panorama(&cam, &intr);
                let unobserved: Vec<Vec<bool>> = views.iter().map(Rendered::unobserved).collect();
                let (maps, masks) = self.encoder_inputs(views.iter().map(|v| &v.features[..]), &unobserved, vm.ipc)?;
                let depth_views: Vec<(&[f32], usize, usize)> = views.iter().map(|v| (&v.depth[..], v.width, v.height)).collect();
                (maps, masks, preprocess::depth_batch(&depth_views).map_err(model_err)?)
            }
            ViewSource::Real => {
                let real = self.real_views(env)?;
                // MobileSAM's 64 x 64 grid averaged 2 x 2 onto the rendered maps' 32 x 32
                let maps: Vec<Vec<f32>> = real.views.iter().map(|(f, ..)| pool_2x2(f, contracts::FEATURE_DIM, contracts::MOBILESAM_GRID)).collect();
                let depth_views: Vec<(&[f32], usize, usize)> = real.views.iter().map(|(_, d, w, h)| (&d[..], *w, *h)).collect();
                let d = preprocess::depth_batch(&depth_views).map_err(model_err)?;
                let seen = vec![vec![false; contracts::VIEW_SIDE * contracts::VIEW_SIDE]; maps.len()];
                let (maps, masks) = self.encoder_inputs(maps.iter().map(|m| &m[..]), &seen, vm.ipc)?;
                (maps, masks, d)
            }
        };
        let feats = vm.encoder.run_one(&[("feature_map", &maps), ("token_mask", &masks)], "view_features").map_err(model_err)?;
        let rgb: Vec<Vec<f32>> = feats.as_f32().unwrap_or(&[]).chunks(512).map(<[f32]>::to_vec).collect();
        let dfeat = vm.depth.run_one(&[("depth", &d)], "depth_features").map_err(model_err)?;
        let depth: Vec<Vec<f32>> = crate::models::cache::split_rows(dfeat).map_err(model_err)?.iter().map(spatial_mean).collect();
        let out = encode_panorama(&vm.panorama, &cw_to_cc(&rgb), &cw_to_cc(&depth), wps)?;
        self.p.timings.add(Stage::View, t0.elapsed());
        Ok(out)
    }

    /// The view encoder's inputs: the 12 maps and their token masks (never-observed tokens and,
    /// with IPC, `ipc_mask_ratio` of all tokens drawn at random, as MAE masks).
    fn encoder_inputs<'v>(&mut self, views: impl Iterator<Item = &'v [f32]>, unobserved: &[Vec<bool>], ipc: bool) -> Result<(Tensor, Tensor), AgentError> {
        let side = contracts::VIEW_SIDE / contracts::VIEW_PATCH;
        let width = contracts::VIEW_SIDE;
        let mut maps = Vec::with_capacity(unobserved.len() * contracts::FEATURE_DIM * contracts::VIEW_SIDE * contracts::VIEW_SIDE);
        let mut masks = Vec::with_capacity(unobserved.len() * contracts::VIEW_TOKENS);
        let n_random = (self.p.mask_ratio * contracts::VIEW_TOKENS as f64).round() as usize;
        for (features, unobserved) in views.zip(unobserved) {
            maps.extend_from_slice(features);
            let mut mask = vec![0f32; contracts::VIEW_TOKENS];
            if ipc {
                for (k, m) in mask.iter_mut().enumerate() {
                    let (tr, tc) = (k / side, k % side);
                    let all = (0..contracts::VIEW_PATCH).all(|dr| (0..contracts::VIEW_PATCH).all(|dc| unobserved[(tr * contracts::VIEW_PATCH + dr) * width + tc * contracts::VIEW_PATCH + dc]));
                    if all {
                        *m = 1.0;
                    }
                }
                // a random subset of n_random tokens (partial Fisher-Yates)
                let mut order: Vec<usize> = (0..contracts::VIEW_TOKENS).collect();
                for i in 0..n_random.min(order.len()) {
                    let j = self.rng.random_range(i..order.len());
                    order.swap(i, j);
                    mask[order[i]] = 1.0;
                }
            }
            masks.extend(mask);
        }
        let n = unobserved.len();
        Ok((
            Tensor::f32(vec![n, contracts::FEATURE_DIM, contracts::VIEW_SIDE, contracts::VIEW_SIDE], maps).map_err(model_err)?,
            Tensor::f32(vec![n, contracts::VIEW_TOKENS], masks).map_err(model_err)?,
        ))
    }
}

impl Agent for MonoVlnAgent {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        let p = &*self.p;
        let mono = MonocularProfile::for_dataset(env.profile()).map_err(|e| AgentError::Failed(format!("monovln: {e}")))?;
        if !mono.same_camera(env.profile()) {
            return Err(AgentError::Failed(format!("monovln: the monocular camera of `{}` (HFOV {} degrees, {}x{}) differs from the captures' cameras: serving it needs a reprojection the replay does not offer yet", mono.dataset, mono.hfov_deg, mono.rgb_width, mono.rgb_height)));
        }
        let rxr = env.profile().name.starts_with("rxr");
        let max_len = p.max_traj_len.unwrap_or(if rxr { 25 } else { 15 });
        p.timings.episodes.fetch_add(1, Ordering::Relaxed);
        let mut controller = p.controller.start(env, ctx)?;
        let t_text = Instant::now();
        let mut planner = p.planner.start_episode(env, ctx)?;
        p.timings.add(Stage::Text, t_text.elapsed());
        let mut ep = Episode { p, mono, field: p.sam.as_ref().map(|_| FeatureField::new(contracts::FEATURE_DIM)), rng: rand_chacha::ChaCha8Rng::seed_from_u64(ctx.seed ^ MASK_SALT), perception_actions: 0, real: None };
        let mut map = TopoMap::new(p.loc_threshold);
        let mut prev: Option<usize> = None;
        let mut out = MonoTrace { waypoints: p.waypoints_name.into(), planner: p.planner.name().into(), steps: Vec::new(), field: None, perception_actions: 0 };
        for stepk in 0..max_len {
            if env.is_done() {
                break;
            }
            p.timings.planning_steps.fetch_add(1, Ordering::Relaxed);
            let before = env.steps();
            // the directions seen from this node
            let mut viewed = vec![env.pose().heading];
            match p.observation {
                Observation::Monocular => {
                    ep.observe(env, 0.0)?;
                }
                Observation::Panorama => {
                    let pose = env.pose();
                    let mut real = Vec::with_capacity(NUM_VIEWS);
                    for i in 0..NUM_VIEWS {
                        if let Some((v, data)) = ep.observe(env, cw_view_offset(i))? {
                            real.push((data, v.depth_m, v.depth_width, v.depth_height));
                        }
                        viewed.push(wrap_angle(pose.heading + cw_view_offset(i)));
                    }
                    if p.view_source == ViewSource::Real {
                        ep.real = Some(RealViews { position: pose.position, heading: ForwardView::bucket_heading(pose.heading, p.bucket), views: real });
                    }
                }
            }
            if p.observation == Observation::Monocular && (p.active == ActivePerception::Rotate360 || (stepk == 0 && p.initial_rotation)) {
                ep.rotate_360(env, &mut viewed)?;
            }
            let base = map.clone();
            let mut looks = 0usize;
            let (wps, cur, localised, plan, decision, entropy) = loop {
                let wps = ep.waypoints(env, &base, ctx)?;
                let (node_embed, cand_embeds) = if p.planner.needs_features() { ep.encode(env, &wps)? } else { (Vec::new(), vec![Vec::new(); wps.len()]) };
                let t_map = Instant::now();
                let pose = env.pose();
                map = base.clone();
                let cands: Vec<_> = wps.iter().zip(cand_embeds).map(|(w, e)| (w.position, e)).collect();
                let (cur, localised) = map.update(prev, stepk + 1, pose.position, node_embed, &cands);
                let entries = map.entries();
                p.timings.add(Stage::MapUpdate, t_map.elapsed());
                let t_plan = Instant::now();
                let input = PlanInput { map: &map, entries: &entries, current: cur, position: pose.position, heading: pose.heading, step: stepk };
                let plan = planner.plan(&input, ctx)?;
                p.timings.plans.fetch_add(1, Ordering::Relaxed);
                p.timings.add(Stage::Planner, t_plan.elapsed());
                map.nodes[cur].stop_score = Some(plan.stop_score);
                let decision = decide(&map, &entries, &plan, stepk, max_len);
                let probs = softmax64(&plan.scores);
                let entropy = uap::normalised_entropy(&probs);
                let direction = match decision {
                    Decision::Ghost { id, .. } => map.ghost(id).map(|g| heading_towards(pose.position, g.mean)),
                    Decision::Stop { .. } => None,
                };
                let fire = p.active.uses_rule() && !env.is_done() && looks < NUM_VIEWS && uap::should_look(direction, &viewed, &probs, p.tau);
                let target = match (fire, p.active) {
                    (true, ActivePerception::RandomView) => {
                        // a random one of the 12 view directions no view has covered yet
                        let free: Vec<f64> = (0..NUM_VIEWS).map(|i| wrap_angle(pose.heading + cw_view_offset(i))).filter(|&h| uap::directionally_novel(h, &viewed)).collect();
                        (!free.is_empty()).then(|| free[ep.rng.random_range(0..free.len())])
                    }
                    (true, _) => direction,
                    _ => None,
                };
                match target {
                    Some(h) => {
                        ep.look(env, h)?;
                        viewed.push(env.pose().heading);
                        looks += 1;
                        p.timings.uap_looks.fetch_add(1, Ordering::Relaxed);
                    }
                    None => break (wps, cur, localised, plan, decision, entropy),
                }
            };
            let pose = env.pose();
            let mut st = trace::step_trace(stepk, cur, pose.position, pose.heading, &wps, &localised, &map, plan.stop_score, &decision);
            let t_ctl = Instant::now();
            let done = etpnav::execute(env, &mut map, controller.as_mut(), cur, &decision, "monovln")?;
            st.tryouts = done.tryouts;
            if done.front.is_some() {
                prev = done.front;
            }
            p.timings.add(Stage::Control, t_ctl.elapsed());
            st.actions = env.steps() - before;
            let stopped = matches!(decision, Decision::Stop { .. });
            out.steps.push(MonoStep { base: st, uap_looks: looks, entropy, field_points: ep.field.as_ref().map_or(0, FeatureField::len) });
            if stopped {
                break;
            }
        }
        p.timings.perception_actions.fetch_add(ep.perception_actions as u64, Ordering::Relaxed);
        out.perception_actions = ep.perception_actions;
        if let Some(f) = &ep.field {
            let bytes = f.memory_bytes();
            p.timings.field_bytes_sum.fetch_add(bytes, Ordering::Relaxed);
            p.timings.field_bytes_max.fetch_max(bytes, Ordering::Relaxed);
            p.timings.field_points_max.fetch_max(f.len() as u64, Ordering::Relaxed);
            out.field = Some(FieldTrace { points: f.len(), bytes, observations: f.observations, empty_observations: f.empty_observations });
        }
        serde_json::to_value(&out).map_err(|e| AgentError::Failed(format!("monovln trace: {e}")))
    }
}

/// A (channels, side, side) map averaged over 2 x 2 cells to (channels, side / 2, side / 2).
fn pool_2x2(data: &[f32], channels: usize, side: usize) -> Vec<f32> {
    let half = side / 2;
    let mut out = vec![0f32; channels * half * half];
    for c in 0..channels {
        let (src, dst) = (&data[c * side * side..(c + 1) * side * side], &mut out[c * half * half..(c + 1) * half * half]);
        for r in 0..half {
            for k in 0..half {
                let at = |rr: usize, kk: usize| src[rr * side + kk];
                dst[r * half + k] = 0.25 * (at(2 * r, 2 * k) + at(2 * r, 2 * k + 1) + at(2 * r + 1, 2 * k) + at(2 * r + 1, 2 * k + 1));
            }
        }
    }
    out
}

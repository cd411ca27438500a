//! FILD-Nav (instruction landmark features) on the ETPNav backbone. What differs, stage by
//! stage (everything else, map, STOP rule and control, is the backbone's):
//!
//! - landmark scoring (new, `scoring::LandmarkScorer`), once per planning step before the
//!   waypoints: Eq. 2-6 on the 12 views' CLIP features, giving F_U per view;
//! - waypoints (`FildWaypoints`): `fild_waypoint_predictor` on DINOv2 RGB (12 x 768), depth
//!   (12 x 128 x 4 x 4) and F_U (12 x 512), clockwise views; Eq. 7 and the 3-layer transformer
//!   are inside the module; the 120 x 12 heatmap goes through the backbone's post-processing.
//!   `landmarks.waypoint = false` uses the `rgbd` variant (no landmark input, FILD-Nav
//!   Table 3 row 1);
//! - node encoding (`FildNodeEncoder`): the backbone's panorama encoder, plus each node's
//!   landmark feature (mean of its 12 views' F_U; a ghost takes the F_U of the view it is seen
//!   in), carried through the map as 512 extra dimensions (merged ghosts average them as they
//!   average the visual part);
//! - planner (`FildPlanner`): `fild_planner` with `gmap_landmark_fts`; `landmarks.node =
//!   false` keeps the backbone's node encoder and planner.

use super::contracts;
use super::landmarks::LandmarkParams;
use super::scoring::{mean_rows, view_row, LandmarkScorer, CLIP_DIM};
use crate::agents::etpnav::planner::{encode_instruction, graph_tensors, plan_output, EpisodePlanner, PlanInput, PlanOutput, PlannerStage};
use crate::agents::etpnav::stages::{NodeEncoderStage, StepCtx, WaypointStage};
use crate::agents::etpnav::waypoints::{self, Waypoint};
use crate::agents::etpnav::{EtpnavAgent, Pipeline, Stage, Timings};
use crate::agents::options::Options;
use crate::agents::perception::{contracts as enc, model_err, stack, ViewEncoder, ViewInput};
use crate::agents::registry::{AgentSpec, OptionSpec};
use crate::agents::{Agent, AgentError, AgentFactory, BuildContext, EpisodeContext, EpisodeState};
use crate::env::ReplayEnv;
use crate::models::{Model, Tensor, TextTokenizer};
use std::sync::Arc;
use std::time::Instant;

/// The planner's visual feature size.
const PANO_DIM: usize = 768;

/// FILD-Nav's own options; the rest go to the backbone.
pub const OPTIONS: &[OptionSpec] = &[OptionSpec {
    key: "landmarks",
    default: "{ waypoint = true, node = true, temperature = 0.01, max_primary = 8, num_co = 5 }",
    about: "[agent.landmarks]: landmark-guided waypoints and landmark-enhanced nodes (Table 2), tau of Eq. 2-3, landmarks kept",
}];

pub const AGENT: AgentSpec = AgentSpec {
    name: "fild-nav",
    about: "FILD-Nav: vision-constrained landmark scoring (Eq. 2-6) driving landmark-guided waypoints and landmark-enhanced node features, on the ETPNav backbone",
    options: &[OPTIONS, crate::agents::etpnav::OPTIONS, crate::agents::etpnav::BACKBONE_OPTIONS],
    contracts: &[contracts::CONTRACTS, crate::agents::etpnav::contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(FildFactory::from_options(o, ctx)?)),
};
pub const LANDMARK_KEYS: [&str; 5] = ["waypoint", "node", "temperature", "max_primary", "num_co"];

use crate::agents::options::opt_err;

/// `[agent.landmarks]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkOptions {
    /// Landmark-guided waypoint prediction (Table 2 "Waypoint").
    pub waypoint: bool,
    /// Landmark-enhanced node encoding (Table 2 "Node").
    pub node: bool,
    pub params: LandmarkParams,
}

impl LandmarkOptions {
    pub fn parse(v: Option<&toml::Value>) -> Result<Self, AgentError> {
        let d = LandmarkParams::default();
        let Some(v) = v else {
            return Ok(LandmarkOptions { waypoint: true, node: true, params: d });
        };
        let t = v.as_table().ok_or_else(|| opt_err("landmarks", "expected a table ([agent.landmarks])"))?;
        for k in t.keys() {
            if !LANDMARK_KEYS.contains(&k.as_str()) {
                return Err(opt_err(&format!("landmarks.{k}"), format!("no such option (options: {})", LANDMARK_KEYS.join(", "))));
            }
        }
        let b = |k: &str| match t.get(k) {
            None => Ok(true),
            Some(toml::Value::Boolean(b)) => Ok(*b),
            Some(v) => Err(opt_err(&format!("landmarks.{k}"), format!("expected true or false, got {v}"))),
        };
        let count = |k: &str, default: usize, min: usize| match t.get(k) {
            None => Ok(default),
            Some(toml::Value::Integer(i)) if *i >= min as i64 => Ok(*i as usize),
            Some(v) => Err(opt_err(&format!("landmarks.{k}"), format!("expected an integer >= {min}, got {v}"))),
        };
        let temperature = match t.get("temperature") {
            None => d.temperature,
            Some(toml::Value::Float(f)) => *f as f32,
            Some(toml::Value::Integer(i)) => *i as f32,
            Some(v) => return Err(opt_err("landmarks.temperature", format!("expected a number, got {v}"))),
        };
        if !(temperature.is_finite() && temperature > 0.0) {
            return Err(opt_err("landmarks.temperature", "must be finite and > 0"));
        }
        Ok(LandmarkOptions {
            waypoint: b("waypoint")?,
            node: b("node")?,
            params: LandmarkParams { temperature, max_primary: count("max_primary", d.max_primary, 1)?, num_co: count("num_co", d.num_co, 0)? },
        })
    }
}

/// The waypoint stage: runs the landmark step of this planning step first (whatever predicts
/// the waypoints, so the tracker advances once per step), then the FILD predictor or, with
/// `waypoints = "oracle"`, the backbone's oracle.
pub struct FildWaypoints {
    pub landmarks: Option<Arc<LandmarkScorer>>,
    pub predictor: FildPredictor,
}

pub enum FildPredictor {
    Model { rgb: Arc<ViewEncoder>, depth: Arc<ViewEncoder>, model: Arc<Model>, use_landmark: bool },
    Other(Box<dyn WaypointStage>),
}

impl WaypointStage for FildWaypoints {
    fn start_episode(&self, state: &mut EpisodeState, ctx: &EpisodeContext) -> Result<(), AgentError> {
        match &self.landmarks {
            Some(l) => l.begin(state, ctx.episode),
            None => Ok(()),
        }
    }
    fn finish_episode(&self, state: &mut EpisodeState, ctx: &EpisodeContext) -> Option<(String, serde_json::Value)> {
        let l = self.landmarks.as_ref()?;
        let steps = l.end(state);
        Some(("landmarks".into(), serde_json::json!({ "names": ctx.episode.landmarks.iter().map(|l| &l.name).collect::<Vec<_>>(), "steps": steps })))
    }
    fn name(&self) -> &str {
        match &self.predictor {
            FildPredictor::Model { use_landmark: true, .. } => "fild_waypoint_predictor",
            FildPredictor::Model { use_landmark: false, .. } => "fild_waypoint_predictor_rgbd",
            FildPredictor::Other(s) => s.name(),
        }
    }
    fn predict(&self, step: &mut StepCtx, ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        let lm = match &self.landmarks {
            Some(s) => Some(s.step(step, ctx.episode)?),
            None => None,
        };
        match &self.predictor {
            FildPredictor::Other(s) => s.predict(step, ctx),
            FildPredictor::Model { rgb, depth, model, use_landmark } => {
                let t0 = Instant::now();
                let r = step.pano.features(step.env, rgb, step.cache)?;
                let d = step.pano.features(step.env, depth, step.cache)?;
                step.timings.add(Stage::Encoders, t0.elapsed());
                let t1 = Instant::now();
                let r = stack(&r)?;
                let d = stack(&d)?;
                let landmark = match (use_landmark, &lm) {
                    (true, Some(c)) => Some(Tensor::f32(vec![1, c.n_views, c.dim], c.features.clone()).map_err(model_err)?),
                    (true, None) => return Err(AgentError::Failed("fild-nav: landmark waypoints without a landmark scorer".into())),
                    (false, _) => None,
                };
                let mut inputs: Vec<(&str, &Tensor)> = vec![("rgb", &r), ("depth_features", &d)];
                if let Some(l) = &landmark {
                    inputs.push(("landmark", l));
                }
                let logits = model.run_one(&inputs, "logits").map_err(model_err)?;
                let pose = step.env.pose();
                let out = waypoints::peaks(logits.as_f32().unwrap_or(&[])).iter().map(|p| waypoints::decode(p, pose.position, step.pano.heading)).collect();
                step.timings.add(Stage::Waypoints, t1.elapsed());
                Ok(out)
            }
        }
    }
}

/// The backbone's node encoder plus the landmark feature: [visual (768) | F_U (512)].
pub struct FildNodeEncoder {
    pub inner: Box<dyn NodeEncoderStage>,
    pub landmarks: Arc<LandmarkScorer>,
}

impl NodeEncoderStage for FildNodeEncoder {
    fn name(&self) -> &str {
        "panorama_encoder+landmarks"
    }
    fn encode(&self, step: &mut StepCtx, wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
        let (mut node, mut ghosts) = self.inner.encode(step, wps)?;
        let c = self.landmarks.current(step.episode).ok_or_else(|| AgentError::Failed("fild-nav: no landmark step before node encoding".into()))?;
        node.extend(mean_rows(&c));
        for (g, w) in ghosts.iter_mut().zip(wps) {
            g.extend(view_row(&c, w.view_cw));
        }
        Ok((node, ghosts))
    }
}

/// The landmark-enhanced planner (`fild_planner`).
pub struct FildPlanner {
    pub planner: Arc<Model>,
    pub text: (Arc<Model>, Arc<TextTokenizer>),
    pub text_rxr: Option<(Arc<Model>, Arc<TextTokenizer>)>,
    pub timings: Arc<Timings>,
}

impl PlannerStage for FildPlanner {
    fn name(&self) -> &str {
        "fild_planner"
    }
    fn needs_features(&self) -> bool {
        true
    }
    fn start_episode(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodePlanner>, AgentError> {
        let t0 = Instant::now();
        let (txt, mask) = encode_instruction(&self.text, self.text_rxr.as_ref(), env, ctx)?;
        self.timings.add(Stage::Text, t0.elapsed());
        Ok(Box::new(FildEpisodePlanner { planner: self.planner.clone(), txt, mask }))
    }
}

struct FildEpisodePlanner {
    planner: Arc<Model>,
    txt: Tensor,
    mask: Tensor,
}

/// Split (1, N, 768 + 512) node features into the visual and the landmark tensors.
pub fn split_features(all: &Tensor) -> Result<(Tensor, Tensor), AgentError> {
    let n = all.shape.get(1).copied().unwrap_or(0);
    let data = all.as_f32().unwrap_or(&[]);
    let w = PANO_DIM + CLIP_DIM;
    if data.len() != n * w {
        return Err(AgentError::Failed(format!("fild-nav: node features of {} values for {n} nodes", data.len())));
    }
    let mut vis = Vec::with_capacity(n * PANO_DIM);
    let mut lm = Vec::with_capacity(n * CLIP_DIM);
    for row in data.chunks_exact(w) {
        vis.extend_from_slice(&row[..PANO_DIM]);
        lm.extend_from_slice(&row[PANO_DIM..]);
    }
    Ok((Tensor::f32(vec![1, n, PANO_DIM], vis).map_err(model_err)?, Tensor::f32(vec![1, n, CLIP_DIM], lm).map_err(model_err)?))
}

impl EpisodePlanner for FildEpisodePlanner {
    fn plan(&mut self, input: &PlanInput, _ctx: &EpisodeContext) -> Result<PlanOutput, AgentError> {
        let g = graph_tensors(input, PANO_DIM + CLIP_DIM)?;
        let (img, lm) = split_features(&g.img_embeds)?;
        let logits = self
            .planner
            .run_one(
                &[
                    ("txt_embeds", &self.txt),
                    ("txt_masks", &self.mask),
                    ("gmap_step_ids", &g.step_ids),
                    ("gmap_img_embeds", &img),
                    ("gmap_pos_fts", &g.pos_fts),
                    ("gmap_masks", &g.masks),
                    ("gmap_visited_masks", &g.visited),
                    ("gmap_pair_dists", &g.pair_dists),
                    ("gmap_landmark_fts", &lm),
                ],
                "logits",
            )
            .map_err(model_err)?;
        // visited nodes can never be chosen (FILD-Nav Sec. 3.5, as ETPNav)
        plan_output("fild-nav", &logits, input)
    }
}

pub struct FildFactory {
    pub pipeline: Arc<Pipeline>,
    pub landmarks: Option<Arc<LandmarkScorer>>,
    pub options: LandmarkOptions,
}

impl FildFactory {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let lopts = LandmarkOptions::parse(options.get("landmarks"))?;
        let rest = o.without(&["landmarks"]);
        let model_wp = Options::new(&rest).str("waypoints", "model")? == "model";
        let mut p = Pipeline::from_options(&rest, ctx)?;
        let model_pl = p.planner.needs_features();
        let md = p.models.as_ref();
        let m = || md.ok_or_else(|| AgentError::Failed("fild-nav: no model folder".into()));
        let node_lm = lopts.node && model_pl;
        let scorer = if (lopts.waypoint && model_wp) || node_lm {
            let md = m()?;
            let clip_text = md.load("clip_text", &enc::CLIP_TEXT)?;
            let tok = TextTokenizer::for_model(&clip_text.path, "clip_text", crate::models::tokenize::CLIP_CONTEXT).map_err(model_err)?;
            Some(Arc::new(LandmarkScorer::new(
                md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?,
                clip_text,
                Arc::new(tok),
                md.load("landmark_scorer", &contracts::LANDMARK_SCORER)?,
                lopts.params,
                p.timings.clone(),
            )))
        } else {
            None
        };
        let predictor = if model_wp {
            let md = m()?;
            let file = if lopts.waypoint { "fild_waypoint_predictor" } else { "fild_waypoint_predictor_rgbd" };
            let model = md.load(file, &contracts::FILD_WAYPOINT_PREDICTOR)?;
            if model.has_input("landmark") != lopts.waypoint {
                return Err(opt_err("landmarks.waypoint", format!("{} {} a `landmark` input", md.path(file).display(), if lopts.waypoint { "lacks" } else { "has" })));
            }
            FildPredictor::Model {
                rgb: md.encoder("dinov2", &enc::DINOV2, ViewInput::ImagenetRgb)?,
                depth: md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                model,
                use_landmark: lopts.waypoint,
            }
        } else {
            FildPredictor::Other(std::mem::replace(&mut p.waypoints, Box::new(NoWaypoints)))
        };
        let mut planner = None;
        if node_lm {
            let md = m()?;
            let rxr = if md.path("text_encoder_rxr").is_file() { Some(md.text("text_encoder_rxr", crate::models::tokenize::RXR_MAX_TOKENS)?) } else { None };
            planner = Some(FildPlanner {
                planner: md.load("fild_planner", &contracts::FILD_PLANNER)?,
                text: md.text("text_encoder", crate::models::tokenize::R2R_MAX_TOKENS)?,
                text_rxr: rxr,
                timings: p.timings.clone(),
            });
        }
        p.waypoints = Box::new(FildWaypoints { landmarks: scorer.clone(), predictor });
        if let Some(planner) = planner {
            let sc = scorer.clone().ok_or_else(|| AgentError::Failed("fild-nav: no landmark scorer".into()))?;
            let inner = std::mem::replace(&mut p.nodes, Box::new(crate::agents::etpnav::stages::NoFeatures));
            p.nodes = Box::new(FildNodeEncoder { inner, landmarks: sc });
            p.planner = Box::new(planner);
        }
        Ok(FildFactory { pipeline: Arc::new(p), landmarks: scorer, options: lopts })
    }
}

/// Placeholder while the backbone's waypoint stage is moved into `FildWaypoints`.
struct NoWaypoints;

impl WaypointStage for NoWaypoints {
    fn name(&self) -> &str {
        "none"
    }
    fn predict(&self, _step: &mut StepCtx, _ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        Ok(Vec::new())
    }
}

impl AgentFactory for FildFactory {
    fn name(&self) -> &str {
        "fild-nav"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(EtpnavAgent { pipeline: self.pipeline.clone() }))
    }
    fn stats(&self) -> serde_json::Value {
        let mut s = self.pipeline.stats();
        if let Some(m) = s.as_object_mut() {
            m.insert(
                "fild_nav".into(),
                serde_json::json!({
                    "landmarks_waypoint": self.options.waypoint,
                    "landmarks_node": self.options.node,
                    "temperature": self.options.params.temperature,
                    "max_primary": self.options.params.max_primary,
                    "num_co": self.options.params.num_co,
                    "landmark_scoring": self.landmarks.is_some(),
                }),
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn landmark_options_parse_and_reject() {
        let o = LandmarkOptions::parse(None).unwrap();
        assert!(o.waypoint && o.node);
        assert_eq!(o.params, LandmarkParams::default());
        let v: toml::Value = toml::from_str::<toml::Table>("[l]\nwaypoint = false\ntemperature = 0.05\nnum_co = 2").unwrap()["l"].clone();
        let o = LandmarkOptions::parse(Some(&v)).unwrap();
        assert!(!o.waypoint && o.node && o.params.num_co == 2 && (o.params.temperature - 0.05).abs() < 1e-9);
        for bad in ["[l]\nwaypont = true", "[l]\ntemperature = 0", "[l]\nnode = 1", "[l]\nmax_primary = 0"] {
            let v = toml::from_str::<toml::Table>(bad).unwrap()["l"].clone();
            assert!(LandmarkOptions::parse(Some(&v)).is_err(), "{bad}");
        }
        assert!(LandmarkOptions::parse(Some(&toml::Value::Boolean(true))).is_err());
    }

    #[test]
    fn node_features_split_into_visual_and_landmark() {
        let n = 2;
        let mut d = Vec::new();
        for i in 0..n {
            d.extend(std::iter::repeat_n(i as f32, PANO_DIM));
            d.extend(std::iter::repeat_n(10.0 + i as f32, CLIP_DIM));
        }
        let (v, l) = split_features(&Tensor::f32(vec![1, n, PANO_DIM + CLIP_DIM], d).unwrap()).unwrap();
        assert_eq!(v.shape, vec![1, 2, PANO_DIM]);
        assert_eq!(l.shape, vec![1, 2, CLIP_DIM]);
        assert_eq!(v.as_f32().unwrap()[PANO_DIM], 1.0);
        assert_eq!(l.as_f32().unwrap()[0], 10.0);
        assert!(split_features(&Tensor::f32(vec![1, 1, 4], vec![0.0; 4]).unwrap()).is_err());
    }
}

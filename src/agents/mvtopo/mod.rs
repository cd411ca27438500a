//! MV-Topo (Liu et al., "Multiple Visual Features in Topological Map for Vision-and-Language
//! Navigation in Continuous Environments") on the ETPNav backbone.
//!
//! Only the node encoder differs from `etpnav`: waypoints, map, planner and control are the
//! backbone's. Per view, three encoders (CLIP ViT-B/32 RGB `clip_image`, DD-PPO depth
//! `depth_encoder`, the segmentation network's last feature layer `semantic_encoder`) give
//! f^r, f^d, f^s; the `mvtopo_fusion` ONNX module does Eq. 1-3 (pooling, dropout = identity
//! at evaluation, linear, layer norm, sum) and returns v^img per view; the
//! `mvtopo_panorama_encoder` contextualises the 12 view tokens; Eq. 4: the node feature is the
//! mean of the 12 tokens, and a ghost's feature is the token of the view it is seen in (the
//! paper: "the visual embeddings of the angles at which they can be observed").
//!
//! Unlike ETPNav's panorama encoder, the tokens are always the 12 views (counter-clockwise,
//! each at its centre angle, nav type 1 when a waypoint falls in it, else 2), so Eq. 4's mean
//! is over exactly 12 tokens whatever the number of waypoints.
//!
//! Ablations (`fusion`, `semantic_pool`) pick the fusion file; the learned weights are inside
//! it, the Rust side only decides which feature maps to feed (`none` gets no semantic map).

pub mod contracts;

use super::etpnav::stages::{angle_feature, NodeEncoderStage, StepCtx};
use super::etpnav::waypoints::{cw_to_cc, Waypoint, NUM_VIEWS};
use super::etpnav::{EtpnavAgent, Pipeline, Stage};
use super::options::{opt_err, Options};
use super::perception::panorama::batch;
use super::perception::{contracts as enc, model_err, ViewEncoder, ViewInput};
use super::registry::{AgentSpec, OptionSpec};
use super::{Agent, AgentError, AgentFactory, BuildContext};
use crate::models::{Model, Tensor};
use std::f64::consts::TAU;
use std::sync::Arc;
use std::time::Instant;

/// MV-Topo's own options; the rest go to the backbone.
pub const OPTIONS: &[OptionSpec] = &[
    OptionSpec { key: "fusion", default: "\"late\"", about: "\"none\" (RGB and depth), \"early\" or \"late\" fusion of the semantic features (Table II)" },
    OptionSpec { key: "semantic_pool", default: "\"max\"", about: "\"max\" or \"avg\" pooling of the semantic map (Table III)" },
    OptionSpec { key: "fusion_model", default: "by fusion and pool", about: "the fusion model's file stem" },
];

pub const AGENT: AgentSpec = AgentSpec {
    name: "mv-topo",
    about: "MV-Topo: CLIP RGB, DD-PPO depth and semantic-segmentation features fused per view (Eq. 1-3) on the ETPNav backbone",
    options: &[OPTIONS, super::etpnav::OPTIONS, super::etpnav::BACKBONE_OPTIONS],
    contracts: &[contracts::CONTRACTS, super::etpnav::contracts::CONTRACTS],
    build: |o, ctx| Ok(Box::new(MvTopoFactory::from_options(o, ctx)?)),
};

/// Which fusion of Table II / pooling of Table III.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fusion {
    /// RGB + depth only (Table II row 1).
    None,
    /// RGB and semantic concatenated and convolved before the depth fusion (Table II row 2).
    Early,
    /// RGB, depth and semantic processed in parallel and summed (the paper's model).
    Late,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SemanticPool {
    Avg,
    Max,
}

/// The fusion model file of a variant and the `vln.variant` metadata it must carry.
pub fn fusion_variant(fusion: Fusion, pool: SemanticPool) -> Result<(&'static str, &'static str), AgentError> {
    match (fusion, pool) {
        (Fusion::Late, SemanticPool::Max) => Ok(("mvtopo_fusion", "late-max")),
        (Fusion::Late, SemanticPool::Avg) => Ok(("mvtopo_fusion_late_avg", "late-avg")),
        (Fusion::Early, SemanticPool::Max) => Ok(("mvtopo_fusion_early", "early-max")),
        (Fusion::Early, SemanticPool::Avg) => Err(opt_err("semantic_pool", "early fusion exists only with max pooling (MV-Topo Table II); use semantic_pool = \"max\"")),
        // no semantic branch: the pooling does not apply
        (Fusion::None, _) => Ok(("mvtopo_fusion_none", "none")),
    }
}


/// The fused node encoder.
pub struct MvTopoNodeEncoder {
    pub rgb: Arc<ViewEncoder>,
    pub depth: Arc<ViewEncoder>,
    /// None for `fusion = "none"`.
    pub semantic: Option<Arc<ViewEncoder>>,
    pub fusion: Arc<Model>,
    pub panorama: Arc<Model>,
    pub label: String,
}

/// The 12 panorama tokens' inputs (counter-clockwise views): angle features and nav types.
pub fn view_tokens(waypoints: &[Waypoint]) -> (Vec<f32>, Vec<i64>) {
    let mut has = [false; NUM_VIEWS];
    for w in waypoints {
        if let Some(h) = has.get_mut(w.view_cc) {
            *h = true;
        }
    }
    let mut angle = Vec::with_capacity(NUM_VIEWS * 4);
    let mut types = Vec::with_capacity(NUM_VIEWS);
    for (j, &h) in has.iter().enumerate() {
        angle.extend_from_slice(&angle_feature((1.0 - j as f64 / NUM_VIEWS as f64) * TAU));
        types.push(if h { 1 } else { 2 });
    }
    (angle, types)
}

/// Eq. 4 and the ghosts: mean of the 12 tokens, and each waypoint's view token.
pub fn node_and_ghosts(tokens: &[f32], waypoints: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
    if tokens.is_empty() || !tokens.len().is_multiple_of(NUM_VIEWS) {
        return Err(AgentError::Failed(format!("mv-topo: panorama encoder returned {} values for {NUM_VIEWS} tokens", tokens.len())));
    }
    let dim = tokens.len() / NUM_VIEWS;
    let mut mean = vec![0f64; dim];
    for row in tokens.chunks_exact(dim) {
        mean.iter_mut().zip(row).for_each(|(m, &v)| *m += f64::from(v));
    }
    let mean = mean.into_iter().map(|m| (m / NUM_VIEWS as f64) as f32).collect();
    let ghosts = waypoints
        .iter()
        .map(|w| tokens.get(w.view_cc * dim..(w.view_cc + 1) * dim).map(<[f32]>::to_vec).ok_or_else(|| AgentError::Failed(format!("mv-topo: waypoint in view {}", w.view_cc))))
        .collect::<Result<_, _>>()?;
    Ok((mean, ghosts))
}

impl NodeEncoderStage for MvTopoNodeEncoder {
    fn name(&self) -> &str {
        &self.label
    }
    fn encode(&self, step: &mut StepCtx, wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
        let t0 = Instant::now();
        // clockwise from straight ahead, as the panorama serves them
        let rgb = step.pano.features(step.env, &self.rgb, step.cache)?;
        let depth = step.pano.features(step.env, &self.depth, step.cache)?;
        let semantic = match &self.semantic {
            Some(s) => Some(step.pano.features(step.env, s, step.cache)?),
            None => None,
        };
        step.timings.add(Stage::Encoders, t0.elapsed());
        let t1 = Instant::now();
        // the planner's counter-clockwise order
        let rgb = batch(&cw_to_cc(&rgb))?;
        let depth = batch(&cw_to_cc(&depth))?;
        let semantic = semantic.map(|s| batch(&cw_to_cc(&s))).transpose()?;
        let mut inputs: Vec<(&str, &Tensor)> = vec![("rgb", &rgb), ("depth", &depth)];
        if let Some(s) = &semantic {
            inputs.push(("semantic", s));
        }
        let visual = self.fusion.run_one(&inputs, "visual").map_err(model_err)?;
        let (angle, types) = view_tokens(wps);
        let dim = visual.row_len();
        let visual = Tensor::f32(vec![1, NUM_VIEWS, dim], visual.into_f32().unwrap_or_default()).map_err(model_err)?;
        let angle = Tensor::f32(vec![1, NUM_VIEWS, 4], angle).map_err(model_err)?;
        let types = Tensor::i64(vec![1, NUM_VIEWS], types).map_err(model_err)?;
        let lengths = Tensor::i64(vec![1], vec![NUM_VIEWS as i64]).map_err(model_err)?;
        let out = self
            .panorama
            .run_one(&[("visual", &visual), ("angle", &angle), ("nav_types", &types), ("lengths", &lengths)], "pano_embeds")
            .map_err(model_err)?;
        let r = node_and_ghosts(out.as_f32().unwrap_or(&[]), wps);
        step.timings.add(Stage::Panorama, t1.elapsed());
        r
    }
}

pub struct MvTopoFactory {
    pub pipeline: Arc<Pipeline>,
    pub fusion: Fusion,
    pub semantic_pool: SemanticPool,
    /// The fusion file stem and the variant it declares (None: no features needed).
    pub fusion_model: Option<(String, Option<String>)>,
}

impl MvTopoFactory {
    pub fn from_options(options: &toml::Table, ctx: &BuildContext) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let fusion = match o.choice("fusion", &["none", "early", "late"], "late")? {
            "none" => Fusion::None,
            "early" => Fusion::Early,
            _ => Fusion::Late,
        };
        let pool = if o.choice("semantic_pool", &["max", "avg"], "max")? == "avg" { SemanticPool::Avg } else { SemanticPool::Max };
        let (default_file, want_variant) = fusion_variant(fusion, pool)?;
        let file = o.str("fusion_model", default_file)?.to_string();
        let mut backbone = Pipeline::from_options(&o.without(&["fusion", "semantic_pool", "fusion_model"]), ctx)?;
        let mut fusion_model = None;
        if backbone.planner.needs_features() {
            let md = backbone.models.as_ref().ok_or_else(|| AgentError::Failed("mv-topo: no model folder".into()))?;
            let fusion_m = md.load(&file, &contracts::MVTOPO_FUSION)?;
            let declared = fusion_m.meta("vln.variant").map(str::to_string);
            if let Some(v) = &declared {
                if v != want_variant {
                    return Err(opt_err("fusion", format!("{} declares variant `{v}`, but fusion/semantic_pool ask for `{want_variant}`", md.path(&file).display())));
                }
            }
            let takes_semantic = fusion_m.has_input("semantic");
            if takes_semantic == (fusion == Fusion::None) {
                return Err(opt_err("fusion", format!("{} {} a `semantic` input, which fusion = \"{}\" {}", md.path(&file).display(), if takes_semantic { "has" } else { "lacks" }, fusion_name(fusion), if takes_semantic { "does not feed" } else { "needs" })));
            }
            let semantic = if takes_semantic { Some(md.encoder("semantic_encoder", &enc::SEMANTIC_ENCODER, ViewInput::ImagenetRgb)?) } else { None };
            backbone.nodes = Box::new(MvTopoNodeEncoder {
                rgb: md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?,
                depth: md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
                semantic,
                fusion: fusion_m,
                panorama: md.load("mvtopo_panorama_encoder", &contracts::MVTOPO_PANORAMA_ENCODER)?,
                label: format!("mvtopo_{}_{}", fusion_name(fusion), if fusion == Fusion::None { "-" } else { pool_name(pool) }),
            });
            fusion_model = Some((file, declared));
        }
        Ok(MvTopoFactory { pipeline: Arc::new(backbone), fusion, semantic_pool: pool, fusion_model })
    }
}

pub fn fusion_name(f: Fusion) -> &'static str {
    match f {
        Fusion::None => "none",
        Fusion::Early => "early",
        Fusion::Late => "late",
    }
}

pub fn pool_name(p: SemanticPool) -> &'static str {
    match p {
        SemanticPool::Avg => "avg",
        SemanticPool::Max => "max",
    }
}

impl AgentFactory for MvTopoFactory {
    fn name(&self) -> &str {
        "mv-topo"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(EtpnavAgent { pipeline: self.pipeline.clone() }))
    }
    fn stats(&self) -> serde_json::Value {
        let mut s = self.pipeline.stats();
        if let Some(m) = s.as_object_mut() {
            m.insert(
                "mv_topo".into(),
                serde_json::json!({
                    "fusion": fusion_name(self.fusion),
                    "semantic_pool": pool_name(self.semantic_pool),
                    "fusion_model": self.fusion_model.as_ref().map(|f| &f.0),
                    "fusion_variant": self.fusion_model.as_ref().and_then(|f| f.1.clone()),
                }),
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::etpnav::waypoints::{view_cc_of_row, view_cw_of_row, waypoint_at};

    fn wp(row: usize) -> Waypoint {
        let cw = row as f64 / 120.0 * TAU;
        waypoint_at(cw, 1.0, view_cw_of_row(row), view_cc_of_row(row), [0.0; 3], 0.0)
    }

    #[test]
    fn variants_map_to_the_model_files() {
        assert_eq!(fusion_variant(Fusion::Late, SemanticPool::Max).unwrap(), ("mvtopo_fusion", "late-max"));
        assert_eq!(fusion_variant(Fusion::Late, SemanticPool::Avg).unwrap(), ("mvtopo_fusion_late_avg", "late-avg"));
        assert_eq!(fusion_variant(Fusion::Early, SemanticPool::Max).unwrap(), ("mvtopo_fusion_early", "early-max"));
        assert_eq!(fusion_variant(Fusion::None, SemanticPool::Avg).unwrap().0, "mvtopo_fusion_none");
        assert!(fusion_variant(Fusion::Early, SemanticPool::Avg).is_err());
    }

    #[test]
    fn tokens_are_the_twelve_views_counter_clockwise() {
        // row 0: straight ahead (view 0); row 30: 90 degrees clockwise = cc view 9
        let (angle, types) = view_tokens(&[wp(0), wp(30)]);
        assert_eq!(types, vec![1, 2, 2, 2, 2, 2, 2, 2, 2, 1, 2, 2]);
        // cc view 3 is 90 degrees left = 270 degrees clockwise: sin -1, cos 0
        assert!((angle[3 * 4] + 1.0).abs() < 1e-6 && angle[3 * 4 + 1].abs() < 1e-6);
        assert!(angle[0].abs() < 1e-6 && angle[1..4] == [1.0, 0.0, 1.0]);
    }

    #[test]
    fn node_is_the_mean_of_twelve_tokens_and_ghosts_their_view() {
        // dim 2; token j = (j, 1)
        let tokens: Vec<f32> = (0..12).flat_map(|j| [j as f32, 1.0]).collect();
        let (node, ghosts) = node_and_ghosts(&tokens, &[wp(30), wp(0)]).unwrap();
        assert!((node[0] - 5.5).abs() < 1e-6 && (node[1] - 1.0).abs() < 1e-6);
        assert_eq!(ghosts, vec![vec![9.0, 1.0], vec![0.0, 1.0]]);
        assert!(node_and_ghosts(&tokens[..5], &[]).is_err());
    }
}

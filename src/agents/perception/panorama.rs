//! The 12-view panorama of one planning step and its cached per-view features.
//!
//! Views are rendered at a heading snapped to `heading_bucket_deg` (the feature cache keys on
//! an integer bucket, so the rendered view must be the bucket's view whether it comes from the
//! cache or not). View i (clockwise order, the waypoint predictor's) looks at
//! bucket heading - i x 30 degrees. Encoders see the views through `FeatureCache::get_or_compute`:
//! only missing views are rendered, all misses of a call go through one model call.

use super::NUM_VIEWS;
use crate::agents::AgentError;
use crate::env::ReplayEnv;
use crate::format::cubemap::Channels;
use crate::geometry::wrap_angle;
use crate::models::{preprocess, Feature, FeatureCache, FeatureKey, Model, ModelError, Namespace, NamespaceInfo, Tensor};
use crate::profile::SensorProfile;
use std::collections::BTreeMap;
use std::sync::Arc;

/// What an encoder takes from a view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewInput {
    /// RGB with CLIP normalisation (clip_image).
    ClipRgb,
    /// RGB with ImageNet normalisation (dinov2, semantic_encoder).
    ImagenetRgb,
    /// Depth in metres for the DD-PPO encoder.
    Depth,
}

impl ViewInput {
    /// How the feature store names the input (part of its namespace).
    pub fn store_name(self) -> &'static str {
        match self {
            ViewInput::ClipRgb => "clip-rgb",
            ViewInput::ImagenetRgb => "imagenet-rgb",
            ViewInput::Depth => "depth-m",
        }
    }
}

/// A per-view encoder: a model, which input it needs and which output it caches.
pub struct ViewEncoder {
    /// Cache key part: names the encoder (the model file stem).
    pub name: String,
    /// SHA-256 of the model file: the feature store keys on the encoder's bytes, not its name.
    pub sha256: String,
    pub model: Arc<Model>,
    pub input: ViewInput,
    pub input_name: &'static str,
    pub output_name: &'static str,
}

impl ViewEncoder {
    /// The feature store's namespace of this encoder's views of one capture (None when the
    /// model's digest is unknown: its entries could not be told from another model's).
    pub fn namespace(&self, scene: &str, capture_path: &str, capture_sha256: &str, heading_buckets: i32) -> Option<Namespace> {
        if self.sha256.is_empty() {
            return None;
        }
        Some(Namespace::new(NamespaceInfo {
            scene: scene.to_string(),
            capture: capture_path.to_string(),
            capture_sha256: capture_sha256.to_string(),
            encoder: self.name.clone(),
            encoder_sha256: self.sha256.clone(),
            input: self.input.store_name().to_string(),
            output: self.output_name.to_string(),
            heading_buckets,
            view_pipeline_version: crate::models::store::VIEW_PIPELINE_VERSION,
        }))
    }
}

pub fn model_err(e: ModelError) -> AgentError {
    AgentError::Model(e)
}

/// Where a step's views come from.
enum ViewSource<'a> {
    Cube(Arc<crate::format::cubemap::CubeFaces>),
    Exact(&'a dyn crate::env::PoseRenderer),
}

/// The panorama the agent sees at one planning step.
pub struct Panorama {
    pub scene: Arc<str>,
    /// The lattice node the views come from (with exact observations, the position's site).
    pub node: usize,
    /// Where the agent stood (exact observations are rendered there).
    pub position: crate::geometry::Point3,
    /// Heading bucket of view 0 (straight ahead).
    pub bucket: i32,
    pub buckets_per_turn: i32,
    /// Heading of view 0 (the bucket's heading), radians.
    pub heading: f64,
    features: BTreeMap<String, Vec<Feature>>,
    /// The node's decoded cube and the RGB views rendered from it, kept for the step: several
    /// encoders read the same views (CLIP, DINOv2, the segmentation network).
    cube: Option<Arc<crate::format::cubemap::CubeFaces>>,
    rgb_views: BTreeMap<i32, Arc<crate::format::cubemap::PinholeView>>,
}

impl Panorama {
    pub fn new(env: &mut ReplayEnv, bucket_deg: f64) -> Result<Self, AgentError> {
        let (node, _) = env.snap_for_observation()?;
        let buckets_per_turn = (360.0 / bucket_deg).round() as i32;
        let h = env.pose().heading.to_degrees();
        let bucket = ((h / bucket_deg).round() as i32).rem_euclid(buckets_per_turn);
        let heading = wrap_angle((bucket as f64 * bucket_deg).to_radians());
        Ok(Panorama { scene: env.capture().scene_id().into(), node, position: env.pose().position, bucket, buckets_per_turn, heading, features: BTreeMap::new(), cube: None, rgb_views: BTreeMap::new() })
    }

    /// Heading bucket of clockwise view i.
    pub fn view_bucket(&self, i: usize) -> i32 {
        let per_view = self.buckets_per_turn / NUM_VIEWS as i32;
        (self.bucket - i as i32 * per_view).rem_euclid(self.buckets_per_turn)
    }

    pub fn bucket_heading(&self, b: i32) -> f64 {
        wrap_angle(b as f64 * std::f64::consts::TAU / self.buckets_per_turn as f64)
    }

    /// The 12 views' features of `enc`, clockwise from straight ahead.
    pub fn features(&mut self, env: &ReplayEnv, enc: &ViewEncoder, cache: &FeatureCache) -> Result<Vec<Feature>, AgentError> {
        if let Some(f) = self.features.get(&enc.name) {
            return Ok(f.clone());
        }
        // keyed by the capture's digest: two datasets' captures of one scene have other sensors
        let keys: Vec<FeatureKey> = (0..NUM_VIEWS).map(|i| FeatureKey::new(env.capture().digest(), self.node as u32, self.view_bucket(i), &enc.name)).collect();
        // exact observations' sites are numbered in the order a run reaches them, so a site id
        // means nothing to another run: only lattice views are stored
        let ns = || match env.exact() {
            Some(_) => None,
            None => {
                let c = env.capture();
                enc.namespace(c.scene_id(), &c.path().display().to_string(), c.digest(), self.buckets_per_turn)
            }
        };
        let capture = env.capture();
        let exact = env.exact();
        let position = self.position;
        let profile: SensorProfile = env.profile().clone();
        let bpt = self.buckets_per_turn;
        let node = self.node;
        let (cube_slot, rgb_views) = (&mut self.cube, &mut self.rgb_views);
        let feats = cache
            .get_or_compute_stored(&keys, ns, |miss| {
                // Lattice replay decodes the node's cube once per step; exact views are rendered.
                let source = match exact {
                    Some(r) => ViewSource::Exact(r),
                    None => ViewSource::Cube(match cube_slot {
                        Some(c) => c.clone(),
                        None => cube_slot.insert(Arc::new(capture.cube(node).map_err(|e| ModelError::Invalid(e.to_string()))?)).clone(),
                    }),
                };
                let view = |h: f64, ch: Channels| match &source {
                    ViewSource::Cube(c) => capture.view_from_cube(c, h, ch),
                    ViewSource::Exact(r) => r.view(position, h, ch),
                };
                let heading = |k: &FeatureKey| wrap_angle(k.heading as f64 * std::f64::consts::TAU / bpt as f64);
                let batch = match enc.input {
                    ViewInput::ClipRgb | ViewInput::ImagenetRgb => {
                        let views: Vec<Arc<crate::format::cubemap::PinholeView>> =
                            miss.iter().map(|k| rgb_views.entry(k.heading).or_insert_with(|| Arc::new(view(heading(k), Channels::Rgb))).clone()).collect();
                        let refs: Vec<(&[u8], usize, usize)> = views.iter().map(|v| (&v.rgb[..], v.width as usize, v.height as usize)).collect();
                        if enc.input == ViewInput::ClipRgb {
                            preprocess::clip_image_batch(&refs)?
                        } else {
                            preprocess::imagenet_batch(&refs)?
                        }
                    }
                    ViewInput::Depth => {
                        let views: Vec<(Vec<f32>, usize, usize)> = miss
                            .iter()
                            .map(|k| {
                                let v = view(heading(k), Channels::Depth);
                                // what the agent's sensor reports, back in metres for the encoder
                                let d = v.depth.iter().map(|&m| depth_metres(&profile, crate::env::replay::depth_for_agent(&profile, m))).collect();
                                (d, v.width as usize, v.height as usize)
                            })
                            .collect();
                        let refs: Vec<(&[f32], usize, usize)> = views.iter().map(|(d, w, h)| (&d[..], *w, *h)).collect();
                        preprocess::depth_batch(&refs)?
                    }
                };
                let out = cache.run_encoder(&enc.model, enc.input_name, enc.output_name, batch)?;
                crate::models::cache::split_rows(out)
            })
            .map_err(model_err)?;
        self.features.insert(enc.name.clone(), feats.clone());
        Ok(feats)
    }
}

/// The agent's depth reading back in metres (normalised readings span min..max depth).
pub fn depth_metres(profile: &SensorProfile, d: f32) -> f32 {
    if profile.depth_unit == "normalized" {
        profile.min_depth as f32 + d * (profile.max_depth - profile.min_depth) as f32
    } else {
        d
    }
}

/// Stack features (each of shape S) into one tensor (1, n, S...).
pub fn stack(feats: &[Feature]) -> Result<Tensor, AgentError> {
    let mut t = batch(feats)?;
    t.shape.insert(0, 1);
    Ok(t)
}

/// Views' features as one batch (n, S...).
pub fn batch(feats: &[Feature]) -> Result<Tensor, AgentError> {
    let shape = feats.first().map(|f| f.shape.clone()).unwrap_or_default();
    let mut data = Vec::with_capacity(feats.len() * feats.first().map_or(0, |f| f.len()));
    for f in feats {
        if f.shape != shape {
            return Err(AgentError::Failed("view features of different shapes".into()));
        }
        data.extend_from_slice(f.as_f32().ok_or_else(|| AgentError::Failed("view features must be float32".into()))?);
    }
    let mut full = vec![feats.len()];
    full.extend(shape);
    Tensor::f32(full, data).map_err(model_err)
}

/// Average over everything after the first axis: (C, H, W) -> C (ETPNav's space_pool_depth).
pub fn spatial_mean(f: &Tensor) -> Vec<f32> {
    let c = f.shape.first().copied().unwrap_or(0);
    let rest: usize = f.shape.iter().skip(1).product::<usize>().max(1);
    let data = f.as_f32().unwrap_or(&[]);
    (0..c).map(|i| data[i * rest..(i + 1) * rest].iter().sum::<f32>() / rest as f32).collect()
}

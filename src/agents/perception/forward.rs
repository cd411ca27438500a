//! The single forward camera: one RGB-D view at the agent's heading (snapped to the heading
//! bucket, so cached features and the rendered view agree), as monocular agents see the world
//! (OVL-MAP's map is built from it). Encoders go through the feature cache like the panorama's.

use super::panorama::{depth_metres, model_err, ViewEncoder, ViewInput};
use crate::agents::AgentError;
use crate::env::ReplayEnv;
use crate::format::cubemap::{Channels, PinholeView};
use crate::geometry::{wrap_angle, Pose};
use crate::models::{preprocess, Feature, FeatureCache, FeatureKey, Model, Tensor};
use std::sync::Arc;

pub struct ForwardView {
    pub scene: Arc<str>,
    /// The capture's digest (the feature cache's key) and the store's namespace part of it.
    capture: Arc<str>,
    store_ns: Option<StoreContext>,
    pub node: usize,
    pub bucket: i32,
    /// The agent's pose when the view was taken, with the heading the view was rendered at.
    pub pose: Pose,
    pub rgb: PinholeView,
    /// What the depth sensor reported, in metres (row-major, `depth_width x depth_height`).
    pub depth_m: Vec<f32>,
    pub depth_width: usize,
    pub depth_height: usize,
}

/// What the feature store needs of the view's capture (None with exact observations, whose
/// site ids mean nothing to another run).
struct StoreContext {
    capture: String,
    per_turn: i32,
}

impl ForwardView {
    pub fn new(env: &mut ReplayEnv, bucket_deg: f64) -> Result<Self, AgentError> {
        Self::at_offset(env, bucket_deg, 0.0)
    }

    /// The view at the agent's heading plus `offset` radians (a panorama's other views, as a
    /// panoramic camera would take them without turning), snapped like the forward one.
    pub fn at_offset(env: &mut ReplayEnv, bucket_deg: f64, offset: f64) -> Result<Self, AgentError> {
        let mut pose = env.pose();
        pose.heading = wrap_angle(pose.heading + offset);
        let per_turn = (360.0 / bucket_deg).round() as i32;
        let bucket = Self::bucket_of(pose.heading, bucket_deg);
        let heading = Self::bucket_heading(pose.heading, bucket_deg);
        let obs = env.observe(wrap_angle(heading - env.pose().heading), Channels::Both)?;
        let profile = env.profile();
        let depth_m = obs.depth.iter().map(|&d| depth_metres(profile, d)).collect();
        let store_ns = env.exact().is_none().then(|| StoreContext { capture: env.capture().path().display().to_string(), per_turn });
        Ok(ForwardView {
            scene: env.capture().scene_id().into(),
            capture: env.capture().digest().into(),
            store_ns,
            node: obs.node,
            bucket,
            pose: Pose { position: pose.position, heading },
            rgb: obs.rgb,
            depth_m,
            depth_width: profile.depth_width as usize,
            depth_height: profile.depth_height as usize,
        })
    }

    /// The heading bucket a heading falls in (`bucket_deg` wide, 0 at heading 0).
    pub fn bucket_of(heading: f64, bucket_deg: f64) -> i32 {
        let per_turn = (360.0 / bucket_deg).round() as i32;
        ((heading.to_degrees() / bucket_deg).round() as i32).rem_euclid(per_turn)
    }

    /// The heading a view at `heading` is rendered at: its bucket's.
    pub fn bucket_heading(heading: f64, bucket_deg: f64) -> f64 {
        wrap_angle((Self::bucket_of(heading, bucket_deg) as f64 * bucket_deg).to_radians())
    }

    fn input(&self, input: ViewInput) -> crate::models::Result<Tensor> {
        let rgb = [(&self.rgb.rgb[..], self.rgb.width as usize, self.rgb.height as usize)];
        match input {
            ViewInput::ClipRgb => preprocess::clip_image_batch(&rgb),
            ViewInput::ImagenetRgb => preprocess::imagenet_batch(&rgb),
            ViewInput::Depth => preprocess::depth_batch(&[(&self.depth_m[..], self.depth_width, self.depth_height)]),
        }
    }

    /// The view as `input` expects it, batch of one (for models outside the cache).
    pub fn tensor(&self, input: ViewInput) -> Result<Tensor, AgentError> {
        self.input(input).map_err(model_err)
    }

    /// The view's feature from a per-view encoder, through the cache.
    pub fn features(&self, enc: &ViewEncoder, cache: &FeatureCache) -> Result<Feature, AgentError> {
        let key = FeatureKey::new(&self.capture, self.node as u32, self.bucket, &enc.name);
        let ns = || self.store_ns.as_ref().and_then(|c| enc.namespace(&self.scene, &c.capture, &self.capture, c.per_turn));
        let mut f = cache
            .get_or_compute_stored(&[key], ns, |_| {
                let out = cache.run_encoder(&enc.model, enc.input_name, enc.output_name, self.input(enc.input)?)?;
                crate::models::cache::split_rows(out)
            })
            .map_err(model_err)?;
        f.pop().ok_or_else(|| AgentError::Failed("forward view: the encoder returned no feature".into()))
    }

    /// LSeg's pixel embeddings of the RGB view, (C, H, W) without the batch axis. Not cached:
    /// a 512 x 112 x 112 map per view would dwarf every other cache entry.
    pub fn pixel_embeddings(&self, lseg: &Model) -> Result<Tensor, AgentError> {
        let rgb = [(&self.rgb.rgb[..], self.rgb.width as usize, self.rgb.height as usize)];
        let x = preprocess::lseg_batch(&rgb).map_err(model_err)?;
        let mut out = lseg.run_one(&[("rgb", &x)], "pixel_embeddings").map_err(model_err)?;
        out.shape.remove(0);
        Ok(out)
    }
}

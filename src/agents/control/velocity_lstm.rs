//! `executor = "velocity-lstm"`: OVL-MAP's low-level module for Robo-VLN (Sec. III-D, Eq.
//! 10-11): an LSTM over the forward view's CLIP and depth features, the high-level command
//! a_t^h (here the sub-goal as distance and angle) and its previous output gives sigmoid
//! linear and angular velocities and a stop probability. Each output is one habitat velocity
//! command (p in [0, 1] is the command 2p - 1 in habitat's [-1, 1], so p = 0.5 asks for the
//! middle of the range); the stop probability ends the sub-goal, not the episode.

use super::pointgoal::{polar_goal, state_size};
use super::{Controller, EpisodeController};
use crate::agents::perception::{model_err, ForwardView, ViewEncoder};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::ReplayEnv;
use crate::geometry::Point3;
use crate::models::{FeatureCache, Model, Tensor};
use std::sync::Arc;

pub struct VelocityLstm {
    pub model: Arc<Model>,
    pub rgb: Arc<ViewEncoder>,
    pub depth: Arc<ViewEncoder>,
    pub state_size: usize,
    /// Commands per sub-goal before giving up on it.
    pub max_commands: usize,
    pub heading_bucket_deg: f64,
    /// The forward view's features at each command (the 1/30 s steps revisit a view often).
    pub cache: Arc<FeatureCache>,
}

impl VelocityLstm {
    pub fn new(model: Arc<Model>, rgb: Arc<ViewEncoder>, depth: Arc<ViewEncoder>, max_commands: usize, heading_bucket_deg: f64, cache: bool) -> Result<Self, AgentError> {
        let state_size = state_size(&model)?;
        Ok(VelocityLstm { model, rgb, depth, state_size, max_commands, heading_bucket_deg, cache: Arc::new(FeatureCache::new(cache)) })
    }
}

impl Controller for VelocityLstm {
    fn name(&self) -> &str {
        "velocity-lstm"
    }
    fn start(&self, env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError> {
        env.require_velocity("executor `velocity-lstm`")?;
        Ok(Box::new(EpisodeVelocityLstm {
            model: self.model.clone(),
            rgb: self.rgb.clone(),
            depth: self.depth.clone(),
            cache: self.cache.clone(),
            h: vec![0.0; self.state_size],
            c: vec![0.0; self.state_size],
            prev: [0.0; 2],
            max_commands: self.max_commands,
            bucket: self.heading_bucket_deg,
        }))
    }
}

struct EpisodeVelocityLstm {
    model: Arc<Model>,
    rgb: Arc<ViewEncoder>,
    depth: Arc<ViewEncoder>,
    cache: Arc<FeatureCache>,
    h: Vec<f32>,
    c: Vec<f32>,
    /// a_{t-1}^l: the previous sigmoid outputs (0 at the start).
    prev: [f32; 2],
    max_commands: usize,
    bucket: f64,
}

impl EpisodeController for EpisodeVelocityLstm {
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError> {
        let t = |shape: Vec<usize>, v: Vec<f32>| Tensor::f32(shape, v).map_err(model_err);
        for _ in 0..self.max_commands {
            if env.is_done() {
                break;
            }
            let view = ForwardView::new(env, self.bucket)?;
            let mut rgb = (*view.features(&self.rgb, &self.cache)?).clone();
            let mut depth = (*view.features(&self.depth, &self.cache)?).clone();
            rgb.shape.insert(0, 1);
            depth.shape.insert(0, 1);
            let pose = env.pose();
            let (rho, phi) = polar_goal(pose.position, pose.heading, target);
            let subgoal = t(vec![1, 2], vec![rho as f32, phi as f32])?;
            let prev = t(vec![1, 2], self.prev.to_vec())?;
            let h = t(vec![1, self.h.len()], std::mem::take(&mut self.h))?;
            let c = t(vec![1, self.c.len()], std::mem::take(&mut self.c))?;
            let out = self
                .model
                .run(&[("rgb_features", &rgb), ("depth_features", &depth), ("subgoal", &subgoal), ("prev_velocity", &prev), ("h", &h), ("c", &c)])
                .map_err(model_err)?;
            let (mut vel, mut stop) = (Vec::new(), 0.0f32);
            for (name, v) in out {
                match name.as_str() {
                    "velocity" => vel = v.into_f32().unwrap_or_default(),
                    "stop_prob" => stop = v.as_f32().and_then(|x| x.first().copied()).unwrap_or(0.0),
                    "h_out" => self.h = v.into_f32().unwrap_or_default(),
                    "c_out" => self.c = v.into_f32().unwrap_or_default(),
                    _ => {}
                }
            }
            let [pl, pa] = [vel.first().copied().unwrap_or(0.5), vel.get(1).copied().unwrap_or(0.5)];
            self.prev = [pl, pa];
            if stop > 0.5 {
                break;
            }
            // habitat's [-1, 1] command of a sigmoid output (clamped: the env refuses |c| > 1)
            let cmd = |p: f32| (2.0 * p as f64 - 1.0).clamp(-1.0, 1.0);
            env.step_velocity(cmd(pl), cmd(pa))?;
        }
        Ok(0)
    }
}

//! Where OVL-MAP goes next: the waypoint module (Sec. III-C: instruction attention over the
//! map, region pooling, the LSTM of Eq. 6 and the sub-goal head of Eq. 7) or an oracle
//! sub-goal on the shortest path, to check map, pose, control and metrics without a network.

use crate::agents::perception::{model_err, ForwardView, ViewEncoder};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::ReplayEnv;
use crate::geometry::{distance_xz, heading_direction, Point3, Pose};
use crate::models::{FeatureCache, Model, Tensor, TextTokenizer};
use rand::Rng;
use std::sync::Arc;

/// What a planning step offers the waypoint source.
pub struct StepInput<'s, 'e, 'a> {
    pub env: &'e ReplayEnv<'a>,
    pub view: &'s ForwardView,
    pub cache: &'s FeatureCache,
    /// The map as G x G tokens around the agent (features, mask), when there is a map.
    pub map: Option<&'s (Vec<f32>, Vec<i64>)>,
    pub grid: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SubGoal {
    /// The next sub-goal in the agent's frame at the view: metres forward and to the left.
    Go { forward: f64, left: f64, stop_prob: Option<f64> },
    Stop { stop_prob: Option<f64>, reason: &'static str },
}

pub trait WaypointSource: Send + Sync {
    fn name(&self) -> &str;
    /// Whether it reads the map (Table III row 1 does not, so no map is built).
    fn uses_map(&self) -> bool;
    fn start_episode(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodeWaypoints>, AgentError>;
}

/// One episode's waypoint source (the LSTM's state lives here).
pub trait EpisodeWaypoints {
    fn next(&mut self, input: &StepInput, ctx: &EpisodeContext) -> Result<SubGoal, AgentError>;
}

/// A point in the agent's frame (forward, left) at `pose`, in the world.
pub fn to_world(pose: &Pose, forward: f64, left: f64) -> Point3 {
    let f = heading_direction(pose.heading);
    let l = heading_direction(pose.heading + std::f64::consts::FRAC_PI_2);
    let p = pose.position;
    [p[0] + forward * f[0] + left * l[0], p[1], p[2] + forward * f[2] + left * l[2]]
}

/// A world point in the agent's frame (forward, left).
pub fn to_agent(pose: &Pose, q: Point3) -> (f64, f64) {
    let f = heading_direction(pose.heading);
    let l = heading_direction(pose.heading + std::f64::consts::FRAC_PI_2);
    let (dx, dz) = (q[0] - pose.position[0], q[2] - pose.position[2]);
    (dx * f[0] + dz * f[2], dx * l[0] + dz * l[2])
}

/// Fig. 6's sub-goal error: y + alpha N(0, sigma^2), independently per axis.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    pub alpha: f64,
    pub sigma: f64,
}

impl Noise {
    pub fn apply<R: Rng>(&self, forward: f64, left: f64, rng: &mut R) -> (f64, f64) {
        if self.alpha == 0.0 || self.sigma == 0.0 {
            return (forward, left);
        }
        let n = rand_distr::Normal::new(0.0, self.sigma).expect("sigma is finite and >= 0 (checked at build)");
        (forward + self.alpha * rng.sample(n), left + self.alpha * rng.sample(n))
    }
}

/// `waypoints = "oracle"`: the point `lookahead` metres along the geodesic shortest path to
/// the goal; STOP within `stop_distance` of it.
pub struct OracleWaypoints {
    pub lookahead: f64,
    pub stop_distance: f64,
}

impl WaypointSource for OracleWaypoints {
    fn name(&self) -> &str {
        "oracle"
    }
    fn uses_map(&self) -> bool {
        true
    }
    fn start_episode(&self, _env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodeWaypoints>, AgentError> {
        Ok(Box::new(OracleEpisode { lookahead: self.lookahead, stop_distance: self.stop_distance }))
    }
}

struct OracleEpisode {
    lookahead: f64,
    stop_distance: f64,
}

/// The point `d` metres along a polyline (its end when shorter).
pub fn along(path: &[Point3], d: f64) -> Option<Point3> {
    let mut left = d;
    for w in path.windows(2) {
        let seg = distance_xz(w[0], w[1]);
        if seg >= left && seg > 0.0 {
            let t = left / seg;
            return Some([w[0][0] + t * (w[1][0] - w[0][0]), w[0][1], w[0][2] + t * (w[1][2] - w[0][2])]);
        }
        left -= seg;
    }
    path.last().copied()
}

/// The farthest point up to `lookahead` along `path` that is in a straight free line from
/// `here` on the navigability map (sampled every 5 cm), so that a point-goal executor can walk
/// straight to it; None when nothing at least 0.3 m away is in sight (the taut path starts at
/// the nearest free cell, which may lie across an obstacle corner from an agent pressed to it).
pub fn line_of_sight(env: &ReplayEnv, here: Point3, path: &[Point3], lookahead: f64) -> Option<Point3> {
    const STEP: f64 = 0.05;
    let map = env.map();
    let mut best = None;
    let mut d = STEP;
    while d <= lookahead + 1e-9 {
        let Some(q) = along(path, d) else { break };
        if distance_xz(here, q) >= 0.3 && map.segment_free([here[0], here[2]], [q[0], q[2]]) {
            best = Some(q);
        }
        if path.last().is_some_and(|end| distance_xz(*end, q) < 1e-9) {
            break;
        }
        d += STEP;
    }
    best
}

/// Half a metre along the heading of the geodesic follower's best next step: beyond a
/// point-goal executor's 0.25 m arrival radius, so it turns there and steps (sliding along the
/// obstacle where the profile slides) instead of arriving where it stands.
fn best_step_end(env: &ReplayEnv, field: &crate::nav::geodesic::DistanceField) -> Option<Point3> {
    let (k, progress) = crate::agents::control::geodesic::best_step(env, field)?;
    if progress <= 1e-3 {
        return None;
    }
    let pose = env.pose();
    let f = heading_direction(pose.heading + k as f64 * env.profile().turn_angle());
    let p = pose.position;
    Some([p[0] + 0.5 * f[0], p[1], p[2] + 0.5 * f[2]])
}

impl EpisodeWaypoints for OracleEpisode {
    fn next(&mut self, input: &StepInput, ctx: &EpisodeContext) -> Result<SubGoal, AgentError> {
        let here = input.env.pose().position;
        let field = ctx.goal_field;
        if field.distance(here) <= self.stop_distance {
            return Ok(SubGoal::Stop { stop_prob: None, reason: "oracle_near_goal" });
        }
        let Some(path) = field.path_from(here) else {
            return Ok(SubGoal::Stop { stop_prob: None, reason: "oracle_unreachable" });
        };
        let target = match line_of_sight(input.env, here, &path, self.lookahead) {
            Some(t) => t,
            // Pressed against an obstacle corner (the taut path starts from the nearest free
            // cell, not from here): where the geodesic follower's best single step ends.
            None => best_step_end(input.env, field).unwrap_or_else(|| along(&path, self.lookahead).unwrap_or(here)),
        };
        let (forward, left) = to_agent(&input.view.pose, target);
        Ok(SubGoal::Go { forward, left, stop_prob: None })
    }
}

/// `waypoints = "model"`: the `ovl_waypoint` contract, its LSTM state carried per episode.
pub struct ModelWaypoints {
    model: Arc<Model>,
    text: (Arc<Model>, Arc<TextTokenizer>),
    rgb: Arc<ViewEncoder>,
    depth: Arc<ViewEncoder>,
    state_size: usize,
    stop_threshold: f64,
    with_map: bool,
}

impl ModelWaypoints {
    pub fn new(model: Arc<Model>, text: (Arc<Model>, Arc<TextTokenizer>), rgb: Arc<ViewEncoder>, depth: Arc<ViewEncoder>, stop_threshold: f64) -> Result<Self, AgentError> {
        let state_size = crate::agents::control::pointgoal::state_size(&model)?;
        let with_map = model.has_input("map_features");
        if with_map != model.has_input("map_mask") {
            return Err(AgentError::Failed(format!("{}: `map_features` and `map_mask` come together (the rgbd variant has neither)", model.path.display())));
        }
        if !(0.0..=1.0).contains(&stop_threshold) {
            return Err(crate::agents::options::opt_err("stop_threshold", "must be in [0, 1]"));
        }
        Ok(ModelWaypoints { model, text, rgb, depth, state_size, stop_threshold, with_map })
    }
}

impl WaypointSource for ModelWaypoints {
    fn name(&self) -> &str {
        "model"
    }
    fn uses_map(&self) -> bool {
        self.with_map
    }
    fn start_episode(&self, _env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodeWaypoints>, AgentError> {
        let (ids, mask) = self.text.1.encode_batch(&[ctx.episode.instruction.instruction_text.as_str()]).map_err(model_err)?;
        let txt = self.text.0.run_one(&[("input_ids", &ids), ("attention_mask", &mask)], "text_embeds").map_err(model_err)?;
        Ok(Box::new(ModelEpisode {
            model: self.model.clone(),
            rgb: self.rgb.clone(),
            depth: self.depth.clone(),
            stop_threshold: self.stop_threshold,
            with_map: self.with_map,
            txt,
            mask,
            h: vec![0.0; self.state_size],
            c: vec![0.0; self.state_size],
        }))
    }
}

struct ModelEpisode {
    model: Arc<Model>,
    rgb: Arc<ViewEncoder>,
    depth: Arc<ViewEncoder>,
    stop_threshold: f64,
    with_map: bool,
    txt: Tensor,
    mask: Tensor,
    h: Vec<f32>,
    c: Vec<f32>,
}

impl EpisodeWaypoints for ModelEpisode {
    fn next(&mut self, input: &StepInput, _ctx: &EpisodeContext) -> Result<SubGoal, AgentError> {
        let rgb = input.view.features(&self.rgb, input.cache)?;
        let depth = input.view.features(&self.depth, input.cache)?;
        let batch1 = |t: &Tensor| {
            let mut t = t.clone();
            t.shape.insert(0, 1);
            t
        };
        let (rgb, depth) = (batch1(&rgb), batch1(&depth));
        let h = Tensor::f32(vec![1, self.h.len()], std::mem::take(&mut self.h)).map_err(model_err)?;
        let c = Tensor::f32(vec![1, self.c.len()], std::mem::take(&mut self.c)).map_err(model_err)?;
        let mut inputs: Vec<(&str, &Tensor)> = vec![("txt_embeds", &self.txt), ("txt_masks", &self.mask), ("rgb_features", &rgb), ("depth_features", &depth), ("h", &h), ("c", &c)];
        let map_tensors = if self.with_map {
            let (feats, mask) = input.map.ok_or_else(|| AgentError::Failed("ovl-map: the waypoint module reads the map, but no map was built (map = \"none\"?)".into()))?;
            let g = input.grid;
            Some((Tensor::f32(vec![1, g, g, feats.len() / (g * g).max(1)], feats.clone()).map_err(model_err)?, Tensor::i64(vec![1, g, g], mask.clone()).map_err(model_err)?))
        } else {
            None
        };
        if let Some((f, m)) = &map_tensors {
            inputs.push(("map_features", f));
            inputs.push(("map_mask", m));
        }
        let out = self.model.run(&inputs).map_err(model_err)?;
        let (mut wp, mut stop) = (Vec::new(), 0.0f32);
        for (name, t) in out {
            match name.as_str() {
                "waypoint" => wp = t.into_f32().unwrap_or_default(),
                "stop_logit" => stop = t.as_f32().and_then(|v| v.first().copied()).unwrap_or(0.0),
                "h_out" => self.h = t.into_f32().unwrap_or_default(),
                "c_out" => self.c = t.into_f32().unwrap_or_default(),
                _ => {}
            }
        }
        let stop_prob = 1.0 / (1.0 + (-(stop as f64)).exp());
        if stop_prob > self.stop_threshold {
            return Ok(SubGoal::Stop { stop_prob: Some(stop_prob), reason: "model_stop" });
        }
        let (forward, left) = (wp.first().copied().unwrap_or(0.0) as f64, wp.get(1).copied().unwrap_or(0.0) as f64);
        Ok(SubGoal::Go { forward, left, stop_prob: Some(stop_prob) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_frame_round_trips_and_left_is_counter_clockwise() {
        // heading 0 faces -z, so left is -x
        let pose = Pose { position: [1.0, 0.0, 2.0], heading: 0.0 };
        let q = to_world(&pose, 2.0, 1.0);
        assert!((q[0] - 0.0).abs() < 1e-12 && (q[2] - 0.0).abs() < 1e-12, "{q:?}");
        let pose = Pose { position: [0.5, 0.1, -3.0], heading: 1.2 };
        let (f, l) = to_agent(&pose, to_world(&pose, -0.7, 2.5));
        assert!((f + 0.7).abs() < 1e-12 && (l - 2.5).abs() < 1e-12);
    }

    #[test]
    fn along_a_polyline() {
        let path = [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [3.0, 0.0, -1.0]];
        assert_eq!(along(&path, 0.5), Some([0.0, 0.0, -0.5]));
        assert_eq!(along(&path, 2.0), Some([1.0, 0.0, -1.0]));
        assert_eq!(along(&path, 10.0), Some([3.0, 0.0, -1.0]));
    }

    #[test]
    fn noise_is_seeded_and_scaled_by_alpha() {
        use rand::SeedableRng;
        let n = Noise { alpha: 0.1, sigma: 1.0 };
        let a = n.apply(2.0, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        let b = n.apply(2.0, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert!(a != (2.0, 0.0) && (a.0 - 2.0).abs() < 1.0);
        assert_eq!(Noise { alpha: 0.0, sigma: 1.0 }.apply(2.0, 0.5, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3)), (2.0, 0.5));
    }
}

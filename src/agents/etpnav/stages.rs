//! The swappable stages before the planner: waypoint prediction and node encoding.
//! MV-Topo swaps the node encoder (fused RGB/depth/semantic views), FILD-Nav the waypoint
//! predictor (DINOv2 + depth + landmark features) and the planner's node features.

use super::waypoints::{self, cw_to_cc, view_cc_of_row, view_cw_of_row, Waypoint, NUM_ANGLES, NUM_VIEWS};
use super::{Stage, Timings};
use crate::agents::perception::{model_err, spatial_mean, stack, Panorama, ViewEncoder};
use crate::agents::{AgentError, EpisodeContext, EpisodeState};
use crate::env::ReplayEnv;
use crate::geometry::{distance_xz, heading_towards, wrap_angle};
use crate::maps::topo::TopoMap;
use crate::models::{FeatureCache, Model, Tensor};
use std::f64::consts::TAU;
use std::sync::Arc;
use std::time::Instant;

/// What a stage may use in one planning step.
pub struct StepCtx<'s, 'e, 'a> {
    pub env: &'e mut ReplayEnv<'a>,
    pub pano: &'s mut Panorama,
    pub cache: &'s FeatureCache,
    pub timings: &'s Timings,
    /// The map before this step's update.
    pub map: &'s TopoMap,
    /// The episode's per-episode state (each stage's own, by type).
    pub episode: &'s mut EpisodeState,
}

/// Candidate waypoints around the agent. Shared by all episodes; what a stage keeps for one
/// episode it puts in the episode's [`EpisodeState`] when the episode starts.
pub trait WaypointStage: Send + Sync {
    fn name(&self) -> &str;
    fn predict(&self, step: &mut StepCtx, ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError>;
    /// Called once before the episode's first planning step.
    fn start_episode(&self, _state: &mut EpisodeState, _ctx: &EpisodeContext) -> Result<(), AgentError> {
        Ok(())
    }
    /// Called after the episode's last step: an entry for the episode's trace.
    fn finish_episode(&self, _state: &mut EpisodeState, _ctx: &EpisodeContext) -> Option<(String, serde_json::Value)> {
        None
    }
}

/// Features of the current node (panorama mean) and of each waypoint's ghost.
pub trait NodeEncoderStage: Send + Sync {
    fn name(&self) -> &str;
    fn encode(&self, step: &mut StepCtx, waypoints: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError>;
}

/// ETPNav's waypoint predictor: depth features of the 12 views clockwise from straight ahead,
/// (1,12,128,4,4) -> logits (1,120,12) -> `waypoints::peaks` -> world positions.
pub struct ModelWaypoints {
    pub depth: Arc<ViewEncoder>,
    pub predictor: Arc<Model>,
}

impl WaypointStage for ModelWaypoints {
    fn name(&self) -> &str {
        "model"
    }
    fn predict(&self, step: &mut StepCtx, _ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        let t0 = Instant::now();
        let depth = step.pano.features(step.env, &self.depth, step.cache)?;
        step.timings.add(Stage::Encoders, t0.elapsed());
        let t1 = Instant::now();
        let input = stack(&depth)?;
        let logits = self.predictor.run_one(&[("depth_features", &input)], "logits").map_err(model_err)?;
        let raw = logits.as_f32().unwrap_or(&[]);
        let pose = step.env.pose();
        let out = waypoints::peaks(raw).iter().map(|p| waypoints::decode(p, pose.position, step.pano.heading)).collect();
        step.timings.add(Stage::Waypoints, t1.elapsed());
        Ok(out)
    }
}

/// Ground-truth waypoints from the scene's navigation graph. CWP's training targets are the
/// graph neighbours of the viewpoint the agent stands at; the agent here is only near one, so
/// the oracle gives the neighbours of the nearest viewpoint (and that viewpoint itself when
/// the agent is farther than `min_distance` from it), plus every viewpoint within `range`
/// metres in a straight free line. Positions are the viewpoints' own (not snapped to the
/// 3-degree x 0.25 m heatmap grid, which would move them off the graph); the view indices use
/// the nearest angle row. Viewpoints closer than `min_distance` are left out (the agent is
/// there), and so are those the agent already went for (a ghost it could not reach would
/// otherwise come back at every step).
pub struct OracleWaypoints {
    pub range: f64,
    pub min_distance: f64,
    /// Also offer the control's executable end points in the 12 view directions.
    pub probes: bool,
}

impl WaypointStage for OracleWaypoints {
    fn name(&self) -> &str {
        "oracle"
    }
    fn predict(&self, step: &mut StepCtx, _ctx: &EpisodeContext) -> Result<Vec<Waypoint>, AgentError> {
        let t0 = Instant::now();
        let env = &*step.env;
        let pose = env.pose();
        let map = env.map();
        let graph = &env.capture().header.graph;
        let here = [pose.position[0], pose.position[2]];
        let on_floor = |i: usize| (graph.viewpoints[i].position[1] - map.floor_y).abs() <= 0.5;
        let dist = |i: usize| distance_xz(pose.position, graph.viewpoints[i].position);
        let mut chosen: Vec<usize> = Vec::new();
        let nearest = (0..graph.viewpoints.len()).filter(|&i| on_floor(i)).min_by(|&a, &b| dist(a).total_cmp(&dist(b)));
        if let Some(v0) = nearest {
            chosen.extend(graph.neighbours(v0).filter(|&i| on_floor(i)));
            chosen.push(v0);
        }
        for i in 0..graph.viewpoints.len() {
            let p = graph.viewpoints[i].position;
            if on_floor(i) && dist(i) <= self.range && map.segment_free(here, [p[0], p[2]]) {
                chosen.push(i);
            }
        }
        chosen.sort_unstable();
        chosen.dedup();
        let profile = env.profile();
        let mut out: Vec<(usize, Waypoint)> = Vec::new();
        for i in chosen {
            let vp = graph.viewpoints[i].position;
            let d = dist(i);
            if d < self.min_distance || step.map.consumed.iter().any(|c| distance_xz(*c, vp) < 0.1) {
                continue;
            }
            // Where ETPNav's control (turn rounded to the turn step, int(d / 0.25) steps) ends:
            // the viewpoint itself when that gets within the localisation threshold of it,
            // else that end point when it makes headway (with 30-degree turns and no sliding, a
            // doorway is often only reachable in two legs)
            let (ang, _) = crate::agents::control::rotate_forward::relative_heading(pose.position, vp, pose.heading);
            let (act, n) = crate::agents::control::rotate_forward::turn_actions(ang, profile.turn_angle_deg);
            let sign = if act == crate::env::Action::TurnLeft { 1.0 } else { -1.0 };
            let h = pose.heading + sign * n as f64 * profile.turn_angle();
            let f = crate::geometry::heading_direction(h);
            let mut e = here;
            for _ in 0..(d / profile.forward_step).floor() as usize {
                let (to, hit) = crate::env::motion::try_step(map, e, [e[0] + f[0] * profile.forward_step, e[1] + f[2] * profile.forward_step], profile.allow_sliding);
                e = to;
                if hit {
                    break;
                }
            }
            let end = [e[0], pose.position[1], e[1]];
            let target = if distance_xz(end, vp) <= self.min_distance {
                [vp[0], pose.position[1], vp[2]]
            } else if distance_xz(end, pose.position) >= self.min_distance && step.map.consumed.iter().all(|c| distance_xz(*c, end) >= 0.1) {
                end
            } else {
                continue;
            };
            let td = distance_xz(target, pose.position);
            let cw = (-wrap_angle(heading_towards(pose.position, target) - pose.heading)).rem_euclid(TAU);
            let row = ((cw / TAU * NUM_ANGLES as f64).round() as usize) % NUM_ANGLES;
            let mut w = waypoints::waypoint_at(cw, td, view_cw_of_row(row), view_cc_of_row(row), pose.position, pose.heading);
            w.position = target;
            out.push((row, w));
        }
        // Executable probes: where the control ends after a whole number of turns and up to
        // 3 m of forward steps, in the 12 view directions. Without sliding (RxR-CE), 30-degree
        // turns often cannot line up with a doorway viewpoint; a probe the oracle planner can
        // take toward the goal keeps the diagnosis about map, control and metrics.
        if self.probes {
            let turns_per_view = (30.0 / profile.turn_angle_deg).round().max(1.0) as i64;
            for k in 0..NUM_VIEWS as i64 {
                let h = pose.heading + (k * turns_per_view) as f64 * profile.turn_angle();
                let f = crate::geometry::heading_direction(h);
                let mut e = here;
                for _ in 0..12 {
                    let (to, hit) = crate::env::motion::try_step(map, e, [e[0] + f[0] * profile.forward_step, e[1] + f[2] * profile.forward_step], profile.allow_sliding);
                    if hit {
                        break;
                    }
                    e = to;
                }
                let end = [e[0], pose.position[1], e[1]];
                let td = distance_xz(end, pose.position);
                let fresh = step.map.consumed.iter().all(|c| distance_xz(*c, end) >= 0.1) && out.iter().all(|(_, w)| distance_xz(w.position, end) >= 0.5);
                if td < 0.75 || !fresh {
                    continue;
                }
                let cw = (-wrap_angle(heading_towards(pose.position, end) - pose.heading)).rem_euclid(TAU);
                let row = ((cw / TAU * NUM_ANGLES as f64).round() as usize) % NUM_ANGLES;
                let mut w = waypoints::waypoint_at(cw, td, view_cw_of_row(row), view_cc_of_row(row), pose.position, pose.heading);
                w.position = end;
                out.push((row, w));
            }
        }
        // row-major order, as the predictor's peaks
        out.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.distance.total_cmp(&b.1.distance)));
        step.timings.add(Stage::Waypoints, t0.elapsed());
        Ok(out.into_iter().map(|(_, w)| w).collect())
    }
}

/// ETPNav's panorama encoder: candidate tokens first (the view each waypoint falls in, with
/// the waypoint's clockwise angle), then the views without a candidate (counter-clockwise
/// order, angle (1 - j/12) x 2 pi clockwise), nav types 1 candidate / 2 other (the contract's;
/// ETPNav uses 1 / 0); node feature = mean of the tokens, ghost feature = its candidate token.
pub struct PanoramaNodeEncoder {
    pub rgb: Arc<ViewEncoder>,
    pub depth: Arc<ViewEncoder>,
    pub panorama: Arc<Model>,
}

/// One token of the panorama encoder's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoToken {
    /// The view it shows, counter-clockwise from straight ahead.
    pub view_cc: usize,
    pub angle: [f32; 4],
    /// 1 candidate (a waypoint in that view), 2 another view.
    pub nav_type: i64,
}

/// ETPNav's token order: one candidate token per waypoint (the view it falls in, with the
/// waypoint's clockwise angle), then every view without a candidate (counter-clockwise, angle
/// (1 - j/12) x 2 pi clockwise). Token k < waypoints.len() is waypoint k's.
pub fn panorama_tokens(wps: &[Waypoint]) -> Vec<PanoToken> {
    let mut out = Vec::with_capacity(wps.len() + NUM_VIEWS);
    let mut has_cand = [false; NUM_VIEWS];
    for w in wps {
        has_cand[w.view_cc] = true;
        out.push(PanoToken { view_cc: w.view_cc, angle: angle_feature(w.angle_cw), nav_type: 1 });
    }
    for (j, _) in has_cand.iter().enumerate().filter(|(_, c)| !**c) {
        out.push(PanoToken { view_cc: j, angle: angle_feature((1.0 - j as f64 / NUM_VIEWS as f64) * TAU), nav_type: 2 });
    }
    out
}

/// (sin, cos) of a clockwise heading and of elevation 0 (ETPNav's angle_feature_torch).
pub fn angle_feature(cw: f64) -> [f32; 4] {
    [cw.sin() as f32, cw.cos() as f32, 0.0, 1.0]
}

impl NodeEncoderStage for PanoramaNodeEncoder {
    fn name(&self) -> &str {
        "panorama_encoder"
    }
    fn encode(&self, step: &mut StepCtx, wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
        let t0 = Instant::now();
        let rgb_cw = step.pano.features(step.env, &self.rgb, step.cache)?;
        let depth_cw = step.pano.features(step.env, &self.depth, step.cache)?;
        step.timings.add(Stage::Encoders, t0.elapsed());
        let t1 = Instant::now();
        // the planner's counter-clockwise order
        let rgb: Vec<Vec<f32>> = cw_to_cc(&rgb_cw).iter().map(|f| f.as_f32().unwrap_or(&[]).to_vec()).collect();
        let depth: Vec<Vec<f32>> = cw_to_cc(&depth_cw).iter().map(|f| spatial_mean(f)).collect();
        let (mean, cands) = encode_panorama(&self.panorama, &rgb, &depth, wps)?;
        step.timings.add(Stage::Panorama, t1.elapsed());
        Ok((mean, cands))
    }
}

/// ETPNav's panorama encoder over per-view features, counter-clockwise from straight ahead
/// (`rgb` 512 and pooled `depth` 128 per view): the tokens of [`panorama_tokens`], the node
/// feature as their mean and each waypoint's candidate token as its ghost feature. Pipelines
/// whose views come from elsewhere (monoVLN's rendered ones) feed it their own features.
pub fn encode_panorama(panorama: &Model, rgb: &[Vec<f32>], depth: &[Vec<f32>], wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
    if rgb.len() != NUM_VIEWS || depth.len() != NUM_VIEWS {
        return Err(AgentError::Failed(format!("panorama encoder: {} rgb and {} depth views, expected {NUM_VIEWS}", rgb.len(), depth.len())));
    }
    let tokens = panorama_tokens(wps);
    let mut r: Vec<f32> = Vec::new();
    let mut d: Vec<f32> = Vec::new();
    let mut a: Vec<f32> = Vec::new();
    let mut types: Vec<i64> = Vec::new();
    for tok in &tokens {
        r.extend_from_slice(&rgb[tok.view_cc]);
        d.extend_from_slice(&depth[tok.view_cc]);
        a.extend_from_slice(&tok.angle);
        types.push(tok.nav_type);
    }
    let l = types.len();
    let rd = r.len() / l.max(1);
    let dd = d.len() / l.max(1);
    let t = |x: Result<Tensor, crate::models::ModelError>| x.map_err(model_err);
    let inputs = [
        ("rgb", t(Tensor::f32(vec![1, l, rd], r))?),
        ("depth", t(Tensor::f32(vec![1, l, dd], d))?),
        ("angle", t(Tensor::f32(vec![1, l, 4], a))?),
        ("nav_types", t(Tensor::i64(vec![1, l], types))?),
        ("lengths", t(Tensor::i64(vec![1], vec![l as i64]))?),
    ];
    let refs: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (*n, t)).collect();
    let out = panorama.run_one(&refs, "pano_embeds").map_err(model_err)?;
    let data = out.as_f32().unwrap_or(&[]);
    let dim = data.len() / l.max(1);
    let mut mean = vec![0f32; dim];
    for k in 0..l {
        for (m, v) in mean.iter_mut().zip(&data[k * dim..(k + 1) * dim]) {
            *m += v / l as f32;
        }
    }
    let cands = (0..wps.len()).map(|k| data[k * dim..(k + 1) * dim].to_vec()).collect();
    Ok((mean, cands))
}

/// No features (the oracle planner reads none).
pub struct NoFeatures;

impl NodeEncoderStage for NoFeatures {
    fn name(&self) -> &str {
        "none"
    }
    fn encode(&self, _step: &mut StepCtx, wps: &[Waypoint]) -> Result<(Vec<f32>, Vec<Vec<f32>>), AgentError> {
        Ok((Vec::new(), vec![Vec::new(); wps.len()]))
    }
}

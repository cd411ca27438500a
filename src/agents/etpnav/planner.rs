//! The global planner stage: scores the stop node and the ghosts of the topological map
//! (`_nav_gmap_variable` and `rollout` in ETPNav's ss_trainer_ETP.py), and the STOP rule.

use crate::agents::perception::model_err;
use crate::agents::{AgentError, EpisodeContext};
use crate::env::ReplayEnv;
use crate::geometry::Point3;
use crate::maps::topo::{Entry, TopoMap};
use crate::models::{Model, Tensor, TextTokenizer};
use std::sync::Arc;

/// Everything a planner may look at in one planning step.
pub struct PlanInput<'a> {
    pub map: &'a TopoMap,
    pub entries: &'a [Entry],
    /// The visited node the agent stands at.
    pub current: usize,
    pub position: Point3,
    pub heading: f64,
    /// 0-based planning step.
    pub step: usize,
}

/// One score per entry (higher is better; visited nodes -inf) and the stop probability the
/// planner gives at the current node (ETPNav's `node_stop_scores`).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOutput {
    pub scores: Vec<f64>,
    pub stop_score: f64,
}

/// A planner for one episode.
pub trait EpisodePlanner {
    fn plan(&mut self, input: &PlanInput, ctx: &EpisodeContext) -> Result<PlanOutput, AgentError>;
}

/// The planner stage, shared by all episodes of a run.
pub trait PlannerStage: Send + Sync {
    fn name(&self) -> &str;
    /// Whether node and ghost features are needed (the oracle needs none).
    fn needs_features(&self) -> bool;
    fn start_episode(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodePlanner>, AgentError>;
}

/// What the agent does after a planning step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Go to the visited node with the highest stop score and STOP there.
    Stop { node: usize, reason: StopReason },
    Ghost { id: usize, entry: usize },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    StopNode,
    MaxSteps,
    NoGhostLeft,
}

/// First maximum, as torch's argmax (NaN never wins).
pub fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// ETPNav's rule: STOP when the stop node wins, at planning step max_traj_len - 1, or when no
/// ghost is left; the agent then goes to the visited node with the highest stop score seen in
/// the episode (np.argmax: the first of equals, in visiting order).
pub fn decide(map: &TopoMap, entries: &[Entry], out: &PlanOutput, step: usize, max_traj_len: usize) -> Decision {
    let a = argmax(&out.scores);
    let reason = if map.ghosts.is_empty() {
        Some(StopReason::NoGhostLeft)
    } else if a == 0 {
        Some(StopReason::StopNode)
    } else if step + 1 >= max_traj_len {
        Some(StopReason::MaxSteps)
    } else {
        None
    };
    match (reason, entries.get(a)) {
        (None, Some(Entry::Ghost(id))) => Decision::Ghost { id: *id, entry: a },
        (reason, _) => {
            let mut best: Option<(usize, f64)> = None;
            for (i, n) in map.nodes.iter().enumerate() {
                if let Some(s) = n.stop_score {
                    if best.is_none_or(|(_, b)| s > b) {
                        best = Some((i, s));
                    }
                }
            }
            // a visited node won (only possible with a planner that ignores the mask): stop
            Decision::Stop { node: best.map_or(map.nodes.len().saturating_sub(1), |b| b.0), reason: reason.unwrap_or(StopReason::StopNode) }
        }
    }
}

/// The ONNX planner (`planner` contract) with the episode's text encoded once.
pub struct ModelPlanner {
    pub planner: Arc<Model>,
    /// (model, tokenizer) for R2R-CE and, if present, RxR-CE instructions.
    pub text_r2r: (Arc<Model>, Arc<TextTokenizer>),
    pub text_rxr: Option<(Arc<Model>, Arc<TextTokenizer>)>,
    pub timings: Arc<super::Timings>,
}

impl PlannerStage for ModelPlanner {
    fn name(&self) -> &str {
        "model"
    }
    fn needs_features(&self) -> bool {
        true
    }
    fn start_episode(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodePlanner>, AgentError> {
        let t0 = std::time::Instant::now();
        let (embeds, mask) = encode_instruction(&self.text_r2r, self.text_rxr.as_ref(), env, ctx)?;
        self.timings.add(super::Stage::Text, t0.elapsed());
        Ok(Box::new(ModelEpisodePlanner { planner: self.planner.clone(), txt: embeds, mask }))
    }
}

/// The instruction through the text encoder once per episode: the RxR-CE one (XLM-R style)
/// for RxR-CE profiles when there is one, else the R2R-CE one. Returns embeddings and mask.
pub fn encode_instruction(
    r2r: &(Arc<Model>, Arc<TextTokenizer>),
    rxr: Option<&(Arc<Model>, Arc<TextTokenizer>)>,
    env: &ReplayEnv,
    ctx: &EpisodeContext,
) -> Result<(Tensor, Tensor), AgentError> {
    let (model, tok) = match rxr {
        Some(m) if env.profile().name.starts_with("rxr") => m,
        _ => r2r,
    };
    let (ids, mask) = tok.encode_batch(&[ctx.episode.instruction.instruction_text.as_str()]).map_err(model_err)?;
    let embeds = model.run_one(&[("input_ids", &ids), ("attention_mask", &mask)], "text_embeds").map_err(model_err)?;
    Ok((embeds, mask))
}

struct ModelEpisodePlanner {
    planner: Arc<Model>,
    txt: Tensor,
    mask: Tensor,
}

/// The planner's graph tensors (batch of one).
pub struct GraphTensors {
    pub step_ids: Tensor,
    pub img_embeds: Tensor,
    pub pos_fts: Tensor,
    pub masks: Tensor,
    pub visited: Tensor,
    pub pair_dists: Tensor,
}

/// `_nav_gmap_variable` for one graph: step ids (visit step for nodes, 0 for stop and ghosts),
/// features (zeros for stop, the node's panorama mean, the ghost's averaged token), 7-d
/// position features, masks and pair distances.
pub fn graph_tensors(input: &PlanInput, dim: usize) -> Result<GraphTensors, AgentError> {
    let (map, entries) = (input.map, input.entries);
    let n = entries.len();
    let mut step_ids = Vec::with_capacity(n);
    let mut visited = Vec::with_capacity(n);
    let mut img = Vec::with_capacity(n * dim);
    for e in entries {
        let (s, v, f) = match e {
            Entry::Stop => (0i64, 0i64, vec![0f32; dim]),
            Entry::Node(i) => (map.nodes[*i].step as i64, 1, map.nodes[*i].embed.clone()),
            Entry::Ghost(id) => (0, 0, map.ghost(*id).map(|g| g.embed()).unwrap_or_else(|| vec![0f32; dim])),
        };
        if f.len() != dim {
            return Err(AgentError::Failed(format!("etpnav: node feature of size {} where the planner takes {dim}", f.len())));
        }
        step_ids.push(s);
        visited.push(v);
        img.extend(f);
    }
    let pos: Vec<f32> = map.position_features(entries, input.current, input.position, input.heading).iter().flat_map(|p| p.iter().map(|&v| v as f32)).collect();
    let pair: Vec<f32> = map.pair_distances(entries).into_iter().map(|v| v as f32).collect();
    let t = |r: Result<Tensor, crate::models::ModelError>| r.map_err(model_err);
    Ok(GraphTensors {
        step_ids: t(Tensor::i64(vec![1, n], step_ids))?,
        img_embeds: t(Tensor::f32(vec![1, n, dim], img))?,
        pos_fts: t(Tensor::f32(vec![1, n, 7], pos))?,
        masks: t(Tensor::i64(vec![1, n], vec![1; n]))?,
        visited: t(Tensor::i64(vec![1, n], visited))?,
        pair_dists: t(Tensor::f32(vec![1, n, n], pair))?,
    })
}

/// Softmax of logits with -inf entries (ETPNav's nav_probs).
pub fn softmax64(v: &[f64]) -> Vec<f64> {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return vec![0.0; v.len()];
    }
    let e: Vec<f64> = v.iter().map(|x| (x - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.into_iter().map(|x| x / s).collect()
}

impl EpisodePlanner for ModelEpisodePlanner {
    fn plan(&mut self, input: &PlanInput, _ctx: &EpisodeContext) -> Result<PlanOutput, AgentError> {
        let g = graph_tensors(input, 768)?;
        let logits = self
            .planner
            .run_one(
                &[
                    ("txt_embeds", &self.txt),
                    ("txt_masks", &self.mask),
                    ("gmap_step_ids", &g.step_ids),
                    ("gmap_img_embeds", &g.img_embeds),
                    ("gmap_pos_fts", &g.pos_fts),
                    ("gmap_masks", &g.masks),
                    ("gmap_visited_masks", &g.visited),
                    ("gmap_pair_dists", &g.pair_dists),
                ],
                "logits",
            )
            .map_err(model_err)?;
        plan_output("etpnav", &logits, input)
    }
}

/// A planner model's logits as the plan: one score per graph entry, visited nodes masked
/// (ETPNav's masked_fill; the contract's models do it, this enforces it), and the stop
/// node's softmax probability.
pub fn plan_output(agent: &str, logits: &Tensor, input: &PlanInput) -> Result<PlanOutput, AgentError> {
    let mut scores: Vec<f64> = logits.as_f32().unwrap_or(&[]).iter().map(|&v| f64::from(v)).collect();
    if scores.len() != input.entries.len() {
        return Err(AgentError::Failed(format!("{agent}: planner returned {} logits for {} nodes", scores.len(), input.entries.len())));
    }
    for (s, e) in scores.iter_mut().zip(input.entries) {
        if matches!(e, Entry::Node(_)) {
            *s = f64::NEG_INFINITY;
        }
    }
    let stop_score = softmax64(&scores)[0];
    Ok(PlanOutput { scores, stop_score })
}

/// The oracle planner: the ghost nearest the goal by geodesic distance; the stop node wins
/// when the agent is within `stop_distance` of the goal (ETPNav's teacher `_teacher_action_new`
/// stops under 1.5 m). Its stop score is minus the geodesic distance, so the STOP rule's
/// "visited node with the highest stop score" is the visited node nearest the goal.
pub struct OraclePlanner {
    pub stop_distance: f64,
}

impl PlannerStage for OraclePlanner {
    fn name(&self) -> &str {
        "oracle"
    }
    fn needs_features(&self) -> bool {
        false
    }
    fn start_episode(&self, _env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodePlanner>, AgentError> {
        Ok(Box::new(OracleEpisodePlanner { stop_distance: self.stop_distance }))
    }
}

struct OracleEpisodePlanner {
    stop_distance: f64,
}

impl EpisodePlanner for OracleEpisodePlanner {
    fn plan(&mut self, input: &PlanInput, ctx: &EpisodeContext) -> Result<PlanOutput, AgentError> {
        let field = ctx.goal_field;
        let here = field.distance(input.position);
        let scores = input
            .entries
            .iter()
            .map(|e| match e {
                Entry::Stop => {
                    if here < self.stop_distance {
                        1.0
                    } else {
                        f64::NEG_INFINITY
                    }
                }
                Entry::Node(_) => f64::NEG_INFINITY,
                Entry::Ghost(id) => input.map.ghost(*id).map_or(f64::NEG_INFINITY, |g| -field.distance(g.mean)),
            })
            .collect();
        Ok(PlanOutput { scores, stop_score: if here.is_finite() { -here } else { f64::MIN } })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maps::topo::TopoMap;

    fn graph() -> TopoMap {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, [0.0, 0.0, 0.0], vec![], &[([0.0, 0.0, -2.0], vec![]), ([2.0, 0.0, 0.0], vec![])]);
        m
    }

    #[test]
    fn ghost_wins_when_it_has_the_highest_score() {
        let mut m = graph();
        m.nodes[0].stop_score = Some(0.2);
        let e = m.entries();
        let out = PlanOutput { scores: vec![0.1, f64::NEG_INFINITY, 0.5, 0.3], stop_score: 0.2 };
        assert_eq!(decide(&m, &e, &out, 0, 15), Decision::Ghost { id: 0, entry: 2 });
    }

    #[test]
    fn stop_node_winning_stops_at_the_best_visited_node() {
        let mut m = graph();
        m.remove_ghost(0);
        m.nodes[0].stop_score = Some(0.9);
        m.update(Some(0), 2, [0.0, 0.0, -2.0], vec![], &[([0.0, 0.0, -4.0], vec![])]);
        m.nodes[1].stop_score = Some(0.6);
        let e = m.entries();
        let out = PlanOutput { scores: vec![2.0, f64::NEG_INFINITY, f64::NEG_INFINITY, 0.5, 0.3], stop_score: 0.6 };
        // node 0 had the higher stop probability: go back there
        assert_eq!(decide(&m, &e, &out, 1, 15), Decision::Stop { node: 0, reason: StopReason::StopNode });
        // ties: the first visited node
        m.nodes[1].stop_score = Some(0.9);
        assert_eq!(decide(&m, &e, &out, 1, 15), Decision::Stop { node: 0, reason: StopReason::StopNode });
    }

    #[test]
    fn max_steps_and_no_ghost_force_a_stop() {
        let mut m = graph();
        m.nodes[0].stop_score = Some(0.1);
        let e = m.entries();
        let out = PlanOutput { scores: vec![0.1, f64::NEG_INFINITY, 0.5, 0.3], stop_score: 0.1 };
        // planning step 14 is R2R-CE's last (max_traj_len 15)
        assert_eq!(decide(&m, &e, &out, 13, 15), Decision::Ghost { id: 0, entry: 2 });
        assert_eq!(decide(&m, &e, &out, 14, 15), Decision::Stop { node: 0, reason: StopReason::MaxSteps });
        m.ghosts.clear();
        let e = m.entries();
        let out = PlanOutput { scores: vec![0.1, f64::NEG_INFINITY], stop_score: 0.1 };
        assert_eq!(decide(&m, &e, &out, 0, 15), Decision::Stop { node: 0, reason: StopReason::NoGhostLeft });
    }

    #[test]
    fn argmax_takes_the_first_maximum_and_all_masked_picks_stop() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax(&[f64::NEG_INFINITY; 3]), 0);
        let p = softmax64(&[0.0, f64::NEG_INFINITY, 0.0]);
        assert_eq!(p, vec![0.5, 0.0, 0.5]);
    }

    #[test]
    fn graph_tensor_layout() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, [0.0, 0.0, 0.0], vec![1.0; 4], &[([0.0, 0.0, -2.0], vec![2.0; 4]), ([2.0, 0.0, 0.0], vec![4.0; 4])]);
        m.update(Some(0), 2, [0.0, 0.0, -1.0], vec![3.0; 4], &[([0.0, 0.0, -2.2], vec![4.0; 4])]);
        let e = m.entries();
        let input = PlanInput { map: &m, entries: &e, current: 1, position: [0.0, 0.0, -1.0], heading: 0.0, step: 1 };
        let g = graph_tensors(&input, 4).unwrap();
        assert_eq!(g.step_ids.as_i64().unwrap(), &[0, 1, 2, 0, 0]);
        assert_eq!(g.visited.as_i64().unwrap(), &[0, 1, 1, 0, 0]);
        let img = g.img_embeds.as_f32().unwrap();
        assert_eq!(&img[0..4], &[0.0; 4]);
        assert_eq!(&img[8..12], &[3.0; 4]);
        // merged ghost: mean of its two features
        assert_eq!(&img[12..16], &[3.0; 4]);
        assert_eq!(g.pair_dists.shape, vec![1, 5, 5]);
        assert!(graph_tensors(&input, 8).is_err());
    }
}

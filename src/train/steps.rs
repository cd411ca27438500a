//! `vln train-data steps`: planning steps of training episodes for the planners
//! (docs/training.md, "Steps").
//!
//! The ETPNav pipeline replays each episode with the trained waypoint predictor and a policy:
//! the oracle planner (teacher forcing), or the model planner with the oracle's decision
//! executed instead with probability beta (DAgger). A [`StepObserver`] records every step: the
//! encoders' features of its 12 views, the panorama encoder's tokens, the planner's graph
//! inputs and the oracle's choice as the label.
//!
//! Node features depend on the panorama encoder, which trains with the planner, so they are
//! recorded as what they are made of: a shadow topological map, updated with the same
//! positions as the pipeline's, carries one-hot token vectors instead of features, and its
//! node and ghost vectors are the composition weights (a visited node the mean of its step's
//! tokens, a ghost the mean of the candidate tokens merged into it).

use super::tensors::Shard;
use super::views::TrainDataError;
use crate::agents::perception::{contracts as enc, model_err, spatial_mean, ModelDir, ViewEncoder, ViewInput};
use crate::agents::etpnav::planner::{argmax, decide, Decision, EpisodePlanner, OraclePlanner, PlanInput, PlannerStage};
use crate::agents::etpnav::stages::panorama_tokens;
use crate::agents::etpnav::waypoints::cw_to_cc;
use crate::agents::etpnav::{EtpnavAgent, EtpnavFactory, ObservedStep, Pipeline, StepObserver};
use crate::agents::fild::landmarks::LandmarkParams;
use crate::agents::fild::scoring::LandmarkScorer;
use crate::agents::{AgentError, BuildContext, EpisodeContext, EpisodeState};
use crate::env::ReplayEnv;
use crate::format::capture::SceneCapture;
use crate::format::episodes::{Episode, EpisodeSet};
use crate::format::validate::{capture_for, default_scenes_dir};
use crate::maps::topo::{Entry, TopoMap};
use crate::models::{Feature, TextTokenizer};
use crate::nav::geodesic::DistanceField;
use crate::synth::plan::derive_seed;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const FORMAT: &str = "vln-steps/1";
const VIEWS: usize = 12;
/// Widths of the recorded view features (the contracts fix them).
const RGB: usize = 512;
const DEPTH: usize = 128;
const SEM: usize = 64;
const LANDMARK: usize = 512;
/// Token slots of the shadow map: far more than any episode has (25 steps of at most ~20).
const SHADOW_DIM: usize = 4096;

/// Which policy drives the replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Policy {
    /// The oracle planner (teacher forcing).
    Oracle,
    /// The model planner; each step executes the oracle's decision with probability `beta`.
    Dagger { beta: f64 },
}

#[derive(Debug, Clone)]
pub struct StepsOptions {
    pub models: PathBuf,
    pub policy: Policy,
    pub limit: Option<usize>,
    /// At most this many episodes, spread evenly over the file (episodes files are grouped by
    /// scene, so this keeps every scene's share where `limit` keeps the first scenes).
    pub sample: Option<usize>,
    pub per_shard: usize,
    pub prefix: String,
    pub seed: u64,
    pub threads: usize,
    /// The oracle planner's stop distance (its `oracle_stop_distance`).
    pub stop_distance: f64,
    /// Also record the waypoint predictors' inputs and targets per step (`wp_*`, clockwise):
    /// FILD-Nav's landmark-guided predictor needs the episode's landmark state.
    pub waypoint_features: bool,
}

/// One recorded planning step.
#[derive(Debug, Clone, Default)]
struct StepRecord {
    view_rgb: Vec<f32>,
    view_depth: Vec<f32>,
    view_sem_avg: Vec<f32>,
    view_sem_max: Vec<f32>,
    view_landmark: Vec<f32>,
    tok_view: Vec<i8>,
    tok_angle: Vec<f32>,
    tok_type: Vec<i8>,
    step_ids: Vec<i16>,
    pos_fts: Vec<f32>,
    visited: Vec<i8>,
    pair: Vec<f32>,
    /// (entry, step within the episode, token, weight)
    comp: Vec<(i16, i32, i16, f32)>,
    label: i16,
    executed: i16,
    /// With `waypoint_features`: clockwise depth features, DINOv2 features, F_U, targets.
    wp_depth: Vec<f32>,
    wp_dino: Vec<f32>,
    wp_landmark: Vec<f32>,
    wp_target: Vec<u8>,
}

/// One recorded episode.
#[derive(Debug, Clone, Default)]
struct EpisodeRecord {
    instr: Vec<i32>,
    steps: Vec<StepRecord>,
}

/// The encoders whose features are recorded, besides the pipeline's.
struct Recorders {
    clip: Arc<ViewEncoder>,
    depth: Arc<ViewEncoder>,
    semantic: Arc<ViewEncoder>,
    landmarks: Arc<LandmarkScorer>,
    text_r2r: Arc<TextTokenizer>,
    text_rxr: Option<Arc<TextTokenizer>>,
    /// DINOv2, when the waypoint predictors' inputs are recorded.
    dino: Option<Arc<ViewEncoder>>,
}

/// The observer of one episode.
struct Recorder<'r> {
    rec: &'r Recorders,
    teacher: Box<dyn EpisodePlanner>,
    policy: Policy,
    rng: ChaCha8Rng,
    shadow: TopoMap,
    /// The recorder's own landmark state (its scorer is not the pipeline's).
    landmark_state: EpisodeState,
    /// Global token index of each step's first token.
    token_base: Vec<usize>,
    out: EpisodeRecord,
}

fn err(e: impl std::fmt::Display) -> AgentError {
    AgentError::Failed(format!("train-data steps: {e}"))
}

fn flat(fs: &[Feature], width: usize) -> Result<Vec<f32>, AgentError> {
    let mut out = Vec::with_capacity(fs.len() * width);
    for f in fs {
        let d = f.as_f32().ok_or_else(|| err("features must be float32"))?;
        if d.len() != width {
            return Err(err(format!("a view feature has {} values, {width} expected", d.len())));
        }
        out.extend_from_slice(d);
    }
    Ok(out)
}

/// Average- and max-pool (C, H, W) features over space: (C, C).
fn pools(f: &Feature) -> (Vec<f32>, Vec<f32>) {
    let avg = spatial_mean(f);
    let c = f.shape.first().copied().unwrap_or(0);
    let rest: usize = f.shape.iter().skip(1).product::<usize>().max(1);
    let d = f.as_f32().unwrap_or(&[]);
    let max = (0..c).map(|i| d[i * rest..(i + 1) * rest].iter().copied().fold(f32::NEG_INFINITY, f32::max)).collect();
    (avg, max)
}

/// Index of an entry among the entries.
fn entry_index(entries: &[Entry], e: Entry) -> i16 {
    entries.iter().position(|x| *x == e).map_or(-1, |i| i as i16)
}

impl StepObserver for Recorder<'_> {
    fn step(&mut self, obs: ObservedStep<'_, '_, '_>, ctx: &EpisodeContext) -> Result<Option<Decision>, AgentError> {
        let r = self.rec;
        let env = obs.env;
        // the views' features, counter-clockwise (the planner's order)
        let rgb = cw_to_cc(&obs.pano.features(env, &r.clip, obs.cache)?);
        let depth = cw_to_cc(&obs.pano.features(env, &r.depth, obs.cache)?);
        let sem = cw_to_cc(&obs.pano.features(env, &r.semantic, obs.cache)?);
        let lm = r.landmarks.step_on(&mut self.landmark_state, env, obs.pano, obs.cache, ctx.episode)?;
        let lm_rows: Vec<Vec<f32>> = (0..VIEWS).map(|i| crate::agents::fild::scoring::view_row(&lm, i)).collect();
        let lm_cc = cw_to_cc(&lm_rows);
        let mut rec = StepRecord { view_rgb: flat(&rgb, RGB)?, ..Default::default() };
        for d in &depth {
            rec.view_depth.extend(spatial_mean(d));
        }
        for s in &sem {
            let (a, m) = pools(s);
            rec.view_sem_avg.extend(a);
            rec.view_sem_max.extend(m);
        }
        rec.view_landmark = lm_cc.concat();
        if let Some(dino) = &r.dino {
            let depth_cw = obs.pano.features(env, &r.depth, obs.cache)?;
            rec.wp_depth = depth_cw.iter().flat_map(|f| f.as_f32().unwrap_or(&[]).iter().copied()).collect();
            rec.wp_dino = flat(&obs.pano.features(env, dino, obs.cache)?, 768)?;
            rec.wp_landmark = lm.features.clone();
            let here = env.pose().position;
            rec.wp_target = super::views::waypoint_grid(env.capture(), env.map(), here, obs.pano.heading);
            if rec.wp_depth.len() != VIEWS * DEPTH * 16 || rec.wp_landmark.len() != VIEWS * LANDMARK {
                return Err(err("a waypoint input has the wrong size"));
            }
        }
        if rec.view_depth.len() != VIEWS * DEPTH || rec.view_sem_avg.len() != VIEWS * SEM || rec.view_landmark.len() != VIEWS * LANDMARK {
            return Err(err("a view feature has the wrong width"));
        }

        // tokens of this step, and the shadow map's update with one-hot token vectors
        let tokens = panorama_tokens(obs.waypoints);
        let base = self.token_base.last().copied().unwrap_or(0) + self.out.steps.last().map_or(0, |s| s.tok_view.len());
        if base + tokens.len() > SHADOW_DIM {
            return Err(err(format!("more than {SHADOW_DIM} panorama tokens in one episode")));
        }
        self.token_base.push(base);
        for t in &tokens {
            rec.tok_view.push(t.view_cc as i8);
            rec.tok_angle.extend_from_slice(&t.angle);
            rec.tok_type.push(t.nav_type as i8);
        }
        let mut node = vec![0f32; SHADOW_DIM];
        for k in 0..tokens.len() {
            node[base + k] = 1.0 / tokens.len() as f32;
        }
        let cands: Vec<_> = obs
            .waypoints
            .iter()
            .enumerate()
            .map(|(k, w)| {
                let mut v = vec![0f32; SHADOW_DIM];
                v[base + k] = 1.0;
                (w.position, v)
            })
            .collect();
        let pose = env.pose();
        let step_no = obs.map.nodes[obs.current].step;
        let (cur, _) = self.shadow.update(obs.prev, step_no, obs.map.nodes[obs.current].position, node, &cands);
        let entries = self.shadow.entries();
        if cur != obs.current || entries != obs.entries {
            return Err(err("the shadow map went out of step with the pipeline's map"));
        }

        // the planner's graph inputs
        let n = entries.len();
        for e in &entries {
            let (s, v) = match e {
                Entry::Node(i) => (obs.map.nodes[*i].step as i16, 1),
                _ => (0, 0),
            };
            rec.step_ids.push(s);
            rec.visited.push(v);
        }
        rec.pos_fts = obs.map.position_features(&entries, cur, pose.position, pose.heading).iter().flat_map(|p| p.iter().map(|&v| v as f32)).collect();
        rec.pair = obs.map.pair_distances(&entries).into_iter().map(|v| v as f32).collect();
        debug_assert_eq!(rec.pair.len(), n * n);
        // composition of each entry's feature from tokens
        for (ei, e) in entries.iter().enumerate() {
            let weights: Vec<f32> = match e {
                Entry::Stop => continue,
                Entry::Node(i) => self.shadow.nodes[*i].embed.clone(),
                Entry::Ghost(id) => self.shadow.ghost(*id).map(|g| g.embed()).unwrap_or_default(),
            };
            for (slot, &w) in weights.iter().enumerate().filter(|(_, w)| **w != 0.0) {
                let s = self.token_base.partition_point(|&b| b <= slot) - 1;
                rec.comp.push((ei as i16, s as i32, (slot - self.token_base[s]) as i16, w));
            }
        }

        // the teacher's choice, and what runs
        let input = PlanInput { map: obs.map, entries: obs.entries, current: cur, position: pose.position, heading: pose.heading, step: obs.step };
        let teacher = self.teacher.plan(&input, ctx)?;
        rec.label = argmax(&teacher.scores) as i16;
        let chosen = match self.policy {
            Policy::Oracle => None,
            Policy::Dagger { beta } => (self.rng.random::<f64>() < beta).then(|| decide(obs.map, obs.entries, &teacher, obs.step, obs.max_len)),
        };
        let executed = chosen.unwrap_or(obs.decision);
        rec.executed = match executed {
            Decision::Ghost { id, .. } => entry_index(&entries, Entry::Ghost(id)),
            Decision::Stop { .. } => 0,
        };
        if let Decision::Ghost { id, .. } = executed {
            self.shadow.remove_ghost(id);
        }
        self.out.steps.push(rec);
        Ok(chosen)
    }
}

/// The pipeline the policy runs and the recorders, from one model folder.
fn build(opts: &StepsOptions) -> Result<(Arc<Pipeline>, Recorders, BuildContext), AgentError> {
    let ctx = BuildContext::new(opts.threads, opts.seed);
    let planner = match opts.policy {
        Policy::Oracle => "oracle",
        Policy::Dagger { .. } => "model",
    };
    let mut o = toml::Table::new();
    o.insert("models".into(), toml::Value::String(opts.models.display().to_string()));
    o.insert("waypoints".into(), "model".into());
    o.insert("planner".into(), planner.into());
    o.insert("oracle_stop_distance".into(), toml::Value::Float(opts.stop_distance));
    let pipeline = EtpnavFactory::from_options(&o, &ctx)?.pipeline;
    let md = ModelDir::open(&opts.models, &ctx)?;
    let clip_text = md.load("clip_text", &enc::CLIP_TEXT)?;
    let clip_tok = TextTokenizer::for_model(&clip_text.path, "clip_text", crate::models::tokenize::CLIP_CONTEXT).map_err(model_err)?;
    let clip = md.encoder("clip_image", &enc::CLIP_IMAGE, ViewInput::ClipRgb)?;
    let landmarks = Arc::new(LandmarkScorer::new(clip.clone(), clip_text, Arc::new(clip_tok), md.load("landmark_scorer", &crate::agents::fild::contracts::LANDMARK_SCORER)?, LandmarkParams::default(), pipeline.timings.clone()));
    let tok = |file: &str, max: usize| TextTokenizer::for_model(&md.path(file), "text_encoder", max).map(Arc::new).map_err(model_err);
    // Token ids need only the tokenizer: before round 0 no RxR text encoder exists yet.
    let text_rxr = if crate::models::tokenize::tokenizer_path_for(&md.path("text_encoder_rxr")).is_some() { Some(tok("text_encoder_rxr", crate::models::tokenize::RXR_MAX_TOKENS)?) } else { None };
    let rec = Recorders {
        clip,
        depth: md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth)?,
        semantic: md.encoder("semantic_encoder", &enc::SEMANTIC_ENCODER, ViewInput::ImagenetRgb)?,
        landmarks,
        text_r2r: tok("text_encoder", crate::models::tokenize::R2R_MAX_TOKENS)?,
        text_rxr,
        dino: if opts.waypoint_features { Some(md.encoder("dinov2", &enc::DINOV2, ViewInput::ImagenetRgb)?) } else { None },
    };
    Ok((pipeline, rec, ctx))
}

fn run_episode(pipeline: &Arc<Pipeline>, rec: &Recorders, capture: &SceneCapture, ep: &Episode, key: &str, opts: &StepsOptions) -> Result<Option<EpisodeRecord>, TrainDataError> {
    let wrap = |e: AgentError| TrainDataError::Plan { path: PathBuf::from(key), reason: e.to_string() };
    let Some(goal) = ep.goal() else { return Ok(None) };
    let Some(map) = capture.navmap_at(goal.position) else { return Ok(None) };
    let Ok(field) = DistanceField::from_goal(map, goal.position) else { return Ok(None) };
    if !field.distance(ep.start_position).is_finite() {
        return Ok(None);
    }
    let mut env = ReplayEnv::reset(capture, ep, 500).map_err(|e| TrainDataError::Plan { path: PathBuf::from(key), reason: e.to_string() })?;
    let seed = derive_seed(opts.seed, key);
    let ctx = EpisodeContext { episode: ep, goal_field: &field, seed };
    let rxr = env.profile().name.starts_with("rxr");
    let tok = match (&rec.text_rxr, rxr) {
        (Some(t), true) => t,
        (None, true) => return Err(wrap(err("RxR-CE episodes need text_encoder_rxr.tokenizer.json in the model folder"))),
        _ => &rec.text_r2r,
    };
    let instr = tok.encode(&ep.instruction.instruction_text).map_err(|e| wrap(model_err(e)))?.into_iter().map(|i| i as i32).collect();
    let teacher = OraclePlanner { stop_distance: opts.stop_distance }.start_episode(&env, &ctx).map_err(wrap)?;
    let mut landmark_state = EpisodeState::default();
    rec.landmarks.begin(&mut landmark_state, ep).map_err(wrap)?;
    let mut recorder = Recorder {
        landmark_state,
        rec,
        teacher,
        policy: opts.policy,
        rng: ChaCha8Rng::seed_from_u64(seed ^ 0xDA66E5),
        shadow: TopoMap::new(pipeline.options.loc_threshold),
        token_base: Vec::new(),
        out: EpisodeRecord { instr, steps: Vec::new() },
    };
    EtpnavAgent { pipeline: pipeline.clone() }.run_observed(&mut env, &ctx, Some(&mut recorder)).map_err(wrap)?;
    Ok(Some(recorder.out))
}

fn write_shard(path: &Path, eps: &[EpisodeRecord], pad_id: i32) -> Result<usize, TrainDataError> {
    let steps: Vec<&StepRecord> = eps.iter().flat_map(|e| &e.steps).collect();
    let (e, s) = (eps.len(), steps.len());
    let t = eps.iter().map(|e| e.instr.len()).max().unwrap_or(1).max(1);
    let l = steps.iter().map(|r| r.tok_view.len()).max().unwrap_or(1).max(1);
    let n = steps.iter().map(|r| r.visited.len()).max().unwrap_or(1).max(1);
    let mut sh = Shard::new(FORMAT);
    sh.put("instr_ids", &[e, t], eps.iter().flat_map(|ep| ep.instr.iter().copied().chain(std::iter::repeat_n(pad_id, t - ep.instr.len()))))?;
    sh.put("instr_len", &[e], eps.iter().map(|ep| ep.instr.len() as i32))?;
    let mut first = Vec::with_capacity(e);
    let mut acc = 0i32;
    for ep in eps {
        first.push(acc);
        acc += ep.steps.len() as i32;
    }
    sh.put("ep_first_step", &[e], first.iter().copied())?;
    sh.put("ep_steps", &[e], eps.iter().map(|ep| ep.steps.len() as i32))?;
    sh.put("step_episode", &[s], eps.iter().enumerate().flat_map(|(i, ep)| std::iter::repeat_n(i as i32, ep.steps.len())))?;
    sh.put_f16("view_rgb", &[s, VIEWS, RGB], steps.iter().flat_map(|r| r.view_rgb.iter().copied()))?;
    sh.put_f16("view_depth", &[s, VIEWS, DEPTH], steps.iter().flat_map(|r| r.view_depth.iter().copied()))?;
    sh.put_f16("view_sem_avg", &[s, VIEWS, SEM], steps.iter().flat_map(|r| r.view_sem_avg.iter().copied()))?;
    sh.put_f16("view_sem_max", &[s, VIEWS, SEM], steps.iter().flat_map(|r| r.view_sem_max.iter().copied()))?;
    sh.put_f16("view_landmark", &[s, VIEWS, LANDMARK], steps.iter().flat_map(|r| r.view_landmark.iter().copied()))?;
    let pad = |v: &[i8], w: usize, fill: i8| v.iter().copied().chain(std::iter::repeat_n(fill, w - v.len())).collect::<Vec<_>>();
    sh.put("tok_view", &[s, l], steps.iter().flat_map(|r| pad(&r.tok_view, l, -1)))?;
    sh.put_f16("tok_angle", &[s, l, 4], steps.iter().flat_map(|r| r.tok_angle.iter().copied().chain(std::iter::repeat_n(0.0, 4 * (l - r.tok_view.len())))))?;
    sh.put("tok_type", &[s, l], steps.iter().flat_map(|r| pad(&r.tok_type, l, 0)))?;
    sh.put("tok_len", &[s], steps.iter().map(|r| r.tok_view.len() as i16))?;
    sh.put("n_entries", &[s], steps.iter().map(|r| r.visited.len() as i16))?;
    sh.put("gmap_step_ids", &[s, n], steps.iter().flat_map(|r| r.step_ids.iter().copied().chain(std::iter::repeat_n(0, n - r.step_ids.len()))))?;
    sh.put_f16("gmap_pos_fts", &[s, n, 7], steps.iter().flat_map(|r| r.pos_fts.iter().copied().chain(std::iter::repeat_n(0.0, 7 * (n - r.visited.len())))))?;
    sh.put("gmap_visited", &[s, n], steps.iter().flat_map(|r| pad(&r.visited, n, 0)))?;
    sh.put_f16(
        "gmap_pair_dists",
        &[s, n, n],
        steps.iter().flat_map(|r| {
            let k = r.visited.len();
            (0..n).flat_map(move |i| (0..n).map(move |j| if i < k && j < k { r.pair[i * k + j] } else { 0.0 }))
        }),
    )?;
    if steps.iter().all(|r| !r.wp_target.is_empty()) {
        sh.put_f16("wp_depth", &[s, VIEWS, DEPTH, 4, 4], steps.iter().flat_map(|r| r.wp_depth.iter().copied()))?;
        sh.put_f16("wp_dino", &[s, VIEWS, 768], steps.iter().flat_map(|r| r.wp_dino.iter().copied()))?;
        sh.put_f16("wp_landmark", &[s, VIEWS, LANDMARK], steps.iter().flat_map(|r| r.wp_landmark.iter().copied()))?;
        sh.put("wp_target", &[s, 120, 12], steps.iter().flat_map(|r| r.wp_target.iter().copied()))?;
    }
    sh.put("label", &[s], steps.iter().map(|r| r.label))?;
    sh.put("executed", &[s], steps.iter().map(|r| r.executed))?;
    // composition: the global step index of a token's step
    let mut offsets = vec![0i64];
    let (mut ce, mut cs, mut ct, mut cw) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, ep) in eps.iter().enumerate() {
        for r in &ep.steps {
            for &(entry, step, tok, w) in &r.comp {
                ce.push(entry);
                cs.push(first[i] + step);
                ct.push(tok);
                cw.push(w);
            }
            offsets.push(ce.len() as i64);
        }
    }
    let k = ce.len();
    sh.put("comp_offsets", &[s + 1], offsets)?;
    sh.put("comp_entry", &[k], ce)?;
    sh.put("comp_step", &[k], cs)?;
    sh.put("comp_tok", &[k], ct)?;
    sh.put("comp_weight", &[k], cw)?;
    sh.write(path)?;
    Ok(s)
}

/// `n` of `items` at evenly spaced positions (all of them when `n` is None or not smaller).
fn spread<T>(items: Vec<T>, n: Option<usize>) -> Vec<T> {
    match n {
        Some(n) if n < items.len() => {
            let len = items.len();
            let keep: std::collections::BTreeSet<usize> = (0..n).map(|i| i * len / n).collect();
            items.into_iter().enumerate().filter(|(i, _)| keep.contains(i)).map(|(_, x)| x).collect()
        }
        _ => items,
    }
}

/// Record the steps of an episodes file; returns (shards, episodes, steps).
pub fn write_steps(episodes_path: &Path, scenes: Option<&Path>, out: &Path, opts: &StepsOptions) -> Result<(usize, usize, usize), TrainDataError> {
    let set = EpisodeSet::read(episodes_path)?;
    let scenes_dir = scenes.map(Path::to_path_buf).unwrap_or_else(|| default_scenes_dir(episodes_path));
    let (pipeline, rec, _ctx) = build(opts).map_err(|e| TrainDataError::Plan { path: opts.models.clone(), reason: e.to_string() })?;
    let episodes: Vec<&Episode> = set.episodes.iter().take(opts.limit.unwrap_or(usize::MAX)).collect();
    let episodes = spread(episodes, opts.sample);
    let mut captures: BTreeMap<String, SceneCapture> = BTreeMap::new();
    for ep in &episodes {
        if !captures.contains_key(&ep.scene_id) {
            let c = SceneCapture::open(&capture_for(&scenes_dir, &ep.scene_id, &set.info.profile.name))?;
            c.check_serves(episodes_path, &ep.episode_id, &ep.scene_id, &set.info.profile)?;
            captures.insert(ep.scene_id.clone(), c);
        }
    }
    let pad_id = rec.text_r2r.pad_id as i32;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads.max(1)).build().map_err(|e| TrainDataError::Plan { path: out.to_path_buf(), reason: e.to_string() })?;
    let (mut shards, mut n_eps, mut n_steps) = (0, 0, 0);
    for chunk in episodes.chunks(opts.per_shard.max(1)) {
        let recs: Vec<Option<EpisodeRecord>> = pool.install(|| {
            chunk
                .par_iter()
                .map(|ep| {
                    let key = format!("{}/{}/{}", set.info.dataset, set.info.split, ep.episode_id);
                    run_episode(&pipeline, &rec, &captures[&ep.scene_id], ep, &key, opts)
                })
                .collect::<Result<_, _>>()
        })?;
        let recs: Vec<EpisodeRecord> = recs.into_iter().flatten().filter(|r| !r.steps.is_empty()).collect();
        if recs.is_empty() {
            continue;
        }
        n_steps += write_shard(&out.join(format!("{}-{shards:04}.safetensors", opts.prefix)), &recs, pad_id)?;
        n_eps += recs.len();
        shards += 1;
    }
    Ok((shards, n_eps, n_steps))
}

#[cfg(test)]
mod tests {
    use super::spread;

    #[test]
    fn spread_keeps_evenly_spaced_items_in_order() {
        let v: Vec<usize> = (0..4000).collect();
        let s = spread(v.clone(), Some(1000));
        assert_eq!(s.len(), 1000);
        assert_eq!(&s[..3], &[0, 4, 8]);
        // every block of 100 (one scene of the training split) keeps its 25
        assert!((0..40).all(|b| s.iter().filter(|&&x| x / 100 == b).count() == 25));
        assert_eq!(spread(v.clone(), Some(5000)), v);
        assert_eq!(spread(v.clone(), None), v);
        assert_eq!(spread(vec![1, 2, 3], Some(2)), vec![1, 2]);
    }
}

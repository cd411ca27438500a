//! SMART's exploration stage (Section 3.2, Algorithm 1's input): before any episode of a scene
//! the agent walks between sampled navigable points and records, after every step, its
//! position, heading and the CLIP image embeddings of what it sees. One exploration per scene
//! floor is shared by every episode there; it runs in its own replay environment, so none of
//! its steps count toward an episode's TL, SR or SPL (as in the paper, which reports
//! navigation only).
//!
//! Where the paper is silent (it says only "about 500 steps per scene", line 283):
//! * the points are free cells of the floor's navigability map reachable from the first one,
//!   drawn by a seeded rng, at least `min_separation` apart; the walk starts at the first and
//!   goes on to the geodesically nearest point not yet visited (a greedy tour, so the step
//!   budget reaches more of the points than the drawn order would), with the greedy geodesic
//!   follower; each leg (point to point) is one trajectory for EM-ART; when a tour ends before
//!   the step budget, another round of points is drawn and toured from where the agent is;
//! * an observation is recorded at the start and after every follower step (the turns then a
//!   forward step), so a trajectory holds places, not in-place turns;
//! * `O_pano` is the mean of the 12 panorama views' L2-normalised CLIP embeddings; `O_partial`
//!   is the forward view's (the sensor's 90 degree field of view, as the paper's partial view).
//!
//! The result is kept as a safetensors file in the run folder (`smart/exploration/`), checked
//! against what it was made from when a resumed run reads it.

use crate::agents::control::geodesic::step_toward;
use crate::agents::perception::{Panorama, ViewEncoder};
use crate::agents::AgentError;
use crate::env::ReplayEnv;
use crate::format::episodes::{Episode, EpisodeInfo, Goal, Instruction};
use crate::format::capture::SceneCapture;
use crate::geometry::{heading_to_quaternion, Point3};
use crate::models::FeatureCache;
use crate::nav::geodesic::DistanceField;
use crate::nav::NavMap;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::collections::BTreeMap;
use std::path::Path;

/// Tours of sampled points at most (a tour that takes no step ends the walk earlier).
const MAX_ROUNDS: usize = 64;

/// Version of the exploration file; a file of another version is refused, not guessed at.
pub const EXPLORATION_FORMAT: &str = "1";

#[derive(Debug, Clone, PartialEq)]
pub struct ExploreConfig {
    /// Actions of the whole exploration (the paper's "about 500 steps per scene").
    pub steps: usize,
    /// Navigable points to sample and visit in turn; a floor with fewer such points is too
    /// small to explore.
    pub points: usize,
    /// Sampled points are at least this far apart (straight line), metres.
    pub min_separation: f64,
    /// Seed of the point draws (the run seed and the scene).
    pub seed: u64,
    /// Panorama views are rendered at headings snapped to this, degrees.
    pub heading_bucket_deg: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum ExploreError {
    #[error("scene {scene} floor {floor} is too small to explore: {found} navigable points at least {separation} m apart, {asked} asked (agent option explore_points)")]
    TooSmall { scene: String, floor: u32, found: usize, asked: usize, separation: f64 },
    #[error("exploration of scene {scene}: {reason}")]
    Walk { scene: String, reason: String },
    #[error("exploration file {path}: {reason}")]
    File { path: String, reason: String },
}

/// One scene floor's exploration.
#[derive(Debug, Clone, PartialEq)]
pub struct Exploration {
    pub scene: String,
    pub floor: u32,
    /// Actions taken (turns and forward steps).
    pub steps: usize,
    /// The points the walk set out for, in visiting order.
    pub points: Vec<Point3>,
    /// Observation index ranges of each leg (one EM-ART trajectory each).
    pub legs: Vec<(usize, usize)>,
    pub positions: Vec<Point3>,
    pub headings: Vec<f64>,
    /// Embedding width D.
    pub dim: usize,
    /// `O_pano` per observation, row-major (n x D).
    pub pano: Vec<f32>,
    /// `O_partial` per observation, row-major (n x D).
    pub partial: Vec<f32>,
    /// Wall time of the walk and its embeddings, seconds.
    pub seconds: f64,
}

impl Exploration {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    pub fn pano_at(&self, i: usize) -> &[f32] {
        &self.pano[i * self.dim..(i + 1) * self.dim]
    }

    pub fn partial_at(&self, i: usize) -> &[f32] {
        &self.partial[i * self.dim..(i + 1) * self.dim]
    }
}

/// Free cells reachable from `start`, in a seeded shuffle, keeping those at least
/// `separation` from every point kept before; the first is `start`'s own cell.
fn sample_points(map: &NavMap, cfg: &ExploreConfig, scene: &str) -> Result<Vec<Point3>, ExploreError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut free: Vec<[f64; 2]> = Vec::new();
    for row in 0..map.height {
        for col in 0..map.width {
            if map.is_free_cell(col, row) {
                free.push(map.cell_center(col, row));
            }
        }
    }
    let too_small = |found: usize| ExploreError::TooSmall { scene: scene.into(), floor: map.floor, found, asked: cfg.points, separation: cfg.min_separation };
    free.shuffle(&mut rng);
    let Some(&first) = free.first() else { return Err(too_small(0)) };
    let y = map.floor_y;
    let first = [first[0], y, first[1]];
    // Only what the first point reaches can be walked to.
    let field = DistanceField::from_goal(map, first).map_err(|e| ExploreError::Walk { scene: scene.into(), reason: e.to_string() })?;
    let mut kept = vec![first];
    for c in &free[1..] {
        if kept.len() == cfg.points {
            break;
        }
        let p = [c[0], y, c[1]];
        if field.distance(p).is_finite() && kept.iter().all(|k| ((k[0] - p[0]).powi(2) + (k[2] - p[2]).powi(2)).sqrt() >= cfg.min_separation) {
            kept.push(p);
        }
    }
    if kept.len() < cfg.points {
        return Err(too_small(kept.len()));
    }
    Ok(kept)
}

/// Visiting order from point 0: always the geodesically nearest point not yet visited (ties:
/// the lower index). `fields[i]` is the distance field to `points[i]`.
fn greedy_tour(fields: &[DistanceField], points: &[Point3]) -> Vec<usize> {
    let mut order = vec![0];
    let mut left: Vec<usize> = (1..points.len()).collect();
    while !left.is_empty() {
        let here = points[*order.last().unwrap_or(&0)];
        let (k, _) = left.iter().enumerate().map(|(k, &i)| (k, fields[i].distance(here))).fold((0, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b });
        order.push(left.remove(k));
    }
    order
}

fn walk_episode(scene: &str, start: Point3) -> Episode {
    Episode {
        episode_id: format!("smart-exploration-{scene}"),
        trajectory_id: String::new(),
        scene_id: scene.into(),
        start_position: start,
        start_rotation: heading_to_quaternion(0.0),
        goals: vec![Goal { position: start, radius: 3.0 }],
        reference_path: vec![start],
        locations: vec![start],
        info: EpisodeInfo { geodesic_distance: 0.0 },
        instruction: Instruction { instruction_text: String::new(), instruction_id: String::new(), language: "en-US".into(), ..Default::default() },
        landmarks: Vec::new(),
        ..Default::default()
    }
}

/// L2-normalised copy (a zero vector stays zero).
fn unit(v: &[f32]) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter().map(|x| if n > 0.0 { x / n } else { 0.0 }).collect()
}

/// Explore the floor of `capture` that holds `near`, encoding views with `clip`.
pub fn explore(capture: &SceneCapture, near: Point3, cfg: &ExploreConfig, clip: &ViewEncoder, cache: &FeatureCache) -> Result<Exploration, AgentError> {
    let started = std::time::Instant::now();
    let scene = capture.scene_id().to_string();
    let map = capture.navmap_at(near).ok_or_else(|| AgentError::Failed(format!("smart: scene {scene} has no navigability map at {near:?}")))?;
    let points = sample_points(map, cfg, &scene).map_err(|e| AgentError::Failed(e.to_string()))?;
    let episode = walk_episode(&scene, points[0]);
    // The walk's own step limit is the budget; it never ends an episode of the run.
    let mut env = ReplayEnv::reset(capture, &episode, cfg.steps).map_err(AgentError::Env)?;
    let mut ex = Exploration { scene, floor: map.floor, steps: 0, points: points.clone(), legs: Vec::new(), positions: Vec::new(), headings: Vec::new(), dim: 0, pano: Vec::new(), partial: Vec::new(), seconds: 0.0 };
    let observe = |env: &mut ReplayEnv, ex: &mut Exploration| -> Result<(), AgentError> {
        let mut pano = Panorama::new(env, cfg.heading_bucket_deg)?;
        let views = pano.features(env, clip, cache)?;
        let units: Vec<Vec<f32>> = views.iter().map(|f| unit(f.as_f32().unwrap_or(&[]))).collect();
        let dim = units.first().map_or(0, |u| u.len());
        if dim == 0 || (ex.dim != 0 && dim != ex.dim) {
            return Err(AgentError::Failed(format!("smart: clip_image gave {dim}-d view embeddings")));
        }
        ex.dim = dim;
        let mut mean = vec![0f32; dim];
        for u in &units {
            for (m, v) in mean.iter_mut().zip(u) {
                *m += v / units.len() as f32;
            }
        }
        ex.pano.extend(mean);
        ex.partial.extend_from_slice(&units[0]);
        ex.positions.push(env.pose().position);
        ex.headings.push(env.pose().heading);
        Ok(())
    };
    observe(&mut env, &mut ex)?;
    ex.points.clear();
    let mut round_points = points;
    for round in 1..=MAX_ROUNDS {
        let fields: Vec<DistanceField> = round_points.iter().map(|p| DistanceField::from_goal(map, *p)).collect::<Result<_, _>>().map_err(|e| AgentError::Failed(format!("smart: exploration target: {e}")))?;
        let order = greedy_tour(&fields, &round_points);
        let before = env.steps();
        for &i in &order[1..] {
            if env.is_done() {
                break;
            }
            let field = &fields[i];
            ex.points.push(round_points[i]);
            let leg_start = ex.len() - 1;
            while !env.is_done() && field.distance(env.pose().position) > 0.25 {
                if !step_toward(&mut env, field) {
                    break;
                }
                observe(&mut env, &mut ex)?;
            }
            if ex.len() - leg_start > 1 {
                ex.legs.push((leg_start, ex.len()));
            }
        }
        if env.is_done() || env.steps() == before {
            break;
        }
        // Budget left after the tour: another round of points, from where the agent stands.
        let cfg = ExploreConfig { seed: crate::synth::plan::derive_seed(cfg.seed, &format!("round {round}")), ..cfg.clone() };
        round_points = sample_points(map, &cfg, &ex.scene).map_err(|e| AgentError::Failed(e.to_string()))?;
        round_points.insert(0, env.pose().position);
    }
    ex.steps = env.steps();
    ex.seconds = started.elapsed().as_secs_f64();
    Ok(ex)
}

// ---------------------------------------------------------------------------------------------
// The exploration file: safetensors with tensors `positions` (n x 3, f64), `headings` (n, f64),
// `pano` and `partial` (n x D, f32), `points` (k x 3, f64), `legs` (m x 2, u64), and metadata
// `format`, `scene`, `floor`, `steps`, `seconds` and `made_from` (what it was explored with).
// ---------------------------------------------------------------------------------------------

fn bytes_f64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Write `ex` atomically; `made_from` names the inputs (options, encoder, capture digest).
pub fn save(ex: &Exploration, path: &Path, made_from: &str) -> Result<(), ExploreError> {
    use safetensors::tensor::{Dtype, TensorView};
    let err = |reason: String| ExploreError::File { path: path.display().to_string(), reason };
    let n = ex.len();
    let pos: Vec<f64> = ex.positions.iter().flat_map(|p| *p).collect();
    let pts: Vec<f64> = ex.points.iter().flat_map(|p| *p).collect();
    let legs: Vec<u8> = ex.legs.iter().flat_map(|&(a, b)| [(a as u64).to_le_bytes(), (b as u64).to_le_bytes()]).flatten().collect();
    let buffers = [
        ("positions", Dtype::F64, vec![n, 3], bytes_f64(&pos)),
        ("headings", Dtype::F64, vec![n], bytes_f64(&ex.headings)),
        ("pano", Dtype::F32, vec![n, ex.dim], bytes_f32(&ex.pano)),
        ("partial", Dtype::F32, vec![n, ex.dim], bytes_f32(&ex.partial)),
        ("points", Dtype::F64, vec![ex.points.len(), 3], bytes_f64(&pts)),
        ("legs", Dtype::U64, vec![ex.legs.len(), 2], legs),
    ];
    let mut views = Vec::new();
    for (name, dtype, shape, data) in &buffers {
        views.push((name.to_string(), TensorView::new(*dtype, shape.clone(), data).map_err(|e| err(e.to_string()))?));
    }
    let meta: std::collections::HashMap<String, String> = [
        ("format", EXPLORATION_FORMAT.to_string()),
        ("scene", ex.scene.clone()),
        ("floor", ex.floor.to_string()),
        ("steps", ex.steps.to_string()),
        ("seconds", ex.seconds.to_string()),
        ("made_from", made_from.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| err(e.to_string()))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    crate::results::io::write_atomic(path, &bytes).map_err(|e| err(e.to_string()))
}

/// Read an exploration file made from `made_from`; any other file is an error naming it.
pub fn load(path: &Path, made_from: &str) -> Result<Exploration, ExploreError> {
    use safetensors::tensor::Dtype;
    use safetensors::SafeTensors;
    let err = |reason: String| ExploreError::File { path: path.display().to_string(), reason };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
    let meta: BTreeMap<String, String> = header.metadata().clone().map(|m| m.into_iter().collect()).unwrap_or_default();
    let get = |k: &str| meta.get(k).cloned().ok_or_else(|| err(format!("metadata has no `{k}`")));
    if get("format")? != EXPLORATION_FORMAT {
        return Err(err(format!("format {} (this vln reads {EXPLORATION_FORMAT})", get("format")?)));
    }
    if get("made_from")? != made_from {
        return Err(err("was made from other options, encoder or capture than this run's; delete it or start a new run".into()));
    }
    let st = SafeTensors::deserialize(&bytes).map_err(|e| err(e.to_string()))?;
    let tensor = |name: &str, dtype: Dtype, cols: Option<usize>| -> Result<(Vec<usize>, Vec<u8>), ExploreError> {
        let t = st.tensor(name).map_err(|e| err(format!("tensor `{name}`: {e}")))?;
        let shape = t.shape().to_vec();
        let ok = t.dtype() == dtype && cols.is_none_or(|c| shape.len() == 2 && shape[1] == c) && (cols.is_some() || shape.len() == 1 || name == "pano" || name == "partial");
        if !ok {
            return Err(err(format!("tensor `{name}` has dtype {:?} and shape {shape:?}", t.dtype())));
        }
        Ok((shape, t.data().to_vec()))
    };
    let f64s = |b: &[u8]| b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect::<Vec<f64>>();
    let f32s = |b: &[u8]| b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap_or([0; 4]))).collect::<Vec<f32>>();
    let (ps, pos) = tensor("positions", Dtype::F64, Some(3))?;
    let n = ps[0];
    let (hs, head) = tensor("headings", Dtype::F64, None)?;
    let (pa_s, pano) = tensor("pano", Dtype::F32, None)?;
    let (pr_s, partial) = tensor("partial", Dtype::F32, None)?;
    let (_, pts) = tensor("points", Dtype::F64, Some(3))?;
    let (_, legs) = tensor("legs", Dtype::U64, Some(2))?;
    let dim = pa_s.get(1).copied().unwrap_or(0);
    if hs != [n] || pa_s.len() != 2 || pa_s[0] != n || pr_s != pa_s || n == 0 || dim == 0 {
        return Err(err(format!("tensor shapes disagree: positions {ps:?}, headings {hs:?}, pano {pa_s:?}, partial {pr_s:?}")));
    }
    let legs: Vec<(usize, usize)> = legs.chunks_exact(16).map(|c| (u64::from_le_bytes(c[..8].try_into().unwrap_or([0; 8])) as usize, u64::from_le_bytes(c[8..].try_into().unwrap_or([0; 8])) as usize)).collect();
    if legs.iter().any(|&(a, b)| a >= b || b > n) {
        return Err(err(format!("a leg lies outside the {n} observations")));
    }
    let num = |k: &str| -> Result<f64, ExploreError> { get(k)?.parse::<f64>().map_err(|e| err(format!("metadata `{k}`: {e}"))) };
    let pos = f64s(&pos);
    let pts = f64s(&pts);
    Ok(Exploration {
        scene: get("scene")?,
        floor: num("floor")? as u32,
        steps: num("steps")? as usize,
        points: pts.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        legs,
        positions: pos.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        headings: f64s(&head),
        dim,
        pano: f32s(&pano),
        partial: f32s(&partial),
        seconds: num("seconds")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_map() -> NavMap {
        let mut m = NavMap::new_blocked(0, 0.0, [0.0, 0.0], 0.1, 40, 40, 0.1);
        for row in 0..40 {
            for col in 0..40 {
                let i = m.index(col, row);
                m.cells[i] = 1;
            }
        }
        m
    }

    fn cfg(points: usize) -> ExploreConfig {
        ExploreConfig { steps: 500, points, min_separation: 1.0, seed: 7, heading_bucket_deg: 1.0 }
    }

    #[test]
    fn sampled_points_are_free_apart_and_seeded() {
        let m = open_map();
        let a = sample_points(&m, &cfg(6), "s").unwrap();
        assert_eq!(a, sample_points(&m, &cfg(6), "s").unwrap());
        assert_eq!(a.len(), 6);
        for (i, p) in a.iter().enumerate() {
            assert!(m.is_navigable(*p));
            for q in &a[..i] {
                assert!(((p[0] - q[0]).powi(2) + (p[2] - q[2]).powi(2)).sqrt() >= 1.0);
            }
        }
        assert_ne!(a, sample_points(&m, &ExploreConfig { seed: 8, ..cfg(6) }, "s").unwrap());
    }

    #[test]
    fn a_floor_with_too_few_points_is_too_small() {
        // 4 m x 4 m holds at most 25 points 1 m apart.
        let e = sample_points(&open_map(), &cfg(40), "tiny").unwrap_err();
        match &e {
            ExploreError::TooSmall { scene, found, asked, .. } => assert!(scene == "tiny" && *found < 40 && *asked == 40),
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("explore_points"));
        let blocked = NavMap::new_blocked(0, 0.0, [0.0, 0.0], 0.1, 10, 10, 0.1);
        assert!(matches!(sample_points(&blocked, &cfg(2), "x"), Err(ExploreError::TooSmall { found: 0, .. })));
    }

    #[test]
    fn the_tour_goes_to_the_nearest_point_not_yet_visited() {
        let m = open_map();
        let points = vec![[0.5, 0.0, 0.5], [3.5, 0.0, 3.5], [1.0, 0.0, 0.5], [3.5, 0.0, 0.5]];
        let fields: Vec<DistanceField> = points.iter().map(|p| DistanceField::from_goal(&m, *p).unwrap()).collect();
        assert_eq!(greedy_tour(&fields, &points), vec![0, 2, 3, 1]);
    }

    fn sample_exploration() -> Exploration {
        Exploration {
            scene: "s".into(),
            floor: 0,
            steps: 9,
            points: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            legs: vec![(0, 3)],
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            headings: vec![0.0, 0.5, 1.0],
            dim: 2,
            pano: vec![1.0, 0.0, 0.6, 0.8, 0.0, 1.0],
            partial: vec![0.0, 1.0, 1.0, 0.0, 0.6, 0.8],
            seconds: 1.5,
        }
    }

    #[test]
    fn the_exploration_file_round_trips_and_refuses_other_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("smart/exploration/s-0.safetensors");
        let ex = sample_exploration();
        save(&ex, &path, "opts-a").unwrap();
        assert_eq!(load(&path, "opts-a").unwrap(), ex);
        let e = load(&path, "opts-b").unwrap_err().to_string();
        assert!(e.contains("s-0.safetensors") && e.contains("other options"), "{e}");
        std::fs::write(&path, b"not a file").unwrap();
        let e = load(&path, "opts-a").unwrap_err().to_string();
        assert!(e.contains("s-0.safetensors") && e.contains("safetensors"), "{e}");
        let bad = Exploration { legs: vec![(2, 7)], ..sample_exploration() };
        save(&bad, &path, "opts-a").unwrap();
        assert!(load(&path, "opts-a").unwrap_err().to_string().contains("leg"));
    }
}

//! Builds a whole synthetic dataset from a plan: scene captures (layout, navigability map,
//! navigation graph, rendered lattice) and episodes files with instructions and landmarks.

use super::generate::generate_layout;
use super::instructions::{describe_path, Language};
use super::layout::SceneLayout;
use super::plan::{capture_file_name, derive_seed, language_from_tag, SplitPlan, SynthPlan};
use super::{rasterize, render};
use crate::format::capture::{CaptureWriter, Floor, Lattice, LatticeNode, SceneHeader, SceneMeta};
use crate::format::channels::FORMAT_VERSION;
use crate::format::episodes::{DatasetInfo, Episode, EpisodeInfo, EpisodeSet, Goal, Instruction};
use crate::format::FormatError;
use crate::geometry::{distance3, heading_to_quaternion, Point3};
use crate::nav::geodesic::DistanceField;
use crate::nav::graph::NavGraph;
use crate::nav::NavMap;
use crate::profile::SensorProfile;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub const SUCCESS_RADIUS: f64 = 3.0;
/// Spacing of the dense ground-truth locations: one forward step.
pub const DENSE_STEP: f64 = 0.25;


#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("scene {scene}: {reason}")]
    Scene { scene: String, reason: String },
    #[error("split {dataset}/{split}: only {found} of {wanted} trajectories in the distance range {min}-{max} m could be sampled")]
    TooFewTrajectories { dataset: String, split: String, found: usize, wanted: usize, min: f64, max: f64 },
    #[error(transparent)]
    Mesh(#[from] super::mesh::MeshWriteError),
    #[error("split {dataset}/{split}: its source split {from}/{split} was not built before it")]
    NoSource { dataset: String, split: String, from: String },
}

/// One scene under one profile, with what episode sampling needs.
pub struct BuiltScene {
    pub layout: SceneLayout,
    pub header: SceneHeader,
}

impl BuiltScene {
    pub fn navmap(&self) -> &NavMap {
        &self.header.navmaps[0]
    }
}

/// Generate a scene's geometry and everything a capture stores except the observations.
pub fn build_scene(plan: &SynthPlan, scene_id: &str, profile: &SensorProfile) -> Result<BuiltScene, SynthError> {
    let seed = derive_seed(plan.seed, scene_id);
    let opts = plan.apartment.options();
    let layout = generate_layout(scene_id, seed, &opts);
    let map = rasterize::navmap(&layout, plan.navmap_resolution, profile.agent_radius);
    if map.free_count() == 0 {
        return Err(SynthError::Scene { scene: scene_id.into(), reason: "no navigable space".into() });
    }
    let graph = rasterize::nav_graph(&layout, &map);
    let points = rasterize::lattice(&map, plan.lattice_spacing);
    let lattice = Lattice {
        spacing: plan.lattice_spacing,
        grid_origin: [0.0, 0.0],
        face_size: plan.face_size,
        nodes: points.into_iter().map(|position| LatticeNode { position, floor: 0 }).collect(),
    };
    let meta = SceneMeta {
        format_version: FORMAT_VERSION,
        scene_id: scene_id.into(),
        source: "vln-synth".into(),
        generator: serde_json::json!({ "seed": seed, "master_seed": plan.seed, "options": format!("{opts:?}") }),
        floors: vec![Floor { index: 0, y: layout.floor_y }],
        bounds_min: [layout.bounds_min[0], layout.floor_y, layout.bounds_min[1]],
        bounds_max: [layout.bounds_max[0], layout.floor_y + layout.ceiling_height, layout.bounds_max[1]],
        profile: profile.clone(),
        navmap_resolution: plan.navmap_resolution,
        navmap_agent_radius: profile.agent_radius,
    };
    Ok(BuiltScene { layout, header: SceneHeader { meta, navmaps: vec![map], graph, lattice } })
}

/// Render every lattice node and write the capture. Nodes render in parallel in batches and
/// are written in order, so the file does not depend on the thread count.
pub fn write_capture(scene: &BuiltScene, path: &Path) -> Result<(), SynthError> {
    let mut writer = CaptureWriter::create(path, &scene.header)?;
    let nodes = &scene.header.lattice.nodes;
    let eye_height = scene.header.meta.profile.sensor_height;
    let size = scene.header.lattice.face_size;
    let batch = (rayon::current_num_threads() * 4).max(4);
    let renderer = render::RenderScene::new(&scene.layout);
    for start in (0..nodes.len()).step_by(batch) {
        let end = (start + batch).min(nodes.len());
        let cubes: Vec<_> = nodes[start..end]
            .par_iter()
            .map(|n| renderer.render_cube([n.position[0], n.position[1] + eye_height, n.position[2]], size))
            .collect();
        for (k, cube) in cubes.iter().enumerate() {
            writer.write_node(start + k, cube)?;
        }
    }
    writer.finish()?;
    Ok(())
}

/// Geodesic fields to viewpoints, computed once per viewpoint and scene.
struct FieldCache<'a> {
    map: &'a NavMap,
    graph: &'a NavGraph,
    fields: BTreeMap<usize, DistanceField>,
}

impl<'a> FieldCache<'a> {
    fn field(&mut self, vp: usize) -> Option<&DistanceField> {
        if !self.fields.contains_key(&vp) {
            let f = DistanceField::from_goal(self.map, self.graph.viewpoints[vp].position).ok()?;
            self.fields.insert(vp, f);
        }
        self.fields.get(&vp)
    }
}

/// Shortest viewpoint sequence in the navigation graph (Dijkstra, Euclidean edge weights).
pub fn graph_path(graph: &NavGraph, from: usize, to: usize) -> Option<Vec<usize>> {
    let n = graph.viewpoints.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[from] = 0.0;
    for _ in 0..n {
        let u = (0..n).filter(|&i| !done[i] && dist[i].is_finite()).min_by(|&a, &b| dist[a].total_cmp(&dist[b]))?;
        if u == to {
            break;
        }
        done[u] = true;
        for v in graph.neighbours(u) {
            let d = dist[u] + distance3(graph.viewpoints[u].position, graph.viewpoints[v].position);
            if d < dist[v] {
                dist[v] = d;
                prev[v] = u;
            }
        }
    }
    if !dist[to].is_finite() {
        return None;
    }
    let mut path = vec![to];
    while *path.last()? != from {
        path.push(prev[*path.last()?]);
    }
    path.reverse();
    Some(path)
}

/// Points every `step` metres along a polyline, always including both ends.
pub fn resample(polyline: &[Point3], step: f64) -> Vec<Point3> {
    let mut out = vec![polyline[0]];
    let mut carry = 0.0;
    for w in polyline.windows(2) {
        let len = distance3(w[0], w[1]);
        let mut t = step - carry;
        while t < len - 1e-9 {
            let f = t / len;
            out.push([w[0][0] + f * (w[1][0] - w[0][0]), w[0][1] + f * (w[1][1] - w[0][1]), w[0][2] + f * (w[1][2] - w[0][2])]);
            t += step;
        }
        carry = (carry + len) % step;
    }
    let last = *polyline.last().unwrap_or(&polyline[0]);
    if distance3(*out.last().unwrap_or(&last), last) > 1e-9 {
        out.push(last);
    }
    out
}

/// A sampled reference trajectory.
struct Trajectory {
    scene: usize,
    viewpoints: Vec<usize>,
    /// Corner points of the geodesic path through the viewpoints.
    polyline: Vec<Point3>,
    geodesic: f64,
    heading: f64,
}

fn sample_trajectories(
    split: &SplitPlan,
    scenes: &[&BuiltScene],
    used: &mut BTreeSet<(String, usize, usize)>,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Trajectory>, SynthError> {
    let mut caches: Vec<FieldCache> = scenes.iter().map(|s| FieldCache { map: s.navmap(), graph: &s.header.graph, fields: BTreeMap::new() }).collect();
    let mut out = Vec::new();
    let attempts = split.trajectories * 400;
    for attempt in 0..attempts {
        if out.len() == split.trajectories {
            break;
        }
        let si = out.len() % scenes.len();
        let _ = attempt;
        let graph = &scenes[si].header.graph;
        let n = graph.viewpoints.len();
        if n < 2 {
            continue;
        }
        let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
        let scene_id = scenes[si].header.meta.scene_id.clone();
        if a == b || used.contains(&(scene_id.clone(), a, b)) {
            continue;
        }
        let Some(field) = caches[si].field(b) else { continue };
        let geodesic = field.distance(graph.viewpoints[a].position);
        let (min_distance, max_distance) = split.distance_range();
        if !(geodesic >= min_distance && geodesic <= max_distance) {
            continue;
        }
        let Some(vps) = graph_path(graph, a, b) else { continue };
        // Taut geodesic path through consecutive viewpoints, as a follower would walk it.
        let mut polyline: Vec<Point3> = Vec::new();
        let mut ok = true;
        for w in vps.windows(2) {
            let start = graph.viewpoints[w[0]].position;
            match caches[si].field(w[1]).and_then(|f| f.path_from(start)) {
                Some(seg) => {
                    let skip = usize::from(!polyline.is_empty());
                    polyline.extend(seg.into_iter().skip(skip));
                }
                None => ok = false,
            }
        }
        if !ok || polyline.len() < 2 {
            continue;
        }
        used.insert((scene_id, a, b));
        let heading = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        out.push(Trajectory { scene: si, viewpoints: vps, polyline, geodesic, heading });
    }
    if out.len() < split.trajectories {
        return Err(SynthError::TooFewTrajectories {
            dataset: split.dataset.clone(),
            split: split.split.clone(),
            found: out.len(),
            wanted: split.trajectories,
            min: split.distance_range().0,
            max: split.distance_range().1,
        });
    }
    Ok(out)
}

/// Sample one split's episodes over already built scenes.
pub fn build_split(
    plan: &SynthPlan,
    split: &SplitPlan,
    scenes: &[&BuiltScene],
    used: &mut BTreeSet<(String, usize, usize)>,
) -> Result<EpisodeSet, SynthError> {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(plan.seed, &format!("{}/{}", split.dataset, split.split)));
    let trajectories = sample_trajectories(split, scenes, used, &mut rng)?;
    let mut episodes = Vec::new();
    for (ti, t) in trajectories.iter().enumerate() {
        let scene = scenes[t.scene];
        let graph = &scene.header.graph;
        let reference_path: Vec<Point3> = t.viewpoints.iter().map(|&v| graph.viewpoints[v].position).collect();
        let locations = resample(&t.polyline, DENSE_STEP);
        for lang in &split.languages {
            let language = language_from_tag(lang).unwrap_or(Language::EnUs);
            let draft = describe_path(&scene.layout, &t.polyline, language, &mut rng);
            let id = episodes.len() + 1;
            episodes.push(Episode {
                episode_id: id.to_string(),
                trajectory_id: (ti + 1).to_string(),
                scene_id: scene.header.meta.scene_id.clone(),
                start_position: reference_path[0],
                start_rotation: heading_to_quaternion(t.heading),
                goals: vec![Goal { position: *reference_path.last().unwrap_or(&reference_path[0]), radius: SUCCESS_RADIUS }],
                reference_path: reference_path.clone(),
                locations: locations.clone(),
                info: EpisodeInfo { geodesic_distance: t.geodesic },
                instruction: Instruction { instruction_text: draft.text, instruction_id: format!("{}_{}_{lang}", split.split, id), language: lang.clone(), ..Default::default() },
                landmarks: draft.landmarks,
                ..Default::default()
            });
        }
    }
    let info = DatasetInfo {
        format_version: FORMAT_VERSION,
        dataset: split.dataset.clone(),
        split: split.split.clone(),
        profile: SensorProfile::by_name(&split.dataset).unwrap_or_else(SensorProfile::r2r_ce),
        scenes: split.scenes.clone(),
        languages: split.languages.clone(),
        episode_count: episodes.len(),
        source: format!("vln-synth seed {}", plan.seed),
        action_space: split.action_space(),
        instruction_vocab: None,
    };
    Ok(EpisodeSet { info, episodes })
}

/// A split with `from`: the source split's episodes (Robo-VLN's episodes are R2R's paths in
/// the same scenes, with the same sensors, so the source's captures serve them), under this
/// split's dataset and action space. With velocity actions the dense ground truth
/// (`locations`, which nDTW sums over) is resampled along the same path at one full-speed
/// step, as Robo-VLN's `_gt` files hold its continuous follower's positions: nDTW divides by
/// the reference's length, so a 0.25 m reference against 3.3 cm steps would count every
/// deviation about seven times over.
pub fn derive_split(plan: &SynthPlan, split: &SplitPlan, source: &EpisodeSet) -> EpisodeSet {
    let mut info = source.info.clone();
    info.dataset = split.dataset.clone();
    info.action_space = split.action_space();
    info.source = format!("vln-synth seed {}, the episodes of {}/{}", plan.seed, source.info.dataset, source.info.split);
    let mut episodes = source.episodes.clone();
    if let Some(v) = info.action_space.velocity() {
        let step = v.max_forward() * v.time_step;
        if step > 0.0 {
            for ep in &mut episodes {
                if ep.locations.len() >= 2 {
                    ep.locations = at_arc_lengths(&ep.locations, step);
                }
            }
        }
    }
    EpisodeSet { info, episodes }
}

/// Points at every multiple of `step` of arc length along a polyline, and its end. Unlike
/// [`resample`] (whose output the bundled files hold, so it stays as it is), a point that falls
/// on a vertex within rounding is never dropped.
fn at_arc_lengths(polyline: &[Point3], step: f64) -> Vec<Point3> {
    let mut out = vec![polyline[0]];
    let total: f64 = polyline.windows(2).map(|w| distance3(w[0], w[1])).sum();
    let (mut seg, mut seg_start) = (0usize, 0.0f64);
    let mut k = 1usize;
    while (k as f64) * step < total - 1e-9 {
        let s = k as f64 * step;
        while seg + 2 < polyline.len() && seg_start + distance3(polyline[seg], polyline[seg + 1]) < s {
            seg_start += distance3(polyline[seg], polyline[seg + 1]);
            seg += 1;
        }
        let (a, b) = (polyline[seg], polyline[seg + 1]);
        let len = distance3(a, b);
        let f = if len > 0.0 { ((s - seg_start) / len).clamp(0.0, 1.0) } else { 0.0 };
        out.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]);
        k += 1;
    }
    let last = polyline[polyline.len() - 1];
    if distance3(*out.last().unwrap_or(&last), last) > 1e-9 {
        out.push(last);
    }
    out
}

/// What `vln synth` wrote.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct SynthReport {
    pub captures: Vec<PathBuf>,
    pub episode_files: Vec<PathBuf>,
    pub lattice_nodes: usize,
    pub episodes: usize,
}

pub fn episodes_path(out: &Path, dataset: &str, split: &str) -> PathBuf {
    out.join(dataset).join(format!("{split}.mcap"))
}

pub fn capture_path(out: &Path, scene_id: &str, dataset: &str) -> PathBuf {
    out.join("scenes").join(capture_file_name(scene_id, dataset))
}

/// Which files `synthesize` writes. Scene geometry is generated either way: episodes need its
/// navigability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outputs {
    Both,
    Captures,
    Episodes,
}

/// Build everything the plan names under `out`.
/// Where `vln synth` writes a scene's GLB: `<dir>/<scene_id>.glb`, one per scene whatever
/// its profiles (the geometry is the same).
pub fn mesh_path(dir: &Path, scene_id: &str) -> PathBuf {
    dir.join(format!("{scene_id}.glb"))
}

/// The layout `build_scene` generates for a scene of the plan.
pub fn plan_layout(plan: &SynthPlan, scene_id: &str) -> SceneLayout {
    generate_layout(scene_id, derive_seed(plan.seed, scene_id), &plan.apartment.options())
}

/// Write every scene of the plan as a GLB under `dir` (geometry and rendered colours, see
/// `synth::mesh`), so `vln record` can be checked against the captures.
pub fn write_meshes(plan: &SynthPlan, dir: &Path) -> Result<Vec<PathBuf>, SynthError> {
    let scenes: BTreeSet<String> = plan.captures().into_iter().map(|(s, _)| s).collect();
    let mut out = Vec::new();
    for scene_id in scenes {
        let path = mesh_path(dir, &scene_id);
        super::mesh::write_glb(&render::RenderScene::new(&plan_layout(plan, &scene_id)), &path, 1)?;
        out.push(path);
    }
    Ok(out)
}

pub fn synthesize(plan: &SynthPlan, out: &Path, outputs: Outputs, on_scene: &dyn Fn(&str)) -> Result<SynthReport, SynthError> {
    let captures = outputs != Outputs::Episodes;
    let mut report = SynthReport::default();
    let mut built: BTreeMap<(String, String), BuiltScene> = BTreeMap::new();
    for (scene_id, dataset) in plan.captures() {
        let profile = SensorProfile::by_name(&dataset).unwrap_or_else(SensorProfile::r2r_ce);
        let scene = build_scene(plan, &scene_id, &profile)?;
        if captures {
            let path = capture_path(out, &scene_id, &dataset);
            write_capture(&scene, &path)?;
            report.captures.push(path);
        }
        report.lattice_nodes += scene.header.lattice.nodes.len();
        on_scene(&scene_id);
        built.insert((scene_id, dataset), scene);
    }
    if outputs == Outputs::Captures {
        return Ok(report);
    }
    let mut used = BTreeSet::new();
    let mut sets: BTreeMap<(String, String), EpisodeSet> = BTreeMap::new();
    for split in &plan.splits {
        let set = if let Some(from) = &split.from {
            let key = (from.clone(), split.split.clone());
            let source = sets.get(&key).ok_or_else(|| SynthError::NoSource { dataset: split.dataset.clone(), split: split.split.clone(), from: from.clone() })?;
            derive_split(plan, split, source)
        } else {
            let scenes: Vec<&BuiltScene> = split.scenes.iter().filter_map(|s| built.get(&(s.clone(), split.dataset.clone()))).collect();
            build_split(plan, split, &scenes, &mut used)?
        };
        let path = episodes_path(out, &split.dataset, &split.split);
        set.write(&path)?;
        report.episodes += set.episodes.len();
        report.episode_files.push(path);
        // Kept only while a later split derives from it.
        let key = (split.dataset.clone(), split.split.clone());
        if plan.splits.iter().any(|s| s.from.as_ref() == Some(&key.0) && s.split == key.1) {
            sets.insert(key, set);
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_length_points_keep_the_spacing_through_vertices_and_end_on_the_end() {
        // A 0.25 m leg is 7.5 steps of 1/30 m: the vertex falls between points, and a point
        // landing on a vertex within rounding is kept (no double gap).
        let path = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.25], [0.2, 0.0, 0.25], [0.2, 0.0, 1.0]];
        let step = 1.0 / 30.0;
        let out = at_arc_lengths(&path, step);
        let gaps: Vec<f64> = out.windows(2).map(|w| distance3(w[0], w[1])).collect();
        assert!(gaps.iter().all(|g| *g <= step + 1e-12), "{gaps:?}");
        assert_eq!((out[0], *out.last().unwrap()), (path[0], path[3]));
        assert_eq!(out.len(), (1.2f64 / step).ceil() as usize + 1);
    }
}

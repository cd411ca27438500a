//! `vln train-data views`: panoramas of the training scenes with what they show (object
//! class, colour and room per pixel, free space, ground-truth waypoints), for pretraining the
//! frozen encoders (docs/training.md, "Views").
//!
//! Images are served exactly as the replay serves them (reprojected from the capture's cube
//! maps); labels are traced by the synth renderer from the same eye, so the generator rebuilds
//! each scene from the plan and its capture must be the plan's (checked by the generator seed).

use super::tensors::{Shard, ShardError};
use crate::format::capture::SceneCapture;
use crate::format::cubemap::Channels;
use crate::format::validate::capture_for;
use crate::format::FormatError;
use crate::geometry::{distance_xz, heading_direction, heading_towards, wrap_angle, Point3};
use crate::nav::NavMap;
use crate::synth::generate::{generate_layout, CLASSES, PALETTE};
use crate::synth::layout::RoomKind;
use crate::synth::plan::{derive_seed, SynthPlan};
use crate::synth::render::RenderScene;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

pub const FORMAT: &str = "vln-views/1";
pub const VIEWS: usize = 12;
pub const LABEL_SIZE: u32 = 56;
pub const FREE_RAYS: usize = 16;
pub const MAX_FREE: f64 = 10.0;

#[derive(Debug, thiserror::Error)]
pub enum TrainDataError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error("{}: {reason}", path.display())]
    Plan { path: PathBuf, reason: String },
    #[error(transparent)]
    Eval(#[from] Box<crate::run::eval::EvalError>),
}

/// Which panoramas to write.
#[derive(Debug, Clone)]
pub struct ViewsOptions {
    /// Splits of the plan whose scenes to sample, as "dataset/split" (empty: every split).
    pub splits: Vec<String>,
    pub panoramas_per_scene: usize,
    pub per_shard: usize,
    pub seed: u64,
    /// Shard file names start with this.
    pub prefix: String,
}

/// One panorama, ready to be written.
struct Panorama {
    rgb: Vec<u8>,
    depth_mm: Vec<u16>,
    class: Vec<u8>,
    colour: Vec<u8>,
    room_map: Vec<u8>,
    free: Vec<f32>,
    wp: Vec<u8>,
    room: u8,
    profile: u8,
    scene: String,
    node: usize,
    heading: f64,
}

/// Free distance from `p` along `heading` on the map, in steps of a quarter cell.
pub fn free_distance(map: &NavMap, p: Point3, heading: f64, max: f64) -> f64 {
    let d = heading_direction(heading);
    let step = map.resolution * 0.25;
    let mut t = 0.0;
    while t < max {
        let q = t + step;
        if !map.is_navigable_xz(p[0] + d[0] * q, p[2] + d[2] * q) {
            return t;
        }
        t = q;
    }
    max
}

/// The 120 x 12 ground-truth waypoint grid (rows clockwise from `heading` in 3-degree bins,
/// columns 0.25 .. 3.0 m) from CWP's targets.
pub fn waypoint_grid(capture: &SceneCapture, map: &NavMap, here: Point3, heading: f64) -> Vec<u8> {
    use crate::agents::etpnav::waypoints::{DISTANCE_STEP, NUM_ANGLES, NUM_DISTANCES};
    let mut grid = vec![0u8; NUM_ANGLES * NUM_DISTANCES];
    for t in crate::run::waypoints::targets_on_map(capture, map, here, heading) {
        let q = [t[0], here[1], t[1]];
        let cw = (-wrap_angle(heading_towards(here, q) - heading)).rem_euclid(TAU);
        let row = ((cw / TAU * NUM_ANGLES as f64).round() as usize) % NUM_ANGLES;
        let col = ((distance_xz(here, q) / DISTANCE_STEP).round() as usize).saturating_sub(1).min(NUM_DISTANCES - 1);
        grid[row * NUM_DISTANCES + col] = 1;
    }
    grid
}

fn panorama(capture: &SceneCapture, scene: &RenderScene, node: usize, heading: f64, profile_code: u8, room: u8) -> Result<Panorama, FormatError> {
    let p = capture.profile().clone();
    let here = capture.header.lattice.nodes[node].position;
    let map = capture.navmap_at(here).ok_or_else(|| FormatError::bad(capture.path(), "navmap", "no navigability map"))?;
    let cube = capture.cube(node)?;
    let eye = [here[0], here[1] + p.sensor_height, here[2]];
    let hfov = p.hfov();
    let mut out = Panorama { rgb: Vec::new(), depth_mm: Vec::new(), class: Vec::new(), colour: Vec::new(), room_map: Vec::new(), free: Vec::new(), wp: waypoint_grid(capture, map, here, heading), room, profile: profile_code, scene: capture.scene_id().into(), node, heading };
    for k in 0..VIEWS {
        // view k looks k x 30 degrees clockwise of straight ahead
        let h = heading - k as f64 * TAU / VIEWS as f64;
        let rgb = capture.view_from_cube(&cube, h, Channels::Rgb);
        let depth = capture.view_from_cube(&cube, h, Channels::Depth);
        out.rgb.extend_from_slice(&rgb.rgb);
        out.depth_mm.extend(depth.depth.iter().map(|d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16));
        for l in scene.label_pinhole(eye, h, hfov, LABEL_SIZE, LABEL_SIZE) {
            out.class.push(l.class);
            out.colour.push(l.colour);
            out.room_map.push(l.room);
        }
        // left edge to right edge (headings grow to the left)
        for j in 0..FREE_RAYS {
            let off = hfov / 2.0 - hfov * (j as f64 + 0.5) / FREE_RAYS as f64;
            out.free.push(free_distance(map, here, h + off, MAX_FREE) as f32);
        }
    }
    Ok(out)
}

fn write_shard(path: &Path, pans: &[Panorama], rgb_hw: (u32, u32), depth_hw: (u32, u32)) -> Result<(), TrainDataError> {
    let n = pans.len();
    let mut s = Shard::new(FORMAT);
    let (rh, rw) = (rgb_hw.1 as usize, rgb_hw.0 as usize);
    let (dh, dw) = (depth_hw.1 as usize, depth_hw.0 as usize);
    let l = LABEL_SIZE as usize;
    s.put("rgb", &[n, VIEWS, rh, rw, 3], pans.iter().flat_map(|p| p.rgb.iter().copied()))?;
    s.put("depth", &[n, VIEWS, dh, dw], pans.iter().flat_map(|p| p.depth_mm.iter().copied()))?;
    s.put("class_map", &[n, VIEWS, l, l], pans.iter().flat_map(|p| p.class.iter().copied()))?;
    s.put("colour_map", &[n, VIEWS, l, l], pans.iter().flat_map(|p| p.colour.iter().copied()))?;
    s.put("room_map", &[n, VIEWS, l, l], pans.iter().flat_map(|p| p.room_map.iter().copied()))?;
    s.put("room", &[n], pans.iter().map(|p| p.room))?;
    s.put_f16("free", &[n, VIEWS, FREE_RAYS], pans.iter().flat_map(|p| p.free.iter().copied()))?;
    s.put("wp_target", &[n, 120, 12], pans.iter().flat_map(|p| p.wp.iter().copied()))?;
    s.put("profile", &[n], pans.iter().map(|p| p.profile))?;
    s.meta_json("classes", &CLASSES);
    s.meta_json("colours", &PALETTE.iter().map(|(n, _)| *n).collect::<Vec<_>>());
    s.meta_json("rooms", &RoomKind::ALL.iter().map(|k| k.phrase()).collect::<Vec<_>>());
    s.meta_json("scenes", &pans.iter().map(|p| p.scene.clone()).collect::<Vec<_>>());
    s.meta_json("nodes", &pans.iter().map(|p| p.node).collect::<Vec<_>>());
    s.meta_json("headings", &pans.iter().map(|p| p.heading).collect::<Vec<_>>());
    s.write(path)?;
    Ok(())
}

/// The (scene, dataset) captures of the plan's chosen splits.
pub fn plan_captures(plan: &SynthPlan, splits: &[String]) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for s in &plan.splits {
        if !splits.is_empty() && !splits.contains(&format!("{}/{}", s.dataset, s.split)) {
            continue;
        }
        for scene in &s.scenes {
            let k = (scene.clone(), s.dataset.clone());
            if !out.contains(&k) {
                out.push(k);
            }
        }
    }
    out
}

/// The plan's scene layout, checked against the capture it is said to have made.
pub fn scene_layout(plan: &SynthPlan, plan_path: &Path, capture: &SceneCapture) -> Result<crate::synth::layout::SceneLayout, TrainDataError> {
    let id = capture.scene_id();
    let seed = derive_seed(plan.seed, id);
    if capture.header.meta.generator.get("seed").and_then(|v| v.as_u64()) != Some(seed) {
        return Err(TrainDataError::Plan { path: plan_path.to_path_buf(), reason: format!("scene {id}: the capture {} was not generated by this plan (generator seed differs)", capture.path().display()) });
    }
    Ok(generate_layout(id, seed, &plan.apartment.options()))
}

/// Write the views shards; returns (shards, panoramas).
pub fn write_views(plan_path: &Path, scenes_dir: &Path, out: &Path, opts: &ViewsOptions) -> Result<(usize, usize), TrainDataError> {
    let plan = SynthPlan::load(plan_path).map_err(|e| TrainDataError::Plan { path: plan_path.to_path_buf(), reason: e.to_string() })?;
    let captures = plan_captures(&plan, &opts.splits);
    if captures.is_empty() {
        return Err(TrainDataError::Plan { path: plan_path.to_path_buf(), reason: format!("no split matches {:?}", opts.splits) });
    }
    let mut pending: Vec<Panorama> = Vec::new();
    let (mut shards, mut total) = (0, 0);
    let mut sizes = ((0, 0), (0, 0));
    for (scene_id, dataset) in &captures {
        let capture = SceneCapture::open(&capture_for(scenes_dir, scene_id, dataset))?;
        let layout = scene_layout(&plan, plan_path, &capture)?;
        let scene = RenderScene::new(&layout);
        let p = capture.profile();
        sizes = ((p.rgb_width, p.rgb_height), (p.depth_width, p.depth_height));
        let code = u8::from(dataset.starts_with("rxr"));
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(opts.seed, &format!("views/{scene_id}/{dataset}")));
        let picks: Vec<(usize, f64)> = (0..opts.panoramas_per_scene).map(|_| (rng.random_range(0..capture.node_count()), rng.random_range(0.0..TAU))).collect();
        let pans: Vec<Panorama> = picks
            .par_iter()
            .map(|&(node, heading)| {
                let q = capture.header.lattice.nodes[node].position;
                let room = layout.room_at(q[0], q[2]).and_then(|r| RoomKind::ALL.iter().position(|k| *k == r.kind)).map_or(255, |i| i as u8);
                panorama(&capture, &scene, node, heading, code, room)
            })
            .collect::<Result<_, _>>()?;
        total += pans.len();
        pending.extend(pans);
        while pending.len() >= opts.per_shard {
            let rest = pending.split_off(opts.per_shard);
            write_shard(&out.join(format!("{}-{shards:04}.safetensors", opts.prefix)), &pending, sizes.0, sizes.1)?;
            shards += 1;
            pending = rest;
        }
    }
    if !pending.is_empty() {
        write_shard(&out.join(format!("{}-{shards:04}.safetensors", opts.prefix)), &pending, sizes.0, sizes.1)?;
        shards += 1;
    }
    Ok((shards, total))
}

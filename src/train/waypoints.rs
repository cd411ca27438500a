//! `vln train-data waypoints`: the frozen encoders' features of panoramas at random lattice
//! nodes and headings of a plan's scenes, with the ground-truth waypoints (docs/training.md,
//! "Waypoints"). Features come through the replay and ONNX Runtime exactly as at evaluation.

use super::tensors::Shard;
use super::views::{plan_captures, waypoint_grid, TrainDataError};
use crate::agents::perception::{contracts as enc, ModelDir, Panorama, ViewInput};
use crate::agents::BuildContext;
use crate::env::ReplayEnv;
use crate::format::capture::SceneCapture;
use crate::format::episodes::{Episode, EpisodeInfo, Goal, Instruction};
use crate::format::validate::capture_for;
use crate::geometry::heading_to_quaternion;
use crate::models::FeatureCache;
use crate::synth::plan::{derive_seed, SynthPlan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

pub const FORMAT: &str = "vln-waypoints/1";

#[derive(Debug, Clone)]
pub struct WaypointsOptions {
    pub models: PathBuf,
    pub splits: Vec<String>,
    pub per_scene: usize,
    pub per_shard: usize,
    pub seed: u64,
    pub prefix: String,
    pub threads: usize,
}

struct Sample {
    depth: Vec<f32>,
    dino: Vec<f32>,
    wp: Vec<u8>,
    profile: u8,
}

/// An episode that only places the agent (the replay needs one to reset).
fn placement(scene: &str, p: crate::geometry::Point3, heading: f64) -> Episode {
    Episode {
        episode_id: "placement".into(),
        trajectory_id: "placement".into(),
        scene_id: scene.into(),
        start_position: p,
        start_rotation: heading_to_quaternion(heading),
        goals: vec![Goal { position: p, radius: 3.0 }],
        reference_path: vec![p],
        locations: vec![p],
        info: EpisodeInfo { geodesic_distance: 0.0 },
        instruction: Instruction { instruction_text: String::new(), instruction_id: String::new(), language: "en-US".into(), ..Default::default() },
        landmarks: Vec::new(),
        ..Default::default()
    }
}

/// Write the waypoint shards; returns (shards, panoramas).
pub fn write_waypoints(plan_path: &Path, scenes_dir: &Path, out: &Path, opts: &WaypointsOptions) -> Result<(usize, usize), TrainDataError> {
    let plan = SynthPlan::load(plan_path).map_err(|e| TrainDataError::Plan { path: plan_path.to_path_buf(), reason: e.to_string() })?;
    let ctx = BuildContext::new(opts.threads, opts.seed);
    let agent_err = |e: crate::agents::AgentError| TrainDataError::Plan { path: opts.models.clone(), reason: e.to_string() };
    let md = ModelDir::open(&opts.models, &ctx).map_err(agent_err)?;
    let depth = md.encoder("depth_encoder", &enc::DEPTH_ENCODER, ViewInput::Depth).map_err(agent_err)?;
    let dino = md.encoder("dinov2", &enc::DINOV2, ViewInput::ImagenetRgb).map_err(agent_err)?;
    // Every view is new: caching would only hold memory.
    let cache = FeatureCache::new(false);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads.max(1)).build().map_err(|e| TrainDataError::Plan { path: out.to_path_buf(), reason: e.to_string() })?;
    let (mut shards, mut total) = (0, 0);
    let mut pending: Vec<Sample> = Vec::new();
    let flush = |pending: &mut Vec<Sample>, shards: &mut usize| -> Result<(), TrainDataError> {
        let n = pending.len();
        let mut s = Shard::new(FORMAT);
        s.put_f16("depth_features", &[n, 12, 128, 4, 4], pending.iter().flat_map(|p| p.depth.iter().copied()))?;
        s.put_f16("rgb_dino", &[n, 12, 768], pending.iter().flat_map(|p| p.dino.iter().copied()))?;
        s.put("wp_target", &[n, 120, 12], pending.iter().flat_map(|p| p.wp.iter().copied()))?;
        s.put("profile", &[n], pending.iter().map(|p| p.profile))?;
        s.write(&out.join(format!("{}-{:04}.safetensors", opts.prefix, *shards)))?;
        *shards += 1;
        pending.clear();
        Ok(())
    };
    for (scene_id, dataset) in plan_captures(&plan, &opts.splits) {
        let capture = SceneCapture::open(&capture_for(scenes_dir, &scene_id, &dataset))?;
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(opts.seed, &format!("waypoints/{scene_id}/{dataset}")));
        let picks: Vec<(usize, f64)> = (0..opts.per_scene).map(|_| (rng.random_range(0..capture.node_count()), rng.random_range(0.0..TAU))).collect();
        let code = u8::from(dataset.starts_with("rxr"));
        let samples: Vec<Sample> = pool.install(|| {
            picks
                .par_iter()
                .map(|&(node, heading)| {
                    let p = capture.header.lattice.nodes[node].position;
                    let ep = placement(&scene_id, p, heading);
                    let mut env = ReplayEnv::reset(&capture, &ep, usize::MAX).map_err(|e| TrainDataError::Plan { path: capture.path().to_path_buf(), reason: e.to_string() })?;
                    let mut pano = Panorama::new(&mut env, 1.0).map_err(agent_err)?;
                    let d = pano.features(&env, &depth, &cache).map_err(agent_err)?;
                    let r = pano.features(&env, &dino, &cache).map_err(agent_err)?;
                    let map = env.map();
                    Ok(Sample {
                        depth: d.iter().flat_map(|f| f.as_f32().unwrap_or(&[]).to_vec()).collect(),
                        dino: r.iter().flat_map(|f| f.as_f32().unwrap_or(&[]).to_vec()).collect(),
                        wp: waypoint_grid(&capture, map, p, pano.heading),
                        profile: code,
                    })
                })
                .collect::<Result<_, TrainDataError>>()
        })?;
        total += samples.len();
        pending.extend(samples);
        while pending.len() >= opts.per_shard.max(1) {
            let rest = pending.split_off(opts.per_shard.max(1));
            flush(&mut pending, &mut shards)?;
            pending = rest;
        }
    }
    if !pending.is_empty() {
        flush(&mut pending, &mut shards)?;
    }
    Ok((shards, total))
}

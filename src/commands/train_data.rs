use super::ExitStatus;
use crate::cli::TrainDataCommand;
use super::UsageError;
use vln::train::steps::{write_steps, Policy, StepsOptions};
use vln::train::views::{write_views, ViewsOptions};
use vln::train::waypoints::{write_waypoints, WaypointsOptions};

pub fn train_data(cmd: TrainDataCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        TrainDataCommand::Views { plan, scenes, splits, per_scene, per_shard, seed, prefix, out, threads } => {
            super::init_threads(threads)?;
            let start = std::time::Instant::now();
            let (shards, panoramas) = write_views(&plan, &scenes, &out, &ViewsOptions { splits, panoramas_per_scene: per_scene, per_shard: per_shard.max(1), seed, prefix })?;
            outln!("train-data views: {panoramas} panoramas in {shards} shards under {} in {:.1} s", out.display(), start.elapsed().as_secs_f64());
        }
        TrainDataCommand::Waypoints { plan, scenes, models, splits, per_scene, per_shard, seed, prefix, out, threads } => {
            let threads = super::init_threads(threads)?;
            let start = std::time::Instant::now();
            let (shards, n) = write_waypoints(&plan, &scenes, &out, &WaypointsOptions { models, splits, per_scene, per_shard, seed, prefix, threads })?;
            outln!("train-data waypoints: {n} panoramas in {shards} shards under {} in {:.1} s", out.display(), start.elapsed().as_secs_f64());
        }
        TrainDataCommand::Steps { episodes, scenes, models, policy, beta, limit, sample, per_shard, seed, stop_distance, waypoint_features, prefix, out, threads } => {
            let threads = super::init_threads(threads)?;
            let policy = match policy.as_str() {
                "oracle" => Policy::Oracle,
                "dagger" if (0.0..=1.0).contains(&beta) => Policy::Dagger { beta },
                "dagger" => return Err(UsageError(format!("--beta {beta}: must be in [0, 1]")).into()),
                other => return Err(UsageError(format!("--policy `{other}`: expected oracle or dagger")).into()),
            };
            let start = std::time::Instant::now();
            let opts = StepsOptions { models, policy, limit, sample, per_shard, prefix, seed, threads, stop_distance, waypoint_features };
            let (shards, eps, steps) = write_steps(&episodes, scenes.as_deref(), &out, &opts)?;
            outln!("train-data steps: {eps} episodes, {steps} planning steps in {shards} shards under {} in {:.1} s", out.display(), start.elapsed().as_secs_f64());
        }
    }
    Ok(ExitStatus::Success)
}

//! Robo-VLN: the velocity action space end to end on the bundled robo-vln splits, the split's
//! synthesis from R2R-CE's, and the errors of a discrete agent or controller on it.

use crate::support::*;
use std::path::PathBuf;
use vln::agents::control::{geodesic::GeodesicFollower, velocity::VelocityOracle, Controller};
use vln::agents::EpisodeContext;
use vln::env::ReplayEnv;
use vln::format::capture::SceneCapture;
use vln::format::episodes::EpisodeSet;
use vln::format::validate::capture_for;
use vln::nav::geodesic::DistanceField;

fn robo_vln(split: &str) -> PathBuf {
    repo_root().join(format!("episodes/robo-vln/{split}.mcap"))
}

#[test]
fn oracle_reaches_the_goal_with_velocity_commands_on_robo_vln_val_seen() {
    let t = tempfile::tempdir().unwrap();
    let cfg = write_eval_config(t.path(), "oracle_robovln", &[robo_vln("val_seen")], "name = \"oracle\"", "[metrics]\nmax_steps = 1000\n");
    let (_, recs) = eval_run(&cfg, &[]);
    assert_eq!(recs.len(), 50);
    let sr = recs.iter().map(|r| r.metrics.as_ref().expect("scored").sr).sum::<f64>() / recs.len() as f64;
    assert!(sr >= 0.95, "SR {sr}");
    for r in &recs {
        // Velocity episodes record their commands, a heading and a position per step.
        let steps = r.metrics.as_ref().unwrap().steps as usize;
        assert!(r.actions.is_empty() && r.velocity_commands.len() == steps, "episode {}", r.episode_id);
        assert_eq!((r.trajectory.len(), r.headings.len()), (steps + 1, steps + 1));
        assert!(r.velocity_commands.iter().flatten().all(|c| (-1.0..=1.0).contains(c)));
        // The last command is habitat's STOP: zero speed (linear -1 on [0, 1] m/s) and no turn.
        assert_eq!(r.velocity_commands.last(), Some(&[-1.0, 0.0]));
    }
}

#[test]
fn robo_vln_splits_are_r2r_ce_episodes_with_the_velocity_action_space() {
    for split in ["val_seen", "val_unseen"] {
        let robo = EpisodeSet::read(&robo_vln(split)).unwrap();
        let r2r = EpisodeSet::read(&repo_root().join(format!("episodes/r2r-ce/{split}.mcap"))).unwrap();
        assert_eq!(robo.episodes.len(), r2r.episodes.len());
        for (a, b) in robo.episodes.iter().zip(&r2r.episodes) {
            // Robo-VLN's episodes are R2R's paths; only the dense ground truth is resampled,
            // along the same path, at one full-speed velocity step (1 m/s * 1/30 s).
            let mut same = a.clone();
            same.locations = b.locations.clone();
            assert_eq!(&same, b, "{split} episode {}", a.episode_id);
            assert_eq!((a.locations.first(), a.locations.last()), (b.locations.first(), b.locations.last()));
            let gaps: Vec<f64> = a.locations.windows(2).map(|w| vln::geometry::distance3(w[0], w[1])).collect();
            assert!(gaps.iter().all(|g| *g <= 1.0 / 30.0 + 1e-9), "{split} episode {}: spacing", a.episode_id);
            assert!(a.locations.len() > 5 * b.locations.len(), "{split} episode {}: dense", a.episode_id);
        }
        assert_eq!((robo.info.dataset.as_str(), robo.info.profile.name.as_str()), ("robo-vln", "r2r-ce"));
        assert_eq!(robo.info.action_space, vln::env::ActionSpace::Velocity(vln::env::VelocityControl::robo_vln()));
        assert!(r2r.info.action_space.is_discrete());
    }
}

#[test]
fn synth_rebuilds_every_bundled_episodes_file_byte_for_byte() {
    let out = tempfile::tempdir().unwrap();
    let plan = repo_root().join("configs/synth.toml");
    vln_ok(&["synth", "--plan", plan.to_str().unwrap(), "--out", out.path().to_str().unwrap(), "--episodes-only"]);
    assert!(!out.path().join("scenes").exists(), "no captures written");
    for rel in ["r2r-ce/train", "r2r-ce/val_seen", "r2r-ce/val_unseen", "rxr-ce/val_unseen", "robo-vln/val_seen", "robo-vln/val_unseen"] {
        let rel = format!("{rel}.mcap");
        assert!(std::fs::read(repo_root().join("episodes").join(&rel)).unwrap() == std::fs::read(out.path().join(&rel)).unwrap(), "{rel} differs from the committed file");
    }
}

#[test]
fn a_discrete_agent_on_velocity_episodes_is_an_error_naming_the_dataset_and_action_space() {
    let t = tempfile::tempdir().unwrap();
    for agent in ["random", "forward"] {
        let cfg = write_eval_config(t.path(), agent, &[robo_vln("val_seen")], &format!("name = \"{agent}\""), "");
        let (code, out, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--limit", "1"]);
        assert_ne!(code, 0, "{out}");
        assert!(err.contains(&format!("agent `{agent}`")) && err.contains("robo-vln") && err.contains("velocity"), "{err}");
    }
}

#[test]
fn controllers_check_the_action_space_before_acting() {
    let set = EpisodeSet::read(&robo_vln("val_seen")).unwrap();
    let ep = &set.episodes[0];
    let capture = SceneCapture::open(&capture_for(&repo_root().join("episodes/scenes"), &ep.scene_id, &set.info.profile.name)).unwrap();
    let goal = ep.goal().unwrap().position;
    let field = DistanceField::from_goal(capture.navmap_at(goal).unwrap(), goal).unwrap();
    let ctx = EpisodeContext { episode: ep, goal_field: &field, seed: 0 };
    let mut env = ReplayEnv::reset_in(&capture, ep, 1000, "robo-vln", set.info.action_space).unwrap();
    let e = GeodesicFollower::default().start(&env, &ctx).err().expect("the discrete geodesic controller refuses").to_string();
    assert!(e.contains("geodesic") && e.contains("robo-vln") && e.contains("velocity"), "{e}");
    // A discrete step is not silently taken either: the episode ends and says why.
    let mut probe = ReplayEnv::reset_in(&capture, ep, 1000, "robo-vln", set.info.action_space).unwrap();
    probe.step(vln::env::Action::MoveForward);
    assert!(probe.is_done() && probe.misuse().is_some() && probe.steps() == 0);
    // The velocity oracle controller takes the episode to its goal.
    let mut c = VelocityOracle::default().start(&env, &ctx).unwrap();
    c.go_to(&mut env, goal).unwrap();
    assert!(field.distance(env.pose().position) <= 0.25, "reached: {}", field.distance(env.pose().position));
    assert!(env.steps() > 0 && env.velocity_commands().len() == env.steps());
    // And the velocity controller refuses a discrete episode.
    let r2r = EpisodeSet::read(&repo_root().join("episodes/r2r-ce/val_seen.mcap")).unwrap();
    let discrete = ReplayEnv::reset_in(&capture, &r2r.episodes[0], 500, "r2r-ce", r2r.info.action_space).unwrap();
    let e = VelocityOracle::default().start(&discrete, &ctx).err().expect("refused").to_string();
    assert!(e.contains("velocity-oracle") && e.contains("r2r-ce") && e.contains("discrete"), "{e}");
}

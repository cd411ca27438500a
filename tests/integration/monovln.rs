//! monoVLN end to end on the tiny data: the model pipeline with the tiny stand-ins (the same
//! results at 1 and 2 threads, a field that grows, IPC off), oracle waypoints and planner
//! reaching the goal on both datasets, Table 5's full turns counted as steps, and a
//! panorama-only module refused with the monocular camera.

use crate::support::*;
use std::path::{Path, PathBuf};

fn models(size: &str) -> PathBuf {
    let d = test_models().join(size);
    for f in ["mobilesam_image", "mono_bev_waypoint", "mono_view_encoder", "mono_view_encoder_plain"] {
        assert!(d.join(format!("{f}.onnx")).is_file(), "{} lacks {f}.onnx", d.display());
    }
    d
}

fn config(dir: &Path, name: &str, files: &[PathBuf], agent_lines: &str) -> PathBuf {
    write_eval_config(dir, name, files, agent_lines, "")
}

fn r2r() -> Vec<PathBuf> {
    vec![tiny_data().join("r2r-ce/val_unseen.mcap")]
}

#[test]
fn model_pipeline_grows_its_field_and_ignores_the_thread_count() {
    let t = tempfile::tempdir().unwrap();
    for ipc in [true, false] {
        let a = format!("name = \"monovln\"\nmodels = \"{}\"\nipc = {ipc}\nmax_traj_len = 3", models("tiny").display());
        let cfg = config(t.path(), &format!("mono_ipc_{ipc}"), &r2r(), &a);
        let one = eval_run(&cfg, &["--threads", "1", "--limit", "2"]).1;
        let two = eval_run(&cfg, &["--threads", "2", "--limit", "2"]).1;
        assert!(!one.is_empty());
        assert_eq!(one, two, "ipc {ipc}: results depend on the thread count");
        for r in &one {
            let steps = r.agent["steps"].as_array().expect("trace steps");
            assert!(!steps.is_empty() && steps.len() <= 3);
            let field = &r.agent["field"];
            // the initial turn alone observes 12 views
            assert!(field["observations"].as_u64().unwrap() >= 12, "{field}");
            assert!(field["points"].as_u64().unwrap() > 0 && field["bytes"].as_u64().unwrap() > 0, "{field}");
            // points grow step by step
            let pts: Vec<u64> = steps.iter().map(|s| s["field_points"].as_u64().unwrap()).collect();
            assert!(pts.windows(2).all(|w| w[0] <= w[1]), "{pts:?}");
            // the initial turn's actions are the episode's too
            let turn = r.agent["perception_actions"].as_u64().unwrap();
            assert!(turn >= 12, "a 360-degree turn in 15- or 30-degree steps: {turn}");
            let acted: u64 = steps.iter().map(|s| s["actions"].as_u64().unwrap()).sum();
            assert!(acted >= turn, "{acted} < {turn}");
        }
    }
}

#[test]
fn oracle_waypoints_and_planner_reach_the_goal_on_both_datasets() {
    let t = tempfile::tempdir().unwrap();
    for (name, files) in [("r2r", r2r()), ("rxr", vec![tiny_data().join("rxr-ce/val_unseen.mcap")])] {
        let a = "name = \"monovln\"\nwaypoints = \"oracle\"\nplanner = \"oracle\"\nactive_perception = \"none\"\ninitial_rotation = false\nbuild_field = false";
        let cfg = config(t.path(), &format!("oracle_{name}"), &files, a);
        let recs = eval_run(&cfg, &[]).1;
        let sr = recs.iter().filter(|r| r.metrics.as_ref().is_some_and(|m| m.sr > 0.5)).count() as f64 / recs.len() as f64;
        assert!(sr >= 0.95, "{name}: SR {sr} on {} episodes", recs.len());
        assert!(recs.iter().all(|r| r.agent["field"].is_null()));
    }
}

#[test]
fn full_turns_at_every_step_are_counted_as_steps() {
    let t = tempfile::tempdir().unwrap();
    let base = format!("name = \"monovln\"\nmodels = \"{}\"\nplanner = \"oracle\"\nwaypoints = \"oracle\"\nbuild_field = true\ninitial_rotation = false\nmax_traj_len = 3", models("tiny").display());
    let none = eval_run(&config(t.path(), "none", &r2r(), &format!("{base}\nactive_perception = \"none\"")), &["--limit", "2"]).1;
    let full = eval_run(&config(t.path(), "full", &r2r(), &format!("{base}\nactive_perception = \"rotate-360\"")), &["--limit", "2"]).1;
    for (a, b) in none.iter().zip(&full) {
        assert_eq!(a.agent["perception_actions"], 0);
        let turns = b.agent["perception_actions"].as_u64().unwrap();
        let steps = b.agent["steps"].as_array().unwrap().len() as u64;
        assert!(turns >= 12 * steps, "{turns} turning actions for {steps} full turns");
        // 12 views per full turn (11 new ones and the forward view)
        assert_eq!(b.agent["field"]["observations"].as_u64().unwrap(), 12 * steps);
    }
}

#[test]
fn a_panorama_only_module_with_the_monocular_camera_is_refused_naming_both() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("name = \"monovln\"\nmodels = \"{}\"\nwaypoints = \"panorama\"", models("tiny").display());
    let cfg = config(t.path(), "pano_wp", &r2r(), &a);
    let (code, out, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("waypoints = \"panorama\"") && err.contains("observation = \"monocular\""), "{err}");
    assert!(!out.contains("results in"), "a run started: {out}");
    // with the panoramic camera the same module runs
    let cfg = config(t.path(), "pano_ok", &r2r(), &format!("{a}\nobservation = \"panorama\"\nplanner = \"oracle\"\nbuild_field = true\nmax_traj_len = 2"));
    let recs = eval_run(&cfg, &["--limit", "1"]).1;
    assert_eq!(recs[0].agent["waypoints"], "panorama");
    assert_eq!(recs[0].agent["field"]["observations"].as_u64().unwrap() % 12, 0);
}

#[test]
fn real_views_need_the_panoramic_camera_and_change_what_the_planner_sees() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("name = \"monovln\"\nmodels = \"{}\"\nviews = \"real\"\nmax_traj_len = 2", models("tiny").display());
    let (code, out, err) = vln(&["eval", "--config", config(t.path(), "real_mono", &r2r(), &a).to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("views = \"real\"") && err.contains("observation = \"monocular\""), "{err}");
    assert!(!out.contains("results in"), "a run started: {out}");
    // the panorama gap's two sides: the same camera, field and models; only the planner's views differ
    let pano = format!("name = \"monovln\"\nmodels = \"{}\"\nobservation = \"panorama\"\nwaypoints = \"oracle\"\nmax_traj_len = 2", models("tiny").display());
    let rendered = eval_run(&config(t.path(), "rendered", &r2r(), &pano), &["--limit", "2"]).1;
    let cfg = config(t.path(), "real", &r2r(), &format!("{pano}\nviews = \"real\""));
    let real = eval_run(&cfg, &["--limit", "2", "--threads", "1"]).1;
    assert_eq!(real, eval_run(&cfg, &["--limit", "2", "--threads", "2"]).1, "real views depend on the thread count");
    let entropies = |recs: &[vln::results::EpisodeRecord]| -> Vec<f64> { recs.iter().flat_map(|r| r.agent["steps"].as_array().unwrap().iter().map(|s| s["entropy"].as_f64().unwrap())).collect() };
    let (a, b) = (entropies(&rendered), entropies(&real));
    assert!(!a.is_empty() && !b.is_empty());
    assert_ne!(a, b, "the planner saw the same views with views = \"real\" as rendered");
    // the field still grows from the panoramic camera's 12 views per step
    assert_eq!(real[0].agent["field"]["observations"].as_u64().unwrap() % 12, 0);
}

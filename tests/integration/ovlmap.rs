//! OVL-MAP end to end on the tiny data: the model pipeline with tiny and synthetic stand-ins
//! (deterministic at any thread count), oracle sub-goals with every discrete executor, the
//! Table III variant without a map, and a map too large refused before the run.

use crate::support::*;
use std::path::{Path, PathBuf};

fn models(size: &str) -> PathBuf {
    let d = test_models().join(size);
    assert!(d.join("lseg_image.onnx").is_file() && d.join("pointgoal_policy.onnx").is_file(), "{} lacks the OVL-MAP models", d.display());
    d
}

fn config(dir: &Path, name: &str, agent_lines: &str) -> PathBuf {
    write_eval_config(dir, name, &[tiny_data().join("r2r-ce/val_unseen.mcap")], agent_lines, "")
}

fn summary(out: &str) -> serde_json::Value {
    let dir = PathBuf::from(out.rsplit("results in ").next().unwrap().trim());
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn model_pipeline_runs_builds_its_map_and_ignores_the_thread_count() {
    let t = tempfile::tempdir().unwrap();
    for size in ["tiny", "synthetic"] {
        let a = format!("name = \"ovl-map\"\nmodels = \"{}\"\nmax_planning_steps = 6", models(size).display());
        let cfg = config(t.path(), &format!("ovl_{size}"), &a);
        let one = eval_run(&cfg, &["--threads", "1"]).1;
        let two = eval_run(&cfg, &["--threads", "2"]).1;
        assert!(!one.is_empty());
        assert_eq!(one, two, "{size}: results depend on the thread count");
        for r in &one {
            let steps = r.agent["steps"].as_array().expect("trace steps");
            assert!(!steps.is_empty() && steps.len() <= 6, "{size}");
            let map = &r.agent["map"];
            assert_eq!(map["kind"], "grid", "{size}: {map}");
            assert!(map["summary"]["observed_cells"].as_u64().unwrap() > 0, "{size}: the map saw nothing: {map}");
            assert!(map["memory_bytes"].as_u64().unwrap() > 0);
        }
    }
}

#[test]
fn oracle_subgoals_reach_the_goal_with_every_discrete_executor() {
    let t = tempfile::tempdir().unwrap();
    let syn = models("synthetic");
    for executor in ["pointgoal", "rotate-forward", "geodesic"] {
        let map = if executor == "pointgoal" { "open-vocabulary" } else { "none" };
        let a = format!("name = \"ovl-map\"\nmodels = \"{}\"\nwaypoints = \"oracle\"\nexecutor = \"{executor}\"\nmap = \"{map}\"", syn.display());
        let cfg = config(t.path(), &format!("oracle_{executor}"), &a);
        let recs = eval_run(&cfg, &[]).1;
        let sr = recs.iter().filter(|r| r.metrics.as_ref().is_some_and(|m| m.sr > 0.5)).count() as f64 / recs.len() as f64;
        assert!(sr >= 0.95, "{executor}: SR {sr} on {} episodes", recs.len());
    }
}

#[test]
fn table3_rgbd_variant_builds_no_map() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("name = \"ovl-map\"\nmodels = \"{}\"\nwaypoint_model = \"ovl_waypoint_rgbd\"\nmax_planning_steps = 3", models("tiny").display());
    let cfg = config(t.path(), "rgbd", &a);
    let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--limit", "2"]);
    let s = summary(&out);
    assert!(s["agent_stats"]["map"].is_null(), "{}", s["agent_stats"]);
}

#[test]
fn a_map_too_large_is_refused_before_the_run_with_the_bytes_it_needs() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("name = \"ovl-map\"\nmodels = \"{}\"\nmap_size = 200.0\nmap_resolution = 0.005", models("tiny").display());
    let cfg = config(t.path(), "huge", &a);
    let (code, out, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains(&format!("{}: [agent]", cfg.display())) && err.contains("map_memory_limit_mb") && err.contains("GiB"), "{err}");
    assert!(!out.contains("results in"), "a run started: {out}");
    // an option OVL-MAP lacks names the agent
    let cfg = config(t.path(), "typo", &format!("name = \"ovl-map\"\nmodels = \"{}\"\nmap_sise = 15.0", models("tiny").display()));
    let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("map_sise") && err.contains("agent `ovl-map` has no such option"), "{err}");
}

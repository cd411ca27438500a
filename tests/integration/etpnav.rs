//! The ETPNav pipeline end to end on the tiny dataset: oracle stages reach the goal, the tiny
//! models run, results do not depend on threads or the feature cache, and bad models are
//! errors that name the model.

use crate::support::*;
use std::path::{Path, PathBuf};
use vln::results::EpisodeRecord;

/// An eval config for the tiny data with `[agent] name = "etpnav"` plus `agent_options`.
fn config(dir: &Path, name: &str, agent_options: &str) -> PathBuf {
    write_eval_config(dir, name, &tiny_files(), &format!("name = \"etpnav\"\n{agent_options}"), "")
}

fn eval(cfg: &Path, extra: &[&str]) -> (PathBuf, Vec<EpisodeRecord>) {
    eval_run(cfg, extra)
}

/// tiny models (and the broken ones), built once per test process under target/.
fn models() -> &'static Path {
    crate::support::test_models()
}

#[test]
fn oracle_stages_reach_the_goal() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval(&config(t.path(), "etp_oracle", "waypoints = \"oracle\"\nplanner = \"oracle\""), &[]);
    assert_eq!(recs.len(), 14);
    let r2r: Vec<&EpisodeRecord> = recs.iter().filter(|r| r.dataset == "r2r-ce").collect();
    let sr = |v: &[&EpisodeRecord]| v.iter().filter(|r| r.metrics.as_ref().is_some_and(|m| m.sr > 0.5)).count() as f64 / v.len() as f64;
    assert!(sr(&r2r) >= 0.95, "R2R-CE oracle SR {}", sr(&r2r));
    let all: Vec<&EpisodeRecord> = recs.iter().collect();
    assert!(sr(&all) >= 0.95, "oracle SR {}", sr(&all));
    // every episode carries its trace: the graph at each planning step and the chosen goal
    for r in &recs {
        let steps = r.agent["steps"].as_array().expect("trace steps");
        assert!(!steps.is_empty());
        let last = steps.last().unwrap();
        assert!(last["goal"]["kind"].is_string() && last["nodes"].is_array() && last["ghosts"].is_array() && last["edges"].is_array());
        assert_eq!(r.agent["waypoints"], "oracle");
    }
    // no model ran: the summary still has the stage timings and the cache figures
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(s["agent_stats"]["timings"]["planning_steps"].as_u64().unwrap() >= 14);
    assert!(s["agent_stats"]["feature_cache"]["hit_rate"].is_number());
}

#[test]
fn tiny_models_run_and_are_deterministic_across_threads_and_cache() {
    let m = models();
    let tiny = m.join("tiny");
    let t = tempfile::tempdir().unwrap();
    let opts = format!("models = \"{}\"", tiny.display());
    let (dir, one) = eval(&config(t.path(), "etp_tiny", &opts), &["--threads", "1"]);
    let (_, two) = eval(&config(t.path(), "etp_tiny2", &opts), &["--threads", "2"]);
    let (_, nocache) = eval(&config(t.path(), "etp_nocache", &format!("{opts}\ncache = false")), &["--threads", "2"]);
    assert_eq!(one.len(), 14);
    for (a, (b, c)) in one.iter().zip(two.iter().zip(&nocache)) {
        assert_eq!(a.actions, b.actions, "episode {} differs between 1 and 2 threads", a.episode_id);
        assert_eq!(a.trajectory, b.trajectory);
        assert_eq!(a.agent, b.agent);
        assert_eq!(a.actions, c.actions, "episode {} differs with the cache off", a.episode_id);
        assert_eq!(a.agent, c.agent);
    }
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let st = &s["agent_stats"];
    assert_eq!(st["planner"], "model");
    assert!(st["feature_cache"]["misses"].as_u64().unwrap() > 0);
    for k in ["encoders", "waypoint_prediction", "map_update", "planner", "control", "panorama_encoder", "text_encoder"] {
        assert!(st["timings"]["seconds_per_planning_step"][k].as_f64().unwrap() >= 0.0, "{k}");
    }
    // the mixed settings run too
    for (name, o) in [("etp_wo", "waypoints = \"oracle\""), ("etp_po", "planner = \"oracle\"")] {
        let (_, recs) = eval(&config(t.path(), name, &format!("{opts}\n{o}")), &["--limit", "2"]);
        assert_eq!(recs.len(), 4);
    }
}

#[test]
fn bad_models_and_options_are_errors_that_name_them() {
    let t = tempfile::tempdir().unwrap();
    let (code, _, err) = vln(&["eval", "--config", config(t.path(), "etp_badopt", "plannr = \"model\"").to_str().unwrap(), "-q"]);
    assert_ne!(code, 0);
    assert!(err.contains("plannr"), "{err}");
    let (code, _, err) = vln(&["eval", "--config", config(t.path(), "etp_badval", "waypoints = \"magic\"").to_str().unwrap(), "-q"]);
    assert_ne!(code, 0);
    assert!(err.contains("waypoints") && err.contains("magic"), "{err}");
    let m = models();
    // a NaN-producing image encoder and a depth encoder of the wrong shape, in a copy of tiny
    for (broken, target, want) in [("nan_output", "clip_image", "NaN"), ("wrong_shape", "depth_encoder", "depth")] {
        let dir = t.path().join(format!("models_{broken}"));
        copy_dir(&m.join("tiny"), &dir);
        std::fs::copy(m.join("broken").join(format!("{broken}.onnx")), dir.join(format!("{target}.onnx"))).unwrap();
        let cfg = config(t.path(), &format!("etp_{broken}"), &format!("models = \"{}\"", dir.display()));
        let (code, out, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--limit", "1"]);
        assert_ne!(code, 0, "{broken}: {out}");
        assert!(err.contains(&format!("{target}.onnx")) && err.contains(want), "{broken}: {err}");
    }
}

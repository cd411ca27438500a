//! SMART end to end on the tiny data: oracle matching reaches the goal over the memory graph,
//! the CLIP pipeline is the same at any thread count and a resumed run reuses the scene's
//! exploration from the run folder, a scene too small to explore is a recorded per-episode
//! error, ART parameters outside [0, 1] are config errors, and `vln table` reads the graph
//! statistics into Table 1.

use crate::support::*;
use std::path::{Path, PathBuf};

fn models(size: &str) -> PathBuf {
    let d = test_models().join(size);
    assert!(d.join("clip_image.onnx").is_file() && d.join("pointgoal_policy.onnx").is_file(), "{} lacks SMART's models", d.display());
    d
}

fn config(dir: &Path, name: &str, agent_lines: &str) -> PathBuf {
    write_eval_config(dir, name, &[tiny_data().join("r2r-ce/val_unseen.mcap")], &format!("name = \"smart\"\n{agent_lines}"), "")
}

fn success_rate(recs: &[vln::results::EpisodeRecord]) -> f64 {
    recs.iter().filter(|r| r.metrics.as_ref().is_some_and(|m| m.sr > 0.5)).count() as f64 / recs.len().max(1) as f64
}

#[test]
fn oracle_matching_over_the_memory_graph_reaches_the_goal() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("models = \"{}\"\nmatching = \"oracle\"\ncontroller = \"geodesic\"", models("synthetic").display());
    let (dir, recs) = eval_run(&config(t.path(), "oracle", &a), &[]);
    assert!(!recs.is_empty());
    assert!(success_rate(&recs) >= 0.95, "SR {} on {} episodes", success_rate(&recs), recs.len());
    for r in &recs {
        let a = &r.agent;
        assert!(a["error"].is_null(), "{a}");
        assert_eq!(a["exploration_steps"], 500, "the paper's exploration budget is spent: {a}");
        // Navigation only: the episode's own steps, never the exploration's.
        assert_eq!(a["navigation_steps"].as_u64().unwrap() as usize, r.actions.len());
        assert!(a["memory_nodes"].as_u64().unwrap() > 1 && a["memory_edges"].as_u64().unwrap() > 0, "{a}");
        assert_eq!(a["matches"].as_array().unwrap().last().unwrap()["landmark"], "goal");
    }
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let g = &s["agent_stats"]["paper_metrics"];
    assert!(g["nodes_total"].as_f64().unwrap() > 1.0 && g["edge_length"].as_f64().unwrap() > 0.0, "{g}");
    // Table 1 reads the agent's graph statistics instead of dashes.
    let table = vln_ok(&["table", "--run", dir.to_str().unwrap(), "--paper", "smart", "--table", "1"]);
    let nodes = format!("{:.0}", g["nodes_total"].as_f64().unwrap());
    assert!(table.lines().any(|l| l.contains("this run") && l.contains(&nodes)), "{table}");
    assert!(!table.contains("does not measure nodes_total"), "{table}");
}

#[test]
fn clip_pipeline_is_thread_invariant_and_a_resumed_run_reuses_the_exploration() {
    let t = tempfile::tempdir().unwrap();
    for size in ["tiny", "synthetic"] {
        let a = format!("models = \"{}\"\nexplore_steps = 120\nexecutor_max_actions = 10", models(size).display());
        let cfg = config(t.path(), &format!("clip_{size}"), &a);
        let (dir, one) = eval_run(&cfg, &["--threads", "1"]);
        let two = eval_run(&cfg, &["--threads", "2"]).1;
        assert_eq!(one, two, "{size}: results depend on the thread count");
        for r in &one {
            assert!(r.agent["error"].is_null(), "{size}: {}", r.agent);
            assert!(!r.agent["landmarks"].as_array().unwrap().is_empty(), "{size}: no landmarks matched");
            assert!(r.agent["matches"].as_array().unwrap().iter().all(|m| m["probability"].as_f64().is_some_and(|p| (0.0..=1.0).contains(&p))));
        }
        let explored: Vec<_> = std::fs::read_dir(dir.join("smart/exploration")).unwrap().collect();
        assert_eq!(explored.len(), 1, "{size}: one exploration file per scene floor");
        // Resume after losing the last half of the records: the exploration comes from the file.
        let path = dir.join("episodes.jsonl");
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        std::fs::write(&path, lines[..lines.len() / 2].join("\n") + "\n").unwrap();
        let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--threads", "1", "--resume", dir.to_str().unwrap()]);
        assert!(out.contains("results in"));
        let mut again = vln::results::io::read_records(&path).unwrap();
        again.sort_by_key(|r| r.key());
        assert_eq!(again, one, "{size}: the resumed run differs");
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
        let scenes = s["agent_stats"]["scenes"].as_object().unwrap();
        assert!(!scenes.is_empty() && scenes.values().all(|v| v["reused"] == true), "{size}: {}", s["agent_stats"]);
    }
}

#[test]
fn a_scene_too_small_to_explore_is_a_recorded_episode_error() {
    let t = tempfile::tempdir().unwrap();
    let a = format!("models = \"{}\"\nmatching = \"oracle\"\ncontroller = \"geodesic\"\nexplore_points = 100000", models("tiny").display());
    let (_, recs) = eval_run(&config(t.path(), "small", &a), &[]);
    assert!(!recs.is_empty());
    for r in &recs {
        let e = r.agent["error"].as_str().unwrap_or_default();
        assert!(e.contains("too small to explore") && e.contains("explore_points") && e.contains("100000"), "{}", r.agent);
        assert!(r.metrics.is_some(), "the episode is still scored");
        assert!(r.actions.len() <= 1);
    }
}

#[test]
fn art_parameters_outside_the_unit_interval_are_config_errors_naming_the_key() {
    let t = tempfile::tempdir().unwrap();
    for (key, value) in [("rho", "1.5"), ("beta", "-0.1"), ("gamma", "2.0")] {
        let cfg = config(t.path(), &format!("bad_{key}"), &format!("models = \"{}\"\n{key} = {value}", models("tiny").display()));
        let (code, out, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
        assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
        assert!(err.contains(&cfg.display().to_string()) && err.contains(&format!("`{key}`")) && err.contains("[0, 1]"), "{err}");
        assert!(!out.contains("results in"));
    }
    let cfg = config(t.path(), "bad_extractor", &format!("models = \"{}\"\nlandmarks = \"gpt3\"", models("tiny").display()));
    let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("gpt3") && err.contains("rules"), "{err}");
}

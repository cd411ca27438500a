//! Cross-episode batching of encoder calls (`[runtime] encoder_batch_views`): the records are the
//! unbatched run's, bit for bit, and the summary reports batches holding several episodes' steps.

use crate::support::*;
use std::path::{Path, PathBuf};

fn sorted_lines(dir: &Path) -> Vec<String> {
    let mut l: Vec<String> = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap().lines().map(str::to_string).collect();
    l.sort();
    l
}

fn cross_episode(dir: &Path) -> serde_json::Value {
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    s["agent_stats"]["feature_cache"]["cross_episode"].clone()
}

const BATCHED: &str = "[runtime]\nepisodes_in_flight = 6\nencoder_batch_views = 96\nencoder_batch_linger_ms = 50";

fn check(name: &str, files: &[PathBuf], agent: &str) {
    let t = tempfile::tempdir().unwrap();
    let plain = write_eval_config(t.path(), &format!("{name}_plain"), files, agent, "");
    let batched = write_eval_config(t.path(), &format!("{name}_batched"), files, agent, BATCHED);
    let (a, ra) = eval_run(&plain, &["--threads", "2"]);
    let (b, rb) = eval_run(&batched, &["--threads", "2"]);
    assert_eq!(ra.len(), rb.len());
    assert!(!ra.is_empty());
    assert_eq!(sorted_lines(&a), sorted_lines(&b), "{name}: batching across episodes changed a record");
    assert!(cross_episode(&a).is_null(), "no batcher unless asked for");
    let c = cross_episode(&b);
    let (calls, requests, views) = (c["model_calls"].as_u64().unwrap(), c["requests"].as_u64().unwrap(), c["views"].as_u64().unwrap());
    assert!(calls > 0 && requests > calls, "{name}: batched calls should hold several episodes' steps: {c}");
    assert!(c["max_batch"].as_u64().unwrap() <= 96 && views >= requests, "{c}");
}

#[test]
fn batched_encoder_calls_change_no_record_etpnav() {
    let tiny = test_models().join("tiny");
    check("etp", &tiny_files(), &format!("name = \"etpnav\"\nmodels = \"{}\"", tiny.display()));
}

#[test]
fn batched_encoder_calls_change_no_record_ovl_map_forward_views() {
    let tiny = test_models().join("tiny");
    check("ovl", &[tiny_data().join("r2r-ce/val_unseen.mcap")], &format!("name = \"ovl-map\"\nmodels = \"{}\"\nmax_planning_steps = 6", tiny.display()));
}

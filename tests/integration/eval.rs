//! The evaluation harness end to end: reference agents, determinism across thread counts,
//! resuming, config errors, re-scoring and regression checks.

use crate::support::*;
use std::path::{Path, PathBuf};
use vln::results::{io::read_records, EpisodeRecord};

fn eval(cfg: &Path, extra: &[&str]) -> (PathBuf, Vec<EpisodeRecord>) {
    eval_run(cfg, extra)
}

fn sorted(mut r: Vec<EpisodeRecord>) -> Vec<EpisodeRecord> {
    r.sort_by_key(|r| r.key());
    r
}

#[test]
fn oracle_succeeds_on_every_episode() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval(&eval_config(t.path(), "oracle", "oracle", ""), &[]);
    assert_eq!(recs.len(), 14);
    for r in &recs {
        let m = r.metrics.as_ref().expect("scored");
        assert_eq!(m.sr, 1.0, "episode {} {}: NE {}", r.dataset, r.episode_id, m.ne);
        assert!(m.spl > 0.9, "episode {}: SPL {}", r.episode_id, m.spl);
    }
    for f in ["summary.json", "table.md", "table.csv", "table.tex", "table.json", "config.toml"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(table.contains("rxr-ce val_unseen (hi-IN)") && table.contains("not comparable"), "{table}");
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "random", "random", "");
    let (_, one) = eval(&cfg, &["--threads", "1"]);
    let (_, two) = eval(&cfg, &["--threads", "2"]);
    let (one, two) = (sorted(one), sorted(two));
    assert_eq!(one, two);
    // And the random agent is not trivially the same everywhere.
    let distinct: std::collections::BTreeSet<usize> = one.iter().map(|r| r.actions.len()).collect();
    assert!(distinct.len() > 1);
}

#[test]
fn resume_skips_finished_episodes_and_ends_with_the_same_results() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "fwd", "random", "");
    let (dir, full) = eval(&cfg, &[]);
    // Simulate a run killed after three episodes, mid-way through writing the fourth.
    let path = dir.join("episodes.jsonl");
    let text = std::fs::read_to_string(&path).unwrap();
    let kept: Vec<&str> = text.lines().take(3).collect();
    std::fs::write(&path, format!("{}\n{{\"dataset\": \"r2", kept.join("\n"))).unwrap();
    let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--resume", dir.to_str().unwrap()]);
    assert!(out.contains(&format!("{} episodes in", full.len() - 3)), "{out}");
    let resumed = read_records(&path).unwrap();
    assert_eq!(sorted(resumed), sorted(full));
}

#[test]
fn unknown_config_key_is_an_error_naming_it() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "bad", "oracle", "max_stpes = 3");
    let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("max_stpes") && err.contains("bad.toml"), "{err}");
    let cfg = eval_config(t.path(), "bad_agent", "oracle", "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("name = \"oracle\"", "name = \"oracle\"\nstop_radius = 1.0");
    std::fs::write(&cfg, text).unwrap();
    let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("stop_radius"), "{err}");
}

#[test]
fn forward_agent_stops_at_the_first_collision() {
    let t = tempfile::tempdir().unwrap();
    let (_, recs) = eval(&eval_config(t.path(), "forward", "forward", ""), &[]);
    for r in &recs {
        let m = r.metrics.as_ref().unwrap();
        let forwards = r.actions.iter().filter(|a| **a == vln::env::Action::MoveForward).count();
        assert!(r.actions.last() == Some(&vln::env::Action::Stop) || r.actions.len() == 500);
        assert!(m.collisions.is_some_and(|c| c <= 1.0) && forwards + 1 >= r.actions.len(), "{:?}", r.actions);
    }
}

#[test]
fn metrics_rescores_vlnce_predictions_like_the_run() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval(&eval_config(t.path(), "rs", "random", ""), &[]);
    // The same trajectories in VLN-CE's leaderboard format.
    let r2r: Vec<&EpisodeRecord> = recs.iter().filter(|r| r.dataset == "r2r-ce").collect();
    let preds: serde_json::Map<String, serde_json::Value> = r2r
        .iter()
        .map(|r| {
            let n = r.trajectory.len();
            let steps: Vec<serde_json::Value> = r.trajectory.iter().enumerate().map(|(i, p)| serde_json::json!({"position": p, "heading": r.headings[i], "stop": i + 1 == n && r.actions.last() == Some(&vln::env::Action::Stop)})).collect();
            (r.episode_id.clone(), serde_json::Value::Array(steps))
        })
        .collect();
    let pred_path = t.path().join("preds.json");
    std::fs::write(&pred_path, serde_json::to_string(&preds).unwrap()).unwrap();
    let out_json = t.path().join("rescored.json");
    let eps = tiny_data().join("r2r-ce/val_unseen.mcap");
    vln_ok(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", pred_path.to_str().unwrap(), "--out", out_json.to_str().unwrap()]);
    let rows: Vec<vln::results::SummaryRow> = serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let summary = vln::results::io::load_summary(&dir).unwrap();
    let run_row = summary.rows.iter().find(|r| r.dataset == "r2r-ce" && r.language.is_none()).unwrap();
    for (a, b) in [(rows[0].summary.sr, run_row.summary.sr), (rows[0].summary.ndtw, run_row.summary.ndtw), (rows[0].summary.tl, run_row.summary.tl), (rows[0].summary.ne, run_row.summary.ne)] {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    // vln's own JSON lines are accepted too.
    vln_ok(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", dir.join("episodes.jsonl").to_str().unwrap(), "--convention", "vlnce-fastdtw"]);
}

#[test]
fn regress_passes_on_the_same_run_and_fails_naming_flipped_episodes() {
    let t = tempfile::tempdir().unwrap();
    let (dir, _) = eval(&eval_config(t.path(), "rg", "oracle", ""), &[]);
    let base = t.path().join("baseline.json");
    vln_ok(&["regress", "--baseline", base.to_str().unwrap(), "--run", dir.to_str().unwrap(), "--update"]);
    vln_ok(&["regress", "--baseline", base.to_str().unwrap(), "--run", dir.to_str().unwrap()]);
    // A baseline that claimed one failure more: SR moved and the episode is listed.
    let mut b: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
    b["summary"]["rows"][0]["summary"]["sr"] = serde_json::json!(0.5);
    let key = b["success"].as_object().unwrap().keys().next().unwrap().clone();
    b["success"][&key] = serde_json::json!(false);
    std::fs::write(&base, serde_json::to_string(&b).unwrap()).unwrap();
    let (code, out, _) = vln(&["regress", "--baseline", base.to_str().unwrap(), "--run", dir.to_str().unwrap(), "--tolerance", "0.01"]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("SR") && out.contains(&key), "{out}");
}

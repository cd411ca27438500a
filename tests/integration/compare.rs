//! `vln compare`: two runs with a known difference (oracle against forward), a run against
//! itself (every difference 0 with a degenerate interval, no flips, McNemar p = 1), an
//! unfinished run (no summary) still compared and said to be unfinished, per-language rows for
//! RxR-CE, and runs over disjoint episodes refused.

use crate::support::*;
use std::path::Path;

fn comparison(a: &Path, b: &Path, dir: &Path) -> (String, serde_json::Value) {
    let json = dir.join("cmp.json");
    let out = vln_ok(&["compare", a.to_str().unwrap(), b.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    (out, serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap())
}

#[test]
fn known_difference_self_comparison_unfinished_runs_and_languages() {
    let t = tempfile::tempdir().unwrap();
    let (oracle, recs) = eval_run(&eval_config(t.path(), "oracle", "oracle", ""), &[]);
    let (forward, _) = eval_run(&eval_config(t.path(), "forward", "forward", ""), &[]);
    let oracle_successes = recs.iter().filter(|r| r.succeeded() == Some(true)).count();
    assert!(oracle_successes >= 6, "the oracle should succeed on the tiny data");

    let (text, c) = comparison(&oracle, &forward, t.path());
    assert!(text.contains("forward minus oracle"), "{text}");
    let groups = c["groups"].as_array().unwrap();
    let all: Vec<&serde_json::Value> = groups.iter().filter(|g| g["language"].is_null()).collect();
    assert_eq!(all.len(), 2, "one row per (dataset, split): {groups:?}");
    let lost: usize = all.iter().map(|g| g["lost"].as_array().unwrap().len()).sum();
    let gained: usize = all.iter().map(|g| g["gained"].as_array().unwrap().len()).sum();
    // forward never reaches a goal the oracle reaches, on this data
    assert_eq!((gained, lost), (0, oracle_successes));
    for g in &all {
        let sr = &g["metrics"]["SR"];
        assert!(sr["mean"].as_f64().unwrap() < -0.5 && sr["ci95"][1].as_f64().unwrap() < 0.0, "{g}");
        let n = g["lost"].as_array().unwrap().len();
        if n >= 6 {
            assert!(g["mcnemar_p"].as_f64().unwrap() < 0.05, "{g}");
        }
    }
    // RxR-CE's split has two languages: a row for each besides the split's own.
    let langs: Vec<&str> = groups.iter().filter(|g| g["dataset"] == "rxr-ce").filter_map(|g| g["language"].as_str()).collect();
    assert!(langs.len() >= 2, "{groups:?}");
    assert_eq!(c["a"]["complete"], true);

    // A run against itself: nothing moves.
    let (_, same) = comparison(&oracle, &oracle, t.path());
    for g in same["groups"].as_array().unwrap() {
        for (_, m) in g["metrics"].as_object().unwrap() {
            assert_eq!((m["mean"].as_f64(), m["ci95"][0].as_f64(), m["ci95"][1].as_f64()), (Some(0.0), Some(0.0), Some(0.0)), "{g}");
        }
        assert!(g["gained"].as_array().unwrap().is_empty() && g["lost"].as_array().unwrap().is_empty());
        assert_eq!(g["mcnemar_p"], 1.0);
    }

    // An unfinished run (its summary not written yet) is compared and said to be unfinished.
    std::fs::remove_file(forward.join("summary.json")).unwrap();
    let (text, c) = comparison(&oracle, &forward, t.path());
    assert_eq!(c["b"]["complete"], false);
    assert!(text.contains("unfinished"), "{text}");
}

#[test]
fn runs_over_disjoint_episodes_are_refused_naming_both() {
    let t = tempfile::tempdir().unwrap();
    let r2r = write_eval_config(t.path(), "r2r", &[tiny_data().join("r2r-ce/val_unseen.mcap")], "name = \"oracle\"", "");
    let rxr = write_eval_config(t.path(), "rxr", &[tiny_data().join("rxr-ce/val_unseen.mcap")], "name = \"oracle\"", "");
    let (a, _) = eval_run(&r2r, &[]);
    let (b, _) = eval_run(&rxr, &[]);
    let (code, _, err) = vln(&["compare", a.to_str().unwrap(), b.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("no episode in common") && err.contains(a.to_str().unwrap()) && err.contains(b.to_str().unwrap()), "{err}");
    let (code, _, err) = vln(&["compare", a.to_str().unwrap(), t.path().join("missing").to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("missing"), "{err}");
}

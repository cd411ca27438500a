//! `vln eval --shard i/n` and `vln merge`: merged shards are the unsharded run, episode for
//! episode, and every way of merging the wrong folders is refused before anything is written.

use crate::support::*;
use std::path::{Path, PathBuf};

fn run_dir(out: &str) -> PathBuf {
    PathBuf::from(out.rsplit("results in ").next().unwrap().trim())
}

/// Run all n shards of `cfg` under `parent`; their folders in shard order.
fn shards(cfg: &Path, parent: &Path, n: usize) -> Vec<PathBuf> {
    (1..=n)
        .map(|i| {
            let out = parent.join(format!("{i}"));
            run_dir(&vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--shard", &format!("{i}/{n}"), "--out", out.to_str().unwrap()]))
        })
        .collect()
}

fn merge(dirs: &[PathBuf], out: &Path) -> (i32, String, String) {
    let mut args: Vec<String> = vec!["merge".into(), "--out".into(), out.display().to_string()];
    args.extend(dirs.iter().map(|d| d.display().to_string()));
    vln(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path).unwrap().lines().map(str::to_string).collect()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn merged_shards_equal_the_unsharded_run_for_1_2_and_7_shards() {
    let t = tempfile::tempdir().unwrap();
    // the random agent: every episode draws from its own seeded stream, so a mixed-up shard shows
    let cfg = eval_config(t.path(), "random", "random", "");
    let (whole, recs) = eval_run(&cfg, &[]);
    assert_eq!(recs.len(), 14);
    let mut whole_lines = lines(&whole.join("episodes.jsonl"));
    whole_lines.sort();
    for n in [1, 2, 7] {
        let dirs = shards(&cfg, &t.path().join(format!("shards{n}")), n);
        let sizes: Vec<usize> = dirs.iter().map(|d| lines(&d.join("episodes.jsonl")).len()).collect();
        assert_eq!(sizes.iter().sum::<usize>(), 14, "n={n}: {sizes:?}");
        for (i, d) in dirs.iter().enumerate() {
            assert_eq!(summary(d)["shard"], serde_json::json!({"index": i + 1, "count": n}), "{}", d.display());
        }
        let out = t.path().join(format!("merged{n}"));
        let (code, stdout, stderr) = merge(&dirs, &out);
        assert_eq!(code, 0, "{stdout}\n{stderr}");
        let merged = run_dir(&stdout);
        // the records byte for byte (the whole run's file is in finish order, the merge's in config order)
        let merged_lines = lines(&merged.join("episodes.jsonl"));
        let mut sorted = merged_lines.clone();
        sorted.sort();
        assert_eq!(sorted, whole_lines, "n={n}");
        let (a, b) = (summary(&whole), summary(&merged));
        for key in ["rows", "config_hash", "episodes_total", "models", "agent", "data_sources"] {
            assert_eq!(a[key], b[key], "n={n}: {key}");
        }
        assert_eq!(b["merged_from"].as_array().unwrap().len(), n);
        assert!(b.get("shard").is_none(), "a merged run is the whole run");
        assert_eq!(std::fs::read_to_string(whole.join("table.md")).unwrap(), std::fs::read_to_string(merged.join("table.md")).unwrap(), "n={n}");
        let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(merged.join("run.json")).unwrap()).unwrap();
        assert!(run.get("shard").is_none());
        // the merged folder is a run like any other: a resume of it has nothing left to do
        let again = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--resume", merged.to_str().unwrap()]);
        assert!(again.starts_with("0 episodes"), "{again}");
    }
}

#[test]
fn bad_shard_specs_are_usage_errors() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "random", "random", "");
    for spec in ["3/2", "0/0", "0/2", "1", "x/2"] {
        let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--shard", spec]);
        assert_eq!(code, 2, "--shard {spec}: {err}");
        assert!(err.contains("1 <= i <= n"), "{err}");
    }
    assert!(!t.path().join("runs").exists(), "a usage error writes nothing");
}

#[test]
fn merging_the_wrong_folders_names_them_and_writes_nothing() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "random", "random", "");
    let three = shards(&cfg, &t.path().join("three"), 3);
    let out = t.path().join("merged");
    let refused = |dirs: &[PathBuf], what: &str| {
        let (code, stdout, err) = merge(dirs, &out);
        assert_eq!(code, 3, "{what}: {stdout}\n{err}");
        assert!(!out.exists(), "{what}: nothing is written");
        err
    };
    // a missing shard, a shard given twice, shards of two different splittings
    let err = refused(&three[..2], "missing");
    assert!(err.contains("shards missing from the merge: 3/3"), "{err}");
    let err = refused(&[three[0].clone(), three[1].clone(), three[1].clone()], "twice");
    assert!(err.contains("shard 2/3 is given twice"), "{err}");
    let two = shards(&cfg, &t.path().join("two"), 2);
    let err = refused(&[three[0].clone(), two[1].clone()], "counts");
    assert!(err.contains("is a shard of 3"), "{err}");
    // shards of another config (another seed)
    let other_dir = t.path().join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let other_cfg = eval_config(&other_dir, "random", "random", "");
    let text = std::fs::read_to_string(&other_cfg).unwrap().replace("seed = 3", "seed = 4");
    std::fs::write(&other_cfg, text).unwrap();
    let other = shards(&other_cfg, &other_dir.join("s"), 3);
    let err = refused(&[three[0].clone(), three[1].clone(), other[2].clone()], "config");
    assert!(err.contains("are not shards of one run") && err.contains("seed: 3 (first) vs 4 (second)"), "{err}");
    // an episode that lost its record (a shard that was edited or half copied)
    let victim = three.iter().find(|d| !lines(&d.join("episodes.jsonl")).is_empty()).unwrap();
    let mut l = lines(&victim.join("episodes.jsonl"));
    let dropped: serde_json::Value = serde_json::from_str(&l.pop().unwrap()).unwrap();
    std::fs::write(victim.join("episodes.jsonl"), l.iter().map(|s| format!("{s}\n")).collect::<String>()).unwrap();
    let err = refused(&three, "missing episode");
    let key = format!("{}/{}/{}", dropped["dataset"].as_str().unwrap(), dropped["split"].as_str().unwrap(), dropped["episode_id"].as_str().unwrap());
    assert!(err.contains("1 episode(s) of the run are in no shard folder") && err.contains(&key), "{err}");
    // the record put into another shard's folder: not that shard's episode
    let host = three.iter().find(|d| *d != victim).unwrap();
    let mut h = std::fs::read_to_string(host.join("episodes.jsonl")).unwrap();
    h.push_str(&format!("{}\n", serde_json::to_string(&dropped).unwrap()));
    std::fs::write(host.join("episodes.jsonl"), h).unwrap();
    let err = refused(&three, "foreign");
    assert!(err.contains("not the run's, or not this shard's") && err.contains(&key), "{err}");
    // an unfinished shard
    std::fs::remove_file(three[0].join("summary.json")).unwrap();
    let err = refused(&three, "unfinished");
    assert!(err.contains("the shard has not finished") && err.contains("--resume"), "{err}");
}

#[test]
fn a_shard_resumes_only_as_the_same_shard() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "random", "random", "");
    let dirs = shards(&cfg, &t.path().join("s"), 2);
    let c = cfg.to_str().unwrap();
    let d = dirs[0].to_str().unwrap();
    let again = vln_ok(&["eval", "--config", c, "-q", "--shard", "1/2", "--resume", d]);
    assert!(again.starts_with("0 episodes of shard 1/2"), "{again}");
    for other in [vec!["--shard", "2/2"], vec![]] {
        let mut args = vec!["eval", "--config", c, "-q", "--resume", d];
        args.extend(other.iter());
        let (code, _, err) = vln(&args);
        assert_eq!(code, 3, "{err}");
        assert!(err.contains("shard: shard 1/2 (run folder)"), "{err}");
    }
}

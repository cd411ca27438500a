//! The persistent feature store: results with it are the results without it, bit for bit, a
//! warm store encodes nothing, concurrent shards share one store, and a corrupt entry is
//! recomputed and reported, never used.

use crate::support::*;
use std::path::{Path, PathBuf};

fn config(dir: &Path, name: &str) -> PathBuf {
    let tiny = test_models().join("tiny");
    write_eval_config(dir, name, &tiny_files(), &format!("name = \"etpnav\"\nmodels = \"{}\"", tiny.display()), "")
}

fn run_dir(out: &str) -> PathBuf {
    PathBuf::from(out.rsplit("results in ").next().unwrap().trim())
}

fn eval_with(cfg: &Path, extra: &[&str]) -> (PathBuf, String) {
    let mut args = vec!["eval", "--config", cfg.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let (code, out, err) = vln(&args);
    assert_eq!(code, 0, "{out}\n{err}");
    (run_dir(&out), err)
}

fn sorted_lines(dir: &Path) -> Vec<String> {
    let mut l: Vec<String> = std::fs::read_to_string(dir.join("episodes.jsonl")).unwrap().lines().map(str::to_string).collect();
    l.sort();
    l
}

fn store_stats(dir: &Path) -> serde_json::Value {
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    s["agent_stats"]["feature_cache"]["store"].clone()
}

fn entries(store: &Path) -> Vec<PathBuf> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            if e.path().is_dir() {
                walk(&e.path(), out);
            } else if e.path().extension().is_some_and(|x| x == "feat") {
                out.push(e.path());
            }
        }
    }
    let mut v = Vec::new();
    walk(store, &mut v);
    v.sort();
    v
}

#[test]
fn results_with_the_store_are_bit_identical_and_a_warm_store_encodes_nothing() {
    let t = tempfile::tempdir().unwrap();
    let cfg = config(t.path(), "etp_store");
    let store = t.path().join("store");
    let s = store.to_str().unwrap();
    let (plain, _) = eval_with(&cfg, &[]);
    let (cold, _) = eval_with(&cfg, &["--feature-store", s, "--threads", "1"]);
    let (warm, _) = eval_with(&cfg, &["--feature-store", s, "--threads", "2"]);
    let reference = sorted_lines(&plain);
    assert_eq!(reference.len(), 14);
    assert_eq!(sorted_lines(&cold), reference, "a cold store changes nothing");
    assert_eq!(sorted_lines(&warm), reference, "features read from the store are the encoded ones");
    let (c, w) = (store_stats(&cold), store_stats(&warm));
    let writes = c["writes"].as_u64().unwrap();
    assert!(writes > 0 && c["hits"] == 0, "{c}");
    assert_eq!(entries(&store).len() as u64, writes);
    assert_eq!((w["hits"].as_u64().unwrap(), w["misses"].as_u64().unwrap(), w["writes"].as_u64().unwrap()), (writes, 0, 0), "{w}");
    // the store is not part of the run's identity: the records carry one hash
    let hash = |d: &Path| vln::results::io::load_manifest(d).unwrap().config_hash;
    assert_eq!(hash(&plain), hash(&warm));
    // two shards at once on a fresh store: each writes its own entries, and shared ones whole
    let fresh = t.path().join("fresh");
    let children: Vec<std::process::Child> = (1..=2)
        .map(|i| {
            std::process::Command::new(vln_bin())
                .args(["eval", "--config", cfg.to_str().unwrap(), "-q", "--threads", "1", "--shard", &format!("{i}/2")])
                .args(["--feature-store", fresh.to_str().unwrap(), "--out", t.path().join(format!("shard{i}")).to_str().unwrap()])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let dirs: Vec<String> = children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .map(|o| {
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            run_dir(&String::from_utf8_lossy(&o.stdout)).display().to_string()
        })
        .collect();
    let merged = t.path().join("merged");
    let mut args = vec!["merge", "--out", merged.to_str().unwrap()];
    args.extend(dirs.iter().map(String::as_str));
    let m = run_dir(&vln_ok(&args));
    assert_eq!(sorted_lines(&m), reference);
    let (again, _) = eval_with(&cfg, &["--feature-store", fresh.to_str().unwrap()]);
    assert_eq!(sorted_lines(&again), reference);
    assert_eq!(store_stats(&again)["misses"], 0, "the shards stored every view the whole run needs");
}

#[test]
fn a_corrupt_entry_is_recomputed_and_reported_never_used() {
    let t = tempfile::tempdir().unwrap();
    let cfg = config(t.path(), "etp_corrupt");
    let store = t.path().join("store");
    let s = store.to_str().unwrap();
    let (first, _) = eval_with(&cfg, &["--feature-store", s]);
    let files = entries(&store);
    // a flipped bit in one feature, another cut short, a third replaced by another's bytes
    let mut b = std::fs::read(&files[0]).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0x40;
    std::fs::write(&files[0], &b).unwrap();
    let b = std::fs::read(&files[1]).unwrap();
    std::fs::write(&files[1], &b[..b.len() - 7]).unwrap();
    std::fs::write(&files[2], b"not an entry at all, but long enough to have a checksum-sized tail").unwrap();
    let (second, err) = eval_with(&cfg, &["--feature-store", s]);
    assert_eq!(sorted_lines(&second), sorted_lines(&first), "a corrupt entry is never used");
    let st = store_stats(&second);
    assert_eq!(st["corrupt"], 3, "{st}");
    assert_eq!(st["writes"], 3, "each is recomputed and stored again: {st}");
    assert!(err.contains("the feature store had 3 corrupt entries"), "{err}");
    for f in &files[..3] {
        assert!(err.contains(&f.display().to_string()), "{err}");
    }
    // they are whole again: a verify finds nothing
    let out = vln_ok(&["cache", "prune", s, "--verify"]);
    assert!(out.contains("0 corrupt entries"), "{out}");
}

#[test]
fn cache_info_lists_the_namespaces_and_prune_removes_what_it_is_told() {
    let t = tempfile::tempdir().unwrap();
    let cfg = config(t.path(), "etp_info");
    let store = t.path().join("store");
    let s = store.to_str().unwrap();
    let (run, _) = eval_with(&cfg, &["--feature-store", s]);
    let writes = store_stats(&run)["writes"].as_u64().unwrap();
    let info: serde_json::Value = serde_json::from_str(&vln_ok(&["cache", "info", s, "--json"])).unwrap();
    let ns = info.as_array().unwrap();
    assert!(ns.len() >= 2, "one namespace per capture and encoder: {info}");
    assert_eq!(ns.iter().map(|n| n["entries"].as_u64().unwrap()).sum::<u64>(), writes);
    for n in ns {
        let i = &n["info"];
        assert!(i["capture_sha256"].as_str().unwrap().len() == 64 && i["encoder_sha256"].as_str().unwrap().len() == 64, "{n}");
    }
    let table = vln_ok(&["cache", "info", s]);
    assert!(table.contains("depth-m") && table.contains("bytes per node"), "{table}");
    // one namespace by its prefix, then nothing by a future age, then everything by age 0
    let id = ns[0]["id"].as_str().unwrap();
    let out = vln_ok(&["cache", "prune", s, "--namespace", &id[..10]]);
    assert!(out.starts_with("removed 1 namespaces"), "{out}");
    let out = vln_ok(&["cache", "prune", s, "--older-than", "1"]);
    assert!(out.starts_with("removed 0 namespaces"), "{out}");
    let (code, _, err) = vln(&["cache", "prune", s, "--namespace", "zzzz"]);
    assert_eq!(code, 2, "{err}");
    std::thread::sleep(std::time::Duration::from_millis(20));
    let out = vln_ok(&["cache", "prune", s, "--older-than", "0"]);
    assert!(out.starts_with(&format!("removed {} namespaces", ns.len() - 1)), "{out}");
    assert!(entries(&store).is_empty());
    let (code, _, err) = vln(&["cache", "info", t.path().join("nothing").to_str().unwrap()]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("not a feature store"), "{err}");
}

#[test]
fn a_small_feature_cache_budget_changes_no_result() {
    let t = tempfile::tempdir().unwrap();
    let cfg = config(t.path(), "etp_budget");
    let (plain, _) = eval_with(&cfg, &[]);
    let text = std::fs::read_to_string(&cfg).unwrap() + "\n[runtime]\nfeature_cache_mb = 1\n";
    let small = t.path().join("small.toml");
    std::fs::write(&small, text).unwrap();
    let (tight, _) = eval_with(&small, &["--threads", "2"]);
    assert_eq!(sorted_lines(&tight), sorted_lines(&plain));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(tight.join("summary.json")).unwrap()).unwrap();
    let fc = &s["agent_stats"]["feature_cache"];
    assert!(fc["evictions"].as_u64().unwrap() > 0, "the budget must bite for the test to mean anything: {fc}");
    assert!(fc["bytes"].as_u64().unwrap() <= 1024 * 1024, "{fc}");
}

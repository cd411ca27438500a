//! Trustworthy runs: each test here reproduces a way the earlier `vln` produced wrong results
//! with exit 0, aborted on a crafted file, or passed a check it should have failed.

use crate::support::*;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use vln::exit_codes::{BAD_INPUT, CHECK_FAILED, RUN_FAILED, USAGE};
use vln::format::episodes::EpisodeSet;

/// The run folder a `vln eval` printed.
fn run_dir_of(stdout: &str) -> PathBuf {
    PathBuf::from(stdout.rsplit("results in ").next().unwrap().trim())
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count()
}

/// `vln` that must fail with `code`, cleanly: no signal, no panic, a message on stderr.
fn vln_fails(args: &[&str], code: i32) -> String {
    let out = Command::new(vln_bin()).args(args).current_dir(repo_root()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.signal(), None, "vln {args:?} was killed by a signal:\n{err}");
    assert_eq!(out.status.code(), Some(code), "vln {args:?}:\n{}\n{err}", String::from_utf8_lossy(&out.stdout));
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("error") || err.contains("invalid") || code == CHECK_FAILED, "no message: {err}");
    err
}

#[test]
fn runs_started_together_get_their_own_folders() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "same", "oracle", "");
    let spawn = || Command::new(vln_bin()).args(["eval", "--config", cfg.to_str().unwrap(), "-q"]).current_dir(repo_root()).stdout(Stdio::piped()).spawn().unwrap();
    let (a, b) = (spawn(), spawn());
    let dirs: Vec<PathBuf> = [a, b]
        .into_iter()
        .map(|c| {
            let out = c.wait_with_output().unwrap();
            assert!(out.status.success());
            run_dir_of(&String::from_utf8_lossy(&out.stdout))
        })
        .collect();
    assert_ne!(dirs[0], dirs[1], "two runs shared a folder");
    for d in &dirs {
        assert_eq!(lines(&d.join("episodes.jsonl")), 14, "{}", d.display());
    }
    // A run right after a fast one is a new run, not a resume of it.
    let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
    assert!(out.contains("14 episodes in"), "{out}");
    assert!(!dirs.contains(&run_dir_of(&out)));
}

#[test]
fn resume_refuses_another_run_and_names_the_difference() {
    let t = tempfile::tempdir().unwrap();
    let random = eval_config(t.path(), "r", "random", "");
    let (dir, _) = eval_run(&random, &[]);
    let before = lines(&dir.join("episodes.jsonl"));
    let oracle = eval_config(t.path(), "o", "oracle", "");
    let err = vln_fails(&["eval", "--config", oracle.to_str().unwrap(), "-q", "--resume", dir.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("agent.name") && err.contains("\"random\"") && err.contains("\"oracle\""), "{err}");
    // Command-line overrides are part of the run: --limit changes which episodes run.
    let err = vln_fails(&["eval", "--config", random.to_str().unwrap(), "-q", "--limit", "2", "--resume", dir.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("episodes.limit"), "{err}");
    assert_eq!(lines(&dir.join("episodes.jsonl")), before);
    // The thread count is not: results do not depend on it.
    let out = vln_ok(&["eval", "--config", random.to_str().unwrap(), "-q", "--threads", "1", "--resume", dir.to_str().unwrap()]);
    assert!(out.contains("0 episodes in"), "{out}");
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    assert_eq!(manifest["format_version"], "1.2");
    assert!(manifest["config"]["runtime"]["threads"].is_u64());
}

#[test]
fn a_folder_in_use_is_refused_and_duplicated_records_are_errors() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "lock", "random", "");
    let (dir, _) = eval_run(&cfg, &[]);
    // Another process holds the folder (the lock a running vln holds).
    let lock = std::fs::OpenOptions::new().write(true).open(dir.join(".lock")).unwrap();
    lock.try_lock().unwrap();
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--resume", dir.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("in use by another vln process"), "{err}");
    drop(lock);
    // Two appenders leave a record twice: refused on load, naming both lines.
    let path = dir.join("episodes.jsonl");
    let text = std::fs::read_to_string(&path).unwrap();
    let first = text.lines().next().unwrap().to_string();
    std::fs::write(&path, format!("{text}{first}\n")).unwrap();
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--resume", dir.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("is already recorded on line 1"), "{err}");
}

#[test]
fn episodes_listed_twice_and_duplicate_ids_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let r2r = tiny_data().join("r2r-ce/val_unseen.mcap");
    let cfg = write_eval_config(t.path(), "twice", &[r2r.clone(), r2r.clone()], "name = \"oracle\"", "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("twice"), "{err}");
    // Two files of one split would pool their episodes under one row.
    let d = tiny_copy();
    let copy = d.path().join("r2r-ce/copy.mcap");
    std::fs::copy(d.path().join("r2r-ce/val_unseen.mcap"), &copy).unwrap();
    let cfg = write_eval_config(t.path(), "split", &[d.path().join("r2r-ce/val_unseen.mcap"), copy], "name = \"oracle\"", "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("one file per split"), "{err}");
    // One id twice in a file.
    let path = d.path().join("r2r-ce/val_unseen.mcap");
    let mut set = EpisodeSet::read(&path).unwrap();
    let dup = set.episodes[0].clone();
    set.episodes.push(dup.clone());
    set.info.episode_count += 1;
    set.write(&path).unwrap();
    let cfg = write_eval_config(t.path(), "dup", &[path], "name = \"oracle\"", "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains(&format!("episode id `{}` is used twice", dup.episode_id)), "{err}");
}

#[test]
fn metrics_matches_records_by_split_and_says_what_did_not_match() {
    let t = tempfile::tempdir().unwrap();
    // Both tiny splits number their episodes from 1: keyed by id alone, RxR-CE trajectories
    // were scored against R2R-CE episodes.
    let (dir, _) = eval_run(&eval_config(t.path(), "m", "random", ""), &[]);
    let eps = tiny_data().join("r2r-ce/val_unseen.mcap");
    let out_json = t.path().join("rows.json");
    let out = vln_ok(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", dir.join("episodes.jsonl").to_str().unwrap(), "--out", out_json.to_str().unwrap()]);
    assert!(out.contains("6 predictions match no episode") && out.contains("rxr-ce/val_unseen/1"), "{out}");
    assert!(out.contains("n/a"), "collisions are not known from predictions: {out}");
    let rows: Vec<vln::results::SummaryRow> = serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let run = vln::results::io::load_summary(&dir).unwrap();
    let r2r = run.rows.iter().find(|r| r.dataset == "r2r-ce").unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0].summary.episodes, 8);
    for (a, b) in [(rows[0].summary.sr, r2r.summary.sr), (rows[0].summary.spl, r2r.summary.spl), (rows[0].summary.ndtw, r2r.summary.ndtw), (rows[0].summary.ne, r2r.summary.ne)] {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    assert_eq!(rows[0].summary.collisions, None);
    // An empty file, or one that matches nothing, is an error, not "0 episodes".
    let empty = t.path().join("empty.json");
    std::fs::write(&empty, "").unwrap();
    let err = vln_fails(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", empty.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("empty.json") && err.contains("no predictions"), "{err}");
    let other = t.path().join("other.json");
    std::fs::write(&other, r#"{"no-such-episode": [{"position": [0, 0, 0], "heading": 0, "stop": true}]}"#).unwrap();
    let err = vln_fails(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", other.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("no prediction matches"), "{err}");
    let garbage = t.path().join("garbage.json");
    std::fs::write(&garbage, "[1, 2").unwrap();
    let err = vln_fails(&["metrics", "--episodes", eps.to_str().unwrap(), "--predictions", garbage.to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("garbage.json"), "{err}");
}

#[test]
fn eval_checks_that_a_capture_holds_the_episodes_scene_and_profile() {
    let t = tempfile::tempdir().unwrap();
    // RxR-CE episodes in an R2R-CE capture under the RxR-CE name.
    let d = tiny_copy();
    std::fs::copy(d.path().join("scenes/tiny_s00.r2r-ce.mcap"), d.path().join("scenes/tiny_s00.rxr-ce.mcap")).unwrap();
    let cfg = write_eval_config(t.path(), "prof", &[d.path().join("rxr-ce/val_unseen.mcap")], "name = \"oracle\"", "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("profile `rxr-ce`") && err.contains("recorded with profile `r2r-ce`"), "{err}");
    // Another scene's capture under the expected name.
    let d = tiny_copy();
    edit_json(&d.path().join("scenes/tiny_s00.r2r-ce.mcap"), "/scene/metadata", |m| m["scene_id"] = "another_scene".into());
    let cfg = write_eval_config(t.path(), "scene", &[d.path().join("r2r-ce/val_unseen.mcap")], "name = \"oracle\"", "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("needs scene `tiny_s00`") && err.contains("holds scene `another_scene`"), "{err}");
}

/// Byte offset of the first chunk record of an MCAP file.
fn first_chunk(bytes: &[u8]) -> usize {
    let mut at = 8;
    loop {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 {
            return at;
        }
        at += 9 + len;
    }
}

#[test]
fn crafted_files_are_clear_errors_not_aborts() {
    let d = tiny_copy();
    let capture = d.path().join("scenes/tiny_s00.r2r-ce.mcap");
    let episodes = d.path().join("r2r-ce/val_unseen.mcap");
    let original = std::fs::read(&capture).unwrap();
    let info = |p: &Path| vln_fails(&["episodes", "info", p.to_str().unwrap()], BAD_INPUT);

    // A chunk header claiming 8e18 uncompressed bytes made the reader allocate them (SIGABRT).
    let mut b = original.clone();
    let at = first_chunk(&b) + 9 + 16;
    b[at..at + 8].copy_from_slice(&8_000_000_000_000_000_000u64.to_le_bytes());
    std::fs::write(&capture, &b).unwrap();
    assert!(info(&capture).contains("uncompressed bytes"));
    // A record length beyond the file.
    let mut b = original.clone();
    let at = first_chunk(&b) + 1;
    b[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&capture, &b).unwrap();
    assert!(info(&capture).contains("claims"));
    // A wrong leading magic.
    let mut b = original.clone();
    b[1] = b'X';
    std::fs::write(&capture, &b).unwrap();
    assert!(info(&capture).contains("not an MCAP file"));
    std::fs::write(&capture, &original).unwrap();

    // Lengths and settings from the JSON records.
    edit_json(&episodes, "/dataset/info", |v| v["episode_count"] = serde_json::json!(1_000_000_000_000_000u64));
    assert!(info(&episodes).contains("episode_count"));
    edit_json(&capture, "/scene/lattice", |v| v["face_size"] = serde_json::json!(u32::MAX));
    assert!(info(&capture).contains("face_size"));
    std::fs::write(&capture, &original).unwrap();
    edit_json(&capture, "/scene/nav_graph", |v| v["edges"].as_array_mut().unwrap().push(serde_json::json!([0, 1_000_000])));
    assert!(info(&capture).contains("edge [0, 1000000]"));
    std::fs::write(&capture, &original).unwrap();
    // A zero turn angle made the oracle turn forever.
    edit_json(&capture, "/scene/metadata", |v| v["profile"]["turn_angle_deg"] = serde_json::json!(0.0));
    assert!(info(&capture).contains("turn_angle_deg"));
}

#[test]
fn out_of_range_counts_are_usage_errors() {
    let t = tempfile::tempdir().unwrap();
    let cfg = eval_config(t.path(), "u", "oracle", "");
    let start = std::time::Instant::now();
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--threads", "10000"], USAGE);
    assert!(err.contains("at most") && start.elapsed().as_secs() < 30, "{err}");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--limit", "0"], USAGE);
    assert!(err.contains("--limit"), "{err}");
    let cfg = eval_config(t.path(), "l", "oracle", "").to_str().unwrap().to_string();
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[episodes]", "[episodes]\nlimit = 0");
    std::fs::write(&cfg, text).unwrap();
    let err = vln_fails(&["eval", "--config", &cfg, "-q"], BAD_INPUT);
    assert!(err.contains("limit must be at least 1"), "{err}");
}

#[test]
fn a_closed_stdout_ends_quietly() {
    let mut child = Command::new(vln_bin()).args(["table", "--list"]).current_dir(repo_root()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
}

/// A copy of the tiny model set a test may damage.
fn tiny_models_copy() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    copy_dir(&test_models().join("tiny"), d.path());
    d
}

#[test]
fn models_check_needs_every_model_of_the_agent_and_a_working_tokenizer() {
    let check = |dir: &Path| vln(&["models", "check", dir.to_str().unwrap()]);
    let d = tiny_models_copy();
    let (code, out, err) = check(d.path());
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("agent `etpnav` loads"), "{out}");
    // No planner.
    let d = tiny_models_copy();
    std::fs::remove_file(d.path().join("planner.onnx")).unwrap();
    let err = vln_fails(&["models", "check", d.path().to_str().unwrap()], CHECK_FAILED);
    assert!(err.contains("planner.onnx not found"), "{err}");
    // A waypoint predictor saved as planner.onnx.
    let d = tiny_models_copy();
    std::fs::copy(d.path().join("waypoint_predictor.onnx"), d.path().join("planner.onnx")).unwrap();
    let err = vln_fails(&["models", "check", d.path().to_str().unwrap()], CHECK_FAILED);
    assert!(err.contains("`waypoint_predictor`") && err.contains("loaded as `planner`"), "{err}");
    // An empty folder.
    let d = tempfile::tempdir().unwrap();
    let err = vln_fails(&["models", "check", d.path().to_str().unwrap()], CHECK_FAILED);
    assert!(err.contains("not found"), "{err}");
    // A tokenizer that is not JSON, and one that knows none of the words.
    let d = tiny_models_copy();
    std::fs::write(d.path().join("text_encoder.tokenizer.json"), "{ not json").unwrap();
    let err = vln_fails(&["models", "check", d.path().to_str().unwrap()], CHECK_FAILED);
    assert!(err.contains("text_encoder.tokenizer.json"), "{err}");
    let d = tiny_models_copy();
    let tok = d.path().join("text_encoder.tokenizer.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&tok).unwrap()).unwrap();
    let specials: serde_json::Map<String, serde_json::Value> =
        v["model"]["vocab"].as_object().unwrap().iter().filter(|(k, _)| k.starts_with('[')).map(|(k, v)| (k.clone(), v.clone())).collect();
    v["model"]["vocab"] = serde_json::Value::Object(specials);
    std::fs::write(&tok, serde_json::to_string(&v).unwrap()).unwrap();
    let (code, out, err) = check(d.path());
    assert_eq!(code, CHECK_FAILED, "{out}\n{err}");
    assert!(out.contains("unknown tokens only") || err.contains("unknown tokens only"), "{out}\n{err}");
}

#[test]
fn regress_fails_on_flips_and_on_episodes_one_side_lacks() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval_run(&eval_config(t.path(), "rg", "random", ""), &[]);
    let base = t.path().join("baseline.json");
    let b = base.to_str().unwrap();
    let run = dir.to_str().unwrap();
    vln_ok(&["regress", "--baseline", b, "--run", run, "--update"]);
    vln_ok(&["regress", "--baseline", b, "--run", run]);
    // A run's own folder or summary.json is a baseline too.
    vln_ok(&["regress", "--baseline", dir.join("summary.json").to_str().unwrap(), "--run", run]);
    let original: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
    let edit = |f: &dyn Fn(&mut serde_json::Map<String, serde_json::Value>)| {
        let mut v = original.clone();
        f(v["success"].as_object_mut().unwrap());
        std::fs::write(&base, serde_json::to_string(&v).unwrap()).unwrap();
    };
    // One success and one failure swapped: SR is unchanged, two episodes flipped.
    let won = recs.iter().find(|r| r.succeeded() == Some(true)).map(|r| r.key_string());
    let lost = recs.iter().find(|r| r.succeeded() == Some(false)).unwrap().key_string();
    let won = won.unwrap_or_else(|| lost.clone());
    edit(&|s| {
        let (a, b) = (s[&won].clone(), s[&lost].clone());
        s.insert(won.clone(), b);
        s.insert(lost.clone(), a);
    });
    if won != lost {
        let (code, out, _) = vln(&["regress", "--baseline", b, "--run", run]);
        assert_eq!(code, CHECK_FAILED, "{out}");
        assert!(out.contains(&format!("FLIPPED  episode {won}")) && out.contains(&format!("FLIPPED  episode {lost}")), "{out}");
    }
    edit(&|s| {
        s.insert("r2r-ce/val_unseen/not-run".into(), true.into());
    });
    let (code, out, _) = vln(&["regress", "--baseline", b, "--run", run]);
    assert_eq!(code, CHECK_FAILED, "{out}");
    assert!(out.contains("MISSING  episode r2r-ce/val_unseen/not-run"), "{out}");
    edit(&|s| {
        s.remove(&lost);
    });
    let (code, out, _) = vln(&["regress", "--baseline", b, "--run", run]);
    assert_eq!(code, CHECK_FAILED, "{out}");
    assert!(out.contains(&format!("NEW      episode {lost}")), "{out}");
    for bad in ["nan", "-1", "inf"] {
        let err = vln_fails(&["regress", "--baseline", b, "--run", run, &format!("--tolerance={bad}")], USAGE);
        assert!(err.contains("--tolerance"), "{err}");
    }
    // A folder whose records mix two runs cannot become a baseline.
    let path = dir.join("episodes.jsonl");
    let mut rec: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&path).unwrap().lines().next().unwrap()).unwrap();
    rec["config_hash"] = "0000".into();
    rec["episode_id"] = "from-another-run".into();
    let mut f = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
    std::io::Write::write_all(&mut f, format!("{rec}\n").as_bytes()).unwrap();
    let err = vln_fails(&["regress", "--baseline", b, "--run", run, "--update"], BAD_INPUT);
    assert!(err.contains("belongs to another run"), "{err}");
}

#[test]
fn config_settings_that_were_ignored_are_honoured() {
    let t = tempfile::tempdir().unwrap();
    let (dir, _) = eval_run(&eval_config(t.path(), "b", "random", "[metrics]\nbootstrap_resamples = 10\n"), &[]);
    let s = vln::results::io::load_summary(&dir).unwrap();
    assert!(s.rows.iter().all(|r| r.summary.bootstrap_resamples == 10), "{:?}", s.rows[0].summary);
    // runtime.library is the library the run loads.
    let agent = format!("name = \"etpnav\"\nmodels = \"{}\"", test_models().join("tiny").display());
    let cfg = write_eval_config(t.path(), "lib", &tiny_files(), &agent, "[runtime]\nlibrary = \"/nonexistent/libonnxruntime.so\"\n");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("/nonexistent/libonnxruntime.so"), "{err}");
    let cfg = eval_config(t.path(), "gpu", "oracle", "[runtime]\ndevice = \"gpu\"\n");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("device `gpu`") && err.contains("\"cuda\""), "{err}");
}

#[test]
fn cuda_with_the_cpu_wheel_says_the_provider_is_missing() {
    // The CPU wheel's library, named explicitly: what a machine without `setup.sh --gpu` has.
    let cpu = vln::models::locate_library(None).expect("ONNX Runtime in .venv (bash scripts/setup.sh)");
    let t = tempfile::tempdir().unwrap();
    let agent = format!("name = \"etpnav\"\nmodels = \"{}\"", test_models().join("tiny").display());
    let runtime = format!("[runtime]\ndevice = \"cuda\"\nlibrary = \"{}\"\n", cpu.display());
    let cfg = write_eval_config(t.path(), "cuda", &tiny_files(), &agent, &runtime);
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], BAD_INPUT);
    assert!(err.contains("no CUDA execution provider") && err.contains("setup.sh --gpu") && err.contains(&cpu.canonicalize().unwrap().display().to_string()), "{err}");
    // nothing ran: no run folder was made
    assert!(!t.path().join("runs").exists() || std::fs::read_dir(t.path().join("runs")).unwrap().next().is_none(), "{err}");
}

#[test]
fn validate_takes_a_folder() {
    let out = vln_ok(&["episodes", "validate", tiny_data().to_str().unwrap(), "--quick"]);
    assert!(out.contains("4 of 4 files valid"), "{out}");
    let empty = tempfile::tempdir().unwrap();
    let err = vln_fails(&["episodes", "validate", empty.path().to_str().unwrap()], BAD_INPUT);
    assert!(err.contains("no .mcap files"), "{err}");
}

#[test]
fn a_failure_after_the_start_keeps_the_folder_and_says_how_to_continue() {
    // Every RGB face of the capture is damaged: the first view a model needs fails.
    let d = tiny_copy();
    rewrite_mcap(&d.path().join("scenes/tiny_s00.r2r-ce.mcap"), |topic, data| Some(if topic.starts_with("/lattice/rgb/") { b"not a png".to_vec() } else { data.to_vec() }));
    let t = tempfile::tempdir().unwrap();
    let agent = format!("name = \"etpnav\"\nmodels = \"{}\"", test_models().join("tiny").display());
    let cfg = write_eval_config(t.path(), "late", &[d.path().join("r2r-ce/val_unseen.mcap")], &agent, "");
    let err = vln_fails(&["eval", "--config", cfg.to_str().unwrap(), "-q"], RUN_FAILED);
    assert!(err.contains("--resume") && err.contains("/lattice/rgb/"), "{err}");
    let runs: Vec<_> = std::fs::read_dir(t.path().join("runs")).unwrap().flatten().collect();
    assert_eq!(runs.len(), 1);
    assert!(runs[0].path().join("run.json").is_file() && runs[0].path().join("episodes.jsonl").is_file());
}

#[test]
fn results_carry_their_format_and_another_major_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval_run(&eval_config(t.path(), "v", "oracle", ""), &[]);
    let manifest = vln::results::io::load_manifest(&dir).unwrap();
    assert!(recs.iter().all(|r| r.config_hash == manifest.config_hash));
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"format_version\": \"1.2\""), "{text}");
    // A file of an earlier minor (1.0, before velocity_commands) still reads.
    std::fs::write(&path, text.replace("\"format_version\": \"1.2\"", "\"format_version\": \"1.0\"")).unwrap();
    vln_ok(&["table", "--run", dir.to_str().unwrap(), "--paper", "fild-nav"]);
    std::fs::write(&path, text.replace("\"format_version\": \"1.2\"", "\"format_version\": \"2.0\"")).unwrap();
    let err = vln_fails(&["table", "--run", dir.to_str().unwrap(), "--paper", "fild-nav"], BAD_INPUT);
    assert!(err.contains("results format 2.0") && err.contains("summary.json"), "{err}");
}

#[test]
fn the_committed_schemas_are_current() {
    let out = Command::new(vln_bin()).args(["schemas", "--check"]).current_dir(repo_root()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

//! Shared helpers for the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The project's Python (the venv scripts/setup.sh makes). A test that needs it and finds
/// none fails saying what to run: it never passes without having tested anything.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("VLN_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = repo_root().join(".venv/bin/python");
    assert!(venv.exists(), "this test needs the project's Python venv ({}): run `bash scripts/setup.sh` first", venv.display());
    venv
}

/// Run a Python script of the repo with arguments; panics with its stderr when it fails.
pub fn run_python(script: &Path, args: &[&str]) -> String {
    let out = Command::new(python()).arg(script).args(args).output().expect("spawn python");
    assert!(
        out.status.success(),
        "{} failed:\n{}\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// tiny + synthetic + broken model sets, built once per test process under target/ by
/// scripts/build_models.py (the tiny set takes about a second).
pub fn test_models() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let out = repo_root().join("target/vln-test-models");
        let script = repo_root().join("scripts/build_models.py");
        let o = out.to_string_lossy().into_owned();
        run_python(&script, &["--size", "tiny", "--out", &o, "--broken"]);
        run_python(&script, &["--size", "synthetic", "--out", &o]);
        out
    })
}

/// Path of the built `vln` binary.
pub fn vln_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_vln"))
}

/// Run the `vln` binary; returns (exit code, stdout, stderr).
pub fn vln(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(vln_bin()).args(args).current_dir(repo_root()).output().expect("spawn vln");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Run `vln` and insist it succeeds.
pub fn vln_ok(args: &[&str]) -> String {
    let (code, out, err) = vln(args);
    assert_eq!(code, 0, "vln {args:?} failed:\n{out}\n{err}");
    out
}

/// The tiny dataset of tests/fixtures/tiny_plan.toml, generated once per test process.
pub fn tiny_data() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let plan = repo_root().join("tests/fixtures/tiny_plan.toml");
        vln_ok(&["synth", "--plan", plan.to_str().unwrap(), "--out", dir.path().to_str().unwrap()]);
        dir
    })
    .path()
}

/// A copy of the tiny dataset that a test may damage.
pub fn tiny_copy() -> tempfile::TempDir {
    let dst = tempfile::tempdir().expect("tempdir");
    copy_dir(tiny_data(), dst.path());
    dst
}

pub fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).unwrap();
        }
    }
}

/// Write an eval config over `files` with the `[agent]` table's lines and extra top-level
/// lines; returns its path.
pub fn write_eval_config(dir: &Path, name: &str, files: &[PathBuf], agent_lines: &str, top_level: &str) -> PathBuf {
    let files: Vec<String> = files.iter().map(|f| format!("\"{}\"", f.display())).collect();
    let text = format!(
        "name = \"{name}\"\nseed = 3\n{top_level}\n[episodes]\nfiles = [{}]\n\n[agent]\n{agent_lines}\n\n[output]\ndir = \"{}\"\nprint_table = false\n",
        files.join(", "),
        dir.join("runs").display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// Both tiny splits (R2R-CE and RxR-CE val_unseen).
pub fn tiny_files() -> Vec<PathBuf> {
    vec![tiny_data().join("r2r-ce/val_unseen.mcap"), tiny_data().join("rxr-ce/val_unseen.mcap")]
}

/// An eval config for the tiny data with agent `agent` and extra top-level lines.
pub fn eval_config(dir: &Path, name: &str, agent: &str, extra: &str) -> PathBuf {
    write_eval_config(dir, name, &tiny_files(), &format!("name = \"{agent}\""), extra)
}

/// `vln eval -q` on a config: the run directory and its records in key order.
pub fn eval_run(cfg: &Path, extra: &[&str]) -> (PathBuf, Vec<vln::results::EpisodeRecord>) {
    let mut args = vec!["eval", "--config", cfg.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let out = vln_ok(&args);
    let dir = PathBuf::from(out.rsplit("results in ").next().unwrap().trim());
    let mut recs = vln::results::io::read_records(&dir.join("episodes.jsonl")).unwrap();
    recs.sort_by_key(|r| r.key());
    (dir, recs)
}

/// Rewrite an MCAP file message by message, letting `edit` drop or change messages (one
/// chunk per log time, as the writers do).
pub fn rewrite_mcap(path: &Path, edit: impl Fn(&str, &[u8]) -> Option<Vec<u8>>) {
    let bytes = std::fs::read(path).unwrap();
    let out = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().chunk_size(None).create(out).unwrap();
    let mut last_time = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if last_time.is_some_and(|t| t != m.log_time) {
            w.flush().unwrap();
        }
        last_time = Some(m.log_time);
        if let Some(data) = edit(&m.channel.topic, &m.data) {
            let msg = mcap::Message { channel: m.channel.clone(), sequence: m.sequence, log_time: m.log_time, publish_time: m.publish_time, data: data.into() };
            w.write(&msg).unwrap();
        }
    }
    w.finish().unwrap();
}

/// Change the JSON message(s) of one topic of an MCAP file.
pub fn edit_json(path: &Path, topic: &str, edit: impl Fn(&mut serde_json::Value)) {
    rewrite_mcap(path, |t, data| {
        if t != topic {
            return Some(data.to_vec());
        }
        let mut v: serde_json::Value = serde_json::from_slice(data).unwrap();
        edit(&mut v);
        Some(serde_json::to_vec(&v).unwrap())
    });
}

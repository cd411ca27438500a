//! Seeded mutations of every input `vln` reads: an episodes file, a scene capture, a config
//! and a predictions file. Each mutant is handed to the real binary, which must end cleanly
//! every time: an exit code of 0-4 (never a signal, never a panic's 101), a message on stderr
//! when it fails, and within a time bound. `VLN_FUZZ_CASES` sets the number of cases (default
//! 2400, at least 2000 in CI); the count and the time are printed.

use crate::support::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Longest a case may take (the slowest are full decodes of a tiny capture: well under 1 s).
const CASE_LIMIT: Duration = Duration::from_secs(60);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Episodes,
    Capture,
    Config,
    Predictions,
}

const KINDS: [Kind; 4] = [Kind::Episodes, Kind::Capture, Kind::Config, Kind::Predictions];

/// Top-level MCAP records: (offset, opcode, length).
fn mcap_records(b: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= b.len().saturating_sub(8) {
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap());
        out.push((at, b[at], len));
        match at.checked_add(9 + len as usize) {
            Some(next) if next <= b.len() => at = next,
            _ => break,
        }
    }
    out
}

/// Values a length or count field is set to.
fn extreme(rng: &mut ChaCha8Rng, current: u64) -> u64 {
    match rng.random_range(0..8) {
        0 => 0,
        1 => u64::MAX,
        2 => u64::MAX / 2,
        3 => 1 << 32,
        4 => current.wrapping_add(1),
        5 => current.wrapping_sub(1),
        6 => 8_000_000_000_000_000_000,
        _ => rng.random(),
    }
}

fn flip_bytes(rng: &mut ChaCha8Rng, b: &mut [u8]) {
    if b.is_empty() {
        return;
    }
    for _ in 0..rng.random_range(1..=8) {
        let i = rng.random_range(0..b.len());
        b[i] ^= rng.random_range(1..=255u8);
    }
}

/// A binary (MCAP) mutant: byte flips, a truncation, or a length field set to an extreme.
fn mutate_mcap(rng: &mut ChaCha8Rng, original: &[u8]) -> Vec<u8> {
    let mut b = original.to_vec();
    match rng.random_range(0..4) {
        0 => flip_bytes(rng, &mut b),
        1 => b.truncate(rng.random_range(0..original.len())),
        _ => {
            let recs = mcap_records(&b);
            let (at, op, len) = recs[rng.random_range(0..recs.len())];
            // The record length, or (for a chunk) one of its header's sizes.
            let field = if op == 0x06 && rng.random_bool(0.6) { at + 9 + [16, 24, 28][rng.random_range(0..3)] } else { at + 1 };
            if field == at + 9 + 28 {
                let v = extreme(rng, 0) as u32;
                b[field..field + 4].copy_from_slice(&v.to_le_bytes());
            } else {
                let cur = u64::from_le_bytes(b[field..field + 8].try_into().unwrap());
                let v = extreme(rng, if field == at + 1 { len } else { cur });
                b[field..field + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
    }
    b
}

/// A JSON value with one leaf set to an extreme (numbers), emptied (strings, arrays) or a
/// list element duplicated.
fn mutate_json(rng: &mut ChaCha8Rng, v: &mut serde_json::Value) {
    use serde_json::Value;
    // Choose a path first (a JSON pointer), then change the value there.
    let mut pointer = String::new();
    let mut cur: &Value = v;
    loop {
        let (step, next) = match cur {
            Value::Object(m) if !m.is_empty() && rng.random_bool(0.75) => {
                let (k, n) = m.iter().nth(rng.random_range(0..m.len())).unwrap();
                (k.replace('~', "~0").replace('/', "~1"), n)
            }
            Value::Array(a) if !a.is_empty() && rng.random_bool(0.7) => {
                let i = rng.random_range(0..a.len());
                (i.to_string(), &a[i])
            }
            _ => break,
        };
        pointer.push('/');
        pointer.push_str(&step);
        cur = next;
    }
    let node = v.pointer_mut(&pointer).unwrap();
    *node = match node {
        Value::Number(_) => match rng.random_range(0..7) {
            0 => serde_json::json!(0),
            1 => serde_json::json!(-1),
            2 => serde_json::json!(1e300),
            3 => serde_json::json!(-1e300),
            4 => serde_json::json!(u64::MAX),
            5 => serde_json::json!(1_000_000_000_000_000u64),
            _ => serde_json::json!(0.5),
        },
        Value::String(_) => [serde_json::json!(""), serde_json::json!("x".repeat(1000)), serde_json::json!(7)][rng.random_range(0..3)].clone(),
        Value::Array(a) if !a.is_empty() && rng.random_bool(0.5) => {
            let mut a = a.clone();
            let e = a[rng.random_range(0..a.len())].clone();
            a.push(e);
            Value::Array(a)
        }
        Value::Array(_) => serde_json::json!([]),
        Value::Bool(b) => serde_json::json!(!*b),
        _ => serde_json::json!(null),
    };
}

/// An MCAP mutant at the level of its JSON records: one field of one record changed.
fn mutate_mcap_json(rng: &mut ChaCha8Rng, path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let topics: Vec<(String, u64)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .flatten()
        .filter(|m| m.channel.message_encoding == "json")
        .map(|m| (m.channel.topic.clone(), m.log_time))
        .collect();
    let (topic, time) = topics[rng.random_range(0..topics.len())].clone();
    let seed: u64 = rng.random();
    rewrite_mcap(path, |t, data| {
        let mut data = data.to_vec();
        if t == topic {
            let mut v: serde_json::Value = serde_json::from_slice(&data).unwrap();
            let mut r = ChaCha8Rng::seed_from_u64(seed ^ time);
            mutate_json(&mut r, &mut v);
            data = serde_json::to_vec(&v).unwrap();
        }
        Some(data)
    });
}

/// A text (TOML, JSON lines) mutant: flips, truncation, a number set to an extreme, a line
/// dropped or doubled.
fn mutate_text(rng: &mut ChaCha8Rng, original: &str) -> Vec<u8> {
    let mut b = original.as_bytes().to_vec();
    match rng.random_range(0..5) {
        0 => flip_bytes(rng, &mut b),
        1 => b.truncate(rng.random_range(0..b.len())),
        2 => {
            let digits: Vec<usize> = original.char_indices().filter(|(_, c)| c.is_ascii_digit()).map(|(i, _)| i).collect();
            if let Some(&i) = digits.get(rng.random_range(0..digits.len().max(1))) {
                let mut j = i;
                while j < b.len() && (b[j].is_ascii_digit() || b[j] == b'.') {
                    j += 1;
                }
                let with = ["0", "-1", "1e309", "18446744073709551616", "99999999999999999999", "nan", "inf"][rng.random_range(0..7)];
                b.splice(i..j, with.bytes());
            }
        }
        k => {
            let mut ls: Vec<&str> = original.lines().collect();
            let i = rng.random_range(0..ls.len());
            if k == 3 {
                ls.remove(i);
            } else {
                ls.insert(i, ls[i]);
            }
            b = (ls.join("\n") + "\n").into_bytes();
        }
    }
    b
}

/// One worker's copy of the tiny data and the files the cases start from.
struct Workspace {
    dir: tempfile::TempDir,
    config: String,
    predictions_jsonl: String,
    predictions_vlnce: String,
}

impl Workspace {
    fn new() -> Self {
        let dir = tiny_copy();
        // A config with every section, limited to two episodes.
        let config = format!(
            "name = \"fz\"\nseed = 3\n\n[episodes]\nfiles = [\"{}\"]\nlimit = 2\n\n[agent]\nname = \"oracle\"\n\n[metrics]\nconvention = \"vlnce\"\nmax_steps = 500\nsuccess_distance = 3.0\nbootstrap_resamples = 20\n\n[output]\ndir = \"{}\"\nprint_table = false\n\n[runtime]\nthreads = 1\n",
            dir.path().join("r2r-ce/val_unseen.mcap").display(),
            dir.path().join("runs").display()
        );
        let cfg = dir.path().join("base.toml");
        std::fs::write(&cfg, &config).unwrap();
        let (run, recs) = eval_run(&cfg, &[]);
        let predictions_jsonl = std::fs::read_to_string(run.join("episodes.jsonl")).unwrap();
        let vlnce: serde_json::Map<String, serde_json::Value> = recs
            .iter()
            .map(|r| {
                let steps: Vec<serde_json::Value> = r.trajectory.iter().zip(&r.headings).map(|(p, h)| serde_json::json!({"position": p, "heading": h, "stop": false})).collect();
                (r.episode_id.clone(), serde_json::Value::Array(steps))
            })
            .collect();
        Workspace { dir, config, predictions_jsonl, predictions_vlnce: serde_json::to_string_pretty(&vlnce).unwrap() }
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }
}

/// Run `vln` with a time bound; (exit code or None for a signal, stderr).
fn run_bounded(args: &[&str]) -> (Option<i32>, Option<i32>, String, Duration) {
    let start = Instant::now();
    let mut child = Command::new(vln_bin()).args(args).current_dir(repo_root()).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut s);
        s
    });
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > CASE_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("vln {args:?} ran past {CASE_LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    (status.code(), status.signal(), reader.join().unwrap(), start.elapsed())
}

/// Make case `i`'s mutant in the workspace and return the command that reads it.
fn prepare(ws: &Workspace, kind: Kind, rng: &mut ChaCha8Rng, originals: &Originals) -> Vec<String> {
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let episodes = ws.path("r2r-ce/val_unseen.mcap");
    let capture = ws.path("scenes/tiny_s00.r2r-ce.mcap");
    std::fs::write(&episodes, &originals.episodes).unwrap();
    std::fs::write(&capture, &originals.capture).unwrap();
    let cfg = ws.path("fuzz.toml");
    std::fs::write(&cfg, &ws.config).unwrap();
    // Runs always go into the workspace, whatever a mutated config says.
    let eval = vec!["eval".into(), "--config".into(), s(&cfg), "-q".into(), "--out".into(), s(&ws.path("runs"))];
    match kind {
        Kind::Episodes | Kind::Capture => {
            let (path, original) = if kind == Kind::Episodes { (&episodes, &originals.episodes) } else { (&capture, &originals.capture) };
            if rng.random_bool(0.3) {
                mutate_mcap_json(rng, path);
            } else {
                std::fs::write(path, mutate_mcap(rng, original)).unwrap();
            }
            match rng.random_range(0..3) {
                0 => vec!["episodes".into(), "info".into(), s(path)],
                1 => vec!["episodes".into(), "validate".into(), s(path)],
                _ => eval,
            }
        }
        Kind::Config => {
            std::fs::write(&cfg, mutate_text(rng, &ws.config)).unwrap();
            eval
        }
        Kind::Predictions => {
            let vlnce = rng.random_bool(0.5);
            let p = ws.path(if vlnce { "preds.json" } else { "preds.jsonl" });
            std::fs::write(&p, mutate_text(rng, if vlnce { &ws.predictions_vlnce } else { &ws.predictions_jsonl })).unwrap();
            vec!["metrics".into(), "--episodes".into(), s(&episodes), "--predictions".into(), s(&p)]
        }
    }
}

/// Where a failing case's mutant is copied, to reproduce it (`target/fuzz-failures/`).
fn keep_on_failure(ws: &Workspace, kind: Kind, case: usize, code: Option<i32>, signal: Option<i32>, err: &str) -> PathBuf {
    let clean = signal.is_none() && !err.contains("panicked") && code.is_some_and(|c| (0..=4).contains(&c));
    let dir = repo_root().join("target/fuzz-failures");
    if clean {
        return dir;
    }
    let from = match kind {
        Kind::Episodes => ws.path("r2r-ce/val_unseen.mcap"),
        Kind::Capture => ws.path("scenes/tiny_s00.r2r-ce.mcap"),
        Kind::Config => ws.path("fuzz.toml"),
        Kind::Predictions if ws.path("preds.json").exists() => ws.path("preds.json"),
        Kind::Predictions => ws.path("preds.jsonl"),
    };
    let to = dir.join(format!("case-{case}-{}", from.file_name().unwrap().to_string_lossy()));
    let _ = std::fs::create_dir_all(&dir);
    let _ = std::fs::copy(&from, &to);
    to
}

struct Originals {
    episodes: Vec<u8>,
    capture: Vec<u8>,
}

#[test]
fn mutated_inputs_end_cleanly_with_a_message() {
    let cases: usize = std::env::var("VLN_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(2400);
    let workers = 2;
    let start = Instant::now();
    let results: Vec<Vec<(Kind, Option<i32>, Duration)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    let ws = Workspace::new();
                    let originals = Originals { episodes: std::fs::read(ws.path("r2r-ce/val_unseen.mcap")).unwrap(), capture: std::fs::read(ws.path("scenes/tiny_s00.r2r-ce.mcap")).unwrap() };
                    let mut out = Vec::new();
                    for i in (w..cases).step_by(workers) {
                        let kind = KINDS[i % KINDS.len()];
                        let mut rng = ChaCha8Rng::seed_from_u64(0xF022 ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                        let args = prepare(&ws, kind, &mut rng, &originals);
                        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
                        let (code, signal, err, took) = run_bounded(&argv);
                        let kept = keep_on_failure(&ws, kind, i, code, signal, &err);
                        let what = format!("case {i} ({kind:?}): vln {} (mutant kept at {})", args.join(" "), kept.display());
                        assert_eq!(signal, None, "{what}: killed by signal {signal:?}\n{err}");
                        assert!(!err.contains("panicked"), "{what}: panicked\n{err}");
                        let code = code.unwrap();
                        assert!((0..=4).contains(&code), "{what}: exit {code}\n{err}");
                        if code != 0 {
                            assert!(err.trim().len() > 10, "{what}: exit {code} without a message");
                        }
                        out.push((kind, Some(code), took));
                    }
                    out
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let all: Vec<_> = results.into_iter().flatten().collect();
    assert_eq!(all.len(), cases);
    let secs = start.elapsed().as_secs_f64();
    let slowest = all.iter().map(|(_, _, d)| d.as_secs_f64()).fold(0.0, f64::max);
    for kind in KINDS {
        let of: Vec<_> = all.iter().filter(|(k, _, _)| *k == kind).collect();
        let mut by_code = [0usize; 5];
        for (_, c, _) in &of {
            by_code[c.unwrap() as usize] += 1;
        }
        eprintln!("fuzz {kind:?}: {} cases, exit codes 0..4: {by_code:?}", of.len());
    }
    eprintln!("fuzz: {cases} cases in {secs:.1} s with {workers} workers (slowest case {slowest:.2} s); every one ended cleanly");
}

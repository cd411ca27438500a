//! Run folders: created exclusively, locked for as long as a process runs them, and stamped
//! with the run's identity so that a resume can only continue the same run.

use crate::results::{self, ResultsError, RunManifest, LOCK_FILE, MANIFEST_FILE};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: the run folder is in use by another vln process ({holder}); wait for it to finish, or run elsewhere", dir.display())]
    Locked { dir: PathBuf, holder: String },
    #[error("{}: cannot resume: {MANIFEST_FILE} is missing or unreadable (not a run folder of this vln version?)", dir.display())]
    NotARun { dir: PathBuf, #[source] source: Box<ResultsError> },
    #[error("{}: cannot resume with a different run; these differ:\n  {}\nstart a new run instead (leave out --resume)", dir.display(), differences.join("\n  "))]
    Mismatch { dir: PathBuf, differences: Vec<String> },
    #[error("{}: no free run folder name (tried {tried} suffixes)", base.display())]
    NoFreeName { base: PathBuf, tried: usize },
    #[error(transparent)]
    Results(#[from] ResultsError),
}

/// An open run folder. The lock is held until this is dropped (or the process dies: the OS
/// releases it, so a killed run can be resumed).
#[derive(Debug)]
pub struct RunFolder {
    pub dir: PathBuf,
    pub manifest: RunManifest,
    _lock: File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FolderError + '_ {
    move |source| FolderError::Io { path: path.to_path_buf(), source }
}

/// Take the folder's lock without waiting; say who holds it when taken.
fn lock(dir: &Path) -> Result<File, FolderError> {
    let path = dir.join(LOCK_FILE);
    let mut file = OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io(&path))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = if holder.trim().is_empty() { "unknown process".to_string() } else { holder.trim().to_string() };
            return Err(FolderError::Locked { dir: dir.to_path_buf(), holder });
        }
        Err(TryLockError::Error(e)) => return Err(io(&path)(e)),
    }
    file.set_len(0).and_then(|_| file.rewind()).and_then(|_| write!(file, "pid {}", std::process::id())).map_err(io(&path))?;
    Ok(file)
}

/// Create `<parent>/<name>`, or `<name>-2`, `<name>-3`, ... when that exists, atomically (the
/// OS refuses to create an existing folder): two runs started in the same second never share
/// a folder.
pub fn create_unique(parent: &Path, name: &str) -> Result<PathBuf, FolderError> {
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    const TRIES: usize = 10_000;
    for k in 1..=TRIES {
        let dir = if k == 1 { parent.join(name) } else { parent.join(format!("{name}-{k}")) };
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io(&dir)(e)),
        }
    }
    Err(FolderError::NoFreeName { base: parent.join(name), tried: TRIES })
}

impl RunFolder {
    /// A new run folder (see [`create_unique`]), locked, with its manifest.
    pub fn create(parent: &Path, name: &str, manifest: RunManifest) -> Result<Self, FolderError> {
        let dir = create_unique(parent, name)?;
        let lock = lock(&dir)?;
        results::io::write_json(&dir.join(MANIFEST_FILE), &manifest)?;
        Ok(RunFolder { dir, manifest, _lock: lock })
    }

    /// An existing folder, to continue the run in it: locked, and only when its identity is
    /// this run's (otherwise the differences are the error).
    pub fn resume(dir: &Path, manifest: RunManifest) -> Result<Self, FolderError> {
        if !dir.is_dir() {
            return Err(io(dir)(std::io::Error::new(std::io::ErrorKind::NotFound, "no such run folder")));
        }
        let lock = lock(dir)?;
        let old = results::io::load_manifest(dir).map_err(|source| FolderError::NotARun { dir: dir.to_path_buf(), source: Box::new(source) })?;
        let shard_name = |s: Option<crate::results::Shard>| s.map_or("the whole run".to_string(), |s| format!("shard {s}"));
        if old.config_hash != manifest.config_hash || old.identity != manifest.identity || old.shard != manifest.shard {
            let mut differences = old.identity.differences(&manifest.identity);
            if old.shard != manifest.shard {
                // a shard resumed as another would record episodes that belong to a third folder
                differences.push(format!("shard: {} (run folder) vs {} (this invocation)", shard_name(old.shard), shard_name(manifest.shard)));
            }
            if differences.is_empty() {
                differences.push(format!("config_hash: {} (run folder) vs {} (this invocation)", old.config_hash, manifest.config_hash));
            }
            return Err(FolderError::Mismatch { dir: dir.to_path_buf(), differences });
        }
        Ok(RunFolder { dir: dir.to_path_buf(), manifest: old, _lock: lock })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{FormatVersion, RunIdentity};

    fn manifest(seed: u64) -> RunManifest {
        let identity = RunIdentity {
            seed,
            episodes: serde_json::json!({"files": ["a.mcap"]}),
            agent: serde_json::json!({"name": "random"}),
            metrics: serde_json::json!({}),
            runtime: serde_json::json!({}),
            episodes_files: vec![],
            captures: vec![],
            models: vec![],
            vln_version: "0".into(),
        };
        RunManifest { format_version: FormatVersion::CURRENT, name: "t".into(), created: "now".into(), config: serde_json::json!({}), threads: 1, config_hash: identity.hash(), identity, shard: None }
    }

    #[test]
    fn names_never_collide_and_a_held_folder_is_refused() {
        let t = tempfile::tempdir().unwrap();
        let a = RunFolder::create(t.path(), "run-20260101-000000", manifest(1)).unwrap();
        let b = RunFolder::create(t.path(), "run-20260101-000000", manifest(1)).unwrap();
        assert_ne!(a.dir, b.dir);
        assert!(b.dir.ends_with("run-20260101-000000-2"), "{}", b.dir.display());
        let e = RunFolder::resume(&a.dir, manifest(1)).unwrap_err();
        assert!(matches!(e, FolderError::Locked { .. }), "{e}");
        assert!(e.to_string().contains(&format!("pid {}", std::process::id())), "{e}");
        drop(a);
        let dir = b.dir.clone();
        drop(b);
        RunFolder::resume(&dir, manifest(1)).unwrap();
    }

    #[test]
    fn resuming_another_run_names_the_differences() {
        let t = tempfile::tempdir().unwrap();
        let dir = RunFolder::create(t.path(), "r", manifest(1)).unwrap().dir;
        let e = RunFolder::resume(&dir, manifest(2)).unwrap_err().to_string();
        assert!(e.contains("seed: 1 (run folder) vs 2 (this invocation)"), "{e}");
        let empty = tempfile::tempdir().unwrap();
        assert!(matches!(RunFolder::resume(empty.path(), manifest(1)).unwrap_err(), FolderError::NotARun { .. }));
    }
}

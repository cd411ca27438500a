//! Reading and writing results files. Every error names the file (and the line of a JSON-lines
//! file); nothing here panics on a damaged file.

use super::{EpisodeKey, EpisodeRecord, RunManifest, RunSummary, MANIFEST_FILE, SUMMARY_FILE};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: line {line}: {source}", path.display())]
    BadLine { path: PathBuf, line: usize, source: serde_json::Error },
    #[error("{}: {source}", path.display())]
    BadFile { path: PathBuf, source: serde_json::Error },
    #[error("{}: line {line}: episode {key} is already recorded on line {first}; the file mixes two runs (or two processes appended to it)", path.display())]
    Duplicate { path: PathBuf, line: usize, key: String, first: usize },
    #[error("{}: line {line}: episode {key} belongs to another run (config hash {found}, this run's is {expected})", path.display())]
    ForeignRecord { path: PathBuf, line: usize, key: String, found: String, expected: String },
    #[error("{}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
}

impl ResultsError {
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ResultsError + '_ {
        move |source| ResultsError::Io { path: path.to_path_buf(), source }
    }
}

/// The complete lines of a JSON-lines file: a last line without its newline is what a killed
/// writer leaves, and is left out.
fn complete_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete.lines().enumerate().map(|(i, l)| (i + 1, l)).filter(|(_, l)| !l.trim().is_empty())
}

/// The records of an `episodes.jsonl`. Two records of one episode are an error naming both
/// lines; with `config_hash`, so is a record of another run.
pub fn read_records_checked(path: &Path, config_hash: Option<&str>) -> Result<Vec<EpisodeRecord>, ResultsError> {
    let bytes = std::fs::read(path).map_err(ResultsError::io(path))?;
    let text = String::from_utf8(bytes).map_err(|e| ResultsError::Invalid { path: path.to_path_buf(), reason: format!("not UTF-8 text ({e})") })?;
    let mut out = Vec::new();
    let mut seen: BTreeMap<EpisodeKey, usize> = BTreeMap::new();
    for (line, text) in complete_lines(&text) {
        let rec: EpisodeRecord = serde_json::from_str(text).map_err(|source| ResultsError::BadLine { path: path.to_path_buf(), line, source })?;
        if let Some(&first) = seen.get(&rec.key()) {
            return Err(ResultsError::Duplicate { path: path.to_path_buf(), line, key: rec.key_string(), first });
        }
        if let Some(expected) = config_hash {
            if rec.config_hash != expected {
                return Err(ResultsError::ForeignRecord { path: path.to_path_buf(), line, key: rec.key_string(), found: rec.config_hash.clone(), expected: expected.into() });
            }
        }
        seen.insert(rec.key(), line);
        out.push(rec);
    }
    Ok(out)
}

/// [`read_records_checked`] without the run check: every record of one file must still come
/// from one run.
pub fn read_records(path: &Path) -> Result<Vec<EpisodeRecord>, ResultsError> {
    let recs = read_records_checked(path, None)?;
    if let Some(first) = recs.first() {
        if let Some((i, r)) = recs.iter().enumerate().find(|(_, r)| r.config_hash != first.config_hash) {
            return Err(ResultsError::ForeignRecord { path: path.to_path_buf(), line: i + 1, key: r.key_string(), found: r.config_hash.clone(), expected: first.config_hash.clone() });
        }
    }
    Ok(recs)
}

/// Appends records, one flushed line each.
pub struct RecordWriter {
    path: PathBuf,
    file: File,
}

impl RecordWriter {
    /// Open for appending; a partial last line from a killed run is cut off first.
    pub fn open(path: &Path) -> Result<Self, ResultsError> {
        let io = ResultsError::io(path);
        if path.exists() {
            let text = std::fs::read(path).map_err(ResultsError::io(path))?;
            let keep = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            if keep != text.len() {
                let f = OpenOptions::new().write(true).open(path).map_err(ResultsError::io(path))?;
                f.set_len(keep as u64).map_err(ResultsError::io(path))?;
            }
        }
        let file = OpenOptions::new().create(true).append(true).open(path).map_err(io)?;
        Ok(Self { path: path.to_path_buf(), file })
    }

    pub fn append(&mut self, rec: &EpisodeRecord) -> Result<(), ResultsError> {
        let mut line = serde_json::to_string(rec).map_err(|source| ResultsError::BadFile { path: self.path.clone(), source })?;
        line.push('\n');
        // One write per line, so a kill leaves at most one partial line at the end.
        self.file.write_all(line.as_bytes()).and_then(|_| self.file.flush()).map_err(ResultsError::io(&self.path))
    }
}

/// Write a file atomically: a temporary file beside it, synced, then renamed over it. A
/// failure (a full disk, say) names the file and leaves any previous version in place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ResultsError> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.partial", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(ResultsError::io(path))
}

/// Write a value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), ResultsError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|source| ResultsError::BadFile { path: path.to_path_buf(), source })?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Read a JSON results file.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, ResultsError> {
    let bytes = std::fs::read(path).map_err(ResultsError::io(path))?;
    serde_json::from_slice(&bytes).map_err(|source| ResultsError::BadFile { path: path.to_path_buf(), source })
}

/// A run's summary from its folder or its summary.json.
pub fn load_summary(path: &Path) -> Result<RunSummary, ResultsError> {
    let file = if path.is_dir() { path.join(SUMMARY_FILE) } else { path.to_path_buf() };
    read_json(&file)
}

/// A run folder's manifest.
pub fn load_manifest(dir: &Path) -> Result<RunManifest, ResultsError> {
    read_json(&dir.join(MANIFEST_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Action, EndReason};
    use crate::results::FormatVersion;

    fn rec(id: &str, hash: &str) -> EpisodeRecord {
        EpisodeRecord {
            format_version: FormatVersion::CURRENT,
            config_hash: hash.into(),
            dataset: "r2r-ce".into(),
            split: "val_seen".into(),
            episode_id: id.into(),
            scene_id: "s".into(),
            language: "en-US".into(),
            metrics: None,
            excluded: Some("test".into()),
            end_reason: Some(EndReason::Stopped),
            trajectory: vec![[0.0, 0.0, 0.0]],
            headings: vec![0.0],
            actions: vec![Action::Stop],
            velocity_commands: Vec::new(),
            agent: serde_json::Value::Null,
        }
    }

    #[test]
    fn a_partial_last_line_is_dropped_and_cut_before_appending() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.jsonl");
        let mut w = RecordWriter::open(&path).unwrap();
        w.append(&rec("1", "h")).unwrap();
        drop(w);
        // A run killed mid-write leaves half a line.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"dataset\": \"r2r").unwrap();
        drop(f);
        assert_eq!(read_records(&path).unwrap().len(), 1);
        let mut w = RecordWriter::open(&path).unwrap();
        w.append(&rec("2", "h")).unwrap();
        let ids: Vec<_> = read_records(&path).unwrap().into_iter().map(|r| r.episode_id).collect();
        assert_eq!(ids, ["1", "2"]);
    }

    #[test]
    fn duplicates_and_foreign_records_are_errors_naming_the_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.jsonl");
        let mut w = RecordWriter::open(&path).unwrap();
        for r in [rec("1", "h"), rec("2", "h"), rec("1", "h")] {
            w.append(&r).unwrap();
        }
        let e = read_records(&path).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("r2r-ce/val_seen/1") && e.contains("line 1"), "{e}");

        let path = dir.path().join("mixed.jsonl");
        let mut w = RecordWriter::open(&path).unwrap();
        w.append(&rec("1", "aaa")).unwrap();
        w.append(&rec("2", "bbb")).unwrap();
        let e = read_records(&path).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("bbb") && e.contains("another run"), "{e}");
        let e = read_records_checked(&path, Some("bbb")).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("aaa"), "{e}");
    }

    #[test]
    fn write_atomic_names_the_file_and_keeps_the_old_version() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("table.md");
        write_atomic(&path, b"one").unwrap();
        let missing = dir.path().join("no/such/dir/table.md");
        let e = write_atomic(&missing, b"two").unwrap_err().to_string();
        assert!(e.contains("no/such/dir/table.md"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"one");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".partial")).collect();
        assert!(leftovers.is_empty());
    }
}

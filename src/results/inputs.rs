//! The inputs a run read, found again from its `run.json`: the episodes files and scene
//! captures its identity lists, at the paths it recorded, each checked against the digest it
//! recorded. The one loader of both `vln report` and `vln export foxglove`, which differ only
//! in what a missing input is ([`IfMissing`]): the report notes it on the page, the export
//! fails.
//!
//! It lives here, below `report` and `run`, because `run` already depends on `report` (the
//! fidelity plots): shared reading must not go the other way.

use super::{EpisodeKey, InputFile};
use crate::format::capture::SceneCapture;
use crate::format::episodes::{DatasetInfo, Episode, EpisodeSet};
use crate::format::FormatError;
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// What a listed input that is not there is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IfMissing {
    /// A note ([`InputNote::Missing`]); the caller goes on without it.
    Note,
    /// An error, as for a file that is there but cannot be read.
    Fail,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    EpisodesFile,
    Capture,
}

impl fmt::Display for InputKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            InputKind::EpisodesFile => "episodes file",
            InputKind::Capture => "scene capture",
        })
    }
}

/// An input that is not as the run read it. Its text says what; each user adds what that
/// means for what it makes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InputNote {
    /// Not there (only with [`IfMissing::Note`]).
    Missing { kind: InputKind, path: PathBuf },
    /// There, with another digest than run.json's: it is used as it is now.
    Changed { kind: InputKind, path: PathBuf, sha256: String, recorded: String },
}

impl InputNote {
    pub fn kind(&self) -> InputKind {
        match self {
            InputNote::Missing { kind, .. } | InputNote::Changed { kind, .. } => *kind,
        }
    }
}

impl fmt::Display for InputNote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InputNote::Missing { kind, path } => write!(f, "{kind} {} is not there", path.display()),
            InputNote::Changed { kind, path, sha256, recorded } => write!(f, "{kind} {} has changed since the run (sha256 {sha256}, run.json has {recorded})", path.display()),
        }
    }
}

/// The sources are boxed: a `FormatError` is large, and every error that wraps this one would
/// carry its size on every `Result` (clippy's `result_large_err`).
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{}: the episodes file {} that run.json lists cannot be read", run_json.display(), path.display())]
    EpisodesFile { run_json: PathBuf, path: PathBuf, #[source] source: Box<FormatError> },
    #[error("{}: the scene capture {} that run.json lists cannot be read", run_json.display(), path.display())]
    Capture { run_json: PathBuf, path: PathBuf, #[source] source: Box<FormatError> },
}

/// One episodes file the run listed, as it is now.
pub struct EpisodesFile {
    pub path: PathBuf,
    pub info: DatasetInfo,
    /// In the file's order.
    pub episodes: Vec<Episode>,
}

/// The run's episodes files that could be read, and their episodes by key.
pub struct RunEpisodes {
    pub files: Vec<EpisodesFile>,
    /// Key -> (file, episode) indices; a key in two files is the later file's, as the run
    /// reads them in order.
    by_key: HashMap<EpisodeKey, (usize, usize)>,
}

impl RunEpisodes {
    /// The episode of `key` and the file it is in.
    pub fn get(&self, key: &EpisodeKey) -> Option<(&Episode, &EpisodesFile)> {
        let &(f, e) = self.by_key.get(key)?;
        let file = &self.files[f];
        Some((&file.episodes[e], file))
    }
}

/// Reads a run's listed inputs: names run.json in its errors, and applies `if_missing`.
#[derive(Debug, Clone)]
pub struct InputReader {
    pub run_json: PathBuf,
    pub if_missing: IfMissing,
}

impl InputReader {
    pub fn new(run_json: &Path, if_missing: IfMissing) -> Self {
        Self { run_json: run_json.to_path_buf(), if_missing }
    }

    /// Whether to go on without `path`, noting it (`IfMissing::Note` and it is not there).
    fn skip_missing(&self, kind: InputKind, path: &Path, notes: &mut Vec<InputNote>) -> bool {
        let skip = self.if_missing == IfMissing::Note && !path.is_file();
        if skip {
            notes.push(InputNote::Missing { kind, path: path.to_path_buf() });
        }
        skip
    }

    /// The episodes files `listed` (run.json's `identity.episodes_files`), in order.
    pub fn episodes(&self, listed: &[InputFile], notes: &mut Vec<InputNote>) -> Result<RunEpisodes, InputError> {
        let mut out = RunEpisodes { files: Vec::new(), by_key: HashMap::new() };
        for f in listed {
            let path = PathBuf::from(&f.path);
            if self.skip_missing(InputKind::EpisodesFile, &path, notes) {
                continue;
            }
            let (set, digest) = EpisodeSet::read_with_digest(&path).map_err(|e| InputError::EpisodesFile { run_json: self.run_json.clone(), path: path.clone(), source: Box::new(e) })?;
            if digest != f.sha256 {
                notes.push(InputNote::Changed { kind: InputKind::EpisodesFile, path: path.clone(), sha256: digest, recorded: f.sha256.clone() });
            }
            let k = out.files.len();
            for (i, ep) in set.episodes.iter().enumerate() {
                out.by_key.insert((set.info.dataset.clone(), set.info.split.clone(), ep.episode_id.clone()), (k, i));
            }
            out.files.push(EpisodesFile { path, info: set.info, episodes: set.episodes });
        }
        Ok(out)
    }

    /// One capture run.json lists, opened (a capture is read whole: the caller decides what
    /// to keep). None: it is not there and `IfMissing::Note`.
    pub fn capture(&self, listed: &InputFile, notes: &mut Vec<InputNote>) -> Result<Option<SceneCapture>, InputError> {
        let path = PathBuf::from(&listed.path);
        if self.skip_missing(InputKind::Capture, &path, notes) {
            return Ok(None);
        }
        let capture = SceneCapture::open(&path).map_err(|e| InputError::Capture { run_json: self.run_json.clone(), path: path.clone(), source: Box::new(e) })?;
        if capture.digest() != listed.sha256 {
            notes.push(InputNote::Changed { kind: InputKind::Capture, path, sha256: capture.digest().to_string(), recorded: listed.sha256.clone() });
        }
        Ok(Some(capture))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_input_is_a_note_or_an_error_naming_run_json_and_the_file() {
        let d = tempfile::tempdir().unwrap();
        let gone = InputFile { path: d.path().join("gone.mcap").to_string_lossy().into_owned(), sha256: "ab".into() };
        let run_json = d.path().join("run.json");
        let mut notes = Vec::new();
        let noting = InputReader::new(&run_json, IfMissing::Note);
        assert!(noting.episodes(std::slice::from_ref(&gone), &mut notes).unwrap().files.is_empty());
        assert!(noting.capture(&gone, &mut notes).unwrap().is_none());
        assert_eq!(notes.iter().map(InputNote::kind).collect::<Vec<_>>(), vec![InputKind::EpisodesFile, InputKind::Capture]);
        assert!(notes[1].to_string().starts_with("scene capture ") && notes[1].to_string().ends_with("gone.mcap is not there"), "{}", notes[1]);

        let failing = InputReader::new(&run_json, IfMissing::Fail);
        let e = failing.episodes(std::slice::from_ref(&gone), &mut notes).err().unwrap().to_string();
        assert!(e.contains("run.json") && e.contains("gone.mcap") && e.contains("episodes file"), "{e}");
        let e = failing.capture(&gone, &mut notes).err().unwrap().to_string();
        assert!(e.contains("run.json") && e.contains("gone.mcap") && e.contains("scene capture"), "{e}");
        assert_eq!(notes.len(), 2, "an error is not also a note");
    }
}

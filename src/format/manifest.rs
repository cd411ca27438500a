//! The manifest of digests for a data directory: which files it holds and their SHA-256, so a
//! regenerated capture can be checked against the committed one byte for byte.

use super::FormatError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const MANIFEST_FILE: &str = "manifest.json";

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Relative path -> { sha256, bytes }.
    pub files: BTreeMap<String, FileDigest>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileDigest {
    pub sha256: String,
    pub bytes: u64,
}

/// One manifest entry that does not hold.
#[derive(Debug, Clone, PartialEq)]
pub enum Mismatch {
    Missing(String),
    Differs { file: String, expected: String, actual: String },
    Unlisted(String),
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Mismatch::Missing(p) => write!(f, "{p}: listed in the manifest but missing"),
            Mismatch::Differs { file, expected, actual } => write!(f, "{file}: sha256 {actual}, manifest says {expected}"),
            Mismatch::Unlisted(p) => write!(f, "{p}: not in the manifest"),
        }
    }
}

pub fn digest_file(path: &Path) -> Result<FileDigest, FormatError> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_path_buf(), source })?;
    Ok(FileDigest { sha256: format!("{:x}", Sha256::digest(&bytes)), bytes: bytes.len() as u64 })
}

/// Which files under a directory its manifest covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The `.mcap` captures and episodes files (`episodes/`: the rest is committed text).
    Captures,
    /// Every file but the manifest itself, symlinks by what they point at (`models/trained/`).
    All,
}

impl Selection {
    fn covers(self, rel: &str) -> bool {
        match self {
            Selection::Captures => rel.ends_with(".mcap"),
            Selection::All => rel != MANIFEST_FILE,
        }
    }
}

/// All `.mcap` files below `dir`, relative, sorted.
pub fn data_files(dir: &Path) -> Result<Vec<String>, FormatError> {
    files_under(dir, Selection::Captures)
}

/// The files below `dir` that `selection` covers, relative, sorted.
pub fn files_under(dir: &Path, selection: Selection) -> Result<Vec<String>, FormatError> {
    fn walk(root: &Path, dir: &Path, selection: Selection, out: &mut Vec<String>) -> Result<(), FormatError> {
        let rd = std::fs::read_dir(dir).map_err(|source| FormatError::Io { path: dir.to_path_buf(), source })?;
        for entry in rd {
            let entry = entry.map_err(|source| FormatError::Io { path: dir.to_path_buf(), source })?;
            let p = entry.path();
            if p.is_dir() {
                walk(root, &p, selection, out)?;
            } else {
                let rel = p.strip_prefix(root).unwrap_or(&p).to_string_lossy().replace('\\', "/");
                if selection.covers(&rel) {
                    out.push(rel);
                }
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, dir, selection, &mut out)?;
    out.sort();
    Ok(out)
}

impl Manifest {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join(MANIFEST_FILE)
    }

    pub fn build(dir: &Path, selection: Selection) -> Result<Self, FormatError> {
        let mut files = BTreeMap::new();
        for rel in files_under(dir, selection)? {
            files.insert(rel.clone(), digest_file(&dir.join(&rel))?);
        }
        Ok(Self { files })
    }

    pub fn load(dir: &Path) -> Result<Self, FormatError> {
        let path = Self::path(dir);
        let text = std::fs::read_to_string(&path).map_err(|source| FormatError::Io { path: path.clone(), source })?;
        serde_json::from_str(&text).map_err(|e| FormatError::bad(&path, "manifest", e))
    }

    pub fn save(&self, dir: &Path) -> Result<(), FormatError> {
        let path = Self::path(dir);
        let text = serde_json::to_string_pretty(self).map_err(|e| FormatError::bad(&path, "manifest", e))? + "\n";
        std::fs::write(&path, text).map_err(|source| FormatError::Io { path, source })
    }

    /// Compare with the files under `dir`.
    pub fn check(&self, dir: &Path, selection: Selection) -> Result<Vec<Mismatch>, FormatError> {
        let mut out = Vec::new();
        for (rel, want) in &self.files {
            let p = dir.join(rel);
            if !p.exists() {
                out.push(Mismatch::Missing(rel.clone()));
                continue;
            }
            let got = digest_file(&p)?;
            if got.sha256 != want.sha256 {
                out.push(Mismatch::Differs { file: rel.clone(), expected: want.sha256.clone(), actual: got.sha256 });
            }
        }
        for rel in files_under(dir, selection)? {
            if !self.files.contains_key(&rel) {
                out.push(Mismatch::Unlisted(rel));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_files_are_covered_links_by_their_target_and_every_change_is_named() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        std::fs::create_dir_all(d.join("shared")).unwrap();
        std::fs::create_dir_all(d.join("etpnav")).unwrap();
        std::fs::write(d.join("shared/clip.onnx"), b"weights").unwrap();
        std::fs::write(d.join("etpnav/planner.onnx"), b"planner").unwrap();
        std::os::unix::fs::symlink("../shared/clip.onnx", d.join("etpnav/clip.onnx")).unwrap();
        let m = Manifest::build(d, Selection::All).unwrap();
        assert_eq!(m.files.keys().collect::<Vec<_>>(), ["etpnav/clip.onnx", "etpnav/planner.onnx", "shared/clip.onnx"]);
        assert_eq!(m.files["etpnav/clip.onnx"], m.files["shared/clip.onnx"]);
        // Captures-only manifests ignore the same folder's files.
        assert!(Manifest::build(d, Selection::Captures).unwrap().files.is_empty());
        m.save(d).unwrap();
        assert_eq!(Manifest::load(d).unwrap().check(d, Selection::All).unwrap(), vec![]);
        // A changed target shows through its link too; an added file is unlisted; a removed one missing.
        std::fs::write(d.join("shared/clip.onnx"), b"other weights").unwrap();
        std::fs::write(d.join("shared/extra.json"), b"{}").unwrap();
        std::fs::remove_file(d.join("etpnav/planner.onnx")).unwrap();
        let bad: Vec<String> = m.check(d, Selection::All).unwrap().iter().map(|x| x.to_string()).collect();
        assert_eq!(bad.len(), 4, "{bad:?}");
        assert!(bad[0].starts_with("etpnav/clip.onnx: sha256"), "{bad:?}");
        assert_eq!(bad[1], "etpnav/planner.onnx: listed in the manifest but missing");
        assert!(bad[2].starts_with("shared/clip.onnx: sha256"), "{bad:?}");
        assert_eq!(bad[3], "shared/extra.json: not in the manifest");
    }
}

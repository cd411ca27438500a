//! The persistent feature store: the frozen encoders' features of lattice views, on disk, reused
//! across runs, configs, planner checkpoints and shards (docs/feature-store.md).
//!
//! A view's feature is a function of the capture's bytes, the lattice node, the heading bucket,
//! the encoder's bytes and how the view is cut and normalised for it. Those make the key: the
//! [`Namespace`] hashes everything but node and heading, and each entry is one file
//! `<root>/v1/<namespace>/<node>/<heading>.feat`. Entries are written to a temporary file and
//! renamed into place, so a reader (another thread, run or shard) sees a whole entry or none;
//! each ends with the SHA-256 of its bytes, and one that fails it is reported, deleted and
//! recomputed, never used.

use super::tensor::Tensor;
use sha2::Digest;
use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// The layout version: the folder under the root. Bump it when the entry format changes.
pub const LAYOUT: &str = "v1";
/// Bump when the views an encoder sees change for the same capture and model: the cube-to-view
/// reprojection, the depth the agent's sensor reports, or `models::preprocess`. Old entries then
/// sit in other namespaces, and `vln cache prune` removes them.
pub const VIEW_PIPELINE_VERSION: u32 = 1;
const MAGIC: &[u8; 4] = b"VLNF";
const ENTRY_VERSION: u32 = 1;
pub const NAMESPACE_FILE: &str = "namespace.json";

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("feature store {}: {source}", path.display())]
    Io { path: PathBuf, #[source] source: std::io::Error },
    #[error("feature store {}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io { path: path.to_path_buf(), source }
}

/// What a namespace's entries were made from, written beside them for `vln cache info`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NamespaceInfo {
    pub scene: String,
    pub capture: String,
    pub capture_sha256: String,
    pub encoder: String,
    pub encoder_sha256: String,
    /// The view as the encoder gets it ("clip-rgb", "imagenet-rgb", "depth-m") and its output.
    pub input: String,
    pub output: String,
    pub heading_buckets: i32,
    pub view_pipeline_version: u32,
}

/// The key of a group of entries: a hash of [`NamespaceInfo`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Namespace {
    pub id: String,
    pub info: NamespaceInfo,
}

impl Namespace {
    pub fn new(info: NamespaceInfo) -> Namespace {
        let canonical = serde_json::to_string(&(
            &info.capture_sha256,
            &info.encoder_sha256,
            &info.input,
            &info.output,
            info.heading_buckets,
            info.view_pipeline_version,
        ))
        .unwrap_or_default();
        let id = crate::results::hex(&sha2::Sha256::digest(canonical.as_bytes()))[..32].to_string();
        Namespace { id, info }
    }
}

/// Counters of one process's use of the store.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StoreStats {
    pub hits: u64,
    pub misses: u64,
    pub writes: u64,
    pub bytes_written: u64,
    /// Entries that failed their checksum (or did not parse): deleted and recomputed.
    pub corrupt: u64,
}

impl StoreStats {
    pub fn hit_rate(&self) -> f64 {
        super::cache::hit_rate(self.hits, self.misses)
    }
}

pub struct FeatureStore {
    root: PathBuf,
    hits: AtomicU64,
    misses: AtomicU64,
    writes: AtomicU64,
    bytes_written: AtomicU64,
    corrupt: AtomicU64,
    /// Namespaces whose `namespace.json` this process has written or found.
    described: Mutex<BTreeSet<String>>,
    /// What went wrong with entries (corrupt ones, failed writes), for the run's warnings.
    problems: Mutex<Vec<String>>,
    temp_counter: AtomicU64,
}

impl std::fmt::Debug for FeatureStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureStore").field("root", &self.root).field("stats", &self.stats()).finish()
    }
}

impl FeatureStore {
    /// The store at `root` (created when missing).
    pub fn open(root: &Path) -> Result<FeatureStore, StoreError> {
        let dir = root.join(LAYOUT);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        Ok(FeatureStore {
            root: root.to_path_buf(),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            writes: AtomicU64::new(0),
            bytes_written: AtomicU64::new(0),
            corrupt: AtomicU64::new(0),
            described: Mutex::new(BTreeSet::new()),
            problems: Mutex::new(Vec::new()),
            temp_counter: AtomicU64::new(0),
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn stats(&self) -> StoreStats {
        StoreStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            writes: self.writes.load(Ordering::Relaxed),
            bytes_written: self.bytes_written.load(Ordering::Relaxed),
            corrupt: self.corrupt.load(Ordering::Relaxed),
        }
    }

    /// The problems met so far (each once), oldest first.
    pub fn problems(&self) -> Vec<String> {
        self.problems.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    fn problem(&self, p: String) {
        let mut v = self.problems.lock().unwrap_or_else(|e| e.into_inner());
        const KEPT: usize = 100;
        if v.len() < KEPT {
            v.push(p);
        }
    }

    pub fn namespace_dir(&self, ns: &Namespace) -> PathBuf {
        self.root.join(LAYOUT).join(&ns.id)
    }

    pub fn entry_path(&self, ns: &Namespace, node: u32, heading: i32) -> PathBuf {
        self.namespace_dir(ns).join(node.to_string()).join(format!("{heading}.feat"))
    }

    /// The stored feature, or None (absent, or corrupt: then it is deleted and counted).
    pub fn get(&self, ns: &Namespace, node: u32, heading: i32) -> Option<Tensor> {
        let path = self.entry_path(ns, node, heading);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(_) => {
                self.misses.fetch_add(1, Ordering::Relaxed);
                return None;
            }
        };
        match decode(&bytes) {
            Ok(t) => {
                self.hits.fetch_add(1, Ordering::Relaxed);
                Some(t)
            }
            Err(reason) => {
                self.corrupt.fetch_add(1, Ordering::Relaxed);
                self.misses.fetch_add(1, Ordering::Relaxed);
                self.problem(format!("{}: {reason}; deleted, the feature is recomputed", path.display()));
                let _ = std::fs::remove_file(&path);
                None
            }
        }
    }

    /// Store a feature. A failure (a full disk, a read-only store) is reported, not an error:
    /// the run goes on with the computed feature, which is what the entry would have held.
    pub fn put(&self, ns: &Namespace, node: u32, heading: i32, t: &Tensor) {
        if let Err(e) = self.try_put(ns, node, heading, t) {
            self.problem(format!("could not store a feature: {e}"));
        }
    }

    fn try_put(&self, ns: &Namespace, node: u32, heading: i32, t: &Tensor) -> Result<(), StoreError> {
        let path = self.entry_path(ns, node, heading);
        let bytes = encode(t).ok_or_else(|| StoreError::Invalid { path: path.clone(), reason: "only float32 features are stored".into() })?;
        self.describe(ns)?;
        let dir = path.parent().unwrap_or(&self.root);
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        self.write_atomic(&path, &bytes)?;
        self.writes.fetch_add(1, Ordering::Relaxed);
        self.bytes_written.fetch_add(bytes.len() as u64, Ordering::Relaxed);
        Ok(())
    }

    /// Write `namespace.json` once per namespace (concurrent writers write the same bytes).
    fn describe(&self, ns: &Namespace) -> Result<(), StoreError> {
        if self.described.lock().unwrap_or_else(|e| e.into_inner()).contains(&ns.id) {
            return Ok(());
        }
        let dir = self.namespace_dir(ns);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = dir.join(NAMESPACE_FILE);
        if !path.exists() {
            let text = serde_json::to_string_pretty(&ns.info).unwrap_or_default() + "\n";
            self.write_atomic(&path, text.as_bytes())?;
        }
        self.described.lock().unwrap_or_else(|e| e.into_inner()).insert(ns.id.clone());
        Ok(())
    }

    /// Temporary file in the same folder, then rename: readers never see part of a file.
    fn write_atomic(&self, path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
        let n = self.temp_counter.fetch_add(1, Ordering::Relaxed);
        let tmp = path.with_extension(format!("tmp.{}.{n}", std::process::id()));
        let result = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(bytes)?;
            std::fs::rename(&tmp, path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result.map_err(io(path))
    }
}

/// `VLNF`, entry version, rank, dims (u32 LE), the f32 data (LE), then SHA-256 of all before.
pub fn encode(t: &Tensor) -> Option<Vec<u8>> {
    let data = t.as_f32()?;
    let mut b = Vec::with_capacity(16 + 4 * t.shape.len() + 4 * data.len() + 32);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&ENTRY_VERSION.to_le_bytes());
    b.extend_from_slice(&(t.shape.len() as u32).to_le_bytes());
    for &d in &t.shape {
        b.extend_from_slice(&(d as u32).to_le_bytes());
    }
    for v in data {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let sum = sha2::Sha256::digest(&b);
    b.extend_from_slice(&sum);
    Some(b)
}

pub fn decode(b: &[u8]) -> Result<Tensor, String> {
    if b.len() < 12 + 32 {
        return Err(format!("{} bytes, shorter than any entry", b.len()));
    }
    let (body, sum) = b.split_at(b.len() - 32);
    if sha2::Sha256::digest(body).as_slice() != sum {
        return Err("checksum mismatch".into());
    }
    if &body[..4] != MAGIC {
        return Err("not a feature entry".into());
    }
    let u32_at = |i: usize| -> Result<u32, String> { body.get(i..i + 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]])).ok_or_else(|| "truncated header".to_string()) };
    let version = u32_at(4)?;
    if version != ENTRY_VERSION {
        return Err(format!("entry version {version}, this vln reads {ENTRY_VERSION}"));
    }
    let rank = u32_at(8)? as usize;
    if rank > 8 {
        return Err(format!("rank {rank}"));
    }
    let shape: Vec<usize> = (0..rank).map(|i| u32_at(12 + 4 * i).map(|d| d as usize)).collect::<Result<_, _>>()?;
    let start = 12 + 4 * rank;
    let n: usize = shape.iter().product();
    if body.len() != start + 4 * n {
        return Err(format!("{} data bytes for shape {shape:?}", body.len().saturating_sub(start)));
    }
    let data = body[start..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Tensor::f32(shape, data).map_err(|e| e.to_string())
}

/// One namespace as `vln cache info` lists it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NamespaceSummary {
    pub id: String,
    pub info: Option<NamespaceInfo>,
    pub entries: u64,
    pub nodes: u64,
    pub bytes: u64,
    /// Seconds since the newest entry was written.
    pub newest_age_s: Option<f64>,
}

/// Every namespace of the store at `root`, with its entries and size.
pub fn scan(root: &Path) -> Result<Vec<NamespaceSummary>, StoreError> {
    let dir = root.join(LAYOUT);
    if !dir.is_dir() {
        return Err(StoreError::Invalid { path: root.to_path_buf(), reason: format!("no {LAYOUT}/ folder: not a feature store") });
    }
    let now = std::time::SystemTime::now();
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).map_err(io(&dir))?.flatten() {
        if !e.path().is_dir() {
            continue;
        }
        let ns_dir = e.path();
        let info = std::fs::read_to_string(ns_dir.join(NAMESPACE_FILE)).ok().and_then(|t| serde_json::from_str(&t).ok());
        let (mut entries, mut nodes, mut bytes, mut newest) = (0u64, 0u64, 0u64, None::<std::time::SystemTime>);
        for node in std::fs::read_dir(&ns_dir).map_err(io(&ns_dir))?.flatten() {
            if !node.path().is_dir() {
                continue;
            }
            nodes += 1;
            for f in std::fs::read_dir(node.path()).map_err(io(&node.path()))?.flatten() {
                if f.path().extension().is_some_and(|x| x == "feat") {
                    if let Ok(m) = f.metadata() {
                        entries += 1;
                        bytes += m.len();
                        if let Ok(t) = m.modified() {
                            newest = Some(newest.map_or(t, |n: std::time::SystemTime| n.max(t)));
                        }
                    }
                }
            }
        }
        let newest_age_s = newest.and_then(|t| now.duration_since(t).ok()).map(|d| d.as_secs_f64());
        out.push(NamespaceSummary { id: e.file_name().to_string_lossy().into_owned(), info, entries, nodes, bytes, newest_age_s });
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(out)
}

/// What `prune` removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pruned {
    pub namespaces: u64,
    pub entries: u64,
    pub bytes: u64,
    /// Temporary files of writers that died before their rename.
    pub temporaries: u64,
    pub corrupt: u64,
}

/// Remove namespaces chosen by `remove` (their whole folder), temporaries left by killed
/// writers, and, with `verify`, every entry that fails its checksum.
pub fn prune(root: &Path, remove: impl Fn(&NamespaceSummary) -> bool, verify: bool) -> Result<Pruned, StoreError> {
    let mut p = Pruned::default();
    for ns in scan(root)? {
        let dir = root.join(LAYOUT).join(&ns.id);
        if remove(&ns) {
            std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
            p.namespaces += 1;
            p.entries += ns.entries;
            p.bytes += ns.bytes;
            continue;
        }
        for node in std::fs::read_dir(&dir).map_err(io(&dir))?.flatten().filter(|n| n.path().is_dir()) {
            for f in std::fs::read_dir(node.path()).map_err(io(&node.path()))?.flatten() {
                let path = f.path();
                let name = f.file_name().to_string_lossy().into_owned();
                if name.contains(".tmp.") {
                    std::fs::remove_file(&path).map_err(io(&path))?;
                    p.temporaries += 1;
                } else if verify && name.ends_with(".feat") {
                    let bytes = std::fs::read(&path).map_err(io(&path))?;
                    if decode(&bytes).is_err() {
                        std::fs::remove_file(&path).map_err(io(&path))?;
                        p.corrupt += 1;
                        p.bytes += bytes.len() as u64;
                    }
                }
            }
        }
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ns(capture: &str) -> Namespace {
        Namespace::new(NamespaceInfo {
            scene: "s".into(),
            capture: "s.mcap".into(),
            capture_sha256: capture.into(),
            encoder: "clip_image".into(),
            encoder_sha256: "e".into(),
            input: "clip-rgb".into(),
            output: "features".into(),
            heading_buckets: 12,
            view_pipeline_version: VIEW_PIPELINE_VERSION,
        })
    }

    #[test]
    fn entries_round_trip_bit_for_bit() {
        let t = Tensor::f32(vec![2, 3], vec![0.1, -0.0, f32::MIN_POSITIVE, 1e30, -7.5, 3.0]).unwrap();
        let back = decode(&encode(&t).unwrap()).unwrap();
        assert_eq!(back.shape, t.shape);
        let bits = |x: &Tensor| x.as_f32().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&t));
    }

    #[test]
    fn a_corrupt_entry_is_detected_deleted_and_counted() {
        let d = tempfile::tempdir().unwrap();
        let s = FeatureStore::open(d.path()).unwrap();
        let n = ns("c");
        let t = Tensor::f32(vec![4], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!(s.get(&n, 7, 3).is_none());
        s.put(&n, 7, 3, &t);
        assert_eq!(s.get(&n, 7, 3).unwrap().as_f32().unwrap(), t.as_f32().unwrap());
        // one flipped bit in the data
        let path = s.entry_path(&n, 7, 3);
        let mut b = std::fs::read(&path).unwrap();
        b[20] ^= 1;
        std::fs::write(&path, &b).unwrap();
        assert!(s.get(&n, 7, 3).is_none());
        assert!(!path.exists(), "deleted");
        let st = s.stats();
        assert_eq!((st.hits, st.misses, st.writes, st.corrupt), (1, 2, 1, 1));
        assert!(s.problems()[0].contains("checksum mismatch"), "{:?}", s.problems());
        // a truncated one (a writer that died mid-write cannot leave one: it writes a temporary)
        s.put(&n, 7, 3, &t);
        let b = std::fs::read(&path).unwrap();
        std::fs::write(&path, &b[..b.len() - 5]).unwrap();
        assert!(s.get(&n, 7, 3).is_none());
        assert_eq!(s.stats().corrupt, 2);
    }

    #[test]
    fn namespaces_separate_captures_and_scan_and_prune_see_them() {
        let d = tempfile::tempdir().unwrap();
        let s = FeatureStore::open(d.path()).unwrap();
        let (a, b) = (ns("a"), ns("b"));
        assert_ne!(a.id, b.id);
        let t = Tensor::f32(vec![2], vec![1.0, 2.0]).unwrap();
        for h in 0..12 {
            s.put(&a, 1, h, &t);
        }
        s.put(&b, 1, 0, &t);
        assert!(s.get(&b, 1, 1).is_none());
        std::fs::write(s.entry_path(&a, 1, 0).with_extension("tmp.1.2"), b"half").unwrap();
        let all = scan(d.path()).unwrap();
        let find = |id: &str| all.iter().find(|x| x.id == id).unwrap();
        assert_eq!((find(&a.id).entries, find(&a.id).nodes), (12, 1));
        assert_eq!(find(&a.id).info.as_ref().unwrap().capture_sha256, "a");
        assert_eq!(find(&b.id).entries, 1);
        let p = prune(d.path(), |x| x.id == b.id, true).unwrap();
        assert_eq!((p.namespaces, p.entries, p.temporaries, p.corrupt), (1, 1, 1, 0));
        assert_eq!(scan(d.path()).unwrap().len(), 1);
        assert!(s.get(&a, 1, 11).is_some());
    }
}

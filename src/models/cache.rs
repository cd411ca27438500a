//! The feature cache: a replayed lattice view is the same image every time an agent sees it, so
//! each (scene, node, heading bucket, encoder) is encoded at most once per run, shared across
//! episodes and threads.
//!
//! With a [`FeatureStore`] (`[runtime] feature_store`), a key the run has not seen is looked up
//! on disk before it is encoded, and what is encoded is written there for later runs.
//!
//! A byte budget bounds the entries held: past it the oldest are dropped (first in, first out)
//! and encoded or read from the store again when asked for. A feature does not depend on when
//! or in which batch it was encoded, so the budget changes speed, never results.
//!
//! Sharded `Mutex<HashMap>` of slots. The first thread to miss a key owns its slot and encodes
//! it (all of one call's misses in one batched model call); a thread that finds a pending slot
//! waits for it, after encoding its own misses, so two threads can never wait on each other.

use std::collections::hash_map::DefaultHasher;
use std::collections::{HashMap, VecDeque};
use std::hash::{Hash, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

use super::batcher::EncoderBatcher;
use super::error::{ModelError, Result};
use super::model::Model;
use super::store::{FeatureStore, Namespace};
use super::tensor::Tensor;

#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FeatureKey {
    pub scene: Arc<str>,
    pub node: u32,
    /// Heading bucket index (e.g. 0..12 for 30 degree views), never a float.
    pub heading: i32,
    pub encoder: Arc<str>,
}

impl FeatureKey {
    pub fn new(scene: &str, node: u32, heading: i32, encoder: &str) -> FeatureKey {
        FeatureKey { scene: scene.into(), node, heading, encoder: encoder.into() }
    }
}

/// One view's features (the model output row, without the batch axis).
pub type Feature = Arc<Tensor>;

enum State {
    Pending,
    Ready(Feature),
    Failed,
}

struct Slot {
    state: Mutex<State>,
    ready: Condvar,
}

impl Slot {
    fn set(&self, s: State) {
        *self.state.lock().unwrap_or_else(|e| e.into_inner()) = s;
        self.ready.notify_all();
    }

    /// The feature if it is ready now.
    fn try_get(&self) -> Option<Feature> {
        match &*self.state.lock().unwrap_or_else(|e| e.into_inner()) {
            State::Ready(f) => Some(f.clone()),
            _ => None,
        }
    }

    fn wait(&self) -> Option<Feature> {
        let mut g = self.state.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            match &*g {
                State::Ready(f) => return Some(f.clone()),
                State::Failed => return None,
                State::Pending => g = self.ready.wait(g).unwrap_or_else(|e| e.into_inner()),
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct CacheStats {
    pub hits: u64,
    pub misses: u64,
    pub entries: u64,
    /// Encoder calls made for misses, the views they encoded, and the largest batch: how well
    /// a step's views fill one model call (what keeps a GPU busy).
    pub batches: u64,
    pub batched_views: u64,
    pub max_batch: u64,
    /// Bytes of the features held now, and the entries dropped to stay within the budget.
    pub bytes: u64,
    pub evictions: u64,
}

/// hits / (hits + misses), 0 before any lookup.
pub fn hit_rate(hits: u64, misses: u64) -> f64 {
    let n = hits + misses;
    if n == 0 {
        0.0
    } else {
        hits as f64 / n as f64
    }
}

impl CacheStats {
    pub fn hit_rate(&self) -> f64 {
        hit_rate(self.hits, self.misses)
    }
}

pub struct FeatureCache {
    enabled: bool,
    store: Option<Arc<FeatureStore>>,
    /// With `[runtime] encoder_batch_views`: misses of all episodes in flight share model calls.
    batcher: Option<Arc<EncoderBatcher>>,
    shards: Vec<Mutex<HashMap<FeatureKey, Arc<Slot>>>>,
    hits: AtomicU64,
    misses: AtomicU64,
    batches: AtomicU64,
    batched_views: AtomicU64,
    max_batch: AtomicU64,
    /// Most bytes of features held (u64::MAX: no limit), the bytes held, and the ready keys
    /// in the order they became ready (what eviction drops first).
    budget: u64,
    bytes: AtomicU64,
    evictions: AtomicU64,
    order: Mutex<VecDeque<(FeatureKey, u64)>>,
}

/// What an entry costs: its floats and the key and slot around them.
fn entry_bytes(f: &Tensor) -> u64 {
    const OVERHEAD: u64 = 160;
    4 * f.len() as u64 + OVERHEAD
}

impl Default for FeatureCache {
    fn default() -> Self {
        FeatureCache::new(true)
    }
}

impl FeatureCache {
    /// `enabled = false` encodes every request (still batched) and stores nothing: the
    /// reference the cached results must equal.
    pub fn new(enabled: bool) -> FeatureCache {
        FeatureCache {
            enabled,
            store: None,
            batcher: None,
            shards: (0..32).map(|_| Mutex::new(HashMap::new())).collect(),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            batches: AtomicU64::new(0),
            batched_views: AtomicU64::new(0),
            max_batch: AtomicU64::new(0),
            budget: u64::MAX,
            bytes: AtomicU64::new(0),
            evictions: AtomicU64::new(0),
            order: Mutex::new(VecDeque::new()),
        }
    }

    /// Hold at most `bytes` of features (None: no limit).
    pub fn with_budget(mut self, bytes: Option<u64>) -> Self {
        self.budget = bytes.unwrap_or(u64::MAX);
        self
    }

    /// Mark a slot ready, account for it, and drop the oldest entries past the budget.
    fn ready(&self, key: &FeatureKey, slot: &Slot, f: Tensor) {
        let size = entry_bytes(&f);
        slot.set(State::Ready(Arc::new(f)));
        if self.budget == u64::MAX {
            self.bytes.fetch_add(size, Ordering::Relaxed);
            return;
        }
        let mut order = self.order.lock().unwrap_or_else(|e| e.into_inner());
        order.push_back((key.clone(), size));
        let mut held = self.bytes.fetch_add(size, Ordering::Relaxed) + size;
        while held > self.budget {
            let Some((old, old_size)) = order.pop_front() else { break };
            // a waiter holding the slot's Arc still gets its feature; later calls recompute it
            self.shard(&old).lock().unwrap_or_else(|e| e.into_inner()).remove(&old);
            held = self.bytes.fetch_sub(old_size, Ordering::Relaxed) - old_size;
            self.evictions.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn count_batch(&self, n: usize) {
        self.batches.fetch_add(1, Ordering::Relaxed);
        self.batched_views.fetch_add(n as u64, Ordering::Relaxed);
        self.max_batch.fetch_max(n as u64, Ordering::Relaxed);
    }

    /// Back the cache with a persistent store (ignored when the cache is disabled: that is the
    /// reference which encodes everything).
    pub fn with_store(mut self, store: Option<Arc<FeatureStore>>) -> Self {
        self.store = store;
        self
    }

    /// Batch encoder calls across the episodes in flight (see [`EncoderBatcher`]).
    pub fn with_batcher(mut self, batcher: Option<Arc<EncoderBatcher>>) -> Self {
        self.batcher = batcher;
        self
    }

    /// An encoder call for misses: through the cross-episode batcher when there is one.
    pub fn run_encoder(&self, model: &Model, input: &str, output: &str, batch: Tensor) -> Result<Tensor> {
        match &self.batcher {
            Some(b) => b.run(model, input, output, batch),
            None => model.run_one(&[(input, &batch)], output),
        }
    }

    pub fn enabled(&self) -> bool {
        self.enabled
    }

    pub fn store(&self) -> Option<&FeatureStore> {
        self.store.as_deref()
    }

    /// The counters as agents report them in `agent_stats.feature_cache`.
    pub fn stats_json(&self) -> serde_json::Value {
        let c = self.stats();
        let mut v = serde_json::json!({
            "enabled": self.enabled, "hits": c.hits, "misses": c.misses, "entries": c.entries, "hit_rate": c.hit_rate(),
            "bytes": c.bytes, "evictions": c.evictions, "budget_bytes": (self.budget != u64::MAX).then_some(self.budget),
            "encoder_batches": c.batches, "mean_batch": if c.batches == 0 { 0.0 } else { c.batched_views as f64 / c.batches as f64 }, "max_batch": c.max_batch,
        });
        if let Some(s) = &self.store {
            let st = s.stats();
            v["store"] = serde_json::json!({
                "root": s.root().display().to_string(),
                "hits": st.hits, "misses": st.misses, "hit_rate": st.hit_rate(), "writes": st.writes,
                "bytes_written": st.bytes_written, "corrupt": st.corrupt, "problems": s.problems(),
            });
        }
        if let Some(b) = &self.batcher {
            v["cross_episode"] = b.stats().json(&b.options());
        }
        v
    }

    fn shard(&self, k: &FeatureKey) -> &Mutex<HashMap<FeatureKey, Arc<Slot>>> {
        let mut h = DefaultHasher::new();
        k.hash(&mut h);
        &self.shards[(h.finish() as usize) % self.shards.len()]
    }

    pub fn stats(&self) -> CacheStats {
        let entries = self.shards.iter().map(|s| s.lock().unwrap_or_else(|e| e.into_inner()).len() as u64).sum();
        CacheStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            entries,
            batches: self.batches.load(Ordering::Relaxed),
            batched_views: self.batched_views.load(Ordering::Relaxed),
            max_batch: self.max_batch.load(Ordering::Relaxed),
            bytes: self.bytes.load(Ordering::Relaxed),
            evictions: self.evictions.load(Ordering::Relaxed),
        }
    }

    pub fn clear(&self) {
        for s in &self.shards {
            s.lock().unwrap_or_else(|e| e.into_inner()).clear();
        }
        self.order.lock().unwrap_or_else(|e| e.into_inner()).clear();
        self.bytes.store(0, Ordering::Relaxed);
    }

    /// Features for `keys`, in order. `compute` gets the keys that must be encoded (each once,
    /// in first-seen order) and returns one feature per key, in the same order.
    pub fn get_or_compute<F>(&self, keys: &[FeatureKey], compute: F) -> Result<Vec<Feature>>
    where
        F: FnOnce(&[FeatureKey]) -> Result<Vec<Tensor>>,
    {
        self.get_or_compute_stored(keys, || None, compute)
    }

    /// As [`get_or_compute`](Self::get_or_compute); with a store and a namespace (the keys'
    /// capture, encoder and view pipeline: lattice views only), misses are read from the store
    /// first and what is encoded is written to it. `ns` is asked only when a key missed here.
    pub fn get_or_compute_stored<F, N>(&self, keys: &[FeatureKey], ns: N, compute: F) -> Result<Vec<Feature>>
    where
        F: FnOnce(&[FeatureKey]) -> Result<Vec<Tensor>>,
        N: FnOnce() -> Option<Namespace>,
    {
        if !self.enabled {
            let mut uniq: Vec<FeatureKey> = Vec::new();
            let mut pos = Vec::with_capacity(keys.len());
            for k in keys {
                let i = uniq.iter().position(|u| u == k).unwrap_or_else(|| {
                    uniq.push(k.clone());
                    uniq.len() - 1
                });
                pos.push(i);
            }
            self.misses.fetch_add(uniq.len() as u64, Ordering::Relaxed);
            self.hits.fetch_add((keys.len() - uniq.len()) as u64, Ordering::Relaxed);
            self.count_batch(uniq.len());
            let feats: Vec<Feature> = check_count(compute(&uniq)?, uniq.len())?.into_iter().map(Arc::new).collect();
            return Ok(pos.into_iter().map(|i| feats[i].clone()).collect());
        }
        // 1. claim or find a slot per key
        let mut slots: Vec<Arc<Slot>> = Vec::with_capacity(keys.len());
        let mut owned: Vec<(FeatureKey, Arc<Slot>)> = Vec::new();
        for k in keys {
            let mut shard = self.shard(k).lock().unwrap_or_else(|e| e.into_inner());
            let slot = match shard.get(k) {
                Some(s) => s.clone(),
                None => {
                    let s = Arc::new(Slot { state: Mutex::new(State::Pending), ready: Condvar::new() });
                    shard.insert(k.clone(), s.clone());
                    owned.push((k.clone(), s.clone()));
                    s
                }
            };
            slots.push(slot);
        }
        self.misses.fetch_add(owned.len() as u64, Ordering::Relaxed);
        self.hits.fetch_add((keys.len() - owned.len()) as u64, Ordering::Relaxed);
        // 2. read what the store has of what this call owns
        let ns = match (&self.store, owned.is_empty()) {
            (Some(_), false) => ns(),
            _ => None,
        };
        let store = self.store.as_deref().zip(ns.as_ref());
        if let Some((store, ns)) = store {
            owned.retain(|(k, slot)| match store.get(ns, k.node, k.heading) {
                Some(f) => {
                    self.ready(k, slot, f);
                    false
                }
                None => true,
            });
        }
        // 3. encode the rest, before waiting on anyone else
        if !owned.is_empty() {
            self.count_batch(owned.len());
            let miss_keys: Vec<FeatureKey> = owned.iter().map(|(k, _)| k.clone()).collect();
            match compute(&miss_keys).and_then(|v| check_count(v, miss_keys.len())) {
                Ok(feats) => {
                    for ((k, slot), f) in owned.iter().zip(feats) {
                        if let Some((store, ns)) = store {
                            store.put(ns, k.node, k.heading, &f);
                        }
                        self.ready(k, slot, f);
                    }
                }
                Err(e) => {
                    // forget the failed keys so a later call can retry; wake the waiters
                    for (k, slot) in &owned {
                        self.shard(k).lock().unwrap_or_else(|e| e.into_inner()).remove(k);
                        slot.set(State::Failed);
                    }
                    return Err(e);
                }
            }
        }
        // 4. collect (waiting for slots other threads are encoding; a batcher counts this
        // episode as waiting meanwhile, so the batch that holds those views does not wait for it)
        slots
            .iter()
            .zip(keys)
            .map(|(s, k)| {
                let got = match (s.try_get(), &self.batcher) {
                    (Some(f), _) => Some(f),
                    (None, Some(b)) => b.waiting(|| s.wait()),
                    (None, None) => s.wait(),
                };
                got.ok_or_else(|| {
                    ModelError::Invalid(format!("encoding {k:?} failed in another thread (its error was reported there)"))
                })
            })
            .collect()
    }

    /// Encode views through `model` with the cache: `make_input` builds one view's input (with
    /// a leading batch axis of 1) for a missing key; all misses go through one model call, and
    /// the rows of output `output` come back in key order.
    pub fn encode<F>(&self, model: &Model, input: &str, output: &str, keys: &[FeatureKey], make_input: F) -> Result<Vec<Feature>>
    where
        F: Fn(&FeatureKey) -> Result<Tensor>,
    {
        self.get_or_compute(keys, |miss| {
            let parts: Vec<Tensor> = miss.iter().map(&make_input).collect::<Result<_>>()?;
            let out = self.run_encoder(model, input, output, Tensor::concat(&parts)?)?;
            split_rows(out)
        })
    }
}

fn check_count(v: Vec<Tensor>, n: usize) -> Result<Vec<Tensor>> {
    if v.len() != n {
        return Err(ModelError::Invalid(format!("encoder returned {} features for {n} views", v.len())));
    }
    Ok(v)
}

/// (M, ...) -> M tensors of shape (...).
pub fn split_rows(t: Tensor) -> Result<Vec<Tensor>> {
    let n = *t.shape.first().ok_or_else(|| ModelError::Invalid("scalar output".into()))?;
    let row = t.row_len();
    let shape: Vec<usize> = t.shape[1..].to_vec();
    let data = t.into_f32().ok_or_else(|| ModelError::Invalid("features must be float32".into()))?;
    (0..n).map(|i| Tensor::f32(shape.clone(), data[i * row..(i + 1) * row].to_vec())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    fn feat(k: &FeatureKey) -> Tensor {
        Tensor::f32(vec![2], vec![k.node as f32, k.heading as f32]).unwrap()
    }

    #[test]
    fn each_key_is_computed_once_and_order_is_kept() {
        let c = FeatureCache::new(true);
        let calls = AtomicUsize::new(0);
        let keys: Vec<FeatureKey> = (0..5).map(|h| FeatureKey::new("s", 1, h, "clip")).collect();
        let f = |m: &[FeatureKey]| {
            calls.fetch_add(m.len(), Ordering::SeqCst);
            Ok(m.iter().map(feat).collect())
        };
        let a = c.get_or_compute(&keys, f).unwrap();
        let rev: Vec<FeatureKey> = keys.iter().rev().cloned().collect();
        let b = c.get_or_compute(&rev, f).unwrap();
        assert_eq!(calls.load(Ordering::SeqCst), 5);
        for (i, k) in keys.iter().enumerate() {
            assert_eq!(*a[i], feat(k));
            assert_eq!(*b[4 - i], feat(k));
        }
        let s = c.stats();
        assert_eq!((s.hits, s.misses, s.entries), (5, 5, 5));
        assert_eq!((s.batches, s.batched_views, s.max_batch), (1, 5, 5), "one model call for the five misses, none for the hits");
        assert!((s.hit_rate() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn encoder_name_is_part_of_the_key() {
        let c = FeatureCache::new(true);
        let k1 = [FeatureKey::new("s", 1, 0, "clip")];
        let k2 = [FeatureKey::new("s", 1, 0, "depth")];
        c.get_or_compute(&k1, |m| Ok(m.iter().map(feat).collect())).unwrap();
        c.get_or_compute(&k2, |m| Ok(m.iter().map(feat).collect())).unwrap();
        assert_eq!(c.stats().misses, 2);
    }

    #[test]
    fn failures_are_not_cached_and_waiters_wake() {
        let c = FeatureCache::new(true);
        let k = [FeatureKey::new("s", 1, 0, "clip")];
        assert!(c.get_or_compute(&k, |_| Err(ModelError::Invalid("boom".into()))).is_err());
        assert_eq!(c.stats().entries, 0);
        let ok = c.get_or_compute(&k, |m| Ok(m.iter().map(feat).collect())).unwrap();
        assert_eq!(*ok[0], feat(&k[0]));
        // a wrong count is an error, not a panic
        let k2 = [FeatureKey::new("s", 2, 0, "clip")];
        assert!(c.get_or_compute(&k2, |_| Ok(vec![])).is_err());
    }

    #[test]
    fn threads_share_one_encoding_per_key() {
        use rayon::prelude::*;
        let c = FeatureCache::new(true);
        let calls = AtomicUsize::new(0);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        pool.install(|| {
            (0..64).into_par_iter().for_each(|i| {
                let keys: Vec<FeatureKey> = (0..12).map(|h| FeatureKey::new("s", (i % 4) as u32, h, "clip")).collect();
                let got = c
                    .get_or_compute(&keys, |m| {
                        calls.fetch_add(m.len(), Ordering::SeqCst);
                        std::thread::sleep(std::time::Duration::from_millis(1));
                        Ok(m.iter().map(feat).collect())
                    })
                    .unwrap();
                for (k, f) in keys.iter().zip(&got) {
                    assert_eq!(**f, feat(k));
                }
            })
        });
        assert_eq!(calls.load(Ordering::SeqCst), 48);
        let s = c.stats();
        assert_eq!(s.misses, 48);
        assert_eq!(s.hits + s.misses, 64 * 12);
    }

    #[test]
    fn the_budget_drops_the_oldest_entries_and_they_come_back_equal() {
        // each feature is 2 floats: 8 bytes plus the overhead
        let one = entry_bytes(&Tensor::f32(vec![2], vec![0.0, 0.0]).unwrap());
        let c = FeatureCache::new(true).with_budget(Some(3 * one));
        let calls = AtomicUsize::new(0);
        let f = |m: &[FeatureKey]| {
            calls.fetch_add(m.len(), Ordering::SeqCst);
            Ok(m.iter().map(feat).collect())
        };
        let keys: Vec<FeatureKey> = (0..5).map(|h| FeatureKey::new("s", 1, h, "clip")).collect();
        c.get_or_compute(&keys, f).unwrap();
        let s = c.stats();
        assert_eq!((s.entries, s.evictions, s.bytes), (3, 2, 3 * one));
        // the newest three are held; the two oldest are encoded again, with the same values
        let again = c.get_or_compute(&keys[2..], f).unwrap();
        assert_eq!(calls.load(Ordering::SeqCst), 5);
        let back = c.get_or_compute(&keys[..2], f).unwrap();
        assert_eq!(calls.load(Ordering::SeqCst), 7);
        assert_eq!(*back[0], feat(&keys[0]));
        assert_eq!(*again[2], feat(&keys[4]));
        assert!(c.stats().bytes <= 3 * one);
    }

    #[test]
    fn disabled_cache_computes_every_call() {
        let c = FeatureCache::new(false);
        let k: Vec<FeatureKey> = vec![FeatureKey::new("s", 1, 0, "clip"), FeatureKey::new("s", 1, 0, "clip")];
        let calls = AtomicUsize::new(0);
        for _ in 0..2 {
            let got = c
                .get_or_compute(&k, |m| {
                    calls.fetch_add(m.len(), Ordering::SeqCst);
                    Ok(m.iter().map(feat).collect())
                })
                .unwrap();
            assert_eq!(*got[1], feat(&k[1]));
        }
        assert_eq!(calls.load(Ordering::SeqCst), 2);
        assert_eq!(c.stats().entries, 0);
    }
}

//! Agents: what acts in the replay environment. Each pipeline is an `AgentFactory` built once
//! per run from the config (through the [`registry`]), making one `Agent` per episode.
//!
//! The parts pipelines share live beside them, not inside one of them: `perception` (views,
//! encoders, model folders), `control` (low-level controllers), `episode` (per-episode state)
//! and `options`; maps are in `crate::maps`.

pub mod control;
pub mod episode;
pub mod etpnav;
pub mod fild;
pub mod monovln;
pub mod mvtopo;
pub mod options;
pub mod ovlmap;
pub mod perception;
pub mod reference;
pub mod registry;
pub mod smart;

pub use episode::EpisodeState;
pub use registry::{AgentSpec, OptionSpec};

use crate::env::ReplayEnv;
use crate::format::episodes::Episode;
use crate::nav::geodesic::DistanceField;

/// What an agent may know about its episode. `goal_field` is privileged: only oracles use it.
pub struct EpisodeContext<'a> {
    pub episode: &'a Episode,
    pub goal_field: &'a DistanceField,
    /// Seed for any randomness of this episode (derived from the run seed and episode id).
    pub seed: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("unknown agent `{name}` (registered: {known}; `vln agents` lists them with their options)")]
    Unknown { name: String, known: String },
    #[error("agent option `{key}`: {reason}")]
    Option { key: String, reason: String },
    #[error(transparent)]
    Format(#[from] crate::format::FormatError),
    #[error(transparent)]
    Model(#[from] crate::models::ModelError),
    #[error("{0}")]
    Failed(String),
    #[error(transparent)]
    ActionSpace(#[from] crate::env::ActionSpaceMismatch),
    #[error(transparent)]
    Env(#[from] crate::env::replay::EnvError),
}

pub trait Agent {
    /// Act until the episode ends. Extra per-episode output (traces) goes in the return value.
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError>;
}

/// Built once per run; shared by the worker threads.
pub trait AgentFactory: Send + Sync {
    fn name(&self) -> &str;
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError>;
    /// The run's folder, once it exists: a factory may keep per-run products there (SMART's
    /// scene explorations), so a resumed run reuses them.
    fn use_run_folder(&self, _dir: &std::path::Path) {}
    /// Run-level statistics for the summary (feature cache hit rate, model timings).
    fn stats(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// What a factory may need from the run besides its own options.
#[derive(Debug, Clone)]
pub struct BuildContext {
    /// Total threads of the run: rayon workers x ONNX Runtime intra-op threads stay within it.
    pub threads: usize,
    /// Episode workers running agents concurrently.
    pub workers: usize,
    pub seed: u64,
    /// `runtime.library`: the libonnxruntime.so to load (None: ORT_DYLIB_PATH, then .venv).
    pub ort_library: Option<std::path::PathBuf>,
    /// `runtime.device`: where the models' sessions run.
    pub device: crate::models::Device,
    /// Every model the factory loads is logged here, for the run's record.
    pub models: ModelLog,
    /// `runtime.feature_store`: frozen encoders' features of lattice views kept across runs.
    pub feature_store: Option<std::sync::Arc<crate::models::FeatureStore>>,
    /// `runtime.feature_cache_mb` in bytes: the in-memory feature cache's budget (None: none).
    pub feature_cache_bytes: Option<u64>,
    /// `runtime.encoder_batch_views`: view-encoder calls batched across the episodes in flight.
    pub encoder_batcher: Option<std::sync::Arc<crate::models::EncoderBatcher>>,
}

impl BuildContext {
    /// A feature cache as the run's runtime settings want it (store, budget).
    pub fn feature_cache(&self, enabled: bool) -> crate::models::FeatureCache {
        crate::models::FeatureCache::new(enabled).with_store(self.feature_store.clone()).with_budget(self.feature_cache_bytes).with_batcher(self.encoder_batcher.clone())
    }
}

impl BuildContext {
    pub fn new(threads: usize, seed: u64) -> Self {
        BuildContext { threads, workers: threads, seed, ort_library: None, device: Default::default(), models: ModelLog::default(), feature_store: None, feature_cache_bytes: None, encoder_batcher: None }
    }
}

/// The models a factory loaded (path, contract, `vln.*` metadata, digest) and the runtime they
/// run on, shared by the clones of a [`BuildContext`].
#[derive(Debug, Clone, Default)]
pub struct ModelLog(std::sync::Arc<std::sync::Mutex<Vec<crate::results::ModelInfo>>>, std::sync::Arc<std::sync::Mutex<Option<crate::results::RuntimeInfo>>>);

impl ModelLog {
    /// Log `model`; its file's SHA-256 (empty when the file cannot be read again).
    pub fn record(&self, model: &crate::models::Model) -> String {
        use sha2::Digest;
        let sha256 = std::fs::read(&model.path).map(|b| crate::results::hex(&sha2::Sha256::digest(&b))).unwrap_or_default();
        let info = crate::results::ModelInfo {
            path: model.path.display().to_string(),
            sha256: sha256.clone(),
            contract: model.contract.name.to_string(),
            size: model.meta("vln.size").unwrap_or("").to_string(),
            variant: model.meta("vln.variant").unwrap_or("").to_string(),
        };
        let mut v = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if !v.iter().any(|m| m.path == info.path) {
            v.push(info);
        }
        sha256
    }

    /// The runtime a model folder opened (one per process: every folder shares it).
    pub fn record_runtime(&self, rt: &crate::models::Runtime) {
        let info = crate::results::RuntimeInfo {
            device: rt.opts.device.name().into(),
            execution_provider: rt.opts.device.execution_provider().into(),
            library: rt.library.display().to_string(),
        };
        *self.1.lock().unwrap_or_else(|e| e.into_inner()) = Some(info);
    }

    pub fn runtime(&self) -> Option<crate::results::RuntimeInfo> {
        self.1.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The logged models, sorted by path.
    pub fn models(&self) -> Vec<crate::results::ModelInfo> {
        let mut v = self.0.lock().unwrap_or_else(|e| e.into_inner()).clone();
        v.sort_by(|a, b| a.path.cmp(&b.path));
        v
    }
}

/// Build the agent a config names. `options` is the config's `[agent]` table minus `name`.
pub fn build(name: &str, options: &toml::Table, ctx: &BuildContext) -> Result<Box<dyn AgentFactory>, AgentError> {
    registry::build(name, options, ctx)
}

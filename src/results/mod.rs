//! The on-disk results of a run, as one versioned format (docs/results.md; JSON schemas in
//! docs/schemas/). Everything that writes or reads a run folder, a baseline or an ablation
//! goes through these types, so the runner (`run`) and the tables (`report`) share them
//! without depending on each other.
//!
//! A run folder holds `run.json` ([`RunManifest`]: what the run is), `episodes.jsonl` (one
//! [`EpisodeRecord`] per finished episode, appended as it finishes), `summary.json`
//! ([`RunSummary`]), the tables, and `.lock` while a process runs it.

pub mod comparison;
pub mod inputs;
pub mod io;
pub mod shard;
pub mod summarize;
pub mod version;

pub use io::{ResultsError, RecordWriter};
pub use shard::Shard;
pub use summarize::summarize;
pub use version::FormatVersion;

use crate::env::{Action, EndReason};
use crate::geometry::Point3;
use crate::metrics::{EpisodeMetrics, Summary};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

pub const MANIFEST_FILE: &str = "run.json";
pub const EPISODES_FILE: &str = "episodes.jsonl";
pub const SUMMARY_FILE: &str = "summary.json";
pub const LOCK_FILE: &str = ".lock";

/// What identifies an episode across a run: the dataset, the split and the episode id.
pub type EpisodeKey = (String, String, String);

/// "dataset/split/episode_id", as baselines and messages name an episode.
pub fn key_string(k: &EpisodeKey) -> String {
    format!("{}/{}/{}", k.0, k.1, k.2)
}

/// A file a run read, with its content digest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct InputFile {
    pub path: String,
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
}

/// An ONNX model a run's agent loaded, with the `vln.*` metadata its builder wrote.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ModelInfo {
    pub path: String,
    pub sha256: String,
    pub contract: String,
    /// `vln.size`: tiny, reference, synthetic (stand-ins), trained, checkpoint; empty when the
    /// file carries none.
    pub size: String,
    pub variant: String,
}

/// The ONNX Runtime a run's models ran on: what a user checks to see that the GPU was used.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct RuntimeInfo {
    /// `[runtime] device`: "cpu" or "cuda".
    pub device: String,
    /// The provider every session registered ("CPUExecutionProvider", "CUDAExecutionProvider";
    /// CUDA is registered with error-on-failure, so a run that has it did not fall back).
    pub execution_provider: String,
    /// The libonnxruntime.so loaded.
    pub library: String,
}

/// Everything that decides a run's per-episode results. Two runs with equal identities give
/// equal records; `--resume` requires it, and its hash stamps every record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunIdentity {
    pub seed: u64,
    /// `[episodes]` after command-line overrides (`--limit`), without the run's name.
    pub episodes: serde_json::Value,
    pub agent: serde_json::Value,
    pub metrics: serde_json::Value,
    /// The ONNX Runtime library and device, which can change model outputs.
    pub runtime: serde_json::Value,
    pub episodes_files: Vec<InputFile>,
    pub captures: Vec<InputFile>,
    pub models: Vec<ModelInfo>,
    pub vln_version: String,
}

impl RunIdentity {
    /// SHA-256 of the identity's canonical JSON (object keys sorted), hex.
    pub fn hash(&self) -> String {
        use sha2::Digest;
        let canonical = serde_json::to_value(self).map(|v| v.to_string()).unwrap_or_default();
        hex(&sha2::Sha256::digest(canonical.as_bytes()))
    }

    /// The differences to another identity, one line per leaf that differs ("agent.name: ...").
    pub fn differences(&self, other: &RunIdentity) -> Vec<String> {
        let a = serde_json::to_value(self).unwrap_or_default();
        let b = serde_json::to_value(other).unwrap_or_default();
        let mut out = Vec::new();
        diff_values("", &a, &b, &mut out);
        out
    }
}

fn diff_values(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let null = Value::Null;
                diff_values(&join(k), x.get(k).unwrap_or(&null), y.get(k).unwrap_or(&null), out);
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                diff_values(&format!("{path}[{i}]"), p, q, out);
            }
        }
        _ if a != b => out.push(format!("{path}: {a} (run folder) vs {b} (this invocation)")),
        _ => {}
    }
}

/// The bootstrap seed and resample count a run's effective config (`run.json`'s `config`)
/// gives its intervals: `seed`, and `[metrics] bootstrap_resamples` or the default.
pub fn bootstrap_settings(config: &serde_json::Value) -> (u64, usize) {
    let seed = config.get("seed").and_then(|s| s.as_u64()).unwrap_or(0);
    let resamples = config.get("metrics").and_then(|m| m.get("bootstrap_resamples")).and_then(|r| r.as_u64()).map_or(crate::metrics::aggregate::BOOTSTRAP_RESAMPLES, |r| r as usize).max(1);
    (seed, resamples)
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// `run.json`: written when a run folder is created, read by `--resume`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunManifest {
    pub format_version: FormatVersion,
    pub name: String,
    /// When the folder was created, RFC 3339 UTC.
    pub created: String,
    /// The effective config (the file after command-line overrides), as JSON.
    pub config: serde_json::Value,
    /// Threads the run was started with (results do not depend on it).
    pub threads: usize,
    pub identity: RunIdentity,
    /// [`RunIdentity::hash`] of `identity`.
    pub config_hash: String,
    /// The shard this folder holds (`vln eval --shard`); absent for a whole run. Not part of the
    /// identity: every shard's records carry the whole run's hash, so `vln merge` can join them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
}

/// One finished episode: a line of `episodes.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeRecord {
    pub format_version: FormatVersion,
    /// The run's [`RunIdentity::hash`]: records of different runs never mix in one folder.
    pub config_hash: String,
    pub dataset: String,
    pub split: String,
    pub episode_id: String,
    pub scene_id: String,
    pub language: String,
    /// None when the episode was excluded (see `excluded`).
    pub metrics: Option<EpisodeMetrics>,
    pub excluded: Option<String>,
    pub end_reason: Option<EndReason>,
    /// Agent positions after reset and after every action.
    pub trajectory: Vec<Point3>,
    pub headings: Vec<f64>,
    pub actions: Vec<Action>,
    /// A velocity episode's habitat commands `[linear, angular]` in [-1, 1], one per step
    /// (`actions` is empty then); absent for discrete episodes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub velocity_commands: Vec<[f64; 2]>,
    /// Agent-specific trace (graphs, chosen goals); null for the reference agents.
    #[serde(default)]
    pub agent: serde_json::Value,
}

impl EpisodeRecord {
    /// A record of `episode` with nothing measured yet.
    pub fn new(config_hash: &str, dataset: &str, split: &str, episode: &crate::format::episodes::Episode) -> Self {
        Self {
            format_version: FormatVersion::CURRENT,
            config_hash: config_hash.into(),
            dataset: dataset.into(),
            split: split.into(),
            episode_id: episode.episode_id.clone(),
            scene_id: episode.scene_id.clone(),
            language: episode.instruction.language.clone(),
            metrics: None,
            excluded: None,
            end_reason: None,
            trajectory: Vec::new(),
            headings: Vec::new(),
            actions: Vec::new(),
            velocity_commands: Vec::new(),
            agent: serde_json::Value::Null,
        }
    }

    pub fn key(&self) -> EpisodeKey {
        (self.dataset.clone(), self.split.clone(), self.episode_id.clone())
    }

    /// "dataset/split/episode_id", as baselines and messages name an episode.
    pub fn key_string(&self) -> String {
        key_string(&self.key())
    }

    pub fn succeeded(&self) -> Option<bool> {
        self.metrics.as_ref().map(|m| m.sr > 0.5)
    }
}

/// One row of a run's table: a split, or a split and language.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SummaryRow {
    pub dataset: String,
    pub split: String,
    pub language: Option<String>,
    pub summary: Summary,
}

impl SummaryRow {
    /// "dataset/split" or "dataset/split/language".
    pub fn label(&self) -> String {
        match &self.language {
            Some(l) => format!("{}/{}/{l}", self.dataset, self.split),
            None => format!("{}/{}", self.dataset, self.split),
        }
    }
}

/// `summary.json`: written atomically when a run ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunSummary {
    pub format_version: FormatVersion,
    pub config_hash: String,
    pub name: String,
    pub agent: String,
    pub convention: String,
    pub seed: u64,
    pub threads: usize,
    pub episodes_files: Vec<String>,
    /// Where the episodes came from (each file's `source`): says whether data is synthetic.
    pub data_sources: Vec<String>,
    /// The models the agent loaded (empty for the reference agents).
    pub models: Vec<ModelInfo>,
    /// Where the models ran; absent when the agent loaded none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<RuntimeInfo>,
    pub rows: Vec<SummaryRow>,
    /// Episodes this invocation ran (a resumed run counts only the new ones).
    pub episodes_run: usize,
    /// Episodes in the results, old and new.
    pub episodes_total: usize,
    pub wall_seconds: f64,
    pub episodes_per_second: f64,
    /// The agent's run-level statistics (feature cache hit rate, ...); null when it has none.
    #[serde(default)]
    pub agent_stats: serde_json::Value,
    pub vln_version: String,
    /// Set when this summary covers one shard of the run only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    /// For a run joined by `vln merge`: the shard folders it was made from.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub merged_from: Vec<String>,
}

/// A committed baseline for `vln regress`: a run's summary and each episode's success.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Baseline {
    pub format_version: FormatVersion,
    pub summary: RunSummary,
    /// "dataset/split/episode_id" -> success.
    pub success: BTreeMap<String, bool>,
}

/// `ablation.json`: the variants of a `vln ablate` run and their summaries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AblationSummary {
    pub format_version: FormatVersion,
    pub name: String,
    /// The base config's path, or "inline".
    pub base: String,
    pub paper: Option<String>,
    pub table: Option<String>,
    #[serde(default)]
    pub metrics: Vec<String>,
    pub variants: Vec<VariantSummary>,
    /// Every variant against the first (the base row), paired over the episodes both scored.
    #[serde(default)]
    pub differences: Vec<VariantDifference>,
}

/// One variant minus the base variant on one split: per metric the mean paired difference and
/// its paired bootstrap 95 % interval (rates as fractions, TL and NE in metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VariantDifference {
    pub variant: String,
    pub base: String,
    pub dataset: String,
    pub split: String,
    /// Episodes both scored.
    pub episodes: usize,
    /// Episodes whose success flipped from failure to success, and back.
    pub gained: usize,
    pub lost: usize,
    pub metrics: BTreeMap<String, crate::metrics::PairedDifference>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VariantSummary {
    pub name: String,
    pub row: Option<String>,
    /// The overrides, flattened to dotted keys.
    #[schemars(with = "BTreeMap<String, serde_json::Value>")]
    pub overrides: BTreeMap<String, toml::Value>,
    /// The effective config (base plus overrides).
    #[schemars(with = "serde_json::Value")]
    pub config: toml::Table,
    #[schemars(with = "serde_json::Value")]
    pub agent_options: toml::Table,
    pub run_dir: PathBuf,
    pub summary: RunSummary,
}

/// The JSON schema of every results file, by file name, for docs/schemas/.
pub fn schemas() -> Vec<(&'static str, serde_json::Value)> {
    let s = |schema: schemars::Schema| serde_json::to_value(schema).unwrap_or_default();
    vec![
        ("run.schema.json", s(schemars::schema_for!(RunManifest))),
        ("episode-record.schema.json", s(schemars::schema_for!(EpisodeRecord))),
        ("summary.schema.json", s(schemars::schema_for!(RunSummary))),
        ("baseline.schema.json", s(schemars::schema_for!(Baseline))),
        ("ablation.schema.json", s(schemars::schema_for!(AblationSummary))),
        ("comparison.schema.json", s(schemars::schema_for!(comparison::RunComparison))),
    ]
}

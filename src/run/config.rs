//! The TOML config of an evaluation run. Unknown keys are errors that name the key.

use crate::metrics::{Convention, Scoring, SplReference};
use crate::models::Device;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Threads beyond this many per core are refused: they only add contention, and thousands of
/// them take minutes to start.
pub const MAX_THREADS_PER_CORE: usize = 4;

/// The cores this process may use.
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// A thread count as the config and `--threads` give it: 0 means all cores; more than
/// [`MAX_THREADS_PER_CORE`] per core (at least 8) is an error that says the limit.
pub fn resolve_threads(requested: usize) -> Result<usize, String> {
    let cores = available_cores();
    let max = (MAX_THREADS_PER_CORE * cores).max(8);
    match requested {
        0 => Ok(cores),
        n if n > max => Err(format!("{n} threads: at most {max} on this machine ({MAX_THREADS_PER_CORE} per core, {cores} cores); results do not depend on the thread count")),
        n => Ok(n),
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Names the results directory and the table.
    pub name: String,
    /// Seeds every episode's randomness (with the episode id) and the bootstrap.
    #[serde(default)]
    pub seed: u64,
    pub episodes: EpisodesConfig,
    /// `name` picks the agent; the other keys are its options.
    pub agent: toml::Table,
    #[serde(default)]
    pub metrics: MetricsConfig,
    #[serde(default)]
    pub output: OutputConfig,
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// The file it was read from, for error messages (not part of the config or its hash).
    #[serde(skip)]
    pub path: PathBuf,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodesConfig {
    /// Episodes files (one per dataset split).
    pub files: Vec<PathBuf>,
    /// Scene captures directory (default: `<file dir>/../scenes`).
    #[serde(default)]
    pub scenes: Option<PathBuf>,
    /// Run at most this many episodes of each file (absent = all; 0 is an error).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<usize>,
    /// Run only these episode ids (empty = all).
    #[serde(default)]
    pub ids: Vec<String>,
    /// Where observations come from: "lattice" (the capture's nearest node, the default) or
    /// "exact" (rendered at the true pose; synthetic scenes only, with `plan`).
    #[serde(default, skip_serializing_if = "Observations::is_lattice")]
    pub observations: Observations,
    /// The synth plan that generated the captures (exact observations rebuild the scenes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<PathBuf>,
}

/// Where an episode's observations come from (docs/fidelity.md).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Observations {
    /// The nearest lattice node of the capture, reprojected to the heading.
    #[default]
    Lattice,
    /// Rendered at the agent's true pose by the synth renderer.
    Exact,
}

impl Observations {
    pub fn is_lattice(&self) -> bool {
        *self == Observations::Lattice
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsConfig {
    /// vlnce (default), vlnce-fastdtw, etpnav or r4r.
    #[serde(default = "default_convention")]
    pub convention: String,
    /// Low-level action limit per episode (VLN-CE's MAX_EPISODE_STEPS).
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// Resamples of the bootstrap 95 % intervals (0: no intervals).
    #[serde(default = "default_bootstrap")]
    pub bootstrap_resamples: usize,
    /// VLN-CE's SUCCESS_DISTANCE: the success threshold and the nDTW normaliser (metres).
    #[serde(default = "default_success_distance")]
    pub success_distance: f64,
    /// SPL's d0: "reset-distance" (habitat-lab v0.1.7, VLN-CE's pin) or "episode-info"
    /// (v0.1.4: the episodes file's info.geodesic_distance).
    #[serde(default)]
    pub spl_reference: SplReference,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            convention: default_convention(),
            max_steps: default_max_steps(),
            bootstrap_resamples: default_bootstrap(),
            success_distance: default_success_distance(),
            spl_reference: SplReference::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputConfig {
    /// Runs are written to `<dir>/<name>-<UTC time>/`.
    #[serde(default = "default_out")]
    pub dir: PathBuf,
    /// Print the table at the end.
    #[serde(default = "yes")]
    pub print_table: bool,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self { dir: default_out(), print_table: true }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeConfig {
    /// Total threads for episodes and model inference together (0 = all cores).
    #[serde(default)]
    pub threads: usize,
    /// libonnxruntime.so (or a folder holding it); absent: ORT_DYLIB_PATH, then the project's .venv.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub library: Option<PathBuf>,
    /// "cpu" (the default) or "cuda": ONNX Runtime's CUDA execution provider, from the
    /// onnxruntime-gpu wheel of `scripts/setup.sh --gpu` (see docs/models.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
    /// A feature store folder: the frozen view encoders' features, kept across runs, configs,
    /// checkpoints and shards (docs/feature-store.md). Results are the same with or without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_store: Option<PathBuf>,
    /// The in-memory feature cache's budget in MiB (default 1024; 0: no limit). Past it the
    /// oldest features are dropped and encoded (or read from the store) again when needed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_cache_mb: Option<u64>,
    /// Episodes stepping at once (default: `threads`). More than `threads` pays off only with
    /// `encoder_batch_views`, where they wait on batched encoder calls, not on the CPU.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes_in_flight: Option<usize>,
    /// Batch the view encoders' calls across the episodes in flight, up to this many views per
    /// call (absent or 0: each planning step's views alone). For a GPU; results do not depend on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_batch_views: Option<usize>,
    /// How long a batched call waits for busy episodes before it runs anyway (default 2 ms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_batch_linger_ms: Option<f64>,
}

/// Most episodes in flight: each is a thread, mostly waiting on batched encoder calls.
pub const MAX_EPISODES_IN_FLIGHT: usize = 1024;

/// The in-memory feature cache's default budget, MiB: 2,000 FILD-Nav episodes over the six
/// bundled scenes hold about 1.7 GB of features without one. With 896 MiB that run peaks at
/// 1.92 GB RSS (2.05 GB with 1,024 MiB), inside the scale issue's 2 GB.
pub const DEFAULT_FEATURE_CACHE_MB: u64 = 896;

impl RuntimeConfig {
    /// The cross-episode batching options (None: off).
    pub fn encoder_batching(&self) -> Option<crate::models::BatchOptions> {
        let max_views = self.encoder_batch_views.filter(|&n| n > 0)?;
        let ms = self.encoder_batch_linger_ms.unwrap_or(2.0).max(0.0);
        Some(crate::models::BatchOptions { max_views, linger: std::time::Duration::from_secs_f64(ms / 1e3) })
    }

    /// The feature cache's budget in bytes (None: no limit).
    pub fn feature_cache_bytes(&self) -> Option<u64> {
        match self.feature_cache_mb.unwrap_or(DEFAULT_FEATURE_CACHE_MB) {
            0 => None,
            mb => Some(mb * 1024 * 1024),
        }
    }
}

fn default_convention() -> String {
    "vlnce".into()
}
fn default_max_steps() -> usize {
    500
}
fn default_bootstrap() -> usize {
    crate::metrics::aggregate::BOOTSTRAP_RESAMPLES
}
fn default_success_distance() -> f64 {
    crate::metrics::SUCCESS_DISTANCE
}
fn default_out() -> PathBuf {
    PathBuf::from("results/runs")
}
fn yes() -> bool {
    true
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    /// A command-line override that cannot apply (`--threads 10000`, `--limit 0`).
    #[error("{0}")]
    Override(String),
}

impl EvalConfig {
    /// Load a config; relative paths inside it are taken from the current directory (the
    /// repository root in every example), as a researcher runs `vln eval` from there.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let mut cfg: EvalConfig = toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string().trim_end().to_string() })?;
        cfg.path = path.to_path_buf();
        let invalid = |reason: String| ConfigError::Invalid { path: path.to_path_buf(), reason };
        if cfg.episodes.files.is_empty() {
            return Err(invalid("[episodes] files is empty".into()));
        }
        if !cfg.agent.contains_key("name") {
            return Err(invalid("[agent] needs `name`".into()));
        }
        cfg.convention().map_err(|e| invalid(format!("[metrics] convention: {e}")))?;
        if cfg.metrics.max_steps == 0 {
            return Err(invalid("[metrics] max_steps must be at least 1".into()));
        }
        if !(cfg.metrics.success_distance.is_finite() && cfg.metrics.success_distance > 0.0) {
            return Err(invalid(format!("[metrics] success_distance must be a positive distance in metres, got {}", cfg.metrics.success_distance)));
        }
        if cfg.episodes.limit == Some(0) {
            return Err(invalid("[episodes] limit must be at least 1 (leave it out to run every episode)".into()));
        }
        if cfg.episodes.observations == Observations::Exact && cfg.episodes.plan.is_none() {
            return Err(invalid("[episodes] observations = \"exact\" needs `plan`: the synth plan that generated the captures (e.g. \"configs/synth.toml\"), to rebuild the scenes".into()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for f in &cfg.episodes.files {
            if !seen.insert(f) {
                return Err(invalid(format!("[episodes] files lists {} twice (its episodes would count twice)", f.display())));
            }
        }
        resolve_threads(cfg.runtime.threads).map_err(|e| invalid(format!("[runtime] threads: {e}")))?;
        if let Some(d) = cfg.runtime.device.as_deref().filter(|d| Device::parse(d).is_none()) {
            return Err(invalid(format!("[runtime] device `{d}`: expected \"cpu\" or \"cuda\"")));
        }
        if let Some(n) = cfg.runtime.episodes_in_flight.filter(|&n| n > MAX_EPISODES_IN_FLIGHT) {
            return Err(invalid(format!("[runtime] episodes_in_flight = {n}: at most {MAX_EPISODES_IN_FLIGHT} (each is a thread)")));
        }
        if let Some(ms) = cfg.runtime.encoder_batch_linger_ms.filter(|ms| !(ms.is_finite() && (0.0..=1000.0).contains(ms))) {
            return Err(invalid(format!("[runtime] encoder_batch_linger_ms = {ms}: expected 0 to 1000 ms")));
        }
        if cfg.name.is_empty() || cfg.name.contains(['/', '\\']) {
            return Err(invalid("name must be a non-empty file name".into()));
        }
        Ok(cfg)
    }

    pub fn agent_name(&self) -> &str {
        self.agent.get("name").and_then(|v| v.as_str()).unwrap_or("")
    }

    /// The agent's options: its table without `name`.
    pub fn agent_options(&self) -> toml::Table {
        let mut t = self.agent.clone();
        t.remove("name");
        t
    }

    pub fn convention(&self) -> Result<Convention, crate::metrics::UnknownConvention> {
        self.metrics.convention.parse()
    }

    /// How episodes are scored (the convention was checked when the config was parsed).
    pub fn scoring(&self) -> Scoring {
        Scoring {
            convention: self.convention().unwrap_or_default(),
            success_distance: self.metrics.success_distance,
            spl_reference: self.metrics.spl_reference,
        }
    }

    /// `[runtime] device` (checked when the config was parsed; absent: the CPU).
    pub fn device(&self) -> Device {
        self.runtime.device.as_deref().and_then(Device::parse).unwrap_or_default()
    }

    /// Episodes run at once: `runtime.episodes_in_flight`, else the thread count.
    pub fn episodes_in_flight(&self) -> usize {
        self.runtime.episodes_in_flight.filter(|&n| n > 0).unwrap_or_else(|| self.threads())
    }

    /// The config's thread count resolved (0 = all cores; it was checked when parsed).
    pub fn threads(&self) -> usize {
        resolve_threads(self.runtime.threads).unwrap_or(1)
    }

    /// The config as it will run: command-line overrides applied and recorded, so that the
    /// run folder's config says exactly what ran.
    pub fn with_overrides(&self, threads: Option<usize>, out: Option<&Path>, limit: Option<usize>) -> Result<EvalConfig, String> {
        let mut cfg = self.clone();
        if let Some(t) = threads {
            cfg.runtime.threads = resolve_threads(t).map_err(|e| format!("--threads {e}"))?;
        }
        if let Some(o) = out {
            cfg.output.dir = o.to_path_buf();
        }
        if let Some(l) = limit {
            if l == 0 {
                return Err("--limit must be at least 1 (leave it out to run every episode)".into());
            }
            cfg.episodes.limit = Some(l);
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
[episodes]
files = ["a.mcap"]
[agent]
name = "oracle"
"#;

    #[test]
    fn minimal_config_gets_vlnce_defaults() {
        let c = EvalConfig::parse(MINIMAL, Path::new("t.toml")).unwrap();
        assert_eq!(c.metrics.max_steps, 500);
        assert_eq!(c.metrics.convention, "vlnce");
        assert_eq!(c.agent_name(), "oracle");
        assert!(c.agent_options().is_empty());
    }

    #[test]
    fn unknown_key_is_an_error_naming_it() {
        let text = MINIMAL.replace("[agent]", "[metrics]\nmax_step = 3\n[agent]");
        let e = EvalConfig::parse(&text, Path::new("cfg/x.toml")).unwrap_err().to_string();
        assert!(e.contains("cfg/x.toml") && e.contains("max_step"), "{e}");
    }

    #[test]
    fn zero_means_all_cores_and_too_many_threads_are_refused() {
        let cores = available_cores();
        assert_eq!(resolve_threads(0).unwrap(), cores);
        assert_eq!(resolve_threads(1).unwrap(), 1);
        let e = resolve_threads(10_000).unwrap_err();
        assert!(e.contains("10000") && e.contains("at most"), "{e}");
        let text = MINIMAL.replace("[agent]", "[runtime]\nthreads = 10000\n[agent]");
        assert!(EvalConfig::parse(&text, Path::new("t.toml")).unwrap_err().to_string().contains("threads"));
        let c = EvalConfig::parse(MINIMAL, Path::new("t.toml")).unwrap();
        assert_eq!(c.threads(), cores);
        assert!(c.with_overrides(Some(10_000), None, None).is_err());
        assert_eq!(c.with_overrides(Some(0), None, None).unwrap().runtime.threads, cores);
    }

    #[test]
    fn limit_zero_is_an_error_in_both_places_and_overrides_are_recorded() {
        let text = MINIMAL.replace("files = [\"a.mcap\"]", "files = [\"a.mcap\"]\nlimit = 0");
        assert!(EvalConfig::parse(&text, Path::new("t.toml")).unwrap_err().to_string().contains("limit"));
        let c = EvalConfig::parse(MINIMAL, Path::new("t.toml")).unwrap();
        assert!(c.with_overrides(None, None, Some(0)).unwrap_err().contains("--limit"));
        let e = c.with_overrides(Some(2), Some(Path::new("out")), Some(5)).unwrap();
        assert_eq!((e.runtime.threads, e.episodes.limit, e.output.dir.as_path()), (2, Some(5), Path::new("out")));
        let text = toml::to_string(&e).unwrap();
        assert_eq!(EvalConfig::parse(&text, Path::new("t.toml")).unwrap(), e);
    }

    #[test]
    fn the_same_episodes_file_twice_is_an_error() {
        let text = MINIMAL.replace("files = [\"a.mcap\"]", "files = [\"a.mcap\", \"a.mcap\"]");
        let e = EvalConfig::parse(&text, Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("a.mcap twice"), "{e}");
    }

    #[test]
    fn runtime_library_and_device_are_read() {
        let text = MINIMAL.replace("[agent]", "[runtime]\nlibrary = \"/opt/ort/libonnxruntime.so\"\n[agent]");
        let c = EvalConfig::parse(&text, Path::new("t.toml")).unwrap();
        assert_eq!(c.runtime.library.as_deref(), Some(Path::new("/opt/ort/libonnxruntime.so")));
        assert_eq!(c.device(), Device::Cpu);
        // whether the GPU can be used is the runtime's question (it needs the library), not the config's
        let text = MINIMAL.replace("[agent]", "[runtime]\ndevice = \"cuda\"\n[agent]");
        assert_eq!(EvalConfig::parse(&text, Path::new("t.toml")).unwrap().device(), Device::Cuda);
        let text = MINIMAL.replace("[agent]", "[runtime]\ndevice = \"gpu\"\n[agent]");
        let e = EvalConfig::parse(&text, Path::new("t.toml")).unwrap_err().to_string();
        assert!(e.contains("device `gpu`") && e.contains("\"cuda\""), "{e}");
    }

    #[test]
    fn cross_episode_batching_is_off_unless_asked_for_and_its_settings_are_checked() {
        let parse = |runtime: &str| EvalConfig::parse(&MINIMAL.replace("[agent]", &format!("[runtime]\nthreads = 2\n{runtime}\n[agent]")), Path::new("t.toml"));
        let c = parse("").unwrap();
        assert_eq!((c.runtime.encoder_batching(), c.episodes_in_flight()), (None, 2));
        assert_eq!(parse("encoder_batch_views = 0").unwrap().runtime.encoder_batching(), None, "0 is off");
        let c = parse("episodes_in_flight = 32\nencoder_batch_views = 384\nencoder_batch_linger_ms = 5").unwrap();
        let o = c.runtime.encoder_batching().unwrap();
        assert_eq!((o.max_views, o.linger, c.episodes_in_flight()), (384, std::time::Duration::from_millis(5), 32));
        let e = parse("episodes_in_flight = 100000").unwrap_err().to_string();
        assert!(e.contains("episodes_in_flight = 100000") && e.contains("at most 1024"), "{e}");
        let e = parse("encoder_batch_linger_ms = -1").unwrap_err().to_string();
        assert!(e.contains("encoder_batch_linger_ms = -1"), "{e}");
    }

    #[test]
    fn metrics_settings() {
        let c = EvalConfig::parse(MINIMAL, Path::new("t.toml")).unwrap();
        assert_eq!(c.scoring(), Scoring::new(Convention::Vlnce));
        let text = MINIMAL.replace("[agent]", "[metrics]\nsuccess_distance = 2.0\nspl_reference = \"episode-info\"\nbootstrap_resamples = 50\n[agent]");
        let c = EvalConfig::parse(&text, Path::new("t.toml")).unwrap();
        assert_eq!((c.scoring().success_distance, c.scoring().spl_reference, c.metrics.bootstrap_resamples), (2.0, SplReference::EpisodeInfo, 50));
        let text = MINIMAL.replace("[agent]", "[metrics]\nsuccess_distance = -1.0\n[agent]");
        assert!(EvalConfig::parse(&text, Path::new("t.toml")).unwrap_err().to_string().contains("success_distance"));
    }

    #[test]
    fn unknown_convention_is_an_error() {
        let text = MINIMAL.replace("[agent]", "[metrics]\nconvention = \"habitat\"\n[agent]");
        let e = EvalConfig::parse(&text, Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("habitat"), "{e}");
    }
}

//! The evaluation runner: episodes in parallel, each result appended as it finishes, then the
//! summary and tables. Per-episode results depend only on the run's identity (config, data,
//! models), never on the thread count or the order episodes finish in.

use super::config::{ConfigError, EvalConfig, Observations};
use super::folder::{FolderError, RunFolder};
use super::progress::Reporter;
use crate::agents::{self, AgentError, AgentFactory, BuildContext, EpisodeContext};
use crate::env::replay::EnvError;
use crate::env::{PoseRenderer, ReplayEnv};
use crate::format::capture::SceneCapture;
use crate::format::episodes::{Episode, EpisodeSet};
use crate::format::validate::{capture_for, default_scenes_dir};
use crate::format::FormatError;
use crate::metrics::{score_episode, MetricsError};
use crate::models::FeatureStore;
use crate::nav::geodesic::DistanceField;
use crate::results::{self, EpisodeKey, EpisodeRecord, FormatVersion, InputFile, ResultsError, RunIdentity, RunManifest, RunSummary, Shard, EPISODES_FILE, SUMMARY_FILE};
use crate::synth::exact::SynthPoseRenderer;
use crate::synth::plan::derive_seed;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// The `[agent]` table does not build: unknown agent, unknown option, bad value, models.
    #[error("{}: [agent]: {source}", config.display())]
    AgentConfig { config: PathBuf, #[source] source: Box<AgentError> },
    #[error("agent: {0}")]
    Agent(#[from] AgentError),
    #[error("{}: {reason}", path.display())]
    Episodes { path: PathBuf, reason: String },
    #[error("could not start the worker threads: {0}")]
    Threads(#[from] rayon::ThreadPoolBuildError),
    /// An episode failed after the run started: the finished episodes are in the folder.
    #[error("episode {key} failed (the episodes finished so far are kept in {}; fix the cause and continue with `--resume {}`)", dir.display(), dir.display())]
    Episode { key: String, dir: PathBuf, #[source] source: Box<EvalError> },
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("episode {episode}: {source}")]
    Metrics { episode: String, source: MetricsError },
    #[error("scene {scene}: the capture has no navigability map")]
    NoMap { scene: String },
    #[error(transparent)]
    Exact(#[from] crate::synth::exact::ExactError),
    #[error(transparent)]
    SynthPlan(#[from] crate::synth::plan::PlanError),
    #[error(transparent)]
    Store(#[from] crate::models::store::StoreError),
}

impl EvalError {
    /// Whether the run had started (its folder holds results) when this happened.
    pub fn after_start(&self) -> bool {
        matches!(self, EvalError::Episode { .. })
    }
}

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    pub resume: Option<PathBuf>,
    pub threads: Option<usize>,
    pub out: Option<PathBuf>,
    pub limit: Option<usize>,
    /// Run only this shard of the episodes (`--shard i/n`).
    pub shard: Option<Shard>,
    /// Override `[runtime] feature_store`.
    pub feature_store: Option<PathBuf>,
}

pub struct RunOutcome {
    pub dir: PathBuf,
    pub summary: RunSummary,
    pub records: Vec<EpisodeRecord>,
    /// The feature store the run used, with what it met (corrupt entries, failed writes).
    pub feature_store: Option<std::sync::Arc<FeatureStore>>,
}

/// An episode to run, with what identifies it.
pub struct Job<'a> {
    /// Position in the config's order (the order of the results).
    pub order: usize,
    pub dataset: &'a str,
    pub split: &'a str,
    pub file: &'a std::path::Path,
    pub episode: &'a Episode,
    profile: &'a crate::profile::SensorProfile,
    action_space: crate::env::ActionSpace,
}

impl Job<'_> {
    pub fn key(&self) -> EpisodeKey {
        (self.dataset.to_string(), self.split.to_string(), self.episode.episode_id.clone())
    }
}

/// UTC time as `YYYYmmdd-HHMMSS`, for run folder names.
pub fn utc_stamp() -> String {
    jiff::Timestamp::now().strftime("%Y%m%d-%H%M%S").to_string()
}

/// Run one episode from reset to its end and score it.
fn run_episode(cfg: &EvalConfig, config_hash: &str, factory: &dyn AgentFactory, capture: &SceneCapture, exact: Option<&dyn PoseRenderer>, job: &Job) -> Result<EpisodeRecord, EvalError> {
    let ep = job.episode;
    let mut record = EpisodeRecord::new(config_hash, job.dataset, job.split, ep);
    let goal = ep.goal().ok_or_else(|| EvalError::Metrics { episode: ep.episode_id.clone(), source: MetricsError::NoGoal { episode_id: ep.episode_id.clone() } })?;
    let map = capture.navmap_at(goal.position).ok_or_else(|| EvalError::NoMap { scene: ep.scene_id.clone() })?;
    let field = match DistanceField::from_goal(map, goal.position) {
        Ok(f) => f,
        Err(e) => {
            record.excluded = Some(format!("goal not navigable: {e}"));
            return Ok(record);
        }
    };
    if !field.distance(ep.start_position).is_finite() {
        record.excluded = Some("goal unreachable from the start".into());
        return Ok(record);
    }
    let mut env = ReplayEnv::reset_in(capture, ep, cfg.metrics.max_steps, job.dataset, job.action_space)?.with_exact(exact);
    let ctx = EpisodeContext { episode: ep, goal_field: &field, seed: derive_seed(cfg.seed, &format!("{}/{}/{}", job.dataset, job.split, ep.episode_id)) };
    let mut agent = factory.new_agent()?;
    let mut headings = vec![env.pose().heading];
    record.agent = agent.run(&mut env, &ctx)?;
    if let Some(m) = env.misuse() {
        return Err(AgentError::ActionSpace(m.clone()).into());
    }
    env.end();
    let trace = env.trace();
    // Headings after each action follow from the actions; recompute them for the record.
    let turn = env.profile().turn_angle();
    for a in env.actions() {
        let last = *headings.last().unwrap_or(&0.0);
        headings.push(crate::geometry::wrap_angle(match a {
            crate::env::Action::TurnLeft => last + turn,
            crate::env::Action::TurnRight => last - turn,
            _ => last,
        }));
    }
    match score_episode(&trace, ep, &field, &cfg.scoring()) {
        Ok(m) => record.metrics = Some(m),
        Err(MetricsError::UnreachableGoal { .. }) => record.excluded = Some("goal unreachable from the start".into()),
        Err(source) => return Err(EvalError::Metrics { episode: ep.episode_id.clone(), source }),
    }
    record.end_reason = env.end_reason();
    record.trajectory = trace.positions;
    // A velocity episode's headings are not a function of its commands' names: the env keeps them.
    record.headings = if env.action_space().is_discrete() { headings } else { env.velocity_headings().to_vec() };
    record.actions = env.actions().to_vec();
    record.velocity_commands = env.velocity_commands().to_vec();
    Ok(record)
}

fn json<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_default()
}

/// What a run will do, checked before anything runs: the episodes, their captures, the agent.
struct Plan<'a> {
    jobs: Vec<Job<'a>>,
    captures: BTreeMap<(String, String), SceneCapture>,
    /// With exact observations, each capture's scene drawable at any pose.
    exact: BTreeMap<(String, String), SynthPoseRenderer>,
}

/// The episodes a config runs, in config order, before sharding: the files' episodes filtered
/// by `[episodes] ids` and `limit`. `vln merge` uses it to check that shards cover the run.
pub fn select_episodes<'a>(cfg: &EvalConfig, sets: &'a [(PathBuf, EpisodeSet, String)]) -> Result<Vec<Job<'a>>, EvalError> {
    let mut splits: BTreeMap<(&str, &str), &PathBuf> = BTreeMap::new();
    for (file, set, _) in sets {
        if let Some(other) = splits.insert((&set.info.dataset, &set.info.split), file) {
            return Err(EvalError::Episodes {
                path: file.clone(),
                reason: format!("holds {} {} like {}; one file per split, or their episodes would be counted together", set.info.dataset, set.info.split, other.display()),
            });
        }
    }
    for id in &cfg.episodes.ids {
        if !sets.iter().any(|(_, s, _)| s.episodes.iter().any(|e| &e.episode_id == id)) {
            return Err(EvalError::Episodes { path: cfg.episodes.files[0].clone(), reason: format!("[episodes] ids names `{id}`, which none of the files holds") });
        }
    }
    let mut jobs = Vec::new();
    for (file, set, _) in sets {
        let limit = cfg.episodes.limit.unwrap_or(usize::MAX);
        let chosen = set.episodes.iter().filter(|e| cfg.episodes.ids.is_empty() || cfg.episodes.ids.contains(&e.episode_id)).take(limit);
        for ep in chosen {
            jobs.push(Job { order: jobs.len(), dataset: &set.info.dataset, split: &set.info.split, file, episode: ep, profile: &set.info.profile, action_space: set.info.action_space });
        }
    }
    Ok(jobs)
}

/// Choose the episodes (of the shard), open and check their captures.
fn plan<'a>(cfg: &EvalConfig, sets: &'a [(PathBuf, EpisodeSet, String)], shard: Option<Shard>) -> Result<Plan<'a>, EvalError> {
    let mut captures: BTreeMap<(String, String), SceneCapture> = BTreeMap::new();
    let mut jobs = select_episodes(cfg, sets)?;
    // Every capture of the whole run is opened, also by a shard: the run's identity names them
    // all, so that every shard's records carry the one hash `vln merge` joins on.
    for job in &jobs {
        let (file, ep) = (job.file, job.episode);
        let scenes_dir = cfg.episodes.scenes.clone().unwrap_or_else(|| default_scenes_dir(file));
        let key = (job.dataset.to_string(), ep.scene_id.clone());
        let profile = job.profile;
        if let std::collections::btree_map::Entry::Vacant(slot) = captures.entry(key.clone()) {
            let path = capture_for(&scenes_dir, &ep.scene_id, &profile.name);
            if !path.exists() {
                return Err(FormatError::bad(file, format!("episode {}", ep.episode_id), format!("scene capture {} not found (run `bash scripts/setup.sh` to regenerate the bundled captures)", path.display())).into());
            }
            slot.insert(SceneCapture::open(&path)?);
        }
        captures[&key].check_serves(file, &ep.episode_id, &ep.scene_id, profile)?;
    }
    if let Some(shard) = shard {
        jobs.retain(|j| shard.contains(j.dataset, j.split, &j.episode.episode_id));
    }
    let mut exact = BTreeMap::new();
    if cfg.episodes.observations == Observations::Exact {
        // checked when the config was parsed
        let plan_path = cfg.episodes.plan.clone().unwrap_or_default();
        let synth_plan = crate::synth::plan::SynthPlan::load(&plan_path)?;
        for (key, capture) in &captures {
            exact.insert(key.clone(), SynthPoseRenderer::for_capture(capture, &synth_plan, &plan_path)?);
        }
    }
    Ok(Plan { jobs, captures, exact })
}

/// The identity of a run: everything its per-episode results depend on.
fn identity(cfg: &EvalConfig, sets: &[(PathBuf, EpisodeSet, String)], plan: &Plan, ctx: &BuildContext) -> RunIdentity {
    let mut captures: Vec<InputFile> = plan.captures.values().map(|c| InputFile { path: c.path().display().to_string(), sha256: c.digest().to_string() }).collect();
    captures.sort_by(|a, b| a.path.cmp(&b.path));
    RunIdentity {
        seed: cfg.seed,
        episodes: json(&cfg.episodes),
        agent: json(&cfg.agent),
        metrics: json(&cfg.metrics),
        runtime: serde_json::json!({ "library": cfg.runtime.library, "device": cfg.runtime.device.as_deref().unwrap_or("cpu") }),
        episodes_files: sets.iter().map(|(p, _, sha256)| InputFile { path: p.display().to_string(), sha256: sha256.clone() }).collect(),
        captures,
        models: ctx.models.models(),
        vln_version: env!("CARGO_PKG_VERSION").into(),
    }
}

/// The summary of a run's `records` (in config order). The caller sets the timing fields
/// (`threads`, `episodes_run`, `wall_seconds`, `episodes_per_second`), which say how this
/// process ran, not what the run found.
pub fn run_summary(cfg: &EvalConfig, manifest: &RunManifest, sets: &[(PathBuf, EpisodeSet, String)], records: &[EpisodeRecord], agent: &str, agent_stats: serde_json::Value) -> RunSummary {
    RunSummary {
        format_version: FormatVersion::CURRENT,
        config_hash: manifest.config_hash.clone(),
        name: cfg.name.clone(),
        agent: agent.to_string(),
        convention: cfg.metrics.convention.clone(),
        seed: cfg.seed,
        threads: manifest.threads,
        episodes_files: cfg.episodes.files.iter().map(|p| p.display().to_string()).collect(),
        data_sources: sets.iter().map(|(_, s, _)| s.info.source.clone()).collect(),
        models: manifest.identity.models.clone(),
        rows: results::summarize(records, cfg.seed, cfg.metrics.bootstrap_resamples),
        episodes_run: records.len(),
        episodes_total: records.len(),
        wall_seconds: 0.0,
        episodes_per_second: 0.0,
        agent_stats,
        vln_version: env!("CARGO_PKG_VERSION").into(),
        runtime: None,
        shard: manifest.shard,
        merged_from: Vec::new(),
    }
}

/// Run `config` (after the options' overrides) and write its run folder.
pub fn run_eval(config: &EvalConfig, opts: &RunOptions, reporter: &dyn Reporter) -> Result<RunOutcome, EvalError> {
    let started = Instant::now();
    let mut cfg = config.with_overrides(opts.threads, opts.out.as_deref(), opts.limit).map_err(ConfigError::Override)?;
    if opts.feature_store.is_some() {
        cfg.runtime.feature_store = opts.feature_store.clone();
    }
    let threads = cfg.threads();
    let mut ctx = BuildContext::new(threads, cfg.seed);
    ctx.ort_library = cfg.runtime.library.clone();
    ctx.feature_store = cfg.runtime.feature_store.as_deref().map(FeatureStore::open).transpose()?.map(std::sync::Arc::new);
    ctx.feature_cache_bytes = cfg.runtime.feature_cache_bytes();
    ctx.device = cfg.device();
    ctx.encoder_batcher = cfg.runtime.encoder_batching().map(|o| std::sync::Arc::new(crate::models::EncoderBatcher::new(o)));
    let factory = agents::build(cfg.agent_name(), &cfg.agent_options(), &ctx).map_err(|e| EvalError::AgentConfig { config: cfg.path.clone(), source: Box::new(e) })?;

    let mut sets = Vec::new();
    for file in &cfg.episodes.files {
        let (set, sha256) = EpisodeSet::read_with_digest(file)?;
        sets.push((file.clone(), set, sha256));
    }
    let plan = plan(&cfg, &sets, opts.shard)?;
    let identity = identity(&cfg, &sets, &plan, &ctx);
    let manifest = RunManifest {
        format_version: FormatVersion::CURRENT,
        name: cfg.name.clone(),
        created: jiff::Timestamp::now().to_string(),
        config: json(&cfg),
        threads,
        config_hash: identity.hash(),
        identity,
        shard: opts.shard,
    };
    let folder = match &opts.resume {
        Some(dir) => RunFolder::resume(dir, manifest)?,
        None => RunFolder::create(&cfg.output.dir, &format!("{}-{}", cfg.name, utc_stamp()), manifest)?,
    };
    let dir = folder.dir.clone();
    factory.use_run_folder(&dir);
    let hash = folder.manifest.config_hash.clone();
    let config_text = toml::to_string(&cfg).map_err(|e| ConfigError::Override(format!("cannot write the effective config: {e}")))?;
    results::io::write_atomic(&dir.join("config.toml"), config_text.as_bytes())?;

    let results_path = dir.join(EPISODES_FILE);
    let done: std::collections::BTreeSet<EpisodeKey> =
        if results_path.exists() { results::io::read_records_checked(&results_path, Some(&hash))?.iter().map(EpisodeRecord::key).collect() } else { Default::default() };
    let mut todo: Vec<&Job> = plan.jobs.iter().filter(|j| !done.contains(&j.key())).collect();
    // Longest first (LPT): a long episode taken last keeps one worker busy while the others
    // idle. The expert path's dense length stands in for an episode's cost; records are put
    // back in config order below, so the order of work changes no result.
    todo.sort_by(|a, b| b.episode.locations.len().cmp(&a.episode.locations.len()).then(a.order.cmp(&b.order)));

    let writer = Mutex::new(results::RecordWriter::open(&results_path)?);
    reporter.start(&cfg.name, plan.jobs.len(), plan.jobs.len() - todo.len());
    let workers = cfg.episodes_in_flight().max(1);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(workers).build()?;
    let batcher = ctx.encoder_batcher.clone();
    // Each worker takes the next job of the shared list, so the longest start first; the
    // first error stops new episodes from starting (those running finish) and is returned.
    let next = AtomicUsize::new(0);
    let failed: Mutex<Option<EvalError>> = Mutex::new(None);
    let stop = AtomicBool::new(false);
    pool.scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| {
                while !stop.load(Ordering::Relaxed) {
                    let Some(job) = todo.get(next.fetch_add(1, Ordering::Relaxed)) else { break };
                    let one = || -> Result<(), EvalError> {
                        let _in_flight = batcher.as_deref().map(|b| b.episode());
                        let capture = &plan.captures[&(job.dataset.to_string(), job.episode.scene_id.clone())];
                        let wrap = |source: EvalError| EvalError::Episode { key: format!("{}/{}/{} ({})", job.dataset, job.split, job.episode.episode_id, job.file.display()), dir: dir.clone(), source: Box::new(source) };
                        let exact = plan.exact.get(&(job.dataset.to_string(), job.episode.scene_id.clone())).map(|r| r as &dyn PoseRenderer);
                        let rec = run_episode(&cfg, &hash, factory.as_ref(), capture, exact, job).map_err(wrap)?;
                        writer.lock().unwrap_or_else(|e| e.into_inner()).append(&rec).map_err(|e| wrap(e.into()))?;
                        reporter.episode(&rec);
                        Ok(())
                    };
                    if let Err(e) = one() {
                        stop.store(true, Ordering::Relaxed);
                        failed.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(e);
                    }
                }
            });
        }
    });
    let result = match failed.into_inner().unwrap_or_else(|e| e.into_inner()) {
        Some(e) => Err(e),
        None => Ok(()),
    };
    reporter.finish();
    result?;

    // Everything in the results file, in config order (resumed and new alike).
    let order: BTreeMap<EpisodeKey, usize> = plan.jobs.iter().map(|j| (j.key(), j.order)).collect();
    let mut records: Vec<EpisodeRecord> = results::io::read_records_checked(&results_path, Some(&hash))?.into_iter().filter(|r| order.contains_key(&r.key())).collect();
    records.sort_by_key(|r| order[&r.key()]);
    let wall = started.elapsed().as_secs_f64();
    let mut summary = run_summary(&cfg, &folder.manifest, &sets, &records, factory.name(), factory.stats());
    summary.threads = threads;
    summary.runtime = ctx.models.runtime();
    summary.episodes_run = todo.len();
    summary.wall_seconds = wall;
    summary.episodes_per_second = todo.len() as f64 / wall.max(1e-9);
    results::io::write_json(&dir.join(SUMMARY_FILE), &summary)?;
    crate::report::write_run_tables(&dir, &summary)?;
    Ok(RunOutcome { dir, summary, records, feature_store: ctx.feature_store.clone() })
}

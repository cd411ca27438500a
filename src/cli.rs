//! Every command-line definition of `vln`, in one place.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "vln", version, about = "Evaluate VLN-CE agents by replaying recorded RGB-D observations")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate the procedural scenes, their captures and the episodes of a plan.
    Synth(SynthArgs),
    /// Record a scene capture from a scene mesh (glTF/GLB) without Habitat: navigability
    /// built from the mesh, the lattice's cube maps ray cast through a BVH.
    Record(RecordArgs),
    /// Inspect and check episodes files and scene captures.
    #[command(subcommand)]
    Episodes(EpisodesCommand),
    /// Run an agent over episodes and score it (VLN-CE metrics).
    Eval(EvalArgs),
    /// Join the shard run folders of one run into the run folder one process would have written:
    /// checks they share one config and vln version and cover every episode exactly once.
    Merge(MergeArgs),
    /// Score trajectories recorded elsewhere (VLN-CE prediction format or vln JSON lines).
    Metrics(MetricsArgs),
    /// Compare a run's summary with a committed baseline; exits 1 when a metric moved.
    Regress(RegressArgs),
    /// Two runs over the same episodes, paired: B - A per metric with bootstrap intervals, the
    /// flipped episodes and McNemar's test, per split and language.
    Compare(CompareArgs),
    /// One self-contained HTML page of a run: the summary with intervals, a sortable episode
    /// table, a top-down plot of every episode and the distributions.
    Report(ReportArgs),
    /// Write a run in another tool's format (Foxglove MCAP, VLN-CE's predictions and stats), or
    /// an episodes file in VLN-CE's dataset layout.
    #[command(subcommand)]
    Export(ExportCommand),
    /// Read VLN-CE's episode files (R2R-CE or RxR-CE json.gz with its _gt.json.gz) into an
    /// episodes file, every field kept (docs/format.md, "Importing VLN-CE episodes").
    Import(ImportArgs),
    /// ONNX model tools.
    #[command(subcommand)]
    Models(ModelsCommand),
    /// Benchmarks whose figures the issues and README report.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Lay a run or an ablation beside a paper's table (reported, this run, difference).
    Table(TableArgs),
    /// Run named variants of a base config and write one table in the paper's layout.
    Ablate(AblateArgs),
    /// The error of lattice replay: an agent with exact observations (rendered at the true
    /// pose) and at several lattice spacings, paired (docs/fidelity.md).
    Fidelity(FidelityArgs),
    /// Score a config's waypoint predictor at lattice positions along the ground-truth paths
    /// (|Delta|, %Open, d_C, d_H as in FILD-Nav Table 3).
    Waypoints(WaypointsArgs),
    /// SMART's landmark extractor: its Extraction Success Rate against the annotations.
    #[command(subcommand)]
    Landmarks(LandmarksCommand),
    /// The persistent feature store (`[runtime] feature_store`): what it holds, and pruning it.
    #[command(subcommand)]
    Cache(CacheCommand),
    /// List the registered agents and their options.
    Agents {
        /// Only this agent.
        name: Option<String>,
    },
    /// Record training data for the trained model set (docs/training.md).
    #[command(subcommand, name = "train-data")]
    TrainData(TrainDataCommand),
    /// Write the JSON schemas of the results files (run.json, episodes.jsonl records,
    /// summary.json, baselines, ablation.json), or check that they are current.
    Schemas(SchemasArgs),
}

#[derive(Debug, Subcommand)]
pub enum TrainDataCommand {
    /// Panoramas of a plan's scenes with per-pixel labels (encoder pretraining).
    Views {
        /// The synth plan that made the scenes (rebuilds their layouts for the labels).
        #[arg(long)]
        plan: PathBuf,
        /// Where the plan's captures are.
        #[arg(long)]
        scenes: PathBuf,
        /// Only the scenes of these splits, as dataset/split (default: all).
        #[arg(long, value_delimiter = ',')]
        splits: Vec<String>,
        #[arg(long, default_value_t = 8)]
        per_scene: usize,
        #[arg(long, default_value_t = 64)]
        per_shard: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "views")]
        prefix: String,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Frozen-encoder features of panoramas with ground-truth waypoints (waypoint predictors).
    Waypoints {
        #[arg(long)]
        plan: PathBuf,
        #[arg(long)]
        scenes: PathBuf,
        /// The model folder with the frozen depth_encoder and dinov2.
        #[arg(long)]
        models: PathBuf,
        #[arg(long, value_delimiter = ',')]
        splits: Vec<String>,
        #[arg(long, default_value_t = 100)]
        per_scene: usize,
        #[arg(long, default_value_t = 2000)]
        per_shard: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "waypoints")]
        prefix: String,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Planning steps of training episodes under the oracle or a DAgger policy (planners).
    Steps {
        /// An episodes file (one split).
        #[arg(long)]
        episodes: PathBuf,
        /// Where its captures are (default: <episodes dir>/../scenes).
        #[arg(long)]
        scenes: Option<PathBuf>,
        /// The model folder: frozen encoders, the trained waypoint predictor, and for DAgger the
        /// text encoder, panorama encoder and planner.
        #[arg(long)]
        models: PathBuf,
        /// oracle (teacher forcing) or dagger.
        #[arg(long, default_value = "oracle")]
        policy: String,
        /// DAgger: probability that a step executes the oracle's decision.
        #[arg(long, default_value_t = 0.5)]
        beta: f64,
        /// The first N episodes of the file.
        #[arg(long)]
        limit: Option<usize>,
        /// N episodes spread evenly over the file (every scene keeps its share).
        #[arg(long)]
        sample: Option<usize>,
        #[arg(long, default_value_t = 400)]
        per_shard: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The oracle planner's stop distance, metres.
        #[arg(long, default_value_t = 1.5)]
        stop_distance: f64,
        /// Also record the waypoint predictors' inputs and targets per step (wp_*).
        #[arg(long)]
        waypoint_features: bool,
        #[arg(long, default_value = "steps")]
        prefix: String,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        threads: Option<usize>,
    },
}

#[derive(Debug, Subcommand)]
pub enum LandmarksCommand {
    /// Extraction Success Rate (SMART Sec. 5.2) of a landmark extractor against the episodes'
    /// landmark annotations, per episodes file and language, beside SMART's Table 2.
    Esr(LandmarksEsrArgs),
}

#[derive(Debug, Subcommand)]
pub enum CacheCommand {
    /// Per namespace (capture x encoder x view pipeline): entries, lattice nodes, bytes, age.
    Info(CacheInfoArgs),
    /// Remove namespaces (by age, id, or all), temporaries of killed writers and, with
    /// --verify, every entry that fails its checksum.
    Prune(CachePruneArgs),
}

#[derive(Debug, Args)]
pub struct CacheInfoArgs {
    /// The store folder.
    pub store: PathBuf,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct CachePruneArgs {
    /// The store folder.
    pub store: PathBuf,
    /// Remove namespaces whose newest entry is older than this many days.
    #[arg(long, value_name = "DAYS")]
    pub older_than: Option<f64>,
    /// Remove this namespace (an id or a unique prefix, as `vln cache info` prints; repeatable).
    #[arg(long)]
    pub namespace: Vec<String>,
    /// Remove every namespace.
    #[arg(long)]
    pub all: bool,
    /// Also read every kept entry and delete those that fail their checksum.
    #[arg(long)]
    pub verify: bool,
}

#[derive(Debug, Args)]
pub struct LandmarksEsrArgs {
    /// An episodes file (repeat for several).
    #[arg(long, required = true)]
    pub episodes: Vec<PathBuf>,
    /// The extractor scored: rules (or annotations, which scores 1 by construction).
    #[arg(long, default_value = "rules")]
    pub extractor: String,
    /// The reference JSON directory (SMART's Table 2 is read from it).
    #[arg(long, default_value = "results/reference")]
    pub references: PathBuf,
    /// Print JSON instead of the Markdown table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct SchemasArgs {
    #[arg(long, default_value = "docs/schemas")]
    pub dir: PathBuf,
    /// Exit 1 when a schema file differs from what this vln writes.
    #[arg(long)]
    pub check: bool,
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The plan: scenes, profiles and splits (TOML).
    #[arg(long, default_value = "configs/synth.toml")]
    pub plan: PathBuf,
    /// Output directory (episodes files under <dataset>/, captures under scenes/).
    #[arg(long, default_value = "episodes")]
    pub out: PathBuf,
    /// Write only the episodes files, not the scene captures.
    #[arg(long, conflicts_with = "captures_only")]
    pub episodes_only: bool,
    /// Write only the scene captures (the episodes files are committed).
    #[arg(long)]
    pub captures_only: bool,
    /// Where each scene's GLB goes (`<scene_id>.glb`: geometry and rendered colours, the
    /// input `vln record` is checked with); default: beside the captures, <out>/scenes.
    #[arg(long, conflicts_with = "no_meshes")]
    pub meshes: Option<PathBuf>,
    /// Write no GLB.
    #[arg(long)]
    pub no_meshes: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordDataset {
    #[value(name = "r2r-ce")]
    R2rCe,
    #[value(name = "rxr-ce")]
    RxrCe,
}

impl RecordDataset {
    pub fn profile(self) -> vln::profile::SensorProfile {
        match self {
            RecordDataset::R2rCe => vln::profile::SensorProfile::r2r_ce(),
            RecordDataset::RxrCe => vln::profile::SensorProfile::rxr_ce(),
        }
    }
}

/// The recorder's settings (`vln record` and `vln bench record`).
#[derive(Debug, Args)]
pub struct RecordSettings {
    /// Sensor and agent profile (cameras, agent radius and height).
    #[arg(long, value_enum, default_value = "r2r-ce")]
    pub dataset: RecordDataset,
    /// The file's up axis: y (glTF, HM3D) or z (Matterport3D's .glb and .ply).
    #[arg(long, value_enum, default_value = "y")]
    pub up: vln::record::mesh::UpAxis,
    /// Navigability map cell, metres.
    #[arg(long, default_value_t = 0.05)]
    pub navmap_resolution: f64,
    /// Observation lattice spacing, metres.
    #[arg(long, default_value_t = 0.5)]
    pub lattice_spacing: f64,
    /// Cube face size, pixels.
    #[arg(long, default_value_t = 256)]
    pub face_size: u32,
    /// Step height the agent climbs, metres (habitat-sim's agent_max_climb).
    #[arg(long, default_value_t = 0.2)]
    pub max_climb: f64,
    /// Steepest walkable slope, degrees (habitat-sim's agent_max_slope).
    #[arg(long, default_value_t = 45.0)]
    pub max_slope: f64,
    /// Smallest connected walkable region that makes a floor, m².
    #[arg(long, default_value_t = 2.0)]
    pub min_floor_area: f64,
}

impl RecordSettings {
    pub fn options(&self, scene_id: &str) -> vln::record::RecordOptions {
        let mut o = vln::record::RecordOptions::new(scene_id, self.dataset.profile());
        o.up = self.up;
        o.navmap_resolution = self.navmap_resolution;
        o.lattice_spacing = self.lattice_spacing;
        o.face_size = self.face_size;
        o.max_climb = self.max_climb;
        o.max_slope_deg = self.max_slope;
        o.min_floor_area = self.min_floor_area;
        o
    }
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["mesh", "from_folder"])))]
pub struct RecordArgs {
    /// The scene mesh (.glb, .gltf or .ply).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Pack a recording folder (scripts/record_habitat.py's output: recording.json, maps and
    /// per-node faces) into a capture instead; its settings come from the folder.
    #[arg(long, conflicts_with_all = ["scene_id", "dataset", "up", "navmap_resolution", "lattice_spacing", "face_size", "max_climb", "max_slope", "min_floor_area"])]
    pub from_folder: Option<PathBuf>,
    /// A capture of the same scene to compare the written one with: navmap IoU, lattice nodes
    /// in common, RGB and depth differences over every common node (`vln bench record`'s figures).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// The capture to write (`<scene_id>.<profile>.mcap` is what episodes files look for).
    #[arg(long)]
    pub out: PathBuf,
    /// The scene id episodes refer to (default: the mesh file's stem).
    #[arg(long)]
    pub scene_id: Option<String>,
    #[command(flatten)]
    pub settings: RecordSettings,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Subcommand)]
pub enum EpisodesCommand {
    /// Summarise an episodes file or a scene capture.
    Info {
        path: PathBuf,
    },
    /// Check an episodes file against its scene captures, one capture, or every episodes file
    /// and capture under a folder.
    Validate {
        /// An episodes file, a scene capture, or a folder (every .mcap under it).
        path: PathBuf,
        /// Where the scene captures are (default: <episodes file dir>/../scenes).
        #[arg(long)]
        scenes: Option<PathBuf>,
        /// Skip decoding every lattice observation (faster).
        #[arg(long)]
        quick: bool,
    },
    /// Write the RGB and depth views an agent at a lattice node sees at a heading, as PNG.
    View {
        capture: PathBuf,
        #[arg(long, default_value_t = 0)]
        node: usize,
        /// Heading in degrees (0 looks along -z, positive turns left).
        #[arg(long, default_value_t = 0.0)]
        heading: f64,
        /// Output prefix: writes <out>_rgb.png and <out>_depth.png.
        #[arg(long, default_value = "view")]
        out: PathBuf,
    },
    /// Check the files under a data directory against its manifest of digests.
    Verify {
        #[arg(default_value = "episodes")]
        dir: PathBuf,
        /// Write the manifest instead of checking it.
        #[arg(long)]
        write: bool,
    },
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[arg(long)]
    pub config: PathBuf,
    /// Continue the run in this directory, skipping finished episodes.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Run only shard i of n (1 <= i <= n) of the episodes, chosen by a stable hash of dataset,
    /// split and episode id; `vln merge` joins the n run folders (docs/cluster.md).
    #[arg(long, value_name = "I/N", value_parser = vln::results::Shard::parse)]
    pub shard: Option<vln::results::Shard>,
    /// Keep the frozen view encoders' features in this folder across runs (overrides
    /// `[runtime] feature_store`; docs/feature-store.md).
    #[arg(long, value_name = "DIR")]
    pub feature_store: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunOverrides,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shard run folders of one run (`vln eval --shard i/n`), all n of them.
    #[arg(required = true, value_name = "RUN_DIR")]
    pub runs: Vec<PathBuf>,
    /// Where the merged run folder goes (default: the config's output directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a command that runs episodes may override of its config.
#[derive(Debug, Args)]
pub struct RunOverrides {
    /// Override the config's thread count (0 = all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override the config's output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run at most this many episodes per split (a quick look; at least 1).
    #[arg(long)]
    pub limit: Option<usize>,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// The episodes file the trajectories belong to.
    #[arg(long)]
    pub episodes: PathBuf,
    /// Predictions: VLN-CE leaderboard JSON ({episode_id: [{position, heading, stop}]}) or
    /// vln's episodes.jsonl.
    #[arg(long)]
    pub predictions: PathBuf,
    /// Where the scene captures are (default: <episodes file dir>/../scenes).
    #[arg(long)]
    pub scenes: Option<PathBuf>,
    /// vlnce, vlnce-fastdtw, etpnav or r4r.
    #[arg(long, default_value = "vlnce")]
    pub convention: String,
    /// VLN-CE's SUCCESS_DISTANCE (success threshold and nDTW normaliser), metres.
    #[arg(long, default_value_t = vln::metrics::SUCCESS_DISTANCE)]
    pub success_distance: f64,
    /// SPL's d0: reset-distance (habitat-lab v0.1.7) or episode-info (v0.1.4).
    #[arg(long, default_value = "reset-distance")]
    pub spl_reference: String,
    /// Write the summary JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RegressArgs {
    /// The baseline: a committed baseline file (`--update` writes one), or another run's
    /// folder or summary.json.
    #[arg(long)]
    pub baseline: PathBuf,
    /// The new run: its directory or its summary.json.
    #[arg(long)]
    pub run: PathBuf,
    /// Largest allowed absolute change of a rate metric (SR, OSR, SPL, nDTW, sDTW).
    #[arg(long, default_value_t = 0.0)]
    pub tolerance: f64,
    /// Largest allowed absolute change of a distance metric in metres (TL, NE).
    #[arg(long, default_value_t = 0.0)]
    pub distance_tolerance: f64,
    /// Write the run as the new baseline instead of comparing.
    #[arg(long)]
    pub update: bool,
}

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Run A (the reference): a run folder.
    pub a: PathBuf,
    /// Run B: a run folder; differences are B - A.
    pub b: PathBuf,
    /// Also write the comparison as JSON (comparison.schema.json) to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the Markdown table to this file instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A run folder (an unfinished run reports its finished episodes).
    pub run: PathBuf,
    /// Where to write the page (default: RUN/report.html).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Include the paired comparison with this run (`vln compare RUN OTHER`): differences
    /// are OTHER - RUN.
    #[arg(long)]
    pub compare: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// A run's episodes as one MCAP file for Foxglove: the agent's pose over time, reference
    /// path and goal, the graph at each planning step, the views the agent saw, and the frame
    /// tree (docs/foxglove.md). An unfinished run exports the episodes it finished.
    Foxglove {
        /// The run folder.
        run: PathBuf,
        /// The file to write (default: RUN/foxglove.mcap).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Leave out the panorama views (the captures are then not read).
        #[arg(long)]
        no_views: bool,
    },
    /// R2R-CE leaderboard predictions, one file per split:
    /// {episode_id: [{position, heading, stop}, ...]} (`vln metrics` re-scores them).
    #[command(name = "r2r-ce")]
    R2rCe(VlnceExportArgs),
    /// RxR-CE's JSON-lines predictions, one file per split: {instruction_id, path} (`vln
    /// metrics` re-scores them).
    #[command(name = "rxr-ce")]
    RxrCe(VlnceExportArgs),
    /// VLN-CE's stats_ckpt JSON per split: the means of distance_to_goal, success, spl, ndtw,
    /// path_length, oracle_success and steps_taken.
    Stats(VlnceExportArgs),
    /// An episodes file in VLN-CE's dataset layout: {split}/{split}.json.gz and _gt.json.gz
    /// (R2R-CE) or {split}/{split}_guide.json.gz and _guide_gt.json.gz (RxR-CE); `vln import`
    /// reads it back equal in every field.
    Episodes {
        /// The episodes file (.mcap).
        episodes: PathBuf,
        /// The dataset folder to write into (the split's folder is made in it).
        #[arg(long)]
        out: PathBuf,
        /// r2r-ce or rxr-ce (default: rxr-ce for rxr-ce episodes, else r2r-ce).
        #[arg(long)]
        layout: Option<String>,
    },
}

#[derive(Debug, Args)]
pub struct VlnceExportArgs {
    /// The run folder.
    pub run: PathBuf,
    /// The folder to write into (default: RUN/vlnce).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only this split, as dataset/split (default: every split of the run).
    #[arg(long)]
    pub split: Option<String>,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// r2r-ce (VLNCEDatasetV1's layout) or rxr-ce (RxRVLNCEDatasetV1's).
    pub layout: String,
    /// The episodes file: {split}.json.gz (R2R-CE), {split}_guide.json.gz (RxR-CE), or one
    /// `vln export episodes` wrote.
    pub episodes: PathBuf,
    /// The ground-truth file (default: <name>_gt.json.gz beside the episodes file).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// The episodes file to write (.mcap).
    #[arg(long)]
    pub out: PathBuf,
    /// Where the scene captures are (default: <out dir>/../scenes); an episode's capture is
    /// <scenes>/<scene>.<profile>.mcap.
    #[arg(long)]
    pub scenes: Option<PathBuf>,
    /// Languages to keep, as VLN-CE's EVAL.LANGUAGES (e.g. en-US,en-IN; `*`: all, the default).
    #[arg(long, value_delimiter = ',')]
    pub languages: Vec<String>,
    /// Skip (and report) the episodes whose scene has no capture instead of failing.
    #[arg(long)]
    pub skip_missing_scenes: bool,
    /// The dataset name written (default: the layout's).
    #[arg(long)]
    pub dataset: Option<String>,
    /// The split name written (default: from the file name).
    #[arg(long)]
    pub split: Option<String>,
    /// The captures' sensor profile (default: the dataset's name).
    #[arg(long)]
    pub profile: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum ModelsCommand {
    /// Check a model folder: every model an agent needs is there, loads against its contract
    /// and runs once (text encoders on tokenised text); every other .onnx is checked too.
    Check {
        dir: PathBuf,
        /// The agent whose models must be there (default: etpnav's, the backbone every
        /// learned pipeline loads); see --config.
        #[arg(long, conflicts_with = "config")]
        agent: Option<String>,
        /// An eval config: check the models its agent with its options needs.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Path of libonnxruntime.so (default: ORT_DYLIB_PATH, then .venv).
        #[arg(long)]
        ort_library: Option<PathBuf>,
    },
    /// Check every file of a model folder against its manifest of digests (the committed
    /// models/trained), or write the manifest.
    Verify {
        #[arg(default_value = "models/trained")]
        dir: PathBuf,
        /// Write the manifest instead of checking it.
        #[arg(long)]
        write: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time `vln synth` over a plan and measure capture size and view fetch.
    Synth {
        #[arg(long, default_value = "configs/synth.toml")]
        plan: PathBuf,
        #[arg(long, default_value = "target/bench-synth")]
        out: PathBuf,
    },
    /// Time fetching single views by (node, heading) from a capture.
    Views {
        capture: PathBuf,
        #[arg(long, default_value_t = 200)]
        samples: usize,
    },
    /// What exact observations cost: a 12-view RGB-D panorama served from the nearest lattice
    /// node against one rendered at the true pose (docs/fidelity.md).
    Observe {
        capture: PathBuf,
        /// The synth plan that made the capture (exact observations rebuild the scene).
        #[arg(long, default_value = "configs/synth.toml")]
        plan: PathBuf,
        #[arg(long, default_value_t = 40)]
        samples: usize,
    },
    /// monoVLN's Table 6 on this machine: milliseconds per plan of MobileSAM, the waypoint
    /// module (field update, BEV rendering and prediction), the views (panorama rendering and
    /// encoding) and the planner, from a `vln eval` run of a monovln config, beside the paper's
    /// GPU rows; and the feature field's largest size per episode.
    Monovln {
        #[arg(long, default_value = "configs/monovln.toml")]
        config: PathBuf,
        #[arg(long)]
        threads: Option<usize>,
        /// Episodes per split (default: all of the config's).
        #[arg(long)]
        limit: Option<usize>,
    },
    /// Time `vln eval` runs of configs (wall time, episodes per second).
    Eval {
        configs: Vec<PathBuf>,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Measure the fast-marching geodesic distance (and each episode's
    /// `info.geodesic_distance`) against the exact shortest path in the navigable region.
    Geodesic {
        /// Episodes files (default: the bundled R2R-CE val_seen, val_unseen, train and RxR-CE
        /// val_unseen).
        #[arg(long, num_args = 1..)]
        episodes: Vec<PathBuf>,
        /// Scene captures directory (default: `<episodes file dir>/../scenes`).
        #[arg(long)]
        scenes: Option<PathBuf>,
        /// Random navigable points per scene map, measured against one random goal (0: none).
        #[arg(long, default_value_t = 200)]
        points: usize,
        /// Seed for the random points.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Also list every episode's distances.
        #[arg(long)]
        list: bool,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// OVL-MAP's grid map: time of one update and memory of a walk at 3 cm over 25 x 25 m.
    Grid,
    /// Record a synthetic scene's GLB and compare with its synthetic capture (navmap IoU,
    /// RGB pixels within 2/255, depth error), and time the recorder (lattice nodes per second),
    /// also on the GLB subdivided into more triangles.
    Record {
        #[arg(long, default_value = "configs/synth.toml")]
        plan: PathBuf,
        #[arg(long, default_value = "synth_s04")]
        scene: String,
        /// The scene's synthetic capture (default: synthesized under --out).
        #[arg(long)]
        reference: Option<PathBuf>,
        #[arg(long, default_value = "target/bench-record")]
        out: PathBuf,
        /// Compare at most this many common lattice nodes, spread over the lattice (0: all).
        #[arg(long, default_value_t = 0)]
        nodes: usize,
        /// Cut each patch of the GLB into N x N quads, one recording per value (1: as `vln
        /// synth` writes it).
        #[arg(long, value_delimiter = ',', default_value = "1")]
        subdivide: Vec<u32>,
        #[command(flatten)]
        settings: RecordSettings,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Rays per second of the synth renderer on one thread.
    Render {
        #[arg(long, default_value_t = 40)]
        cubes: usize,
        #[arg(long, default_value_t = 256)]
        size: u32,
    },
    /// Milliseconds per view of encoder models at several batch sizes (compare with
    /// `.venv/bin/python scripts/models_bench.py`, the same call through Python onnxruntime).
    Encoders {
        models: Vec<PathBuf>,
        #[arg(long, value_delimiter = ',', default_value = "1,12")]
        batches: Vec<usize>,
        #[arg(long, default_value_t = 10)]
        iters: usize,
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long)]
        ort_library: Option<PathBuf>,
        /// Where the sessions run: cpu, or cuda (ONNX Runtime's CUDA provider, from .venv-gpu
        /// unless --ort-library says otherwise; `bash scripts/setup.sh --gpu`).
        #[arg(long, default_value = "cpu", value_parser = ["cpu", "cuda"])]
        device: String,
    },
}

#[derive(Debug, Args)]
pub struct TableArgs {
    /// A run directory (or its summary.json), or an ablation directory from `vln ablate`.
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// The paper: seed id, name or pipeline (default: the one the run's agent implements).
    #[arg(long)]
    pub paper: Option<String>,
    /// The paper's table number, "2" or "II" (default: its comparison table for the run's dataset).
    #[arg(long)]
    pub table: Option<String>,
    /// The reported row the difference is taken against (default: the paper's own method).
    #[arg(long)]
    pub against: Option<String>,
    /// md, tex or both.
    #[arg(long, value_enum, default_value = "both")]
    pub format: TableFormat,
    /// Write the table here instead of printing it.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The reference JSON directory.
    #[arg(long, default_value = "results/reference")]
    pub references: PathBuf,
    /// List the papers and their tables.
    #[arg(long)]
    pub list: bool,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum TableFormat {
    Md,
    Tex,
    Both,
}

#[derive(Debug, Args)]
pub struct AblateArgs {
    /// The ablation config: a base eval config and [[variants]] of overrides (TOML).
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub run: RunOverrides,
}

#[derive(Debug, Args)]
pub struct FidelityArgs {
    /// The fidelity config: a base eval config, the synth plan, the spacings (TOML).
    #[arg(long, required_unless_present = "from")]
    pub config: Option<PathBuf>,
    /// Rewrite fidelity.md and fidelity.svg of a finished fidelity folder from its
    /// fidelity.json, running nothing.
    #[arg(long, conflicts_with = "config")]
    pub from: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunOverrides,
}

#[derive(Debug, Args)]
pub struct WaypointsArgs {
    /// An eval config whose agent is etpnav, mv-topo or fild-nav.
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override the config's output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// At most this many episodes per split.
    #[arg(long)]
    pub limit: Option<usize>,
}

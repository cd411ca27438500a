//! `vln import`: a VLN-CE split (episodes `json.gz` and `_gt.json.gz`) into an episodes file,
//! keeping the episodes whose languages are asked for (VLN-CE's `EVAL.LANGUAGES`) and whose
//! scenes have a capture.
//!
//! An episode's capture is found as every reader finds it (`format::validate::capture_for`):
//! `<scenes_dir>/<scene_id>.<profile>.mcap`, the scene id being VLN-CE's scene path's file stem
//! (`format::vlnce::scene_of`).

use crate::format::capture::SceneCapture;
use crate::format::channels::FORMAT_VERSION;
use crate::format::episodes::{DatasetInfo, EpisodeSet};
use crate::format::validate::capture_for;
use crate::format::vlnce::{self, Layout, VlnceError};
use crate::format::FormatError;
use crate::profile::SensorProfile;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::PathBuf;

/// VLN-CE's `ALL_LANGUAGES_MASK`.
pub const ALL_LANGUAGES: &str = "*";

#[derive(Debug, Clone)]
pub struct ImportOptions {
    pub layout: Layout,
    pub episodes: PathBuf,
    /// Default: `<name>_gt.json.gz` beside the episodes file.
    pub gt: Option<PathBuf>,
    /// Default: an exported file's own, else the layout's name.
    pub dataset: Option<String>,
    /// Default: an exported file's own, else the file name's (`val_unseen_guide.json.gz`).
    pub split: Option<String>,
    /// The captures' sensor profile name; default: an exported file's own, else the dataset's.
    pub profile: Option<String>,
    pub scenes_dir: PathBuf,
    /// Languages kept (`*` or empty: all).
    pub languages: Vec<String>,
    pub skip_missing_scenes: bool,
    pub out: PathBuf,
}

/// A scene that episodes use and that has no capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissingScene {
    pub scene_id: String,
    pub episodes: usize,
    pub capture: PathBuf,
}

impl fmt::Display for MissingScene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({} episode{}, no {})", self.scene_id, self.episodes, if self.episodes == 1 { "" } else { "s" }, self.capture.display())
    }
}

fn list(missing: &[MissingScene]) -> String {
    missing.iter().map(|m| m.to_string()).collect::<Vec<_>>().join("; ")
}

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Vlnce(#[from] VlnceError),
    #[error("{episodes} episodes use {} scenes that have no capture in {}: {}; record them, or pass --skip-missing-scenes to import the rest", missing.len(), scenes_dir.display(), list(missing))]
    MissingScenes { scenes_dir: PathBuf, missing: Vec<MissingScene>, episodes: usize },
    #[error("{}: no episode is left to import ({reason})", path.display())]
    NoEpisodes { path: PathBuf, reason: String },
    #[error("{}: the split cannot be told from the file name; give it with --split", path.display())]
    NoSplit { path: PathBuf },
    #[error("sensor profile `{name}` is not built in and no capture of it was found to read it from (built in: r2r-ce, rxr-ce)")]
    UnknownProfile { name: String },
    #[error("the capture {} cannot be read for its sensor profile", path.display())]
    Capture { path: PathBuf, #[source] source: FormatError },
    #[error("{}: the episodes file cannot be written", path.display())]
    Write { path: PathBuf, #[source] source: FormatError },
    #[error("{}: the output would replace the input", path.display())]
    SameFile { path: PathBuf },
}

/// What an import did.
#[derive(Debug, Clone)]
pub struct ImportReport {
    pub path: PathBuf,
    pub gt: PathBuf,
    pub info: DatasetInfo,
    /// Episodes in the VLN-CE file.
    pub read: usize,
    /// Left out by the language filter, per language.
    pub filtered: BTreeMap<String, usize>,
    /// Scenes without a capture whose episodes were skipped (`--skip-missing-scenes`).
    pub skipped_scenes: Vec<MissingScene>,
    pub gt_unused: usize,
    /// Python `NaN` values read as null.
    pub non_finite: usize,
    /// Whether the file was one vln exported (its dataset info came with it).
    pub exported_by_vln: bool,
}

impl ImportReport {
    pub fn skipped_for_scenes(&self) -> usize {
        self.skipped_scenes.iter().map(|m| m.episodes).sum()
    }
}

pub fn import(opts: &ImportOptions) -> Result<ImportReport, ImportError> {
    let gt = opts.gt.clone().unwrap_or_else(|| vlnce::gt_path_for(&opts.episodes));
    if opts.out == opts.episodes || opts.out == gt {
        return Err(ImportError::SameFile { path: opts.out.clone() });
    }
    let read = vlnce::read(opts.layout, &opts.episodes, &gt)?;
    let total = read.episodes.len();
    let mut episodes = read.episodes;

    let all_languages = opts.languages.is_empty() || opts.languages.iter().any(|l| l == ALL_LANGUAGES);
    let mut filtered = BTreeMap::new();
    if !all_languages {
        episodes.retain(|e| {
            let keep = opts.languages.contains(&e.instruction.language);
            if !keep {
                *filtered.entry(e.instruction.language.clone()).or_insert(0) += 1;
            }
            keep
        });
    }
    if episodes.is_empty() {
        let reason = if total == 0 { "the file holds none".to_string() } else { format!("none of its {total} episodes is in {}", opts.languages.join(", ")) };
        return Err(ImportError::NoEpisodes { path: opts.episodes.clone(), reason });
    }

    let dataset = opts.dataset.clone().or_else(|| read.info.as_ref().map(|i| i.dataset.clone())).unwrap_or_else(|| opts.layout.name().to_string());
    let split = match opts.split.clone().or_else(|| read.info.as_ref().map(|i| i.split.clone())).or_else(|| vlnce::split_from_file_name(&opts.episodes)) {
        Some(s) => s,
        None => return Err(ImportError::NoSplit { path: opts.episodes.clone() }),
    };
    let profile_name = opts.profile.clone().or_else(|| read.info.as_ref().map(|i| i.profile.name.clone())).unwrap_or_else(|| dataset.clone());

    // Every scene without a capture, once, with how many episodes it has.
    let mut per_scene: BTreeMap<&str, usize> = BTreeMap::new();
    for e in &episodes {
        *per_scene.entry(e.scene_id.as_str()).or_insert(0) += 1;
    }
    let mut missing = Vec::new();
    let mut first_capture = None;
    for (&scene, &n) in &per_scene {
        let capture = capture_for(&opts.scenes_dir, scene, &profile_name);
        if capture.is_file() {
            first_capture.get_or_insert(capture);
        } else {
            missing.push(MissingScene { scene_id: scene.to_string(), episodes: n, capture });
        }
    }
    let missing_episodes: usize = missing.iter().map(|m| m.episodes).sum();
    if !missing.is_empty() && !opts.skip_missing_scenes {
        return Err(ImportError::MissingScenes { scenes_dir: opts.scenes_dir.clone(), missing, episodes: missing_episodes });
    }
    let gone: BTreeSet<String> = missing.iter().map(|m| m.scene_id.clone()).collect();
    episodes.retain(|e| !gone.contains(&e.scene_id));
    if episodes.is_empty() {
        return Err(ImportError::NoEpisodes { path: opts.episodes.clone(), reason: format!("no scene has a capture in {}", opts.scenes_dir.display()) });
    }

    let profile = match (&read.info, &first_capture) {
        (Some(i), _) if i.profile.name == profile_name => i.profile.clone(),
        // The captures' own profile: an episodes file replays only in captures of an equal one.
        (_, Some(path)) => SceneCapture::open(path).map_err(|source| ImportError::Capture { path: path.clone(), source })?.profile().clone(),
        _ => SensorProfile::by_name(&profile_name).ok_or_else(|| ImportError::UnknownProfile { name: profile_name.clone() })?,
    };

    let dropped = episodes.len() != total;
    let exported_by_vln = read.info.is_some();
    let info = match read.info {
        // An exported file's info, as it was, where every episode came back.
        Some(mut i) => {
            i.dataset = dataset;
            i.split = split;
            i.profile = profile;
            i.instruction_vocab = read.instruction_vocab;
            if dropped {
                let scenes: BTreeSet<&str> = episodes.iter().map(|e| e.scene_id.as_str()).collect();
                let languages: BTreeSet<&str> = episodes.iter().map(|e| e.instruction.language.as_str()).collect();
                i.scenes.retain(|s| scenes.contains(s.as_str()));
                i.languages.retain(|l| languages.contains(l.as_str()));
                i.episode_count = episodes.len();
            }
            i
        }
        None => DatasetInfo {
            format_version: FORMAT_VERSION,
            dataset,
            split,
            profile,
            scenes: episodes.iter().map(|e| e.scene_id.clone()).collect::<BTreeSet<_>>().into_iter().collect(),
            languages: episodes.iter().map(|e| e.instruction.language.clone()).collect::<BTreeSet<_>>().into_iter().collect(),
            episode_count: episodes.len(),
            source: format!("VLN-CE {} {}", opts.layout.name(), opts.episodes.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()),
            action_space: Default::default(),
            instruction_vocab: read.instruction_vocab,
        },
    };
    let set = EpisodeSet { info, episodes };
    set.write(&opts.out).map_err(|source| ImportError::Write { path: opts.out.clone(), source })?;
    Ok(ImportReport {
        path: opts.out.clone(),
        gt,
        info: set.info,
        read: total,
        filtered,
        skipped_scenes: missing,
        gt_unused: read.gt_unused,
        non_finite: read.non_finite,
        exported_by_vln,
    })
}

//! VLN-CE's episode files, read into vln's episodes and written from them field for field:
//! R2R-CE's `R2R_VLNCE_v1-3_preprocessed/{split}/{split}.json.gz` and RxR-CE's
//! `RxR_VLNCE_v0/{split}/{split}_{role}.json.gz`, each with its `_gt.json.gz`.
//!
//! The fields are those of the loaders: VLN-CE `habitat_extensions/task.py` (`VLNCEDatasetV1`,
//! `RxRVLNCEDatasetV1`, `VLNExtendedEpisode`, `ExtendedInstructionData`), habitat-lab
//! `habitat/datasets/vln/r2r_vln_dataset.py` and `habitat/tasks/vln/vln.py` (`VLNEpisode`,
//! `InstructionData`); the `_gt` files are read as VLN-CE's `NDTW` measure reads them
//! (`habitat_extensions/measures.py`: keyed by `str(episode_id)`). Those loaders build attrs
//! classes from each record, which refuse unknown keys, so a key they do not know is an error
//! here too, never dropped.
//!
//! What vln keeps and VLN-CE's layout has no place for (the landmark annotations, R2R-CE's
//! instruction id and language, the dataset info) is written under a top-level `vln` key, which
//! VLN-CE's loaders never read (they read `episodes` and `instruction_vocab` only), so that an
//! exported split imports back equal in every field. docs/format.md describes the rules.

use super::episodes::{DatasetInfo, Episode, EpisodeInfo, EpisodeSet, Goal, Instruction, InstructionToken, InstructionVocab, Landmark};
use crate::geometry::Point3;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// VLN-CE's `DEFAULT_SCENE_PATH_PREFIX`, which its loaders strip from a scene id.
pub const SCENE_PATH_PREFIX: &str = "data/scene_datasets/";

/// Which of VLN-CE's two episode layouts a file is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `VLNCEDatasetV1`: habitat-lab's `InstructionData` (text and tokens) and the
    /// `instruction_vocab`.
    R2r,
    /// `RxRVLNCEDatasetV1`: `ExtendedInstructionData` (id, language, annotator, edit distance,
    /// timed words), no vocabulary.
    Rxr,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::R2r => "r2r-ce",
            Layout::Rxr => "rxr-ce",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "r2r-ce" | "r2r" => Some(Layout::R2r),
            "rxr-ce" | "rxr" => Some(Layout::Rxr),
            _ => None,
        }
    }

    /// The layout a dataset's episodes are exported in: RxR-CE's for `rxr-ce`, R2R-CE's for the
    /// rest (Robo-VLN's episodes are R2R's).
    pub fn for_dataset(dataset: &str) -> Self {
        if dataset == "rxr-ce" {
            Layout::Rxr
        } else {
            Layout::R2r
        }
    }

    /// The instruction keys the layout's loader accepts.
    fn instruction_keys(self) -> &'static [&'static str] {
        match self {
            Layout::R2r => &["instruction_text", "instruction_tokens"],
            Layout::Rxr => &["instruction_text", "instruction_id", "language", "annotator_id", "edit_distance", "timed_instruction", "instruction_tokens"],
        }
    }

    /// The file names VLN-CE gives a split, relative to the dataset folder: R2R-CE's
    /// `{split}/{split}.json.gz`, RxR-CE's `{split}/{split}_guide.json.gz`.
    pub fn file_names(self, split: &str) -> (PathBuf, PathBuf) {
        let stem = match self {
            Layout::R2r => split.to_string(),
            Layout::Rxr => format!("{split}_guide"),
        };
        (Path::new(split).join(format!("{stem}.json.gz")), Path::new(split).join(format!("{stem}_gt.json.gz")))
    }
}

/// Where in a file a bad value is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeAt {
    /// Position in the file's `episodes` list.
    pub index: usize,
    pub episode_id: Option<String>,
}

impl fmt::Display for EpisodeAt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.episode_id {
            Some(id) => write!(f, "episode {} (episode_id {id}): ", self.index),
            None => write!(f, "episode {}: ", self.index),
        }
    }
}

fn at_label(at: &Option<EpisodeAt>) -> String {
    at.as_ref().map(|a| a.to_string()).unwrap_or_default()
}

#[derive(Debug, thiserror::Error)]
pub enum VlnceError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, #[source] source: std::io::Error },
    #[error("{}: not gzip data, as VLN-CE's .json.gz files are", path.display())]
    Gzip { path: PathBuf, #[source] source: std::io::Error },
    #[error("{}: not JSON", path.display())]
    Json { path: PathBuf, #[source] source: serde_json::Error },
    /// A value that is not VLN-CE's layout: the file, the episode and the field.
    #[error("{}: {}field `{field}`: {reason}", path.display(), at_label(at))]
    Layout { path: PathBuf, at: Option<EpisodeAt>, field: String, reason: String },
    #[error("{}: no entry for {}(the `_gt` file must hold every episode's locations)", gt.display(), at)]
    MissingGt { gt: PathBuf, at: EpisodeAt },
    #[error("{}: episode_id {id} is used by episodes {first} and {second}; ids must be unique in a split", path.display())]
    DuplicateId { path: PathBuf, id: String, first: usize, second: usize },
}

/// A value's problem, before the caller adds the file and the episode.
struct Bad {
    field: String,
    reason: String,
}

fn bad(field: &str, reason: impl fmt::Display) -> Bad {
    Bad { field: field.to_string(), reason: reason.to_string() }
}

type R<T> = Result<T, Bad>;

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

fn object<'v>(v: &'v Value, field: &str) -> R<&'v Map<String, Value>> {
    v.as_object().ok_or_else(|| bad(field, format!("expected an object, found {}", kind(v))))
}

fn array<'v>(v: &'v Value, field: &str) -> R<&'v Vec<Value>> {
    v.as_array().ok_or_else(|| bad(field, format!("expected a list, found {}", kind(v))))
}

/// A present, non-null key.
fn required<'v>(m: &'v Map<String, Value>, key: &str, field: &str) -> R<&'v Value> {
    match m.get(key) {
        None => Err(bad(field, "missing")),
        Some(Value::Null) => Err(bad(field, "is null")),
        Some(v) => Ok(v),
    }
}

/// A key that may be absent or null (attrs' `Optional[...] = None`).
fn optional<'v>(m: &'v Map<String, Value>, key: &str) -> Option<&'v Value> {
    m.get(key).filter(|v| !v.is_null())
}

fn number(v: &Value, field: &str) -> R<f64> {
    v.as_f64().ok_or_else(|| bad(field, format!("expected a number, found {}", kind(v))))
}

fn string(v: &Value, field: &str) -> R<String> {
    v.as_str().map(str::to_string).ok_or_else(|| bad(field, format!("expected a string, found {}", kind(v))))
}

/// An id: a string, or an integer (R2R-CE's ids are integers, which VLN-CE's loader turns into
/// strings with `str()`) read as its decimal digits.
fn id(v: &Value, field: &str) -> R<String> {
    match v {
        Value::String(s) => Ok(s.clone()),
        Value::Number(n) if n.is_u64() || n.is_i64() => Ok(n.to_string()),
        _ => Err(bad(field, format!("expected an integer or a string id, found {}", kind(v)))),
    }
}

/// An id as VLN-CE's files spell it: the integer when the string is one written canonically,
/// else the string (the inverse of [`id`]).
pub fn id_value(s: &str) -> Value {
    match s.parse::<u64>() {
        Ok(n) if n.to_string() == s => Value::from(n),
        _ => Value::from(s),
    }
}

fn numbers<const N: usize>(v: &Value, field: &str) -> R<[f64; N]> {
    let a = array(v, field)?;
    if a.len() != N {
        return Err(bad(field, format!("expected {N} numbers, found a list of {}", a.len())));
    }
    let mut out = [0.0; N];
    for (k, x) in a.iter().enumerate() {
        out[k] = number(x, &format!("{field}[{k}]"))?;
    }
    Ok(out)
}

fn points(v: &Value, field: &str) -> R<Vec<Point3>> {
    array(v, field)?.iter().enumerate().map(|(k, p)| numbers::<3>(p, &format!("{field}[{k}]"))).collect()
}

/// Every key of `m` is one of `known`; `prefix` names the object in the message.
fn only_keys(m: &Map<String, Value>, known: &[&str], prefix: &str, why: &str) -> R<()> {
    match m.keys().find(|k| !known.contains(&k.as_str())) {
        Some(k) => Err(bad(&format!("{prefix}{k}"), format!("unknown field ({why})"))),
        None => Ok(()),
    }
}

/// The scene a VLN-CE scene id names: habitat-lab's `Dataset.scene_from_scene_path`, the
/// file name without its extension (`mp3d/<scan>/<scan>.glb` -> `<scan>`), after VLN-CE's
/// `data/scene_datasets/` prefix is stripped.
pub fn scene_of(scene_path: &str) -> Option<String> {
    let p = scene_path.strip_prefix(SCENE_PATH_PREFIX).unwrap_or(scene_path);
    let name = p.rsplit('/').next().unwrap_or(p);
    let stem = match name.rfind('.') {
        Some(dot) if dot > 0 => &name[..dot],
        _ => name,
    };
    (!stem.is_empty()).then(|| stem.to_string())
}

/// The scene id VLN-CE's Matterport3D episodes use for a scene.
pub fn canonical_scene_path(scene: &str) -> String {
    format!("mp3d/{scene}/{scene}.glb")
}

/// The `_gt` file beside an episodes file: `<name>_gt.json.gz` for `<name>.json.gz`.
pub fn gt_path_for(episodes: &Path) -> PathBuf {
    let name = episodes.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let gt = match name.strip_suffix(".json.gz") {
        Some(stem) => format!("{stem}_gt.json.gz"),
        None => match name.strip_suffix(".json") {
            Some(stem) => format!("{stem}_gt.json"),
            None => format!("{name}_gt"),
        },
    };
    episodes.with_file_name(gt)
}

/// The split a file's name says: `val_unseen.json.gz`, `val_unseen_guide.json.gz` and
/// `rxr_val_unseen_guide.json.gz` are all `val_unseen`.
pub fn split_from_file_name(episodes: &Path) -> Option<String> {
    let name = episodes.file_name()?.to_string_lossy().into_owned();
    let stem = name.strip_suffix(".json.gz").or_else(|| name.strip_suffix(".json"))?;
    let stem = stem.strip_suffix("_guide").or_else(|| stem.strip_suffix("_follower")).unwrap_or(stem);
    let stem = stem.strip_prefix("rxr_").unwrap_or(stem);
    (!stem.is_empty()).then(|| stem.to_string())
}

/// Python's `json` writes `float('nan')` as `NaN` (RxR's timed words have such times) and
/// infinities as `Infinity`, which JSON has no spelling for: outside strings they are read as
/// null. Returns the text and how many were replaced.
fn python_literals_to_null(text: String) -> (String, usize) {
    if !text.contains("NaN") && !text.contains("Infinity") {
        return (text, 0);
    }
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let (mut in_string, mut escaped, mut count, mut last, mut i) = (false, false, 0, 0, 0);
    while i < b.len() {
        let c = b[i];
        if in_string {
            if escaped {
                escaped = false;
            } else if c == b'\\' {
                escaped = true;
            } else if c == b'"' {
                in_string = false;
            }
            i += 1;
            continue;
        }
        if c == b'"' {
            in_string = true;
            i += 1;
            continue;
        }
        let literal = ["NaN", "Infinity", "-Infinity"].into_iter().find(|l| b[i..].starts_with(l.as_bytes()));
        if let Some(l) = literal {
            out.push_str(&text[last..i]);
            out.push_str("null");
            i += l.len();
            last = i;
            count += 1;
        } else {
            i += 1;
        }
    }
    out.push_str(&text[last..]);
    (out, count)
}

/// A `.json.gz` (or plain `.json`) file's JSON, with Python's non-finite literals as null.
fn read_json(path: &Path) -> Result<(Value, usize), VlnceError> {
    let bytes = std::fs::read(path).map_err(|source| VlnceError::Io { path: path.to_path_buf(), source })?;
    let gzipped = bytes.starts_with(&[0x1f, 0x8b]);
    if !gzipped && path.to_string_lossy().ends_with(".gz") {
        let source = std::io::Error::new(std::io::ErrorKind::InvalidData, "the file does not start with gzip's magic bytes");
        return Err(VlnceError::Gzip { path: path.to_path_buf(), source });
    }
    let text = if gzipped {
        let mut s = String::new();
        flate2::read::MultiGzDecoder::new(&bytes[..]).read_to_string(&mut s).map_err(|source| VlnceError::Gzip { path: path.to_path_buf(), source })?;
        s
    } else {
        String::from_utf8(bytes).map_err(|e| VlnceError::Io { path: path.to_path_buf(), source: std::io::Error::new(std::io::ErrorKind::InvalidData, e) })?
    };
    let (text, replaced) = python_literals_to_null(text);
    let v = serde_json::from_str(&text).map_err(|source| VlnceError::Json { path: path.to_path_buf(), source })?;
    Ok((v, replaced))
}

/// What an exported file keeps under its `vln` key.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    /// The episodes file's info, less the vocabulary (the file's `instruction_vocab`).
    info: DatasetInfo,
    /// Per episode id, the fields the layout has no place for.
    #[serde(default)]
    episodes: BTreeMap<String, Extras>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extras {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    landmarks: Vec<Landmark>,
    /// The instruction's fields its record cannot hold in this layout (R2R-CE's holds only the
    /// text and the tokens).
    #[serde(default, skip_serializing_if = "Map::is_empty")]
    instruction: Map<String, Value>,
}

/// VLN-CE's episodes as vln reads them.
#[derive(Debug, Clone)]
pub struct VlnceEpisodes {
    pub episodes: Vec<Episode>,
    pub instruction_vocab: Option<InstructionVocab>,
    /// The dataset info an exported file carries (None for VLN-CE's own files).
    pub info: Option<DatasetInfo>,
    /// `_gt` entries that belong to no episode of the file (other languages or roles).
    pub gt_unused: usize,
    /// Python `NaN` / `Infinity` literals read as null.
    pub non_finite: usize,
}

/// Habitat-lab's `NavigationEpisode` fields VLN-CE's episodes never set: accepted when null.
const HABITAT_DEFAULTS: [&str; 2] = ["start_room", "shortest_paths"];
const EPISODE_KEYS: [&str; 9] = ["episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "info", "goals", "reference_path", "instruction"];

fn parse_episode(layout: Layout, v: &Value) -> R<Episode> {
    let m = object(v, "episodes[]")?;
    let mut known: Vec<&str> = EPISODE_KEYS.to_vec();
    known.extend(HABITAT_DEFAULTS);
    only_keys(m, &known, "", "VLN-CE's VLNExtendedEpisode has no such field")?;
    for k in HABITAT_DEFAULTS {
        if optional(m, k).is_some() {
            return Err(bad(k, "set, but VLN-CE's episodes leave it null and vln has no place for it"));
        }
    }
    let scene_path = string(required(m, "scene_id", "scene_id")?, "scene_id")?;
    let scene_id = scene_of(&scene_path).ok_or_else(|| bad("scene_id", format!("`{scene_path}` names no scene file")))?;
    let info_m = object(required(m, "info", "info")?, "info")?;
    only_keys(info_m, &["geodesic_distance"], "info.", "vln keeps geodesic_distance only")?;
    let goals = array(required(m, "goals", "goals")?, "goals")?
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let f = format!("goals[{k}]");
            let gm = object(g, &f)?;
            only_keys(gm, &["position", "radius"], &format!("{f}."), "habitat's NavigationGoal has position and radius")?;
            Ok(Goal { position: numbers::<3>(required(gm, "position", &format!("{f}.position"))?, &format!("{f}.position"))?, radius: number(required(gm, "radius", &format!("{f}.radius"))?, &format!("{f}.radius"))? })
        })
        .collect::<R<Vec<Goal>>>()?;
    Ok(Episode {
        episode_id: id(required(m, "episode_id", "episode_id")?, "episode_id")?,
        trajectory_id: id(required(m, "trajectory_id", "trajectory_id")?, "trajectory_id")?,
        scene_path: (canonical_scene_path(&scene_id) != scene_path).then_some(scene_path),
        scene_id,
        start_position: numbers::<3>(required(m, "start_position", "start_position")?, "start_position")?,
        start_rotation: numbers::<4>(required(m, "start_rotation", "start_rotation")?, "start_rotation")?,
        goals,
        reference_path: points(required(m, "reference_path", "reference_path")?, "reference_path")?,
        info: EpisodeInfo { geodesic_distance: number(required(info_m, "geodesic_distance", "info.geodesic_distance")?, "info.geodesic_distance")? },
        instruction: parse_instruction(layout, required(m, "instruction", "instruction")?)?,
        ..Default::default()
    })
}

fn parse_instruction(layout: Layout, v: &Value) -> R<Instruction> {
    let m = object(v, "instruction")?;
    let why = match layout {
        Layout::R2r => "R2R-CE's loader builds habitat-lab's InstructionData: instruction_text and instruction_tokens",
        Layout::Rxr => "VLN-CE's ExtendedInstructionData has no such field",
    };
    only_keys(m, layout.instruction_keys(), "instruction.", why)?;
    let tokens = match optional(m, "instruction_tokens") {
        None => None,
        Some(t) => Some(
            array(t, "instruction.instruction_tokens")?
                .iter()
                .enumerate()
                .map(|(k, x)| match x {
                    Value::String(s) => Ok(InstructionToken::Word(s.clone())),
                    Value::Number(n) if n.is_u64() => Ok(InstructionToken::Index(n.as_u64().unwrap_or(0))),
                    _ => Err(bad(&format!("instruction.instruction_tokens[{k}]"), format!("expected a vocabulary index or a word, found {}", kind(x)))),
                })
                .collect::<R<Vec<_>>>()?,
        ),
    };
    let timed = match optional(m, "timed_instruction") {
        None => None,
        Some(t) => Some(
            array(t, "instruction.timed_instruction")?
                .iter()
                .enumerate()
                .map(|(k, w)| Ok(object(w, &format!("instruction.timed_instruction[{k}]"))?.iter().map(|(a, b)| (a.clone(), b.clone())).collect()))
                .collect::<R<Vec<_>>>()?,
        ),
    };
    let (instruction_id, language) = match layout {
        // R2R-CE's instructions have neither; filled in by the caller.
        Layout::R2r => (String::new(), String::new()),
        Layout::Rxr => (id(required(m, "instruction_id", "instruction.instruction_id")?, "instruction.instruction_id")?, string(required(m, "language", "instruction.language")?, "instruction.language")?),
    };
    Ok(Instruction {
        instruction_text: string(required(m, "instruction_text", "instruction.instruction_text")?, "instruction.instruction_text")?,
        instruction_id,
        language,
        instruction_tokens: tokens,
        annotator_id: optional(m, "annotator_id").map(|a| id(a, "instruction.annotator_id")).transpose()?,
        edit_distance: optional(m, "edit_distance").map(|e| number(e, "instruction.edit_distance")).transpose()?,
        timed_instruction: timed,
    })
}

/// The vocabulary, or None for an empty one (what vln writes where R2R-CE's loader needs the
/// key and the episodes came without one).
fn parse_vocab(v: &Value) -> R<Option<InstructionVocab>> {
    let m = object(v, "instruction_vocab")?;
    let words = array(required(m, "word_list", "instruction_vocab.word_list")?, "instruction_vocab.word_list")?;
    let word_list = words.iter().enumerate().map(|(k, w)| string(w, &format!("instruction_vocab.word_list[{k}]"))).collect::<R<Vec<_>>>()?;
    let other: BTreeMap<String, Value> = m.iter().filter(|(k, _)| *k != "word_list").map(|(k, v)| (k.clone(), v.clone())).collect();
    Ok((!(word_list.is_empty() && other.is_empty())).then_some(InstructionVocab { word_list, other }))
}

/// Read a VLN-CE episodes file and its `_gt` file.
pub fn read(layout: Layout, episodes_path: &Path, gt_path: &Path) -> Result<VlnceEpisodes, VlnceError> {
    let layout_err = |at: Option<EpisodeAt>, b: Bad| VlnceError::Layout { path: episodes_path.to_path_buf(), at, field: b.field, reason: b.reason };
    let (root, mut non_finite) = read_json(episodes_path)?;
    let top = object(&root, "(the file)").map_err(|b| layout_err(None, b))?;
    only_keys(top, &["episodes", "instruction_vocab", "vln"], "", "VLN-CE's loaders read episodes and instruction_vocab only, so vln would drop it").map_err(|b| layout_err(None, b))?;
    let instruction_vocab = match (layout, top.get("instruction_vocab")) {
        (Layout::R2r, None) => return Err(layout_err(None, bad("instruction_vocab", "missing (R2R-CE's loader reads its word_list)"))),
        (_, None) | (_, Some(Value::Null)) => None,
        (_, Some(v)) => parse_vocab(v).map_err(|b| layout_err(None, b))?,
    };
    let sidecar: Option<Sidecar> = match top.get("vln") {
        None => None,
        Some(v) => Some(serde_json::from_value(v.clone()).map_err(|e| layout_err(None, bad("vln", e)))?),
    };
    let list = array(required(top, "episodes", "episodes").map_err(|b| layout_err(None, b))?, "episodes").map_err(|b| layout_err(None, b))?;
    let mut episodes = Vec::with_capacity(list.len());
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    for (index, v) in list.iter().enumerate() {
        let at = || EpisodeAt { index, episode_id: v.get("episode_id").and_then(|x| id(x, "").ok()) };
        let mut ep = parse_episode(layout, v).map_err(|b| layout_err(Some(at()), b))?;
        if let Some(first) = seen.insert(ep.episode_id.clone(), index) {
            return Err(VlnceError::DuplicateId { path: episodes_path.to_path_buf(), id: ep.episode_id, first, second: index });
        }
        if layout == Layout::R2r {
            // R2R's instructions are English and one per episode (docs/format.md).
            ep.instruction.instruction_id = ep.episode_id.clone();
            ep.instruction.language = "en-US".into();
        }
        if let Some(extras) = sidecar.as_ref().and_then(|s| s.episodes.get(&ep.episode_id)) {
            ep.landmarks = extras.landmarks.clone();
            if !extras.instruction.is_empty() {
                let mut m = match serde_json::to_value(&ep.instruction) {
                    Ok(Value::Object(m)) => m,
                    _ => Map::new(),
                };
                m.extend(extras.instruction.clone());
                ep.instruction = serde_json::from_value(Value::Object(m)).map_err(|e| layout_err(Some(at()), bad(&format!("vln.episodes.{}.instruction", ep.episode_id), e)))?;
            }
        }
        episodes.push(ep);
    }

    let (gt_root, gt_non_finite) = read_json(gt_path)?;
    non_finite += gt_non_finite;
    let gt_err = |at: Option<EpisodeAt>, b: Bad| VlnceError::Layout { path: gt_path.to_path_buf(), at, field: b.field, reason: b.reason };
    let gt = object(&gt_root, "(the file)").map_err(|b| gt_err(None, b))?;
    for (index, ep) in episodes.iter_mut().enumerate() {
        let at = || EpisodeAt { index, episode_id: Some(ep.episode_id.clone()) };
        let entry = gt.get(&ep.episode_id).ok_or_else(|| VlnceError::MissingGt { gt: gt_path.to_path_buf(), at: at() })?;
        let key = |f: &str| format!("{}.{f}", ep.episode_id);
        let m = object(entry, &ep.episode_id).map_err(|b| gt_err(Some(at()), b))?;
        only_keys(m, &["locations", "actions", "forward_steps"], &format!("{}.", ep.episode_id), "a _gt entry holds locations, actions and forward_steps").map_err(|b| gt_err(Some(at()), b))?;
        ep.locations = points(required(m, "locations", &key("locations")).map_err(|b| gt_err(Some(at()), b))?, &key("locations")).map_err(|b| gt_err(Some(at()), b))?;
        ep.actions = match optional(m, "actions") {
            None => None,
            Some(a) => Some(
                array(a, &key("actions"))
                    .and_then(|a| a.iter().enumerate().map(|(k, x)| x.as_i64().ok_or_else(|| bad(&format!("{}[{k}]", key("actions")), format!("expected an action index, found {}", kind(x))))).collect::<R<Vec<_>>>())
                    .map_err(|b| gt_err(Some(at()), b))?,
            ),
        };
        ep.forward_steps = match optional(m, "forward_steps") {
            None => None,
            Some(f) => Some(f.as_u64().ok_or_else(|| gt_err(Some(at()), bad(&key("forward_steps"), format!("expected a count, found {}", kind(f)))))?),
        };
    }
    let gt_unused = gt.len() - episodes.iter().filter(|e| gt.contains_key(&e.episode_id)).count();
    Ok(VlnceEpisodes { episodes, instruction_vocab, info: sidecar.map(|s| s.info), gt_unused, non_finite })
}

/// The two files written.
#[derive(Debug, Clone)]
pub struct Written {
    pub episodes: PathBuf,
    pub gt: PathBuf,
}

fn write_gz(path: &Path, value: &Value) -> Result<(), VlnceError> {
    let io = |source| VlnceError::Io { path: path.to_path_buf(), source };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let tmp = path.with_extension("gz.partial");
    let file = std::fs::File::create(&tmp).map_err(io)?;
    let mut gz = flate2::write::GzEncoder::new(std::io::BufWriter::new(file), flate2::Compression::default());
    serde_json::to_writer(&mut gz, value).map_err(|e| io(std::io::Error::other(e)))?;
    gz.finish().and_then(|mut w| w.flush()).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

fn episode_value(layout: Layout, ep: &Episode) -> (Value, Extras) {
    let own = match serde_json::to_value(&ep.instruction) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    };
    let keys = layout.instruction_keys();
    // What the layout's record cannot hold goes to the extras as vln spells it.
    let rest: Map<String, Value> = own.iter().filter(|(k, _)| !keys.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect();
    let mut instruction: Map<String, Value> = own.into_iter().filter(|(k, _)| keys.contains(&k.as_str())).collect();
    for k in ["instruction_id", "annotator_id"] {
        if let Some(Value::String(s)) = instruction.get(k) {
            let v = id_value(s);
            instruction.insert(k.into(), v);
        }
    }
    let goals: Vec<Value> = ep.goals.iter().map(|g| serde_json::json!({"position": g.position, "radius": g.radius})).collect();
    let v = serde_json::json!({
        "episode_id": id_value(&ep.episode_id),
        "trajectory_id": id_value(&ep.trajectory_id),
        "scene_id": ep.scene_path.clone().unwrap_or_else(|| canonical_scene_path(&ep.scene_id)),
        "start_position": ep.start_position,
        "start_rotation": ep.start_rotation,
        "info": {"geodesic_distance": ep.info.geodesic_distance},
        "goals": goals,
        "reference_path": ep.reference_path,
        "instruction": instruction,
    });
    (v, Extras { landmarks: ep.landmarks.clone(), instruction: rest })
}

/// Write an episodes file's episodes in VLN-CE's layout: the episodes file and its `_gt`.
pub fn write(set: &EpisodeSet, layout: Layout, episodes_path: &Path, gt_path: &Path) -> Result<Written, VlnceError> {
    let mut list = Vec::with_capacity(set.episodes.len());
    let mut gt = Map::new();
    let mut extras = BTreeMap::new();
    for ep in &set.episodes {
        let (v, x) = episode_value(layout, ep);
        list.push(v);
        if !(x.landmarks.is_empty() && x.instruction.is_empty()) {
            extras.insert(ep.episode_id.clone(), x);
        }
        let mut entry = Map::new();
        entry.insert("locations".into(), serde_json::json!(ep.locations));
        if let Some(a) = &ep.actions {
            entry.insert("actions".into(), serde_json::json!(a));
        }
        if let Some(f) = ep.forward_steps {
            entry.insert("forward_steps".into(), f.into());
        }
        gt.insert(ep.episode_id.clone(), Value::Object(entry));
    }
    let mut info = set.info.clone();
    let vocab = info.instruction_vocab.take();
    let mut root = Map::new();
    root.insert("episodes".into(), Value::Array(list));
    match (&vocab, layout) {
        (Some(v), _) => {
            root.insert("instruction_vocab".into(), serde_json::to_value(v).unwrap_or(Value::Null));
        }
        // R2R-CE's loader reads `instruction_vocab["word_list"]`: an empty one when there is none.
        (None, Layout::R2r) => {
            root.insert("instruction_vocab".into(), serde_json::json!({"word_list": []}));
        }
        (None, Layout::Rxr) => {}
    }
    let sidecar = Sidecar { info, episodes: extras };
    root.insert("vln".into(), serde_json::to_value(&sidecar).map_err(|e| VlnceError::Io { path: episodes_path.to_path_buf(), source: std::io::Error::other(e) })?);
    write_gz(episodes_path, &Value::Object(root))?;
    write_gz(gt_path, &Value::Object(gt))?;
    Ok(Written { episodes: episodes_path.to_path_buf(), gt: gt_path.to_path_buf() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_ids_map_to_their_file_stem() {
        assert_eq!(scene_of("mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb").as_deref(), Some("7y3sRwLe3Va"));
        assert_eq!(scene_of("data/scene_datasets/mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb").as_deref(), Some("zsNo4HB9uLZ"));
        assert_eq!(scene_of("hm3d/00800-TEEsavR23oF/TEEsavR23oF.basis.glb").as_deref(), Some("TEEsavR23oF.basis"));
        assert_eq!(scene_of("synth_s00").as_deref(), Some("synth_s00"));
        assert_eq!(scene_of("mp3d/x/"), None);
        assert_eq!(canonical_scene_path("abc"), "mp3d/abc/abc.glb");
    }

    #[test]
    fn file_names_give_the_split_and_the_gt() {
        for (name, split, gt) in [
            ("R2R_VLNCE_v1-3_preprocessed/val_unseen/val_unseen.json.gz", "val_unseen", "val_unseen_gt.json.gz"),
            ("RxR_VLNCE_v0/val_seen/val_seen_guide.json.gz", "val_seen", "val_seen_guide_gt.json.gz"),
            ("rxr_train_guide.json.gz", "train", "rxr_train_guide_gt.json.gz"),
            ("x/test.json", "test", "test_gt.json"),
        ] {
            assert_eq!(split_from_file_name(Path::new(name)).as_deref(), Some(split), "{name}");
            assert_eq!(gt_path_for(Path::new(name)).file_name().unwrap().to_str(), Some(gt), "{name}");
        }
        assert_eq!(split_from_file_name(Path::new("episodes.mcap")), None);
    }

    #[test]
    fn ids_keep_their_integer_spelling() {
        assert_eq!(id_value("12"), Value::from(12u64));
        assert_eq!(id_value("012"), Value::from("012"));
        assert_eq!(id_value("val_1_en-US"), Value::from("val_1_en-US"));
        assert_eq!(id(&Value::from(7), "f").ok().as_deref(), Some("7"));
        assert!(id(&Value::from(1.5), "f").is_err());
    }

    #[test]
    fn python_nan_is_null_outside_strings_only() {
        let (t, n) = python_literals_to_null(r#"{"a": NaN, "b": "NaN \" NaN", "c": [-Infinity, Infinity, 1]}"#.to_string());
        assert_eq!(n, 3);
        assert_eq!(t, r#"{"a": null, "b": "NaN \" NaN", "c": [null, null, 1]}"#);
        let (t, n) = python_literals_to_null("[1, 2]".to_string());
        assert_eq!((t.as_str(), n), ("[1, 2]", 0));
    }
}

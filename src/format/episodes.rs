//! Episodes: the VLN-CE episode fields (R2R-CE / RxR-CE json.gz and their `_gt` files) plus
//! FILD-Nav's landmark annotations, one episodes file per dataset split.

use crate::env::velocity::ActionSpace;
use crate::geometry::Point3;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    pub position: Point3,
    /// VLN-CE stores 3.0: the success radius.
    pub radius: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EpisodeInfo {
    /// Geodesic start-goal distance at reset, metres.
    pub geodesic_distance: f64,
}

// The optional fields are VLN-CE's and absent from synthetic episodes: habitat-lab's
// `InstructionData` (`habitat/tasks/vln/vln.py`) and VLN-CE's `ExtendedInstructionData`
// (`habitat_extensions/task.py`). Not a doc comment: it would become the schema's description
// and change what every episodes file embeds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Instruction {
    pub instruction_text: String,
    pub instruction_id: String,
    /// BCP-47 tag as RxR uses it ("en-US", "hi-IN").
    pub language: String,
    /// R2R-CE's preprocessed tokens: indices into the split's `instruction_vocab`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_tokens: Option<Vec<InstructionToken>>,
    /// RxR: who wrote the instruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annotator_id: Option<String>,
    /// RxR: the guide's path against the follower's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edit_distance: Option<f64>,
    /// RxR: the words with their `start_time` and `end_time` in the guide's recording (a time
    /// Python wrote as `NaN` is null here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timed_instruction: Option<Vec<std::collections::BTreeMap<String, serde_json::Value>>>,
}

/// One instruction token: a vocabulary index (R2R-CE's preprocessed files) or a word.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum InstructionToken {
    Index(u64),
    Word(String),
}

/// R2R-CE's `instruction_vocab` (habitat-lab's `VocabDict`): the words the token indices
/// name, and whatever else the file keeps with them (`word2idx_dict`, `itos`, ...), as it is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct InstructionVocab {
    pub word_list: Vec<String>,
    #[serde(flatten)]
    pub other: std::collections::BTreeMap<String, serde_json::Value>,
}

/// One ordered primary landmark of an instruction with its co-occurring landmarks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Landmark {
    pub name: String,
    pub co_occurring: Vec<String>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    pub episode_id: String,
    pub trajectory_id: String,
    pub scene_id: String,
    pub start_position: Point3,
    /// Quaternion [x, y, z, w].
    pub start_rotation: [f64; 4],
    pub goals: Vec<Goal>,
    /// Viewpoint positions of the R2R path.
    pub reference_path: Vec<Point3>,
    /// Dense ground-truth positions a shortest-path follower visits (VLN-CE `_gt` locations).
    pub locations: Vec<Point3>,
    pub info: EpisodeInfo,
    pub instruction: Instruction,
    /// FILD-Nav annotations: 3 to 8 ordered primary landmarks.
    #[serde(default)]
    pub landmarks: Vec<Landmark>,
    /// VLN-CE's `scene_id` (a path under its scenes directory) when it is not
    /// `mp3d/<scene_id>/<scene_id>.glb` (docs/format.md, "Importing VLN-CE episodes").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_path: Option<String>,
    /// The `_gt` file's `actions` (0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actions: Option<Vec<i64>>,
    /// The `_gt` file's `forward_steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forward_steps: Option<u64>,
}

/// Fields added within format version 1, all optional: a file whose episodes use none of them
/// embeds the schema without them, so it is byte for byte what an earlier vln wrote.
pub(crate) const EPISODE_ADDED: [&str; 3] = ["scene_path", "actions", "forward_steps"];
pub(crate) const INSTRUCTION_ADDED: [&str; 4] = ["instruction_tokens", "annotator_id", "edit_distance", "timed_instruction"];

impl Instruction {
    fn uses_added(&self) -> bool {
        self.instruction_tokens.is_some() || self.annotator_id.is_some() || self.edit_distance.is_some() || self.timed_instruction.is_some()
    }
}

impl Episode {
    pub fn goal(&self) -> Option<&Goal> {
        self.goals.first()
    }

    /// Whether any field added within format version 1 is set.
    fn uses_added(&self) -> bool {
        self.scene_path.is_some() || self.actions.is_some() || self.forward_steps.is_some() || self.instruction.uses_added()
    }
}

/// What an episodes file holds besides its episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    pub format_version: u32,
    /// "r2r-ce" or "rxr-ce" (or a recorder's own name).
    pub dataset: String,
    /// "train", "val_seen", "val_unseen", ...
    pub split: String,
    pub profile: crate::profile::SensorProfile,
    /// Scene ids the episodes use; captures are found as `<scenes_dir>/<scene_id>.<profile>.mcap`.
    pub scenes: Vec<String>,
    pub languages: Vec<String>,
    pub episode_count: usize,
    /// Free-form provenance ("vln-synth seed 7", "R2R-CE v1-3 converted").
    pub source: String,
    /// How the agent acts (absent: VLN-CE's discrete actions). Robo-VLN's episodes use
    /// habitat's velocity control.
    #[serde(default, skip_serializing_if = "ActionSpace::is_discrete")]
    pub action_space: ActionSpace,
    /// R2R-CE's vocabulary of the instruction tokens (absent: none came with the episodes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_vocab: Option<InstructionVocab>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSet {
    pub info: DatasetInfo,
    pub episodes: Vec<Episode>,
}

mod io {
    use super::*;
    use crate::format::mcap_io::{foxglove_pose, timestamp, McapIn, McapOut};
    use crate::format::channels::*;
    use crate::format::FormatError;
    use crate::geometry::heading_to_quaternion;
    use foxglove::messages::{PoseInFrame, PosesInFrame};
    use std::path::Path;

    fn poses(t: u64, points: &[Point3]) -> PosesInFrame {
        PosesInFrame {
            timestamp: Some(timestamp(t)),
            frame_id: WORLD_FRAME.into(),
            poses: points.iter().map(|&p| foxglove_pose(p, heading_to_quaternion(0.0))).collect(),
        }
    }

    /// The JSON schema written with a file's dataset info. A discrete file's schema leaves the
    /// `action_space` property (and the types only it uses) out, so that files without one are
    /// byte for byte what a vln before action spaces wrote; a velocity file's schema has it.
    fn dataset_info_schema(info: &DatasetInfo) -> Vec<u8> {
        // Edited as a `Schema`, whose serializer orders the keywords as `McapOut::write_json` does.
        let mut schema = schemars::schema_for!(DatasetInfo);
        if info.action_space.is_discrete() {
            remove_properties(&mut schema, None, &["action_space"]);
            remove_defs(&mut schema, &["ActionSpace", "VelocityControl"]);
        }
        if info.instruction_vocab.is_none() {
            remove_properties(&mut schema, None, &["instruction_vocab"]);
            remove_defs(&mut schema, &["InstructionVocab"]);
        }
        serde_json::to_vec(&schema).unwrap_or_default()
    }

    /// The `vln.Episode` schema a file embeds: without the fields added within version 1
    /// unless one of its episodes uses them (see [`EPISODE_ADDED`]).
    fn episode_schema(episodes: &[Episode]) -> Vec<u8> {
        let mut schema = schemars::schema_for!(Episode);
        if !episodes.iter().any(Episode::uses_added) {
            remove_properties(&mut schema, None, &EPISODE_ADDED);
            remove_properties(&mut schema, Some("Instruction"), &INSTRUCTION_ADDED);
            remove_defs(&mut schema, &["InstructionToken"]);
        }
        serde_json::to_vec(&schema).unwrap_or_default()
    }

    /// Remove properties of the schema's root (`def` None) or of one of its `$defs`.
    fn remove_properties(schema: &mut schemars::Schema, def: Option<&str>, names: &[&str]) {
        let pointer = match def {
            None => "/properties".to_string(),
            Some(d) => format!("/$defs/{d}/properties"),
        };
        if let Some(props) = schema.pointer_mut(&pointer).and_then(|p| p.as_object_mut()) {
            for n in names {
                props.remove(*n);
            }
        }
    }

    fn remove_defs(schema: &mut schemars::Schema, names: &[&str]) {
        if let Some(defs) = schema.get_mut("$defs").and_then(|d| d.as_object_mut()) {
            for n in names {
                defs.remove(*n);
            }
        }
    }

    impl EpisodeSet {
        /// Write as MCAP: dataset info, then per episode its JSON record and its start, goal,
        /// reference path and dense ground-truth path as foxglove poses, all at the episode's time.
        pub fn write(&self, path: &Path) -> Result<(), FormatError> {
            let mut out = McapOut::create(path, EPISODES_PROFILE, false)?;
            out.write_json_with_schema(DATASET_INFO, "vln.DatasetInfo", &dataset_info_schema(&self.info), STATIC_TIME_NS, &self.info)?;
            let episode_schema = episode_schema(&self.episodes);
            for (k, ep) in self.episodes.iter().enumerate() {
                let t = EPISODE_T0_NS + k as u64 * EPISODE_DT_NS;
                out.write_json_with_schema(EPISODE, "vln.Episode", &episode_schema, t, ep)?;
                let start = PoseInFrame { timestamp: Some(timestamp(t)), frame_id: WORLD_FRAME.into(), pose: Some(foxglove_pose(ep.start_position, ep.start_rotation)) };
                out.write_proto(EPISODE_START, t, &start)?;
                let goals: Vec<Point3> = ep.goals.iter().map(|g| g.position).collect();
                out.write_proto(EPISODE_GOAL, t, &poses(t, &goals))?;
                out.write_proto(EPISODE_REFERENCE_PATH, t, &poses(t, &ep.reference_path))?;
                out.write_proto(EPISODE_LOCATIONS, t, &poses(t, &ep.locations))?;
            }
            out.finish()
        }

        pub fn read(path: &Path) -> Result<Self, FormatError> {
            Self::read_with_digest(path).map(|(set, _)| set)
        }

        /// [`EpisodeSet::read`], also returning the file's SHA-256 (hex).
        pub fn read_with_digest(path: &Path) -> Result<(Self, String), FormatError> {
            let file = McapIn::open(path)?;
            let info: DatasetInfo = file.json_at(DATASET_INFO, STATIC_TIME_NS)?;
            if info.format_version != FORMAT_VERSION {
                return Err(FormatError::bad(path, DATASET_INFO, format!("format_version {} (this vln reads {FORMAT_VERSION})", info.format_version)));
            }
            info.profile.check().map_err(|e| FormatError::bad(path, format!("{DATASET_INFO} profile"), e))?;
            info.action_space.check().map_err(|e| FormatError::bad(path, format!("{DATASET_INFO} action_space"), e))?;
            let episode_channel = file.require_topic(EPISODE)?;
            // Not preallocated from `episode_count`: the file's claim is checked against what it holds.
            let mut episodes = Vec::new();
            for m in file.all_messages()? {
                if m.channel.id != episode_channel {
                    continue;
                }
                let ep: Episode = serde_json::from_slice(&m.data).map_err(|e| FormatError::bad(path, format!("{EPISODE} message {}", episodes.len()), e))?;
                episodes.push(ep);
            }
            if episodes.len() != info.episode_count {
                return Err(FormatError::bad(path, DATASET_INFO, format!("episode_count is {} but the file holds {} episodes", info.episode_count, episodes.len())));
            }
            let mut seen = std::collections::HashMap::new();
            for (k, ep) in episodes.iter().enumerate() {
                if let Some(first) = seen.insert(ep.episode_id.as_str(), k) {
                    return Err(FormatError::bad(path, format!("{EPISODE} message {k}"), format!("episode id `{}` is used twice (messages {first} and {k}); ids must be unique in a split", ep.episode_id)));
                }
            }
            Ok((Self { info, episodes }, file.sha256))
        }
    }
}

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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EpisodeInfo {
    /// Geodesic start-goal distance at reset, metres.
    pub geodesic_distance: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Instruction {
    pub instruction_text: String,
    pub instruction_id: String,
    /// BCP-47 tag as RxR uses it ("en-US", "hi-IN").
    pub language: String,
}

/// One ordered primary landmark of an instruction with its co-occurring landmarks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Landmark {
    pub name: String,
    pub co_occurring: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
}

impl Episode {
    pub fn goal(&self) -> Option<&Goal> {
        self.goals.first()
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
            if let Some(props) = schema.get_mut("properties").and_then(|p| p.as_object_mut()) {
                props.remove("action_space");
            }
            if let Some(defs) = schema.get_mut("$defs").and_then(|d| d.as_object_mut()) {
                defs.remove("ActionSpace");
                defs.remove("VelocityControl");
            }
        }
        serde_json::to_vec(&schema).unwrap_or_default()
    }

    impl EpisodeSet {
        /// Write as MCAP: dataset info, then per episode its JSON record and its start, goal,
        /// reference path and dense ground-truth path as foxglove poses, all at the episode's time.
        pub fn write(&self, path: &Path) -> Result<(), FormatError> {
            let mut out = McapOut::create(path, EPISODES_PROFILE, false)?;
            out.write_json_with_schema(DATASET_INFO, "vln.DatasetInfo", &dataset_info_schema(&self.info), STATIC_TIME_NS, &self.info)?;
            for (k, ep) in self.episodes.iter().enumerate() {
                let t = EPISODE_T0_NS + k as u64 * EPISODE_DT_NS;
                out.write_json(EPISODE, "vln.Episode", t, ep)?;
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

//! Topic names and MCAP keys shared by writers, readers and docs/format.md.

pub const FORMAT_VERSION: u32 = 1;
pub const CAPTURE_PROFILE: &str = "vln-scene-capture";
pub const EPISODES_PROFILE: &str = "vln-episodes";

pub const SCENE_METADATA: &str = "/scene/metadata";
pub const SCENE_NAVMAP: &str = "/scene/navmap";
pub const SCENE_NAV_GRAPH: &str = "/scene/nav_graph";
pub const SCENE_LATTICE: &str = "/scene/lattice";
pub const LATTICE_POSE: &str = "/lattice/pose";
pub const RGB_PREFIX: &str = "/lattice/rgb/";
pub const DEPTH_PREFIX: &str = "/lattice/depth/";
/// A cube face's `foxglove.CameraCalibration`, one per node and face (docs/foxglove.md).
pub const CALIBRATION_PREFIX: &str = "/lattice/calibration/";
/// `foxglove.FrameTransforms`: the frame tree (docs/foxglove.md), in captures and run exports.
pub const TF: &str = "/tf";

pub const DATASET_INFO: &str = "/dataset/info";
pub const EPISODE: &str = "/episode";
pub const EPISODE_START: &str = "/episode/start";
pub const EPISODE_GOAL: &str = "/episode/goal";
pub const EPISODE_REFERENCE_PATH: &str = "/episode/reference_path";
pub const EPISODE_LOCATIONS: &str = "/episode/locations";

/// World frame id of every pose and image message.
pub const WORLD_FRAME: &str = "habitat_world";

/// Static records (metadata, maps, graph) are logged at this time.
pub const STATIC_TIME_NS: u64 = 0;
/// Lattice node `k`'s observations are logged at `LATTICE_T0_NS + k * LATTICE_DT_NS`, one
/// chunk per node: the chunk index's time range locates a node without scanning the file.
pub const LATTICE_T0_NS: u64 = 1_000_000_000;
pub const LATTICE_DT_NS: u64 = 100_000_000;
/// Episode `k` of an episodes file is logged at `EPISODE_T0_NS + k * EPISODE_DT_NS`.
pub const EPISODE_T0_NS: u64 = 1_000_000_000;
pub const EPISODE_DT_NS: u64 = 1_000_000_000;

pub fn lattice_time(node: usize) -> u64 {
    LATTICE_T0_NS + node as u64 * LATTICE_DT_NS
}

pub fn lattice_node_of_time(t: u64) -> Option<usize> {
    let off = t.checked_sub(LATTICE_T0_NS)?;
    (off % LATTICE_DT_NS == 0).then_some((off / LATTICE_DT_NS) as usize)
}

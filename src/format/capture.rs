//! Scene captures: one MCAP file per scene and sensor profile, holding the scene metadata,
//! a navigability map per floor, the navigation graph, and the observation lattice (a cube map
//! of RGB and depth per navigable lattice node). See docs/format.md.

use super::channels::*;
use super::cubemap::{self, Channels, CubeFace, CubeFaces, PinholeView, FACES};
use super::error::FormatError;
use super::foxglove_frames::{self as frames, face_frame, LATTICE_NODE_FRAME};
use super::mcap_io::{foxglove_pose, timestamp, McapIn, McapOut};
use crate::geometry::Point3;
use crate::nav::graph::NavGraph;
use crate::nav::NavMap;
use crate::profile::SensorProfile;
use foxglove::messages::{packed_element_field::NumericType, CompressedImage, FrameTransforms, Grid, PackedElementField, PoseInFrame, RawImage, Vector2};
use foxglove::Decode;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// The largest cube face a reader accepts (a 4096 px face is 32 MB of depth alone).
pub const MAX_FACE_SIZE: u32 = 4096;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Floor {
    pub index: u32,
    /// Floor surface height (y), metres.
    pub y: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneMeta {
    pub format_version: u32,
    pub scene_id: String,
    /// "vln-synth" for generated scenes, "habitat" for recordings.
    pub source: String,
    /// Generator seed and options, or the recorder's settings.
    pub generator: serde_json::Value,
    pub floors: Vec<Floor>,
    pub bounds_min: Point3,
    pub bounds_max: Point3,
    pub profile: SensorProfile,
    pub navmap_resolution: f64,
    /// Radius the navigability maps were eroded by (the profile's agent radius).
    pub navmap_agent_radius: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LatticeNode {
    /// Agent base position (on the floor); the cameras are `profile.sensor_height` above it.
    pub position: Point3,
    pub floor: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Lattice {
    /// Grid spacing in metres; nodes sit at `grid_origin + (i, j) * spacing` on the x-z plane.
    pub spacing: f64,
    pub grid_origin: [f64; 2],
    /// Cube face resolution (square faces, 90 degree field of view).
    pub face_size: u32,
    pub nodes: Vec<LatticeNode>,
}

/// Everything a capture holds except the observations.
#[derive(Debug, Clone)]
pub struct SceneHeader {
    pub meta: SceneMeta,
    pub navmaps: Vec<NavMap>,
    pub graph: NavGraph,
    pub lattice: Lattice,
}

pub(crate) fn navmap_grid(map: &NavMap) -> Grid {
    // The grid's x-y plane is mapped onto Habitat's x-z floor plane: +90 degrees about x.
    let h = std::f64::consts::FRAC_PI_4;
    Grid {
        timestamp: Some(timestamp(STATIC_TIME_NS)),
        frame_id: WORLD_FRAME.into(),
        pose: Some(foxglove_pose([map.origin[0], map.floor_y, map.origin[1]], [h.sin(), 0.0, 0.0, h.cos()])),
        column_count: map.width as u32,
        cell_size: Some(Vector2 { x: map.resolution, y: map.resolution }),
        row_stride: map.width as u32,
        cell_stride: 1,
        fields: vec![PackedElementField { name: "navigable".into(), offset: 0, r#type: NumericType::Uint8 as i32 }],
        data: map.cells.clone().into(),
    }
}

pub(crate) fn encode_png_rgb(rgb: &[u8], size: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity(rgb.len() / 4);
    {
        let mut enc = png::Encoder::new(&mut out, size, size);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        // Writing to a Vec cannot fail, and the buffer size matches the header by construction.
        let mut w = enc.write_header().expect("png header to memory");
        w.write_image_data(rgb).expect("png data to memory");
    }
    out
}

/// Writes one scene capture. Call `write_node` for every lattice node in order, then `finish`.
pub struct CaptureWriter {
    out: McapOut,
    face_size: u32,
    node_count: usize,
    next_node: usize,
    nodes: Vec<LatticeNode>,
}

impl CaptureWriter {
    pub fn create(path: &Path, header: &SceneHeader) -> Result<Self, FormatError> {
        let mut out = McapOut::create(path, CAPTURE_PROFILE, true)?;
        out.write_json(SCENE_METADATA, "vln.SceneMeta", STATIC_TIME_NS, &header.meta)?;
        for map in &header.navmaps {
            out.write_proto(SCENE_NAVMAP, STATIC_TIME_NS, &navmap_grid(map))?;
        }
        out.write_json(SCENE_NAV_GRAPH, "vln.NavGraph", STATIC_TIME_NS, &header.graph)?;
        out.write_json(SCENE_LATTICE, "vln.Lattice", STATIC_TIME_NS, &header.lattice)?;
        // The frames that do not move: the z-up root above Habitat's world, and the cube faces'
        // optical frames at the cameras' height above the lattice node (docs/foxglove.md).
        let mut tf = vec![frames::root_transform(STATIC_TIME_NS)];
        tf.extend(frames::cube_face_transforms(STATIC_TIME_NS, LATTICE_NODE_FRAME, header.meta.profile.sensor_height));
        out.write_proto(TF, STATIC_TIME_NS, &FrameTransforms { transforms: tf })?;
        out.end_chunk()?;
        Ok(Self {
            out,
            face_size: header.lattice.face_size,
            node_count: header.lattice.nodes.len(),
            next_node: 0,
            nodes: header.lattice.nodes.clone(),
        })
    }

    pub fn write_node(&mut self, node: usize, cube: &CubeFaces) -> Result<(), FormatError> {
        let path = self.out.path.clone();
        if node != self.next_node || node >= self.node_count {
            return Err(FormatError::bad(&path, format!("lattice node {node}"), format!("written out of order (expected {})", self.next_node)));
        }
        if cube.size != self.face_size {
            return Err(FormatError::ImageSize { path, record: format!("lattice node {node}"), expected: format!("{0}x{0}", self.face_size), actual: format!("{0}x{0}", cube.size) });
        }
        let t = lattice_time(node);
        let n = self.nodes[node].clone();
        self.out.write_proto(LATTICE_POSE, t, &PoseInFrame { timestamp: Some(timestamp(t)), frame_id: WORLD_FRAME.into(), pose: Some(foxglove_pose(n.position, [0.0, 0.0, 0.0, 1.0])) })?;
        let node_tf = frames::transform(t, WORLD_FRAME, LATTICE_NODE_FRAME, n.position, [0.0, 0.0, 0.0, 1.0]);
        self.out.write_proto(TF, t, &FrameTransforms { transforms: vec![node_tf] })?;
        for face in FACES {
            let i = face.index();
            let frame_id = face_frame(face);
            let calibration = frames::pinhole_calibration(t, &frame_id, cube.size, cube.size, std::f64::consts::FRAC_PI_2);
            self.out.write_proto(&format!("{CALIBRATION_PREFIX}{}", face.name()), t, &calibration)?;
            let png = encode_png_rgb(&cube.rgb[i], cube.size);
            self.out.write_proto(&format!("{RGB_PREFIX}{}", face.name()), t, &CompressedImage { timestamp: Some(timestamp(t)), frame_id: frame_id.clone(), data: png.into(), format: "png".into() })?;
            let depth: Vec<u8> = cube.depth_mm[i].iter().flat_map(|d| d.to_le_bytes()).collect();
            self.out.write_proto(
                &format!("{DEPTH_PREFIX}{}", face.name()),
                t,
                &RawImage { timestamp: Some(timestamp(t)), frame_id, width: cube.size, height: cube.size, encoding: "16UC1".into(), step: cube.size * 2, data: depth.into() },
            )?;
        }
        self.out.end_chunk()?;
        self.next_node += 1;
        Ok(())
    }

    pub fn finish(self) -> Result<(), FormatError> {
        if self.next_node != self.node_count {
            let path = self.out.path.clone();
            return Err(FormatError::bad(&path, "lattice", format!("only {} of {} nodes written", self.next_node, self.node_count)));
        }
        self.out.finish()
    }
}

fn navmap_from_grid(path: &Path, grid: &Grid, floor: &Floor, meta: &SceneMeta) -> Result<NavMap, FormatError> {
    let rec = format!("{SCENE_NAVMAP} floor {}", floor.index);
    let width = grid.column_count as usize;
    if width == 0 || grid.cell_stride != 1 || grid.row_stride as usize != width || !grid.data.len().is_multiple_of(width) {
        return Err(FormatError::bad(path, rec, "grid must be uint8 cells, one byte each, rows packed"));
    }
    let pos = grid.pose.as_ref().and_then(|p| p.position.as_ref()).ok_or_else(|| FormatError::bad(path, &rec, "grid has no pose"))?;
    let res = grid.cell_size.as_ref().map(|c| c.x).unwrap_or(0.0);
    // NaN fails this too.
    if res.is_nan() || res <= 0.0 {
        return Err(FormatError::bad(path, rec, "grid cell size must be positive"));
    }
    let mut map = NavMap::new_blocked(floor.index, floor.y, [pos.x, pos.z], res, width, grid.data.len() / width, meta.navmap_agent_radius);
    map.cells = grid.data.to_vec();
    Ok(map)
}

/// An open scene capture. Observations are decoded on demand, one chunk per lattice node.
pub struct SceneCapture {
    file: McapIn,
    pub header: SceneHeader,
    node_chunk: Vec<Option<usize>>,
    node_grid: HashMap<(i64, i64), usize>,
}

impl SceneCapture {
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        let file = McapIn::open(path)?;
        for topic in [SCENE_METADATA, SCENE_NAVMAP, SCENE_NAV_GRAPH, SCENE_LATTICE, LATTICE_POSE] {
            file.require_topic(topic)?;
        }
        for face in FACES {
            file.require_topic(&format!("{RGB_PREFIX}{}", face.name()))?;
            file.require_topic(&format!("{DEPTH_PREFIX}{}", face.name()))?;
        }
        let meta: SceneMeta = file.json_at(SCENE_METADATA, STATIC_TIME_NS)?;
        if meta.format_version != FORMAT_VERSION {
            return Err(FormatError::bad(path, SCENE_METADATA, format!("format_version {} (this vln reads {FORMAT_VERSION})", meta.format_version)));
        }
        meta.profile.check().map_err(|e| FormatError::bad(path, format!("{SCENE_METADATA} profile"), e))?;
        if !(meta.navmap_resolution.is_finite() && meta.navmap_resolution > 0.0) || !meta.navmap_agent_radius.is_finite() {
            return Err(FormatError::bad(path, SCENE_METADATA, "navmap_resolution must be positive and navmap_agent_radius finite"));
        }
        if meta.floors.iter().any(|f| !f.y.is_finite()) || !meta.bounds_min.iter().chain(&meta.bounds_max).all(|v| v.is_finite()) {
            return Err(FormatError::bad(path, SCENE_METADATA, "floor heights and scene bounds must be finite"));
        }
        let grids = file.topic_at(SCENE_NAVMAP, STATIC_TIME_NS)?;
        if grids.len() != meta.floors.len() {
            return Err(FormatError::bad(path, SCENE_NAVMAP, format!("{} grids for {} floors", grids.len(), meta.floors.len())));
        }
        let mut navmaps = Vec::new();
        for (data, floor) in grids.iter().zip(&meta.floors) {
            let grid = Grid::decode(data.as_slice()).map_err(|e| FormatError::bad(path, SCENE_NAVMAP, e))?;
            navmaps.push(navmap_from_grid(path, &grid, floor, &meta)?);
        }
        let graph: NavGraph = file.json_at(SCENE_NAV_GRAPH, STATIC_TIME_NS)?;
        let lattice: Lattice = file.json_at(SCENE_LATTICE, STATIC_TIME_NS)?;
        if !(lattice.spacing.is_finite() && lattice.spacing > 0.0) || !lattice.grid_origin.iter().all(|v| v.is_finite()) {
            return Err(FormatError::bad(path, SCENE_LATTICE, "spacing must be positive and grid_origin finite"));
        }
        if lattice.face_size == 0 || lattice.face_size > MAX_FACE_SIZE {
            return Err(FormatError::bad(path, SCENE_LATTICE, format!("face_size {} is outside 1..={MAX_FACE_SIZE}", lattice.face_size)));
        }
        if let Some(k) = lattice.nodes.iter().position(|n| !n.position.iter().all(|v| v.is_finite())) {
            return Err(FormatError::bad(path, format!("{SCENE_LATTICE} node {k}"), "position is not finite"));
        }
        let vps = graph.viewpoints.len();
        if let Some(&[a, b]) = graph.edges.iter().find(|&&[a, b]| a >= vps || b >= vps) {
            return Err(FormatError::bad(path, SCENE_NAV_GRAPH, format!("edge [{a}, {b}] names a viewpoint that does not exist (the graph has {vps})")));
        }
        if let Some(v) = graph.viewpoints.iter().find(|v| !v.position.iter().all(|x| x.is_finite())) {
            return Err(FormatError::bad(path, format!("{SCENE_NAV_GRAPH} viewpoint {}", v.id), "position is not finite"));
        }
        let mut node_chunk = vec![None; lattice.nodes.len()];
        for (ci, idx) in file.summary.chunk_indexes.iter().enumerate() {
            if idx.message_start_time == idx.message_end_time {
                if let Some(n) = lattice_node_of_time(idx.message_start_time) {
                    if n < node_chunk.len() {
                        node_chunk[n] = Some(ci);
                    }
                }
            }
        }
        let mut node_grid = HashMap::new();
        for (i, n) in lattice.nodes.iter().enumerate() {
            node_grid.insert(grid_key(&lattice, n.position), i);
        }
        Ok(Self { file, header: SceneHeader { meta, navmaps, graph, lattice }, node_chunk, node_grid })
    }

    pub fn path(&self) -> &Path {
        &self.file.path
    }

    /// SHA-256 of the capture file, hex.
    pub fn digest(&self) -> &str {
        &self.file.sha256
    }

    /// Whether this capture is the scene and profile an episode needs: a file named after a
    /// scene may hold another scene, or be recorded with another dataset's sensors.
    pub fn check_serves(&self, episodes_file: &Path, episode_id: &str, scene_id: &str, profile: &SensorProfile) -> Result<(), FormatError> {
        let record = format!("episode {episode_id}");
        if self.scene_id() != scene_id {
            return Err(FormatError::bad(episodes_file, record, format!("needs scene `{scene_id}`, but the capture {} holds scene `{}`", self.path().display(), self.scene_id())));
        }
        if self.profile() != profile {
            return Err(FormatError::bad(
                episodes_file,
                record,
                format!("the episodes use sensor profile `{}`, but the capture {} was recorded with profile `{}`{}", profile.name, self.path().display(), self.profile().name, if self.profile().name == profile.name { " (same name, different settings)" } else { "" }),
            ));
        }
        Ok(())
    }

    pub fn scene_id(&self) -> &str {
        &self.header.meta.scene_id
    }

    pub fn profile(&self) -> &SensorProfile {
        &self.header.meta.profile
    }

    pub fn node_count(&self) -> usize {
        self.header.lattice.nodes.len()
    }

    /// The navigability map of the floor `p` stands on (nearest floor height).
    pub fn navmap_at(&self, p: Point3) -> Option<&NavMap> {
        self.header.navmaps.iter().min_by(|a, b| (a.floor_y - p[1]).abs().total_cmp(&(b.floor_y - p[1]).abs()))
    }

    /// The lattice node nearest to `p` (x-z distance, same floor), and that distance.
    pub fn nearest_node(&self, p: Point3) -> Option<(usize, f64)> {
        let (gi, gj) = grid_key(&self.header.lattice, p);
        let mut best: Option<(usize, f64)> = None;
        for reach in 1..=4i64 {
            for dj in -reach..=reach {
                for di in -reach..=reach {
                    if let Some(&k) = self.node_grid.get(&(gi + di, gj + dj)) {
                        let q = self.header.lattice.nodes[k].position;
                        if (q[1] - p[1]).abs() > 1.0 {
                            continue;
                        }
                        let d = crate::geometry::distance_xz(p, q);
                        if best.is_none_or(|(bk, bd)| d < bd || (d == bd && k < bk)) {
                            best = Some((k, d));
                        }
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best
    }

    /// Decode the six faces of one node (reads exactly one chunk). Also returns the number of
    /// chunks read, for the benchmark.
    pub fn cube_with_stats(&self, node: usize) -> Result<(CubeFaces, usize), FormatError> {
        let path = &self.file.path;
        let count = self.node_count();
        let ci = self.node_chunk.get(node).copied().flatten().ok_or(FormatError::NoSuchNode { path: path.clone(), node, count })?;
        let idx = &self.file.summary.chunk_indexes[ci];
        let size = self.header.lattice.face_size;
        let mut cube = CubeFaces::blank(size);
        let mut seen = [[false; 2]; 6];
        let t = lattice_time(node);
        for m in self.file.chunk_messages(idx)? {
            if m.log_time != t {
                continue;
            }
            let topic = m.channel.topic.as_str();
            let rec = format!("{topic} node {node}");
            if let Some(face) = topic.strip_prefix(RGB_PREFIX).and_then(CubeFace::from_name) {
                let img = CompressedImage::decode(&m.data[..]).map_err(|e| FormatError::bad(path, &rec, e))?;
                cube.rgb[face.index()] = decode_png_rgb(path, &rec, &img.data, size)?;
                seen[face.index()][0] = true;
            } else if let Some(face) = topic.strip_prefix(DEPTH_PREFIX).and_then(CubeFace::from_name) {
                let img = RawImage::decode(&m.data[..]).map_err(|e| FormatError::bad(path, &rec, e))?;
                if img.encoding != "16UC1" {
                    return Err(FormatError::bad(path, rec, format!("depth encoding `{}`, expected 16UC1", img.encoding)));
                }
                let bytes = size as usize * size as usize * 2;
                if img.width != size || img.height != size || img.data.len() != bytes {
                    return Err(FormatError::ImageSize { path: path.clone(), record: rec, expected: format!("{size}x{size} 16UC1"), actual: format!("{}x{} ({} bytes)", img.width, img.height, img.data.len()) });
                }
                cube.depth_mm[face.index()] = img.data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
                seen[face.index()][1] = true;
            }
        }
        for face in FACES {
            let [rgb, depth] = seen[face.index()];
            if !rgb || !depth {
                let topic = if !rgb { RGB_PREFIX } else { DEPTH_PREFIX };
                return Err(FormatError::bad(path, format!("{topic}{} node {node}", face.name()), "observation missing"));
            }
        }
        Ok((cube, 1))
    }

    pub fn cube(&self, node: usize) -> Result<CubeFaces, FormatError> {
        self.cube_with_stats(node).map(|(c, _)| c)
    }

    /// The pinhole view an agent at `node` sees at `heading` with the profile's cameras.
    pub fn view(&self, node: usize, heading: f64, channels: Channels) -> Result<PinholeView, FormatError> {
        let cube = self.cube(node)?;
        Ok(self.view_from_cube(&cube, heading, channels))
    }

    pub fn view_from_cube(&self, cube: &CubeFaces, heading: f64, channels: Channels) -> PinholeView {
        let p = self.profile();
        let (w, h) = match channels {
            Channels::Depth => (p.depth_width, p.depth_height),
            _ => (p.rgb_width, p.rgb_height),
        };
        cubemap::reproject(cube, heading, p.hfov(), w, h, channels)
    }
}

fn grid_key(lattice: &Lattice, p: Point3) -> (i64, i64) {
    (((p[0] - lattice.grid_origin[0]) / lattice.spacing).round() as i64, ((p[2] - lattice.grid_origin[1]) / lattice.spacing).round() as i64)
}

fn decode_png_rgb(path: &Path, rec: &str, data: &[u8], size: u32) -> Result<Vec<u8>, FormatError> {
    let decoder = png::Decoder::new(std::io::Cursor::new(data));
    let mut reader = decoder.read_info().map_err(|e| FormatError::bad(path, rec, format!("png: {e}")))?;
    let info = reader.info();
    if info.width != size || info.height != size || info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(FormatError::ImageSize {
            path: path.to_path_buf(),
            record: rec.into(),
            expected: format!("{size}x{size} rgb8"),
            actual: format!("{}x{} {:?} {:?}", info.width, info.height, info.color_type, info.bit_depth),
        });
    }
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let frame = reader.next_frame(&mut buf).map_err(|e| FormatError::bad(path, rec, format!("png: {e}")))?;
    buf.truncate(frame.buffer_size());
    Ok(buf)
}

//! OVL-MAP's online vision-language grid map (Sec. III-B of the OVL-MAP paper): per-pixel
//! features of the forward RGB view, back-projected with depth (Eq. 1-2), dropped onto an
//! H x W x D grid on the ground plane and fused with the instruction-weighted rule (Eq. 3-4).
//!
//! Frames and conventions:
//! * the grid is world-anchored and centred on the episode's start position; column `c` grows
//!   along +x, row `r` along +z, so at heading 0 (facing -z) "ahead" is towards row 0, as an
//!   image of the floor seen from above with -z up;
//! * the camera follows the replay's renderer (`format::cubemap::pixel_ray`): one focal length
//!   f = (W/2) / tan(hfov/2) for both axes (square pixels), pixel (u, v) sampled at its centre
//!   (u + 0.5, v + 0.5), principal point (W/2, H/2), depth the z-depth along the optical axis;
//! * K acts on OpenCV camera coordinates (x right, y down, z forward); T folds the turn to
//!   Habitat's camera frame (x right, y up, looking along -z), the yaw and the camera position
//!   (agent base + sensor height) into one 4x4 matrix.
//!
//! Storage: square tiles of `TILE x TILE` cells, allocated the first time one of their cells is
//! observed, each with D f32 features and a u32 count n per cell (n = 0: never observed, the
//! paper's `None`). Everything is iterated in index order, so outputs are deterministic.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::geometry::{heading_direction, Point3, Pose};
use crate::profile::SensorProfile;

/// Cells per tile side.
pub const TILE: usize = 32;
/// Map sides of Table V, metres.
pub const PAPER_SIZES_M: [f64; 3] = [15.0, 20.0, 25.0];
/// Cell resolutions of Fig. 5, metres.
pub const PAPER_RESOLUTIONS_M: [f64; 3] = [0.03, 0.05, 0.10];
/// Upper bound on cells per side: cell indices must fit the u32 half of the sort key.
const MAX_CELLS_PER_SIDE: usize = 1 << 16;
/// Columns per back-projection product: 4 x 2048 f64 operands (64 KiB each) stay below
/// glibc's mmap threshold and in cache.
const BACK_PROJECT_BLOCK: usize = 2048;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GridError {
    #[error("grid map option {what}: {reason}")]
    Config { what: &'static str, reason: String },
    #[error("{what}: expected {expected} values, got {got}")]
    Shape { what: &'static str, expected: usize, got: usize },
    #[error(
        "grid maps need {needed} bytes ({needed_gib:.2} GiB): {episodes} concurrent episode(s) x {per_episode} bytes \
         ({per_episode_gib:.2} GiB) each when every cell is observed, over the limit of {cap} bytes ({cap_gib:.2} GiB, {cap_source})",
        needed_gib = gib(*.needed), per_episode_gib = gib(*.per_episode), cap_gib = gib(*.cap)
    )]
    TooLarge { needed: u64, per_episode: u64, episodes: usize, cap: u64, cap_source: &'static str },
}

fn gib(b: u64) -> f64 {
    b as f64 / (1u64 << 30) as f64
}

fn config_err(what: &'static str, reason: impl Into<String>) -> GridError {
    GridError::Config { what, reason: reason.into() }
}

/// How a cell's stored feature M_{t-1} and this step's mean feature M_hat combine (Eq. 3);
/// the first observation of a cell always stores M_hat with n = 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UpdateRule {
    /// Eq. 3 exactly as printed: M_t = (alpha M_hat + M_{t-1}) / (n + 1), alpha from Eq. 4.
    /// Old evidence is divided by n + 1 at every update, so it is not a mean: the stored
    /// vector shrinks with each revisit. Kept as the default because it is what the paper says.
    #[default]
    Paper,
    /// M_t = (alpha M_hat + n M_{t-1}) / (n + 1): the running mean of the weighted
    /// observations, which the paper's text ("by averaging features within each grid cell")
    /// describes but its formula does not compute. An alternative, not the paper's rule.
    RunningMean,
    /// The printed rule with alpha fixed at 1 (no instruction weighting): the ablation that
    /// changes only the weighting.
    Plain,
}

impl UpdateRule {
    pub fn name(self) -> &'static str {
        match self {
            UpdateRule::Paper => "paper",
            UpdateRule::RunningMean => "running_mean",
            UpdateRule::Plain => "plain",
        }
    }

    fn uses_instruction(self) -> bool {
        self != UpdateRule::Plain
    }
}

/// Eq. 4: alpha = max(0, cos(M_hat, I)); 0 where either vector is zero (no direction to
/// compare, so the observation adds nothing instruction-relevant).
pub fn instruction_weight(m_hat: &[f32], instruction: &[f32]) -> f32 {
    let (mut dot, mut nm, mut ni) = (0f64, 0f64, 0f64);
    for (&a, &b) in m_hat.iter().zip(instruction) {
        dot += a as f64 * b as f64;
        nm += a as f64 * a as f64;
        ni += b as f64 * b as f64;
    }
    if nm <= 0.0 || ni <= 0.0 || !dot.is_finite() {
        return 0.0;
    }
    (dot / (nm.sqrt() * ni.sqrt())).max(0.0) as f32
}

/// Eq. 3 on one cell: `m` is M_{t-1} (ignored when `*n == 0`), `m_hat` this step's mean
/// feature. Returns the alpha used (1 for a first observation and for `Plain`).
pub fn apply_rule(rule: UpdateRule, m: &mut [f32], n: &mut u32, m_hat: &[f32], instruction: &[f32]) -> f32 {
    if *n == 0 {
        m.copy_from_slice(m_hat);
        *n = 1;
        return 1.0;
    }
    let alpha = if rule.uses_instruction() { instruction_weight(m_hat, instruction) } else { 1.0 };
    let nf = *n as f32;
    let denom = nf + 1.0;
    let keep = if rule == UpdateRule::RunningMean { nf } else { 1.0 };
    for (o, &h) in m.iter_mut().zip(m_hat) {
        *o = (alpha * h + keep * *o) / denom;
    }
    *n = n.saturating_add(1);
    alpha
}

/// Pinhole intrinsics of a view rendered like the replay's (`cubemap::pixel_ray`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, f = (W/2) / tan(hfov/2), principal point at the image centre.
    pub fn from_hfov(width: u32, height: u32, hfov: f64) -> Result<Self, GridError> {
        if width == 0 || height == 0 {
            return Err(config_err("image size", format!("{width} x {height} has no pixels")));
        }
        if !(hfov.is_finite() && hfov > 0.0 && hfov < std::f64::consts::PI) {
            return Err(config_err("hfov", format!("{hfov} rad is outside (0, pi)")));
        }
        let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
        Ok(Self { width, height, fx: f, fy: f, cx: width as f64 / 2.0, cy: height as f64 / 2.0 })
    }

    /// K^-1 as a 4x4 block matrix diag(K^-1, 1), so Eq. 1 maps homogeneous columns
    /// [d i, d j, d, 1] to [X, Y, Z, 1].
    fn inverse_homogeneous(&self) -> Mat<f64> {
        let k = [
            [1.0 / self.fx, 0.0, -self.cx / self.fx, 0.0],
            [0.0, 1.0 / self.fy, -self.cy / self.fy, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        Mat::from_fn(4, 4, |r, c| k[r][c])
    }
}

/// The depth camera: intrinsics, height above the agent's base, and the readings that carry
/// no hit (at or below `min_depth`, at or above `max_depth`: Habitat clips a miss to the max).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub sensor_height: f64,
    pub min_depth: f64,
    pub max_depth: f64,
}

impl Camera {
    /// The depth camera a profile describes (depth image size, hfov, sensor height, range).
    pub fn depth_of(profile: &SensorProfile) -> Result<Self, GridError> {
        let intrinsics = Intrinsics::from_hfov(profile.depth_width, profile.depth_height, profile.hfov())?;
        Ok(Self { intrinsics, sensor_height: profile.sensor_height, min_depth: profile.min_depth, max_depth: profile.max_depth })
    }

    fn valid(&self, d: f32) -> bool {
        // a reading within a tenth of a millimetre of the max is the clipped "no hit"
        d.is_finite() && (d as f64) > self.min_depth.max(0.0) && (d as f64) < self.max_depth - 1e-4
    }
}

/// Eq. 2's T: OpenCV camera coordinates to world. R = yaw(heading) * diag(1, -1, -1) (OpenCV to
/// Habitat camera axes, then the agent's yaw about +y), t = base position + sensor height.
pub fn camera_to_world(pose: &Pose, sensor_height: f64) -> [[f64; 4]; 4] {
    let (s, c) = pose.heading.sin_cos();
    let p = pose.position;
    // yaw(h) = [[c, 0, s], [0, 1, 0], [-s, 0, c]], its columns 2 and 3 negated.
    [[c, 0.0, -s, p[0]], [0.0, -1.0, 0.0, p[1] + sensor_height], [-s, 0.0, -c, p[2]], [0.0, 0.0, 0.0, 1.0]]
}

/// Back-projected valid pixels: `pixels[k]` (row-major index into the depth image) lands at
/// world point `points[k]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub pixels: Vec<u32>,
    pub points: Vec<Point3>,
}

/// Eq. 1-2 over every `stride`-th pixel in both axes: P = K^-1 d(i, j) [i, j, 1]^T as a
/// 4x4 by 4xN product, then P_world = T P as another. `depth` is row-major z-depth in metres;
/// invalid readings (non-finite, no hit, max range) are dropped before the products.
pub fn back_project(camera: &Camera, pose: &Pose, depth: &[f32], stride: usize) -> Result<PointCloud, GridError> {
    let mut out = PointCloud::default();
    back_project_into(camera, pose, depth, stride, &mut out)?;
    Ok(out)
}

/// `back_project` into a reused cloud. The products run over blocks of columns, so the
/// operands are three small matrices allocated once per call instead of three of 4 x N.
fn back_project_into(camera: &Camera, pose: &Pose, depth: &[f32], stride: usize, out: &mut PointCloud) -> Result<(), GridError> {
    let k = &camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    if depth.len() != w * h {
        return Err(GridError::Shape { what: "depth image", expected: w * h, got: depth.len() });
    }
    if stride == 0 {
        return Err(config_err("stride", "must be at least 1"));
    }
    out.pixels.clear();
    out.points.clear();
    for v in (0..h).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let i = v * w + u;
            if camera.valid(depth[i]) {
                out.pixels.push(i as u32);
            }
        }
    }
    let n = out.pixels.len();
    if n == 0 {
        return Ok(());
    }
    let k_inv = k.inverse_homogeneous();
    let t = camera_to_world(pose, camera.sensor_height);
    let t = Mat::from_fn(4, 4, |r, c| t[r][c]);
    let block = BACK_PROJECT_BLOCK.min(n);
    let mut hom = Mat::<f64>::zeros(4, block);
    let mut cam = Mat::<f64>::zeros(4, block);
    let mut world = Mat::<f64>::zeros(4, block);
    for chunk in out.pixels.chunks(block) {
        let m = chunk.len();
        // Columns [d (u + 0.5), d (v + 0.5), d, 1]: pixel centres, as the renderer samples them.
        for (c, &i) in chunk.iter().enumerate() {
            let i = i as usize;
            let d = depth[i] as f64;
            let col = hom.col_as_slice_mut(c);
            col[0] = d * ((i % w) as f64 + 0.5);
            col[1] = d * ((i / w) as f64 + 0.5);
            col[2] = d;
            col[3] = 1.0;
        }
        matmul(cam.as_mut().subcols_mut(0, m), Accum::Replace, &k_inv, hom.as_ref().subcols(0, m), 1.0, Par::Seq);
        matmul(world.as_mut().subcols_mut(0, m), Accum::Replace, &t, cam.as_ref().subcols(0, m), 1.0, Par::Seq);
        out.points.extend((0..m).map(|c| {
            let p = world.col_as_slice(c);
            [p[0], p[1], p[2]]
        }));
    }
    Ok(())
}

/// A per-pixel feature image in the LSeg encoder's layout: C x H x W, channel-major
/// (`data[c * H * W + y * W + x]`), as its ONNX output (1, C, H, W) without the batch axis.
#[derive(Debug, Clone, Copy)]
pub struct FeatureImage<'a> {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: &'a [f32],
}

impl FeatureImage<'_> {
    fn check(&self, d: usize) -> Result<(), GridError> {
        if self.channels != d {
            return Err(GridError::Shape { what: "feature channels", expected: d, got: self.channels });
        }
        if self.height == 0 || self.width == 0 {
            return Err(config_err("feature image", format!("{} x {} has no pixels", self.height, self.width)));
        }
        if self.height.saturating_mul(self.width) > u32::MAX as usize {
            return Err(config_err("feature image", format!("{} x {} pixels do not fit a u32 index", self.height, self.width)));
        }
        let want = self.channels.saturating_mul(self.height * self.width);
        if self.data.len() != want {
            return Err(GridError::Shape { what: "feature image", expected: want, got: self.data.len() });
        }
        Ok(())
    }

    /// The image as an (H W) x C column-major matrix: exactly the CHW buffer, no copy.
    fn as_pixels_by_channels(&self) -> MatRef<'_, f32> {
        MatRef::from_column_major_slice(self.data, self.height * self.width, self.channels)
    }
}

/// Table IV's fixed-label ("semantic") map: each pixel's feature replaced by the nearest of K
/// label embeddings (`labels`, K x D row-major) by cosine similarity, first of equals; the
/// agent calls it before `GridMap::update` to build that map with the same grid. Returns the
/// replaced image (same CHW layout) and each pixel's label index. A zero pixel feature gets
/// label 0 (all its cosines are 0).
pub fn nearest_labels(features: &FeatureImage, labels: &[f32]) -> Result<(Vec<f32>, Vec<u32>), GridError> {
    let d = features.channels;
    features.check(d)?;
    if labels.is_empty() || !labels.len().is_multiple_of(d) {
        return Err(GridError::Shape { what: "label embeddings (K x D)", expected: d, got: labels.len() });
    }
    let k = labels.len() / d;
    // Unit label rows; the pixel's own norm does not change its argmax.
    let mut unit = labels.to_vec();
    for row in unit.chunks_mut(d) {
        let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 {
            row.iter_mut().for_each(|v| *v /= norm);
        }
    }
    let hw = features.height * features.width;
    // (H W) x D times D x K (the row-major K x D labels read column-major).
    let mut scores = Mat::<f32>::zeros(hw, k);
    matmul(&mut scores, Accum::Replace, features.as_pixels_by_channels(), MatRef::from_column_major_slice(&unit, d, k), 1.0, Par::Seq);
    let mut best = vec![0u32; hw];
    let mut top = vec![f32::NEG_INFINITY; hw];
    for j in 0..k {
        for (p, &s) in scores.col_as_slice(j).iter().enumerate() {
            if s > top[p] {
                top[p] = s;
                best[p] = j as u32;
            }
        }
    }
    let mut out = vec![0f32; d * hw];
    for c in 0..d {
        let plane = &mut out[c * hw..(c + 1) * hw];
        for (o, &b) in plane.iter_mut().zip(&best) {
            *o = labels[b as usize * d + c];
        }
    }
    Ok((out, best))
}

/// Options of one grid map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Side of the square map, metres (Table V: 15, 20, 25).
    pub size_m: f64,
    /// Cell side, metres (Fig. 5: 0.03, 0.05, 0.10).
    pub resolution: f64,
    /// Feature channels D (LSeg's C_s, 512 for its ViT-L/16 encoder).
    pub dim: usize,
    pub rule: UpdateRule,
    /// Back-project every `stride`-th depth pixel in both axes (1 = all).
    pub stride: usize,
    /// Height band kept, metres above the agent's base: points below `min_height` (holes,
    /// depth noise under the floor) and above `max_height` (the ceiling, which would otherwise
    /// land on every cell of a room and cover the floor and furniture beneath it) are dropped.
    /// Not given in the paper; the defaults keep stairs down to a metre and stop short of
    /// a 2.4 m ceiling.
    pub min_height: f64,
    pub max_height: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        // The paper's chosen 20 x 20 m map (Table V) at its best 3 cm resolution (Fig. 5).
        Self { size_m: 20.0, resolution: 0.03, dim: 512, rule: UpdateRule::Paper, stride: 1, min_height: -1.0, max_height: 2.0 }
    }
}

impl GridConfig {
    pub fn check(&self) -> Result<(), GridError> {
        if !(self.size_m.is_finite() && self.size_m > 0.0 && self.size_m <= 1000.0) {
            return Err(config_err("size_m", format!("{} is outside (0, 1000] m", self.size_m)));
        }
        if !(self.resolution.is_finite() && self.resolution > 0.0 && self.resolution <= self.size_m) {
            return Err(config_err("resolution", format!("{} is outside (0, size_m = {}] m", self.resolution, self.size_m)));
        }
        let cells = cells_per_side(self.size_m, self.resolution);
        if cells > MAX_CELLS_PER_SIDE {
            return Err(config_err("resolution", format!("{} m over {} m gives {cells} cells a side, over {MAX_CELLS_PER_SIDE}", self.resolution, self.size_m)));
        }
        if self.dim == 0 {
            return Err(config_err("dim", "must be at least 1"));
        }
        if self.stride == 0 {
            return Err(config_err("stride", "must be at least 1"));
        }
        if !(self.min_height.is_finite() && self.max_height.is_finite() && self.min_height < self.max_height) {
            return Err(config_err("height band", format!("[{}, {}] m is empty or not finite", self.min_height, self.max_height)));
        }
        Ok(())
    }
}

/// Cells a side: enough to cover `size_m` (25 m at 3 cm: 834 cells, 25.02 m).
pub fn cells_per_side(size_m: f64, resolution: f64) -> usize {
    // the epsilon keeps 15 / 0.05 at 300 despite rounding in the division
    ((size_m / resolution) - 1e-9).ceil().max(1.0) as usize
}

fn tile_payload_bytes(d: usize) -> u64 {
    (TILE * TILE) as u64 * (4 * d as u64 + 4)
}

fn tile_bytes(d: usize) -> u64 {
    std::mem::size_of::<Tile>() as u64 + tile_payload_bytes(d)
}

const SLOT_BYTES: u64 = std::mem::size_of::<Option<Box<Tile>>>() as u64;

/// Worst-case bytes of one map (every tile allocated, i.e. every cell observed), counted as
/// `GridMap::memory_bytes` counts. Sizes that `GridConfig::check` refuses give u64::MAX, which
/// every budget refuses.
pub fn dense_bytes(size_m: f64, resolution: f64, d: usize) -> u64 {
    let cfg = GridConfig { size_m, resolution, dim: d, ..GridConfig::default() };
    if cfg.check().is_err() {
        return u64::MAX;
    }
    let tiles = cells_per_side(size_m, resolution).div_ceil(TILE) as u64;
    (tiles * tiles).saturating_mul(SLOT_BYTES.saturating_add(tile_bytes(d)))
}

/// What a run may spend on maps, once checked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapBudget {
    pub per_episode: u64,
    pub episodes: usize,
    pub needed: u64,
    pub cap: u64,
    pub cap_source: &'static str,
}

/// Refuse before a run starts when `episodes` concurrent maps of `per_episode` bytes (their
/// worst case: `dense_bytes`) exceed `limit`, or `mem_available` (bytes) where given and
/// smaller. The error states the figure needed.
pub fn check_budget(per_episode: u64, episodes: usize, limit: u64, mem_available: Option<u64>) -> Result<MapBudget, GridError> {
    let needed = per_episode.saturating_mul(episodes.max(1) as u64);
    let (cap, cap_source) = match mem_available {
        Some(m) if m < limit => (m, "MemAvailable in /proc/meminfo"),
        _ => (limit, "the configured limit"),
    };
    if needed > cap {
        return Err(GridError::TooLarge { needed, per_episode, episodes: episodes.max(1), cap, cap_source });
    }
    Ok(MapBudget { per_episode, episodes: episodes.max(1), needed, cap, cap_source })
}

/// `check_budget` capped by this machine's MemAvailable (read from /proc/meminfo when it
/// exists; elsewhere only `limit` applies).
pub fn check_budget_here(per_episode: u64, episodes: usize, limit: u64) -> Result<MapBudget, GridError> {
    check_budget(per_episode, episodes, limit, mem_available())
}

/// MemAvailable from /proc/meminfo, in bytes; None where the file or the line is missing.
pub fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_mem_available(&text)
}

fn parse_mem_available(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

#[derive(Clone)]
struct Tile {
    feat: Box<[f32]>,
    count: Box<[u32]>,
}

/// What one `update` did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Valid depth pixels back-projected (after the stride).
    pub points: usize,
    /// Of those, inside the height band and the map.
    pub in_map: usize,
    pub cells_updated: usize,
    pub new_cells: usize,
}

/// Per-frame buffers kept between updates, so a frame does not allocate (and fault in) tens
/// of megabytes afresh.
#[derive(Clone, Default)]
struct Scratch {
    cloud: PointCloud,
    keys: Vec<u64>,
    /// The feature image pixel-major (D contiguous values per pixel).
    by_pixel: Vec<f32>,
    m_hat: Vec<f32>,
}

impl Scratch {
    fn bytes(&self) -> u64 {
        (self.cloud.pixels.capacity() * 4 + self.cloud.points.capacity() * 24 + self.keys.capacity() * 8 + (self.by_pixel.capacity() + self.m_hat.capacity()) * 4) as u64
    }
}

/// The grid M of H x W cells with D features each (the paper's M in R^{H x W x D}).
#[derive(Clone)]
pub struct GridMap {
    config: GridConfig,
    origin: Point3,
    cells: usize,
    tiles_side: usize,
    tiles: Vec<Option<Box<Tile>>>,
    observed: usize,
    updates: usize,
    scratch: Scratch,
}

impl std::fmt::Debug for GridMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GridMap")
            .field("config", &self.config)
            .field("origin", &self.origin)
            .field("cells", &self.cells)
            .field("observed", &self.observed)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl GridMap {
    /// An empty map centred on `origin` (the episode's start position).
    pub fn new(config: GridConfig, origin: Point3) -> Result<Self, GridError> {
        config.check()?;
        if !origin.iter().all(|v| v.is_finite()) {
            return Err(config_err("origin", format!("{origin:?} is not finite")));
        }
        let cells = cells_per_side(config.size_m, config.resolution);
        let tiles_side = cells.div_ceil(TILE);
        Ok(Self { config, origin, cells, tiles_side, tiles: vec![None; tiles_side * tiles_side], observed: 0, updates: 0, scratch: Scratch::default() })
    }

    pub fn config(&self) -> &GridConfig {
        &self.config
    }

    pub fn origin(&self) -> Point3 {
        self.origin
    }

    pub fn cells_per_side(&self) -> usize {
        self.cells
    }

    pub fn observed_cells(&self) -> usize {
        self.observed
    }

    pub fn updates(&self) -> usize {
        self.updates
    }

    fn half_extent(&self) -> f64 {
        self.cells as f64 * self.config.resolution / 2.0
    }

    /// The cell (col, row) holding world point (x, z); None outside the map.
    pub fn cell_of(&self, x: f64, z: f64) -> Option<(usize, usize)> {
        let half = self.half_extent();
        let c = ((x - self.origin[0] + half) / self.config.resolution).floor();
        let r = ((z - self.origin[2] + half) / self.config.resolution).floor();
        let n = self.cells as f64;
        (c >= 0.0 && r >= 0.0 && c < n && r < n).then_some((c as usize, r as usize))
    }

    /// World centre of cell (col, row), at the origin's height.
    pub fn cell_centre(&self, col: usize, row: usize) -> Point3 {
        let half = self.half_extent();
        let res = self.config.resolution;
        [self.origin[0] - half + (col as f64 + 0.5) * res, self.origin[1], self.origin[2] - half + (row as f64 + 0.5) * res]
    }

    fn locate(&self, col: usize, row: usize) -> (usize, usize) {
        ((row / TILE) * self.tiles_side + col / TILE, (row % TILE) * TILE + col % TILE)
    }

    /// The stored feature and count n of a cell; None if never observed or outside the map.
    pub fn cell(&self, col: usize, row: usize) -> Option<(&[f32], u32)> {
        if col >= self.cells || row >= self.cells {
            return None;
        }
        let (t, l) = self.locate(col, row);
        let tile = self.tiles[t].as_ref()?;
        let n = tile.count[l];
        let d = self.config.dim;
        (n > 0).then(|| (&tile.feat[l * d..(l + 1) * d], n))
    }

    fn count(&self, col: usize, row: usize) -> u32 {
        let (t, l) = self.locate(col, row);
        self.tiles[t].as_ref().map_or(0, |tile| tile.count[l])
    }

    /// Bytes held by the map: the tile index and the allocated tiles (what `dense_bytes`
    /// bounds). The per-frame buffers are `scratch_bytes`.
    pub fn memory_bytes(&self) -> u64 {
        let allocated = self.tiles.iter().filter(|t| t.is_some()).count() as u64;
        self.tiles.len() as u64 * SLOT_BYTES + allocated * tile_bytes(self.config.dim)
    }

    /// Bytes of the buffers kept between updates (about D x feature pixels x 4 + 36 per depth
    /// pixel): not part of the map, but held as long as it is.
    pub fn scratch_bytes(&self) -> u64 {
        self.scratch.bytes()
    }

    /// One frame: back-project `depth` (metres, row-major, the camera's size) from `pose`
    /// (Eq. 1-2), keep the points in the height band, drop them onto cells, average the
    /// features of the points in each cell into M_hat and fuse it with the cell's M by the
    /// configured rule (Eq. 3-4) with `instruction` as I (length D; ignored by `Plain`).
    ///
    /// Features and depth may differ in resolution (both cover the same hfov): every depth
    /// pixel takes the feature pixel that covers its centre, so the geometry keeps the depth
    /// image's density and a feature pixel spreads over the cells its depth pixels reach, as
    /// VLMaps pairs its downsampled LSeg features with full-resolution depth.
    pub fn update(&mut self, camera: &Camera, pose: &Pose, depth: &[f32], features: &FeatureImage, instruction: &[f32]) -> Result<UpdateStats, GridError> {
        let d = self.config.dim;
        features.check(d)?;
        if self.config.rule.uses_instruction() && instruction.len() != d {
            return Err(GridError::Shape { what: "instruction feature I", expected: d, got: instruction.len() });
        }
        if !pose.position.iter().all(|v| v.is_finite()) || !pose.heading.is_finite() {
            return Err(config_err("pose", format!("{pose:?} is not finite")));
        }
        let mut scratch = std::mem::take(&mut self.scratch);
        let out = self.update_with(&mut scratch, camera, pose, depth, features, instruction);
        self.scratch = scratch;
        out
    }

    fn update_with(&mut self, sc: &mut Scratch, camera: &Camera, pose: &Pose, depth: &[f32], features: &FeatureImage, instruction: &[f32]) -> Result<UpdateStats, GridError> {
        let d = self.config.dim;
        back_project_into(camera, pose, depth, self.config.stride, &mut sc.cloud)?;
        let (dw, dh) = (camera.intrinsics.width as u64, camera.intrinsics.height as u64);
        let (fw, fh) = (features.width as u64, features.height as u64);
        let base = pose.position[1];
        // (cell, feature pixel) pairs as sortable keys: sorting groups a cell's points
        // together, in row-major cell order, whatever order the pixels came in.
        let keys = &mut sc.keys;
        keys.clear();
        for (&pix, p) in sc.cloud.pixels.iter().zip(&sc.cloud.points) {
            let rel = p[1] - base;
            if rel < self.config.min_height || rel > self.config.max_height {
                continue;
            }
            let Some((col, row)) = self.cell_of(p[0], p[2]) else { continue };
            let (u, v) = (pix as u64 % dw, pix as u64 / dw);
            // feature pixel covering the depth pixel's centre: floor((u + 0.5) fw / dw)
            let fu = ((2 * u + 1) * fw / (2 * dw)).min(fw - 1);
            let fv = ((2 * v + 1) * fh / (2 * dh)).min(fh - 1);
            let cell = (row * self.cells + col) as u64;
            keys.push((cell << 32) | (fv * fw + fu));
        }
        keys.sort_unstable();
        let mut stats = UpdateStats { points: sc.cloud.points.len(), in_map: keys.len(), ..Default::default() };
        self.updates += 1;
        if keys.is_empty() {
            return Ok(stats);
        }
        // Pixel-major copy of the CHW image for the gathers below.
        let hw = features.height * features.width;
        if sc.by_pixel.len() < hw * d {
            sc.by_pixel.resize(hw * d, 0.0);
        }
        let by_pixel = &mut sc.by_pixel[..hw * d];
        MatMut::from_column_major_slice_mut(by_pixel, d, hw).copy_from(features.as_pixels_by_channels().transpose());
        let by_pixel = &sc.by_pixel[..hw * d];
        sc.m_hat.resize(d, 0.0);
        let m_hat = &mut sc.m_hat;
        let mut i = 0;
        while i < keys.len() {
            let cell = keys[i] >> 32;
            m_hat.iter_mut().for_each(|v| *v = 0.0);
            let mut total = 0u32;
            while i < keys.len() && keys[i] >> 32 == cell {
                let fp = keys[i] & 0xffff_ffff;
                let mut run = 0u32;
                while i < keys.len() && keys[i] & 0xffff_ffff == fp && keys[i] >> 32 == cell {
                    run += 1;
                    i += 1;
                }
                let w = run as f32;
                let fp = fp as usize;
                for (acc, &f) in m_hat.iter_mut().zip(&by_pixel[fp * d..(fp + 1) * d]) {
                    *acc += w * f;
                }
                total += run;
            }
            let inv = 1.0 / total as f32;
            m_hat.iter_mut().for_each(|v| *v *= inv);
            let cell = cell as usize;
            let (t, l) = self.locate(cell % self.cells, cell / self.cells);
            let tile = self.tiles[t].get_or_insert_with(|| {
                Box::new(Tile { feat: vec![0f32; TILE * TILE * d].into_boxed_slice(), count: vec![0u32; TILE * TILE].into_boxed_slice() })
            });
            let n = &mut tile.count[l];
            if *n == 0 {
                stats.new_cells += 1;
                self.observed += 1;
            }
            apply_rule(self.config.rule, &mut tile.feat[l * d..(l + 1) * d], n, m_hat, instruction);
            stats.cells_updated += 1;
        }
        Ok(stats)
    }

    /// Observed cells in a deterministic order (tiles row-major, then cells row-major within
    /// a tile), as (col, row, feature).
    fn observed_iter(&self) -> impl Iterator<Item = (usize, usize, &[f32])> + '_ {
        let d = self.config.dim;
        self.tiles.iter().enumerate().filter_map(|(t, tile)| tile.as_ref().map(|tile| (t, tile))).flat_map(move |(t, tile)| {
            let (tr, tc) = (t / self.tiles_side, t % self.tiles_side);
            tile.count.iter().enumerate().filter(|(_, &n)| n > 0).map(move |(l, _)| (tc * TILE + l % TILE, tr * TILE + l / TILE, &tile.feat[l * d..(l + 1) * d]))
        })
    }

    /// The waypoint model's view of the map: a G x G grid of tokens covering size_m x size_m,
    /// centred on the agent and turned to its heading (row 0 farthest ahead, column 0 on the
    /// left). Each token is the mean of the observed cells whose centres fall in it; the mask
    /// is 1 where a token has any. Features are g * g * D values, token-major. Cost: one pass
    /// over the allocated tiles, O(observed cells x D), independent of G.
    pub fn egocentric_tokens(&self, pose: &Pose, g: usize) -> Result<(Vec<f32>, Vec<i64>), GridError> {
        if g == 0 {
            return Err(config_err("token grid", "G must be at least 1"));
        }
        let d = self.config.dim;
        let mut feats = vec![0f32; g * g * d];
        let mut counts = vec![0u32; g * g];
        let half = self.config.size_m / 2.0;
        let tok = self.config.size_m / g as f64;
        let fwd = heading_direction(pose.heading);
        // the agent's right in (x, z): forward turned 90 degrees clockwise seen from above
        let right = [-fwd[2], fwd[0]];
        for (col, row, f) in self.observed_iter() {
            let c = self.cell_centre(col, row);
            let (dx, dz) = (c[0] - pose.position[0], c[2] - pose.position[2]);
            let ahead = dx * fwd[0] + dz * fwd[2];
            let side = dx * right[0] + dz * right[1];
            let tr = ((half - ahead) / tok).floor();
            let tc = ((side + half) / tok).floor();
            if tr < 0.0 || tc < 0.0 || tr >= g as f64 || tc >= g as f64 {
                continue;
            }
            let t = tr as usize * g + tc as usize;
            counts[t] += 1;
            for (o, &v) in feats[t * d..(t + 1) * d].iter_mut().zip(f) {
                *o += v;
            }
        }
        let mut mask = vec![0i64; g * g];
        for (t, &n) in counts.iter().enumerate() {
            if n > 0 {
                mask[t] = 1;
                let inv = 1.0 / n as f32;
                feats[t * d..(t + 1) * d].iter_mut().for_each(|v| *v *= inv);
            }
        }
        Ok((feats, mask))
    }

    /// Frontier cells: observed cells with an unobserved 4-neighbour inside the map (the map's
    /// edge is not a frontier: nothing beyond it can be stored). Their centres, in the order
    /// of `observed_iter`.
    pub fn frontier(&self) -> Vec<Point3> {
        let n = self.cells;
        self.observed_iter()
            .filter(|&(c, r, _)| {
                (c > 0 && self.count(c - 1, r) == 0)
                    || (c + 1 < n && self.count(c + 1, r) == 0)
                    || (r > 0 && self.count(c, r - 1) == 0)
                    || (r + 1 < n && self.count(c, r + 1) == 0)
            })
            .map(|(c, r, _)| self.cell_centre(c, r))
            .collect()
    }

    /// Summary for the episode trace.
    pub fn trace(&self) -> serde_json::Value {
        let c = &self.config;
        json!({
            "kind": "grid",
            "size_m": c.size_m,
            "resolution_m": c.resolution,
            "cells_per_side": self.cells,
            "dim": c.dim,
            "rule": c.rule.name(),
            "stride": c.stride,
            "height_band_m": [c.min_height, c.max_height],
            "observed_cells": self.observed,
            "tiles_allocated": self.tiles.iter().filter(|t| t.is_some()).count(),
            "tiles_total": self.tiles.len(),
            "memory_bytes": self.memory_bytes(),
            "scratch_bytes": self.scratch_bytes(),
            "dense_bytes": dense_bytes(c.size_m, c.resolution, c.dim),
            "updates": self.updates,
        })
    }
}

impl super::SpatialMap for GridMap {
    fn kind(&self) -> &'static str {
        "grid"
    }

    fn memory_bytes(&self) -> u64 {
        GridMap::memory_bytes(self)
    }

    fn trace(&self) -> serde_json::Value {
        GridMap::trace(self)
    }

    fn targets(&self) -> Vec<Point3> {
        self.frontier()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::cubemap::{pixel_ray, yaw};
    use std::f64::consts::FRAC_PI_2;

    fn cam(w: u32, h: u32, hfov: f64) -> Camera {
        Camera { intrinsics: Intrinsics::from_hfov(w, h, hfov).unwrap(), sensor_height: 1.25, min_depth: 0.0, max_depth: 10.0 }
    }

    fn one_pixel(w: u32, h: u32, u: u32, v: u32, d: f32) -> Vec<f32> {
        let mut depth = vec![0f32; (w * h) as usize];
        depth[(v * w + u) as usize] = d;
        depth
    }

    fn close(a: Point3, b: Point3) -> bool {
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-9)
    }

    #[test]
    fn centre_pixel_lands_straight_ahead_for_two_headings() {
        // 5 x 5: pixel (2, 2)'s centre (2.5, 2.5) is the principal point
        let c = cam(5, 5, FRAC_PI_2);
        let depth = one_pixel(5, 5, 2, 2, 3.0);
        // the agent off the map's centre and off cell edges: 15 m at 5 cm spans [-7.5, 7.5]
        let map = GridMap::new(GridConfig { size_m: 15.0, resolution: 0.05, dim: 2, ..Default::default() }, [0.0; 3]).unwrap();
        let at = [1.01, 0.2, -2.01];
        // its own cell: col floor(8.51 / 0.05) = 170, row floor(5.49 / 0.05) = 109
        assert_eq!(map.cell_of(at[0], at[2]), Some((170, 109)));
        // heading 0 faces -z: 3 m ahead is (1.01, 0.2 + 1.25, -5.01), 60 cells towards row 0
        let pc = back_project(&c, &Pose::new(at, 0.0), &depth, 1).unwrap();
        assert_eq!(pc.pixels, vec![12]);
        assert!(close(pc.points[0], [1.01, 1.45, -5.01]), "{:?}", pc.points);
        assert_eq!(map.cell_of(pc.points[0][0], pc.points[0][2]), Some((170, 49)));
        // 90 degrees left faces -x: (-1.99, 1.45, -2.01), 60 cells towards column 0
        let pc = back_project(&c, &Pose::new(at, FRAC_PI_2), &depth, 1).unwrap();
        assert!(close(pc.points[0], [-1.99, 1.45, -2.01]), "{:?}", pc.points);
        assert_eq!(map.cell_of(pc.points[0][0], pc.points[0][2]), Some((110, 109)));
    }

    #[test]
    fn off_centre_pixel_follows_tan_of_its_angle() {
        // 8 x 8 at 90 degrees: f = 4. Pixel (7, 3): x = (7.5 - 4) / 4 = 0.875 (tan of 41.19 deg
        // right), y = -(3.5 - 4) / 4 = 0.125 up; at z-depth 2.23: 1.95125 m right, 0.27875 m up.
        let c = cam(8, 8, FRAC_PI_2);
        let depth = one_pixel(8, 8, 7, 3, 2.23);
        let d = 2.23f32 as f64;
        let pc = back_project(&c, &Pose::new([0.0; 3], 0.0), &depth, 1).unwrap();
        assert!(close(pc.points[0], [0.875 * d, 1.25 + 0.125 * d, -d]), "{:?}", pc.points);
        // turned left (facing -x) the camera's right is -z
        let pc = back_project(&c, &Pose::new([0.0; 3], FRAC_PI_2), &depth, 1).unwrap();
        assert!(close(pc.points[0], [-d, 1.25 + 0.125 * d, -0.875 * d]), "{:?}", pc.points);
        let map = GridMap::new(GridConfig { size_m: 20.0, resolution: 0.1, dim: 1, ..Default::default() }, [0.0; 3]).unwrap();
        // x = -2.23 -> col floor(7.77 / 0.1) = 77; z = -1.95125 -> row floor(80.4875) = 80
        assert_eq!(map.cell_of(pc.points[0][0], pc.points[0][2]), Some((77, 80)));
    }

    #[test]
    fn back_projection_matches_the_renderers_rays() {
        // Every pixel of a non-square image at RxR's hfov, yawed: d * yaw(h) * pixel_ray + camera.
        let (w, h, hfov, heading) = (6u32, 4u32, 63f64.to_radians(), 0.7);
        let c = cam(w, h, hfov);
        let depth: Vec<f32> = (0..w * h).map(|i| 1.0 + i as f32 * 0.25).collect();
        let pos = [0.5, 0.1, 2.0];
        let pc = back_project(&c, &Pose::new(pos, heading), &depth, 1).unwrap();
        assert_eq!(pc.points.len(), (w * h) as usize);
        for (&i, p) in pc.pixels.iter().zip(&pc.points) {
            let (u, v) = (i % w, i / w);
            let ray = yaw(heading) * pixel_ray(u, v, w, h, hfov) * depth[i as usize] as f64;
            let want = [pos[0] + ray.x, pos[1] + 1.25 + ray.y, pos[2] + ray.z];
            assert!((0..3).all(|k| (p[k] - want[k]).abs() < 1e-9), "({u},{v}) {p:?} vs {want:?}");
        }
        // stride 2 keeps pixels (0,0), (2,0), (4,0), (0,2), ...
        let pc = back_project(&c, &Pose::new(pos, heading), &depth, 2).unwrap();
        assert_eq!(pc.pixels, vec![0, 2, 4, 12, 14, 16]);
    }

    #[test]
    fn back_projection_of_a_replay_rendered_view_lands_on_the_rendered_wall() {
        use crate::format::cubemap::{reproject, tests::wall_cube, Channels};
        // A cube map of a wall at z = -2 (camera at the cube's centre), as the replay stores
        // its lattice; a view at heading 30 degrees and hfov 60 rendered from it like
        // `ReplayEnv::observe`; its back-projection must lie on the wall.
        let cube = wall_cube(64, 2.0);
        let (heading, hfov) = (30f64.to_radians(), 60f64.to_radians());
        let view = reproject(&cube, heading, hfov, 32, 24, Channels::Depth);
        let c = Camera { intrinsics: Intrinsics::from_hfov(32, 24, hfov).unwrap(), sensor_height: 1.25, min_depth: 0.0, max_depth: 10.0 };
        // the base 1.25 m below the cube's centre puts the camera there
        let pc = back_project(&c, &Pose::new([0.0, -1.25, 0.0], heading), &view.depth, 1).unwrap();
        assert_eq!(pc.points.len(), 32 * 24);
        for p in &pc.points {
            // nearest-texel depth: within the texel's angular size at this range
            assert!((p[2] + 2.0).abs() < 0.1, "{p:?}");
        }
    }

    #[test]
    fn invalid_depth_and_bad_shapes_are_dropped_or_refused() {
        let c = cam(4, 1, FRAC_PI_2);
        // no hit (0), max range (10), NaN, and one good reading
        let pc = back_project(&c, &Pose::new([0.0; 3], 0.0), &[0.0, 10.0, f32::NAN, 4.0], 1).unwrap();
        assert_eq!(pc.pixels, vec![3]);
        assert!(matches!(back_project(&c, &Pose::new([0.0; 3], 0.0), &[1.0; 3], 1), Err(GridError::Shape { expected: 4, got: 3, .. })));
        assert!(back_project(&c, &Pose::new([0.0; 3], 0.0), &[1.0; 4], 0).is_err());
        assert!(Intrinsics::from_hfov(0, 4, 1.0).is_err());
        assert!(GridMap::new(GridConfig { resolution: -0.1, ..Default::default() }, [0.0; 3]).is_err());
        assert!(GridMap::new(GridConfig { min_height: 2.0, max_height: 1.0, ..Default::default() }, [0.0; 3]).is_err());
    }

    fn feature_image(d: usize, f: &[f32]) -> Vec<f32> {
        // a 1 x 1 feature image covers the whole depth image
        assert_eq!(f.len(), d);
        f.to_vec()
    }

    #[test]
    fn points_beyond_the_map_or_the_height_band_are_dropped() {
        let c = cam(5, 5, FRAC_PI_2);
        let mut map = GridMap::new(GridConfig { size_m: 15.0, resolution: 0.1, dim: 2, ..Default::default() }, [0.0; 3]).unwrap();
        let feats = feature_image(2, &[1.0, 0.0]);
        let fi = FeatureImage { channels: 2, height: 1, width: 1, data: &feats };
        // 9 m ahead is past the 7.5 m half side
        let s = map.update(&c, &Pose::new([0.0; 3], 0.0), &one_pixel(5, 5, 2, 2, 9.0), &fi, &[1.0, 0.0]).unwrap();
        assert_eq!((s.points, s.in_map, s.cells_updated), (1, 0, 0));
        // the top row of a 90-degree camera at 3 m sees 1.25 + 3 * 0.8 = 3.65 m up: above the band
        let s = map.update(&c, &Pose::new([0.0; 3], 0.0), &one_pixel(5, 5, 2, 0, 3.0), &fi, &[1.0, 0.0]).unwrap();
        assert_eq!((s.points, s.in_map), (1, 0));
        assert_eq!(map.observed_cells(), 0);
        assert_eq!(map.memory_bytes(), map.tiles.len() as u64 * SLOT_BYTES);
        // 3 m ahead is stored, in the cell the back-projection names
        let s = map.update(&c, &Pose::new([0.0; 3], 0.0), &one_pixel(5, 5, 2, 2, 3.0), &fi, &[1.0, 0.0]).unwrap();
        assert_eq!((s.in_map, s.new_cells), (1, 1));
        let (col, row) = map.cell_of(0.0, -3.0).unwrap();
        assert_eq!(map.cell(col, row), Some((&[1.0f32, 0.0][..], 1)));
        assert_eq!(map.memory_bytes(), map.tiles.len() as u64 * SLOT_BYTES + tile_bytes(2));
    }

    /// Three updates of one cell, I = (1, 0): M_hat = (2, 0), then (1, 1) (cos 45 deg, alpha =
    /// 0.7071), then (0, 3) (orthogonal, alpha = 0). By hand:
    /// Paper:        (2, 0); ((.7071, .7071) + (2, 0)) / 2 = (1.35355, .35355); (0 + M) / 3 = (.45118, .11785)
    /// RunningMean:  (2, 0); (.7071 + 1 * 2, .7071) / 2 = (1.35355, .35355); 2 M / 3 = (.90237, .23570)
    /// Plain:        (2, 0); ((1, 1) + (2, 0)) / 2 = (1.5, .5); ((0, 3) + (1.5, .5)) / 3 = (.5, 1.16667)
    #[test]
    fn eq3_and_eq4_by_hand_for_each_rule() {
        let i = [1.0f32, 0.0];
        let hats = [[2.0f32, 0.0], [1.0, 1.0], [0.0, 3.0]];
        let want: [(UpdateRule, [[f32; 2]; 3], [f32; 3]); 3] = [
            (UpdateRule::Paper, [[2.0, 0.0], [1.353_553_4, 0.353_553_4], [0.451_184_5, 0.117_851_1]], [1.0, std::f32::consts::FRAC_1_SQRT_2, 0.0]),
            (UpdateRule::RunningMean, [[2.0, 0.0], [1.353_553_4, 0.353_553_4], [0.902_369, 0.235_702_3]], [1.0, std::f32::consts::FRAC_1_SQRT_2, 0.0]),
            (UpdateRule::Plain, [[2.0, 0.0], [1.5, 0.5], [0.5, 1.166_666_7]], [1.0, 1.0, 1.0]),
        ];
        for (rule, ms, alphas) in want {
            let (mut m, mut n) = ([0f32; 2], 0u32);
            for (k, hat) in hats.iter().enumerate() {
                let a = apply_rule(rule, &mut m, &mut n, hat, &i);
                assert!((a - alphas[k]).abs() < 1e-6, "{rule:?} step {k}: alpha {a}");
                assert!((m[0] - ms[k][0]).abs() < 1e-5 && (m[1] - ms[k][1]).abs() < 1e-5, "{rule:?} step {k}: {m:?}");
                assert_eq!(n, k as u32 + 1);
            }
        }
    }

    #[test]
    fn alpha_clamps_at_zero_for_a_feature_opposite_the_instruction() {
        assert_eq!(instruction_weight(&[-1.0, 0.0], &[1.0, 0.0]), 0.0);
        assert_eq!(instruction_weight(&[0.0, 0.0], &[1.0, 0.0]), 0.0);
        assert!((instruction_weight(&[3.0, 0.0], &[1.0, 0.0]) - 1.0).abs() < 1e-7);
        let (mut m, mut n) = ([4.0f32, 2.0], 1u32);
        apply_rule(UpdateRule::Paper, &mut m, &mut n, &[-1.0, 0.0], &[1.0, 0.0]);
        // alpha 0: only the shrink of the printed rule remains
        assert_eq!((m, n), ([2.0, 1.0], 2));
    }

    #[test]
    fn update_averages_a_cells_pixels_into_m_hat_then_fuses() {
        // Two depth pixels fall in one 1 m cell; their feature pixels differ, so M_hat is the
        // mean of both. 2 x 1 depth at 90 degrees: f = 1, pixels at x = -0.5 and +0.5.
        let c = cam(2, 1, FRAC_PI_2);
        let mut map = GridMap::new(GridConfig { size_m: 15.0, resolution: 1.0, dim: 2, rule: UpdateRule::RunningMean, ..Default::default() }, [0.0; 3]).unwrap();
        let depth = [0.8f32, 0.8];
        // a 2 x 1 feature image, CHW: channel 0 = (1, 3), channel 1 = (0, 2)
        let feats = [1.0f32, 3.0, 0.0, 2.0];
        let fi = FeatureImage { channels: 2, height: 1, width: 2, data: &feats };
        let s = map.update(&c, &Pose::new([0.0, 0.0, 0.5], 0.0), &depth, &fi, &[1.0, 1.0]).unwrap();
        // at z-depth 0.8 the points are x = -0.4 and 0.4, z = 0.5 - 0.8 = -0.3; the map spans
        // [-7.5, 7.5] in 1 m cells: both in column 7, row 7
        assert_eq!((s.points, s.in_map, s.cells_updated, s.new_cells), (2, 2, 1, 1));
        assert_eq!(map.cell(7, 7), Some((&[2.0f32, 1.0][..], 1)));
        // second frame, same place: M_hat = (2, 1) again, alpha = cos((2,1),(1,1)) = 3 / sqrt(10)
        map.update(&c, &Pose::new([0.0, 0.0, 0.5], 0.0), &depth, &fi, &[1.0, 1.0]).unwrap();
        let a = 3.0 / 10f32.sqrt();
        let (m, n) = map.cell(7, 7).unwrap();
        assert_eq!(n, 2);
        assert!((m[0] - (a * 2.0 + 2.0) / 2.0).abs() < 1e-6 && (m[1] - (a + 1.0) / 2.0).abs() < 1e-6, "{m:?}");
        assert_eq!(map.updates(), 2);
        // shapes: wrong channel count, wrong I length
        let bad = FeatureImage { channels: 3, height: 1, width: 1, data: &[0.0; 3] };
        assert!(map.update(&c, &Pose::new([0.0; 3], 0.0), &depth, &bad, &[1.0, 1.0]).is_err());
        assert!(map.update(&c, &Pose::new([0.0; 3], 0.0), &depth, &fi, &[1.0]).is_err());
    }

    #[test]
    fn tokens_put_ahead_in_the_top_rows_and_left_in_the_left_columns() {
        let c = cam(5, 5, FRAC_PI_2);
        let mut map = GridMap::new(GridConfig { size_m: 20.0, resolution: 0.1, dim: 2, rule: UpdateRule::Plain, ..Default::default() }, [0.0; 3]).unwrap();
        let feats = [1.0f32, 2.0];
        let fi = FeatureImage { channels: 2, height: 1, width: 1, data: &feats };
        // a cell 3 m along -x (seen while facing -x)
        map.update(&c, &Pose::new([0.0; 3], FRAC_PI_2), &one_pixel(5, 5, 2, 2, 3.0), &fi, &[]).unwrap();
        let g = 8;
        // facing -x it is ahead: a top row, the middle columns
        let (f, mask) = map.egocentric_tokens(&Pose::new([0.0; 3], FRAC_PI_2), g).unwrap();
        let t = mask.iter().position(|&m| m == 1).unwrap();
        assert_eq!(mask.iter().sum::<i64>(), 1);
        assert!(t / g < g / 2 && (t % g == g / 2 || t % g == g / 2 - 1), "token {t}");
        // 10 - 3 = 7 m from the top edge at 2.5 m a token: row 2
        assert_eq!(t / g, 2);
        assert_eq!(&f[t * 2..t * 2 + 2], &[1.0, 2.0]);
        // facing -z (heading 0) the same cell is on the left: a left column, middle rows
        let (_, mask) = map.egocentric_tokens(&Pose::new([0.0; 3], 0.0), g).unwrap();
        let t = mask.iter().position(|&m| m == 1).unwrap();
        assert!(t % g < g / 2 && (t / g == g / 2 || t / g == g / 2 - 1), "token {t}");
        // facing +z (heading 180) it is on the right
        let (_, mask) = map.egocentric_tokens(&Pose::new([0.0; 3], std::f64::consts::PI), g).unwrap();
        let t = mask.iter().position(|&m| m == 1).unwrap();
        assert!(t % g >= g / 2, "token {t}");
        assert!(map.egocentric_tokens(&Pose::new([0.0; 3], 0.0), 0).is_err());
    }

    #[test]
    fn frontier_is_the_rim_of_the_observed_patch() {
        let c = cam(5, 5, FRAC_PI_2);
        let mut map = GridMap::new(GridConfig { size_m: 15.0, resolution: 1.0, dim: 1, rule: UpdateRule::Plain, ..Default::default() }, [0.0; 3]).unwrap();
        let fi = FeatureImage { channels: 1, height: 1, width: 1, data: &[1.0] };
        // observe a 3 x 3 patch of cells through one pixel at a time from above-ish positions
        for dz in -1..=1 {
            for dx in -1..=1 {
                let pos = [dx as f64, 0.0, dz as f64 + 2.0];
                map.update(&c, &Pose::new(pos, 0.0), &one_pixel(5, 5, 2, 2, 2.0), &fi, &[]).unwrap();
            }
        }
        assert_eq!(map.observed_cells(), 9);
        let front = map.frontier();
        // all but the centre cell (0, 0) of the patch
        assert_eq!(front.len(), 8);
        assert!(!front.iter().any(|p| p[0] == 0.0 && p[2] == 0.0));
        use crate::maps::SpatialMap;
        assert_eq!(map.kind(), "grid");
        assert_eq!(map.targets(), front);
        assert_eq!(map.trace()["observed_cells"], 9);
    }

    #[test]
    fn nearest_labels_replaces_each_pixel_by_its_closest_label() {
        // 3 pixels, D = 2, CHW; labels "x" = (2, 0), "y" = (0, 1)
        let feats = [1.0f32, 0.1, -1.0, /* c1 */ 0.2, 5.0, 0.0];
        let fi = FeatureImage { channels: 2, height: 1, width: 3, data: &feats };
        let (out, idx) = nearest_labels(&fi, &[2.0, 0.0, 0.0, 1.0]).unwrap();
        // pixel 2 = (-1, 0): cos -1 with x, 0 with y -> y
        assert_eq!(idx, vec![0, 1, 1]);
        assert_eq!(out, vec![2.0, 0.0, 0.0, 0.0, 1.0, 1.0]);
        assert!(nearest_labels(&fi, &[1.0, 0.0, 3.0]).is_err());
    }

    #[test]
    fn dense_bytes_at_3cm_25m_d512_and_the_refusal_names_it() {
        // 25 / 0.03 -> 834 cells a side -> 27 x 27 tiles of 32 x 32 cells; a tile is 1024 cells
        // x (512 x 4 + 4) bytes + its 32-byte header, plus an 8-byte slot in the index:
        // 729 x (8 + 32 + 2_101_248) = 1_531_838_952 bytes (1.43 GiB).
        assert_eq!(cells_per_side(25.0, 0.03), 834);
        assert_eq!(cells_per_side(15.0, 0.05), 300);
        let need = dense_bytes(25.0, 0.03, 512);
        assert_eq!(need, 1_531_838_952);
        assert_eq!(dense_bytes(25.0, -1.0, 512), u64::MAX);
        // four episodes at once under a 4 GiB limit: refused with the figure
        let err = check_budget(need, 4, 4 << 30, None).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("6127355808 bytes") && msg.contains("5.71 GiB") && msg.contains("1531838952"), "{msg}");
        assert!(msg.contains("the configured limit"), "{msg}");
        // MemAvailable smaller than the limit is the cap, and says so
        let err = check_budget(need, 1, 64 << 30, Some(1 << 30)).unwrap_err();
        assert!(err.to_string().contains("MemAvailable"), "{err}");
        let ok = check_budget(need, 2, 4 << 30, Some(8 << 30)).unwrap();
        assert_eq!(ok.needed, 2 * need);
        assert_eq!(parse_mem_available("MemTotal: 10 kB\nMemAvailable:    2048 kB\n"), Some(2 << 20));
        assert_eq!(parse_mem_available("MemTotal: 10 kB\n"), None);
        // a fully observed small map reaches its dense figure
        let cfg = GridConfig { size_m: 1.0, resolution: 0.5, dim: 3, rule: UpdateRule::Plain, ..Default::default() };
        assert_eq!(dense_bytes(1.0, 0.5, 3), SLOT_BYTES + tile_bytes(3));
        let mut map = GridMap::new(cfg, [0.0; 3]).unwrap();
        let c = cam(5, 5, FRAC_PI_2);
        let fi = FeatureImage { channels: 3, height: 1, width: 1, data: &[1.0, 0.0, 0.0] };
        map.update(&c, &Pose::new([0.0, 0.0, 0.5], 0.0), &one_pixel(5, 5, 2, 2, 0.25), &fi, &[]).unwrap();
        assert_eq!(map.memory_bytes(), dense_bytes(1.0, 0.5, 3));
    }
}

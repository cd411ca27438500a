//! Cube-map observations: six 90-degree pinhole faces per lattice node, and the exact
//! reprojection of any pinhole view (heading, HFOV, resolution) from them.
//!
//! Every camera here, face or requested view, follows Habitat: x right, y up, looking along -z.
//! A requested ray takes the colour and depth of the face texel it passes through (nearest
//! texel, never blended, so depth edges stay sharp); the face's z-depth is converted to range
//! along the texel's own ray and then to the requested camera's z-depth along the requested ray.

use nalgebra::{Matrix3, Vector3};

pub const FACES: [CubeFace; 6] = [
    CubeFace::Front,
    CubeFace::Left,
    CubeFace::Back,
    CubeFace::Right,
    CubeFace::Up,
    CubeFace::Down,
];

/// Faces relative to the world: `Front` looks along -z (heading 0), `Left` along -x
/// (heading +90 degrees), and so on; `Up` and `Down` keep -z as their image "up"/"down".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CubeFace {
    Front,
    Left,
    Back,
    Right,
    Up,
    Down,
}

impl CubeFace {
    pub fn name(self) -> &'static str {
        match self {
            CubeFace::Front => "front",
            CubeFace::Left => "left",
            CubeFace::Back => "back",
            CubeFace::Right => "right",
            CubeFace::Up => "up",
            CubeFace::Down => "down",
        }
    }

    pub fn index(self) -> usize {
        match self {
            CubeFace::Front => 0,
            CubeFace::Left => 1,
            CubeFace::Back => 2,
            CubeFace::Right => 3,
            CubeFace::Up => 4,
            CubeFace::Down => 5,
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        FACES.into_iter().find(|f| f.name() == name)
    }

    /// Rotation taking face-camera coordinates to world coordinates (exact 0/±1 entries).
    pub fn camera_to_world(self) -> Matrix3<f64> {
        let m = FACE_ROTATIONS[self.index()];
        Matrix3::new(m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2])
    }
}

/// Camera-to-world rotations of the faces, rows first, in `FACES` order: yaw 0, +90, 180, -90
/// degrees, then pitch up (camera -z to world +y, camera +y to world +z) and pitch down.
const FACE_ROTATIONS: [[[f64; 3]; 3]; 6] = [
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]],
    [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
    [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
    [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
];

/// Rotation by `angle` about +y (Habitat yaw).
pub fn yaw(angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Camera-frame ray through the centre of pixel (u, v) of a `width x height` pinhole image with
/// horizontal field of view `hfov` (radians). u grows right, v grows down; the ray has z = -1.
pub fn pixel_ray(u: u32, v: u32, width: u32, height: u32, hfov: f64) -> Vector3<f64> {
    let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
    let x = (u as f64 + 0.5 - width as f64 / 2.0) / f;
    let y = -(v as f64 + 0.5 - height as f64 / 2.0) / f;
    Vector3::new(x, y, -1.0)
}

/// The six faces of one node: RGB (rgb8, row-major) and z-depth in millimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct CubeFaces {
    pub size: u32,
    pub rgb: [Vec<u8>; 6],
    pub depth_mm: [Vec<u16>; 6],
}

/// A face pixel's stored depth: the hit's z-depth `t` in metres as millimetres, rounded, at
/// least 1 (0 means no surface) and at most 65.535 m.
pub fn depth_mm(t: f32) -> u16 {
    (t * 1000.0 + 0.5).clamp(1.0, 65535.0) as u16
}

impl CubeFaces {
    /// The six faces, each rendered by `face` as (rgb8, depth in mm).
    pub fn render(size: u32, face: impl Fn(CubeFace) -> (Vec<u8>, Vec<u16>)) -> Self {
        let mut out = CubeFaces::blank(size);
        for f in FACES {
            let (rgb, depth) = face(f);
            out.rgb[f.index()] = rgb;
            out.depth_mm[f.index()] = depth;
        }
        out
    }

    pub fn blank(size: u32) -> Self {
        let n = (size * size) as usize;
        Self {
            size,
            rgb: std::array::from_fn(|_| vec![0; n * 3]),
            depth_mm: std::array::from_fn(|_| vec![0; n]),
        }
    }

    /// World ray direction through texel (u, v) of `face`.
    pub fn texel_ray(&self, face: CubeFace, u: u32, v: u32) -> Vector3<f64> {
        face.camera_to_world() * pixel_ray(u, v, self.size, self.size, std::f64::consts::FRAC_PI_2)
    }
}

/// A pinhole view taken from a cube map.
#[derive(Debug, Clone, PartialEq)]
pub struct PinholeView {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    /// z-depth in metres along the view's optical axis (0 where nothing was hit).
    pub depth: Vec<f32>,
}

/// Which face a world direction leaves the cube through, and the texel it passes.
pub fn lookup(dir: &Vector3<f64>, size: u32) -> (CubeFace, u32, u32) {
    let (ax, ay, az) = (dir.x.abs(), dir.y.abs(), dir.z.abs());
    let face = if ay >= ax && ay >= az {
        if dir.y > 0.0 { CubeFace::Up } else { CubeFace::Down }
    } else if ax >= az {
        if dir.x > 0.0 { CubeFace::Right } else { CubeFace::Left }
    } else if dir.z > 0.0 {
        CubeFace::Back
    } else {
        CubeFace::Front
    };
    // Into the face's camera frame (transpose of camera-to-world), then onto its image plane.
    let m = &FACE_ROTATIONS[face.index()];
    let col = |j: usize| m[0][j] * dir.x + m[1][j] * dir.y + m[2][j] * dir.z;
    let (cx, cy, cz) = (col(0), col(1), col(2));
    let x = cx / -cz;
    let y = cy / -cz;
    let half = size as f64 / 2.0;
    let u = ((x * half + half).floor() as i64).clamp(0, size as i64 - 1) as u32;
    let v = ((-y * half + half).floor() as i64).clamp(0, size as i64 - 1) as u32;
    (face, u, v)
}

/// Which pixel components a reprojected view needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channels {
    Rgb,
    Depth,
    Both,
}

/// Which cube texel each pixel of a view reads: for pixel i, `face * size^2 + row * size + col`.
/// It depends only on the view's heading and intrinsics and on the cube's face size, never on
/// the node, so serving a view is a gather over the decoded cube (headings repeat: a start
/// heading plus multiples of the turn angle, or the panorama's heading buckets).
struct TexelTable {
    texels: Vec<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct TableKey {
    heading: u64,
    hfov: u64,
    width: u32,
    height: u32,
    cube: u32,
}

/// Bytes of tables kept at most (4 bytes a pixel: 196 KiB for a 224 x 224 view, 256 KiB for a
/// 256 x 256 one); past this the cache starts again, which only costs rebuilding. An episode
/// reads about 24 headings at two view sizes (12 MB), so 64 MiB holds every table of the
/// episodes in flight; a count of 1,024 tables could hold about 230 MB in a long run whose
/// start headings never repeat (a 2,000-episode run's peak RSS fell by 61 MB with this cap).
const TABLE_BYTES: usize = 64 << 20;

fn texel_table(heading: f64, hfov: f64, width: u32, height: u32, size: u32) -> std::sync::Arc<TexelTable> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    // the tables and the bytes they hold
    static TABLES: OnceLock<Mutex<(HashMap<TableKey, Arc<TexelTable>>, usize)>> = OnceLock::new();
    let key = TableKey { heading: heading.to_bits(), hfov: hfov.to_bits(), width, height, cube: size };
    let tables = TABLES.get_or_init(Default::default);
    if let Some(t) = tables.lock().unwrap_or_else(|e| e.into_inner()).0.get(&key) {
        return t.clone();
    }
    // pixel_ray's arithmetic, hoisted: the focal length and the rotation are per view.
    let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
    let (sh, ch) = heading.sin_cos();
    let s = size as usize;
    let mut texels = Vec::with_capacity(width as usize * height as usize);
    for v in 0..height {
        let y = -(v as f64 + 0.5 - height as f64 / 2.0) / f;
        for u in 0..width {
            let x = (u as f64 + 0.5 - width as f64 / 2.0) / f;
            // yaw(heading) * (x, y, -1)
            let dir = Vector3::new(ch * x - sh, y, -sh * x - ch);
            let (face, tu, tv) = lookup(&dir, size);
            texels.push((face.index() * s * s + tv as usize * s + tu as usize) as u32);
        }
    }
    let table = Arc::new(TexelTable { texels });
    let mut guard = tables.lock().unwrap_or_else(|e| e.into_inner());
    let (map, held) = &mut *guard;
    let bytes = 4 * table.texels.len();
    if *held + bytes > TABLE_BYTES {
        map.clear();
        *held = 0;
    }
    if map.insert(key, table.clone()).is_none() {
        *held += bytes;
    }
    table
}

/// |ray| of each pixel of a view (its camera-frame z is -1), and of each face texel, for the
/// depth conversion; neither depends on the heading.
fn ray_norms(width: u32, height: u32, f: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(width as usize * height as usize);
    for v in 0..height {
        let y = -(v as f64 + 0.5 - height as f64 / 2.0) / f;
        for u in 0..width {
            let x = (u as f64 + 0.5 - width as f64 / 2.0) / f;
            out.push((x * x + y * y + 1.0).sqrt());
        }
    }
    out
}

fn texel_norms(size: u32) -> Vec<f64> {
    let s = size as usize;
    let half = size as f64 / 2.0;
    (0..s * s)
        .map(|i| {
            let x = ((i % s) as f64 + 0.5 - half) / half;
            let y = ((i / s) as f64 + 0.5 - half) / half;
            (x * x + y * y + 1.0).sqrt()
        })
        .collect()
}

/// Reproject a pinhole view at `heading` (yaw, radians) and `hfov` from the cube map: a gather
/// through the view's cached [`TexelTable`].
pub fn reproject(cube: &CubeFaces, heading: f64, hfov: f64, width: u32, height: u32, channels: Channels) -> PinholeView {
    let want_rgb = channels != Channels::Depth;
    let want_depth = channels != Channels::Rgb;
    let n = (width * height) as usize;
    let table = texel_table(heading, hfov, width, height, cube.size);
    let s2 = cube.size as usize * cube.size as usize;
    let mut rgb = if want_rgb { vec![0u8; n * 3] } else { Vec::new() };
    let mut depth = if want_depth { vec![0f32; n] } else { Vec::new() };
    if want_rgb {
        for (px, &t) in rgb.chunks_exact_mut(3).zip(&table.texels) {
            let (fi, ti) = (t as usize / s2, t as usize % s2);
            px.copy_from_slice(&cube.rgb[fi][ti * 3..ti * 3 + 3]);
        }
    }
    if want_depth {
        let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
        let (pixel_norm, texel_norm) = norm_tables(width, height, f, cube.size);
        for ((d, &t), &ray_norm) in depth.iter_mut().zip(&table.texels).zip(pixel_norm.iter()) {
            let (fi, ti) = (t as usize / s2, t as usize % s2);
            let z_face = cube.depth_mm[fi][ti] as f64 / 1000.0;
            if z_face > 0.0 {
                // Range along the texel's ray (its camera-frame z is -1), then z-depth along
                // the requested ray (whose camera-frame z is also -1).
                let range = z_face * texel_norm[ti];
                *d = (range / ray_norm) as f32;
            }
        }
    }
    PinholeView { width, height, rgb, depth }
}

/// [`ray_norms`] and [`texel_norms`] of a view size and cube size, built once each.
fn norm_tables(width: u32, height: u32, f: f64, size: u32) -> (std::sync::Arc<Vec<f64>>, std::sync::Arc<Vec<f64>>) {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    type Norms = HashMap<(u32, u32, u64, u32), (Arc<Vec<f64>>, Arc<Vec<f64>>)>;
    static NORMS: OnceLock<Mutex<Norms>> = OnceLock::new();
    let key = (width, height, f.to_bits(), size);
    let mut map = NORMS.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
    // one entry per view size and cube size: a run has a handful
    if map.len() >= 64 {
        map.clear();
    }
    map.entry(key).or_insert_with(|| (Arc::new(ray_norms(width, height, f)), Arc::new(texel_norms(size)))).clone()
}

/// The reprojection without tables: every pixel's texel looked up afresh. Kept for the test
/// that the gather gives the same bytes.
#[cfg(test)]
pub(crate) fn reproject_direct(cube: &CubeFaces, heading: f64, hfov: f64, width: u32, height: u32, channels: Channels) -> PinholeView {
    let want_rgb = channels != Channels::Depth;
    let want_depth = channels != Channels::Rgb;
    let n = (width * height) as usize;
    let mut rgb = if want_rgb { vec![0u8; n * 3] } else { Vec::new() };
    let mut depth = if want_depth { vec![0f32; n] } else { Vec::new() };
    let s = cube.size as usize;
    let texel_norm = if want_depth { texel_norms(cube.size) } else { Vec::new() };
    // pixel_ray's arithmetic, hoisted: the focal length and the rotation are per view.
    let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
    let (sh, ch) = heading.sin_cos();
    for v in 0..height {
        let y = -(v as f64 + 0.5 - height as f64 / 2.0) / f;
        for u in 0..width {
            let x = (u as f64 + 0.5 - width as f64 / 2.0) / f;
            // yaw(heading) * (x, y, -1)
            let dir = Vector3::new(ch * x - sh, y, -sh * x - ch);
            let ray_norm = (x * x + y * y + 1.0).sqrt();
            let (face, tu, tv) = lookup(&dir, cube.size);
            let fi = face.index();
            let ti = tv as usize * s + tu as usize;
            let i = (v * width + u) as usize;
            if want_rgb {
                rgb[i * 3..i * 3 + 3].copy_from_slice(&cube.rgb[fi][ti * 3..ti * 3 + 3]);
            }
            if want_depth {
                let z_face = cube.depth_mm[fi][ti] as f64 / 1000.0;
                if z_face > 0.0 {
                    // Range along the texel's ray (its camera-frame z is -1), then z-depth along
                    // the requested ray (whose camera-frame z is also -1).
                    let range = z_face * texel_norm[ti];
                    depth[i] = (range / ray_norm) as f32;
                }
            }
        }
    }
    PinholeView { width, height, rgb, depth }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn the_gather_gives_the_bytes_of_the_direct_reprojection() {
        // a cube of distinct texels, so any wrong texel shows
        let size = 64u32;
        let mut cube = CubeFaces::blank(size);
        for f in 0..6 {
            for (i, c) in cube.rgb[f].iter_mut().enumerate() {
                *c = (i * 7 + f * 31) as u8;
            }
            for (i, d) in cube.depth_mm[f].iter_mut().enumerate() {
                *d = (500 + i * 3 + f * 101) as u16;
            }
        }
        for (k, heading) in [0.0, 0.3, -1.2, 2.9, std::f64::consts::PI, 15f64.to_radians() * 7.0].into_iter().enumerate() {
            let (w, h) = if k % 2 == 0 { (37, 23) } else { (48, 48) };
            for ch in [Channels::Rgb, Channels::Depth, Channels::Both] {
                let a = reproject(&cube, heading, 79f64.to_radians(), w, h, ch);
                let b = reproject_direct(&cube, heading, 79f64.to_radians(), w, h, ch);
                assert_eq!(a.rgb, b.rgb, "heading {heading} {ch:?}");
                assert_eq!(a.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), b.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), "heading {heading} {ch:?}");
                // a second call reads the cached table
                assert_eq!(reproject(&cube, heading, 79f64.to_radians(), w, h, ch).rgb, a.rgb);
            }
        }
    }

    /// A cube map (depth only) of a wall at z = -dist in front of the cube's centre, each
    /// texel's face-frame z-depth rounded to millimetres as captures store it.
    pub(crate) fn wall_cube(size: u32, dist: f64) -> CubeFaces {
        let mut cube = CubeFaces::blank(size);
        for face in FACES {
            for v in 0..size {
                for u in 0..size {
                    let dir = cube.texel_ray(face, u, v);
                    if dir.z < -1e-9 {
                        let cam = face.camera_to_world().transpose() * (dir * (dist / -dir.z));
                        cube.depth_mm[face.index()][(v * size + u) as usize] = (-cam.z * 1000.0).round() as u16;
                    }
                }
            }
        }
        cube
    }

    #[test]
    fn face_axes_point_where_named() {
        let fwd = Vector3::new(0.0, 0.0, -1.0);
        let expect = [
            (CubeFace::Front, Vector3::new(0.0, 0.0, -1.0)),
            (CubeFace::Left, Vector3::new(-1.0, 0.0, 0.0)),
            (CubeFace::Back, Vector3::new(0.0, 0.0, 1.0)),
            (CubeFace::Right, Vector3::new(1.0, 0.0, 0.0)),
            (CubeFace::Up, Vector3::new(0.0, 1.0, 0.0)),
            (CubeFace::Down, Vector3::new(0.0, -1.0, 0.0)),
        ];
        for (face, axis) in expect {
            assert!((face.camera_to_world() * fwd - axis).norm() < 1e-12, "{face:?}");
        }
    }

    #[test]
    fn lookup_inverts_texel_ray() {
        let cube = CubeFaces::blank(16);
        for face in FACES {
            for (u, v) in [(0, 0), (15, 15), (3, 11), (8, 7)] {
                let dir = cube.texel_ray(face, u, v);
                assert_eq!(lookup(&dir, 16), (face, u, v));
            }
        }
    }

    #[test]
    fn reprojection_at_face_heading_is_identity() {
        let mut cube = CubeFaces::blank(8);
        for (k, px) in cube.rgb[1].chunks_mut(3).enumerate() {
            px[0] = k as u8;
        }
        cube.depth_mm[1].iter_mut().for_each(|d| *d = 2000);
        let view = reproject(&cube, std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2, 8, 8, Channels::Both);
        for k in 0..64 {
            assert_eq!(view.rgb[k * 3], k as u8);
            assert!((view.depth[k] - 2.0).abs() < 1e-6);
        }
    }

    #[test]
    fn depth_of_a_plane_is_converted_per_ray() {
        // A wall 2 m in front (z = -2) seen by all faces that hit it: render it exactly,
        // then a view turned 30 degrees must report the z-depth of that plane along its axis.
        let cube = wall_cube(64, 2.0);
        let h = 30f64.to_radians();
        let view = reproject(&cube, h, 60f64.to_radians(), 32, 32, Channels::Depth);
        for v in 0..32 {
            for u in 0..32 {
                let ray = yaw(h) * pixel_ray(u, v, 32, 32, 60f64.to_radians());
                let t = 2.0 / -ray.z;
                let truth = t; // camera-frame z of the ray is -1, so z-depth = t
                let got = view.depth[(v * 32 + u) as usize] as f64;
                // Nearest-texel error: bounded by the texel's angular size at this range.
                assert!((got - truth).abs() / truth < 0.05, "({u},{v}) {got} vs {truth}");
            }
        }
    }
}

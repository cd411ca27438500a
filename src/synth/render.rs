//! Raycast renderer of a `SceneLayout`: floor, ceiling, wall boxes and furniture boxes, traced
//! through a uniform x-z grid with a 2-D DDA.
//!
//! Rays are traced with the camera-frame direction scaled to z = -1, so the ray parameter at a
//! hit is the camera's z-depth directly. Colours are pure functions of the hit (class colour,
//! a texture hashed from the hit point, fixed Lambert shading), never of random state, so a
//! render is bit-identical however rayon splits the rows.

use super::layout::{RoomKind, SceneLayout};
use crate::format::cubemap::{depth_mm, pixel_ray, yaw, CubeFace, CubeFaces, PinholeView};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tex {
    Plain,
    Wood,
    Fabric,
    Foliage,
    Picture,
    /// Lamp shades: lit from inside, no Lambert falloff.
    Glow,
}

#[derive(Debug, Clone, Copy)]
struct Material {
    rgb: [f32; 3],
    tex: Tex,
    /// Walls take their colour from the room they face.
    wall: bool,
    seed: u32,
    /// Longest axis of the box (wood grain runs along it).
    grain: u8,
}

#[derive(Debug, Clone, Copy)]
struct RoomPaint {
    min: [f32; 2],
    max: [f32; 2],
    floor: [f32; 3],
    wall: [f32; 3],
    tiles: bool,
    /// Index into `RoomKind::ALL` (training labels).
    kind: u8,
}

/// What one ray sees, as training labels (`vln train-data views`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelLabel {
    /// 0 floor, wall, ceiling or doorway; 1 + i the object class `CLASSES[i]`; 255 nothing.
    pub class: u8,
    /// 1 + i the object colour `PALETTE[i]`; 0 where no object is seen.
    pub colour: u8,
    /// Index into `RoomKind::ALL` of the room the seen point lies in; 255 outside every room.
    pub room: u8,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: [f32; 6],
    first: u32,
    count: u32,
}

const NONE: u32 = u32::MAX;
const FLOOR: u32 = u32::MAX - 1;
const CEILING: u32 = u32::MAX - 2;

#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f32,
    id: u32,
    axis: u8,
    /// The surface normal points along +axis.
    positive: bool,
}

const NO_HIT: Hit = Hit { t: f32::INFINITY, id: NONE, axis: 0, positive: false };

const DOORWAY_FLOOR: [f32; 3] = [0.62, 0.58, 0.52];
const REVEAL_WALL: [f32; 3] = [0.86, 0.86, 0.83];
const CEILING_RGB: [f32; 3] = [0.95, 0.95, 0.93];
const POT_RGB: [f32; 3] = [0.62, 0.34, 0.20];
const AMBIENT: f32 = 0.55;

/// A layout prepared for rendering (boxes in f32, the x-z grid). Build once per scene.
pub struct RenderScene {
    boxes: Vec<[f32; 6]>,
    mats: Vec<Material>,
    /// Walls and objects: bounds, then their boxes `first..first + count` (tested only when the
    /// bounds are hit, which spares chairs and tables most of their legs).
    nodes: Vec<Node>,
    rooms: Vec<RoomPaint>,
    /// (class, colour) label of each box, as `PixelLabel` codes them.
    labels: Vec<(u8, u8)>,
    floor_y: f32,
    ceil_y: f32,
    bmin: [f32; 2],
    bmax: [f32; 2],
    g0: [f32; 2],
    cell: f32,
    nx: i32,
    nz: i32,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    /// Lambert shade per face normal: index 2 * axis + (normal positive).
    shade: [f32; 6],
}

fn class_tex(class: &str) -> Tex {
    match class {
        "bed" | "pillow" | "sofa" | "armchair" => Tex::Fabric,
        "wardrobe" | "nightstand" | "coffee table" | "tv stand" | "dining table" | "desk" | "bookshelf" | "cabinet" | "chair" | "counter" => Tex::Wood,
        "plant" => Tex::Foliage,
        "picture" => Tex::Picture,
        "lamp" => Tex::Glow,
        _ => Tex::Plain,
    }
}

impl RenderScene {
    pub fn new(layout: &SceneLayout) -> Self {
        let mut boxes = Vec::new();
        let mut mats = Vec::new();
        let to_f32 = |b: &super::layout::Aabb| {
            [b.min[0] as f32, b.min[1] as f32, b.min[2] as f32, b.max[0] as f32, b.max[1] as f32, b.max[2] as f32]
        };
        let grain = |b: &[f32; 6]| {
            let e = [b[3] - b[0], b[4] - b[1], b[5] - b[2]];
            if e[0] >= e[1] && e[0] >= e[2] { 0 } else if e[1] >= e[2] { 1 } else { 2 }
        };
        let mut nodes = Vec::new();
        let mut labels = Vec::new();
        for w in &layout.walls {
            let b = to_f32(w);
            nodes.push(Node { bounds: b, first: boxes.len() as u32, count: 1 });
            mats.push(Material { rgb: REVEAL_WALL, tex: Tex::Plain, wall: true, seed: 0, grain: grain(&b) });
            boxes.push(b);
            labels.push((0, 0));
        }
        for o in &layout.objects {
            let tex = class_tex(&o.class);
            let class = super::generate::CLASSES.iter().position(|c| *c == o.class).map_or(0, |i| i as u8 + 1);
            let colour = super::generate::PALETTE.iter().position(|(n, _)| *n == o.colour.name).map_or(0, |i| i as u8 + 1);
            let n = o.parts.len();
            if n == 0 {
                continue;
            }
            nodes.push(Node { bounds: to_f32(&o.bounds()), first: boxes.len() as u32, count: n as u32 });
            for (k, p) in o.parts.iter().enumerate() {
                let b = to_f32(p);
                // Plants stand in a terracotta pot; a lamp glows only in its shade.
                let (rgb, tex) = match tex {
                    Tex::Foliage if k == 0 => (POT_RGB, Tex::Plain),
                    Tex::Glow if k + 1 < n => (o.colour.rgb, Tex::Plain),
                    _ => (o.colour.rgb, tex),
                };
                let seed = (o.id as u32).wrapping_mul(0x9e37_79b9) ^ (k as u32).wrapping_mul(0x85eb_ca6b);
                mats.push(Material { rgb, tex, wall: false, seed, grain: grain(&b) });
                boxes.push(b);
                labels.push((class, colour));
            }
        }
        let rooms = layout
            .rooms
            .iter()
            .map(|r| RoomPaint {
                min: [r.min[0] as f32, r.min[1] as f32],
                max: [r.max[0] as f32, r.max[1] as f32],
                floor: r.floor_rgb,
                wall: r.wall_rgb,
                tiles: matches!(r.kind, RoomKind::Kitchen | RoomKind::Bathroom),
                kind: RoomKind::ALL.iter().position(|k| *k == r.kind).unwrap_or(0) as u8,
            })
            .collect();

        // Grid over the bounds and every box (so nothing sticks out of it).
        let cell = 0.75f32;
        let mut lo = [layout.bounds_min[0] as f32, layout.bounds_min[1] as f32];
        let mut hi = [layout.bounds_max[0] as f32, layout.bounds_max[1] as f32];
        for b in &boxes {
            lo = [lo[0].min(b[0]), lo[1].min(b[2])];
            hi = [hi[0].max(b[3]), hi[1].max(b[5])];
        }
        let g0 = [lo[0] - 0.01, lo[1] - 0.01];
        let nx = (((hi[0] + 0.01 - g0[0]) / cell).ceil().max(1.0) as i32).min(4096);
        let nz = (((hi[1] + 0.01 - g0[1]) / cell).ceil().max(1.0) as i32).min(4096);
        let cell_of = |v: f32, g: f32, n: i32| (((v - g) / cell).floor() as i32).clamp(0, n - 1);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); (nx * nz) as usize];
        for (i, node) in nodes.iter().enumerate() {
            let b = &node.bounds;
            for iz in cell_of(b[2], g0[1], nz)..=cell_of(b[5], g0[1], nz) {
                for ix in cell_of(b[0], g0[0], nx)..=cell_of(b[3], g0[0], nx) {
                    lists[(iz * nx + ix) as usize].push(i as u32);
                }
            }
        }
        let mut cell_start = Vec::with_capacity(lists.len() + 1);
        let mut cell_items = Vec::new();
        for l in &lists {
            cell_start.push(cell_items.len() as u32);
            cell_items.extend_from_slice(l);
        }
        cell_start.push(cell_items.len() as u32);

        let light = {
            let l = [0.45f32, 0.75, 0.5];
            let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            [l[0] / n, l[1] / n, l[2] / n]
        };
        let mut shade = [0.0; 6];
        for axis in 0..3 {
            shade[2 * axis] = AMBIENT + (1.0 - AMBIENT) * (-light[axis]).max(0.0);
            shade[2 * axis + 1] = AMBIENT + (1.0 - AMBIENT) * light[axis].max(0.0);
        }

        Self {
            boxes,
            mats,
            nodes,
            rooms,
            labels,
            floor_y: layout.floor_y as f32,
            ceil_y: (layout.floor_y + layout.ceiling_height) as f32,
            bmin: [layout.bounds_min[0] as f32, layout.bounds_min[1] as f32],
            bmax: [layout.bounds_max[0] as f32, layout.bounds_max[1] as f32],
            g0,
            cell,
            nx,
            nz,
            cell_start,
            cell_items,
            shade,
        }
    }

    /// Nearest hit along o + t d, t > 0.
    #[inline]
    fn trace(&self, o: [f32; 3], d: [f32; 3]) -> Hit {
        let d = d.map(|c| if c.abs() < 1e-12 { 1e-12 } else { c });
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best = NO_HIT;

        // Floor or ceiling, within the apartment's bounds.
        let (plane, id) = if d[1] < 0.0 { (self.floor_y, FLOOR) } else { (self.ceil_y, CEILING) };
        let tp = (plane - o[1]) * inv[1];
        if tp > 0.0 {
            let (x, z) = (o[0] + d[0] * tp, o[2] + d[2] * tp);
            if x >= self.bmin[0] && x <= self.bmax[0] && z >= self.bmin[1] && z <= self.bmax[1] {
                best = Hit { t: tp, id, axis: 1, positive: d[1] < 0.0 };
            }
        }

        // Clip to the grid's x-z rectangle.
        let mut t0 = 0.0f32;
        let mut t1 = best.t;
        let g1 = [self.g0[0] + self.nx as f32 * self.cell, self.g0[1] + self.nz as f32 * self.cell];
        for (k, lo, hi) in [(0usize, self.g0[0], g1[0]), (2, self.g0[1], g1[1])] {
            let a = (lo - o[k]) * inv[k];
            let b = (hi - o[k]) * inv[k];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 > t1 {
            return best;
        }

        let cell = self.cell;
        let px = o[0] + d[0] * t0;
        let pz = o[2] + d[2] * t0;
        let mut ix = (ifloor((px - self.g0[0]) / cell)).clamp(0, self.nx - 1);
        let mut iz = (ifloor((pz - self.g0[1]) / cell)).clamp(0, self.nz - 1);
        let (sx, sz) = (if d[0] > 0.0 { 1 } else { -1 }, if d[2] > 0.0 { 1 } else { -1 });
        let next_x = |ix: i32| (self.g0[0] + (ix + (sx > 0) as i32) as f32 * cell - o[0]) * inv[0];
        let next_z = |iz: i32| (self.g0[1] + (iz + (sz > 0) as i32) as f32 * cell - o[2]) * inv[2];
        let mut tnx = next_x(ix);
        let mut tnz = next_z(iz);
        let (dtx, dtz) = (cell * inv[0].abs(), cell * inv[2].abs());
        loop {
            let c = (iz * self.nx + ix) as usize;
            let (s, e) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
            for &ni in &self.cell_items[s..e] {
                let node = &self.nodes[ni as usize];
                if node.count == 1 {
                    Self::hit_box(&node.bounds, node.first, o, d, inv, &mut best);
                } else {
                    let b = &node.bounds;
                    let (ax, bx) = ((b[0] - o[0]) * inv[0], (b[3] - o[0]) * inv[0]);
                    let (ay, by) = ((b[1] - o[1]) * inv[1], (b[4] - o[1]) * inv[1]);
                    let (az, bz) = ((b[2] - o[2]) * inv[2], (b[5] - o[2]) * inv[2]);
                    let tn = ax.min(bx).max(ay.min(by)).max(az.min(bz));
                    let tf = ax.max(bx).min(ay.max(by)).min(az.max(bz));
                    if tn <= tf && tf > 0.0 && tn < best.t {
                        for k in node.first..node.first + node.count {
                            Self::hit_box(&self.boxes[k as usize], k, o, d, inv, &mut best);
                        }
                    }
                }
            }
            let texit = tnx.min(tnz);
            if best.t <= texit || texit >= t1 {
                break;
            }
            if tnx < tnz {
                ix += sx;
                if ix < 0 || ix >= self.nx {
                    break;
                }
                tnx += dtx;
            } else {
                iz += sz;
                if iz < 0 || iz >= self.nz {
                    break;
                }
                tnz += dtz;
            }
        }
        best
    }

    #[inline(always)]
    fn hit_box(b: &[f32; 6], id: u32, o: [f32; 3], d: [f32; 3], inv: [f32; 3], best: &mut Hit) {
        let (ax, bx) = ((b[0] - o[0]) * inv[0], (b[3] - o[0]) * inv[0]);
        let (ay, by) = ((b[1] - o[1]) * inv[1], (b[4] - o[1]) * inv[1]);
        let (az, bz) = ((b[2] - o[2]) * inv[2], (b[5] - o[2]) * inv[2]);
        let (nx, ny, nz) = (ax.min(bx), ay.min(by), az.min(bz));
        let tn = nx.max(ny).max(nz);
        let tf = ax.max(bx).min(ay.max(by)).min(az.max(bz));
        if tn <= tf && tn > 0.0 && tn < best.t {
            let axis = if tn == nx { 0 } else if tn == ny { 1 } else { 2 };
            *best = Hit { t: tn, id, axis, positive: d[axis as usize] < 0.0 };
        }
    }

    fn room_at(&self, x: f32, z: f32) -> Option<&RoomPaint> {
        self.rooms.iter().find(|r| x >= r.min[0] && x <= r.max[0] && z >= r.min[1] && z <= r.max[1])
    }

    /// Colour of a hit.
    fn shade_hit(&self, o: [f32; 3], d: [f32; 3], h: &Hit) -> [u8; 3] {
        let p = [o[0] + d[0] * h.t, o[1] + d[1] * h.t, o[2] + d[2] * h.t];
        self.surface_rgb(h.id, h.axis as usize, h.positive, p)
    }

    /// Colour of the point `p` on surface `id` (a box, `FLOOR` or `CEILING`) seen on its side
    /// facing +axis (`positive`) or -axis: a pure function of the point, which is what lets
    /// `patches` bake the renderer's colours into a mesh.
    fn surface_rgb(&self, id: u32, axis: usize, positive: bool, p: [f32; 3]) -> [u8; 3] {
        let mut light = self.shade[2 * axis + positive as usize];
        let (rgb, f) = match id {
            FLOOR => match self.room_at(p[0], p[2]) {
                Some(r) if r.tiles => {
                    // 50 cm checker tiles.
                    let k = ifloor(p[0] * 2.0) + ifloor(p[2] * 2.0);
                    (r.floor, if k & 1 == 0 { 1.0 } else { 0.86 })
                }
                Some(r) => {
                    // Planks 25 cm wide running along z, staggered ends, each its own shade.
                    let plank = ifloor(p[0] * 4.0);
                    let seg = ifloor(p[2] / 1.5 + 0.5 * (plank & 1) as f32);
                    (r.floor, 0.86 + 0.14 * hash(plank, seg, 0, 17))
                }
                None => (DOORWAY_FLOOR, 1.0),
            },
            CEILING => (CEILING_RGB, 1.0),
            id => {
                let m = &self.mats[id as usize];
                if m.wall {
                    // The room on the side the wall faces; a skirting board along the floor.
                    let sign = if positive { 1.0 } else { -1.0 };
                    let mut q = [p[0], p[2]];
                    match axis {
                        0 => q[0] += 0.06 * sign,
                        2 => q[1] += 0.06 * sign,
                        _ => {}
                    }
                    let rgb = self.room_at(q[0], q[1]).map_or(m.rgb, |r| r.wall);
                    (rgb, if p[1] - self.floor_y < 0.1 { 0.72 } else { 1.0 })
                } else {
                    let b = &self.boxes[id as usize];
                    let (u, v) = match axis {
                        0 => (1, 2),
                        1 => (0, 2),
                        _ => (0, 1),
                    };
                    match m.tex {
                        Tex::Plain => (m.rgb, 1.0),
                        Tex::Wood => {
                            // Stripes across the grain.
                            let c = [0usize, 1, 2].into_iter().find(|&k| k != axis && k != m.grain as usize).unwrap_or(u);
                            (m.rgb, 0.88 + 0.12 * hash(ifloor(p[c] * 5.0), 0, 0, m.seed))
                        }
                        // Quilted 30 cm patches: coarse enough to survive nearest-texel reprojection.
                        Tex::Fabric => (m.rgb, 0.92 + 0.08 * hash(ifloor(p[u] * 3.3), ifloor(p[v] * 3.3), 0, m.seed)),
                        Tex::Foliage => {
                            let g = hash(ifloor(p[0] * 8.0), ifloor(p[1] * 8.0), ifloor(p[2] * 8.0), m.seed);
                            (m.rgb, 0.7 + 0.35 * g)
                        }
                        Tex::Picture => {
                            let edge = (p[u] - b[u]).min(b[u + 3] - p[u]).min(p[v] - b[v]).min(b[v + 3] - p[v]);
                            if edge < 0.04 {
                                ([0.25, 0.17, 0.10], 1.0)
                            } else {
                                (m.rgb, 1.0)
                            }
                        }
                        Tex::Glow => {
                            light = 1.0;
                            (m.rgb, 1.0)
                        }
                    }
                }
            }
        };
        let k = f * light;
        [to_u8(rgb[0] * k), to_u8(rgb[1] * k), to_u8(rgb[2] * k)]
    }

    /// The scene as flat-coloured axis-aligned rectangles: every face of every box, the floor
    /// and the ceiling, each cut wherever a texture, a room or the skirting board changes its
    /// colour, and each coloured by `surface_rgb` at its centre. A ray caster that returns a
    /// rectangle's colour then reproduces this renderer's pixels (lighting included).
    pub fn patches(&self) -> Vec<Patch> {
        let mut out = Vec::new();
        let (bmin, bmax) = (self.bmin, self.bmax);
        let mut room_x: Vec<f32> = self.rooms.iter().flat_map(|r| [r.min[0], r.max[0]]).collect();
        let mut room_z: Vec<f32> = self.rooms.iter().flat_map(|r| [r.min[1], r.max[1]]).collect();
        // Planks are 0.25 m wide with ends every 0.75 m (staggered 1.5 m), tiles 0.5 m.
        room_x.extend(multiples(bmin[0], bmax[0], 0.25));
        room_z.extend(multiples(bmin[1], bmax[1], 0.25));
        self.push_patches(&mut out, FLOOR, 1, true, self.floor_y, [bmin[0], bmin[1]], [bmax[0], bmax[1]], room_x, room_z);
        self.push_patches(&mut out, CEILING, 1, false, self.ceil_y, [bmin[0], bmin[1]], [bmax[0], bmax[1]], vec![], vec![]);
        for (id, b) in self.boxes.iter().enumerate() {
            let m = &self.mats[id];
            for axis in 0..3 {
                let (u, v) = face_axes(axis);
                let mut cuts = [Vec::new(), Vec::new()];
                for (k, a) in [u, v].into_iter().enumerate() {
                    let (lo, hi) = (b[a], b[a + 3]);
                    let c = &mut cuts[k];
                    if m.wall {
                        c.extend(self.rooms.iter().flat_map(|r| match a {
                            0 => [r.min[0], r.max[0]],
                            2 => [r.min[1], r.max[1]],
                            _ => [self.floor_y + 0.1, self.floor_y + 0.1],
                        }));
                        continue;
                    }
                    match m.tex {
                        Tex::Wood => {
                            let stripe = [0usize, 1, 2].into_iter().find(|&k| k != axis && k != m.grain as usize).unwrap_or(u);
                            if a == stripe {
                                c.extend(multiples(lo, hi, 0.2));
                            }
                        }
                        Tex::Fabric => c.extend(multiples(lo, hi, 1.0 / 3.3)),
                        Tex::Foliage => c.extend(multiples(lo, hi, 0.125)),
                        Tex::Picture => c.extend([lo + 0.04, hi - 0.04]),
                        Tex::Plain | Tex::Glow => {}
                    }
                }
                let [cu, cv] = cuts;
                for (positive, plane) in [(false, b[axis]), (true, b[axis + 3])] {
                    self.push_patches(&mut out, id as u32, axis, positive, plane, [b[u], b[v]], [b[u + 3], b[v + 3]], cu.clone(), cv.clone());
                }
            }
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn push_patches(&self, out: &mut Vec<Patch>, id: u32, axis: usize, positive: bool, plane: f32, lo: [f32; 2], hi: [f32; 2], cu: Vec<f32>, cv: Vec<f32>) {
        let edges = |lo: f32, hi: f32, mut c: Vec<f32>| {
            c.retain(|x| *x > lo && *x < hi);
            c.push(lo);
            c.push(hi);
            c.sort_by(f32::total_cmp);
            c.dedup_by(|a, b| (*a - *b).abs() < 1e-5);
            c
        };
        let (eu, ev) = (edges(lo[0], hi[0], cu), edges(lo[1], hi[1], cv));
        let (u, v) = face_axes(axis);
        for wv in ev.windows(2) {
            for wu in eu.windows(2) {
                let mut p = [0.0f32; 3];
                p[axis] = plane;
                p[u] = 0.5 * (wu[0] + wu[1]);
                p[v] = 0.5 * (wv[0] + wv[1]);
                let rgb = self.surface_rgb(id, axis, positive, p);
                out.push(Patch { axis, positive, plane, lo: [wu[0], wv[0]], hi: [wu[1], wv[1]], rgb });
            }
        }
    }

    fn render_rays(&self, eye: [f32; 3], rot: &Matrix3<f64>, ray: impl Fn(u32) -> Vector3<f64>, n: u32, rgb: &mut [u8], depth: &mut dyn FnMut(usize, Option<f32>)) {
        for u in 0..n {
            let r = rot * ray(u);
            let d = [r.x as f32, r.y as f32, r.z as f32];
            let h = self.trace(eye, d);
            let i = u as usize;
            if h.id == NONE {
                rgb[i * 3..i * 3 + 3].fill(0);
                depth(i, None);
            } else {
                rgb[i * 3..i * 3 + 3].copy_from_slice(&self.shade_hit(eye, d, &h));
                depth(i, Some(h.t));
            }
        }
    }

    /// Labels of a pinhole view (Habitat camera at `heading`, horizontal FOV `hfov` radians):
    /// one `PixelLabel` per pixel centre, row-major.
    pub fn label_pinhole(&self, eye: [f64; 3], heading: f64, hfov: f64, width: u32, height: u32) -> Vec<PixelLabel> {
        let rot = yaw(heading);
        let e = eye.map(|c| c as f32);
        let mut out = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height {
            for u in 0..width {
                let r = rot * pixel_ray(u, v, width, height, hfov);
                let d = [r.x as f32, r.y as f32, r.z as f32];
                let h = self.trace(e, d);
                let p = [e[0] + d[0] * h.t, e[2] + d[2] * h.t];
                let room = |x: f32, z: f32| self.room_at(x, z).map_or(255, |r| r.kind);
                out.push(match h.id {
                    NONE => PixelLabel { class: 255, colour: 0, room: 255 },
                    FLOOR | CEILING => PixelLabel { class: 0, colour: 0, room: room(p[0], p[1]) },
                    id => {
                        let (class, colour) = self.labels[id as usize];
                        // A wall belongs to the room on the side it is seen from.
                        let back = if class == 0 { 0.06 } else { 0.0 };
                        PixelLabel { class, colour, room: room(p[0] - d[0] * back, p[1] - d[2] * back) }
                    }
                });
            }
        }
        out
    }

    /// One cube face: RGB and z-depth in millimetres (0 where nothing is hit).
    pub fn render_face(&self, eye: [f64; 3], face: CubeFace, size: u32) -> (Vec<u8>, Vec<u16>) {
        let n = (size as usize) * (size as usize);
        let mut rgb = vec![0u8; n * 3];
        let mut depth = vec![0u16; n];
        if size == 0 {
            return (rgb, depth);
        }
        let rot = face.camera_to_world();
        let e = eye.map(|c| c as f32);
        rgb.par_chunks_mut(size as usize * 3).zip(depth.par_chunks_mut(size as usize)).enumerate().for_each(|(v, (rrow, drow))| {
            let v = v as u32;
            self.render_rays(e, &rot, |u| pixel_ray(u, v, size, size, std::f64::consts::FRAC_PI_2), size, rrow, &mut |i, t| {
                drow[i] = t.map_or(0, depth_mm);
            });
        });
        (rgb, depth)
    }

    pub fn render_cube(&self, eye: [f64; 3], size: u32) -> CubeFaces {
        CubeFaces::render(size, |face| self.render_face(eye, face, size))
    }

    pub fn render_pinhole(&self, eye: [f64; 3], heading: f64, hfov: f64, width: u32, height: u32) -> PinholeView {
        let n = width as usize * height as usize;
        let mut rgb = vec![0u8; n * 3];
        let mut depth = vec![0f32; n];
        if width == 0 || height == 0 {
            return PinholeView { width, height, rgb, depth };
        }
        let rot = yaw(heading);
        let e = eye.map(|c| c as f32);
        rgb.par_chunks_mut(width as usize * 3).zip(depth.par_chunks_mut(width as usize)).enumerate().for_each(|(v, (rrow, drow))| {
            let v = v as u32;
            self.render_rays(e, &rot, |u| pixel_ray(u, v, width, height, hfov), width, rrow, &mut |i, t| {
                drow[i] = t.unwrap_or(0.0);
            });
        });
        PinholeView { width, height, rgb, depth }
    }
}

/// A flat-coloured rectangle of the scene on the plane `axis = plane`, facing +axis when
/// `positive`; `lo`/`hi` are its corners on the two other axes in increasing order (x, y, z
/// less `axis`). `rgb` is what the renderer draws there, lighting included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    pub axis: usize,
    pub positive: bool,
    pub plane: f32,
    pub lo: [f32; 2],
    pub hi: [f32; 2],
    pub rgb: [u8; 3],
}

/// The two in-plane axes of a face whose normal is `axis`, as the textures index them.
pub fn face_axes(axis: usize) -> (usize, usize) {
    match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// Multiples of `step` strictly inside (lo, hi).
fn multiples(lo: f32, hi: f32, step: f32) -> Vec<f32> {
    let (a, b) = ((lo / step).floor() as i64, (hi / step).ceil() as i64);
    (a..=b).map(|k| k as f32 * step).filter(|x| *x > lo && *x < hi).collect()
}

// Rounding and flooring by hand: without SSE4.1 `round`/`floor` are libm calls in the hot loop.
fn to_u8(c: f32) -> u8 {
    (c * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

#[inline]
fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

/// Integer hash to [0, 1): textures depend on where a ray lands, nothing else.
fn hash(a: i32, b: i32, c: i32, seed: u32) -> f32 {
    let mut h = (a as u32).wrapping_mul(0x8da6_b343) ^ (b as u32).wrapping_mul(0xd816_3841) ^ (c as u32).wrapping_mul(0xcb1a_b31f) ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    (h >> 8) as f32 / 16_777_216.0
}

/// Render the six cube faces seen from `eye` (world metres), `size` x `size` each.
pub fn render_cube(layout: &SceneLayout, eye: [f64; 3], size: u32) -> CubeFaces {
    RenderScene::new(layout).render_cube(eye, size)
}

/// A pinhole view (Habitat camera at `heading`, horizontal FOV `hfov` radians); depth is z-depth
/// in metres.
pub fn render_pinhole(layout: &SceneLayout, eye: [f64; 3], heading: f64, hfov: f64, width: u32, height: u32) -> PinholeView {
    RenderScene::new(layout).render_pinhole(eye, heading, hfov, width, height)
}

/// Rays per second of the renderer on one thread: `count` cube maps of `size` px faces at
/// lattice nodes of a generated apartment, best of three (`vln bench render`).
pub fn bench_rays(count: usize, size: u32) -> (usize, f64, f64) {
    use super::generate::{generate_layout, GenerateOptions};
    use super::rasterize;
    let layout = generate_layout("bench", 1, &GenerateOptions::default());
    let map = rasterize::navmap(&layout, 0.05, 0.18);
    let nodes = rasterize::lattice(&map, 0.5);
    let scene = RenderScene::new(&layout);
    let count = nodes.len().min(count.max(1));
    let mut secs = f64::INFINITY;
    for _ in 0..3 {
        let start = std::time::Instant::now();
        let mut checksum = 0u64;
        for p in nodes.iter().step_by((nodes.len() / count).max(1)).take(count) {
            let cube = scene.render_cube([p[0], p[1] + 1.25, p[2]], size);
            checksum = checksum.wrapping_add(cube.depth_mm[0][0] as u64);
        }
        std::hint::black_box(checksum);
        secs = secs.min(start.elapsed().as_secs_f64());
    }
    let rays = count as f64 * 6.0 * (size as f64) * (size as f64);
    (count, secs, rays / secs / 1e6)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::cubemap::{reproject, Channels, FACES};
    use crate::synth::generate::{generate_layout, GenerateOptions};
    use crate::synth::layout::{Aabb, Room};
    use crate::synth::rasterize;

    /// One empty 4 m x 3 m room, walls 0.1 m thick, interior [0, 4] x [0, 3].
    fn box_room() -> SceneLayout {
        let (h, t) = (2.7, 0.1);
        let wall = |min: [f64; 3], max: [f64; 3]| Aabb { min, max };
        SceneLayout {
            scene_id: "box".into(),
            seed: 0,
            floor_y: 0.0,
            ceiling_height: h,
            bounds_min: [-t, -t],
            bounds_max: [4.0 + t, 3.0 + t],
            rooms: vec![Room { id: 0, kind: RoomKind::LivingRoom, min: [0.0, 0.0], max: [4.0, 3.0], floor_rgb: [0.5, 0.4, 0.3], wall_rgb: [0.9, 0.9, 0.9] }],
            doors: vec![],
            walls: vec![
                wall([-t, 0.0, -t], [4.0 + t, h, 0.0]),
                wall([-t, 0.0, 3.0], [4.0 + t, h, 3.0 + t]),
                wall([-t, 0.0, 0.0], [0.0, h, 3.0]),
                wall([4.0, 0.0, 0.0], [4.0 + t, h, 3.0]),
            ],
            objects: vec![],
        }
    }

    #[test]
    fn depth_of_box_room_is_analytic_z_depth() {
        let layout = box_room();
        let eye = [1.3, 1.25, 1.1];
        let size = 32;
        let cube = render_cube(&layout, eye, size);
        for face in FACES {
            let rot = face.camera_to_world();
            for v in 0..size {
                for u in 0..size {
                    let d = rot * pixel_ray(u, v, size, size, std::f64::consts::FRAC_PI_2);
                    // Ray parameter to each bounding plane; the nearest positive one is the z-depth.
                    let mut t = f64::INFINITY;
                    for (k, lo, hi) in [(0, 0.0, 4.0), (1, 0.0, 2.7), (2, 0.0, 3.0)] {
                        let plane = if d[k] > 0.0 { hi } else { lo };
                        t = t.min((plane - eye[k]) / d[k]);
                    }
                    let got = cube.depth_mm[face.index()][(v * size + u) as usize];
                    assert!((got as f64 - t * 1000.0).abs() <= 1.0, "{face:?} ({u},{v}) {got} vs {}", t * 1000.0);
                }
            }
        }
        // The front wall at z = 0 seen straight ahead: z-depth 1.1 m at every pixel that hits it.
        let front = &cube.depth_mm[CubeFace::Front.index()];
        assert_eq!(front[(size / 2 * size + size / 2) as usize], 1100);
    }

    fn living_room_eye(layout: &SceneLayout) -> [f64; 3] {
        let map = rasterize::navmap(layout, 0.05, 0.18);
        let room = layout.rooms.iter().find(|r| r.kind == RoomKind::LivingRoom).unwrap();
        let c = [(room.min[0] + room.max[0]) / 2.0, (room.min[1] + room.max[1]) / 2.0];
        let p = map.nearest_free(c[0], c[1], 5.0).unwrap();
        [p[0], 1.25, p[1]]
    }

    #[test]
    fn renders_are_deterministic() {
        let o = GenerateOptions::default();
        let layout = generate_layout("r", 5, &o);
        let eye = living_room_eye(&layout);
        let a = render_cube(&layout, eye, 48);
        let b = render_cube(&generate_layout("r", 5, &o), eye, 48);
        assert_eq!(a, b);
        // Same bytes on a single thread.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let c = pool.install(|| render_cube(&layout, eye, 48));
        assert_eq!(a, c);
        assert!(a.depth_mm.iter().all(|f| f.iter().all(|&d| d > 0)), "a closed apartment: every ray hits");
    }

    /// Nearest-texel reprojection of a 128 px cube against direct rays: equal colour and depth
    /// except along edges. Vertical edges stay vertical in both cameras, so a whole column can
    /// flip at once; hence the pooled 95 % per scene and a looser bound per view.
    #[test]
    fn reprojected_cube_matches_direct_pinhole() {
        for seed in [3u64, 11, 0, 1, 2, 4, 5, 6] {
            let layout = generate_layout("r", seed, &GenerateOptions::default());
            let eye = living_room_eye(&layout);
            let scene = RenderScene::new(&layout);
            let cube = scene.render_cube(eye, 128);
            let (mut rgb_eq, mut depth_ok, mut total) = (0, 0, 0);
            for hfov_deg in [90.0f64, 63.0] {
                for heading_deg in [15.0f64, 30.0, -100.0] {
                    let (h, f) = (heading_deg.to_radians(), hfov_deg.to_radians());
                    let (w, ht) = (64, 48);
                    let direct = scene.render_pinhole(eye, h, f, w, ht);
                    let re = reproject(&cube, h, f, w, ht, Channels::Both);
                    let n = (w * ht) as usize;
                    let r = (0..n).filter(|&i| direct.rgb[i * 3..i * 3 + 3] == re.rgb[i * 3..i * 3 + 3]).count();
                    let d = (0..n).filter(|&i| direct.depth[i] > 0.0 && (direct.depth[i] - re.depth[i]).abs() <= 0.02 * direct.depth[i]).count();
                    let (fr, fd) = (r as f64 / n as f64, d as f64 / n as f64);
                    assert!(fr >= 0.9 && fd >= 0.9, "seed {seed} hfov {hfov_deg} heading {heading_deg}: rgb {fr:.3} depth {fd:.3}");
                    (rgb_eq, depth_ok, total) = (rgb_eq + r, depth_ok + d, total + n);
                }
            }
            let (fr, fd) = (rgb_eq as f64 / total as f64, depth_ok as f64 / total as f64);
            assert!(fr >= 0.95 && fd >= 0.95, "seed {seed}: rgb {fr:.3} depth {fd:.3}");
        }
    }

    #[test]
    fn classes_are_visually_distinct() {
        // Looking at the floor and a wall gives different colours; objects take their class colour.
        let layout = generate_layout("r", 3, &GenerateOptions::default());
        let eye = living_room_eye(&layout);
        let cube = render_cube(&layout, eye, 64);
        let mut colours: Vec<[u8; 3]> = cube.rgb.iter().flat_map(|f| f.chunks(3).map(|c| [c[0], c[1], c[2]])).collect();
        colours.sort();
        colours.dedup();
        assert!(colours.len() > 50, "{} distinct colours", colours.len());
    }
}

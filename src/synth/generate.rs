//! Procedural apartments: a rectangle split recursively into rooms, doors along a spanning tree
//! of adjacent rooms, and furniture in co-occurring groups placed against the walls.
//!
//! Everything is drawn from one `ChaCha8Rng` in a fixed order, so a (scene id, seed, options)
//! triple always gives the same layout.

use super::layout::{Aabb, Colour, Door, Object, Room, RoomKind, SceneLayout};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GenerateOptions {
    /// Outer size along x, metres (sampled uniformly from the range).
    pub width: [f64; 2],
    /// Outer size along z, metres.
    pub depth: [f64; 2],
    /// Number of rooms (inclusive range); fewer when the rectangle cannot be split further.
    pub rooms: [usize; 2],
    /// No room side is shorter than this (wall centre to wall centre).
    pub min_room_side: f64,
    pub wall_thickness: f64,
    pub ceiling_height: f64,
    /// Doorway width range (plain gaps).
    pub door_width: [f64; 2],
    /// Chance of a door on each adjacency beyond the spanning tree (at most two extra).
    pub extra_door_prob: f64,
    /// Depth kept free of furniture in front of each doorway.
    pub doorway_clearance: f64,
    /// The free space of every room must stay connected for a disc of this radius.
    pub clearance_radius: f64,
    pub furnish: bool,
}

impl Default for GenerateOptions {
    fn default() -> Self {
        Self {
            width: [9.0, 14.0],
            depth: [7.0, 11.0],
            rooms: [4, 7],
            min_room_side: 2.4,
            wall_thickness: 0.1,
            ceiling_height: 2.7,
            door_width: [0.9, 1.0],
            extra_door_prob: 0.3,
            doorway_clearance: 1.0,
            clearance_radius: 0.25,
            furnish: true,
        }
    }
}

/// Every object class the generator places, in the order training labels number them (and
/// scripts/models_vocab.py lists them).
pub const CLASSES: [&str; 23] = [
    "bed", "pillow", "wardrobe", "nightstand", "lamp", "sofa", "coffee table", "tv", "tv stand", "armchair", "plant", "fridge", "counter", "sink", "stove", "dining table", "chair", "toilet",
    "bathtub", "desk", "bookshelf", "cabinet", "picture",
];

/// The named palette objects are coloured from.
pub const PALETTE: [(&str, [f32; 3]); 11] = [
    ("red", [0.80, 0.12, 0.12]),
    ("blue", [0.15, 0.30, 0.80]),
    ("green", [0.15, 0.58, 0.20]),
    ("yellow", [0.92, 0.82, 0.15]),
    ("white", [0.93, 0.93, 0.90]),
    ("black", [0.09, 0.09, 0.10]),
    ("brown", [0.50, 0.30, 0.15]),
    ("grey", [0.50, 0.50, 0.52]),
    ("orange", [0.95, 0.50, 0.10]),
    ("purple", [0.50, 0.20, 0.65]),
    ("pink", [0.95, 0.55, 0.70]),
];

pub fn palette_colour(name: &str) -> Colour {
    let rgb = PALETTE.iter().find(|(n, _)| *n == name).map(|(_, c)| *c).unwrap_or([0.5, 0.5, 0.5]);
    Colour { name: name.to_string(), rgb }
}

const WOOD_FLOORS: [[f32; 3]; 4] = [[0.55, 0.38, 0.22], [0.66, 0.50, 0.33], [0.45, 0.30, 0.18], [0.72, 0.60, 0.45]];
const TILE_FLOORS: [[f32; 3]; 3] = [[0.85, 0.85, 0.82], [0.70, 0.72, 0.75], [0.80, 0.74, 0.62]];
const WALLS: [[f32; 3]; 8] = [
    [0.92, 0.90, 0.84],
    [0.80, 0.86, 0.92],
    [0.85, 0.92, 0.82],
    [0.95, 0.85, 0.80],
    [0.88, 0.84, 0.92],
    [0.93, 0.93, 0.93],
    [0.95, 0.92, 0.75],
    [0.82, 0.80, 0.76],
];

const EPS: f64 = 1e-6;

fn snap(v: f64) -> f64 {
    (v / 0.05).round() * 0.05
}

/// Uniform in [a, b] (either order); never panics on an empty range.
fn uniform(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    let (lo, hi) = (a.min(b), a.max(b));
    if hi - lo < 1e-12 {
        lo
    } else {
        rng.random_range(lo..=hi)
    }
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, items: &[T]) -> T {
    items[rng.random_range(0..items.len())]
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    x0: f64,
    z0: f64,
    x1: f64,
    z1: f64,
}

impl Rect {
    fn w(&self) -> f64 {
        self.x1 - self.x0
    }
    fn d(&self) -> f64 {
        self.z1 - self.z0
    }
    fn area(&self) -> f64 {
        self.w() * self.d()
    }
    fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 - EPS && o.x0 < self.x1 - EPS && self.z0 < o.z1 - EPS && o.z0 < self.z1 - EPS
    }
    fn inside(&self, o: &Rect) -> bool {
        self.x0 >= o.x0 - EPS && self.x1 <= o.x1 + EPS && self.z0 >= o.z0 - EPS && self.z1 <= o.z1 + EPS
    }
    fn grow(&self, m: f64) -> Rect {
        Rect { x0: self.x0 - m, z0: self.z0 - m, x1: self.x1 + m, z1: self.z1 + m }
    }
    fn of(b: &Aabb) -> Rect {
        Rect { x0: b.min[0], z0: b.min[2], x1: b.max[0], z1: b.max[2] }
    }
}

/// A wall centre line: `x = c` (when `x_const`) or `z = c`, from `lo` to `hi` along the other axis.
#[derive(Debug, Clone, Copy)]
struct Line {
    x_const: bool,
    c: f64,
    lo: f64,
    hi: f64,
}

/// The stretch of wall centre line two cells share.
fn shared(a: &Rect, b: &Rect) -> Option<Line> {
    for (x_const, a0, a1, b0, b1, alo, ahi, blo, bhi) in [
        (true, a.x0, a.x1, b.x0, b.x1, a.z0, a.z1, b.z0, b.z1),
        (false, a.z0, a.z1, b.z0, b.z1, a.x0, a.x1, b.x0, b.x1),
    ] {
        let c = if (a1 - b0).abs() < EPS {
            a1
        } else if (b1 - a0).abs() < EPS {
            a0
        } else {
            continue;
        };
        let (lo, hi) = (alo.max(blo), ahi.min(bhi));
        if hi - lo > EPS {
            return Some(Line { x_const, c, lo, hi });
        }
    }
    None
}

pub fn generate_layout(scene_id: &str, seed: u64, opts: &GenerateOptions) -> SceneLayout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = opts.wall_thickness.clamp(0.02, 0.5);
    let min_side = opts.min_room_side.max(2.0);
    let height = opts.ceiling_height.max(2.0);
    let w = snap(uniform(&mut rng, opts.width[0], opts.width[1])).max(2.0 * min_side);
    let d = snap(uniform(&mut rng, opts.depth[0], opts.depth[1])).max(min_side);
    let (rmin, rmax) = (opts.rooms[0].min(opts.rooms[1]).max(2), opts.rooms[0].max(opts.rooms[1]).max(2));
    let target = rng.random_range(rmin..=rmax);

    // Recursive splitting: always split the largest room that still can be, across its longer side.
    let mut cells = vec![Rect { x0: 0.0, z0: 0.0, x1: w, z1: d }];
    let mut lines = vec![
        Line { x_const: false, c: 0.0, lo: 0.0, hi: w },
        Line { x_const: false, c: d, lo: 0.0, hi: w },
        Line { x_const: true, c: 0.0, lo: 0.0, hi: d },
        Line { x_const: true, c: w, lo: 0.0, hi: d },
    ];
    while cells.len() < target {
        let mut best: Option<(usize, f64)> = None;
        for (i, c) in cells.iter().enumerate() {
            if c.w().max(c.d()) >= 2.0 * min_side - EPS && best.is_none_or(|(_, a)| c.area() > a + EPS) {
                best = Some((i, c.area()));
            }
        }
        let Some((i, _)) = best else { break };
        let c = cells[i];
        let (can_x, can_z) = (c.w() >= 2.0 * min_side - EPS, c.d() >= 2.0 * min_side - EPS);
        let split_x = match (can_x, can_z) {
            (true, false) => true,
            (false, true) => false,
            _ if c.w() > 1.25 * c.d() => true,
            _ if c.d() > 1.25 * c.w() => false,
            _ => rng.random_bool(0.5),
        };
        let len = if split_x { c.w() } else { c.d() };
        let (mut lo, mut hi) = ((0.3 * len).max(min_side), (0.7 * len).min(len - min_side));
        if lo > hi {
            (lo, hi) = (min_side, len - min_side);
        }
        let off = snap(uniform(&mut rng, lo, hi)).clamp(lo, hi);
        if split_x {
            let x = c.x0 + off;
            cells[i] = Rect { x1: x, ..c };
            cells.push(Rect { x0: x, ..c });
            lines.push(Line { x_const: true, c: x, lo: c.z0, hi: c.z1 });
        } else {
            let z = c.z0 + off;
            cells[i] = Rect { z1: z, ..c };
            cells.push(Rect { z0: z, ..c });
            lines.push(Line { x_const: false, c: z, lo: c.x0, hi: c.x1 });
        }
    }
    cells.sort_by(|a, b| a.z0.total_cmp(&b.z0).then(a.x0.total_cmp(&b.x0)));
    let n = cells.len();

    // Adjacencies long enough for a doorway with a wall stub on both sides.
    let (dw_lo, dw_hi) = (opts.door_width[0].min(opts.door_width[1]).max(0.5), opts.door_width[0].max(opts.door_width[1]).max(0.5));
    let end_margin = 0.3;
    let mut adj: Vec<(usize, usize, Line)> = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if let Some(l) = shared(&cells[i], &cells[j]) {
                if l.hi - l.lo >= dw_hi + 2.0 * end_margin {
                    adj.push((i, j, l));
                }
            }
        }
    }

    let kinds = assign_kinds(&mut rng, &cells, &adj);

    // Doors: a random spanning tree over the adjacencies, plus an occasional loop.
    let mut order: Vec<usize> = (0..adj.len()).collect();
    order.shuffle(&mut rng);
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let mut chosen = Vec::new();
    let mut rest = Vec::new();
    for &e in &order {
        let (a, b, _) = adj[e];
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent[ra] = rb;
            chosen.push(e);
        } else {
            rest.push(e);
        }
    }
    let mut extras = 0;
    for &e in &rest {
        let (a, b, _) = adj[e];
        if extras < 2 && kinds[a] != RoomKind::Bathroom && kinds[b] != RoomKind::Bathroom && rng.random_bool(opts.extra_door_prob.clamp(0.0, 1.0)) {
            chosen.push(e);
            extras += 1;
        }
    }
    chosen.sort_unstable();
    // (line, centre along the line, width) per door.
    let mut door_geo: Vec<(Line, f64, f64)> = Vec::new();
    let mut doors = Vec::new();
    for &e in &chosen {
        let (a, b, l) = adj[e];
        let width = snap(uniform(&mut rng, dw_lo, dw_hi)).clamp(dw_lo, dw_hi);
        let (lo, hi) = (l.lo + end_margin + width / 2.0, l.hi - end_margin - width / 2.0);
        let pos = snap(uniform(&mut rng, lo, hi)).clamp(lo.min(hi), hi.max(lo));
        let center = if l.x_const { [l.c, pos] } else { [pos, l.c] };
        doors.push(Door { rooms: [a, b], center, width });
        door_geo.push((l, pos, width));
    }

    // Wall boxes: each centre line, extended by half a thickness at its ends so corners close,
    // with the doorways cut out.
    let mut walls = Vec::new();
    for l in &lines {
        let mut gaps: Vec<(f64, f64)> = door_geo
            .iter()
            .filter(|(dl, pos, _)| dl.x_const == l.x_const && (dl.c - l.c).abs() < EPS && *pos > l.lo && *pos < l.hi)
            .map(|(_, pos, wd)| (pos - wd / 2.0, pos + wd / 2.0))
            .collect();
        gaps.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut start = l.lo - t / 2.0;
        let mut pieces = Vec::new();
        for (g0, g1) in gaps {
            if g0 - start > EPS {
                pieces.push((start, g0));
            }
            start = g1;
        }
        pieces.push((start, l.hi + t / 2.0));
        for (s0, s1) in pieces {
            walls.push(if l.x_const {
                Aabb { min: [l.c - t / 2.0, 0.0, s0], max: [l.c + t / 2.0, height, s1] }
            } else {
                Aabb { min: [s0, 0.0, l.c - t / 2.0], max: [s1, height, l.c + t / 2.0] }
            });
        }
    }

    let mut wall_order: Vec<usize> = (0..WALLS.len()).collect();
    wall_order.shuffle(&mut rng);
    let rooms: Vec<Room> = cells
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let floor_rgb = if matches!(kinds[i], RoomKind::Kitchen | RoomKind::Bathroom) {
                pick(&mut rng, &TILE_FLOORS)
            } else {
                pick(&mut rng, &WOOD_FLOORS)
            };
            Room {
                id: i,
                kind: kinds[i],
                min: [c.x0 + t / 2.0, c.z0 + t / 2.0],
                max: [c.x1 - t / 2.0, c.z1 - t / 2.0],
                floor_rgb,
                wall_rgb: WALLS[wall_order[i % WALLS.len()]],
            }
        })
        .collect();

    let mut layout = SceneLayout {
        scene_id: scene_id.to_string(),
        seed,
        floor_y: 0.0,
        ceiling_height: height,
        bounds_min: [-t / 2.0, -t / 2.0],
        bounds_max: [w + t / 2.0, d + t / 2.0],
        rooms,
        doors,
        walls,
        objects: Vec::new(),
    };
    if opts.furnish {
        furnish(&mut rng, &mut layout, opts, t);
    }
    layout
}

/// Living room = the largest room, a kitchen next to it, a bedroom, then bathroom (smallest),
/// hallway (elongated) and a mix of bedroom / office / dining room.
fn assign_kinds(rng: &mut ChaCha8Rng, cells: &[Rect], adj: &[(usize, usize, Line)]) -> Vec<RoomKind> {
    let n = cells.len();
    let mut kinds: Vec<Option<RoomKind>> = vec![None; n];
    let mut by_area: Vec<usize> = (0..n).collect();
    by_area.sort_by(|&a, &b| cells[b].area().total_cmp(&cells[a].area()).then(a.cmp(&b)));
    let living = by_area[0];
    kinds[living] = Some(RoomKind::LivingRoom);
    let nbrs: Vec<usize> = adj
        .iter()
        .filter_map(|&(a, b, _)| if a == living { Some(b) } else if b == living { Some(a) } else { None })
        .collect();
    let kitchen = if nbrs.is_empty() { by_area[1 % n] } else { pick(rng, &nbrs) };
    kinds[kitchen] = Some(RoomKind::Kitchen);
    let rest: Vec<usize> = by_area.iter().copied().filter(|&i| kinds[i].is_none()).collect();
    if let Some((&bed, others)) = rest.split_first() {
        kinds[bed] = Some(RoomKind::Bedroom);
        let mut others = others.to_vec();
        if let Some(&small) = others.last() {
            if others.len() >= 2 || cells[small].area() < 10.0 {
                kinds[small] = Some(RoomKind::Bathroom);
                others.pop();
            }
        }
        let (mut hallway, mut office, mut dining) = (false, false, false);
        for i in others {
            let c = cells[i];
            let aspect = c.w().max(c.d()) / c.w().min(c.d());
            let k = if aspect >= 1.9 && !hallway {
                hallway = true;
                RoomKind::Hallway
            } else {
                let mut options = vec![RoomKind::Bedroom];
                if !office {
                    options.push(RoomKind::Office);
                }
                if !dining {
                    options.push(RoomKind::DiningRoom);
                }
                let k = pick(rng, &options);
                office |= k == RoomKind::Office;
                dining |= k == RoomKind::DiningRoom;
                k
            };
            kinds[i] = Some(k);
        }
    }
    kinds.into_iter().map(|k| k.unwrap_or(RoomKind::Bedroom)).collect()
}

// ---------------------------------------------------------------------------------------------
// Furniture

/// A local frame on the floor: `a` runs along a wall, `b` away from it, rotated `k` quarter turns.
#[derive(Debug, Clone, Copy)]
struct Frame {
    ox: f64,
    oz: f64,
    k: u8,
}

impl Frame {
    fn map(&self, a: f64, b: f64) -> (f64, f64) {
        match self.k % 4 {
            0 => (self.ox + a, self.oz + b),
            1 => (self.ox - b, self.oz + a),
            2 => (self.ox - a, self.oz - b),
            _ => (self.ox + b, self.oz - a),
        }
    }
    fn sub(&self, a: f64, b: f64, k: u8) -> Frame {
        let (ox, oz) = self.map(a, b);
        Frame { ox, oz, k: (self.k + k) % 4 }
    }
    /// Local box [a0,a1] x [b0,b1] x [y0,y1] in world coordinates.
    fn aabb(&self, a0: f64, a1: f64, b0: f64, b1: f64, y0: f64, y1: f64) -> Aabb {
        let (xa, za) = self.map(a0, b0);
        let (xb, zb) = self.map(a1, b1);
        Aabb { min: [xa.min(xb), y0, za.min(zb)], max: [xa.max(xb), y1, za.max(zb)] }
    }
}

struct Proto {
    class: &'static str,
    colour: Colour,
    parts: Vec<Aabb>,
}

impl Proto {
    fn on_floor(&self, floor_y: f64) -> bool {
        self.parts.iter().any(|p| p.min[1] <= floor_y + 1e-6)
    }
    fn footprint(&self) -> Rect {
        let mut r = Rect::of(&self.parts[0]);
        for p in &self.parts[1..] {
            let q = Rect::of(p);
            r = Rect { x0: r.x0.min(q.x0), z0: r.z0.min(q.z0), x1: r.x1.max(q.x1), z1: r.z1.max(q.z1) };
        }
        r
    }
}

/// Tracks which colours each class already uses, so same-class landmarks differ.
#[derive(Default)]
struct ColourBook {
    used: Vec<(&'static str, &'static str)>,
}

impl ColourBook {
    fn pick(&mut self, rng: &mut ChaCha8Rng, class: &'static str, options: &[&'static str], avoid: &[&str]) -> Colour {
        let ok: Vec<&'static str> = options.iter().copied().filter(|c| !avoid.contains(c)).collect();
        let ok = if ok.is_empty() { options.to_vec() } else { ok };
        let fresh: Vec<&'static str> = ok.iter().copied().filter(|c| !self.used.contains(&(class, *c))).collect();
        let name = if fresh.is_empty() { pick(rng, &ok) } else { pick(rng, &fresh) };
        self.used.push((class, name));
        palette_colour(name)
    }
}

const BRIGHT: [&str; 9] = ["red", "blue", "green", "yellow", "orange", "purple", "pink", "white", "grey"];
const WOODS: [&str; 4] = ["brown", "white", "black", "grey"];

/// Places assemblies in one room, keeping doorways clear and the room's free space connected.
struct Placer {
    room: Rect,
    keepout: Vec<Rect>,
    door_pts: Vec<(f64, f64)>,
    floor: Vec<Rect>,
    hung: Vec<Rect>,
    r: f64,
    floor_y: f64,
}

impl Placer {
    fn wall_len(&self, side: u8) -> f64 {
        if side.is_multiple_of(2) { self.room.w() } else { self.room.d() }
    }

    /// Frame whose `a` axis runs along wall `side` from `s`, `b` pointing into the room.
    fn wall_frame(&self, side: u8, s: f64) -> Frame {
        let (r, gap) = (self.room, 0.01);
        match side % 4 {
            0 => Frame { ox: r.x0 + s, oz: r.z0 + gap, k: 0 },
            1 => Frame { ox: r.x1 - gap, oz: r.z0 + s, k: 1 },
            2 => Frame { ox: r.x1 - s, oz: r.z1 - gap, k: 2 },
            _ => Frame { ox: r.x0 + gap, oz: r.z1 - s, k: 3 },
        }
    }

    /// Candidate (side, start) spots for something `w` wide, corners favoured.
    fn wall_spots(&self, rng: &mut ChaCha8Rng, w: f64, n: usize) -> Vec<(u8, f64)> {
        let mut out = Vec::new();
        for _ in 0..n {
            let side = rng.random_range(0..4u8);
            let len = self.wall_len(side) - 0.02;
            if len < w {
                continue;
            }
            let u: f64 = rng.random();
            let s = if u < 0.2 {
                0.01
            } else if u < 0.4 {
                len - w
            } else {
                snap(uniform(rng, 0.01, len - w)).clamp(0.01, len - w)
            };
            out.push((side, s));
        }
        out
    }

    fn fits(&self, protos: &[Proto]) -> bool {
        let mut new_floor = Vec::new();
        for p in protos {
            let fp = p.footprint();
            if !fp.inside(&self.room) || self.keepout.iter().any(|k| k.overlaps(&fp)) {
                return false;
            }
            if p.on_floor(self.floor_y) {
                if self.floor.iter().any(|f| f.grow(0.03).overlaps(&fp)) {
                    return false;
                }
                new_floor.push(fp);
            } else if p.class == "picture" && self.hung.iter().any(|h| h.grow(0.2).overlaps(&fp)) {
                return false;
            }
        }
        self.connected_with(&new_floor)
    }

    /// Is the room's free space (for a disc of radius `r`, 10 cm cells) one component that
    /// reaches every doorway?
    fn connected_with(&self, extra: &[Rect]) -> bool {
        let step = 0.1;
        let rm = self.room;
        let nx = (rm.w() / step).floor().max(1.0) as usize;
        let nz = (rm.d() / step).floor().max(1.0) as usize;
        let cx = |i: usize| rm.x0 + (i as f64 + 0.5) * rm.w() / nx as f64;
        let cz = |j: usize| rm.z0 + (j as f64 + 0.5) * rm.d() / nz as f64;
        let mut free = vec![false; nx * nz];
        for j in 0..nz {
            for i in 0..nx {
                let (x, z) = (cx(i), cz(j));
                free[j * nx + i] = x - rm.x0 > self.r && rm.x1 - x > self.r && z - rm.z0 > self.r && rm.z1 - z > self.r;
            }
        }
        for o in self.floor.iter().chain(extra) {
            for j in 0..nz {
                for i in 0..nx {
                    let (x, z) = (cx(i), cz(j));
                    let dx = (o.x0 - x).max(x - o.x1).max(0.0);
                    let dz = (o.z0 - z).max(z - o.z1).max(0.0);
                    if dx * dx + dz * dz <= self.r * self.r {
                        free[j * nx + i] = false;
                    }
                }
            }
        }
        let cell = |x: f64, z: f64| {
            let i = (((x - rm.x0) / rm.w() * nx as f64).floor().max(0.0) as usize).min(nx - 1);
            let j = (((z - rm.z0) / rm.d() * nz as f64).floor().max(0.0) as usize).min(nz - 1);
            j * nx + i
        };
        let starts: Vec<usize> = self.door_pts.iter().map(|&(x, z)| cell(x, z)).collect();
        let total = free.iter().filter(|&&f| f).count();
        let Some(&s0) = starts.first() else { return total > 0 };
        if starts.iter().any(|&s| !free[s]) {
            return false;
        }
        let mut seen = vec![false; nx * nz];
        let mut stack = vec![s0];
        seen[s0] = true;
        let mut count = 0;
        while let Some(c) = stack.pop() {
            count += 1;
            for k in crate::nav::navmap::neighbours4(c, nx, nz) {
                if free[k] && !seen[k] {
                    seen[k] = true;
                    stack.push(k);
                }
            }
        }
        count == total && starts.iter().all(|&s| seen[s])
    }

    fn commit(&mut self, protos: &[Proto]) {
        for p in protos {
            if p.on_floor(self.floor_y) {
                self.floor.push(p.footprint());
            } else if p.class == "picture" {
                self.hung.push(p.footprint());
            }
        }
    }

    /// Try wall spots for an assembly built by `build(frame)`; commits and returns the first that fits.
    fn place_on_wall(&mut self, rng: &mut ChaCha8Rng, w: f64, tries: usize, build: &dyn Fn(&Frame) -> Vec<Proto>) -> Option<(u8, f64, Vec<Proto>)> {
        for (side, s) in self.wall_spots(rng, w, tries) {
            let protos = build(&self.wall_frame(side, s));
            if self.fits(&protos) {
                self.commit(&protos);
                return Some((side, s, protos));
            }
        }
        None
    }
}

// Shapes, in a frame where the object's back is at b = 0 and it spans a in [0, w].

fn table(fr: &Frame, w: f64, d: f64, h: f64) -> Vec<Aabb> {
    let l = 0.05;
    let mut parts = vec![fr.aabb(0.0, w, 0.0, d, h - 0.04, h)];
    for (a, b) in [(0.0, 0.0), (w - l, 0.0), (0.0, d - l), (w - l, d - l)] {
        parts.push(fr.aabb(a, a + l, b, b + l, 0.0, h - 0.04));
    }
    parts
}

fn chair(fr: &Frame, w: f64) -> Vec<Aabb> {
    let (l, seat) = (0.04, 0.45);
    let mut parts = vec![fr.aabb(0.0, w, 0.0, w, seat - 0.05, seat), fr.aabb(0.0, w, 0.0, 0.05, seat, 0.92)];
    for (a, b) in [(0.0, 0.0), (w - l, 0.0), (0.0, w - l), (w - l, w - l)] {
        parts.push(fr.aabb(a, a + l, b, b + l, 0.0, seat - 0.05));
    }
    parts
}

fn couch(fr: &Frame, w: f64, d: f64) -> Vec<Aabb> {
    let arm = 0.18;
    vec![
        fr.aabb(0.0, w, 0.0, d, 0.0, 0.42),
        fr.aabb(0.0, w, 0.0, 0.22, 0.42, 0.85),
        fr.aabb(0.0, arm, 0.22, d, 0.42, 0.62),
        fr.aabb(w - arm, w, 0.22, d, 0.42, 0.62),
    ]
}

fn lamp(fr: &Frame, a: f64, b: f64, y: f64) -> Vec<Aabb> {
    vec![
        fr.aabb(a - 0.07, a + 0.07, b - 0.07, b + 0.07, y, y + 0.03),
        fr.aabb(a - 0.015, a + 0.015, b - 0.015, b + 0.015, y + 0.03, y + 0.32),
        fr.aabb(a - 0.14, a + 0.14, b - 0.14, b + 0.14, y + 0.32, y + 0.55),
    ]
}

fn plant(fr: &Frame) -> Vec<Aabb> {
    vec![
        fr.aabb(0.1, 0.45, 0.1, 0.45, 0.0, 0.35),
        fr.aabb(0.0, 0.55, 0.0, 0.55, 0.35, 1.05),
        fr.aabb(0.1, 0.45, 0.1, 0.45, 1.05, 1.3),
    ]
}

fn furnish(rng: &mut ChaCha8Rng, layout: &mut SceneLayout, opts: &GenerateOptions, t: f64) {
    let mut book = ColourBook::default();
    let mut objects: Vec<Object> = Vec::new();
    let mut group = 0usize;
    let clearance = opts.doorway_clearance.max(0.0);
    for room in &layout.rooms {
        let rect = Rect { x0: room.min[0], z0: room.min[1], x1: room.max[0], z1: room.max[1] };
        let mut keepout = Vec::new();
        let mut door_pts = Vec::new();
        for door in layout.doors.iter().filter(|d| d.rooms.contains(&room.id)) {
            let [dx, dz] = door.center;
            let half = door.width / 2.0 + 0.1;
            // Which side of the doorway this room lies on.
            let on_x_line = (dx - room.min[0] + t / 2.0).abs() < 1e-3 || (dx - room.max[0] - t / 2.0).abs() < 1e-3;
            if on_x_line {
                let u = if room.min[0] > dx { 1.0 } else { -1.0 };
                let f = dx + u * t / 2.0;
                let g = f + u * clearance;
                keepout.push(Rect { x0: f.min(g), x1: f.max(g), z0: dz - half, z1: dz + half });
                door_pts.push((f + u * 0.5, dz));
            } else {
                let u = if room.min[1] > dz { 1.0 } else { -1.0 };
                let f = dz + u * t / 2.0;
                let g = f + u * clearance;
                keepout.push(Rect { z0: f.min(g), z1: f.max(g), x0: dx - half, x1: dx + half });
                door_pts.push((dx, f + u * 0.5));
            }
        }
        let mut pl = Placer { room: rect, keepout, door_pts, floor: Vec::new(), hung: Vec::new(), r: opts.clearance_radius.max(0.05), floor_y: layout.floor_y };
        let mut groups: Vec<Vec<Proto>> = Vec::new();
        match room.kind {
            RoomKind::Bedroom => furnish_bedroom(rng, &mut pl, &mut book, &mut groups),
            RoomKind::LivingRoom => furnish_living(rng, &mut pl, &mut book, &mut groups),
            RoomKind::Kitchen => furnish_kitchen(rng, &mut pl, &mut book, &mut groups),
            RoomKind::DiningRoom => furnish_dining(rng, &mut pl, &mut book, &mut groups),
            RoomKind::Bathroom => furnish_bathroom(rng, &mut pl, &mut book, &mut groups),
            RoomKind::Office => furnish_office(rng, &mut pl, &mut book, &mut groups),
            RoomKind::Hallway => furnish_hallway(rng, &mut pl, &mut book, &mut groups),
        }
        for g in groups {
            if g.is_empty() {
                continue;
            }
            for p in g {
                objects.push(Object { id: objects.len(), class: p.class.to_string(), colour: p.colour, room: room.id, group, parts: p.parts });
            }
            group += 1;
        }
    }
    layout.objects = objects;
}

fn proto(class: &'static str, colour: &Colour, parts: Vec<Aabb>) -> Proto {
    Proto { class, colour: colour.clone(), parts }
}

fn furnish_bedroom(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let bed_c = book.pick(rng, "bed", &BRIGHT, &[]);
    let pillow_c = book.pick(rng, "pillow", &["white", "red", "blue", "yellow", "pink", "green", "orange", "purple"], &[&bed_c.name]);
    let stand_c = book.pick(rng, "nightstand", &["brown", "white", "black"], &[]);
    let lamp_c = book.pick(rng, "lamp", &["white", "yellow", "orange", "red", "blue", "green"], &[&stand_c.name]);
    let ward_c = book.pick(rng, "wardrobe", &WOODS, &[]);
    let mut group = Vec::new();
    for bw in [1.6f64, 1.4, 0.9] {
        let bl = if bw > 1.0 { 2.0 } else { 1.9 };
        let ns_left = rng.random_bool(0.5);
        // Bed with its head to the wall, pillows at the head, a nightstand (with lamp) beside it.
        let build_bed = |fr: &Frame, with_stand: bool| {
            let ns = 0.45;
            let off = if with_stand && ns_left { ns + 0.05 } else { 0.0 };
            let pw = ((bw - 0.25) / 2.0).min(0.6);
            let mut v = vec![
                proto("bed", &bed_c, vec![
                    fr.aabb(off, off + bw, 0.0, 0.06, 0.0, 1.0),
                    fr.aabb(off, off + bw, 0.06, bl, 0.0, 0.3),
                    fr.aabb(off + 0.02, off + bw - 0.02, 0.08, bl - 0.02, 0.3, 0.52),
                ]),
                proto("pillow", &pillow_c, vec![fr.aabb(off + 0.1, off + 0.1 + pw, 0.12, 0.47, 0.52, 0.64)]),
                proto("pillow", &pillow_c, vec![fr.aabb(off + bw - 0.1 - pw, off + bw - 0.1, 0.12, 0.47, 0.52, 0.64)]),
            ];
            if with_stand {
                let a0 = if ns_left { 0.0 } else { bw + 0.05 };
                v.push(proto("nightstand", &stand_c, vec![fr.aabb(a0, a0 + ns, 0.0, 0.4, 0.0, 0.55)]));
                v.push(proto("lamp", &lamp_c, lamp(fr, a0 + ns / 2.0, 0.2, 0.55)));
            }
            v
        };
        if let Some((_, _, p)) = pl.place_on_wall(rng, bw + 0.5, 40, &|fr| build_bed(fr, true)) {
            group = p;
            break;
        }
        if let Some((_, _, p)) = pl.place_on_wall(rng, bw, 30, &|fr| build_bed(fr, false)) {
            group = p;
            break;
        }
    }
    let ww = pick(rng, &[1.0, 1.2]);
    if let Some((_, _, p)) = pl.place_on_wall(rng, ww, 30, &|fr| vec![proto("wardrobe", &ward_c, vec![fr.aabb(0.0, ww, 0.0, 0.6, 0.0, 2.0)])]) {
        group.extend(p);
    }
    groups.push(group);
}

fn furnish_living(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let sofa_c = book.pick(rng, "sofa", &["red", "blue", "green", "grey", "brown", "black", "orange", "purple", "yellow"], &[]);
    let table_c = book.pick(rng, "coffee table", &WOODS, &[]);
    let stand_c = book.pick(rng, "tv stand", &WOODS, &[]);
    let tv_c = book.pick(rng, "tv", &["black", "grey"], &[&stand_c.name]);
    let arm_c = book.pick(rng, "armchair", &BRIGHT, &[&sofa_c.name]);
    let plant_c = book.pick(rng, "plant", &["green", "green", "yellow", "purple", "pink", "orange"], &[]);
    let mut group = Vec::new();
    let mut sofa_at = None;
    for sw in [2.0, 1.6] {
        let sd = 0.9;
        let (cw, cd) = (1.0, 0.5);
        let build = |fr: &Frame, with_table: bool| {
            let mut v = vec![proto("sofa", &sofa_c, couch(fr, sw, sd))];
            if with_table {
                let t = fr.sub((sw - cw) / 2.0, sd + 0.4, 0);
                v.push(proto("coffee table", &table_c, table(&t, cw, cd, 0.45)));
            }
            v
        };
        if let Some((side, s, p)) = pl.place_on_wall(rng, sw, 40, &|fr| build(fr, true)).or_else(|| pl.place_on_wall(rng, sw, 20, &|fr| build(fr, false))) {
            sofa_at = Some((side, s, sw));
            group.extend(p);
            break;
        }
    }
    // TV on a stand, facing the sofa when the opposite wall allows.
    let tw = 1.4;
    let build_tv = |fr: &Frame| {
        vec![
            proto("tv stand", &stand_c, vec![fr.aabb(0.0, tw, 0.0, 0.45, 0.0, 0.5)]),
            proto("tv", &tv_c, vec![
                fr.aabb(tw / 2.0 - 0.15, tw / 2.0 + 0.15, 0.12, 0.3, 0.5, 0.54),
                fr.aabb(tw / 2.0 - 0.03, tw / 2.0 + 0.03, 0.18, 0.24, 0.54, 0.6),
                fr.aabb(tw / 2.0 - 0.6, tw / 2.0 + 0.6, 0.18, 0.24, 0.6, 1.3),
            ]),
        ]
    };
    let mut placed_tv = false;
    if let Some((side, s, sw)) = sofa_at {
        let opp = (side + 2) % 4;
        let s2 = pl.wall_len(side) - (s + sw / 2.0) - tw / 2.0;
        if s2 >= 0.01 && s2 + tw <= pl.wall_len(opp) - 0.01 {
            let protos = build_tv(&pl.wall_frame(opp, s2));
            if pl.fits(&protos) {
                pl.commit(&protos);
                group.extend(protos);
                placed_tv = true;
            }
        }
    }
    if !placed_tv {
        if let Some((_, _, p)) = pl.place_on_wall(rng, tw, 30, &build_tv) {
            group.extend(p);
        }
    }
    if let Some((_, _, p)) = pl.place_on_wall(rng, 0.85, 30, &|fr| vec![proto("armchair", &arm_c, couch(fr, 0.85, 0.85))]) {
        group.extend(p);
    }
    if let Some((_, _, p)) = pl.place_on_wall(rng, 0.55, 30, &|fr| vec![proto("plant", &plant_c, plant(fr))]) {
        group.extend(p);
    }
    groups.push(group);
}

fn furnish_kitchen(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let fridge_c = book.pick(rng, "fridge", &["white", "grey", "black", "red", "blue"], &[]);
    let counter_c = book.pick(rng, "counter", &["white", "grey", "brown", "black"], &[]);
    let sink_c = book.pick(rng, "sink", &["white", "grey"], &[&counter_c.name]);
    let stove_c = book.pick(rng, "stove", &["black", "white", "grey"], &[&counter_c.name]);
    let mut group = Vec::new();
    let fridge = |fr: &Frame, a: f64| proto("fridge", &fridge_c, vec![fr.aabb(a, a + 0.7, 0.0, 0.65, 0.0, 1.8)]);
    let sink_at = uniform(rng, 0.2, 0.5);
    let run = |fr: &Frame, cl: f64, a0: f64| {
        let sa = a0 + (cl - 0.55) * sink_at;
        vec![
            proto("counter", &counter_c, vec![fr.aabb(a0, a0 + cl, 0.0, 0.6, 0.0, 0.9)]),
            proto("sink", &sink_c, vec![fr.aabb(sa, sa + 0.55, 0.1, 0.5, 0.9, 0.96), fr.aabb(sa + 0.25, sa + 0.3, 0.03, 0.08, 0.9, 1.15)]),
            proto("stove", &stove_c, vec![fr.aabb(a0 + cl + 0.02, a0 + cl + 0.62, 0.0, 0.6, 0.0, 0.9), fr.aabb(a0 + cl + 0.02, a0 + cl + 0.62, 0.0, 0.05, 0.9, 1.05)]),
        ]
    };
    let mut have_fridge = false;
    let mut have_run = false;
    for cl in [2.2, 1.8, 1.4, 1.0] {
        // Fridge, counter with sink, stove: one run along a wall.
        let total = 0.72 + cl + 0.62;
        if let Some((_, _, p)) = pl.place_on_wall(rng, total, 25, &|fr| {
            let mut v = vec![fridge(fr, 0.0)];
            v.extend(run(fr, cl, 0.72));
            v
        }) {
            group.extend(p);
            have_fridge = true;
            have_run = true;
            break;
        }
    }
    if !have_run {
        for cl in [1.6, 1.0] {
            if let Some((_, _, p)) = pl.place_on_wall(rng, cl + 0.62, 25, &|fr| run(fr, cl, 0.0)) {
                group.extend(p);
                break;
            }
        }
    }
    if !have_fridge {
        if let Some((_, _, p)) = pl.place_on_wall(rng, 0.7, 30, &|fr| vec![fridge(fr, 0.0)]) {
            group.extend(p);
        }
    }
    groups.push(group);
}

fn furnish_dining(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let table_c = book.pick(rng, "dining table", &["brown", "white", "black"], &[]);
    let chair_c = book.pick(rng, "chair", &["brown", "black", "white", "red", "blue", "green", "yellow"], &[&table_c.name]);
    let (cxm, czm) = ((pl.room.x0 + pl.room.x1) / 2.0, (pl.room.z0 + pl.room.z1) / 2.0);
    let cw = 0.45;
    for (tw, td, chairs) in [(1.6, 0.9, 4usize), (1.2, 0.8, 4), (1.2, 0.8, 2), (0.9, 0.8, 0)] {
        for _ in 0..12 {
            let k = rng.random_range(0..2u8);
            let fr = Frame { ox: cxm + uniform(rng, -0.4, 0.4), oz: czm + uniform(rng, -0.4, 0.4), k };
            let mut v = vec![proto("dining table", &table_c, table(&fr.sub(-tw / 2.0, -td / 2.0, 0), tw, td, 0.75))];
            let per_side = chairs / 2;
            for i in 0..per_side {
                let ac = -tw / 2.0 + tw * (i as f64 + 0.5) / per_side as f64;
                v.push(proto("chair", &chair_c, chair(&fr.sub(ac + cw / 2.0, td / 2.0 + 0.02 + cw, 2), cw)));
                v.push(proto("chair", &chair_c, chair(&fr.sub(ac - cw / 2.0, -td / 2.0 - 0.02 - cw, 0), cw)));
            }
            if pl.fits(&v) {
                pl.commit(&v);
                groups.push(v);
                return;
            }
        }
    }
}

fn furnish_bathroom(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let toilet_c = book.pick(rng, "toilet", &["white", "white", "grey"], &[]);
    let sink_c = book.pick(rng, "sink", &["white", "grey", "blue"], &[]);
    let tub_c = book.pick(rng, "bathtub", &["white", "grey", "blue", "pink"], &[]);
    let mut group = Vec::new();
    for tl in [1.7, 1.5] {
        if let Some((_, _, p)) = pl.place_on_wall(rng, tl, 40, &|fr| vec![proto("bathtub", &tub_c, vec![fr.aabb(0.0, tl, 0.0, 0.75, 0.0, 0.55)])]) {
            group.extend(p);
            break;
        }
    }
    if let Some((_, _, p)) = pl.place_on_wall(rng, 0.42, 40, &|fr| {
        vec![proto("toilet", &toilet_c, vec![fr.aabb(0.0, 0.42, 0.0, 0.2, 0.0, 0.8), fr.aabb(0.02, 0.4, 0.2, 0.68, 0.0, 0.4)])]
    }) {
        group.extend(p);
    }
    if let Some((_, _, p)) = pl.place_on_wall(rng, 0.6, 40, &|fr| {
        vec![proto("sink", &sink_c, vec![fr.aabb(0.0, 0.6, 0.0, 0.45, 0.0, 0.8), fr.aabb(0.08, 0.52, 0.05, 0.4, 0.8, 0.88)])]
    }) {
        group.extend(p);
    }
    groups.push(group);
}

fn furnish_office(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let desk_c = book.pick(rng, "desk", &WOODS, &[]);
    let chair_c = book.pick(rng, "chair", &["black", "grey", "blue", "red", "green", "brown"], &[&desk_c.name]);
    let lamp_c = book.pick(rng, "lamp", &["white", "yellow", "orange", "red", "blue", "green"], &[&desk_c.name]);
    let shelf_c = book.pick(rng, "bookshelf", &["brown", "white", "black"], &[]);
    let mut group = Vec::new();
    let (dw, dd) = (1.2, 0.6);
    let desk = |fr: &Frame, with_chair: bool| {
        let mut v = vec![proto("desk", &desk_c, table(fr, dw, dd, 0.75)), proto("lamp", &lamp_c, lamp(fr, 0.2, 0.2, 0.75))];
        if with_chair {
            v.push(proto("chair", &chair_c, chair(&fr.sub(dw / 2.0 + 0.25, dd + 0.1 + 0.5, 2), 0.5)));
        }
        v
    };
    if let Some((_, _, p)) = pl.place_on_wall(rng, dw, 40, &|fr| desk(fr, true)).or_else(|| pl.place_on_wall(rng, dw, 20, &|fr| desk(fr, false))) {
        group.extend(p);
    }
    if let Some((_, _, p)) = pl.place_on_wall(rng, 0.9, 30, &|fr| vec![proto("bookshelf", &shelf_c, vec![fr.aabb(0.0, 0.9, 0.0, 0.32, 0.0, 1.9)])]) {
        group.extend(p);
    }
    groups.push(group);
}

fn furnish_hallway(rng: &mut ChaCha8Rng, pl: &mut Placer, book: &mut ColourBook, groups: &mut Vec<Vec<Proto>>) {
    let n = rng.random_range(1..=3);
    let mut kinds = ["plant", "cabinet", "picture"];
    kinds.shuffle(rng);
    for kind in kinds.into_iter().take(n) {
        let placed = match kind {
            "plant" => {
                let c = book.pick(rng, "plant", &["green", "green", "yellow", "purple", "pink", "orange"], &[]);
                pl.place_on_wall(rng, 0.55, 30, &|fr| vec![proto("plant", &c, plant(fr))])
            }
            "cabinet" => {
                let c = book.pick(rng, "cabinet", &["brown", "white", "grey", "black", "blue", "green"], &[]);
                pl.place_on_wall(rng, 0.8, 30, &|fr| vec![proto("cabinet", &c, vec![fr.aabb(0.0, 0.8, 0.0, 0.4, 0.0, 0.9)])])
            }
            _ => {
                let c = book.pick(rng, "picture", &["red", "blue", "green", "yellow", "orange", "purple", "pink"], &[]);
                pl.place_on_wall(rng, 0.7, 30, &|fr| vec![proto("picture", &c, vec![fr.aabb(0.05, 0.65, 0.0, 0.03, 1.3, 1.75)])])
            }
        };
        if let Some((_, _, p)) = placed {
            groups.push(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeds() -> impl Iterator<Item = SceneLayout> {
        (0..24u64).map(|s| generate_layout(&format!("synth_{s:02}"), s * 7919 + 3, &GenerateOptions::default()))
    }

    #[test]
    fn same_seed_same_layout() {
        let o = GenerateOptions::default();
        assert_eq!(generate_layout("a", 42, &o), generate_layout("a", 42, &o));
        assert_ne!(generate_layout("a", 42, &o), generate_layout("a", 43, &o));
    }

    #[test]
    fn apartments_have_the_required_rooms_and_sizes() {
        for l in seeds() {
            let (w, d) = (l.bounds_max[0] - l.bounds_min[0], l.bounds_max[1] - l.bounds_min[1]);
            assert!((9.0..=14.2).contains(&w) && (7.0..=11.2).contains(&d), "{w} x {d}");
            assert!((4..=7).contains(&l.rooms.len()), "{} rooms", l.rooms.len());
            let has = |k: RoomKind| l.rooms.iter().any(|r| r.kind == k);
            assert!(has(RoomKind::LivingRoom) && has(RoomKind::Kitchen) && has(RoomKind::Bedroom));
            for r in &l.rooms {
                assert!(r.max[0] - r.min[0] > 2.0 && r.max[1] - r.min[1] > 2.0);
            }
            for wall in &l.walls {
                let thin = (wall.max[0] - wall.min[0]).min(wall.max[2] - wall.min[2]);
                assert!((thin - 0.1).abs() < 1e-9 && wall.max[1] == l.ceiling_height);
            }
        }
    }

    #[test]
    fn doors_connect_all_rooms() {
        for l in seeds() {
            let mut p: Vec<usize> = (0..l.rooms.len()).collect();
            fn find(p: &mut [usize], mut i: usize) -> usize {
                while p[i] != i {
                    i = p[i];
                }
                i
            }
            for d in &l.doors {
                assert!((0.9 - 1e-9..=1.0 + 1e-9).contains(&d.width));
                let (a, b) = (find(&mut p, d.rooms[0]), find(&mut p, d.rooms[1]));
                p[a] = b;
                // The doorway is an actual gap: no wall box contains its centre.
                assert!(!l.walls.iter().any(|w| w.min[0] <= d.center[0] && d.center[0] <= w.max[0] && w.min[2] <= d.center[1] && d.center[1] <= w.max[2]));
            }
            let r0 = find(&mut p, 0);
            assert!((0..l.rooms.len()).all(|i| find(&mut p, i) == r0), "{}", l.scene_id);
            assert!(l.doors.len() >= l.rooms.len() - 1 && l.doors.len() <= l.rooms.len() + 1);
        }
    }

    #[test]
    fn doorways_stay_clear_and_furniture_stays_in_its_room() {
        for l in seeds() {
            for o in &l.objects {
                let b = o.bounds();
                let r = &l.rooms[o.room];
                assert!(b.min[0] >= r.min[0] - 1e-6 && b.max[0] <= r.max[0] + 1e-6 && b.min[2] >= r.min[1] - 1e-6 && b.max[2] <= r.max[1] + 1e-6, "{} {}", l.scene_id, o.class);
                for d in &l.doors {
                    // 1 m deep on both sides of the gap, door width wide.
                    let along_x = l.walls.iter().any(|w| (w.max[0] - w.min[0] - 0.1).abs() < 1e-9 && (0.5 * (w.min[0] + w.max[0]) - d.center[0]).abs() < 1e-6);
                    let (hx, hz) = if along_x { (1.0 + 0.05, d.width / 2.0) } else { (d.width / 2.0, 1.0 + 0.05) };
                    let hit = b.min[0] < d.center[0] + hx - 1e-6 && b.max[0] > d.center[0] - hx + 1e-6 && b.min[2] < d.center[1] + hz - 1e-6 && b.max[2] > d.center[1] - hz + 1e-6;
                    assert!(!hit, "{}: {} in front of door {:?}", l.scene_id, o.class, d.center);
                }
            }
        }
    }

    #[test]
    fn rooms_get_their_co_occurring_groups() {
        let mut count = std::collections::BTreeMap::<&str, usize>::new();
        let mut n_rooms = std::collections::BTreeMap::<&str, usize>::new();
        for l in seeds() {
            for r in &l.rooms {
                *n_rooms.entry(r.kind.phrase()).or_default() += 1;
            }
            for o in &l.objects {
                assert!(PALETTE.iter().any(|(n, c)| *n == o.colour.name && *c == o.colour.rgb));
                *count.entry(match o.class.as_str() {
                    "bed" => "bed",
                    "sofa" => "sofa",
                    "fridge" => "fridge",
                    "toilet" => "toilet",
                    "dining table" => "dining table",
                    "desk" => "desk",
                    _ => "other",
                })
                .or_default() += 1;
            }
            // Pillows lie on their bed, same group; TVs on their stand.
            for o in &l.objects {
                let support = match o.class.as_str() {
                    "pillow" => "bed",
                    "tv" => "tv stand",
                    _ => continue,
                };
                let b = o.bounds();
                let s = l.objects.iter().find(|s| s.class == support && s.group == o.group).expect("support in group");
                let sb = s.bounds();
                assert!(b.min[0] >= sb.min[0] - 1e-6 && b.max[0] <= sb.max[0] + 1e-6 && b.min[2] >= sb.min[2] - 1e-6 && b.max[2] <= sb.max[2] + 1e-6);
                assert!(b.min[1] > 0.3);
            }
        }
        let n = |k: &str| *n_rooms.get(k).unwrap_or(&0);
        let c = |k: &str| *count.get(k).unwrap_or(&0);
        assert!(c("bed") * 10 >= n("bedroom") * 9, "{count:?} {n_rooms:?}");
        assert!(c("sofa") == n("living room"), "{count:?} {n_rooms:?}");
        assert!(c("fridge") * 10 >= n("kitchen") * 9, "{count:?} {n_rooms:?}");
        assert!(c("toilet") * 10 >= n("bathroom") * 8, "{count:?} {n_rooms:?}");
        assert!(c("dining table") >= n("dining room") * 8 / 10, "{count:?} {n_rooms:?}");
        assert!(c("desk") * 10 >= n("office") * 8, "{count:?} {n_rooms:?}");
    }

    #[test]
    fn weird_options_do_not_panic() {
        let o = GenerateOptions { width: [3.0, 1.0], depth: [0.0, 0.0], rooms: [9, 1], door_width: [2.0, 0.1], extra_door_prob: 7.0, ..Default::default() };
        let l = generate_layout("w", 1, &o);
        assert!(!l.rooms.is_empty());
    }

    #[test]
    fn every_placed_class_is_listed() {
        for seed in 0..20 {
            let l = generate_layout("c", seed, &GenerateOptions::default());
            for o in &l.objects {
                assert!(CLASSES.contains(&o.class.as_str()), "{}", o.class);
            }
        }
    }
}

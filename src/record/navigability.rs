//! Navigability from the mesh itself, the way a navmesh builder (Recast, which habitat-sim
//! uses) decides it, on the capture's grid instead of a voxel field:
//!
//! 1. a vertical ray down each cell centre collects every surface of the column;
//! 2. a surface is walkable when its winding normal is within `max_slope` of up and the free
//!    height to the next surface above is at least the agent's height;
//! 3. walkable surfaces of 4-neighbouring cells join when their heights differ by at most the
//!    step height (`max_climb`): connected regions; a region that holds storeys at least one
//!    agent height apart (joined by stairs) is split into them (`split_storeys`);
//! 4. floors: regions of at least `min_floor_area`, largest first, each at its median height;
//!    a region within one agent height of a floor already taken (a bed, a table top) is no
//!    floor of its own;
//! 5. each floor's map is eroded by the agent radius, both from the sampled region: around
//!    the geometry in the agent's body (`obstacle_cells`) and from the region's edges
//!    (`erode`); then it keeps its largest component, as the synthetic maps do.

use super::raycast::Caster;
use crate::nav::NavMap;

/// habitat-sim's `NavMeshSettings` defaults (`agentMaxClimb` 0.2 m, `agentMaxSlope` 45 degrees:
/// `NavMeshSettings::setDefaults`, src/esp/nav/PathFinder.h) and the map settings of the captures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NavSettings {
    pub resolution: f64,
    pub agent_radius: f64,
    pub agent_height: f64,
    pub max_climb: f64,
    pub max_slope_deg: f64,
    pub min_floor_area: f64,
    /// Blocked border kept around the mesh's bounds, metres (the synthetic maps' 0.25 m).
    pub margin: f64,
}

impl NavSettings {
    pub fn new(resolution: f64, agent_radius: f64, agent_height: f64) -> Self {
        Self { resolution, agent_radius, agent_height, max_climb: 0.2, max_slope_deg: 45.0, min_floor_area: 2.0, margin: 0.25 }
    }
}

/// Surfaces hit per column at most (a column through many storeys and furniture).
const MAX_LAYERS: usize = 64;
/// How far below a hit the next downward ray starts, metres.
const SKIP: f32 = 1e-4;

/// Walkable surface heights of every cell (descending), on the grid of `navmap`'s layout.
fn walkable_columns(caster: &Caster, s: &NavSettings, origin: [f64; 2], width: usize, height: usize, top: f32) -> Vec<Vec<f32>> {
    use rayon::prelude::*;
    let cos_slope = s.max_slope_deg.to_radians().cos() as f32;
    (0..width * height)
        .into_par_iter()
        .map(|i| {
            let (col, row) = (i % width, i / width);
            let x = (origin[0] + (col as f64 + 0.5) * s.resolution) as f32;
            let z = (origin[1] + (row as f64 + 0.5) * s.resolution) as f32;
            let mut out = Vec::new();
            let mut y = top;
            let mut above = f32::INFINITY;
            for _ in 0..MAX_LAYERS {
                let Some(h) = caster.cast([x, y, z], [0.0, -1.0, 0.0]) else { break };
                let hy = y - h.t;
                if caster.normal(h.triangle)[1] >= cos_slope && (above - hy) as f64 >= s.agent_height {
                    out.push(hy);
                }
                above = hy;
                y = hy - SKIP;
            }
            out
        })
        .collect()
}

fn find(p: &mut [usize], mut i: usize) -> usize {
    while p[i] != i {
        p[i] = p[p[i]];
        i = p[i];
    }
    i
}

/// One navigability map per floor, floors in increasing height, or none when the mesh has no
/// walkable floor.
pub fn floor_maps(caster: &Caster, s: &NavSettings) -> Vec<NavMap> {
    let (lo, hi) = caster.mesh.bounds();
    let res = s.resolution;
    // Origin on a multiple of the resolution (as the synthetic maps), so maps line up.
    // The f32 bounds to 0.1 mm first: -0.05 read back as -0.05000001 would move the origin
    // by a whole cell.
    let (lo, hi) = (lo.map(|c| (c as f64 * 1e4).round() / 1e4), hi.map(|c| (c as f64 * 1e4).round() / 1e4));
    let ox = ((lo[0] - s.margin) / res).floor() * res;
    let oz = ((lo[2] - s.margin) / res).floor() * res;
    let width = (((hi[0] + s.margin - ox) / res).ceil().max(1.0) as usize).min(20_000);
    let height = (((hi[2] + s.margin - oz) / res).ceil().max(1.0) as usize).min(20_000);
    let columns = walkable_columns(caster, s, [ox, oz], width, height, hi[1] as f32 + 1.0);

    // Spans and their union-find over step-height neighbours.
    let mut first = Vec::with_capacity(columns.len() + 1);
    let mut ys = Vec::new();
    for c in &columns {
        first.push(ys.len());
        ys.extend_from_slice(c);
    }
    first.push(ys.len());
    let mut parent: Vec<usize> = (0..ys.len()).collect();
    let climb = s.max_climb as f32;
    for row in 0..height {
        for col in 0..width {
            let i = row * width + col;
            for j in [(col + 1 < width).then_some(i + 1), (row + 1 < height).then_some(i + width)].into_iter().flatten() {
                for a in first[i]..first[i + 1] {
                    for b in first[j]..first[j + 1] {
                        if (ys[a] - ys[b]).abs() <= climb {
                            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                            if ra != rb {
                                parent[ra.max(rb)] = ra.min(rb);
                            }
                        }
                    }
                }
            }
        }
    }
    let mut members: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for a in 0..ys.len() {
        let r = find(&mut parent, a);
        members.entry(r).or_default().push(a);
    }
    let min_cells = (s.min_floor_area / (res * res)).ceil() as usize;
    // Storeys joined by stairs are one connected region: split each into its storeys. Each
    // part keyed by its first span (for a whole region that is its root: roots are the
    // smallest span of their set).
    let mut regions: Vec<(usize, Vec<usize>)> = members.into_values().flat_map(|spans| split_storeys(spans, &ys, s, min_cells)).map(|p| (p[0], p)).collect();
    // Largest first; ties by the first span in row-major order.
    regions.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    let mut floors: Vec<(f64, Vec<usize>)> = Vec::new();
    for (_, spans) in regions {
        if spans.len() < min_cells.max(1) {
            break;
        }
        let mut h: Vec<f32> = spans.iter().map(|&a| ys[a]).collect();
        h.sort_by(f32::total_cmp);
        // To 0.1 mm: the heights are f32 ray parameters from above the mesh (0 comes back as
        // a few 1e-7).
        let y = (h[h.len() / 2] as f64 * 1e4).round() / 1e4;
        if floors.iter().all(|(fy, _)| (fy - y).abs() >= s.agent_height) {
            floors.push((y, spans));
        }
    }
    floors.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Which cell each span belongs to.
    let mut cell_of = vec![0usize; ys.len()];
    for i in 0..columns.len() {
        for a in first[i]..first[i + 1] {
            cell_of[a] = i;
        }
    }
    floors
        .into_iter()
        .enumerate()
        .map(|(k, (y, spans))| {
            let mut map = NavMap::new_blocked(k as u32, y, [ox, oz], res, width, height, s.agent_radius);
            let mut surface = vec![f32::NAN; width * height];
            for a in spans {
                map.cells[cell_of[a]] = 1;
                surface[cell_of[a]] = ys[a];
            }
            // Both from the region as sampled: the edges of the walkable surface (ledges, and
            // walls' feet as the columns see them) and the geometry in the agent's body.
            let blocked = obstacle_cells(caster, &map, &surface, s);
            erode(&mut map, s.agent_radius);
            for i in blocked {
                map.cells[i] = 0;
            }
            crate::synth::rasterize::keep_largest_component(&mut map);
            map
        })
        .filter(|m| m.free_count() > 0)
        .enumerate()
        .map(|(k, mut m)| {
            m.floor = k as u32;
            m
        })
        .collect()
}

/// A connected region's storeys: heights that hold at least `min_cells` spans within one
/// `max_climb` of each other (a floor, not a stair step or a ramp's slice), taken densest
/// first, each at least `agent_height` from those already taken (so a sunken room or a
/// split level a few steps down stays with its floor). With two or more, every span goes to
/// the storey nearest its height (a stairway splits at mid-height); with one the region is
/// kept whole. Spans keep their ascending order within each part.
fn split_storeys(spans: Vec<usize>, ys: &[f32], s: &NavSettings, min_cells: usize) -> Vec<Vec<usize>> {
    let mut h: Vec<f32> = spans.iter().map(|&a| ys[a]).collect();
    h.sort_by(f32::total_cmp);
    let (window, apart) = (s.max_climb as f32, s.agent_height as f32);
    let mut levels: Vec<f32> = Vec::new();
    loop {
        let free: Vec<f32> = h.iter().copied().filter(|y| levels.iter().all(|l| (y - l).abs() >= apart)).collect();
        // The densest run of heights spanning at most `window` (the lowest on ties).
        let (mut best, mut j) = (None::<(usize, usize)>, 0);
        for i in 0..free.len() {
            while free[i] - free[j] > window {
                j += 1;
            }
            if best.is_none_or(|(bj, bi)| i - j > bi - bj) {
                best = Some((j, i));
            }
        }
        match best {
            Some((j, i)) if i - j + 1 >= min_cells.max(1) => levels.push(free[(i + j) / 2]),
            _ => break,
        }
    }
    if levels.len() <= 1 {
        return vec![spans];
    }
    levels.sort_by(f32::total_cmp);
    let mut parts = vec![Vec::new(); levels.len()];
    for a in spans {
        let k = (0..levels.len()).min_by(|&p, &q| (ys[a] - levels[p]).abs().total_cmp(&(ys[a] - levels[q]).abs())).unwrap_or(0);
        parts[k].push(a);
    }
    parts.retain(|p| !p.is_empty());
    parts
}

/// Cells whose centre is within the agent radius (horizontally) of any geometry in the
/// agent's body above the cell's own surface: between `max_climb` (what the agent steps
/// over) and `agent_height` above it. Walls, furniture sides and table tops block this way,
/// with their true edges, as the synthetic maps clear every centre within the radius of an
/// obstacle footprint; a vertical face, which no column ray hits, still blocks.
fn obstacle_cells(caster: &Caster, map: &NavMap, surface: &[f32], s: &NavSettings) -> Vec<usize> {
    use rayon::prelude::*;
    let m = caster.mesh;
    let (res, r) = (map.resolution, s.agent_radius);
    let (climb, body) = (s.max_climb as f32, s.agent_height as f32);
    let (lo_y, hi_y) = surface.iter().filter(|y| !y.is_nan()).fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &y| (a.min(y), b.max(y)));
    if lo_y > hi_y {
        return Vec::new();
    }
    let mut out: Vec<usize> = m
        .triangles
        .par_chunks(4096)
        .flat_map_iter(|chunk| {
            let mut hits = Vec::new();
            for t in chunk {
                let v = t.map(|i| m.positions[i as usize]);
                let (ymin, ymax) = (v[0][1].min(v[1][1]).min(v[2][1]), v[0][1].max(v[1][1]).max(v[2][1]));
                if ymax < lo_y + climb || ymin > hi_y + body {
                    continue;
                }
                let (xmin, xmax) = (v[0][0].min(v[1][0]).min(v[2][0]) as f64, v[0][0].max(v[1][0]).max(v[2][0]) as f64);
                let (zmin, zmax) = (v[0][2].min(v[1][2]).min(v[2][2]) as f64, v[0][2].max(v[1][2]).max(v[2][2]) as f64);
                let c0 = (((xmin - r - map.origin[0]) / res).floor().max(0.0) as usize).min(map.width);
                let c1 = (((xmax + r - map.origin[0]) / res).ceil().max(0.0) as usize).min(map.width);
                let r0 = (((zmin - r - map.origin[1]) / res).floor().max(0.0) as usize).min(map.height);
                let r1 = (((zmax + r - map.origin[1]) / res).ceil().max(0.0) as usize).min(map.height);
                for row in r0..r1 {
                    for col in c0..c1 {
                        let i = map.index(col, row);
                        let h = surface[i];
                        if map.cells[i] == 0 || h.is_nan() || ymax <= h + climb || ymin >= h + body {
                            continue;
                        }
                        let poly = clip_band(&v, h + climb, h + body);
                        let [x, z] = map.cell_center(col, row);
                        if poly.len() >= 2 && distance_xz(&poly, [x as f32, z as f32]) <= r as f32 {
                            hits.push(i);
                        }
                    }
                }
            }
            hits
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// The part of a triangle with lo < y < hi (Sutherland-Hodgman against both planes).
fn clip_band(tri: &[[f32; 3]; 3], lo: f32, hi: f32) -> Vec<[f32; 3]> {
    let mut poly: Vec<[f32; 3]> = tri.to_vec();
    for (plane, keep_above) in [(lo, true), (hi, false)] {
        let inside = |p: &[f32; 3]| if keep_above { p[1] >= plane } else { p[1] <= plane };
        let mut next = Vec::with_capacity(poly.len() + 2);
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            if inside(&a) {
                next.push(a);
            }
            if inside(&a) != inside(&b) {
                let t = (plane - a[1]) / (b[1] - a[1]);
                next.push([a[0] + t * (b[0] - a[0]), plane, a[2] + t * (b[2] - a[2])]);
            }
        }
        poly = next;
        if poly.is_empty() {
            break;
        }
    }
    poly
}

/// Distance on the x-z plane from `p` to a convex polygon's projection (0 inside).
fn distance_xz(poly: &[[f32; 3]], p: [f32; 2]) -> f32 {
    let n = poly.len();
    let (mut best, mut sign) = (f32::INFINITY, 0i32);
    let mut inside = n >= 3;
    for k in 0..n {
        let (a, b) = ([poly[k][0], poly[k][2]], [poly[(k + 1) % n][0], poly[(k + 1) % n][2]]);
        let (ex, ez) = (b[0] - a[0], b[1] - a[1]);
        let (px, pz) = (p[0] - a[0], p[1] - a[1]);
        let len2 = ex * ex + ez * ez;
        let t = if len2 > 0.0 { ((px * ex + pz * ez) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let (dx, dz) = (px - t * ex, pz - t * ez);
        best = best.min((dx * dx + dz * dz).sqrt());
        let c = ex * pz - ez * px;
        let s = if c > 0.0 { 1 } else if c < 0.0 { -1 } else { 0 };
        if s != 0 {
            if sign == 0 {
                sign = s;
            } else if s != sign {
                inside = false;
            }
        }
    }
    if inside && sign != 0 { 0.0 } else { best }
}

/// Block every cell whose centre is within `r` of blocked space, blocked space being the
/// union of the blocked cells' squares (the surface sampling puts an obstacle's edge half a
/// cell from the centres on either side of it), as the synthetic maps clear every centre
/// within `r` of an obstacle's footprint.
fn erode(map: &mut NavMap, r: f64) {
    let res = map.resolution;
    let reach = ((r + 0.5 * res) / res).ceil() as i64;
    let (w, h) = (map.width as i64, map.height as i64);
    let before = map.cells.clone();
    let mut offsets = Vec::new();
    for dz in -reach..=reach {
        for dx in -reach..=reach {
            // Distance from this centre to the square of the cell (dx, dz) away.
            let gap = |d: i64| ((d.abs() as f64 - 0.5) * res).max(0.0);
            if (dx, dz) != (0, 0) && gap(dx).powi(2) + gap(dz).powi(2) <= r * r + 1e-12 {
                offsets.push((dx, dz));
            }
        }
    }
    for row in 0..h {
        for col in 0..w {
            let i = (row * w + col) as usize;
            if before[i] == 0 {
                continue;
            }
            let blocked = offsets.iter().any(|&(dx, dz)| {
                let (c, q) = (col + dx, row + dz);
                c < 0 || q < 0 || c >= w || q >= h || before[(q * w + c) as usize] == 0
            });
            if blocked {
                map.cells[i] = 0;
            }
        }
    }
}

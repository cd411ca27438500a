//! Exact Euclidean shortest paths in a [`NavMap`]'s navigable region: the reference the
//! fast-marching field of [`crate::nav::geodesic`] is measured against (`vln bench geodesic`).
//!
//! **The region.** [`NavMap::is_navigable_xz`] calls a point navigable when the cell that
//! contains it (the floor of its grid coordinates) is free, so the navigable region is the
//! union of the free cells' squares, half-open on their +x and +z sides. Shortest-path lengths
//! do not change when it is closed, so this module works in the union of *closed* free
//! squares, with one exception: two free cells that touch only at a corner are not connected
//! (the synthesiser keeps the largest 4-connected component, and the field marches over 4
//! neighbours, so a diagonal-only contact is not a passage). A path may therefore run along a
//! wall edge, and pass through a grid vertex unless that vertex's only free cells are one
//! diagonal pair (a "pinch").
//!
//! **The method.** A shortest path in a polygonal domain is a polyline that bends only at
//! reflex vertices of the domain. Here those are the grid vertices with exactly three of their
//! four cells free. The visibility graph over those corners (built once per map) plus the
//! start and goal, searched with Dijkstra, gives the exact length. An edge can be on a
//! shortest path only if it is tangent at each corner it ends at (the corner's blocked cell
//! stays on one side of its line), which removes most pairs before any segment is walked.

use crate::geometry::Point3;
use crate::nav::NavMap;
use rayon::prelude::*;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A reflex corner of the free space: grid vertex `v` (grid units, integers) and the
/// direction of its one blocked cell, `q` = (-1 or +1, -1 or +1).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Corner {
    v: [f64; 2],
    q: [f64; 2],
}

impl Corner {
    /// Can a taut path leave (or reach) this corner in direction `d`? Only if the line does
    /// not cut into the blocked cell: the cell's two edges lie on one side of it.
    fn tangent(&self, d: [f64; 2]) -> bool {
        (d[0] * self.q[0]) * (d[1] * self.q[1]) <= 0.0
    }
}

/// A map's reflex corners and the visibility edges among them, in grid units (1 = one cell).
#[derive(Debug, Clone)]
pub struct ExactGeodesic {
    origin: [f64; 2],
    resolution: f64,
    width: i64,
    height: i64,
    cells: Vec<u8>,
    corners: Vec<Corner>,
    /// Compressed adjacency: the edges of corner i are `adj[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<usize>,
    adj: Vec<(u32, f64)>,
}

fn norm(d: [f64; 2]) -> f64 {
    d[0].hypot(d[1])
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[derive(Clone, Copy, PartialEq)]
struct Entry {
    d: f64,
    node: u32,
}
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other.d.total_cmp(&self.d).then_with(|| other.node.cmp(&self.node))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl ExactGeodesic {
    /// Find the corners and build the pruned visibility graph (in parallel over corners).
    pub fn new(map: &NavMap) -> Self {
        Self::build(map, true)
    }

    /// `prune: false` keeps every visible corner pair (for testing the pruning).
    fn build(map: &NavMap, prune: bool) -> Self {
        let mut g = ExactGeodesic {
            origin: map.origin,
            resolution: map.resolution,
            width: map.width as i64,
            height: map.height as i64,
            cells: map.cells.clone(),
            corners: Vec::new(),
            offsets: vec![0],
            adj: Vec::new(),
        };
        for j in 0..=g.height {
            for i in 0..=g.width {
                let around = [(i - 1, j - 1), (i, j - 1), (i - 1, j), (i, j)];
                let blocked: Vec<(i64, i64)> = around.into_iter().filter(|&(c, r)| !g.free(c, r)).collect();
                if let [(c, r)] = blocked[..] {
                    let q = [if c < i { -1.0 } else { 1.0 }, if r < j { -1.0 } else { 1.0 }];
                    g.corners.push(Corner { v: [i as f64, j as f64], q });
                }
            }
        }
        let n = g.corners.len();
        let lists: Vec<Vec<(u32, f64)>> = (0..n)
            .into_par_iter()
            .map(|a| {
                let ca = g.corners[a];
                let mut out = Vec::new();
                for b in 0..n {
                    if b == a {
                        continue;
                    }
                    let cb = g.corners[b];
                    let d = sub(cb.v, ca.v);
                    if prune && !(ca.tangent(d) && cb.tangent([-d[0], -d[1]])) {
                        continue;
                    }
                    // Walk each pair once (from the lower index) and mirror the result below.
                    if b > a && g.clear(ca.v, cb.v) {
                        out.push((b as u32, norm(d)));
                    }
                }
                out
            })
            .collect();
        let mut per: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for (a, list) in lists.into_iter().enumerate() {
            for (b, w) in list {
                per[a].push((b, w));
                per[b as usize].push((a as u32, w));
            }
        }
        for list in per {
            g.adj.extend(list);
            g.offsets.push(g.adj.len());
        }
        g
    }

    pub fn corner_count(&self) -> usize {
        self.corners.len()
    }

    /// Undirected visibility edges among corners.
    pub fn edge_count(&self) -> usize {
        self.adj.len() / 2
    }

    fn free(&self, c: i64, r: i64) -> bool {
        c >= 0 && r >= 0 && c < self.width && r < self.height && self.cells[(r * self.width + c) as usize] != 0
    }

    /// A vertex whose only free cells are one diagonal pair: the region does not pass there.
    fn pinch(&self, i: i64, j: i64) -> bool {
        let (a, b, c, d) = (self.free(i - 1, j - 1), self.free(i, j - 1), self.free(i - 1, j), self.free(i, j));
        (a && d && !b && !c) || (b && c && !a && !d)
    }

    fn to_grid(&self, x: f64, z: f64) -> [f64; 2] {
        [(x - self.origin[0]) / self.resolution, (z - self.origin[1]) / self.resolution]
    }

    /// Is the grid point in the closed region (some closed free square contains it)?
    fn in_region_grid(&self, p: [f64; 2]) -> bool {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return false;
        }
        // On a grid line the cells on both sides touch the point.
        let span = |v: f64| -> Vec<i64> {
            let f = v.floor() as i64;
            if v == v.floor() {
                vec![f - 1, f]
            } else {
                vec![f]
            }
        };
        let (cols, rows) = (span(p[0]), span(p[1]));
        cols.iter().any(|&c| rows.iter().any(|&r| self.free(c, r)))
    }

    /// Is world point (x, z) in the closed navigable region?
    pub fn in_region(&self, x: f64, z: f64) -> bool {
        self.in_region_grid(self.to_grid(x, z))
    }

    /// Does the straight segment between two world points (x, z) stay in the region?
    pub fn segment_clear(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.clear(self.to_grid(a[0], a[1]), self.to_grid(b[0], b[1]))
    }

    /// Exact segment test in grid units: walk the cells the segment passes through, one grid
    /// line crossing at a time (Amanatides-Woo), with the crossing parameters computed from the
    /// integer line coordinates so that a segment between grid vertices meets a vertex exactly
    /// when it truly does. Each open piece between crossings must lie in a free cell, or, for a
    /// segment running along a grid line, beside one; each vertex passed through must not be a
    /// pinch.
    fn clear(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let d = sub(b, a);
        if !(d[0].is_finite() && d[1].is_finite()) {
            return false;
        }
        if d == [0.0, 0.0] {
            return self.in_region_grid(a);
        }
        // Per axis: step (-1, 0, +1), the cell the segment starts in along that axis, and
        // whether it runs along a grid line (then cells `cell - 1` and `cell` both border it).
        let axis = |a: f64, d: f64| -> (i64, i64, bool) {
            if d > 0.0 {
                (1, a.floor() as i64, false)
            } else if d < 0.0 {
                (-1, a.ceil() as i64 - 1, false)
            } else {
                (0, a.floor() as i64, a == a.floor())
            }
        };
        let (sx, mut col, xline) = axis(a[0], d[0]);
        let (sz, mut row, zline) = axis(a[1], d[1]);
        // Parameter at which the segment meets the next grid line along an axis.
        let next = |a: f64, d: f64, s: i64, cell: i64| -> f64 {
            match s {
                1 => ((cell + 1) as f64 - a) / d,
                -1 => (cell as f64 - a) / d,
                _ => f64::INFINITY,
            }
        };
        let budget = (d[0].abs() + d[1].abs()) as usize + 4;
        for _ in 0..=budget {
            let piece_free = match (xline, zline) {
                (false, false) => self.free(col, row),
                (true, false) => self.free(col - 1, row) || self.free(col, row),
                (false, true) => self.free(col, row - 1) || self.free(col, row),
                (true, true) => unreachable!("a zero-length segment returned above"),
            };
            if !piece_free {
                return false;
            }
            let tx = next(a[0], d[0], sx, col);
            let tz = next(a[1], d[1], sz, row);
            if tx.min(tz) >= 1.0 {
                return true;
            }
            // The grid line coordinates about to be crossed.
            let vx = if sx > 0 { col + 1 } else { col };
            let vz = if sz > 0 { row + 1 } else { row };
            if tx == tz {
                // Through a vertex diagonally: both cells either side are checked as pieces;
                // the passage itself needs the vertex not to be a pinch.
                if self.pinch(vx, vz) {
                    return false;
                }
                col += sx;
                row += sz;
            } else if tx < tz {
                // Along a horizontal grid line every crossing is at a vertex.
                if zline && self.pinch(vx, row) {
                    return false;
                }
                col += sx;
            } else {
                if xline && self.pinch(col, vz) {
                    return false;
                }
                row += sz;
            }
        }
        // Unreachable for finite input: each pass crosses one line. Refuse rather than loop.
        false
    }

    /// Exact shortest distances from `goal` (world x and z; y is ignored) to every corner;
    /// None when the goal is outside the region.
    pub fn from_goal(&self, goal: Point3) -> Option<ExactField<'_>> {
        let g = self.to_grid(goal[0], goal[2]);
        if !self.in_region_grid(g) {
            return None;
        }
        let n = self.corners.len();
        let first: Vec<f64> = (0..n)
            .into_par_iter()
            .map(|k| {
                let c = self.corners[k];
                let d = sub(g, c.v);
                if c.tangent(d) && self.clear(c.v, g) {
                    norm(d)
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let mut dist = first;
        // The next node towards the goal; NONE = straight to the goal.
        let mut next = vec![NONE; n];
        let mut heap: BinaryHeap<Entry> = (0..n).filter(|&k| dist[k].is_finite()).map(|k| Entry { d: dist[k], node: k as u32 }).collect();
        let mut done = vec![false; n];
        while let Some(Entry { d, node }) = heap.pop() {
            let u = node as usize;
            if done[u] || d > dist[u] {
                continue;
            }
            done[u] = true;
            for &(v, w) in &self.adj[self.offsets[u]..self.offsets[u + 1]] {
                let nd = d + w;
                if nd < dist[v as usize] {
                    dist[v as usize] = nd;
                    next[v as usize] = node;
                    heap.push(Entry { d: nd, node: v });
                }
            }
        }
        Some(ExactField { geo: self, goal: g, dist, next })
    }

    /// Exact shortest distance between two world points (x, z; y ignored), metres; None when
    /// either is outside the region or no path joins them.
    pub fn distance(&self, a: Point3, b: Point3) -> Option<f64> {
        self.from_goal(b)?.distance(a)
    }
}

/// Exact distances to one goal: Dijkstra over the corner graph, done once, then any point is
/// one visibility scan away.
#[derive(Debug, Clone)]
pub struct ExactField<'a> {
    geo: &'a ExactGeodesic,
    goal: [f64; 2],
    /// Per corner, grid units; INFINITY when no path.
    dist: Vec<f64>,
    /// Per corner, the next corner on its shortest path ([`NONE`]: the goal).
    next: Vec<u32>,
}

const NONE: u32 = u32::MAX;

impl ExactField<'_> {
    /// Shortest distance from world point (x, z; y ignored) to the goal, metres; None when the
    /// point is outside the region or cannot reach the goal.
    pub fn distance(&self, p: Point3) -> Option<f64> {
        self.first_corner(p).map(|(d, _)| d * self.geo.resolution)
    }

    /// The shortest path from `p` to the goal as world (x, z) points: `p`, the corners it
    /// bends at, the goal. None as for [`Self::distance`].
    pub fn path(&self, p: Point3) -> Option<Vec<[f64; 2]>> {
        let geo = self.geo;
        let (_, mut k) = self.first_corner(p)?;
        let world = |v: [f64; 2]| [geo.origin[0] + v[0] * geo.resolution, geo.origin[1] + v[1] * geo.resolution];
        let mut out = vec![[p[0], p[2]]];
        while k != NONE {
            out.push(world(geo.corners[k as usize].v));
            k = self.next[k as usize];
        }
        out.push(world(self.goal));
        Some(out)
    }

    /// Length (grid units) and first corner ([`NONE`]: the goal in sight) of the shortest path.
    fn first_corner(&self, p: Point3) -> Option<(f64, u32)> {
        let geo = self.geo;
        let q = geo.to_grid(p[0], p[2]);
        if !geo.in_region_grid(q) {
            return None;
        }
        if geo.clear(q, self.goal) {
            return Some((norm(sub(self.goal, q)), NONE));
        }
        // Candidates in order of the length they would give: the first one in sight is the
        // shortest path's first corner, so most queries walk only a few segments.
        let mut cand: Vec<(f64, usize)> = (0..geo.corners.len())
            .filter(|&k| self.dist[k].is_finite())
            .filter_map(|k| {
                let c = geo.corners[k];
                let d = sub(q, c.v);
                c.tangent(d).then(|| (norm(d) + self.dist[k], k))
            })
            .collect();
        cand.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cand.into_iter().find(|&(_, k)| geo.clear(q, geo.corners[k].v)).map(|(d, k)| (d, k as u32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const RES: f64 = 0.05;

    /// A `w` x `h` metre map at 5 cm, free where `free(x, z)` holds at the cell centre.
    fn map_from(w: f64, h: f64, free: impl Fn(f64, f64) -> bool) -> NavMap {
        let (cw, ch) = ((w / RES).round() as usize, (h / RES).round() as usize);
        let mut m = NavMap::new_blocked(0, 0.0, [0.0, 0.0], RES, cw, ch, 0.1);
        for r in 0..ch {
            for c in 0..cw {
                let [x, z] = m.cell_center(c, r);
                if free(x, z) {
                    let i = m.index(c, r);
                    m.cells[i] = 1;
                }
            }
        }
        m
    }

    fn p(x: f64, z: f64) -> Point3 {
        [x, 0.0, z]
    }

    fn close(got: Option<f64>, want: f64) {
        let g = got.unwrap_or_else(|| panic!("no path, want {want}"));
        assert!((g - want).abs() < 1e-9, "got {g}, want {want}");
    }

    #[test]
    fn open_room_is_the_straight_line() {
        let m = map_from(10.0, 10.0, |_, _| true);
        let g = ExactGeodesic::new(&m);
        // The outer wall's corners are convex, never reflex.
        assert_eq!(g.corner_count(), 0);
        close(g.distance(p(1.0, 1.0), p(8.0, 5.0)), 65f64.sqrt());
        // The map's border edges belong to the closed region.
        close(g.distance(p(0.0, 0.0), p(10.0, 10.0)), 200f64.sqrt());
        assert_eq!(g.distance(p(-0.01, 1.0), p(5.0, 5.0)), None);
    }

    #[test]
    fn l_corridor_bends_at_the_inner_corner() {
        // Arms z in [0, 2] and x in [8, 10]; blocked square [0, 8] x [2, 10]; inner corner (8, 2).
        let m = map_from(10.0, 10.0, |x, z| z < 2.0 || x > 8.0);
        let g = ExactGeodesic::new(&m);
        assert_eq!(g.corner_count(), 1);
        // (1, 1) -> (8, 2) -> (9, 9): sqrt(7^2 + 1^2) twice.
        close(g.distance(p(1.0, 1.0), p(9.0, 9.0)), 2.0 * 50f64.sqrt());
        close(g.distance(p(9.0, 9.0), p(1.0, 1.0)), 2.0 * 50f64.sqrt());
        // (0.5, 0.5) -> (8, 2) -> (9.5, 6).
        close(g.distance(p(0.5, 0.5), p(9.5, 6.0)), (7.5f64.powi(2) + 1.5f64.powi(2)).sqrt() + (1.5f64.powi(2) + 16.0).sqrt());
        // In sight of each other inside one arm.
        close(g.distance(p(1.0, 1.5), p(8.5, 1.0)), (56.25f64 + 0.25).sqrt());
    }

    #[test]
    fn pillar_is_passed_at_its_corners() {
        // Blocked square [4, 6] x [4, 6] in a 10 m room.
        let m = map_from(10.0, 10.0, |x, z| !(x > 4.0 && x < 6.0 && z > 4.0 && z < 6.0));
        let g = ExactGeodesic::new(&m);
        assert_eq!(g.corner_count(), 4);
        // Straight through the middle is blocked: over two corners, sqrt(5) + 2 + sqrt(5).
        close(g.distance(p(2.0, 5.0), p(8.0, 5.0)), 2.0 + 2.0 * 5f64.sqrt());
        // Through (6, 4) (or (4, 6)): sqrt(26) + sqrt(18); the first leg meets grid vertices
        // every five cells on its way.
        close(g.distance(p(1.0, 3.0), p(9.0, 7.0)), 26f64.sqrt() + 18f64.sqrt());
        let path = g.from_goal(p(9.0, 7.0)).unwrap().path(p(1.0, 3.0)).unwrap();
        assert_eq!(path.len(), 3, "{path:?}");
        assert!(path[1] == [6.0, 4.0] || path[1] == [4.0, 6.0], "{path:?}");
        // Grazing a corner is allowed: the segment passes through vertex (6, 4) diagonally.
        assert!(g.segment_clear([5.0, 3.0], [7.0, 5.0]));
        assert!(g.segment_clear([3.0, 5.0], [5.0, 3.0]));
        close(g.distance(p(5.0, 3.0), p(7.0, 5.0)), 8f64.sqrt());
        // Cutting it is not.
        assert!(!g.segment_clear([5.0, 3.0], [7.0, 5.01]));
        assert!(!g.segment_clear([3.0, 3.0], [5.0, 5.0]));
    }

    #[test]
    fn walled_off_goal_is_unreachable() {
        let m = map_from(6.0, 4.0, |x, _| !(2.9..3.1).contains(&x));
        let g = ExactGeodesic::new(&m);
        assert_eq!(g.distance(p(1.0, 2.0), p(5.0, 2.0)), None);
        close(g.distance(p(4.0, 1.0), p(5.0, 2.0)), 2f64.sqrt());
        // A goal inside the wall is outside the region.
        assert!(g.from_goal(p(3.0, 2.0)).is_none());
    }

    #[test]
    fn segments_may_run_along_a_wall_edge() {
        // A block [1, 3] x [0, 1] standing on the bottom wall of a 4 m room.
        let m = map_from(4.0, 4.0, |x, z| !(x > 1.0 && x < 3.0 && z < 1.0));
        let g = ExactGeodesic::new(&m);
        assert_eq!(g.corner_count(), 2);
        // Exactly along the block's top edge, and along its side.
        assert!(g.segment_clear([0.5, 1.0], [3.5, 1.0]));
        assert!(g.segment_clear([1.0, 0.0], [1.0, 2.0]));
        // A hair below the edge is inside the block.
        assert!(!g.segment_clear([0.5, 1.0], [3.5, 0.999]));
        assert!(!g.segment_clear([1.001, 0.2], [1.001, 2.0]));
        // Over the block: (0.5, 0.5) -> (1, 1) -> (3, 1) -> (3.5, 0.5), the middle leg on the edge.
        close(g.distance(p(0.5, 0.5), p(3.5, 0.5)), 2.0 + 2f64.sqrt());
        let path = g.from_goal(p(3.5, 0.5)).unwrap().path(p(0.5, 0.5)).unwrap();
        assert_eq!(path, vec![[0.5, 0.5], [1.0, 1.0], [3.0, 1.0], [3.5, 0.5]]);
    }

    #[test]
    fn diagonal_only_contact_is_blocked() {
        // Two 2 m squares touching only at (2, 2).
        let m = map_from(4.0, 4.0, |x, z| (x < 2.0 && z < 2.0) || (x > 2.0 && z > 2.0));
        let g = ExactGeodesic::new(&m);
        assert!(!g.segment_clear([1.0, 1.0], [3.0, 3.0]));
        assert!(!g.segment_clear([2.0, 1.0], [2.0, 3.0]));
        assert!(!g.segment_clear([1.0, 2.0], [3.0, 2.0]));
        assert_eq!(g.distance(p(1.0, 1.0), p(3.0, 3.0)), None);
        // Up to the vertex from either side is fine.
        assert!(g.segment_clear([1.0, 1.0], [2.0, 2.0]));
        close(g.distance(p(3.0, 3.0), p(2.5, 2.5)), 0.5 * 2f64.sqrt());
        // With a third free cell at the vertex the passage opens (and the vertex is a corner).
        let mut m3 = m.clone();
        let i = m3.index(40, 39);
        m3.cells[i] = 1;
        let g3 = ExactGeodesic::new(&m3);
        assert!(g3.segment_clear([1.0, 1.0], [3.0, 3.0]));
        close(g3.distance(p(1.0, 1.0), p(3.0, 3.0)), 8f64.sqrt());
    }

    #[test]
    fn pruned_graph_gives_the_unpruned_distances() {
        // Random blocks on a small map: tangency pruning must not change any distance.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for trial in 0..6 {
            let blocks: Vec<[f64; 4]> = (0..6)
                .map(|_| {
                    let (x, z) = (rng.random_range(0.2..2.6), rng.random_range(0.2..2.6));
                    [x, z, x + rng.random_range(0.1..0.8), z + rng.random_range(0.1..0.8)]
                })
                .collect();
            let m = map_from(3.0, 3.0, |x, z| !blocks.iter().any(|b| x > b[0] && x < b[2] && z > b[1] && z < b[3]));
            let (pruned, full) = (ExactGeodesic::build(&m, true), ExactGeodesic::build(&m, false));
            assert!(pruned.edge_count() < full.edge_count() || full.edge_count() == 0);
            let free: Vec<usize> = (0..m.cells.len()).filter(|&i| m.cells[i] != 0).collect();
            let pick = |rng: &mut rand_chacha::ChaCha8Rng| {
                let i = free[rng.random_range(0..free.len())];
                let [x, z] = m.cell_center(i % m.width, i / m.width);
                p(x + rng.random_range(-0.02..0.02), z + rng.random_range(-0.02..0.02))
            };
            for _ in 0..20 {
                let (a, b) = (pick(&mut rng), pick(&mut rng));
                let (dp, df) = (pruned.distance(a, b), full.distance(a, b));
                assert_eq!(dp.is_some(), df.is_some(), "trial {trial}: {a:?} -> {b:?}");
                if let (Some(x), Some(y)) = (dp, df) {
                    assert!((x - y).abs() < 1e-9, "trial {trial}: {a:?} -> {b:?}: {x} vs {y}");
                    assert!(x >= crate::geometry::distance_xz(a, b) - 1e-12);
                }
            }
        }
    }
}

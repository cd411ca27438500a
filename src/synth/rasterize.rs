//! From a layout to what the capture stores: the navigability map, the sparse viewpoint graph
//! and the lattice of observation nodes.

use super::layout::SceneLayout;
use crate::nav::graph::{NavGraph, Viewpoint};
use crate::nav::navmap::NavMap;

/// Blocked border kept around the apartment's bounds, metres.
const MARGIN: f64 = 0.25;

/// Footprints (x0, z0, x1, z1) that block the floor: walls, and objects standing on the floor.
fn obstacles(layout: &SceneLayout) -> Vec<[f64; 4]> {
    let mut out: Vec<[f64; 4]> = layout.walls.iter().map(|w| [w.min[0], w.min[2], w.max[0], w.max[2]]).collect();
    for o in &layout.objects {
        if o.parts.is_empty() {
            continue;
        }
        let b = o.bounds();
        if b.min[1] <= layout.floor_y + 0.02 {
            out.push([b.min[0], b.min[2], b.max[0], b.max[2]]);
        }
    }
    out
}

pub fn navmap(layout: &SceneLayout, resolution: f64, agent_radius: f64) -> NavMap {
    let res = if resolution.is_finite() && resolution > 1e-3 { resolution } else { 0.05 };
    let r = if agent_radius.is_finite() { agent_radius.max(0.0) } else { 0.0 };
    // Origin on a multiple of the resolution, so maps of the same layout line up.
    let ox = ((layout.bounds_min[0] - MARGIN) / res).floor() * res;
    let oz = ((layout.bounds_min[1] - MARGIN) / res).floor() * res;
    let width = (((layout.bounds_max[0] + MARGIN - ox) / res).ceil().max(1.0) as usize).min(20_000);
    let height = (((layout.bounds_max[1] + MARGIN - oz) / res).ceil().max(1.0) as usize).min(20_000);
    let mut map = NavMap::new_blocked(0, layout.floor_y, [ox, oz], res, width, height, r);
    for row in 0..height {
        for col in 0..width {
            let [x, z] = map.cell_center(col, row);
            let inside = x > layout.bounds_min[0] && x < layout.bounds_max[0] && z > layout.bounds_min[1] && z < layout.bounds_max[1];
            let i = map.index(col, row);
            map.cells[i] = inside as u8;
        }
    }
    // Erode: clear every cell whose centre is within r of an obstacle footprint.
    for [x0, z0, x1, z1] in obstacles(layout) {
        let c0 = (((x0 - r - ox) / res).floor().max(0.0) as usize).min(width);
        let c1 = (((x1 + r - ox) / res).ceil().max(0.0) as usize).min(width);
        let r0 = (((z0 - r - oz) / res).floor().max(0.0) as usize).min(height);
        let r1 = (((z1 + r - oz) / res).ceil().max(0.0) as usize).min(height);
        for row in r0..r1 {
            for col in c0..c1 {
                let [x, z] = map.cell_center(col, row);
                let dx = (x0 - x).max(x - x1).max(0.0);
                let dz = (z0 - z).max(z - z1).max(0.0);
                if dx * dx + dz * dz <= r * r {
                    let i = map.index(col, row);
                    map.cells[i] = 0;
                }
            }
        }
    }
    keep_largest_component(&mut map);
    map
}

/// 4-connected component labels (0 = blocked); returns (labels, sizes indexed by label - 1).
fn components(map: &NavMap) -> (Vec<u32>, Vec<usize>) {
    let (w, h) = (map.width, map.height);
    let mut label = vec![0u32; w * h];
    let mut sizes = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if map.cells[start] == 0 || label[start] != 0 {
            continue;
        }
        let id = sizes.len() as u32 + 1;
        label[start] = id;
        stack.push(start);
        let mut n = 0;
        while let Some(c) = stack.pop() {
            n += 1;
            for k in crate::nav::navmap::neighbours4(c, w, h) {
                if map.cells[k] != 0 && label[k] == 0 {
                    label[k] = id;
                    stack.push(k);
                }
            }
        }
        sizes.push(n);
    }
    (label, sizes)
}

pub(crate) fn keep_largest_component(map: &mut NavMap) {
    let (label, sizes) = components(map);
    // First largest in row-major order: deterministic on ties.
    let Some(best) = (0..sizes.len()).max_by(|&a, &b| sizes[a].cmp(&sizes[b]).then(b.cmp(&a))) else { return };
    let keep = best as u32 + 1;
    for (c, l) in map.cells.iter_mut().zip(&label) {
        *c = (*l == keep) as u8;
    }
}

/// Distance (metres, chamfer approximation) from each free cell to the nearest blocked cell.
fn clearance(map: &NavMap) -> Vec<f64> {
    let (w, h) = (map.width, map.height);
    let big = 1e9;
    let mut d: Vec<f64> = map.cells.iter().map(|&c| if c == 0 { 0.0 } else { big }).collect();
    let (a, b) = (1.0, std::f64::consts::SQRT_2);
    for row in 0..h {
        for col in 0..w {
            let i = row * w + col;
            let mut v = d[i];
            if col > 0 {
                v = v.min(d[i - 1] + a);
            }
            if row > 0 {
                v = v.min(d[i - w] + a);
                if col > 0 {
                    v = v.min(d[i - w - 1] + b);
                }
                if col + 1 < w {
                    v = v.min(d[i - w + 1] + b);
                }
            }
            d[i] = v;
        }
    }
    for row in (0..h).rev() {
        for col in (0..w).rev() {
            let i = row * w + col;
            let mut v = d[i];
            if col + 1 < w {
                v = v.min(d[i + 1] + a);
            }
            if row + 1 < h {
                v = v.min(d[i + w] + a);
                if col + 1 < w {
                    v = v.min(d[i + w + 1] + b);
                }
                if col > 0 {
                    v = v.min(d[i + w - 1] + b);
                }
            }
            d[i] = v;
        }
    }
    d.iter().map(|v| v.min(1e6) * map.resolution).collect()
}

/// Target spacing between viewpoints inside a room.
const VP_SPACING: f64 = 2.0;
/// Longest edge of the graph.
const MAX_EDGE: f64 = 3.5;
/// Longest step when bridging components along a free path.
const BRIDGE_STEP: f64 = 2.0;

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

pub fn nav_graph(layout: &SceneLayout, map: &NavMap) -> NavGraph {
    if map.cells.len() != map.width * map.height || map.free_count() == 0 {
        return NavGraph::default();
    }
    let mut pts: Vec<[f64; 2]> = Vec::new();
    // One viewpoint in every doorway (snapped onto the free space).
    for door in &layout.doors {
        let [x, z] = door.center;
        let p = if map.is_navigable_xz(x, z) { Some([x, z]) } else { map.nearest_free(x, z, 0.4) };
        if let Some(p) = p {
            if pts.iter().all(|q| dist(*q, p) > 0.3) {
                pts.push(p);
            }
        }
    }
    // Rooms: the most open cell first, then farthest-point sampling until every new point
    // would be closer than VP_SPACING to an existing one.
    let clr = clearance(map);
    for room in &layout.rooms {
        let centre = [(room.min[0] + room.max[0]) / 2.0, (room.min[1] + room.max[1]) / 2.0];
        sample_region(map, &clr, |x, z| room.contains(x, z), centre, &mut pts);
    }
    finish_graph(map, pts)
}

/// The graph of a map alone (no rooms or doors known, as for a recorded mesh): the whole free
/// space sampled as one region, from its most open cell nearest the map's centre, then
/// bridged and joined as `nav_graph` does.
pub fn nav_graph_of_map(map: &NavMap) -> NavGraph {
    if map.cells.len() != map.width * map.height || map.free_count() == 0 {
        return NavGraph::default();
    }
    let clr = clearance(map);
    let centre = map.cell_center(map.width / 2, map.height / 2);
    let mut pts = Vec::new();
    sample_region(map, &clr, |_, _| true, centre, &mut pts);
    finish_graph(map, pts)
}

/// The most open cell of a region first, then farthest-point sampling until every new point
/// would be closer than VP_SPACING to an existing one.
fn sample_region(map: &NavMap, clr: &[f64], contains: impl Fn(f64, f64) -> bool, centre: [f64; 2], pts: &mut Vec<[f64; 2]>) {
    let mut cells = Vec::new();
    for row in 0..map.height {
        for col in 0..map.width {
            let i = map.index(col, row);
            if map.cells[i] == 0 {
                continue;
            }
            let [x, z] = map.cell_center(col, row);
            if contains(x, z) {
                cells.push(i);
            }
        }
    }
    if cells.is_empty() {
        return;
    }
    let max_clr = cells.iter().map(|&i| clr[i]).fold(0.0, f64::max);
    let thresh = (0.6 * max_clr).min(0.45);
    let cand: Vec<[f64; 2]> = cells
        .iter()
        .filter(|&&i| clr[i] >= thresh)
        .map(|&i| map.cell_center(i % map.width, i / map.width))
        .collect();
    let first = cells
        .iter()
        .copied()
        .min_by(|&a, &b| {
            let (pa, pb) = (map.cell_center(a % map.width, a / map.width), map.cell_center(b % map.width, b / map.width));
            // Most clearance (capped, so the middle of a big room doesn't win by default), then nearest the centre.
            clr[b].min(0.8).total_cmp(&clr[a].min(0.8)).then(dist(pa, centre).total_cmp(&dist(pb, centre)))
        })
        .map(|i| map.cell_center(i % map.width, i / map.width));
    let Some(first) = first else { return };
    pts.push(first);
    loop {
        let mut best: Option<([f64; 2], f64)> = None;
        for &c in &cand {
            let d = pts.iter().map(|&q| dist(q, c)).fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(_, bd)| d > bd) {
                best = Some((c, d));
            }
        }
        match best {
            Some((c, d)) if d > VP_SPACING => pts.push(c),
            _ => break,
        }
    }
}

fn finish_graph(map: &NavMap, mut pts: Vec<[f64; 2]>) -> NavGraph {
    bridge_components(map, &mut pts);
    let edges = edges_of(map, &pts);
    NavGraph {
        viewpoints: pts
            .iter()
            .enumerate()
            .map(|(i, p)| Viewpoint { id: format!("vp_{i:03}"), position: [p[0], map.floor_y, p[1]], floor: map.floor })
            .collect(),
        edges,
    }
}

fn edges_of(map: &NavMap, pts: &[[f64; 2]]) -> Vec<[usize; 2]> {
    let mut edges = Vec::new();
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            if dist(pts[i], pts[j]) < MAX_EDGE && map.segment_free(pts[i], pts[j]) {
                edges.push([i, j]);
            }
        }
    }
    edges
}

fn union_labels(n: usize, edges: &[[usize; 2]]) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for &[a, b] in edges {
        let (ra, rb) = (find(&mut p, a), find(&mut p, b));
        if ra != rb {
            p[ra.max(rb)] = ra.min(rb);
        }
    }
    (0..n).map(|i| find(&mut p, i)).collect()
}

/// Join graph components: walk the grid from the first viewpoint's component to the nearest
/// viewpoint of another, and drop viewpoints along that path (string-pulled, each step free).
fn bridge_components(map: &NavMap, pts: &mut Vec<[f64; 2]>) {
    for _ in 0..1000 {
        let edges = edges_of(map, pts);
        let lab = union_labels(pts.len(), &edges);
        if lab.iter().all(|&l| l == lab[0]) {
            return;
        }
        let cell_idx = |p: [f64; 2]| map.cell_of(p[0], p[1]).map(|(c, r)| map.index(c, r));
        let mut owner = vec![usize::MAX; map.cells.len()];
        for (i, p) in pts.iter().enumerate() {
            if let Some(c) = cell_idx(*p) {
                if owner[c] == usize::MAX {
                    owner[c] = i;
                }
            }
        }
        // Multi-source BFS from the main component's cells.
        let mut prev = vec![usize::MAX; map.cells.len()];
        let mut queue = std::collections::VecDeque::new();
        for (i, p) in pts.iter().enumerate() {
            if lab[i] == lab[0] {
                if let Some(c) = cell_idx(*p) {
                    if prev[c] == usize::MAX {
                        prev[c] = c;
                        queue.push_back(c);
                    }
                }
            }
        }
        let mut target = None;
        while let Some(c) = queue.pop_front() {
            if owner[c] != usize::MAX && lab[owner[c]] != lab[0] {
                target = Some(c);
                break;
            }
            let (col, row) = (c % map.width, c / map.width);
            let mut nbrs = [usize::MAX; 4];
            if col > 0 {
                nbrs[0] = c - 1;
            }
            if col + 1 < map.width {
                nbrs[1] = c + 1;
            }
            if row > 0 {
                nbrs[2] = c - map.width;
            }
            if row + 1 < map.height {
                nbrs[3] = c + map.width;
            }
            for k in nbrs {
                if k != usize::MAX && map.cells[k] != 0 && prev[k] == usize::MAX {
                    prev[k] = c;
                    queue.push_back(k);
                }
            }
        }
        let Some(t) = target else {
            // Unreachable viewpoints (cannot happen on one free component): drop them.
            let keep: Vec<[f64; 2]> = pts.iter().zip(&lab).filter(|(_, &l)| l == lab[0]).map(|(p, _)| *p).collect();
            *pts = keep;
            continue;
        };
        // Path from the target back to a main-component cell.
        let mut path = vec![t];
        let mut c = t;
        while prev[c] != c {
            c = prev[c];
            path.push(c);
        }
        let mut route: Vec<[f64; 2]> = path.iter().map(|&c| map.cell_center(c % map.width, c / map.width)).collect();
        route[0] = pts[owner[t]];
        if let Some(&main) = pts.iter().zip(&lab).find(|(p, &l)| l == lab[0] && cell_idx(**p) == Some(c)).map(|(p, _)| p) {
            let last = route.len() - 1;
            route[last] = main;
        }
        let mut cur = 0;
        let mut added = false;
        while cur + 1 < route.len() {
            let mut next = cur + 1;
            for j in cur + 1..route.len() {
                if dist(route[cur], route[j]) > BRIDGE_STEP {
                    break;
                }
                if map.segment_free(route[cur], route[j]) {
                    next = j;
                }
            }
            if next == route.len() - 1 {
                break;
            }
            pts.push(route[next]);
            added = true;
            cur = next;
        }
        if !added && !map.segment_free(route[0], route[route.len() - 1]) {
            return;
        }
    }
}

pub fn lattice(map: &NavMap, spacing: f64) -> Vec<[f64; 3]> {
    let s = if spacing.is_finite() && spacing > 1e-3 { spacing } else { 0.5 };
    let (x0, z0) = (map.origin[0], map.origin[1]);
    let (x1, z1) = (x0 + map.width as f64 * map.resolution, z0 + map.height as f64 * map.resolution);
    let (k0, k1) = ((x0 / s).ceil() as i64, (x1 / s).floor() as i64);
    let (m0, m1) = ((z0 / s).ceil() as i64, (z1 / s).floor() as i64);
    let mut out = Vec::new();
    for m in m0..=m1 {
        for k in k0..=k1 {
            let (x, z) = (k as f64 * s, m as f64 * s);
            if map.is_navigable_xz(x, z) {
                out.push([x, map.floor_y, z]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::generate::{generate_layout, GenerateOptions};

    fn layouts() -> Vec<SceneLayout> {
        (0..6).map(|s| generate_layout(&format!("synth_{s:02}"), 1000 + s, &GenerateOptions::default())).collect()
    }

    fn free_rects(layout: &SceneLayout) -> Vec<[f64; 4]> {
        obstacles(layout)
    }

    #[test]
    fn free_space_is_one_component_covering_every_room_and_doorway() {
        for layout in layouts() {
            let map = navmap(&layout, 0.05, 0.18);
            let (_, sizes) = components(&map);
            assert_eq!(sizes.len(), 1, "{}", layout.scene_id);
            // Every room and every doorway keeps navigable space.
            for room in &layout.rooms {
                let mut n = 0;
                for row in 0..map.height {
                    for col in 0..map.width {
                        let [x, z] = map.cell_center(col, row);
                        n += (room.contains(x, z) && map.is_free_cell(col, row)) as usize;
                    }
                }
                assert!(n as f64 * 0.0025 > 1.0, "{} room {} has {n} free cells", layout.scene_id, room.id);
            }
            for d in &layout.doors {
                assert!(map.is_navigable_xz(d.center[0], d.center[1]), "{} door {:?}", layout.scene_id, d.center);
            }
            // Blocked margin around the bounds.
            for col in 0..map.width {
                assert!(!map.is_free_cell(col, 0) && !map.is_free_cell(col, map.height - 1));
            }
            // Cells near obstacles are blocked.
            for [x0, z0, x1, z1] in free_rects(&layout) {
                let (cx, cz) = ((x0 + x1) / 2.0, (z0 + z1) / 2.0);
                assert!(!map.is_navigable_xz(cx, cz));
            }
        }
    }

    #[test]
    fn viewpoints_are_navigable_spaced_and_connected() {
        for layout in layouts() {
            let map = navmap(&layout, 0.05, 0.18);
            let g = nav_graph(&layout, &map);
            assert!(g.viewpoints.len() >= layout.rooms.len());
            for (i, v) in g.viewpoints.iter().enumerate() {
                assert_eq!(v.id, format!("vp_{i:03}"));
                assert!(map.is_navigable(v.position), "{} {v:?}", layout.scene_id);
                assert_eq!(v.position[1], layout.floor_y);
            }
            for room in &layout.rooms {
                assert!(g.viewpoints.iter().any(|v| room.contains(v.position[0], v.position[2])), "{} room {}", layout.scene_id, room.id);
            }
            for d in &layout.doors {
                assert!(g.viewpoints.iter().any(|v| dist([v.position[0], v.position[2]], d.center) < 0.3));
            }
            for &[a, b] in &g.edges {
                assert!(a < b);
                let (p, q) = (g.viewpoints[a].position, g.viewpoints[b].position);
                assert!(dist([p[0], p[2]], [q[0], q[2]]) < MAX_EDGE);
                assert!(map.segment_free([p[0], p[2]], [q[0], q[2]]));
            }
            let lab = union_labels(g.viewpoints.len(), &g.edges);
            assert!(lab.iter().all(|&l| l == lab[0]), "{} graph disconnected", layout.scene_id);
            // Nearest-neighbour spacing in the Matterport range.
            let mut nn = Vec::new();
            for (i, v) in g.viewpoints.iter().enumerate() {
                let d = g
                    .viewpoints
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, w)| dist([v.position[0], v.position[2]], [w.position[0], w.position[2]]))
                    .fold(f64::INFINITY, f64::min);
                nn.push(d);
            }
            let mean = nn.iter().sum::<f64>() / nn.len() as f64;
            assert!((1.0..3.0).contains(&mean), "{} mean nn {mean}", layout.scene_id);
        }
    }

    #[test]
    fn lattice_is_navigable_aligned_and_ordered() {
        let layout = &layouts()[0];
        let map = navmap(layout, 0.05, 0.18);
        let pts = lattice(&map, 0.5);
        assert!(pts.len() > 50);
        for w in pts.windows(2) {
            assert!((w[0][2], w[0][0]) < (w[1][2], w[1][0]));
        }
        for p in &pts {
            assert!(map.is_navigable(*p));
            for k in [0, 2] {
                assert!((p[k] / 0.5 - (p[k] / 0.5).round()).abs() < 1e-9);
            }
        }
        assert_eq!(pts, lattice(&navmap(layout, 0.05, 0.18), 0.5));
    }

    #[test]
    fn deterministic() {
        let a = generate_layout("s", 7, &GenerateOptions::default());
        let b = generate_layout("s", 7, &GenerateOptions::default());
        let (ma, mb) = (navmap(&a, 0.05, 0.18), navmap(&b, 0.05, 0.18));
        assert_eq!(ma, mb);
        assert_eq!(ma.cells, mb.cells);
        assert_eq!(nav_graph(&a, &ma), nav_graph(&b, &mb));
    }
}

//! ETPNav's topological map (`GraphMap` in vlnce_baselines/models/graph_utils.py): visited
//! nodes, ghost (predicted, unvisited) nodes, Euclidean-weighted edges and the planner's
//! graph inputs.
//!
//! Rules carried over from ETPNav:
//! * a visited node is added at the agent's position at every planning step and never merged;
//!   it is connected to the previous step's node (`prev_vp`, which ETPNav sets to the front
//!   node the agent left from, not the node it was at);
//! * each waypoint is localised by 3-D Euclidean distance (`_localize`, threshold `loc_noise` =
//!   0.5 m, a distance equal to the threshold still matches): near a visited node it adds an
//!   edge (the current node itself is among the candidates, which gives a self-loop that changes
//!   no path and is dropped here); else near a ghost's mean position it merges into that ghost
//!   (positions and features averaged, the current node appended to its fronts); else it is a
//!   new ghost;
//! * shortest paths over visited nodes (Dijkstra; networkx's `all_pairs_dijkstra`);
//! * planner inputs with the stop node at index 0, then visited nodes, then ghosts, in creation
//!   order (`_nav_gmap_variable`), distances divided by MAX_DIST = 30, steps by MAX_STEP = 10.

use crate::geometry::{distance3, Point3};

/// ETPNav's MAX_DIST: every distance the planner sees is divided by it.
pub const MAX_DIST: f64 = 30.0;
/// ETPNav's MAX_STEP for the path-step feature.
pub const MAX_STEP: f64 = 10.0;
/// ETPNav's `IL.loc_noise`.
pub const LOC_THRESHOLD: f64 = 0.5;

#[derive(Debug, Clone, PartialEq)]
pub struct VisitedNode {
    pub position: Point3,
    pub embed: Vec<f32>,
    /// Planning step (1-based, ETPNav's `stepk + 1`) at which the node was added.
    pub step: usize,
    /// Stop probability the planner gave while the agent stood here.
    pub stop_score: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Ghost {
    /// ETPNav's `g{ghost_cnt}` counter: unique within an episode, never reused.
    pub id: usize,
    pub positions: Vec<Point3>,
    pub mean: Point3,
    pub embed_sum: Vec<f32>,
    pub count: usize,
    /// Visited nodes that predicted this ghost, in order.
    pub fronts: Vec<usize>,
}

impl Ghost {
    pub fn embed(&self) -> Vec<f32> {
        let n = self.count.max(1) as f32;
        self.embed_sum.iter().map(|v| v / n).collect()
    }
}

/// What became of one waypoint in an update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Localised {
    /// Within the threshold of a visited node: an edge to it (or the current node itself).
    Visited(usize),
    /// Merged into an existing ghost (by id).
    Merged(usize),
    /// A new ghost (by id).
    New(usize),
}

/// One entry of the planner's node list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entry {
    Stop,
    Node(usize),
    Ghost(usize),
}

#[derive(Debug, Clone, Default)]
pub struct TopoMap {
    pub nodes: Vec<VisitedNode>,
    /// Live ghosts in creation order (chosen ghosts are removed: ETPNav's `consume_ghost`).
    pub ghosts: Vec<Ghost>,
    /// Undirected edges (a < b) with Euclidean weights.
    pub edges: Vec<(usize, usize, f64)>,
    pub ghost_count: usize,
    pub threshold: f64,
    /// Mean positions of the ghosts the agent went for (removed from `ghosts`).
    pub consumed: Vec<Point3>,
    dist: Vec<Vec<f64>>,
    next: Vec<Vec<Option<usize>>>,
}

impl TopoMap {
    pub fn new(threshold: f64) -> Self {
        TopoMap { threshold, ..Default::default() }
    }

    fn add_edge(&mut self, a: usize, b: usize) {
        if a == b {
            return;
        }
        let (a, b) = (a.min(b), a.max(b));
        let w = distance3(self.nodes[a].position, self.nodes[b].position);
        // networkx's add_edge overwrites the weight of an existing edge; positions never move,
        // so the weight is the same
        if !self.edges.iter().any(|&(x, y, _)| x == a && y == b) {
            self.edges.push((a, b, w));
        }
    }

    /// Nearest entry within the threshold; the first of equals wins (ETPNav's strict `<`).
    fn localise<'a>(&self, q: Point3, pts: impl Iterator<Item = (usize, Point3)> + 'a) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (k, p) in pts {
            let d = distance3(q, p);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((k, d));
            }
        }
        best.filter(|&(_, d)| d <= self.threshold).map(|(k, _)| k)
    }

    /// ETPNav's `update_graph`: add the visited node, localise the waypoints, recompute paths.
    /// Returns the new node's index and what became of each waypoint.
    pub fn update(&mut self, prev: Option<usize>, step: usize, position: Point3, embed: Vec<f32>, waypoints: &[(Point3, Vec<f32>)]) -> (usize, Vec<Localised>) {
        let cur = self.nodes.len();
        self.nodes.push(VisitedNode { position, embed, step, stop_score: None });
        if let Some(p) = prev.filter(|&p| p < cur) {
            self.add_edge(p, cur);
        }
        let mut out = Vec::with_capacity(waypoints.len());
        for (pos, emb) in waypoints {
            if let Some(n) = self.localise(*pos, self.nodes.iter().enumerate().map(|(i, n)| (i, n.position))) {
                self.add_edge(cur, n);
                out.push(Localised::Visited(n));
                continue;
            }
            match self.localise(*pos, self.ghosts.iter().enumerate().map(|(i, g)| (i, g.mean))) {
                Some(gi) => {
                    let g = &mut self.ghosts[gi];
                    g.positions.push(*pos);
                    let n = g.positions.len() as f64;
                    let mut m = [0.0; 3];
                    for p in &g.positions {
                        for k in 0..3 {
                            m[k] += p[k] / n;
                        }
                    }
                    g.mean = m;
                    if g.embed_sum.len() == emb.len() {
                        for (s, v) in g.embed_sum.iter_mut().zip(emb) {
                            *s += v;
                        }
                    }
                    g.count += 1;
                    g.fronts.push(cur);
                    out.push(Localised::Merged(g.id));
                }
                None => {
                    let id = self.ghost_count;
                    self.ghost_count += 1;
                    self.ghosts.push(Ghost { id, positions: vec![*pos], mean: *pos, embed_sum: emb.clone(), count: 1, fronts: vec![cur] });
                    out.push(Localised::New(id));
                }
            }
        }
        self.recompute_paths();
        (cur, out)
    }

    pub fn ghost(&self, id: usize) -> Option<&Ghost> {
        self.ghosts.iter().find(|g| g.id == id)
    }

    /// ETPNav's `delete_ghost` (the chosen ghost is consumed).
    pub fn remove_ghost(&mut self, id: usize) {
        if let Some(g) = self.ghost(id) {
            self.consumed.push(g.mean);
        }
        self.ghosts.retain(|g| g.id != id);
    }

    /// Dijkstra from every visited node (graphs have at most a few dozen nodes). Ties keep
    /// the first path found, visiting nodes in index order, so paths are deterministic.
    fn recompute_paths(&mut self) {
        let n = self.nodes.len();
        let mut adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for &(a, b, w) in &self.edges {
            adj[a].push((b, w));
            adj[b].push((a, w));
        }
        self.dist = vec![vec![f64::INFINITY; n]; n];
        self.next = vec![vec![None; n]; n];
        for s in 0..n {
            let dist = &mut self.dist[s];
            let mut prev: Vec<Option<usize>> = vec![None; n];
            let mut done = vec![false; n];
            dist[s] = 0.0;
            loop {
                let mut u = None;
                for i in 0..n {
                    if !done[i] && dist[i].is_finite() && u.is_none_or(|j: usize| dist[i] < dist[j]) {
                        u = Some(i);
                    }
                }
                let Some(u) = u else { break };
                done[u] = true;
                for &(v, w) in &adj[u] {
                    if dist[u] + w < dist[v] {
                        dist[v] = dist[u] + w;
                        prev[v] = Some(u);
                    }
                }
            }
            // first hop from s towards every target
            for t in 0..n {
                if t == s || !dist[t].is_finite() {
                    continue;
                }
                let mut c = t;
                while let Some(p) = prev[c] {
                    if p == s {
                        break;
                    }
                    c = p;
                }
                self.next[s][t] = Some(c);
            }
        }
    }

    /// Graph distance between visited nodes (INFINITY when disconnected).
    pub fn shortest_dist(&self, a: usize, b: usize) -> f64 {
        self.dist.get(a).and_then(|r| r.get(b)).copied().unwrap_or(f64::INFINITY)
    }

    /// Node sequence from `a` to `b`, both included (networkx's shortest_path); None when
    /// disconnected.
    pub fn shortest_path(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        if a >= self.nodes.len() || b >= self.nodes.len() {
            return None;
        }
        let mut path = vec![a];
        let mut c = a;
        while c != b {
            c = self.next[c][b]?;
            path.push(c);
            if path.len() > self.nodes.len() {
                return None;
            }
        }
        Some(path)
    }

    /// ETPNav's `front_to_ghost_dist`: the nearest front (Euclidean, first of equals) and its
    /// distance to the ghost's mean position.
    pub fn front_of(&self, ghost: &Ghost) -> (f64, usize) {
        let mut best = (f64::INFINITY, ghost.fronts.first().copied().unwrap_or(0));
        for &f in &ghost.fronts {
            let d = distance3(self.nodes[f].position, ghost.mean);
            if d < best.0 {
                best = (d, f);
            }
        }
        best
    }

    /// Planner entries: stop, visited nodes, live ghosts.
    pub fn entries(&self) -> Vec<Entry> {
        let mut v = vec![Entry::Stop];
        v.extend((0..self.nodes.len()).map(Entry::Node));
        v.extend(self.ghosts.iter().map(|g| Entry::Ghost(g.id)));
        v
    }

    /// The (N x N) pair distances of `_nav_gmap_variable`, divided by MAX_DIST: node-node by
    /// graph distance, node-ghost through the ghost's nearest front, ghost-ghost through both
    /// fronts; the stop node's row and column are 0.
    pub fn pair_distances(&self, entries: &[Entry]) -> Vec<f64> {
        let n = entries.len();
        let mut m = vec![0.0; n * n];
        let fronts: Vec<Option<(f64, usize)>> = entries
            .iter()
            .map(|e| match e {
                Entry::Ghost(id) => self.ghost(*id).map(|g| self.front_of(g)),
                _ => None,
            })
            .collect();
        for j in 1..n {
            for k in j + 1..n {
                let d = match (entries[j], entries[k]) {
                    (Entry::Node(a), Entry::Node(b)) => self.shortest_dist(a, b),
                    (Entry::Node(a), Entry::Ghost(_)) => fronts[k].map_or(f64::INFINITY, |(fd, f)| self.shortest_dist(a, f) + fd),
                    (Entry::Ghost(_), Entry::Node(b)) => fronts[j].map_or(f64::INFINITY, |(fd, f)| self.shortest_dist(b, f) + fd),
                    (Entry::Ghost(_), Entry::Ghost(_)) => match (fronts[j], fronts[k]) {
                        (Some((d1, f1)), Some((d2, f2))) => d1 + self.shortest_dist(f1, f2) + d2,
                        _ => f64::INFINITY,
                    },
                    _ => 0.0,
                };
                m[j * n + k] = d / MAX_DIST;
                m[k * n + j] = d / MAX_DIST;
            }
        }
        m
    }

    /// ETPNav's `get_pos_fts` (7-d per entry) relative to the agent at visited node `cur`,
    /// position `pos`, heading `heading` (Habitat convention).
    pub fn position_features(&self, entries: &[Entry], cur: usize, pos: Point3, heading: f64) -> Vec<[f64; 7]> {
        entries
            .iter()
            .map(|e| {
                let (target, path_dist, steps) = match e {
                    // ETPNav gives the stop node angles (0, 0) and distances 0
                    Entry::Stop => return angle_features(0.0, 0.0, [0.0; 3]),
                    Entry::Node(v) => {
                        let steps = self.shortest_path(cur, *v).map_or(0, |p| p.len());
                        (self.nodes[*v].position, self.shortest_dist(cur, *v), steps as f64)
                    }
                    Entry::Ghost(id) => {
                        let Some(g) = self.ghost(*id) else { return angle_features(0.0, 0.0, [0.0; 3]) };
                        let (fd, f) = self.front_of(g);
                        let steps = self.shortest_path(cur, f).map_or(0, |p| p.len()) + 1;
                        (g.mean, self.shortest_dist(cur, f) + fd, steps as f64)
                    }
                };
                let (h, el, d) = relative_heading_elevation(pos, target, heading);
                angle_features(h, el, [d / MAX_DIST, path_dist / MAX_DIST, steps / MAX_STEP])
            })
            .collect()
    }
}

fn angle_features(h: f64, el: f64, d: [f64; 3]) -> [f64; 7] {
    [h.sin(), h.cos(), el.sin(), el.cos(), d[0], d[1], d[2]]
}

/// `calculate_vp_rel_pos_fts(.., to_clock=True)`: the clockwise heading of `b` seen from `a`
/// relative to `base`, the "elevation" and the 3-D distance. ETPNav's elevation is
/// arcsin(dz / dist) (the horizontal z offset, not the height; its comment blames the
/// simulator's transposed axes); kept as is, since its planner was trained with it.
pub fn relative_heading_elevation(a: Point3, b: Point3, base: f64) -> (f64, f64, f64) {
    let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    let xz = (dx * dx + dz * dz).sqrt().max(1e-8);
    let xyz = (dx * dx + dy * dy + dz * dz).sqrt().max(1e-8);
    let mut h = (-dx / xz).clamp(-1.0, 1.0).asin();
    if b[2] > a[2] {
        h = std::f64::consts::PI - h;
    }
    h -= base;
    let h = 2.0 * std::f64::consts::PI - h;
    let el = (dz / xyz).clamp(-1.0, 1.0).asin();
    (h, el, xyz)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, z: f64) -> Point3 {
        [x, 0.0, z]
    }

    fn wp(x: f64, z: f64, f: f32) -> (Point3, Vec<f32>) {
        (p(x, z), vec![f, 2.0 * f])
    }

    #[test]
    fn first_step_makes_ghosts_and_merges_within_threshold() {
        let mut m = TopoMap::new(LOC_THRESHOLD);
        let (cur, out) = m.update(None, 1, p(0.0, 0.0), vec![0.0, 0.0], &[wp(0.0, -2.0, 1.0), wp(2.0, 0.0, 3.0), wp(0.3, -2.0, 5.0)]);
        assert_eq!(cur, 0);
        // the third lies 0.3 m from the first ghost: merged (positions and features averaged)
        assert_eq!(out, vec![Localised::New(0), Localised::New(1), Localised::Merged(0)]);
        let g = m.ghost(0).unwrap();
        assert!((g.mean[0] - 0.15).abs() < 1e-12 && (g.mean[2] + 2.0).abs() < 1e-12);
        assert_eq!(g.embed(), vec![3.0, 6.0]);
        assert_eq!(g.fronts, vec![0, 0]);
        assert_eq!(m.ghosts.len(), 2);
        assert!(m.edges.is_empty());
    }

    #[test]
    fn threshold_is_inclusive_and_new_ghost_beyond_it() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, p(0.0, 0.0), vec![], &[wp(0.0, -2.0, 1.0)]);
        let (_, out) = m.update(Some(0), 2, p(0.0, -1.0), vec![], &[wp(0.5, -2.0, 1.0), wp(0.0, -2.51, 1.0)]);
        assert_eq!(out[0], Localised::Merged(0));
        // 0.51 m from the ghost's new mean (0.25, -2): a new ghost
        assert_eq!(out[1], Localised::New(1));
    }

    #[test]
    fn waypoint_near_a_visited_node_adds_an_edge_not_a_ghost() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, p(0.0, 0.0), vec![], &[wp(0.0, -2.0, 1.0)]);
        // step 2 from the ghost's front (node 0): the agent is at (0,-2)
        m.remove_ghost(0);
        m.update(Some(0), 2, p(0.0, -2.0), vec![], &[]);
        // step 3 at (2,-2), came from node 1; a waypoint back near node 0 links them
        let (cur, out) = m.update(Some(1), 3, p(2.0, -2.0), vec![], &[wp(0.2, 0.1, 1.0), wp(2.0, -2.3, 1.0)]);
        assert_eq!(cur, 2);
        // the second is within 0.5 m of the current node itself: a self-loop, dropped
        assert_eq!(out, vec![Localised::Visited(0), Localised::Visited(2)]);
        assert_eq!(m.edges.len(), 3);
        assert!(m.ghosts.is_empty());
        // node 2 -> node 0 directly (sqrt(8)) beats going through node 1 (2 + 2)
        assert!((m.shortest_dist(2, 0) - 8f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.shortest_path(2, 0).unwrap(), vec![2, 0]);
        assert_eq!(m.shortest_path(0, 1).unwrap(), vec![0, 1]);
    }

    #[test]
    fn prev_node_edge_and_dijkstra_paths() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, p(0.0, 0.0), vec![], &[]);
        m.update(Some(0), 2, p(0.0, -3.0), vec![], &[]);
        m.update(Some(1), 3, p(4.0, -3.0), vec![], &[]);
        assert_eq!(m.shortest_path(2, 0).unwrap(), vec![2, 1, 0]);
        assert!((m.shortest_dist(0, 2) - 7.0).abs() < 1e-12);
        assert_eq!(m.shortest_path(1, 1).unwrap(), vec![1]);
    }

    #[test]
    fn pair_distances_follow_etpnav_rules() {
        let mut m = TopoMap::new(0.5);
        // node 0 at origin with ghost A 2 m ahead; node 1 at (3,0) (came from 0) with ghost B 1 m right
        m.update(None, 1, p(0.0, 0.0), vec![], &[wp(0.0, -2.0, 1.0)]);
        m.update(Some(0), 2, p(3.0, 0.0), vec![], &[wp(4.0, 0.0, 1.0), wp(1.0, -2.0, 1.0)]);
        // ghost 0 (0,-2) got merged with (1,-2)? 1.0 m away: no, new ghost 2
        let e = m.entries();
        assert_eq!(e, vec![Entry::Stop, Entry::Node(0), Entry::Node(1), Entry::Ghost(0), Entry::Ghost(1), Entry::Ghost(2)]);
        let d = m.pair_distances(&e);
        let n = e.len();
        let at = |j: usize, k: usize| d[j * n + k] * MAX_DIST;
        // stop row and column are zero, matrix symmetric
        for k in 0..n {
            assert_eq!(d[k], 0.0);
            assert_eq!(d[k * n], 0.0);
            for j in 0..n {
                assert_eq!(d[j * n + k], d[k * n + j]);
            }
        }
        assert!((at(1, 2) - 3.0).abs() < 1e-12); // node-node: graph distance
        assert!((at(1, 3) - 2.0).abs() < 1e-12); // node 0 -> ghost 0 via its front node 0
        assert!((at(1, 4) - 4.0).abs() < 1e-12); // node 0 -> node 1 (3) + 1
        // ghost 2 at (1,-2) has front node 1 (sqrt(8) away), not node 0
        assert!((at(1, 5) - (3.0 + 8f64.sqrt())).abs() < 1e-12);
        // ghost-ghost: front distance + graph distance between fronts + front distance
        assert!((at(3, 4) - (2.0 + 3.0 + 1.0)).abs() < 1e-12);
        assert!((at(4, 5) - (1.0 + 0.0 + 8f64.sqrt())).abs() < 1e-12);
    }

    #[test]
    fn merged_ghost_uses_its_nearest_front() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, p(0.0, 0.0), vec![], &[wp(0.0, -3.0, 1.0)]);
        m.update(Some(0), 2, p(0.0, -1.0), vec![], &[wp(0.0, -3.2, 1.0)]);
        let g = m.ghost(0).unwrap();
        assert_eq!(g.fronts, vec![0, 1]);
        let (fd, f) = m.front_of(g);
        assert_eq!(f, 1);
        assert!((fd - 2.1).abs() < 1e-12);
    }

    #[test]
    fn position_features() {
        let mut m = TopoMap::new(0.5);
        m.update(None, 1, p(0.0, 0.0), vec![], &[wp(-2.0, 0.0, 1.0)]);
        let e = m.entries();
        // agent faces -z (heading 0); the ghost is 2 m to the left (-x)
        let f = m.position_features(&e, 0, p(0.0, 0.0), 0.0);
        assert_eq!(f[0], [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        // left = 90 degrees counter-clockwise = 270 clockwise: sin -1, cos 0
        let g = f[2];
        assert!((g[0] + 1.0).abs() < 1e-9 && g[1].abs() < 1e-9, "{g:?}");
        assert!((g[4] - 2.0 / 30.0).abs() < 1e-12);
        assert!((g[5] - 2.0 / 30.0).abs() < 1e-12);
        // path to the front (1 node) + 1
        assert!((g[6] - 0.2).abs() < 1e-12);
        // the current node: one node on its path
        assert!((f[1][6] - 0.1).abs() < 1e-12);
        // a ghost straight ahead with the agent turned left by 90 degrees is on its right
        m.update(Some(0), 2, p(0.0, 1.0), vec![], &[wp(0.0, -2.0, 1.0)]);
        let e = m.entries();
        let f = m.position_features(&e, 1, p(0.0, 1.0), std::f64::consts::FRAC_PI_2);
        let g = f[e.iter().position(|x| *x == Entry::Ghost(1)).unwrap()];
        assert!((g[0] - 1.0).abs() < 1e-9 && g[1].abs() < 1e-9, "{g:?}");
        // elevation is ETPNav's arcsin(dz / dist): -z ahead gives -90 degrees
        assert!((g[2] + 1.0).abs() < 1e-9);
    }
}

/// The map interface: a view onto the map that changes nothing in it.
impl super::SpatialMap for TopoMap {
    fn kind(&self) -> &'static str {
        "topological"
    }

    /// What the map holds, by lengths (not capacities): nodes with their embeddings, ghosts
    /// with their positions, embeddings and fronts, edges, and the path tables.
    fn memory_bytes(&self) -> u64 {
        use std::mem::size_of;
        let f = size_of::<f32>();
        let nodes: usize = self.nodes.iter().map(|n| size_of::<VisitedNode>() + n.embed.len() * f).sum();
        let ghosts: usize = self
            .ghosts
            .iter()
            .map(|g| size_of::<Ghost>() + g.positions.len() * size_of::<Point3>() + g.embed_sum.len() * f + g.fronts.len() * size_of::<usize>())
            .sum();
        let edges = self.edges.len() * size_of::<(usize, usize, f64)>();
        let consumed = self.consumed.len() * size_of::<Point3>();
        let dist: usize = self.dist.iter().map(|r| size_of::<Vec<f64>>() + r.len() * size_of::<f64>()).sum();
        let next: usize = self.next.iter().map(|r| size_of::<Vec<Option<usize>>>() + r.len() * size_of::<Option<usize>>()).sum();
        (size_of::<TopoMap>() + nodes + ghosts + edges + consumed + dist + next) as u64
    }

    fn trace(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": "topological",
            "nodes": self.nodes.len(),
            "ghosts": self.ghosts.len(),
            "ghosts_created": self.ghost_count,
            "ghosts_consumed": self.consumed.len(),
            "edges": self.edges.len(),
            "memory_bytes": super::SpatialMap::memory_bytes(self),
        })
    }

    /// The live ghosts' mean positions, in creation order.
    fn targets(&self) -> Vec<Point3> {
        self.ghosts.iter().map(|g| g.mean).collect()
    }
}

#[cfg(test)]
mod spatial_map_tests {
    use super::*;
    use crate::maps::SpatialMap;

    #[test]
    fn topo_map_through_the_interface() {
        let mut m = TopoMap::new(LOC_THRESHOLD);
        let empty = m.memory_bytes();
        m.update(None, 1, [0.0; 3], vec![0.0; 4], &[([0.0, 0.0, -2.0], vec![1.0; 4]), ([2.0, 0.0, 0.0], vec![1.0; 4])]);
        let maps: [&dyn SpatialMap; 1] = [&m];
        assert_eq!(maps[0].kind(), "topological");
        assert_eq!(maps[0].targets(), vec![[0.0, 0.0, -2.0], [2.0, 0.0, 0.0]]);
        assert!(maps[0].memory_bytes() > empty);
        let t = maps[0].trace();
        assert_eq!((t["nodes"].as_u64(), t["ghosts"].as_u64()), (Some(1), Some(2)));
    }
}

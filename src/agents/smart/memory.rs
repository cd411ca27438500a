//! The spatial memory of one scene: EM-ART over the exploration legs (Algorithm 1), SM-ART's
//! consolidation into a graph (Algorithm 2), the graph's statistics (Table 1) and path planning
//! through matched nodes (Section 3.3.2, "a path in the topological graph that contains all
//! nodes in V").
//!
//! SM-ART's graph is directed (line 166). For planning the edges are used both ways: an
//! exploration leg walked one way is walkable back, and the paper does not say its planner
//! keeps the direction. Edge cost is the straight-line length between the two nodes.

use super::art::{consolidate, ArtError, EmArt, EmArtConfig, InputPattern, Normaliser, Observation, SmArtConfig, SpatialMemory};
use super::explore::Exploration;
use crate::geometry::Point3;
use std::cmp::Ordering;
use std::collections::{BTreeSet, BinaryHeap};

/// How the exploration's embeddings become EM-ART inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalise {
    /// Per-dimension min-max over the scene's exploration ([`Normaliser::MinMax`]).
    MinMax,
    /// `(1 + c) / 2` of each unit embedding ([`Normaliser::Unit`]).
    Unit,
}

/// EM-ART then SM-ART over `ex`, each leg one trajectory; returns the memory and the number of
/// event nodes.
pub fn build(ex: &Exploration, em: EmArtConfig, sm: &SmArtConfig, normalise: Normalise) -> Result<(SpatialMemory, usize), ArtError> {
    let rows = |i: usize| if em.pattern == InputPattern::Pano { ex.pano_at(i) } else { ex.partial_at(i) };
    let normaliser = match normalise {
        Normalise::Unit => Normaliser::Unit,
        Normalise::MinMax => Normaliser::min_max((0..ex.len()).map(rows), ex.dim)?,
    };
    let mut net = EmArt::new(ex.dim, em)?.with_normaliser(normaliser);
    for &(a, b) in &ex.legs {
        let obs: Vec<Observation> = (a..b)
            .map(|i| Observation { embedding: rows(i), heading: ex.headings[i], position: ex.positions[i] })
            .collect();
        net.encode_trajectory(&obs)?;
    }
    let events = net.n_events();
    Ok((consolidate(&net, sm)?, events))
}

/// Table 1's statistics of one graph, with edges taken as undirected (a pair linked either
/// way is one edge), as the paper's "edges per node" counts a node's neighbours.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GraphStats {
    pub nodes: usize,
    pub edges: usize,
    /// Mean length of the undirected edges, metres (0 without edges).
    pub edge_length: f64,
    /// Mean node degree: 2 E / N.
    pub edges_per_node: f64,
}

pub fn undirected_edges(mem: &SpatialMemory) -> Vec<(usize, usize, f64)> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for e in &mem.edges {
        let key = (e.from.min(e.to), e.from.max(e.to));
        if e.from != e.to && seen.insert(key) {
            out.push((key.0, key.1, e.length));
        }
    }
    out
}

pub fn stats(mem: &SpatialMemory) -> GraphStats {
    let edges = undirected_edges(mem);
    let n = mem.nodes.len();
    GraphStats {
        nodes: n,
        edges: edges.len(),
        edge_length: if edges.is_empty() { 0.0 } else { edges.iter().map(|e| e.2).sum::<f64>() / edges.len() as f64 },
        edges_per_node: if n == 0 { 0.0 } else { 2.0 * edges.len() as f64 / n as f64 },
    }
}

/// The node nearest `p` (straight line; ties: the lower index).
pub fn nearest_node(mem: &SpatialMemory, p: Point3) -> Option<usize> {
    let d = |q: &Point3| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
    (0..mem.nodes.len()).min_by(|&a, &b| d(&mem.nodes[a].position).total_cmp(&d(&mem.nodes[b].position)).then(a.cmp(&b)))
}

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Dijkstra over the undirected graph: the node sequence from `a` to `b`, or None.
pub fn shortest_path(mem: &SpatialMemory, a: usize, b: usize) -> Option<Vec<usize>> {
    let n = mem.nodes.len();
    if a >= n || b >= n {
        return None;
    }
    let mut adj = vec![Vec::new(); n];
    for (i, j, len) in undirected_edges(mem) {
        adj[i].push((j, len));
        adj[j].push((i, len));
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    dist[a] = 0.0;
    heap.push(Item(0.0, a));
    while let Some(Item(d, u)) = heap.pop() {
        if d > dist[u] {
            continue;
        }
        if u == b {
            break;
        }
        for &(v, w) in &adj[u] {
            if d + w < dist[v] {
                dist[v] = d + w;
                prev[v] = u;
                heap.push(Item(d + w, v));
            }
        }
    }
    if !dist[b].is_finite() {
        return None;
    }
    let mut path = vec![b];
    while *path.last()? != a {
        path.push(prev[*path.last()?]);
    }
    path.reverse();
    Some(path)
}

/// The path from `start` through every node of `targets` in order (consecutive repeats are
/// one visit). A target the graph cannot reach from the last one reached is skipped and
/// reported, so the agent still goes to the landmarks it can reach.
pub fn plan_through(mem: &SpatialMemory, start: usize, targets: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut path = vec![start];
    let mut skipped = Vec::new();
    for &t in targets {
        let here = *path.last().unwrap_or(&start);
        if t == here {
            continue;
        }
        match shortest_path(mem, here, t) {
            Some(p) => path.extend_from_slice(&p[1..]),
            None => skipped.push(t),
        }
    }
    (path, skipped)
}

#[cfg(test)]
mod tests {
    use super::super::art::{FusionArt, SpatialEdge, SpatialNode};
    use super::*;

    fn graph(positions: &[[f64; 3]], edges: &[(usize, usize)]) -> SpatialMemory {
        let nodes = positions.iter().enumerate().map(|(i, p)| SpatialNode { event: i, embedding: vec![1.0], position: *p }).collect();
        let d = |a: usize, b: usize| ((positions[a][0] - positions[b][0]).powi(2) + (positions[a][2] - positions[b][2]).powi(2)).sqrt();
        let edges = edges.iter().map(|&(from, to)| SpatialEdge { from, to, weight: 0.5, length: d(from, to) }).collect();
        SpatialMemory { nodes, edges, art: FusionArt::new(&[1], &[super::super::art::ChannelParams::PAPER]).unwrap() }
    }

    #[test]
    fn stats_count_a_pair_linked_both_ways_once() {
        // 0 -> 1 and 1 -> 0 (one edge, 3 m), 1 -> 2 (4 m); node 3 alone.
        let g = graph(&[[0.0; 3], [3.0, 0.0, 0.0], [3.0, 0.0, 4.0], [9.0, 0.0, 9.0]], &[(0, 1), (1, 0), (1, 2)]);
        let s = stats(&g);
        assert_eq!((s.nodes, s.edges), (4, 2));
        assert!((s.edge_length - 3.5).abs() < 1e-12 && (s.edges_per_node - 1.0).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn planning_goes_through_targets_in_order_and_skips_unreachable_ones() {
        // A square 0-1-2-3-0 with a long diagonal 0-2, and node 4 unconnected.
        let g = graph(&[[0.0; 3], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [5.0, 0.0, 5.0]], &[(0, 1), (1, 2), (2, 3), (3, 0)]);
        assert_eq!(shortest_path(&g, 0, 2).map(|p| p.len()), Some(3));
        assert_eq!(shortest_path(&g, 0, 4), None);
        let (path, skipped) = plan_through(&g, 0, &[3, 3, 4, 1]);
        assert_eq!(path, vec![0, 3, 0, 1]);
        assert_eq!(skipped, vec![4]);
        assert_eq!(nearest_node(&g, [0.9, 0.0, 0.2]), Some(1));
    }
}

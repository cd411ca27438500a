//! Maps the agents build while they navigate, and the interface a planner or a trace sees
//! without knowing which kind of map an agent keeps.

pub mod grid;
pub mod grid_bench;
pub mod topo;

use crate::geometry::Point3;

/// What every agent map offers beside its own API: a name, its memory, a trace summary and
/// the places a planner could head for next.
pub trait SpatialMap {
    /// "topological" or "grid".
    fn kind(&self) -> &'static str;
    /// Bytes the map holds (its heap contents; an estimate where a map keeps nested vectors).
    fn memory_bytes(&self) -> u64;
    /// A JSON summary for the episode trace.
    fn trace(&self) -> serde_json::Value;
    /// Candidate goals in world coordinates, in a deterministic order: the ghost nodes of a
    /// topological map, the frontier cells' centres of a grid map.
    fn targets(&self) -> Vec<Point3>;
}

//! Navigability and geodesic distance on a floor's occupancy grid.

pub mod exact;
pub mod geodesic;
pub mod graph;
pub mod navmap;

pub use navmap::NavMap;

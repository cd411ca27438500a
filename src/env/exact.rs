//! Exact observations: views rendered at the agent's true pose instead of served from the
//! nearest lattice node of a capture (`[episodes] observations = "exact"`). Only a scene the
//! renderer can draw at any pose has them: `vln synth`'s scenes, rebuilt from their plan
//! (`synth::exact`). They measure the error of lattice replay itself (docs/fidelity.md).

use crate::format::cubemap::{Channels, PinholeView};
use crate::geometry::Point3;
use std::collections::HashMap;
use std::sync::Mutex;

/// Draws the views of one scene at any pose. The environment calls it where lattice replay
/// would read the capture.
pub trait PoseRenderer: Send + Sync {
    /// The view at heading `heading` (radians) from an agent standing at `position` (its base;
    /// the camera is the sensor height above it), with the profile's intrinsics: RGB at the RGB
    /// sensor's size, depth (z-depth in metres, 0 where nothing is hit) at the depth sensor's.
    fn view(&self, position: Point3, heading: f64, channels: Channels) -> PinholeView;

    /// The feature-cache site of `position`: the same id for the same position, different ids
    /// for different ones (a lattice node's id plays this part in lattice replay).
    fn site(&self, position: Point3) -> u32;
}

/// Site ids for exact positions, handed out on first sight. Which position gets which id
/// depends on the order episodes reach them, but a feature is a function of its position, so
/// results do not.
#[derive(Debug, Default)]
pub struct SiteIds {
    ids: Mutex<HashMap<[u64; 3], u32>>,
}

impl SiteIds {
    pub fn id(&self, p: Point3) -> u32 {
        // -0.0 and 0.0 are one place
        let key = p.map(|v| (v + 0.0).to_bits());
        let mut ids = self.ids.lock().unwrap_or_else(|e| e.into_inner());
        let next = ids.len() as u32;
        *ids.entry(key).or_insert(next)
    }

    pub fn len(&self) -> usize {
        self.ids.lock().map(|m| m.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_id_per_position() {
        let s = SiteIds::default();
        let a = s.id([1.0, 0.0, 2.0]);
        let b = s.id([1.0, 0.0, 2.000001]);
        assert_ne!(a, b);
        assert_eq!(s.id([1.0, 0.0, 2.0]), a);
        assert_eq!(s.id([0.0, 0.0, 0.0]), s.id([-0.0, 0.0, -0.0]));
        assert_eq!(s.len(), 3);
    }
}

//! Navigability map of one floor: a top-down occupancy grid over the x-z plane, already eroded
//! by the agent radius, so a cell is navigable when the agent's centre may stand there.

use crate::geometry::Point3;
use serde::{Deserialize, Serialize};

/// The 4-connected neighbours of cell `c` of a row-major `w x h` grid, in the order left,
/// right, previous row, next row (flood fills rely on the order for determinism).
pub fn neighbours4(c: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (col, row) = (c % w, c / w);
    [(col > 0).then(|| c - 1), (col + 1 < w).then(|| c + 1), (row > 0).then(|| c - w), (row + 1 < h).then(|| c + w)].into_iter().flatten()
}

/// Cell `(col, row)`: `col` along +x, `row` along +z. Cell centres are at
/// `origin + (index + 0.5) * resolution`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavMap {
    pub floor: u32,
    /// Height (y) of the floor surface, metres.
    pub floor_y: f64,
    /// World (x, z) of the corner of cell (0, 0).
    pub origin: [f64; 2],
    /// Cell size in metres.
    pub resolution: f64,
    pub width: usize,
    pub height: usize,
    /// The radius the free space was eroded by.
    pub agent_radius: f64,
    /// Row-major, `row * width + col`; 1 = navigable, 0 = not.
    #[serde(skip)]
    pub cells: Vec<u8>,
}

impl NavMap {
    pub fn new_blocked(floor: u32, floor_y: f64, origin: [f64; 2], resolution: f64, width: usize, height: usize, agent_radius: f64) -> Self {
        Self { floor, floor_y, origin, resolution, width, height, agent_radius, cells: vec![0; width * height] }
    }

    pub fn index(&self, col: usize, row: usize) -> usize {
        row * self.width + col
    }

    /// The cell containing world point (x, z), if it is inside the grid.
    pub fn cell_of(&self, x: f64, z: f64) -> Option<(usize, usize)> {
        let c = ((x - self.origin[0]) / self.resolution).floor();
        let r = ((z - self.origin[1]) / self.resolution).floor();
        if c < 0.0 || r < 0.0 || c >= self.width as f64 || r >= self.height as f64 {
            return None;
        }
        Some((c as usize, r as usize))
    }

    pub fn cell_center(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.resolution,
            self.origin[1] + (row as f64 + 0.5) * self.resolution,
        ]
    }

    pub fn is_free_cell(&self, col: usize, row: usize) -> bool {
        col < self.width && row < self.height && self.cells[self.index(col, row)] != 0
    }

    pub fn is_navigable_xz(&self, x: f64, z: f64) -> bool {
        self.cell_of(x, z).is_some_and(|(c, r)| self.is_free_cell(c, r))
    }

    /// Navigable and on this floor (within half a storey of its height).
    pub fn is_navigable(&self, p: Point3) -> bool {
        (p[1] - self.floor_y).abs() < 1.0 && self.is_navigable_xz(p[0], p[2])
    }

    pub fn free_count(&self) -> usize {
        self.cells.iter().filter(|&&c| c != 0).count()
    }

    /// Is the straight segment between two points navigable throughout? Sampled at a quarter
    /// cell, which cannot skip a blocked cell.
    pub fn segment_free(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        // Both ends inside the grid bound the sample count by the grid's diagonal (a point from
        // a crafted predictions file can be 1e300 m away).
        if !self.is_navigable_xz(a[0], a[1]) || !self.is_navigable_xz(b[0], b[1]) {
            return false;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = ((len / (self.resolution * 0.25)).ceil() as usize).max(1);
        (0..=n).all(|i| {
            let t = i as f64 / n as f64;
            self.is_navigable_xz(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
        })
    }

    /// Nearest navigable cell centre to (x, z) within `max_dist` metres (for snapping a point
    /// that lies on a cell edge or just outside the free space).
    pub fn nearest_free(&self, x: f64, z: f64, max_dist: f64) -> Option<[f64; 2]> {
        if !(x.is_finite() && z.is_finite() && max_dist >= 0.0) || self.width == 0 || self.height == 0 {
            return None;
        }
        // The search window, clamped to the grid in f64 first: far-away or huge inputs would
        // overflow the integer cell arithmetic.
        let reach = (max_dist / self.resolution).ceil();
        let c0 = ((x - self.origin[0]) / self.resolution).floor();
        let r0 = ((z - self.origin[1]) / self.resolution).floor();
        let clamp = |v: f64, n: usize| v.clamp(-1.0, n as f64) as i64;
        let (c_lo, c_hi) = (clamp(c0 - reach, self.width), clamp(c0 + reach, self.width));
        let (r_lo, r_hi) = (clamp(r0 - reach, self.height), clamp(r0 + reach, self.height));
        let mut best: Option<([f64; 2], f64)> = None;
        for r in r_lo..=r_hi {
            for c in c_lo..=c_hi {
                if c < 0 || r < 0 || !self.is_free_cell(c as usize, r as usize) {
                    continue;
                }
                let p = self.cell_center(c as usize, r as usize);
                let d = ((p[0] - x).powi(2) + (p[1] - z).powi(2)).sqrt();
                if d <= max_dist && best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((p, d));
                }
            }
        }
        best.map(|(p, _)| p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_room() -> NavMap {
        let mut m = NavMap::new_blocked(0, 0.0, [0.0, 0.0], 0.1, 20, 10, 0.1);
        m.cells.iter_mut().for_each(|c| *c = 1);
        m
    }

    #[test]
    fn far_and_non_finite_points_are_answered_not_overflowed() {
        // Found by the fuzz test: a predictions file position of ~1e300 m overflowed the cell
        // arithmetic (a panic in debug builds).
        let m = open_room();
        assert_eq!(m.nearest_free(1e300, 0.5, 0.5), None);
        assert_eq!(m.nearest_free(f64::NAN, 0.5, 0.5), None);
        assert!(!m.segment_free([0.5, 0.5], [1e300, 0.5]));
        assert!(!m.segment_free([0.5, 0.5], [f64::INFINITY, 0.5]));
        assert!(m.segment_free([0.05, 0.05], [1.95, 0.95]));
        // A point just outside the grid snaps to the nearest cell centre inside it.
        let p = m.nearest_free(-0.02, 0.52, 0.2).unwrap();
        assert!((p[0] - 0.05).abs() < 1e-12 && (p[1] - 0.55).abs() < 1e-12, "{p:?}");
    }
}

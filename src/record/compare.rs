//! Agreement of two captures of one scene (a recording against the synthetic capture whose
//! pixels are known exactly): navmap IoU, the share of RGB pixels within a tolerance, and the
//! depth error over the lattice nodes both captures have.

use crate::format::capture::SceneCapture;
use crate::format::FormatError;
use crate::nav::NavMap;
use std::collections::HashMap;

#[derive(Debug, Clone, serde::Serialize)]
pub struct Agreement {
    /// Intersection over union of the navigable cells of floor 0 (by cell centre in the
    /// world, so grids need not line up).
    pub navmap_iou: f64,
    pub navigable_cells: [usize; 2],
    /// Cells navigable in one map only, and how many of them touch (8-neighbourhood) a cell
    /// on which both maps agree the other way: disagreement along the edges of the region.
    pub navmap_disagree: usize,
    pub navmap_disagree_at_edge: usize,
    pub lattice_nodes: [usize; 2],
    /// Nodes at the same position in both, and how many of them were compared.
    pub common_nodes: usize,
    pub compared_nodes: usize,
    /// Share of RGB pixels whose three channels differ by at most `rgb_tolerance`.
    pub rgb_within: f64,
    pub rgb_tolerance: u8,
    /// Largest difference of one RGB channel, and the largest depth error (metres), over the
    /// compared pixels: 0 and 0 when the faces are equal.
    pub rgb_max_diff: u8,
    pub depth_max_m: f64,
    /// Absolute depth error over pixels with a depth in both, metres.
    pub depth_median_m: f64,
    pub depth_p99_m: f64,
    /// Share of pixels with a depth in one capture and none in the other.
    pub depth_missing: f64,
}

/// One line for both `vln record --reference` and `vln bench record`, so the two report the
/// same fields in the same words.
impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "navmap IoU {:.4} ({} vs {} cells, {} differ, {} of them beside agreeing ones); lattice {} vs {} nodes, {} common, {} compared: RGB within {}/255 {:.4}, largest RGB difference {}, depth error median {:.4} m, p99 {:.4} m, max {:.4} m, depth in one only {:.5}",
            self.navmap_iou,
            self.navigable_cells[0],
            self.navigable_cells[1],
            self.navmap_disagree,
            self.navmap_disagree_at_edge,
            self.lattice_nodes[0],
            self.lattice_nodes[1],
            self.common_nodes,
            self.compared_nodes,
            self.rgb_tolerance,
            self.rgb_within,
            self.rgb_max_diff,
            self.depth_median_m,
            self.depth_p99_m,
            self.depth_max_m,
            self.depth_missing
        )
    }
}

/// Cells (of `a`'s grid) where the maps disagree, and how many of them have a neighbour on
/// which they agree.
fn disagreement(a: &NavMap, b: &NavMap) -> (usize, usize) {
    let at = |col: i64, row: i64| -> Option<(bool, bool)> {
        if col < 0 || row < 0 || col >= a.width as i64 || row >= a.height as i64 {
            return None;
        }
        let [x, z] = a.cell_center(col as usize, row as usize);
        Some((a.is_free_cell(col as usize, row as usize), b.is_navigable_xz(x, z)))
    };
    let (mut n, mut edge) = (0, 0);
    for row in 0..a.height as i64 {
        for col in 0..a.width as i64 {
            let Some((fa, fb)) = at(col, row) else { continue };
            if fa == fb {
                continue;
            }
            n += 1;
            let near = (-1..=1).flat_map(|dz| (-1..=1).map(move |dx| (dx, dz))).any(|(dx, dz)| at(col + dx, row + dz).is_some_and(|(ga, gb)| ga == gb && ga != fa));
            edge += near as usize;
        }
    }
    (n, edge)
}

fn iou(a: &NavMap, b: &NavMap) -> (f64, usize, usize) {
    let mut inter = 0usize;
    let (mut na, mut nb) = (0usize, 0usize);
    for row in 0..a.height {
        for col in 0..a.width {
            if a.is_free_cell(col, row) {
                na += 1;
                let [x, z] = a.cell_center(col, row);
                inter += b.is_navigable_xz(x, z) as usize;
            }
        }
    }
    for row in 0..b.height {
        for col in 0..b.width {
            nb += b.is_free_cell(col, row) as usize;
        }
    }
    let union = na + nb - inter;
    (if union == 0 { 1.0 } else { inter as f64 / union as f64 }, na, nb)
}

fn quantile(sorted: &[u16], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// Compare `reference` (the exact capture) and `recorded`, at most `max_nodes` common nodes
/// spread evenly over the lattice (0: all).
pub fn compare(reference: &SceneCapture, recorded: &SceneCapture, rgb_tolerance: u8, max_nodes: usize) -> Result<Agreement, FormatError> {
    let (ha, hb) = (&reference.header, &recorded.header);
    let (navmap_iou, na, nb) = match (ha.navmaps.first(), hb.navmaps.first()) {
        (Some(a), Some(b)) => iou(a, b),
        _ => (0.0, 0, 0),
    };
    let (navmap_disagree, navmap_disagree_at_edge) = match (ha.navmaps.first(), hb.navmaps.first()) {
        (Some(a), Some(b)) => disagreement(a, b),
        _ => (0, 0),
    };
    let key = |p: [f64; 3]| ((p[0] * 1000.0).round() as i64, (p[1] * 1000.0).round() as i64, (p[2] * 1000.0).round() as i64);
    let index: HashMap<_, usize> = hb.lattice.nodes.iter().enumerate().map(|(i, n)| (key(n.position), i)).collect();
    let common: Vec<(usize, usize)> = ha.lattice.nodes.iter().enumerate().filter_map(|(i, n)| index.get(&key(n.position)).map(|&j| (i, j))).collect();
    let step = if max_nodes == 0 { 1 } else { common.len().div_ceil(max_nodes).max(1) };
    let (mut rgb_ok, mut rgb_n, mut missing, mut depth_n) = (0usize, 0usize, 0usize, 0usize);
    let mut rgb_max = 0u8;
    let mut errs: Vec<u16> = Vec::new();
    let mut compared = 0;
    for &(i, j) in common.iter().step_by(step) {
        let (a, b) = (reference.cube(i)?, recorded.cube(j)?);
        compared += 1;
        for f in 0..6 {
            for (pa, pb) in a.rgb[f].chunks_exact(3).zip(b.rgb[f].chunks_exact(3)) {
                rgb_n += 1;
                let d = pa.iter().zip(pb).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
                rgb_max = rgb_max.max(d);
                rgb_ok += (d <= rgb_tolerance) as usize;
            }
            for (&da, &db) in a.depth_mm[f].iter().zip(&b.depth_mm[f]) {
                depth_n += 1;
                match (da, db) {
                    (0, 0) => {}
                    (0, _) | (_, 0) => missing += 1,
                    _ => errs.push(da.abs_diff(db)),
                }
            }
        }
    }
    errs.sort_unstable();
    Ok(Agreement {
        navmap_iou,
        navigable_cells: [na, nb],
        navmap_disagree,
        navmap_disagree_at_edge,
        lattice_nodes: [ha.lattice.nodes.len(), hb.lattice.nodes.len()],
        common_nodes: common.len(),
        compared_nodes: compared,
        rgb_within: rgb_ok as f64 / rgb_n.max(1) as f64,
        rgb_tolerance,
        rgb_max_diff: rgb_max,
        depth_max_m: errs.last().map_or(0.0, |&e| e as f64 / 1000.0),
        depth_median_m: quantile(&errs, 0.5),
        depth_p99_m: quantile(&errs, 0.99),
        depth_missing: missing as f64 / depth_n.max(1) as f64,
    })
}

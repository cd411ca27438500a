//! monoVLN's BEV waypoints (Sec. 3.4): the predictor's heatmap over the agent-centred BEV is
//! read at the centres of ETPNav's polar grid (120 angles of 3 degrees clockwise from straight
//! ahead x 12 distances of 0.25 m), then goes through the backbone's softmax and NMS
//! (`etpnav::waypoints`), so both pipelines pick peaks the same way; the BEV is already aligned
//! with the agent's heading, so ETPNav's row roll does not apply.

use super::field::{bev_coords, BEV_SIZE};
use crate::agents::etpnav::waypoints::{self as wp, Waypoint, DISTANCE_STEP, NUM_ANGLES, NUM_DISTANCES};
use crate::geometry::Point3;
use std::f64::consts::TAU;

/// The heatmap's logit at each polar cell, rows clockwise from straight ahead (the nearest BEV
/// cell to the polar cell's centre).
pub fn polar_logits(heatmap: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(NUM_ANGLES * NUM_DISTANCES);
    for a in 0..NUM_ANGLES {
        let cw = a as f64 / NUM_ANGLES as f64 * TAU;
        for k in 0..NUM_DISTANCES {
            let d = (k + 1) as f64 * DISTANCE_STEP;
            let (row, col) = bev_coords(d * cw.cos(), d * cw.sin());
            let (r, c) = ((row.floor() as usize).min(BEV_SIZE - 1), (col.floor() as usize).min(BEV_SIZE - 1));
            out.push(heatmap.get(r * BEV_SIZE + c).copied().unwrap_or(f32::NEG_INFINITY));
        }
    }
    out
}

/// Waypoints of one heatmap (192 x 192 logits) for an agent at `position` facing `heading`.
pub fn waypoints(heatmap: &[f32], position: Point3, heading: f64) -> Vec<Waypoint> {
    if heatmap.len() != BEV_SIZE * BEV_SIZE {
        return Vec::new();
    }
    let probs = wp::softmax(&polar_logits(heatmap));
    wp::peaks_from_probs(&probs).iter().map(|p| wp::decode(p, position, heading)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::monovln::field::bev_cell;
    use crate::geometry::{distance_xz, Pose};

    #[test]
    fn a_hot_bev_cell_becomes_a_waypoint_at_its_place() {
        // agent at (2, 0, 3) facing +x (heading -90 degrees); a blob 2 m ahead, 1 m left
        let pose = Pose::new([2.0, 0.0, 3.0], -std::f64::consts::FRAC_PI_2);
        let target = [4.0, 0.0, 2.0];
        let (r, c) = bev_cell(&pose, target).unwrap();
        let mut h = vec![0f32; BEV_SIZE * BEV_SIZE];
        for dr in -6i64..=6 {
            for dc in -6i64..=6 {
                let (rr, cc) = ((r as i64 + dr) as usize, (c as i64 + dc) as usize);
                h[rr * BEV_SIZE + cc] = 12.0 - 0.5 * ((dr * dr + dc * dc) as f32).sqrt();
            }
        }
        let w = waypoints(&h, pose.position, pose.heading);
        assert!(!w.is_empty());
        let best = w.iter().min_by(|a, b| distance_xz(a.position, target).total_cmp(&distance_xz(b.position, target))).unwrap();
        // the polar grid is 3 degrees x 0.25 m: within a cell of the blob's centre
        assert!(distance_xz(best.position, target) < 0.2, "{:?}", best.position);
        assert!((best.angle_cw.to_degrees() - (360.0 - 26.565)).abs() < 2.0, "{}", best.angle_cw.to_degrees());
    }
}

//! Agent motion on the navigability map, as Habitat's navmesh step filter does it: a step
//! whose end or path leaves the free space is blocked; with sliding the agent ends at the
//! navigable point nearest the intended end that it can reach in a straight line.

use crate::nav::NavMap;

/// Where a step from `from` towards `to` ends, and whether it collided.
pub fn try_step(map: &NavMap, from: [f64; 2], to: [f64; 2], allow_sliding: bool) -> ([f64; 2], bool) {
    if map.segment_free(from, to) {
        return (to, false);
    }
    if !allow_sliding {
        return (from, true);
    }
    // Candidate ends: cell centres near the intended end, nearest first; the first reachable
    // one is the slide. Ties break on the scan order, so the result is deterministic.
    let reach = ((from[0] - to[0]).powi(2) + (from[1] - to[1]).powi(2)).sqrt();
    let r = (reach / map.resolution).ceil() as i64 + 1;
    let Some((c0, r0)) = map.cell_of(to[0], to[1]).or_else(|| map.cell_of(from[0], from[1])) else {
        return (from, true);
    };
    let mut cands: Vec<(f64, [f64; 2])> = Vec::new();
    for dr in -r..=r {
        for dc in -r..=r {
            let (c, rr) = (c0 as i64 + dc, r0 as i64 + dr);
            if c < 0 || rr < 0 || !map.is_free_cell(c as usize, rr as usize) {
                continue;
            }
            let p = map.cell_center(c as usize, rr as usize);
            let d_to = ((p[0] - to[0]).powi(2) + (p[1] - to[1]).powi(2)).sqrt();
            let d_from = ((p[0] - from[0]).powi(2) + (p[1] - from[1]).powi(2)).sqrt();
            // A slide never moves farther than the step itself.
            if d_from <= reach + 1e-9 {
                cands.push((d_to, p));
            }
        }
    }
    cands.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, p) in cands {
        let d_from = ((p[0] - from[0]).powi(2) + (p[1] - from[1]).powi(2)).sqrt();
        let d_target_from_start = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2)).sqrt();
        // Sliding only helps when it gets closer to the intended end than staying put.
        let stay = d_target_from_start;
        let d_to = ((p[0] - to[0]).powi(2) + (p[1] - to[1]).powi(2)).sqrt();
        if d_to >= stay {
            break;
        }
        if d_from > 1e-9 && map.segment_free(from, p) {
            return (p, true);
        }
    }
    (from, true)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// 4 m x 4 m room with a wall at x >= 2.0 (free for x < 2); velocity.rs's tests use it too.
    pub(crate) fn half_room() -> NavMap {
        let mut m = NavMap::new_blocked(0, 0.0, [0.0, 0.0], 0.05, 80, 80, 0.1);
        for r in 1..79 {
            for c in 1..40 {
                let i = m.index(c, r);
                m.cells[i] = 1;
            }
        }
        m
    }

    #[test]
    fn free_step_moves_without_collision() {
        let m = half_room();
        let (p, hit) = try_step(&m, [1.0, 1.0], [1.0, 1.25], true);
        assert_eq!(p, [1.0, 1.25]);
        assert!(!hit);
    }

    #[test]
    fn blocked_step_without_sliding_stays_put() {
        let m = half_room();
        let (p, hit) = try_step(&m, [1.9, 1.0], [2.15, 1.0], false);
        assert_eq!(p, [1.9, 1.0]);
        assert!(hit);
    }

    #[test]
    fn diagonal_step_into_a_wall_slides_along_it() {
        let m = half_room();
        // 45 degrees into the wall at x = 2: the slide keeps most of the z motion.
        let from = [1.92, 1.0];
        let to = [1.92 + 0.177, 1.0 + 0.177];
        let (p, hit) = try_step(&m, from, to, true);
        assert!(hit);
        assert!(p[0] < 2.0 && p[1] > 1.1, "slid to {p:?}");
    }

    #[test]
    fn head_on_step_into_a_wall_does_not_pass_it() {
        let m = half_room();
        let (p, hit) = try_step(&m, [1.95, 1.0], [2.2, 1.0], true);
        assert!(hit);
        assert!(p[0] < 2.0);
    }
}

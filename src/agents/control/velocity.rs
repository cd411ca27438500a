//! An oracle velocity controller: toward a target along the geodesic shortest path with
//! habitat velocity commands (Robo-VLN's action space), as the `geodesic` controller is for
//! discrete actions.
//!
//! Pure pursuit: each step aims at the point `lookahead` metres further along the shortest
//! path than the point of the path nearest the agent, or at the farthest path corner in sight
//! when that point lies round a corner. The turn rate removes the heading
//! error in one step when the range allows it (else turns at the fastest rate); the forward
//! speed falls linearly with the error and is zero beyond 45 degrees, so sharp corners are
//! turned on the spot rather than cut. Commands stay inside the action space's ranges; a
//! step that would read as habitat's STOP by accident is nudged above the threshold. The path
//! is re-planned after a collision and every `REPLAN_EVERY` steps.

use super::{Controller, EpisodeController};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::{ReplayEnv, VelocityControl};
use crate::geometry::{distance_xz, heading_towards, wrap_angle, Point3};
use crate::nav::geodesic::DistanceField;
use std::f64::consts::FRAC_PI_4;

/// Steps between re-plans of the path when nothing collided.
const REPLAN_EVERY: usize = 15;
/// Steps without a centimetre of geodesic progress after which the target counts as out of reach.
const STUCK_STEPS: usize = 120;

/// `controller = "velocity-oracle"`.
#[derive(Debug, Clone)]
pub struct VelocityOracle {
    /// Close enough to a target, metres of geodesic distance.
    pub reach: f64,
    /// Pure-pursuit lookahead along the path, metres.
    pub lookahead: f64,
}

impl Default for VelocityOracle {
    fn default() -> Self {
        VelocityOracle { reach: 0.25, lookahead: 0.3 }
    }
}

impl Controller for VelocityOracle {
    fn name(&self) -> &str {
        "velocity-oracle"
    }
    fn start(&self, env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError> {
        env.require_velocity("controller `velocity-oracle`")?;
        Ok(Box::new(self.clone()))
    }
}

impl EpisodeController for VelocityOracle {
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError> {
        let Ok(field) = DistanceField::from_goal(env.map(), target) else { return Ok(0) };
        drive_toward(env, &field, self.reach, self.lookahead)?;
        Ok(0)
    }
}

/// The point `ahead` metres along `path` past the path point nearest `p`.
fn pursuit_point(path: &[Point3], p: Point3, ahead: f64) -> Point3 {
    let Some(&last) = path.last() else { return p };
    // Nearest point of the polyline: segment index and fraction.
    let (mut best_seg, mut best_t, mut best_d) = (0usize, 0.0f64, f64::INFINITY);
    for (i, w) in path.windows(2).enumerate() {
        let (dx, dz) = (w[1][0] - w[0][0], w[1][2] - w[0][2]);
        let len2 = dx * dx + dz * dz;
        let t = if len2 > 0.0 { (((p[0] - w[0][0]) * dx + (p[2] - w[0][2]) * dz) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let q = [w[0][0] + t * dx, w[0][1], w[0][2] + t * dz];
        let d = distance_xz(p, q);
        if d < best_d {
            (best_seg, best_t, best_d) = (i, t, d);
        }
    }
    let mut left = ahead;
    for (i, w) in path.windows(2).enumerate().skip(best_seg) {
        let t0 = if i == best_seg { best_t } else { 0.0 };
        let len = distance_xz(w[0], w[1]) * (1.0 - t0);
        if len >= left && len > 0.0 {
            let f = t0 + (1.0 - t0) * left / len;
            return [w[0][0] + f * (w[1][0] - w[0][0]), w[0][1], w[0][2] + f * (w[1][2] - w[0][2])];
        }
        left -= len;
    }
    last
}

/// The pursuit point, or when the straight line to it is blocked (it lies round a corner),
/// the farthest path corner in sight: aiming past a corner would cut it into the wall.
fn visible_aim(map: &crate::nav::NavMap, path: &[Point3], p: Point3, ahead: f64) -> Point3 {
    let aim = pursuit_point(path, p, ahead);
    let free = |q: Point3| map.segment_free([p[0], p[2]], [q[0], q[2]]);
    if free(aim) {
        return aim;
    }
    // path[0] is the agent's (snapped) position and path[1] its first corner, in sight by
    // construction of the string-pulled path.
    path.iter().skip(1).take_while(|q| free(**q)).last().copied().unwrap_or(aim)
}

/// The commands that steer from the current pose toward `aim`, `remaining` metres from the
/// target: habitat commands in [-1, 1].
fn steer(control: &VelocityControl, position: Point3, heading: f64, aim: Point3, remaining: f64) -> (f64, f64) {
    let err = if distance_xz(position, aim) > 1e-6 { wrap_angle(heading_towards(position, aim) - heading) } else { 0.0 };
    let w_max = control.max_turn();
    let w = (err / control.time_step).clamp(-w_max, w_max);
    let v_max = control.max_forward();
    // Never past the target in one step; nothing forward while facing more than 45 degrees off.
    let mut v = (v_max * (1.0 - err.abs() / FRAC_PI_4)).max(0.0).min(remaining / control.time_step);
    let mut w_deg = w.to_degrees();
    if control.is_stop(v, w_deg) {
        // Aligned but too slow to move: go at the slowest speed that is not STOP.
        v = (control.min_abs_lin_speed * 1.5).min(v_max);
        if control.is_stop(v, w_deg) {
            w_deg = control.min_abs_ang_speed * 1.5 * if err < 0.0 { -1.0 } else { 1.0 };
        }
    }
    control.commands_for(v, w_deg)
}

/// Drive toward the field's goal until within `reach` of it (true), the episode ends, or it
/// stops getting closer (false: as near as the controller gets).
pub fn drive_toward(env: &mut ReplayEnv, field: &DistanceField, reach: f64, lookahead: f64) -> Result<bool, AgentError> {
    let control = *env.require_velocity("the velocity oracle")?;
    let mut path: Vec<Point3> = Vec::new();
    let mut since_plan = usize::MAX;
    let (mut best, mut since_best) = (f64::INFINITY, 0usize);
    let mut collided = false;
    while !env.is_done() {
        let pose = env.pose();
        let d = field.distance(pose.position);
        if d <= reach {
            return Ok(true);
        }
        if d < best - 0.01 {
            (best, since_best) = (d, 0);
        } else {
            since_best += 1;
            if since_best > STUCK_STEPS || !d.is_finite() {
                return Ok(false);
            }
        }
        if collided || since_plan >= REPLAN_EVERY || path.is_empty() {
            match field.path_from(pose.position) {
                Some(p) => path = p,
                None => return Ok(false),
            }
            since_plan = 0;
        }
        since_plan += 1;
        let aim = visible_aim(env.map(), &path, pose.position, lookahead);
        let (linear, angular) = steer(&control, pose.position, pose.heading, aim, d - reach * 0.5);
        collided = env.step_velocity(linear, angular)?;
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pursuit_point_walks_the_lookahead_along_the_path() {
        let path = [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, -1.0]];
        let q = pursuit_point(&path, [0.1, 0.0, -0.5], 0.25);
        assert!((q[0]).abs() < 1e-12 && (q[2] + 0.75).abs() < 1e-12, "{q:?}");
        let q = pursuit_point(&path, [0.0, 0.0, -0.9], 0.5);
        assert!((q[0] - 0.4).abs() < 1e-9 && (q[2] + 1.0).abs() < 1e-12, "{q:?}");
        assert_eq!(pursuit_point(&path, [0.9, 0.0, -1.0], 5.0), [1.0, 0.0, -1.0]);
    }

    #[test]
    fn steering_honours_the_ranges_and_never_stops_by_accident() {
        let c = VelocityControl::robo_vln();
        // Straight ahead (heading 0 faces -z): full speed, no turn.
        let (l, a) = steer(&c, [0.0, 0.0, 0.0], 0.0, [0.0, 0.0, -2.0], 5.0);
        assert_eq!(c.velocities(l, a), (1.0, 0.0));
        // Behind: turn at the fastest rate, no forward speed.
        let (l, a) = steer(&c, [0.0, 0.0, 0.0], 0.0, [0.3, 0.0, 2.0], 5.0);
        let (v, w) = c.velocities(l, a);
        assert!(v == 0.0 && (w.abs() - 1f64.to_degrees()).abs() < 1e-9, "{v} {w}");
        assert!((-1.0..=1.0).contains(&l) && (-1.0..=1.0).contains(&a));
        // Almost at the target and aligned: slow but not STOP.
        let (l, a) = steer(&c, [0.0, 0.0, 0.0], 0.0, [0.0, 0.0, -0.001], 0.0001);
        let (v, w) = c.velocities(l, a);
        assert!(!c.is_stop(v, w));
    }
}

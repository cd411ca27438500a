//! ETPNav's low-level control (`single_step_control`, `turn`, `multi_step_control` of
//! vlnce_baselines/common/environments.py): turn toward the target, then forward steps, with
//! the tryout manoeuvre on a collision when the profile does not slide.

use super::{Controller, EpisodeController};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use crate::geometry::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

/// `controller = "rotate-forward"`.
pub struct RotateForward {
    /// None: when the profile does not allow sliding (ETPNav's `tryout and not ALLOW_SLIDING`).
    pub tryout: Option<bool>,
}

impl Controller for RotateForward {
    fn name(&self) -> &str {
        "rotate-forward"
    }
    fn start(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError> {
        env.require_discrete("controller `rotate-forward`")?;
        // The tryout's side is ETPNav's random.choice: drawn from the episode's seeded rng.
        Ok(Box::new(EpisodeRotateForward { tryout: self.tryout.unwrap_or(!env.profile().allow_sliding), rng: ChaCha8Rng::seed_from_u64(ctx.seed) }))
    }
}

struct EpisodeRotateForward {
    tryout: bool,
    rng: ChaCha8Rng,
}

impl EpisodeController for EpisodeRotateForward {
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError> {
        Ok(single_step_control(env, target, self.tryout, &mut self.rng))
    }
}

/// `calculate_vp_rel_pos`: counter-clockwise heading of `to` seen from `from` relative to
/// `base`, in [0, 2 pi), and the horizontal distance.
pub fn relative_heading(from: Point3, to: Point3, base: f64) -> (f64, f64) {
    let (dx, dz) = (to[0] - from[0], to[2] - from[2]);
    let xz = (dx * dx + dz * dz).sqrt().max(1e-8);
    let mut h = (-dx / xz).clamp(-1.0, 1.0).asin();
    if to[2] > from[2] {
        h = PI - h;
    }
    h -= base;
    while h < 0.0 {
        h += TAU;
    }
    (h % TAU, xz)
}

/// ETPNav's `turn`: the angle (radians, counter-clockwise) rounded to the turn step with
/// Python's round (half to even); (180, 360] turns right, [0, 180] left.
pub fn turn_actions(angle: f64, turn_deg: f64) -> (Action, usize) {
    let mut deg = (angle.to_degrees() / turn_deg).round_ties_even() * turn_deg;
    if deg > 180.0 && deg <= 360.0 {
        deg -= 360.0;
    }
    let n = (deg.abs() / turn_deg).round() as usize;
    if deg >= 0.0 {
        (Action::TurnLeft, n)
    } else {
        (Action::TurnRight, n)
    }
}

pub fn turn(env: &mut ReplayEnv, angle: f64) {
    let (a, n) = turn_actions(angle, env.profile().turn_angle_deg);
    for _ in 0..n {
        env.step(a);
    }
}

/// ETPNav's tryout head/tail turn sequences (degrees, counter-clockwise) after turning 90
/// degrees to one side: from the left, headings +90, +60, +30, -30, -60, -90 relative to the
/// blocked direction, each followed back by the tail turn.
const TRYOUT_FROM_LEFT: [(f64, f64); 6] = [(0.0, 270.0), (330.0, 300.0), (330.0, 330.0), (300.0, 30.0), (330.0, 60.0), (330.0, 90.0)];
const TRYOUT_FROM_RIGHT: [(f64, f64); 6] = [(0.0, 90.0), (30.0, 60.0), (30.0, 30.0), (60.0, 330.0), (30.0, 300.0), (30.0, 270.0)];

/// Turn toward `target`, then int(d / 0.25) forward steps. With `tryout` (no sliding), the
/// first collision triggers ETPNav's tryout: turn 90 degrees to a side (ETPNav draws it with
/// `random.choice`; here from the episode's seeded rng), try the six headings one forward step
/// each, and on the first that moves turn back and walk the remaining steps (all of them, as
/// ETPNav does: `ksteps` is not reduced by the tryout step), stopping at a collision.
pub fn single_step_control<R: Rng>(env: &mut ReplayEnv, target: Point3, tryout: bool, rng: &mut R) -> usize {
    let pose = env.pose();
    let (ang, dis) = relative_heading(pose.position, target, pose.heading);
    turn(env, ang);
    let step = env.profile().forward_step;
    let ksteps = (dis / step).floor() as usize;
    let mut tryouts = 0;
    if !tryout {
        for _ in 0..ksteps {
            env.step(Action::MoveForward);
        }
        return tryouts;
    }
    let mut cnt = 0;
    for _ in 0..ksteps {
        if env.step(Action::MoveForward) {
            break;
        }
        cnt += 1;
    }
    let left = ksteps - cnt;
    if left > 0 && !env.is_done() {
        tryouts += 1;
        let from_left = rng.random_bool(0.5);
        turn(env, if from_left { PI / 2.0 } else { 1.5 * PI });
        let seqs = if from_left { &TRYOUT_FROM_LEFT } else { &TRYOUT_FROM_RIGHT };
        for &(head, tail) in seqs {
            turn(env, head.to_radians());
            let before = env.pose().position;
            env.step(Action::MoveForward);
            if env.pose().position != before {
                turn(env, tail.to_radians());
                for _ in 0..left {
                    if env.step(Action::MoveForward) {
                        break;
                    }
                }
                break;
            }
            if env.is_done() {
                break;
            }
        }
    }
    tryouts
}

/// Visit each position in order (ETPNav's back path: the nodes after the current one up to the
/// target node). One stored ETPNav version iterates `path[::-1]`, which walks the path from its
/// far end; the later versions (and the obvious intent) go in order, as here.
pub fn multi_step_control<R: Rng>(env: &mut ReplayEnv, path: &[Point3], tryout: bool, rng: &mut R) -> usize {
    let mut n = 0;
    for p in path {
        if env.is_done() {
            break;
        }
        n += single_step_control(env, *p, tryout, rng);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_heading_is_counter_clockwise() {
        // facing -z: a target to the left (-x) is at 90 degrees, to the right at 270
        let (h, d) = relative_heading([0.0; 3], [-2.0, 0.0, 0.0], 0.0);
        assert!((h - PI / 2.0).abs() < 1e-12 && (d - 2.0).abs() < 1e-12);
        let (h, _) = relative_heading([0.0; 3], [2.0, 0.0, 0.0], 0.0);
        assert!((h - 1.5 * PI).abs() < 1e-12);
        // behind
        let (h, _) = relative_heading([0.0; 3], [0.0, 0.0, 1.0], 0.0);
        assert!((h - PI).abs() < 1e-12);
        // turned left by 90 degrees, the -x target is straight ahead
        let (h, _) = relative_heading([0.0; 3], [-2.0, 0.0, 0.0], PI / 2.0);
        assert!(h.abs() < 1e-12 || (h - TAU).abs() < 1e-12);
    }

    #[test]
    fn turn_rounding_follows_etpnav() {
        assert_eq!(turn_actions(40f64.to_radians(), 15.0), (Action::TurnLeft, 3));
        assert_eq!(turn_actions(37.5f64.to_radians(), 15.0), (Action::TurnLeft, 2)); // 2.5 -> 2 (half to even)
        assert_eq!(turn_actions(52.5f64.to_radians(), 15.0), (Action::TurnLeft, 4)); // 3.5 -> 4
        assert_eq!(turn_actions(180f64.to_radians(), 30.0), (Action::TurnLeft, 6)); // 180 turns left
        assert_eq!(turn_actions(270f64.to_radians(), 30.0), (Action::TurnRight, 3));
        assert_eq!(turn_actions(359f64.to_radians(), 15.0), (Action::TurnLeft, 0)); // rounds to 360 -> 0
        assert_eq!(turn_actions(0.0, 15.0), (Action::TurnLeft, 0));
    }

    #[test]
    fn tryout_sequences_return_to_the_blocked_heading() {
        for (side, seqs) in [(90.0, TRYOUT_FROM_LEFT), (270.0, TRYOUT_FROM_RIGHT)] {
            let mut h: f64 = side;
            let mut tried = Vec::new();
            for (head, tail) in seqs {
                h = (h + head) % 360.0;
                tried.push(if h > 180.0 { h - 360.0 } else { h });
                assert_eq!((h + tail) % 360.0, 0.0, "{side} {head} {tail}");
            }
            let want: Vec<f64> = if side == 90.0 { vec![90.0, 60.0, 30.0, -30.0, -60.0, -90.0] } else { vec![-90.0, -60.0, -30.0, 30.0, 60.0, 90.0] };
            assert_eq!(tried, want);
        }
    }
}

//! A geodesic follower: toward a target along the shortest path, each action the one the
//! action space allows that gets geodesically closest (habitat's greedy geodesic follower).
//! The `oracle` reference agent is this follower aimed at the goal; as a controller it takes a
//! pipeline's targets, so a planner can be judged without its low-level control's errors.

use super::{Controller, EpisodeController};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::motion::try_step;
use crate::env::{Action, ReplayEnv};
use crate::geometry::{heading_direction, Point3};
use crate::nav::geodesic::DistanceField;

/// The turn count k (> 0 left) of the heading whose forward step gets closest to the field's
/// goal, and that progress in metres; ties go to the smaller turn.
pub fn best_step(env: &ReplayEnv, field: &DistanceField) -> Option<(i64, f64)> {
    let profile = env.profile();
    let turn = profile.turn_angle();
    let n_headings = (std::f64::consts::TAU / turn).round() as i64;
    let pose = env.pose();
    let here = field.distance(pose.position);
    let mut best: Option<(i64, f64)> = None;
    for i in 0..n_headings {
        let k = if i <= n_headings / 2 { i } else { i - n_headings };
        let f = heading_direction(pose.heading + k as f64 * turn);
        let p = pose.position;
        let to = [p[0] + f[0] * profile.forward_step, p[2] + f[2] * profile.forward_step];
        let (end, _) = try_step(env.map(), [p[0], p[2]], to, profile.allow_sliding);
        let progress = here - field.distance([end[0], p[1], end[1]]);
        let better = match best {
            None => true,
            Some((bk, bp)) => progress > bp + 1e-9 || ((progress - bp).abs() <= 1e-9 && k.abs() < bk.abs()),
        };
        if better {
            best = Some((k, progress));
        }
    }
    best
}

/// Take the best step toward the field's goal; false when no step gets closer by a millimetre.
pub fn step_toward(env: &mut ReplayEnv, field: &DistanceField) -> bool {
    match best_step(env, field) {
        Some((k, progress)) if progress > 1e-3 => {
            for _ in 0..k.abs() {
                env.step(if k > 0 { Action::TurnLeft } else { Action::TurnRight });
            }
            env.step(Action::MoveForward);
            true
        }
        _ => false,
    }
}

/// `controller = "geodesic"`.
#[derive(Debug, Clone)]
pub struct GeodesicFollower {
    /// Close enough to a target, metres of geodesic distance.
    pub reach: f64,
}

impl Default for GeodesicFollower {
    fn default() -> Self {
        GeodesicFollower { reach: 0.25 }
    }
}

impl Controller for GeodesicFollower {
    fn name(&self) -> &str {
        "geodesic"
    }
    fn start(&self, env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError> {
        env.require_discrete("controller `geodesic`")?;
        Ok(Box::new(self.clone()))
    }
}

impl EpisodeController for GeodesicFollower {
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError> {
        let Ok(field) = DistanceField::from_goal(env.map(), target) else { return Ok(0) };
        // A target off the map or out of reach: as near as the steps get.
        while !env.is_done() && field.distance(env.pose().position) > self.reach {
            if !step_toward(env, &field) {
                break;
            }
        }
        Ok(0)
    }
}

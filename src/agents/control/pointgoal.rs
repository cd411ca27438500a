//! `controller = "pointgoal"`: a learned point-goal policy as the executor of a sub-goal, as
//! OVL-MAP (Sec. III-D) and ETPNav's comparisons use DD-PPO (Wijmans et al. 2020): the goal as
//! (distance, angle) from the agent, depth, the previous action and the recurrent state in;
//! logits over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT out. The policy's STOP ends the
//! sub-goal, not the episode (the pipeline's waypoint module decides the episode's STOP).

use super::{Controller, EpisodeController};
use crate::agents::perception::{model_err, ForwardView, ViewInput};
use crate::agents::{AgentError, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use crate::geometry::{wrap_angle, Point3};
use crate::models::{Model, Tensor};
use std::sync::Arc;

/// habitat's action indices, as the logits order them.
const ACTIONS: [Action; 4] = [Action::Stop, Action::MoveForward, Action::TurnLeft, Action::TurnRight];

pub struct PointGoalController {
    pub policy: Arc<Model>,
    /// The recurrent state's width (the model's `vln.state_size`).
    pub state_size: usize,
    /// Actions per sub-goal before the controller gives up on it (DD-PPO has no such limit;
    /// without one a policy that never stops would spend the episode's steps on one target).
    pub max_actions: usize,
    pub heading_bucket_deg: f64,
}

impl PointGoalController {
    pub fn new(policy: Arc<Model>, max_actions: usize, heading_bucket_deg: f64) -> Result<Self, AgentError> {
        let state_size = state_size(&policy)?;
        Ok(PointGoalController { policy, state_size, max_actions, heading_bucket_deg })
    }
}

/// A recurrent model's state width from its `vln.state_size` metadata.
pub fn state_size(model: &Model) -> Result<usize, AgentError> {
    model
        .meta("vln.state_size")
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&s| s > 0)
        .ok_or_else(|| AgentError::Failed(format!("{}: a recurrent model must state its state size in the `vln.state_size` metadata", model.path.display())))
}

/// The goal as habitat's PointGoalWithGPSCompass polar sensor gives it: distance (m) and the
/// counter-clockwise angle from the agent's forward direction.
pub fn polar_goal(position: Point3, heading: f64, goal: Point3) -> (f64, f64) {
    let (dx, dz) = (goal[0] - position[0], goal[2] - position[2]);
    let rho = (dx * dx + dz * dz).sqrt();
    // heading h faces (-sin h, -cos h): the goal's own heading minus ours
    let phi = wrap_angle((-dx).atan2(-dz) - heading);
    (rho, phi)
}

impl Controller for PointGoalController {
    fn name(&self) -> &str {
        "pointgoal"
    }
    fn start(&self, env: &ReplayEnv, _ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError> {
        env.require_discrete("executor `pointgoal`")?;
        Ok(Box::new(EpisodePointGoal {
            policy: self.policy.clone(),
            state: vec![0.0; self.state_size],
            prev_action: 0,
            max_actions: self.max_actions,
            bucket: self.heading_bucket_deg,
        }))
    }
}

struct EpisodePointGoal {
    policy: Arc<Model>,
    state: Vec<f32>,
    /// 0 at the episode's start, else 1 + the last action's index (DD-PPO's embedding).
    prev_action: i64,
    max_actions: usize,
    bucket: f64,
}

impl EpisodeController for EpisodePointGoal {
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError> {
        for _ in 0..self.max_actions {
            if env.is_done() {
                break;
            }
            let view = ForwardView::new(env, self.bucket)?;
            let pose = env.pose();
            let (rho, phi) = polar_goal(pose.position, pose.heading, target);
            let depth = view.tensor(ViewInput::Depth)?;
            let goal = Tensor::f32(vec![1, 2], vec![rho as f32, phi as f32]).map_err(model_err)?;
            let prev = Tensor::i64(vec![1], vec![self.prev_action]).map_err(model_err)?;
            let state = Tensor::f32(vec![1, self.state.len()], std::mem::take(&mut self.state)).map_err(model_err)?;
            let out = self.policy.run(&[("depth", &depth), ("pointgoal", &goal), ("prev_action", &prev), ("rnn_state", &state)]).map_err(model_err)?;
            let mut logits = Vec::new();
            for (name, t) in out {
                match name.as_str() {
                    "logits" => logits = t.into_f32().unwrap_or_default(),
                    "rnn_state_out" => self.state = t.into_f32().unwrap_or_default(),
                    _ => {}
                }
            }
            // deterministic evaluation: the most likely action (ties to the lower index)
            let best = logits.iter().enumerate().fold(0, |b, (i, &v)| if v > logits[b] { i } else { b });
            self.prev_action = best as i64 + 1;
            if ACTIONS[best] == Action::Stop {
                break;
            }
            env.step(ACTIONS[best]);
        }
        Ok(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polar_goal_is_counter_clockwise_from_forward() {
        // heading 0 faces -z: a goal 2 m ahead, one 1 m to the left (-x), one behind
        let (r, p) = polar_goal([0.0, 0.0, 0.0], 0.0, [0.0, 0.0, -2.0]);
        assert!((r - 2.0).abs() < 1e-12 && p.abs() < 1e-12);
        let (_, p) = polar_goal([0.0, 0.0, 0.0], 0.0, [-1.0, 0.0, 0.0]);
        assert!((p - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // facing left (heading pi/2), the same goal is straight ahead
        let (_, p) = polar_goal([0.0, 0.0, 0.0], std::f64::consts::FRAC_PI_2, [-1.0, 0.0, 0.0]);
        assert!(p.abs() < 1e-12);
        let (_, p) = polar_goal([0.0, 0.0, 0.0], 0.0, [0.0, 0.0, 3.0]);
        assert!((p.abs() - std::f64::consts::PI).abs() < 1e-12);
    }
}

//! Low-level controllers: how a pipeline's chosen target becomes actions in the replay
//! environment. A pipeline holds a [`Controller`] (shared, built from options) and starts an
//! [`EpisodeController`] per episode, which may keep state (a seeded rng, a recurrent policy).
//!
//! * `rotate-forward`: ETPNav's turn-then-forward control with its tryout on collisions
//!   (`rotate_forward`);
//! * `geodesic`: an oracle that follows the geodesic shortest path to each target with the
//!   action space's best step (`geodesic`), to separate a planner's choices from the control;
//! * `velocity-oracle`: the same oracle for velocity action spaces (Robo-VLN): pure pursuit
//!   of the geodesic path with habitat velocity commands (`velocity`);
//! * `pointgoal`: a learned point-goal policy (DD-PPO) walking to each target (`pointgoal`;
//!   it needs a model, so the pipeline that loads the model builds it);
//! * `velocity-lstm`: OVL-MAP's low-level LSTM of velocity commands (Eq. 10-11) per target
//!   (`velocity_lstm`; a model too).

pub mod contracts;
pub mod geodesic;
pub mod pointgoal;
pub mod rotate_forward;
pub mod velocity;
pub mod velocity_lstm;

use super::{AgentError, EpisodeContext};
use crate::env::ReplayEnv;
use crate::geometry::Point3;

pub trait Controller: Send + Sync {
    fn name(&self) -> &str;
    fn start(&self, env: &ReplayEnv, ctx: &EpisodeContext) -> Result<Box<dyn EpisodeController>, AgentError>;
}

pub trait EpisodeController {
    /// Go toward `target`; returns the recovery manoeuvres it needed (ETPNav's tryouts).
    fn go_to(&mut self, env: &mut ReplayEnv, target: Point3) -> Result<usize, AgentError>;

    /// Visit each point in order, until the episode ends.
    fn follow(&mut self, env: &mut ReplayEnv, path: &[Point3]) -> Result<usize, AgentError> {
        let mut n = 0;
        for p in path {
            if env.is_done() {
                break;
            }
            n += self.go_to(env, *p)?;
        }
        Ok(n)
    }
}

/// A controller by its option value.
pub fn from_name(name: &str, tryout: Option<bool>) -> Result<Box<dyn Controller>, AgentError> {
    match name {
        "rotate-forward" => Ok(Box::new(rotate_forward::RotateForward { tryout })),
        "geodesic" => Ok(Box::new(geodesic::GeodesicFollower::default())),
        "velocity-oracle" => Ok(Box::new(velocity::VelocityOracle::default())),
        other => Err(super::options::opt_err("controller", format!("`{other}`: expected \"rotate-forward\", \"geodesic\" or \"velocity-oracle\""))),
    }
}

//! Reference agents that need no model, so the harness can be checked on its own:
//! `oracle` (greedy geodesic follower), `random` (VLN-CE's random baseline) and `forward`.

use super::control::geodesic::step_toward;
use super::control::velocity::{drive_toward, VelocityOracle};
use super::{Agent, AgentError, AgentFactory, EpisodeContext};
use crate::env::{Action, ReplayEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::options::Options;
use super::registry::{AgentSpec, OptionSpec};

pub const ORACLE: AgentSpec = AgentSpec {
    name: "oracle",
    about: "greedy geodesic follower to the goal (habitat's shortest-path follower; on velocity episodes, pure pursuit of the geodesic path); checks the harness",
    options: &[&[OptionSpec { key: "stop_distance", default: "0.25", about: "STOP within this geodesic distance of the goal, metres, in (0, 3)" }]],
    contracts: &[],
    build: |o, _| Ok(Box::new(OracleFactory::from_options(o)?)),
};

pub const RANDOM: AgentSpec = AgentSpec {
    name: "random",
    about: "VLN-CE's random baseline: one action per step with fixed probabilities",
    options: &[&[
        OptionSpec { key: "forward", default: "0.68", about: "probability of MOVE_FORWARD" },
        OptionSpec { key: "turn_left", default: "0.15", about: "probability of TURN_LEFT" },
        OptionSpec { key: "turn_right", default: "0.15", about: "probability of TURN_RIGHT" },
        OptionSpec { key: "stop", default: "0.02", about: "probability of STOP" },
    ]],
    contracts: &[],
    build: |o, _| Ok(Box::new(RandomFactory::from_options(o)?)),
};

pub const FORWARD: AgentSpec = AgentSpec {
    name: "forward",
    about: "MOVE_FORWARD until a step collides, then STOP",
    options: &[],
    contracts: &[],
    build: |_, _| Ok(Box::new(ForwardFactory)),
};

/// Follows the geodesic shortest path with low-level actions: before each forward step it
/// picks, among the headings its turns can reach, the one whose step gets geodesically closest
/// to the goal (as habitat's greedy geodesic follower does), and stops within `stop_distance`.
pub struct OracleFactory {
    stop_distance: f64,
}

impl OracleFactory {
    pub fn from_options(options: &toml::Table) -> Result<Self, AgentError> {
        let stop_distance = Options::new(options).f64("stop_distance", 0.25)?;
        if !(stop_distance > 0.0 && stop_distance < 3.0) {
            return Err(AgentError::Option { key: "stop_distance".into(), reason: "must be in (0, 3) metres".into() });
        }
        Ok(Self { stop_distance })
    }
}

impl AgentFactory for OracleFactory {
    fn name(&self) -> &str {
        "oracle"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(Oracle { stop_distance: self.stop_distance }))
    }
}

struct Oracle {
    stop_distance: f64,
}

impl Agent for Oracle {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        if let Some(control) = env.action_space().velocity().copied() {
            // Velocity episodes (Robo-VLN): pure pursuit of the geodesic path, then the zero
            // command, which is habitat's STOP, within the stop distance or where it got stuck.
            let v = VelocityOracle::default();
            drive_toward(env, ctx.goal_field, self.stop_distance, v.lookahead)?;
            let (linear, angular) = control.stop_command();
            env.step_velocity(linear, angular)?;
            return Ok(serde_json::Value::Null);
        }
        while !env.is_done() {
            if ctx.goal_field.distance(env.pose().position) <= self.stop_distance || !step_toward(env, ctx.goal_field) {
                // At the goal, or nowhere closer: as near as the action space gets.
                env.step(Action::Stop);
                break;
            }
        }
        Ok(serde_json::Value::Null)
    }
}

/// VLN-CE's random baseline: forward 0.68, left 0.15, right 0.15, stop 0.02.
pub struct RandomFactory {
    probs: [f64; 4],
}

impl RandomFactory {
    pub fn from_options(options: &toml::Table) -> Result<Self, AgentError> {
        let o = Options::new(options);
        let probs = [o.f64("forward", 0.68)?, o.f64("turn_left", 0.15)?, o.f64("turn_right", 0.15)?, o.f64("stop", 0.02)?];
        let sum: f64 = probs.iter().sum();
        if probs.iter().any(|p| *p < 0.0) || (sum - 1.0).abs() > 1e-6 {
            return Err(AgentError::Option { key: "forward/turn_left/turn_right/stop".into(), reason: format!("probabilities must be non-negative and sum to 1 (they sum to {sum})") });
        }
        Ok(Self { probs })
    }
}

impl AgentFactory for RandomFactory {
    fn name(&self) -> &str {
        "random"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(RandomAgent { probs: self.probs }))
    }
}

struct RandomAgent {
    probs: [f64; 4],
}

impl Agent for RandomAgent {
    fn run(&mut self, env: &mut ReplayEnv, ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        env.require_discrete("agent `random`")?;
        let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
        let actions = [Action::MoveForward, Action::TurnLeft, Action::TurnRight, Action::Stop];
        while !env.is_done() {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let mut chosen = Action::Stop;
            for (a, p) in actions.iter().zip(self.probs) {
                acc += p;
                if u < acc {
                    chosen = *a;
                    break;
                }
            }
            env.step(chosen);
        }
        Ok(serde_json::Value::Null)
    }
}

/// Forward until a step collides or the step limit, then STOP.
pub struct ForwardFactory;

impl AgentFactory for ForwardFactory {
    fn name(&self) -> &str {
        "forward"
    }
    fn new_agent(&self) -> Result<Box<dyn Agent>, AgentError> {
        Ok(Box::new(ForwardAgent))
    }
}

struct ForwardAgent;

impl Agent for ForwardAgent {
    fn run(&mut self, env: &mut ReplayEnv, _ctx: &EpisodeContext) -> Result<serde_json::Value, AgentError> {
        env.require_discrete("agent `forward`")?;
        while !env.is_done() {
            if env.step(Action::MoveForward) {
                env.step(Action::Stop);
            }
        }
        Ok(serde_json::Value::Null)
    }
}

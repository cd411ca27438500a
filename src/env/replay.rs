//! One episode in a scene capture: pose, actions, collisions, observations, the trace.

use super::exact::PoseRenderer;
use super::motion::try_step;
use super::velocity::{move_with_velocity, ActionSpace, ActionSpaceMismatch};
use crate::format::capture::SceneCapture;
use crate::format::cubemap::{Channels, CubeFaces, PinholeView};
use crate::format::episodes::Episode;
use crate::format::FormatError;
use crate::geometry::{heading_direction, quaternion_to_heading, wrap_angle, Point3, Pose};
use crate::metrics::episode::EpisodeTrace;
use crate::nav::NavMap;
use crate::profile::SensorProfile;
use serde::{Deserialize, Serialize};

/// VLN-CE's low-level action space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Action {
    Stop,
    MoveForward,
    TurnLeft,
    TurnRight,
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    Stopped,
    StepLimit,
    /// The agent gave up without calling STOP (an agent error it recovered from).
    AgentEnded,
}

/// What the agent's cameras see from its current pose.
#[derive(Debug, Clone)]
pub struct Observation {
    pub rgb: PinholeView,
    /// Depth as the profile delivers it (normalised to [0, 1] or metres), row-major.
    pub depth: Vec<f32>,
    /// The lattice node the view comes from (with exact observations, the position's site).
    pub node: usize,
    pub heading: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("episode {episode}: {reason}")]
    Episode { episode: String, reason: String },
    #[error(transparent)]
    ActionSpace(#[from] ActionSpaceMismatch),
    /// A velocity command outside habitat's [-1, 1] (or not a number).
    #[error("velocity command ({linear}, {angular}): both must be finite and in [-1, 1]")]
    Command { linear: f64, angular: f64 },
}

pub struct ReplayEnv<'a> {
    capture: &'a SceneCapture,
    /// Exact observations: views rendered at the true pose instead of the nearest node's.
    exact: Option<&'a dyn PoseRenderer>,
    map: &'a NavMap,
    profile: SensorProfile,
    pose: Pose,
    max_steps: usize,
    steps: usize,
    collisions: usize,
    positions: Vec<Point3>,
    actions: Vec<Action>,
    snap_distances: Vec<f64>,
    stopped: bool,
    ended: Option<EndReason>,
    cube: Option<(usize, CubeFaces)>,
    cube_decodes: usize,
    action_space: ActionSpace,
    /// The dataset the episode comes from, for action space errors.
    dataset: String,
    /// Habitat commands [linear, angular] of a velocity episode, one per step.
    velocity_commands: Vec<[f64; 2]>,
    /// Headings after reset and after every velocity step (discrete headings follow from
    /// the actions).
    headings: Vec<f64>,
    /// A discrete action sent to a velocity episode: the episode ended there, and the runner
    /// reports this instead of scoring it.
    misuse: Option<ActionSpaceMismatch>,
}

impl<'a> ReplayEnv<'a> {
    pub fn reset(capture: &'a SceneCapture, episode: &Episode, max_steps: usize) -> Result<Self, EnvError> {
        let start = episode.start_position;
        let map = capture.navmap_at(start).ok_or_else(|| EnvError::Episode { episode: episode.episode_id.clone(), reason: "scene has no navigability map".into() })?;
        let pose = Pose::new(start, quaternion_to_heading(episode.start_rotation));
        Ok(Self {
            capture,
            exact: None,
            map,
            profile: capture.profile().clone(),
            pose,
            max_steps,
            steps: 0,
            collisions: 0,
            positions: vec![start],
            actions: Vec::new(),
            snap_distances: Vec::new(),
            stopped: false,
            ended: None,
            cube: None,
            cube_decodes: 0,
            action_space: ActionSpace::Discrete,
            dataset: String::new(),
            velocity_commands: Vec::new(),
            headings: vec![pose.heading],
            misuse: None,
        })
    }

    /// [`ReplayEnv::reset`] for an episode of `dataset`, whose agent acts in `action_space`.
    pub fn reset_in(capture: &'a SceneCapture, episode: &Episode, max_steps: usize, dataset: &str, action_space: ActionSpace) -> Result<Self, EnvError> {
        let mut env = Self::reset(capture, episode, max_steps)?;
        env.dataset = dataset.to_string();
        env.action_space = action_space;
        Ok(env)
    }

    /// Observations rendered at the true pose by `renderer` (None: lattice replay).
    pub fn with_exact(mut self, renderer: Option<&'a dyn PoseRenderer>) -> Self {
        self.exact = renderer;
        self
    }

    /// The renderer of exact observations, when this episode has them.
    pub fn exact(&self) -> Option<&'a dyn PoseRenderer> {
        self.exact
    }

    pub fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    /// An error unless the episode takes discrete actions: what a discrete agent or controller
    /// checks before acting. `who` names it in the message.
    pub fn require_discrete(&self, who: &str) -> Result<(), ActionSpaceMismatch> {
        if self.action_space.is_discrete() {
            return Ok(());
        }
        Err(self.mismatch(who, "discrete"))
    }

    /// An error unless the episode takes velocity commands: what a velocity agent or
    /// controller checks before acting.
    pub fn require_velocity(&self, who: &str) -> Result<&super::velocity::VelocityControl, ActionSpaceMismatch> {
        self.action_space.velocity().ok_or_else(|| self.mismatch(who, "velocity"))
    }

    fn mismatch(&self, who: &str, wanted: &str) -> ActionSpaceMismatch {
        ActionSpaceMismatch { who: who.into(), wanted: wanted.into(), dataset: if self.dataset.is_empty() { "(unnamed)".into() } else { self.dataset.clone() }, found: self.action_space.describe() }
    }

    /// The discrete action sent to this velocity episode, if one was.
    pub fn misuse(&self) -> Option<&ActionSpaceMismatch> {
        self.misuse.as_ref()
    }

    pub fn velocity_commands(&self) -> &[[f64; 2]] {
        &self.velocity_commands
    }

    /// Headings after reset and after every velocity step.
    pub fn velocity_headings(&self) -> &[f64] {
        &self.headings
    }

    pub fn pose(&self) -> Pose {
        self.pose
    }

    pub fn profile(&self) -> &SensorProfile {
        &self.profile
    }

    pub fn map(&self) -> &NavMap {
        self.map
    }

    pub fn capture(&self) -> &SceneCapture {
        self.capture
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn is_done(&self) -> bool {
        self.ended.is_some()
    }

    pub fn end_reason(&self) -> Option<EndReason> {
        self.ended
    }

    pub fn actions(&self) -> &[Action] {
        &self.actions
    }

    /// Take one low-level action. Returns whether a forward step collided. Actions after the
    /// episode ended are ignored.
    pub fn step(&mut self, action: Action) -> bool {
        if self.ended.is_some() {
            return false;
        }
        if !self.action_space.is_discrete() {
            // Never a silent discrete step in a velocity episode: end it and keep why.
            self.misuse = Some(self.mismatch(&format!("the agent (it sent {action:?})"), "discrete"));
            self.ended = Some(EndReason::AgentEnded);
            return false;
        }
        self.actions.push(action);
        self.steps += 1;
        let mut collided = false;
        match action {
            Action::Stop => {
                self.stopped = true;
                self.ended = Some(EndReason::Stopped);
            }
            Action::TurnLeft => self.pose.heading = wrap_angle(self.pose.heading + self.profile.turn_angle()),
            Action::TurnRight => self.pose.heading = wrap_angle(self.pose.heading - self.profile.turn_angle()),
            Action::MoveForward => {
                let f = heading_direction(self.pose.heading);
                let p = self.pose.position;
                let to = [p[0] + f[0] * self.profile.forward_step, p[2] + f[2] * self.profile.forward_step];
                let (end, hit) = try_step(self.map, [p[0], p[2]], to, self.profile.allow_sliding);
                self.pose.position = [end[0], p[1], end[1]];
                collided = hit;
                if hit {
                    self.collisions += 1;
                }
            }
        }
        self.positions.push(self.pose.position);
        if self.ended.is_none() && self.steps >= self.max_steps {
            self.ended = Some(EndReason::StepLimit);
        }
        collided
    }

    /// One habitat `VelocityAction` step: `linear` and `angular` in [-1, 1] are scaled onto the
    /// action space's ranges; both speeds under their thresholds is STOP; otherwise the pose is
    /// integrated over the time step (explicit Euler) and the end position goes through the
    /// navmesh filter (`try_step`, sliding as the profile says). Returns whether it collided:
    /// the filter moved the agent less than the integration did (habitat's rule). One command
    /// is one step. Commands after the episode ended are ignored.
    pub fn step_velocity(&mut self, linear: f64, angular: f64) -> Result<bool, EnvError> {
        let Some(control) = self.action_space.velocity().copied() else {
            return Err(self.mismatch("a velocity command (step_velocity)", "velocity").into());
        };
        if !(linear.is_finite() && angular.is_finite() && linear.abs() <= 1.0 && angular.abs() <= 1.0) {
            return Err(EnvError::Command { linear, angular });
        }
        if self.ended.is_some() {
            return Ok(false);
        }
        self.velocity_commands.push([linear, angular]);
        self.steps += 1;
        let (v, w_deg) = control.velocities(linear, angular);
        let mut collided = false;
        if control.is_stop(v, w_deg) {
            self.stopped = true;
            self.ended = Some(EndReason::Stopped);
        } else {
            let (pose, hit) = move_with_velocity(self.map, self.pose, &control, v, w_deg, self.profile.allow_sliding);
            collided = hit;
            if hit {
                self.collisions += 1;
            }
            self.pose = pose;
        }
        self.positions.push(self.pose.position);
        self.headings.push(self.pose.heading);
        if self.ended.is_none() && self.steps >= self.max_steps {
            self.ended = Some(EndReason::StepLimit);
        }
        Ok(collided)
    }

    /// End the episode without STOP (the agent has nothing more to do).
    pub fn end(&mut self) {
        if self.ended.is_none() {
            self.ended = Some(EndReason::AgentEnded);
        }
    }

    /// Turn in place (shortest way) until the heading is within half a turn step of `target`.
    pub fn turn_to(&mut self, target: f64) {
        let step = self.profile.turn_angle();
        loop {
            let err = wrap_angle(target - self.pose.heading);
            if err.abs() <= step / 2.0 + 1e-9 || self.is_done() {
                return;
            }
            self.step(if err > 0.0 { Action::TurnLeft } else { Action::TurnRight });
        }
    }

    fn cube_at(&mut self, node: usize) -> Result<&CubeFaces, FormatError> {
        if self.cube.as_ref().is_none_or(|(n, _)| *n != node) {
            self.cube = Some((node, self.capture.cube(node)?));
            self.cube_decodes += 1;
        }
        Ok(self.cube.as_ref().map(|(_, c)| c).expect("just set"))
    }

    /// The lattice node an observation from the current position comes from, and how far it is.
    pub fn snap(&self) -> Result<(usize, f64), FormatError> {
        self.capture.nearest_node(self.pose.position).ok_or_else(|| {
            FormatError::bad(self.capture.path(), "lattice", format!("no lattice node near {:?}", self.pose.position))
        })
    }

    /// Where an observation from the current position comes from, as an observation does,
    /// for agents that fetch their views themselves (through a feature cache): the nearest
    /// lattice node and its distance, recorded as a snap distance; with exact observations the
    /// position's own site, at distance 0.
    pub fn snap_for_observation(&mut self) -> Result<(usize, f64), FormatError> {
        let (site, snap) = match self.exact {
            Some(r) => (r.site(self.pose.position) as usize, 0.0),
            None => self.snap()?,
        };
        self.snap_distances.push(snap);
        Ok((site, snap))
    }

    /// Observation at the agent's heading plus `offset` radians (0 = straight ahead).
    pub fn observe(&mut self, offset: f64, channels: Channels) -> Result<Observation, FormatError> {
        let (node, _) = self.snap_for_observation()?;
        let heading = wrap_angle(self.pose.heading + offset);
        let profile = self.profile.clone();
        if let Some(r) = self.exact {
            let blank = || PinholeView { width: 0, height: 0, rgb: vec![], depth: vec![] };
            let rgb = if channels != Channels::Depth { r.view(self.pose.position, heading, Channels::Rgb) } else { blank() };
            let depth = if channels != Channels::Rgb { r.view(self.pose.position, heading, Channels::Depth).depth.iter().map(|&d| depth_for_agent(&profile, d)).collect() } else { Vec::new() };
            return Ok(Observation { rgb, depth, node, heading });
        }
        let capture = self.capture;
        let cube = self.cube_at(node)?;
        let rgb = if channels != Channels::Depth { capture.view_from_cube(cube, heading, Channels::Rgb) } else { PinholeView { width: 0, height: 0, rgb: vec![], depth: vec![] } };
        let depth = if channels != Channels::Rgb {
            let view = capture.view_from_cube(cube, heading, Channels::Depth);
            view.depth.iter().map(|&d| depth_for_agent(&profile, d)).collect()
        } else {
            Vec::new()
        };
        Ok(Observation { rgb, depth, node, heading })
    }

    pub fn cube_decodes(&self) -> usize {
        self.cube_decodes
    }

    pub fn trace(&self) -> EpisodeTrace {
        EpisodeTrace {
            positions: self.positions.clone(),
            stop_called: self.stopped,
            steps: self.steps,
            collisions: Some(self.collisions),
            snap_distances: self.snap_distances.clone(),
        }
    }
}

/// Habitat's depth sensor output: clipped to [min, max], optionally normalised.
pub fn depth_for_agent(profile: &SensorProfile, metres: f32) -> f32 {
    let (lo, hi) = (profile.min_depth as f32, profile.max_depth as f32);
    // No hit within range reads as the maximum, as Habitat clips it.
    let d = if metres <= 0.0 { hi } else { metres.clamp(lo, hi) };
    if profile.depth_unit == "normalized" {
        (d - lo) / (hi - lo)
    } else {
        d
    }
}

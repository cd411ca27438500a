//! Continuous action spaces: habitat-lab's `VelocityAction` as data, and how one velocity
//! command moves the agent.
//!
//! habitat-lab (`habitat/tasks/nav/nav.py`, class `VelocityAction`) takes a linear and an
//! angular command in [-1, 1], scales each linearly onto `lin_vel_range` (m/s) and
//! `ang_vel_range` (deg/s), calls STOP when both |v| < `min_abs_lin_speed` and
//! |w| < `min_abs_ang_speed`, and otherwise integrates the agent's rigid state over `time_step`
//! with habitat-sim's `VelocityControl.integrate_transform` (local linear velocity (0, 0, -v),
//! local angular velocity (0, w, 0)). That integration is explicit Euler: the translation
//! moves v * dt along the heading *before* the step, then the rotation turns by w * dt
//! (habitat-sim `esp/physics/RigidObject.cpp`, `VelocityControl::integrateTransform`:
//! "linear first, then angular"). The end position goes through the navmesh filter,
//! `try_step` with sliding or `try_step_no_sliding` without, and the step collided when the
//! filter moved the agent less than the integration did. The rotation is kept either way.

use super::motion::try_step;
use crate::geometry::{heading_direction, wrap_angle, Pose};
use crate::nav::NavMap;
use serde::{Deserialize, Serialize};

/// The five numbers of habitat-lab's `VelocityControlActionConfig`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VelocityControl {
    /// Linear speed range [min, max] a command of -1 and 1 map to, m/s.
    pub lin_vel_range: [f64; 2],
    /// Angular speed range [min, max] a command of -1 and 1 map to, deg/s (positive turns left).
    pub ang_vel_range: [f64; 2],
    /// STOP when |v| is below this and |w| below `min_abs_ang_speed`, m/s.
    pub min_abs_lin_speed: f64,
    /// deg/s.
    pub min_abs_ang_speed: f64,
    /// Seconds one command is integrated over (one step).
    pub time_step: f64,
}

impl VelocityControl {
    /// habitat-lab's defaults (`default_structured_configs.py`, `VelocityControlActionConfig`).
    pub fn habitat_default() -> Self {
        Self { lin_vel_range: [0.0, 0.25], ang_vel_range: [-10.0, 10.0], min_abs_lin_speed: 0.025, min_abs_ang_speed: 1.0, time_step: 1.0 }
    }

    /// Robo-VLN (Irshad et al. 2021, GT-RIPL/robo-vln): commands integrated over
    /// `DAGGER.time_step = 1/30` s (`robo_vln_baselines/config/default.py`), at most 1 m/s
    /// forward and 1 rad/s of turn (`max_linear_speed`, `max_turn_speed` of `track_waypoint`
    /// in `robo_vln_baselines/common/continuous_path_follower.py`; the evaluation clips the
    /// turn rate to the same 1 rad/s in `robo_vln_trainer.py`). Robo-VLN has no stop
    /// thresholds of its own (its policy has a stop head), so the STOP rule keeps habitat-lab's
    /// `min_abs_lin_speed` 0.025 m/s and `min_abs_ang_speed` 1 deg/s.
    pub fn robo_vln() -> Self {
        let max_turn_deg = 1.0f64.to_degrees();
        Self { lin_vel_range: [0.0, 1.0], ang_vel_range: [-max_turn_deg, max_turn_deg], min_abs_lin_speed: 0.025, min_abs_ang_speed: 1.0, time_step: 1.0 / 30.0 }
    }

    /// Every number finite and in a range where the motion makes sense; the error names the
    /// field.
    pub fn check(&self) -> Result<(), String> {
        let finite = |what: &str, v: &[f64]| if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(format!("{what} {v:?} is not finite")) };
        finite("lin_vel_range", &self.lin_vel_range)?;
        finite("ang_vel_range", &self.ang_vel_range)?;
        finite("min_abs_lin_speed", &[self.min_abs_lin_speed])?;
        finite("min_abs_ang_speed", &[self.min_abs_ang_speed])?;
        finite("time_step", &[self.time_step])?;
        let [l0, l1] = self.lin_vel_range;
        if !(l0 < l1 && l0.abs() <= 10.0 && l1.abs() <= 10.0) {
            return Err(format!("lin_vel_range [{l0}, {l1}] must be [low, high] with low < high within +-10 m/s"));
        }
        let [a0, a1] = self.ang_vel_range;
        if !(a0 < a1 && a0.abs() <= 720.0 && a1.abs() <= 720.0) {
            return Err(format!("ang_vel_range [{a0}, {a1}] must be [low, high] with low < high within +-720 deg/s"));
        }
        if !(self.min_abs_lin_speed >= 0.0 && self.min_abs_lin_speed < l1.abs().max(l0.abs())) {
            return Err(format!("min_abs_lin_speed {} must be >= 0 and below the fastest speed of lin_vel_range", self.min_abs_lin_speed));
        }
        if !(self.min_abs_ang_speed >= 0.0 && self.min_abs_ang_speed < a1.abs().max(a0.abs())) {
            return Err(format!("min_abs_ang_speed {} must be >= 0 and below the fastest rate of ang_vel_range", self.min_abs_ang_speed));
        }
        // A step moves at most 5 m, as a discrete forward step may.
        if !(self.time_step > 0.0 && self.time_step <= 10.0 && l1.abs().max(l0.abs()) * self.time_step <= 5.0) {
            return Err(format!("time_step {} must be in (0, 10] s and move at most 5 m per step", self.time_step));
        }
        Ok(())
    }

    /// habitat's scaling of a command in [-1, 1] onto a range: -1 is the low end, 1 the high.
    fn scale(c: f64, [lo, hi]: [f64; 2]) -> f64 {
        lo + (c + 1.0) / 2.0 * (hi - lo)
    }

    /// The inverse of [`Self::scale`], clipped to [-1, 1].
    fn unscale(v: f64, [lo, hi]: [f64; 2]) -> f64 {
        (2.0 * (v - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)
    }

    /// Linear speed (m/s) and turn rate (deg/s) of a command pair in [-1, 1].
    pub fn velocities(&self, linear: f64, angular: f64) -> (f64, f64) {
        (Self::scale(linear, self.lin_vel_range), Self::scale(angular, self.ang_vel_range))
    }

    /// The commands in [-1, 1] that ask for `v` m/s and `w_deg` deg/s (clipped to the ranges).
    pub fn commands_for(&self, v: f64, w_deg: f64) -> (f64, f64) {
        (Self::unscale(v, self.lin_vel_range), Self::unscale(w_deg, self.ang_vel_range))
    }

    /// The command habitat reads as STOP: zero speed and zero turn (for ranges that hold 0).
    pub fn stop_command(&self) -> (f64, f64) {
        self.commands_for(0.0, 0.0)
    }

    /// habitat-lab's stop rule: both speeds below their thresholds.
    pub fn is_stop(&self, v: f64, w_deg: f64) -> bool {
        v.abs() < self.min_abs_lin_speed && w_deg.abs() < self.min_abs_ang_speed
    }

    /// Explicit Euler over `time_step`: the end position on the floor plane (x, z) and the end
    /// heading, from `v` m/s along the current heading and `w_rad` rad/s of turn.
    pub fn integrate(&self, pose: Pose, v: f64, w_rad: f64) -> ([f64; 2], f64) {
        let f = heading_direction(pose.heading);
        let d = v * self.time_step;
        let p = pose.position;
        ([p[0] + f[0] * d, p[2] + f[2] * d], wrap_angle(pose.heading + w_rad * self.time_step))
    }

    /// Fastest forward speed, m/s, and turn rate, rad/s, the ranges allow.
    pub fn max_forward(&self) -> f64 {
        self.lin_vel_range[1].max(0.0)
    }

    pub fn max_turn(&self) -> f64 {
        self.ang_vel_range[1].min(-self.ang_vel_range[0]).max(0.0).to_radians()
    }
}

/// One integrated velocity step through the navmesh filter: the new pose and whether it
/// collided, by habitat-lab's rule (`VelocityAction.step`): the squared distance moved after
/// the filter, plus 1e-5, is less than before it. The turn applies even when blocked.
pub fn move_with_velocity(map: &NavMap, pose: Pose, control: &VelocityControl, v: f64, w_deg: f64, allow_sliding: bool) -> (Pose, bool) {
    let p = pose.position;
    let (to, heading) = control.integrate(pose, v, w_deg.to_radians());
    let from = [p[0], p[2]];
    let (mut end, _) = try_step(map, from, to, allow_sliding);
    if allow_sliding && end == from && to != from {
        end = slide_along_cell_edge(map, from, to).unwrap_or(from);
    }
    let d2 = |a: [f64; 2]| (a[0] - from[0]).powi(2) + (a[1] - from[1]).powi(2);
    let collided = d2(end) + 1e-5 < d2(to);
    (Pose { position: [end[0], p[1], end[1]], heading }, collided)
}

/// The slide of a step too short for `try_step`'s: that one ends on a cell centre, and a
/// velocity step (3.3 cm at Robo-VLN's 1 m/s and 1/30 s) is shorter than a 5 cm cell, so it
/// would find none and stop dead at every wall. The map's walls are cell edges, along x or z,
/// so the slide along the wall is the step's x or z component alone: the free one that ends
/// nearer the intended end, as a navmesh slide keeps the motion along the wall.
fn slide_along_cell_edge(map: &NavMap, from: [f64; 2], to: [f64; 2]) -> Option<[f64; 2]> {
    let cands = [[to[0], from[1]], [from[0], to[1]]];
    let d = |a: [f64; 2]| (a[0] - to[0]).powi(2) + (a[1] - to[1]).powi(2);
    cands
        .into_iter()
        .filter(|c| *c != from && map.segment_free(from, *c))
        .min_by(|a, b| d(*a).total_cmp(&d(*b)))
}

/// How an episode's agent acts: VLN-CE's four discrete actions, or velocity commands.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ActionSpace {
    /// STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT with the profile's step and turn angle.
    #[default]
    Discrete,
    /// habitat-lab's `VelocityAction` with these settings.
    Velocity(VelocityControl),
}

impl ActionSpace {
    pub fn is_discrete(&self) -> bool {
        matches!(self, ActionSpace::Discrete)
    }

    pub fn velocity(&self) -> Option<&VelocityControl> {
        match self {
            ActionSpace::Velocity(v) => Some(v),
            ActionSpace::Discrete => None,
        }
    }

    /// A short name for messages.
    pub fn describe(&self) -> String {
        match self {
            ActionSpace::Discrete => "discrete (STOP/MOVE_FORWARD/TURN_LEFT/TURN_RIGHT)".into(),
            ActionSpace::Velocity(v) => format!("velocity (linear {:?} m/s, angular {:?} deg/s, time step {:.4} s)", v.lin_vel_range, v.ang_vel_range, v.time_step),
        }
    }

    pub fn check(&self) -> Result<(), String> {
        match self {
            ActionSpace::Discrete => Ok(()),
            ActionSpace::Velocity(v) => v.check(),
        }
    }

    /// The action space a synth plan names: "discrete", "velocity" (habitat-lab's defaults) or
    /// "robo-vln" (Robo-VLN's settings).
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "discrete" => Some(ActionSpace::Discrete),
            "velocity" | "habitat-velocity" => Some(ActionSpace::Velocity(VelocityControl::habitat_default())),
            "robo-vln" => Some(ActionSpace::Velocity(VelocityControl::robo_vln())),
            _ => None,
        }
    }
}

/// An agent or controller that acts in one action space was given an episode of another.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{who} acts with {wanted} actions, but dataset `{dataset}` uses the {found} action space; pick an agent or controller for that action space")]
pub struct ActionSpaceMismatch {
    pub who: String,
    pub wanted: String,
    pub dataset: String,
    pub found: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn builtin_settings_pass_and_bad_ones_name_the_field() {
        VelocityControl::habitat_default().check().unwrap();
        VelocityControl::robo_vln().check().unwrap();
        let mut v = VelocityControl::robo_vln();
        v.time_step = 0.0;
        assert!(v.check().unwrap_err().contains("time_step"));
        let mut v = VelocityControl::robo_vln();
        v.lin_vel_range = [1.0, 0.0];
        assert!(v.check().unwrap_err().contains("lin_vel_range"));
        let mut v = VelocityControl::robo_vln();
        v.ang_vel_range[0] = f64::NAN;
        assert!(v.check().unwrap_err().contains("ang_vel_range"));
        let mut v = VelocityControl::robo_vln();
        v.min_abs_lin_speed = 5.0;
        assert!(v.check().unwrap_err().contains("min_abs_lin_speed"));
    }

    #[test]
    fn commands_scale_onto_the_ranges_as_habitat_does() {
        let h = VelocityControl::habitat_default();
        assert_eq!(h.velocities(-1.0, -1.0), (0.0, -10.0));
        assert_eq!(h.velocities(1.0, 1.0), (0.25, 10.0));
        assert_eq!(h.velocities(0.0, 0.0), (0.125, 0.0));
        let (l, a) = h.commands_for(0.125, 5.0);
        assert!((l - 0.0).abs() < 1e-12 && (a - 0.5).abs() < 1e-12);
        // The zero-velocity command is exactly zero after scaling: habitat's STOP.
        let (l, a) = h.stop_command();
        assert_eq!(h.velocities(l, a), (0.0, 0.0));
        assert!(h.commands_for(9.0, -99.0) == (1.0, -1.0), "clipped");
    }

    #[test]
    fn stop_rule_at_the_thresholds() {
        let h = VelocityControl::habitat_default();
        assert!(h.is_stop(0.0, 0.0));
        assert!(h.is_stop(0.0249, -0.99));
        // Strictly below both: at a threshold it moves.
        assert!(!h.is_stop(0.025, 0.0));
        assert!(!h.is_stop(0.0, 1.0));
        assert!(!h.is_stop(0.0, -1.0));
        assert!(!h.is_stop(0.2, 0.0));
    }

    #[test]
    fn straight_command_moves_v_dt_along_the_heading_and_a_turn_changes_heading_by_w_dt() {
        let h = VelocityControl::habitat_default();
        // Heading +90 degrees faces -x.
        let pose = Pose::new([1.0, 0.0, 1.0], FRAC_PI_2);
        let (p, heading) = h.integrate(pose, 0.25, 0.0);
        assert!((p[0] - 0.75).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12, "{p:?}");
        assert!((heading - FRAC_PI_2).abs() < 1e-12);
        let (p, heading) = h.integrate(pose, 0.0, 10f64.to_radians());
        assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12);
        assert!((heading - (FRAC_PI_2 + 10f64.to_radians())).abs() < 1e-12);
        // Explicit Euler: the translation uses the heading before the turn.
        let (p, _) = h.integrate(Pose::new([0.0, 0.0, 0.0], 0.0), 0.25, 10f64.to_radians());
        assert!(p[0].abs() < 1e-12 && (p[1] + 0.25).abs() < 1e-12, "{p:?}");
        let r = VelocityControl::robo_vln();
        let (p, _) = r.integrate(Pose::new([0.0, 0.0, 0.0], 0.0), 1.0, 0.0);
        assert!((p[1] + 1.0 / 30.0).abs() < 1e-12);
    }

    use crate::env::motion::tests::half_room;

    #[test]
    fn a_command_into_a_wall_collides_slides_with_sliding_and_stays_put_without() {
        let m = half_room();
        let h = VelocityControl::habitat_default();
        // Free: no collision, moved v * dt.
        let (p, hit) = move_with_velocity(&m, Pose::new([1.0, 0.0, 1.0], FRAC_PI_2), &h, 0.25, 0.0, true);
        assert!(!hit && (p.position[0] - 0.75).abs() < 1e-12);
        // Heading -45 degrees faces +x and -z: diagonally into the wall at x = 2.
        let start = Pose::new([1.92, 0.0, 2.0], -std::f64::consts::FRAC_PI_4);
        let (p, hit) = move_with_velocity(&m, start, &h, 0.25, 5.0, true);
        assert!(hit, "collided");
        assert!(p.position[0] < 2.0 && p.position[2] < 1.9, "slid along the wall to {:?}", p.position);
        assert!((p.heading - (start.heading + 5f64.to_radians())).abs() < 1e-12, "the turn applies");
        let (p, hit) = move_with_velocity(&m, start, &h, 0.25, 5.0, false);
        assert!(hit && p.position == start.position, "without sliding it stays put");
        assert!((p.heading - (start.heading + 5f64.to_radians())).abs() < 1e-12);
    }

    #[test]
    fn action_space_reads_with_a_discrete_default_and_names_velocity_settings() {
        assert_eq!(ActionSpace::default(), ActionSpace::Discrete);
        let v = ActionSpace::by_name("robo-vln").unwrap();
        let json = serde_json::to_string(&v).unwrap();
        assert!(json.contains("\"type\":\"velocity\"") && json.contains("time_step"), "{json}");
        assert_eq!(serde_json::from_str::<ActionSpace>(&json).unwrap(), v);
        assert!(serde_json::from_str::<ActionSpace>(r#"{"type":"velocity","lin_vel_range":[0,1]}"#).is_err());
        assert!(ActionSpace::by_name("joystick").is_none());
    }
}

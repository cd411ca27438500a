//! Per-episode trace: the graph at each planning step and the chosen goal, returned as the
//! agent's JSON value (the runner stores it with the trajectory).
//!
//! The same types read it back: [`EpisodeTrace::read`] is the one reader of stored traces
//! (`vln report` draws the last step's graph, `vln export foxglove` every step's), so the
//! shape written and the shape read cannot drift apart, and both users get the same checks.

use super::planner::{Decision, StopReason};
use super::waypoints::Waypoint;
use crate::geometry::Point3;
use crate::maps::topo::{Localised, TopoMap};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GhostTrace {
    pub id: usize,
    pub position: Point3,
    #[serde(default)]
    pub fronts: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointTrace {
    pub angle_cw_deg: f64,
    pub distance: f64,
    pub position: Point3,
    /// "visited:N", "merged:G" or "new:G".
    pub outcome: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GoalTrace {
    Ghost { id: usize, position: Point3, front: usize },
    Stop { node: usize, position: Point3, reason: StopReason },
}

/// One planning step. Only the pose is required when read: the map-less agents' steps (the
/// ovlmap agent's: pose and actions, no graph) read as steps with an empty graph and no goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTrace {
    #[serde(default)]
    pub step: usize,
    /// The current node, an index into `nodes` (0 in a step without a graph).
    #[serde(default)]
    pub node: usize,
    pub position: Point3,
    pub heading: f64,
    #[serde(default)]
    pub waypoints: Vec<WaypointTrace>,
    #[serde(default)]
    pub nodes: Vec<Point3>,
    #[serde(default)]
    pub ghosts: Vec<GhostTrace>,
    /// [a, b, weight]
    #[serde(default)]
    pub edges: Vec<(usize, usize, f64)>,
    #[serde(default)]
    pub stop_score: f64,
    /// Always there in a graph agent's step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<GoalTrace>,
    /// Low-level actions taken for this step (back path, approach, tryouts).
    #[serde(default)]
    pub actions: usize,
    #[serde(default)]
    pub tryouts: usize,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EpisodeTrace {
    pub waypoints: String,
    pub planner: String,
    pub steps: Vec<StepTrace>,
}

/// Why a stored trace cannot be used; the caller names the record.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("the agent trace does not have the shape of a planning trace")]
    Shape(#[source] serde_json::Error),
    #[error("agent trace step {step}: a position or heading is not finite")]
    NotFinite { step: usize },
    #[error("agent trace step {step}: edge [{a}, {b}] names a node that does not exist (the step has {nodes})")]
    Edge { step: usize, a: usize, b: usize, nodes: usize },
    #[error("agent trace step {step}: ghost {ghost} has a front node that does not exist (the step has {nodes})")]
    Front { step: usize, ghost: usize, nodes: usize },
}

fn finite(p: &Point3) -> bool {
    p.iter().all(|v| v.is_finite())
}

impl EpisodeTrace {
    /// The planning trace in a record's agent value, checked so that its users can index and
    /// draw it without further tests: every position and heading finite, every edge and ghost
    /// front naming a node of its step. None for agents whose value has no `steps`.
    pub fn read(agent: &serde_json::Value) -> Result<Option<Self>, TraceError> {
        if agent.get("steps").is_none() {
            return Ok(None);
        }
        // From the borrowed value: a trace is most of a record, not worth a copy.
        let trace = Self::deserialize(agent).map_err(TraceError::Shape)?;
        for (k, s) in trace.steps.iter().enumerate() {
            let n = s.nodes.len();
            let goal = s.goal.as_ref().map(|g| match g {
                GoalTrace::Ghost { position, .. } | GoalTrace::Stop { position, .. } => position,
            });
            if !finite(&s.position) || !s.heading.is_finite() || !s.nodes.iter().all(finite) || !s.ghosts.iter().all(|g| finite(&g.position)) || !goal.is_none_or(finite) {
                return Err(TraceError::NotFinite { step: k });
            }
            if let Some(&(a, b, _)) = s.edges.iter().find(|&&(a, b, _)| a >= n || b >= n) {
                return Err(TraceError::Edge { step: k, a, b, nodes: n });
            }
            if let Some(g) = s.ghosts.iter().find(|g| g.fronts.iter().any(|&f| f >= n)) {
                return Err(TraceError::Front { step: k, ghost: g.id, nodes: n });
            }
        }
        Ok(Some(trace))
    }
}

pub fn localised(l: &Localised) -> String {
    match l {
        Localised::Visited(n) => format!("visited:{n}"),
        Localised::Merged(g) => format!("merged:{g}"),
        Localised::New(g) => format!("new:{g}"),
    }
}

/// Snapshot of the graph before the decision is carried out (the chosen ghost still in it).
#[allow(clippy::too_many_arguments)]
pub fn step_trace(step: usize, node: usize, position: Point3, heading: f64, wps: &[Waypoint], out: &[Localised], map: &TopoMap, stop_score: f64, decision: &Decision) -> StepTrace {
    let goal = match *decision {
        Decision::Ghost { id, .. } => {
            let g = map.ghost(id);
            GoalTrace::Ghost { id, position: g.map_or([0.0; 3], |g| g.mean), front: g.map_or(node, |g| map.front_of(g).1) }
        }
        Decision::Stop { node, reason } => GoalTrace::Stop { node, position: map.nodes[node].position, reason },
    };
    StepTrace {
        step,
        node,
        position,
        heading,
        waypoints: wps
            .iter()
            .zip(out)
            .map(|(w, l)| WaypointTrace { angle_cw_deg: w.angle_cw.to_degrees(), distance: w.distance, position: w.position, outcome: localised(l) })
            .collect(),
        nodes: map.nodes.iter().map(|n| n.position).collect(),
        ghosts: map.ghosts.iter().map(|g| GhostTrace { id: g.id, position: g.mean, fronts: g.fronts.clone() }).collect(),
        edges: map.edges.clone(),
        stop_score,
        goal: Some(goal),
        actions: 0,
        tryouts: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn step(extra: serde_json::Value) -> serde_json::Value {
        let mut s = json!({"step": 0, "node": 0, "position": [0.0, 0.0, 0.0], "heading": 0.0, "nodes": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "ghosts": [], "edges": [[0, 1, 1.0]], "actions": 2});
        s.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        s
    }

    #[test]
    fn a_trace_reads_back_as_written() {
        let trace = EpisodeTrace {
            waypoints: "oracle".into(),
            planner: "oracle".into(),
            steps: vec![StepTrace {
                step: 0,
                node: 1,
                position: [0.5, 0.0, -1.0],
                heading: 0.25,
                waypoints: vec![WaypointTrace { angle_cw_deg: 30.0, distance: 1.5, position: [1.0, 0.0, -2.0], outcome: "new:3".into() }],
                nodes: vec![[0.0; 3], [0.5, 0.0, -1.0]],
                ghosts: vec![GhostTrace { id: 3, position: [1.0, 0.0, -2.0], fronts: vec![1] }],
                edges: vec![(0, 1, 1.1)],
                stop_score: 0.125,
                goal: Some(GoalTrace::Stop { node: 1, position: [0.5, 0.0, -1.0], reason: StopReason::MaxSteps }),
                actions: 4,
                tryouts: 1,
            }],
        };
        let value = serde_json::to_value(&trace).unwrap();
        assert_eq!(EpisodeTrace::read(&value).unwrap(), Some(trace));
    }

    #[test]
    fn values_without_steps_have_no_trace_and_map_less_steps_an_empty_graph() {
        assert!(EpisodeTrace::read(&serde_json::Value::Null).unwrap().is_none());
        assert!(EpisodeTrace::read(&json!({"other": 1})).unwrap().is_none());
        // the ovlmap agent's steps: a pose and actions, other keys of its own
        let t = EpisodeTrace::read(&json!({"executor": "x", "steps": [{"step": 0, "position": [0.0, 0.0, 0.0], "heading": 1.0, "actions": 3, "subgoal": null}]})).unwrap().unwrap();
        assert_eq!(t.steps.len(), 1);
        assert!(t.steps[0].nodes.is_empty() && t.steps[0].goal.is_none() && t.steps[0].actions == 3);
    }

    #[test]
    fn malformed_traces_are_refused_saying_where() {
        let read = |steps: serde_json::Value| EpisodeTrace::read(&json!({ "steps": steps })).unwrap_err().to_string();
        let e = read(json!([step(json!({})), step(json!({"edges": [[0, 3, 1.0]]}))]));
        assert!(e.contains("step 1") && e.contains("edge [0, 3]") && e.contains("has 2"), "{e}");
        let e = read(json!([step(json!({"ghosts": [{"id": 7, "position": [0.0, 0.0, 0.0], "fronts": [5]}]}))]));
        assert!(e.contains("step 0") && e.contains("ghost 7"), "{e}");
        let e = read(json!([step(json!({"heading": f64::INFINITY}))]));
        assert!(e.contains("shape") || e.contains("not finite"), "{e}");
        let e = read(json!([step(json!({"nodes": "none"}))]));
        assert!(e.contains("shape"), "{e}");
        let e = read(json!("not a list"));
        assert!(e.contains("shape"), "{e}");
    }
}

//! Per-episode metrics from a recorded trajectory.

use super::convention::Convention;
use super::dtw::{dtw, euclidean, fastdtw};
use crate::format::episodes::Episode;
use crate::geometry::Point3;
use crate::nav::geodesic::{DistanceField, GeodesicError};
use serde::{Deserialize, Serialize};

/// VLN-CE's `TASK.SUCCESS_DISTANCE` (vlnce_task.yaml: `SUCCESS.SUCCESS_DISTANCE`,
/// `SPL.SUCCESS_DISTANCE` and the `NDTW` measure all read 3.0): the success threshold and the
/// nDTW normaliser, the default of `[metrics] success_distance`.
pub const SUCCESS_DISTANCE: f64 = 3.0;

/// Where SPL's shortest-path length d0 comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SplReference {
    /// habitat-lab v0.1.7 (`habitat/tasks/nav/nav.py`, `SPL.reset_metric`): the
    /// `DistanceToGoal` measure at reset, i.e. the geodesic distance from the start to the goal
    /// on this scene's map. VLN-CE pins v0.1.7.
    #[default]
    ResetDistance,
    /// habitat-lab v0.1.4: `episode.info["geodesic_distance"]` as the episodes file stores it.
    EpisodeInfo,
}

impl SplReference {
    pub fn name(self) -> &'static str {
        match self {
            SplReference::ResetDistance => "reset-distance",
            SplReference::EpisodeInfo => "episode-info",
        }
    }
}

/// How episodes are scored: the convention and the settings VLN-CE's task config holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scoring {
    pub convention: Convention,
    /// Success threshold and nDTW normaliser, metres (VLN-CE `SUCCESS_DISTANCE`).
    pub success_distance: f64,
    /// SPL's d0 for the vlnce, vlnce-fastdtw and r4r conventions (etpnav always uses the
    /// distance at reset, ETPNav's `distances[0]`).
    pub spl_reference: SplReference,
}

impl Scoring {
    /// VLN-CE's settings under `convention`.
    pub fn new(convention: Convention) -> Self {
        Scoring { convention, success_distance: SUCCESS_DISTANCE, spl_reference: SplReference::default() }
    }
}

/// fastdtw's radius as VLN-CE calls it (the package default).
pub const FASTDTW_RADIUS: usize = 1;

/// What the replay recorded for one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeTrace {
    /// The agent position after reset and after every action.
    pub positions: Vec<Point3>,
    pub stop_called: bool,
    pub steps: usize,
    /// None when unknown (trajectories from a predictions file carry none).
    pub collisions: Option<usize>,
    /// Per action, how far the position was snapped back onto the navigable map.
    pub snap_distances: Vec<f64>,
}

/// One episode's metrics, named as VLN-CE reports them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct EpisodeMetrics {
    pub episode_id: String,
    /// Trajectory length, metres.
    pub tl: f64,
    /// Navigation error: geodesic distance from the final position to the goal.
    pub ne: f64,
    pub osr: f64,
    pub sr: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub sdtw: f64,
    pub steps: f64,
    /// A count, except under [`Convention::Etpnav`], which reports count / positions; None
    /// when the trajectory came without them (re-scored predictions).
    pub collisions: Option<f64>,
    /// Oracle navigation error: the least geodesic distance to the goal along the trajectory.
    pub oracle_ne: f64,
    /// Mean snap distance per action (0 when none were recorded).
    pub snap_distance: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("episode {episode_id}: goal unreachable from the start")]
    UnreachableGoal { episode_id: String },
    #[error("episode {episode_id}: the trace has no positions")]
    EmptyTrace { episode_id: String },
    #[error("episode {episode_id}: no goal")]
    NoGoal { episode_id: String },
    #[error("episode {episode_id}: no ground-truth locations for nDTW")]
    NoLocations { episode_id: String },
    #[error("episode {episode_id}: no reference path (needed by the r4r convention)")]
    NoReferencePath { episode_id: String },
    #[error("episode {episode_id}: {what} is not finite")]
    NonFinite { episode_id: String, what: &'static str },
    #[error("episode {episode_id}: position {index} {position:?} is off the navigable map")]
    OffMap { episode_id: String, index: usize, position: Point3 },
    #[error("episode {episode_id}: {source}")]
    Geodesic { episode_id: String, source: GeodesicError },
}

fn finite3(p: &Point3) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// Positions kept only when they differ from the previous kept one (VLN-CE `NDTW`, ETPNav
/// `Position`: exact float equality).
fn dedup(positions: &[Point3]) -> Vec<Point3> {
    let mut out: Vec<Point3> = Vec::with_capacity(positions.len());
    for &p in positions {
        if out.last() != Some(&p) {
            out.push(p);
        }
    }
    out
}

/// Score one episode. `field` is the distance field to the episode's goal. An unreachable
/// goal (d0 or the start's distance infinite) is [`MetricsError::UnreachableGoal`], which
/// callers count and exclude.
pub fn score_episode(trace: &EpisodeTrace, episode: &Episode, field: &DistanceField, scoring: &Scoring) -> Result<EpisodeMetrics, MetricsError> {
    let convention = scoring.convention;
    let threshold = scoring.success_distance;
    let id = || episode.episode_id.clone();
    let non_finite = |what| MetricsError::NonFinite { episode_id: id(), what };
    let goal = episode.goal().ok_or_else(|| MetricsError::NoGoal { episode_id: id() })?;
    if trace.positions.is_empty() {
        return Err(MetricsError::EmptyTrace { episode_id: id() });
    }
    if !trace.positions.iter().all(finite3) {
        return Err(non_finite("a trace position"));
    }
    if !episode.locations.iter().all(finite3) {
        return Err(non_finite("a ground-truth location"));
    }
    if !trace.snap_distances.iter().all(|d| d.is_finite()) {
        return Err(non_finite("a snap distance"));
    }
    if episode.locations.is_empty() {
        return Err(MetricsError::NoLocations { episode_id: id() });
    }
    if !(threshold.is_finite() && threshold > 0.0) {
        return Err(non_finite("the success distance"));
    }
    let info_d0 = episode.info.geodesic_distance;
    if info_d0.is_nan() || info_d0 < 0.0 {
        return Err(non_finite("info.geodesic_distance"));
    }
    if info_d0.is_infinite() || !field.distance(episode.start_position).is_finite() {
        return Err(MetricsError::UnreachableGoal { episode_id: id() });
    }

    // R4R measures against the end of the reference path; reuse the goal field when they agree.
    let own_field;
    let target_field = if convention == Convention::R4r {
        let end = *episode.reference_path.last().ok_or_else(|| MetricsError::NoReferencePath { episode_id: id() })?;
        if !finite3(&end) {
            return Err(non_finite("the reference path's end"));
        }
        if euclidean(end, field.goal()) < 1e-6 || euclidean(end, goal.position) < 1e-6 {
            field
        } else {
            own_field = DistanceField::from_goal(field.map(), end).map_err(|source| MetricsError::Geodesic { episode_id: id(), source })?;
            &own_field
        }
    } else {
        field
    };

    // ETPNav records positions only when they change; everything else sees every position.
    let positions: Vec<Point3> = match convention {
        Convention::Etpnav => dedup(&trace.positions),
        _ => trace.positions.clone(),
    };
    let distances: Vec<f64> = positions.iter().map(|&p| target_field.distance(p)).collect();
    if let Some(index) = distances.iter().position(|d| !d.is_finite()) {
        return Err(MetricsError::OffMap { episode_id: id(), index, position: positions[index] });
    }
    let ne = *distances.last().unwrap_or(&f64::INFINITY);
    let oracle_ne = distances.iter().copied().fold(f64::INFINITY, f64::min);
    let tl: f64 = positions.windows(2).map(|w| euclidean(w[1], w[0])).sum();

    // habitat-lab's Success and VLN-CE's OracleSuccess compare with `<`; ETPNav and R4R with `<=`.
    let _ = goal;
    let (success, oracle) = match convention {
        Convention::Vlnce | Convention::VlnceFastdtw => (trace.stop_called && ne < threshold, oracle_ne < threshold),
        Convention::Etpnav => (ne <= threshold, oracle_ne <= threshold),
        Convention::R4r => (trace.stop_called && ne <= threshold, oracle_ne <= threshold),
    };
    let sr = f64::from(u8::from(success));
    let osr = f64::from(u8::from(oracle));

    let reference_length = match (convention, scoring.spl_reference) {
        (Convention::Etpnav, _) => distances[0],
        (_, SplReference::ResetDistance) => target_field.distance(episode.start_position),
        (_, SplReference::EpisodeInfo) => info_d0,
    };
    if !reference_length.is_finite() {
        return Err(MetricsError::UnreachableGoal { episode_id: id() });
    }
    let denom = reference_length.max(tl);
    // 0 / 0 only when the start is the goal and the agent never moved: a perfect episode.
    let spl = if denom > 0.0 { sr * reference_length / denom } else { sr };

    let q = dedup(&trace.positions);
    let dtw_distance = match convention {
        Convention::Vlnce | Convention::R4r => dtw(&q, &episode.locations),
        Convention::VlnceFastdtw | Convention::Etpnav => fastdtw(&q, &episode.locations, FASTDTW_RADIUS),
    };
    let ndtw = (-dtw_distance / (episode.locations.len() as f64 * threshold)).exp();
    let sdtw = sr * ndtw;

    let collisions = trace.collisions.map(|c| match convention {
        Convention::Etpnav => c as f64 / positions.len() as f64,
        _ => c as f64,
    });
    let snap_distance = if trace.snap_distances.is_empty() {
        0.0
    } else {
        trace.snap_distances.iter().sum::<f64>() / trace.snap_distances.len() as f64
    };
    Ok(EpisodeMetrics {
        episode_id: id(),
        tl,
        ne,
        osr,
        sr,
        spl,
        ndtw,
        sdtw,
        steps: trace.steps as f64,
        collisions,
        oracle_ne,
        snap_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::episodes::{EpisodeInfo, Goal, Instruction};
    use crate::nav::NavMap;

    /// A 12 m x 12 m open room at 10 cm, origin (0, 0): geodesic = Euclidean everywhere.
    fn room() -> NavMap {
        let mut m = NavMap::new_blocked(0, 0.0, [0.0, 0.0], 0.1, 120, 120, 0.18);
        m.cells.iter_mut().for_each(|c| *c = 1);
        m
    }

    fn p(x: f64, z: f64) -> Point3 {
        [x, 0.0, z]
    }

    /// Start (1, 1), goal (9, 1), reference and locations along the straight line.
    fn episode() -> Episode {
        Episode {
            episode_id: "ep1".into(),
            trajectory_id: "t1".into(),
            scene_id: "s".into(),
            start_position: p(1.0, 1.0),
            start_rotation: [0.0, 0.0, 0.0, 1.0],
            goals: vec![Goal { position: p(9.0, 1.0), radius: 3.0 }],
            reference_path: vec![p(1.0, 1.0), p(5.0, 1.0), p(9.0, 1.0)],
            locations: (0..=8).map(|i| p(1.0 + i as f64, 1.0)).collect(),
            info: EpisodeInfo { geodesic_distance: 8.0 },
            instruction: Instruction { instruction_text: "go".into(), instruction_id: "i".into(), language: "en-US".into(), ..Default::default() },
            landmarks: vec![],
            ..Default::default()
        }
    }

    fn trace(positions: Vec<Point3>, stop: bool) -> EpisodeTrace {
        let steps = positions.len() - 1;
        EpisodeTrace { positions, stop_called: stop, steps, collisions: Some(2), snap_distances: vec![0.0, 0.1, 0.2] }
    }

    fn score(t: &EpisodeTrace, e: &Episode, c: Convention) -> EpisodeMetrics {
        let field = DistanceField::from_goal(&room(), e.goals[0].position).unwrap();
        score_episode(t, e, &field, &Scoring::new(c)).unwrap()
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }

    #[test]
    fn perfect_follower() {
        let e = episode();
        let t = trace(e.locations.clone(), true);
        let m = score(&t, &e, Convention::Vlnce);
        close(m.tl, 8.0);
        close(m.ne, 0.0);
        close(m.oracle_ne, 0.0);
        assert_eq!((m.sr, m.osr), (1.0, 1.0));
        close(m.spl, 1.0);
        close(m.ndtw, 1.0);
        close(m.sdtw, 1.0);
        assert_eq!((m.steps, m.collisions), (8.0, Some(2.0)));
        close(m.snap_distance, 0.1);
    }

    #[test]
    fn detour_lowers_spl_and_ndtw() {
        let e = episode();
        // Up 3 m, across 8 m, down 2 m: stops 1 m from the goal.
        let pos = vec![p(1.0, 1.0), p(1.0, 4.0), p(9.0, 4.0), p(9.0, 2.0)];
        let m = score(&trace(pos.clone(), true), &e, Convention::Vlnce);
        close(m.tl, 13.0);
        close(m.ne, 1.0);
        assert_eq!(m.sr, 1.0);
        close(m.spl, 8.0 / 13.0);
        let want = dtw(&pos, &e.locations);
        close(m.ndtw, (-want / (9.0 * 3.0)).exp());
        close(m.sdtw, m.ndtw);
        assert!(m.ndtw < 1.0);
    }

    #[test]
    fn ndtw_hand_worked() {
        let mut e = episode();
        e.locations = vec![p(1.0, 1.0), p(2.0, 1.0)];
        // Agent: (1,1) -> (1,2): costs 0 and then min over warps: (1,2) vs (2,1) = sqrt 2.
        let m = score(&trace(vec![p(1.0, 1.0), p(1.0, 2.0)], true), &e, Convention::Vlnce);
        close(m.ndtw, (-(2f64.sqrt()) / (2.0 * 3.0)).exp());
    }

    #[test]
    fn stop_outside_radius_fails() {
        let e = episode();
        let m = score(&trace(vec![p(1.0, 1.0), p(3.0, 1.0), p(5.0, 1.0)], true), &e, Convention::Vlnce);
        close(m.ne, 4.0);
        assert_eq!((m.sr, m.osr, m.spl, m.sdtw), (0.0, 0.0, 0.0, 0.0));
        close(m.tl, 4.0);
    }

    #[test]
    fn boundary_is_strict_for_vlnce_and_inclusive_for_etpnav_r4r() {
        let e = episode();
        // Exactly 3 m from the goal.
        let t = trace(vec![p(1.0, 1.0), p(6.0, 1.0)], true);
        let v = score(&t, &e, Convention::Vlnce);
        close(v.ne, 3.0);
        assert_eq!((v.sr, v.osr), (0.0, 0.0));
        let et = score(&t, &e, Convention::Etpnav);
        assert_eq!((et.sr, et.osr), (1.0, 1.0));
        let r = score(&t, &e, Convention::R4r);
        assert_eq!((r.sr, r.osr), (1.0, 1.0));
    }

    #[test]
    fn never_stopping() {
        let e = episode();
        let t = trace(e.locations.clone(), false);
        let m = score(&t, &e, Convention::Vlnce);
        close(m.ne, 0.0);
        assert_eq!((m.sr, m.osr, m.spl, m.sdtw), (0.0, 1.0, 0.0, 0.0));
        close(m.ndtw, 1.0);
        // ETPNav does not check STOP.
        let et = score(&t, &e, Convention::Etpnav);
        assert_eq!(et.sr, 1.0);
        close(et.spl, 1.0);
    }

    #[test]
    fn zero_length_path() {
        let e = episode();
        let t = EpisodeTrace { positions: vec![p(1.0, 1.0); 5], stop_called: true, steps: 4, collisions: Some(4), snap_distances: vec![] };
        let m = score(&t, &e, Convention::Vlnce);
        close(m.tl, 0.0);
        close(m.ne, 8.0);
        close(m.oracle_ne, 8.0);
        assert_eq!((m.sr, m.osr, m.spl), (0.0, 0.0, 0.0));
        // Q collapses to the start: DTW = sum over locations of |loc - start| = 0+1+...+8 = 36.
        close(m.ndtw, (-36.0f64 / 27.0).exp());
        close(m.snap_distance, 0.0);
        // ETPNav's collisions are per recorded (distinct) position: 4 / 1.
        let et = score(&t, &e, Convention::Etpnav);
        assert_eq!(et.collisions, Some(4.0));
        close(et.ndtw, m.ndtw);
    }

    #[test]
    fn start_at_goal_without_moving() {
        let mut e = episode();
        e.start_position = p(9.0, 1.0);
        e.info.geodesic_distance = 0.0;
        e.locations = vec![p(9.0, 1.0)];
        let t = EpisodeTrace { positions: vec![p(9.0, 1.0)], stop_called: true, steps: 1, collisions: Some(0), snap_distances: vec![] };
        let m = score(&t, &e, Convention::Vlnce);
        assert_eq!((m.sr, m.spl, m.ndtw), (1.0, 1.0, 1.0));
    }

    #[test]
    fn goal_reached_then_left() {
        let e = episode();
        let pos = vec![p(1.0, 1.0), p(5.0, 1.0), p(8.0, 1.0), p(5.0, 1.0), p(2.0, 1.0)];
        let m = score(&trace(pos, true), &e, Convention::Vlnce);
        close(m.oracle_ne, 1.0);
        close(m.ne, 7.0);
        assert_eq!((m.osr, m.sr, m.spl, m.sdtw), (1.0, 0.0, 0.0, 0.0));
        close(m.tl, 13.0);
    }

    #[test]
    fn unreachable_goal_is_an_error() {
        // A wall at x = 5 splits the room.
        let mut map = room();
        for r in 0..map.height {
            let i = map.index(50, r);
            map.cells[i] = 0;
        }
        let e = episode();
        let field = DistanceField::from_goal(&map, e.goals[0].position).unwrap();
        let t = trace(vec![p(1.0, 1.0), p(2.0, 1.0)], true);
        let err = score_episode(&t, &e, &field, &Scoring::new(Convention::Vlnce)).unwrap_err();
        assert_eq!(err, MetricsError::UnreachableGoal { episode_id: "ep1".into() });
        let mut e2 = episode();
        e2.info.geodesic_distance = f64::INFINITY;
        let field = DistanceField::from_goal(&room(), e2.goals[0].position).unwrap();
        assert!(matches!(score_episode(&t, &e2, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::UnreachableGoal { .. })));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let e = episode();
        let field = DistanceField::from_goal(&room(), e.goals[0].position).unwrap();
        let empty = EpisodeTrace { positions: vec![], stop_called: true, steps: 0, collisions: Some(0), snap_distances: vec![] };
        assert!(matches!(score_episode(&empty, &e, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::EmptyTrace { .. })));
        let nan = trace(vec![p(1.0, 1.0), p(f64::NAN, 1.0)], true);
        assert!(matches!(score_episode(&nan, &e, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::NonFinite { .. })));
        let off = trace(vec![p(1.0, 1.0), p(40.0, 1.0)], true);
        assert!(matches!(score_episode(&off, &e, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::OffMap { index: 1, .. })));
        let mut no_loc = episode();
        no_loc.locations.clear();
        let ok = trace(vec![p(1.0, 1.0)], true);
        assert!(matches!(score_episode(&ok, &no_loc, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::NoLocations { .. })));
        let mut no_goal = episode();
        no_goal.goals.clear();
        assert!(matches!(score_episode(&ok, &no_goal, &field, &Scoring::new(Convention::Vlnce)), Err(MetricsError::NoGoal { .. })));
    }

    #[test]
    fn spl_reference_is_the_distance_at_reset_unless_asked_for_the_episode_info() {
        // An episodes file whose stored geodesic distance disagrees with the scene's map (as
        // real data converted between simulator versions can): habitat-lab v0.1.7 takes the
        // DistanceToGoal at reset (8 m here), v0.1.4 the stored value.
        let mut e = episode();
        e.info.geodesic_distance = 6.0;
        let pos = vec![p(1.0, 1.0), p(1.0, 3.0), p(9.0, 3.0), p(9.0, 1.0)];
        let t = trace(pos, true);
        let field = DistanceField::from_goal(&room(), e.goals[0].position).unwrap();
        let v017 = score_episode(&t, &e, &field, &Scoring::new(Convention::Vlnce)).unwrap();
        close(v017.spl, 8.0 / 12.0);
        let v014 = Scoring { spl_reference: SplReference::EpisodeInfo, ..Scoring::new(Convention::Vlnce) };
        close(score_episode(&t, &e, &field, &v014).unwrap().spl, 6.0 / 12.0);
    }

    #[test]
    fn one_success_distance_for_success_and_ndtw_whatever_the_goal_radius() {
        let mut e = episode();
        e.goals[0].radius = 0.5;
        let t = trace(vec![p(1.0, 1.0), p(5.0, 1.0), p(7.0, 1.0)], true);
        let m = score(&t, &e, Convention::Vlnce);
        assert_eq!(m.sr, 1.0, "NE 2 m < SUCCESS_DISTANCE 3 m; the goal radius is not used");
        let strict = Scoring { success_distance: 1.0, ..Scoring::new(Convention::Vlnce) };
        let field = DistanceField::from_goal(&room(), e.goals[0].position).unwrap();
        let s = score_episode(&t, &e, &field, &strict).unwrap();
        assert_eq!(s.sr, 0.0);
        let q = dedup(&t.positions);
        close(s.ndtw, (-dtw(&q, &e.locations) / (9.0 * 1.0)).exp());
        close(m.ndtw, (-dtw(&q, &e.locations) / (9.0 * 3.0)).exp());
    }

    #[test]
    fn unknown_collisions_stay_unknown() {
        let e = episode();
        let mut t = trace(e.locations.clone(), true);
        t.collisions = None;
        assert_eq!(score(&t, &e, Convention::Vlnce).collisions, None);
        assert_eq!(score(&t, &e, Convention::Etpnav).collisions, None);
    }

    #[test]
    fn r4r_measures_against_reference_end() {
        let mut e = episode();
        e.reference_path = vec![p(1.0, 1.0), p(5.0, 5.0), p(9.0, 9.0)];
        let t = trace(vec![p(1.0, 1.0), p(9.0, 7.0)], true);
        let r = score(&t, &e, Convention::R4r);
        close(r.ne, 2.0);
        assert_eq!(r.sr, 1.0);
        let v = score(&t, &e, Convention::Vlnce);
        close(v.ne, 6.0);
        assert_eq!(v.sr, 0.0);
    }

    #[test]
    fn fastdtw_conventions_use_fastdtw() {
        let e = episode();
        let pos: Vec<Point3> = (0..30).map(|i| p(1.0 + 0.27 * i as f64, 1.0 + (i as f64 * 0.7).sin())).collect();
        let t = trace(pos.clone(), true);
        let f = score(&t, &e, Convention::VlnceFastdtw);
        close(f.ndtw, (-fastdtw(&pos, &e.locations, 1) / 27.0).exp());
        let x = score(&t, &e, Convention::Vlnce);
        close(x.ndtw, (-dtw(&pos, &e.locations) / 27.0).exp());
        assert!(f.ndtw <= x.ndtw + 1e-12);
    }

    #[test]
    fn metrics_serialise_with_vlnce_names() {
        let e = episode();
        let m = score(&trace(e.locations.clone(), true), &e, Convention::Vlnce);
        let v: serde_json::Value = serde_json::to_value(&m).unwrap();
        for k in ["tl", "ne", "osr", "sr", "spl", "ndtw", "sdtw", "steps", "collisions", "oracle_ne", "snap_distance"] {
            assert!(v[k].is_f64(), "{k}");
        }
        assert_eq!(serde_json::from_value::<EpisodeMetrics>(v).unwrap(), m);
    }
}

//! `vln export foxglove` and the Foxglove frames of captures: a tiny ETPNav run (oracle stages,
//! so every episode has a graph trace) exported and read back by the independent Python checker
//! (scripts/check_foxglove.py: mcap, mcap-protobuf-support and foxglove-schemas-protobuf), with
//! one pose per trajectory point, one graph per planning step, twelve views per planning step
//! each on a calibrated camera frame, and the frame tree root -> habitat_world -> agent / pano
//! -> cameras; the tiny captures' tree down to the cube faces; an unfinished run exported; and
//! the errors of a folder that is not a run and of a run whose capture is gone.

use crate::support::*;
use std::path::{Path, PathBuf};

/// scripts/check_foxglove.py on `file`: its printed report and its summary JSON.
fn check(file: &Path, dir: &Path) -> (String, serde_json::Value) {
    let json = dir.join(format!("{}.check.json", file.file_stem().unwrap().to_string_lossy()));
    let out = run_python(&repo_root().join("scripts/check_foxglove.py"), &[file.to_str().unwrap(), "--summary-json", json.to_str().unwrap()]);
    (out, serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap())
}

fn count(summary: &serde_json::Value, topic: &str) -> u64 {
    summary["topics"][topic]["messages"].as_u64().unwrap_or(0)
}

fn etpnav_oracle_config(dir: &Path, files: &[PathBuf]) -> PathBuf {
    write_eval_config(dir, "etp_fox", files, "name = \"etpnav\"\nwaypoints = \"oracle\"\nplanner = \"oracle\"", "")
}

#[test]
fn a_run_exports_and_every_message_decodes_against_its_foxglove_schema() {
    let t = tempfile::tempdir().unwrap();
    let (run, recs) = eval_run(&etpnav_oracle_config(t.path(), &tiny_files()), &[]);
    let out = vln_ok(&["export", "foxglove", run.to_str().unwrap()]);
    let file = run.join("foxglove.mcap");
    assert!(out.contains("14 episodes") && out.contains(&file.display().to_string()), "{out}");
    let (text, s) = check(&file, t.path());
    assert!(text.contains("every one decoded") && text.contains("check_foxglove: 1 files ok"), "{text}");
    assert_eq!(s["profile"], "vln-run-foxglove");

    let points: u64 = recs.iter().map(|r| r.trajectory.len() as u64).sum();
    let steps: u64 = recs.iter().map(|r| r.agent["steps"].as_array().unwrap().len() as u64).sum();
    let episodes = recs.len() as u64;
    assert!(steps >= episodes);
    assert_eq!(count(&s, "/agent/pose"), points, "one pose per trajectory point");
    // one graph per planning step, plus the clearing update at each episode's start
    assert_eq!(count(&s, "/agent/graph"), steps + episodes);
    // the tiny scene has one floor: its map under every episode
    assert_eq!(count(&s, "/scene/navmap"), episodes);
    assert_eq!(s["topics"]["/scene/navmap"]["schema"], "foxglove.Grid");
    for topic in ["/run/episode", "/episode/goal", "/episode/reference_path", "/episode/markers", "/episode/trajectory"] {
        assert_eq!(count(&s, topic), episodes, "{topic}");
    }
    for i in 0..12 {
        assert_eq!(count(&s, &format!("/agent/view_{i:02}/image")), steps);
        assert_eq!(count(&s, &format!("/agent/view_{i:02}/calibration")), steps);
    }
    // /tf: the root once, the agent at every point, the panorama at every planning step
    assert_eq!(count(&s, "/tf"), 1 + points + steps);
    assert_eq!(s["topics"]["/agent/view_00/image"]["schema"], "foxglove.CompressedImage");
    assert_eq!(s["topics"]["/agent/graph"]["schema"], "foxglove.SceneUpdate");

    // The frame tree: world (z up) -> habitat_world -> agent -> agent_camera, and -> pano ->
    // its twelve views; every view frame calibrated.
    let frames = &s["frames"];
    assert_eq!(s["roots"], serde_json::json!(["world"]));
    assert_eq!(frames["habitat_world"], "world");
    assert_eq!(frames["agent"], "habitat_world");
    assert_eq!(frames["agent_camera"], "agent");
    assert_eq!(frames["pano"], "habitat_world");
    for i in 0..12 {
        assert_eq!(frames[format!("pano_view_{i:02}")], "pano");
    }
    assert_eq!(s["calibrated_frames"].as_array().unwrap().len(), 12);
    assert!(text.contains("q [0.7071, 0, 0, 0.7071]"), "the root transform is +90 degrees about x:\n{text}");

    // Each planning step is logged at the trajectory point it planned from.
    let bytes = std::fs::read(&file).unwrap();
    let mut markers = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != "/run/episode" {
            continue;
        }
        let e: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let rec = recs.iter().find(|r| r.dataset == e["dataset"] && r.episode_id == e["episode_id"]).unwrap();
        let trace = rec.agent["steps"].as_array().unwrap();
        let at = e["planning_step_points"].as_array().unwrap();
        assert_eq!(at.len(), trace.len());
        for (st, i) in trace.iter().zip(at) {
            let p = rec.trajectory[i.as_u64().unwrap() as usize];
            let q: Vec<f64> = st["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert!((0..3).all(|k| (p[k] - q[k]).abs() < 1e-9), "episode {}: step at {p:?}, trace says {q:?}", rec.episode_id);
        }
        markers += 1;
    }
    assert_eq!(markers, episodes);

    // An unfinished run (no summary, a record still missing) exports the episodes it finished.
    std::fs::remove_file(run.join("summary.json")).unwrap();
    let lines = std::fs::read_to_string(run.join("episodes.jsonl")).unwrap();
    let kept: Vec<&str> = lines.lines().take(5).collect();
    std::fs::write(run.join("episodes.jsonl"), kept.join("\n") + "\n").unwrap();
    let part = t.path().join("part.mcap");
    let out = vln_ok(&["export", "foxglove", run.to_str().unwrap(), "--out", part.to_str().unwrap(), "--no-views"]);
    assert!(out.contains("5 episodes of an unfinished run") && out.contains("0 views"), "{out}");
    let (_, s) = check(&part, t.path());
    assert_eq!(count(&s, "/run/episode"), 5);
    assert_eq!(count(&s, "/agent/view_00/image"), 0);
    assert_eq!(count(&s, "/scene/navmap"), 0);
}

#[test]
fn captures_carry_the_frame_tree_down_to_the_cube_faces_with_calibrations() {
    let t = tempfile::tempdir().unwrap();
    let capture = tiny_data().join("scenes/tiny_s00.rxr-ce.mcap");
    let (text, s) = check(&capture, t.path());
    assert!(text.contains("every one decoded"), "{text}");
    let nodes = count(&s, "/lattice/pose");
    assert!(nodes > 0);
    let frames = &s["frames"];
    assert_eq!(s["roots"], serde_json::json!(["world"]));
    assert_eq!(frames["habitat_world"], "world");
    assert_eq!(frames["lattice_node"], "habitat_world");
    for face in ["front", "left", "back", "right", "up", "down"] {
        assert_eq!(frames[format!("cube_{face}")], "lattice_node");
        assert_eq!(count(&s, &format!("/lattice/calibration/{face}")), nodes);
        assert_eq!(count(&s, &format!("/lattice/rgb/{face}")), nodes);
    }
    // the static frames once, then the node's frame with each node
    assert_eq!(count(&s, "/tf"), 1 + nodes);
    assert_eq!(s["transforms"]["habitat_world -> lattice_node"], nodes);
    // RxR-CE's cameras are 0.88 m above the base
    assert!(text.contains("cube_front  (1 transform; first: t [0, 0.88, 0], q [1, 0, 0, 0])"), "{text}");
}

#[test]
fn a_folder_that_is_not_a_run_and_a_run_without_its_capture_are_errors_naming_the_file() {
    let t = tempfile::tempdir().unwrap();
    let (code, _, err) = vln(&["export", "foxglove", t.path().to_str().unwrap()]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("not a run folder") && err.contains("run.json"), "{err}");

    let data = tiny_copy();
    let files = vec![data.path().join("r2r-ce/val_unseen.mcap")];
    let (run, _) = eval_run(&etpnav_oracle_config(t.path(), &files), &[]);
    let capture = data.path().join("scenes/tiny_s00.r2r-ce.mcap");
    std::fs::remove_file(&capture).unwrap();
    let (code, _, err) = vln(&["export", "foxglove", run.to_str().unwrap()]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("tiny_s00.r2r-ce.mcap") && err.contains("--no-views"), "{err}");
    assert!(!run.join("foxglove.mcap").exists(), "no file is left under the real name");
    // without the views the capture is not needed
    let out = vln_ok(&["export", "foxglove", run.to_str().unwrap(), "--no-views"]);
    assert!(out.contains("0 views"), "{out}");
}

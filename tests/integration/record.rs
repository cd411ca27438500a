//! `vln record --mesh`: recording the GLB `vln synth` writes must reproduce the synthetic
//! capture of that scene (known exactly), and bad meshes are clear errors.

use crate::support::*;

#[test]
fn recording_the_synthetic_glb_reproduces_the_synthetic_capture() {
    let d = tiny_data();
    let glb = d.join("scenes/tiny_s00.glb");
    assert!(glb.exists(), "vln synth writes each scene's GLB beside its captures");
    let out = tempfile::tempdir().unwrap();
    let plan = repo_root().join("tests/fixtures/tiny_plan.toml");
    let reference = d.join("scenes/tiny_s00.r2r-ce.mcap");
    let o = out.path().to_str().unwrap();
    vln_ok(&["bench", "record", "--plan", plan.to_str().unwrap(), "--scene", "tiny_s00", "--reference", reference.to_str().unwrap(), "--out", o]);
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.path().join("report.json")).unwrap()).unwrap();
    let a = &report["rows"][0]["agreement"];
    let f = |k: &str| a[k].as_f64().unwrap_or_else(|| panic!("{k} in {a}"));
    // Thresholds a wrong floor, erosion, camera or colour lookup would miss by far.
    assert!(f("navmap_iou") >= 0.97, "{a}");
    assert!(f("rgb_within") >= 0.97, "{a}");
    assert!(f("depth_median_m") <= 0.001, "{a}");
    assert!(f("depth_p99_m") <= 0.01, "{a}");
    assert!(f("depth_missing") <= 0.001, "{a}");
    assert!(a["common_nodes"].as_u64().unwrap() as f64 >= 0.95 * a["lattice_nodes"][0].as_u64().unwrap() as f64, "{a}");

    // `vln record` itself on the GLB synth wrote: vertex colours, said on stderr; the
    // capture serves the episodes (every start, goal and reference point navigable).
    let scenes = out.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    let capture = scenes.join("tiny_s00.r2r-ce.mcap");
    let (code, stdout, err) = vln(&["record", "--mesh", glb.to_str().unwrap(), "--out", capture.to_str().unwrap(), "--face-size", "32"]);
    assert_eq!(code, 0, "{stdout}\n{err}");
    assert!(err.contains("no base colour texture") && err.contains("vertex colours"), "{err}");
    assert!(stdout.contains("1 floor(s)"), "{stdout}");
    let episodes = d.join("r2r-ce/val_unseen.mcap");
    let out = vln_ok(&["episodes", "validate", episodes.to_str().unwrap(), "--scenes", scenes.to_str().unwrap()]);
    assert!(out.contains("8 episodes over 1 scenes ok"), "{out}");
}

#[test]
fn a_mesh_without_walkable_floor_is_a_clear_error() {
    use vln::synth::mesh::{glb_bytes, Triangles};
    let dir = tempfile::tempdir().unwrap();
    // One wall, 4 m x 2.5 m, facing +z: nothing to stand on.
    let t = Triangles {
        positions: vec![[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 2.5, 0.0], [0.0, 2.5, 0.0]],
        normals: vec![[0.0, 0.0, 1.0]; 4],
        colours: vec![[200, 200, 200, 255]; 4],
        indices: vec![0, 1, 2, 0, 2, 3],
    };
    let glb = dir.path().join("wall.glb");
    std::fs::write(&glb, glb_bytes(&t).unwrap()).unwrap();
    let out = dir.path().join("wall.r2r-ce.mcap");
    let (code, _, err) = vln(&["record", "--mesh", glb.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("wall.glb") && err.contains("no walkable floor"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "no capture is written for a mesh without floor");

    // Not a glTF at all.
    let junk = dir.path().join("junk.glb");
    std::fs::write(&junk, b"not a mesh").unwrap();
    let (code, _, err) = vln(&["record", "--mesh", junk.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("junk.glb") && !err.contains("panicked"), "{err}");
}

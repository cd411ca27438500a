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

/// The R2R connectivity file (Matterport3DSimulator's layout: z-up camera poses, `height` above
/// the floor) of a capture's graph, plus one excluded viewpoint the recorder must leave out.
fn connectivity_of(g: &vln::nav::graph::NavGraph, height: f64) -> serde_json::Value {
    let n = g.viewpoints.len() + 1;
    let mut entries: Vec<serde_json::Value> = g
        .viewpoints
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let [x, y, z] = v.position;
            let mut unobstructed = vec![false; n];
            for &[a, b] in &g.edges {
                if a == i {
                    unobstructed[b] = true;
                }
                if b == i {
                    unobstructed[a] = true;
                }
            }
            unobstructed[n - 1] = true;
            // Habitat (x, y, z) is Matterport (x, -z, y).
            let pose = [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, -z, 0.0, 0.0, 1.0, y + height, 0.0, 0.0, 0.0, 1.0];
            serde_json::json!({ "image_id": v.id, "pose": pose, "included": true, "visible": unobstructed, "unobstructed": unobstructed, "height": height })
        })
        .collect();
    let first = g.viewpoints[0].position;
    let pose = [1.0, 0.0, 0.0, first[0] + 0.1, 0.0, 1.0, 0.0, -first[2], 0.0, 0.0, 1.0, first[1] + height, 0.0, 0.0, 0.0, 1.0];
    entries.push(serde_json::json!({ "image_id": "excluded", "pose": pose, "included": false, "visible": vec![true; n], "unobstructed": vec![true; n], "height": height }));
    serde_json::Value::Array(entries)
}

/// scripts/record_habitat.py with the capture test backend over the tiny R2R-CE capture, with
/// its graph as a connectivity file: the recording folder, made once per test process.
fn habitat_recording() -> &'static std::path::Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let reference = tiny_data().join("scenes/tiny_s00.r2r-ce.mcap");
        let g = vln::format::capture::SceneCapture::open(&reference).unwrap().header.graph;
        let conn = dir.path().join("tiny_s00_connectivity.json");
        std::fs::write(&conn, serde_json::to_vec(&connectivity_of(&g, 1.37)).unwrap()).unwrap();
        let rec = dir.path().join("rec");
        let out = run_python(
            &repo_root().join("scripts/record_habitat.py"),
            &["--backend", "capture", "--scene", reference.to_str().unwrap(), "--face-size", "32", "--connectivity", conn.to_str().unwrap(), "--out", rec.to_str().unwrap(), "--progress", "0"],
        );
        assert!(out.contains("208 lattice nodes") && out.contains("from the connectivity file"), "{out}");
        dir
    })
    .path()
}

#[test]
fn the_habitat_recorder_through_the_capture_backend_reproduces_the_capture() {
    use vln::format::capture::SceneCapture;
    let reference = tiny_data().join("scenes/tiny_s00.r2r-ce.mcap");
    let rec = habitat_recording().join("rec");
    let out = tempfile::tempdir().unwrap();
    let scenes = out.path().join("scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    let packed = scenes.join("tiny_s00.r2r-ce.mcap");
    let stdout = vln_ok(&["record", "--from-folder", rec.to_str().unwrap(), "--out", packed.to_str().unwrap(), "--reference", reference.to_str().unwrap()]);
    assert!(stdout.contains("208 lattice nodes") && stdout.contains("graph from the folder"), "{stdout}");
    assert!(stdout.contains("navmap IoU 1.0000") && stdout.contains("208 compared") && stdout.contains("largest RGB difference 0,") && stdout.contains("max 0.0000 m"), "{stdout}");

    let (a, b) = (SceneCapture::open(&reference).unwrap(), SceneCapture::open(&packed).unwrap());
    let (ha, hb) = (&a.header, &b.header);
    assert_eq!(hb.meta.source, "habitat");
    assert_eq!(ha.meta.profile, hb.meta.profile, "record_habitat.py's profile is vln's");
    assert_eq!((ha.meta.floors.clone(), ha.meta.navmap_resolution, ha.meta.navmap_agent_radius), (hb.meta.floors.clone(), hb.meta.navmap_resolution, hb.meta.navmap_agent_radius));
    assert_eq!(ha.lattice, hb.lattice, "the lattice is vln's, node for node");
    assert_eq!(ha.navmaps.len(), hb.navmaps.len());
    for (ma, mb) in ha.navmaps.iter().zip(&hb.navmaps) {
        assert_eq!(ma, mb, "map geometry");
        assert_eq!(ma.cells, mb.cells, "map cells");
    }
    assert_eq!(ha.graph, hb.graph, "the graph read back from the connectivity file");
    // Every node, exact: tolerance 0.
    let agreement = vln::record::compare::compare(&a, &b, 0, 0).unwrap();
    eprintln!("habitat recorder (capture backend) vs capture: {}", serde_json::to_string(&agreement).unwrap());
    assert_eq!((agreement.rgb_max_diff, agreement.depth_max_m, agreement.depth_missing), (0, 0.0, 0.0), "{agreement:?}");
    assert_eq!(agreement.navmap_iou, 1.0);
    assert_eq!(agreement.compared_nodes, 208);
    assert_eq!(agreement.rgb_within, 1.0);

    // The independent reader accepts it; it serves the episodes of the scene.
    let check = run_python(&repo_root().join("scripts/check_format.py"), &[packed.to_str().unwrap()]);
    assert!(check.contains("1 files ok"), "{check}");
    let episodes = tiny_data().join("r2r-ce/val_unseen.mcap");
    let v = vln_ok(&["episodes", "validate", episodes.to_str().unwrap(), "--scenes", scenes.to_str().unwrap()]);
    assert!(v.contains("8 episodes over 1 scenes ok"), "{v}");

    // Without a connectivity file (graph null) vln builds the graph by its map rule, as
    // `vln record --mesh` does: every viewpoint navigable, every edge free.
    let copy = out.path().join("rec_no_graph");
    copy_dir(&rec, &copy);
    let json = copy.join("recording.json");
    let mut r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    r["graph"] = serde_json::Value::Null;
    std::fs::write(&json, serde_json::to_vec(&r).unwrap()).unwrap();
    let packed2 = out.path().join("no_graph.mcap");
    let stdout = vln_ok(&["record", "--from-folder", copy.to_str().unwrap(), "--out", packed2.to_str().unwrap()]);
    assert!(stdout.contains("graph built from the maps"), "{stdout}");
    let c = SceneCapture::open(&packed2).unwrap();
    let (g, map) = (&c.header.graph, &c.header.navmaps[0]);
    assert!(g.viewpoints.len() >= 5, "{}", g.viewpoints.len());
    assert!(g.viewpoints.iter().all(|v| map.is_navigable(v.position)));
    assert!(g.edges.iter().all(|&[i, j]| map.segment_free([g.viewpoints[i].position[0], g.viewpoints[i].position[2]], [g.viewpoints[j].position[0], g.viewpoints[j].position[2]])));
}

#[test]
fn a_broken_recording_folder_names_the_file_and_writes_nothing() {
    let good = habitat_recording().join("rec");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let mut case = 0;
    let mut broken = |edit: &dyn Fn(&std::path::Path), expect: &[&str]| {
        case += 1;
        let rec = dir.path().join(format!("case{case}"));
        copy_dir(&good, &rec);
        edit(&rec);
        let (code, _, err) = vln(&["record", "--from-folder", rec.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, vln::exit_codes::BAD_INPUT, "case {case}: {err}");
        for e in expect {
            assert!(err.contains(e), "case {case}: `{e}` not in {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out.exists(), "case {case}: a capture was written");
    };
    let edit_json = |rec: &std::path::Path, f: &dyn Fn(&mut serde_json::Value)| {
        let p = rec.join("recording.json");
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    };
    broken(&|r| std::fs::remove_file(r.join("recording.json")).unwrap(), &["recording.json", "cannot read"]);
    broken(&|r| std::fs::write(r.join("recording.json"), b"{\"format\": ").unwrap(), &["recording.json", "not a recording"]);
    broken(&|r| edit_json(r, &|v| v["version"] = 2.into()), &["recording.json", "version 2"]);
    broken(&|r| edit_json(r, &|v| v["lattice"]["nodes"][3]["position"][0] = 1000.0.into()), &["recording.json", "lattice node 3", "not navigable"]);
    broken(&|r| edit_json(r, &|v| v["graph"]["edges"][0] = serde_json::json!([0, 99999])), &["recording.json", "edge [0, 99999]"]);
    broken(&|r| std::fs::write(r.join("navmap_0.npy"), b"\x93NUMPY\x01\x00").unwrap(), &["navmap_0.npy"]);
    broken(&|r| std::fs::remove_file(r.join("observations/5.depth.npy")).unwrap(), &["5.depth.npy", "cannot read"]);
    broken(
        &|r| {
            let p = r.join("observations/7.rgb.npy");
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() - 10]).unwrap();
        },
        &["7.rgb.npy", "bytes"],
    );

    // The test backend refuses a view where the capture has no node: a recorder lattice other
    // than vln's (here a 0.25 m grid over 0.5 m nodes) fails, naming the position.
    let reference = tiny_data().join("scenes/tiny_s00.r2r-ce.mcap");
    let rec = dir.path().join("quarter");
    let o = std::process::Command::new(python())
        .arg(repo_root().join("scripts/record_habitat.py"))
        .args(["--backend", "capture", "--scene", reference.to_str().unwrap(), "--face-size", "32", "--lattice-spacing", "0.25", "--out", rec.to_str().unwrap(), "--progress", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("no lattice node at") && err.contains("differs from vln's"), "{err}");
    assert!(!rec.join("recording.json").exists());

    // The habitat-sim backend imports habitat_sim only when asked for, and .venv has none
    // (scripts/setup.sh does not install it): a clear error, not a traceback.
    let o = std::process::Command::new(python())
        .arg(repo_root().join("scripts/record_habitat.py"))
        .args(["--scene", "scene.glb", "--out", dir.path().join("habitat").to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("habitat-sim is not installed") && !err.contains("Traceback"), "{err}");
}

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

/// A 6 m x 4 m x 2.5 m room in Habitat's frame (y up), floor at y = 0 from (0, 0) to (6, 4)
/// in (x, z): the floor faces up, the ceiling down, the wall at z = 0 has its own colour.
struct Quad {
    corners: [[f32; 3]; 4],
    rgb: [u8; 3],
}

const FLOOR_RGB: [u8; 3] = [200, 40, 40];
const FRONT_WALL_RGB: [u8; 3] = [40, 200, 40];

fn room() -> Vec<Quad> {
    let (w, d, h) = (6.0, 4.0, 2.5);
    let other = [90, 90, 160];
    vec![
        Quad { corners: [[0.0, 0.0, 0.0], [0.0, 0.0, d], [w, 0.0, d], [w, 0.0, 0.0]], rgb: FLOOR_RGB },
        Quad { corners: [[0.0, h, 0.0], [w, h, 0.0], [w, h, d], [0.0, h, d]], rgb: [230, 230, 230] },
        Quad { corners: [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]], rgb: FRONT_WALL_RGB },
        Quad { corners: [[0.0, 0.0, d], [0.0, h, d], [w, h, d], [w, 0.0, d]], rgb: other },
        Quad { corners: [[0.0, 0.0, 0.0], [0.0, h, 0.0], [0.0, h, d], [0.0, 0.0, d]], rgb: other },
        Quad { corners: [[w, 0.0, 0.0], [w, 0.0, d], [w, h, d], [w, h, 0.0]], rgb: other },
    ]
}

/// Habitat's frame to a z-up file's: world (x, y, z) is file (x, -z, y) (`--up z` turns it back).
fn z_up(p: [f32; 3]) -> [f32; 3] {
    [p[0], -p[2], p[1]]
}

/// The room as a PLY, z up as Matterport3D's: each quad its own four vertices and one
/// four-sided face (cut as a fan on reading), an extra face property as Matterport3D's.
fn room_ply(ascii: bool, colours: bool, index_name: &str) -> Vec<u8> {
    let quads = room();
    let mut out = format!(
        "ply\nformat {} 1.0\ncomment a test room\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n{}element face {}\nproperty list uchar int {index_name}\nproperty int segment_id\nend_header\n",
        if ascii { "ascii" } else { "binary_little_endian" },
        4 * quads.len(),
        if colours { "property uchar red\nproperty uchar green\nproperty uchar blue\n" } else { "" },
        quads.len()
    )
    .into_bytes();
    for q in &quads {
        for c in q.corners {
            let p = z_up(c);
            if ascii {
                out.extend(format!("{} {} {}", p[0], p[1], p[2]).bytes());
                if colours {
                    out.extend(format!(" {} {} {}", q.rgb[0], q.rgb[1], q.rgb[2]).bytes());
                }
                out.push(b'\n');
            } else {
                p.iter().for_each(|v| out.extend(v.to_le_bytes()));
                if colours {
                    out.extend(q.rgb);
                }
            }
        }
    }
    for (i, _) in quads.iter().enumerate() {
        let v: Vec<i32> = (0..4).map(|k| (4 * i + k) as i32).collect();
        if ascii {
            out.extend(format!("4 {} {} {} {} 7\n", v[0], v[1], v[2], v[3]).bytes());
        } else {
            out.push(4);
            v.iter().for_each(|x| out.extend(x.to_le_bytes()));
            out.extend(7i32.to_le_bytes());
        }
    }
    out
}

fn record_ok(mesh: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> (vln::format::capture::SceneCapture, String) {
    let mut args = vec!["record", "--mesh", mesh.to_str().unwrap(), "--out", out.to_str().unwrap(), "--face-size", "32"];
    args.extend_from_slice(extra);
    let (code, stdout, err) = vln(&args);
    assert_eq!(code, 0, "{stdout}\n{err}");
    (vln::format::capture::SceneCapture::open(out).unwrap(), err)
}

/// The centre pixel of a node's face: RGB and depth in mm.
fn centre(capture: &vln::format::capture::SceneCapture, node: usize, face: vln::format::cubemap::CubeFace) -> ([u8; 3], u16) {
    let cube = capture.cube(node).unwrap();
    let s = cube.size as usize;
    let i = (s / 2) * s + s / 2;
    let f = face.index();
    ([cube.rgb[f][3 * i], cube.rgb[f][3 * i + 1], cube.rgb[f][3 * i + 2]], cube.depth_mm[f][i])
}

fn navigable_area(m: &vln::nav::NavMap) -> f64 {
    m.cells.iter().filter(|&&c| c == 1).count() as f64 * m.resolution * m.resolution
}

/// The recorded room: one floor at y = 0 whose map is the room less the agent's radius at
/// every wall; looking down sees the floor at the sensor height, looking along -z (front)
/// sees the z = 0 wall at the node's own z.
fn check_room(capture: &vln::format::capture::SceneCapture, floor_rgb: [u8; 3], wall_rgb: [u8; 3]) {
    use vln::format::cubemap::CubeFace;
    let h = &capture.header;
    let p = vln::profile::SensorProfile::r2r_ce();
    assert_eq!(h.navmaps.len(), 1);
    let m = &h.navmaps[0];
    assert!(m.floor_y.abs() < 0.01, "floor at {}", m.floor_y);
    let area = navigable_area(m);
    let expected = (6.0 - 2.0 * p.agent_radius) * (4.0 - 2.0 * p.agent_radius);
    assert!((area - expected).abs() < 0.3, "navigable {area:.3} m², expected {expected:.3} m²");
    assert!(h.lattice.nodes.len() >= 40, "{} nodes", h.lattice.nodes.len());
    for (i, n) in h.lattice.nodes.iter().enumerate().step_by(7) {
        let (rgb, depth) = centre(capture, i, CubeFace::Down);
        assert_eq!(rgb, floor_rgb, "node {i} at {:?} looking down", n.position);
        assert!((depth as f64 - 1000.0 * p.sensor_height).abs() <= 1.0, "node {i}: floor at {depth} mm");
        let (rgb, depth) = centre(capture, i, CubeFace::Front);
        assert_eq!(rgb, wall_rgb, "node {i} at {:?} looking along -z", n.position);
        assert!((depth as f64 - 1000.0 * n.position[2]).abs() <= 1.0, "node {i} at {:?}: wall at {depth} mm", n.position);
    }
}

#[test]
fn a_z_up_ply_records_with_its_vertex_colours_binary_and_ascii() {
    let dir = tempfile::tempdir().unwrap();
    for (name, ascii, index_name) in [("room_bin.ply", false, "vertex_indices"), ("room_ascii.ply", true, "vertex_index")] {
        let ply = dir.path().join(name);
        std::fs::write(&ply, room_ply(ascii, true, index_name)).unwrap();
        let (capture, err) = record_ok(&ply, &dir.path().join(format!("{name}.r2r-ce.mcap")), &["--up", "z"]);
        assert!(err.contains("vertex colours") && !err.contains("default grey"), "{err}");
        check_room(&capture, FLOOR_RGB, FRONT_WALL_RGB);

        // Read as y up, the floor stands on its side and the z = 0 wall (6 m x 2.5 m) lies
        // down as the only floor: --up z is what makes it the room.
        let (side, _) = record_ok(&ply, &dir.path().join(format!("{name}.side.r2r-ce.mcap")), &[]);
        assert!(navigable_area(&side.header.navmaps[0]) < 15.0, "read y up, the floor is the wall");
    }

    // Without vertex colours: the default grey, said on stderr.
    let ply = dir.path().join("grey.ply");
    std::fs::write(&ply, room_ply(false, false, "vertex_indices")).unwrap();
    let (capture, err) = record_ok(&ply, &dir.path().join("grey.r2r-ce.mcap"), &["--up", "z"]);
    assert!(err.contains("grey.ply") && err.contains("default grey") && err.contains("no vertex colours"), "{err}");
    check_room(&capture, [128; 3], [128; 3]);
}

#[test]
fn bad_ply_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.r2r-ce.mcap");
    let ply_of = |body: &str| format!("ply\nformat ascii 1.0\n{body}");
    let cases = [
        // One wall standing on z = 0 in a z-up file: nothing to stand on.
        ("wall.ply", ply_of("element vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n4 0 0\n4 0 2.5\n0 0 2.5\n4 0 1 2 3\n"), "no walkable floor"),
        ("index.ply", ply_of("element vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 9\n"), "face 0 has vertex index 9"),
        ("points.ply", ply_of("element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n1 1 0\n"), "no face element"),
        ("noz.ply", ply_of("element vertex 1\nproperty float x\nproperty float y\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0 0\n"), "no property z"),
        ("short.ply", ply_of("element vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n"), "not a readable PLY"),
        ("junk.ply", "not a ply at all\n".to_string(), "not a readable PLY"),
    ];
    for (name, text, says) in cases {
        let ply = dir.path().join(name);
        std::fs::write(&ply, text).unwrap();
        let (code, _, err) = vln(&["record", "--mesh", ply.to_str().unwrap(), "--out", out.to_str().unwrap(), "--up", "z"]);
        assert_eq!(code, vln::exit_codes::BAD_INPUT, "{name}: {err}");
        assert!(err.contains(name) && err.contains(says) && !err.contains("panicked"), "{name}: {err}");
        assert!(!out.exists(), "{name}: nothing written");
    }
}

/// The 2 x 2 base colour texture of the floor: texel (column, row).
const TEXELS: [[u8; 3]; 4] = [[220, 30, 30], [30, 220, 30], [30, 30, 220], [220, 220, 30]];
const WALL_FACTOR: [f32; 4] = [0.2, 0.4, 0.6, 1.0];

/// The room as a GLB: the floor textured (TEXCOORD_0 = (x / 6, z / 4) over the 2 x 2 texture,
/// an embedded PNG), the other quads with a material that has the texture too but no texture
/// coordinates in their primitive, so they take the base colour factor; `turn` maps each
/// point of Habitat's frame to the file's.
fn room_glb(turn: fn([f32; 3]) -> [f32; 3]) -> Vec<u8> {
    let quads = room();
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, 2, 2);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&TEXELS.concat()).unwrap();
        w.finish().unwrap();
    }
    let mut bin: Vec<u8> = Vec::new();
    let mut views = vec![];
    let mut push = |bin: &mut Vec<u8>, bytes: &[u8]| {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(serde_json::json!({ "buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len() }));
        bin.extend_from_slice(bytes);
        views.len() - 1
    };
    let mut accessors = vec![];
    let mut primitive = |bin: &mut Vec<u8>, qs: &[&Quad], uv: bool, material: usize| {
        let pos: Vec<[f32; 3]> = qs.iter().flat_map(|q| q.corners.map(turn)).collect();
        let (lo, hi) = (0..3).fold(([f32::MAX; 3], [f32::MIN; 3]), |(mut lo, mut hi), k| {
            pos.iter().for_each(|p| {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            });
            (lo, hi)
        });
        let v = push(bin, &pos.iter().flatten().flat_map(|c| c.to_le_bytes()).collect::<Vec<u8>>());
        accessors.push(serde_json::json!({ "bufferView": v, "componentType": 5126, "count": pos.len(), "type": "VEC3", "min": lo, "max": hi }));
        let mut attributes = serde_json::json!({ "POSITION": accessors.len() - 1 });
        if uv {
            let uvs: Vec<f32> = qs.iter().flat_map(|q| q.corners).flat_map(|c| [c[0] / 6.0, c[2] / 4.0]).collect();
            let v = push(bin, &uvs.iter().flat_map(|c| c.to_le_bytes()).collect::<Vec<u8>>());
            accessors.push(serde_json::json!({ "bufferView": v, "componentType": 5126, "count": uvs.len() / 2, "type": "VEC2" }));
            attributes["TEXCOORD_0"] = serde_json::json!(accessors.len() - 1);
        }
        let idx: Vec<u32> = (0..qs.len() as u32).flat_map(|i| [0, 1, 2, 0, 2, 3].map(|k| 4 * i + k)).collect();
        let v = push(bin, &idx.iter().flat_map(|c| c.to_le_bytes()).collect::<Vec<u8>>());
        accessors.push(serde_json::json!({ "bufferView": v, "componentType": 5125, "count": idx.len(), "type": "SCALAR" }));
        serde_json::json!({ "attributes": attributes, "indices": accessors.len() - 1, "material": material })
    };
    let floor = primitive(&mut bin, &[&quads[0]], true, 0);
    let rest: Vec<&Quad> = quads[1..].iter().collect();
    let walls = primitive(&mut bin, &rest, false, 1);
    let image = push(&mut bin, &png_bytes);
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let json = serde_json::json!({
        "asset": { "version": "2.0" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [floor, walls] }],
        "materials": [
            { "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 } } },
            { "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 }, "baseColorFactor": WALL_FACTOR } },
        ],
        "samplers": [{ "magFilter": 9728, "minFilter": 9728 }],
        "textures": [{ "source": 0, "sampler": 0 }],
        "images": [{ "bufferView": image, "mimeType": "image/png" }],
        "buffers": [{ "byteLength": bin.len() }],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut j = serde_json::to_vec(&json).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    out.extend((j.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(j);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

#[test]
fn a_textured_glb_shows_its_texels_and_z_up_records_the_same_capture() {
    use vln::format::cubemap::CubeFace;
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("room.glb");
    std::fs::write(&glb, room_glb(|p| p)).unwrap();
    let (capture, err) = record_ok(&glb, &dir.path().join("room.r2r-ce.mcap"), &[]);
    // The walls' primitive has no texture coordinates: material colour, said on stderr.
    assert!(err.contains("room.glb") && err.contains("10 of 12 triangles have no base colour texture") && err.contains("10 by their material's base colour"), "{err}");
    let wall: [u8; 3] = std::array::from_fn(|k| (WALL_FACTOR[k] * 255.0 + 0.5) as u8);
    let h = &capture.header;
    let mut seen = [0usize; 4];
    for (i, n) in h.lattice.nodes.iter().enumerate() {
        let [x, _, z] = n.position;
        // The texel under the node, away from the texel borders at x = 3 and z = 2.
        if (x - 3.0).abs() < 0.25 || (z - 2.0).abs() < 0.25 {
            continue;
        }
        let t = (x > 3.0) as usize + 2 * (z > 2.0) as usize;
        let (rgb, _) = centre(&capture, i, CubeFace::Down);
        assert_eq!(rgb, TEXELS[t], "node {i} at {:?} looking down", n.position);
        let (rgb, depth) = centre(&capture, i, CubeFace::Front);
        assert_eq!(rgb, wall, "node {i}");
        assert!((depth as f64 - 1000.0 * z).abs() <= 1.0, "node {i}: wall at {depth} mm");
        seen[t] += 1;
    }
    assert!(seen.iter().all(|&s| s > 0), "every texel seen from some node: {seen:?}");

    // The same room written z up and read with --up z: the same maps, lattice and pixels.
    let glb_z = dir.path().join("room_z.glb");
    std::fs::write(&glb_z, room_glb(z_up)).unwrap();
    let (turned, _) = record_ok(&glb_z, &dir.path().join("room_z.r2r-ce.mcap"), &["--up", "z", "--scene-id", "room"]);
    let t = &turned.header;
    assert_eq!(t.navmaps.len(), h.navmaps.len());
    for (a, b) in h.navmaps.iter().zip(&t.navmaps) {
        assert_eq!((a.origin, a.width, a.height, a.floor_y), (b.origin, b.width, b.height, b.floor_y));
        assert!(a.cells == b.cells, "navmaps differ");
    }
    assert_eq!(h.lattice.nodes.iter().map(|n| n.position).collect::<Vec<_>>(), t.lattice.nodes.iter().map(|n| n.position).collect::<Vec<_>>());
    assert_eq!(h.graph.viewpoints.len(), t.graph.viewpoints.len());
    for i in (0..h.lattice.nodes.len()).step_by(5) {
        assert!(capture.cube(i).unwrap() == turned.cube(i).unwrap(), "node {i}: cube faces differ");
    }
    // Read y up, the z-up room is another scene (the z = 0 wall as its floor).
    let (side, _) = record_ok(&glb_z, &dir.path().join("side.r2r-ce.mcap"), &[]);
    assert!(navigable_area(&side.header.navmaps[0]) < 15.0, "read y up, the floor is the wall");
}

/// A horizontal quad over [x0, x1] x [z0, z1] at height y, facing up or down.
fn level(x0: f32, x1: f32, z0: f32, z1: f32, y: f32, up: bool, rgb: [u8; 3]) -> Quad {
    let corners = if up { [[x0, y, z0], [x0, y, z1], [x1, y, z1], [x1, y, z0]] } else { [[x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]] };
    Quad { corners, rgb }
}

fn quads_glb(quads: &[Quad]) -> Vec<u8> {
    let mut t = vln::synth::mesh::Triangles { positions: vec![], normals: vec![], colours: vec![], indices: vec![] };
    for q in quads {
        let base = t.positions.len() as u32;
        t.positions.extend(q.corners);
        t.normals.extend([[0.0, 1.0, 0.0]; 4]);
        t.colours.extend([[q.rgb[0], q.rgb[1], q.rgb[2], 255]; 4]);
        t.indices.extend([0, 1, 2, 0, 2, 3].map(|k| base + k));
    }
    vln::synth::mesh::glb_bytes(&t).unwrap()
}

#[test]
fn two_storeys_joined_by_stairs_record_one_map_per_floor() {
    // 8 m x 4 m, ground floor at 0, upper floor at 3 m (its underside at 2.8 m) with a hole
    // over a 1 m wide stairway along the z = 4 wall: 16 steps of 0.1875 m rise (under the
    // 0.2 m step height) and 0.25 m tread from x = 2 to x = 6, roof at 5.5 m. The stairs
    // join both storeys into one connected walkable region.
    let (w, d, roof) = (8.0f32, 4.0f32, 5.5f32);
    let grey = [150, 150, 150];
    let mut quads = vec![level(0.0, w, 0.0, d, 0.0, true, [180, 120, 80]), level(0.0, w, 0.0, d, roof, false, grey)];
    for (x0, x1, z0, z1) in [(0.0, w, 0.0, 3.0), (0.0, 2.0, 3.0, d), (6.0, w, 3.0, d)] {
        quads.push(level(x0, x1, z0, z1, 3.0, true, [80, 120, 180]));
        quads.push(level(x0, x1, z0, z1, 2.8, false, grey));
    }
    for k in 1..=16 {
        let x0 = 2.0 + (k - 1) as f32 * 0.25;
        quads.push(level(x0, x0 + 0.25, 3.0, d, k as f32 * 0.1875, true, [200, 200, 60]));
    }
    quads.push(Quad { corners: [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, roof, 0.0], [0.0, roof, 0.0]], rgb: grey });
    quads.push(Quad { corners: [[0.0, 0.0, d], [0.0, roof, d], [w, roof, d], [w, 0.0, d]], rgb: grey });
    quads.push(Quad { corners: [[0.0, 0.0, 0.0], [0.0, roof, 0.0], [0.0, roof, d], [0.0, 0.0, d]], rgb: grey });
    quads.push(Quad { corners: [[w, 0.0, 0.0], [w, 0.0, d], [w, roof, d], [w, roof, 0.0]], rgb: grey });
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("two_storeys.glb");
    std::fs::write(&glb, quads_glb(&quads)).unwrap();
    let out = dir.path().join("two_storeys.r2r-ce.mcap");
    let (code, stdout, err) = vln(&["record", "--mesh", glb.to_str().unwrap(), "--out", out.to_str().unwrap(), "--face-size", "16"]);
    assert_eq!(code, 0, "{stdout}\n{err}");
    assert!(stdout.contains("2 floor(s)"), "{stdout}");
    let capture = vln::format::capture::SceneCapture::open(&out).unwrap();
    let h = &capture.header;
    let ys: Vec<f64> = h.navmaps.iter().map(|m| m.floor_y).collect();
    assert!(ys.len() == 2 && ys[0].abs() < 0.01 && (ys[1] - 3.0).abs() < 0.01, "floors at {ys:?}");
    assert_eq!(h.meta.floors.iter().map(|f| f.y).collect::<Vec<_>>(), ys);
    for m in &h.navmaps {
        // Each storey's own floor (measured 29.4 and 27.3 m²: about 30 m² less the radius at
        // the walls and edges, with its half of the stairs), not the other storey as well.
        let area = navigable_area(m);
        assert!((22.0..34.0).contains(&area), "floor {} at {}: {area:.2} m²", m.floor, m.floor_y);
    }
    for f in 0..2u32 {
        let nodes: Vec<_> = h.lattice.nodes.iter().filter(|n| n.floor == f).collect();
        assert!(nodes.len() >= 60, "floor {f}: {} nodes", nodes.len());
        assert!(nodes.iter().all(|n| n.position[1] == ys[f as usize]), "floor {f}'s nodes at its height");
    }
    // Two graphs, one per floor, viewpoints on both.
    assert!(h.graph.viewpoints.iter().any(|v| v.position[1].abs() < 0.01) && h.graph.viewpoints.iter().any(|v| (v.position[1] - 3.0).abs() < 0.01), "viewpoints on both floors");
}

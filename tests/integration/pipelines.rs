//! MV-Topo and FILD-Nav end to end on the tiny data, `vln waypoints`, and FILD-Nav's landmark
//! tracking along ground-truth paths with the synthetic stand-in models.

use crate::support::*;
use std::path::{Path, PathBuf};
use vln::agents::BuildContext;
use vln::format::capture::SceneCapture;
use vln::format::episodes::EpisodeSet;
use vln::format::validate::capture_for;
use vln::results::EpisodeRecord;
use vln::run::waypoints::{landmark_walk, path_positions, Predictor, WaypointsReport};
use vln::run::EvalConfig;

/// A model set of the test build (target/vln-test-models), built on first use.
fn models(size: &str) -> PathBuf {
    let d = crate::support::test_models().join(size);
    assert!(d.join("fild_planner.onnx").is_file() && d.join("mvtopo_fusion.onnx").is_file(), "{} lacks the FILD-Nav / MV-Topo models", d.display());
    d
}

/// A config for the tiny data's R2R-CE split only (fewer, shorter episodes).
fn config(dir: &Path, name: &str, agent_lines: &str) -> PathBuf {
    write_eval_config(dir, name, &[tiny_data().join("r2r-ce/val_unseen.mcap")], agent_lines, "")
}

fn eval(cfg: &Path, extra: &[&str]) -> Vec<EpisodeRecord> {
    eval_run(cfg, extra).1
}

fn agent(name: &str, m: &Path, extra: &str) -> String {
    format!("name = \"{name}\"\nmodels = \"{}\"\n{extra}", m.display())
}

#[test]
fn fild_and_mvtopo_run_with_tiny_and_synthetic_models_and_ignore_the_thread_count() {
    let (tiny, syn) = (models("tiny"), models("synthetic"));
    let t = tempfile::tempdir().unwrap();
    for (name, a) in [
        ("fild_tiny", agent("fild-nav", &tiny, "")),
        ("mvtopo_tiny", agent("mv-topo", &tiny, "")),
        ("fild_syn", agent("fild-nav", &syn, "")),
        ("mvtopo_syn", agent("mv-topo", &syn, "")),
    ] {
        let cfg = config(t.path(), name, &a);
        let one = eval(&cfg, &["--threads", "1"]);
        let two = eval(&cfg, &["--threads", "2"]);
        assert_eq!(one.len(), 8, "{name}");
        assert_eq!(one, two, "{name}: results depend on the thread count");
        for r in &one {
            let m = r.metrics.as_ref().unwrap_or_else(|| panic!("{name} {}: not scored", r.episode_id));
            assert!(m.steps > 0.0 && m.tl.is_finite(), "{name} {}", r.episode_id);
            let steps = r.agent["steps"].as_array().expect("trace steps");
            assert!(!steps.is_empty(), "{name}");
        }
        if name.starts_with("fild") {
            // the landmark trace: one entry per planning step, z never goes back
            for r in &one {
                let lm = r.agent["landmarks"]["steps"].as_array().expect("landmark trace");
                assert_eq!(lm.len(), r.agent["steps"].as_array().unwrap().len(), "{name}");
                let zs: Vec<i64> = lm.iter().filter_map(|s| s["z"].as_i64()).collect();
                assert!(zs.windows(2).all(|w| w[1] >= w[0] && w[1] - w[0] <= 1), "{name}: {zs:?}");
            }
        }
    }
}

#[test]
fn ablation_variants_load_their_models_and_bad_options_are_errors() {
    let tiny = models("tiny");
    let t = tempfile::tempdir().unwrap();
    let variants = [
        ("mv_none", agent("mv-topo", &tiny, "fusion = \"none\"")),
        ("mv_early", agent("mv-topo", &tiny, "fusion = \"early\"")),
        ("mv_avg", agent("mv-topo", &tiny, "fusion = \"late\"\nsemantic_pool = \"avg\"")),
        ("fild_none", agent("fild-nav", &tiny, "[agent.landmarks]\nwaypoint = false\nnode = false")),
        ("fild_wp", agent("fild-nav", &tiny, "[agent.landmarks]\nwaypoint = true\nnode = false")),
        ("fild_node", agent("fild-nav", &tiny, "[agent.landmarks]\nwaypoint = false\nnode = true\ntemperature = 0.05\nnum_co = 2")),
    ];
    for (name, a) in variants {
        let cfg = config(t.path(), name, &a);
        let out = vln_ok(&["eval", "--config", cfg.to_str().unwrap(), "-q", "--limit", "2"]);
        let dir = PathBuf::from(out.rsplit("results in ").next().unwrap().trim());
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
        let stats = &summary["agent_stats"];
        match name {
            "mv_none" => assert_eq!(stats["mv_topo"]["fusion_variant"], "none"),
            "mv_early" => assert_eq!(stats["mv_topo"]["fusion_variant"], "early-max"),
            "mv_avg" => assert_eq!(stats["mv_topo"]["fusion_variant"], "late-avg"),
            "fild_none" => {
                assert_eq!(stats["waypoints"], "fild_waypoint_predictor_rgbd");
                assert_eq!(stats["planner"], "model");
                assert_eq!(stats["fild_nav"]["landmark_scoring"], false);
            }
            "fild_wp" => assert_eq!((stats["waypoints"].as_str(), stats["planner"].as_str()), (Some("fild_waypoint_predictor"), Some("model"))),
            "fild_node" => assert_eq!((stats["waypoints"].as_str(), stats["planner"].as_str()), (Some("fild_waypoint_predictor_rgbd"), Some("fild_planner"))),
            _ => unreachable!(),
        }
    }
    for (name, a, want) in [
        ("bad1", agent("mv-topo", &tiny, "fusion = \"mid\""), "fusion"),
        ("bad2", agent("mv-topo", &tiny, "fusion = \"early\"\nsemantic_pool = \"avg\""), "semantic_pool"),
        ("bad3", agent("fild-nav", &tiny, "[agent.landmarks]\nwaypont = true"), "waypont"),
        ("bad4", agent("fild-nav", &tiny, "[agent.landmarks]\ntemperature = -1.0"), "temperature"),
        ("bad5", agent("mv-topo", &tiny, "fuson = \"late\""), "agent `mv-topo` has no such option"),
        ("bad6", agent("etpnav", &tiny, "controller = \"teleport\""), "controller"),
        ("bad7", agent("mv-topos", &tiny, ""), "registered: oracle, random, forward, etpnav, mv-topo, fild-nav"),
    ] {
        let cfg = config(t.path(), name, &a);
        let (code, _, err) = vln(&["eval", "--config", cfg.to_str().unwrap(), "-q"]);
        assert_eq!(code, vln::exit_codes::BAD_INPUT, "{name}: {err}");
        assert!(err.contains(want), "{name}: {err}");
        // the file, then the table the error is in
        assert!(err.contains(&format!("{}: [agent]", cfg.display())), "{name}: {err}");
    }
}

fn waypoints(cfg: &Path) -> WaypointsReport {
    let out = vln_ok(&["waypoints", "--config", cfg.to_str().unwrap()]);
    assert!(out.contains("| Split |") && out.contains("d_C"), "{out}");
    let dir = PathBuf::from(out.rsplit("results in ").next().unwrap().trim());
    serde_json::from_str(&std::fs::read_to_string(dir.join("waypoints.json")).unwrap()).unwrap()
}

#[test]
fn waypoint_metrics_oracle_is_exact_and_predictors_are_scored() {
    let syn = models("synthetic");
    let t = tempfile::tempdir().unwrap();
    let oracle = waypoints(&config(t.path(), "wp_oracle", "name = \"etpnav\"\nwaypoints = \"oracle\""));
    let row = &oracle.rows[0].summary;
    assert!(row.positions > 20, "{row:?}");
    assert_eq!(row.delta, Some(0.0));
    assert_eq!(row.open, Some(1.0));
    assert!(row.chamfer.unwrap() < 1e-9 && row.hausdorff.unwrap() < 1e-9, "{row:?}");
    for (name, a) in [("wp_etp", agent("etpnav", &syn, "")), ("wp_fild", agent("fild-nav", &syn, ""))] {
        let r = waypoints(&config(t.path(), name, &a));
        let s = &r.rows[0].summary;
        assert_eq!(s.positions, row.positions, "{name}: same positions as the oracle");
        assert!(s.predicted > 0 && s.chamfer.is_some() && s.open.unwrap() > 0.5, "{name}: {s:?}");
        // targets do not depend on the predictor
        let tgt: Vec<_> = r.positions.iter().map(|p| p.targets.clone()).collect();
        assert_eq!(tgt, oracle.positions.iter().map(|p| p.targets.clone()).collect::<Vec<_>>());
        if name == "wp_fild" {
            assert!(r.positions.iter().all(|p| p.landmark.is_some()));
        }
    }
}

/// Distance in the x-z plane from a point to an object's footprint.
fn footprint_distance(o: &vln::synth::layout::Object, p: [f64; 3]) -> f64 {
    let b = o.bounds();
    let dx = (b.min[0] - p[0]).max(p[0] - b.max[0]).max(0.0);
    let dz = (b.min[2] - p[2]).max(p[2] - b.max[2]).max(0.0);
    dx.hypot(dz)
}

/// A scripted episode: the tiny data's episodes with their landmarks replaced by the objects
/// the ground-truth path passes within 1.5 m, in the order it passes them (one per colour
/// word, and only colours no wall, floor or ceiling paint soft-assigns to: grey, white, brown and
/// pink do (the renderer's WALLS and floor colours under its Lambert shading), which the
/// colour-based stand-ins could not tell from the room). Walking the path with the synthetic
/// CLIP stand-ins, the tracker must advance through them in order, each advance while the
/// agent is near that object, and reach the last one.
#[test]
fn landmark_tracker_advances_in_order_along_the_ground_truth_path() {
    let syn = models("synthetic");
    let t = tempfile::tempdir().unwrap();
    let cfg = EvalConfig::load(&config(t.path(), "lm", &agent("fild-nav", &syn, "planner = \"oracle\""))).unwrap();
    let pred = Predictor::build(&cfg, &BuildContext::new(1, 0)).unwrap();
    let scorer = pred.landmarks.clone().expect("landmark scorer");
    let set = EpisodeSet::read(&tiny_data().join("r2r-ce/val_unseen.mcap")).unwrap();
    let plan = vln::synth::plan::SynthPlan::load(&repo_root().join("tests/fixtures/tiny_plan.toml")).unwrap();
    let chromatic = ["red", "blue", "green", "yellow", "orange", "purple"];
    let (mut scripted, mut reached, mut advances, mut near) = (0, 0, 0, 0);
    for ep in &set.episodes {
        let cap = SceneCapture::open(&capture_for(&tiny_data().join("scenes"), &ep.scene_id, &set.info.profile.name)).unwrap();
        let layout = vln::synth::dataset::build_scene(&plan, &ep.scene_id, cap.profile()).unwrap().layout;
        let pos = path_positions(&cap, ep);
        // objects passed within 1.5 m, by the position of closest approach
        let mut passed: Vec<(usize, &vln::synth::layout::Object)> = layout
            .objects
            .iter()
            .filter(|o| chromatic.contains(&o.colour.name.as_str()))
            .filter_map(|o| {
                let (i, d) = pos.iter().enumerate().map(|(i, p)| (i, footprint_distance(o, p.1))).min_by(|a, b| a.1.total_cmp(&b.1))?;
                (d <= 1.5).then_some((i, o))
            })
            .collect();
        passed.sort_by_key(|(i, o)| (*i, o.id));
        let mut colours: Vec<&str> = Vec::new();
        passed.retain(|(_, o)| !colours.contains(&o.colour.name.as_str()) && { colours.push(o.colour.name.as_str()); true });
        if passed.len() < 2 {
            continue;
        }
        scripted += 1;
        let mut script = ep.clone();
        script.landmarks = passed.iter().map(|(_, o)| vln::format::episodes::Landmark { name: format!("{} {}", o.colour.name, o.class), co_occurring: Vec::new() }).collect();
        let names: Vec<String> = script.landmarks.iter().map(|l| l.name.clone()).collect();
        let tr = landmark_walk(&scorer, &pred.pipeline, &cap, &script, &pos).unwrap();
        let zs: Vec<usize> = tr.iter().map(|s| s.z.unwrap()).collect();
        eprintln!("episode {}: {names:?} passed at {:?}; z along the path {zs:?}", ep.episode_id, passed.iter().map(|p| p.0).collect::<Vec<_>>());
        for (i, w) in zs.windows(2).enumerate() {
            assert!(w[1] == w[0] || w[1] == w[0] + 1, "{zs:?}");
            if w[1] == w[0] + 1 {
                // the advance to landmark k happens while object k is near
                let d = footprint_distance(passed[w[1]].1, pos[i + 1].1);
                eprintln!("  advanced to {} at position {} ({d:.1} m from it)", names[w[1]], i + 1);
                advances += 1;
                if d <= 4.0 {
                    near += 1;
                }
            }
        }
        if *zs.last().unwrap() == names.len() - 1 {
            reached += 1;
        }
    }
    eprintln!("{reached} of {scripted} scripted episodes reached their last landmark; {near} of {advances} advances near the object");
    assert!(scripted >= 3, "only {scripted} tiny episodes pass two distinct chromatic objects");
    assert!(advances >= scripted && near == advances, "{near} of {advances} advances happened within 4 m of the landmark");
    assert!(reached * 4 >= scripted * 3, "the tracker reached the last landmark in {reached} of {scripted} scripted episodes");
}

//! VLN-CE's files in and out: `vln import` of hand-written R2R-CE and RxR-CE files in exactly
//! VLN-CE's layout, the round trip of every bundled split through `vln export episodes`, the
//! bad-input rules, and `vln metrics` re-scoring every predictions format `vln export` writes
//! as the run scored it.

use crate::support::*;
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use vln::format::episodes::{EpisodeSet, InstructionToken};
use vln::format::vlnce::Layout;

fn gz(path: &Path, text: &str) {
    let f = std::fs::File::create(path).unwrap();
    let mut e = flate2::write::GzEncoder::new(f, flate2::Compression::default());
    e.write_all(text.as_bytes()).unwrap();
    e.finish().unwrap();
}

fn ungz(path: &Path) -> Value {
    let mut s = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap()).read_to_string(&mut s).unwrap();
    serde_json::from_str(&s).unwrap()
}

fn same_bytes(a: &Path, b: &Path) -> bool {
    std::fs::read(a).unwrap() == std::fs::read(b).unwrap()
}

fn scenes() -> PathBuf {
    let d = repo_root().join("episodes/scenes");
    assert!(d.join("synth_s04.r2r-ce.mcap").is_file(), "this test needs the bundled captures in {} (`vln synth --captures-only`)", d.display());
    d
}

/// Two R2R-CE episodes as `R2R_VLNCE_v1-3_preprocessed/{split}/{split}.json.gz` holds them:
/// integer ids, `mp3d/<scan>/<scan>.glb` scene ids, token indices and the vocabulary.
fn r2r_episodes(scene_b: &str) -> Value {
    json!({
        "episodes": [
            {
                "episode_id": 1, "trajectory_id": 4, "scene_id": "mp3d/synth_s04/synth_s04.glb",
                "start_position": [2.6, 0.0, 5.300000000000001], "start_rotation": [0.0, 0.6248586978100487, 0.0, 0.7807378611103283],
                "info": {"geodesic_distance": 9.89},
                "goals": [{"position": [12.175, 0.0, 0.575], "radius": 3.0}],
                "reference_path": [[2.6, 0.0, 5.300000000000001], [4.125, 0.0, 6.9750000000000005], [12.175, 0.0, 0.575]],
                "instruction": {"instruction_text": "Walk past the bed and stop.", "instruction_tokens": [7, 3, 1, 5, 0, 0]}
            },
            {
                "episode_id": 2, "trajectory_id": 4, "scene_id": scene_b,
                "start_position": [3.9, 0.0, 2.0], "start_rotation": [0.0, 0.0, 0.0, 1.0],
                "info": {"geodesic_distance": 11.42},
                "goals": [{"position": [7.35, 0.0, 5.85], "radius": 3.0}],
                "reference_path": [[3.9, 0.0, 2.0], [7.35, 0.0, 5.85]],
                "instruction": {"instruction_text": "Go to the kitchen.", "instruction_tokens": [2, 6, 0]}
            }
        ],
        "instruction_vocab": {
            "word_list": ["<PAD>", "<UNK>", "go", "past", "bed", "stop", "kitchen", "walk"],
            "word2idx_dict": {"<PAD>": 0, "<UNK>": 1, "go": 2}, "num_vocab": 8, "UNK_INDEX": 1, "PAD_INDEX": 0
        }
    })
}

fn r2r_gt() -> Value {
    json!({
        "1": {"locations": [[2.6, 0.0, 5.300000000000001], [2.768305483238619, 0.0, 5.484860120934222]], "actions": [2, 1, 1, 0], "forward_steps": 2},
        "2": {"locations": [[3.9, 0.0, 2.0], [4.1, 0.0, 2.1]], "actions": [1, 3, 0], "forward_steps": 1},
        "99": {"locations": [[0.0, 0.0, 0.0]], "actions": [0], "forward_steps": 0}
    })
}

/// Three RxR-CE guide episodes (`rxr_{split}_guide.json.gz`) in three languages, with timed
/// words, one of whose times Python wrote as NaN.
fn rxr_text() -> String {
    let ep = |id: u64, lang: &str, text: &str| {
        format!(
            r#"{{"episode_id": {id}, "trajectory_id": {tid}, "scene_id": "mp3d/synth_s04/synth_s04.glb", "start_position": [2.825, 0.0, 1.775], "start_rotation": [0.0, -0.5234397566865767, 0.0, 0.8520626861445685], "info": {{"geodesic_distance": 13.04}}, "goals": [{{"position": [11.575, 0.0, 8.025], "radius": 3.0}}], "reference_path": [[2.825, 0.0, 1.775], [11.575, 0.0, 8.025]], "instruction": {{"instruction_id": {iid}, "language": "{lang}", "annotator_id": {aid}, "edit_distance": 0.07, "timed_instruction": [{{"word": "go", "start_time": 0.5, "end_time": 0.9}}, {{"word": "on", "start_time": NaN, "end_time": NaN}}], "instruction_text": "{text}"}}}}"#,
            tid = 100 + id,
            iid = 1000 + id,
            aid = 50 + id
        )
    };
    format!("{{\"episodes\": [{}, {}, {}]}}", ep(1, "en-US", "go on"), ep(2, "hi-IN", "चलें"), ep(3, "te-IN", "వెళ్ళు"))
}

fn rxr_gt() -> Value {
    let e = json!({"locations": [[2.825, 0.0, 1.775], [3.07, 0.0, 1.73]], "actions": [1, 1, 0], "forward_steps": 2});
    json!({"1": e, "2": e, "3": e})
}

fn write_r2r(dir: &Path, scene_b: &str) -> PathBuf {
    let d = dir.join("R2R_VLNCE_v1-3_preprocessed/val_unseen");
    std::fs::create_dir_all(&d).unwrap();
    gz(&d.join("val_unseen.json.gz"), &r2r_episodes(scene_b).to_string());
    gz(&d.join("val_unseen_gt.json.gz"), &r2r_gt().to_string());
    d.join("val_unseen.json.gz")
}

fn write_rxr(dir: &Path) -> PathBuf {
    gz(&dir.join("rxr_val_unseen_guide.json.gz"), &rxr_text());
    gz(&dir.join("rxr_val_unseen_guide_gt.json.gz"), &rxr_gt().to_string());
    dir.join("rxr_val_unseen_guide.json.gz")
}

fn import(layout: &str, file: &Path, out: &Path, extra: &[&str]) -> (i32, String, String) {
    let s = scenes();
    let mut args = vec!["import", layout, file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--scenes", s.to_str().unwrap()];
    args.extend_from_slice(extra);
    vln(&args)
}

#[test]
fn vlnce_r2r_file_imports_every_field_and_exports_back_as_it_was() {
    let t = tempfile::tempdir().unwrap();
    let src = write_r2r(t.path(), "mp3d/synth_s05/synth_s05.glb");
    let out = t.path().join("r2r-ce/val_unseen.mcap");
    let (code, stdout, stderr) = import("r2r-ce", &src, &out, &[]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(stdout.contains("2 of 2 episodes") && stdout.contains("1 entries belong to no episode"), "{stdout}");
    let set = EpisodeSet::read(&out).unwrap();
    assert_eq!((set.info.dataset.as_str(), set.info.split.as_str(), set.info.profile.name.as_str()), ("r2r-ce", "val_unseen", "r2r-ce"));
    assert_eq!(set.info.scenes, ["synth_s04", "synth_s05"]);
    assert_eq!(set.info.languages, ["en-US"]);
    let vocab = set.info.instruction_vocab.as_ref().expect("vocabulary kept");
    assert_eq!(vocab.word_list.len(), 8);
    assert_eq!(vocab.other["num_vocab"], json!(8));
    assert_eq!(vocab.other["word2idx_dict"]["go"], json!(2));
    let e = &set.episodes[0];
    assert_eq!((e.episode_id.as_str(), e.trajectory_id.as_str(), e.scene_id.as_str()), ("1", "4", "synth_s04"));
    assert_eq!(e.scene_path, None, "the canonical mp3d path is the rule's, not stored");
    assert_eq!(e.start_position, [2.6, 0.0, 5.300000000000001]);
    assert_eq!(e.start_rotation[3], 0.7807378611103283);
    assert_eq!(e.info.geodesic_distance, 9.89);
    assert_eq!(e.reference_path.len(), 3);
    assert_eq!(e.locations[1], [2.768305483238619, 0.0, 5.484860120934222]);
    assert_eq!(e.actions.as_deref(), Some(&[2, 1, 1, 0][..]));
    assert_eq!(e.forward_steps, Some(2));
    assert_eq!(e.instruction.instruction_tokens.as_ref().unwrap()[0], InstructionToken::Index(7));
    assert_eq!((e.instruction.instruction_id.as_str(), e.instruction.language.as_str()), ("1", "en-US"));

    // Back to VLN-CE's layout: the episodes, the vocabulary and the gt entries are the file's.
    let back = t.path().join("back");
    vln_ok(&["export", "episodes", out.to_str().unwrap(), "--out", back.to_str().unwrap()]);
    let v = ungz(&back.join("val_unseen/val_unseen.json.gz"));
    let orig = r2r_episodes("mp3d/synth_s05/synth_s05.glb");
    assert_eq!(v["episodes"], orig["episodes"]);
    assert_eq!(v["instruction_vocab"], orig["instruction_vocab"]);
    let gt = ungz(&back.join("val_unseen/val_unseen_gt.json.gz"));
    let mut want = r2r_gt();
    want.as_object_mut().unwrap().remove("99");
    assert_eq!(gt, want);
}

#[test]
fn vlnce_rxr_file_keeps_the_rxr_fields_and_filters_languages() {
    let t = tempfile::tempdir().unwrap();
    let src = write_rxr(t.path());
    let all = t.path().join("all.mcap");
    let (code, stdout, stderr) = import("rxr-ce", &src, &all, &[]);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    assert!(stdout.contains("read 6 Python NaN/Infinity values as null"), "{stdout}");
    let set = EpisodeSet::read(&all).unwrap();
    assert_eq!((set.info.split.as_str(), set.info.profile.name.as_str(), set.episodes.len()), ("val_unseen", "rxr-ce", 3));
    assert_eq!(set.info.languages, ["en-US", "hi-IN", "te-IN"]);
    let i = &set.episodes[1].instruction;
    assert_eq!((i.instruction_id.as_str(), i.language.as_str(), i.annotator_id.as_deref(), i.edit_distance), ("1002", "hi-IN", Some("52"), Some(0.07)));
    assert_eq!(i.instruction_text, "चलें");
    let timed = i.timed_instruction.as_ref().unwrap();
    assert_eq!(timed[0]["start_time"], json!(0.5));
    assert_eq!(timed[1]["start_time"], Value::Null, "Python's NaN reads as null");
    assert_eq!(set.episodes[1].trajectory_id, "102");

    // VLN-CE's EVAL.LANGUAGES default.
    let en = t.path().join("en.mcap");
    let (code, stdout, _) = import("rxr-ce", &src, &en, &["--languages", "en-US,en-IN"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("left out 1 episodes in hi-IN") && stdout.contains("left out 1 episodes in te-IN") && stdout.contains("1 of 3 episodes"), "{stdout}");
    let set = EpisodeSet::read(&en).unwrap();
    assert_eq!(set.episodes.iter().map(|e| e.episode_id.as_str()).collect::<Vec<_>>(), ["1"]);
    assert_eq!((set.info.languages.clone(), set.info.episode_count), (vec!["en-US".to_string()], 1));
    let (code, _, stderr) = import("rxr-ce", &src, &t.path().join("none.mcap"), &["--languages", "fr-FR"]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(stderr.contains("no episode is left") && stderr.contains("fr-FR"), "{stderr}");

    // Exported back, the RxR fields are in the instruction as RxR-CE has them.
    let back = t.path().join("back");
    vln_ok(&["export", "episodes", all.to_str().unwrap(), "--out", back.to_str().unwrap()]);
    let v = ungz(&back.join("val_unseen/val_unseen_guide.json.gz"));
    let ins = &v["episodes"][0]["instruction"];
    assert_eq!((ins["instruction_id"].clone(), ins["annotator_id"].clone(), ins["language"].clone()), (json!(1001), json!(51), json!("en-US")));
    assert_eq!(v["episodes"][0]["episode_id"], json!(1));
}

#[test]
fn vlnce_round_trip_of_every_bundled_split_is_lossless() {
    let t = tempfile::tempdir().unwrap();
    let files = ["r2r-ce/train", "r2r-ce/val_seen", "r2r-ce/val_unseen", "rxr-ce/val_unseen", "robo-vln/val_seen", "robo-vln/val_unseen"];
    let mut total = 0;
    for f in files {
        let src = repo_root().join(format!("episodes/{f}.mcap"));
        let original = EpisodeSet::read(&src).unwrap();
        let layout = Layout::for_dataset(&original.info.dataset);
        let dir = t.path().join(f);
        let (e, g) = layout.file_names(&original.info.split);
        vln::format::vlnce::write(&original, layout, &dir.join(&e), &dir.join(&g)).unwrap();
        // The exported episodes hold only the keys VLN-CE's loader accepts.
        let v = ungz(&dir.join(&e));
        for ep in v["episodes"].as_array().unwrap() {
            let keys: Vec<&str> = ep.as_object().unwrap().keys().map(String::as_str).collect();
            assert_eq!(keys, ["episode_id", "goals", "info", "instruction", "reference_path", "scene_id", "start_position", "start_rotation", "trajectory_id"], "{f}");
            let ins: Vec<&str> = ep["instruction"].as_object().unwrap().keys().map(String::as_str).collect();
            match layout {
                Layout::R2r => assert_eq!(ins, ["instruction_text"], "{f}"),
                Layout::Rxr => assert_eq!(ins, ["instruction_id", "instruction_text", "language"], "{f}"),
            }
            assert!(ep["scene_id"].as_str().unwrap().starts_with("mp3d/synth_s0"), "{f}");
        }
        let out = t.path().join(format!("{f}.mcap"));
        let name = layout.name();
        let s = scenes();
        vln_ok(&["import", name, dir.join(&e).to_str().unwrap(), "--out", out.to_str().unwrap(), "--scenes", s.to_str().unwrap()]);
        let back = EpisodeSet::read(&out).unwrap();
        assert_eq!(back.info, original.info, "{f}: dataset info");
        assert_eq!(back.episodes.len(), original.episodes.len(), "{f}");
        for (a, b) in original.episodes.iter().zip(&back.episodes) {
            assert_eq!(serde_json::to_value(a).unwrap(), serde_json::to_value(b).unwrap(), "{f}: episode {}", a.episode_id);
        }
        assert_eq!(back.episodes, original.episodes, "{f}");
        // And the file itself is what vln wrote for the original.
        assert!(same_bytes(&out, &src), "{f}: the re-imported file differs byte-wise from the bundled one");
        total += back.episodes.len();
    }
    assert!(total > 300, "{total} episodes");
}

#[test]
fn vlnce_bundled_episodes_files_rewrite_byte_for_byte() {
    // The optional fields leave files without them, and the schema embedded, as they were.
    let t = tempfile::tempdir().unwrap();
    for f in ["r2r-ce/val_seen", "rxr-ce/val_unseen", "robo-vln/val_unseen"] {
        let src = repo_root().join(format!("episodes/{f}.mcap"));
        let out = t.path().join(f.replace('/', "_") + ".mcap");
        EpisodeSet::read(&src).unwrap().write(&out).unwrap();
        assert!(same_bytes(&out, &src), "{f}: rewritten, it differs byte-wise from the bundled file");
    }
}

#[test]
fn vlnce_bad_layout_names_the_file_the_episode_and_the_field() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    let case = |name: &str, edit: &dyn Fn(&mut Value)| -> String {
        let mut v = r2r_episodes("mp3d/synth_s04/synth_s04.glb");
        edit(&mut v);
        let dir = d.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("val_unseen.json.gz");
        gz(&f, &v.to_string());
        gz(&dir.join("val_unseen_gt.json.gz"), &r2r_gt().to_string());
        let (code, out, err) = import("r2r-ce", &f, &dir.join("out.mcap"), &[]);
        assert_eq!(code, vln::exit_codes::BAD_INPUT, "{name}: {out}\n{err}");
        assert!(err.contains(&f.display().to_string()), "{name}: the file is not named: {err}");
        assert!(!dir.join("out.mcap").exists(), "{name}: wrote an output");
        err
    };
    let e = case("radius", &|v| {
        v["episodes"][1]["goals"][0].as_object_mut().unwrap().remove("radius");
    });
    assert!(e.contains("episode 1 (episode_id 2)") && e.contains("field `goals[0].radius`: missing"), "{e}");
    let e = case("position", &|v| v["episodes"][0]["start_position"] = json!([1.0, 2.0]));
    assert!(e.contains("episode 0 (episode_id 1)") && e.contains("`start_position`: expected 3 numbers"), "{e}");
    let e = case("text", &|v| v["episodes"][1]["instruction"]["instruction_text"] = json!(5));
    assert!(e.contains("episode 1") && e.contains("`instruction.instruction_text`: expected a string, found a number"), "{e}");
    let e = case("unknown", &|v| v["episodes"][0]["instruction"]["language"] = json!("en-US"));
    assert!(e.contains("episode 0") && e.contains("`instruction.language`: unknown field"), "{e}");
    let e = case("token", &|v| v["episodes"][1]["instruction"]["instruction_tokens"][2] = json!(-1));
    assert!(e.contains("episode 1") && e.contains("`instruction.instruction_tokens[2]`"), "{e}");
    let e = case("vocab", &|v| {
        v.as_object_mut().unwrap().remove("instruction_vocab");
    });
    assert!(e.contains("field `instruction_vocab`: missing"), "{e}");
    let e = case("list", &|v| v["episodes"] = json!({"a": 1}));
    assert!(e.contains("field `episodes`: expected a list, found an object"), "{e}");

    // Not gzip; not JSON; a gt without an episode.
    let dir = d.join("plain");
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("val_unseen.json.gz");
    std::fs::write(&f, "{\"episodes\": []}").unwrap();
    let (code, _, err) = import("r2r-ce", &f, &dir.join("o.mcap"), &[]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("val_unseen.json.gz") && err.contains("not gzip"), "{err}");
    gz(&f, "{\"episodes\": [");
    let (code, _, err) = import("r2r-ce", &f, &dir.join("o.mcap"), &[]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("val_unseen.json.gz") && err.contains("not JSON"), "{err}");
    gz(&f, &r2r_episodes("mp3d/synth_s04/synth_s04.glb").to_string());
    gz(&dir.join("val_unseen_gt.json.gz"), &json!({"1": r2r_gt()["1"]}).to_string());
    let (code, _, err) = import("r2r-ce", &f, &dir.join("o.mcap"), &[]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("val_unseen_gt.json.gz") && err.contains("no entry for episode 1 (episode_id 2)"), "{err}");
    gz(&dir.join("val_unseen_gt.json.gz"), &json!({"1": r2r_gt()["1"], "2": {"locations": [[1.0, "x", 0.0]]}}).to_string());
    let (code, _, err) = import("r2r-ce", &f, &dir.join("o.mcap"), &[]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT);
    assert!(err.contains("val_unseen_gt.json.gz") && err.contains("episode 1 (episode_id 2)") && err.contains("`2.locations[0][1]`"), "{err}");
}

#[test]
fn vlnce_missing_scenes_are_listed_once_each_and_skipped_only_when_asked() {
    let t = tempfile::tempdir().unwrap();
    let mut v = r2r_episodes("mp3d/nosuch_a/nosuch_a.glb");
    let mut extra = v["episodes"][1].clone();
    extra["episode_id"] = json!(3);
    let mut other = v["episodes"][1].clone();
    other["episode_id"] = json!(4);
    other["scene_id"] = json!("data/scene_datasets/mp3d/nosuch_b/nosuch_b.glb");
    v["episodes"].as_array_mut().unwrap().extend([extra, other]);
    let dir = t.path().join("split");
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("val_unseen.json.gz");
    gz(&f, &v.to_string());
    let mut gt = r2r_gt();
    gt["3"] = gt["2"].clone();
    gt["4"] = gt["2"].clone();
    gz(&dir.join("val_unseen_gt.json.gz"), &gt.to_string());
    let out = t.path().join("out.mcap");
    let (code, stdout, err) = import("r2r-ce", &f, &out, &[]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{stdout}\n{err}");
    assert!(err.contains("3 episodes use 2 scenes that have no capture"), "{err}");
    assert_eq!(err.matches("nosuch_a (2 episodes").count(), 1, "{err}");
    assert_eq!(err.matches("nosuch_b (1 episode,").count(), 1, "{err}");
    assert!(err.contains("nosuch_a.r2r-ce.mcap") && err.contains("--skip-missing-scenes") && !err.contains("synth_s04 ("), "{err}");
    assert!(!out.exists());

    let (code, stdout, err) = import("r2r-ce", &f, &out, &["--skip-missing-scenes"]);
    assert_eq!(code, 0, "{stdout}\n{err}");
    assert!(stdout.contains("skipped 3 episodes of 2 scenes") && stdout.contains("1 of 4 episodes"), "{stdout}");
    let set = EpisodeSet::read(&out).unwrap();
    assert_eq!(set.episodes.iter().map(|e| e.episode_id.as_str()).collect::<Vec<_>>(), ["1"]);
    assert_eq!(set.info.scenes, ["synth_s04"]);
    // A scene path that is not the canonical one is kept, so it exports back as it was.
    let mut v = r2r_episodes("data/scene_datasets/mp3d/synth_s04/synth_s04.glb");
    v["episodes"].as_array_mut().unwrap().truncate(2);
    gz(&f, &v.to_string());
    gz(&dir.join("val_unseen_gt.json.gz"), &r2r_gt().to_string());
    vln_ok(&["import", "r2r-ce", f.to_str().unwrap(), "--out", out.to_str().unwrap(), "--scenes", scenes().to_str().unwrap()]);
    let set = EpisodeSet::read(&out).unwrap();
    assert_eq!((set.episodes[1].scene_id.as_str(), set.episodes[1].scene_path.as_deref()), ("synth_s04", Some("data/scene_datasets/mp3d/synth_s04/synth_s04.glb")));
}

/// Records in the order `eval_run` gives the run's.
fn by_key(recs: &[vln::results::EpisodeRecord]) -> Vec<vln::results::EpisodeRecord> {
    let mut v = recs.to_vec();
    v.sort_by_key(|r| r.key());
    v
}

#[test]
fn vlnce_metrics_rescores_every_exported_predictions_format_like_the_run() {
    let t = tempfile::tempdir().unwrap();
    let (dir, recs) = eval_run(&eval_config(t.path(), "vlnce", "random", ""), &[]);
    let summary = vln::results::io::load_summary(&dir).unwrap();
    let out = t.path().join("vlnce");
    for kind in ["r2r-ce", "rxr-ce", "stats"] {
        vln_ok(&["export", kind, dir.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    }
    let scoring = vln::metrics::Scoring::new(vln::metrics::Convention::Vlnce);
    let scenes = tiny_data().join("scenes");
    let mut stopped_rxr = 0;
    for (dataset, file) in [("r2r-ce", tiny_files()[0].clone()), ("rxr-ce", tiny_files()[1].clone())] {
        let run_recs: Vec<_> = recs.iter().filter(|r| r.dataset == dataset).collect();
        assert!(run_recs.iter().all(|r| r.metrics.is_some()), "{dataset}: an excluded episode");
        let row = summary.rows.iter().find(|r| r.dataset == dataset && r.language.is_none()).unwrap();
        // R2R-CE's format carries every state and the stop flag: every metric it can is equal.
        let preds = out.join(format!("predictions_{dataset}_val_unseen.json"));
        let r = vln::run::rescore::rescore(&file, &scenes, &preds, &scoring, 0, 1).unwrap();
        assert_eq!(r.records.len(), run_recs.len(), "{dataset}");
        assert!(r.missing.is_empty() && r.unmatched.is_empty());
        for (a, b) in run_recs.iter().zip(by_key(&r.records)) {
            let (m, n) = (a.metrics.as_ref().unwrap(), b.metrics.as_ref().unwrap());
            assert_eq!(a.episode_id, b.episode_id);
            assert_eq!([m.tl, m.ne, m.osr, m.sr, m.spl, m.ndtw, m.sdtw, m.steps, m.oracle_ne], [n.tl, n.ne, n.osr, n.sr, n.spl, n.ndtw, n.sdtw, n.steps, n.oracle_ne], "{dataset} {}", a.episode_id);
        }
        let s = &r.rows.iter().find(|r| r.language.is_none()).unwrap().summary;
        assert_eq!([s.tl, s.ne, s.osr, s.sr, s.spl, s.ndtw, s.sdtw, s.steps], [row.summary.tl, row.summary.ne, row.summary.osr, row.summary.sr, row.summary.spl, row.summary.ndtw, row.summary.sdtw, row.summary.steps], "{dataset}");
        // The CLI agrees (its --out rows are the same means).
        let rows_json = t.path().join(format!("{dataset}.rows.json"));
        vln_ok(&["metrics", "--episodes", file.to_str().unwrap(), "--predictions", preds.to_str().unwrap(), "--scenes", scenes.to_str().unwrap(), "--out", rows_json.to_str().unwrap()]);
        let rows: Vec<vln::results::SummaryRow> = serde_json::from_str(&std::fs::read_to_string(&rows_json).unwrap()).unwrap();
        assert_eq!(rows.iter().map(|r| r.summary.sr).collect::<Vec<_>>(), summary.rows.iter().filter(|r| r.dataset == dataset).map(|r| r.summary.sr).collect::<Vec<_>>());

        // RxR-CE's lines keep the changed positions only and no stop flag.
        let lines = out.join(format!("predictions_{dataset}_val_unseen.jsonl"));
        let r = vln::run::rescore::rescore(&file, &scenes, &lines, &scoring, 0, 1).unwrap();
        assert_eq!(r.records.len(), run_recs.len(), "{dataset}");
        for (a, b) in run_recs.iter().zip(by_key(&r.records)) {
            let (m, n) = (a.metrics.as_ref().unwrap(), b.metrics.as_ref().unwrap());
            assert_eq!([m.tl, m.ne, m.osr, m.ndtw, m.oracle_ne], [n.tl, n.ne, n.osr, n.ndtw, n.oracle_ne], "{dataset} {}", a.episode_id);
            if a.end_reason == Some(vln::env::EndReason::Stopped) {
                stopped_rxr += 1;
                assert_eq!([m.sr, m.spl, m.sdtw], [n.sr, n.spl, n.sdtw], "{dataset} {}", a.episode_id);
            }
        }

        // The stats file holds the run's means under VLN-CE's names.
        let stats: Value = serde_json::from_str(&std::fs::read_to_string(out.join(format!("stats_{dataset}_val_unseen.json"))).unwrap()).unwrap();
        let keys: Vec<&str> = stats.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys.len(), 7);
        let s = &row.summary;
        for (k, want) in [("distance_to_goal", s.ne), ("success", s.sr), ("spl", s.spl), ("ndtw", s.ndtw), ("path_length", s.tl), ("oracle_success", s.osr), ("steps_taken", s.steps)] {
            assert_eq!(stats[k].as_f64(), Some(want), "{dataset} {k}");
        }
    }
    assert!(stopped_rxr > 0, "no episode stopped: the stop-dependent metrics were never compared");
    // The R2R-CE file is VLN-CE's layout: the state after reset, then one per action.
    let v: Value = serde_json::from_str(&std::fs::read_to_string(out.join("predictions_r2r-ce_val_unseen.json")).unwrap()).unwrap();
    let r = recs.iter().find(|r| r.dataset == "r2r-ce").unwrap();
    let states = v[&r.episode_id].as_array().unwrap();
    assert_eq!(states.len(), r.actions.len() + 1);
    assert_eq!(states[0].as_object().unwrap().keys().collect::<Vec<_>>(), ["heading", "position", "stop"]);
    assert_eq!(states.iter().filter(|s| s["stop"] == json!(true)).count(), usize::from(r.actions.last() == Some(&vln::env::Action::Stop)));
}

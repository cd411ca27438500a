//! The episode and scene-capture format: determinism, the independent Python reader, and a
//! clear error with a non-zero exit for each kind of bad file.

use crate::support::*;
use foxglove::messages::CompressedImage;
use foxglove::{Decode, Encode};
use std::path::Path;
use vln::format::episodes::EpisodeSet;

fn capture(dir: &Path) -> std::path::PathBuf {
    dir.join("scenes/tiny_s00.r2r-ce.mcap")
}

fn episodes(dir: &Path) -> std::path::PathBuf {
    dir.join("r2r-ce/val_unseen.mcap")
}

#[test]
fn synth_is_byte_identical_for_the_same_plan_and_thread_count_independent() {
    let a = tiny_data();
    let b = tempfile::tempdir().unwrap();
    let plan = repo_root().join("tests/fixtures/tiny_plan.toml");
    vln_ok(&["synth", "--plan", plan.to_str().unwrap(), "--out", b.path().to_str().unwrap(), "--threads", "1"]);
    for rel in ["scenes/tiny_s00.r2r-ce.mcap", "scenes/tiny_s00.rxr-ce.mcap", "r2r-ce/val_unseen.mcap", "rxr-ce/val_unseen.mcap"] {
        assert_eq!(std::fs::read(a.join(rel)).unwrap(), std::fs::read(b.path().join(rel)).unwrap(), "{rel} differs");
    }
}

#[test]
fn valid_data_validates_and_reports_info() {
    let d = tiny_data();
    let out = vln_ok(&["episodes", "validate", episodes(d).to_str().unwrap()]);
    assert!(out.contains("8 episodes over 1 scenes ok"), "{out}");
    let out = vln_ok(&["episodes", "validate", d.join("rxr-ce/val_unseen.mcap").to_str().unwrap()]);
    assert!(out.contains("6 episodes"), "{out}");
    let info = vln_ok(&["episodes", "info", d.join("rxr-ce/val_unseen.mcap").to_str().unwrap()]);
    assert!(info.contains("en-US (3), hi-IN (3)"), "{info}");
    let info = vln_ok(&["episodes", "info", capture(d).to_str().unwrap()]);
    assert!(info.contains("lattice") && info.contains("r2r-ce"), "{info}");
}

#[test]
fn python_reader_finds_every_promised_field() {
    let out = run_python(&repo_root().join("scripts/check_format.py"), &["--full-decode", "0.2", tiny_data().to_str().unwrap()]);
    assert!(out.contains("check_format: 4 files ok"), "{out}");
}

#[test]
fn truncated_capture_is_a_clear_error() {
    let d = tiny_copy();
    let path = capture(d.path());
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let (code, _, err) = vln(&["episodes", "info", path.to_str().unwrap()]);
    assert_eq!(code, vln::exit_codes::BAD_INPUT, "{err}");
    assert!(err.contains("tiny_s00.r2r-ce.mcap") && (err.contains("truncated") || err.contains("summary")), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let (code, _, err) = vln(&["episodes", "validate", episodes(d.path()).to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("tiny_s00.r2r-ce.mcap"), "{err}");
}

#[test]
fn missing_channel_is_named() {
    let d = tiny_copy();
    let path = capture(d.path());
    rewrite_mcap(&path, |topic, data| (topic != "/lattice/depth/up").then(|| data.to_vec()));
    let (code, _, err) = vln(&["episodes", "validate", path.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("missing channel `/lattice/depth/up`") && err.contains("tiny_s00.r2r-ce.mcap"), "{err}");
}

#[test]
fn wrong_image_size_names_the_record() {
    let d = tiny_copy();
    let path = capture(d.path());
    rewrite_mcap(&path, |topic, data| {
        if topic != "/lattice/rgb/left" {
            return Some(data.to_vec());
        }
        let mut img = CompressedImage::decode(data).unwrap();
        let mut png = Vec::new();
        let mut enc = png::Encoder::new(&mut png, 16, 16);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header().unwrap().write_image_data(&[0u8; 16 * 16 * 3]).unwrap();
        img.data = png.into();
        let mut buf = Vec::new();
        img.encode(&mut buf).unwrap();
        Some(buf)
    });
    let (code, _, err) = vln(&["episodes", "validate", path.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("/lattice/rgb/left node 0") && err.contains("16x16") && err.contains("32x32"), "{err}");
}

fn edit_episodes(dir: &Path, edit: impl Fn(&mut vln::format::episodes::Episode)) {
    let path = episodes(dir);
    let mut set = EpisodeSet::read(&path).unwrap();
    edit(&mut set.episodes[2]);
    set.write(&path).unwrap();
}

#[test]
fn episode_with_missing_scene_is_named() {
    let d = tiny_copy();
    edit_episodes(d.path(), |e| e.scene_id = "no_such_scene".into());
    let (code, _, err) = vln(&["episodes", "validate", episodes(d.path()).to_str().unwrap()]);
    assert_eq!(code, 1);
    let id = EpisodeSet::read(&episodes(d.path())).unwrap().episodes[2].episode_id.clone();
    assert!(err.contains(&format!("episode {id}")) && err.contains("no_such_scene"), "{err}");
}

#[test]
fn goal_off_the_navigable_area_is_named() {
    let d = tiny_copy();
    // Far outside the apartment.
    edit_episodes(d.path(), |e| e.goals[0].position = [-50.0, 0.0, -50.0]);
    let (code, _, err) = vln(&["episodes", "validate", episodes(d.path()).to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("goal") && err.contains("not on the navigable area"), "{err}");
}

#[test]
fn manifest_detects_a_changed_file() {
    let d = tiny_copy();
    vln_ok(&["episodes", "verify", d.path().to_str().unwrap(), "--write"]);
    vln_ok(&["episodes", "verify", d.path().to_str().unwrap()]);
    edit_episodes(d.path(), |e| e.instruction.instruction_text.push('!'));
    let (code, _, err) = vln(&["episodes", "verify", d.path().to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("r2r-ce/val_unseen.mcap: sha256"), "{err}");
}

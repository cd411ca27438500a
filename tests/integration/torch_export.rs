//! Real checkpoint layouts through vln: scripts/check_exports.py makes random-init checkpoints
//! in the published file layouts (CLIP ViT-B/32 and BERT folders, the DD-PPO .pth, ETPNav's
//! ckpt.iter*.pth and waypoint predictor) and in the layout of vln's own trained set
//! (scripts/train_models.py's checkpoints of every file of the model tree of scripts/vlntrain,
//! exported with float16 weights into one folder per agent variant), exports them with
//! scripts/export_checkpoints.py and records seeded inputs and PyTorch's outputs beside each
//! file (for the float16 exports: of the module with its weights rounded to float16); here every
//! file is loaded with `Model::load` and run with `Model::run`, and each output must be within
//! 1e-4 of PyTorch. The modules with a definition but no training (OVL-MAP's and monoVLN's,
//! scripts/vlntrain/models.py UNTRAINED) are exported the same way from random-init
//! checkpoints into models/vln/untrained, outside the trained tree: every contract has an export.
//!
//! Needs .venv-torch (`bash scripts/setup.sh --torch`); without it these tests fail. The first
//! run takes about three minutes on two cores (a rerun with unchanged scripts reuses the files).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use serde_json::Value;
use vln::models::{check_dir, DType, Dim, Model, Runtime, RuntimeOptions, Tensor, TextTokenizer};

use crate::support::repo_root;

const TOL: f32 = 1e-4;

fn torch_python() -> PathBuf {
    if let Ok(p) = std::env::var("VLN_TORCH_PYTHON") {
        return PathBuf::from(p);
    }
    let p = repo_root().join(".venv-torch/bin/python");
    assert!(
        p.exists(),
        "no {}: the checkpoint export tests need torch; run `bash scripts/setup.sh --torch` first",
        p.display()
    );
    p
}

/// scripts/check_exports.py into target/torch-export-check, once per test process.
fn check_out() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = repo_root().join("target/torch-export-check");
        let o = Command::new(torch_python())
            .arg(repo_root().join("scripts/check_exports.py"))
            .arg("--out")
            .arg(&out)
            .output()
            .expect("spawn .venv-torch/bin/python");
        let text = String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "scripts/check_exports.py failed:\n{text}");
        out
    })
}

/// Once the exports exist, check_exports.py removes the fake checkpoints' weights (2 GB of random
/// init, read by nothing after the export), so CI's disk holds the exports and not both.
#[test]
fn the_fake_checkpoints_weights_are_gone_once_exported() {
    fn big_files(dir: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let p = e.unwrap().path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.is_dir() {
                big_files(&p, out);
            } else if meta.is_file() && meta.len() > 16 << 20 {
                out.push(format!("{} ({} bytes)", p.display(), meta.len()));
            }
        }
    }
    let ck = check_out().join("checkpoints");
    assert!(ck.join("CHECKPOINTS.json").is_file(), "{}: no CHECKPOINTS.json", ck.display());
    let mut big = Vec::new();
    big_files(&ck, &mut big);
    assert!(big.is_empty(), "weight files left after the exports: {big:#?}");
    // what the tokenizer test reads is still there
    assert!(ck.join("hf/clip-vit-base-patch32/tokenizer.json").is_file());
}

fn report() -> Value {
    let p = check_out().join("report.json");
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The tensors of a .safetensors file (F32 and I64) and its metadata.
fn read_safetensors(path: &Path) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut tensors = BTreeMap::new();
    let mut meta = BTreeMap::new();
    for (k, v) in header.as_object().unwrap() {
        if k == "__metadata__" {
            for (mk, mv) in v.as_object().unwrap() {
                meta.insert(mk.clone(), mv.as_str().unwrap_or_default().to_string());
            }
            continue;
        }
        let shape: Vec<usize> = v["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
        let off: Vec<usize> = v["data_offsets"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
        let raw = &data[off[0]..off[1]];
        let t = match v["dtype"].as_str().unwrap() {
            "F32" => Tensor::f32(shape, raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()),
            "I64" => Tensor::i64(shape, raw.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect()),
            other => panic!("{}: tensor {k}: dtype {other}", path.display()),
        }
        .unwrap();
        tensors.insert(k.clone(), t);
    }
    (tensors, meta)
}

/// Largest |a - b| over finite entries; the non-finite entries (the planner's -inf) must agree.
fn max_abs_diff(what: &str, a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.shape, b.shape, "{what}: shapes");
    let (a, b) = (a.as_f32().unwrap(), b.as_f32().unwrap());
    let mut worst = 0f32;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if !x.is_finite() || !y.is_finite() {
            assert_eq!(x, y, "{what}: element {i}: {x} vs {y}");
            continue;
        }
        worst = worst.max((x - y).abs());
    }
    worst
}

/// The folder of the vln export with the modules that are defined and export-checked but not
/// trained (scripts/vlntrain/models.py UNTRAINED: OVL-MAP's four, monoVLN's three); not part of
/// the trained tree, so its files say `vln.size = checkpoint`.
const UNTRAINED: &str = "vln/untrained";
const UNTRAINED_FILES: &[&str] = &["lseg_image", "ovl_waypoint", "pointgoal_policy", "ovl_velocity", "mobilesam_image", "mono_bev_waypoint", "mono_view_encoder"];

#[test]
fn exported_checkpoints_match_pytorch_through_vln() {
    let rep = report();
    let rt = Runtime::new(RuntimeOptions::with_threads(2, 1)).expect("ONNX Runtime from .venv (bash scripts/setup.sh)");
    let modules = rep["modules"].as_array().unwrap();
    let contracts: std::collections::BTreeSet<&str> = modules.iter().map(|m| m["contract"].as_str().unwrap()).collect();
    for c in vln::agents::registry::contracts().into_iter().map(|c| c.name) {
        assert!(contracts.contains(c), "no export for contract {c}: {contracts:?}");
    }
    let untrained: std::collections::BTreeSet<String> = modules
        .iter()
        .filter(|m| m["set"].as_str().unwrap() == UNTRAINED)
        .map(|m| Path::new(m["onnx"].as_str().unwrap()).file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(untrained, UNTRAINED_FILES.iter().map(|s| s.to_string()).collect(), "{UNTRAINED}");
    // the trained tree: every model file a pipeline loads (stem = file name), each in a folder
    let vln_files: std::collections::BTreeSet<String> = modules
        .iter()
        .filter(|m| is_vln(m["set"].as_str().unwrap()) && m["set"].as_str().unwrap() != UNTRAINED)
        .map(|m| Path::new(m["onnx"].as_str().unwrap()).file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for f in VLN_FILES {
        assert!(vln_files.contains(*f), "the vln tree has no {f}.onnx: {vln_files:?}");
    }
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for m in modules {
        let onnx = PathBuf::from(m["onnx"].as_str().unwrap());
        let model = Model::load_declared(&rt, &onnx, &vln::agents::registry::contracts()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(model.contract.name, m["contract"].as_str().unwrap(), "{}", onnx.display());
        let set = m["set"].as_str().unwrap();
        assert_eq!(model.meta("vln.size"), Some(if is_vln(set) && set != UNTRAINED { "trained" } else { "checkpoint" }), "{}", onnx.display());
        if model.contract.model_sizes.contains(&"S") {
            // a recurrent model states its state width; the recorded state inputs have it
            let s: usize = model.meta("vln.state_size").and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{}: no vln.state_size", onnx.display()));
            let (st, _) = read_safetensors(Path::new(m["check"].as_str().unwrap()));
            let state = if model.contract.name == "pointgoal_policy" { "rnn_state" } else { "h" };
            assert_eq!(st[&format!("case0.in.{state}")].shape[1], s, "{}", onnx.display());
        }
        if is_vln(set) {
            // float16 weights (a Cast to float32 feeds each), float32 inputs and outputs
            assert!(model.meta("vln.weights").is_some_and(|w| w.starts_with("float16")), "{}: {:?}", onnx.display(), model.meta("vln.weights"));
            assert!(m["fp16_initializers"].as_u64().unwrap() > 0, "{}", onnx.display());
        }
        let (st, meta) = read_safetensors(Path::new(m["check"].as_str().unwrap()));
        let cases: usize = meta["cases"].parse().unwrap();
        assert!(cases >= 2, "{}: {cases} cases (two sizes of every axis are needed)", onnx.display());
        let mut worst: BTreeMap<String, (f32, f32)> = BTreeMap::new();
        for c in 0..cases {
            let inputs: Vec<(String, &Tensor)> = model
                .inputs
                .iter()
                .map(|d| {
                    let k = format!("case{c}.in.{}", d.name);
                    (d.name.clone(), st.get(&k).unwrap_or_else(|| panic!("{}: no {k}", onnx.display())))
                })
                .collect();
            let refs: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), *t)).collect();
            let outs = model.run(&refs).unwrap_or_else(|e| panic!("{e}"));
            for (name, t) in &outs {
                let what = format!("{} case {c} {name}", onnx.display());
                let d = max_abs_diff(&what, t, &st[&format!("case{c}.out.{name}")]);
                let d32 = max_abs_diff(&what, t, &st[&format!("case{c}.torch32.{name}")]);
                let e = worst.entry(name.clone()).or_insert((0.0, 0.0));
                *e = (e.0.max(d), e.1.max(d32));
            }
        }
        let file = onnx.file_name().unwrap().to_string_lossy().into_owned();
        for (name, (d, d32)) in worst {
            if d.is_nan() || d > TOL {
                failures.push(format!("{set}/{file} {name}: {d:e}"));
            }
            rows.push(format!("| {set} | {file} | {} | {name} | {d:.2e} | {d32:.2e} |", model.contract.name));
        }
    }
    println!("\n| set | file | contract | output | max abs diff vs PyTorch (float64) | vs PyTorch float32 |\n|---|---|---|---|---:|---:|");
    for r in &rows {
        println!("{r}");
    }
    assert!(failures.is_empty(), "outputs further than {TOL} from PyTorch: {failures:?}");

    // and `vln models check` accepts every exported set (every folder of the vln tree, and the
    // untrained modules: the recurrent ones run at their vln.state_size) as it stands
    let sets = ["clip", "bert", "ddppo", "etpnav"]
        .map(String::from)
        .into_iter()
        .chain(std::iter::once("shared").chain(VLN_FOLDERS.iter().map(|(f, _, _)| *f)).map(|f| format!("vln/{f}")))
        .chain(std::iter::once(UNTRAINED.to_string()));
    for set in sets {
        let dir = check_out().join("models").join(set);
        let reports = check_dir(&dir, &RuntimeOptions::with_threads(2, 1), &vln::agents::registry::contracts()).unwrap();
        assert!(!reports.is_empty(), "{}", dir.display());
        for r in &reports {
            assert!(r.error.is_none(), "{}: {:?}", dir.display(), r);
        }
    }
}

/// The exporter's contract table (its refusal check) is the same as vln's.
#[test]
fn export_contracts_agree_with_vln() {
    let o = Command::new(torch_python())
        .arg(repo_root().join("scripts/export_checkpoints.py"))
        .arg("contracts")
        .output()
        .expect("spawn .venv-torch/bin/python");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table: Value = serde_json::from_slice(&o.stdout).unwrap();
    let table = table.as_object().unwrap();
    assert_eq!(table.len(), vln::agents::registry::contracts().len(), "every contract: {table:?}");
    for (name, spec) in table {
        let c = vln::agents::registry::contract(name).unwrap_or_else(|| panic!("exporter contract {name} is not vln's"));
        for (kind, ours) in [("inputs", c.inputs), ("outputs", c.outputs)] {
            let theirs = spec[kind].as_array().unwrap();
            assert_eq!(theirs.len(), ours.len(), "{name} {kind}");
            for (t, s) in theirs.iter().zip(ours) {
                assert_eq!(t[0].as_str().unwrap(), s.name, "{name} {kind}");
                let optional = t.get(3).and_then(|v| v.as_str()) == Some("optional");
                assert_eq!(optional, s.optional, "{name} {kind} {}: optional", s.name);
                let dt = match s.dtype {
                    DType::F32 => "f32",
                    DType::I64 => "i64",
                };
                assert_eq!(t[1].as_str().unwrap(), dt, "{name} {}", s.name);
                let dims: Vec<String> = t[2].as_array().unwrap().iter().map(|d| d.to_string().trim_matches('"').to_string()).collect();
                let want: Vec<String> = s
                    .dims
                    .iter()
                    .map(|d| match d {
                        Dim::Fixed(n) => n.to_string(),
                        Dim::Sym(x) => x.to_string(),
                    })
                    .collect();
                assert_eq!(dims, want, "{name} {}", s.name);
            }
        }
    }
}

/// A checkpoint with a renamed key, a wrong shape and a deleted key is an error that lists each
/// of them and writes nothing; exports that break the contract are refused before they exist.
#[test]
fn export_refuses_bad_checkpoints_and_broken_exports() {
    let rep = report();
    let bad = rep["bad"].as_array().unwrap();
    assert_eq!(bad.len(), 3, "DD-PPO, the waypoint predictor, vln's planner");
    for b in bad {
        let case = b["case"].as_str().unwrap();
        let err = b["stderr"].as_str().unwrap();
        assert_ne!(b["rc"].as_i64().unwrap(), 0, "{case}: the export of a damaged checkpoint succeeded:\n{err}");
        let d = &b["defect"];
        let section = |title: &str| -> String {
            let start = err.find(title).unwrap_or_else(|| panic!("{case}: no `{title}` in:\n{err}"));
            err[start..].lines().skip(1).take_while(|l| l.starts_with("    ")).collect::<Vec<_>>().join("\n")
        };
        let missing = section("missing keys");
        let unexpected = section("unexpected keys");
        let misshaped = section("mis-shaped keys");
        for (list, key) in [
            (&missing, d["renamed_from"].as_str().unwrap()),
            (&missing, d["deleted"].as_str().unwrap()),
            (&unexpected, d["renamed_to"].as_str().unwrap()),
            (&misshaped, d["misshaped"].as_str().unwrap()),
        ] {
            assert!(list.lines().any(|l| l.trim_start().starts_with(&format!("{key} "))), "{case}: {key} not listed:\n{err}");
        }
        assert!(misshaped.contains("expected shape") && misshaped.contains(", got ("), "{case}: {err}");
        assert!(err.contains("nothing was exported"), "{case}: {err}");
        assert!(b["files_left"].as_array().unwrap().is_empty(), "{case}: files written: {}", b["files_left"]);
        println!("{case}: {err}");
    }
    let tamper = rep["tamper"].as_array().unwrap();
    let expect = [
        ("rank", "`image_features`: rank 3"),
        ("dtype", "`image_features`: dtype DOUBLE"),
        ("baked_size", "cannot run the export at size N=3"),
        ("traced_branch", "differs from PyTorch"),
        ("renamed_output", "output `image_features` missing"),
    ];
    assert_eq!(tamper.len(), expect.len());
    for (t, (case, needle)) in tamper.iter().zip(expect) {
        let msg = t["message"].as_str().unwrap();
        assert_eq!(t["case"].as_str().unwrap(), case);
        assert!(t["refused"].as_bool().unwrap(), "{case}: a broken export was accepted: {msg}");
        assert!(msg.contains(needle), "{case}: {msg}");
        assert!(t["files_left"].as_array().unwrap().is_empty(), "{case}: {}", t["files_left"]);
    }
}

/// The tokenizer.json written beside each text model tokenises as the checkpoint's own tokenizer.
#[test]
fn exported_tokenizers_match_their_sources() {
    let rep = report();
    let toks = rep["tokenizers"].as_array().unwrap();
    assert_eq!(toks.len(), 17, "clip_text (HF, ETPNav's, vln's), the BERT and ETPNav text encoders, vln's twelve (two per planner set): {toks:?}");
    for t in toks {
        let onnx = PathBuf::from(t["onnx"].as_str().unwrap());
        let tok = TextTokenizer::for_model(&onnx, t["contract"].as_str().unwrap(), 80).unwrap();
        let ids = tok.encode(t["text"].as_str().unwrap()).unwrap();
        let want: Vec<i64> = t["ids"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
        assert_eq!(ids, want, "{}: vln's ids differ from {}", onnx.display(), t["source"]);
        assert!(!tok.tokens(t["text"].as_str().unwrap()).unwrap().iter().any(|s| s == "[UNK]"));
    }
}

fn is_vln(set: &str) -> bool {
    set.starts_with("vln/")
}

/// The folders of vln's trained tree (scripts/vlntrain/models.py FOLDERS): folder, agent, its
/// options (as in an eval config's [agent] table).
const VLN_FOLDERS: &[(&str, &str, &str)] = &[
    ("etpnav", "etpnav", ""),
    ("fild-nav", "fild-nav", "landmarks = { waypoint = true, node = true }"),
    ("fild-nav-waypoint", "fild-nav", "landmarks = { waypoint = true, node = false }"),
    ("fild-nav-node", "fild-nav", "landmarks = { waypoint = false, node = true }"),
    ("fild-nav-none", "fild-nav", "landmarks = { waypoint = false, node = false }"),
    ("mv-topo", "mv-topo", "fusion = \"late\"\nsemantic_pool = \"max\""),
    ("mv-topo-late-avg", "mv-topo", "fusion = \"late\"\nsemantic_pool = \"avg\""),
    ("mv-topo-early", "mv-topo", "fusion = \"early\"\nsemantic_pool = \"max\""),
    ("mv-topo-none", "mv-topo", "fusion = \"none\""),
];
/// What etpnav/ holds beyond what the `etpnav` agent loads: `vln train-data steps` records every
/// encoder's features (and FILD-Nav's waypoint inputs) with that folder.
const ETPNAV_EXTRA: &[&str] = &["clip_text.onnx", "dinov2.onnx", "landmark_scorer.onnx", "semantic_encoder.onnx"];

fn onnx_names(dir: &Path) -> std::collections::BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".onnx"))
        .collect()
}

/// Each folder of the vln tree holds exactly the files its agent variant loads (etpnav/: and
/// the recording encoders); shared files are relative symlinks into the tree; the tree with
/// float16 weights at the default widths fits the size budget.
#[test]
fn vln_tree_folders_hold_exactly_what_their_variants_load() {
    let tree = check_out().join("models/vln");
    let rep = report();
    for (folder, agent, opts) in VLN_FOLDERS {
        let dir = tree.join(folder);
        let mut options: toml::Table = toml::from_str(opts).unwrap();
        options.insert("models".into(), toml::Value::String(dir.display().to_string()));
        options.insert("waypoints".into(), "model".into());
        options.insert("planner".into(), "model".into());
        let ctx = vln::agents::BuildContext::new(1, 0);
        vln::agents::build(agent, &options, &ctx).unwrap_or_else(|e| panic!("{folder}: agent `{agent}` cannot use {}: {e}", dir.display()));
        let loaded: std::collections::BTreeSet<String> =
            ctx.models.models().iter().map(|m| m.path.rsplit('/').next().unwrap().to_string()).collect();
        let mut have = onnx_names(&dir);
        if *folder == "etpnav" {
            for x in ETPNAV_EXTRA {
                assert!(have.remove(*x), "etpnav/ lacks {x}");
            }
        }
        assert_eq!(loaded, have, "{folder}: the files `{agent}` ({opts}) loads vs the folder's");
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let p = entry.path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.file_type().is_symlink() {
                let target = std::fs::read_link(&p).unwrap();
                assert!(target.is_relative() && target.starts_with(".."), "{}: links to {}", p.display(), target.display());
                let real = dir.join(&target);
                assert!(real.is_file() && !std::fs::symlink_metadata(&real).unwrap().file_type().is_symlink(), "{}: dangling or chained link {}", p.display(), target.display());
            }
        }
    }
    let total = rep["vln_tree"]["total_bytes"].as_u64().unwrap();
    println!("vln tree: {} files, {:.2} MB", rep["vln_tree"]["bytes"].as_object().unwrap().len(), total as f64 / 1e6);
    assert!(total <= 18_000_000, "the vln tree is {total} bytes, more than the 18 MB budget");
}

/// The model files of vln's trained set (scripts/vlntrain/models.py STEMS).
const VLN_FILES: &[&str] = &[
    "clip_image", "clip_text", "dinov2", "semantic_encoder", "depth_encoder", "landmark_scorer", "waypoint_predictor",
    "fild_waypoint_predictor", "fild_waypoint_predictor_rgbd", "text_encoder", "text_encoder_rxr", "panorama_encoder",
    "planner", "fild_planner", "mvtopo_fusion", "mvtopo_fusion_late_avg", "mvtopo_fusion_early", "mvtopo_fusion_none",
    "mvtopo_panorama_encoder",
];

/// The vln tree (random init in train_models.py's checkpoint layout, exported as the trained
/// tree is) runs every learned pipeline end to end, each variant on its own folder: ETPNav
/// (R2R-CE and RxR-CE, so both text encoders), FILD-Nav's four Table 2 variants and MV-Topo's
/// four fusion variants.
#[test]
fn exported_vln_set_runs_every_pipeline() {
    let tree = check_out().join("models/vln");
    let t = tempfile::tempdir().unwrap();
    let r2r = vec![crate::support::tiny_data().join("r2r-ce/val_unseen.mcap")];
    let both = crate::support::tiny_files();
    for (folder, agent, opts) in VLN_FOLDERS {
        let m = tree.join(folder);
        let files = if *folder == "etpnav" { &both } else { &r2r };
        let lines = format!("name = \"{agent}\"\nmodels = \"{}\"\nwaypoints = \"model\"\nplanner = \"model\"\n{opts}", m.display());
        let cfg = crate::support::write_eval_config(t.path(), &format!("vln_{}", folder.replace('-', "_")), files, &lines, "[metrics]\nmax_steps = 40\n");
        let (_, recs) = crate::support::eval_run(&cfg, &[]);
        assert!(!recs.is_empty(), "{folder}");
        for r in &recs {
            assert!(r.metrics.is_some() && r.excluded.is_none(), "{folder} {}: {:?}", r.episode_id, r.excluded);
            assert!(!r.agent["steps"].as_array().unwrap().is_empty(), "{folder} {}: no planning step", r.episode_id);
        }
    }
}

/// The ETPNav set exported from the one fake ETPNav checkpoint (CLIP, depth encoder, text
/// encoder, waypoint predictor, panorama encoder, planner) runs the `etpnav` agent end to end.
#[test]
fn exported_etpnav_set_runs_the_etpnav_agent() {
    let models = check_out().join("models/etpnav");
    let t = tempfile::tempdir().unwrap();
    let files = vec![crate::support::tiny_data().join("r2r-ce/val_unseen.mcap")];
    let agent = format!(
        "name = \"etpnav\"\nmodels = \"{}\"\nwaypoints = \"model\"\nplanner = \"model\"\ncache = true",
        models.display()
    );
    let cfg = crate::support::write_eval_config(t.path(), "etp_exported", &files, &agent, "[metrics]\nmax_steps = 40\n");
    let (_, recs) = crate::support::eval_run(&cfg, &[]);
    assert!(!recs.is_empty());
    for r in &recs {
        assert!(r.metrics.is_some() && r.excluded.is_none(), "{}: {:?}", r.episode_id, r.excluded);
        assert_eq!(r.agent["waypoints"], "model", "{}", r.episode_id);
        assert!(!r.agent["steps"].as_array().unwrap().is_empty(), "{}: no planning step", r.episode_id);
    }
}

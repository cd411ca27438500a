//! The ONNX layer against Python onnxruntime, the contract errors, the feature cache and the
//! synthetic stand-ins. Models come from scripts/build_models.py (tiny: about a second).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use vln::models::{
    check_dir, dummy_inputs, render_table, FeatureCache, FeatureKey, Model, ModelError, Runtime, RuntimeOptions,
    Tensor, TextStyle, TextTokenizer,
};

use crate::support::{python, repo_root, run_python};

fn models_dir() -> &'static Path {
    crate::support::test_models()
}

fn runtime() -> Runtime {
    Runtime::new(RuntimeOptions::with_threads(1, 1)).expect("ONNX Runtime from .venv (bash scripts/setup.sh)")
}

fn onnx_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    v.sort();
    v
}

fn tensor_json(t: &Tensor) -> Value {
    match (t.as_f32(), t.as_i64()) {
        (Some(d), _) => serde_json::json!({"shape": t.shape, "dtype": "f32", "data": d}),
        (_, Some(d)) => serde_json::json!({"shape": t.shape, "dtype": "i64", "data": d}),
        _ => unreachable!(),
    }
}

fn parse_f(v: &Value) -> f32 {
    match v {
        Value::String(s) if s == "inf" => f32::INFINITY,
        Value::String(s) if s == "-inf" => f32::NEG_INFINITY,
        Value::String(_) => f32::NAN,
        v => v.as_f64().unwrap() as f32,
    }
}

#[test]
fn tiny_models_match_python_onnxruntime() {
    let dir = models_dir();
    let rt = runtime();
    let tmp = tempfile::tempdir().unwrap();
    let files = onnx_files(&dir.join("tiny"));
    assert!(files.len() >= 19, "{files:?}");
    for (i, f) in files.iter().enumerate() {
        let m = Model::load_declared(&rt, f, &vln::agents::registry::contracts()).unwrap();
        let inputs = dummy_inputs(&m, &[("N", 3), ("B", 2), ("L", 5), ("T", 9), ("K", 4)], 100 + i as u64).unwrap();
        let refs: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let ours = m.run(&refs).unwrap();
        let spec: serde_json::Map<String, Value> = inputs.iter().map(|(n, t)| (n.clone(), tensor_json(t))).collect();
        let inp = tmp.path().join(format!("in{i}.json"));
        std::fs::write(&inp, serde_json::to_string(&spec).unwrap()).unwrap();
        let out = run_python(&repo_root().join("scripts/models_run.py"), &[f.to_str().unwrap(), inp.to_str().unwrap()]);
        let theirs: HashMap<String, Value> = serde_json::from_str(&out).unwrap();
        for (name, t) in &ours {
            let p = &theirs[name];
            let shape: Vec<usize> = p["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
            assert_eq!(shape, t.shape, "{} {name}", f.display());
            let a = t.as_f32().unwrap();
            let b: Vec<f32> = p["data"].as_array().unwrap().iter().map(parse_f).collect();
            let mut worst = 0f32;
            for (x, y) in a.iter().zip(&b) {
                if x.is_infinite() || y.is_infinite() {
                    assert_eq!(x, y, "{} {name}", f.display());
                    continue;
                }
                worst = worst.max((x - y).abs() / y.abs().max(1.0));
            }
            assert!(worst <= 1e-5, "{} output {name}: max difference {worst}", f.display());
        }
    }
}

#[test]
fn broken_models_give_clear_errors() {
    let dir = models_dir();
    let rt = runtime();
    let b = dir.join("broken");
    let e = Model::load_declared(&rt, &b.join("renamed_input.onnx"), &vln::agents::registry::contracts()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ModelError::MissingTensor { .. }), "{msg}");
    assert!(msg.contains("renamed_input.onnx") && msg.contains("`rgb`") && msg.contains("pixels"), "{msg}");

    let e = Model::load_declared(&rt, &b.join("wrong_shape.onnx"), &vln::agents::registry::contracts()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("wrong_shape.onnx") && msg.contains("`depth`"), "{msg}");
    assert!(msg.contains("expected shape (N,256,256,1), got shape (?,128,128,1)"), "{msg}");

    let m = Model::load_declared(&rt, &b.join("nan_output.onnx"), &vln::agents::registry::contracts()).unwrap();
    let inputs = dummy_inputs(&m, &[("N", 2)], 1).unwrap();
    let e = m.run(&[("rgb", &inputs[0].1)]).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ModelError::NonFinite { .. }), "{msg}");
    assert!(msg.contains("nan_output.onnx") && msg.contains("`image_features`") && msg.contains("NaN"), "{msg}");

    // +inf is no better than NaN: the agent would act on it as on an ordinary score
    let m = Model::load_declared(&rt, &b.join("inf_output.onnx"), &vln::agents::registry::contracts()).unwrap();
    let e = m.run(&[("rgb", &inputs[0].1)]).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ModelError::NonFinite { .. }), "{msg}");
    assert!(msg.contains("inf_output.onnx") && msg.contains("`image_features`") && msg.contains("inf"), "{msg}");

    // a wrong input at call time names the tensor, the expected and the actual shape
    let clip = Model::load_declared(&rt, &dir.join("tiny/clip_image.onnx"), &vln::agents::registry::contracts()).unwrap();
    let small = Tensor::f32(vec![1, 3, 100, 100], vec![0.0; 30000]).unwrap();
    let msg = clip.run(&[("rgb", &small)]).unwrap_err().to_string();
    assert!(msg.contains("clip_image.onnx") && msg.contains("`rgb`") && msg.contains("(N=1,3,224,224)") && msg.contains("[1, 3, 100, 100]"), "{msg}");
    // symbolic axes must agree across inputs
    let txt = Model::load_declared(&rt, &dir.join("tiny/text_encoder.onnx"), &vln::agents::registry::contracts()).unwrap();
    let ids = Tensor::i64(vec![2, 4], vec![5; 8]).unwrap();
    let mask = Tensor::i64(vec![3, 4], vec![1; 12]).unwrap();
    let msg = txt.run(&[("input_ids", &ids), ("attention_mask", &mask)]).unwrap_err().to_string();
    assert!(msg.contains("`attention_mask`") && msg.contains("B=2"), "{msg}");
    // and a model loaded as another contract says what it is
    let msg = Model::load(&rt, &dir.join("tiny/clip_image.onnx"), vln::agents::registry::contract("depth_encoder").unwrap()).unwrap_err().to_string();
    assert!(msg.contains("clip_image.onnx") && msg.contains("`clip_image`") && msg.contains("`depth_encoder`"), "{msg}");
}

/// A library that is not ONNX Runtime (or too old) must be an error, not a panic. Loading is
/// once per process, so this runs in a child process of the test binary.
#[test]
fn wrong_runtime_library_is_a_clear_error() {
    // In the child process this test only tries the library it was given.
    if let Some(lib) = std::env::var_os("VLN_MODELS_CHILD") {
        let opts = RuntimeOptions { library: Some(PathBuf::from(lib)), ..RuntimeOptions::with_threads(1, 1) };
        match Runtime::new(opts) {
            Ok(_) => panic!("a wrong library was accepted"),
            Err(e) => println!("CHILD-ERROR: {e}"),
        }
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let garbage = tmp.path().join("libonnxruntime.so");
    std::fs::write(&garbage, b"not a shared library").unwrap();
    let mut libs = vec![("garbage", garbage)];
    // a fake libonnxruntime that reports version 1.20.0, if a C compiler is around
    let src = tmp.path().join("old.c");
    std::fs::write(
        &src,
        "typedef struct { const void* (*GetApi)(unsigned); const char* (*GetVersionString)(void); } Base;\n\
         static const void* get_api(unsigned v) { (void)v; return 0; }\n\
         static const char* ver(void) { return \"1.20.0\"; }\n\
         static Base base = { get_api, ver };\n\
         const Base* OrtGetApiBase(void) { return &base; }\n",
    )
    .unwrap();
    let old = tmp.path().join("libonnxruntime.so.1.20.0");
    if Command::new("cc").args(["-shared", "-fPIC", "-o"]).arg(&old).arg(&src).status().is_ok_and(|s| s.success()) {
        libs.push(("old", old));
    }
    for (what, lib) in libs {
        let out = Command::new(std::env::current_exe().unwrap())
            .args(["models::wrong_runtime_library_is_a_clear_error", "--exact", "--nocapture", "--test-threads=1"])
            .env("VLN_MODELS_CHILD", &lib)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{what}: child failed:\n{text}");
        assert!(text.contains("CHILD-ERROR:") && text.contains("bash scripts/setup.sh"), "{what}: {text}");
        if what == "old" {
            assert!(text.contains("1.20.0"), "{text}");
        }
    }
}

#[test]
fn missing_runtime_and_cuda_are_clear_errors() {
    let opts = RuntimeOptions { library: Some("/nonexistent/libonnxruntime.so".into()), ..Default::default() };
    let msg = Runtime::new(opts).unwrap_err().to_string();
    assert!(msg.contains("/nonexistent/libonnxruntime.so") && msg.contains("bash scripts/setup.sh"), "{msg}");
    python();
    // the CPU wheel's library has no CUDA provider: refused, never a silent CPU run
    let cpu = vln::models::locate_library(None).expect("ONNX Runtime in .venv (bash scripts/setup.sh)");
    let opts = RuntimeOptions { library: Some(cpu), device: vln::models::Device::Cuda, ..RuntimeOptions::with_threads(1, 1) };
    let e = Runtime::new(opts).unwrap_err();
    assert!(matches!(e, ModelError::NoCudaProvider { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("no CUDA execution provider") && msg.contains("setup.sh --gpu") && msg.contains("device = \"cpu\""), "{msg}");
}

fn view(seed: u64) -> Vec<u8> {
    let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..64 * 48 * 3)
        .map(|_| {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 56) as u8
        })
        .collect()
}

#[test]
fn cache_is_identical_to_no_cache_and_encodes_once() {
    let dir = models_dir();
    let rt = Runtime::new(RuntimeOptions::with_threads(2, 2)).unwrap();
    let clip = Model::load_declared(&rt, &dir.join("tiny/clip_image.onnx"), &vln::agents::registry::contracts()).unwrap();
    let views: Vec<Vec<u8>> = (0..8).map(view).collect();
    let make = |k: &FeatureKey| vln::models::preprocess::clip_image_batch(&[(&views[k.node as usize][..], 64, 48)]);
    // steps that see overlapping sets of views, in different orders
    let steps: Vec<Vec<u32>> = vec![vec![0, 1, 2, 3], vec![2, 3, 4, 5, 6], vec![6, 0, 7], vec![7, 6, 5, 4, 3, 2, 1, 0]];
    let run = |cache: &FeatureCache| -> Vec<Vec<Vec<f32>>> {
        steps
            .iter()
            .map(|s| {
                let keys: Vec<FeatureKey> = s.iter().map(|&n| FeatureKey::new("scene", n, 0, "clip_image")).collect();
                cache
                    .encode(&clip, "rgb", "image_features", &keys, make)
                    .unwrap()
                    .iter()
                    .map(|f| f.as_f32().unwrap().to_vec())
                    .collect()
            })
            .collect()
    };
    let off = FeatureCache::new(false);
    let on = FeatureCache::new(true);
    let a = run(&off);
    let b = run(&on);
    assert_eq!(a, b, "cached features must equal uncached ones bit for bit");
    let s = on.stats();
    assert_eq!(s.misses, 8);
    assert_eq!(s.hits, 20 - 8);
    // concurrent workers share entries and sessions
    let shared = FeatureCache::new(true);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let c = pool.install(|| {
        use rayon::prelude::*;
        (0..4).into_par_iter().map(|_| run(&shared)).collect::<Vec<_>>()
    });
    for r in c {
        assert_eq!(r, a);
    }
    assert_eq!(shared.stats().misses, 8);
}

#[test]
fn tokenizers_cover_the_synthetic_vocabulary() {
    let dir = models_dir();
    let tiny = dir.join("tiny");
    let bert = TextTokenizer::for_model(&tiny.join("text_encoder.onnx"), "text_encoder", 80).unwrap();
    let text = "Walk past the red sofa, turn left at the coffee table and stop by the tv stand.";
    let toks = bert.tokens(text).unwrap();
    assert_eq!(toks.first().unwrap(), "[CLS]");
    assert_eq!(toks.last().unwrap(), "[SEP]");
    assert!(!toks.iter().any(|t| t == "[UNK]"), "{toks:?}");
    assert!(toks.contains(&"sofa".to_string()) && toks.contains(&"coffee".to_string()), "{toks:?}");
    let (ids, mask) = bert.encode_batch(&[text, "stop"]).unwrap();
    assert_eq!(ids.shape, mask.shape);
    assert_eq!(mask.as_i64().unwrap()[ids.shape[1]..].iter().sum::<i64>(), 3);
    // an unseen word still tokenises (WordPiece falls back to characters)
    assert!(!bert.tokens("zebra").unwrap().iter().any(|t| t == "[UNK]"));
    // truncation keeps the end token
    let short = TextTokenizer::from_file(&tiny.join("text_encoder.tokenizer.json"), TextStyle::Dynamic, 5).unwrap();
    let ids = short.encode(text).unwrap();
    assert_eq!(ids.len(), 5);
    assert_eq!(*ids.last().unwrap(), 3);

    let xlmr = TextTokenizer::for_model(&tiny.join("text_encoder_rxr.onnx"), "text_encoder", 200).unwrap();
    let toks = xlmr.tokens(text).unwrap();
    assert_eq!(toks.first().unwrap(), "<s>");
    assert_eq!(toks.last().unwrap(), "</s>");
    assert!(!toks.iter().any(|t| t == "<unk>"), "{toks:?}");
    assert_eq!(xlmr.pad_id, 1);

    let clip = TextTokenizer::for_model(&tiny.join("clip_text.onnx"), "clip_text", 77).unwrap();
    let words = [
        "bed", "pillow", "wardrobe", "nightstand", "lamp", "sofa", "coffee", "table", "tv", "stand", "armchair",
        "plant", "fridge", "counter", "sink", "stove", "dining", "chair", "toilet", "bathtub", "desk", "bookshelf",
        "cabinet", "picture", "red", "blue", "green", "yellow", "white", "black", "brown", "grey", "orange",
        "purple", "pink", "bedroom", "kitchen", "walk", "turn",
    ];
    for w in words {
        let t = clip.tokens(w).unwrap();
        assert_eq!(t.len(), 3, "{w} -> {t:?}");
        assert_eq!(t[1], format!("{w}</w>"));
    }
    let (ids, _) = clip.encode_batch(&["a red sofa"]).unwrap();
    assert_eq!(ids.shape, vec![1, 77]);
    let v = ids.as_i64().unwrap();
    let eot = *v.iter().max().unwrap();
    assert_eq!(eot as usize, clip.vocab_size() - 1, "end token has the highest id");
    assert_eq!(v[4], eot);
    assert!(v[5..].iter().all(|&i| i == 0));
}

fn palette(dir: &Path) -> Vec<(String, [f32; 3])> {
    let p: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("synthetic/palette.json")).unwrap()).unwrap();
    p["entries"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let c = e["rgb"].as_array().unwrap();
            (e["name"].as_str().unwrap().to_string(), [0, 1, 2].map(|i| c[i].as_f64().unwrap() as f32))
        })
        .collect()
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn synthetic_clip_matches_views_to_their_words() {
    let dir = models_dir();
    let rt = runtime();
    let syn = dir.join("synthetic");
    let img = Model::load_declared(&rt, &syn.join("clip_image.onnx"), &vln::agents::registry::contracts()).unwrap();
    let txt = Model::load_declared(&rt, &syn.join("clip_text.onnx"), &vln::agents::registry::contracts()).unwrap();
    let tok = TextTokenizer::for_model(&syn.join("clip_text.onnx"), "clip_text", 77).unwrap();
    let pal = palette(dir);
    // each view: 60% one concept's colour on a grey wall
    let grey = pal.iter().find(|(n, _)| n == "grey").unwrap().1;
    let views: Vec<Vec<u8>> = pal
        .iter()
        .map(|(_, c)| {
            (0..32 * 32)
                .flat_map(|i| {
                    let col = if (i % 32) < 19 { c } else { &grey };
                    col.map(|v| (v * 255.0).round() as u8)
                })
                .collect()
        })
        .collect();
    let batch: Vec<(&[u8], usize, usize)> = views.iter().map(|v| (&v[..], 32, 32)).collect();
    let fi = img.run_one(&[("rgb", &vln::models::preprocess::clip_image_batch(&batch).unwrap())], "image_features").unwrap();
    let texts: Vec<String> = pal.iter().map(|(n, _)| format!("walk to the {n}")).collect();
    let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
    let (ids, _) = tok.encode_batch(&refs).unwrap();
    let ft = txt.run_one(&[("input_ids", &ids)], "text_features").unwrap();
    let (fi, ft) = (fi.as_f32().unwrap(), ft.as_f32().unwrap());
    let n = pal.len();
    for (i, (name, _)) in pal.iter().enumerate() {
        if name == "grey" {
            continue; // the wall colour of every view
        }
        let sims: Vec<f32> = (0..n).map(|j| dot(&fi[i * 512..(i + 1) * 512], &ft[j * 512..(j + 1) * 512])).collect();
        let best = (0..n).max_by(|&a, &b| sims[a].total_cmp(&sims[b])).unwrap();
        assert_eq!(pal[best].0, *name, "view of {name}: similarities {sims:?}");
    }
}

#[test]
fn synthetic_waypoints_follow_free_space() {
    let dir = models_dir();
    let rt = runtime();
    let syn = dir.join("synthetic");
    let depth = Model::load_declared(&rt, &syn.join("depth_encoder.onnx"), &vln::agents::registry::contracts()).unwrap();
    let wp = Model::load_declared(&rt, &syn.join("waypoint_predictor.onnx"), &vln::agents::registry::contracts()).unwrap();
    // view 0: a wall 2 m ahead; the other 11: open to 10 m
    let views: Vec<Vec<f32>> = (0..12).map(|v| vec![if v == 0 { 2.0 } else { 10.0 }; 64 * 64]).collect();
    let batch: Vec<(&[f32], usize, usize)> = views.iter().map(|v| (&v[..], 64, 64)).collect();
    let f = depth.run_one(&[("depth", &vln::models::preprocess::depth_batch(&batch).unwrap())], "depth_features").unwrap();
    let f = Tensor::f32(vec![1, 12, 128, 4, 4], f.into_f32().unwrap()).unwrap();
    let logits = wp.run_one(&[("depth_features", &f)], "logits").unwrap();
    let l = logits.as_f32().unwrap();
    let best_dist = |row: usize| (0..12).max_by(|&a, &b| l[row * 12 + a].total_cmp(&l[row * 12 + b])).unwrap();
    for a in 0..10 {
        assert!(best_dist(a) <= 5, "blocked view: waypoint before the wall (bin {})", best_dist(a));
        assert_eq!(best_dist(30 + a), 11, "open view: waypoint at 3 m");
    }
}

#[test]
fn check_dir_reports_every_model() {
    let dir = models_dir();
    let reports = check_dir(&dir.join("tiny"), &RuntimeOptions::with_threads(1, 1), &vln::agents::registry::contracts()).unwrap();
    assert!(reports.len() >= 19);
    for r in &reports {
        assert!(r.error.is_none(), "{:?}", r);
        assert!(r.parameters.unwrap() > 0 && r.ms_per_call.unwrap() > 0.0);
    }
    let table = render_table(&reports);
    assert!(table.contains("| clip_image.onnx | clip_image |"), "{table}");
    let broken = check_dir(&dir.join("broken"), &RuntimeOptions::with_threads(1, 1), &vln::agents::registry::contracts()).unwrap();
    assert_eq!(broken.len(), 4);
    assert!(broken.iter().all(|r| r.error.is_some()));
    assert!(render_table(&broken).contains("FAIL"));
}


/// The committed trained sets: every committed config that uses one builds its agent on it and
/// runs each of its models (`vln models check --config`), and the tree matches its manifest.
#[test]
fn committed_configs_run_on_the_committed_trained_models() {
    let root = repo_root();
    let (code, out, err) = crate::support::vln(&["models", "verify", "models/trained"]);
    assert_eq!(code, 0, "models/trained does not match its manifest:\n{out}{err}");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(root.join("configs")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let Some(dir) = text.lines().find_map(|l| l.trim().strip_prefix("models = \"models/trained/")).map(|r| r.trim_end_matches('"').to_string()) else {
            continue;
        };
        let (code, out, err) = crate::support::vln(&["models", "check", &format!("models/trained/{dir}"), "--config", path.to_str().unwrap()]);
        assert_eq!(code, 0, "{}: {out}{err}", path.display());
        checked.push(path.file_name().unwrap().to_string_lossy().to_string());
    }
    checked.sort();
    assert_eq!(checked, ["etpnav_r2r.toml", "etpnav_rxr.toml", "fild.toml", "mv_topo.toml"]);
}

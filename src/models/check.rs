//! `vln models check DIR`: load every model of a folder against its contract, run it once on
//! dummy input, and time it; plus the encoder benchmark.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::contract::{Bindings, Contract, DType, Dim};
use super::error::{ModelError, Result};
use super::model::Model;
use super::runtime::{Runtime, RuntimeOptions};
use super::tensor::Tensor;

/// Sizes used for the symbolic axes of dummy inputs.
pub const DUMMY_SIZES: [(&str, usize); 5] = [("N", 2), ("B", 2), ("L", 6), ("T", 10), ("K", 3)];

#[derive(Debug, Clone, serde::Serialize)]
pub struct ModelReport {
    pub file: PathBuf,
    pub contract: String,
    pub variant: String,
    pub size: String,
    pub parameters: Option<u64>,
    /// (name, shape of the dummy call)
    pub inputs: Vec<(String, Vec<usize>)>,
    pub outputs: Vec<(String, Vec<usize>)>,
    pub ms_per_call: Option<f64>,
    /// Why the model failed its check; None when it passed.
    pub error: Option<String>,
}

/// Deterministic pseudo-random numbers (splitmix64) so that Rust and Python see equal inputs.
struct Mix(u64);
impl Mix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Plausible inputs for every input of `model`, symbolic axes from `sizes` (N, B, L, T, K).
pub fn dummy_inputs(model: &Model, sizes: &[(&str, usize)], seed: u64) -> Result<Vec<(String, Tensor)>> {
    let mut rng = Mix(seed);
    // A recurrent model's state width `S` is its own (its `vln.state_size`), not a free axis.
    let state = model.meta("vln.state_size").and_then(|v| v.parse::<usize>().ok());
    let size = |s: &str| sizes.iter().find(|(k, _)| *k == s).map(|(_, v)| *v).or(if s == "S" { state } else { None }).unwrap_or(2);
    let mut out = Vec::new();
    for d in &model.inputs {
        let spec = model.contract.input(&d.name).ok_or_else(|| ModelError::Invalid(d.name.clone()))?;
        let shape: Vec<usize> = spec
            .dims
            .iter()
            .map(|x| match x {
                Dim::Fixed(n) => *n,
                Dim::Sym(s) => size(s),
            })
            .collect();
        let n: usize = shape.iter().product();
        let rows = shape.first().copied().unwrap_or(1).max(1);
        let per = n / rows;
        let name = spec.name;
        let t = match spec.dtype {
            DType::F32 => {
                let (lo, hi) = match name {
                    "rgb" if shape.len() == 4 => (-1.8, 2.1),
                    "depth" if shape.len() == 4 => (0.0, 1.0),
                    "gmap_pair_dists" => (0.0, 0.5),
                    _ => (-1.0, 1.0),
                };
                Tensor::f32(shape, (0..n).map(|_| lo + (hi - lo) * rng.unit()).collect())?
            }
            DType::I64 => {
                let v: Vec<i64> = (0..n)
                    .map(|i| {
                        let (b, j) = (i / per.max(1), i % per.max(1));
                        match name {
                            "input_ids" => 5 + (rng.next() % 95) as i64,
                            // later rows have a padded tail
                            "attention_mask" | "txt_masks" | "gmap_masks" => i64::from(j + b < per),
                            "gmap_visited_masks" => i64::from(j % 2 == 1),
                            "nav_types" => (j % 3) as i64,
                            "gmap_step_ids" => j as i64,
                            "lengths" => (size("L") - b.min(size("L") - 1)) as i64,
                            _ => (rng.next() % 2) as i64,
                        }
                    })
                    .collect();
                Tensor::i64(shape, v)?
            }
        };
        out.push((name.to_string(), t));
    }
    Ok(out)
}

fn as_refs(v: &[(String, Tensor)]) -> Vec<(&str, &Tensor)> {
    v.iter().map(|(n, t)| (n.as_str(), t)).collect()
}

/// Load, check, run and time one model.
/// `known`: the contracts a file may declare (`agents::registry::contracts()`).
pub fn check_model(rt: &Runtime, path: &Path, known: &[&'static Contract], min_secs: f64) -> ModelReport {
    let mut r = ModelReport {
        file: path.into(),
        contract: String::new(),
        variant: String::new(),
        size: String::new(),
        parameters: None,
        inputs: Vec::new(),
        outputs: Vec::new(),
        ms_per_call: None,
        error: None,
    };
    let res = (|| -> Result<()> {
        let m = Model::load_declared(rt, path, known)?;
        r.contract = m.contract.name.into();
        r.variant = m.meta("vln.variant").unwrap_or("").into();
        r.size = m.meta("vln.size").unwrap_or("").into();
        r.parameters = m.parameters();
        let inputs = dummy_inputs(&m, &DUMMY_SIZES, 7)?;
        r.inputs = inputs.iter().map(|(n, t)| (n.clone(), t.shape.clone())).collect();
        let refs = as_refs(&inputs);
        let outs = m.run(&refs)?;
        r.outputs = outs.iter().map(|(n, t)| (n.clone(), t.shape.clone())).collect();
        let t0 = Instant::now();
        let mut calls = 0u32;
        while calls < 2 || (t0.elapsed().as_secs_f64() < min_secs && calls < 50) {
            m.run(&refs)?;
            calls += 1;
        }
        r.ms_per_call = Some(t0.elapsed().as_secs_f64() * 1e3 / calls as f64);
        if matches!(m.contract.name, "text_encoder" | "clip_text") {
            check_text_call(&m)?;
        }
        Ok(())
    })();
    if let Err(e) = res {
        r.error = Some(e.to_string());
    }
    r
}

/// A sentence in the synthetic world's words, which every shipped tokenizer covers.
pub const SAMPLE_INSTRUCTION: &str = "Walk past the red sofa, turn left into the kitchen and stop next to the table.";

/// A text model's real call: its own tokenizer on [`SAMPLE_INSTRUCTION`], then the model on
/// those ids. A tokenizer that is missing, unreadable, turns the sentence into unknown tokens
/// only, or yields ids the model cannot embed fails here.
pub fn check_text_call(m: &Model) -> Result<()> {
    use super::tokenize::{TextTokenizer, CLIP_CONTEXT, R2R_MAX_TOKENS};
    let max_len = if m.contract.name == "clip_text" { CLIP_CONTEXT } else { R2R_MAX_TOKENS };
    let tok = TextTokenizer::for_model(&m.path, m.contract.name, max_len)?;
    let tokens = tok.tokens(SAMPLE_INSTRUCTION)?;
    let unknown = |t: &str| matches!(t, "[UNK]" | "<unk>" | "<|endoftext|>" | "<|startoftext|>" | "[CLS]" | "[SEP]" | "<s>" | "</s>");
    if tokens.iter().all(|t| unknown(t)) {
        return Err(ModelError::Tokenizer { path: tok.path.clone(), reason: format!("turns {SAMPLE_INSTRUCTION:?} into special or unknown tokens only ({tokens:?}): not this model's vocabulary") });
    }
    let (ids, mask) = tok.encode_batch(&[SAMPLE_INSTRUCTION])?;
    let inputs: Vec<(&str, &Tensor)> = if m.has_input("attention_mask") { vec![("input_ids", &ids), ("attention_mask", &mask)] } else { vec![("input_ids", &ids)] };
    m.run(&inputs).map(|_| ())
}

/// Check every `*.onnx` in `dir` (sorted). A model that fails is reported with its error; the
/// call itself fails only when the folder or ONNX Runtime cannot be used at all.
pub fn check_dir(dir: &Path, opts: &RuntimeOptions, known: &[&'static Contract]) -> Result<Vec<ModelReport>> {
    let rt = Runtime::new(RuntimeOptions { workers: 1, ..opts.clone() })?;
    let rd = std::fs::read_dir(dir).map_err(|e| ModelError::Io { path: dir.into(), source: e })?;
    let mut files: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    files.sort();
    Ok(files.iter().map(|p| check_model(&rt, p, known, 0.2)).collect())
}

fn shapes(v: &[(String, Vec<usize>)]) -> String {
    v.iter()
        .map(|(n, s)| format!("{n}{}", format!("{s:?}").replace(' ', "")))
        .collect::<Vec<_>>()
        .join(" ")
}

fn human(n: u64) -> String {
    match n {
        n if n >= 1_000_000 => format!("{:.1}M", n as f64 / 1e6),
        n if n >= 1_000 => format!("{:.1}k", n as f64 / 1e3),
        n => n.to_string(),
    }
}

/// The `vln models check` table (Markdown).
pub fn render_table(reports: &[ModelReport]) -> String {
    let mut s = String::from("| model | contract | variant | size | parameters | inputs | outputs | ms/call | status |\n");
    s.push_str("|---|---|---|---|---:|---|---|---:|---|\n");
    for r in reports {
        let name = r.file.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.contract,
            r.variant,
            r.size,
            r.parameters.map(human).unwrap_or_else(|| "?".into()),
            shapes(&r.inputs),
            shapes(&r.outputs),
            r.ms_per_call.map(|m| format!("{m:.2}")).unwrap_or_else(|| "-".into()),
            r.error.as_deref().map(|e| format!("FAIL: {}", e.replace('|', "/"))).unwrap_or_else(|| "ok".into()),
        ));
    }
    s
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    pub model: String,
    pub batch: usize,
    pub threads: usize,
    pub ms_per_call: f64,
    pub ms_per_view: f64,
}

/// Milliseconds per view of image/depth encoders at the given batch sizes: `iters` timed calls
/// after one warm-up, one session with `opts.threads` intra-op threads.
pub fn bench_encoders(models: &[PathBuf], opts: &RuntimeOptions, known: &[&'static Contract], batches: &[usize], iters: usize) -> Result<Vec<BenchRow>> {
    let rt = Runtime::new(RuntimeOptions { workers: 1, ..opts.clone() })?;
    let mut rows = Vec::new();
    for p in models {
        let m = Model::load_declared(&rt, p, known)?;
        for &b in batches {
            let sizes = [("N", b), ("B", b)];
            let inputs = dummy_inputs(&m, &sizes, 11)?;
            let refs = as_refs(&inputs);
            m.run(&refs)?;
            let t0 = Instant::now();
            for _ in 0..iters.max(1) {
                m.run(&refs)?;
            }
            let ms = t0.elapsed().as_secs_f64() * 1e3 / iters.max(1) as f64;
            rows.push(BenchRow {
                model: p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                batch: b,
                threads: rt.opts.intra_threads(),
                ms_per_call: ms,
                ms_per_view: ms / b as f64,
            });
        }
    }
    Ok(rows)
}

/// Symbol sizes of one call (for callers that want them, e.g. the bench table).
pub fn bindings_of(model: &Model, inputs: &[(String, Tensor)]) -> Bindings {
    let mut b = Bindings::new();
    for (n, t) in inputs {
        if let Some(spec) = model.contract.input(n) {
            let _ = super::contract::check_value(&model.path, spec, t, &mut b);
        }
    }
    b
}

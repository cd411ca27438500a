//! A loaded ONNX module: checked against its contract once, then called from any thread.
//!
//! `Session::run` needs `&mut`, so a model keeps one session per worker (built on a worker's
//! first call, sharing prepacked weights) and a rayon worker always uses its own; other threads
//! share session 0 behind its lock.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::builder::PrepackedWeights;
use ort::session::{Session, SessionInputValue};
use ort::value::{TensorElementType, TensorRef, ValueType};

use super::contract::{self, check_value, Bindings, Contract, DType, DeclaredTensor};
use super::error::{ModelError, Result};
use super::runtime::{Device, Runtime};
use super::tensor::{Tensor, TensorData};

pub struct Model {
    pub path: PathBuf,
    pub contract: &'static Contract,
    /// Custom metadata written by build_models.py / export_checkpoints.py (`vln.*` keys).
    pub metadata: Vec<(String, String)>,
    pub inputs: Vec<DeclaredTensor>,
    pub outputs: Vec<DeclaredTensor>,
    runtime: Runtime,
    prepacked: PrepackedWeights,
    sessions: Vec<OnceLock<Mutex<Session>>>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model").field("path", &self.path).field("contract", &self.contract.name).finish()
    }
}

fn declared(outlets: &[ort::value::Outlet]) -> Vec<DeclaredTensor> {
    outlets
        .iter()
        .map(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => DeclaredTensor {
                name: o.name().to_string(),
                dtype: match ty {
                    TensorElementType::Float32 => Some(DType::F32),
                    TensorElementType::Int64 => Some(DType::I64),
                    _ => None,
                },
                type_name: format!("{ty}"),
                dims: shape.iter().map(|&d| if d < 0 { None } else { Some(d as usize) }).collect(),
            },
            other => DeclaredTensor {
                name: o.name().to_string(),
                dtype: None,
                type_name: format!("{other}"),
                dims: Vec::new(),
            },
        })
        .collect()
}

impl Model {
    /// Load `path` as `contract` (the module a pipeline asks for), and check it.
    pub fn load(runtime: &Runtime, path: &Path, contract: &'static Contract) -> Result<Model> {
        Self::load_checked(runtime, path, Some(contract), &[])
    }

    /// Load `path` as the contract its metadata (`vln.contract`) or else its file stem names,
    /// among `known` (what `vln models check` does for a file no pipeline asked for).
    pub fn load_declared(runtime: &Runtime, path: &Path, known: &[&'static Contract]) -> Result<Model> {
        Self::load_checked(runtime, path, None, known)
    }

    fn load_checked(runtime: &Runtime, path: &Path, contract: Option<&'static Contract>, known: &[&'static Contract]) -> Result<Model> {
        if !path.is_file() {
            return Err(ModelError::Io {
                path: path.into(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "model file not found"),
            });
        }
        let prepacked = PrepackedWeights::new();
        let first = build_session(runtime, path, &prepacked)?;
        let mut metadata = Vec::new();
        if let Ok(meta) = first.metadata() {
            for k in meta.custom_keys().unwrap_or_default() {
                if let Some(v) = meta.custom(&k) {
                    metadata.push((k, v));
                }
            }
        }
        metadata.sort();
        let declared_contract = metadata.iter().find(|(k, _)| k == "vln.contract").map(|(_, v)| v.clone());
        let contract = match contract {
            Some(c) => {
                // A waypoint predictor saved as planner.onnx must not pass for a planner.
                if let Some(d) = declared_contract.filter(|d| d != c.name) {
                    return Err(ModelError::WrongModel { model: path.into(), declared: d, expected: c.name.into() });
                }
                c
            }
            None => {
                let name = metadata
                    .iter()
                    .find(|(k, _)| k == "vln.contract")
                    .map(|(_, v)| v.clone())
                    .unwrap_or_else(|| path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default());
                known.iter().copied().find(|c| c.name == name).ok_or_else(|| ModelError::UnknownContract {
                    model: path.into(),
                    name,
                    known: known.iter().map(|c| c.name).collect::<Vec<_>>().join(", "),
                })?
            }
        };
        let inputs = declared(first.inputs());
        let outputs = declared(first.outputs());
        contract.check_declared(path, &inputs, &outputs)?;
        let workers = runtime.opts.workers.max(1);
        let sessions: Vec<OnceLock<Mutex<Session>>> = (0..workers).map(|_| OnceLock::new()).collect();
        let _ = sessions[0].set(Mutex::new(first));
        Ok(Model { path: path.into(), contract, metadata, inputs, outputs, runtime: runtime.clone(), prepacked, sessions })
    }

    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// Whether the model has this (possibly optional) input.
    pub fn has_input(&self, name: &str) -> bool {
        self.inputs.iter().any(|d| d.name == name)
    }

    pub fn parameters(&self) -> Option<u64> {
        self.meta("vln.parameters").and_then(|s| s.parse().ok())
    }

    fn session(&self) -> Result<&Mutex<Session>> {
        let i = rayon::current_thread_index().unwrap_or(0) % self.sessions.len();
        if let Some(s) = self.sessions[i].get() {
            return Ok(s);
        }
        let s = build_session(&self.runtime, &self.path, &self.prepacked)?;
        // a racing builder on the same worker index cannot happen (one thread per index)
        let _ = self.sessions[i].set(Mutex::new(s));
        self.sessions[i].get().ok_or_else(|| ModelError::Invalid("session slot empty".into()))
    }

    /// Run with named inputs (every input the model declares); outputs in contract order.
    /// Shapes are checked against the contract, and a NaN in any output is an error.
    pub fn run(&self, inputs: &[(&str, &Tensor)]) -> Result<Vec<(String, Tensor)>> {
        let mut bind = Bindings::new();
        for d in &self.inputs {
            let spec = self.contract.input(&d.name).ok_or_else(|| ModelError::Invalid(d.name.clone()))?;
            let Some((_, v)) = inputs.iter().find(|(n, _)| *n == d.name) else {
                return Err(ModelError::Contract {
                    model: self.path.clone(),
                    tensor: d.name.clone(),
                    expected: format!("an input value {}", contract::fmt_dims(spec.dims)),
                    actual: "none given".into(),
                });
            };
            check_value(&self.path, spec, v, &mut bind)?;
        }
        for (n, _) in inputs {
            if !self.has_input(n) {
                return Err(ModelError::ExtraTensor {
                    model: self.path.clone(),
                    contract: self.contract.name.into(),
                    kind: "input",
                    tensor: n.to_string(),
                });
            }
        }
        let run_err = |e: ort::Error| ModelError::Run { model: self.path.clone(), reason: e.to_string() };
        let mut values: Vec<(String, SessionInputValue<'_>)> = Vec::with_capacity(inputs.len());
        for (n, v) in inputs {
            let shape: Vec<i64> = v.shape.iter().map(|&d| d as i64).collect();
            let val: SessionInputValue<'_> = match &v.data {
                TensorData::F32(d) => TensorRef::from_array_view((shape, d.as_slice())).map_err(run_err)?.into(),
                TensorData::I64(d) => TensorRef::from_array_view((shape, d.as_slice())).map_err(run_err)?.into(),
            };
            values.push((n.to_string(), val));
        }
        let lock = self.session()?;
        let mut session = lock.lock().unwrap_or_else(|e| e.into_inner());
        let outs = session.run(values).map_err(run_err)?;
        let mut result = Vec::with_capacity(self.contract.outputs.len());
        for spec in self.contract.outputs {
            let v = outs.get(spec.name).ok_or_else(|| ModelError::MissingTensor {
                model: self.path.clone(),
                contract: self.contract.name.into(),
                kind: "output",
                tensor: spec.name.into(),
                available: outs.keys().collect::<Vec<_>>().join(", "),
            })?;
            let t = match spec.dtype {
                DType::F32 => {
                    let (shape, data) = v.try_extract_tensor::<f32>().map_err(run_err)?;
                    let masked = self.masked_positions(spec.name, inputs);
                    let allowed = |i: usize, x: f32| x.is_finite() || (x == f32::NEG_INFINITY && masked.as_ref().is_some_and(|m| m.get(i).copied().unwrap_or(false)));
                    if let Some(i) = data.iter().enumerate().position(|(i, &x)| !allowed(i, x)) {
                        return Err(ModelError::NonFinite { model: self.path.clone(), tensor: spec.name.into(), index: i, value: data[i], masked_ok: masked.is_some() });
                    }
                    Tensor::f32(shape.iter().map(|&d| d as usize).collect(), data.to_vec())?
                }
                DType::I64 => {
                    let (shape, data) = v.try_extract_tensor::<i64>().map_err(run_err)?;
                    Tensor::i64(shape.iter().map(|&d| d as usize).collect(), data.to_vec())?
                }
            };
            check_value(&self.path, spec, &t, &mut bind)?;
            result.push((spec.name.to_string(), t));
        }
        Ok(result)
    }

    /// For a planner's `logits`: per (b, n), whether the node is padding or visited (where
    /// -inf is the contract's mask value). None for every other output.
    fn masked_positions(&self, output: &str, inputs: &[(&str, &Tensor)]) -> Option<Vec<bool>> {
        if !(self.contract.masked_logits && output == "logits") {
            return None;
        }
        let get = |n: &str| inputs.iter().find(|(k, _)| *k == n).and_then(|(_, t)| t.as_i64());
        let (masks, visited) = (get("gmap_masks")?, get("gmap_visited_masks")?);
        Some(masks.iter().zip(visited).map(|(&m, &v)| m == 0 || v == 1).collect())
    }

    /// `run`, returning the one output named `name`.
    pub fn run_one(&self, inputs: &[(&str, &Tensor)], name: &str) -> Result<Tensor> {
        self.run(inputs)?
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| ModelError::Invalid(format!("{}: no output `{name}`", self.path.display())))
    }
}

fn build_session(rt: &Runtime, path: &Path, prepacked: &PrepackedWeights) -> Result<Session> {
    let load_err = |e: String| ModelError::Load { model: path.into(), reason: e };
    let mut b = Session::builder(&rt.env)
        .map_err(|e| load_err(e.to_string()))?
        .with_intra_threads(rt.opts.intra_threads())
        .map_err(|e| load_err(e.to_string()))?
        .with_inter_threads(1)
        .map_err(|e| load_err(e.to_string()))?
        // spinning threads would steal the cores other workers need
        .with_config_entry("session.intra_op.allow_spinning", "0")
        .map_err(|e| load_err(e.to_string()))?
        .with_prepacked_weights(prepacked)
        .map_err(|e| load_err(e.to_string()))?;
    if rt.opts.device != Device::Cuda {
        return b.commit_from_file(path).map_err(|e| load_err(e.to_string()));
    }
    let cuda_err = |source: ort::Error| ModelError::CudaSession { model: path.into(), library: rt.library.clone(), source };
    // error_on_failure: without it ort logs the failure and the session runs on the CPU, so a
    // "GPU" run would report CPU results and speeds. Registering loads the provider library
    // (a missing libcudart / libcublas / libcuda.so.1 fails here).
    b = b.with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()]).map_err(|e| cuda_err(e.into()))?;
    // the provider itself (device, driver, cuDNN) starts when the session is created; a CUDA
    // failure there is the device's, anything else is the model's as on the CPU
    b.commit_from_file(path).map_err(|e| if e.message().contains("CUDA") || e.message().contains("cuda") { cuda_err(e) } else { load_err(e.to_string()) })
}

//! Errors of the ONNX layer. Every message names the model file (and tensor) it is about.

use std::path::PathBuf;

/// How to get the ONNX Runtime library this crate was built against.
pub const INSTALL_HINT: &str = "install it with `bash scripts/setup.sh` (the onnxruntime==1.31.1 PyPI wheel \
     carries libonnxruntime.so into .venv), or point `runtime.library` in the config or ORT_DYLIB_PATH at a \
     libonnxruntime.so of version 1.31 or newer";

/// How to get the GPU library (`device = "cuda"`).
pub const GPU_INSTALL_HINT: &str = "install the onnxruntime-gpu==1.31.1 wheel and the CUDA 13 / cuDNN 9 wheels it \
     needs into .venv-gpu with `bash scripts/setup.sh --gpu` (device = \"cuda\" loads it from there when \
     `runtime.library` and ORT_DYLIB_PATH are unset), or point `runtime.library` at \
     .venv-gpu/lib/python3*/site-packages/onnxruntime/capi; or use device = \"cpu\"";

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("ONNX Runtime library not found (looked at: {}); {INSTALL_HINT}", fmt_paths(.tried))]
    RuntimeMissing { tried: Vec<PathBuf> },

    #[error("could not load ONNX Runtime from {}: {reason}; {INSTALL_HINT}", .path.display())]
    RuntimeLoad { path: PathBuf, reason: String },

    #[error("ONNX Runtime is already loaded from {} in this process; cannot switch to {}", .loaded.display(), .requested.display())]
    RuntimeConflict { loaded: PathBuf, requested: PathBuf },

    #[error("device = \"cuda\": no onnxruntime-gpu library found (looked at: {}); {GPU_INSTALL_HINT}", fmt_paths(.tried))]
    GpuRuntimeMissing { tried: Vec<PathBuf> },

    /// The CPU wheel's library (or any build without CUDA) cannot honour device = "cuda".
    #[error("device = \"cuda\": the ONNX Runtime library at {} has no CUDA execution provider (it is a CPU-only build, such as the onnxruntime wheel in .venv); {GPU_INSTALL_HINT}", .library.display())]
    NoCudaProvider { library: PathBuf },

    #[error("device = \"cuda\": cannot ask the ONNX Runtime library at {} for its execution providers", .library.display())]
    CudaUnavailable { library: PathBuf, #[source] source: ort::Error },

    #[error("device = \"cuda\": cannot load the CUDA / cuDNN libraries of the GPU wheel's venv from {}: {reason}; reinstall them with `bash scripts/setup.sh --gpu`", .dir.display())]
    CudaLibraries { dir: PathBuf, reason: String },

    /// The GPU library is there, but its CUDA provider could not start: ORT's error (the source)
    /// names what is missing (libcudart / libcublas / libcudnn, the driver's libcuda.so.1, a GPU).
    #[error("{}: device = \"cuda\": ONNX Runtime's CUDA execution provider failed to start (library {}); it needs an NVIDIA GPU and driver (libcuda.so.1) and the CUDA 13 / cuDNN 9 libraries that `bash scripts/setup.sh --gpu` installs; use device = \"cpu\" on a machine without them", .model.display(), .library.display())]
    CudaSession { model: PathBuf, library: PathBuf, #[source] source: ort::Error },

    #[error("{}: cannot load model: {reason}", .model.display())]
    Load { model: PathBuf, reason: String },

    #[error("{}: no contract named `{name}` (known: {known})", .model.display())]
    UnknownContract { model: PathBuf, name: String, known: String },

    #[error("{}: contract `{contract}` needs {kind} `{tensor}`, the model has none (its {kind}s: {available})", .model.display())]
    MissingTensor { model: PathBuf, contract: String, kind: &'static str, tensor: String, available: String },

    #[error("{}: {kind} `{tensor}` is not part of contract `{contract}`", .model.display())]
    ExtraTensor { model: PathBuf, contract: String, kind: &'static str, tensor: String },

    #[error("{}: tensor `{tensor}`: expected {expected}, got {actual}", .model.display())]
    Contract { model: PathBuf, tensor: String, expected: String, actual: String },

    #[error("{}: output `{tensor}` is {value} at flat index {index}{}; a model must give finite outputs", .model.display(), if *.masked_ok { " (only padded or visited nodes may be -inf)" } else { "" })]
    NonFinite { model: PathBuf, tensor: String, index: usize, value: f32, masked_ok: bool },

    #[error("{}: the file's metadata says it is a `{declared}` model (vln.contract), but it is loaded as `{expected}`", .model.display())]
    WrongModel { model: PathBuf, declared: String, expected: String },

    #[error("{}: inference failed: {reason}", .model.display())]
    Run { model: PathBuf, reason: String },

    #[error("{}: tokenizer: {reason}", .path.display())]
    Tokenizer { path: PathBuf, reason: String },

    #[error("{}: {source}", .path.display())]
    Io { path: PathBuf, source: std::io::Error },

    /// A cross-episode batched encoder call failed; every episode in it gets this error.
    #[error("{}: the batched encoder call ({views} views of {requests} planning steps) failed", .model.display())]
    Batch { model: PathBuf, views: usize, requests: usize, #[source] source: std::sync::Arc<ModelError> },

    #[error("{0}")]
    Invalid(String),
}

fn fmt_paths(p: &[PathBuf]) -> String {
    if p.is_empty() {
        return "nothing".into();
    }
    p.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
}

pub type Result<T, E = ModelError> = std::result::Result<T, E>;

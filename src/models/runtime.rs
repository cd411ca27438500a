//! Loading ONNX Runtime (`ort` with `load-dynamic`) and sizing its threads.
//!
//! The library is the one the onnxruntime PyPI wheel carries. It is looked up in this order:
//! an explicit path (config `runtime.library`), `ORT_DYLIB_PATH`, then the project's `.venv`
//! (`.venv-gpu`, the onnxruntime-gpu wheel of `scripts/setup.sh --gpu`, for `device = "cuda"`).
//! ONNX Runtime allows one environment per process, so the first successful load wins and is
//! shared by every `Runtime`.
//!
//! `device = "cuda"` registers ONNX Runtime's CUDA execution provider on every session with
//! error-on-failure: a run asked to use the GPU never quietly runs on the CPU.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::environment::Environment;

use super::error::{ModelError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    #[default]
    Cpu,
    Cuda,
}

impl Device {
    pub fn name(self) -> &'static str {
        match self {
            Device::Cpu => "cpu",
            Device::Cuda => "cuda",
        }
    }

    /// The config's spelling (`[runtime] device`); None for anything else.
    pub fn parse(s: &str) -> Option<Device> {
        match s {
            "cpu" => Some(Device::Cpu),
            "cuda" => Some(Device::Cuda),
            _ => None,
        }
    }

    /// ONNX Runtime's name of the execution provider sessions on this device register.
    pub fn execution_provider(self) -> &'static str {
        match self {
            Device::Cpu => "CPUExecutionProvider",
            Device::Cuda => "CUDAExecutionProvider",
        }
    }

    /// The venv whose wheel the implicit lookup loads: the CPU wheel has no CUDA provider.
    pub fn venv(self) -> &'static str {
        match self {
            Device::Cpu => ".venv",
            Device::Cuda => ".venv-gpu",
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RuntimeOptions {
    /// libonnxruntime.so (or a folder holding it); None: ORT_DYLIB_PATH, then the project's
    /// `.venv` (`.venv-gpu` for `Device::Cuda`).
    pub library: Option<PathBuf>,
    /// Total CPU threads for inference, all workers together.
    pub threads: usize,
    /// Rayon workers that call models concurrently (one session per worker and model).
    pub workers: usize,
    pub device: Device,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions { library: None, threads: default_threads(), workers: 1, device: Device::Cpu }
    }
}

pub fn default_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

impl RuntimeOptions {
    pub fn with_threads(threads: usize, workers: usize) -> Self {
        RuntimeOptions { threads, workers, ..Default::default() }
    }

    /// Intra-op threads per session so that workers x intra <= threads (at least 1).
    pub fn intra_threads(&self) -> usize {
        (self.threads.max(1) / self.workers.max(1)).max(1)
    }
}

struct Loaded {
    path: PathBuf,
    env: Environment,
}

static LOADED: Mutex<Option<Loaded>> = Mutex::new(None);

/// Handle to the process's ONNX Runtime with this caller's thread sizing.
#[derive(Clone)]
pub struct Runtime {
    pub(crate) env: Environment,
    pub library: PathBuf,
    pub opts: RuntimeOptions,
}

impl std::fmt::Debug for Runtime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runtime").field("library", &self.library).field("opts", &self.opts).finish()
    }
}

impl Runtime {
    pub fn new(opts: RuntimeOptions) -> Result<Runtime> {
        let path = locate_library_for(opts.library.as_deref(), opts.device)?;
        let canon = path.canonicalize().unwrap_or_else(|_| path.clone());
        let mut g = LOADED.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(l) = g.as_ref() {
            // an explicit different library cannot replace the loaded one; an implicit lookup reuses it
            if opts.library.is_some() && l.path != canon {
                return Err(ModelError::RuntimeConflict { loaded: l.path.clone(), requested: canon });
            }
        } else {
            let builder = ort::init_from(&canon)
                .map_err(|e| ModelError::RuntimeLoad { path: canon.clone(), reason: e.to_string() })?;
            let env = builder
                .with_name("vln")
                .with_telemetry(false)
                .build()
                .map_err(|e| ModelError::RuntimeLoad { path: canon.clone(), reason: e.to_string() })?;
            *g = Some(Loaded { path: canon.clone(), env });
        }
        let l = g.as_ref().ok_or_else(|| ModelError::Invalid("ONNX Runtime state lost".into()))?;
        if opts.device == Device::Cuda {
            check_cuda_library(&l.path)?;
        }
        Ok(Runtime { env: l.env.clone(), library: l.path.clone(), opts })
    }

    /// The same runtime with other thread sizing (sessions are sized when a model is loaded).
    pub fn with_threads(&self, threads: usize, workers: usize) -> Runtime {
        let mut r = self.clone();
        r.opts.threads = threads;
        r.opts.workers = workers;
        r
    }
}

/// Whether the loaded library can run the CUDA provider at all (the CPU wheel cannot), and the
/// CUDA and cuDNN libraries of the onnxruntime-gpu wheel's venv loaded so that it finds them.
fn check_cuda_library(library: &Path) -> Result<()> {
    use ort::ep::ExecutionProvider as _;
    // GetAvailableProviders lists the providers the library was built with, GPU or not
    let built_with = ort::ep::CUDA::is_available().map_err(|source| ModelError::CudaUnavailable { library: library.into(), source })?;
    if !built_with {
        return Err(ModelError::NoCudaProvider { library: library.into() });
    }
    preload_venv_cuda(library)
}

/// The pip CUDA libraries beside the wheel (`site-packages/nvidia/{cu13,cudnn}/lib`): the
/// provider library has no rpath to them, so without this only a system-wide CUDA 13 and
/// cuDNN 9 would do. A library outside a venv is left to the system loader.
fn preload_venv_cuda(library: &Path) -> Result<()> {
    static DONE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    let Some(site) = library.parent().and_then(Path::parent).and_then(Path::parent) else { return Ok(()) };
    let (cuda, cudnn) = (site.join("nvidia/cu13/lib"), site.join("nvidia/cudnn/lib"));
    if !cuda.is_dir() {
        return Ok(());
    }
    let r = DONE.get_or_init(|| {
        ort::ep::cuda::preload_dylibs(Some(&cuda), cudnn.is_dir().then_some(cudnn.as_path())).map_err(|e| e.to_string())
    });
    r.clone().map_err(|reason| ModelError::CudaLibraries { dir: site.join("nvidia"), reason })
}

/// The library file inside a folder: the highest `libonnxruntime.so.X.Y.Z`, else `libonnxruntime.so`.
fn library_in_dir(dir: &Path) -> Option<PathBuf> {
    let mut best: Option<(Vec<u32>, PathBuf)> = None;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("libonnxruntime.so") else { continue };
        let ver: Vec<u32> = rest.trim_start_matches('.').split('.').filter_map(|s| s.parse().ok()).collect();
        if !rest.is_empty() && ver.is_empty() {
            continue;
        }
        if best.as_ref().is_none_or(|(v, _)| ver > *v) {
            best = Some((ver, e.path()));
        }
    }
    best.map(|(_, p)| p)
}

/// `<venv>/lib/python3*/site-packages/onnxruntime/capi` under `root`.
fn venv_capi_dirs(root: &Path, venv: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let lib = root.join(venv).join("lib");
    if let Ok(rd) = std::fs::read_dir(&lib) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with("python") {
                out.push(e.path().join("site-packages/onnxruntime/capi"));
            }
        }
    }
    out.sort();
    out
}

/// Where the CPU library is, following the documented order; an error lists what was tried.
pub fn locate_library(explicit: Option<&Path>) -> Result<PathBuf> {
    locate_library_for(explicit, Device::Cpu)
}

/// Where the library for `device` is: as [`locate_library`], with `.venv-gpu` in place of
/// `.venv` for CUDA (an explicit path or ORT_DYLIB_PATH is used as given, for either).
pub fn locate_library_for(explicit: Option<&Path>, device: Device) -> Result<PathBuf> {
    let missing = |tried: Vec<PathBuf>| match device {
        Device::Cpu => ModelError::RuntimeMissing { tried },
        Device::Cuda => ModelError::GpuRuntimeMissing { tried },
    };
    let mut tried = Vec::new();
    let consider = |p: PathBuf, tried: &mut Vec<PathBuf>| -> Option<PathBuf> {
        if p.is_dir() {
            if let Some(f) = library_in_dir(&p) {
                return Some(f);
            }
        } else if p.is_file() {
            return Some(p);
        }
        tried.push(p);
        None
    };
    if let Some(p) = explicit {
        // an explicit choice never falls back to another library
        return consider(p.to_path_buf(), &mut tried).ok_or_else(|| missing(tried));
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|s| !s.is_empty()) {
        return consider(PathBuf::from(p), &mut tried).ok_or_else(|| missing(tried));
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    roots.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    find_in_venvs(&roots, device.venv(), tried).map_err(missing)
}

/// The first `<root>/<venv>/.../onnxruntime/capi` library among `roots`, or what was tried.
fn find_in_venvs(roots: &[PathBuf], venv: &str, mut tried: Vec<PathBuf>) -> std::result::Result<PathBuf, Vec<PathBuf>> {
    for root in roots {
        if !root.join(venv).is_dir() {
            continue;
        }
        for dir in venv_capi_dirs(root, venv) {
            if let Some(f) = library_in_dir(&dir) {
                return Ok(f);
            }
            tried.push(dir);
        }
        if tried.is_empty() {
            tried.push(root.join(venv).join("lib/python3.*/site-packages/onnxruntime/capi"));
        }
    }
    if tried.is_empty() {
        tried.push(PathBuf::from(venv).join("lib/python3.*/site-packages/onnxruntime/capi"));
    }
    Err(tried)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intra_threads_never_oversubscribe() {
        for threads in 1..9 {
            for workers in 1..9 {
                let o = RuntimeOptions { threads, workers, ..Default::default() };
                let intra = o.intra_threads();
                assert!(intra >= 1);
                assert!(workers * intra <= threads.max(workers), "{threads} {workers} {intra}");
            }
        }
    }

    #[test]
    fn explicit_missing_library_is_a_clear_error() {
        let e = locate_library(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("bash scripts/setup.sh"), "{msg}");
        assert!(msg.contains("/nonexistent/libonnxruntime.so"), "{msg}");
    }

    #[test]
    fn picks_the_versioned_library_in_a_folder() {
        let d = std::env::temp_dir().join(format!("vln-ortdir-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for n in ["libonnxruntime.so.1.9.0", "libonnxruntime.so.1.31.1", "libonnxruntime_providers_shared.so"] {
            std::fs::write(d.join(n), b"").unwrap();
        }
        assert_eq!(library_in_dir(&d).unwrap().file_name().unwrap(), "libonnxruntime.so.1.31.1");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn cuda_looks_in_the_gpu_venv_only() {
        let root = std::env::temp_dir().join(format!("vln-ortvenv-{}", std::process::id()));
        let capi = |venv: &str| root.join(venv).join("lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(capi(".venv")).unwrap();
        std::fs::write(capi(".venv").join("libonnxruntime.so.1.31.1"), b"").unwrap();
        // only the CPU wheel: a CUDA lookup does not take it (it has no CUDA provider)
        let tried = find_in_venvs(std::slice::from_ref(&root), Device::Cuda.venv(), Vec::new()).unwrap_err();
        assert!(tried.iter().all(|p| p.to_string_lossy().contains(".venv-gpu/")), "{tried:?}");
        std::fs::create_dir_all(capi(".venv-gpu")).unwrap();
        std::fs::write(capi(".venv-gpu").join("libonnxruntime.so.1.31.1"), b"").unwrap();
        let got = find_in_venvs(std::slice::from_ref(&root), Device::Cuda.venv(), Vec::new()).unwrap();
        assert_eq!(got, capi(".venv-gpu").join("libonnxruntime.so.1.31.1"));
        let got = find_in_venvs(std::slice::from_ref(&root), Device::Cpu.venv(), Vec::new()).unwrap();
        assert_eq!(got, capi(".venv").join("libonnxruntime.so.1.31.1"));
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn a_missing_gpu_library_says_how_to_install_it() {
        let msg = locate_library_for(Some(Path::new("/nonexistent/capi")), Device::Cuda).unwrap_err().to_string();
        assert!(msg.contains("setup.sh --gpu") && msg.contains("/nonexistent/capi"), "{msg}");
        assert_eq!(Device::parse("cuda"), Some(Device::Cuda));
        assert_eq!(Device::parse("gpu"), None);
    }
}

//! A model folder: loads the files a pipeline asks for, each checked against the contract the
//! pipeline loads it as, and logs what it loaded for the run's record.

use super::contracts;
use super::panorama::{model_err, ViewEncoder, ViewInput};
use crate::agents::options::opt_err;
use crate::agents::{AgentError, BuildContext, ModelLog};
use crate::models::{Contract, Model, Runtime, RuntimeOptions, TextTokenizer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub struct ModelDir {
    pub dir: PathBuf,
    pub runtime: Runtime,
    log: ModelLog,
}

impl ModelDir {
    pub fn open(dir: &Path, ctx: &BuildContext) -> Result<Self, AgentError> {
        if !dir.is_dir() {
            return Err(opt_err("models", format!("{} is not a folder (build it with `.venv/bin/python scripts/build_models.py --size tiny|synthetic|reference`)", dir.display())));
        }
        let runtime = Runtime::new(RuntimeOptions { library: ctx.ort_library.clone(), threads: ctx.threads.max(1), workers: ctx.workers.max(1), device: ctx.device }).map_err(model_err)?;
        ctx.models.record_runtime(&runtime);
        Ok(ModelDir { dir: dir.to_path_buf(), runtime, log: ctx.models.clone() })
    }

    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.join(format!("{file}.onnx"))
    }

    /// `file`.onnx loaded as `contract` (errors name the model).
    pub fn load(&self, file: &str, contract: &'static Contract) -> Result<Arc<Model>, AgentError> {
        self.load_logged(file, contract).map(|(m, _)| m)
    }

    /// The model and its file's SHA-256 (as the run's record logs it).
    fn load_logged(&self, file: &str, contract: &'static Contract) -> Result<(Arc<Model>, String), AgentError> {
        let path = self.path(file);
        if !path.is_file() {
            return Err(opt_err("models", format!("{} not found", path.display())));
        }
        let model = Model::load(&self.runtime, &path, contract).map_err(model_err)?;
        let sha256 = self.log.record(&model);
        Ok((Arc::new(model), sha256))
    }

    /// A per-view encoder: `file`.onnx as `contract`, fed `input`.
    pub fn encoder(&self, file: &str, contract: &'static Contract, input: ViewInput) -> Result<Arc<ViewEncoder>, AgentError> {
        let (model, sha256) = self.load_logged(file, contract)?;
        let (input_name, output_name) = (contract.inputs[0].name, contract.outputs[0].name);
        Ok(Arc::new(ViewEncoder { name: file.to_string(), sha256, model, input, input_name, output_name }))
    }

    /// A text encoder and the tokenizer beside it.
    pub fn text(&self, file: &str, max_len: usize) -> Result<(Arc<Model>, Arc<TextTokenizer>), AgentError> {
        let m = self.load(file, &contracts::TEXT_ENCODER)?;
        let tok = TextTokenizer::for_model(&m.path, "text_encoder", max_len).map_err(model_err)?;
        Ok((m, Arc::new(tok)))
    }
}

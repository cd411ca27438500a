//! The ONNX inference layer: every learned module (CLIP, BERT, the depth ResNet, the waypoint
//! predictor, the planner, ...) is an ONNX file run through `ort`, checked against its contract
//! (`contract`), fed by Rust preprocessing and tokenisation, and cached per replayed view.
//!
//! docs/models.md describes the contracts, the model sets (`tiny`, `reference`, `synthetic`)
//! built by scripts/build_models.py and the export of real checkpoints.

pub mod batcher;
pub mod cache;
pub mod check;
pub mod contract;
pub mod error;
pub mod model;
pub mod preprocess;
pub mod runtime;
pub mod store;
pub mod tensor;
pub mod tokenize;

pub use batcher::{BatchOptions, BatcherStats, EncoderBatcher};
pub use cache::{CacheStats, Feature, FeatureCache, FeatureKey};
pub use check::{bench_encoders, check_dir, check_model, dummy_inputs, render_table, BenchRow, ModelReport};
pub use contract::{Contract, DType, Dim, TensorSpec};
pub use error::{ModelError, Result};
pub use model::Model;
pub use runtime::{locate_library, Device, Runtime, RuntimeOptions};
pub use store::{FeatureStore, Namespace, NamespaceInfo, StoreStats};
pub use tensor::{Tensor, TensorData};
pub use tokenize::{TextStyle, TextTokenizer};

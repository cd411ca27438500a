//! Safetensors shards of training data (docs/training.md): named tensors collected in memory,
//! written at once with the shard's metadata.

use safetensors::tensor::{Dtype, TensorView};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("{}: {source}", path.display())]
    Write { path: PathBuf, source: safetensors::SafeTensorError },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("tensor `{name}`: {len} values do not fill the shape {shape:?}")]
    Shape { name: String, len: usize, shape: Vec<usize> },
}

/// One tensor's little-endian bytes, dtype and shape.
struct Column {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

/// A shard being filled: columns by name plus string metadata.
#[derive(Default)]
pub struct Shard {
    columns: Vec<(String, Column)>,
    pub metadata: HashMap<String, String>,
}

/// Element types a shard column holds.
pub trait Element: Copy {
    const DTYPE: Dtype;
    fn put(self, out: &mut Vec<u8>);
}

macro_rules! element {
    ($t:ty, $d:expr) => {
        impl Element for $t {
            const DTYPE: Dtype = $d;
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    };
}
element!(u8, Dtype::U8);
element!(i8, Dtype::I8);
element!(u16, Dtype::U16);
element!(i16, Dtype::I16);
element!(i32, Dtype::I32);
element!(i64, Dtype::I64);
element!(f32, Dtype::F32);
element!(half::f16, Dtype::F16);

impl Shard {
    pub fn new(format: &str) -> Self {
        let mut s = Shard::default();
        s.metadata.insert("format".into(), format.into());
        s
    }

    /// Add a tensor of `shape` from row-major values.
    pub fn put<T: Element>(&mut self, name: &str, shape: &[usize], values: impl IntoIterator<Item = T>) -> Result<(), ShardError> {
        let mut bytes = Vec::new();
        let mut n = 0;
        for v in values {
            v.put(&mut bytes);
            n += 1;
        }
        if n != shape.iter().product::<usize>() {
            return Err(ShardError::Shape { name: name.into(), len: n, shape: shape.to_vec() });
        }
        self.columns.push((name.to_string(), Column { dtype: T::DTYPE, shape: shape.to_vec(), bytes }));
        Ok(())
    }

    /// f32 values stored as f16 (the training side reads them as float16).
    pub fn put_f16(&mut self, name: &str, shape: &[usize], values: impl IntoIterator<Item = f32>) -> Result<(), ShardError> {
        self.put(name, shape, values.into_iter().map(half::f16::from_f32))
    }

    pub fn meta_json(&mut self, key: &str, value: &impl serde::Serialize) {
        self.metadata.insert(key.into(), serde_json::to_string(value).unwrap_or_default());
    }

    /// Write atomically (a temporary file, then a rename).
    pub fn write(self, path: &Path) -> Result<(), ShardError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| ShardError::Io { path: dir.to_path_buf(), source })?;
        }
        let views: Vec<(String, TensorView<'_>)> = self
            .columns
            .iter()
            .map(|(n, c)| TensorView::new(c.dtype, c.shape.clone(), &c.bytes).map(|v| (n.clone(), v)))
            .collect::<Result<_, _>>()
            .map_err(|source| ShardError::Write { path: path.to_path_buf(), source })?;
        let tmp = path.with_extension("partial");
        safetensors::tensor::serialize_to_file(views, Some(self.metadata.clone()), &tmp).map_err(|source| ShardError::Write { path: path.to_path_buf(), source })?;
        std::fs::rename(&tmp, path).map_err(|source| ShardError::Io { path: path.to_path_buf(), source })
    }
}

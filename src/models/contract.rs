//! Module contracts: the names, dtypes and shapes of an ONNX module's inputs and outputs, and
//! the preprocessing it expects, with the checks of a model against one (docs/models.md is the
//! prose version of every contract).
//!
//! Symbolic axes (N, B, L, T, K) must be dynamic in the model; within one call every occurrence
//! of a symbol must have the same size.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use super::error::{ModelError, Result};
use super::tensor::Tensor;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    I64,
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DType::F32 => "float32",
            DType::I64 => "int64",
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    Fixed(usize),
    Sym(&'static str),
}

#[derive(Debug, Clone, Copy)]
pub struct TensorSpec {
    pub name: &'static str,
    pub dtype: DType,
    pub dims: &'static [Dim],
    /// An optional input may be absent from a model (an ablation variant that does not use it).
    pub optional: bool,
}

/// A module's contract. Each module that uses a contract declares it (the encoders in
/// `agents::perception`, each pipeline its own); `agents::registry` finds them by name.
#[derive(Debug, Clone, Copy)]
pub struct Contract {
    pub name: &'static str,
    pub inputs: &'static [TensorSpec],
    pub outputs: &'static [TensorSpec],
    pub preprocessing: &'static str,
    /// `logits` may hold -inf, and only where a node is padding (`gmap_masks` 0) or visited
    /// (`gmap_visited_masks` 1), as ETPNav's `masked_fill` makes them; every other output of
    /// every contract must be finite.
    pub masked_logits: bool,
    /// Symbols whose size is the model's own (a recurrent state width, an output resolution):
    /// a file may fix them; within one call they still bind one size.
    pub model_sizes: &'static [&'static str],
}

impl TensorSpec {
    /// A tensor every model of the contract has.
    pub const fn required(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
        TensorSpec { name, dtype, dims, optional: false }
    }

    /// An input an ablation variant may lack.
    pub const fn optional(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
        TensorSpec { name, dtype, dims, optional: true }
    }
}

pub fn fmt_dims(dims: &[Dim]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => n.to_string(),
            Dim::Sym(s) => s.to_string(),
        })
        .collect();
    format!("({})", parts.join(","))
}

/// A model's declared shape: None for a dynamic axis.
pub fn fmt_model_dims(dims: &[Option<usize>]) -> String {
    let parts: Vec<String> = dims.iter().map(|d| d.map_or("?".to_string(), |n| n.to_string())).collect();
    format!("({})", parts.join(","))
}

/// What a model declares for one tensor (from its ONNX graph).
#[derive(Debug, Clone)]
pub struct DeclaredTensor {
    pub name: String,
    /// None when the element type is none of those a contract uses.
    pub dtype: Option<DType>,
    pub type_name: String,
    pub dims: Vec<Option<usize>>,
}

impl Contract {
    pub fn input(&self, name: &str) -> Option<&TensorSpec> {
        self.inputs.iter().find(|s| s.name == name)
    }


    /// Check a model's declared inputs and outputs against the contract.
    pub fn check_declared(&self, model: &Path, inputs: &[DeclaredTensor], outputs: &[DeclaredTensor]) -> Result<()> {
        let avail = |v: &[DeclaredTensor]| v.iter().map(|t| t.name.as_str()).collect::<Vec<_>>().join(", ");
        for spec in self.inputs {
            match inputs.iter().find(|d| d.name == spec.name) {
                Some(d) => check_spec(model, spec, d, self.model_sizes)?,
                None if spec.optional => {}
                None => {
                    return Err(ModelError::MissingTensor {
                        model: model.into(),
                        contract: self.name.into(),
                        kind: "input",
                        tensor: spec.name.into(),
                        available: avail(inputs),
                    })
                }
            }
        }
        for d in inputs {
            if self.input(&d.name).is_none() {
                return Err(ModelError::ExtraTensor {
                    model: model.into(),
                    contract: self.name.into(),
                    kind: "input",
                    tensor: d.name.clone(),
                });
            }
        }
        for spec in self.outputs {
            match outputs.iter().find(|d| d.name == spec.name) {
                Some(d) => check_spec(model, spec, d, self.model_sizes)?,
                None => {
                    return Err(ModelError::MissingTensor {
                        model: model.into(),
                        contract: self.name.into(),
                        kind: "output",
                        tensor: spec.name.into(),
                        available: avail(outputs),
                    })
                }
            }
        }
        Ok(())
    }
}

/// `own`: the contract's model-sized symbols, which a file may declare fixed.
fn check_spec(model: &Path, spec: &TensorSpec, d: &DeclaredTensor, own: &[&str]) -> Result<()> {
    let err = |expected: String, actual: String| ModelError::Contract {
        model: model.into(),
        tensor: spec.name.into(),
        expected,
        actual,
    };
    if d.dtype != Some(spec.dtype) {
        return Err(err(format!("dtype {}", spec.dtype), format!("dtype {}", d.type_name)));
    }
    let shape_err = || err(format!("shape {}", fmt_dims(spec.dims)), format!("shape {}", fmt_model_dims(&d.dims)));
    if d.dims.len() != spec.dims.len() {
        return Err(shape_err());
    }
    for (want, got) in spec.dims.iter().zip(&d.dims) {
        match (want, got) {
            // a dynamic model axis where the contract fixes one is fine (checked again per call)
            (Dim::Fixed(_), None) => {}
            (Dim::Fixed(n), Some(m)) if n == m => {}
            (Dim::Sym(_), None) => {}
            (Dim::Sym(s), Some(_)) if own.contains(s) => {}
            _ => return Err(shape_err()),
        }
    }
    Ok(())
}

/// Sizes bound to the symbolic axes during one call.
pub type Bindings = BTreeMap<&'static str, usize>;

/// Check one tensor of a call against its spec, binding symbolic axes.
pub fn check_value(model: &Path, spec: &TensorSpec, v: &Tensor, bind: &mut Bindings) -> Result<()> {
    let err = |expected: String, actual: String| ModelError::Contract {
        model: model.into(),
        tensor: spec.name.into(),
        expected,
        actual,
    };
    if v.dtype() != spec.dtype {
        return Err(err(format!("dtype {}", spec.dtype), format!("dtype {}", v.dtype())));
    }
    let actual = format!("shape {:?}", v.shape);
    if v.shape.len() != spec.dims.len() {
        return Err(err(expected_bound(spec, bind), actual));
    }
    for (d, &n) in spec.dims.iter().zip(&v.shape) {
        match d {
            Dim::Fixed(m) if *m != n => return Err(err(expected_bound(spec, bind), actual)),
            Dim::Sym(s) => match bind.get(s).copied() {
                Some(m) if m != n => return Err(err(expected_bound(spec, bind), actual)),
                Some(_) => {}
                None => {
                    bind.insert(s, n);
                }
            },
            _ => {}
        }
    }
    Ok(())
}

fn expected_bound(spec: &TensorSpec, bind: &Bindings) -> String {
    let parts: Vec<String> = spec
        .dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => n.to_string(),
            Dim::Sym(s) => bind.get(s).map_or(s.to_string(), |n| format!("{s}={n}")),
        })
        .collect();
    format!("shape ({})", parts.join(","))
}

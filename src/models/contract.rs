//! Module contracts: the names, dtypes and shapes of every ONNX module's inputs and outputs, and
//! the preprocessing each expects (docs/models.md is the prose version of this table).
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

#[derive(Debug, Clone, Copy)]
pub struct Contract {
    pub name: &'static str,
    pub inputs: &'static [TensorSpec],
    pub outputs: &'static [TensorSpec],
    pub preprocessing: &'static str,
}

use Dim::{Fixed as F, Sym as S};

const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec { name, dtype, dims, optional: false }
}
const fn opt(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec { name, dtype, dims, optional: true }
}
const F32: DType = DType::F32;
const I64: DType = DType::I64;

const PLANNER_INPUTS: [TensorSpec; 8] = [
    t("txt_embeds", F32, &[S("B"), S("T"), F(768)]),
    t("txt_masks", I64, &[S("B"), S("T")]),
    t("gmap_step_ids", I64, &[S("B"), S("N")]),
    t("gmap_img_embeds", F32, &[S("B"), S("N"), F(768)]),
    t("gmap_pos_fts", F32, &[S("B"), S("N"), F(7)]),
    t("gmap_masks", I64, &[S("B"), S("N")]),
    t("gmap_visited_masks", I64, &[S("B"), S("N")]),
    t("gmap_pair_dists", F32, &[S("B"), S("N"), S("N")]),
];
const FILD_PLANNER_INPUTS: [TensorSpec; 9] = [
    PLANNER_INPUTS[0],
    PLANNER_INPUTS[1],
    PLANNER_INPUTS[2],
    PLANNER_INPUTS[3],
    PLANNER_INPUTS[4],
    PLANNER_INPUTS[5],
    PLANNER_INPUTS[6],
    PLANNER_INPUTS[7],
    t("gmap_landmark_fts", F32, &[S("B"), S("N"), F(512)]),
];
const LOGITS_BN: [TensorSpec; 1] = [t("logits", F32, &[S("B"), S("N")])];
const WAYPOINT_LOGITS: [TensorSpec; 1] = [t("logits", F32, &[S("B"), F(120), F(12)])];
const PANO_OUT: [TensorSpec; 1] = [t("pano_embeds", F32, &[S("B"), S("L"), F(768)])];

pub const CONTRACTS: &[Contract] = &[
    Contract {
        name: "clip_image",
        inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
        outputs: &[t("image_features", F32, &[S("N"), F(512)])],
        preprocessing: "RGB resized (bilinear) to 224x224, /255, CLIP mean/std, NCHW",
    },
    Contract {
        name: "clip_text",
        inputs: &[t("input_ids", I64, &[S("N"), F(77)])],
        outputs: &[t("text_features", F32, &[S("N"), F(512)])],
        preprocessing: "CLIP BPE <|startoftext|> .. <|endoftext|>, padded with 0 to 77",
    },
    Contract {
        name: "depth_encoder",
        inputs: &[t("depth", F32, &[S("N"), F(256), F(256), F(1)])],
        outputs: &[t("depth_features", F32, &[S("N"), F(128), F(4), F(4)])],
        preprocessing: "depth (m) resized (bilinear) to 256x256, clipped to [0,10] m, /10, NHWC",
    },
    Contract {
        name: "text_encoder",
        inputs: &[t("input_ids", I64, &[S("B"), S("T")]), t("attention_mask", I64, &[S("B"), S("T")])],
        outputs: &[t("text_embeds", F32, &[S("B"), S("T"), F(768)])],
        preprocessing: "BERT WordPiece [CLS] .. [SEP] (R2R, T<=80) or XLM-R <s> .. </s> (RxR, T<=200), mask 1/0",
    },
    Contract {
        name: "waypoint_predictor",
        inputs: &[t("depth_features", F32, &[S("B"), F(12), F(128), F(4), F(4)])],
        outputs: &WAYPOINT_LOGITS,
        preprocessing: "12 depth views clockwise from straight ahead; logits row = view*10 + angle bin, 12 distance bins",
    },
    Contract {
        name: "panorama_encoder",
        inputs: &[
            t("rgb", F32, &[S("B"), S("L"), F(512)]),
            t("depth", F32, &[S("B"), S("L"), F(128)]),
            t("angle", F32, &[S("B"), S("L"), F(4)]),
            t("nav_types", I64, &[S("B"), S("L")]),
            t("lengths", I64, &[S("B")]),
        ],
        outputs: &PANO_OUT,
        preprocessing: "CLIP features, depth features average-pooled to 128, (sin,cos heading, sin,cos elevation)",
    },
    Contract {
        name: "planner",
        inputs: &PLANNER_INPUTS,
        outputs: &LOGITS_BN,
        preprocessing: "node 0 is the stop node; pair distances / 30; visited and padding come back -inf",
    },
    Contract {
        name: "semantic_encoder",
        inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
        outputs: &[t("semantic_features", F32, &[S("N"), F(64), F(14), F(14)])],
        preprocessing: "RGB resized (bilinear) to 224x224, /255, ImageNet mean/std, NCHW",
    },
    Contract {
        name: "mvtopo_fusion",
        inputs: &[
            t("rgb", F32, &[S("N"), F(512)]),
            t("depth", F32, &[S("N"), F(128), F(4), F(4)]),
            opt("semantic", F32, &[S("N"), F(64), F(14), F(14)]),
        ],
        outputs: &[t("visual", F32, &[S("N"), F(768)])],
        preprocessing: "clip_image, depth_encoder and semantic_encoder outputs of one view (MV-Topo Eq. 1-3)",
    },
    Contract {
        name: "mvtopo_panorama_encoder",
        inputs: &[
            t("visual", F32, &[S("B"), S("L"), F(768)]),
            t("angle", F32, &[S("B"), S("L"), F(4)]),
            t("nav_types", I64, &[S("B"), S("L")]),
            t("lengths", I64, &[S("B")]),
        ],
        outputs: &PANO_OUT,
        preprocessing: "mvtopo_fusion outputs per token, angles as panorama_encoder",
    },
    Contract {
        name: "dinov2",
        inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
        outputs: &[t("image_features", F32, &[S("N"), F(768)])],
        preprocessing: "RGB resized (bilinear) to 224x224, /255, ImageNet mean/std; output = mean of patch tokens",
    },
    Contract {
        name: "landmark_scorer",
        inputs: &[
            t("text_features", F32, &[S("B"), F(512)]),
            t("image_features", F32, &[S("B"), F(512)]),
            t("landmark_features", F32, &[S("B"), S("K"), F(512)]),
        ],
        outputs: &[t("state_features", F32, &[S("B"), F(512)]), t("scores", F32, &[S("B"), S("K")])],
        preprocessing: "CLIP text features of the instruction, CLIP image features of the view, CLIP text features of the K landmarks",
    },
    Contract {
        name: "fild_waypoint_predictor",
        inputs: &[
            t("rgb", F32, &[S("B"), F(12), F(768)]),
            t("depth_features", F32, &[S("B"), F(12), F(128), F(4), F(4)]),
            opt("landmark", F32, &[S("B"), F(12), F(512)]),
        ],
        outputs: &WAYPOINT_LOGITS,
        preprocessing: "DINOv2 features, depth features, landmark feature F_U (Eq. 6) per view, order as waypoint_predictor",
    },
    Contract {
        name: "fild_planner",
        inputs: &FILD_PLANNER_INPUTS,
        outputs: &LOGITS_BN,
        preprocessing: "planner inputs plus each node's landmark feature (mean of its views' F_U)",
    },
];

pub fn contract(name: &str) -> Option<&'static Contract> {
    CONTRACTS.iter().find(|c| c.name == name)
}

pub fn contract_names() -> String {
    CONTRACTS.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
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

    /// Whether `logits` may hold -inf, and only where a node is padding (`gmap_masks` 0) or
    /// visited (`gmap_visited_masks` 1): the planners mask those as ETPNav's `masked_fill`
    /// does. Every other output must be finite.
    pub fn masks_logits(&self) -> bool {
        matches!(self.name, "planner" | "fild_planner")
    }

    /// Check a model's declared inputs and outputs against the contract.
    pub fn check_declared(&self, model: &Path, inputs: &[DeclaredTensor], outputs: &[DeclaredTensor]) -> Result<()> {
        let avail = |v: &[DeclaredTensor]| v.iter().map(|t| t.name.as_str()).collect::<Vec<_>>().join(", ");
        for spec in self.inputs {
            match inputs.iter().find(|d| d.name == spec.name) {
                Some(d) => check_spec(model, spec, d)?,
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
                Some(d) => check_spec(model, spec, d)?,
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

fn check_spec(model: &Path, spec: &TensorSpec, d: &DeclaredTensor) -> Result<()> {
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

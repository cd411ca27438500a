//! The contracts of the shared encoders: per-view image and depth encoders and the text
//! encoders every learned pipeline uses (docs/models.md).

use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const I64: DType = DType::I64;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

pub const CLIP_IMAGE: Contract = Contract {
    name: "clip_image",
    inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
    outputs: &[t("image_features", F32, &[S("N"), F(512)])],
    preprocessing: "RGB resized (bilinear) to 224x224, /255, CLIP mean/std, NCHW",
    masked_logits: false,
    model_sizes: &[],
};

pub const CLIP_TEXT: Contract = Contract {
    name: "clip_text",
    inputs: &[t("input_ids", I64, &[S("N"), F(77)])],
    outputs: &[t("text_features", F32, &[S("N"), F(512)])],
    preprocessing: "CLIP BPE <|startoftext|> .. <|endoftext|>, padded with 0 to 77",
    masked_logits: false,
    model_sizes: &[],
};

pub const DEPTH_ENCODER: Contract = Contract {
    name: "depth_encoder",
    inputs: &[t("depth", F32, &[S("N"), F(256), F(256), F(1)])],
    outputs: &[t("depth_features", F32, &[S("N"), F(128), F(4), F(4)])],
    preprocessing: "depth (m) resized (bilinear) to 256x256, clipped to [0,10] m, /10, NHWC",
    masked_logits: false,
    model_sizes: &[],
};

pub const TEXT_ENCODER: Contract = Contract {
    name: "text_encoder",
    inputs: &[t("input_ids", I64, &[S("B"), S("T")]), t("attention_mask", I64, &[S("B"), S("T")])],
    outputs: &[t("text_embeds", F32, &[S("B"), S("T"), F(768)])],
    preprocessing: "BERT WordPiece [CLS] .. [SEP] (R2R, T<=80) or XLM-R <s> .. </s> (RxR, T<=200), mask 1/0",
    masked_logits: false,
    model_sizes: &[],
};

pub const SEMANTIC_ENCODER: Contract = Contract {
    name: "semantic_encoder",
    inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
    outputs: &[t("semantic_features", F32, &[S("N"), F(64), F(14), F(14)])],
    preprocessing: "RGB resized (bilinear) to 224x224, /255, ImageNet mean/std, NCHW",
    masked_logits: false,
    model_sizes: &[],
};

pub const DINOV2: Contract = Contract {
    name: "dinov2",
    inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
    outputs: &[t("image_features", F32, &[S("N"), F(768)])],
    preprocessing: "RGB resized (bilinear) to 224x224, /255, ImageNet mean/std; output = mean of patch tokens",
    masked_logits: false,
    model_sizes: &[],
};

/// Every contract of the shared encoders.
pub const CONTRACTS: &[Contract] = &[CLIP_IMAGE, CLIP_TEXT, DEPTH_ENCODER, TEXT_ENCODER, SEMANTIC_ENCODER, DINOV2];

//! monoVLN's contracts (docs/models.md): the MobileSAM image encoder whose per-pixel features
//! fill the feature field (Sec. 3.3), the BEV waypoint predictor (Sec. 3.4) and the IPC view
//! encoder over rendered feature maps (Sec. 3.5). The text encoder, depth encoder, panorama
//! encoder and planner are the backbone's.

use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

/// MobileSAM's image encoder input side (SAM: the longest side resized to 1024) and its
/// embedding grid (1024 / 16).
pub const MOBILESAM_INPUT: usize = 1024;
pub const MOBILESAM_GRID: usize = 64;
/// Channels of MobileSAM's image embedding, and so of every point of the field.
pub const FEATURE_DIM: usize = 256;
/// Side of a rendered panorama feature map (the paper gives none) and the view encoder's
/// patch: 8 x 8 tokens.
pub const VIEW_SIDE: usize = 32;
pub const VIEW_PATCH: usize = 4;
pub const VIEW_TOKENS: usize = (VIEW_SIDE / VIEW_PATCH) * (VIEW_SIDE / VIEW_PATCH);

pub const MOBILESAM_IMAGE: Contract = Contract {
    name: "mobilesam_image",
    inputs: &[t("rgb", F32, &[S("N"), F(3), F(1024), F(1024)])],
    outputs: &[t("image_embeddings", F32, &[S("N"), F(256), F(64), F(64)])],
    preprocessing: "RGB bilinear to 1024x1024 (square views need no padding), /255, ImageNet mean/std (SAM's pixel mean/std over 255), NCHW; cell (r, c) covers image rows r*H/64.. and columns c*W/64..",
    masked_logits: false,
    model_sizes: &[],
};

pub const MONO_BEV_WAYPOINT: Contract = Contract {
    name: "mono_bev_waypoint",
    inputs: &[t("bev_features", F32, &[S("B"), F(256), F(192), F(192)])],
    outputs: &[t("heatmap", F32, &[S("B"), F(192), F(192)])],
    preprocessing: "the field's agent-centred BEV (row 0 ahead, column 0 left, 5 cm cells, Gaussians more than 1 m above the agent left out, zero where unobserved); heatmap logits per cell",
    masked_logits: false,
    model_sizes: &[],
};

pub const MONO_VIEW_ENCODER: Contract = Contract {
    name: "mono_view_encoder",
    inputs: &[t("feature_map", F32, &[S("N"), F(256), F(32), F(32)]), t("token_mask", F32, &[S("N"), F(64)])],
    outputs: &[t("view_features", F32, &[S("N"), F(512)])],
    preprocessing: "a rendered panorama feature map (zero where unobserved); token k = 4x4 patch (k / 8, k % 8); mask 1 = token set to zero (unobserved, or MAE's random masking); output = the [CLS] token aligned to CLIP's image features",
    masked_logits: false,
    model_sizes: &[],
};

pub const CONTRACTS: &[Contract] = &[MOBILESAM_IMAGE, MONO_BEV_WAYPOINT, MONO_VIEW_ENCODER];

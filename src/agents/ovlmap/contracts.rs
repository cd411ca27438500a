//! OVL-MAP's contracts (docs/models.md): the per-pixel vision-language encoder that fills the
//! grid map, the waypoint module of Eq. 6-7 and the low-level velocity LSTM of Eq. 10-11 (Robo-VLN executor).
//!
//! Recurrent state sizes are the model's own (symbol `S`); each recurrent model states it in
//! its `vln.state_size` metadata, so the pipeline can start an episode with zeros.

use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};
/// The point-goal policy is a controller's model, declared there; OVL-MAP loads it.
pub use crate::agents::control::contracts::POINTGOAL_POLICY;

const F32: DType = DType::F32;
const I64: DType = DType::I64;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

/// Pixel embeddings in CLIP's text space (LSeg, Li et al. 2022), the features OVL-MAP stores
/// in each map cell (Sec. III-B).
pub const LSEG_IMAGE: Contract = Contract {
    name: "lseg_image",
    inputs: &[t("rgb", F32, &[S("N"), F(3), F(224), F(224)])],
    outputs: &[t("pixel_embeddings", F32, &[S("N"), F(512), S("H"), S("W")])],
    preprocessing: "RGB bilinear to 224x224, /255, LSeg mean/std 0.5, NCHW; output cell (r, c) of H x W covers image rows r*224/H.. and columns c*224/W.. (LSeg: H = W = 112)",
    masked_logits: false,
    model_sizes: &["H", "W"],
};

/// Instruction attention over the map (text as K and V, map cells as Q), region pooling, the
/// LSTM of Eq. 6 and the sub-goal head of Eq. 7, plus the episode's STOP.
pub const OVL_WAYPOINT: Contract = Contract {
    name: "ovl_waypoint",
    inputs: &[
        TensorSpec::optional("map_features", F32, &[S("B"), S("G"), S("G"), F(512)]),
        TensorSpec::optional("map_mask", I64, &[S("B"), S("G"), S("G")]),
        t("txt_embeds", F32, &[S("B"), S("T"), F(768)]),
        t("txt_masks", I64, &[S("B"), S("T")]),
        t("rgb_features", F32, &[S("B"), F(512)]),
        t("depth_features", F32, &[S("B"), F(128), F(4), F(4)]),
        t("h", F32, &[S("B"), S("S")]),
        t("c", F32, &[S("B"), S("S")]),
    ],
    outputs: &[
        t("waypoint", F32, &[S("B"), F(2)]),
        t("stop_logit", F32, &[S("B"), F(1)]),
        t("h_out", F32, &[S("B"), S("S")]),
        t("c_out", F32, &[S("B"), S("S")]),
    ],
    preprocessing: "map: G x G tokens over the map's extent centred on the agent, row 0 ahead, column 0 left, each the mean of its observed cells (mask 1 if any); text: text_encoder; rgb: clip_image of the forward view; depth: depth_encoder; waypoint = (forward, left) metres in the agent frame; variants: no-attention (mean-pooled map), rgbd (no map inputs, Table III row 1)",
    masked_logits: false,
    model_sizes: &["S"],
};

/// The low-level LSTM of Eq. 10-11: velocity commands and the sub-goal's stop (Robo-VLN).
pub const OVL_VELOCITY: Contract = Contract {
    name: "ovl_velocity",
    inputs: &[
        t("rgb_features", F32, &[S("B"), F(512)]),
        t("depth_features", F32, &[S("B"), F(128), F(4), F(4)]),
        t("subgoal", F32, &[S("B"), F(2)]),
        t("prev_velocity", F32, &[S("B"), F(2)]),
        t("h", F32, &[S("B"), S("S")]),
        t("c", F32, &[S("B"), S("S")]),
    ],
    outputs: &[
        t("velocity", F32, &[S("B"), F(2)]),
        t("stop_prob", F32, &[S("B"), F(1)]),
        t("h_out", F32, &[S("B"), S("S")]),
        t("c_out", F32, &[S("B"), S("S")]),
    ],
    preprocessing: "subgoal = the high-level command a_t^h as (distance m, angle rad) to the current sub-goal; velocity = sigmoid outputs (linear, angular) in [0, 1], mapped linearly onto the action space's lin_vel_range and ang_vel_range; prev_velocity = the previous step's velocity output (0 at the start); stop_prob: the sub-goal is reached",
    masked_logits: false,
    model_sizes: &["S"],
};

pub const CONTRACTS: &[Contract] = &[LSEG_IMAGE, OVL_WAYPOINT, POINTGOAL_POLICY, OVL_VELOCITY];

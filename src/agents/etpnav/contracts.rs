//! The contracts of the ETPNav backbone's learned stages (docs/models.md).

use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const I64: DType = DType::I64;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

/// The graph planner's inputs (FILD-Nav's planner adds one).
pub const PLANNER_INPUTS: [TensorSpec; 8] = [
    t("txt_embeds", F32, &[S("B"), S("T"), F(768)]),
    t("txt_masks", I64, &[S("B"), S("T")]),
    t("gmap_step_ids", I64, &[S("B"), S("N")]),
    t("gmap_img_embeds", F32, &[S("B"), S("N"), F(768)]),
    t("gmap_pos_fts", F32, &[S("B"), S("N"), F(7)]),
    t("gmap_masks", I64, &[S("B"), S("N")]),
    t("gmap_visited_masks", I64, &[S("B"), S("N")]),
    t("gmap_pair_dists", F32, &[S("B"), S("N"), S("N")]),
];
pub const LOGITS_BN: [TensorSpec; 1] = [t("logits", F32, &[S("B"), S("N")])];
pub const WAYPOINT_LOGITS: [TensorSpec; 1] = [t("logits", F32, &[S("B"), F(120), F(12)])];
pub const PANO_OUT: [TensorSpec; 1] = [t("pano_embeds", F32, &[S("B"), S("L"), F(768)])];

pub const WAYPOINT_PREDICTOR: Contract = Contract {
    name: "waypoint_predictor",
    inputs: &[t("depth_features", F32, &[S("B"), F(12), F(128), F(4), F(4)])],
    outputs: &WAYPOINT_LOGITS,
    preprocessing: "12 depth views clockwise from straight ahead; logits row = view*10 + angle bin, 12 distance bins",
    masked_logits: false,
    model_sizes: &[],
};

pub const PANORAMA_ENCODER: Contract = Contract {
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
    masked_logits: false,
    model_sizes: &[],
};

pub const PLANNER: Contract = Contract {
    name: "planner",
    inputs: &PLANNER_INPUTS,
    outputs: &LOGITS_BN,
    preprocessing: "node 0 is the stop node; pair distances / 30; visited and padding come back -inf",
    masked_logits: true,
    model_sizes: &[],
};

pub const CONTRACTS: &[Contract] = &[WAYPOINT_PREDICTOR, PANORAMA_ENCODER, PLANNER];

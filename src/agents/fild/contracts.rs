//! FILD-Nav's contracts (docs/models.md).

use crate::agents::etpnav::contracts::{LOGITS_BN, PLANNER_INPUTS, WAYPOINT_LOGITS};
use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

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

pub const LANDMARK_SCORER: Contract = Contract {
    name: "landmark_scorer",
    inputs: &[t("text_features", F32, &[S("B"), F(512)]), t("image_features", F32, &[S("B"), F(512)]), t("landmark_features", F32, &[S("B"), S("K"), F(512)])],
    outputs: &[t("state_features", F32, &[S("B"), F(512)]), t("scores", F32, &[S("B"), S("K")])],
    preprocessing: "CLIP text features of the instruction, CLIP image features of the view, CLIP text features of the K landmarks",
    masked_logits: false,
    model_sizes: &[],
};

pub const FILD_WAYPOINT_PREDICTOR: Contract = Contract {
    name: "fild_waypoint_predictor",
    inputs: &[
        t("rgb", F32, &[S("B"), F(12), F(768)]),
        t("depth_features", F32, &[S("B"), F(12), F(128), F(4), F(4)]),
        TensorSpec::optional("landmark", F32, &[S("B"), F(12), F(512)]),
    ],
    outputs: &WAYPOINT_LOGITS,
    preprocessing: "DINOv2 features, depth features, landmark feature F_U (Eq. 6) per view, order as waypoint_predictor",
    masked_logits: false,
    model_sizes: &[],
};

pub const FILD_PLANNER: Contract = Contract {
    name: "fild_planner",
    inputs: &FILD_PLANNER_INPUTS,
    outputs: &LOGITS_BN,
    preprocessing: "planner inputs plus each node's landmark feature (mean of its views' F_U)",
    masked_logits: true,
    model_sizes: &[],
};

pub const CONTRACTS: &[Contract] = &[LANDMARK_SCORER, FILD_WAYPOINT_PREDICTOR, FILD_PLANNER];

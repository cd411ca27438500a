//! MV-Topo's contracts (docs/models.md).

use crate::agents::etpnav::contracts::PANO_OUT;
use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const I64: DType = DType::I64;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

pub const MVTOPO_FUSION: Contract = Contract {
    name: "mvtopo_fusion",
    inputs: &[
        t("rgb", F32, &[S("N"), F(512)]),
        t("depth", F32, &[S("N"), F(128), F(4), F(4)]),
        TensorSpec::optional("semantic", F32, &[S("N"), F(64), F(14), F(14)]),
    ],
    outputs: &[t("visual", F32, &[S("N"), F(768)])],
    preprocessing: "clip_image, depth_encoder and semantic_encoder outputs of one view (MV-Topo Eq. 1-3)",
    masked_logits: false,
    model_sizes: &[],
};

pub const MVTOPO_PANORAMA_ENCODER: Contract = Contract {
    name: "mvtopo_panorama_encoder",
    inputs: &[t("visual", F32, &[S("B"), S("L"), F(768)]), t("angle", F32, &[S("B"), S("L"), F(4)]), t("nav_types", I64, &[S("B"), S("L")]), t("lengths", I64, &[S("B")])],
    outputs: &PANO_OUT,
    preprocessing: "mvtopo_fusion outputs per token, angles as panorama_encoder",
    masked_logits: false,
    model_sizes: &[],
};

pub const CONTRACTS: &[Contract] = &[MVTOPO_FUSION, MVTOPO_PANORAMA_ENCODER];

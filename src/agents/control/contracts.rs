//! The contracts of the learned controllers' models (docs/models.md): the DD-PPO point-goal
//! policy that OVL-MAP and SMART use as an executor.
//!
//! Its recurrent state size is the model's own (symbol `S`), stated in its `vln.state_size`
//! metadata, so a controller can start an episode with zeros.

use crate::models::contract::{Contract, DType, Dim, TensorSpec};
use Dim::{Fixed as F, Sym as S};

const F32: DType = DType::F32;
const I64: DType = DType::I64;
const fn t(name: &'static str, dtype: DType, dims: &'static [Dim]) -> TensorSpec {
    TensorSpec::required(name, dtype, dims)
}

/// DD-PPO's point-goal policy (Wijmans et al. 2020) as the R2R-CE executor (Sec. III-D).
pub const POINTGOAL_POLICY: Contract = Contract {
    name: "pointgoal_policy",
    inputs: &[
        t("depth", F32, &[S("B"), F(256), F(256), F(1)]),
        t("pointgoal", F32, &[S("B"), F(2)]),
        t("prev_action", I64, &[S("B")]),
        t("rnn_state", F32, &[S("B"), S("S")]),
    ],
    outputs: &[t("logits", F32, &[S("B"), F(4)]), t("rnn_state_out", F32, &[S("B"), S("S")])],
    preprocessing: "depth as depth_encoder; pointgoal = (distance m, angle rad, counter-clockwise positive) as habitat's PointGoalWithGPSCompass polar sensor; prev_action 0 at the start, else 1 + the action index; logits over STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT (habitat's order)",
    masked_logits: false,
    model_sizes: &["S"],
};

/// The controllers' models, for an agent's AgentSpec::contracts.
pub const CONTRACTS: &[Contract] = &[POINTGOAL_POLICY];

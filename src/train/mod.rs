//! Training data for the `trained` model set (docs/training.md): the Rust side renders,
//! replays and records; PyTorch (scripts/train_models.py) trains on what it writes.
//!
//! * `views`: panoramas with per-pixel labels, for pretraining the frozen encoders;
//! * `waypoints`: the frozen encoders' features of many panoramas with ground-truth
//!   waypoints, for the waypoint predictors;
//! * `steps`: planning steps of training episodes replayed by the ETPNav pipeline under the
//!   oracle or a DAgger mix of model and oracle, with the oracle's choice as the label.

pub mod tensors;
pub mod views;
pub mod steps;
pub mod waypoints;

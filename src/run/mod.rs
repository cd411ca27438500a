//! `vln eval`: configs, the parallel episode runner, and the per-episode results store.

pub mod ablate;
pub mod compare;
pub mod config;
pub mod eval;
pub mod export_foxglove;
pub mod export_vlnce;
pub mod fidelity;
pub mod folder;
pub mod import_vlnce;
pub mod merge;
pub mod progress;
pub mod regress;
pub mod rescore;
pub mod waypoints;

pub use config::EvalConfig;

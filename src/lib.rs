//! `vln`: evaluate Vision-and-Language Navigation agents in continuous environments by
//! replaying recorded panoramic RGB-D observations instead of running a simulator.
//!
//! The modules follow the data: `format` (episodes and scene captures on MCAP), `synth`
//! (the procedural scene generator that writes them), `nav` (navigability and geodesic
//! distance), `env` (the closed-loop replay environment), `metrics` (VLN-CE's metrics),
//! `models` (ONNX modules behind contracts), `agents`, `maps`, `run` (configs and the
//! evaluation runner) and `report` (tables).

pub mod agents;
pub mod env;
pub mod exit_codes;
pub mod format;
pub mod geometry;
pub mod maps;
pub mod metrics;
pub mod models;
pub mod nav;
pub mod profile;
pub mod record;
pub mod report;
pub mod results;
pub mod run;
pub mod synth;
pub mod train;

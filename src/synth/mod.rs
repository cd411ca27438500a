//! `vln synth`: deterministic procedural apartments, their raycast renderings and episodes.

pub mod dataset;
pub mod exact;
pub mod generate;
pub mod instructions;
pub mod layout;
pub mod mesh;
pub mod plan;
pub mod rasterize;
pub mod render;

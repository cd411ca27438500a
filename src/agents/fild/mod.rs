//! FILD-Nav (instruction landmark features): the parts that run in Rust around its ONNX modules.

pub mod contracts;
pub mod landmarks;
pub mod pipeline;
pub mod scoring;

pub use pipeline::{FildFactory, LandmarkOptions, AGENT};

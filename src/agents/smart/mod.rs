//! SMART (seed 003: "Self-Organizing Memory Based on Adaptive Resonance Theory for Vision and
//! Language Navigation"): a landmark extractor reads the ordered landmarks of the instruction
//! (Sec. 3.3.1), which a node-landmark matcher aligns with the topological memory.

pub mod landmarks;

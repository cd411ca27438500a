//! monoVLN (seed 004). Work in progress: the feature field.

pub mod field;

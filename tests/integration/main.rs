//! The integration-test binary: one binary for all of them, so the crate links once.

mod batching;
mod compare;
mod eval;
mod etpnav;
mod format;
mod fidelity;
mod foxglove;
mod fuzz;
mod landmarks;
mod support;
mod metrics;
mod models;
mod monovln;
mod ovlmap;
mod pipelines;
mod record;
mod report;
mod robovln;
mod shards;
mod smart;
mod store;
mod tables;
mod torch_export;
mod trust;
mod vlnce_io;

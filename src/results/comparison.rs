//! `comparison.json` (`vln compare --json`): two runs paired over their common episodes. The
//! pairing itself is `run::compare`; these are the types of the file.

use super::FormatVersion;
use crate::metrics::PairedDifference;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ComparedRun {
    pub dir: PathBuf,
    pub name: String,
    pub agent: String,
    pub config_hash: String,
    /// Records the run has (scored or excluded).
    pub episodes: usize,
    /// False for a run without its summary (stopped before the end).
    pub complete: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GroupComparison {
    pub dataset: String,
    pub split: String,
    /// None: every language of the split.
    pub language: Option<String>,
    /// Episodes both runs scored.
    pub episodes: usize,
    /// B - A per metric.
    pub metrics: BTreeMap<String, PairedDifference>,
    /// Episode ids that fail in A and succeed in B, and the other way.
    pub gained: Vec<String>,
    pub lost: Vec<String>,
    /// McNemar's exact p-value of the flips.
    pub mcnemar_p: f64,
}

/// `comparison.json`: what `vln compare --json` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RunComparison {
    pub format_version: FormatVersion,
    pub a: ComparedRun,
    pub b: ComparedRun,
    /// Episodes only one of the runs has, per run.
    pub only_a: usize,
    pub only_b: usize,
    pub bootstrap_seed: u64,
    pub bootstrap_resamples: usize,
    pub groups: Vec<GroupComparison>,
}


//! A run's table rows from its records: means per (dataset, split), and per language where a
//! split has several.

use super::{EpisodeRecord, SummaryRow};
use crate::metrics::{aggregate, EpisodeMetrics};
use std::collections::BTreeMap;

/// Rows per (dataset, split), then per language where a split has several, each with the same
/// bootstrap seed and number of resamples.
pub fn summarize(records: &[EpisodeRecord], seed: u64, resamples: usize) -> Vec<SummaryRow> {
    let mut groups: BTreeMap<(String, String), Vec<&EpisodeRecord>> = BTreeMap::new();
    for r in records {
        groups.entry((r.dataset.clone(), r.split.clone())).or_default().push(r);
    }
    let mut rows = Vec::new();
    for ((dataset, split), recs) in groups {
        let row = |language: Option<String>, recs: &[&EpisodeRecord]| {
            let scored: Vec<EpisodeMetrics> = recs.iter().filter_map(|r| r.metrics.clone()).collect();
            let mut summary = aggregate(&scored, seed, resamples);
            summary.excluded_unreachable = recs.iter().filter(|r| r.metrics.is_none()).count();
            SummaryRow { dataset: dataset.clone(), split: split.clone(), language, summary }
        };
        rows.push(row(None, &recs));
        let mut by_lang: BTreeMap<String, Vec<&EpisodeRecord>> = BTreeMap::new();
        for r in &recs {
            by_lang.entry(r.language.clone()).or_default().push(r);
        }
        if by_lang.len() > 1 {
            for (lang, lrecs) in by_lang {
                rows.push(row(Some(lang), &lrecs));
            }
        }
    }
    rows
}

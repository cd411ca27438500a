//! Two runs over the same episodes, paired (`vln compare A B`): per (dataset, split), and per
//! language where a split has several, the mean difference B - A of each metric with a paired
//! bootstrap interval, the episodes whose success flipped each way, and McNemar's exact test on
//! those flips (the sign test of the discordant pairs). Unfinished runs compare too: only the
//! records are read. Ablations use the same pairing ([`paired_metrics`]).

use crate::metrics::{paired_difference, EpisodeMetrics, PairedDifference};
pub use crate::results::comparison::{ComparedRun, GroupComparison, RunComparison};
use crate::results::{self, io, EpisodeKey, EpisodeRecord, FormatVersion, ResultsError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The metrics whose paired differences are reported (rates in [0, 1], NE and TL in metres).
pub const DIFFERENCE_METRICS: [&str; 6] = ["SR", "SPL", "OSR", "NE", "nDTW", "TL"];

pub fn metric_of(m: &EpisodeMetrics, name: &str) -> f64 {
    match name {
        "SR" => m.sr,
        "SPL" => m.spl,
        "OSR" => m.osr,
        "NE" => m.ne,
        "nDTW" => m.ndtw,
        _ => m.tl,
    }
}

/// Each of [`DIFFERENCE_METRICS`], b - a over the pairs both scored.
pub fn paired_metrics(pairs: &[(&EpisodeRecord, &EpisodeRecord)], seed: u64, resamples: usize) -> BTreeMap<String, PairedDifference> {
    let mut out = BTreeMap::new();
    for name in DIFFERENCE_METRICS {
        let (a, b): (Vec<f64>, Vec<f64>) = pairs.iter().filter_map(|(a, b)| Some((metric_of(a.metrics.as_ref()?, name), metric_of(b.metrics.as_ref()?, name)))).unzip();
        out.insert(name.to_string(), paired_difference(&a, &b, seed, resamples));
    }
    out
}

/// McNemar's exact two-sided p-value for `gained` and `lost` discordant pairs: the binomial
/// test of min(gained, lost) against n = gained + lost at p = 1/2 (1 when nothing flipped).
pub fn mcnemar_exact(gained: usize, lost: usize) -> f64 {
    let n = gained + lost;
    if n == 0 {
        return 1.0;
    }
    let k = gained.min(lost);
    // sum_{i <= k} C(n, i) / 2^n, in logs so large n does not overflow
    let ln_c = |i: usize| -> f64 { (1..=i).map(|j| ((n - i + j) as f64).ln() - (j as f64).ln()).sum() };
    let tail: f64 = (0..=k).map(|i| (ln_c(i) - n as f64 * std::f64::consts::LN_2).exp()).sum();
    (2.0 * tail).min(1.0)
}

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{a} and {b} have no episode in common: they cannot be paired (compare runs over the same episodes files)")]
    Disjoint { a: PathBuf, b: PathBuf },
}

fn load(dir: &Path) -> Result<(ComparedRun, BTreeMap<EpisodeKey, EpisodeRecord>, serde_json::Value), CompareError> {
    let manifest = io::load_manifest(dir)?;
    let recs = io::read_records_checked(&dir.join(results::EPISODES_FILE), Some(&manifest.config_hash))?;
    let summary = dir.join(results::SUMMARY_FILE);
    let agent = manifest.config.get("agent").and_then(|a| a.get("name")).and_then(|n| n.as_str()).unwrap_or("").to_string();
    let run = ComparedRun { dir: dir.to_path_buf(), name: manifest.name.clone(), agent, config_hash: manifest.config_hash.clone(), episodes: recs.len(), complete: summary.is_file() };
    Ok((run, recs.into_iter().map(|r| (r.key(), r)).collect(), manifest.config))
}

/// B - A over the episodes both runs hold; bootstrap seed and resamples from A's config.
pub fn compare_runs(a: &Path, b: &Path) -> Result<RunComparison, CompareError> {
    let (run_a, recs_a, config) = load(a)?;
    let (run_b, recs_b, _) = load(b)?;
    let common: Vec<&EpisodeKey> = recs_a.keys().filter(|k| recs_b.contains_key(*k)).collect();
    if common.is_empty() {
        return Err(CompareError::Disjoint { a: a.to_path_buf(), b: b.to_path_buf() });
    }
    let (seed, resamples) = results::bootstrap_settings(&config);
    // (dataset, split) rows, then a row per language where a split has more than one.
    let mut groups: BTreeMap<(String, String), BTreeMap<String, Vec<&EpisodeKey>>> = BTreeMap::new();
    for k in &common {
        let lang = recs_a[*k].language.clone();
        groups.entry((k.0.clone(), k.1.clone())).or_default().entry(lang).or_default().push(k);
    }
    let mut out = Vec::new();
    for ((dataset, split), by_lang) in &groups {
        let mut rows: Vec<(Option<String>, Vec<&EpisodeKey>)> = vec![(None, by_lang.values().flatten().copied().collect())];
        if by_lang.len() > 1 {
            rows.extend(by_lang.iter().map(|(l, ks)| (Some(l.clone()), ks.clone())));
        }
        for (language, keys) in rows {
            let pairs: Vec<(&EpisodeRecord, &EpisodeRecord)> = keys.iter().map(|k| (&recs_a[*k], &recs_b[*k])).filter(|(x, y)| x.metrics.is_some() && y.metrics.is_some()).collect();
            let flipped = |from: bool| -> Vec<String> { pairs.iter().filter(|(x, y)| x.succeeded() == Some(from) && y.succeeded() == Some(!from)).map(|(x, _)| x.episode_id.clone()).collect() };
            let (gained, lost) = (flipped(false), flipped(true));
            out.push(GroupComparison {
                dataset: dataset.clone(),
                split: split.clone(),
                language,
                episodes: pairs.len(),
                metrics: paired_metrics(&pairs, seed, resamples),
                mcnemar_p: mcnemar_exact(gained.len(), lost.len()),
                gained,
                lost,
            });
        }
    }
    Ok(RunComparison {
        format_version: FormatVersion::CURRENT,
        only_a: recs_a.len() - common.len(),
        only_b: recs_b.len() - common.len(),
        a: run_a,
        b: run_b,
        bootstrap_seed: seed,
        bootstrap_resamples: resamples,
        groups: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mcnemar_exact_by_hand() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // n = 1: 2 * C(1,0)/2 = 1
        assert!((mcnemar_exact(1, 0) - 1.0).abs() < 1e-12);
        // n = 5, k = 0: 2 / 32
        assert!((mcnemar_exact(5, 0) - 0.0625).abs() < 1e-12);
        // n = 10, k = 2: 2 * (1 + 10 + 45) / 1024
        assert!((mcnemar_exact(2, 8) - 112.0 / 1024.0).abs() < 1e-12);
        assert_eq!(mcnemar_exact(3, 3), 1.0);
        // large n stays finite and tiny
        let p = mcnemar_exact(2000, 0);
        assert!(p > 0.0 && p < 1e-300 || p == 0.0);
    }
}

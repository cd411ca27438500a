//! Means over episodes with seeded bootstrap 95 % percentile intervals.

use super::episode::{EpisodeMetrics, MetricsError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The default number of bootstrap resamples (`[metrics] bootstrap_resamples`).
pub const BOOTSTRAP_RESAMPLES: usize = 1000;

/// Per-metric values, one field per VLN-CE metric name. `collisions` is None where some
/// episode's collisions are unknown (trajectories re-scored from a predictions file).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MetricSet<T> {
    pub tl: T,
    pub ne: T,
    pub osr: T,
    pub sr: T,
    pub spl: T,
    pub ndtw: T,
    pub sdtw: T,
    pub steps: T,
    pub collisions: Option<T>,
    pub oracle_ne: T,
    pub snap_distance: T,
}

const N_METRICS: usize = 11;

impl<T: Copy> MetricSet<T> {
    fn from_array(a: [T; N_METRICS], collisions_known: bool) -> Self {
        let [tl, ne, osr, sr, spl, ndtw, sdtw, steps, collisions, oracle_ne, snap_distance] = a;
        MetricSet { tl, ne, osr, sr, spl, ndtw, sdtw, steps, collisions: collisions_known.then_some(collisions), oracle_ne, snap_distance }
    }
}

fn values(m: &EpisodeMetrics) -> [f64; N_METRICS] {
    [m.tl, m.ne, m.osr, m.sr, m.spl, m.ndtw, m.sdtw, m.steps, m.collisions.unwrap_or(0.0), m.oracle_ne, m.snap_distance]
}

/// Means over the scored episodes and their 95 % intervals. With no scored episodes
/// (`episodes` = 0) the means are 0 and mean nothing: tables print a dash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Summary {
    /// Episodes the means are over.
    pub episodes: usize,
    /// Episodes left out because their goal was unreachable; set by the caller (or by
    /// [`aggregate_outcomes`]).
    pub excluded_unreachable: usize,
    pub tl: f64,
    pub ne: f64,
    pub osr: f64,
    pub sr: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub sdtw: f64,
    pub steps: f64,
    /// None when some episode's collisions are unknown (re-scored predictions).
    pub collisions: Option<f64>,
    pub oracle_ne: f64,
    pub snap_distance: f64,
    /// Bootstrap 95 % percentile interval `[low, high]` of each mean.
    pub ci95: MetricSet<[f64; 2]>,
    pub bootstrap_seed: u64,
    pub bootstrap_resamples: usize,
}

impl Summary {
    pub fn means(&self) -> MetricSet<f64> {
        MetricSet {
            tl: self.tl,
            ne: self.ne,
            osr: self.osr,
            sr: self.sr,
            spl: self.spl,
            ndtw: self.ndtw,
            sdtw: self.sdtw,
            steps: self.steps,
            collisions: self.collisions,
            oracle_ne: self.oracle_ne,
            snap_distance: self.snap_distance,
        }
    }

    /// Whether any episode was scored (otherwise the means are placeholders).
    pub fn scored(&self) -> bool {
        self.episodes > 0
    }
}

/// numpy's default (linear) percentile of sorted values, q in [0, 1].
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Mean of every metric over `metrics` with a paired bootstrap of `resamples` resamples (the
/// same resampled episodes for all metrics; 0 resamples gives degenerate intervals at the
/// mean), deterministic for a seed. Works on any slice, so grouping by split or language is a
/// filter away (see [`aggregate_by`]).
pub fn aggregate(metrics: &[EpisodeMetrics], bootstrap_seed: u64, resamples: usize) -> Summary {
    let n = metrics.len();
    let rows: Vec<[f64; N_METRICS]> = metrics.iter().map(values).collect();
    let collisions_known = metrics.iter().all(|m| m.collisions.is_some());
    let mut means = [0.0; N_METRICS];
    let mut ci = [[0.0; 2]; N_METRICS];
    if n > 0 {
        for r in &rows {
            for k in 0..N_METRICS {
                means[k] += r[k];
            }
        }
        means.iter_mut().for_each(|m| *m /= n as f64);
        ci = means.map(|m| [m, m]);
        if resamples > 0 {
            let mut rng = ChaCha8Rng::seed_from_u64(bootstrap_seed);
            let mut samples: Vec<Vec<f64>> = (0..N_METRICS).map(|_| Vec::with_capacity(resamples)).collect();
            for _ in 0..resamples {
                let mut sum = [0.0; N_METRICS];
                for _ in 0..n {
                    let r = &rows[rng.random_range(0..n)];
                    for k in 0..N_METRICS {
                        sum[k] += r[k];
                    }
                }
                for k in 0..N_METRICS {
                    samples[k].push(sum[k] / n as f64);
                }
            }
            for k in 0..N_METRICS {
                samples[k].sort_by(f64::total_cmp);
                ci[k] = [percentile(&samples[k], 0.025), percentile(&samples[k], 0.975)];
            }
        }
    }
    let [tl, ne, osr, sr, spl, ndtw, sdtw, steps, collisions, oracle_ne, snap_distance] = means;
    Summary {
        episodes: n,
        excluded_unreachable: 0,
        tl,
        ne,
        osr,
        sr,
        spl,
        ndtw,
        sdtw,
        steps,
        collisions: collisions_known.then_some(collisions),
        oracle_ne,
        snap_distance,
        ci95: MetricSet::from_array(ci, collisions_known),
        bootstrap_seed,
        bootstrap_resamples: if n > 0 { resamples } else { 0 },
    }
}

/// [`aggregate`] over the scored episodes of a batch of outcomes, counting
/// [`MetricsError::UnreachableGoal`] in `excluded_unreachable`. Other errors are returned as
/// they are: they are bugs in the inputs, not properties of the episodes.
pub fn aggregate_outcomes(outcomes: &[Result<EpisodeMetrics, MetricsError>], bootstrap_seed: u64, resamples: usize) -> Result<Summary, MetricsError> {
    let mut scored = Vec::with_capacity(outcomes.len());
    let mut unreachable = 0;
    for o in outcomes {
        match o {
            Ok(m) => scored.push(m.clone()),
            Err(MetricsError::UnreachableGoal { .. }) => unreachable += 1,
            Err(e) => return Err(e.clone()),
        }
    }
    let mut s = aggregate(&scored, bootstrap_seed, resamples);
    s.excluded_unreachable = unreachable;
    Ok(s)
}

/// One [`Summary`] per key (split, language, ...), each with the same seed.
pub fn aggregate_by<K: Ord>(metrics: &[EpisodeMetrics], key: impl Fn(&EpisodeMetrics) -> K, bootstrap_seed: u64, resamples: usize) -> BTreeMap<K, Summary> {
    let mut groups: BTreeMap<K, Vec<EpisodeMetrics>> = BTreeMap::new();
    for m in metrics {
        groups.entry(key(m)).or_default().push(m.clone());
    }
    groups.into_iter().map(|(k, v)| (k, aggregate(&v, bootstrap_seed, resamples))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(id: usize, sr: f64, ne: f64) -> EpisodeMetrics {
        EpisodeMetrics {
            episode_id: format!("e{id}"),
            tl: 10.0,
            ne,
            osr: sr,
            sr,
            spl: sr * 0.8,
            ndtw: 0.5,
            sdtw: sr * 0.5,
            steps: 40.0,
            collisions: Some(1.0),
            oracle_ne: ne / 2.0,
            snap_distance: 0.0,
        }
    }

    #[test]
    fn means_and_intervals() {
        let ms: Vec<_> = (0..200).map(|i| m(i, (i % 4 == 0) as u8 as f64, i as f64 * 0.05)).collect();
        let s = aggregate(&ms, 7, BOOTSTRAP_RESAMPLES);
        assert_eq!(s.episodes, 200);
        assert!((s.sr - 0.25).abs() < 1e-12);
        assert!((s.spl - 0.2).abs() < 1e-12);
        assert!((s.ne - 4.975).abs() < 1e-9);
        // Constant metrics have a degenerate interval at the mean.
        assert_eq!(s.ci95.tl, [10.0, 10.0]);
        let [lo, hi] = s.ci95.sr;
        assert!(lo < 0.25 && hi > 0.25 && lo > 0.15 && hi < 0.35, "{lo} {hi}");
        // Deterministic per seed, different across seeds.
        assert_eq!(aggregate(&ms, 7, BOOTSTRAP_RESAMPLES), s);
        assert_ne!(aggregate(&ms, 8, BOOTSTRAP_RESAMPLES).ci95.sr, s.ci95.sr);
        assert_eq!(s.bootstrap_resamples, BOOTSTRAP_RESAMPLES);
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<Summary>(&json).unwrap(), s);
    }

    #[test]
    fn empty_and_outcomes() {
        let s = aggregate(&[], 1, BOOTSTRAP_RESAMPLES);
        assert_eq!((s.episodes, s.sr, s.ci95.sr), (0, 0.0, [0.0, 0.0]));
        let outcomes = vec![Ok(m(0, 1.0, 1.0)), Err(MetricsError::UnreachableGoal { episode_id: "x".into() }), Ok(m(1, 0.0, 5.0))];
        let s = aggregate_outcomes(&outcomes, 3, BOOTSTRAP_RESAMPLES).unwrap();
        assert_eq!((s.episodes, s.excluded_unreachable), (2, 1));
        assert!((s.sr - 0.5).abs() < 1e-12);
        let bad = vec![Err(MetricsError::EmptyTrace { episode_id: "y".into() })];
        assert!(aggregate_outcomes(&bad, 3, BOOTSTRAP_RESAMPLES).is_err());
    }

    #[test]
    fn resamples_are_honoured_and_unknown_collisions_stay_unknown() {
        let mut ms: Vec<_> = (0..40).map(|i| m(i, (i % 2) as f64, 1.0)).collect();
        let few = aggregate(&ms, 7, 10);
        assert_eq!(few.bootstrap_resamples, 10);
        assert_ne!(few.ci95.sr, aggregate(&ms, 7, 1000).ci95.sr);
        let none = aggregate(&ms, 7, 0);
        assert_eq!((none.bootstrap_resamples, none.ci95.sr), (0, [0.5, 0.5]));
        assert_eq!(few.collisions, Some(1.0));
        ms[3].collisions = None;
        let s = aggregate(&ms, 7, 10);
        assert_eq!((s.collisions, s.ci95.collisions), (None, None));
    }

    #[test]
    fn grouping() {
        let ms: Vec<_> = (0..10).map(|i| m(i, (i < 5) as u8 as f64, 1.0)).collect();
        let g = aggregate_by(&ms, |x| x.episode_id[1..].parse::<usize>().unwrap() < 5, 0, BOOTSTRAP_RESAMPLES);
        assert_eq!(g[&true].sr, 1.0);
        assert_eq!(g[&false].sr, 0.0);
        assert_eq!(g[&true].episodes, 5);
    }
}

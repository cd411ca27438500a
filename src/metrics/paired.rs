//! Paired differences between two runs over the same episodes: the mean of the per-episode
//! differences with a paired bootstrap interval (the same resampled episodes for both runs),
//! which is what "variant B minus base A" means when both ran the same episodes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PairedDifference {
    /// Episodes both runs scored.
    pub episodes: usize,
    /// Mean of b - a.
    pub mean: f64,
    /// Paired bootstrap 95 % percentile interval of the mean difference.
    pub ci95: [f64; 2],
}

/// b - a over paired values (a[i] and b[i] are one episode), `resamples` bootstrap resamples
/// of the episodes, deterministic for a seed. Empty input gives 0 episodes and zeros.
pub fn paired_difference(a: &[f64], b: &[f64], seed: u64, resamples: usize) -> PairedDifference {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    let n = d.len();
    if n == 0 {
        return PairedDifference { episodes: 0, mean: 0.0, ci95: [0.0, 0.0] };
    }
    let mean = d.iter().sum::<f64>() / n as f64;
    if resamples == 0 {
        return PairedDifference { episodes: n, mean, ci95: [mean, mean] };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples).map(|_| (0..n).map(|_| d[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let pos = p * (means.len() - 1) as f64;
        let lo = pos.floor() as usize;
        let hi = (lo + 1).min(means.len() - 1);
        means[lo] + (pos - lo as f64) * (means[hi] - means[lo])
    };
    PairedDifference { episodes: n, mean, ci95: [q(0.025), q(0.975)] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_runs_differ_by_nothing_and_a_shift_is_found() {
        let a: Vec<f64> = (0..50).map(|i| (i % 3) as f64).collect();
        let z = paired_difference(&a, &a, 1, 500);
        assert_eq!((z.episodes, z.mean, z.ci95), (50, 0.0, [0.0, 0.0]));
        let b: Vec<f64> = a.iter().map(|x| x + 0.25).collect();
        let s = paired_difference(&a, &b, 1, 500);
        assert!((s.mean - 0.25).abs() < 1e-12 && (s.ci95[0] - 0.25).abs() < 1e-12, "{s:?}");
        // success flips: 10 of 50 episodes gained, none lost
        let sa = vec![0.0; 50];
        let mut sb = sa.clone();
        sb[..10].iter_mut().for_each(|v| *v = 1.0);
        let f = paired_difference(&sa, &sb, 3, 1000);
        assert!((f.mean - 0.2).abs() < 1e-12 && f.ci95[0] > 0.05 && f.ci95[1] < 0.35, "{f:?}");
        assert_eq!(paired_difference(&[], &[], 0, 10).episodes, 0);
    }
}

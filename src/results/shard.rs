//! Shards of a run. `vln eval --shard i/n` runs the episodes whose stable hash falls in bucket
//! i, so n independent processes (a Slurm job array, docs/cluster.md) cover every episode
//! exactly once and `vln merge` can join them into the run one process would have written.
//!
//! The bucket is a hash of (dataset, split, episode id) only: it does not depend on the order
//! of the files, on the other episodes, or on the machine, and shards come out balanced.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sha2::Digest;

/// Shard `index` of `count` (1-based: 1/2 and 2/2 are the two halves).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole run as one shard.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// `i/n` with 1 <= i <= n; the message says what is wrong.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let bad = |why: &str| format!("--shard `{text}`: {why} (write i/n with 1 <= i <= n, e.g. 2/7)");
        let (i, n) = text.split_once('/').ok_or_else(|| bad("not of the form i/n"))?;
        let index: usize = i.trim().parse().map_err(|_| bad("i is not a whole number"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("n is not a whole number"))?;
        if count == 0 {
            return Err(bad("n must be at least 1"));
        }
        if index == 0 || index > count {
            return Err(bad(&format!("i must be between 1 and {count}")));
        }
        Ok(Shard { index, count })
    }

    /// The 1-based shard of `count` that holds an episode.
    pub fn of_episode(dataset: &str, split: &str, episode_id: &str, count: usize) -> usize {
        // length-prefixed, so ("a/b", "c") and ("a", "b/c") never share a hash input
        let mut h = sha2::Sha256::new();
        for part in [dataset, split, episode_id] {
            h.update((part.len() as u64).to_le_bytes());
            h.update(part.as_bytes());
        }
        let d = h.finalize();
        let mut first = [0u8; 8];
        first.copy_from_slice(&d[..8]);
        (u64::from_le_bytes(first) % count.max(1) as u64) as usize + 1
    }

    pub fn contains(&self, dataset: &str, split: &str, episode_id: &str) -> bool {
        Self::of_episode(dataset, split, episode_id, self.count) == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_specs_are_refused_with_the_rule() {
        for bad in ["3/2", "0/0", "0/3", "1", "a/2", "2/b", "-1/2", "1/0", ""] {
            let e = Shard::parse(bad).unwrap_err();
            assert!(e.contains("1 <= i <= n"), "{bad}: {e}");
        }
        assert_eq!(Shard::parse("2/7").unwrap(), Shard { index: 2, count: 7 });
        assert_eq!(Shard::parse("1/1").unwrap(), Shard::WHOLE);
        assert_eq!(Shard { index: 2, count: 7 }.to_string(), "2/7");
    }

    #[test]
    fn every_episode_is_in_exactly_one_shard_and_shards_are_balanced() {
        let ids: Vec<String> = (0..7000).map(|i| format!("{i}")).collect();
        for n in [1, 2, 7] {
            let mut sizes = vec![0usize; n];
            for id in &ids {
                let owners: Vec<usize> = (1..=n).filter(|&i| Shard { index: i, count: n }.contains("r2r-ce", "val_unseen", id)).collect();
                assert_eq!(owners.len(), 1, "{id} in {owners:?} of {n}");
                sizes[owners[0] - 1] += 1;
            }
            let expected = ids.len() as f64 / n as f64;
            for s in sizes {
                assert!((s as f64 - expected).abs() < 0.06 * expected, "n={n}: a shard of {s}, expected about {expected}");
            }
        }
    }

    #[test]
    fn the_bucket_is_a_fixed_function_of_the_key() {
        // a change of hash would silently reshuffle the shards of runs in flight on a cluster;
        // these are SHA-256 of the length-prefixed key, recomputed with Python's hashlib
        let got: Vec<usize> = (1..=10).map(|i| Shard::of_episode("r2r-ce", "val_unseen", &i.to_string(), 7)).collect();
        assert_eq!(got, [7, 7, 4, 6, 1, 1, 1, 7, 2, 2]);
        assert_ne!(
            (1..50).map(|i| Shard::of_episode("r2r-ce", "val_seen", &i.to_string(), 7)).collect::<Vec<_>>(),
            (1..50).map(|i| Shard::of_episode("r2r-ce", "val_unseen", &i.to_string(), 7)).collect::<Vec<_>>(),
            "the split is part of the key"
        );
    }
}

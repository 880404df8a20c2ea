//! Which Crafter seeds collection uses, which split each belongs to, and the evaluation range
//! that collection never touches.

use std::ops::Range;

use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

/// World seeds reserved for evaluation (`coi eval`); no collected episode uses one.
pub const EVALUATION_SEEDS: Range<u64> = 0..100_000;

/// World seeds of DAgger rollouts (`coi dagger`): training data only, disjoint from the
/// evaluation range and from every collection's seeds, so no validation or test world is
/// ever visited by the policy being trained.
pub const DAGGER_SEEDS: Range<u64> = 500_000..COLLECTION_SEED_BASE;
const _: () = assert!(DAGGER_SEEDS.start >= EVALUATION_SEEDS.end);

/// First collection seed; master seed m owns `[BASE + m·SPAN, BASE + (m+1)·SPAN)`.
const COLLECTION_SEED_BASE: u64 = 1_000_000;
const COLLECTION_SEED_SPAN: u64 = 10_000_000;

/// The world seed of collected episode `episode` under `master` (disjoint from
/// [`EVALUATION_SEEDS`] and from every other master seed's range).
pub fn collection_seed(master: u64, episode: u64) -> u64 {
    debug_assert!(episode < COLLECTION_SEED_SPAN);
    COLLECTION_SEED_BASE + master * COLLECTION_SEED_SPAN + episode
}

/// A split of the collected episodes, by world seed: an episode is in exactly one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training.
    Train,
    /// Model selection during training.
    Validation,
    /// Held-out offline metrics.
    Test,
}

impl Split {
    /// All splits.
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    /// The split's name as written in files.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

/// Shares of the splits (test gets the rest).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplitShares {
    /// Share of training episodes.
    pub train: f64,
    /// Share of validation episodes.
    pub validation: f64,
}

impl Default for SplitShares {
    fn default() -> Self {
        Self {
            train: 0.9,
            validation: 0.05,
        }
    }
}

/// The split of world `seed`: a hash of (master, seed), so it depends on nothing else.
pub fn split_of(master: u64, seed: u64, shares: SplitShares) -> Split {
    let u: f64 = SmallRng::seed_from_u64(mix(master, seed)).random();
    if u < shares.train {
        Split::Train
    } else if u < shares.train + shares.validation {
        Split::Validation
    } else {
        Split::Test
    }
}

/// A well-spread 64-bit seed from two (splitmix64 of a combination).
pub fn mix(a: u64, b: u64) -> u64 {
    let mut z = a
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(b)
        .wrapping_add(0x6a09_e667_f3bc_c909);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collection_seeds_avoid_the_evaluation_range_and_each_other() {
        for master in [0, 1, 7] {
            let first = collection_seed(master, 0);
            let last = collection_seed(master, COLLECTION_SEED_SPAN - 1);
            assert!(!EVALUATION_SEEDS.contains(&first) && first > EVALUATION_SEEDS.end);
            assert!(last < collection_seed(master + 1, 0));
        }
    }

    #[test]
    fn dagger_seeds_are_neither_evaluation_nor_collection_seeds() {
        let (first, last) = (DAGGER_SEEDS.start, DAGGER_SEEDS.end - 1);
        for seed in [first, last] {
            assert!(!EVALUATION_SEEDS.contains(&seed), "{seed}");
            assert!(seed < collection_seed(0, 0), "{seed}");
        }
    }

    #[test]
    fn splits_follow_their_shares() {
        let shares = SplitShares::default();
        let n = 20_000;
        let train = (0..n)
            .filter(|&s| split_of(3, collection_seed(3, s), shares) == Split::Train)
            .count();
        let share = train as f64 / n as f64;
        assert!((share - 0.9).abs() < 0.01, "train share {share}");
    }

    /// Every cached dataset and every model choice was made with these splits: a change of
    /// the hash would move episodes between training and the held-out splits.
    #[test]
    fn the_split_of_a_seed_never_changes() {
        use Split::{Test as Te, Train as Tr, Validation as Va};
        let found: Vec<Split> = (0..12)
            .map(|e| split_of(0, collection_seed(0, e), SplitShares::default()))
            .collect();
        assert_eq!(found, [Tr, Tr, Va, Tr, Tr, Tr, Te, Te, Tr, Tr, Te, Tr]);
    }
}

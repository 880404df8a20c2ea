//! The play dataset every model of coi trains on.
//!
//! `coi collect` records expert play (see [`layout`] for the folders); `coi drift` indexes it:
//! events per step (recorded counters plus the derived `explore`), Goal Drift triplets
//! ([`drift`], the paper's Algorithm 1 and its ablations) and the episode list with splits
//! ([`seeds`]). Triplets are indices into the recorded episodes; no frame is copied.
//! [`Dataset`] reads it all back; the Python package `training/coi_training` reads the same
//! files and draws the hindsight pairs training uses.

pub mod drift;
pub mod index;
pub mod layout;
mod parallel;
mod reader;
pub mod seeds;

pub use drift::{DriftConfig, Triplet, Variant};
pub use index::{EpisodeEntry, IndexError};
pub use layout::{DataDir, cache_root, default_play_root};
pub use reader::Dataset;
pub use seeds::{DAGGER_SEEDS, EVALUATION_SEEDS, Split, SplitShares};

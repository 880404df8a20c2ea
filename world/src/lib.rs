//! coi's world with no runtime attached, the ground every crate stands on: the rules an
//! episode runs under, how the env is paced, the tasks coi's evaluations use with their
//! metrics, and the instruction phrasings of every event. No shared memory, no Python, no
//! model: the dataset crate and the CLI link it without linking those.

pub mod pacing;
pub mod phrasings;
pub mod rules;
pub mod task;

pub use pacing::Pacing;
pub use phrasings::{EventPhrasings, Phrasings, PhrasingsError};
pub use rules::Rules;
pub use task::{EXPLORE_DISTANCE, Task, WorldView, distance};

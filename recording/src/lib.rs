//! Episode recordings.
//!
//! One episode is one folder:
//!
//! ```text
//! <episode>/meta.json            EpisodeMeta: seed, rules, instructions, event names, progress
//! <episode>/chunk-000000.npz     steps [0, chunk_steps)
//! <episode>/chunk-000001.npz     ...
//! ```
//!
//! Each chunk is a standard compressed `.npz` (numpy's `np.load` reads it; so does
//! `ndarray-npy`) with the arrays listed in [`chunk`]. Chunks and `meta.json` are written to a
//! temporary name and renamed into place, so a crash of any process leaves only whole files:
//! everything up to the last completed chunk stays readable.

pub mod chunk;
pub mod events;
mod meta;
mod reader;
mod world_view;
mod writer;

pub use events::{
    EVENT_NAMES, EXPLORE, EXPLORE_MILESTONE, Event, detect_events, explore_kind, explore_milestones,
};
pub use meta::{EpisodeMeta, META_FILE};
pub use reader::{Episode, ReadError, list_episodes};
pub use world_view::RecordedStep;
pub use writer::{CHUNKS_IN_FLIGHT, EpisodeWriter, QUEUED_CHUNKS, StepRow, WriteError};

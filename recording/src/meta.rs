use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// File name of an episode's metadata.
pub const META_FILE: &str = "meta.json";

/// What an episode is, written with every chunk so that it always matches the chunks on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Format version of the folder; readers refuse versions they do not know.
    pub format: u32,
    /// Episode index within its run.
    pub episode: u64,
    /// Crafter world seed.
    pub seed: u64,
    /// The rules the episode ran under, as the bridge's configuration serialised them.
    pub rules: serde_json::Value,
    /// Steps per chunk file (the last chunk may be shorter).
    pub chunk_steps: usize,
    /// Steps written so far (rows in all chunks).
    pub steps: u64,
    /// Number of chunk files written.
    pub chunks: usize,
    /// Instruction texts by id, every instruction that was in force at some step.
    pub instructions: BTreeMap<u32, String>,
    /// Names of the event kinds used by `event_kind`.
    pub event_names: Vec<String>,
    /// True once the episode ended normally and its last chunk is written.
    pub complete: bool,
    /// True when the player died.
    pub died: bool,
}

impl EpisodeMeta {
    /// The format this crate writes.
    pub const FORMAT: u32 = 1;
}

//! Reading a dataset back: episodes, events and triplets. Hindsight pairs and batches for
//! training are drawn by the trainer (`training/coi_training/data.py`), the one sampler.

use coi_recording::{EVENT_NAMES, Episode, ReadError};
use coi_world::Phrasings;

use crate::drift::{Triplet, Variant};
use crate::index::{DriftReport, EpisodeEntry, EventColumns, IndexError, read_json, read_triplets};
use crate::layout::DataDir;
use crate::seeds::Split;

/// An indexed dataset (after `coi drift`).
#[derive(Debug)]
pub struct Dataset {
    /// Its folders.
    pub dir: DataDir,
    /// Every indexed episode; triplets and events refer to positions in this list.
    pub episodes: Vec<EpisodeEntry>,
    /// All events.
    pub events: EventColumns,
    /// All triplets, every variant.
    pub triplets: Vec<Triplet>,
    /// What `coi drift` reported.
    pub report: DriftReport,
}

impl Dataset {
    /// Opens the dataset at `root`.
    pub fn open(root: impl Into<std::path::PathBuf>) -> Result<Self, IndexError> {
        let dir = DataDir::new(root);
        let episodes: Vec<EpisodeEntry> = read_json(&dir.episodes())?;
        let events = EventColumns::read(&dir.events())?;
        let triplets = read_triplets(&dir.triplets())?;
        let report: DriftReport = read_json(&dir.drift())?;
        let n = episodes.len() as u32;
        if let Some(t) = triplets
            .iter()
            .find(|t| t.episode >= n || t.goal >= episodes[t.episode as usize].steps)
        {
            return Err(IndexError::Invalid {
                path: dir.triplets(),
                detail: format!("triplet {t:?} points outside the {n} indexed episodes"),
            });
        }
        Ok(Self {
            dir,
            episodes,
            events,
            triplets,
            report,
        })
    }

    /// Indices of the episodes of `split`.
    pub fn episodes_in(&self, split: Split) -> Vec<u32> {
        (0..self.episodes.len() as u32)
            .filter(|&i| self.episodes[i as usize].split == split)
            .collect()
    }

    /// Triplets of `variant` whose episode is in `split`.
    pub fn triplets(&self, variant: Variant, split: Split) -> Vec<Triplet> {
        self.triplets
            .iter()
            .filter(|t| t.is_in(variant) && self.episodes[t.episode as usize].split == split)
            .copied()
            .collect()
    }

    /// The phrasings a triplet of event `kind` may carry: train phrasings, or the held-out
    /// ones for the generalization test (never for training).
    pub fn phrasings(&self, kind: u8, held_out: bool) -> Vec<String> {
        let Some(name) = EVENT_NAMES.get(kind as usize) else {
            return Vec::new();
        };
        Phrasings::builtin()
            .ok()
            .and_then(|p| p.of(name))
            .map(|p| {
                if held_out {
                    p.held_out.clone()
                } else {
                    p.train.clone()
                }
            })
            .unwrap_or_default()
    }

    /// Loads episode `index` whole (frames included).
    pub fn load_episode(&self, index: u32) -> Result<Episode, ReadError> {
        Episode::load(&self.dir.root.join(&self.episodes[index as usize].path))
    }
}

//! Reading a dataset back: episodes, events, triplets, hindsight pairs and their frames.

use coi_recording::{EVENT_NAMES, Episode, ReadError};
use coi_world::Phrasings;
use ndarray::{Array1, Array4, Axis, s};

use crate::drift::{Triplet, Variant};
use crate::hindsight::{HindsightConfig, HindsightPair, hindsight_pairs};
use crate::index::{DriftReport, EpisodeEntry, EventColumns, IndexError, read_json, read_triplets};
use crate::layout::DataDir;
use crate::parallel::par_map;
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

    /// Hindsight pairs of one epoch over the episodes of `split`.
    pub fn hindsight(&self, split: Split, cfg: &HindsightConfig, epoch: u64) -> Vec<HindsightPair> {
        let episodes: Vec<(u32, u64, u32)> = self
            .episodes_in(split)
            .into_iter()
            .map(|i| {
                let e = &self.episodes[i as usize];
                (i, e.seed, e.steps)
            })
            .collect();
        hindsight_pairs(&episodes, cfg, epoch)
    }

    /// Loads episode `index` whole (frames included).
    pub fn load_episode(&self, index: u32) -> Result<Episode, ReadError> {
        Episode::load(&self.dir.root.join(&self.episodes[index as usize].path))
    }
}

/// Frames and actions of some episodes in memory, for assembling batches.
#[derive(Debug)]
pub struct FrameStore {
    frames: Vec<Option<Array4<u8>>>,
    actions: Vec<Option<Array1<i16>>>,
}

/// A batch of hindsight pairs.
#[derive(Debug)]
pub struct Batch {
    /// `[B, 64, 64, 3]` frames acted on.
    pub obs: Array4<u8>,
    /// `[B, 64, 64, 3]` goal frames (zeros where the goal was dropped).
    pub goal: Array4<u8>,
    /// `[B]` expert actions.
    pub action: Array1<i16>,
    /// `[B]` 1 where a goal is given.
    pub has_goal: Array1<u8>,
}

impl FrameStore {
    /// Loads `episodes` of `data` on up to `jobs` threads.
    pub fn load(data: &Dataset, episodes: &[u32], jobs: usize) -> Result<Self, ReadError> {
        let n = data.episodes.len();
        let mut frames = vec![None; n];
        let mut actions = vec![None; n];
        let loaded = par_map(episodes, jobs, |&i| data.load_episode(i).map(|e| (i, e)));
        for result in loaded {
            let (i, e) = result?;
            frames[i as usize] = Some(e.frame);
            actions[i as usize] = Some(e.action);
        }
        Ok(Self { frames, actions })
    }

    /// The batch of `pairs` (their episodes must be loaded).
    pub fn batch(&self, pairs: &[HindsightPair]) -> Option<Batch> {
        let b = pairs.len();
        let mut obs = Array4::zeros((b, 64, 64, 3));
        let mut goal = Array4::zeros((b, 64, 64, 3));
        let mut action = Array1::zeros(b);
        let mut has_goal = Array1::zeros(b);
        for (row, p) in pairs.iter().enumerate() {
            let frames = self.frames.get(p.episode as usize)?.as_ref()?;
            let actions = self.actions.get(p.episode as usize)?.as_ref()?;
            obs.index_axis_mut(Axis(0), row)
                .assign(&frames.slice(s![p.step as usize, .., .., ..]));
            action[row] = *actions.get(p.step as usize)?;
            if let Some(g) = p.goal {
                goal.index_axis_mut(Axis(0), row)
                    .assign(&frames.slice(s![g as usize, .., .., ..]));
                has_goal[row] = 1;
            }
        }
        Some(Batch {
            obs,
            goal,
            action,
            has_goal,
        })
    }
}

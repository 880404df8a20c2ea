//! `coi drift`'s output: the episode list, all events, the triplets; and reading them back.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use coi_recording::{EVENT_NAMES, Episode, explore_milestones, list_episodes};
use coi_world::Phrasings;
use ndarray::Array1;
use ndarray_npy::{NpzReader, NpzWriter};
use serde::{Deserialize, Serialize};

use crate::drift::{DriftConfig, Dropped, Triplet, Variant, drift_episode};
use crate::layout::DataDir;
use crate::parallel::par_map;
use crate::seeds::Split;

/// Why the index could not be built or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file's content is not what it should be.
    #[error("{path}: {detail}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
}

impl IndexError {
    fn invalid(path: &Path, detail: impl ToString) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            detail: detail.to_string(),
        }
    }
}

/// One indexed episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    /// Its folder, relative to the dataset root.
    pub path: PathBuf,
    /// Crafter world seed.
    pub seed: u64,
    /// Split of the seed.
    pub split: Split,
    /// Recorded steps (frames); the last has no action.
    pub steps: u32,
    /// The rules it ran under.
    pub rules: serde_json::Value,
    /// Whether the player died (the episode ended early).
    pub died: bool,
    /// Steps whose action was a perturbation.
    pub perturbed: u32,
    /// Steps whose action missed its deadline.
    pub missed: u32,
}

/// Seeds per split, as `coi collect` writes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitsFile {
    /// The master seed of the collection.
    pub master_seed: u64,
    /// World seeds of each split.
    pub seeds: BTreeMap<Split, Vec<u64>>,
    /// The evaluation range [start, end) that collection never uses.
    pub evaluation_seeds: [u64; 2],
}

/// An episode that could not be indexed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// The episode folder (relative to the root).
    pub path: PathBuf,
    /// Why, naming the file.
    pub reason: String,
}

/// What `coi drift` did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriftReport {
    /// The parameters.
    pub config: DriftConfig,
    /// Names of event kinds (indices of `events.npz` and `triplets.npz`).
    pub event_names: Vec<String>,
    /// The events that produce triplets (those an instruction can name).
    pub targets: Vec<String>,
    /// Episodes indexed.
    pub episodes: usize,
    /// Frames in them.
    pub frames: u64,
    /// Triplets per variant.
    pub triplets: BTreeMap<String, u64>,
    /// Drifts dropped at episode ends.
    pub dropped: Dropped,
    /// Episodes left out, with the reason.
    pub skipped: Vec<Skipped>,
}

/// Builds the index of every episode under `data`'s blocks, using up to `jobs` threads, and
/// writes it. A damaged episode is skipped and reported, never half-read.
pub fn build(data: &DataDir, cfg: &DriftConfig, jobs: usize) -> Result<DriftReport, IndexError> {
    cfg.validate()
        .map_err(|e| IndexError::invalid(&data.drift(), e))?;
    let splits: SplitsFile = read_json(&data.splits())?;
    let split_of: BTreeMap<u64, Split> = splits
        .seeds
        .iter()
        .flat_map(|(split, seeds)| seeds.iter().map(move |s| (*s, *split)))
        .collect();
    let phrasings =
        Phrasings::builtin().map_err(|e| IndexError::invalid(Path::new("phrasings"), e))?;
    let targets: Vec<u8> = phrasings
        .events()
        .filter_map(|name| EVENT_NAMES.iter().position(|n| n == name))
        .map(|i| i as u8)
        .collect();
    let dirs = list_episodes(&data.blocks());
    let loaded = par_map(&dirs, jobs, |d| Episode::load_without_images(d));
    let mut entries = Vec::new();
    let mut skipped = Vec::new();
    let mut events = EventColumns::default();
    let mut triplets = Vec::new();
    let mut dropped = Dropped::default();
    for (dir, result) in dirs.iter().zip(loaded) {
        let rel = data.relative(dir);
        let episode = match result {
            Ok(e) if e.meta.complete => e,
            Ok(_) => {
                skipped.push(Skipped {
                    path: rel,
                    reason: format!("{}: the episode is not complete", dir.display()),
                });
                continue;
            }
            Err(e) => {
                skipped.push(Skipped {
                    path: rel,
                    reason: e.to_string(),
                });
                continue;
            }
        };
        let Some(&split) = split_of.get(&episode.meta.seed) else {
            return Err(IndexError::invalid(
                &data.splits(),
                format!(
                    "no split lists seed {} of {}",
                    episode.meta.seed,
                    dir.display()
                ),
            ));
        };
        let index = entries.len() as u32;
        let steps = episode.len() as u32;
        let ep_events = episode_events(&episode);
        for &(step, kind, amount) in &ep_events {
            events.push(index, step, kind, amount);
        }
        let pairs: Vec<(u32, u8)> = ep_events.iter().map(|&(s, k, _)| (s, k)).collect();
        let (t, d) = drift_episode(index, episode.meta.seed, steps, &pairs, &targets, cfg);
        triplets.extend(t);
        dropped += d;
        entries.push(EpisodeEntry {
            path: rel,
            seed: episode.meta.seed,
            split,
            steps,
            rules: episode.meta.rules.clone(),
            died: episode.meta.died,
            perturbed: episode.perturbed.iter().map(|&p| u32::from(p)).sum(),
            missed: episode.action_missed.iter().map(|&m| u32::from(m)).sum(),
        });
    }
    std::fs::create_dir_all(data.index()).map_err(|source| IndexError::Io {
        path: data.index(),
        source,
    })?;
    write_json(&data.episodes(), &entries)?;
    events.write(&data.events())?;
    write_triplets(&data.triplets(), &triplets)?;
    let report = DriftReport {
        config: *cfg,
        event_names: EVENT_NAMES.clone(),
        targets: targets
            .iter()
            .map(|&k| EVENT_NAMES[k as usize].clone())
            .collect(),
        episodes: entries.len(),
        frames: entries.iter().map(|e| u64::from(e.steps)).sum(),
        triplets: Variant::ALL
            .iter()
            .map(|v| {
                let n = triplets.iter().filter(|t| t.is_in(*v)).count() as u64;
                (v.name().to_string(), n)
            })
            .collect(),
        dropped,
        skipped,
    };
    write_json(&data.drift(), &report)?;
    Ok(report)
}

/// All events of an episode as (step, kind, amount): the recorded counter events, then the
/// derived `explore` milestones, sorted by step.
pub fn episode_events(episode: &Episode) -> Vec<(u32, u8, u32)> {
    let pos: Vec<[i32; 2]> = episode
        .player_pos
        .outer_iter()
        .map(|r| [r[0], r[1]])
        .collect();
    let ids = episode.instruction_id.to_vec();
    let mut out: Vec<(u32, u8, u32)> = episode
        .event_step
        .iter()
        .zip(&episode.event_kind)
        .zip(&episode.event_amount)
        .map(|((s, k), a)| (*s as u32, *k, *a))
        .chain(
            explore_milestones(&pos, &ids)
                .into_iter()
                .map(|e| (e.step as u32, e.kind, e.amount)),
        )
        .collect();
    out.sort_by_key(|&(s, k, _)| (s, k));
    out
}

/// Column-wise events.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct EventColumns {
    /// Episode index.
    pub episode: Vec<u32>,
    /// Step.
    pub step: Vec<u32>,
    /// Kind (index into the event names).
    pub kind: Vec<u8>,
    /// Amount.
    pub amount: Vec<u32>,
}

impl EventColumns {
    fn push(&mut self, episode: u32, step: u32, kind: u8, amount: u32) {
        self.episode.push(episode);
        self.step.push(step);
        self.kind.push(kind);
        self.amount.push(amount);
    }

    fn write(&self, path: &Path) -> Result<(), IndexError> {
        write_npz(path, |npz| {
            npz.add_array("episode", &Array1::from(self.episode.clone()))?;
            npz.add_array("step", &Array1::from(self.step.clone()))?;
            npz.add_array("kind", &Array1::from(self.kind.clone()))?;
            npz.add_array("amount", &Array1::from(self.amount.clone()))
        })
    }

    /// Reads `events.npz`.
    pub fn read(path: &Path) -> Result<Self, IndexError> {
        let mut npz = open_npz(path)?;
        let c = Self {
            episode: column(&mut npz, path, "episode")?,
            step: column(&mut npz, path, "step")?,
            kind: column(&mut npz, path, "kind")?,
            amount: column(&mut npz, path, "amount")?,
        };
        let n = c.episode.len();
        if [c.step.len(), c.kind.len(), c.amount.len()] != [n; 3] {
            return Err(IndexError::invalid(path, "columns differ in length"));
        }
        Ok(c)
    }

    /// Number of events.
    pub fn len(&self) -> usize {
        self.episode.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }
}

fn write_triplets(path: &Path, t: &[Triplet]) -> Result<(), IndexError> {
    macro_rules! col {
        ($f:ident) => {
            Array1::from(t.iter().map(|x| x.$f).collect::<Vec<_>>())
        };
    }
    write_npz(path, |npz| {
        npz.add_array("episode", &col!(episode))?;
        npz.add_array("obs", &col!(obs))?;
        npz.add_array("goal", &col!(goal))?;
        npz.add_array("event", &col!(event))?;
        npz.add_array("k", &col!(k))?;
        npz.add_array("drift", &col!(drift))?;
        npz.add_array("variants", &col!(variants))
    })
}

/// Reads `triplets.npz`.
pub fn read_triplets(path: &Path) -> Result<Vec<Triplet>, IndexError> {
    let mut npz = open_npz(path)?;
    let episode: Vec<u32> = column(&mut npz, path, "episode")?;
    let obs: Vec<u32> = column(&mut npz, path, "obs")?;
    let goal: Vec<u32> = column(&mut npz, path, "goal")?;
    let event: Vec<u8> = column(&mut npz, path, "event")?;
    let k: Vec<u16> = column(&mut npz, path, "k")?;
    let drift: Vec<i8> = column(&mut npz, path, "drift")?;
    let variants: Vec<u8> = column(&mut npz, path, "variants")?;
    let n = episode.len();
    if [
        obs.len(),
        goal.len(),
        event.len(),
        k.len(),
        drift.len(),
        variants.len(),
    ] != [n; 6]
    {
        return Err(IndexError::invalid(path, "columns differ in length"));
    }
    Ok((0..n)
        .map(|i| Triplet {
            episode: episode[i],
            obs: obs[i],
            goal: goal[i],
            event: event[i],
            k: k[i],
            drift: drift[i],
            variants: variants[i],
        })
        .collect())
}

fn open_npz(path: &Path) -> Result<NpzReader<File>, IndexError> {
    let file = File::open(path).map_err(|source| IndexError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    NpzReader::new(file).map_err(|e| IndexError::invalid(path, e))
}

fn column<A: ndarray_npy::ReadableElement + Clone>(
    npz: &mut NpzReader<File>,
    path: &Path,
    name: &str,
) -> Result<Vec<A>, IndexError> {
    let a: Array1<A> = npz
        .by_name(name)
        .map_err(|e| IndexError::invalid(path, format!("array {name}: {e}")))?;
    Ok(a.to_vec())
}

fn write_npz(
    path: &Path,
    fill: impl FnOnce(&mut NpzWriter<File>) -> Result<(), ndarray_npy::WriteNpzError>,
) -> Result<(), IndexError> {
    let tmp = path.with_extension("npz.tmp");
    let file = File::create(&tmp).map_err(|source| IndexError::Io {
        path: tmp.clone(),
        source,
    })?;
    let mut npz = NpzWriter::new(file);
    fill(&mut npz).map_err(|e| IndexError::invalid(&tmp, e))?;
    npz.finish().map_err(|e| IndexError::invalid(&tmp, e))?;
    rename(&tmp, path)
}

/// Reads a JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, IndexError> {
    let bytes = std::fs::read(path).map_err(|source| IndexError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| IndexError::invalid(path, e))
}

/// Writes a JSON file atomically (temporary name, then rename).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), IndexError> {
    let tmp = path.with_extension("json.tmp");
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| IndexError::invalid(path, e))?;
    std::fs::write(&tmp, bytes).map_err(|source| IndexError::Io {
        path: tmp.clone(),
        source,
    })?;
    rename(&tmp, path)
}

fn rename(from: &Path, to: &Path) -> Result<(), IndexError> {
    std::fs::rename(from, to).map_err(|source| IndexError::Io {
        path: to.to_path_buf(),
        source,
    })
}

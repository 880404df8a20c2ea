//! Reads a recorded episode back, checking every chunk before trusting it.

use std::fs::File;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2, Array3, Array4, ArrayBase, Axis, Data, Dimension, concatenate};
use ndarray_npy::{NpzReader, ReadableElement};

use crate::chunk;
use crate::meta::{EpisodeMeta, META_FILE};

/// Why an episode could not be read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `meta.json` is not valid.
    #[error("{path}: invalid episode metadata: {detail}")]
    Meta {
        /// The file.
        path: PathBuf,
        /// The cause.
        detail: String,
    },
    /// A chunk is truncated, corrupt or inconsistent.
    #[error("{path}: corrupt chunk: {detail}")]
    Chunk {
        /// The file.
        path: PathBuf,
        /// The cause.
        detail: String,
    },
}

/// A whole recorded episode in memory (all chunks concatenated).
#[derive(Debug)]
pub struct Episode {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// Its metadata.
    pub meta: EpisodeMeta,
    /// `[n]` step indices, 0..n without gaps.
    pub step: Array1<u64>,
    /// `[n, 64, 64, 3]` frames.
    pub frame: Array4<u8>,
    /// `[n]` actions, -1 for none.
    pub action: Array1<i16>,
    /// `[n]` 1 where the action missed its deadline.
    pub action_missed: Array1<u8>,
    /// `[n]` 1 where the action was a perturbation.
    pub perturbed: Array1<u8>,
    /// `[n]` instruction ids.
    pub instruction_id: Array1<u32>,
    /// `[n]` the expert's action at each state (DAgger label), -1 for none.
    pub expert_action: Array1<i16>,
    /// `[n]` step the acting goal was made from, -1 for no goal.
    pub goal_step: Array1<i64>,
    /// `[n, 2]` player positions.
    pub player_pos: Array2<i32>,
    /// `[n, 2]` facing.
    pub facing: Array2<i8>,
    /// `[n]` sleeping flags.
    pub sleeping: Array1<u8>,
    /// `[n]` daylight.
    pub daylight: Array1<f32>,
    /// `[n, 16]` inventory.
    pub inventory: Array2<u8>,
    /// `[n, 22]` achievement counters.
    pub achievements: Array2<u32>,
    /// `[n, 64, 64]` semantic windows.
    pub semantic: Array3<u8>,
    /// `[m]` event steps.
    pub event_step: Array1<u64>,
    /// `[m]` event kinds.
    pub event_kind: Array1<u8>,
    /// `[m]` event amounts.
    pub event_amount: Array1<u32>,
    /// `[o]` source steps of the oracle's look-ahead frames (frames stay on disk).
    pub oracle_step: Array1<u64>,
}

struct ChunkArrays {
    step: Array1<u64>,
    frame: Array4<u8>,
    action: Array1<i16>,
    action_missed: Array1<u8>,
    perturbed: Array1<u8>,
    instruction_id: Array1<u32>,
    expert_action: Array1<i16>,
    goal_step: Array1<i64>,
    player_pos: Array2<i32>,
    facing: Array2<i8>,
    sleeping: Array1<u8>,
    daylight: Array1<f32>,
    inventory: Array2<u8>,
    achievements: Array2<u32>,
    semantic: Array3<u8>,
    event_step: Array1<u64>,
    event_kind: Array1<u8>,
    event_amount: Array1<u32>,
    oracle_step: Array1<u64>,
}

impl Episode {
    /// Reads the episode in `dir`: its metadata and every chunk file present (a chunk may be
    /// on disk before the metadata that counts it).
    pub fn load(dir: &Path) -> Result<Self, ReadError> {
        Self::load_with(dir, true)
    }

    /// As [`Episode::load`] but without `frame` and `semantic` (left with 0 rows): for
    /// indexing, which needs only the small per-step arrays and the events.
    pub fn load_without_images(dir: &Path) -> Result<Self, ReadError> {
        Self::load_with(dir, false)
    }

    fn load_with(dir: &Path, images: bool) -> Result<Self, ReadError> {
        let meta_path = dir.join(META_FILE);
        let text = std::fs::read(&meta_path).map_err(|source| ReadError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta: EpisodeMeta = serde_json::from_slice(&text).map_err(|e| ReadError::Meta {
            path: meta_path.clone(),
            detail: e.to_string(),
        })?;
        if meta.format != EpisodeMeta::FORMAT {
            return Err(ReadError::Meta {
                path: meta_path,
                detail: format!("format {} is not {}", meta.format, EpisodeMeta::FORMAT),
            });
        }
        let mut chunks = Vec::new();
        let mut next_step = 0u64;
        for index in 0.. {
            let path = dir.join(chunk::file_name(index));
            if !path.exists() {
                if index < meta.chunks {
                    return Err(ReadError::Chunk {
                        path,
                        detail: format!("missing; meta.json counts {} chunks", meta.chunks),
                    });
                }
                break;
            }
            let arrays = read_chunk(&path, images)?;
            let first = arrays.step.first().copied();
            if first != Some(next_step) {
                return Err(ReadError::Chunk {
                    path,
                    detail: format!("starts at step {first:?}, expected {next_step}"),
                });
            }
            next_step += arrays.step.len() as u64;
            chunks.push(arrays);
        }
        if chunks.is_empty() {
            return Err(ReadError::Chunk {
                path: dir.join(chunk::file_name(0)),
                detail: "the episode has no chunk yet".into(),
            });
        }
        Ok(Self::concat(dir, meta, chunks))
    }

    fn concat(dir: &Path, meta: EpisodeMeta, chunks: Vec<ChunkArrays>) -> Self {
        macro_rules! cat {
            ($field:ident) => {
                cat(chunks.iter().map(|c| c.$field.view()).collect::<Vec<_>>())
            };
        }
        Self {
            dir: dir.to_path_buf(),
            meta,
            step: cat!(step),
            frame: cat!(frame),
            action: cat!(action),
            action_missed: cat!(action_missed),
            perturbed: cat!(perturbed),
            instruction_id: cat!(instruction_id),
            expert_action: cat!(expert_action),
            goal_step: cat!(goal_step),
            player_pos: cat!(player_pos),
            facing: cat!(facing),
            sleeping: cat!(sleeping),
            daylight: cat!(daylight),
            inventory: cat!(inventory),
            achievements: cat!(achievements),
            semantic: cat!(semantic),
            event_step: cat!(event_step),
            event_kind: cat!(event_kind),
            event_amount: cat!(event_amount),
            oracle_step: cat!(oracle_step),
        }
    }

    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.step.len()
    }

    /// Whether no step is recorded (never true for a loaded episode).
    pub fn is_empty(&self) -> bool {
        self.step.is_empty()
    }

    /// Events as (step, name, amount).
    pub fn events(&self) -> Vec<(u64, &str, u32)> {
        self.event_step
            .iter()
            .zip(&self.event_kind)
            .zip(&self.event_amount)
            .map(|((s, k), a)| {
                let name = self
                    .meta
                    .event_names
                    .get(*k as usize)
                    .map_or("unknown", String::as_str);
                (*s, name, *a)
            })
            .collect()
    }
}

fn cat<A: Clone, D: Dimension + ndarray::RemoveAxis>(
    parts: Vec<ndarray::ArrayView<'_, A, D>>,
) -> ndarray::Array<A, D> {
    // All parts were shape-checked against the first axis when read, so this cannot fail.
    concatenate(Axis(0), &parts).unwrap_or_else(|_| unreachable!("shapes checked on read"))
}

fn read_chunk(path: &Path, images: bool) -> Result<ChunkArrays, ReadError> {
    let bad = |detail: String| ReadError::Chunk {
        path: path.to_path_buf(),
        detail,
    };
    let file = File::open(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut npz = NpzReader::new(file).map_err(|e| bad(e.to_string()))?;
    fn get<A: ReadableElement, D: Dimension>(
        npz: &mut NpzReader<File>,
        name: &str,
    ) -> Result<ndarray::Array<A, D>, String> {
        npz.by_name(name).map_err(|e| format!("array {name}: {e}"))
    }
    let step: Array1<u64> = get(&mut npz, "step").map_err(bad)?;
    let n = step.len();
    // Columns that came with DAgger: a chunk recorded before them has no label and no goal.
    let has = |npz: &mut NpzReader<File>, name: &str| {
        npz.names().is_ok_and(|names| {
            names
                .iter()
                .any(|n| n == name || n == &format!("{name}.npy"))
        })
    };
    let dagger = has(&mut npz, "expert_action");
    let arrays = ChunkArrays {
        step,
        frame: if images {
            get(&mut npz, "frame").map_err(bad)?
        } else {
            Array4::zeros((0, 64, 64, 3))
        },
        action: get(&mut npz, "action").map_err(bad)?,
        action_missed: get(&mut npz, "action_missed").map_err(bad)?,
        perturbed: get(&mut npz, "perturbed").map_err(bad)?,
        instruction_id: get(&mut npz, "instruction_id").map_err(bad)?,
        expert_action: if dagger {
            get(&mut npz, "expert_action").map_err(bad)?
        } else {
            Array1::from_elem(n, -1)
        },
        goal_step: if dagger {
            get(&mut npz, "goal_step").map_err(bad)?
        } else {
            Array1::from_elem(n, -1)
        },
        player_pos: get(&mut npz, "player_pos").map_err(bad)?,
        facing: get(&mut npz, "facing").map_err(bad)?,
        sleeping: get(&mut npz, "sleeping").map_err(bad)?,
        daylight: get(&mut npz, "daylight").map_err(bad)?,
        inventory: get(&mut npz, "inventory").map_err(bad)?,
        achievements: get(&mut npz, "achievements").map_err(bad)?,
        semantic: if images {
            get(&mut npz, "semantic").map_err(bad)?
        } else {
            Array3::zeros((0, 64, 64))
        },
        event_step: get(&mut npz, "event_step").map_err(bad)?,
        event_kind: get(&mut npz, "event_kind").map_err(bad)?,
        event_amount: get(&mut npz, "event_amount").map_err(bad)?,
        oracle_step: if dagger {
            get(&mut npz, "oracle_step").map_err(bad)?
        } else {
            Array1::zeros(0)
        },
    };
    check_chunk(&arrays, images).map_err(bad)?;
    Ok(arrays)
}

fn rows<S: Data, D: Dimension>(a: &ArrayBase<S, D>) -> usize {
    a.shape()[0]
}

fn check_chunk(c: &ChunkArrays, images: bool) -> Result<(), String> {
    let n = c.step.len();
    let image_rows = if images { n } else { 0 };
    if n == 0 {
        return Err("no steps".into());
    }
    let per_step = [
        (
            "frame",
            rows(&c.frame) + n - image_rows,
            c.frame.shape()[1..] == [64, 64, 3],
        ),
        ("action", rows(&c.action), true),
        ("action_missed", rows(&c.action_missed), true),
        ("perturbed", rows(&c.perturbed), true),
        ("instruction_id", rows(&c.instruction_id), true),
        ("expert_action", rows(&c.expert_action), true),
        ("goal_step", rows(&c.goal_step), true),
        (
            "player_pos",
            rows(&c.player_pos),
            c.player_pos.shape()[1] == 2,
        ),
        ("facing", rows(&c.facing), c.facing.shape()[1] == 2),
        ("sleeping", rows(&c.sleeping), true),
        ("daylight", rows(&c.daylight), true),
        (
            "inventory",
            rows(&c.inventory),
            c.inventory.shape()[1] == 16,
        ),
        (
            "achievements",
            rows(&c.achievements),
            c.achievements.shape()[1] == 22,
        ),
        (
            "semantic",
            rows(&c.semantic) + n - image_rows,
            c.semantic.shape()[1..] == [64, 64],
        ),
    ];
    for (name, len, shape_ok) in per_step {
        if len != n || !shape_ok {
            return Err(format!(
                "array {name} does not match {n} steps of its shape"
            ));
        }
    }
    if c.step
        .iter()
        .zip(c.step.iter().skip(1))
        .any(|(a, b)| b != &(a + 1))
    {
        return Err("step indices are not consecutive".into());
    }
    let m = c.event_step.len();
    if c.event_kind.len() != m || c.event_amount.len() != m {
        return Err("event arrays differ in length".into());
    }
    Ok(())
}

/// Episode folders under `root` (any folder holding a `meta.json`), sorted by path.
pub fn list_episodes(root: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        if dir.join(META_FILE).is_file() {
            found.push(dir);
            continue;
        }
        if let Ok(entries) = std::fs::read_dir(&dir) {
            stack.extend(
                entries
                    .flatten()
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                    .map(|e| e.path()),
            );
        }
    }
    found.sort();
    found
}

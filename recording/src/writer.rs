//! Writes an episode chunk by chunk; compression and disk writes run on a background thread
//! so the env loop never waits for them.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use coi_protocol::payload::{FRAME_BYTES, SEMANTIC_SIZE, WorldState};
use crossbeam_channel::{Receiver, Sender, bounded};
use ndarray::{Array1, Array2, Array3, Array4};
use ndarray_npy::NpzWriter;

/// Full chunks that may wait for the recorder thread while it writes another: the env never
/// waits for the disk unless it is this far behind. A killed env-bridge therefore loses at
/// most `QUEUED_CHUNKS + 1` full chunks besides the partial one (see `CHUNKS_IN_FLIGHT`).
pub const QUEUED_CHUNKS: usize = 2;

/// Full chunks not yet on disk at worst when the process dies: the queued ones and the one
/// being written.
pub const CHUNKS_IN_FLIGHT: usize = QUEUED_CHUNKS + 1;

use crate::chunk;
use crate::events::{EVENT_NAMES, detect_events};
use crate::meta::{EpisodeMeta, META_FILE};

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file could not be created, written or renamed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The npz encoder failed.
    #[error("encoding {path}: {detail}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The cause.
        detail: String,
    },
    /// The writer thread is gone (it failed earlier or panicked).
    #[error("the recording thread for {0} stopped")]
    ThreadGone(PathBuf),
}

/// One step as the bridge saw it.
#[derive(Debug)]
pub struct StepRow<'a> {
    /// Frame pixels, `[y][x][c]`.
    pub pixels: &'a [u8; FRAME_BYTES],
    /// Privileged state of the same step.
    pub state: &'a WorldState,
    /// Action applied to this frame, `None` for the last frame.
    pub action: Option<u8>,
    /// The action missed its deadline and noop was applied.
    pub missed: bool,
    /// The action was a deliberate perturbation.
    pub perturbed: bool,
    /// Instruction in force (0: none).
    pub instruction_id: u32,
    /// The scripted expert's action for this state under the instruction in force: a
    /// privileged label (DAgger), never shown to the policy; `None` when not labelling.
    pub expert_action: Option<u8>,
    /// Step of the frame the policy's goal was made from (`Action::goal_step`), `None` for
    /// no goal.
    pub goal_step: Option<u64>,
}

#[derive(Debug, Default)]
struct Chunk {
    index: usize,
    first_step: u64,
    step: Vec<u64>,
    frame: Vec<u8>,
    action: Vec<i16>,
    missed: Vec<u8>,
    perturbed: Vec<u8>,
    instruction_id: Vec<u32>,
    expert_action: Vec<i16>,
    goal_step: Vec<i64>,
    player_pos: Vec<i32>,
    facing: Vec<i8>,
    sleeping: Vec<u8>,
    daylight: Vec<f32>,
    inventory: Vec<u8>,
    achievements: Vec<u32>,
    semantic: Vec<u8>,
    event_step: Vec<u64>,
    event_kind: Vec<u8>,
    event_amount: Vec<u32>,
    oracle_step: Vec<u64>,
    oracle_frame: Vec<u8>,
}

impl Chunk {
    fn len(&self) -> usize {
        self.step.len()
    }
}

enum Job {
    Chunk(Box<Chunk>, EpisodeMeta),
    Meta(EpisodeMeta),
}

/// Records one episode into its folder.
#[derive(Debug)]
pub struct EpisodeWriter {
    dir: PathBuf,
    meta: EpisodeMeta,
    chunk: Box<Chunk>,
    last_counters: Option<([u8; 16], [u32; 22])>,
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<Result<(), WriteError>>>,
}

impl EpisodeWriter {
    /// Creates the folder and writes the initial `meta.json`. `meta.steps`, `chunks`,
    /// `complete` and `event_names` are managed by the writer.
    pub fn create(dir: &Path, mut meta: EpisodeMeta) -> Result<Self, WriteError> {
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        meta.format = EpisodeMeta::FORMAT;
        meta.steps = 0;
        meta.chunks = 0;
        meta.complete = false;
        meta.event_names = EVENT_NAMES.clone();
        write_meta(dir, &meta)?;
        let (jobs, queue) = bounded::<Job>(QUEUED_CHUNKS);
        let thread_dir = dir.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || write_jobs(&thread_dir, queue))
            .map_err(|source| WriteError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            meta,
            chunk: Box::default(),
            last_counters: None,
            jobs: Some(jobs),
            thread: Some(thread),
        })
    }

    /// The episode folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Remembers the text of an instruction that is (or was) in force.
    pub fn note_instruction(&mut self, id: u32, text: &str) {
        self.meta.instructions.insert(id, text.to_string());
    }

    /// Appends one step; writes a chunk when it is full.
    pub fn push(&mut self, row: StepRow<'_>) -> Result<(), WriteError> {
        let s = row.state;
        let c = &mut self.chunk;
        if c.len() == 0 {
            c.first_step = s.step;
        }
        c.step.push(s.step);
        c.frame.extend_from_slice(row.pixels);
        c.action.push(row.action.map_or(-1, i16::from));
        c.missed.push(u8::from(row.missed));
        c.perturbed.push(u8::from(row.perturbed));
        c.instruction_id.push(row.instruction_id);
        c.expert_action
            .push(row.expert_action.map_or(-1, i16::from));
        c.goal_step
            .push(row.goal_step.map_or(-1, |s| i64::try_from(s).unwrap_or(-1)));
        c.player_pos.extend_from_slice(&[s.player_x, s.player_y]);
        c.facing.extend_from_slice(&[s.facing_x, s.facing_y]);
        c.sleeping.push(s.sleeping);
        c.daylight.push(s.daylight);
        c.inventory.extend_from_slice(&s.inventory);
        c.achievements.extend_from_slice(&s.achievements);
        c.semantic.extend_from_slice(&s.semantic);
        if let Some((inv, ach)) = &self.last_counters {
            for e in detect_events(s.step, (inv, ach), (&s.inventory, &s.achievements)) {
                c.event_step.push(e.step);
                c.event_kind.push(e.kind);
                c.event_amount.push(e.amount);
            }
        }
        self.last_counters = Some((s.inventory, s.achievements));
        if self.chunk.len() >= self.meta.chunk_steps.max(1) {
            self.flush()?;
        }
        Ok(())
    }

    /// Records an oracle look-ahead frame made from step `source_step` (published before
    /// that step's frame; it lands in the chunk that holds the step).
    pub fn push_oracle(&mut self, source_step: u64, pixels: &[u8; FRAME_BYTES]) {
        self.chunk.oracle_step.push(source_step);
        self.chunk.oracle_frame.extend_from_slice(pixels);
    }

    fn flush(&mut self) -> Result<(), WriteError> {
        if self.chunk.len() == 0 {
            return Ok(());
        }
        let next_index = self.chunk.index + 1;
        let mut chunk = std::mem::take(&mut self.chunk);
        chunk.index = next_index - 1;
        self.chunk.index = next_index;
        self.meta.steps += chunk.len() as u64;
        self.meta.chunks = next_index;
        self.send(Job::Chunk(chunk, self.meta.clone()))
    }

    fn send(&mut self, job: Job) -> Result<(), WriteError> {
        let dir = self.dir.clone();
        let gone = move || WriteError::ThreadGone(dir);
        let jobs = self.jobs.as_ref().ok_or_else(gone.clone())?;
        if jobs.send(job).is_err() {
            // The thread ended early: its own error says why.
            return Err(self.join().err().unwrap_or_else(gone));
        }
        Ok(())
    }

    fn join(&mut self) -> Result<(), WriteError> {
        self.jobs = None;
        match self.thread.take() {
            Some(handle) => handle
                .join()
                .map_err(|_| WriteError::ThreadGone(self.dir.clone()))?,
            None => Ok(()),
        }
    }

    /// Writes what is left, marks the episode complete and waits for the disk.
    pub fn finish(mut self, died: bool) -> Result<EpisodeMeta, WriteError> {
        self.flush()?;
        self.meta.complete = true;
        self.meta.died = died;
        self.send(Job::Meta(self.meta.clone()))?;
        self.join()?;
        Ok(self.meta.clone())
    }
}

impl Drop for EpisodeWriter {
    fn drop(&mut self) {
        // An episode cut short (shutdown, error) keeps every whole chunk; the thread is
        // told to stop and finishes the job it has.
        self.jobs = None;
        if let Some(handle) = self.thread.take() {
            let _ = handle.join();
        }
    }
}

fn write_jobs(dir: &Path, queue: Receiver<Job>) -> Result<(), WriteError> {
    for job in queue {
        match job {
            Job::Chunk(chunk, meta) => {
                write_chunk(dir, *chunk)?;
                write_meta(dir, &meta)?;
            }
            Job::Meta(meta) => write_meta(dir, &meta)?,
        }
    }
    Ok(())
}

/// Writes `path` through a temporary file and a rename, so readers never see half a file.
fn atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), WriteError>,
) -> Result<(), WriteError> {
    let tmp = path.with_extension("tmp");
    write(&tmp)?;
    std::fs::rename(&tmp, path).map_err(|source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn write_meta(dir: &Path, meta: &EpisodeMeta) -> Result<(), WriteError> {
    let path = dir.join(META_FILE);
    atomically(&path, |tmp| {
        let text = serde_json::to_vec_pretty(meta).map_err(|e| WriteError::Encode {
            path: path.clone(),
            detail: e.to_string(),
        })?;
        std::fs::write(tmp, text).map_err(|source| WriteError::Io {
            path: tmp.to_path_buf(),
            source,
        })
    })
}

fn write_chunk(dir: &Path, c: Chunk) -> Result<(), WriteError> {
    let path = dir.join(chunk::file_name(c.index));
    let enc = |e: &dyn std::fmt::Display| WriteError::Encode {
        path: path.clone(),
        detail: e.to_string(),
    };
    let n = c.len();
    let s = SEMANTIC_SIZE;
    let frame = Array4::from_shape_vec((n, 64, 64, 3), c.frame).map_err(|e| enc(&e))?;
    let player_pos = Array2::from_shape_vec((n, 2), c.player_pos).map_err(|e| enc(&e))?;
    let facing = Array2::from_shape_vec((n, 2), c.facing).map_err(|e| enc(&e))?;
    let inventory = Array2::from_shape_vec((n, 16), c.inventory).map_err(|e| enc(&e))?;
    let achievements = Array2::from_shape_vec((n, 22), c.achievements).map_err(|e| enc(&e))?;
    let semantic = Array3::from_shape_vec((n, s, s), c.semantic).map_err(|e| enc(&e))?;
    let oracle_frame = Array4::from_shape_vec((c.oracle_step.len(), 64, 64, 3), c.oracle_frame)
        .map_err(|e| enc(&e))?;
    atomically(&path, |tmp| {
        let io = |source| WriteError::Io {
            path: tmp.to_path_buf(),
            source,
        };
        let file = File::create(tmp).map_err(io)?;
        let mut npz = NpzWriter::new_compressed(BufWriter::new(file));
        macro_rules! add {
            ($name:literal, $array:expr) => {
                npz.add_array($name, &$array).map_err(|e| enc(&e))?
            };
        }
        add!("step", Array1::from(c.step));
        add!("frame", frame);
        add!("action", Array1::from(c.action));
        add!("action_missed", Array1::from(c.missed));
        add!("perturbed", Array1::from(c.perturbed));
        add!("instruction_id", Array1::from(c.instruction_id));
        add!("expert_action", Array1::from(c.expert_action));
        add!("goal_step", Array1::from(c.goal_step));
        add!("player_pos", player_pos);
        add!("facing", facing);
        add!("sleeping", Array1::from(c.sleeping));
        add!("daylight", Array1::from(c.daylight));
        add!("inventory", inventory);
        add!("achievements", achievements);
        add!("semantic", semantic);
        add!("event_step", Array1::from(c.event_step));
        add!("event_kind", Array1::from(c.event_kind));
        add!("event_amount", Array1::from(c.event_amount));
        add!("oracle_step", Array1::from(c.oracle_step));
        add!("oracle_frame", oracle_frame);
        let mut file = npz.finish().map_err(|e| enc(&e))?;
        std::io::Write::flush(&mut file).map_err(io)
    })
}

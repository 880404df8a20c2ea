//! Per-episode results: JSON and a PNG strip of frames above imaginations.

use std::path::Path;

use anyhow::Context;
use coi_protocol::payload::{FRAME_BYTES, FRAME_HEIGHT, FRAME_WIDTH};
use image::{Rgb, RgbImage};
use serde::Serialize;

/// One instruction's stretch of an episode.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    /// The instruction text.
    pub instruction: String,
    /// The task it maps to (`null` if none).
    pub task: Option<coi_policy::Task>,
    /// First step under this instruction.
    pub start_step: u64,
    /// Last step seen under it.
    pub end_step: u64,
    /// Steps from the start to the first success, if it succeeded.
    pub steps_to_success: Option<u64>,
    /// Units gained during the segment: achievement counts, or for explore the largest
    /// distance in tiles from where the segment started.
    pub units: f64,
}

/// A restart the supervisor performed, and how fast the process was useful again.
#[derive(Debug, Clone, Serialize)]
pub struct Restart {
    /// Which process.
    pub process: String,
    /// Env step at which it was found dead.
    pub at_step: u64,
    /// Why it ended.
    pub status: String,
    /// Milliseconds from its restart to its first output (a goal or an action), if any.
    pub first_output_ms: Option<f64>,
}

/// Everything one episode produced.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EpisodeResult {
    /// Episode index.
    pub episode: u64,
    /// World seed.
    pub seed: u64,
    /// Frames the supervisor saw (it may skip some under load; the recording has all).
    pub frames_seen: u64,
    /// Last step.
    pub steps: u64,
    /// Frames whose action missed the lockstep deadline (noop applied).
    pub missed_actions: u64,
    /// Actions the policy sent.
    pub actions: u64,
    /// Actions sent before the policy held any goal (acting never waits for the first one).
    pub actions_before_first_goal: u64,
    /// Actions sent without a goal after the policy had held one (it keeps its last goal, so
    /// this stays 0 even while the imaginator is down).
    pub actions_that_lost_their_goal: u64,
    /// Distinct goals the policy acted on.
    pub goals_acted_on: u64,
    /// Goals published during the episode (with an embedding).
    pub goals: u64,
    /// Goals published without an embedding (only the `delay` stand-in makes them).
    pub empty_goals: u64,
    /// The distinct sizes of the published goals' embeddings (the policy's `goal_dim`).
    pub goal_dims: std::collections::BTreeSet<u32>,
    /// The smallest L2 norm of a published goal embedding (0 would be "no goal").
    pub smallest_goal_norm: Option<f64>,
    /// Whether the player died.
    pub died: bool,
    /// Seconds from the first frame's render to the last frame's (the env loop's own clock).
    pub env_seconds: f64,
    /// Frames per second of the env loop over the episode (`steps / env_seconds`).
    pub env_fps: f64,
    /// The instruction schedule as it played out.
    pub segments: Vec<Segment>,
    /// Restarts during the episode.
    pub restarts: Vec<Restart>,
    /// Refusals reported by the processes (e.g. invalid instructions).
    pub refusals: Vec<String>,
    /// File name of the strip image.
    pub strip: Option<String>,
}

/// Frames sampled for the strip, each with the newest imagination at that time.
#[derive(Debug, Default)]
pub struct Strip {
    pairs: Vec<(Pixels, Option<Pixels>)>,
}

type Pixels = Box<[u8; FRAME_BYTES]>;

/// Most pairs in one strip.
const MAX_PAIRS: usize = 16;
const SCALE: u32 = 2;
const GAP: u32 = 4;

impl Strip {
    /// Adds a pair (keeps every other one once full, so the strip spans the episode).
    pub fn push(&mut self, frame: &[u8; FRAME_BYTES], imagination: Option<&[u8; FRAME_BYTES]>) {
        if self.pairs.len() >= MAX_PAIRS {
            let kept: Vec<_> = self.pairs.drain(..).step_by(2).collect();
            self.pairs = kept;
        }
        self.pairs
            .push((Box::new(*frame), imagination.map(|i| Box::new(*i))));
    }

    /// Writes the strip: frames in the top row, the imagination in force below each.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let (w, h) = (FRAME_WIDTH as u32 * SCALE, FRAME_HEIGHT as u32 * SCALE);
        let cols = self.pairs.len().max(1) as u32;
        let mut img =
            RgbImage::from_pixel(cols * (w + GAP) + GAP, 2 * h + 3 * GAP, Rgb([32, 32, 32]));
        for (i, (frame, imagination)) in self.pairs.iter().enumerate() {
            let x0 = GAP + i as u32 * (w + GAP);
            blit(&mut img, frame, x0, GAP);
            match imagination {
                Some(im) => blit(&mut img, im, x0, 2 * GAP + h),
                None => fill(&mut img, x0, 2 * GAP + h, w, h, Rgb([90, 90, 90])),
            }
        }
        img.save(path)
            .with_context(|| format!("writing {}", path.display()))
    }
}

fn blit(img: &mut RgbImage, pixels: &[u8; FRAME_BYTES], x0: u32, y0: u32) {
    for y in 0..FRAME_HEIGHT as u32 * SCALE {
        for x in 0..FRAME_WIDTH as u32 * SCALE {
            let i = (((y / SCALE) as usize) * FRAME_WIDTH + (x / SCALE) as usize) * 3;
            img.put_pixel(
                x0 + x,
                y0 + y,
                Rgb([pixels[i], pixels[i + 1], pixels[i + 2]]),
            );
        }
    }
}

fn fill(img: &mut RgbImage, x0: u32, y0: u32, w: u32, h: u32, color: Rgb<u8>) {
    for y in 0..h {
        for x in 0..w {
            img.put_pixel(x0 + x, y0 + y, color);
        }
    }
}

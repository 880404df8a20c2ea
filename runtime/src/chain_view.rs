//! Pictures of an episode's chain of imaginations.
//!
//! - The PNG strip: one column per sampled imagination — the frame it was imagined from, the
//!   imagination, and the real frame `k` steps later (what the imagination should look like).
//!   Without an imaginator the strip is frames alone, one every `strip_every` steps.
//! - The GIF (task `gif_every`): the episode as the policy saw it, frame | imagination in force.

use std::collections::VecDeque;
use std::path::Path;

use coi_protocol::payload::{FRAME_BYTES, FRAME_HEIGHT, FRAME_WIDTH};
use image::{Delay, Frame as GifFrame, Rgb, RgbImage, Rgba, RgbaImage};

use crate::error::RunError;

type Pixels = Box<[u8; FRAME_BYTES]>;

/// Frames kept for the imaginations still to come (12 KB each): a slow imaginator in lockstep
/// answers a frame hundreds of frames later, and its column needs that frame.
const RECENT_FRAMES: u64 = 1024;
/// Most columns in one strip (every other one is dropped when full, so it spans the episode).
const MAX_COLUMNS: usize = 16;
const SCALE: u32 = 2;
const GAP: u32 = 4;
const BACKGROUND: Rgb<u8> = Rgb([32, 32, 32]);
const MISSING: Rgb<u8> = Rgb([90, 90, 90]);

/// One strip column.
#[derive(Debug)]
struct Column {
    frame: Pixels,
    imagination: Option<Pixels>,
    later: Option<Pixels>,
}

/// An imagination waiting for the real frame `k` steps after its source.
#[derive(Debug)]
struct Pending {
    target_step: u64,
    column: Column,
}

/// Collects an episode's strip and GIF as frames and imaginations arrive.
#[derive(Debug)]
pub struct ChainView {
    /// Steps between strip columns.
    every: u64,
    /// Steps from an imagination's source frame to the frame it is compared with.
    horizon: u64,
    imagining: bool,
    gif_every: Option<u64>,
    recent: VecDeque<(u64, Pixels)>,
    pending: Vec<Pending>,
    columns: Vec<Column>,
    next_column_step: u64,
    imagination: Option<Pixels>,
    gif: Vec<RgbaImage>,
}

impl ChainView {
    /// `imagining`: an imaginator runs (every `horizon` frames); `gif_every`: keep every n-th
    /// frame for the GIF.
    pub fn new(every: u64, horizon: u64, imagining: bool, gif_every: Option<u64>) -> Self {
        Self {
            every: every.max(1),
            horizon: horizon.max(1),
            imagining,
            gif_every: gif_every.filter(|&n| n > 0),
            recent: VecDeque::new(),
            pending: Vec::new(),
            columns: Vec::new(),
            next_column_step: 0,
            imagination: None,
            gif: Vec::new(),
        }
    }

    fn add_column(&mut self, column: Column) {
        if self.columns.len() >= MAX_COLUMNS {
            let kept: Vec<_> = self.columns.drain(..).step_by(2).collect();
            self.columns = kept;
            self.every *= 2;
        }
        self.columns.push(column);
    }

    /// A frame of the episode at `step`.
    pub fn on_frame(&mut self, step: u64, pixels: &[u8; FRAME_BYTES]) {
        let frame = Box::new(*pixels);
        let (done, waiting): (Vec<_>, Vec<_>) = std::mem::take(&mut self.pending)
            .into_iter()
            .partition(|p| p.target_step <= step);
        self.pending = waiting;
        for mut p in done {
            p.column.later = Some(frame.clone());
            self.add_column(p.column);
        }
        if !self.imagining && step >= self.next_column_step {
            self.add_column(Column {
                frame: frame.clone(),
                imagination: None,
                later: None,
            });
            self.next_column_step = step + self.every;
        }
        if let Some(n) = self.gif_every
            && step.is_multiple_of(n)
        {
            self.gif
                .push(gif_frame(&frame, self.imagination.as_deref()));
        }
        self.recent.push_back((step, frame));
        while self.recent.len() as u64 > (2 * self.horizon + 4).max(RECENT_FRAMES) {
            self.recent.pop_front();
        }
    }

    /// An imagination made from the frame at `source_step`.
    pub fn on_imagination(&mut self, source_step: u64, pixels: &[u8; FRAME_BYTES]) {
        let imagination = Box::new(*pixels);
        self.imagination = Some(imagination.clone());
        if source_step < self.next_column_step {
            return;
        }
        let Some((_, frame)) = self.recent.iter().find(|(s, _)| *s == source_step) else {
            return;
        };
        self.pending.push(Pending {
            target_step: source_step + self.horizon,
            column: Column {
                frame: frame.clone(),
                imagination: Some(imagination),
                later: None,
            },
        });
        self.next_column_step = source_step + self.every;
    }

    /// Writes the strip to `png` and, when asked for, the GIF to `gif`.
    pub fn save(mut self, png: &Path, gif: &Path) -> Result<(), RunError> {
        for p in std::mem::take(&mut self.pending) {
            self.add_column(p.column); // the episode ended first: no later frame
        }
        self.strip()
            .save(png)
            .map_err(|e| RunError::Picture(png.to_path_buf(), e))?;
        if !self.gif.is_empty() {
            let file = std::fs::File::create(gif).map_err(RunError::io("creating", gif))?;
            let gif_error = |e| RunError::Picture(gif.to_path_buf(), e);
            let mut encoder = image::codecs::gif::GifEncoder::new_with_speed(file, 10);
            encoder
                .set_repeat(image::codecs::gif::Repeat::Infinite)
                .map_err(gif_error)?;
            let delay = Delay::from_numer_denom_ms(100, 1);
            encoder
                .encode_frames(
                    self.gif
                        .into_iter()
                        .map(|f| GifFrame::from_parts(f, 0, 0, delay)),
                )
                .map_err(gif_error)?;
        }
        Ok(())
    }

    fn strip(&self) -> RgbImage {
        let (w, h) = (FRAME_WIDTH as u32 * SCALE, FRAME_HEIGHT as u32 * SCALE);
        let cols = self.columns.len().max(1) as u32;
        let rows = if self.imagining { 3 } else { 1 };
        let mut img =
            RgbImage::from_pixel(cols * (w + GAP) + GAP, rows * (h + GAP) + GAP, BACKGROUND);
        for (i, c) in self.columns.iter().enumerate() {
            let x0 = GAP + i as u32 * (w + GAP);
            blit(&mut img, &c.frame, x0, GAP);
            if self.imagining {
                for (row, pixels) in [(1, &c.imagination), (2, &c.later)] {
                    let y0 = GAP + row * (h + GAP);
                    match pixels {
                        Some(p) => blit(&mut img, p, x0, y0),
                        None => fill(&mut img, x0, y0, w, h, MISSING),
                    }
                }
            }
        }
        img
    }
}

fn gif_frame(frame: &[u8; FRAME_BYTES], imagination: Option<&[u8; FRAME_BYTES]>) -> RgbaImage {
    let (w, h) = (FRAME_WIDTH as u32 * SCALE, FRAME_HEIGHT as u32 * SCALE);
    let mut img = RgbImage::from_pixel(2 * w + 3 * GAP, h + 2 * GAP, BACKGROUND);
    blit(&mut img, frame, GAP, GAP);
    match imagination {
        Some(p) => blit(&mut img, p, 2 * GAP + w, GAP),
        None => fill(&mut img, 2 * GAP + w, GAP, w, h, MISSING),
    }
    RgbaImage::from_fn(img.width(), img.height(), |x, y| {
        let Rgb([r, g, b]) = *img.get_pixel(x, y);
        Rgba([r, g, b, 255])
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    fn solid(v: u8) -> [u8; FRAME_BYTES] {
        [v; FRAME_BYTES]
    }

    #[test]
    fn a_column_pairs_an_imagination_with_its_source_and_the_frame_k_later() {
        let mut view = ChainView::new(5, 3, true, None);
        for step in 0..10u64 {
            view.on_frame(step, &solid(step as u8));
            if step == 2 {
                view.on_imagination(1, &solid(200));
            }
        }
        assert_eq!(view.columns.len(), 1);
        let c = &view.columns[0];
        assert_eq!(c.frame[0], 1, "the frame it was imagined from");
        assert_eq!(c.imagination.as_ref().map(|p| p[0]), Some(200));
        assert_eq!(c.later.as_ref().map(|p| p[0]), Some(4), "source step + k");
    }

    #[test]
    fn the_strip_keeps_spanning_the_episode_when_full() {
        let mut view = ChainView::new(1, 1, false, None);
        for step in 0..100u64 {
            view.on_frame(step, &solid(step as u8));
        }
        assert!(view.columns.len() <= MAX_COLUMNS);
        let last = view.columns.last().map(|c| c.frame[0]);
        assert!(
            last >= Some(90),
            "the strip reaches the episode's end: {last:?}"
        );
    }
}

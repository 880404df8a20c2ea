use iceoryx2::prelude::*;

use super::frame::FRAME_BYTES;

/// An imagined sub-goal image, published by `imaginator-proc` on service `imagination`.
///
/// Size 12,344 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Imagination")]
#[repr(C)]
pub struct Imagination {
    /// Sequence number; equals the [`super::Goal::seq`] published with it.
    pub seq: u64,
    /// Episode of the frame it was imagined from.
    pub source_episode: u64,
    /// Step of the frame it was imagined from.
    pub source_step: u64,
    /// When imagining started, monotonic ns.
    pub started_ns: u64,
    /// When imagining finished, monotonic ns (`finished_ns - started_ns` is its cost).
    pub finished_ns: u64,
    /// Instruction id it was imagined for.
    pub instruction_id: u32,
    /// [`super::GoalProducer`] as its `u32` value.
    pub producer: u32,
    /// RGB pixels, 64×64, row-major `[y][x][c]`, the same layout as [`super::Frame::pixels`].
    pub pixels: [u8; FRAME_BYTES],
}

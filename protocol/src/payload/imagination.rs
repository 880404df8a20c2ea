use iceoryx2::prelude::*;

use super::frame::FRAME_BYTES;

/// An imagined sub-goal image, published by `imaginator-proc` on service `coi/imagination`.
///
/// Size 12,336 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Imagination")]
#[repr(C)]
pub struct Imagination {
    /// Offset 0, `u64`. Sequence number; equals the [`super::Goal::seq`] published with it.
    pub seq: u64,
    /// Offset 8, `u64`. Episode of the frame it was imagined from.
    pub source_episode: u64,
    /// Offset 16, `u64`. Step of the frame it was imagined from.
    pub source_step: u64,
    /// Offset 24, `u64`. When imagining started, monotonic ns.
    pub started_ns: u64,
    /// Offset 32, `u64`. When imagining finished, monotonic ns (`finished_ns - started_ns` is its
    /// cost).
    pub finished_ns: u64,
    /// Offset 40, `u32`. Instruction id it was imagined for.
    pub instruction_id: u32,
    /// Offset 44, `u32`. [`super::GoalProducer`] as its `u32` value.
    pub producer: u32,
    /// Offset 48, `[u8; 12288]`. RGB pixels, 64×64, row-major `[y][x][c]`, the same layout as
    /// [`super::Frame::pixels`].
    pub pixels: [u8; FRAME_BYTES],
}

assert_layout!(Imagination, size 12_336, align 8, {
    seq: 0,
    source_episode: 8,
    source_step: 16,
    started_ns: 24,
    finished_ns: 32,
    instruction_id: 40,
    producer: 44,
    pixels: 48,
});

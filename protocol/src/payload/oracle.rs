use iceoryx2::prelude::*;

use super::frame::FRAME_BYTES;

/// The privileged oracle's sub-goal, published by `env-bridge` on service `coi/oracle` (evaluation
/// only): the frame the scripted expert reaches `horizon` steps after the source step, made by
/// stepping a copy of the world. `imaginator-proc`'s `oracle` producer turns it into a goal.
///
/// Size 12,320 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::OracleFrame")]
#[repr(C)]
pub struct OracleFrame {
    /// Offset 0, `u64`. Episode of the source frame.
    pub source_episode: u64,
    /// Offset 8, `u64`. Step of the source frame (the copy starts there).
    pub source_step: u64,
    /// Offset 16, `u64`. Steps the expert took on the copy (fewer than asked if the copy's episode
    /// ended).
    pub steps: u64,
    /// Offset 24, `u32`. Instruction id the expert followed.
    pub instruction_id: u32,
    /// Offset 28, `u32`. Padding, always 0.
    pub reserved: u32,
    /// Offset 32, `[u8; 12288]`. RGB pixels, 64×64, row-major `[y][x][c]`, as in
    /// [`super::Frame::pixels`].
    pub pixels: [u8; FRAME_BYTES],
}

assert_layout!(OracleFrame, size 12_320, align 8, {
    source_episode: 0,
    source_step: 8,
    steps: 16,
    instruction_id: 24,
    reserved: 28,
    pixels: 32,
});

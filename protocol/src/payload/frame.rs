use iceoryx2::prelude::*;

/// Width of a frame in pixels.
pub const FRAME_WIDTH: usize = 64;
/// Height of a frame in pixels.
pub const FRAME_HEIGHT: usize = 64;
/// Colour channels of a frame (R, G, B).
pub const FRAME_CHANNELS: usize = 3;
/// Bytes of one frame's pixels.
pub const FRAME_BYTES: usize = FRAME_WIDTH * FRAME_HEIGHT * FRAME_CHANNELS;

/// One rendered Crafter observation, published by `env-bridge` on service `coi/frame`.
///
/// Size 12,336 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Frame")]
#[repr(C)]
pub struct Frame {
    /// Offset 0, `u64`. Episode counter of this env-bridge run, starting at 0.
    pub episode: u64,
    /// Offset 8, `u64`. Step within the episode: 0 is the observation after reset, step `s` the
    /// observation after the `s`-th action.
    pub step: u64,
    /// Offset 16, `u64`. World seed of the episode (Crafter's `Env(seed=...)`).
    pub seed: u64,
    /// Offset 24, `u64`. When Crafter finished rendering this frame, monotonic ns.
    pub rendered_ns: u64,
    /// Offset 32, `u64`. When the sample was sent, monotonic ns (rendered → sent is the bridge's
    /// own overhead).
    pub sent_ns: u64,
    /// Offset 40, `u32`. Bit flags: [`Frame::EPISODE_START`], [`Frame::EPISODE_END`],
    /// [`Frame::PLAYER_DIED`].
    pub flags: u32,
    /// Offset 44, `u32`. Id of the instruction in force when this frame was rendered (0 = none
    /// yet).
    pub instruction_id: u32,
    /// Offset 48, `[u8; 12288]`. RGB pixels, row-major `[y][x][c]`, `c` in R, G, B order, 0..=255.
    /// Rows 0–48 show the 9×7-tile world view (7 px per tile, the player at tile column 4, row 3);
    /// rows 49–62 the inventory.
    pub pixels: [u8; FRAME_BYTES],
}

assert_layout!(Frame, size 12_336, align 8, {
    episode: 0,
    step: 8,
    seed: 16,
    rendered_ns: 24,
    sent_ns: 32,
    flags: 40,
    instruction_id: 44,
    pixels: 48,
});

impl Frame {
    /// The first frame of an episode (the observation after reset).
    pub const EPISODE_START: u32 = 1;
    /// The last frame of an episode: no action is applied to it.
    pub const EPISODE_END: u32 = 2;
    /// The episode ended because the player's health reached 0.
    pub const PLAYER_DIED: u32 = 4;

    /// Whether this is the first frame of its episode.
    pub fn is_start(&self) -> bool {
        self.flags & Self::EPISODE_START != 0
    }

    /// Whether this is the last frame of its episode.
    pub fn is_end(&self) -> bool {
        self.flags & Self::EPISODE_END != 0
    }

    /// The pixel at `(x, y)` as `[r, g, b]`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * FRAME_WIDTH + x) * FRAME_CHANNELS;
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }
}

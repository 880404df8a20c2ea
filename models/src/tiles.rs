//! Crafter frames as tile tokens, lighting factored out: the twin of
//! `training/coi_training/tiles.py` (same file, same results, checked by golden vectors).
//!
//! A 64×64 frame is a 9×9 grid of 7-px tiles (row and column 63 are black): rows 0–6 are the
//! world view with the player at column 4, row 3; rows 7–8 are 18 inventory slots, slot `i`
//! showing item `i` of Crafter's inventory order. Tokens name *unlit* tiles of a codebook grown
//! over play frames; a frame's lighting mode (daylight level, sleeping) is estimated from the
//! player's tile — the vignette's centre, where Crafter's night noise vanishes — and re-applied
//! on decode.

use std::path::Path;

use candle_core::Tensor;

use crate::weights::{Checkpoint, WeightsError};

/// Tiles per side of the grid.
pub const GRID: usize = 9;
/// Pixels per tile side.
pub const TILE: usize = 7;
/// Rows of the world view.
pub const WORLD_ROWS: usize = 7;
/// Tiles of the world view.
pub const WORLD_TILES: usize = GRID * WORLD_ROWS;
/// Tiles of a frame.
pub const TILES: usize = GRID * GRID;
/// The player's tile.
pub const PLAYER: usize = 3 * GRID + 4;
/// Slot `i` of the inventory rows shows item `i` of this order.
pub use coi_protocol::payload::INVENTORY_ITEMS;
/// Counts a slot can show (Crafter draws 0–9).
pub const COUNTS: usize = 10;
const TILE_BYTES: usize = TILE * TILE * 3;
const FRAME_SIDE: usize = 64;

/// How Crafter lit a frame's world view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Daylight in [0, 1]; 1 is unlit.
    pub daylight: f32,
    /// The player sleeps (the view is desaturated and tinted).
    pub sleeping: bool,
}

impl Lighting {
    /// Constant daylight, awake: the frame is the unlit render.
    pub const UNLIT: Self = Self {
        daylight: 1.0,
        sleeping: false,
    };
}

/// Pillow's `ImageEnhance.Color(img).enhance(factor)` on one pixel for 0 ≤ factor ≤ 1: a blend
/// with its `L` conversion, in f32, truncated as Pillow's C code does.
fn desaturate(p: [u8; 3], factor: f32) -> [u8; 3] {
    let [r, g, b] = p.map(u32::from);
    let gray = ((r * 19595 + g * 38470 + b * 7471 + 0x8000) >> 16) as f32;
    p.map(|x| (gray + factor * (f32::from(x) - gray)) as u8)
}

/// Crafter's lighting of one world-view pixel, without the night noise (`LocalView._light`,
/// then `_sleep`).
pub fn light(p: [u8; 3], lighting: Lighting) -> [u8; 3] {
    let d = f64::from(lighting.daylight);
    let night = desaturate(p, 0.4);
    let tint = [0.0, 16.0, 64.0];
    let mut lit = [0.0f64; 3];
    for c in 0..3 {
        let n = 0.5 * f64::from(night[c]) + 0.5 * tint[c];
        lit[c] = d * f64::from(p[c]) + (1.0 - d) * n;
    }
    if lighting.sleeping {
        let gray = desaturate(lit.map(|x| x as u8), 0.0);
        let tint = [0.0, 0.0, 16.0];
        for c in 0..3 {
            lit[c] = 0.5 * f64::from(gray[c]) + 0.5 * tint[c];
        }
    }
    lit.map(|x| x as u8)
}

fn light_tile(code: &[u8; TILE_BYTES], lighting: Lighting) -> [u8; TILE_BYTES] {
    let mut out = [0u8; TILE_BYTES];
    for (o, p) in out.chunks_exact_mut(3).zip(code.chunks_exact(3)) {
        o.copy_from_slice(&light([p[0], p[1], p[2]], lighting));
    }
    out
}

/// Lights the world view of an unlit frame (`[y][x][c]`, 64×64) in place, as Crafter would
/// under `lighting` (without the night noise); the inventory rows stay unlit.
pub fn light_world(frame: &mut [u8], lighting: Lighting) {
    if lighting == Lighting::UNLIT {
        return;
    }
    for y in 0..WORLD_ROWS * TILE {
        for x in 0..GRID * TILE {
            let i = (y * FRAME_SIDE + x) * 3;
            let p = light([frame[i], frame[i + 1], frame[i + 2]], lighting);
            frame[i..i + 3].copy_from_slice(&p);
        }
    }
}

/// The tile `t` of a frame, `[y][x][c]` bytes.
fn tile_of(frame: &[u8], t: usize) -> [u8; TILE_BYTES] {
    let (row, col) = (t / GRID, t % GRID);
    let mut out = [0u8; TILE_BYTES];
    for y in 0..TILE {
        let src = ((row * TILE + y) * FRAME_SIDE + col * TILE) * 3;
        out[y * TILE * 3..(y + 1) * TILE * 3].copy_from_slice(&frame[src..src + TILE * 3]);
    }
    out
}

fn distance(a: &[u8], b: &[u8]) -> u64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = i64::from(x) - i64::from(y);
            (d * d) as u64
        })
        .sum()
}

/// The codebook, its lit variants and the inventory slot tables (`tiles.safetensors`).
#[derive(Debug)]
pub struct Tokenizer {
    codes: Vec<[u8; TILE_BYTES]>,
    player: Vec<usize>,
    modes: Vec<Lighting>,
    /// `lit[mode][code]`: each code under each lighting mode.
    lit: Vec<Vec<[u8; TILE_BYTES]>>,
    /// `[slot][code]`: the count a code shows in a slot, −1 where never seen there.
    slot_count: Vec<Vec<i64>>,
    /// `[slot][count]`: the code drawn for a count, −1 where never seen.
    slot_code: Vec<Vec<i64>>,
}

fn tensor_vec<T: candle_core::WithDType>(
    ckpt: &Checkpoint,
    name: &str,
) -> Result<(Vec<T>, Vec<usize>), WeightsError> {
    let t: &Tensor = ckpt.get(name)?;
    let dims = t.dims().to_vec();
    let v = t
        .flatten_all()
        .and_then(|t| t.to_vec1::<T>())
        .map_err(|e| ckpt.model_error(e))?;
    Ok((v, dims))
}

impl Tokenizer {
    /// Opens `tiles.safetensors`, refusing a file whose tables disagree with its codebook.
    pub fn open(path: &Path) -> Result<Self, WeightsError> {
        let ckpt = Checkpoint::open(path)?;
        let bad = |detail: String| WeightsError::Model {
            path: path.to_path_buf(),
            detail,
        };
        let (codes, dims) = tensor_vec::<u8>(&ckpt, "codes")?;
        if dims.len() != 4 || dims[1..] != [TILE, TILE, 3] {
            return Err(bad(format!(
                "tensor codes: shape {dims:?}, not [C, 7, 7, 3]"
            )));
        }
        let n = dims[0];
        let codes: Vec<[u8; TILE_BYTES]> = codes
            .chunks_exact(TILE_BYTES)
            .map(|c| c.try_into().unwrap_or([0; TILE_BYTES]))
            .collect();
        let (player, _) = tensor_vec::<u8>(&ckpt, "player")?;
        let (levels, _) = tensor_vec::<f32>(&ckpt, "levels")?;
        let (slot_count, sc_dims) = tensor_vec::<i64>(&ckpt, "slot_count")?;
        let (slot_code, sk_dims) = tensor_vec::<i64>(&ckpt, "slot_code")?;
        let slots = TILES - WORLD_TILES;
        if player.len() != n || sc_dims != [slots, n] || sk_dims != [slots, COUNTS] {
            return Err(bad(format!(
                "tensors player / slot_count / slot_code: shapes [{}] {sc_dims:?} {sk_dims:?} do not fit {n} codes",
                player.len()
            )));
        }
        if slot_code.iter().any(|&c| c >= n as i64) {
            return Err(bad("tensor slot_code: a code outside the codebook".into()));
        }
        let modes: Vec<Lighting> = [false, true]
            .into_iter()
            .flat_map(|sleeping| {
                levels
                    .iter()
                    .map(move |&daylight| Lighting { daylight, sleeping })
            })
            .collect();
        let lit = modes
            .iter()
            .map(|&m| codes.iter().map(|code| light_tile(code, m)).collect())
            .collect();
        Ok(Self {
            codes,
            player: (0..n).filter(|&i| player[i] != 0).collect(),
            modes,
            lit,
            slot_count: slot_count.chunks_exact(n).map(<[i64]>::to_vec).collect(),
            slot_code: slot_code
                .chunks_exact(COUNTS)
                .map(<[i64]>::to_vec)
                .collect(),
        })
    }

    /// Every lighting mode: each daylight level awake, then each asleep.
    pub fn modes(&self) -> &[Lighting] {
        &self.modes
    }

    /// Codebook size.
    pub fn size(&self) -> usize {
        self.codes.len()
    }

    fn nearest(tile: &[u8], codes: &[[u8; TILE_BYTES]]) -> usize {
        let mut best = (u64::MAX, 0);
        for (i, c) in codes.iter().enumerate() {
            let d = distance(tile, c);
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// The lighting mode whose lit player codes are nearest the frame's player tile.
    pub fn estimate_lighting(&self, frame: &[u8]) -> (usize, Lighting) {
        let tile = tile_of(frame, PLAYER);
        let mut best = (u64::MAX, 0);
        for (m, lit) in self.lit.iter().enumerate() {
            let d = self
                .player
                .iter()
                .map(|&p| distance(&tile, &lit[p]))
                .min()
                .unwrap_or(u64::MAX);
            if d < best.0 {
                best = (d, m);
            }
        }
        (best.1, self.modes[best.1])
    }

    /// A 64×64×3 frame → its 81 tokens and lighting.
    pub fn encode(&self, frame: &[u8]) -> ([usize; TILES], Lighting) {
        let (mode, lighting) = self.estimate_lighting(frame);
        let mut tokens = [0usize; TILES];
        for (t, token) in tokens.iter_mut().enumerate() {
            let codes = if t < WORLD_TILES {
                &self.lit[mode]
            } else {
                &self.codes
            };
            *token = Self::nearest(&tile_of(frame, t), codes);
        }
        (tokens, lighting)
    }

    /// Tokens → a 64×64×3 frame, the world view lit by `lighting`.
    pub fn decode(&self, tokens: &[usize; TILES], lighting: Lighting, frame: &mut [u8]) {
        frame.fill(0);
        let mode = self.modes.iter().position(|&m| m == lighting);
        for (t, &token) in tokens.iter().enumerate() {
            let tile = if t >= WORLD_TILES || lighting == Lighting::UNLIT {
                self.codes[token]
            } else if let Some(m) = mode {
                self.lit[m][token]
            } else {
                light_tile(&self.codes[token], lighting)
            };
            let (row, col) = (t / GRID, t % GRID);
            for y in 0..TILE {
                let dst = ((row * TILE + y) * FRAME_SIDE + col * TILE) * 3;
                frame[dst..dst + TILE * 3].copy_from_slice(&tile[y * TILE * 3..(y + 1) * TILE * 3]);
            }
        }
    }

    /// The counts the inventory slots show (−1 where a slot shows a code never seen there).
    pub fn read_inventory(&self, tokens: &[usize; TILES]) -> [i64; INVENTORY_ITEMS.len()] {
        std::array::from_fn(|i| self.slot_count[i][tokens[WORLD_TILES + i]])
    }

    /// Redraws the inventory slots for `counts`; a (slot, count) never seen keeps its code.
    pub fn draw_inventory(
        &self,
        tokens: &mut [usize; TILES],
        counts: &[usize; INVENTORY_ITEMS.len()],
    ) {
        for (i, &n) in counts.iter().enumerate() {
            let code = self.slot_code[i][n.min(COUNTS - 1)];
            if code >= 0 {
                tokens[WORLD_TILES + i] = code as usize;
            }
        }
    }
}

//! Crafter's 64×64 frame drawn in Rust, pixel for pixel as `crafter.Env.render` draws it.
//!
//! Crafter (engine.py `LocalView`, `ItemView`; env.py `render`) draws a 9×7 grid of 7-px world
//! tiles around the player (material textures, then creatures alpha-blended in float32), lights
//! it for the time of day (night: noise from the world's random stream under a vignette, a
//! colour-reduced blue-tinted copy mixed in float64 by daylight), greys it while the player
//! sleeps, and adds a 9×2 inventory grid below (5-px icons and 4-px digits, never lit). This
//! module repeats each of those operations with the same number types and the same order, so
//! the result is bit-identical; Python still supplies the textures (from Crafter's own files,
//! resized by Crafter's own `Textures`), the vignette and the night noise (drawn from the
//! world's generator where Crafter's render would draw it, so the world's stream is unchanged).

use coi_protocol::payload::{FRAME_BYTES, FRAME_WIDTH};

/// World tiles across and down the local view.
pub const GRID: (usize, usize) = (9, 7);
/// Pixels per tile.
pub const UNIT: usize = 7;
/// Inventory slots per row, and rows.
pub const ITEM_GRID: (usize, usize) = (9, 2);
/// Inventory slots drawn (Crafter's items, in its order).
pub const ITEMS: usize = 16;
/// Side of an inventory icon: `int(0.8 * unit)`.
pub const ICON: usize = 5;
/// Side of an inventory digit: `int(0.6 * unit)`.
pub const DIGIT: usize = 4;
/// Digit textures: 1..=9, then `unknown` (a zero count is not drawn).
const DIGITS: usize = 10;
/// Local view size in pixels, `[x][y]`.
pub const LOCAL: (usize, usize) = (GRID.0 * UNIT, GRID.1 * UNIT);
const LOCAL_PIXELS: usize = LOCAL.0 * LOCAL.1;
const ITEM_HEIGHT: usize = ITEM_GRID.1 * UNIT;
/// Where a tile is outside the world, Crafter leaves its canvas at this grey.
const OUTSIDE: u8 = 127;
const NIGHT_TINT: [f64; 3] = [0.0, 16.0, 64.0];
const SLEEP_TINT: [f64; 3] = [0.0, 0.0, 16.0];
/// `ImageEnhance.Color(..).enhance(0.4)` at night (a float32 in Pillow's C code).
const NIGHT_COLOR: f32 = 0.4;

/// Why textures or a view were refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RenderError {
    /// A texture's data does not match its stated side and channels.
    #[error("texture {name:?}: {len} bytes for side {side} and {channels} channels")]
    BadTexture {
        /// Its name.
        name: String,
        /// Bytes given.
        len: usize,
        /// Side stated.
        side: usize,
        /// Channels stated (3 or 4).
        channels: usize,
    },
    /// A texture has the wrong side for its use.
    #[error("texture {name:?} is {side} px, {expected} px wanted")]
    WrongSide {
        /// Its name.
        name: String,
        /// Its side.
        side: usize,
        /// The side its use needs.
        expected: usize,
    },
    /// A view names a texture the renderer does not hold.
    #[error("texture index {0} is out of range")]
    UnknownTexture(i32),
    /// A creature outside the grid.
    #[error("creature at ({0}, {1}) is outside the {GRID:?} grid")]
    OutsideGrid(i32, i32),
    /// Night noise of the wrong size, or none at night.
    #[error("night noise of {0} values, {LOCAL_PIXELS} wanted")]
    BadNoise(usize),
    /// A vignette of the wrong size.
    #[error("a vignette of {0} values, {LOCAL_PIXELS} wanted")]
    BadVignette(usize),
    /// Too few or too many inventory textures.
    #[error("{got} {what} textures, {expected} wanted")]
    WrongCount {
        /// Icons or digits.
        what: &'static str,
        /// How many were given.
        got: usize,
        /// How many the inventory draws.
        expected: usize,
    },
}

/// One texture as Crafter holds it: `side × side` pixels indexed `[x][y]`, RGB or RGBA.
#[derive(Debug, Clone)]
pub struct Texture {
    side: usize,
    channels: usize,
    data: Vec<u8>,
}

impl Texture {
    /// A texture from Crafter's array (`[x][y][channel]`, C order).
    pub fn new(
        name: &str,
        side: usize,
        channels: usize,
        data: Vec<u8>,
    ) -> Result<Self, RenderError> {
        if !(channels == 3 || channels == 4) || data.len() != side * side * channels {
            return Err(RenderError::BadTexture {
                name: name.to_string(),
                len: data.len(),
                side,
                channels,
            });
        }
        Ok(Self {
            side,
            channels,
            data,
        })
    }

    fn expect_side(self, name: &str, expected: usize) -> Result<Self, RenderError> {
        if self.side == expected {
            Ok(self)
        } else {
            Err(RenderError::WrongSide {
                name: name.to_string(),
                side: self.side,
                expected,
            })
        }
    }

    fn rgba(&self, x: usize, y: usize) -> ([u8; 3], Option<u8>) {
        let i = (x * self.side + y) * self.channels;
        let rgb = [self.data[i], self.data[i + 1], self.data[i + 2]];
        (rgb, (self.channels == 4).then(|| self.data[i + 3]))
    }
}

/// Everything that stays fixed for a world: textures and the night vignette.
#[derive(Debug, Clone)]
pub struct Renderer {
    /// Tile-sized textures by index (materials and creatures).
    tiles: Vec<Texture>,
    /// Icon-sized texture of each inventory slot.
    icons: Vec<Texture>,
    /// Digit-sized textures of 1..=9, then Crafter's `unknown` (counts over 9; zero is not drawn).
    digits: Vec<Texture>,
    /// Crafter's `_vignette((63, 49), 0.5)`, `[x][y]`.
    vignette: Vec<f64>,
}

/// What changes from frame to frame.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Tile texture index of each grid cell, `[x][y]` (`x * 7 + y`); negative: outside the world.
    pub tiles: &'a [i16],
    /// Creatures in view: grid x, grid y, texture index.
    pub creatures: &'a [[i16; 3]],
    /// The world's daylight, as Crafter holds it (a float64).
    pub daylight: f64,
    /// The player sleeps.
    pub sleeping: bool,
    /// The night noise drawn for this frame, `[x][y]` (present iff daylight < 0.5).
    pub noise: Option<&'a [f64]>,
    /// Inventory counts in Crafter's item order.
    pub inventory: &'a [u8; ITEMS],
}

impl Renderer {
    /// A renderer from Crafter's textures: `tiles` at 7 px, one 5-px icon per inventory slot,
    /// the 4-px digits 1..=9 and `unknown`; and Crafter's vignette for the local view.
    pub fn new(
        tiles: Vec<(String, Texture)>,
        icons: Vec<(String, Texture)>,
        digits: Vec<(String, Texture)>,
        vignette: Vec<f64>,
    ) -> Result<Self, RenderError> {
        let sized = |list: Vec<(String, Texture)>, side| {
            list.into_iter()
                .map(|(name, t)| t.expect_side(&name, side))
                .collect::<Result<Vec<_>, _>>()
        };
        let icons = sized(icons, ICON)?;
        let digits = sized(digits, DIGIT)?;
        for (what, got, expected) in [
            ("icon", icons.len(), ITEMS),
            ("digit", digits.len(), DIGITS),
        ] {
            if got != expected {
                return Err(RenderError::WrongCount {
                    what,
                    got,
                    expected,
                });
            }
        }
        if vignette.len() != LOCAL_PIXELS {
            return Err(RenderError::BadVignette(vignette.len()));
        }
        Ok(Self {
            tiles: sized(tiles, UNIT)?,
            icons,
            digits,
            vignette,
        })
    }

    /// Draws `view` into `out` (row-major `[y][x][rgb]`, as Crafter returns its frame).
    pub fn render(&self, view: &View<'_>, out: &mut [u8; FRAME_BYTES]) -> Result<(), RenderError> {
        let mut local = [0u8; LOCAL_PIXELS * 3];
        self.draw_world(view, &mut local)?;
        let lit = light(&local, view, &self.vignette)?;
        let mut items = [0u8; LOCAL.0 * ITEM_HEIGHT * 3];
        self.draw_inventory(view.inventory, &mut items);
        out.fill(0);
        for x in 0..LOCAL.0 {
            for y in 0..LOCAL.1 + ITEM_HEIGHT {
                let o = (y * FRAME_WIDTH + x) * 3;
                for c in 0..3 {
                    out[o + c] = if y < LOCAL.1 {
                        let i = (x * LOCAL.1 + y) * 3 + c;
                        match &lit {
                            Some(f) => f[i] as u8,
                            None => local[i],
                        }
                    } else {
                        items[(x * ITEM_HEIGHT + y - LOCAL.1) * 3 + c]
                    };
                }
            }
        }
        Ok(())
    }

    fn tile(&self, index: i32) -> Result<&Texture, RenderError> {
        usize::try_from(index)
            .ok()
            .and_then(|i| self.tiles.get(i))
            .ok_or(RenderError::UnknownTexture(index))
    }

    /// `LocalView`: materials (alpha dropped), then creatures blended over them.
    fn draw_world(&self, view: &View<'_>, canvas: &mut [u8]) -> Result<(), RenderError> {
        canvas.fill(OUTSIDE);
        for gx in 0..GRID.0 {
            for gy in 0..GRID.1 {
                let index = view.tiles.get(gx * GRID.1 + gy).copied().unwrap_or(-1);
                if index < 0 {
                    continue;
                }
                let t = self.tile(i32::from(index))?;
                for i in 0..UNIT {
                    for j in 0..UNIT {
                        let (rgb, _) = t.rgba(i, j);
                        let o = ((gx * UNIT + i) * LOCAL.1 + gy * UNIT + j) * 3;
                        canvas[o..o + 3].copy_from_slice(&rgb);
                    }
                }
            }
        }
        for &[gx, gy, index] in view.creatures {
            let (x, y) = (i32::from(gx), i32::from(gy));
            if !(0..GRID.0 as i32).contains(&x) || !(0..GRID.1 as i32).contains(&y) {
                return Err(RenderError::OutsideGrid(x, y));
            }
            let t = self.tile(i32::from(index))?;
            draw_alpha(canvas, LOCAL.1, (x as usize * UNIT, y as usize * UNIT), t);
        }
        Ok(())
    }

    /// `ItemView`: an icon and its count for every slot holding at least one.
    fn draw_inventory(&self, inventory: &[u8; ITEMS], canvas: &mut [u8]) {
        for (slot, &amount) in inventory.iter().enumerate() {
            if amount < 1 {
                continue;
            }
            let (col, row) = (slot % ITEM_GRID.0, slot / ITEM_GRID.0);
            // `(pos * unit + 0.1 * unit).astype(int32)` and `+ 0.4 * unit`: 7c and 7c + 2.
            let icon = (col * UNIT, row * UNIT);
            let digit = (col * UNIT + 2, row * UNIT + 2);
            draw_alpha(canvas, ITEM_HEIGHT, icon, &self.icons[slot]);
            let text = usize::from(amount.min(DIGITS as u8)) - 1;
            draw_alpha(canvas, ITEM_HEIGHT, digit, &self.digits[text]);
        }
    }
}

/// `_draw_alpha`: RGBA blended in float32 over the canvas (`[x][y]`, `height` pixels down);
/// RGB copied.
fn draw_alpha(canvas: &mut [u8], height: usize, (x0, y0): (usize, usize), t: &Texture) {
    for i in 0..t.side {
        for j in 0..t.side {
            let o = ((x0 + i) * height + y0 + j) * 3;
            let (rgb, alpha) = t.rgba(i, j);
            for c in 0..3 {
                canvas[o + c] = match alpha {
                    None => rgb[c],
                    Some(a) => {
                        let a = f32::from(a) / 255.0;
                        let tex = f32::from(rgb[c]) / 255.0;
                        let cur = f32::from(canvas[o + c]) / 255.0;
                        let blended = a * tex + (1.0 - a) * cur;
                        (255.0 * blended) as u8
                    }
                };
            }
        }
    }
}

/// Pillow's `convert("L")`: ITU-R 601-2 luma in 16-bit fixed point.
fn luma(rgb: &[u8]) -> u8 {
    let l = u32::from(rgb[0]) * 19595 + u32::from(rgb[1]) * 38470 + u32::from(rgb[2]) * 7471;
    ((l + 0x8000) >> 16) as u8
}

/// `_light` and `_sleep`, in float64 as numpy does them; `None` where they change nothing
/// (full daylight and awake: `1.0 * canvas + 0.0 * night` is the canvas).
fn light(
    canvas: &[u8],
    view: &View<'_>,
    vignette: &[f64],
) -> Result<Option<Vec<f64>>, RenderError> {
    let daylight = view.daylight;
    if daylight == 1.0 && !view.sleeping {
        return Ok(None);
    }
    let noise = match (daylight < 0.5, view.noise) {
        (true, Some(n)) if n.len() == LOCAL_PIXELS => Some(n),
        (true, Some(n)) => return Err(RenderError::BadNoise(n.len())),
        (true, None) => return Err(RenderError::BadNoise(0)),
        (false, _) => None,
    };
    let amount = 2.0 * (0.5 - daylight);
    let mut lit = vec![0.0f64; canvas.len()];
    let mut night = [0u8; 3];
    for p in 0..LOCAL_PIXELS {
        let px = &canvas[p * 3..p * 3 + 3];
        for c in 0..3 {
            night[c] = match noise {
                Some(n) => {
                    let mask = amount * vignette[p];
                    ((1.0 - mask) * f64::from(px[c]) + mask * n[p]) as u8
                }
                None => px[c],
            };
        }
        let grey = luma(&night);
        for c in 0..3 {
            let diff = (i32::from(night[c]) - i32::from(grey)) as f32;
            let coloured = (f32::from(grey) + NIGHT_COLOR * diff) as u8;
            let tinted = 0.5 * f64::from(coloured) + 0.5 * NIGHT_TINT[c];
            lit[p * 3 + c] = daylight * f64::from(px[c]) + (1.0 - daylight) * tinted;
        }
        if view.sleeping {
            let truncated = [lit[p * 3] as u8, lit[p * 3 + 1] as u8, lit[p * 3 + 2] as u8];
            let grey = f64::from(luma(&truncated));
            for c in 0..3 {
                lit[p * 3 + c] = 0.5 * grey + 0.5 * SLEEP_TINT[c];
            }
        }
    }
    Ok(Some(lit))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_matches_pillow_on_known_values() {
        // Pillow 13: Image.new("RGB", (1, 1), c).convert("L").getpixel((0, 0)).
        assert_eq!(luma(&[255, 255, 255]), 255);
        assert_eq!(luma(&[255, 0, 0]), 76);
        assert_eq!(luma(&[0, 255, 0]), 150);
        assert_eq!(luma(&[0, 0, 255]), 29);
    }

    #[test]
    fn refuses_textures_of_the_wrong_size() {
        let err = Texture::new("grass", 7, 4, vec![0; 7 * 7 * 3]).expect_err("RGB bytes as RGBA");
        assert!(matches!(err, RenderError::BadTexture { .. }));
    }

    #[test]
    fn refuses_an_inventory_short_of_icons_and_a_vignette_of_the_wrong_size() {
        let texture =
            |side: usize| Texture::new("t", side, 4, vec![0; side * side * 4]).expect("texture");
        let named = |n: usize, side: usize| {
            (0..n)
                .map(|i| (format!("t{i}"), texture(side)))
                .collect::<Vec<_>>()
        };
        let vignette = vec![0.0; LOCAL_PIXELS];
        let short = Renderer::new(
            named(2, UNIT),
            named(ITEMS - 1, ICON),
            named(DIGITS, DIGIT),
            vignette.clone(),
        );
        assert_eq!(
            short.expect_err("15 icons").to_string(),
            "15 icon textures, 16 wanted"
        );
        let small = Renderer::new(
            named(2, UNIT),
            named(ITEMS, ICON),
            named(DIGITS, DIGIT),
            vec![0.0; 10],
        );
        assert_eq!(small.expect_err("10 values"), RenderError::BadVignette(10));
        assert!(
            Renderer::new(
                named(2, UNIT),
                named(ITEMS, ICON),
                named(DIGITS, DIGIT),
                vignette
            )
            .is_ok()
        );
    }
}

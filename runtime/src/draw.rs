//! Small drawing helpers for the PNGs coi writes (8×8 bitmap text, filled boxes).

use image::{Rgb, RgbImage};

/// ASCII `text` in 8×8 bitmap glyphs at (x0, y0), at most `max_chars` characters.
pub fn text(img: &mut RgbImage, x0: u32, y0: u32, text: &str, color: Rgb<u8>, max_chars: usize) {
    for (i, ch) in text.chars().take(max_chars).enumerate() {
        let Some(glyph) = font8x8::legacy::BASIC_LEGACY.get(ch as usize) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let (x, y) = (x0 + i as u32 * 8 + col, y0 + row as u32);
                    if x < img.width() && y < img.height() {
                        img.put_pixel(x, y, color);
                    }
                }
            }
        }
    }
}

/// A filled rectangle, clipped to the image.
pub fn fill(img: &mut RgbImage, x0: u32, y0: u32, w: u32, h: u32, color: Rgb<u8>) {
    for y in y0..(y0 + h).min(img.height()) {
        for x in x0..(x0 + w).min(img.width()) {
            img.put_pixel(x, y, color);
        }
    }
}

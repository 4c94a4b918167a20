//! A 3×5 bitmap font for the labels of vti's small PNG charts (a training run's curve, a
//! tracked path against its truth): digits, a little punctuation and lower-case letters.

use image::{Rgb, RgbImage};

/// 3×5 glyphs, one row per `u8` (bits 2..0 left to right).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'e' => [0, 7, 7, 4, 7],
        'l' => [4, 4, 4, 4, 7],
        'o' => [0, 7, 5, 5, 7],
        's' => [0, 7, 6, 1, 7],
        't' => [2, 7, 2, 2, 3],
        'p' => [0, 7, 5, 7, 4],
        'r' => [0, 7, 4, 4, 4],
        'w' => [0, 5, 5, 7, 5],
        'a' => [0, 7, 3, 5, 7],
        'd' => [1, 1, 7, 5, 7],
        'y' => [0, 5, 7, 1, 7],
        'g' => [0, 7, 5, 7, 3],
        'i' => [2, 0, 2, 2, 2],
        'm' => [0, 7, 7, 5, 5],
        'u' => [0, 5, 5, 5, 7],
        'h' => [4, 4, 7, 5, 5],
        'n' => [0, 6, 5, 5, 5],
        'c' => [0, 7, 4, 4, 7],
        'f' => [3, 4, 7, 4, 4],
        'x' => [0, 5, 2, 2, 5],
        'k' => [4, 5, 6, 5, 5],
        'b' => [4, 4, 7, 5, 7],
        'v' => [0, 5, 5, 5, 2],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '+' => [0, 2, 7, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        ',' => [0, 0, 0, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        ' ' => [0; 5],
        _ => return None,
    })
}

/// Writes `s` with its top-left corner at (x, y), each font pixel `scale` pixels wide.
pub fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, scale: u32) {
    for (i, c) in s.chars().enumerate() {
        let Some(g) = glyph(c) else { continue };
        for (r, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let px = x + (i as u32 * 4 + col) * scale + dx;
                            let py = y + r as u32 * scale + dy;
                            if px < img.width() && py < img.height() {
                                img.put_pixel(px, py, Rgb([40, 40, 40]));
                            }
                        }
                    }
                }
            }
        }
    }
}

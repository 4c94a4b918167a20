//! The curve of a run as a PNG beside its checkpoint: a value per step (thin; the loss of SFT,
//! the mean reward of VT-GRPO) and its moving mean (thick), with the axes' ranges written in a
//! small bitmap font.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::bitmap_font::text;
use crate::workdir::save_png;

const W: u32 = 720;
const H: u32 = 420;
const LEFT: u32 = 70;
const BOTTOM: u32 = 40;
const TOP: u32 = 20;
const RIGHT: u32 = 20;

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: Rgb<u8>, width: i64) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        for dy in -(width / 2)..=(width / 2) {
            for dx in -(width / 2)..=(width / 2) {
                let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                if px >= 0 && py >= 0 && (px as u32) < W && (py as u32) < H {
                    img.put_pixel(px as u32, py as u32, colour);
                }
            }
        }
    }
}

fn label(v: f64) -> String {
    if v.abs() >= 100.0 || (v != 0.0 && v.abs() < 0.01) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// The picture of the values `log` (step, value) of the quantity `name` (lower-case letters of
/// "loss" and "reward").
pub fn draw(log: &[(usize, f64)], name: &str) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let (x0, x1) = (LEFT as f64, (W - RIGHT) as f64);
    let (y0, y1) = ((H - BOTTOM) as f64, TOP as f64);
    let axis = Rgb([120, 120, 120]);
    line(&mut img, (x0, y0), (x1, y0), axis, 1);
    line(&mut img, (x0, y0), (x0, y1), axis, 1);
    let log: Vec<(usize, f64)> = log.iter().copied().filter(|l| l.1.is_finite()).collect();
    let losses: Vec<f64> = log.iter().map(|l| l.1).collect();
    if losses.is_empty() {
        return img;
    }
    let lo = losses.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = losses.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let span = (hi - lo).max(1e-9);
    let (s0, s1) = (log[0].0 as f64, log[log.len() - 1].0 as f64);
    let xs = |s: f64| x0 + (s - s0) / (s1 - s0).max(1.0) * (x1 - x0);
    let ys = |v: f64| y0 - (v - lo) / span * (y0 - y1);
    for k in 1..4 {
        let y = y0 - (y0 - y1) * k as f64 / 4.0;
        line(&mut img, (x0 + 1.0, y), (x1, y), Rgb([232, 232, 232]), 1);
    }
    let points: Vec<(f64, f64)> = log.iter().map(|l| (xs(l.0 as f64), ys(l.1))).collect();
    for w in points.windows(2) {
        line(&mut img, w[0], w[1], Rgb([160, 190, 230]), 1);
    }
    // The moving mean over a tenth of the run.
    let win = (losses.len() / 10).max(1);
    let mean: Vec<(f64, f64)> = (0..losses.len())
        .map(|i| {
            let from = i.saturating_sub(win - 1);
            let m = losses[from..=i].iter().sum::<f64>() / (i - from + 1) as f64;
            (points[i].0, ys(m))
        })
        .collect();
    for w in mean.windows(2) {
        line(&mut img, w[0], w[1], Rgb([20, 80, 180]), 3);
    }
    text(&mut img, 4, TOP, &label(hi), 2);
    text(&mut img, 4, H - BOTTOM - 10, &label(lo), 2);
    text(&mut img, 4, H / 2 - 5, name, 2);
    text(&mut img, LEFT, H - BOTTOM + 10, &format!("{}", log[0].0), 2);
    let last = format!("{}", log[log.len() - 1].0);
    text(
        &mut img,
        W - RIGHT - 8 * last.len() as u32,
        H - BOTTOM + 10,
        &last,
        2,
    );
    text(&mut img, W / 2 - 16, H - BOTTOM + 10, "step", 2);
    img
}

/// Writes the picture of `log` (step, value of `name`) to `path` (nothing when the log is
/// empty).
pub fn write(path: &Path, log: &[(usize, f64)], name: &str) -> std::io::Result<()> {
    if log.is_empty() {
        return Ok(());
    }
    save_png(&image::DynamicImage::ImageRgb8(draw(log, name)), path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_is_drawn_from_the_first_step_to_the_last() {
        let log: Vec<(usize, f64)> = (1..=50).map(|s| (s, 5.0 / s as f64)).collect();
        let img = draw(&log, "loss");
        let blue = |x: u32| (0..H).any(|y| img.get_pixel(x, y).0 == [20, 80, 180]);
        assert!(blue(LEFT + 2) && blue(W - RIGHT - 2));
        // The first loss is at the top, the last at the bottom.
        let top = (0..H)
            .find(|&y| img.get_pixel(LEFT + 1, y).0 == [20, 80, 180])
            .unwrap();
        assert!(top < TOP + 10, "{top}");
        assert_eq!(draw(&[], "reward").dimensions(), (W, H));
    }
}

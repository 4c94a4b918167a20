//! Bicubic resizing exactly as Pillow does it, which is what the reference image processor
//! calls: a separable filter (Keys' cubic with a = −0.5) widened by the scale when shrinking,
//! coefficients in 22-bit fixed point, the horizontal pass first, and each pass rounded and
//! clamped to 8 bits. Any other bicubic differs by a few grey levels, which the model's logits
//! do not forgive.

use image::RgbImage;

const PRECISION_BITS: u32 = 32 - 8 - 2;

fn cubic(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// For each output pixel along an axis: the first input pixel it reads and its fixed-point
/// weights.
fn coefficients(input: usize, output: usize) -> Vec<(usize, Vec<i32>)> {
    let scale = input as f64 / output as f64;
    let filter_scale = scale.max(1.0);
    let support = 2.0 * filter_scale;
    (0..output)
        .map(|o| {
            let centre = (o as f64 + 0.5) * scale;
            // Truncation toward zero, as C's (int) cast.
            let lo = ((centre - support + 0.5) as i64).max(0) as usize;
            let hi = ((centre + support + 0.5) as i64).min(input as i64) as usize;
            let w: Vec<f64> = (lo..hi)
                .map(|x| cubic((x as f64 - centre + 0.5) / filter_scale))
                .collect();
            let sum: f64 = w.iter().sum();
            let fixed = w
                .iter()
                .map(|&k| {
                    let k = if sum != 0.0 { k / sum } else { k };
                    let v = k * f64::from(1u32 << PRECISION_BITS);
                    (if k < 0.0 { v - 0.5 } else { v + 0.5 }) as i32
                })
                .collect();
            (lo, fixed)
        })
        .collect()
}

fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// One pass along rows (`horizontal`) or columns, from `src` of `w`×`h` to `out_len` along it.
fn pass(src: &[u8], w: usize, h: usize, out_len: usize, horizontal: bool) -> Vec<u8> {
    let (ow, oh) = if horizontal {
        (out_len, h)
    } else {
        (w, out_len)
    };
    let coeffs = coefficients(if horizontal { w } else { h }, out_len);
    let mut out = vec![0u8; ow * oh * 3];
    for y in 0..oh {
        for x in 0..ow {
            let (lo, k) = &coeffs[if horizontal { x } else { y }];
            for c in 0..3 {
                let mut acc: i64 = 1 << (PRECISION_BITS - 1);
                for (i, &kw) in k.iter().enumerate() {
                    let (sx, sy) = if horizontal { (lo + i, y) } else { (x, lo + i) };
                    acc += i64::from(src[(sy * w + sx) * 3 + c]) * i64::from(kw);
                }
                out[(y * ow + x) * 3 + c] = clip8(acc);
            }
        }
    }
    out
}

/// `img` resized to `width`×`height` with Pillow's bicubic filter.
pub fn bicubic(img: &RgbImage, width: u32, height: u32) -> RgbImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (tw, th) = (width as usize, height as usize);
    let mut data = img.as_raw().clone();
    let mut cur_w = w;
    if tw != w {
        data = pass(&data, w, h, tw, true);
        cur_w = tw;
    }
    if th != h {
        data = pass(&data, cur_w, h, th, false);
    }
    RgbImage::from_raw(width, height, data).expect("the buffer has width × height pixels")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_add_up_to_one_and_sizes_are_kept() {
        for (input, output) in [(100, 64), (64, 100), (7, 3), (3, 7), (10, 10)] {
            for (_, k) in coefficients(input, output) {
                let sum: i64 = k.iter().map(|&v| i64::from(v)).sum();
                assert!(
                    (sum - (1 << PRECISION_BITS)).abs() <= k.len() as i64,
                    "{sum}"
                );
            }
        }
        let img = RgbImage::from_fn(9, 5, |x, y| image::Rgb([x as u8 * 20, y as u8 * 40, 7]));
        assert_eq!(bicubic(&img, 9, 5), img);
        // A flat image stays flat at any size.
        let flat = RgbImage::from_pixel(13, 11, image::Rgb([200, 10, 99]));
        let out = bicubic(&flat, 5, 17);
        assert!(out.pixels().all(|p| p.0 == [200, 10, 99]));
    }
}

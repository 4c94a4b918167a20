//! A small frozen appearance descriptor for DPC's visual term.
//!
//! The paper measures visual change "in a frozen perceptual feature space" without naming one. vti
//! uses a cheap deterministic descriptor that needs no model: the view shrunk to 16×16 grey levels
//! (an anti-aliased resize, so it averages over areas), mean-centred and scaled to unit length, so
//! that the cosine between two views ignores global brightness. A record may instead carry any
//! feature it likes (e.g. CLIP embeddings) in `steps[].feature`; those take precedence.

use std::path::Path;

use image::imageops::{self, FilterType};

use crate::error::Result;

/// Side of the descriptor's thumbnail.
pub const SIDE: u32 = 16;

/// The descriptor of an image.
pub fn appearance(img: &image::DynamicImage) -> Vec<f32> {
    let grey = img.to_luma32f();
    let small = imageops::resize(&grey, SIDE, SIDE, FilterType::Triangle);
    let mut v: Vec<f32> = small.pixels().map(|p| p.0[0]).collect();
    let mean = v.iter().sum::<f32>() / v.len() as f32;
    v.iter_mut().for_each(|x| *x -= mean);
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    // Below this the view is flat up to resampling noise.
    if norm > 1e-4 {
        v.iter_mut().for_each(|x| *x /= norm);
    } else {
        v.iter_mut().for_each(|x| *x = 0.0);
    }
    v
}

/// The descriptor of an image file (PNG or JPEG).
pub fn appearance_of_file(path: &Path) -> Result<Vec<f32>> {
    Ok(appearance(&crate::workdir::read_image(path)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{DynamicImage, RgbImage};

    fn gradient(w: u32, h: u32, flip: bool, gain: f32) -> DynamicImage {
        DynamicImage::ImageRgb8(RgbImage::from_fn(w, h, |x, _| {
            let v = if flip { w - 1 - x } else { x } as f32 / w as f32;
            let g = (40.0 + gain * 150.0 * v) as u8;
            image::Rgb([g, g, g])
        }))
    }

    fn cos(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn descriptor_ignores_brightness_and_size_but_not_layout() {
        let a = appearance(&gradient(320, 240, false, 1.0));
        let brighter_smaller = appearance(&gradient(160, 120, false, 0.6));
        let mirrored = appearance(&gradient(320, 240, true, 1.0));
        assert_eq!(a.len(), (SIDE * SIDE) as usize);
        assert!(cos(&a, &brighter_smaller) > 0.99);
        assert!(cos(&a, &mirrored) < -0.9);
    }

    #[test]
    fn uniform_image_has_a_zero_descriptor() {
        let flat = DynamicImage::ImageRgb8(RgbImage::from_pixel(64, 48, image::Rgb([90, 90, 90])));
        assert!(appearance(&flat).iter().all(|x| *x == 0.0));
    }

    #[test]
    fn unreadable_files_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("not-an-image.png");
        std::fs::write(&p, b"hello").unwrap();
        let e = appearance_of_file(&p).unwrap_err().to_string();
        assert!(
            e.contains("not-an-image.png") && e.contains("cannot read an image"),
            "{e}"
        );
    }
}

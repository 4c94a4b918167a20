//! Qwen3-VL's image processor: resizing to multiples of patch × merge within the pixel limits,
//! normalisation, and patches in merge-window order (`preprocessor_config.json`).

use std::path::Path;

use candle_core::{Device, Tensor};
use image::RgbImage;
use serde::Deserialize;

use super::VlmError;
use super::config::VisionConfig;
use super::model::Image;

/// The most an image's longer side may exceed its shorter one.
pub const MAX_ASPECT_RATIO: f64 = 200.0;

/// How images are prepared.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageProcessor {
    /// Patch side in pixels.
    pub patch_size: usize,
    /// Frames per temporal patch.
    pub temporal_patch_size: usize,
    /// Side of a merge window, in patches.
    pub merge_size: usize,
    /// Fewest pixels after resizing.
    pub min_pixels: usize,
    /// Most pixels after resizing.
    pub max_pixels: usize,
    /// Per-channel mean, on values in 0..1.
    pub mean: [f32; 3],
    /// Per-channel standard deviation.
    pub std: [f32; 3],
}

#[derive(Deserialize)]
struct Size {
    shortest_edge: Option<usize>,
    longest_edge: Option<usize>,
}

#[derive(Deserialize)]
struct File {
    patch_size: Option<usize>,
    temporal_patch_size: Option<usize>,
    merge_size: Option<usize>,
    size: Option<Size>,
    min_pixels: Option<usize>,
    max_pixels: Option<usize>,
    image_mean: Option<[f32; 3]>,
    image_std: Option<[f32; 3]>,
}

impl ImageProcessor {
    /// The released Qwen3-VL processor for a tower with `vision`'s patches: 256² to 4096² pixels,
    /// mean and standard deviation 0.5.
    pub fn qwen3_vl(vision: &VisionConfig) -> ImageProcessor {
        ImageProcessor {
            patch_size: vision.patch_size,
            temporal_patch_size: vision.temporal_patch_size,
            merge_size: vision.spatial_merge_size,
            min_pixels: 65_536,
            max_pixels: 16_777_216,
            mean: [0.5; 3],
            std: [0.5; 3],
        }
    }

    /// The checkpoint's image processor settings in `dir` when it has them, else
    /// [`ImageProcessor::qwen3_vl`]; its patches must be the tower's. They are read from
    /// `preprocessor_config.json` (the released checkpoints), or from the `image_processor` of
    /// `processor_config.json` (what transformers 5 writes).
    pub fn for_checkpoint(dir: &Path, vision: &VisionConfig) -> Result<ImageProcessor, VlmError> {
        let mut p = Self::qwen3_vl(vision);
        let (path, nested) = match dir.join("preprocessor_config.json") {
            old if old.is_file() => (old, false),
            _ => (dir.join("processor_config.json"), true),
        };
        if !path.is_file() {
            return Ok(p);
        }
        let bad = |message: String| VlmError::Config {
            path: path.clone(),
            message,
        };
        let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
        let mut value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if nested {
            value = match value.get_mut("image_processor") {
                Some(v) => v.take(),
                None => return Ok(p),
            };
        }
        let f: File = serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        p.patch_size = f.patch_size.unwrap_or(p.patch_size);
        p.temporal_patch_size = f.temporal_patch_size.unwrap_or(p.temporal_patch_size);
        p.merge_size = f.merge_size.unwrap_or(p.merge_size);
        if let Some(s) = &f.size {
            p.min_pixels = s.shortest_edge.unwrap_or(p.min_pixels);
            p.max_pixels = s.longest_edge.unwrap_or(p.max_pixels);
        }
        p.min_pixels = f.min_pixels.unwrap_or(p.min_pixels);
        p.max_pixels = f.max_pixels.unwrap_or(p.max_pixels);
        p.mean = f.image_mean.unwrap_or(p.mean);
        p.std = f.image_std.unwrap_or(p.std);
        let tower = (
            vision.patch_size,
            vision.temporal_patch_size,
            vision.spatial_merge_size,
        );
        if (p.patch_size, p.temporal_patch_size, p.merge_size) != tower {
            return Err(bad(format!(
                "patches of {}x{} pixels, {} frames, merged {}x{}, but the vision tower takes {}, {}, {}",
                p.patch_size,
                p.patch_size,
                p.temporal_patch_size,
                p.merge_size,
                p.merge_size,
                tower.0,
                tower.1,
                tower.2
            )));
        }
        if p.min_pixels > p.max_pixels || p.std.contains(&0.0) {
            return Err(bad(
                "inconsistent size limits or a zero standard deviation".into()
            ));
        }
        Ok(p)
    }

    /// The size (height, width) an image of `height` × `width` is resized to: both sides
    /// multiples of patch × merge, the area within the limits, the aspect ratio kept as well as
    /// that allows (the reference's `smart_resize`, rounding halves to even as Python does).
    pub fn target_size(&self, height: usize, width: usize) -> Result<(usize, usize), VlmError> {
        if height == 0 || width == 0 {
            return Err(VlmError::Input("an image has no pixels".into()));
        }
        let (h, w) = (height as f64, width as f64);
        let ratio = h.max(w) / h.min(w);
        if ratio > MAX_ASPECT_RATIO {
            return Err(VlmError::Input(format!(
                "an image of {width}x{height} has an aspect ratio of {ratio:.0}, above the limit of {MAX_ASPECT_RATIO}"
            )));
        }
        let factor = (self.patch_size * self.merge_size) as f64;
        let round = |x: f64| (x / factor).round_ties_even() * factor;
        let (mut hb, mut wb) = (round(h), round(w));
        if hb * wb > self.max_pixels as f64 {
            let beta = (h * w / self.max_pixels as f64).sqrt();
            hb = factor.max((h / beta / factor).floor() * factor);
            wb = factor.max((w / beta / factor).floor() * factor);
        } else if hb * wb < self.min_pixels as f64 {
            let beta = (self.min_pixels as f64 / (h * w)).sqrt();
            hb = (h * beta / factor).ceil() * factor;
            wb = (w * beta / factor).ceil() * factor;
        }
        Ok((hb as usize, wb as usize))
    }

    /// Resizes (Pillow's bicubic, as the reference), normalises and cuts `img` into patches on `device`.
    pub fn process(&self, img: &RgbImage, device: &Device) -> Result<Image, VlmError> {
        let (th, tw) = self.target_size(img.height() as usize, img.width() as usize)?;
        let resized;
        let img = if (tw as u32, th as u32) == img.dimensions() {
            img
        } else {
            resized = super::resize::bicubic(img, tw as u32, th as u32);
            &resized
        };
        let (p, t, m) = (self.patch_size, self.temporal_patch_size, self.merge_size);
        let (gh, gw) = (th / p, tw / p);
        let row = 3 * t * p * p;
        let mut out = vec![0f32; gh * gw * row];
        let raw = img.as_raw();
        // Patch rows follow the merge windows (window row, window column, row in window,
        // column in window); values within a patch are (channel, frame, y, x), the still image
        // repeated over the frames.
        for bh in 0..gh / m {
            for bw in 0..gw / m {
                for ih in 0..m {
                    for iw in 0..m {
                        let r = ((bh * (gw / m) + bw) * m + ih) * m + iw;
                        let (y0, x0) = ((bh * m + ih) * p, (bw * m + iw) * p);
                        for c in 0..3 {
                            for py in 0..p {
                                for px in 0..p {
                                    let v = raw[((y0 + py) * tw + x0 + px) * 3 + c] as f32 / 255.0;
                                    let v = (v - self.mean[c]) / self.std[c];
                                    for f in 0..t {
                                        out[r * row + ((c * t + f) * p + py) * p + px] = v;
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(Image {
            pixel_values: Tensor::from_vec(out, (gh * gw, row), device)?,
            grid: [1, gh, gw],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn processor() -> ImageProcessor {
        ImageProcessor {
            patch_size: 16,
            temporal_patch_size: 2,
            merge_size: 2,
            min_pixels: 65_536,
            max_pixels: 16_777_216,
            mean: [0.5; 3],
            std: [0.5; 3],
        }
    }

    #[test]
    fn sizes_follow_the_reference_rules() {
        let p = processor();
        // The authors' panorama and views are kept as they are.
        assert_eq!(p.target_size(384, 768).unwrap(), (384, 768));
        assert_eq!(p.target_size(384, 256).unwrap(), (384, 256));
        // 240 / 32 = 7.5 rounds to even (8).
        assert_eq!(p.target_size(240, 320).unwrap(), (256, 320));
        // Python rounds 6.5 to 6 and 7.5 to 8.
        let small = ImageProcessor {
            min_pixels: 1,
            ..p.clone()
        };
        assert_eq!(small.target_size(208, 240).unwrap(), (192, 256));
        // Too many pixels: scaled down to fit.
        let (h, w) = p.target_size(8000, 6000).unwrap();
        assert!(h * w <= 16_777_216 && h % 32 == 0 && w % 32 == 0, "{h}x{w}");
        let err = p.target_size(10, 3000).unwrap_err().to_string();
        assert!(err.contains("aspect ratio") && err.contains("200"), "{err}");
    }
}

//! Visual trajectory prompts (the paper's §3.4): the path ribbon, the rotation arrow and the
//! endpoint marker drawn on a keyframe, as a coloured overlay and as the 3-channel binary mask
//! the VTP encoder reads.
//!
//! - [`project`]: world points into a keyframe's view, and the occlusion test on its depth;
//! - [`smooth`]: the 2-D smoothing presets of the projected route;
//! - [`ribbon`]: the route's centreline in the view;
//! - [`prompt`]: which cues a keyframe gets;
//! - [`draw`]: overlays and masks.

pub mod draw;
pub mod project;
pub mod prompt;
pub mod ribbon;
pub mod smooth;

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::depth::read_millimetres;
use crate::record::Record;
use crate::workdir;

pub use ribbon::Preset;

/// How records are rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Smoothing of the ribbon.
    pub preset: Preset,
    /// For records whose step poses are camera poses (videos, synthetic tours): the camera's
    /// height above the floor, metres.
    pub eye_height: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            preset: Preset::Authors,
            eye_height: 1.5,
        }
    }
}

fn read_rgb(path: &Path) -> Result<image::RgbImage> {
    image::open(path)
        .map(|i| i.into_rgb8())
        .map_err(|e| Error::Parameter(format!("{}: cannot read an image ({e})", path.display())))
}

fn save_png(img: &image::RgbImage, path: &Path) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let partial = path.with_file_name(format!(".{name}.partial.png"));
    img.save(&partial)
        .map_err(|e| Error::Parameter(format!("{}: cannot write ({e})", path.display())))?;
    std::fs::rename(&partial, path).map_err(|e| Error::io(path, e))
}

/// Draws the prompts on every keyframe of `record` that has an image (`keyframes[].image`;
/// `keyframes[].depth`, a 16-bit millimetre PNG, enables the occlusion tests), writing
/// `kfNN.mask.png` and `kfNN.overlay.png` beside the image and naming them in the keyframe's
/// `mask` and `overlay`.
pub fn render_record(record: &mut Record, work: &Path, opts: &Options) -> Result<()> {
    let unusable = |message: String| Error::Unusable {
        id: record.id.clone(),
        message,
    };
    let camera = record.camera.ok_or_else(|| {
        unusable("has no camera; track a video or synthesise a tour first".into())
    })?;
    let keyframes = record
        .keyframes
        .clone()
        .ok_or_else(|| unusable("has no keyframes; run vti keyframes first".into()))?;
    // Videos and synthetic tours carry camera poses; datasets carry the agent's, on the floor.
    let camera_poses = record
        .source
        .as_ref()
        .is_some_and(|s| s.kind == "video" || s.kind == "synth");
    let below = prompt::FloorBelow(if camera_poses { opts.eye_height } else { 0.0 });
    let mut written = Vec::with_capacity(keyframes.len());
    for (k, kf) in keyframes.iter().enumerate() {
        let Some(image) = kf.extra.get("image").and_then(|v| v.as_str()) else {
            return Err(unusable(format!(
                "keyframe {k} has no image (vti keyframes VIDEO writes them)"
            )));
        };
        let pose = record
            .steps
            .get(kf.step)
            .and_then(|s| s.pose)
            .ok_or_else(|| unusable(format!("keyframe {k}'s step has no pose")))?;
        let path = workdir::resolve(work, image);
        let frame = read_rgb(&path)?;
        let (w, h) = frame.dimensions();
        let view_camera = camera.resized(w, h);
        let depth = match kf.extra.get("depth").and_then(|v| v.as_str()) {
            Some(d) => Some(read_millimetres(&workdir::resolve(work, d), w, h)?),
            None => None,
        };
        let view = prompt::View {
            camera: &view_camera,
            pose,
            depth: depth.as_deref(),
        };
        let cues = prompt::cues(record, k, &view, below, opts.preset);
        let (overlay, mask) =
            draw::draw(frame.as_raw(), w, h, &cues).map_err(|e| unusable(e.to_string()))?;
        let stem = image.strip_suffix(".png").unwrap_or(image).to_string();
        for (suffix, data) in [("overlay", overlay), ("mask", mask)] {
            let rel = format!("{stem}.{suffix}.png");
            let img = image::RgbImage::from_raw(w, h, data)
                .ok_or_else(|| unusable("drawing gave an image of the wrong size".into()))?;
            save_png(&img, &workdir::resolve(work, &rel))?;
            written.push((k, suffix, rel));
        }
    }
    if let Some(kfs) = record.keyframes.as_mut() {
        for (k, suffix, rel) in written {
            kfs[k].extra.insert(suffix.into(), rel.into());
        }
    }
    Ok(())
}

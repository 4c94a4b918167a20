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

/// `record` with its step poses as camera poses: tracked videos have them already; synthetic
/// tours and datasets give the agent's pose on the floor, which the camera is `eye_height` above.
fn with_camera_poses(record: &Record, eye_height: f64) -> Record {
    let mut r = record.clone();
    if r.source.as_ref().is_some_and(|s| s.kind == "video") {
        return r;
    }
    for pose in r.steps.iter_mut().filter_map(|s| s.pose.as_mut()) {
        pose.t[1] += eye_height;
    }
    r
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
    let view_record = with_camera_poses(record, opts.eye_height);
    let below = prompt::FloorBelow(opts.eye_height);
    let mut written = Vec::with_capacity(keyframes.len());
    for (k, kf) in keyframes.iter().enumerate() {
        let Some(image) = kf.extra.get("image").and_then(|v| v.as_str()) else {
            return Err(unusable(format!(
                "keyframe {k} has no image (vti keyframes VIDEO writes them)"
            )));
        };
        let pose = view_record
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
        let cues = prompt::cues(&view_record, k, &view, below, opts.preset);
        let (overlay, mask) =
            draw::draw(frame.as_raw(), w, h, &cues).map_err(|e| unusable(e.to_string()))?;
        let stem = image.strip_suffix(".png").unwrap_or(image).to_string();
        for (suffix, data) in [("overlay", overlay), ("mask", mask)] {
            let rel = format!("{stem}.{suffix}.png");
            let img = image::RgbImage::from_raw(w, h, data)
                .ok_or_else(|| unusable("drawing gave an image of the wrong size".into()))?;
            let to = workdir::resolve(work, &rel);
            workdir::save_png(&img.into(), &to).map_err(|e| Error::io(&to, e))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::geometry::Pose;
    use crate::record::{Source, Step};

    #[test]
    fn agent_poses_are_raised_to_the_camera_and_video_poses_kept() {
        let mut r = Record::new("x");
        let mut s = Step::new(Action::Forward);
        s.pose = Some(Pose::from_yaw([1.0, 0.0, 2.0], 0.0));
        r.steps.push(s);
        for (kind, y) in [("synth", 1.5), ("r2r-ce", 1.5), ("video", 0.0)] {
            r.source = Some(Source {
                kind: kind.into(),
                ..Source::default()
            });
            let c = with_camera_poses(&r, 1.5);
            assert_eq!(c.steps[0].pose.unwrap().t, [1.0, y, 2.0], "{kind}");
        }
    }
}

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
pub mod raster;
pub mod ribbon;
pub mod smooth;

use std::path::Path;

use image::RgbImage;

use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::preset::Preset;
use crate::record::{PoseOf, Record};
use crate::stage::{Context, Stage};
use crate::workdir;

/// The camera height used when neither the options nor the record give one: Habitat's default
/// sensor height, which VLN-CE keeps.
pub const DEFAULT_CAMERA_HEIGHT_M: f64 = 1.25;

/// The field of view assumed for simulator views, degrees: Habitat's default, which VLN-CE and
/// the authors' renders keep.
pub const SIMULATOR_HFOV_DEG: f64 = 90.0;

/// How records are rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Smoothing of the ribbon.
    pub preset: Preset,
    /// The camera's height above the floor, metres, overriding the record's `camera_height`.
    pub eye_height: Option<f64>,
    /// Horizontal field of view, degrees, of records that have no camera (simulator views).
    pub hfov_deg: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            preset: Preset::Reference,
            eye_height: None,
            hfov_deg: SIMULATOR_HFOV_DEG,
        }
    }
}

/// The stage that draws the prompts on every keyframe ([`render_record`]).
pub struct Render {
    /// How.
    pub opts: Options,
}

impl Stage for Render {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        render_record(record, cx.workdir, &self.opts)
    }
}

/// `record` with its step poses as camera poses: tracked videos have them already; synthetic
/// tours and datasets give the agent's pose on the floor, which the camera is `eye_height` above.
fn with_camera_poses(record: &Record, eye_height: f64) -> Record {
    let mut r = record.clone();
    if r.step_poses == Some(PoseOf::Camera) {
        return r;
    }
    for pose in r.steps.iter_mut().filter_map(|s| s.pose.as_mut()) {
        pose.t[1] += eye_height;
    }
    r
}

/// The panorama layout: left, centre and right views (of the centre's size) side by side.
pub fn panorama(parts: [&RgbImage; 3]) -> RgbImage {
    let (w, h) = parts[1].dimensions();
    let mut out = RgbImage::new(3 * w, h);
    for (k, p) in parts.iter().enumerate() {
        image::imageops::replace(&mut out, *p, (k as u32 * w) as i64, 0);
    }
    out
}

/// What drawing the prompts of one record needs, worked out once: its steps as camera poses and
/// where the floor is. `vti render` draws each keyframe's overlay and mask with it; `vti serve`
/// draws the masks of a record a client sends instead of its masks.
pub struct Drawing<'a> {
    record: &'a Record,
    /// The record with camera poses, and each keyframe's event filled in where the record
    /// leaves it out ([`Record::keyframe_events`]).
    view_record: Record,
    /// Why the keyframes do not fit the events, when they do not.
    misfit: Option<String>,
    below: prompt::FloorBelow,
    opts: Options,
}

impl<'a> Drawing<'a> {
    /// Drawing `record`'s prompts with `opts`.
    pub fn new(record: &'a Record, opts: &Options) -> Drawing<'a> {
        let eye_height = opts
            .eye_height
            .or(record.camera_height)
            .unwrap_or(DEFAULT_CAMERA_HEIGHT_M);
        let mut view_record = with_camera_poses(record, eye_height);
        let misfit = match record.keyframe_events() {
            Ok(events) => {
                for (kf, e) in view_record.keyframes.iter_mut().flatten().zip(events) {
                    kf.event = e;
                }
                None
            }
            Err(why) => Some(why),
        };
        Drawing {
            record,
            view_record,
            misfit,
            below: prompt::FloorBelow(eye_height),
            opts: *opts,
        }
    }

    fn unusable(&self, message: String) -> Error {
        Error::Unusable {
            id: self.record.id.clone(),
            message,
        }
    }

    /// The overlay and the mask of keyframe `k` drawn on `frame` (its centre view), with the
    /// occlusion tests on `depth` (metres, the frame's size) when given. The mask depends on
    /// the frame's size only, not on its pixels.
    pub fn keyframe(
        &self,
        k: usize,
        frame: &RgbImage,
        depth: Option<&[f32]>,
    ) -> Result<(RgbImage, RgbImage)> {
        if let Some(why) = &self.misfit {
            return Err(self.unusable(why.clone()));
        }
        let pose = self
            .view_record
            .steps
            .get(self.keyframe_step(k)?)
            .and_then(|s| s.pose)
            .ok_or_else(|| self.unusable(format!("keyframe {k}'s step has no pose")))?;
        let (w, h) = frame.dimensions();
        let view_camera = match &self.record.camera {
            Some(c) => c.resized(w, h),
            None => Camera::from_hfov(w, h, self.opts.hfov_deg).map_err(Error::Parameter)?,
        };
        let view = prompt::View {
            camera: &view_camera,
            pose,
            depth,
        };
        let cues = prompt::cues(&self.view_record, k, &view, self.below, self.opts.preset);
        let (overlay, mask) =
            draw::draw(frame.as_raw(), w, h, &cues).map_err(|e| self.unusable(e.to_string()))?;
        let image = |data| {
            RgbImage::from_raw(w, h, data)
                .ok_or_else(|| self.unusable("drawing gave an image of the wrong size".into()))
        };
        Ok((image(overlay)?, image(mask)?))
    }

    /// The mask of keyframe `k` for a frame of `width`×`height` as the model is shown it, without
    /// occlusion tests: a keyframe with side views (`left` and `right`) is a panorama three
    /// views wide, its mask drawn on the centre view and blank on the sides, as `vti render`
    /// lays it out.
    pub fn mask(&self, k: usize, width: u32, height: u32) -> Result<RgbImage> {
        let kf = self.keyframe_of(k)?;
        let panorama_layout = kf.left.is_some() && kf.right.is_some();
        let centre_w = if panorama_layout { width / 3 } else { width };
        if centre_w == 0 || height == 0 || (panorama_layout && width % 3 != 0) {
            return Err(self.unusable(format!(
                "keyframe {k}'s frame of {width}x{height} cannot be its view{}",
                if panorama_layout {
                    " (a panorama of three views side by side)"
                } else {
                    ""
                }
            )));
        }
        let (_, mask) = self.keyframe(k, &RgbImage::new(centre_w, height), None)?;
        if !panorama_layout {
            return Ok(mask);
        }
        let blank = RgbImage::new(centre_w, height);
        Ok(panorama([&blank, &mask, &blank]))
    }

    fn keyframe_of(&self, k: usize) -> Result<&crate::record::Keyframe> {
        self.record
            .keyframes
            .as_deref()
            .and_then(|kfs| kfs.get(k))
            .ok_or_else(|| self.unusable(format!("has no keyframe {k}")))
    }

    fn keyframe_step(&self, k: usize) -> Result<usize> {
        Ok(self.keyframe_of(k)?.step)
    }
}

/// Draws the prompts on every keyframe of `record` that has an image (`keyframes[].image`;
/// `keyframes[].depth`, a 16-bit millimetre PNG, enables the occlusion tests), writing
/// `ID/kfNN.mask.png` and `ID/kfNN.overlay.png` under the work directory and naming them in the
/// keyframe's `mask` and `overlay`. A keyframe with side views (`left` and `right`) gets the
/// panorama layout: left, centre and right side by side, the prompts on the centre only.
pub fn render_record(record: &mut Record, work: &Path, opts: &Options) -> Result<()> {
    let unusable = |message: String| Error::Unusable {
        id: record.id.clone(),
        message,
    };
    let keyframes = record
        .keyframes
        .clone()
        .ok_or_else(|| unusable("has no keyframes; run vti keyframes first".into()))?;
    // Outputs go to ID/ in the work directory: refuse ids that would write elsewhere.
    crate::views::folder(work, &record.id)?;
    let drawing = Drawing::new(record, opts);
    let read = |p: &Option<String>| -> Result<Option<image::RgbImage>> {
        match p {
            Some(p) => Ok(Some(workdir::read_rgb(&workdir::resolve(work, p))?)),
            None => Ok(None),
        }
    };
    let mut written = Vec::with_capacity(keyframes.len());
    for (k, kf) in keyframes.iter().enumerate() {
        let frame = read(&kf.image)?.ok_or_else(|| {
            unusable(format!(
                "keyframe {k} has no image (vti keyframes VIDEO writes them; \
                 vti render --views DIR takes a simulator's)"
            ))
        })?;
        let (w, h) = frame.dimensions();
        let depth = match &kf.depth {
            Some(d) => Some(workdir::read_depth(&workdir::resolve(work, d), w, h)?),
            None => None,
        };
        let (mut overlay, mut mask) = drawing.keyframe(k, &frame, depth.as_deref())?;
        if let (Some(left), Some(right)) = (read(&kf.left)?, read(&kf.right)?) {
            if left.dimensions() != (w, h) || right.dimensions() != (w, h) {
                return Err(unusable(format!(
                    "keyframe {k}'s side views are not the size of its image ({w}x{h})"
                )));
            }
            let blank = RgbImage::new(w, h);
            overlay = panorama([&left, &overlay, &right]);
            mask = panorama([&blank, &mask, &blank]);
        }
        let save = |suffix: &str, img: RgbImage| -> Result<String> {
            let rel = format!("{}/kf{k:02}.{suffix}.png", record.id);
            let to = workdir::resolve(work, &rel);
            workdir::save_png(&img.into(), &to).map_err(|e| Error::io(&to, e))?;
            Ok(rel)
        };
        written.push((save("overlay", overlay)?, save("mask", mask)?));
    }
    drop(drawing);
    if let Some(kfs) = record.keyframes.as_mut() {
        for (kf, (overlay, mask)) in kfs.iter_mut().zip(written) {
            kf.overlay = Some(overlay);
            kf.mask = Some(mask);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::geometry::Pose;
    use crate::record::Step;

    #[test]
    fn agent_poses_are_raised_to_the_camera_and_camera_poses_kept() {
        let mut r = Record::new("x");
        let mut s = Step::new(Action::Forward);
        s.pose = Some(Pose::from_yaw([1.0, 0.0, 2.0], 0.0));
        r.steps.push(s);
        for (of, y) in [(PoseOf::Agent, 1.5), (PoseOf::Camera, 0.0)] {
            r.step_poses = Some(of);
            let c = with_camera_poses(&r, 1.5);
            assert_eq!(c.steps[0].pose.unwrap().t, [1.0, y, 2.0], "{of:?}");
        }
    }
}

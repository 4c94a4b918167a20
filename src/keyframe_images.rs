//! The images of a tracked video's keyframes: each keyframe's frame saved as `ID/kfNN.png` in the
//! work directory, and with depth (a folder of maps, or a depth model run again on the keyframes,
//! since tracking keeps no depth maps) its depth as `ID/kfNN.depth.png`, for the occlusion tests
//! of the prompts.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::perception::depth::DepthModel;
use crate::record::Record;
use crate::stage::{Context, Stage};
use crate::track::{self, Depth};
use crate::workdir;

/// Writes the keyframe images (and depth) of records tracked from a video.
pub struct KeyframeImages {
    /// How the video was read and where its depth comes from, as for tracking.
    pub opts: track::Options,
}

impl Stage for KeyframeImages {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        let unusable = |message: &str| Error::Unusable {
            id: record.id.clone(),
            message: message.into(),
        };
        let video = record
            .source
            .as_ref()
            .and_then(|s| s.path.as_deref())
            .map(PathBuf::from)
            .ok_or_else(|| unusable("has no video to take keyframe images from"))?;
        let work = cx.workdir;
        // Frame index → file, once per frame even when two keyframes share it.
        let mut wanted = BTreeMap::new();
        let steps = &record.steps;
        for (n, kf) in record.keyframes.iter_mut().flatten().enumerate() {
            let Some(frame) = steps
                .get(kf.step.min(steps.len().saturating_sub(1)))
                .and_then(|s| s.frame)
            else {
                continue;
            };
            let rel = format!("{}/kf{n:02}.png", record.id);
            let path = wanted.entry(frame).or_insert_with(|| work.join(&rel));
            kf.image = Some(
                path.strip_prefix(work)
                    .map_or(rel.clone(), |p| p.to_string_lossy().into_owned()),
            );
        }
        crate::video::write_frames(&video, self.opts.sampling, &wanted)?;

        let depth_path =
            |image: &str| format!("{}.depth.png", image.strip_suffix(".png").unwrap_or(image));
        match &self.opts.depth {
            Depth::None => {}
            Depth::Folder(_) | Depth::BesideVideo => {
                let dir = self.opts.depth.folder(&video).unwrap_or_default();
                for kf in record.keyframes.iter_mut().flatten() {
                    let (Some(frame), Some(image)) = (
                        steps.get(kf.step).and_then(|s| s.frame),
                        kf.image.as_deref(),
                    ) else {
                        continue;
                    };
                    let rel = depth_path(image);
                    let from = dir.join(format!("{frame:06}.png"));
                    let to = work.join(&rel);
                    workdir::write_file(&to, |tmp| std::fs::copy(&from, tmp).map(drop))
                        .map_err(|e| Error::io(&from, e))?;
                    kf.depth = Some(rel);
                }
            }
            Depth::Model(path, kind) => {
                let camera = record
                    .camera
                    .ok_or_else(|| unusable("has keyframe images but no camera"))?;
                let mut model = DepthModel::open(path, *kind, self.opts.odometry.eye_height, 0)?;
                for kf in record.keyframes.iter_mut().flatten() {
                    let Some(image) = kf.image.clone() else {
                        continue;
                    };
                    let frame = workdir::read_rgb(&workdir::resolve(work, &image))?;
                    let Some(depth) = model.predict(frame.as_raw(), &camera)? else {
                        continue;
                    };
                    let rel = depth_path(&image);
                    let to = work.join(&rel);
                    let png = workdir::depth_png(&depth, camera.width, camera.height)
                        .ok_or_else(|| unusable("the depth model gave a map of another size"))?;
                    workdir::save_png(&png.into(), &to).map_err(|e| Error::io(&to, e))?;
                    kf.depth = Some(rel);
                }
            }
        }
        Ok(())
    }
}

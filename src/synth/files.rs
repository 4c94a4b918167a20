//! A tour's files: the video, its ground truth beside it (`VIDEO.gt.json`), its depth
//! (`VIDEO.depth/`) and a simulator's views of every step ([`crate::views`]'s layout), each
//! written whole or not at all; and the [`Synthesize`] stage that writes them and fills the
//! true record.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::record::Record;
use crate::stage::{Context, Progress, Stage};
use crate::video::Writer;
use crate::workdir::{self, beside};

use super::Tour;

/// Writes a tour's files and makes its true record.
pub struct Synthesize {
    /// The tour.
    pub tour: Tour,
    /// Also write every frame's depth, as `VIDEO.depth/000000.png` …
    pub depth: bool,
    /// Also write every step's views into this folder, in the layout `vti render --views` reads.
    pub views: Option<PathBuf>,
}

impl Stage for Synthesize {
    /// `record` names the video to write in `source.path`; it becomes the tour's true record.
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        let video = record
            .source
            .as_ref()
            .and_then(|s| s.path.clone())
            .map(PathBuf::from)
            .ok_or_else(|| Error::Usage("a synthetic tour needs a video file to write".into()))?;
        if let Some(dir) = video.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let depth_dir = beside(&video, ".depth");
        if self.depth {
            workdir::write_folder(
                &depth_dir,
                |tmp| write_video(&self.tour, &video, Some(tmp), cx.progress),
                |p, e| Error::io(p, e),
            )?;
        } else {
            write_video(&self.tour, &video, None, cx.progress)?;
        }
        let name = |p: &Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let truth = self.tour.truth(
            &name(&video),
            self.depth.then(|| name(&depth_dir)).as_deref(),
        );
        let truth_path = beside(&video, ".gt.json");
        let text = serde_json::to_string(&truth).map_err(|e| Error::Parameter(e.to_string()))?;
        workdir::write_file(&truth_path, |tmp| std::fs::write(tmp, format!("{text}\n")))
            .map_err(|e| Error::io(&truth_path, e))?;
        if let Some(dir) = &self.views {
            write_views(&self.tour, dir, &record.id, cx.progress)?;
        }
        *record = self.tour.record(&record.id, &video.to_string_lossy());
        Ok(())
    }
}

/// Renders every frame of `tour` into `video`, and its depth into the folder `depth` when given.
pub fn write_video(
    tour: &Tour,
    video: &Path,
    depth: Option<&Path>,
    progress: &dyn Progress,
) -> Result<()> {
    let (w, h) = (tour.spec.camera.width, tour.spec.camera.height);
    let mut writer = Writer::create(video, w, h, tour.spec.fps)?;
    progress.start("rendering", tour.frames.len() as u64);
    for k in 0..tour.frames.len() {
        let view = tour.render(k);
        writer.push(&view.rgb)?;
        if let Some(dir) = depth {
            save_depth(&view.depth, w, h, &dir.join(format!("{k:06}.png")))?;
        }
        progress.set(k as u64 + 1);
    }
    progress.finish();
    writer.finish()?;
    Ok(())
}

/// Writes the views of every step of `tour` into `dir`/`id` (replacing what was there), in the
/// layout of [`crate::views`].
pub fn write_views(tour: &Tour, dir: &Path, id: &str, progress: &dyn Progress) -> Result<()> {
    let folder = crate::views::folder(dir, id)?;
    let (w, h) = (tour.spec.camera.width, tour.spec.camera.height);
    progress.start("rendering views", tour.actions.len() as u64);
    let written = workdir::write_folder(
        &folder,
        |tmp| {
            for (step, pose) in tour.step_poses().iter().enumerate() {
                let at = crate::views::step_views(tmp, step);
                let [centre, left, right] = tour.views_at(pose);
                for (view, path) in [
                    (&centre, &at.centre),
                    (&left, &at.left),
                    (&right, &at.right),
                ] {
                    let img = image::RgbImage::from_raw(w, h, view.rgb.clone())
                        .ok_or_else(|| Error::Parameter("a view of the wrong size".into()))?;
                    workdir::save_png(&img.into(), path).map_err(|e| Error::io(path, e))?;
                }
                save_depth(&centre.depth, w, h, &at.depth)?;
                progress.set(step as u64 + 1);
            }
            Ok(())
        },
        |p, e| Error::io(p, e),
    );
    progress.finish();
    written
}

fn save_depth(depth: &[f32], w: u32, h: u32, path: &Path) -> Result<()> {
    let img = workdir::depth_png(depth, w, h)
        .ok_or_else(|| Error::Parameter("a depth map of the wrong size".into()))?;
    workdir::save_png(&img.into(), path).map_err(|e| Error::io(path, e))
}

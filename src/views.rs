//! Views of simulator episodes on disk: the directory layout in which a simulator (Habitat, or
//! `vti synth --views`) hands `vti render` the frames and depth of a trajectory's steps.
//!
//! ```text
//! VIEWS/<record id>/0000.png         the view after 0 actions (the start), any size (or .jpg)
//! VIEWS/<record id>/0000.depth.png   its z-depth, 16-bit PNG of millimetres (0: unknown); optional
//! VIEWS/<record id>/0000.left.png    the views turned 90° left and right, the centre's size
//!                                    (or .jpg);
//! VIEWS/<record id>/0000.right.png   optional, both or neither
//! VIEWS/<record id>/0007.png         the view after 7 actions, and so on
//! ```
//!
//! Only the steps that are keyframes are needed; a simulator may as well write every step. Step
//! numbers have at least four digits (`0012`, `12345`).

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::record::Record;
use crate::stage::{Context, Stage};

/// The files of one step's views.
#[derive(Debug, Clone, PartialEq)]
pub struct StepViews {
    /// The centre (ego-centric) view.
    pub centre: PathBuf,
    /// Its depth map.
    pub depth: PathBuf,
    /// The view 90° to the left.
    pub left: PathBuf,
    /// The view 90° to the right.
    pub right: PathBuf,
}

/// The folder of record `id`'s views; ids that would leave `dir` are refused.
pub fn folder(dir: &Path, id: &str) -> Result<PathBuf> {
    let plain = Path::new(id).components().count() == 1
        && !matches!(id, "" | "." | "..")
        && !id.contains(['/', '\\']);
    if !plain {
        return Err(Error::Unusable {
            id: id.to_string(),
            message: "has an id that cannot name a folder (it is empty or has a path in it)".into(),
        });
    }
    Ok(dir.join(id))
}

/// `path`, or the same name with `.jpg` for `.png` where only that exists (simulators often
/// save colour views as JPEG; depth has to be a 16-bit PNG).
fn png_or_jpg(path: PathBuf) -> PathBuf {
    let jpg = path.with_extension("jpg");
    if !path.is_file() && jpg.is_file() {
        jpg
    } else {
        path
    }
}

/// Where the views after `step` actions lie in `folder` (PNG names; see [`attach`] for JPEG).
pub fn step_views(folder: &Path, step: usize) -> StepViews {
    let at = |suffix: &str| folder.join(format!("{step:04}{suffix}.png"));
    StepViews {
        centre: at(""),
        depth: at(".depth"),
        left: at(".left"),
        right: at(".right"),
    }
}

/// The stage that takes keyframe images from a folder of simulator views.
pub struct AttachViews {
    dir: PathBuf,
}

impl AttachViews {
    /// Views from `dir` (kept as an absolute path, since records name the files absolutely).
    pub fn new(dir: &Path) -> Result<AttachViews> {
        let dir = std::path::absolute(dir).map_err(|e| Error::io(dir, e))?;
        Ok(AttachViews { dir })
    }
}

impl Stage for AttachViews {
    fn apply(&mut self, record: &mut Record, _: &Context) -> Result<()> {
        attach(record, &self.dir)
    }
}

/// Names each keyframe's views from `dir` (absolute) in the keyframe (`image`, and `depth`,
/// `left`, `right` where those files exist), for keyframes that have no image yet. A missing
/// centre view, or a left view without a right one, is an error.
fn attach(record: &mut Record, dir: &Path) -> Result<()> {
    let folder = folder(dir, &record.id)?;
    let id = record.id.clone();
    for (k, kf) in record.keyframes.iter_mut().flatten().enumerate() {
        if kf.image.is_some() {
            continue;
        }
        let mut views = step_views(&folder, kf.step);
        for p in [&mut views.centre, &mut views.left, &mut views.right] {
            *p = png_or_jpg(std::mem::take(p));
        }
        if !views.centre.is_file() {
            return Err(Error::Unusable {
                id,
                message: format!(
                    "keyframe {k} has no view: {} is missing",
                    views.centre.display()
                ),
            });
        }
        let (left, right) = (views.left.is_file(), views.right.is_file());
        if left != right {
            let missing = if left { &views.right } else { &views.left };
            return Err(Error::Unusable {
                id,
                message: format!(
                    "keyframe {k} has one side view: {} is missing",
                    missing.display()
                ),
            });
        }
        let path = |p: &Path| Some(p.to_string_lossy().into_owned());
        kf.image = path(&views.centre);
        if views.depth.is_file() {
            kf.depth = path(&views.depth);
        }
        if left {
            kf.left = path(&views.left);
            kf.right = path(&views.right);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Keyframe;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    fn record(steps: &[usize]) -> Record {
        let mut r = Record::new("ep1");
        r.keyframes = Some(
            steps
                .iter()
                .map(|&step| Keyframe::new(step, None))
                .collect(),
        );
        r
    }

    #[test]
    fn keyframes_get_the_views_of_their_steps() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("ep1");
        for name in [
            "0000.png",
            "0000.left.jpg",
            "0000.right.png",
            "0012.jpg",
            "0012.depth.png",
        ] {
            touch(&f.join(name));
        }
        let mut r = record(&[0, 12]);
        attach(&mut r, dir.path()).unwrap();
        let kfs = r.keyframes.unwrap();
        let get = |k: usize, key: &str| {
            let kf = &kfs[k];
            match key {
                "image" => kf.image.clone(),
                "depth" => kf.depth.clone(),
                "left" => kf.left.clone(),
                _ => kf.right.clone(),
            }
        };
        assert!(get(0, "image").unwrap().ends_with("ep1/0000.png"));
        assert!(get(0, "left").unwrap().ends_with("0000.left.jpg"));
        assert!(get(1, "image").unwrap().ends_with("ep1/0012.jpg"));
        assert_eq!(get(0, "depth"), None);
        assert!(get(1, "depth").unwrap().ends_with("0012.depth.png"));
        assert_eq!(get(1, "right"), None);
    }

    #[test]
    fn missing_views_and_unsafe_ids_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        touch(&dir.path().join("ep1/0000.png"));
        touch(&dir.path().join("ep1/0000.left.png"));
        let err = attach(&mut record(&[0]), dir.path())
            .unwrap_err()
            .to_string();
        assert!(err.contains("0000.right.png is missing"), "{err}");
        let err = attach(&mut record(&[3]), dir.path())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("keyframe 0 has no view") && err.contains("0003.png"),
            "{err}"
        );
        for id in ["../x", "a/b", "..", ""] {
            assert!(folder(dir.path(), id).is_err(), "{id}");
        }
    }
}

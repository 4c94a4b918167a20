//! The work directory, where stages keep binary artefacts (frames, depth, masks, overlays).
//!
//! Records refer to those files by paths relative to the work directory, so a batch of records and
//! its work directory can be moved together. Absolute paths are used as they are.

use std::path::{Path, PathBuf};

/// The work directory used when `--workdir` is not given.
pub const DEFAULT: &str = "vti-work";

/// Resolves a path found in a record against the work directory.
pub fn resolve(workdir: &Path, path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        workdir.join(p)
    }
}

/// Reads an image file as 8-bit RGB.
pub fn read_rgb(path: &Path) -> crate::Result<image::RgbImage> {
    image::open(path).map(|i| i.into_rgb8()).map_err(|e| {
        crate::Error::Parameter(format!("{}: cannot read an image ({e})", path.display()))
    })
}

/// Saves an image as PNG at `path` atomically (written beside it under a hidden name, then
/// renamed), creating the folder; a failed write leaves nothing at `path`.
pub fn save_png(img: &image::DynamicImage, path: &Path) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let partial = path.with_file_name(format!(".{name}.partial.png"));
    let written = img
        .save_with_format(&partial, image::ImageFormat::Png)
        .map_err(std::io::Error::other)
        .and_then(|_| std::fs::rename(&partial, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    written
}

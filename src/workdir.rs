//! The work directory, where stages keep binary artefacts (frames, depth, masks, overlays), and
//! the one way vti writes files and folders and reads images.
//!
//! Records refer to artefacts by paths relative to the work directory, so a batch of records and
//! its work directory can be moved together. Absolute paths are used as they are.
//!
//! Every file and folder vti writes appears only when complete: it is written under a hidden
//! temporary name beside its destination and renamed into place, so an interrupted run never
//! leaves a partial output behind ([`Pending`], [`write_file`], [`write_folder`]).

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

/// `path` with `suffix` appended to its file name (`tour.mp4` → `tour.mp4.depth`).
pub fn beside(path: &Path, suffix: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{name}{suffix}"))
}

/// A file or folder being written under a temporary name beside its destination. [`commit`]
/// moves it into place (replacing what was there); dropped without that, it is removed.
///
/// [`commit`]: Pending::commit
#[derive(Debug)]
pub struct Pending {
    tmp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl Pending {
    /// A temporary name for `dest`, in the same folder (created if needed) so that the final
    /// rename stays on one file system. The name keeps `dest`'s extension, for writers that
    /// choose a format by it.
    pub fn new(dest: &Path) -> std::io::Result<Pending> {
        let name = dest.file_name().ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{} is not a file name", dest.display()),
            )
        })?;
        if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let ext = dest
            .extension()
            .map(|e| format!(".{}", e.to_string_lossy()))
            .unwrap_or_default();
        let tmp = dest.with_file_name(format!(
            ".{}.{}.partial{ext}",
            name.to_string_lossy(),
            std::process::id()
        ));
        remove(&tmp);
        Ok(Pending {
            tmp,
            dest: dest.to_path_buf(),
            committed: false,
        })
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The final name.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Moves the written file or folder into place.
    pub fn commit(mut self) -> std::io::Result<()> {
        if self.tmp.is_dir() {
            remove(&self.dest);
        }
        std::fs::rename(&self.tmp, &self.dest)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if !self.committed {
            remove(&self.tmp);
        }
    }
}

fn remove(path: &Path) {
    if path.is_dir() {
        let _ = std::fs::remove_dir_all(path);
    } else {
        let _ = std::fs::remove_file(path);
    }
}

/// Writes the file `dest` whole through `write`, which is given the temporary path to write.
pub fn write_file(
    dest: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let pending = Pending::new(dest)?;
    write(pending.path())?;
    pending.commit()
}

/// Builds the folder `dest` whole through `build`, which is given the temporary folder (created,
/// empty) to fill; the finished folder replaces whatever `dest` was. File-system errors become
/// the caller's through `io_error`.
pub fn write_folder<E>(
    dest: &Path,
    build: impl FnOnce(&Path) -> Result<(), E>,
    io_error: impl Fn(&Path, std::io::Error) -> E,
) -> Result<(), E> {
    let pending = Pending::new(dest).map_err(|e| io_error(dest, e))?;
    std::fs::create_dir_all(pending.path()).map_err(|e| io_error(dest, e))?;
    build(pending.path())?;
    pending.commit().map_err(|e| io_error(dest, e))
}

/// Saves an image as PNG at `path`, whole or not at all, creating the folder.
pub fn save_png(img: &image::DynamicImage, path: &Path) -> std::io::Result<()> {
    write_file(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(std::io::Error::other)
    })
}

/// A depth map in metres as a 16-bit PNG image of millimetres (0: unknown), or `None` when the
/// map is not `width`×`height`.
pub fn depth_png(
    depth: &[f32],
    width: u32,
    height: u32,
) -> Option<image::ImageBuffer<image::Luma<u16>, Vec<u16>>> {
    let mm: Vec<u16> = depth
        .iter()
        .map(|&d| (d as f64 * 1000.0).round().clamp(0.0, 65535.0) as u16)
        .collect();
    image::ImageBuffer::from_raw(width, height, mm)
}

/// An image file that cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot read an image ({message})", path.display())]
pub struct ImageError {
    /// The image file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub message: String,
}

/// Reads an image file (PNG or JPEG).
pub fn read_image(path: &Path) -> Result<image::DynamicImage, ImageError> {
    image::open(path).map_err(|e| ImageError {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Reads an image file as 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<image::RgbImage, ImageError> {
    read_image(path).map(|i| i.into_rgb8())
}

/// A 16-bit PNG depth map in millimetres (0 or 65535: unknown), in metres, sampled at `w`×`h` by the
/// nearest pixel (depth must not be blurred across edges).
pub fn read_depth(path: &Path, w: u32, h: u32) -> Result<Vec<f32>, ImageError> {
    let img = read_image(path)?.into_luma16();
    let (dw, dh) = img.dimensions();
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let sx = (((x as f64 + 0.5) * dw as f64 / w as f64) as u32).min(dw - 1);
            let sy = (((y as f64 + 0.5) * dh as f64 / h as f64) as u32).min(dh - 1);
            // 65535 is "no reading" in 7-Scenes and other Kinect data, like 0.
            let mm = img.get_pixel(sx, sy)[0];
            out.push(if mm == u16::MAX { 0.0 } else { mm as f32 / 1000.0 });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_nothing_and_a_finished_one_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("sub/out.txt");
        let failed = write_file(&dest, |tmp| {
            std::fs::write(tmp, "half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(failed.is_err() && !dest.exists());
        assert_eq!(
            std::fs::read_dir(dir.path().join("sub")).unwrap().count(),
            0
        );
        write_file(&dest, |tmp| std::fs::write(tmp, "whole")).unwrap();
        assert_eq!(std::fs::read_to_string(&dest).unwrap(), "whole");

        let folder = dir.path().join("views");
        std::fs::create_dir_all(folder.join("old")).unwrap();
        let failed = write_folder(
            &folder,
            |tmp| std::fs::write(tmp.join("a"), "1").and(Err(std::io::Error::other("stopped"))),
            |_, e| e,
        );
        assert!(failed.is_err() && folder.join("old").exists());
        write_folder(&folder, |tmp| std::fs::write(tmp.join("a"), "1"), |_, e| e).unwrap();
        assert!(folder.join("a").exists() && !folder.join("old").exists());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            2,
            "no temporaries left"
        );
    }
}

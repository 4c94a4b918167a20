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

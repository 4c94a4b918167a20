//! The output folders of `vti report` and `vti humaneval sheet`: names that are safe in paths
//! and URLs, copies of the work directory's images, and the check that a folder about to be
//! replaced is one vti wrote.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The file that marks a folder as written by vti (its content names the command), so that a
/// later run may replace it; any other non-empty folder is left alone.
pub const MARKER: &str = ".vti-output";

/// Fails when `out` exists and is neither empty nor a folder this program wrote (with a
/// [`MARKER`]): replacing it would delete someone's files.
pub fn check_replaceable(out: &Path) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(Error::Usage(format!(
            "{}: exists and is not a folder; choose another --out",
            out.display()
        )));
    }
    let empty = std::fs::read_dir(out)
        .map_err(|e| Error::io(out, e))?
        .next()
        .is_none();
    if empty || out.join(MARKER).is_file() {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "{}: exists and was not written by vti; choose another --out or remove it",
            out.display()
        )))
    }
}

/// A name made of `[A-Za-z0-9._-]` only, not starting with a dot, unique among the names
/// `taken` (a numeric suffix is added when needed), and added to them.
pub fn unique_name(wanted: &str, taken: &mut BTreeSet<String>) -> String {
    let mut base: String = wanted
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .take(80)
        .collect();
    if base.is_empty() || base.starts_with('.') {
        base.insert(0, '_');
    }
    let mut name = base.clone();
    let mut n = 2;
    // Compared without case: two names that differ only in case are one file on some disks.
    while taken.contains(&name.to_lowercase()) {
        name = format!("{base}-{n}");
        n += 1;
    }
    taken.insert(name.to_lowercase());
    name
}

/// The extension to give a copy of `src`: its own when it is short and alphanumeric, else `img`.
pub fn extension(src: &str) -> String {
    Path::new(src)
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .filter(|e| !e.is_empty() && e.len() <= 5 && e.chars().all(|c| c.is_ascii_alphanumeric()))
        .unwrap_or_else(|| "img".to_string())
}

/// Copies the artefact `path` (as record `id` names it, relative to `workdir` or absolute) to
/// `dest`; `what` says which file it is in the error (`keyframe 2's overlay`).
pub fn copy_artefact(workdir: &Path, path: &str, dest: &Path, id: &str, what: &str) -> Result<()> {
    let src: PathBuf = crate::workdir::resolve(workdir, path);
    if let Some(dir) = dest.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    std::fs::copy(&src, dest).map_err(|e| Error::Unusable {
        id: id.to_string(),
        message: format!("{what} {}: {e}", src.display()),
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_safe_and_unique() {
        let mut taken = BTreeSet::new();
        assert_eq!(unique_name("tour 1/ä", &mut taken), "tour_1__");
        assert_eq!(unique_name("tour_1__", &mut taken), "tour_1__-2");
        assert_eq!(unique_name("TOUR_1__", &mut taken), "TOUR_1__-3");
        assert_eq!(unique_name("..", &mut taken), "_..");
        assert_eq!(unique_name("", &mut taken), "_");
        assert_eq!(unique_name("<script>", &mut taken), "_script_");
    }

    #[test]
    fn extensions_are_kept_when_plain() {
        assert_eq!(extension("a/kf00.PNG"), "png");
        assert_eq!(extension("a/kf00.overlay.jpg"), "jpg");
        assert_eq!(extension("a/kf00"), "img");
        assert_eq!(extension("a/kf00.p\"ng"), "img");
    }

    #[test]
    fn only_empty_or_marked_folders_are_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        assert!(check_replaceable(&out).is_ok());
        std::fs::create_dir(&out).unwrap();
        assert!(check_replaceable(&out).is_ok());
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = check_replaceable(&out).unwrap_err().to_string();
        assert!(e.contains("not written by vti"), "{e}");
        std::fs::write(out.join(MARKER), "report").unwrap();
        assert!(check_replaceable(&out).is_ok());
        let file = dir.path().join("f");
        std::fs::write(&file, "").unwrap();
        assert!(check_replaceable(&file).is_err());
    }
}

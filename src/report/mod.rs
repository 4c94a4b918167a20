//! Static HTML for people: the report of a batch of records (`vti report`) and the sheet raters
//! fill in for the human evaluation of §4.6 ([`humaneval`]); and the picture of a tracked path
//! against its truth (`vti eval trajectory --plot`, [`trajectory`]).
//!
//! A report is a folder: `index.html` (one row per record, then the items that failed) and
//! `records/NAME/index.html` for each record, with copies of its keyframes and their overlays
//! beside it, so the folder can be moved, mailed or opened from disk on a machine with no
//! network. Pages use no script and fetch nothing. The folder is built under a temporary name
//! and renamed into place when complete.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::record::{Record, RecordReader};

pub mod files;
pub mod html;
pub mod humaneval;
pub mod page;
pub mod plot;
pub mod trajectory;

/// An item of a batch that failed, as a batch folder's `failures.jsonl` lists it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Failed {
    /// The video or record that failed.
    pub item: String,
    /// Why.
    pub error: String,
}

/// One sampled frame of a tracked camera path (`vti track --poses`, or a record's
/// `camera_path`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CameraPoint {
    /// Time in the video, seconds.
    #[serde(default)]
    pub t: Option<f64>,
    /// Frame index.
    #[serde(default)]
    pub frame: Option<u64>,
    /// The camera's pose.
    pub pose: Pose,
    /// How the pose was estimated (`pnp`, `essential`, `rotation`, …).
    #[serde(default)]
    pub method: Option<String>,
}

/// A record to report, with the work directory its artefact paths are relative to (a batch's
/// records have their own).
#[derive(Debug, Clone)]
pub struct Entry {
    /// The record.
    pub record: Record,
    /// Its work directory.
    pub workdir: PathBuf,
}

/// What a report is made from besides the records.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Tracked camera paths by record id (from `vti track --poses`); they take precedence over
    /// a record's own `camera_path`.
    pub poses: BTreeMap<String, Vec<CameraPoint>>,
    /// Items that failed, listed on the index page.
    pub failures: Vec<Failed>,
    /// The input files, named on the index page.
    pub inputs: Vec<String>,
}

/// What a written report holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    /// Record pages.
    pub pages: usize,
    /// Image files copied.
    pub images: usize,
}

/// Reads every record of a JSON Lines file (plain or gzip).
pub fn read_records(path: &Path) -> Result<Vec<Record>> {
    RecordReader::new(crate::io::open_input(path)?, path).collect()
}

/// Reads a batch's failures list: JSON Lines of `{"item", "error"}` (other keys are ignored).
pub fn read_failures(path: &Path) -> Result<Vec<Failed>> {
    json_lines(path, |v| {
        serde_json::from_value::<Failed>(v).map_err(|e| e.to_string())
    })
}

/// Reads `vti track --poses` output: one JSON line per frame, `{video, frame, t, pose, method}`,
/// grouped by video (the record's id), in file order.
pub fn read_poses(path: &Path) -> Result<BTreeMap<String, Vec<CameraPoint>>> {
    #[derive(Deserialize)]
    struct Line {
        video: String,
        #[serde(flatten)]
        point: CameraPoint,
    }
    let lines = json_lines(path, |v| {
        serde_json::from_value::<Line>(v).map_err(|e| e.to_string())
    })?;
    let mut by_video: BTreeMap<String, Vec<CameraPoint>> = BTreeMap::new();
    for l in lines {
        by_video.entry(l.video).or_default().push(l.point);
    }
    Ok(by_video)
}

/// A record's own tracked camera path, `camera_path`: an array of `{t, frame, pose, method}`.
/// `None` when it has none; an error naming the record when it is malformed.
pub fn camera_path(record: &Record) -> Result<Option<Vec<CameraPoint>>> {
    let Some(v) = record.extra.get("camera_path") else {
        return Ok(None);
    };
    serde_json::from_value(v.clone())
        .map(Some)
        .map_err(|e| Error::Unusable {
            id: record.id.clone(),
            message: format!("camera_path: {e}"),
        })
}

/// Parses each non-blank line of a JSON Lines file with `parse`, naming file and line in errors.
fn json_lines<T>(
    path: &Path,
    parse: impl Fn(Value) -> std::result::Result<T, String>,
) -> Result<Vec<T>> {
    let reader = crate::io::open_input(path)?;
    let mut out = Vec::new();
    for (k, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| Error::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| Error::Input {
            path: path.to_path_buf(),
            message: format!("line {}: {message}", k + 1),
        };
        let value: Value =
            serde_json::from_str(&line).map_err(|e| bad(format!("not valid JSON: {e}")))?;
        out.push(parse(value).map_err(bad)?);
    }
    Ok(out)
}

/// Writes the report of `entries` to the folder `out`, replacing a report written there before
/// (any other non-empty folder is refused). Images are copied from each entry's work directory;
/// a keyframe image that is missing is an error naming the record and the file.
pub fn write(entries: &[Entry], options: &Options, out: &Path) -> Result<Written> {
    files::check_replaceable(out)?;
    let mut written = Written {
        pages: 0,
        images: 0,
    };
    crate::workdir::write_folder(
        out,
        |root| {
            let mut taken = BTreeSet::new();
            let names: Vec<String> = entries
                .iter()
                .map(|e| files::unique_name(&e.record.id, &mut taken))
                .collect();
            let mut rows = Vec::with_capacity(entries.len());
            for (k, (entry, name)) in entries.iter().zip(&names).enumerate() {
                let record = &entry.record;
                let dir = root.join("records").join(name);
                let images = copy_keyframes(record, &entry.workdir, &dir)?;
                written.images += images
                    .iter()
                    .map(|k| k.image.is_some() as usize + k.overlay.is_some() as usize)
                    .sum::<usize>();
                let track = match options.poses.get(&record.id) {
                    Some(p) => Some(p.clone()),
                    None => camera_path(record)?,
                };
                // The records before and after this one, for paging through a batch.
                let neighbour = |j: Option<usize>| {
                    let j = j?;
                    Some((names.get(j)?.as_str(), entries.get(j)?.record.id.as_str()))
                };
                let nav = page::Neighbours {
                    previous: neighbour(k.checked_sub(1)),
                    next: neighbour(Some(k + 1)),
                };
                // The picture `vti batch` drew against the truth, when the record has one.
                let truth_plot = match record.extra.get("truth").and_then(|t| t["plot"].as_str()) {
                    Some(src) => {
                        files::copy_artefact(&entry.workdir, src, &dir.join("truth.png"), &record.id, "truth plot")?;
                        written.images += 1;
                        Some("truth.png")
                    }
                    None => None,
                };
                let html = page::record(record, &images, track.as_deref(), truth_plot, &nav);
                write_text(&dir.join("index.html"), &html)?;
                rows.push(page::Row {
                    record,
                    href: format!("records/{name}/index.html"),
                    thumb: images
                        .iter()
                        .find_map(|k| k.overlay.as_ref().or(k.image.as_ref()))
                        .map(|f| format!("records/{name}/{f}")),
                });
                written.pages += 1;
            }
            let index = page::index(&rows, &options.failures, &options.inputs);
            write_text(&root.join("index.html"), &index)?;
            write_text(&root.join(files::MARKER), "vti report\n")
        },
        |p, e| Error::io(p, e),
    )?;
    Ok(written)
}

/// A keyframe's copies in its record's folder, by file name (`None`: the record names none).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyframeFiles {
    /// The plain view.
    pub image: Option<String>,
    /// The view with the prompts drawn on it.
    pub overlay: Option<String>,
}

/// Copies each keyframe's image and overlay into `dir` as `kfNN.EXT` and `kfNN.overlay.EXT`.
fn copy_keyframes(record: &Record, workdir: &Path, dir: &Path) -> Result<Vec<KeyframeFiles>> {
    let mut out = Vec::new();
    for (k, kf) in record.keyframes.iter().flatten().enumerate() {
        let copy = |src: &Option<String>, suffix: &str, what: &str| -> Result<Option<String>> {
            let Some(src) = src else { return Ok(None) };
            let name = format!("kf{k:02}{suffix}.{}", files::extension(src));
            let what = format!("keyframe {k}'s {what}");
            files::copy_artefact(workdir, src, &dir.join(&name), &record.id, &what)?;
            Ok(Some(name))
        };
        let image = copy(&kf.image, "", "image")?;
        let overlay = copy(&kf.overlay, ".overlay", "overlay")?;
        out.push(KeyframeFiles { image, overlay });
    }
    Ok(out)
}

/// Writes `text` to `path`, creating its folder.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_are_grouped_by_video_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("poses.jsonl");
        let pose = r#""pose": {"t": [1, 0, 2], "q": [0, 0, 0, 1]}"#;
        let text = format!(
            "{{\"video\": \"a\", \"frame\": 0, \"t\": 0.0, {pose}, \"method\": \"pnp\"}}\n\n\
             {{\"video\": \"b\", {pose}}}\n{{\"video\": \"a\", \"frame\": 3, {pose}}}\n"
        );
        std::fs::write(&p, text).unwrap();
        let by = read_poses(&p).unwrap();
        assert_eq!(by["a"].len(), 2);
        assert_eq!(by["a"][1].frame, Some(3));
        assert_eq!(by["b"][0].pose.t, [1.0, 0.0, 2.0]);
        std::fs::write(&p, "{\"video\": \"a\"}\n").unwrap();
        let e = read_poses(&p).unwrap_err().to_string();
        assert!(
            e.contains("poses.jsonl: line 1: missing field `pose`"),
            "{e}"
        );
    }

    #[test]
    fn a_malformed_camera_path_names_its_record() {
        let mut r = Record::new("t1");
        assert_eq!(camera_path(&r).unwrap(), None);
        r.extra
            .insert("camera_path".into(), serde_json::json!([{"t": 0.0}]));
        let e = camera_path(&r).unwrap_err().to_string();
        assert!(
            e.starts_with("record t1: camera_path: missing field `pose`"),
            "{e}"
        );
        r.extra.insert(
            "camera_path".into(),
            serde_json::json!([{"t": 0.5, "frame": 5, "pose": {"t": [0, 0, 0], "q": [0, 0, 0, 1]}}]),
        );
        assert_eq!(camera_path(&r).unwrap().unwrap()[0].frame, Some(5));
    }
}

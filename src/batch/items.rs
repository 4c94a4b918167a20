//! The videos of a batch: every video below a folder, the files a glob names, or the rows of a
//! manifest with their camera and extent.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::error::{Error, Result};
use crate::geometry::lens::{Lens, Model};
use crate::metrics::trajectory::Format;
use crate::io::is_video;

/// One video to process, with what the manifest says about its camera and extent.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Item {
    /// Unique name: the video's path relative to the folder (or the manifest), extension dropped,
    /// `-` between folders.
    pub id: String,
    /// The video.
    pub video: PathBuf,
    /// Horizontal field of view, degrees.
    pub fov: Option<f64>,
    /// `[fx, fy, cx, cy]`, pixels of the full-size upright frames.
    pub intrinsics: Option<[f64; 4]>,
    /// The lens's distortion (the `distortion` and `camera` columns).
    pub lens: Option<Lens>,
    /// The camera's true path, to score the tracked one against.
    pub truth: Option<Truth>,
    /// The camera's height above the floor, metres.
    pub eye_height: Option<f64>,
    /// Where to start, seconds.
    pub start: Option<f64>,
    /// Where to end, seconds.
    pub end: Option<f64>,
}

/// A ground-truth camera path: a file of `format`, its times seconds from its first pose, which
/// is taken to be the video's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The file (a folder for 7-Scenes).
    pub path: PathBuf,
    /// Its layout.
    pub format: Format,
    /// The up direction in its world, where its mean up is not (`truth_up`: TUM's is +z).
    pub up: Option<[f64; 3]>,
}

/// The items of `inputs`: folders (every video below them), manifests (`.csv` or `.jsonl`) and
/// videos; a path with `*` or `?` in its file name is a glob over its folder. Sorted by id; two
/// items with one id are an error.
pub fn discover(inputs: &[PathBuf]) -> Result<Vec<Item>> {
    let mut items = Vec::new();
    for input in inputs {
        let name = input.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.as_deref().is_some_and(|n| n.contains(['*', '?'])) {
            items.extend(glob(input)?);
        } else if input.is_dir() {
            let mut videos = Vec::new();
            walk(input, &mut videos)?;
            items.extend(videos.into_iter().map(|v| Item {
                id: id_of(v.strip_prefix(input).unwrap_or(&v)),
                video: v,
                ..Item::default()
            }));
        } else if is_video(input) {
            items.push(Item {
                id: id_of(Path::new(input.file_name().unwrap_or(input.as_os_str()))),
                video: input.clone(),
                ..Item::default()
            });
        } else {
            items.extend(manifest(input)?);
        }
    }
    items.sort_by(|a, b| a.id.cmp(&b.id));
    if let Some(w) = items.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(Error::Usage(format!(
            "two videos have the id {:?} ({} and {}); give them distinct names or ids in a manifest",
            w[0].id,
            w[0].video.display(),
            w[1].video.display()
        )));
    }
    Ok(items)
}

/// A path without its extension, its components joined by `-` (an id names a folder of the work
/// directory, so it has no `/`).
fn id_of(rel: &Path) -> String {
    let s = rel.with_extension("");
    s.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("-")
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for e in entries {
        let path = e.map_err(|e| Error::io(dir, e))?.path();
        if path.is_dir() {
            walk(&path, out)?;
        } else if is_video(&path) {
            out.push(path);
        }
    }
    Ok(())
}

/// `*` (any run of characters) and `?` (one) in the file name; the folder is taken as it is.
fn glob(pattern: &Path) -> Result<Vec<Item>> {
    let dir = match pattern.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name: Vec<char> = pattern
        .file_name()
        .map(|n| n.to_string_lossy().chars().collect())
        .unwrap_or_default();
    fn matches(p: &[char], s: &[char]) -> bool {
        match (p.first(), s.first()) {
            (None, None) => true,
            (Some('*'), _) => matches(&p[1..], s) || (!s.is_empty() && matches(p, &s[1..])),
            (Some('?'), Some(_)) => matches(&p[1..], &s[1..]),
            (Some(a), Some(b)) if a == b => matches(&p[1..], &s[1..]),
            _ => false,
        }
    }
    let entries = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
    let mut items = Vec::new();
    for e in entries {
        let path = e.map_err(|e| Error::io(&dir, e))?.path();
        let file: Vec<char> = path
            .file_name()
            .map(|n| n.to_string_lossy().chars().collect())
            .unwrap_or_default();
        if path.is_file() && matches(&name, &file) {
            items.push(Item {
                id: id_of(Path::new(path.file_name().unwrap_or_default())),
                video: path,
                ..Item::default()
            });
        }
    }
    if items.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no file matches",
            pattern.display()
        )));
    }
    Ok(items)
}

/// A manifest: CSV with a header (`path` and any of `id`, `fov`, `intrinsics` as
/// "fx fy cx cy", `distortion` as "k1 k2 p1 p2 [k3]" or, with `camera` fisheye, "k1 k2 k3 k4",
/// `eye_height`, `start`, `end`, `truth` with `truth_format` and `truth_up` as "x y z", a
/// ground-truth path to score the tracked one against) or JSON Lines with those keys
/// (`intrinsics`, `distortion` and `truth_up` lists of numbers). Relative paths are relative to
/// the manifest's folder.
pub fn manifest(path: &Path) -> Result<Vec<Item>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let bad = |line: usize, message: String| Error::Record {
        path: path.into(),
        line,
        message,
    };
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let rows: Vec<(usize, BTreeMap<String, Value>)> = match ext.as_str() {
        "csv" => {
            let mut lines = text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty());
            let Some((_, header)) = lines.next() else {
                return Err(bad(1, "empty manifest".into()));
            };
            let names: Vec<String> = header.split(',').map(|h| h.trim().to_lowercase()).collect();
            lines
                .map(|(n, l)| {
                    let cells: Vec<&str> = l.split(',').map(str::trim).collect();
                    if cells.len() > names.len() {
                        return Err(bad(
                            n + 1,
                            format!("{} cells for {} columns", cells.len(), names.len()),
                        ));
                    }
                    let row = names
                        .iter()
                        .zip(cells)
                        .filter(|(_, c)| !c.is_empty())
                        .map(|(k, c)| (k.clone(), Value::String(c.to_string())))
                        .collect();
                    Ok((n + 1, row))
                })
                .collect::<Result<_>>()?
        }
        "jsonl" | "json" => text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(n, l)| {
                serde_json::from_str::<BTreeMap<String, Value>>(l)
                    .map(|row| (n + 1, row))
                    .map_err(|e| bad(n + 1, format!("not a JSON object: {e}")))
            })
            .collect::<Result<_>>()?,
        _ => {
            return Err(Error::Usage(format!(
                "{}: not a folder, a video, or a manifest (.csv or .jsonl)",
                path.display()
            )));
        }
    };
    rows.into_iter()
        .map(|(n, row)| item_of(&row, base).map_err(|m| bad(n, m)))
        .collect()
}

/// One manifest row as an item.
fn item_of(row: &BTreeMap<String, Value>, base: &Path) -> std::result::Result<Item, String> {
    const KEYS: [&str; 12] = [
        "path",
        "id",
        "fov",
        "intrinsics",
        "distortion",
        "camera",
        "eye_height",
        "start",
        "end",
        "truth",
        "truth_format",
        "truth_up",
    ];
    if let Some(k) = row.keys().find(|k| !KEYS.contains(&k.as_str())) {
        return Err(format!("unknown column {k:?} (known: {})", KEYS.join(", ")));
    }
    let number = |k: &str| -> std::result::Result<Option<f64>, String> {
        match row.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Number(n)) => Ok(n.as_f64()),
            Some(Value::String(s)) => s
                .parse::<f64>()
                .map(Some)
                .map_err(|_| format!("{k} {s:?} is not a number")),
            Some(v) => Err(format!("{k} {v} is not a number")),
        }
        .and_then(|v| match v {
            Some(x) if !x.is_finite() || x < 0.0 => Err(format!("{k} must be a number >= 0")),
            v => Ok(v),
        })
    };
    let video = match row.get("path") {
        Some(Value::String(p)) => base.join(p),
        _ => return Err("no \"path\"".into()),
    };
    // A list of numbers: space-separated in a CSV cell (commas separate the cells), a JSON list.
    let numbers = |k: &str, what: &str| -> std::result::Result<Option<Vec<f64>>, String> {
        let bad = || format!("{k}: {what}");
        match row.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => s
                .split_whitespace()
                .map(|x| x.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map(Some)
                .map_err(|_| format!("{k} {s:?}: {what}")),
            Some(Value::Array(a)) => a.iter().map(Value::as_f64).collect::<Option<_>>().map(Some).ok_or_else(bad),
            Some(_) => Err(bad()),
        }
    };
    let intrinsics = match numbers("intrinsics", "four numbers fx fy cx cy")? {
        None => None,
        Some(v) => Some(
            <[f64; 4]>::try_from(v).map_err(|_| "intrinsics: four numbers fx fy cx cy".to_string())?,
        ),
    };
    let model = match row.get("camera") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(match s.to_lowercase().as_str() {
            "pinhole" => Model::Pinhole,
            "fisheye" => Model::Fisheye,
            _ => return Err(format!("camera {s:?}: pinhole or fisheye")),
        }),
        Some(v) => return Err(format!("camera {v}: pinhole or fisheye")),
    };
    let lens = match (numbers("distortion", "numbers k1 k2 p1 p2 [k3], or k1 k2 k3 k4 for a fisheye")?, model) {
        (None, Some(Model::Fisheye)) => return Err("camera fisheye needs its distortion k1 k2 k3 k4".into()),
        (None, _) => None,
        (Some(k), model) => Some(Lens::new(model.unwrap_or_default(), &k).map_err(|e| format!("distortion: {e}"))?),
    };
    let up = match numbers("truth_up", "three numbers x y z")? {
        None => None,
        Some(v) => {
            let up = <[f64; 3]>::try_from(v).map_err(|_| "truth_up: three numbers x y z".to_string())?;
            if up.iter().map(|x| x * x).sum::<f64>() < 1e-12 {
                return Err("truth_up: a direction, not zero".into());
            }
            Some(up)
        }
    };
    let truth = match (row.get("truth"), row.get("truth_format")) {
        (None | Some(Value::Null), None | Some(Value::Null)) => None,
        (Some(Value::String(p)), format) => {
            let path = base.join(p);
            let format = match format {
                None | Some(Value::Null) => Format::of_path(&path),
                Some(Value::String(f)) => clap::ValueEnum::from_str(f, true).map_err(|_| {
                    format!("truth_format {f:?}: tum, csv, kitti, seven-scenes or vti")
                })?,
                Some(v) => return Err(format!("truth_format {v}: tum, csv, kitti, seven-scenes or vti")),
            };
            Some(Truth { path, format, up })
        }
        (None | Some(Value::Null), Some(_)) => return Err("truth_format without a truth".into()),
        (Some(v), _) => return Err(format!("truth {v} is not a path")),
    };
    if truth.is_none() && up.is_some() {
        return Err("truth_up without a truth".into());
    }
    let (start, end) = (number("start")?, number("end")?);
    if let (Some(s), Some(e)) = (start, end) {
        if e <= s {
            return Err(format!("end {e} is not after start {s}"));
        }
    }
    let id = match row.get("id") {
        Some(Value::String(s)) if !s.is_empty() => s.clone(),
        Some(Value::Number(n)) => n.to_string(),
        _ => id_of(video.strip_prefix(base).unwrap_or(&video)),
    };
    Ok(Item {
        id,
        video,
        fov: number("fov")?,
        intrinsics,
        lens,
        truth,
        eye_height: number("eye_height")?,
        start,
        end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifests_give_items_with_their_camera() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("m.csv");
        std::fs::write(
            &csv,
            "path,fov,eye_height,start,end\na/x.mp4,90,1.25,,4\nb.mp4,,,1.5,\n",
        )
        .unwrap();
        let items = manifest(&csv).unwrap();
        assert_eq!(items[0].id, "a-x");
        assert_eq!(items[0].video, dir.path().join("a/x.mp4"));
        assert_eq!(
            (items[0].fov, items[0].eye_height, items[0].end),
            (Some(90.0), Some(1.25), Some(4.0))
        );
        assert_eq!((items[1].start, items[1].fov), (Some(1.5), None));
        let jsonl = dir.path().join("m.jsonl");
        std::fs::write(
            &jsonl,
            "{\"path\": \"c.mp4\", \"id\": \"c1\", \"intrinsics\": [500, 500, 320, 240]}\n",
        )
        .unwrap();
        let items = manifest(&jsonl).unwrap();
        assert_eq!(
            (items[0].id.as_str(), items[0].intrinsics),
            ("c1", Some([500.0, 500.0, 320.0, 240.0]))
        );
        // A lens per video: radial-tangential by default, fisheye by the camera column.
        std::fs::write(
            &csv,
            "path,intrinsics,distortion,camera\n\
             fr1.mp4,517.3 516.5 318.6 255.3,0.2624 -0.9531 -0.0054 0.0026 1.1633,\n\
             gopro.mp4,,0.05 -0.01 0.002 0,fisheye\nplain.mp4,,,\n",
        )
        .unwrap();
        let items = manifest(&csv).unwrap();
        assert_eq!(
            items[0].lens,
            Some(Lens::RadialTangential { k: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633] })
        );
        assert_eq!(items[1].lens, Some(Lens::Fisheye { k: [0.05, -0.01, 0.002, 0.0] }));
        assert_eq!(items[2].lens, None);
        std::fs::write(&csv, "path,truth,truth_format,truth_up\na.mp4,a.csv,,\nb.mp4,b.txt,kitti,\nc.mp4,c.txt,,0 0 1\n").unwrap();
        let truth: Vec<_> = manifest(&csv).unwrap().into_iter().map(|i| i.truth.unwrap()).collect();
        assert_eq!((truth[0].format, truth[1].format, truth[2].format), (Format::Csv, Format::Kitti, Format::Tum));
        assert_eq!((truth[0].up, truth[2].up), (None, Some([0.0, 0.0, 1.0])));
        assert_eq!(truth[0].path, dir.path().join("a.csv"));
        std::fs::write(&jsonl, "{\"path\": \"c.mp4\", \"distortion\": [0.1, -0.2, 0, 0]}\n").unwrap();
        assert_eq!(
            manifest(&jsonl).unwrap()[0].lens,
            Some(Lens::RadialTangential { k: [0.1, -0.2, 0.0, 0.0, 0.0] })
        );
        for (text, why) in [
            ("path,colour\nx.mp4,red\n", "unknown column"),
            ("path,distortion\nx.mp4,0.1 0.2\n", "4 or 5 coefficients"),
            ("path,distortion\nx.mp4,0.1 wide 0 0\n", "distortion \"0.1 wide 0 0\""),
            ("path,camera\nx.mp4,fisheye\n", "needs its distortion"),
            ("path,truth,truth_format\nx.mp4,gt.txt,evo\n", "truth_format \"evo\""),
            ("path,truth_format\nx.mp4,tum\n", "without a truth"),
            ("path,truth_up\nx.mp4,0 0 1\n", "truth_up without a truth"),
            ("path,truth,truth_up\nx.mp4,gt.txt,0 1\n", "three numbers"),
            ("path,truth,truth_up\nx.mp4,gt.txt,0 0 0\n", "not zero"),
            ("path,distortion,camera\nx.mp4,0.1 0 0 0,spherical\n", "pinhole or fisheye"),
            ("path,fov\nx.mp4,wide\n", "not a number"),
            ("path,start,end\nx.mp4,5,2\n", "not after start"),
            ("fov\n90\n", "no \"path\""),
        ] {
            std::fs::write(&csv, text).unwrap();
            let e = manifest(&csv).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("m.csv:2"), "{e}");
        }
    }
}

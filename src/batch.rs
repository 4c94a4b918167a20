//! Many videos at once: the items of a folder, a glob or a manifest, split into shards that
//! independent jobs run with no coordination (a Slurm array, a Kubernetes indexed job), each
//! item's result stored atomically so that a killed run resumes where it stopped.
//!
//! The output folder holds, per item, `items/<id>.jsonl` (its records, one per video segment) or
//! `items/<id>.failed.json` (`{item, video, error}`), each written to a temporary file and
//! renamed. After every run, `results.jsonl` (every finished item's records, by id),
//! `failures.jsonl` and `summary.json` are rebuilt from the item files, so they are the same
//! whichever shards ran, in whatever order, and however often they were interrupted. Artefacts
//! (keyframes, overlays) go to `work/`, which the records' paths are relative to.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::io::is_video;
use crate::metrics::faithfulness;
use crate::record::Record;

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
    /// The camera's height above the floor, metres.
    pub eye_height: Option<f64>,
    /// Where to start, seconds.
    pub start: Option<f64>,
    /// Where to end, seconds.
    pub end: Option<f64>,
}

/// `i/n`: the i-th of n shards, counted from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which one, 1 to `count`.
    pub index: u64,
    /// How many.
    pub count: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 1, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected I/N, e.g. 3/16"))?;
        let (index, count) = (i.trim().parse::<u64>(), n.trim().parse::<u64>());
        match (index, count) {
            (Ok(index), Ok(count)) if count >= 1 && (1..=count).contains(&index) => {
                Ok(Shard { index, count })
            }
            _ => Err(format!(
                "shard {s:?}: expected I/N with 1 <= I <= N (shards are counted from 1)"
            )),
        }
    }
}

impl Shard {
    /// Whether item `id` is this shard's. By a hash of the id, not its position, so that adding
    /// videos to a folder does not move the others to other shards.
    pub fn takes(&self, id: &str) -> bool {
        // FNV-1a: stable across platforms and versions, unlike the standard library's hasher.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in id.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h % self.count == self.index - 1
    }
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
/// "fx fy cx cy", `eye_height`, `start`, `end`) or JSON Lines with those keys (`intrinsics` a
/// list of four numbers). Relative paths are relative to the manifest's folder.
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
    const KEYS: [&str; 7] = [
        "path",
        "id",
        "fov",
        "intrinsics",
        "eye_height",
        "start",
        "end",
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
    let intrinsics = match row.get("intrinsics") {
        None | Some(Value::Null) => None,
        Some(v) => {
            let values: Vec<f64> = match v {
                Value::String(s) => s
                    .split_whitespace()
                    .map(|x| x.parse::<f64>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| format!("intrinsics {s:?}: four numbers fx fy cx cy"))?,
                Value::Array(a) => a
                    .iter()
                    .map(Value::as_f64)
                    .collect::<Option<_>>()
                    .ok_or("intrinsics: four numbers")?,
                _ => return Err("intrinsics: four numbers fx fy cx cy".into()),
            };
            Some(
                <[f64; 4]>::try_from(values)
                    .map_err(|_| "intrinsics: four numbers fx fy cx cy".to_string())?,
            )
        }
    };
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
        eye_height: number("eye_height")?,
        start,
        end,
    })
}

/// The output folder of a batch.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
}

/// A finished item, as stored.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Its records, one per segment of the video.
    Done(Vec<Record>),
    /// Why it failed.
    Failed(String),
}

/// An id as a file name (a manifest's ids may have any characters).
fn file_name(id: &str) -> String {
    id.replace(['/', '\\', ':'], "_")
}

impl Store {
    /// The store in `root`, created if needed.
    pub fn open(root: &Path) -> Result<Store> {
        for dir in [root.join("items"), root.join("work")] {
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        Ok(Store { root: root.into() })
    }

    /// Where the artefacts go (the records' paths are relative to it).
    pub fn workdir(&self) -> PathBuf {
        self.root.join("work")
    }

    fn done_path(&self, id: &str) -> PathBuf {
        self.root
            .join("items")
            .join(format!("{}.jsonl", file_name(id)))
    }

    fn failed_path(&self, id: &str) -> PathBuf {
        self.root
            .join("items")
            .join(format!("{}.failed.json", file_name(id)))
    }

    /// Whether `id` finished in an earlier run (a failed item is tried again).
    pub fn is_done(&self, id: &str) -> bool {
        self.done_path(id).is_file()
    }

    /// Stores the outcome of `item`, atomically.
    pub fn put(&self, item: &Item, outcome: &Outcome) -> Result<()> {
        let write = |dest: &Path, text: String| {
            if let Some(dir) = dest.parent() {
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            }
            crate::workdir::write_file(dest, |tmp| std::fs::write(tmp, text))
                .map_err(|e| Error::io(dest, e))
        };
        match outcome {
            Outcome::Done(records) => {
                let mut text = String::new();
                for r in records {
                    text.push_str(
                        &serde_json::to_string(r).map_err(|e| Error::Usage(e.to_string()))?,
                    );
                    text.push('\n');
                }
                write(&self.done_path(&item.id), text)?;
                let failed = self.failed_path(&item.id);
                if failed.exists() {
                    std::fs::remove_file(&failed).map_err(|e| Error::io(&failed, e))?;
                }
            }
            Outcome::Failed(error) => {
                let line = json!({"item": item.id, "video": item.video, "error": error});
                write(&self.failed_path(&item.id), format!("{line}\n"))?;
            }
        }
        Ok(())
    }

    /// Rebuilds `results.jsonl`, `failures.jsonl` and `summary.json` from every stored item of
    /// `items` (all shards'), and returns the summary.
    pub fn collect(&self, items: &[Item]) -> Result<Value> {
        let (mut results, mut failures) = (String::new(), String::new());
        let (mut done, mut failed, mut segments) = (0usize, 0usize, 0usize);
        let mut seconds: BTreeMap<String, f64> = BTreeMap::new();
        let mut faithful = Vec::new();
        let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| Error::io(p, e));
        for item in items {
            let (ok, bad) = (self.done_path(&item.id), self.failed_path(&item.id));
            if ok.is_file() {
                let text = read(&ok)?;
                for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.is_empty()) {
                    let r: Value = serde_json::from_str(line).map_err(|e| Error::Record {
                        path: ok.clone(),
                        line: n + 1,
                        message: e.to_string(),
                    })?;
                    if let Some(s) = r["batch"]["seconds"].as_object() {
                        for (k, v) in s {
                            *seconds.entry(k.clone()).or_default() += v.as_f64().unwrap_or(0.0);
                        }
                    }
                    if let Ok(f) = serde_json::from_value::<faithfulness::Faithfulness>(
                        r["faithfulness"].clone(),
                    ) {
                        faithful.push(f);
                    }
                    segments += 1;
                }
                results.push_str(&text);
                done += 1;
            } else if bad.is_file() {
                failures.push_str(&read(&bad)?);
                failed += 1;
            }
        }
        let total: f64 = seconds.values().sum();
        let summary = json!({
            "items": items.len(),
            "done": done,
            "failed": failed,
            "pending": items.len() - done - failed,
            "segments": segments,
            "seconds": seconds,
            "seconds_per_video": if done > 0 { total / done as f64 } else { 0.0 },
            "faithfulness": faithfulness::Summary::of(&faithful),
        });
        let put = |name: &str, text: String| {
            let dest = self.root.join(name);
            crate::workdir::write_file(&dest, |tmp| std::fs::write(tmp, text))
                .map_err(|e| Error::io(&dest, e))
        };
        put("results.jsonl", results)?;
        put("failures.jsonl", failures)?;
        put("summary.json", format!("{summary:#}\n"))?;
        Ok(summary)
    }
}

/// Fills what a batch adds to each record of an item: its item id and stage timings (`batch`),
/// and how faithful its instruction is to its route (`faithfulness`, with its `score`).
pub fn annotate(record: &mut Record, item: &Item, seconds: &BTreeMap<String, f64>) {
    record.extra.insert(
        "batch".into(),
        json!({"item": item.id, "video": item.video, "seconds": seconds}),
    );
    if let (Some(route), Some(text)) = (record.route(), record.instruction.as_deref()) {
        let f = faithfulness::assess(text, &route, &faithfulness::Options::default());
        let mut v = json!(f);
        v["score"] = json!(f.score());
        record.extra.insert("faithfulness".into(), v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_every_item_once() {
        let ids: Vec<String> = (0..200).map(|i| format!("tours/t{i}")).collect();
        let shards: Vec<Shard> = (1..=3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        let mut sizes = [0; 3];
        for id in &ids {
            let owners: Vec<usize> = (0..3).filter(|&k| shards[k].takes(id)).collect();
            assert_eq!(owners.len(), 1, "{id}");
            sizes[owners[0]] += 1;
        }
        assert!(sizes.iter().all(|&s| s > 40), "{sizes:?}");
        for bad in ["0/3", "4/3", "1/0", "3", "a/b"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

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
        for (text, why) in [
            ("path,colour\nx.mp4,red\n", "unknown column"),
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

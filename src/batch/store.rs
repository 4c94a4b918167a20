//! A batch's output folder: each finished item stored at once and atomically, the folder's
//! results, failures and summary rebuilt from every stored item.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::Item;
use crate::error::{Error, Result};
use crate::metrics::faithfulness;
use crate::record::Record;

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
pub(super) fn file_name(id: &str) -> String {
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

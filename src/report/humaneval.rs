//! The human evaluation of §4.6 (Table 7): a rating sheet that shows raters the keyframes
//! *without* overlays and one instruction at a time from several systems, blinded and in a
//! per-rater shuffled order, and the summary of the ratings raters download from it.
//!
//! The sheet is a folder: `index.html` (the page, its script inline), `images/` (the keyframes'
//! plain views, under opaque names) and `key.json`, which maps each item's opaque id to its
//! system and record. The page holds no system names; raters get `index.html` and `images/`,
//! and `key.json` stays with whoever runs the study.
//!
//! The summary follows the paper's "mean ± std over annotators": each rater's scores are first
//! averaged per system and dimension, and the table gives the mean of those per-rater means and
//! their sample standard deviation (n − 1) across raters.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::html::{escape, page, script_json};
use super::{files, write_text};
use crate::error::{Error, Result};
use crate::record::Record;
use crate::rng::Rng;

/// The format version of `key.json` and of downloaded ratings.
pub const FORMAT: u64 = 1;

/// A rating dimension: its key in the ratings, its name, and what raters judge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dimension {
    /// Key in the ratings JSON.
    pub key: &'static str,
    /// Column name, as in Table 7.
    pub name: &'static str,
    /// What a rater judges, shown beside the scale.
    pub what: &'static str,
}

/// The paper's four scales (§4.6), each 1 (not at all) to 5 (completely).
pub const DIMENSIONS: [Dimension; 4] = [
    Dimension {
        key: "action",
        name: "Action",
        what: "Are the moves and turns all there, in the order they happen, with nothing invented?",
    },
    Dimension {
        key: "landmark",
        name: "Landmark",
        what: "Are the objects and places it mentions really in view, where and when it says?",
    },
    Dimension {
        key: "direction",
        name: "Direction",
        what: "Are the headings right: left or right, and roughly how far each turn goes?",
    },
    Dimension {
        key: "followability",
        name: "Followability",
        what: "Could someone new to the building walk this route from the instruction alone?",
    },
];

/// A system's instructions: the records it wrote.
#[derive(Debug, Clone)]
pub struct System {
    /// The system's name (kept in the key only).
    pub name: String,
    /// Its records, with `instruction` and keyframes with `image`.
    pub records: Vec<Record>,
}

/// Where an item of a sheet came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyItem {
    /// The system's name.
    pub system: String,
    /// The record's id.
    pub record: String,
}

/// A sheet's key: the opaque item ids and what they stand for.
#[derive(Debug, Clone, PartialEq)]
pub struct Key {
    /// The sheet's id (ratings name it).
    pub sheet: String,
    /// The seed the sheet was made with.
    pub seed: u64,
    /// The systems, in the order they were given.
    pub systems: Vec<String>,
    /// Item id → system and record.
    pub items: BTreeMap<String, KeyItem>,
}

/// 64-bit FNV-1a of `parts` (each followed by a 0 byte so that `ab`,`c` and `a`,`bc` differ),
/// mixed through SplitMix64: ids that are stable across runs and machines and reveal nothing.
fn digest(parts: &[&str]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in parts {
        for b in p.bytes().chain([0]) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    Rng::new(h).next_u64()
}

/// Writes the rating sheet for `systems` to the folder `out` (replacing a sheet or report vti
/// wrote there before); images are copied from `workdir`. Returns the key, also written as
/// `out/key.json`.
pub fn write_sheet(systems: &[System], workdir: &Path, seed: u64, out: &Path) -> Result<Key> {
    validate(systems)?;
    files::check_replaceable(out)?;
    let seed_text = seed.to_string();
    // Items: an opaque id from the seed, the system and the record, redrawn on a collision.
    let mut items: BTreeMap<String, (KeyItem, &Record)> = BTreeMap::new();
    for s in systems {
        for r in &s.records {
            let mut salt = 0u32;
            let id = loop {
                let d = digest(&[&seed_text, &s.name, &r.id, &salt.to_string()]);
                let id = format!("i{:010x}", d >> 24);
                if !items.contains_key(&id) {
                    break id;
                }
                salt += 1;
            };
            let item = KeyItem {
                system: s.name.clone(),
                record: r.id.clone(),
            };
            items.insert(id, (item, r));
        }
    }
    // The sheet's id covers what raters see and which system wrote it, so that ratings of
    // another sheet (or of this one after its inputs changed) are refused.
    let mut parts = vec![seed_text.clone()];
    for (id, (k, r)) in &items {
        parts.extend([
            id.clone(),
            k.system.clone(),
            r.instruction.clone().unwrap_or_default(),
        ]);
    }
    let refs: Vec<&str> = parts.iter().map(String::as_str).collect();
    let sheet = format!("s{:012x}", digest(&refs) >> 16);

    let key = Key {
        sheet: sheet.clone(),
        seed,
        systems: systems.iter().map(|s| s.name.clone()).collect(),
        items: items
            .iter()
            .map(|(id, (k, _))| (id.clone(), k.clone()))
            .collect(),
    };
    crate::workdir::write_folder(
        out,
        |root| {
            // Images under names drawn from their source path: the same file once, whichever
            // systems show it, and nothing in the name about where it came from.
            let mut copied: BTreeMap<PathBuf, String> = BTreeMap::new();
            let mut page_items = Vec::new();
            for (id, (_, r)) in &items {
                let mut images = Vec::new();
                for (k, kf) in r.keyframes.iter().flatten().enumerate() {
                    let Some(src) = &kf.image else { continue };
                    let path = crate::workdir::resolve(workdir, src);
                    let name = match copied.get(&path) {
                        Some(n) => n.clone(),
                        None => {
                            let d = digest(&[&seed_text, &path.to_string_lossy()]);
                            let n = format!("images/{:016x}.{}", d, files::extension(src));
                            let what = format!("keyframe {k}'s image");
                            files::copy_artefact(workdir, src, &root.join(&n), &r.id, &what)?;
                            copied.insert(path, n.clone());
                            n
                        }
                    };
                    images.push(Value::String(name));
                }
                page_items.push(json!({
                    "id": id,
                    "instruction": r.instruction.clone().unwrap_or_default(),
                    "images": images,
                }));
            }
            let data = json!({
                "sheet": sheet,
                "seed": seed_text,
                "dimensions": DIMENSIONS.iter().map(|d| json!({"key": d.key, "name": d.name})).collect::<Vec<_>>(),
                "items": page_items,
            });
            write_text(&root.join("index.html"), &sheet_page(&data, items.len()))?;
            write_text(&root.join("key.json"), &(key_json(&key).to_string() + "\n"))?;
            write_text(&root.join(files::MARKER), "vti humaneval sheet\n")
        },
        |p, e| Error::io(p, e),
    )?;
    Ok(key)
}

/// Every system has a unique name and records, each with an instruction and a keyframe image,
/// and no record id twice.
fn validate(systems: &[System]) -> Result<()> {
    if systems.is_empty() {
        return Err(Error::Usage(
            "give at least one --system NAME=RECORDS".into(),
        ));
    }
    let mut names = BTreeSet::new();
    for s in systems {
        if !names.insert(s.name.as_str()) {
            return Err(Error::Usage(format!("system {} is given twice", s.name)));
        }
        if s.records.is_empty() {
            return Err(Error::Usage(format!("system {}: no records", s.name)));
        }
        let mut ids = BTreeSet::new();
        for r in &s.records {
            let bad = |m: &str| Error::Usage(format!("system {}: record {}: {m}", s.name, r.id));
            if !ids.insert(r.id.as_str()) {
                return Err(bad("appears twice"));
            }
            if r.instruction.as_deref().is_none_or(|t| t.trim().is_empty()) {
                return Err(bad("has no instruction (run vti describe)"));
            }
            if !r.keyframes.iter().flatten().any(|k| k.image.is_some()) {
                return Err(bad(
                    "has no keyframe images (run vti keyframes on the video)",
                ));
            }
        }
    }
    Ok(())
}

/// The sheet's page: instructions for raters, the name field, the item view with its scales,
/// and the data and script inline.
fn sheet_page(data: &Value, n: usize) -> String {
    let mut scales = String::new();
    for d in DIMENSIONS {
        let _ = write!(
            scales,
            "<div class=\"scale\" data-dim=\"{}\"><div class=\"name\">{}</div><div class=\"what\">{}</div><div class=\"buttons\">",
            d.key,
            escape(d.name),
            escape(d.what)
        );
        for score in 1..=5 {
            let _ = write!(
                scales,
                "<button type=\"button\" data-dim=\"{}\" data-score=\"{score}\" aria-pressed=\"false\" \
                 title=\"{} {score} of 5\">{score}</button>",
                d.key, d.name
            );
        }
        scales.push_str("</div></div>\n");
    }
    let mut dims = String::new();
    for d in DIMENSIONS {
        let _ = write!(
            dims,
            "<li><b>{}</b>: {}</li>",
            escape(d.name),
            escape(d.what)
        );
    }
    let body = format!(
        "<div class=\"sheet\">\n<h1>Rating navigation instructions</h1>\n\
<section id=\"intro\">\n\
<p>Each of the {n} routes on this sheet was walked through a building. You see views along the way \
and one instruction describing the route; a route may come more than once, with different \
instructions: rate each instruction on its own. Rate how well the instruction describes the route \
on four scales, from 1 (not at all) to 5 (completely):</p>\n<ul>{dims}</ul>\n\
<p>Routes come in an order of their own for each rater. Your ratings stay in this browser until \
you press <b>Download ratings</b>, which saves a file to send back.</p>\n\
<p><label>Your name or rater id: <input id=\"rater\" autocomplete=\"off\"></label> \
<button type=\"button\" id=\"start\">Start</button></p>\n<p id=\"intro-msg\" class=\"error\"></p>\n\
<noscript><p class=\"error\">This sheet needs JavaScript.</p></noscript>\n</section>\n\
<section id=\"rating\" class=\"hidden\">\n\
<p><span id=\"progress\"></span> <progress id=\"bar\" value=\"0\" max=\"{n}\"></progress> \
<span class=\"muted\">rater <span id=\"who\"></span></span></p>\n\
<div id=\"item\" data-item=\"\">\n<h2>Route <span id=\"item-id\" class=\"muted\"></span></h2>\n\
<div class=\"frames\" id=\"frames\"></div>\n<p class=\"instruction\" id=\"instruction\"></p>\n\
<div id=\"scales\">\n{scales}</div>\n</div>\n\
<div class=\"controls\"><button type=\"button\" id=\"prev\">← Previous</button>\
<button type=\"button\" id=\"next\">Next →</button>\
<button type=\"button\" id=\"download\" class=\"primary\">Download ratings</button>\
<span id=\"saved\" class=\"muted\"></span></div>\n\
<p id=\"finished\" class=\"hidden\">All routes are rated: please download your ratings and send the file back. Thank you!</p>\n\
</section>\n</div>\n\
<script type=\"application/json\" id=\"sheet-data\">{}</script>\n<script>\n{}</script>\n",
        script_json(data),
        include_str!("sheet.js")
    );
    page("Rating navigation instructions", &body)
}

/// `key.json`'s content.
fn key_json(key: &Key) -> Value {
    let items: serde_json::Map<String, Value> = key
        .items
        .iter()
        .map(|(id, k)| (id.clone(), json!({"system": k.system, "record": k.record})))
        .collect();
    json!({
        "vti_humaneval": FORMAT, "sheet": key.sheet, "seed": key.seed,
        "systems": key.systems, "items": items,
    })
}

/// Reads a sheet's `key.json`.
pub fn read_key(path: &Path) -> Result<Key> {
    let v = read_json(path)?;
    let bad = |m: &str| Error::Input {
        path: path.to_path_buf(),
        message: format!("not a vti humaneval key: {m}"),
    };
    check_format(&v).map_err(|m| bad(&m))?;
    let sheet = v["sheet"]
        .as_str()
        .ok_or_else(|| bad("no \"sheet\""))?
        .to_string();
    let seed = v["seed"].as_u64().ok_or_else(|| bad("no \"seed\""))?;
    let systems = v["systems"]
        .as_array()
        .and_then(|a| {
            a.iter()
                .map(|s| s.as_str().map(String::from))
                .collect::<Option<Vec<_>>>()
        })
        .ok_or_else(|| bad("\"systems\" is not a list of names"))?;
    let mut items = BTreeMap::new();
    for (id, it) in v["items"].as_object().ok_or_else(|| bad("no \"items\""))? {
        let (Some(system), Some(record)) = (it["system"].as_str(), it["record"].as_str()) else {
            return Err(bad(&format!("item {id} lacks system or record")));
        };
        if !systems.iter().any(|s| s == system) {
            return Err(bad(&format!(
                "item {id}'s system {system} is not among \"systems\""
            )));
        }
        items.insert(
            id.clone(),
            KeyItem {
                system: system.into(),
                record: record.into(),
            },
        );
    }
    Ok(Key {
        sheet,
        seed,
        systems,
        items,
    })
}

/// One rater's downloaded ratings, checked against the key.
#[derive(Debug, Clone, PartialEq)]
pub struct Ratings {
    /// The file they came from.
    pub path: PathBuf,
    /// The rater's id, as entered on the sheet.
    pub rater: String,
    /// Item id → scores in [`DIMENSIONS`] order.
    pub scores: BTreeMap<String, [u8; 4]>,
}

/// Reads a ratings file the sheet downloaded, refusing another sheet's, unknown item ids, an
/// item rated twice, and scores that are not whole numbers from 1 to 5.
pub fn read_ratings(path: &Path, key: &Key) -> Result<Ratings> {
    let v = read_json(path)?;
    let bad = |m: String| Error::Input {
        path: path.to_path_buf(),
        message: m,
    };
    check_format(&v).map_err(|m| bad(format!("not vti humaneval ratings: {m}")))?;
    let sheet = v["sheet"].as_str().unwrap_or_default();
    if sheet != key.sheet {
        return Err(bad(format!(
            "ratings of sheet {sheet:?}, but the key is of sheet {:?}",
            key.sheet
        )));
    }
    let rater = match v["rater"].as_str().map(str::trim) {
        Some(r) if !r.is_empty() => r.to_string(),
        _ => return Err(bad("no rater id".into())),
    };
    let list = v["ratings"]
        .as_array()
        .ok_or_else(|| bad("no \"ratings\" list".into()))?;
    let mut scores = BTreeMap::new();
    for (n, r) in list.iter().enumerate() {
        let Some(item) = r["item"].as_str() else {
            return Err(bad(format!("rating {}: no item id", n + 1)));
        };
        if !key.items.contains_key(item) {
            return Err(bad(format!("item {item} is not in the key")));
        }
        let mut s = [0u8; 4];
        for (slot, d) in s.iter_mut().zip(DIMENSIONS) {
            *slot = match r["scores"].get(d.key) {
                Some(Value::Number(x)) if x.as_u64().is_some_and(|x| (1..=5).contains(&x)) => {
                    x.as_u64().unwrap_or_default() as u8
                }
                Some(x) => {
                    return Err(bad(format!(
                        "item {item}: {} score {x} is not a whole number from 1 to 5",
                        d.key
                    )));
                }
                None => return Err(bad(format!("item {item}: no {} score", d.key))),
            };
        }
        if scores.insert(item.to_string(), s).is_some() {
            return Err(bad(format!("item {item} is rated twice")));
        }
    }
    Ok(Ratings {
        path: path.to_path_buf(),
        rater,
        scores,
    })
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Input {
        path: path.to_path_buf(),
        message: format!("not valid JSON: {e}"),
    })
}

fn check_format(v: &Value) -> std::result::Result<(), String> {
    match v.get("vti_humaneval").and_then(Value::as_u64) {
        Some(FORMAT) => Ok(()),
        Some(n) => Err(format!("format {n}, this vti reads {FORMAT}")),
        None => Err("no \"vti_humaneval\" format field".into()),
    }
}

/// Mean and sample standard deviation (n − 1); the deviation is `None` for fewer than two
/// values and both are `None` for none.
pub fn mean_std(xs: &[f64]) -> (Option<f64>, Option<f64>) {
    if xs.is_empty() {
        return (None, None);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (Some(mean), None);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (Some(mean), Some(var.sqrt()))
}

/// One system's row of the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemSummary {
    /// The system.
    pub system: String,
    /// Raters who rated at least one of its items.
    pub raters: usize,
    /// Its items that at least one rater rated.
    pub items: usize,
    /// Per dimension ([`DIMENSIONS`] order): mean and sample std over raters of each rater's mean.
    pub stats: [(Option<f64>, Option<f64>); 4],
}

/// The summary of all raters' ratings, one row per system in the key's order. Refuses two files
/// from the same rater.
pub fn summarize(key: &Key, ratings: &[Ratings]) -> Result<Vec<SystemSummary>> {
    let mut seen: BTreeMap<&str, &Path> = BTreeMap::new();
    for r in ratings {
        if let Some(first) = seen.insert(r.rater.as_str(), &r.path) {
            return Err(Error::Input {
                path: r.path.clone(),
                message: format!(
                    "rater {:?} also rated in {}: one file per rater",
                    r.rater,
                    first.display()
                ),
            });
        }
    }
    let mut out = Vec::new();
    for system in &key.systems {
        let mut per_rater: [Vec<f64>; 4] = Default::default();
        let mut items = BTreeSet::new();
        let mut raters = 0;
        for r in ratings {
            let mine: Vec<(&String, &[u8; 4])> = r
                .scores
                .iter()
                .filter(|(id, _)| key.items.get(*id).is_some_and(|k| &k.system == system))
                .collect();
            if mine.is_empty() {
                continue;
            }
            raters += 1;
            for (d, column) in per_rater.iter_mut().enumerate() {
                let sum: f64 = mine.iter().map(|(_, s)| s[d] as f64).sum();
                column.push(sum / mine.len() as f64);
            }
            items.extend(mine.iter().map(|(id, _)| (*id).clone()));
        }
        out.push(SystemSummary {
            system: system.clone(),
            raters,
            items: items.len(),
            stats: [0, 1, 2, 3].map(|d| mean_std(&per_rater[d])),
        });
    }
    Ok(out)
}

/// The summary as a table like the paper's Table 7 (two decimals, `mean ± std`).
pub fn table(summary: &[SystemSummary]) -> String {
    let width = summary
        .iter()
        .map(|s| s.system.chars().count())
        .max()
        .unwrap_or(0)
        .max(6);
    let cell = |(m, s): (Option<f64>, Option<f64>)| match (m, s) {
        (Some(m), Some(s)) => format!("{m:.2} ± {s:.2}"),
        (Some(m), None) => format!("{m:.2} ± n/a"),
        _ => "—".to_string(),
    };
    let mut out = format!("{:<width$}", "system");
    for d in DIMENSIONS {
        let _ = write!(
            out,
            "  {:<11}",
            if d.key == "followability" {
                "Follow."
            } else {
                d.name
            }
        );
    }
    out.push_str("  raters  items\n");
    for s in summary {
        let _ = write!(out, "{:<width$}", s.system);
        for st in s.stats {
            let _ = write!(out, "  {:<11}", cell(st));
        }
        let _ = writeln!(out, "  {:>6}  {:>5}", s.raters, s.items);
    }
    out
}

/// The summary as one JSON object.
pub fn to_json(key: &Key, summary: &[SystemSummary], raters: usize) -> Value {
    let systems: Vec<Value> = summary
        .iter()
        .map(|s| {
            let mut o = serde_json::Map::new();
            o.insert("system".into(), json!(s.system));
            for (d, (m, sd)) in DIMENSIONS.iter().zip(s.stats) {
                o.insert(d.name.into(), json!({"mean": m, "std": sd}));
            }
            o.insert("raters".into(), json!(s.raters));
            o.insert("items".into(), json!(s.items));
            Value::Object(o)
        })
        .collect();
    json!({
        "sheet": key.sheet, "raters": raters, "systems": systems,
        "statistic": "per system and dimension: each rater's mean score, then the mean and the sample standard deviation (n-1) of those across raters",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> Key {
        let mut items = BTreeMap::new();
        for (id, system) in [("ia", "vti"), ("ib", "vti"), ("ic", "gpt")] {
            items.insert(
                id.to_string(),
                KeyItem {
                    system: system.into(),
                    record: id.into(),
                },
            );
        }
        Key {
            sheet: "s1".into(),
            seed: 7,
            systems: vec!["vti".into(), "gpt".into()],
            items,
        }
    }

    fn rater(name: &str, scores: &[(&str, [u8; 4])]) -> Ratings {
        Ratings {
            path: PathBuf::from(format!("{name}.json")),
            rater: name.into(),
            scores: scores.iter().map(|(i, s)| (i.to_string(), *s)).collect(),
        }
    }

    #[test]
    fn mean_and_sample_std() {
        assert_eq!(mean_std(&[]), (None, None));
        assert_eq!(mean_std(&[3.0]), (Some(3.0), None));
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, Some(5.0));
        // Population std is 2; the sample std is sqrt(32/7).
        assert!((s.unwrap() - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn raters_are_averaged_first_then_across_raters() {
        // Alice rates vti's two items 4 and 5 on Action (her mean 4.5), Bob rates one vti item 2.
        let a = rater(
            "alice",
            &[
                ("ia", [4, 3, 5, 1]),
                ("ib", [5, 3, 3, 1]),
                ("ic", [1, 1, 1, 1]),
            ],
        );
        let b = rater("bob", &[("ib", [2, 5, 4, 3])]);
        let s = summarize(&key(), &[a, b]).unwrap();
        assert_eq!(s[0].system, "vti");
        assert_eq!((s[0].raters, s[0].items), (2, 2));
        // Per-rater means: Action 4.5 and 2 → mean 3.25, sample std |4.5-2|/sqrt(2).
        let (m, sd) = s[0].stats[0];
        assert_eq!(m, Some(3.25));
        assert!((sd.unwrap() - 2.5 / 2f64.sqrt()).abs() < 1e-12);
        // Pooling items instead would give (4+5+2)/3: not what is reported.
        assert_ne!(m, Some(11.0 / 3.0));
        // gpt: only Alice → a mean and no deviation.
        assert_eq!((s[1].raters, s[1].items), (1, 1));
        assert_eq!(s[1].stats[3], (Some(1.0), None));
        let t = table(&s);
        assert!(
            t.lines()
                .nth(1)
                .unwrap()
                .starts_with("vti     3.25 ± 1.77  4.00 ± 1.41  4.00 ± 0.00  2.00 ± 1.41"),
            "{t}"
        );
        assert!(t.contains("1.00 ± n/a"), "{t}");
        assert!(t.lines().next().unwrap().contains("Follow."), "{t}");
    }

    #[test]
    fn one_file_per_rater() {
        let a = rater("alice", &[("ia", [4, 3, 5, 1])]);
        let mut again = a.clone();
        again.path = PathBuf::from("copy.json");
        let e = summarize(&key(), &[a, again]).unwrap_err().to_string();
        assert!(
            e.contains("copy.json") && e.contains("also rated in alice.json"),
            "{e}"
        );
    }

    #[test]
    fn ratings_files_are_checked_against_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let k = key();
        let read = |text: &str| {
            let p = dir.path().join("r.json");
            std::fs::write(&p, text).unwrap();
            read_ratings(&p, &k).map_err(|e| e.to_string())
        };
        let ok = r#"{"vti_humaneval":1,"sheet":"s1","rater":"ann","ratings":[{"item":"ia","scores":{"action":5,"landmark":1,"direction":2,"followability":3}}]}"#;
        let r = read(ok).unwrap();
        assert_eq!(r.rater, "ann");
        assert_eq!(r.scores["ia"], [5, 1, 2, 3]);
        let cases = [
            (ok.replace("\"s1\"", "\"s2\""), "but the key is of sheet"),
            (ok.replace("\"ia\"", "\"zz\""), "item zz is not in the key"),
            (ok.replace("\"action\":5", "\"action\":6"), "action score 6 is not a whole number from 1 to 5"),
            (ok.replace("\"action\":5", "\"action\":2.5"), "not a whole number"),
            (ok.replace("\"action\":5,", ""), "no action score"),
            (ok.replace("\"ann\"", "\" \""), "no rater id"),
            (ok.replace("}}]", "}},{\"item\":\"ia\",\"scores\":{\"action\":5,\"landmark\":1,\"direction\":2,\"followability\":3}}]"), "rated twice"),
            (ok.replace("\"vti_humaneval\":1", "\"vti_humaneval\":9"), "format 9"),
            ("{".to_string(), "not valid JSON"),
        ];
        for (text, want) in cases {
            let e = read(&text).unwrap_err();
            assert!(e.contains(want), "{want}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }

    #[test]
    fn keys_are_read_back_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("key.json");
        std::fs::write(&p, key_json(&key()).to_string()).unwrap();
        assert_eq!(read_key(&p).unwrap(), key());
        let mut v = key_json(&key());
        v["items"]["ia"]["system"] = json!("nobody");
        std::fs::write(&p, v.to_string()).unwrap();
        let e = read_key(&p).unwrap_err().to_string();
        assert!(e.contains("item ia's system nobody is not among"), "{e}");
        std::fs::write(&p, "{\"sheet\": \"s1\"}").unwrap();
        let e = read_key(&p).unwrap_err().to_string();
        assert!(e.contains("not a vti humaneval key"), "{e}");
    }

    #[test]
    fn digests_are_stable_and_separate_their_parts() {
        assert_eq!(digest(&["a", "b"]), digest(&["a", "b"]));
        assert_ne!(digest(&["ab", "c"]), digest(&["a", "bc"]));
    }
}

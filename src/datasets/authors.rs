//! The authors' rendered layout (`episode_<id>/sample.json` with its frames, overlays and
//! masks): read into records, so that vti trains and evaluates on data their scripts made, and
//! written from records, so that their DeepSpeed trainer trains on data vti made.
//!
//! Export copies each keyframe's files into the episode folder (`frame_%04d.png` the clean
//! frame, `overlay_%04d.png`, `vp_mask_%04d.png`) and names them in `sample.json` by absolute
//! path, as the authors' stage 2 does; their loaders open any image format and re-resolve a
//! missing path by its file name inside the episode folder, which import does too.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

use crate::actions::Action;
use crate::error::{Error, Result};
use crate::record::{Event, EventKind, Keyframe, Part, Record, Source, SourceKind, Step};
use crate::vtp::panorama;
use crate::workdir::{self, read_rgb, save_png};

/// Masks' channel meanings, as the authors record them.
pub const MASK_SCHEMA: &str = "C0=ribbon,C1=arrow,C2=endpoint";

fn kind_name(k: EventKind) -> &'static str {
    match k {
        EventKind::Forward => "move_forward",
        EventKind::Left => "turn_left",
        EventKind::Right => "turn_right",
        EventKind::Combo => "combo",
    }
}

/// An event kind from the authors' spelling (a Habitat action name or id).
fn kind_of(v: &Value) -> Option<EventKind> {
    match v {
        Value::String(s) => match s.as_str() {
            "move_forward" | "forward" => Some(EventKind::Forward),
            "turn_left" | "left" => Some(EventKind::Left),
            "turn_right" | "right" => Some(EventKind::Right),
            "combo" => Some(EventKind::Combo),
            _ => None,
        },
        Value::Number(n) => match n.as_u64()? {
            1 => Some(EventKind::Forward),
            2 => Some(EventKind::Left),
            3 => Some(EventKind::Right),
            _ => None,
        },
        _ => None,
    }
}

fn action_name(a: Action) -> &'static str {
    match a {
        Action::Stop => "stop",
        Action::Forward => "move_forward",
        Action::Left => "turn_left",
        Action::Right => "turn_right",
    }
}

/// The episode folders of `dir`: every `episode_*` with a `sample.json`, in name order.
fn episodes(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("episode_"))
                && p.join("sample.json").is_file()
        })
        .collect();
    out.sort();
    Ok(out)
}

/// A path of `sample.json`: as written when it exists, else its file name in the episode folder
/// (as the authors' loaders resolve it).
fn resolve(episode: &Path, p: &str) -> String {
    let path = Path::new(p);
    if path.is_file() {
        return p.to_string();
    }
    match path.file_name() {
        Some(name) => episode.join(name).display().to_string(),
        None => p.to_string(),
    }
}

/// Reads every episode of `dir` as a record: its actions, events (with the authors' texts) and
/// keyframes (overlay, clean frame, mask), and its instruction as the reference.
pub fn import(dir: &Path) -> Result<Vec<Record>> {
    let found = episodes(dir)?;
    if found.is_empty() {
        return Err(Error::Dataset {
            path: dir.into(),
            message: "has no episode_*/sample.json (the authors' rendered layout)".into(),
        });
    }
    found.iter().map(|e| import_episode(e)).collect()
}

fn import_episode(episode: &Path) -> Result<Record> {
    let path = episode.join("sample.json");
    let bad = |message: String| Error::Dataset {
        path: path.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let id = match &v["episode_id"] {
        Value::String(s) => s.clone(),
        Value::Number(n) => n.to_string(),
        _ => return Err(bad("has no episode_id".into())),
    };
    // RxR's trajectory ids are strings, R2R's integers.
    let kind = match &v["trajectory_id"] {
        Value::String(_) => SourceKind::RxrCe,
        _ => SourceKind::R2rCe,
    };
    let mut r = Record::new(&id);
    r.source = Some(Source::new(kind, Some(episode)));
    r.action_space = Some(crate::actions::ActionSpace::PAPER);
    let actions = v["actions"]
        .as_array()
        .ok_or_else(|| bad("has no actions".into()))?;
    for a in actions {
        let action = a
            .as_u64()
            .and_then(|n| Action::try_from(n as u8).ok())
            .ok_or_else(|| bad(format!("action {a} is not 0 to 3")))?;
        r.steps.push(Step::new(action));
    }
    let texts: Vec<String> = v["action_events_text"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|t| t.as_str().unwrap_or_default().to_string())
                .collect()
        })
        .unwrap_or_default();
    let events = v["action_events"]
        .as_array()
        .ok_or_else(|| bad("has no action_events".into()))?;
    let mut out = Vec::with_capacity(events.len());
    let mut start = 0usize;
    for (i, e) in events.iter().enumerate() {
        let kind = kind_of(&e["action"])
            .ok_or_else(|| bad(format!("event {i} has action {}", e["action"])))?;
        let parts = match kind {
            EventKind::Combo => Some(
                e["parts"]
                    .as_array()
                    .ok_or_else(|| bad(format!("combo event {i} has no parts")))?
                    .iter()
                    .map(|p| {
                        Some(Part {
                            kind: kind_of(&p["action"])?,
                            count: p["count"].as_u64()? as u32,
                        })
                    })
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| bad(format!("combo event {i} has a malformed part")))?,
            ),
            _ => None,
        };
        let steps = match &parts {
            Some(ps) => ps.iter().map(|p| p.count as usize).sum(),
            None => e["count"].as_u64().unwrap_or(0) as usize,
        };
        let end = e["end_step"]
            .as_u64()
            .map(|s| s as usize)
            .unwrap_or((start + steps).saturating_sub(1));
        let (mut fwd, mut turn) = (0u32, 0i64);
        for p in parts.clone().unwrap_or_else(|| {
            vec![Part {
                kind,
                count: steps as u32,
            }]
        }) {
            match p.kind {
                EventKind::Forward => fwd += p.count,
                EventKind::Left => turn += i64::from(p.count),
                EventKind::Right => turn -= i64::from(p.count),
                EventKind::Combo => {}
            }
        }
        // The authors' data is generated with the paper's action space.
        let space = crate::actions::ActionSpace::PAPER;
        out.push(Event {
            kind,
            count: e["count"].as_u64().unwrap_or(steps as u64) as u32,
            start_step: start,
            end_step: end,
            forward_m: f64::from(fwd) * space.forward_m,
            turn_deg: turn as f64 * space.turn_deg,
            text: texts.get(i).cloned().unwrap_or_default(),
            rise_m: None,
            parts,
        });
        start = end + 1;
    }
    let list = |key: &str| -> Vec<String> {
        v[key]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|p| p.as_str())
                    .map(|p| resolve(episode, p))
                    .collect()
            })
            .unwrap_or_default()
    };
    // Stage 2 rewrites `frames` to the overlays; `overlay_frames` says so explicitly.
    let overlays = match list("overlay_frames") {
        o if !o.is_empty() => o,
        _ => list("frames"),
    };
    let (clean, masks) = (list("clean_frames"), list("vp_masks"));
    if overlays.is_empty() {
        return Err(bad("has no frames".into()));
    }
    // The loaders' frame cap: frames[:n], events[:n-1].
    let n = overlays.len().min(out.len() + 1);
    r.keyframes = Some(
        (0..n)
            .map(|k| {
                let mut kf = Keyframe::new(
                    if k == 0 { 0 } else { out[k - 1].end_step + 1 },
                    k.checked_sub(1),
                );
                kf.overlay = Some(overlays[k].clone());
                kf.image = clean.get(k).cloned();
                kf.mask = masks.get(k).cloned();
                kf
            })
            .collect(),
    );
    r.events = Some(out);
    if let Some(t) = v["instruction"].as_str().filter(|t| !t.trim().is_empty()) {
        r.references = vec![t.to_string()];
    }
    for key in ["trajectory_id", "scene_id"] {
        if !v[key].is_null() {
            r.extra.insert(key.into(), v[key].clone());
        }
    }
    Ok(r)
}

/// The authors' `episode_id` of a record: its id as an integer when it is one.
fn episode_id(r: &Record) -> Value {
    r.id.parse::<u64>()
        .map(Value::from)
        .unwrap_or_else(|_| Value::from(r.id.clone()))
}

/// A safe folder name for a record id.
fn folder(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes `records` (with keyframes from `vti render`; artefacts resolved against `work`) to
/// `out` in the authors' layout; returns the episodes written.
pub fn export(records: &[Record], work: &Path, out: &Path) -> Result<usize> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let out = out.canonicalize().map_err(|e| Error::io(out, e))?;
    for r in records {
        export_one(r, work, &out)?;
    }
    Ok(records.len())
}

fn export_one(r: &Record, work: &Path, out: &Path) -> Result<()> {
    let unusable = |message: &str| Error::Unusable {
        id: r.id.clone(),
        message: message.into(),
    };
    let keyframes = r
        .keyframes
        .as_deref()
        .filter(|k| !k.is_empty())
        .ok_or_else(|| unusable("has no keyframes; run vti keyframes and vti render first"))?;
    let events = r.events.as_deref().unwrap_or_default();
    let dest = out.join(format!("episode_{}", folder(&r.id)));
    workdir::write_folder(
        &dest,
        |tmp| -> Result<()> {
            let (mut frames, mut overlays, mut masks) = (Vec::new(), Vec::new(), Vec::new());
            let path = |p: &Option<String>| p.as_deref().map(|p| workdir::resolve(work, p));
            for (k, kf) in keyframes.iter().enumerate() {
                let overlay = path(&kf.overlay)
                    .ok_or_else(|| unusable("a keyframe has no overlay; run vti render first"))?;
                let name = format!("overlay_{k:04}.png");
                save_png(
                    &image::DynamicImage::ImageRgb8(read_rgb(&overlay)?),
                    &tmp.join(&name),
                )
                .map_err(|e| Error::io(tmp.join(&name), e))?;
                overlays.push(dest.join(&name).display().to_string());
                if let Some(image) = path(&kf.image) {
                    let centre = read_rgb(&image)?;
                    let clean = match (path(&kf.left), path(&kf.right)) {
                        (Some(l), Some(rt)) => panorama([&read_rgb(&l)?, &centre, &read_rgb(&rt)?]),
                        _ => centre,
                    };
                    let name = format!("frame_{k:04}.png");
                    save_png(&image::DynamicImage::ImageRgb8(clean), &tmp.join(&name))
                        .map_err(|e| Error::io(tmp.join(&name), e))?;
                    frames.push(dest.join(&name).display().to_string());
                }
                if let Some(mask) = path(&kf.mask) {
                    let name = format!("vp_mask_{k:04}.png");
                    save_png(
                        &image::DynamicImage::ImageRgb8(read_rgb(&mask)?),
                        &tmp.join(&name),
                    )
                    .map_err(|e| Error::io(tmp.join(&name), e))?;
                    masks.push(dest.join(&name).display().to_string());
                }
            }
            let action_events: Vec<Value> = events
                .iter()
                .map(|e| match &e.parts {
                    Some(parts) => json!({
                        "action": "combo", "count": parts.len(), "end_step": e.end_step,
                        "parts": parts.iter().map(|p| json!({"action": kind_name(p.kind), "count": p.count})).collect::<Vec<_>>(),
                    }),
                    None => json!({"action": kind_name(e.kind), "count": e.count, "end_step": e.end_step}),
                })
                .collect();
            let actions: Vec<u8> = r.steps.iter().map(|s| u8::from(s.action)).collect();
            let mut sample = Map::new();
            sample.insert("episode_id".into(), episode_id(r));
            sample.insert(
                "trajectory_id".into(),
                r.extra
                    .get("trajectory_id")
                    .cloned()
                    .unwrap_or_else(|| episode_id(r)),
            );
            sample.insert(
                "scene_id".into(),
                r.extra.get("scene_id").cloned().unwrap_or(Value::Null),
            );
            let instruction = r
                .instruction
                .clone()
                .or_else(|| r.references.first().cloned());
            sample.insert("instruction".into(), instruction.into());
            sample.insert("actions".into(), json!(actions));
            sample.insert(
                "actions_text".into(),
                json!(
                    r.steps
                        .iter()
                        .map(|s| action_name(s.action))
                        .collect::<Vec<_>>()
                ),
            );
            sample.insert("action_events".into(), Value::Array(action_events));
            sample.insert(
                "action_events_text".into(),
                json!(events.iter().map(|e| e.text.clone()).collect::<Vec<_>>()),
            );
            sample.insert("frames".into(), json!(overlays));
            sample.insert("overlay_frames".into(), json!(overlays));
            if !frames.is_empty() {
                sample.insert("clean_frames".into(), json!(frames));
            }
            if !masks.is_empty() {
                sample.insert("vp_masks".into(), json!(masks));
                sample.insert("vp_mask_schema".into(), MASK_SCHEMA.into());
            }
            sample.insert("sample_mode".into(), "event".into());
            sample.insert("frame_stride".into(), 2.into());
            sample.insert("actions_per_frame".into(), 1.into());
            let text = serde_json::to_string_pretty(&Value::Object(sample)).expect("JSON") + "\n";
            std::fs::write(tmp.join("sample.json"), text)
                .map_err(|e| Error::io(tmp.join("sample.json"), e))
        },
        |p, e| Error::io(p, e),
    )
}

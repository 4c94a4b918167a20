//! VLN-CE episode files (R2R-CE, RxR-CE) to pipe records.
//!
//! An episodes file is `{"episodes": [...]}` (gzip or plain JSON); each episode has `episode_id`,
//! `trajectory_id`, `scene_id`, `start_position`, `start_rotation`, `goals`, `reference_path` and
//! `instruction.instruction_text` (RxR-CE adds `instruction.language`). A ground-truth file maps
//! each episode id to its `actions` (0 stop, 1 forward, 2 left, 3 right) and the agent `locations`
//! after each forward step.
//!
//! **Actions without a ground-truth file** (e.g. R2R-CE `train`) are derived from `reference_path`:
//! an agent starting at `start_position`/`start_rotation` heads for each waypoint in turn, turning
//! by the whole number of turn steps nearest to the bearing of the waypoint *from where the agent
//! actually is*, then walking the whole number of forward steps nearest to the remaining distance
//! on the floor plane. Aiming from the agent's true position keeps errors from accumulating: each
//! waypoint is reached within half a forward step plus the lateral drift of one half turn step.
//! Unlike the simulator's follower, this ignores walls (a waypoint behind a corner is approached in
//! a straight line), so it is an approximation of the ground truth, not a replay.
//!
//! Poses come with the actions: headings are integrated from `start_rotation`; positions are the
//! ground truth's `locations` where they are consistent with the actions, otherwise dead reckoning.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use crate::actions::{Action, ActionSpace, dead_reckon, requantise_turns};
use crate::error::{Error, Result};
use crate::geometry::{Pose, forward_xz, wrap_degrees, yaw_towards};
use crate::record::{Goal, PoseOf, Record, Source, SourceKind, Step};

/// Which VLN-CE dataset a file belongs to; it decides the native turn step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Dataset {
    /// R2R-CE: 0.25 m forward, 15° turns.
    #[value(name = "r2r-ce")]
    R2rCe,
    /// RxR-CE: 0.25 m forward, 30° turns.
    #[value(name = "rxr-ce")]
    RxrCe,
}

impl Dataset {
    /// The dataset's name in records.
    pub fn name(self) -> &'static str {
        match self {
            Dataset::R2rCe => "r2r-ce",
            Dataset::RxrCe => "rxr-ce",
        }
    }

    /// The action space of the dataset's ground truth.
    pub fn native_space(self) -> ActionSpace {
        match self {
            Dataset::R2rCe => ActionSpace::R2R_CE,
            Dataset::RxrCe => ActionSpace::PAPER,
        }
    }
}

/// One record per episode, or one per trajectory with all its instructions as references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Grouping {
    /// One record per episode (one instruction each).
    Episode,
    /// One record per trajectory; the standard evaluation protocol.
    Trajectory,
}

/// How to import.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Which dataset the files belong to.
    pub dataset: Dataset,
    /// Split name written into the records (defaults to the file name).
    pub split: Option<String>,
    /// Episode or trajectory records.
    pub group: Grouping,
    /// Step sizes of the ground truth (defaults to the dataset's).
    pub native_space: Option<ActionSpace>,
    /// Re-express turns with this step (e.g. 30° for the paper), see [`requantise_turns`].
    pub turn_deg: Option<f64>,
    /// Keep only episodes whose `instruction.language` starts with this (RxR-CE).
    pub language: Option<String>,
}

#[derive(Deserialize)]
struct EpisodesFile {
    episodes: Vec<RawEpisode>,
}

#[derive(Deserialize)]
struct RawEpisode {
    episode_id: Value,
    #[serde(default)]
    trajectory_id: Option<Value>,
    #[serde(default)]
    scene_id: Option<String>,
    start_position: [f64; 3],
    start_rotation: [f64; 4],
    #[serde(default)]
    goals: Vec<RawGoal>,
    #[serde(default)]
    reference_path: Vec<[f64; 3]>,
    instruction: RawInstruction,
    #[serde(default)]
    info: Option<RawInfo>,
}

#[derive(Deserialize)]
struct RawGoal {
    position: [f64; 3],
    #[serde(default)]
    radius: Option<f64>,
}

#[derive(Deserialize)]
struct RawInstruction {
    instruction_text: String,
    #[serde(default)]
    language: Option<String>,
}

#[derive(Deserialize)]
struct RawInfo {
    #[serde(default)]
    geodesic_distance: Option<f64>,
}

#[derive(Deserialize)]
struct RawGt {
    actions: Vec<u8>,
    #[serde(default)]
    locations: Option<Vec<[f64; 3]>>,
}

/// Reads a JSON file, gzip-compressed or not.
fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut s = Vec::new();
        flate2::read::MultiGzDecoder::new(&bytes[..])
            .read_to_end(&mut s)
            .map_err(|e| Error::Dataset {
                path: path.into(),
                message: format!("corrupt gzip data: {e}"),
            })?;
        s
    } else {
        bytes
    };
    serde_json::from_slice(&text).map_err(|e| Error::Dataset {
        path: path.into(),
        message: format!("not a VLN-CE {what} file: {e}"),
    })
}

/// Canonical string form of an id (`1` and `"1"` are the same episode).
fn id_string(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn normalise_text(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Imports an episodes file (and optionally its ground truth) as records, in file order.
pub fn import(
    episodes_path: &Path,
    gt_path: Option<&Path>,
    opts: &ImportOptions,
) -> Result<Vec<Record>> {
    let file: EpisodesFile = read_json(episodes_path, "episodes")?;
    let gt: Option<HashMap<String, RawGt>> =
        gt_path.map(|p| read_json(p, "ground-truth")).transpose()?;
    let native = opts
        .native_space
        .unwrap_or_else(|| opts.dataset.native_space());
    native.validate().map_err(Error::Parameter)?;
    if let Some(t) = opts.turn_deg {
        if !(t.is_finite() && t > 0.0) {
            return Err(Error::Parameter(format!(
                "turn step must be positive, got {t}"
            )));
        }
    }
    let split = opts
        .split
        .clone()
        .unwrap_or_else(|| split_name(episodes_path));
    let dataset_err = |message: String| Error::Dataset {
        path: episodes_path.into(),
        message,
    };

    let mut episodes: Vec<(RawEpisode, Vec<Step>)> = Vec::new();
    for ep in file.episodes {
        if let (Some(want), Some(lang)) = (&opts.language, &ep.instruction.language) {
            if !lang.starts_with(want.as_str()) {
                continue;
            }
        }
        let start = Pose {
            t: ep.start_position,
            q: ep.start_rotation,
        };
        let steps = match &gt {
            Some(gt) => {
                let id = id_string(&ep.episode_id);
                let g = gt.get(&id).ok_or_else(|| Error::Dataset {
                    path: gt_path.unwrap_or(episodes_path).into(),
                    message: format!("no ground truth for episode {id}"),
                })?;
                gt_steps(start, g, native).map_err(|m| dataset_err(format!("episode {id}: {m}")))?
            }
            None => derive_steps(start, &ep, native),
        };
        let steps = match opts.turn_deg {
            Some(to) if (to - native.turn_deg).abs() > 1e-9 => {
                let actions: Vec<Action> = steps.iter().map(|s| s.action).collect();
                requantise_turns(&actions, native.turn_deg, to)
                    .into_iter()
                    .map(|(action, k)| Step {
                        action,
                        ..steps[k].clone()
                    })
                    .collect()
            }
            _ => steps,
        };
        episodes.push((ep, steps));
    }

    let space = ActionSpace {
        forward_m: native.forward_m,
        turn_deg: opts.turn_deg.unwrap_or(native.turn_deg),
    };
    let actions_from = if gt.is_some() { "gt" } else { "reference_path" };
    let base = |ep: &RawEpisode, steps: Vec<Step>| {
        let mut r = Record::new("");
        let kind = match opts.dataset {
            Dataset::R2rCe => SourceKind::R2rCe,
            Dataset::RxrCe => SourceKind::RxrCe,
        };
        let mut src = Source::new(kind, Some(episodes_path));
        src.split = Some(split.clone());
        src.trajectory_id = ep.trajectory_id.clone();
        src.scene_id = ep.scene_id.clone();
        src.actions_from = Some(actions_from.to_string());
        if let Some(d) = ep.info.as_ref().and_then(|i| i.geodesic_distance) {
            src.extra.insert("geodesic_distance".into(), d.into());
        }
        r.source = Some(src);
        r.action_space = Some(space);
        r.step_poses = Some(PoseOf::Agent);
        r.steps = steps;
        r.goal = ep.goals.first().map(|g| Goal {
            position: g.position,
            radius: g.radius,
        });
        r
    };

    let mut records = Vec::new();
    match opts.group {
        Grouping::Episode => {
            for (ep, steps) in episodes {
                let mut r = base(&ep, steps);
                r.id = format!("{split}-ep{}", id_string(&ep.episode_id));
                if let Some(s) = r.source.as_mut() {
                    s.episode_id = Some(ep.episode_id.clone());
                }
                r.references = vec![normalise_text(&ep.instruction.instruction_text)];
                records.push(r);
            }
        }
        Grouping::Trajectory => {
            // Group in order of first appearance; the first episode of a trajectory gives its
            // actions (a trajectory's episodes share the path).
            let mut order: Vec<String> = Vec::new();
            let mut groups: HashMap<String, Vec<(RawEpisode, Vec<Step>)>> = HashMap::new();
            for (ep, steps) in episodes {
                let tid = ep.trajectory_id.as_ref().map(id_string).ok_or_else(|| {
                    dataset_err(format!(
                        "episode {} has no trajectory_id to group by",
                        id_string(&ep.episode_id)
                    ))
                })?;
                if !groups.contains_key(&tid) {
                    order.push(tid.clone());
                }
                groups.entry(tid).or_default().push((ep, steps));
            }
            for tid in order {
                let mut members = groups.remove(&tid).unwrap_or_default();
                let mut references: Vec<String> = Vec::new();
                for (ep, _) in &members {
                    let t = normalise_text(&ep.instruction.instruction_text);
                    if !references.contains(&t) {
                        references.push(t);
                    }
                }
                let ids: Vec<Value> = members
                    .iter()
                    .map(|(ep, _)| ep.episode_id.clone())
                    .collect();
                let (ep, steps) = members.swap_remove(0);
                let mut r = base(&ep, steps);
                r.id = format!("{split}-tr{tid}");
                if let Some(s) = r.source.as_mut() {
                    s.episode_id = Some(ep.episode_id.clone());
                    s.episode_ids = Some(ids);
                }
                r.references = references;
                records.push(r);
            }
        }
    }
    Ok(records)
}

/// `val_unseen.json.gz` → `val_unseen`.
fn split_name(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    let name = name.strip_suffix(".json").unwrap_or(name);
    name.to_string()
}

/// Steps from ground-truth actions, with poses.
fn gt_steps(start: Pose, gt: &RawGt, space: ActionSpace) -> std::result::Result<Vec<Step>, String> {
    let mut actions = gt
        .actions
        .iter()
        .map(|&a| Action::try_from(a))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    if actions.last() != Some(&Action::Stop) {
        actions.push(Action::Stop);
    }
    let mut poses = dead_reckon(start, &actions, space);
    let forwards = actions.iter().filter(|a| **a == Action::Forward).count();
    if let Some(locs) = gt.locations.as_ref().filter(|l| l.len() == forwards + 1) {
        // locations[j] is the position after j forward steps; the simulator's sliding along walls
        // makes these more faithful than dead reckoning.
        let mut j = 0;
        for (p, a) in poses.iter_mut().zip(&actions) {
            p.t = locs[j];
            if *a == Action::Forward {
                j += 1;
            }
        }
    }
    Ok(actions
        .into_iter()
        .zip(poses)
        .map(|(a, p)| Step {
            pose: Some(p),
            ..Step::new(a)
        })
        .collect())
}

/// Steps derived from the reference path (see the module documentation).
fn derive_steps(start: Pose, ep: &RawEpisode, space: ActionSpace) -> Vec<Step> {
    let mut targets: Vec<[f64; 3]> = ep.reference_path.clone();
    if targets.is_empty() {
        targets.extend(ep.goals.first().map(|g| g.position));
    }
    let mut t = start.t;
    let mut yaw = start.yaw();
    let mut steps = Vec::new();
    let mut push = |a: Action, t: [f64; 3], yaw: f64| {
        steps.push(Step {
            pose: Some(Pose::from_yaw(t, yaw)),
            ..Step::new(a)
        })
    };
    for w in targets {
        let dist = ((w[0] - t[0]).powi(2) + (w[2] - t[2]).powi(2)).sqrt();
        if dist < space.forward_m / 2.0 {
            continue;
        }
        let delta = wrap_degrees((yaw_towards(t, w) - yaw).to_degrees());
        let k = (delta / space.turn_deg).round() as i64;
        let turn = if k > 0 { Action::Left } else { Action::Right };
        for _ in 0..k.unsigned_abs() {
            push(turn, t, yaw);
            yaw += space.rotation_deg(turn).to_radians();
        }
        let n = (dist / space.forward_m).round() as usize;
        let (y0, f) = (t[1], forward_xz(yaw));
        for i in 0..n {
            push(Action::Forward, t, yaw);
            let frac = (i + 1) as f64 / n as f64;
            t = [
                t[0] + space.forward_m * f[0],
                y0 + (w[1] - y0) * frac,
                t[2] + space.forward_m * f[1],
            ];
        }
    }
    push(Action::Stop, t, yaw);
    steps
}

/// How an export went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exported {
    /// Episodes written, each with its generated instruction.
    pub written: usize,
    /// Template episodes left out: no record gave them an instruction.
    pub left_out: usize,
}

/// Writes the episodes of `template` (a VLN-CE episodes file) that `records` give an instruction
/// to `out` (gzip-compressed when it ends in `.gz`), atomically: each episode copied whole but for
/// `instruction.instruction_text`, which becomes the record's instruction, and
/// `instruction.instruction_tokens`, dropped (they index the original text's vocabulary). A record
/// stands for the episodes in its `source.episode_id` / `source.episode_ids`, or, without those,
/// for every episode of its `source.trajectory_id` (the paper's Setting B: generated instructions
/// as augmentation data). Two records for one episode are an error.
pub fn export(template: &Path, records: &[Record], out: &Path) -> Result<Exported> {
    let mut file: serde_json::Map<String, Value> = read_json(template, "episodes")?;
    let Some(Value::Array(episodes)) = file.remove("episodes") else {
        return Err(Error::Dataset {
            path: template.into(),
            message: "no \"episodes\" list".into(),
        });
    };
    let (mut by_episode, mut by_trajectory) = (HashMap::new(), HashMap::new());
    for r in records {
        let Some(text) = r.instruction.as_deref() else {
            continue;
        };
        let Some(src) = r.source.as_ref() else {
            return Err(Error::Unusable {
                id: r.id.clone(),
                message: "has no source naming its episode or trajectory".into(),
            });
        };
        let mut ids: Vec<String> = src.episode_ids.iter().flatten().map(id_string).collect();
        ids.extend(src.episode_id.as_ref().map(id_string));
        let (table, keys) = match (ids.is_empty(), src.trajectory_id.as_ref()) {
            (false, _) => (&mut by_episode, ids),
            (true, Some(t)) => (&mut by_trajectory, vec![id_string(t)]),
            (true, None) => {
                return Err(Error::Unusable {
                    id: r.id.clone(),
                    message: "has no source.episode_id, episode_ids or trajectory_id".into(),
                });
            }
        };
        for key in keys {
            if table.insert(key.clone(), text.to_string()).is_some() {
                return Err(Error::Unusable {
                    id: r.id.clone(),
                    message: format!("is the second record with an instruction for {key}"),
                });
            }
        }
    }
    let mut kept = Vec::new();
    let total = episodes.len();
    for mut ep in episodes {
        let text = ep
            .get("episode_id")
            .map(id_string)
            .and_then(|id| by_episode.get(&id))
            .or_else(|| {
                ep.get("trajectory_id")
                    .map(id_string)
                    .and_then(|t| by_trajectory.get(&t))
            });
        let Some(text) = text else { continue };
        let Some(instruction) = ep.get_mut("instruction").and_then(Value::as_object_mut) else {
            return Err(Error::Dataset {
                path: template.into(),
                message: "an episode has no \"instruction\" object".into(),
            });
        };
        instruction.insert("instruction_text".into(), Value::String(text.clone()));
        instruction.remove("instruction_tokens");
        kept.push(ep);
    }
    let written = kept.len();
    let mut whole = serde_json::Map::new();
    whole.insert("episodes".into(), Value::Array(kept));
    // Other top-level keys (R2R-CE's instruction_vocab) are kept as they were.
    whole.extend(file);
    let bytes =
        serde_json::to_vec(&Value::Object(whole)).map_err(|e| Error::Usage(e.to_string()))?;
    let gz = out.extension().is_some_and(|e| e == "gz");
    crate::workdir::write_file(out, |tmp| {
        if gz {
            use std::io::Write;
            let mut enc = flate2::write::GzEncoder::new(
                std::fs::File::create(tmp)?,
                flate2::Compression::default(),
            );
            enc.write_all(&bytes)?;
            enc.finish().map(|_| ())
        } else {
            std::fs::write(tmp, &bytes)
        }
    })
    .map_err(|e| Error::io(out, e))?;
    Ok(Exported {
        written,
        left_out: total - written,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(group: Grouping) -> ImportOptions {
        ImportOptions {
            dataset: Dataset::R2rCe,
            split: None,
            group,
            native_space: None,
            turn_deg: None,
            language: None,
        }
    }

    fn write(dir: &Path, name: &str, v: &Value) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
        p
    }

    fn episode(id: u64, traj: u64, text: &str, path: Vec<[f64; 3]>) -> Value {
        serde_json::json!({
            "episode_id": id, "trajectory_id": traj, "scene_id": "mp3d/x/x.glb",
            "start_position": path[0], "start_rotation": [0.0, 0.0, 0.0, 1.0],
            "goals": [{"position": path[path.len() - 1], "radius": 3.0}],
            "reference_path": path, "info": {"geodesic_distance": 4.0},
            "instruction": {"instruction_text": text, "instruction_tokens": [1, 2, 0]}
        })
    }

    #[test]
    fn derived_actions_follow_the_reference_path() {
        // Walk 2 m along −z, then 1.5 m to the left (−x): 8 forwards, 6 left turns of 15°, 6 forwards.
        let dir = tempfile::tempdir().unwrap();
        let eps = serde_json::json!({"episodes": [episode(1, 7, "Go.", vec![[0.0, 0.0, 0.0], [0.0, 0.0, -2.0], [-1.5, 0.0, -2.0]])]});
        let p = write(dir.path(), "train.json", &eps);
        let recs = import(&p, None, &opts(Grouping::Episode)).unwrap();
        let ids: Vec<u8> = recs[0].actions().into_iter().map(u8::from).collect();
        let mut want = vec![1u8; 8];
        want.extend([2u8; 6]);
        want.extend([1u8; 6]);
        want.push(0);
        assert_eq!(ids, want);
        let end = recs[0].steps.last().unwrap().pose.unwrap().t;
        assert!(
            (end[0] + 1.5).abs() < 1e-9 && (end[2] + 2.0).abs() < 1e-9,
            "{end:?}"
        );
        assert_eq!(recs[0].id, "train-ep1");
        assert_eq!(
            recs[0].source.as_ref().unwrap().actions_from.as_deref(),
            Some("reference_path")
        );
    }

    #[test]
    fn gt_actions_and_locations_are_used_and_grouping_collects_references() {
        let dir = tempfile::tempdir().unwrap();
        let path = vec![[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]];
        let eps = serde_json::json!({"episodes": [
            episode(3, 9, "Walk  ahead. ", path.clone()),
            episode(4, 9, "Go straight.", path.clone()),
            episode(5, 2, "Other.", path.clone()),
        ]});
        let locs = [[0.0, 0.0, 0.0], [0.0, 0.0, -0.25], [0.01, 0.0, -0.5]];
        let gt = serde_json::json!({
            "3": {"actions": [2, 1, 1, 0], "locations": locs, "forward_steps": 2},
            "4": {"actions": [1, 0], "locations": [[0.0, 0.0, 0.0], [0.0, 0.0, -0.25]]},
            "5": {"actions": [3, 3]}
        });
        let e = write(dir.path(), "val_seen.json", &eps);
        let g = write(dir.path(), "val_seen_gt.json", &gt);
        let recs = import(&e, Some(&g), &opts(Grouping::Trajectory)).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[0].id, "val_seen-tr9");
        assert_eq!(recs[0].references, ["Walk ahead.", "Go straight."]);
        assert_eq!(
            recs[0]
                .source
                .as_ref()
                .unwrap()
                .episode_ids
                .as_ref()
                .unwrap()
                .len(),
            2
        );
        assert_eq!(recs[0].steps[3].pose.unwrap().t, [0.01, 0.0, -0.5]);
        // A ground truth without a final stop gets one.
        assert_eq!(
            recs[1].actions(),
            [Action::Right, Action::Right, Action::Stop]
        );
        assert_eq!(recs[1].action_space.unwrap().turn_deg, 15.0);

        let per_episode = import(&e, Some(&g), &opts(Grouping::Episode)).unwrap();
        assert_eq!(per_episode.len(), 3);
        assert_eq!(per_episode[1].references, ["Go straight."]);

        let mut o = opts(Grouping::Episode);
        o.turn_deg = Some(30.0);
        let requantised = import(&e, Some(&g), &o).unwrap();
        assert_eq!(requantised[2].actions(), [Action::Right, Action::Stop]);
        assert_eq!(requantised[2].action_space.unwrap().turn_deg, 30.0);
    }

    #[test]
    fn bad_files_get_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.json.gz");
        std::fs::write(&junk, b"\x1f\x8bnot really gzip").unwrap();
        let e = import(&junk, None, &opts(Grouping::Episode))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("junk.json.gz") && e.contains("corrupt gzip"),
            "{e}"
        );

        let wrong = write(
            dir.path(),
            "wrong.json",
            &serde_json::json!({"episodes": [{"episode_id": 1}]}),
        );
        let e = import(&wrong, None, &opts(Grouping::Episode))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a VLN-CE episodes file"), "{e}");

        let eps = write(
            dir.path(),
            "e.json",
            &serde_json::json!({"episodes": [episode(1, 1, "x", vec![[0.0; 3]])]}),
        );
        let gt = write(
            dir.path(),
            "g.json",
            &serde_json::json!({"2": {"actions": [0]}}),
        );
        let e = import(&eps, Some(&gt), &opts(Grouping::Episode))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no ground truth for episode 1"), "{e}");
        let gt = write(
            dir.path(),
            "g2.json",
            &serde_json::json!({"1": {"actions": [1, 5, 0]}}),
        );
        let e = import(&eps, Some(&gt), &opts(Grouping::Episode))
            .unwrap_err()
            .to_string();
        assert!(e.contains("episode 1: unknown action id 5"), "{e}");

        let missing = dir.path().join("nope.json.gz");
        let e = import(&missing, None, &opts(Grouping::Episode))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope.json.gz"), "{e}");
    }

    #[test]
    fn rxr_language_filter_and_string_ids() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = episode(0, 0, "Turn around.", vec![[0.0; 3], [0.0, 0.0, 1.0]]);
        a["episode_id"] = "11".into();
        a["trajectory_id"] = "5".into();
        a["instruction"]["language"] = "en-IN".into();
        let mut b = a.clone();
        b["episode_id"] = "12".into();
        b["instruction"]["language"] = "hi-IN".into();
        let e = write(
            dir.path(),
            "val_unseen_guide.json",
            &serde_json::json!({"episodes": [a, b]}),
        );
        let o = ImportOptions {
            dataset: Dataset::RxrCe,
            language: Some("en".into()),
            ..opts(Grouping::Episode)
        };
        let recs = import(&e, None, &o).unwrap();
        assert_eq!(recs.len(), 1);
        assert_eq!(recs[0].id, "val_unseen_guide-ep11");
        // A waypoint behind the agent: six 30° turns (turning 180°), then 4 forwards.
        let ids: Vec<u8> = recs[0].actions().into_iter().map(u8::from).collect();
        assert_eq!(ids.iter().filter(|a| **a == 1).count(), 4);
        assert_eq!(ids.iter().filter(|a| **a == 2 || **a == 3).count(), 6);
        assert_eq!(recs[0].source.as_ref().unwrap().kind, SourceKind::RxrCe);
    }
}

//! The pipe record: one trajectory per JSON Lines line, growing as it passes through the stages.
//!
//! ```json
//! {"vti": 2, "id": "val_seen-ep1",
//!  "source": {"kind": "r2r-ce", "split": "val_seen", "episode_id": 1, "trajectory_id": 37},
//!  "action_space": {"forward_m": 0.25, "turn_deg": 15.0}, "step_poses": "agent",
//!  "steps": [{"action": 2, "pose": {"t": [5.58, -1.63, 2.82], "q": [0, 0.97, 0, -0.26]}}, …],
//!  "events": [{"kind": "left", "count": 12, "start_step": 0, "end_step": 11, …}],
//!  "keyframes": [{"step": 0}, {"step": 12, "event": 0}, …],
//!  "instruction": "…", "speaker": {"kind": "builtin", …},
//!  "references": ["Walk down the stairs, …"]}
//! ```
//!
//! Invariants and conventions:
//! - `vti` is the schema version. A record without it is not a vti record; one with a version
//!   newer than [`SCHEMA_VERSION`] is refused rather than half-understood. Version 1 records
//!   (before `step_poses`) are read and upgraded: their pose convention is what vti 1 assumed,
//!   camera poses for videos and agent poses for everything else.
//! - `steps[i].action` is the i-th action and `steps[i].pose` the pose at which it starts
//!   (see [`crate::geometry`] for the frame convention); `step_poses` says whether those are the
//!   camera's poses (tracked videos) or the agent's on the floor (datasets, synthetic tours). "Frame k" is the state after k actions,
//!   so a keyframe's `step` is the number of actions executed before it (0 = the start).
//! - Each stage fills its own fields (`keyframes` owns `events`, `keyframes`, `edtc`; `describe`
//!   owns `instruction`, `speaker`) and keeps every other field, including fields it does not know:
//!   those are kept at the top level and inside `source`, `steps[]` and `keyframes[]`.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::actions::{Action, ActionSpace};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Pose};
use crate::route::{Move, coalesce};

/// The record schema version this program writes and the newest it reads.
pub const SCHEMA_VERSION: u64 = 2;

/// One trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Schema version.
    pub vti: u64,
    /// Identifier, unique within a batch; also used to name work-directory entries.
    pub id: String,
    /// Where the trajectory came from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<Source>,
    /// The camera that filmed the trajectory, when it comes from a video.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<Camera>,
    /// The camera's height above the floor, metres, when known: a synthetic tour's eye height,
    /// or the height a tracked video's scale was fixed with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_height: Option<f64>,
    /// Step sizes of the actions in `steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_space: Option<ActionSpace>,
    /// Whose poses `steps[].pose` are: the camera's or the agent's on the floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_poses: Option<PoseOf>,
    /// The action sequence, with per-step data.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<Step>,
    /// The navigation goal, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Goal>,
    /// Navigation events from EDTC; `None` until `vti keyframes` has run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub events: Option<Vec<Event>>,
    /// Keyframes from EDTC: the start and the end of each event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframes: Option<Vec<Keyframe>>,
    /// How the events were computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edtc: Option<EdtcInfo>,
    /// The generated instruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
    /// Which speaker wrote `instruction`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speaker: Option<SpeakerInfo>,
    /// Human reference instructions for evaluation.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub references: Vec<String>,
    /// Fields this program does not know, kept as they came.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Record {
    /// An empty record with the current schema version.
    pub fn new(id: impl Into<String>) -> Record {
        Record {
            vti: SCHEMA_VERSION,
            id: id.into(),
            source: None,
            camera: None,
            camera_height: None,
            action_space: None,
            step_poses: None,
            steps: Vec::new(),
            goal: None,
            events: None,
            keyframes: None,
            edtc: None,
            instruction: None,
            speaker: None,
            references: Vec::new(),
            extra: Map::new(),
        }
    }

    /// The seed of a video's record: its id and its source, before tracking.
    pub fn for_video(id: &str, video: &Path) -> Record {
        let mut r = Record::new(id);
        r.source = Some(Source::new(SourceKind::Video, Some(video)));
        r
    }

    /// The actions of `steps`.
    pub fn actions(&self) -> Vec<Action> {
        self.steps.iter().map(|s| s.action).collect()
    }
}

/// Whose poses a record's steps carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseOf {
    /// The camera's (tracked videos): the view is taken from the pose itself.
    Camera,
    /// The agent's, on the floor (datasets, synthetic tours): the camera is its height above.
    Agent,
}

/// What kind of source a trajectory came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "String", into = "String")]
pub enum SourceKind {
    /// An R2R-CE episode.
    R2rCe,
    /// An RxR-CE episode.
    RxrCe,
    /// A video, tracked.
    Video,
    /// A synthetic tour (`vti synth`).
    Synth,
    /// Something this vti does not know, kept as it was spelt.
    Other(String),
}

impl SourceKind {
    /// The kind as records spell it.
    pub fn as_str(&self) -> &str {
        match self {
            SourceKind::R2rCe => "r2r-ce",
            SourceKind::RxrCe => "rxr-ce",
            SourceKind::Video => "video",
            SourceKind::Synth => "synth",
            SourceKind::Other(s) => s,
        }
    }
}

impl From<String> for SourceKind {
    fn from(s: String) -> Self {
        match s.as_str() {
            "r2r-ce" => SourceKind::R2rCe,
            "rxr-ce" => SourceKind::RxrCe,
            "video" => SourceKind::Video,
            "synth" => SourceKind::Synth,
            _ => SourceKind::Other(s),
        }
    }
}

impl From<SourceKind> for String {
    fn from(k: SourceKind) -> Self {
        k.as_str().to_string()
    }
}

/// Provenance of a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Source {
    /// Where it came from.
    pub kind: SourceKind,
    /// Input file, for file-based sources.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    /// Dataset split (`train`, `val_seen`, `val_unseen`, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split: Option<String>,
    /// Dataset episode id, as the dataset spells it (a number for R2R-CE, a string for RxR-CE).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_id: Option<Value>,
    /// All episodes merged into this record (trajectory grouping).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_ids: Option<Vec<Value>>,
    /// Dataset trajectory id (R2R `path_id`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory_id: Option<Value>,
    /// Scene asset, for simulator episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_id: Option<String>,
    /// Where the actions came from (`gt` or `reference_path`, for datasets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actions_from: Option<String>,
    /// Unknown fields, kept.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Source {
    /// A source of `kind`, read from `path` when it is a file.
    pub fn new(kind: SourceKind, path: Option<&Path>) -> Source {
        Source {
            kind,
            path: path.map(|p| p.to_string_lossy().into_owned()),
            split: None,
            episode_id: None,
            episode_ids: None,
            trajectory_id: None,
            scene_id: None,
            actions_from: None,
            extra: Map::new(),
        }
    }
}

/// One action and what is known at the moment it starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// The action taken.
    pub action: Action,
    /// Pose before the action.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Pose>,
    /// Video frame index, for video sources.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// Timestamp in seconds, for video sources.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Image of the view before the action, relative to the work directory or absolute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// A frozen appearance feature of that view; used by DPC's visual term.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature: Option<Vec<f32>>,
    /// Unknown fields, kept.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Step {
    /// A step with only its action.
    pub fn new(action: Action) -> Step {
        Step {
            action,
            pose: None,
            frame: None,
            t: None,
            image: None,
            feature: None,
            extra: Map::new(),
        }
    }
}

/// The navigation goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// Goal position (world frame).
    pub position: [f64; 3],
    /// Success radius in metres, if the dataset gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
}

/// What an event (or a part of a combo) does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// A run of forward steps.
    Forward,
    /// A run of left turns.
    Left,
    /// A run of right turns.
    Right,
    /// Several consecutive runs treated as one event.
    Combo,
}

/// One part of a combo event: a run of identical actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Part {
    /// Forward, left or right.
    pub kind: EventKind,
    /// Number of actions in the run.
    pub count: u32,
}

/// One navigation event: a run of identical actions, or a combo of runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// The event's kind.
    pub kind: EventKind,
    /// Number of actions (plain events) or of parts (combos), as in the reference layout.
    pub count: u32,
    /// Index of the event's first action in `steps`.
    pub start_step: usize,
    /// Index of the event's last action in `steps`.
    pub end_step: usize,
    /// Distance walked during the event, metres.
    pub forward_m: f64,
    /// Net rotation during the event, degrees, left positive.
    pub turn_deg: f64,
    /// The action snippet shown to instruction models (`go forward for 2.5m`, …).
    pub text: String,
    /// Change of height during the event in metres (up positive), when the steps have poses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rise_m: Option<f64>,
    /// The parts of a combo.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parts: Option<Vec<Part>>,
}

impl Event {
    /// The runs this event is made of (a plain event is one run).
    pub fn runs(&self) -> Vec<Part> {
        match &self.parts {
            Some(parts) => parts.clone(),
            None => vec![Part {
                kind: self.kind,
                count: self.count,
            }],
        }
    }
}

/// One keyframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Frame index: the number of actions executed before this view.
    pub step: usize,
    /// The event that ends here (`None` for the start frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event: Option<usize>,
    /// The view at this keyframe (`vti keyframes VIDEO`, or a simulator's through
    /// `vti render --views`). Paths are relative to the work directory, or absolute.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// Its z-depth, a 16-bit PNG of millimetres, for the occlusion tests.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<String>,
    /// The view turned 90° left, for the panorama layout (with `right`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub left: Option<String>,
    /// The view turned 90° right.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right: Option<String>,
    /// The frame with the prompts drawn on it, for people (`vti render`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overlay: Option<String>,
    /// The prompts as a 3-channel binary mask, for the model (`vti render`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    /// Unknown fields, kept.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl Keyframe {
    /// A keyframe at `step`, closing `event`, with no artefacts yet.
    pub fn new(step: usize, event: Option<usize>) -> Keyframe {
        Keyframe {
            step,
            event,
            image: None,
            depth: None,
            left: None,
            right: None,
            overlay: None,
            mask: None,
            extra: Map::new(),
        }
    }
}

/// How EDTC produced the events of a record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdtcInfo {
    /// Preset name the parameters started from.
    pub preset: String,
    /// The effective parameters.
    pub params: Value,
    /// Events after levels 1–2, before the frame cap.
    pub events_before_cap: usize,
    /// Event boundaries removed by DPC (their events merged into the next one).
    pub merged: usize,
    /// Events dropped from the end by truncation (the `reference` cap).
    pub truncated: usize,
    /// Which terms DPC's priority used: `geometry` or `visual+geometry`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dpc_terms: Option<String>,
}

/// Which speaker produced an instruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeakerInfo {
    /// `builtin`, `vlm`, `api`, …
    pub kind: String,
    /// Version of the speaker.
    pub version: String,
    /// Instruction style (`r2r`, `rxr`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub style: Option<String>,
    /// Unknown fields, kept.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// Reads records from JSON Lines, one per non-blank line, reporting errors with file and line.
pub struct RecordReader<R> {
    reader: R,
    path: PathBuf,
    line: usize,
    buf: String,
}

impl<R: BufRead> RecordReader<R> {
    /// Reads from `reader`; `path` names it in error messages (`-` for stdin).
    pub fn new(reader: R, path: impl Into<PathBuf>) -> Self {
        RecordReader {
            reader,
            path: path.into(),
            line: 0,
            buf: String::new(),
        }
    }

    /// The input's name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next record, or `None` at the end of the input.
    pub fn next_record(&mut self) -> Result<Option<(usize, Record)>> {
        loop {
            self.buf.clear();
            let n = self.reader.read_line(&mut self.buf).map_err(|e| {
                if e.kind() == std::io::ErrorKind::InvalidData {
                    self.error(self.line + 1, "line is not valid UTF-8".into())
                } else {
                    Error::io(&self.path, e)
                }
            })?;
            if n == 0 {
                return Ok(None);
            }
            self.line += 1;
            if self.buf.trim().is_empty() {
                continue;
            }
            return parse_record(&self.buf)
                .map(|r| Some((self.line, r)))
                .map_err(|m| self.error(self.line, m));
        }
    }

    fn error(&self, line: usize, message: String) -> Error {
        Error::Record {
            path: self.path.clone(),
            line,
            message,
        }
    }
}

impl<R: BufRead> Iterator for RecordReader<R> {
    type Item = Result<Record>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().map(|o| o.map(|(_, r)| r)).transpose()
    }
}

/// Parses one JSON line into a record, checking the schema version first so that a record from a
/// newer vti gets a message about versions rather than about some field it does not understand.
/// Older records are upgraded to [`SCHEMA_VERSION`].
pub fn parse_record(line: &str) -> std::result::Result<Record, String> {
    let value: Value = serde_json::from_str(line).map_err(|e| format!("not valid JSON: {e}"))?;
    let Value::Object(map) = &value else {
        return Err("a record must be a JSON object".into());
    };
    match map.get("vti") {
        None => return Err("not a vti record (no \"vti\" schema version field)".into()),
        Some(Value::Number(n)) if n.as_u64().is_some() => {
            let v = n.as_u64().unwrap_or(0);
            if v > SCHEMA_VERSION {
                return Err(format!(
                    "record has schema version {v}, newer than this vti understands ({SCHEMA_VERSION}); upgrade vti"
                ));
            }
        }
        Some(other) => {
            return Err(format!(
                "\"vti\" must be a schema version number, found {other}"
            ));
        }
    }
    let mut record: Record =
        serde_json::from_value(value).map_err(|e| format!("invalid record: {e}"))?;
    if record.vti < 2
        && record.step_poses.is_none()
        && record.steps.iter().any(|s| s.pose.is_some())
    {
        let video = record
            .source
            .as_ref()
            .is_some_and(|s| s.kind == SourceKind::Video);
        record.step_poses = Some(if video { PoseOf::Camera } else { PoseOf::Agent });
    }
    record.vti = SCHEMA_VERSION;
    Ok(record)
}

/// Serialises a record as one JSON line (without the newline).
pub fn to_line(record: &Record) -> String {
    // Records contain only strings, numbers and maps with string keys, so this cannot fail.
    serde_json::to_string(record)
        .unwrap_or_else(|e| unreachable!("record serialisation failed: {e}"))
}

/// Walking that climbs or descends at least this steeply (rise over distance) may be stairs…
const STAIRS_SLOPE: f64 = 0.25;
/// …and is said to take the stairs once a flight of them changes height by this many metres.
const STAIRS_RISE_M: f64 = 1.0;

/// The route of a list of events: their walks and turns, merged ([`crate::route`]).
///
/// Stairs are recognised from the events' height changes (`rise_m`): a flight is a stretch of
/// steep walking in one direction, possibly with turns in between (landings, winding stairs),
/// that changes height by at least [`STAIRS_RISE_M`]. It becomes one [`Move::Stairs`]; the turns
/// inside it are part of taking the stairs and are not said separately.
pub fn moves(events: &[Event], space: ActionSpace) -> Vec<Move> {
    // Walks with their share of the event's height change.
    let mut raw: Vec<(Move, f64)> = Vec::new();
    for e in events {
        let rise = e.rise_m.unwrap_or(0.0);
        for r in e.runs() {
            let n = r.count as f64;
            raw.push(match r.kind {
                EventKind::Forward => {
                    let d = n * space.forward_m;
                    (
                        Move::Walk(d),
                        if e.forward_m > 0.0 {
                            rise * d / e.forward_m
                        } else {
                            0.0
                        },
                    )
                }
                EventKind::Left => (Move::Turn(n * space.turn_deg), 0.0),
                EventKind::Right => (Move::Turn(-n * space.turn_deg), 0.0),
                EventKind::Combo => continue,
            });
        }
    }
    let steep = |(m, rise): &(Move, f64), sign: f64| {
        m.distance() > 0.0 && rise * sign / m.distance() >= STAIRS_SLOPE
    };
    let mut out = Vec::with_capacity(raw.len());
    let mut i = 0;
    while i < raw.len() {
        let sign = raw[i].1.signum();
        if !steep(&raw[i], sign) {
            out.push(raw[i].0);
            i += 1;
            continue;
        }
        // Extend over steep walks of the same direction and the turns between them.
        let (mut end, mut j) = (i, i + 1);
        while j < raw.len() && (matches!(raw[j].0, Move::Turn(_)) || steep(&raw[j], sign)) {
            if steep(&raw[j], sign) {
                end = j;
            }
            j += 1;
        }
        let flight = &raw[i..=end];
        let rise: f64 = flight.iter().map(|x| x.1).sum();
        if rise.abs() >= STAIRS_RISE_M {
            out.push(Move::Stairs(
                flight.iter().map(|x| x.0.distance()).sum(),
                rise,
            ));
        } else {
            out.extend(flight.iter().map(|x| x.0));
        }
        i = end + 1;
    }
    coalesce(out)
}

impl Record {
    /// The route of a record that has events and an action space (`None` otherwise).
    pub fn route(&self) -> Option<Vec<Move>> {
        Some(moves(self.events.as_deref()?, self.action_space?))
    }

    /// The event each keyframe closes (`None` for the start), one per keyframe. Keyframes
    /// written by `vti keyframes` name it in `event`; where that field is missing (records
    /// written by hand, by other tools or by an older vti) the layout's rule gives it:
    /// keyframe 0 is the start and keyframe i+1 closes event i, which needs exactly one
    /// keyframe more than events. A record without events closes none. The error says why the
    /// keyframes do not fit the events.
    pub fn keyframe_events(&self) -> std::result::Result<Vec<Option<usize>>, String> {
        let keyframes = self.keyframes.as_deref().unwrap_or_default();
        let Some(events) = self.events.as_deref() else {
            return Ok(keyframes.iter().map(|k| k.event).collect());
        };
        let fits = keyframes.len() == events.len() + 1;
        keyframes
            .iter()
            .enumerate()
            .map(|(k, kf)| match kf.event {
                Some(e) if e < events.len() => Ok(Some(e)),
                Some(e) => Err(format!(
                    "keyframe {k} closes event {e}, but the record has {} events",
                    events.len()
                )),
                None if k == 0 => Ok(None),
                None if fits => Ok(Some(k - 1)),
                None => Err(format!(
                    "keyframe {k} names no event, and its {} keyframes do not fit its {} events \
                     (keyframe i+1 closes event i: one keyframe more than events); give each \
                     keyframe its event, or run vti keyframes again",
                    keyframes.len(),
                    events.len()
                )),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframes_without_event_close_the_events_in_order() {
        let event = |text: &str| {
            serde_json::from_value::<Event>(serde_json::json!(
                {"kind": "forward", "count": 2, "start_step": 0, "end_step": 1,
                 "forward_m": 0.5, "turn_deg": 0.0, "text": text}
            ))
            .unwrap()
        };
        let mut r = Record::new("r");
        r.events = Some(vec![event("a"), event("b")]);
        r.keyframes = Some(vec![
            Keyframe::new(0, None),
            Keyframe::new(2, None),
            Keyframe::new(4, None),
        ]);
        assert_eq!(r.keyframe_events(), Ok(vec![None, Some(0), Some(1)]));
        // Named events win over the rule.
        r.keyframes.as_mut().unwrap()[2].event = Some(0);
        assert_eq!(r.keyframe_events(), Ok(vec![None, Some(0), Some(0)]));
        // One keyframe too many: the rule places none of those without an event.
        r.keyframes.as_mut().unwrap().push(Keyframe::new(6, None));
        let e = r.keyframe_events().unwrap_err();
        assert!(
            e.contains("keyframe 1 names no event") && e.contains("4 keyframes"),
            "{e}"
        );
        for k in 1..3 {
            r.keyframes.as_mut().unwrap()[k].event = Some(k - 1);
        }
        r.keyframes.as_mut().unwrap()[3].event = Some(2);
        let e = r.keyframe_events().unwrap_err();
        assert!(
            e.contains("closes event 2, but the record has 2 events"),
            "{e}"
        );
        r.events = None;
        assert_eq!(r.keyframe_events().unwrap().len(), 4);
    }

    #[test]
    fn unknown_fields_survive_a_round_trip_at_every_level() {
        let line = r#"{"vti":2,"id":"a","mine":{"x":[1,2]},"source":{"kind":"video","camera_model":"gopro"},"steps":[{"action":1,"depth":"d.png"},{"action":0}],"keyframes":[{"step":0,"overlay":"o.png","glow":1}],"z":0.1}"#;
        let r = parse_record(line).unwrap();
        assert_eq!(r.extra["mine"], serde_json::json!({"x": [1, 2]}));
        assert_eq!(r.source.as_ref().unwrap().extra["camera_model"], "gopro");
        assert_eq!(r.steps[0].extra["depth"], "d.png");
        let kf = &r.keyframes.as_ref().unwrap()[0];
        assert_eq!(kf.overlay.as_deref(), Some("o.png"));
        assert_eq!(kf.extra["glow"], 1);
        let back: Value = serde_json::from_str(&to_line(&r)).unwrap();
        let orig: Value = serde_json::from_str(line).unwrap();
        assert_eq!(back, orig);
    }

    #[test]
    fn version_1_records_are_read_and_upgraded() {
        let pose = r#"{"t":[1,0,2],"q":[0,0,0,1]}"#;
        let video = format!(
            r#"{{"vti":1,"id":"v","source":{{"kind":"video","path":"a.mp4"}},"steps":[{{"action":0,"pose":{pose}}}],"keyframes":[{{"step":0,"image":"v/kf00.png","mask":"v/kf00.mask.png"}}]}}"#
        );
        let r = parse_record(&video).unwrap();
        assert_eq!(
            (r.vti, r.step_poses),
            (SCHEMA_VERSION, Some(PoseOf::Camera))
        );
        assert_eq!(r.source.as_ref().unwrap().kind, SourceKind::Video);
        let kf = &r.keyframes.as_ref().unwrap()[0];
        assert_eq!(kf.image.as_deref(), Some("v/kf00.png"));
        assert_eq!(kf.mask.as_deref(), Some("v/kf00.mask.png"));
        assert!(kf.extra.is_empty());
        let dataset = format!(
            r#"{{"vti":1,"id":"d","source":{{"kind":"r2r-ce"}},"steps":[{{"action":0,"pose":{pose}}}]}}"#
        );
        assert_eq!(
            parse_record(&dataset).unwrap().step_poses,
            Some(PoseOf::Agent)
        );
        let unknown = r#"{"vti":1,"id":"u","source":{"kind":"lidar"}}"#;
        let r = parse_record(unknown).unwrap();
        assert_eq!(
            r.source.as_ref().unwrap().kind,
            SourceKind::Other("lidar".into())
        );
        assert!(to_line(&r).contains(r#""kind":"lidar""#));
        assert_eq!(r.step_poses, None, "no poses, no convention");
    }

    #[test]
    fn floats_round_trip_exactly() {
        let line = r#"{"vti":1,"id":"a","steps":[{"action":0,"pose":{"t":[5.582849979400635,-1.6265579462051392,0.1],"q":[-0.0,0.9659258262890683,-0.0,-0.25881904510252063]}}]}"#;
        let r = parse_record(line).unwrap();
        let again = parse_record(&to_line(&r)).unwrap();
        assert_eq!(r, again);
        assert_eq!(again.steps[0].pose.unwrap().t[0], 5.582849979400635);
    }

    #[test]
    fn schema_version_is_checked() {
        assert!(
            parse_record(r#"{"id":"a"}"#)
                .unwrap_err()
                .contains("no \"vti\"")
        );
        assert!(
            parse_record(r#"{"vti":3,"id":"a"}"#)
                .unwrap_err()
                .contains("newer")
        );
        assert!(
            parse_record(r#"{"vti":"1","id":"a"}"#)
                .unwrap_err()
                .contains("schema version number")
        );
        assert!(parse_record(r#"[1]"#).unwrap_err().contains("JSON object"));
    }

    #[test]
    fn reader_names_the_line_and_skips_blank_lines() {
        let input = "{\"vti\":1,\"id\":\"a\"}\n\n   \n{\"vti\":1,\"id\":\"b\",\"steps\":[{\"action\":9}]}\n";
        let mut rd = RecordReader::new(input.as_bytes(), "in.jsonl");
        assert_eq!(rd.next_record().unwrap().unwrap().1.id, "a");
        let err = rd.next_record().unwrap_err().to_string();
        assert!(err.starts_with("in.jsonl:4: invalid record"), "{err}");
        assert!(err.contains("unknown action id 9"), "{err}");
    }

    #[test]
    fn reader_reports_non_utf8_and_accepts_empty_input() {
        let mut rd = RecordReader::new(&b"{\"vti\":1,\"id\":\"a\"}\n\xff\xfe\n"[..], "-");
        assert!(rd.next_record().unwrap().is_some());
        assert_eq!(
            rd.next_record().unwrap_err().to_string(),
            "-:2: line is not valid UTF-8"
        );
        let mut empty = RecordReader::new(&b""[..], "-");
        assert!(empty.next_record().unwrap().is_none());
    }
}

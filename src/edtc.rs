//! Event-driven trajectory compression (EDTC, paper §3.3): from an action sequence to at most
//! `max_frames` keyframes, each closing one navigation event.
//!
//! - **Level 1**: run-length segments of identical actions (the first stop ends the trajectory),
//!   and a single split of an over-long forward run into `floor(n/2)` and the remainder.
//! - **Level 2**: runs of *small* segments (a short walk, or a turn of at most `small_turn_deg`) are
//!   grouped left to right into combo events of at most `max_parts` segments; a large segment is an
//!   event of its own.
//! - **Level 3**: while more than `max_frames` frames remain (the start plus one per event), either
//!   *DPC* removes the event boundary of lowest priority J = λ_vis·Δ_vis + λ_geo·Δ_geo, merging its
//!   event into the following one, or (the authors' code) the tail is *truncated*.
//!
//! DPC details the paper leaves open, as implemented here:
//! - The priority of keyframe k is J between it and the previous retained keyframe, i.e. over the
//!   one event that ends at k. The start and the final keyframe are never removed; ties go to the
//!   earliest keyframe. Merged events keep every run as a part (adjacent runs of the same action
//!   are joined), so DPC is lossless: distances and rotations add up to the action sequence's.
//! - Δ_geo = distance / `geo_unit_m` + |net rotation| / `geo_unit_deg` over the event (net rotation
//!   wrapped to ±180°, since two cancelling turns leave the view unchanged).
//! - Δ_vis = 1 − cos(f_a, f_b) between the appearance features of the event's first and last
//!   frame. It is used only when every event boundary has a feature; otherwise J is geometric
//!   (records from datasets have no frames), and [`EdtcInfo::dpc_terms`] says which was used.

use std::collections::HashMap;
use std::path::Path;

use serde::Serialize;

use crate::actions::{Action, ActionSpace};
use crate::error::{Error, Result};
use crate::features;
use crate::geometry::wrap_degrees;
use crate::record::{EdtcInfo, Event, EventKind, Keyframe, Part, Record};
use crate::stage::{Context, Stage};
use crate::workdir;

/// A named set of EDTC parameters: the method's two readings ([`crate::preset::Preset`]), and
/// the authors' variant for RxR-CE.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// The paper (§3.3): split above 4 m, combos of up to 6, DPC to 32 frames.
    Paper,
    /// The authors' code for R2R-CE, which the released checkpoint expects: split above 6 m,
    /// combos of up to 5, truncation to the first 32 frames.
    #[default]
    Reference,
    /// The authors' code for RxR-CE: no split, small forward up to 0.75 m, combos of up to 5,
    /// truncation to 32 frames.
    ReferenceRxr,
}

impl Preset {
    /// The preset's name as written on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Reference => "reference",
            Preset::ReferenceRxr => "reference-rxr",
        }
    }

    /// The preset's parameters.
    pub fn params(self) -> Params {
        let paper = Params {
            split_m: Some(4.0),
            small_forward_m: 0.5,
            small_turn_deg: 30.0,
            max_parts: 6,
            max_frames: 32,
            cap: Cap::Dpc,
            lambda_vis: 1.0,
            lambda_geo: 1.0,
            geo_unit_m: 1.0,
            geo_unit_deg: 45.0,
        };
        match self {
            Preset::Paper => paper,
            Preset::Reference => Params {
                split_m: Some(6.0),
                max_parts: 5,
                cap: Cap::Truncate,
                ..paper
            },
            Preset::ReferenceRxr => Params {
                split_m: None,
                small_forward_m: 0.75,
                max_parts: 5,
                cap: Cap::Truncate,
                ..paper
            },
        }
    }
}

impl From<crate::preset::Preset> for Preset {
    fn from(p: crate::preset::Preset) -> Self {
        match p {
            crate::preset::Preset::Paper => Preset::Paper,
            crate::preset::Preset::Reference => Preset::Reference,
        }
    }
}

/// The EDTC stage: fills `events`, `keyframes` and `edtc` from a record's actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compress {
    /// The preset the parameters started from (written into the record).
    pub preset: Preset,
    /// The parameters.
    pub params: Params,
}

impl Compress {
    /// The preset's own parameters.
    pub fn new(preset: Preset) -> Compress {
        Compress {
            preset,
            params: preset.params(),
        }
    }
}

impl Stage for Compress {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        compress_record(record, self.preset, &self.params, cx.workdir)
    }
}

/// What to do when more than `max_frames` frames remain after levels 1–2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Cap {
    /// Dynamic priority-based compression (paper).
    Dpc,
    /// Keep the first `max_frames` frames and drop the rest (authors' code).
    Truncate,
}

/// EDTC parameters. Distances in metres, angles in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Params {
    /// Split a forward run longer than this in two; `None` never splits.
    pub split_m: Option<f64>,
    /// A forward run of at most this distance is a small step.
    pub small_forward_m: f64,
    /// A turn run of at most this angle is a small step.
    pub small_turn_deg: f64,
    /// Most segments in one combo event.
    pub max_parts: usize,
    /// Most frames kept, counting the start frame.
    pub max_frames: usize,
    /// How the frame cap is enforced.
    pub cap: Cap,
    /// DPC weight of the visual change.
    pub lambda_vis: f64,
    /// DPC weight of the geometric change.
    pub lambda_geo: f64,
    /// Distance that counts as one unit of geometric change.
    pub geo_unit_m: f64,
    /// Rotation that counts as one unit of geometric change.
    pub geo_unit_deg: f64,
}

impl Params {
    /// Checks that the parameters make sense.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Parameter(m));
        if self.max_frames < 2 {
            return bad(format!(
                "max frames must be at least 2 (start and end), got {}",
                self.max_frames
            ));
        }
        if self.max_parts < 1 {
            return bad("max combo parts must be at least 1".into());
        }
        if let Some(s) = self.split_m {
            if !(s.is_finite() && s > 0.0) {
                return bad(format!("split distance must be positive, got {s}"));
            }
        }
        for (name, v) in [
            ("small forward distance", self.small_forward_m),
            ("small turn angle", self.small_turn_deg),
            ("lambda-vis", self.lambda_vis),
            ("lambda-geo", self.lambda_geo),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a non-negative number, got {v}"));
            }
        }
        for (name, v) in [
            ("geo unit metres", self.geo_unit_m),
            ("geo unit degrees", self.geo_unit_deg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be positive, got {v}"));
            }
        }
        Ok(())
    }
}

/// A run of identical non-stop actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// Forward, left or right.
    pub kind: EventKind,
    /// Number of actions.
    pub count: u32,
    /// Index of the first action.
    pub start_step: usize,
    /// Index of the last action.
    pub end_step: usize,
}

/// The result of compressing one trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Compression {
    /// The events, in order.
    pub events: Vec<Event>,
    /// The start frame, then one keyframe per event.
    pub keyframes: Vec<Keyframe>,
    /// How they were obtained.
    pub info: EdtcInfo,
}

/// Level 1a: run-length segments up to the first stop.
pub fn segments(actions: &[Action]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, &a) in actions.iter().enumerate() {
        let kind = match a {
            Action::Stop => break,
            Action::Forward => EventKind::Forward,
            Action::Left => EventKind::Left,
            Action::Right => EventKind::Right,
        };
        match out.last_mut() {
            Some(s) if s.kind == kind => {
                s.count += 1;
                s.end_step = i;
            }
            _ => out.push(Segment {
                kind,
                count: 1,
                start_step: i,
                end_step: i,
            }),
        }
    }
    out
}

/// Level 1b: splits each forward segment longer than `split_m` once, into `floor(n/2)` steps and
/// the remainder.
pub fn split_long(segments: &[Segment], space: ActionSpace, split_m: Option<f64>) -> Vec<Segment> {
    let Some(limit) = split_m else {
        return segments.to_vec();
    };
    let mut out = Vec::with_capacity(segments.len());
    for &s in segments {
        if s.kind == EventKind::Forward
            && s.count > 1
            && s.count as f64 * space.forward_m > limit + 1e-6
        {
            let first = s.count / 2;
            let second = s.count - first;
            let cut = s.end_step - second as usize;
            out.push(Segment {
                count: first,
                end_step: cut,
                ..s
            });
            out.push(Segment {
                count: second,
                start_step: cut + 1,
                ..s
            });
        } else {
            out.push(s);
        }
    }
    out
}

fn is_small(s: &Segment, space: ActionSpace, p: &Params) -> bool {
    match s.kind {
        EventKind::Forward => s.count as f64 * space.forward_m <= p.small_forward_m + 1e-9,
        _ => s.count as f64 * space.turn_deg <= p.small_turn_deg + 1e-9,
    }
}

/// Level 2: groups consecutive small segments into combos of at most `max_parts`.
pub fn group_combos(segments: &[Segment], space: ActionSpace, p: &Params) -> Vec<Vec<Segment>> {
    let mut groups: Vec<Vec<Segment>> = Vec::new();
    let mut open = false; // whether the last group is a combo still accepting small segments
    for s in segments {
        if !is_small(s, space, p) {
            groups.push(vec![*s]);
            open = false;
        } else if open && groups.last().is_some_and(|g| g.len() < p.max_parts) {
            if let Some(g) = groups.last_mut() {
                g.push(*s);
            }
        } else {
            groups.push(vec![*s]);
            open = true;
        }
    }
    groups
}

/// Runs all three levels. `feature(k)` gives the appearance feature of frame k (the view after k
/// actions), if any.
pub fn compress(
    actions: &[Action],
    space: ActionSpace,
    preset: &str,
    p: &Params,
    feature: &dyn Fn(usize) -> Option<Vec<f32>>,
) -> Result<Compression> {
    p.validate()?;
    space.validate().map_err(Error::Parameter)?;
    let segs = split_long(&segments(actions), space, p.split_m);
    let mut groups = group_combos(&segs, space, p);
    let before = groups.len();
    let (mut merged, mut truncated, mut dpc_terms) = (0, 0, None);
    match p.cap {
        Cap::Truncate => {
            let keep = groups.len().min(p.max_frames - 1);
            truncated = groups.len() - keep;
            groups.truncate(keep);
        }
        Cap::Dpc => {
            let visual = p.lambda_vis > 0.0 && boundary_features(&groups, feature);
            dpc_terms = Some(
                if visual {
                    "visual+geometry"
                } else {
                    "geometry"
                }
                .to_string(),
            );
            let vis = if visual { Some(feature) } else { None };
            merged = dpc(&mut groups, space, p, vis);
        }
    }
    let events: Vec<Event> = groups.iter().map(|g| make_event(g, space)).collect();
    let mut keyframes = vec![Keyframe::new(0, None)];
    keyframes.extend(
        events
            .iter()
            .enumerate()
            .map(|(i, e)| Keyframe::new(e.end_step + 1, Some(i))),
    );
    let params = serde_json::to_value(p).unwrap_or_default();
    let info = EdtcInfo {
        preset: preset.to_string(),
        params,
        events_before_cap: before,
        merged,
        truncated,
        dpc_terms,
    };
    Ok(Compression {
        events,
        keyframes,
        info,
    })
}

/// Compresses a record's actions and stores the events, keyframes and `edtc` info in it.
///
/// Appearance features for DPC come from `steps[k].feature`, or else from the image at
/// `steps[k].image` (resolved against `workdir`), and are read only for frames at run boundaries.
/// An image that cannot be read is an error rather than a silent fall-back to geometry.
pub fn compress_record(
    record: &mut Record,
    preset: Preset,
    p: &Params,
    workdir: &Path,
) -> Result<()> {
    let unusable = |message: String| Error::Unusable {
        id: record.id.clone(),
        message,
    };
    if record.steps.is_empty() {
        return Err(unusable(
            "has no actions (`steps` is empty) to compress".into(),
        ));
    }
    let space = record
        .action_space
        .ok_or_else(|| unusable("has actions but no action_space".into()))?;
    space.validate().map_err(&unusable)?;
    let actions = record.actions();
    let mut feats: HashMap<usize, Vec<f32>> = HashMap::new();
    if p.cap == Cap::Dpc && p.lambda_vis > 0.0 {
        for seg in split_long(&segments(&actions), space, p.split_m) {
            for k in [seg.start_step, seg.end_step + 1] {
                let Some(step) = record.steps.get(k) else {
                    continue;
                };
                if feats.contains_key(&k) {
                    continue;
                }
                if let Some(f) = &step.feature {
                    feats.insert(k, f.clone());
                } else if let Some(img) = &step.image {
                    feats.insert(
                        k,
                        features::appearance_of_file(&workdir::resolve(workdir, img))?,
                    );
                }
            }
        }
    }
    let mut c = compress(&actions, space, preset.name(), p, &|k| {
        feats.get(&k).cloned()
    })
    .map_err(|e| unusable(e.to_string()))?;
    let height = |k: usize| record.steps.get(k).and_then(|s| s.pose).map(|p| p.t[1]);
    for e in &mut c.events {
        e.rise_m = height(e.start_step)
            .zip(height(e.end_step + 1))
            .map(|(a, b)| b - a);
    }
    record.events = Some(c.events);
    record.keyframes = Some(c.keyframes);
    record.edtc = Some(c.info);
    Ok(())
}

fn start_frame(g: &[Segment]) -> usize {
    g[0].start_step
}

fn end_frame(g: &[Segment]) -> usize {
    g[g.len() - 1].end_step + 1
}

fn boundary_features(groups: &[Vec<Segment>], feature: &dyn Fn(usize) -> Option<Vec<f32>>) -> bool {
    !groups.is_empty()
        && groups
            .iter()
            .all(|g| feature(start_frame(g)).is_some() && feature(end_frame(g)).is_some())
}

/// Level 3 by priority; returns the number of boundaries removed.
fn dpc(
    groups: &mut Vec<Vec<Segment>>,
    space: ActionSpace,
    p: &Params,
    feature: Option<&dyn Fn(usize) -> Option<Vec<f32>>>,
) -> usize {
    let priority = |g: &[Segment]| -> f64 {
        let (dist, rot) = motion(g, space);
        let geo = dist / p.geo_unit_m + wrap_degrees(rot).abs() / p.geo_unit_deg;
        let vis = match feature {
            Some(f) => match (f(start_frame(g)), f(end_frame(g))) {
                (Some(a), Some(b)) => 1.0 - cosine(&a, &b),
                _ => 0.0,
            },
            None => 0.0,
        };
        p.lambda_geo * geo + p.lambda_vis * vis
    };
    let mut scores: Vec<f64> = groups.iter().map(|g| priority(g)).collect();
    let mut removed = 0;
    while groups.len() + 1 > p.max_frames {
        // The last group's end is the final frame, which is always kept.
        let mut best = 0;
        for i in 1..groups.len() - 1 {
            if scores[i] < scores[best] {
                best = i;
            }
        }
        let g = groups.remove(best);
        scores.remove(best);
        groups[best].splice(0..0, g);
        scores[best] = priority(&groups[best]);
        removed += 1;
    }
    removed
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() {
        return 0.0;
    }
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (*x as f64, *y as f64);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa == 0.0 || bb == 0.0 {
        // A featureless (uniform) view: identical if both are, otherwise unrelated.
        return if aa == bb { 1.0 } else { 0.0 };
    }
    (ab / (aa.sqrt() * bb.sqrt())).clamp(-1.0, 1.0)
}

/// Distance walked and signed net rotation (degrees) of a group of segments.
fn motion(g: &[Segment], space: ActionSpace) -> (f64, f64) {
    let mut dist = 0.0;
    let mut rot = 0.0;
    for s in g {
        match s.kind {
            EventKind::Forward => dist += s.count as f64 * space.forward_m,
            EventKind::Left => rot += s.count as f64 * space.turn_deg,
            EventKind::Right => rot -= s.count as f64 * space.turn_deg,
            EventKind::Combo => {}
        }
    }
    (dist, rot)
}

fn make_event(g: &[Segment], space: ActionSpace) -> Event {
    let mut parts: Vec<Part> = Vec::new();
    for s in g {
        match parts.last_mut() {
            Some(last) if last.kind == s.kind => last.count += s.count,
            _ => parts.push(Part {
                kind: s.kind,
                count: s.count,
            }),
        }
    }
    let (forward_m, turn_deg) = motion(g, space);
    let text = parts
        .iter()
        .map(|pt| part_text(pt, space))
        .collect::<Vec<_>>()
        .join(" / ");
    let (kind, count, parts) = if parts.len() == 1 {
        (parts[0].kind, parts[0].count, None)
    } else {
        (EventKind::Combo, parts.len() as u32, Some(parts))
    };
    Event {
        kind,
        count,
        start_step: start_frame(g),
        end_step: end_frame(g) - 1,
        forward_m,
        turn_deg,
        text,
        rise_m: None,
        parts,
    }
}

/// The reference snippet for one run: `go forward for 1.5m`, `turn left for 90 degrees`.
pub fn part_text(p: &Part, space: ActionSpace) -> String {
    match p.kind {
        EventKind::Forward => format!(
            "go forward for {}m",
            format_number(p.count as f64 * space.forward_m)
        ),
        EventKind::Left => format!(
            "turn left for {} degrees",
            format_number(p.count as f64 * space.turn_deg)
        ),
        EventKind::Right => format!(
            "turn right for {} degrees",
            format_number(p.count as f64 * space.turn_deg)
        ),
        EventKind::Combo => String::new(),
    }
}

/// Rounds to 2 decimals and strips trailing zeros: 2.0 → `2`, 1.50 → `1.5`, 0.75 → `0.75`.
pub fn format_number(x: f64) -> String {
    let s = format!("{:.2}", (x * 100.0).round() / 100.0);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const F: Action = Action::Forward;
    const L: Action = Action::Left;
    const R: Action = Action::Right;
    const S: Action = Action::Stop;

    fn run(parts: &[(Action, usize)]) -> Vec<Action> {
        let mut v: Vec<Action> = parts
            .iter()
            .flat_map(|&(a, n)| std::iter::repeat_n(a, n))
            .collect();
        v.push(S);
        v
    }

    fn no_features(_: usize) -> Option<Vec<f32>> {
        None
    }

    fn compress_with(actions: &[Action], space: ActionSpace, p: &Params) -> Compression {
        compress(actions, space, "test", p, &no_features).unwrap()
    }

    fn texts(c: &Compression) -> Vec<&str> {
        c.events.iter().map(|e| e.text.as_str()).collect()
    }

    #[test]
    fn run_length_segments_end_at_the_first_stop() {
        let segs = segments(&[F, F, L, L, L, F, S, F, F]);
        assert_eq!(segs.len(), 3);
        assert_eq!(
            (
                segs[1].kind,
                segs[1].count,
                segs[1].start_step,
                segs[1].end_step
            ),
            (EventKind::Left, 3, 2, 4)
        );
        assert!(segments(&[S, F]).is_empty());
        assert!(segments(&[]).is_empty());
    }

    #[test]
    fn split_threshold_differs_between_presets() {
        let space = ActionSpace::PAPER;
        let paper = Preset::Paper.params();
        let reference = Preset::Reference.params();
        // 16 steps = 4.0 m: not above the paper's threshold; 17 steps is.
        assert_eq!(
            texts(&compress_with(&run(&[(F, 16)]), space, &paper)),
            ["go forward for 4m"]
        );
        assert_eq!(
            texts(&compress_with(&run(&[(F, 17)]), space, &paper)),
            ["go forward for 2m", "go forward for 2.25m"]
        );
        // The reference preset splits only above 6 m (24 steps), into floor(n/2) and the rest.
        assert_eq!(
            texts(&compress_with(&run(&[(F, 24)]), space, &reference)),
            ["go forward for 6m"]
        );
        let c = compress_with(&run(&[(F, 25)]), space, &reference);
        assert_eq!(texts(&c), ["go forward for 3m", "go forward for 3.25m"]);
        assert_eq!(
            (
                c.events[0].end_step,
                c.events[1].start_step,
                c.events[1].end_step
            ),
            (11, 12, 24)
        );
        // Only one split, even for very long runs.
        assert_eq!(
            compress_with(&run(&[(F, 80)]), space, &reference)
                .events
                .len(),
            2
        );
        assert_eq!(
            compress_with(&run(&[(F, 80)]), space, &Preset::ReferenceRxr.params())
                .events
                .len(),
            1
        );
    }

    #[test]
    fn small_steps_group_into_combos_capped_by_max_parts() {
        let space = ActionSpace::PAPER;
        // Seven alternating small segments: F1 L1 F2 R1 F1 L1 F2.
        let acts = run(&[(F, 1), (L, 1), (F, 2), (R, 1), (F, 1), (L, 1), (F, 2)]);
        let reference = compress_with(&acts, space, &Preset::Reference.params());
        let parts = |c: &Compression| c.events.iter().map(|e| e.runs().len()).collect::<Vec<_>>();
        assert_eq!(parts(&reference), [5, 2]);
        assert_eq!(reference.events[0].kind, EventKind::Combo);
        assert_eq!(
            reference.events[0].text,
            "go forward for 0.25m / turn left for 30 degrees / go forward for 0.5m / turn right for 30 degrees / go forward for 0.25m"
        );
        let paper = compress_with(&acts, space, &Preset::Paper.params());
        assert_eq!(parts(&paper), [6, 1]);
        // A group of one is a plain event.
        assert_eq!(paper.events[1].kind, EventKind::Forward);
    }

    #[test]
    fn a_large_segment_interrupts_a_combo() {
        let space = ActionSpace::PAPER;
        let acts = run(&[(F, 1), (L, 1), (F, 8), (R, 1), (F, 2)]);
        let c = compress_with(&acts, space, &Preset::Paper.params());
        assert_eq!(
            texts(&c),
            [
                "go forward for 0.25m / turn left for 30 degrees",
                "go forward for 2m",
                "turn right for 30 degrees / go forward for 0.5m"
            ]
        );
        // Keyframes: the start, then the frame after each event's last action.
        assert_eq!(
            c.keyframes.iter().map(|k| k.step).collect::<Vec<_>>(),
            [0, 2, 10, 13]
        );
        assert_eq!(c.keyframes[2].event, Some(1));
    }

    #[test]
    fn small_thresholds_depend_on_the_turn_step() {
        // With 15° steps, two turn steps (30°) are still small; three are not.
        let space = ActionSpace::R2R_CE;
        let p = Preset::Reference.params();
        let c = compress_with(&run(&[(L, 2), (F, 1)]), space, &p);
        assert_eq!(
            texts(&c),
            ["turn left for 30 degrees / go forward for 0.25m"]
        );
        let c = compress_with(&run(&[(L, 3), (F, 1)]), space, &p);
        assert_eq!(
            texts(&c),
            ["turn left for 45 degrees", "go forward for 0.25m"]
        );
        // RxR's reference counts 0.75 m as small; R2R's does not.
        let acts = run(&[(F, 3), (R, 1)]);
        assert_eq!(compress_with(&acts, ActionSpace::PAPER, &p).events.len(), 2);
        assert_eq!(
            compress_with(&acts, ActionSpace::PAPER, &Preset::ReferenceRxr.params())
                .events
                .len(),
            1
        );
    }

    fn many_events(n: usize) -> Vec<Action> {
        // Alternate large turns and walks of varying length so every segment is its own event.
        let mut parts = Vec::new();
        for i in 0..n {
            if i % 2 == 0 {
                parts.push((if i % 4 == 0 { L } else { R }, 3 + i % 3));
            } else {
                parts.push((F, 3 + (i * 7) % 11));
            }
        }
        run(&parts)
    }

    #[test]
    fn truncation_keeps_the_first_frames() {
        let acts = many_events(50);
        let c = compress_with(&acts, ActionSpace::PAPER, &Preset::Reference.params());
        assert_eq!(c.keyframes.len(), 32);
        assert_eq!(c.events.len(), 31);
        assert_eq!(
            (c.info.events_before_cap, c.info.truncated, c.info.merged),
            (50, 19, 0)
        );
        let full = compress_with(
            &acts,
            ActionSpace::PAPER,
            &Params {
                max_frames: 1000,
                ..Preset::Reference.params()
            },
        );
        assert_eq!(c.events[..], full.events[..31]);
    }

    #[test]
    fn dpc_keeps_first_and_last_frames_and_respects_max_frames() {
        let acts = many_events(50);
        let last_step = acts.len() - 1; // the stop
        for max_frames in [2, 3, 10, 32] {
            let p = Params {
                max_frames,
                ..Preset::Paper.params()
            };
            let c = compress_with(&acts, ActionSpace::PAPER, &p);
            assert_eq!(c.keyframes.len(), max_frames);
            assert_eq!(c.keyframes[0].step, 0);
            assert_eq!(c.keyframes.last().unwrap().step, last_step);
            assert_eq!(c.info.merged, 50 + 1 - max_frames);
            assert_eq!(c.info.dpc_terms.as_deref(), Some("geometry"));
        }
        // Under the cap nothing is merged.
        let c = compress_with(
            &many_events(10),
            ActionSpace::PAPER,
            &Preset::Paper.params(),
        );
        assert_eq!((c.events.len(), c.info.merged), (10, 0));
    }

    #[test]
    fn dpc_removes_the_least_significant_boundary_first() {
        // Six events: L120, F0.75, R90, F2.5, F2.5 (a 5 m walk split at 4 m), L180. Two of the
        // seven frames must go: first the 0.75 m walk (merged into the turn after it), then the
        // first half of the split walk, whose halves join up again.
        let acts = run(&[(L, 4), (F, 3), (R, 3), (F, 20), (L, 6)]);
        let p = Params {
            max_frames: 5,
            ..Preset::Paper.params()
        };
        let c = compress_with(&acts, ActionSpace::PAPER, &p);
        assert_eq!((c.info.events_before_cap, c.info.merged), (6, 2));
        assert_eq!(
            texts(&c),
            [
                "turn left for 120 degrees",
                "go forward for 0.75m / turn right for 90 degrees",
                "go forward for 5m",
                "turn left for 180 degrees"
            ]
        );
        assert_eq!(c.events[1].kind, EventKind::Combo);
    }

    #[test]
    fn dpc_uses_visual_change_when_every_boundary_has_a_feature() {
        // Five events with frames 0, 4, 7, 11, 14, 18. The views at frames 4 and 7 are nearly the
        // same, so with vision the 90° turn between them is the least significant boundary;
        // geometry alone would drop the first 1 m walk instead.
        let acts = run(&[(F, 4), (L, 3), (F, 4), (R, 3), (F, 4)]);
        let feature = |k: usize| -> Option<Vec<f32>> {
            match k {
                0 => Some(vec![1.0, 0.0, 0.0]),
                4 => Some(vec![0.0, 1.0, 0.0]),
                7 => Some(vec![0.0, 1.0, 0.05]),
                11 => Some(vec![0.0, 0.0, 1.0]),
                14 => Some(vec![1.0, 1.0, 0.0]),
                18 => Some(vec![1.0, 0.0, 1.0]),
                _ => None,
            }
        };
        let p = Params {
            max_frames: 5,
            ..Preset::Paper.params()
        };
        let geo = compress(&acts, ActionSpace::PAPER, "t", &p, &no_features).unwrap();
        assert_eq!(geo.info.dpc_terms.as_deref(), Some("geometry"));
        assert_eq!(
            geo.events[0].text,
            "go forward for 1m / turn left for 90 degrees"
        );
        let vis_only = Params {
            lambda_geo: 0.0,
            ..p
        };
        let vis = compress(&acts, ActionSpace::PAPER, "t", &vis_only, &feature).unwrap();
        assert_eq!(vis.info.dpc_terms.as_deref(), Some("visual+geometry"));
        assert_eq!(vis.events[0].text, "go forward for 1m");
        assert_eq!(
            vis.events[1].text,
            "turn left for 90 degrees / go forward for 1m"
        );
        // One missing feature and the visual term is not used at all.
        let partial = |k: usize| if k == 11 { None } else { feature(k) };
        let c = compress(&acts, ActionSpace::PAPER, "t", &p, &partial).unwrap();
        assert_eq!(c.info.dpc_terms.as_deref(), Some("geometry"));
    }

    #[test]
    fn merged_runs_of_the_same_action_are_joined() {
        // A 5 m walk is split at 4 m; a 3-frame cap removes the boundary between the halves.
        let p = Params {
            max_frames: 3,
            ..Preset::Paper.params()
        };
        let c = compress_with(&run(&[(F, 20), (L, 3)]), ActionSpace::PAPER, &p);
        assert_eq!(texts(&c), ["go forward for 5m", "turn left for 90 degrees"]);
        assert_eq!(c.events[0].kind, EventKind::Forward);
    }

    fn record_with_poses(actions: &[Action], heights: &[f64]) -> Record {
        let mut r = Record::new("r");
        r.action_space = Some(ActionSpace::PAPER);
        r.steps = actions
            .iter()
            .zip(heights)
            .map(|(a, h)| crate::record::Step {
                pose: Some(crate::geometry::Pose::from_yaw([0.0, *h, 0.0], 0.0)),
                ..crate::record::Step::new(*a)
            })
            .collect();
        r
    }

    #[test]
    fn compress_record_measures_the_height_change_of_each_event() {
        let paper = |r: &mut Record| {
            compress_record(r, Preset::Paper, &Preset::Paper.params(), Path::new(".")).unwrap()
        };
        // Climb 3 m over a 4 m walk, then turn.
        let acts = run(&[(F, 16), (L, 3)]);
        let heights: Vec<f64> = (0..acts.len())
            .map(|i| (i.min(16) as f64) * 3.0 / 16.0)
            .collect();
        let mut r = record_with_poses(&acts, &heights);
        paper(&mut r);
        let events = r.events.as_ref().unwrap();
        assert!((events[0].rise_m.unwrap() - 3.0).abs() < 1e-9);
        assert_eq!(events[1].rise_m, Some(0.0));
        assert_eq!(r.keyframes.as_ref().unwrap().len(), 3);
        // Without poses there is no height.
        r.steps.iter_mut().for_each(|s| s.pose = None);
        paper(&mut r);
        assert_eq!(r.events.unwrap()[0].rise_m, None);
    }

    #[test]
    fn compress_record_reads_step_images_for_the_visual_term() {
        let dir = tempfile::tempdir().unwrap();
        let acts = run(&[(F, 4), (L, 3), (F, 4)]);
        let mut r = record_with_poses(&acts, &vec![0.0; acts.len()]);
        for (k, s) in r.steps.iter_mut().enumerate() {
            let name = format!("f{k}.png");
            let img = image::RgbImage::from_fn(32, 24, |x, y| {
                image::Rgb([(x * 8 + k as u32 * 20) as u8, (y * 10) as u8, 7])
            });
            img.save(dir.path().join(&name)).unwrap();
            s.image = Some(name);
        }
        let p = Params {
            max_frames: 3,
            ..Preset::Paper.params()
        };
        compress_record(&mut r, Preset::Paper, &p, dir.path()).unwrap();
        assert_eq!(
            r.edtc.as_ref().unwrap().dpc_terms.as_deref(),
            Some("visual+geometry")
        );
        // A missing image is an error naming it, not a silent fall-back.
        std::fs::remove_file(dir.path().join("f4.png")).unwrap();
        let e = compress_record(&mut r, Preset::Paper, &p, dir.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("f4.png"), "{e}");
        // Without the visual term the images are not read at all.
        let geo = Params {
            lambda_vis: 0.0,
            ..p
        };
        compress_record(&mut r, Preset::Paper, &geo, dir.path()).unwrap();
        assert_eq!(r.edtc.unwrap().dpc_terms.as_deref(), Some("geometry"));
    }

    #[test]
    fn number_formatting_matches_the_reference() {
        assert_eq!(format_number(2.0), "2");
        assert_eq!(format_number(1.5), "1.5");
        assert_eq!(format_number(0.75), "0.75");
        assert_eq!(format_number(90.0), "90");
        assert_eq!(format_number(0.30000000000000004), "0.3");
        assert_eq!(format_number(0.0), "0");
    }

    #[test]
    fn any_turn_step_size_works() {
        let space = ActionSpace {
            forward_m: 0.3,
            turn_deg: 10.0,
        };
        let c = compress_with(&run(&[(R, 9), (F, 5)]), space, &Preset::Paper.params());
        assert_eq!(
            texts(&c),
            ["turn right for 90 degrees", "go forward for 1.5m"]
        );
    }

    #[test]
    fn empty_and_stop_only_trajectories_have_just_the_start_frame() {
        for acts in [vec![], vec![S]] {
            let c = compress_with(&acts, ActionSpace::PAPER, &Preset::Paper.params());
            assert!(c.events.is_empty());
            assert_eq!(c.keyframes.len(), 1);
        }
    }

    #[test]
    fn invalid_parameters_are_refused() {
        let acts = run(&[(F, 1)]);
        let bad = Params {
            max_frames: 1,
            ..Preset::Paper.params()
        };
        assert!(compress(&acts, ActionSpace::PAPER, "t", &bad, &no_features).is_err());
        let bad = Params {
            split_m: Some(-1.0),
            ..Preset::Paper.params()
        };
        assert!(compress(&acts, ActionSpace::PAPER, "t", &bad, &no_features).is_err());
    }

    fn action() -> impl Strategy<Value = Action> {
        prop_oneof![3 => Just(F), 1 => Just(L), 1 => Just(R)]
    }

    fn totals(actions: &[Action], space: ActionSpace) -> (f64, f64) {
        let n = actions
            .iter()
            .position(|a| *a == S)
            .unwrap_or(actions.len());
        let a = &actions[..n];
        let fwd = a.iter().filter(|x| **x == F).count() as f64 * space.forward_m;
        let rot = a.iter().map(|x| space.rotation_deg(*x)).sum();
        (fwd, rot)
    }

    fn event_totals(c: &Compression) -> (f64, f64) {
        (
            c.events.iter().map(|e| e.forward_m).sum(),
            c.events.iter().map(|e| e.turn_deg).sum(),
        )
    }

    proptest! {
        #[test]
        fn edtc_is_lossless(
            acts in proptest::collection::vec(action(), 0..600),
            turn in prop_oneof![Just(15.0), Just(30.0), Just(45.0)],
            max_frames in 2usize..40,
            preset in prop_oneof![Just(Preset::Paper), Just(Preset::Reference), Just(Preset::ReferenceRxr)],
        ) {
            let space = ActionSpace { forward_m: 0.25, turn_deg: turn };
            let p = Params { max_frames, ..preset.params() };
            let c = compress_with(&acts, space, &p);
            prop_assert!(c.keyframes.len() <= max_frames);
            prop_assert_eq!(c.keyframes.len(), c.events.len() + 1);
            // Events tile the actions without gaps.
            for w in c.events.windows(2) {
                prop_assert_eq!(w[0].end_step + 1, w[1].start_step);
            }
            // Per event, the snippet's runs add up to the event's motion.
            for e in &c.events {
                let runs = e.runs();
                let n: u32 = runs.iter().map(|r| r.count).sum();
                prop_assert_eq!(n as usize, e.end_step - e.start_step + 1);
            }
            let (fwd, rot) = totals(&acts, space);
            let (efwd, erot) = event_totals(&c);
            if c.info.truncated == 0 {
                prop_assert!((fwd - efwd).abs() < 1e-6, "forward {} vs {}", fwd, efwd);
                prop_assert!((rot - erot).abs() < 1e-6, "rotation {} vs {}", rot, erot);
            } else {
                // Truncation keeps a prefix of the uncapped events.
                let full = compress_with(&acts, space, &Params { max_frames: usize::MAX, ..p });
                prop_assert_eq!(&c.events[..], &full.events[..c.events.len()]);
            }
            if p.cap == Cap::Dpc {
                prop_assert_eq!(c.info.truncated, 0);
            }
        }
    }
}

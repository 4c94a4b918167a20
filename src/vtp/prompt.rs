//! Which cues a keyframe gets (the authors' rules, reference §2.6):
//!
//! - the event that starts at the keyframe decides: a pure rotation gets the rotation arrow
//!   labelled with its net angle (nothing when it nets to zero); any other event gets the path
//!   ribbon over its own steps and the next event's (up to three events ahead when that much is
//!   all out of view); when none of that route is visible, the arrow if the event turns, else a
//!   short stub;
//! - the last keyframe starts no event and gets no ribbon;
//! - the endpoint marker is added on the four keyframes before the last, when the goal is in
//!   view and not hidden by more than 0.35 m behind the nearest surface around it.

use super::draw::Cue;
use super::project::{depth_at, project};
use super::ribbon::{Preset, centreline};
use crate::geometry::{Camera, Pose};
use crate::record::{EventKind, Record};

/// The most events of look-ahead the ribbon takes to find a visible route.
const MAX_AHEAD: usize = 3;

/// The goal may be this far behind the surface the depth map sees around it, metres.
const GOAL_SLACK_M: f64 = 0.35;

/// One keyframe's view.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Intrinsics of the image.
    pub camera: &'a Camera,
    /// The camera's world pose.
    pub pose: Pose,
    /// Depth in metres, row-major, the image's size (0: unknown).
    pub depth: Option<&'a [f32]>,
}

/// Where the floor is relative to the record's step poses: this far below them (a camera's
/// height for camera poses; 0 for agent poses, which stand on the floor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorBelow(pub f64);

fn floor_point(pose: &Pose, below: FloorBelow) -> [f64; 3] {
    [pose.t[0], pose.t[1] - below.0, pose.t[2]]
}

/// The cues of keyframe `k` of `record` (which has steps with poses, events and keyframes).
pub fn cues(record: &Record, k: usize, view: &View, below: FloorBelow, preset: Preset) -> Vec<Cue> {
    let (Some(events), Some(keyframes)) = (&record.events, &record.keyframes) else {
        return Vec::new();
    };
    let n = keyframes.len();
    let mut out = Vec::new();
    let starting = keyframes[k].event.map_or(0, |e| e + 1);
    if k + 1 < n
        && let Some(event) = events.get(starting)
    {
        let turns_only = event
            .runs()
            .iter()
            .all(|p| matches!(p.kind, EventKind::Left | EventKind::Right));
        let degrees = event.turn_deg.round() as i64;
        let arrow = (degrees != 0).then_some(Cue::Arrow {
            left: degrees > 0,
            degrees: degrees.unsigned_abs() as u32,
        });
        if turns_only {
            out.extend(arrow);
        } else {
            // One event of look-ahead, as the authors draw; more when that part of the route is
            // all below the view, as in a landscape video whose floor starts metres ahead.
            let line = (1..=MAX_AHEAD).find_map(|ahead| {
                let route = route(record, starting, ahead, below);
                centreline(view.camera, &view.pose, view.depth, &route, preset)
            });
            out.push(match line {
                Some(line) => Cue::Ribbon(line),
                None => arrow.unwrap_or(Cue::Stub),
            });
        }
    }
    let near_end = k + 5 >= n && k + 1 < n;
    if near_end && let Some(at) = goal_in_view(record, view, below) {
        out.push(Cue::Marker(at));
    }
    out
}

/// The floor points of event `e` and the `ahead` events after it, from under the camera at the
/// event's start; points that did not move (turns) are left out.
fn route(record: &Record, e: usize, ahead: usize, below: FloorBelow) -> Vec<[f64; 3]> {
    let events = record.events.as_deref().unwrap_or_default();
    let steps = &record.steps;
    let last = events[(e + ahead).min(events.len() - 1)].end_step;
    let mut points: Vec<[f64; 3]> = Vec::new();
    for step in &steps[events[e].start_step..=(last + 1).min(steps.len() - 1)] {
        let Some(pose) = &step.pose else { continue };
        let p = floor_point(pose, below);
        let moved = points.last().is_none_or(|q| {
            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2) > 1e-8
        });
        if moved {
            points.push(p);
        }
    }
    points
}

/// The goal's pixel if it is in view and not hidden: the record's goal, else where its steps
/// end.
fn goal_in_view(record: &Record, view: &View, below: FloorBelow) -> Option<[f64; 2]> {
    let goal = match &record.goal {
        Some(g) => g.position,
        None => floor_point(record.steps.last()?.pose.as_ref()?, below),
    };
    let p = project(view.camera, &view.pose, goal)?;
    let c = view.camera;
    if !(p[0] >= 0.0 && p[1] >= 0.0 && p[0] < c.width as f64 && p[1] < c.height as f64) {
        return None;
    }
    if let Some(depth) = view.depth {
        // The nearest surface around the goal: the farthest valid depth in a 5×5 window, so
        // that the goal on the floor is not hidden by the floor itself.
        let mut far = None::<f64>;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (u, v) = (p[0] + dx as f64, p[1] + dy as f64);
                if let Some(d) = depth_at(c, depth, u, v) {
                    far = Some(far.map_or(d, |f: f64| f.max(d)));
                }
            }
        }
        if !far.is_some_and(|f| p[2] <= f + GOAL_SLACK_M) {
            return None;
        }
    }
    Some([p[0], p[1]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::{Action, ActionSpace};
    use crate::edtc::{Preset as Edtc, compress_record};
    use crate::record::Step;

    /// A record walked by dead reckoning from the origin (camera poses 1.25 m up).
    fn record(actions: &[Action]) -> Record {
        let space = ActionSpace::PAPER;
        let mut r = Record::new("t");
        r.action_space = Some(space);
        let (mut x, mut z, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
        for &a in actions.iter().chain([&Action::Stop]) {
            let mut s = Step::new(a);
            s.pose = Some(Pose::from_yaw([x, 1.25, z], yaw));
            r.steps.push(s);
            match a {
                Action::Forward => {
                    x -= space.forward_m * yaw.sin();
                    z -= space.forward_m * yaw.cos();
                }
                Action::Left => yaw += space.turn_deg.to_radians(),
                Action::Right => yaw -= space.turn_deg.to_radians(),
                Action::Stop => {}
            }
        }
        compress_record(
            &mut r,
            Edtc::Paper,
            &Edtc::Paper.params(),
            std::path::Path::new("."),
        )
        .unwrap();
        r
    }

    fn view_at<'a>(r: &Record, k: usize, camera: &'a Camera) -> View<'a> {
        let step = r.keyframes.as_ref().unwrap()[k].step;
        View {
            camera,
            pose: r.steps[step].pose.unwrap(),
            depth: None,
        }
    }

    #[test]
    fn forward_gets_a_ribbon_a_turn_an_arrow_and_the_end_a_marker() {
        use Action::*;
        let mut walk = vec![Forward; 8];
        walk.extend([Left, Left, Left, Forward, Forward, Forward]);
        let r = record(&walk);
        let camera = Camera::from_hfov(256, 384, 90.0).unwrap();
        let kfs = r.keyframes.as_ref().unwrap();
        let below = FloorBelow(1.25);
        let all: Vec<Vec<Cue>> = (0..kfs.len())
            .map(|k| cues(&r, k, &view_at(&r, k, &camera), below, Preset::Reference))
            .collect();
        assert!(
            matches!(all[0].first(), Some(Cue::Ribbon(_))),
            "{:?}",
            all[0]
        );
        let arrow = all
            .iter()
            .flatten()
            .find(|c| matches!(c, Cue::Arrow { .. }));
        assert_eq!(
            arrow,
            Some(&Cue::Arrow {
                left: true,
                degrees: 90
            })
        );
        // The last keyframe gets nothing; the goal is seen from the start of the last leg.
        assert!(all[kfs.len() - 1].is_empty());
        let markers = all
            .iter()
            .filter(|c| c.iter().any(|x| matches!(x, Cue::Marker(_))))
            .count();
        assert!(markers >= 1, "{all:?}");
    }

    #[test]
    fn a_goal_behind_a_wall_gets_no_marker() {
        use Action::*;
        let r = record(&[Forward, Forward, Forward, Forward, Forward, Forward]);
        let camera = Camera::from_hfov(256, 384, 90.0).unwrap();
        let k = 0;
        let mut view = view_at(&r, k, &camera);
        let r = Record {
            keyframes: Some(r.keyframes.clone().unwrap()[..2].to_vec()),
            ..r
        };
        assert!(goal_in_view(&r, &view, FloorBelow(1.25)).is_some());
        let wall = vec![0.5f32; (camera.width * camera.height) as usize];
        view.depth = Some(&wall);
        assert!(goal_in_view(&r, &view, FloorBelow(1.25)).is_none());
    }
}

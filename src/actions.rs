//! Discrete navigation actions and their step sizes.
//!
//! The ids are VLN-CE's (0 stop, 1 forward, 2 turn left, 3 turn right). A trajectory's step sizes
//! live in its [`ActionSpace`]: VLN-CE R2R turns by 15°, RxR-CE and the VTInstructor paper by 30°.
//! [`requantise_turns`] converts between turn steps without letting rounding error accumulate.

use serde::{Deserialize, Serialize};

use crate::geometry::{Pose, forward_xz};

/// One atomic action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum Action {
    /// End of the trajectory.
    Stop,
    /// Move forward by one forward step.
    Forward,
    /// Rotate left (counter-clockwise seen from above) by one turn step.
    Left,
    /// Rotate right by one turn step.
    Right,
}

impl TryFrom<u8> for Action {
    type Error = String;
    fn try_from(v: u8) -> Result<Self, String> {
        match v {
            0 => Ok(Action::Stop),
            1 => Ok(Action::Forward),
            2 => Ok(Action::Left),
            3 => Ok(Action::Right),
            _ => Err(format!(
                "unknown action id {v} (expected 0 stop, 1 forward, 2 left, 3 right)"
            )),
        }
    }
}

impl From<Action> for u8 {
    fn from(a: Action) -> u8 {
        match a {
            Action::Stop => 0,
            Action::Forward => 1,
            Action::Left => 2,
            Action::Right => 3,
        }
    }
}

impl Action {
    /// Whether this is a turn step.
    pub fn is_turn(self) -> bool {
        matches!(self, Action::Left | Action::Right)
    }
}

/// The physical size of one forward step and one turn step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace {
    /// Metres per forward step.
    pub forward_m: f64,
    /// Degrees per turn step.
    pub turn_deg: f64,
}

impl ActionSpace {
    /// VLN-CE's R2R-CE action space: 0.25 m, 15°.
    pub const R2R_CE: ActionSpace = ActionSpace {
        forward_m: 0.25,
        turn_deg: 15.0,
    };
    /// The VTInstructor paper's (and RxR-CE's) action space: 0.25 m, 30°.
    pub const PAPER: ActionSpace = ActionSpace {
        forward_m: 0.25,
        turn_deg: 30.0,
    };

    /// Checks that both step sizes are positive and finite.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.forward_m) || !ok(self.turn_deg) {
            return Err(format!(
                "action space needs positive step sizes (forward_m {}, turn_deg {})",
                self.forward_m, self.turn_deg
            ));
        }
        Ok(())
    }

    /// The signed rotation of one action in degrees (left positive).
    pub fn rotation_deg(&self, a: Action) -> f64 {
        match a {
            Action::Left => self.turn_deg,
            Action::Right => -self.turn_deg,
            _ => 0.0,
        }
    }
}

/// Replays `actions` from `start` by dead reckoning and returns the pose *before* each action.
pub fn dead_reckon(start: Pose, actions: &[Action], space: ActionSpace) -> Vec<Pose> {
    let mut t = start.t;
    let mut yaw = start.yaw();
    let mut poses = Vec::with_capacity(actions.len());
    for &a in actions {
        poses.push(Pose::from_yaw(t, yaw));
        match a {
            Action::Forward => {
                let f = forward_xz(yaw);
                t = [
                    t[0] + space.forward_m * f[0],
                    t[1],
                    t[2] + space.forward_m * f[1],
                ];
            }
            Action::Left | Action::Right => yaw += space.rotation_deg(a).to_radians(),
            Action::Stop => {}
        }
    }
    poses
}

/// Quantises a camera path into actions: turns whenever the heading is more than half a turn
/// step from the actions' heading, forward steps whenever the position is more than half a step
/// ahead of the actions' position along that heading, and a final stop. Returns each action with
/// the index of the pose at which it was emitted.
///
/// The actions' heading and position are integrated from the emitted actions themselves, so
/// rounding never accumulates: after every pose the heading is within half a turn step of the
/// path's, and the position within half a forward step along that heading. Motion the action
/// space cannot express is dropped: sideways motion (a crab step or a drift) is forgotten as it
/// happens, and walking backwards leaves the actions waiting until the path is ahead of them
/// again; a camera standing still emits nothing. Height is ignored, so stairs count by their
/// floor-plane distance.
pub fn from_poses(poses: &[Pose], space: ActionSpace) -> Vec<(Action, usize)> {
    let mut out = Vec::new();
    let Some(first) = poses.first() else {
        return vec![(Action::Stop, 0)];
    };
    let mut yaw = first.yaw();
    let mut at = [first.t[0], first.t[2]];
    for (k, p) in poses.iter().enumerate() {
        // A failed estimate (not finite, or kilometres away) says nothing about the walk.
        let far = (p.t[0] - at[0]).hypot(p.t[2] - at[1]) > 1000.0;
        if far || !p.t.iter().all(|x| x.is_finite()) || !p.yaw().is_finite() {
            continue;
        }
        loop {
            let e = crate::geometry::wrap_degrees((p.yaw() - yaw).to_degrees());
            if e > space.turn_deg / 2.0 {
                out.push((Action::Left, k));
                yaw += space.turn_deg.to_radians();
            } else if e < -space.turn_deg / 2.0 {
                out.push((Action::Right, k));
                yaw -= space.turn_deg.to_radians();
            } else {
                break;
            }
        }
        let f = forward_xz(yaw);
        while (p.t[0] - at[0]) * f[0] + (p.t[2] - at[1]) * f[1] > space.forward_m / 2.0 {
            out.push((Action::Forward, k));
            at = [
                at[0] + space.forward_m * f[0],
                at[1] + space.forward_m * f[1],
            ];
        }
        // Sideways motion is dropped for good: were it kept, a later turn would project it
        // onto the new heading and emit forward steps the camera never took.
        let side = [-f[1], f[0]];
        let off = (p.t[0] - at[0]) * side[0] + (p.t[2] - at[1]) * side[1];
        at = [at[0] + off * side[0], at[1] + off * side[1]];
    }
    out.push((Action::Stop, poses.len() - 1));
    out
}

/// Re-expresses the turns of a trajectory with a different turn step.
///
/// Each maximal run of consecutive turn steps is converted by its net angle. The angle that a run
/// cannot express in whole new steps is carried over to the next run (error diffusion), so the
/// heading of the converted trajectory never differs from the original by more than half a new
/// step, however many runs there are. When a run's angle plus the carry lies exactly halfway
/// between two whole numbers of steps (e.g. a single 15° turn converted to 30° steps with nothing
/// carried), it is rounded *towards the run's own direction*: the turn is kept as one 30° step and
/// the −15° surplus is carried on. A run whose converted angle is zero disappears, and the forward
/// runs on either side of it join up.
///
/// Forward and stop steps are copied unchanged. Each converted step comes with the index of the
/// original step whose pose (and other per-step data) it keeps: for a turn, the original step at
/// the same relative position within its run.
pub fn requantise_turns(actions: &[Action], from_deg: f64, to_deg: f64) -> Vec<(Action, usize)> {
    let mut out = Vec::with_capacity(actions.len());
    let mut carry = 0.0; // original heading minus converted heading, degrees
    let mut i = 0;
    while i < actions.len() {
        if !actions[i].is_turn() {
            out.push((actions[i], i));
            i += 1;
            continue;
        }
        let start = i;
        while i < actions.len() && actions[i].is_turn() {
            i += 1;
        }
        let run = start..i;
        let net: f64 = actions[run.clone()]
            .iter()
            .map(|&a| {
                if a == Action::Left {
                    from_deg
                } else {
                    -from_deg
                }
            })
            .sum();
        let total = carry + net;
        let n = round_towards(total / to_deg, net.signum());
        carry = total - n as f64 * to_deg;
        let k = n.unsigned_abs() as usize;
        let action = if n > 0 { Action::Left } else { Action::Right };
        for j in 0..k {
            out.push((action, run.start + j * run.len() / k));
        }
    }
    out
}

/// Rounds to the nearest integer, breaking exact ties in the direction of `sign`.
fn round_towards(x: f64, sign: f64) -> i64 {
    let floor = x.floor();
    let frac = x - floor;
    if (frac - 0.5).abs() < 1e-9 {
        if sign > 0.0 {
            floor as i64 + 1
        } else {
            floor as i64
        }
    } else {
        x.round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn steps(ids: &[u8]) -> Vec<Action> {
        ids.iter().map(|&a| Action::try_from(a).unwrap()).collect()
    }

    fn ids(steps: &[(Action, usize)]) -> Vec<u8> {
        steps.iter().map(|&(a, _)| a.into()).collect()
    }

    #[test]
    fn even_runs_halve_and_odd_runs_carry() {
        // 4×15° left = 2×30° left.
        assert_eq!(
            ids(&requantise_turns(&steps(&[2, 2, 2, 2, 1, 0]), 15.0, 30.0)),
            [2, 2, 1, 0]
        );
        // A lone 15° left: tie, kept as a 30° left; the −15° surplus cancels the next lone left.
        assert_eq!(
            ids(&requantise_turns(&steps(&[2, 1, 2, 1, 0]), 15.0, 30.0)),
            [2, 1, 1, 0]
        );
        // 3×15° right = 45°: tie broken towards the right, 2 steps, carrying +15°; that carry
        // absorbs the lone right (whose forward runs join up), and the final lone left is kept.
        assert_eq!(
            ids(&requantise_turns(
                &steps(&[3, 3, 3, 1, 3, 1, 2, 0]),
                15.0,
                30.0
            )),
            [3, 3, 1, 1, 2, 0]
        );
    }

    #[test]
    fn converting_to_finer_steps_is_exact() {
        assert_eq!(
            ids(&requantise_turns(&steps(&[2, 1, 3, 3, 0]), 30.0, 15.0)),
            [2, 2, 1, 3, 3, 3, 3, 0]
        );
    }

    #[test]
    fn a_replayed_path_quantises_back_to_its_actions() {
        let space = ActionSpace::PAPER;
        let ids = [1, 1, 1, 2, 2, 1, 1, 3, 1, 1, 1, 1, 3, 3, 3, 1, 1, 2, 1];
        let actions: Vec<Action> = ids.iter().map(|&a| Action::try_from(a).unwrap()).collect();
        let start = Pose::from_yaw([1.0, 0.0, 2.0], 0.7);
        // Poses along the way, ten per action, as a video would give.
        let mut poses = Vec::new();
        let at = dead_reckon(start, &actions, space);
        for (i, a) in actions.iter().enumerate() {
            for k in 0..10 {
                let f = k as f64 / 10.0;
                let p = at[i];
                poses.push(match a {
                    Action::Forward => {
                        let d = forward_xz(p.yaw());
                        Pose::from_yaw(
                            [p.t[0] + f * 0.25 * d[0], 0.0, p.t[2] + f * 0.25 * d[1]],
                            p.yaw(),
                        )
                    }
                    _ => Pose::from_yaw(p.t, p.yaw() + f * space.rotation_deg(*a).to_radians()),
                });
            }
        }
        let end = dead_reckon(
            start,
            &[actions.clone(), vec![Action::Stop]].concat(),
            space,
        );
        poses.push(*end.last().unwrap());
        let got: Vec<Action> = from_poses(&poses, space)
            .into_iter()
            .map(|(a, _)| a)
            .collect();
        let mut want = actions.clone();
        want.push(Action::Stop);
        assert_eq!(got, want);
    }

    #[test]
    fn sideways_backwards_and_still_motion_emit_nothing() {
        let space = ActionSpace::PAPER;
        let p = |x: f64, z: f64| Pose::from_yaw([x, 0.0, z], 0.0);
        // Facing −z: x is sideways, +z is backwards.
        let poses = [
            p(0.0, 0.0),
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(1.0, 1.0),
            p(1.0, 0.0),
            p(1.0, -0.6),
        ];
        let got: Vec<Action> = from_poses(&poses, space)
            .into_iter()
            .map(|(a, _)| a)
            .collect();
        assert_eq!(got, [Action::Forward, Action::Forward, Action::Stop]);
        // A sideways drift, then a quarter turn to the right towards it: no step forward.
        let turn_right = |x: f64| Pose::from_yaw([x, 0.0, 0.0], -90f64.to_radians());
        let poses = [p(0.0, 0.0), p(0.4, 0.0), turn_right(0.4)];
        let got: Vec<Action> = from_poses(&poses, space)
            .into_iter()
            .map(|(a, _)| a)
            .collect();
        assert_eq!(
            got,
            [Action::Right, Action::Right, Action::Right, Action::Stop]
        );
        // A slow turn from 0° to 100.5° in 1° frames: three left turns, emitted as it passes
        // 15°, 45° and 75°.
        let turn: Vec<Pose> = (0..=100)
            .map(|d| {
                let deg = if d == 0 { 0.0 } else { d as f64 + 0.5 };
                Pose::from_yaw([0.0; 3], deg.to_radians())
            })
            .collect();
        let got = from_poses(&turn, space);
        assert_eq!(
            got.iter().map(|x| x.1).collect::<Vec<_>>(),
            [15, 45, 75, 100]
        );
        assert!(got[..3].iter().all(|x| x.0 == Action::Left));
        // Failed estimates are passed over.
        let poses = [p(0.0, 0.0), p(f64::NAN, 0.0), p(0.0, -1e9), p(0.0, -0.3)];
        let got: Vec<Action> = from_poses(&poses, space)
            .into_iter()
            .map(|(a, _)| a)
            .collect();
        assert_eq!(got, [Action::Forward, Action::Stop]);
    }

    #[test]
    fn action_ids_are_validated() {
        assert!(Action::try_from(4).is_err());
        let a: Action = serde_json::from_str("3").unwrap();
        assert_eq!(a, Action::Right);
        assert!(serde_json::from_str::<Action>("7").is_err());
    }

    proptest! {
        #[test]
        fn heading_error_stays_within_half_a_step(ids in proptest::collection::vec(1u8..4, 0..120)) {
            let original = steps(&ids);
            let converted: Vec<Action> =
                requantise_turns(&original, 15.0, 30.0).into_iter().map(|(a, _)| a).collect();
            // Compare headings at every forward step: they must agree within 15°.
            let headings = |s: &[Action], step: f64| {
                let mut h = 0.0;
                let mut at_forward = Vec::new();
                for x in s {
                    match x {
                        Action::Left => h += step,
                        Action::Right => h -= step,
                        Action::Forward => at_forward.push(h),
                        Action::Stop => {}
                    }
                }
                (at_forward, h)
            };
            let (a, ha) = headings(&original, 15.0);
            let (b, hb) = headings(&converted, 30.0);
            prop_assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x - y).abs() <= 15.0 + 1e-9);
            }
            prop_assert!((ha - hb).abs() <= 15.0 + 1e-9);
        }
    }
}

//! Walks through a floor plan: an action sequence that visits every room in order, and the
//! continuous camera motion that carries it out on video.

use super::layout::Layout;
use crate::actions::{Action, ActionSpace, dead_reckon};
use crate::geometry::{Pose, forward_xz, yaw_towards};
use crate::rng::Rng;

/// How the camera carries out actions in time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Walking speed, metres per second.
    pub speed_mps: f64,
    /// Turning speed, degrees per second.
    pub turn_dps: f64,
    /// Still time before the first action, seconds.
    pub lead_s: f64,
    /// Still time at the stop, seconds.
    pub stop_s: f64,
}

impl Default for Motion {
    fn default() -> Self {
        Motion {
            speed_mps: 0.6,
            turn_dps: 60.0,
            lead_s: 0.5,
            stop_s: 1.0,
        }
    }
}

/// The camera at one video frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePose {
    /// Presentation time, seconds.
    pub t: f64,
    /// The agent's pose on the floor (y = 0); the camera is `height` above it.
    pub pose: Pose,
    /// The action being carried out (its index), or the last one once all are done.
    pub step: usize,
}

/// A start pose and actions (ending with a stop) that tour `plan` room by room, staying at least
/// `margin` metres from walls and furniture. The agent wanders to a random point in each room,
/// lines up with the door along the wall, and walks through it; turns are whole steps.
pub fn plan_route(
    plan: &Layout,
    rng: &mut Rng,
    space: ActionSpace,
    margin: f64,
) -> Option<(Pose, Vec<Action>)> {
    for _ in 0..50 {
        if let Some(route) = try_route(plan, rng, space)
            && route_is_clear(plan, &route, space, margin)
        {
            return Some(route);
        }
    }
    None
}

/// Where a route passes: the position before each action, and the final one.
pub fn route_points(start: Pose, actions: &[Action], space: ActionSpace) -> Vec<[f64; 2]> {
    dead_reckon(start, actions, space)
        .iter()
        .map(|p| [p.t[0], p.t[2]])
        .collect()
}

fn route_is_clear(
    plan: &Layout,
    (start, actions): &(Pose, Vec<Action>),
    space: ActionSpace,
    margin: f64,
) -> bool {
    let points = route_points(*start, actions, space);
    // Between two positions too, at a tenth of a step.
    points.windows(2).all(|w| {
        (0..=10).all(|k| {
            let f = k as f64 / 10.0;
            let p = [
                w[0][0] + f * (w[1][0] - w[0][0]),
                w[0][1] + f * (w[1][1] - w[0][1]),
            ];
            plan.walkable(p, margin)
        })
    })
}

struct Walker {
    space: ActionSpace,
    pos: [f64; 2],
    /// Heading in whole turn steps.
    heading: i64,
    actions: Vec<Action>,
}

impl Walker {
    fn yaw(&self) -> f64 {
        (self.heading as f64 * self.space.turn_deg).to_radians()
    }

    /// Turns to the whole-step heading nearest to `yaw`, the shorter way round.
    fn face(&mut self, yaw: f64) {
        let steps_per_turn = (360.0 / self.space.turn_deg).round() as i64;
        let want = (yaw.to_degrees() / self.space.turn_deg).round() as i64;
        let mut diff = (want - self.heading).rem_euclid(steps_per_turn);
        if diff > steps_per_turn / 2 {
            diff -= steps_per_turn;
        }
        let a = if diff > 0 {
            Action::Left
        } else {
            Action::Right
        };
        for _ in 0..diff.abs() {
            self.actions.push(a);
        }
        self.heading += diff;
    }

    /// Walks whole steps towards `target` along the current heading, as far as it is ahead.
    fn walk(&mut self, distance: f64) {
        let n = (distance / self.space.forward_m).round().max(0.0) as usize;
        let f = forward_xz(self.yaw());
        for _ in 0..n {
            self.actions.push(Action::Forward);
            self.pos = [
                self.pos[0] + self.space.forward_m * f[0],
                self.pos[1] + self.space.forward_m * f[1],
            ];
        }
    }

    fn go_to(&mut self, target: [f64; 2]) {
        let d = ((target[0] - self.pos[0]).powi(2) + (target[1] - self.pos[1]).powi(2)).sqrt();
        if d < self.space.forward_m / 2.0 {
            return;
        }
        self.face(yaw_towards(
            [self.pos[0], 0.0, self.pos[1]],
            [target[0], 0.0, target[1]],
        ));
        // The heading is rounded to a whole step: walk the distance's projection on it.
        let f = forward_xz(self.yaw());
        let along = (target[0] - self.pos[0]) * f[0] + (target[1] - self.pos[1]) * f[1];
        self.walk(along);
    }

    /// Moves along one axis only (a heading that whole steps reach exactly when the step
    /// divides 90°), to `value` on that axis.
    fn go_along(&mut self, axis: usize, value: f64) {
        let mut target = self.pos;
        target[axis] = value;
        self.go_to(target);
    }
}

fn try_route(plan: &Layout, rng: &mut Rng, space: ActionSpace) -> Option<(Pose, Vec<Action>)> {
    let first = plan.rooms.first()?;
    let inside = |room: &super::layout::Room, rng: &mut Rng| {
        [
            rng.range(room.min[0] + 1.0, room.max[0] - 1.0),
            rng.range(room.min[1] + 1.0, room.max[1] - 1.0),
        ]
    };
    let start = inside(first, rng);
    let steps_per_turn = (360.0 / space.turn_deg).round() as usize;
    let mut w = Walker {
        space,
        pos: start,
        heading: rng.below(steps_per_turn) as i64,
        actions: Vec::new(),
    };
    let start_pose = Pose::from_yaw([start[0], 0.0, start[1]], w.yaw());
    for (i, door) in plan.doors.iter().enumerate() {
        if rng.chance(0.6) {
            let p = inside(&plan.rooms[i], rng);
            w.go_to(p);
        }
        let other = 1 - door.axis;
        // Line up with the door, 0.8 m before it, then walk through to 0.8 m past it.
        w.go_along(door.axis, door.center[door.axis] - door.sign * 0.8);
        w.go_along(other, door.center[other]);
        w.go_along(door.axis, door.center[door.axis] + door.sign * 0.8);
    }
    let last = plan.rooms.last()?;
    let end = inside(last, rng);
    w.go_to(end);
    w.actions.push(Action::Stop);
    Some((start_pose, w.actions))
}

/// The pose of the camera at each video frame while `actions` are carried out from `start`,
/// at `fps` frames per second.
pub fn animate(
    start: Pose,
    actions: &[Action],
    space: ActionSpace,
    motion: Motion,
    fps: f64,
) -> Vec<FramePose> {
    let poses = dead_reckon(start, actions, space);
    // Each action's time span.
    let mut spans = Vec::with_capacity(actions.len());
    let mut t = motion.lead_s;
    for a in actions {
        let d = match a {
            Action::Forward => space.forward_m / motion.speed_mps,
            Action::Left | Action::Right => space.turn_deg / motion.turn_dps,
            Action::Stop => motion.stop_s,
        };
        spans.push((t, t + d));
        t += d;
    }
    let total = t;
    let frames = (total * fps).floor() as usize + 1;
    let mut out = Vec::with_capacity(frames);
    let mut step = 0;
    for k in 0..frames {
        let t = k as f64 / fps;
        while step + 1 < spans.len() && t >= spans[step].1 {
            step += 1;
        }
        let Some(&(t0, t1)) = spans.get(step) else {
            break;
        };
        let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let from = poses[step];
        let pose = match actions[step] {
            Action::Forward => {
                let d = forward_xz(from.yaw());
                let s = f * space.forward_m;
                Pose::from_yaw(
                    [from.t[0] + s * d[0], 0.0, from.t[2] + s * d[1]],
                    from.yaw(),
                )
            }
            Action::Left | Action::Right => {
                let turn = space.rotation_deg(actions[step]).to_radians();
                Pose::from_yaw(from.t, from.yaw() + f * turn)
            }
            Action::Stop => from,
        };
        out.push(FramePose { t, pose, step });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_visit_every_room_and_keep_clear_of_walls() {
        for seed in 0..20 {
            let mut rng = Rng::new(seed);
            let mut plan = Layout::random(&mut rng, 4);
            let (start, actions) =
                plan_route(&plan, &mut rng, ActionSpace::PAPER, 0.3).expect("a route");
            assert_eq!(actions.last(), Some(&Action::Stop));
            let points = route_points(start, &actions, ActionSpace::PAPER);
            for room in &plan.rooms {
                assert!(points.iter().any(|&p| room.contains(p, 0.0)), "seed {seed}");
            }
            plan.furnish(&mut rng, 3, &points, 0.5);
            assert!(points.iter().all(|&p| plan.walkable(p, 0.3)), "seed {seed}");
        }
    }

    #[test]
    fn animation_follows_the_actions_in_time() {
        let space = ActionSpace::PAPER;
        let actions = [Action::Forward, Action::Left, Action::Forward, Action::Stop];
        let motion = Motion::default();
        let frames = animate(Pose::from_yaw([0.0; 3], 0.0), &actions, space, motion, 30.0);
        let expected = motion.lead_s + 2.0 * 0.25 / 0.6 + 30.0 / 60.0 + motion.stop_s;
        assert!((frames.last().unwrap().t - expected).abs() <= 1.0 / 30.0);
        let end = frames.last().unwrap().pose;
        // Forward 0.25 along −z, left 30°, forward 0.25 along the new heading.
        let f = forward_xz(30f64.to_radians());
        assert!((end.t[0] - 0.25 * f[0]).abs() < 1e-9);
        assert!((end.t[2] - (-0.25 + 0.25 * f[1])).abs() < 1e-9);
        assert!((end.yaw().to_degrees() - 30.0).abs() < 1e-9);
        // Mid-turn, the heading is between.
        let mid = frames
            .iter()
            .find(|f| f.step == 1 && f.t > 0.5 + 0.25 / 0.6 + 0.2)
            .unwrap();
        let yaw = mid.pose.yaw().to_degrees();
        assert!(yaw > 0.0 && yaw < 30.0, "{yaw}");
        assert!(frames.windows(2).all(|w| w[0].step <= w[1].step));
    }
}

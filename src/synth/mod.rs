//! Synthetic room tours with exact ground truth: procedural floor plans, a route through them
//! in whole actions, and rendered video with per-frame pose and depth.
//!
//! They let every later stage be tested against the truth: the recovered pseudo-actions
//! against the actions the tour was made from, estimated depth and poses against the renderer's.

pub mod files;
pub mod footage;
pub mod layout;
pub mod render;
pub mod tour;

pub use files::Synthesize;
pub use footage::Footage;
pub use layout::Layout;
pub use render::{View, render};
pub use tour::{FramePose, Motion, animate, plan_route};

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::actions::{Action, ActionSpace, dead_reckon};
use crate::geometry::{Camera, Pose};
use crate::record::{PoseOf, Record, Source, SourceKind, Step};
use crate::rng::Rng;

/// What tour to make.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    /// Seeds the floor plan, the route and the furniture.
    pub seed: u64,
    /// Rooms (and corridors) in the plan, at least two.
    pub rooms: usize,
    /// The camera.
    pub camera: Camera,
    /// Eye height above the floor, metres.
    pub eye_height: f64,
    /// Video frame rate.
    pub fps: u32,
    /// Step sizes.
    pub space: ActionSpace,
    /// How fast actions are carried out.
    pub motion: Motion,
    /// Actions to carry out instead of a planned route (from the first room's centre, facing −z).
    pub actions: Option<Vec<Action>>,
}

/// A tour ready to render: the plan, the true actions and every frame's pose.
#[derive(Debug, Clone)]
pub struct Tour {
    /// The floor plan.
    pub layout: Layout,
    /// The agent's pose before the first action.
    pub start: Pose,
    /// The true action sequence, ending with a stop.
    pub actions: Vec<Action>,
    /// The pose at every video frame.
    pub frames: Vec<FramePose>,
    /// What was asked for.
    pub spec: Spec,
    /// Shake and movers added to the clean tour (none by default).
    pub footage: Footage,
}

impl Tour {
    /// Plans a tour (or lays out the given actions) for `spec`.
    pub fn new(spec: Spec) -> Result<Tour, String> {
        if spec.rooms < 2 {
            return Err("a tour needs at least two rooms".into());
        }
        spec.space.validate()?;
        if !(spec.motion.speed_mps > 0.0 && spec.motion.turn_dps > 0.0) {
            return Err("walking and turning speeds must be positive".into());
        }
        if !(spec.eye_height > 0.1 && spec.eye_height < 2.4) {
            return Err(format!(
                "eye height {} m is outside 0.1-2.4 m",
                spec.eye_height
            ));
        }
        let mut rng = Rng::new(spec.seed);
        let mut layout = Layout::random(&mut rng, spec.rooms);
        let (start, actions) = match &spec.actions {
            Some(a) => {
                let room = &layout.rooms[0];
                let c = [
                    (room.min[0] + room.max[0]) / 2.0,
                    0.0,
                    (room.min[1] + room.max[1]) / 2.0,
                ];
                let mut a = a.clone();
                if a.last() != Some(&Action::Stop) {
                    a.push(Action::Stop);
                }
                (Pose::from_yaw(c, 0.0), a)
            }
            None => plan_route(&layout, &mut rng, spec.space, 0.35)
                .ok_or_else(|| format!("no route found through the plan of seed {}", spec.seed))?,
        };
        let points = tour::route_points(start, &actions, spec.space);
        layout.furnish(&mut rng, 3, &points, 0.6);
        let frames = animate(start, &actions, spec.space, spec.motion, spec.fps as f64);
        Ok(Tour {
            layout,
            start,
            actions,
            frames,
            spec,
            footage: Footage::default(),
        })
    }

    /// Whether the whole route stays clear of walls and furniture (a planned one always does).
    pub fn is_clear(&self) -> bool {
        tour::route_points(self.start, &self.actions, self.spec.space)
            .iter()
            .all(|&p| self.layout.walkable(p, 0.2))
    }

    /// The camera's world pose at frame `k`: the agent's, raised to eye height (and shaken,
    /// with [`Footage::shake_deg`]).
    pub fn camera_pose(&self, k: usize) -> Pose {
        footage::camera_pose(self, k)
    }

    /// Renders frame `k` (through the camera's lens, if it distorts).
    pub fn render(&self, k: usize) -> View {
        if !self.footage.is_plain() || !self.spec.camera.lens.is_pinhole() {
            return footage::render_frame(self, k);
        }
        render(
            &self.layout,
            &self.spec.camera,
            &self.frames[k].pose,
            self.spec.eye_height,
        )
    }

    /// The agent's pose before each action.
    pub fn step_poses(&self) -> Vec<Pose> {
        dead_reckon(self.start, &self.actions, self.spec.space)
    }

    /// Renders the views from the agent's `pose` as a simulator hands them over: the centre view
    /// and the views turned 90° to the left and to the right (see [`crate::views`]).
    pub fn views_at(&self, pose: &Pose) -> [View; 3] {
        let turned = |deg: f64| Pose::from_yaw(pose.t, pose.yaw() + deg.to_radians());
        [0.0, 90.0, -90.0].map(|deg| {
            render(
                &self.layout,
                &self.spec.camera,
                &turned(deg),
                self.spec.eye_height,
            )
        })
    }

    /// The ground truth to write beside the video.
    pub fn truth(&self, video: &str, depth_dir: Option<&str>) -> Truth {
        Truth {
            vti_synth: 1,
            seed: self.spec.seed,
            video: video.to_string(),
            depth: depth_dir.map(str::to_string),
            fps: self.spec.fps,
            camera: self.spec.camera,
            eye_height: self.spec.eye_height,
            action_space: self.spec.space,
            actions: self.actions.clone(),
            frames: (0..self.frames.len())
                .map(|k| TruthFrame {
                    t: self.frames[k].t,
                    pose: self.camera_pose(k),
                    step: self.frames[k].step,
                })
                .collect(),
        }
    }

    /// The true trajectory as a record: one step per action with the agent's pose before it
    /// and the first video frame of the action.
    pub fn record(&self, id: &str, video: &str) -> Record {
        let poses = self.step_poses();
        let mut r = Record::new(id);
        r.source = Some(Source::new(SourceKind::Synth, Some(Path::new(video))));
        r.camera = Some(self.spec.camera);
        r.camera_height = Some(self.spec.eye_height);
        r.action_space = Some(self.spec.space);
        r.step_poses = Some(PoseOf::Agent);
        r.steps = self
            .actions
            .iter()
            .zip(&poses)
            .enumerate()
            .map(|(i, (&a, &pose))| {
                let mut s = Step::new(a);
                s.pose = Some(pose);
                if let Some(f) = self.frames.iter().position(|f| f.step == i) {
                    s.frame = Some(f as u64);
                    s.t = Some(self.frames[f].t);
                }
                s
            })
            .collect();
        r
    }
}

/// Ground truth of a synthetic tour, per video frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Format version.
    pub vti_synth: u32,
    /// The seed it was made from.
    pub seed: u64,
    /// The video, relative to this file's folder.
    pub video: String,
    /// Folder of per-frame depth images (16-bit PNG, millimetres, named by frame index), if
    /// written, relative to this file's folder.
    pub depth: Option<String>,
    /// Frames per second.
    pub fps: u32,
    /// The camera.
    pub camera: Camera,
    /// Eye height above the floor, metres.
    pub eye_height: f64,
    /// Step sizes.
    pub action_space: ActionSpace,
    /// The true actions.
    pub actions: Vec<Action>,
    /// Every frame.
    pub frames: Vec<TruthFrame>,
}

/// One frame of [`Truth`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthFrame {
    /// Presentation time, seconds.
    pub t: f64,
    /// The camera's world pose.
    pub pose: Pose,
    /// The action under way.
    pub step: usize,
}

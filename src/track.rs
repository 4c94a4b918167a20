//! From a video to a trajectory record: decode, camera pose per frame (visual odometry, with
//! depth when it is available), and pseudo-actions.

use std::path::{Path, PathBuf};

use crate::actions::{ActionSpace, from_poses};
use crate::error::{Error, Result};
use crate::geometry::depth::{DepthModel, Kind};
use crate::geometry::learned::PoseModel;
use crate::geometry::vo::{self, Method, Odometry};
use crate::geometry::{Camera, Pose, camera::DEFAULT_HFOV_DEG};
use crate::record::{Record, Source, Step};
use crate::video::{Reader, Sampling};

/// Where the camera's intrinsics come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Intrinsics {
    /// A horizontal field of view in degrees (square pixels, centred principal point).
    Fov(f64),
    /// `[fx, fy, cx, cy]` in pixels of the video's upright frames at full size.
    Explicit([f64; 4]),
}

impl Default for Intrinsics {
    fn default() -> Self {
        Intrinsics::Fov(DEFAULT_HFOV_DEG)
    }
}

/// Where depth comes from.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Depth {
    /// No depth: distances come from the odometry's priors.
    #[default]
    None,
    /// A folder of 16-bit PNG depth maps in millimetres named by frame index (`000042.png`),
    /// as an RGB-D camera or `vti synth --depth` writes them.
    Folder(PathBuf),
    /// A monocular depth model in ONNX, of the given family (`None`: detected).
    Model(PathBuf, Option<Kind>),
}

/// How to track a video.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Which frames, at what size.
    pub sampling: Sampling,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Depth.
    pub depth: Depth,
    /// Odometry settings.
    pub odometry: vo::Options,
    /// A learned two-frame pose model in ONNX to use instead of the odometry (depth unused).
    pub pose_model: Option<PathBuf>,
    /// Step sizes of the pseudo-actions.
    pub space: ActionSpace,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            sampling: Sampling {
                fps: Some(10.0),
                max_side: Some(640),
            },
            intrinsics: Intrinsics::default(),
            depth: Depth::None,
            odometry: vo::Options::default(),
            pose_model: None,
            space: ActionSpace::PAPER,
        }
    }
}

/// One tracked frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedFrame {
    /// Index among all decoded frames of the video.
    pub index: u64,
    /// Time in seconds.
    pub t: f64,
    /// The camera's world pose.
    pub pose: Pose,
    /// How it was estimated.
    pub method: Method,
}

/// A tracked video.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// The trajectory: camera, action space and one step per pseudo-action.
    pub record: Record,
    /// Every sampled frame.
    pub frames: Vec<TrackedFrame>,
}

fn read_depth(folder: &Path, index: u64, w: u32, h: u32) -> Result<Vec<f32>> {
    crate::geometry::depth::read_millimetres(&folder.join(format!("{index:06}.png")), w, h)
}

/// Tracks `video`, calling `progress(seconds of video done)` after each sampled frame.
pub fn track(
    video: &Path,
    id: &str,
    opts: &Options,
    mut progress: impl FnMut(f64),
) -> Result<Tracked> {
    opts.space.validate().map_err(Error::Parameter)?;
    let mut reader = Reader::open(video, opts.sampling)?;
    let info = reader.info().clone();
    let (w, h) = reader.frame_size();
    let camera = match opts.intrinsics {
        Intrinsics::Fov(f) => Camera::from_hfov(w, h, f),
        Intrinsics::Explicit(k) => Camera::new(info.width, info.height, k).map(|c| c.resized(w, h)),
    }
    .map_err(Error::Parameter)?;
    let mut odometry = Odometry::new(camera, opts.odometry)?;
    let mut learned = match &opts.pose_model {
        Some(path) => Some(PoseModel::open(path, opts.odometry.walking_speed, 0)?),
        None => None,
    };
    let mut model = match (&opts.depth, &learned) {
        (Depth::Model(path, kind), None) => {
            Some(DepthModel::open(path, *kind, opts.odometry.eye_height, 0)?)
        }
        _ => None,
    };
    let mut frames = Vec::new();
    for frame in &mut reader {
        let frame = frame?;
        let (pose, method) = if let Some(pm) = learned.as_mut() {
            (pm.push(&frame.rgb, &camera, frame.t)?, Method::Learned)
        } else {
            let depth = match (&opts.depth, model.as_mut()) {
                (Depth::Folder(dir), _) => Some(read_depth(dir, frame.index, w, h)?),
                (_, Some(m)) => m.predict(&frame.rgb, &camera)?,
                _ => None,
            };
            let est = odometry.push(&frame.rgb, depth.as_deref(), frame.t)?;
            (est.pose, est.method)
        };
        frames.push(TrackedFrame {
            index: frame.index,
            t: frame.t,
            pose,
            method,
        });
        progress(frame.t);
    }
    let poses: Vec<Pose> = frames.iter().map(|f| f.pose).collect();
    let mut record = Record::new(id);
    record.source = Some(Source {
        kind: "video".into(),
        path: Some(video.to_string_lossy().into_owned()),
        ..Source::default()
    });
    record.camera = Some(camera);
    record.camera_height = Some(opts.odometry.eye_height);
    record.action_space = Some(opts.space);
    record.steps = from_poses(&poses, opts.space)
        .into_iter()
        .map(|(action, k)| {
            let f = &frames[k];
            let mut s = Step::new(action);
            s.pose = Some(Pose::from_yaw(f.pose.t, f.pose.yaw()));
            s.frame = Some(f.index);
            s.t = Some(f.t);
            s
        })
        .collect();
    Ok(Tracked { record, frames })
}

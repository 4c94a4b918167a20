//! From a video to a trajectory record: decode, camera pose per frame (visual odometry, with
//! depth when it is available), and pseudo-actions.

use std::path::{Path, PathBuf};

use crate::actions::{ActionSpace, from_poses};
use crate::error::{Error, Result};
use crate::geometry::{Camera, Pose, camera::DEFAULT_HFOV_DEG};
use crate::perception::depth::{DepthModel, Kind};
use crate::perception::learned::PoseModel;
use crate::perception::vo::{self, Method, Odometry};
use crate::record::{PoseOf, Record, Source, SourceKind, Step};
use crate::stage::{Context, Progress, Stage};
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
    /// Such a folder beside each video, named after it (`tour.mp4.depth/`).
    BesideVideo,
    /// A monocular depth model in ONNX, of the given family (`None`: detected).
    Model(PathBuf, Option<Kind>),
}

impl Depth {
    /// The folder of depth maps of `video`, for depth from a folder.
    pub fn folder(&self, video: &Path) -> Option<PathBuf> {
        match self {
            Depth::Folder(dir) => Some(dir.clone()),
            Depth::BesideVideo => Some(crate::workdir::beside(video, ".depth")),
            Depth::None | Depth::Model(..) => None,
        }
    }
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

/// The stage that tracks a video: applied to a video's seed record ([`Record::for_video`]), it
/// fills the camera, the action space and one step per pseudo-action.
pub struct Track {
    /// How.
    pub opts: Options,
    /// Called with every tracked video's record and all its sampled frames (`vti track --poses`).
    #[allow(clippy::type_complexity)]
    pub on_frames: Option<Box<dyn FnMut(&Record, &[TrackedFrame]) -> Result<()>>>,
}

impl Track {
    /// Tracking with `opts`.
    pub fn new(opts: Options) -> Track {
        Track {
            opts,
            on_frames: None,
        }
    }
}

impl Stage for Track {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        let video = record
            .source
            .as_ref()
            .filter(|s| s.kind == SourceKind::Video)
            .and_then(|s| s.path.as_deref())
            .map(PathBuf::from)
            .ok_or_else(|| Error::Unusable {
                id: record.id.clone(),
                message: "is not a video to track (source.kind video with a path)".into(),
            })?;
        let tracked = track(&video, &record.id, &self.opts, cx.progress)?;
        if let Some(f) = self.on_frames.as_mut() {
            f(&tracked.record, &tracked.frames)?;
        }
        *record = tracked.record;
        Ok(())
    }
}

/// Tracks `video` into a record named `id`, reporting progress in tenths of a second of video.
pub fn track(video: &Path, id: &str, opts: &Options, progress: &dyn Progress) -> Result<Tracked> {
    opts.space.validate().map_err(Error::Parameter)?;
    let mut reader = Reader::open(video, opts.sampling)?;
    let info = reader.info().clone();
    progress.start(
        &format!("tracking {id}"),
        (info.duration.unwrap_or(0.0) * 10.0).ceil() as u64,
    );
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
    let depth_folder = opts.depth.folder(video);
    let mut frames = Vec::new();
    for frame in &mut reader {
        let frame = frame?;
        let (pose, method) = if let Some(pm) = learned.as_mut() {
            (pm.push(&frame.rgb, &camera, frame.t)?, Method::Learned)
        } else {
            let depth = match (&depth_folder, model.as_mut()) {
                (Some(dir), _) => Some(crate::workdir::read_depth(
                    &dir.join(format!("{:06}.png", frame.index)),
                    w,
                    h,
                )?),
                (None, Some(m)) => m.predict(&frame.rgb, &camera)?,
                (None, None) => None,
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
        progress.set((frame.t * 10.0) as u64);
    }
    progress.finish();
    let poses: Vec<Pose> = frames.iter().map(|f| f.pose).collect();
    let mut record = Record::new(id);
    record.source = Some(Source::new(SourceKind::Video, Some(video)));
    record.camera = Some(camera);
    record.camera_height = Some(opts.odometry.eye_height);
    record.action_space = Some(opts.space);
    record.step_poses = Some(PoseOf::Camera);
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

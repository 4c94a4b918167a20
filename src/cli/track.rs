//! `vti track`: camera poses and pseudo-actions from videos.

use std::path::PathBuf;

use anyhow::Context;

use crate::actions::ActionSpace;
use crate::geometry::camera::{DEFAULT_HFOV_DEG, parse_intrinsics};
use crate::geometry::depth::Kind;
use crate::geometry::vo;
use crate::io::Output;
use crate::track::{self, Depth, Intrinsics};
use crate::video::Sampling;

pub(super) const HELP: &str = "\
Estimates the camera's path through each video and turns it into the pseudo-actions of the
navigation action space (forward 0.25 m, turn 30 degrees, stop), printing one record per video
with `camera`, `action_space` and one step per action (the frame it was emitted at, its time
and the camera pose there).

Frames are decoded with FFmpeg (any container and codec it reads; rotation metadata honoured;
variable frame rates timed by timestamps) and sampled at --fps, scaled to at most --max-side
pixels. Poses come from classical visual odometry on OpenCV: corner tracking, a pure-rotation
test (panning on the spot), PnP on depth when depth is given (--depth-dir), otherwise the
essential matrix with a prior for distance: the camera is taken to be --eye-height above the
floor it sees, or to walk at --walking-speed when the floor is not in view.

--depth-model runs Metric3D v2, Depth-Anything-V2 (relative: its scale is fitted to the floor
below a camera --eye-height above it) or Depth Anything 3 metric in ONNX on every frame.
--pose-model replaces the odometry with a learned two-frame pose model in ONNX: inputs the
earlier and later frames [1,3,H,W] (ImageNet-normalised RGB), output the later camera's pose in
the earlier camera's OpenCV axes as [1,7] (translation in metres, quaternion x,y,z,w) or
[1,4,4]; the README gives the full contract.

Without --intrinsics the camera is assumed to have a 70 degree horizontal field of view (a
phone's main camera). The first frame is assumed level.

Actions are emitted so that the action path stays within half a turn step of the camera's
heading and half a forward step of its position along that heading; sideways and backward
motion cannot be expressed as actions and are dropped, and standing still emits nothing.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti track tour.mp4 > tour.jsonl
  vti track --fps 15 --intrinsics 525,525,319.5,239.5 rgbd.mkv --depth-dir rgbd.depth
  vti synth --depth t.mp4 > truth.jsonl && vti track --depth-dir t.mp4.depth t.mp4";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Videos to track.
    #[arg(value_name = "VIDEO", required = true)]
    videos: Vec<PathBuf>,
    #[command(flatten)]
    video: VideoArgs,
    /// Also write every sampled frame's pose to this file, one JSON line per frame
    /// ({video, frame, t, pose, method}).
    #[arg(long, value_name = "FILE")]
    poses: Option<PathBuf>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

/// How videos are read and tracked (shared by `track` and `keyframes`).
#[derive(Debug, clap::Args)]
#[command(next_help_heading = "Video input")]
pub(super) struct VideoArgs {
    /// Frames per second to sample (0: every frame).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Longest frame side in pixels after scaling (0: full size).
    #[arg(long, value_name = "PX", default_value_t = 640)]
    max_side: u32,
    /// Horizontal field of view, degrees [default: 70].
    #[arg(long, value_name = "DEG", conflicts_with = "intrinsics")]
    fov: Option<f64>,
    /// Camera intrinsics fx,fy,cx,cy in pixels of the full-size upright video.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    intrinsics: Option<[f64; 4]>,
    /// Folder of 16-bit PNG depth maps in millimetres, named by frame index (000042.png);
    /// `auto`: VIDEO.depth beside each video.
    #[arg(long, value_name = "DIR", conflicts_with = "depth_model")]
    depth_dir: Option<PathBuf>,
    /// A monocular depth model in ONNX (Metric3D v2, Depth-Anything-V2 or Depth Anything 3
    /// metric) run on every sampled frame.
    #[arg(long, value_name = "MODEL.onnx")]
    depth_model: Option<PathBuf>,
    /// Which family --depth-model belongs to [default: from its output names or file name].
    #[arg(long, value_name = "KIND", requires = "depth_model")]
    depth_kind: Option<Kind>,
    /// A learned two-frame pose model in ONNX to use instead of visual odometry (the contract
    /// it must meet is in the documentation of vti::geometry::learned).
    #[arg(long, value_name = "MODEL.onnx", conflicts_with_all = ["depth_dir", "depth_model"])]
    pose_model: Option<PathBuf>,
    /// Without depth: the camera's height above the floor, metres.
    #[arg(long, value_name = "M", default_value_t = 1.5)]
    eye_height: f64,
    /// Without depth and no floor in view: the walking speed, m/s.
    #[arg(long, value_name = "M/S", default_value_t = 0.6)]
    walking_speed: f64,
    /// Degrees per turn step of the pseudo-actions.
    #[arg(long, value_name = "DEG", default_value_t = 30.0)]
    turn_deg: f64,
}

impl VideoArgs {
    /// Tracking options for `video`.
    pub(super) fn options(&self, video: &std::path::Path) -> track::Options {
        let depth = match (&self.depth_dir, &self.depth_model) {
            (Some(d), _) if d.as_os_str() == "auto" => {
                Depth::Folder(super::beside(video, ".depth"))
            }
            (Some(d), _) => Depth::Folder(d.clone()),
            (None, Some(m)) => Depth::Model(m.clone(), self.depth_kind),
            (None, None) => Depth::None,
        };
        track::Options {
            sampling: Sampling {
                fps: (self.fps > 0.0).then_some(self.fps),
                max_side: (self.max_side > 0).then_some(self.max_side),
            },
            intrinsics: match self.intrinsics {
                Some(k) => Intrinsics::Explicit(k),
                None => Intrinsics::Fov(self.fov.unwrap_or(DEFAULT_HFOV_DEG)),
            },
            depth,
            odometry: vo::Options {
                eye_height: self.eye_height,
                walking_speed: self.walking_speed,
                ..vo::Options::default()
            },
            pose_model: self.pose_model.clone(),
            space: ActionSpace {
                forward_m: 0.25,
                turn_deg: self.turn_deg,
            },
        }
    }

    /// Tracks one video into a record named `id`, with a progress bar.
    pub(super) fn track(
        &self,
        video: &std::path::Path,
        id: &str,
    ) -> anyhow::Result<track::Tracked> {
        let opts = self.options(video);
        let duration = crate::video::Reader::open(video, opts.sampling)?
            .info()
            .duration
            .unwrap_or(0.0);
        let bar = crate::progress::bar((duration * 10.0).ceil() as u64, &format!("tracking {id}"));
        let tracked = track::track(video, id, &opts, |t| bar.set_position((t * 10.0) as u64))
            .with_context(|| format!("cannot track {}", video.display()))?;
        bar.finish_and_clear();
        Ok(tracked)
    }
}

/// Record ids for the videos of one run: the file stem, made unique with `-2`, `-3`, … so that
/// `a/tour.mp4 b/tour.mp4` do not share a folder in the work directory.
#[derive(Debug, Default)]
pub(super) struct VideoIds(std::collections::HashSet<String>);

impl VideoIds {
    pub(super) fn next(&mut self, video: &std::path::Path) -> String {
        let stem = video
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "video".into());
        let id = (1..)
            .map(|n| {
                if n == 1 {
                    stem.clone()
                } else {
                    format!("{stem}-{n}")
                }
            })
            .find(|id| !self.0.contains(id))
            .unwrap_or(stem);
        self.0.insert(id.clone());
        id
    }
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let mut out = Output::create(args.output.as_deref())?;
    let mut poses = args
        .poses
        .as_deref()
        .map(|p| Output::create(Some(p)))
        .transpose()?;
    let mut ids = VideoIds::default();
    for video in &args.videos {
        let tracked = args.video.track(video, &ids.next(video))?;
        if let Some(p) = poses.as_mut() {
            for f in &tracked.frames {
                p.line(&serde_json::to_string(&serde_json::json!({
                    "video": tracked.record.id, "frame": f.index, "t": f.t, "pose": f.pose,
                    "method": format!("{:?}", f.method).to_lowercase(),
                }))?)?;
            }
        }
        out.record(&tracked.record)?;
    }
    if let Some(p) = poses {
        p.finish()?;
    }
    out.finish().map_err(Into::into)
}

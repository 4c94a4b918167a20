//! `vti track`: camera poses and pseudo-actions from videos.

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use crate::io::Output;
use crate::stage::Pipeline;
use crate::track::Track;

use super::args::VideoArgs;

pub(super) const HELP: &str = "\
Estimates the camera's path through each video and turns it into the pseudo-actions of the
navigation action space (forward 0.25 m, turn 30 degrees, stop), printing one record per video
with `camera`, `action_space` and one step per action (the frame it was emitted at, its time
and the camera pose there).

Frames are decoded with FFmpeg (any container and codec it reads; rotation metadata honoured;
variable frame rates timed by timestamps) and sampled at --fps, scaled to at most --max-side
pixels. Poses come from classical visual odometry on OpenCV: corner tracking, a pure-rotation
test (panning on the spot), PnP on depth when depth is given (--depth-dir), otherwise the
rotation or the essential matrix, whichever GRIC prefers, with a prior for distance: the camera
is taken to be --eye-height above the level floor it sees, and the walk along that floor that
carries the floor's corners to where they went is measured (a wall ahead is not taken for
floor); when the floor is not in view it walks at the pace the floor measured so far (with fewer
than five measurements, weighed against --walking-speed as though it were two), and only forward.
When most of the image, all over it, stands still, the camera stood still, whatever moves in
front of it (a hand, a box, a person).

Shot cuts (an edited video jumping to another shot: a change of the whole picture and its colours
that no pan explains) split the video by default: each shot is tracked on its own and printed as
its own record, ID#1, ID#2, ... (one shot keeps ID). --cuts ignore tracks across them, --cuts fail
makes such a video an error naming the cut's time. --start and --end track only that stretch of
the video. Every record has `segment`: {index, count, start_t, end_t (seconds of video), cut_before
(a cut right before it), frames, scale: frames by the cue that scaled them: depth (depth maps or a
depth model), floor (the floor below the camera), prior (the walking pace), still (the background
stood still), rotation (a turn on the spot), kept (the first frame, or too little to go on),
learned (--pose-model)}, and with --cuts ignore cuts_ignored (their times).

--depth-model runs Metric3D v2, Depth-Anything-V2 (relative: its scale is fitted to the floor
below a camera --eye-height above it) or Depth Anything 3 metric in ONNX on every frame.
--pose-model replaces the odometry with a learned two-frame pose model in ONNX: inputs the
earlier and later frames [1,3,H,W] (ImageNet-normalised RGB), output the later camera's pose in
the earlier camera's OpenCV axes as [1,7] (translation in metres, quaternion x,y,z,w) or
[1,4,4]; the README gives the full contract.

Without --intrinsics the camera is assumed to have a 70 degree horizontal field of view (--hfov;
a phone's main camera). The first frame is assumed level. A distorting lens is given by
--distortion k1,k2,p1,p2[,k3] (OpenCV's radial-tangential model) or --camera fisheye
--distortion k1,k2,k3,k4 (OpenCV's equidistant model); the tracked corners are undistorted.

Actions are emitted so that the action path stays within half a turn step of the camera's
heading and half a forward step of its position along that heading; sideways and backward
motion cannot be expressed as actions and are dropped, and standing still emits nothing.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti track tour.mp4 > tour.jsonl
  vti track --fps 15 --intrinsics 525,525,319.5,239.5 rgbd.mkv --depth-dir rgbd.depth
  vti synth --depth t.mp4 > truth.jsonl && vti track --depth-dir t.mp4.depth t.mp4
  vti track --cuts fail --start 12.5 --end 40 edited.mp4
  vti track --eye-height 1.25 --hfov 90 walk.mp4
  vti track --intrinsics 517.3,516.5,318.6,255.3 --distortion 0.2624,-0.9531,-0.0054,0.0026,1.1633 fr1.mp4";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Videos to track.
    #[arg(value_name = "VIDEO", required = true)]
    videos: Vec<PathBuf>,
    #[command(flatten)]
    video: VideoArgs,
    /// Also write every sampled frame's pose to this file, one JSON line per frame
    /// ({video, frame, t, pose, method, change}: change is how much the view changed since the
    /// previous sampled frame, the shot-cut detector's score).
    #[arg(long, value_name = "FILE")]
    poses: Option<PathBuf>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let mut track = Track::new(args.video.options()?);
    let poses = match &args.poses {
        Some(p) => Some(Rc::new(RefCell::new(Output::create(Some(p))?))),
        None => None,
    };
    if let Some(out) = &poses {
        let out = Rc::clone(out);
        track.on_frames = Some(Box::new(move |record, frames| {
            let mut out = out.borrow_mut();
            for f in frames {
                out.line(
                    &serde_json::json!({
                        "video": record.id, "frame": f.index, "t": f.t, "pose": f.pose,
                        "method": format!("{:?}", f.method).to_lowercase(), "change": f.change,
                    })
                    .to_string(),
                )?;
            }
            Ok(())
        }));
    }
    let mut pipeline = Pipeline::videos(vec![Box::new(track)]);
    let ran = super::run_pipeline(
        g,
        &g.workdir(),
        &args.videos,
        &mut pipeline,
        args.output.as_deref(),
        &|out, r| out.record(r),
    );
    drop(pipeline);
    if let Some(out) = poses.and_then(|p| Rc::try_unwrap(p).ok()) {
        out.into_inner().finish()?;
    }
    ran
}

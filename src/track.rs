//! From a video to a trajectory record: decode, camera pose per frame (visual odometry, with
//! depth when it is available), and pseudo-actions.

use std::path::{Path, PathBuf};

use crate::actions::{ActionSpace, from_poses};
use crate::error::{Error, Result};
use crate::geometry::lens::Lens;
use crate::geometry::{Camera, Pose, camera::DEFAULT_HFOV_DEG};
use crate::perception::depth::{self, DepthModel, Kind, Scaling};
use crate::perception::learned::PoseModel;
use crate::perception::vo::{self, Method, Odometry};
use crate::record::{PoseOf, Record, Source, SourceKind, Step};
use crate::stage::{Context, Progress, Stage};
use crate::video::{CutDetector, Reader, Sampling};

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
    /// A folder of depth maps named by frame index: 16-bit PNGs in millimetres (`000042.png`),
    /// as an RGB-D camera or `vti synth --depth` writes them, or float `.npy` arrays
    /// (`000042.npy`): metres, or a depth model's raw outputs (see [`Options::folder_kind`]).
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

/// What to do at a shot cut (an edited video jumping from one shot to another).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Cuts {
    /// Each shot is tracked on its own and becomes a record of its own.
    #[default]
    Split,
    /// Cuts are not looked for as boundaries: the video is tracked as one shot (the cuts found
    /// are still listed in the record, `extra.segment.cuts_ignored`).
    Ignore,
    /// A cut is an error naming its time.
    Fail,
}

/// How to track a video.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Which frames, at what size.
    pub sampling: Sampling,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Its lens distortion.
    pub lens: Lens,
    /// Depth.
    pub depth: Depth,
    /// For depth from a folder: the family of depth model whose raw outputs its `.npy` files
    /// are, to be scaled as that model's are (`None`: they are metres).
    pub folder_kind: Option<Kind>,
    /// Odometry settings.
    pub odometry: vo::Options,
    /// A learned two-frame pose model in ONNX to use instead of the odometry (depth unused).
    pub pose_model: Option<PathBuf>,
    /// Step sizes of the pseudo-actions.
    pub space: ActionSpace,
    /// What to do at shot cuts.
    pub cuts: Cuts,
    /// Track from this time on, seconds (`None`: from the first frame).
    pub start: Option<f64>,
    /// Track up to this time, seconds (`None`: to the last frame).
    pub end: Option<f64>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            sampling: Sampling {
                fps: Some(10.0),
                max_side: Some(640),
            },
            intrinsics: Intrinsics::default(),
            lens: Lens::Pinhole,
            depth: Depth::None,
            folder_kind: None,
            odometry: vo::Options::default(),
            pose_model: None,
            space: ActionSpace::PAPER,
            cuts: Cuts::Split,
            start: None,
            end: None,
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
    /// The camera's world pose (the world of its segment: the segment's first camera at the
    /// origin).
    pub pose: Pose,
    /// How it was estimated.
    pub method: Method,
    /// How much the view changed since the previous sampled frame: the cut detector's mean grey
    /// difference (0–255) after the best alignment of the two.
    pub change: f32,
}

/// A tracked video, or one segment (shot) of it.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// The trajectory: camera, action space and one step per pseudo-action.
    pub record: Record,
    /// Every sampled frame.
    pub frames: Vec<TrackedFrame>,
}

/// The stage that tracks a video: applied to a video's seed record ([`Record::for_video`]), it
/// fills the camera, the action space and one step per pseudo-action; a video with shot cuts
/// becomes one record per shot ([`Stage::split`]).
pub struct Track {
    /// How.
    pub opts: Options,
    /// Called with every tracked segment's record and all its sampled frames
    /// (`vti track --poses`).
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
        let mut records = self.split(record.clone(), cx)?;
        if records.len() != 1 {
            return Err(Error::Unusable {
                id: record.id.clone(),
                message: format!(
                    "has {} shots; track it in a pipeline, which gives each its own record",
                    records.len()
                ),
            });
        }
        *record = records.remove(0);
        Ok(())
    }

    fn split(&mut self, record: Record, cx: &Context) -> Result<Vec<Record>> {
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
        let segments = track_segments(&video, &record.id, &self.opts, cx.progress)?;
        let mut out = Vec::with_capacity(segments.len());
        for tracked in segments {
            if let Some(f) = self.on_frames.as_mut() {
                f(&tracked.record, &tracked.frames)?;
            }
            out.push(tracked.record);
        }
        Ok(out)
    }
}

/// Tracks `video` into a record named `id`: the first segment of [`track_segments`] (the whole
/// video when it has no cut).
pub fn track(video: &Path, id: &str, opts: &Options, progress: &dyn Progress) -> Result<Tracked> {
    track_segments(video, id, opts, progress)?
        .into_iter()
        .next()
        .ok_or_else(|| Error::Unusable {
            id: id.into(),
            message: "has no frame to track".into(),
        })
}

/// A segment being tracked.
struct Segment {
    frames: Vec<TrackedFrame>,
    cut_before: bool,
}

/// Tracks `video` between `opts.start` and `opts.end`, one [`Tracked`] per segment: the shots
/// between shot cuts with [`Cuts::Split`], the whole (trimmed) video with [`Cuts::Ignore`] or
/// when there is no cut; with [`Cuts::Fail`] a cut is an error naming its time. A single
/// segment's record is named `id`, several `{id}#1`, `{id}#2`, …; each record carries
/// `extra.segment` (see [`segment_info`]). Each segment is tracked afresh (its first camera at
/// the origin), so no motion is ever measured across a cut. Progress is reported in tenths of a
/// second of video.
pub fn track_segments(
    video: &Path,
    id: &str,
    opts: &Options,
    progress: &dyn Progress,
) -> Result<Vec<Tracked>> {
    opts.space.validate().map_err(Error::Parameter)?;
    let (from, to) = trim_range(opts)?;
    let reader = Reader::open(video, opts.sampling)?;
    let info = reader.info().clone();
    let duration = info.duration.unwrap_or(0.0);
    progress.start(
        &format!("tracking {id}"),
        (to.min(duration) * 10.0).ceil().max(0.0) as u64,
    );
    let (w, h) = reader.frame_size();
    let camera = match opts.intrinsics {
        Intrinsics::Fov(f) => Camera::from_hfov(w, h, f),
        Intrinsics::Explicit(k) => Camera::new(info.width, info.height, k).map(|c| c.resized(w, h)),
    }
    .map_err(Error::Parameter)?
    .with_lens(opts.lens);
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
    let mut scaling = opts.folder_kind.map(|k| Scaling::new(k, opts.odometry.eye_height));
    let mut ignored = Vec::new();
    let mut done: Vec<Segment> = Vec::new();
    let mut current = Segment {
        frames: Vec::new(),
        cut_before: false,
    };
    let before = move |t: f64| t + 1e-9 < from;
    // The shot-cut check, on the decoding thread, sees the frames the tracking does.
    let mut cuts = CutDetector::new();
    let frames = reader.decode_ahead(8, move |frame| {
        (!before(frame.t)).then(|| cuts.push(&frame.rgb, frame.width, frame.height))
    })?;
    for item in frames {
        let (frame, change) = item?;
        let Some(change) = change else {
            continue;
        };
        if frame.t > to + 1e-9 {
            break;
        }
        if change.cut && !current.frames.is_empty() {
            match opts.cuts {
                Cuts::Fail => {
                    progress.finish();
                    return Err(Error::Unusable {
                        id: id.into(),
                        message: format!(
                            "has a shot cut at {:.2} s (--cuts split tracks each shot on its \
                             own, --cuts ignore tracks across it)",
                            frame.t
                        ),
                    });
                }
                Cuts::Ignore => ignored.push(frame.t),
                Cuts::Split => {
                    // A new shot: the odometry and a learned model start again from nothing.
                    done.push(std::mem::replace(
                        &mut current,
                        Segment {
                            frames: Vec::new(),
                            cut_before: true,
                        },
                    ));
                    odometry = Odometry::new(camera, opts.odometry)?;
                    if let Some(pm) = learned.as_mut() {
                        pm.restart();
                    }
                }
            }
        }
        let (pose, method) = if let Some(pm) = learned.as_mut() {
            (pm.push(&frame.rgb, &camera, frame.t)?, Method::Learned)
        } else {
            let depth = match (&depth_folder, model.as_mut()) {
                (Some(dir), _) => folder_depth(dir, frame.index, &camera, scaling.as_mut())?,
                (None, Some(m)) => m.predict(&frame.rgb, &camera)?,
                (None, None) => None,
            };
            let est = odometry.push(&frame.rgb, depth.as_deref(), frame.t)?;
            (est.pose, est.method)
        };
        current.frames.push(TrackedFrame {
            index: frame.index,
            t: frame.t,
            pose,
            method,
            change: change.difference,
        });
        progress.set((frame.t * 10.0) as u64);
    }
    progress.finish();
    done.push(current);
    done.retain(|s| !s.frames.is_empty());
    if done.is_empty() {
        return Err(Error::Unusable {
            id: id.into(),
            message: format!("has no frame between {from} s and {to} s"),
        });
    }
    let count = done.len();
    Ok(done
        .into_iter()
        .enumerate()
        .map(|(k, seg)| {
            let name = match count {
                1 => id.to_string(),
                _ => format!("{id}#{}", k + 1),
            };
            let mut record = segment_record(&name, video, camera, opts, &seg.frames);
            let info = segment_info(k + 1, count, seg.cut_before, &seg.frames, &ignored);
            record.extra.insert("segment".into(), info);
            Tracked {
                record,
                frames: seg.frames,
            }
        })
        .collect())
}

/// The time range to track, checked.
fn trim_range(opts: &Options) -> Result<(f64, f64)> {
    let from = opts.start.unwrap_or(0.0);
    let to = opts.end.unwrap_or(f64::INFINITY);
    if !(from.is_finite() && from >= 0.0) {
        return Err(Error::Parameter(format!(
            "--start must be a time in seconds, 0 or more, not {from}"
        )));
    }
    if to.is_nan() || to <= from {
        return Err(Error::Parameter(format!(
            "--end ({to} s) must come after --start ({from} s)"
        )));
    }
    Ok((from, to))
}

/// The record of one segment's frames: camera, action space and the pseudo-actions.
fn segment_record(
    id: &str,
    video: &Path,
    camera: Camera,
    opts: &Options,
    frames: &[TrackedFrame],
) -> Record {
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
    record
}

/// Frame `index`'s depth, metres, from the folder `dir`: its PNG in millimetres, else its `.npy`
/// (metres, or scaled by `scaling` as a depth model's raw output).
fn folder_depth(dir: &Path, index: u64, camera: &Camera, scaling: Option<&mut Scaling>) -> Result<Option<Vec<f32>>> {
    let png = dir.join(format!("{index:06}.png"));
    let npy = dir.join(format!("{index:06}.npy"));
    if !png.exists() && npy.exists() {
        return Ok(depth::precomputed(&npy, camera, scaling)?);
    }
    Ok(Some(crate::workdir::read_depth(&png, camera.width, camera.height)?))
}

/// The name under which `extra.segment.scale` counts frames estimated by `method`.
pub fn scale_cue(method: Method) -> &'static str {
    match method {
        Method::Pnp => "depth",
        Method::Floor => "floor",
        Method::Speed => "prior",
        Method::Still => "still",
        Method::Rotation | Method::Shift => "rotation",
        Method::Learned => "learned",
        Method::Keyframe | Method::Kept => "kept",
    }
}

/// `extra.segment` of segment `index` (from 1) of `count`:
///
/// - `index`, `count`: which segment of the video this is;
/// - `start_t`, `end_t`: the times of its first and last sampled frames, seconds of video;
/// - `cut_before`: whether a shot cut comes right before it (false for the first);
/// - `frames`: its sampled frames;
/// - `scale`: how many frames got their pose from each cue: `depth` (PnP on depth maps or a
///   depth model: metric), `floor` (the floor plane `eye_height` below the camera: metric),
///   `prior` (the walking-speed prior: a guess), `still` (the background stood still: no
///   motion, whatever moved in front of it), `rotation` (a turn on the spot: no distance to
///   scale), `kept` (the first frame, or too little to go on: the pose was kept), `learned` (a
///   learned pose model);
/// - `cuts_ignored` (only with [`Cuts::Ignore`]): the times of the cuts tracked across.
pub fn segment_info(
    index: usize,
    count: usize,
    cut_before: bool,
    frames: &[TrackedFrame],
    ignored: &[f64],
) -> serde_json::Value {
    let mut scale = serde_json::Map::new();
    for cue in [
        "depth", "floor", "prior", "still", "rotation", "kept", "learned",
    ] {
        let n = frames.iter().filter(|f| scale_cue(f.method) == cue).count();
        scale.insert(cue.into(), n.into());
    }
    let mut info = serde_json::json!({
        "index": index,
        "count": count,
        "start_t": frames.first().map_or(0.0, |f| f.t),
        "end_t": frames.last().map_or(0.0, |f| f.t),
        "cut_before": cut_before,
        "frames": frames.len(),
        "scale": scale,
    });
    if !ignored.is_empty()
        && let Some(m) = info.as_object_mut()
    {
        m.insert("cuts_ignored".into(), ignored.into());
    }
    info
}

//! The tracker of [`super`]: corners, optical flow and pose fits on OpenCV.

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;

use super::{Estimate, Method, Motion, Options, VoError, essential, nearest_rotation, to_pose};
use crate::geometry::Camera;

impl Motion {
    fn inverse(&self) -> Motion {
        let r = self.r.inverse();
        Motion {
            r,
            t: -(r * self.t),
        }
    }
}

/// `m` with its rotation turned level: the same heading (the camera's forward axis on the floor
/// plane, OpenCV's world y being down), no pitch or roll.
fn level(m: &Motion) -> Motion {
    let f = m.r * Vector3::z();
    if f.x.hypot(f.z) < 1e-6 {
        return *m;
    }
    Motion {
        r: Rotation3::from_axis_angle(&Vector3::y_axis(), f.x.atan2(f.z)),
        t: m.t,
    }
}

/// The OpenCV library in use, e.g. `4.6.0`.
pub fn opencv_version() -> String {
    opencv::core::get_version_string().unwrap_or_else(|e| format!("unknown ({e})"))
}

/// Metres walked on the floor after which a new keyframe is taken. The floor's corners near
/// the camera, which carry its scale, slide fast and out of view as it walks; a fresh keyframe
/// every short stretch measures each stretch while they are still many, instead of leaving the
/// end of a long one to the walking-speed prior.
const FLOOR_BASELINE: f64 = 0.3;

/// Frames further apart than this (seconds: sampled at under about 7 fps) whose optical flow
/// loses most tracks are searched again from the whole image's shift. At 10 fps the synthetic
/// tours' turns lose most tracks too, but searching again there helped two of five and cost
/// three a few degrees; at 5 and 2 fps it helped four and five of them.
const FAR_APART_S: f64 = 0.15;

/// The fastest walk, m/s, an estimate may show before it is taken for a bad fit: a brisk walk is
/// 1.4–1.5 m/s, and a lower bound (it was 1.2) cut the floor's lengths of such walks short.
const FASTEST_WALK: f64 = 2.0;

/// The most a camera held or set down to film something in front of it sways (degrees): a
/// background that moved by no more than this, while other corners moved more, is a still
/// camera's.
const STILL_SWAY_DEG: f64 = 2.0;

/// Whether motion `m` (keyframe to current) moved the camera mostly along its view axis: a
/// walk ahead, rather than a hand-held camera's step sideways, up or back.
fn ahead(m: &Motion) -> bool {
    let centre = -(m.r.inverse() * m.t);
    centre.z >= 0.8 * centre.norm()
}

/// The farthest a camera can have walked in `seconds`: [`FASTEST_WALK`] plus 0.15 m of slack.
fn farthest(seconds: f64) -> f64 {
    0.15 + FASTEST_WALK * seconds.max(0.0)
}

struct Keyframe {
    /// Corners where they were found.
    points: Vec<Point2f>,
    /// Their depth (OpenCV z, metres), where known.
    depth: Vec<Option<f64>>,
    /// World from keyframe camera.
    world: Motion,
    /// Time of the keyframe.
    t: f64,
}

/// A keyframe corner still tracked: its index, where it was in the keyframe, where it is now.
type Pair = (usize, Point2f, Point2f);

/// The best pure rotation from the keyframe to the current frame.
struct PureRotation {
    /// The rotation, as a motion without translation.
    motion: Motion,
    /// Its median reprojection error over the tracks, pixels.
    residual: f64,
    /// The residual, pixels, under which a rotation alone explains the tracks.
    tolerance: f64,
    /// Which tracks it explains (to within two pixels).
    inlier: Vec<bool>,
    /// Each track's reprojection error, pixels.
    errors: Vec<f64>,
}

/// What the essential matrix between the keyframe and the current frame gives.
struct Essential {
    /// The matrix, as OpenCV found it.
    e: Mat,
    /// The rotation from the keyframe's camera to the current one.
    r: Rotation3<f64>,
    /// The direction of travel (the translation, up to scale).
    dir: Vector3<f64>,
    /// Which tracks agree with it (RANSAC's and the cheirality check's inliers).
    inlier: Vec<bool>,
}

impl Essential {
    /// The motion, with the translation `scale` times the direction of travel.
    fn scaled(&self, scale: f64) -> Motion {
        Motion {
            r: self.r,
            t: self.dir * scale,
        }
    }
}

/// Visual odometry over a video, one frame at a time.
pub struct Odometry {
    camera: Camera,
    opts: Options,
    k: Mat,
    keyframe: Option<Keyframe>,
    /// The previous frame, its image pyramid, and where each keyframe corner is in it
    /// (`None`: lost).
    previous: Mat,
    previous_pyramid: Vector<Mat>,
    tracks: Vec<Option<Point2f>>,
    /// The previous frame's pose and time.
    last: Motion,
    last_t: f64,
    /// Seconds since the keyframe in which the view changed (for the walking-speed prior).
    moving: f64,
    /// Walking speeds the floor measured lately, m/s: the pace the walking-speed prior takes
    /// once there are a few, instead of the assumed one.
    pace: std::collections::VecDeque<f64>,
    overlay: Overlay,
}

/// What is drawn over the picture and stays put on screen while the camera moves: a channel's
/// logo, subtitles, a timestamp. Its corners stay where they were to the pixel, and a camera
/// that walks or turns behind it was taken for a still one filming a mover. Found per pixel:
/// textured (its neighbours differ) and unchanged over frames in which the view slid as one,
/// as in a turn (see [`Odometry::follow`]). A still camera's background is never taken for one:
/// a mover in front of it moves the tracks in a few places only.
struct Overlay {
    width: usize,
    /// Per pixel, the frames in a row in which it stayed textured and unchanged while the view
    /// slid, and its value when that began (a pixel that drifts slowly is no overlay's).
    still: Vec<u8>,
    anchor: Vec<u8>,
}

/// Grey levels by which a pixel must change to count as changed (compression noise is 2–4).
const CHANGED: u8 = 8;
/// The frames in a row after which a textured pixel that stays put is an overlay's.
const OVERLAY_FRAMES: u8 = 8;

impl Overlay {
    fn new(width: usize, height: usize) -> Overlay {
        Overlay {
            width,
            still: vec![0; width * height],
            anchor: vec![0; width * height],
        }
    }

    /// Takes the next frame `now` after `before` (grey, row by row); `moving`: whether the
    /// camera moved between them.
    fn update(&mut self, before: &[u8], now: &[u8], moving: bool) {
        let w = self.width;
        if before.len() != now.len() || now.len() != self.still.len() || w < 3 {
            return;
        }
        for i in w + 1..now.len() - w - 1 {
            if before[i].abs_diff(now[i]) > CHANGED || self.anchor[i].abs_diff(now[i]) > CHANGED {
                self.still[i] = 0;
                self.anchor[i] = now[i];
            } else if moving {
                let texture =
                    now[i + 1].abs_diff(now[i - 1]) as u16 + now[i + w].abs_diff(now[i - w]) as u16;
                if texture >= 100 {
                    self.still[i] = self.still[i].saturating_add(1);
                }
            }
        }
    }

    /// Whether point `p` lies on or next to (within 8 pixels of) an overlay.
    fn covers(&self, p: Point2f) -> bool {
        let w = self.width as i64;
        let h = (self.still.len() / self.width.max(1)) as i64;
        let (x, y) = (p.x.round() as i64, p.y.round() as i64);
        (y - 8..=y + 8).filter(|v| (0..h).contains(v)).any(|v| {
            (x - 8..=x + 8)
                .filter(|u| (0..w).contains(u))
                .any(|u| self.still[(v * w + u) as usize] >= OVERLAY_FRAMES)
        })
    }
}

/// The optical flow's search window (pixels) and the pyramid levels above the frame.
const LK_WINDOW: i32 = 21;
const LK_LEVELS: i32 = 3;

/// The image pyramid that optical flow tracks corners on. Each frame's is built once and used
/// three times (the flow into it, back from it, and on to the next frame): left to OpenCV, each
/// call rebuilt both pyramids.
fn pyramid(image: &Mat) -> Result<Vector<Mat>, VoError> {
    let mut levels = Vector::<Mat>::new();
    opencv::video::build_optical_flow_pyramid(
        image,
        &mut levels,
        Size::new(LK_WINDOW, LK_WINDOW),
        LK_LEVELS,
        false,
        core::BORDER_REFLECT_101,
        core::BORDER_CONSTANT,
        true,
    )?;
    Ok(levels)
}

fn gray(rgb: &[u8], w: u32, h: u32) -> Result<Mat, VoError> {
    if rgb.len() != 3 * w as usize * h as usize {
        return Err(VoError(format!("a {w}x{h} frame of {} bytes", rgb.len())));
    }
    let mut m =
        Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC1, core::Scalar::all(0.0))?;
    let dst = m.data_bytes_mut()?;
    for (d, p) in dst.iter_mut().zip(rgb.chunks_exact(3)) {
        *d = ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32 + 128) >> 8) as u8;
    }
    Ok(m)
}

/// Unit-depth camera ray (OpenCV frame) through pixel point p.
fn bearing(c: &Camera, p: Point2f) -> Vector3<f64> {
    Vector3::new((p.x as f64 - c.cx) / c.fx, (p.y as f64 - c.cy) / c.fy, 1.0)
}

/// The angle of a rotation in degrees; safe for matrices a rounding error away from orthonormal.
fn turn_deg(r: &Rotation3<f64>) -> f64 {
    ((r.matrix().trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// The length of pixel offset (dx, dy). (`hypot`, which guards against overflow that pixel
/// offsets never reach, is several times slower, and this runs for every track in every fit.)
fn distance(dx: f64, dy: f64) -> f64 {
    (dx * dx + dy * dy).sqrt()
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    Some(v[mid])
}

/// The rotation that best maps bearings `a` onto bearings `b` (Kabsch).
fn fit_rotation(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Rotation3<f64> {
    let mut h = Matrix3::zeros();
    for (x, y) in a.iter().zip(b) {
        h += y.normalize() * x.normalize().transpose();
    }
    nearest_rotation(&h)
}

/// The Sampson distance, in pixels, of each bearing pair `a`, `b` from essential matrix `e`.
fn sampson_errors(c: &Camera, e: &Matrix3<f64>, a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let (x, y) = (x / x.z, y / y.z);
            let (ex, ety) = (e * x, e.transpose() * y);
            let num = y.dot(&ex);
            let den = ex.x.powi(2) + ex.y.powi(2) + ety.x.powi(2) + ety.y.powi(2);
            c.fx * num.abs() / den.sqrt().max(1e-12)
        })
        .collect()
}

/// Torr's geometric robust information criterion of a two-view model: residuals `errors`
/// (pixels) at noise `sigma`, a model of `dim` dimensions (2 for a rotation, which maps points
/// to points; 3 for the essential matrix, which maps them to lines) and `params` degrees of
/// freedom. The lower wins: the essential matrix explains the tracks of a camera that moved
/// better than any rotation does, but it explains a turn's tracks as well as the rotation and
/// pays for its extra dimension, so a turn on the spot stays a rotation however noisy its tracks.
fn gric(errors: &[f64], sigma: f64, dim: f64, params: f64) -> f64 {
    const R: f64 = 4.0; // two views, two image coordinates each
    let n = errors.len() as f64;
    let cap = 2.0 * (R - dim);
    let fit: f64 = errors.iter().map(|e| (e * e / (sigma * sigma)).min(cap)).sum();
    fit + R.ln() * dim * n + (R * n).ln() * params
}

fn mat3(m: &Mat) -> Result<Matrix3<f64>, VoError> {
    let mut out = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            out[(i, j)] = *m.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(out)
}

fn vec3(m: &Mat) -> Result<Vector3<f64>, VoError> {
    Ok(Vector3::new(
        *m.at::<f64>(0)?,
        *m.at::<f64>(1)?,
        *m.at::<f64>(2)?,
    ))
}

impl Odometry {
    /// Odometry for frames from `camera`.
    pub fn new(camera: Camera, opts: Options) -> Result<Odometry, VoError> {
        let k = Mat::from_slice_2d(&[
            [camera.fx, 0.0, camera.cx],
            [0.0, camera.fy, camera.cy],
            [0.0, 0.0, 1.0],
        ])?;
        Ok(Odometry {
            camera,
            opts,
            k,
            keyframe: None,
            previous: Mat::default(),
            previous_pyramid: Vector::new(),
            tracks: Vec::new(),
            last: Motion::identity(),
            last_t: 0.0,
            moving: 0.0,
            pace: std::collections::VecDeque::new(),
            overlay: Overlay::new(camera.width as usize, camera.height as usize),
        })
    }

    /// Takes the next frame (RGB, the camera's size) at time `t` seconds, with its depth map in
    /// metres if there is one (0 or non-finite: unknown).
    pub fn push(&mut self, rgb: &[u8], depth: Option<&[f32]>, t: f64) -> Result<Estimate, VoError> {
        let (w, h) = (self.camera.width, self.camera.height);
        if let Some(d) = depth
            && d.len() != (w * h) as usize
        {
            return Err(VoError(format!(
                "a depth map of {} values for a {w}x{h} frame",
                d.len()
            )));
        }
        let image = gray(rgb, w, h)?;
        let pyramid = pyramid(&image)?;
        if self.keyframe.is_none() {
            self.start_keyframe(&image, pyramid, depth, Motion::identity(), t, false)?;
            self.last_t = t;
            return Ok(self.estimate(Method::Keyframe));
        }
        // Overlays are looked for only while the whole view slides (a turn): a walk ahead
        // leaves the point it heads for in place, as an overlay stays.
        let moving = self.follow(&image, &pyramid, t)?;
        self.overlay
            .update(self.previous.data_bytes()?, image.data_bytes()?, moving);
        let (mut motion, mut method) = self.relative(t)?;
        if method == Method::Floor && motion.t.norm() > 0.05 && self.moving > 0.2 {
            if self.pace.len() == 30 {
                self.pace.pop_front();
            }
            self.pace.push_back(motion.t.norm() / self.moving);
        }
        let kf_world = self
            .keyframe
            .as_ref()
            .map_or(Motion::identity(), |k| k.world);
        // `motion` takes keyframe coordinates to current ones; the camera's pose is the inverse.
        let mut world = kf_world.then(&motion.inverse());
        // Without depth, a rotation is all the tracks show until they have the parallax to show
        // a step as well: it keeps the position reached, rather than undoing a step measured
        // from this keyframe a frame or two before.
        if depth.is_none() && method == Method::Rotation {
            world.t = self.last.t;
            motion = world.inverse().then(&kf_world);
        }
        if method == Method::Kept || !self.plausible(&motion, method, t) {
            // Too few corners, or a degenerate fit (RANSAC on too few or badly spread ones):
            // turn by the whole image's shift if it has one (a plain wall in a turn), keep the
            // position, and start afresh from this frame.
            method = Method::Kept;
            world = self.last;
            if let Some(r) = self.image_turn(&image)? {
                method = Method::Shift;
                world = self.last.then(
                    &Motion {
                        r,
                        t: Vector3::zeros(),
                    }
                    .inverse(),
                );
            }
            motion = world.inverse().then(&kf_world);
        }
        self.last = world;
        self.last_t = t;
        let tracked = self.tracks.iter().flatten().count();
        let shift = self.median_shift();
        let turned = turn_deg(&motion.r);
        let est = Estimate {
            pose: to_pose(&world),
            tracked,
            method,
        };
        if tracked < self.opts.min_tracked
            || matches!(method, Method::Kept | Method::Shift)
            || shift > self.opts.max_shift * w as f64
            || turned > self.opts.max_turn_deg
            || (method == Method::Floor && motion.t.norm() > FLOOR_BASELINE)
        {
            self.start_keyframe(
                &image,
                pyramid,
                depth,
                world,
                t,
                // (A hand-held camera's step sideways or back is no walk: it keeps its tilt.)
                method == Method::Floor || (method == Method::Speed && ahead(&motion)),
            )?;
        } else {
            self.previous = image;
            self.previous_pyramid = pyramid;
        }
        Ok(est)
    }

    /// Whether the pose that keyframe-to-frame motion `m` gives is one a hand-held or walking
    /// camera reaches from the previous frame's pose in the time between them.
    fn plausible(&self, m: &Motion, method: Method, t: f64) -> bool {
        let Some(kf) = &self.keyframe else {
            return true;
        };
        let world = kf.world.then(&m.inverse());
        let step = self.last.inverse().then(&world);
        let dt = (t - self.last_t).max(0.0);
        // Without depth, translation is only measured once the view has shifted enough, so it
        // arrives all at once: bound it by the time since the keyframe instead.
        let travelled = match method {
            Method::Floor | Method::Speed => m.t.norm() <= farthest(t - kf.t),
            _ => step.t.norm() <= farthest(dt),
        };
        world.t.iter().all(|x| x.is_finite())
            && turn_deg(&world.r).is_finite()
            && travelled
            && turn_deg(&step.r) <= 5.0 + 150.0 * dt
    }

    fn estimate(&self, method: Method) -> Estimate {
        Estimate {
            pose: to_pose(&self.last),
            tracked: self.tracks.iter().flatten().count(),
            method,
        }
    }

    /// Starts a keyframe on `image`: its corners, with their depths where a depth map is given.
    fn start_keyframe(
        &mut self,
        image: &Mat,
        pyramid: Vector<Mat>,
        depth: Option<&[f32]>,
        world: Motion,
        t: f64,
        walked: bool,
    ) -> Result<(), VoError> {
        let mut corners = Vector::<Point2f>::new();
        let min_distance = (self.camera.width.max(self.camera.height) as f64 / 80.0).max(4.0);
        opencv::imgproc::good_features_to_track(
            image,
            &mut corners,
            self.opts.max_corners,
            // Low: indoor walls are often plain, and weak corners there are still worth having.
            0.001,
            min_distance,
            &core::no_array(),
            5,
            false,
            0.04,
        )?;
        let points: Vec<Point2f> = corners
            .iter()
            .filter(|&p| !self.overlay.covers(p))
            .collect();
        let (w, h) = (self.camera.width as i64, self.camera.height as i64);
        // Without depth, a keyframe taken during a walk is turned level (its heading kept, the
        // pitch and roll the chained estimates drifted into dropped): the floor it measures
        // distance on is the level plane below it, and a few degrees of drifted pitch would
        // tilt that floor, shrink or stretch every distance, and tilt the walk into a climb. One
        // taken while the camera turns keeps its pitch and roll: a hand-held camera does tilt as
        // it turns, and levelling those keyframes turned real tilts into yaw (40 degrees of it
        // in TUM fr1_rpy).
        let world = if depth.is_none() && walked { level(&world) } else { world };
        // A corner's depth, unless it sits on a depth edge (where the corner's 3-D point is
        // ambiguous between the near and the far surface).
        let depth_at = |p: &Point2f| {
            let d = depth?;
            let (x, y) = (p.x.round() as i64, p.y.round() as i64);
            let mut values = Vec::with_capacity(9);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (u, v) = ((x + dx).clamp(0, w - 1), (y + dy).clamp(0, h - 1));
                    values.push(d[(v * w + u) as usize] as f64);
                }
            }
            let (lo, hi) = values
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
            let centre = values[4];
            (centre.is_finite() && lo > 0.0 && hi < 1.05 * lo).then_some(centre)
        };
        let depth: Vec<Option<f64>> = points.iter().map(depth_at).collect();
        self.tracks = points.iter().map(|&p| Some(p)).collect();
        self.keyframe = Some(Keyframe {
            points,
            depth,
            world,
            t,
        });
        self.previous = image.clone();
        self.previous_pyramid = pyramid;
        self.moving = 0.0;
        self.last = world;
        Ok(())
    }

    /// Moves every live track from the previous frame into `image` (its pyramid: `pyramid`),
    /// dropping those on an overlay; whether the whole view slid (to look for overlays in).
    fn follow(&mut self, image: &Mat, pyramid: &Vector<Mat>, t: f64) -> Result<bool, VoError> {
        let live: Vec<usize> = (0..self.tracks.len())
            .filter(|&i| self.tracks[i].is_some())
            .collect();
        if live.is_empty() {
            return Ok(false);
        }
        let from: Vector<Point2f> = live.iter().filter_map(|&i| self.tracks[i]).collect();
        let mut found = self.flow(pyramid, &from, None)?;
        // Frames far apart (a time-lapse, a video sampled at a frame a second) move the view
        // further than optical flow searches, about 40 pixels on its pyramid. When most tracks
        // are lost, they are looked for again from where the whole image's shift puts them.
        let kept = |f: &[Option<Point2f>]| f.iter().flatten().count();
        if t - self.last_t > FAR_APART_S
            && 2 * kept(&found) < live.len()
            && let Some(d) = self.image_shift(image)?
            && distance(d.x, d.y) > 10.0
        {
            let again = self.flow(pyramid, &from, Some(d))?;
            if kept(&again) > kept(&found) {
                found = again;
            }
        }
        let mut moved = Vec::with_capacity(live.len());
        let mut cells = [(0usize, 0usize); 16];
        let px = (self.camera.width as f64 / 640.0).max(1.0);
        let (mut sum, mut length) = ((0.0, 0.0), 0.0);
        for ((&i, p), q) in live.iter().zip(from.iter()).zip(found) {
            if let Some(q) = q {
                let (dx, dy) = ((q.x - p.x) as f64, (q.y - p.y) as f64);
                let d = distance(dx, dy);
                let c = &mut cells[self.cell(q)];
                c.0 += 1;
                c.1 += (d > px) as usize;
                if d > 2.0 * px {
                    sum = (sum.0 + dx, sum.1 + dy);
                    length += d;
                }
            }
            let q = q.filter(|&q| !self.overlay.covers(q));
            self.tracks[i] = q;
            if let Some(q) = q {
                moved.push(distance((q.x - p.x) as f64, (q.y - p.y) as f64));
            }
        }
        // A view that did not change is a camera that stood still.
        if median(moved).unwrap_or(0.0) > 0.3 * px {
            self.moving += (t - self.last_t).max(0.0);
        }
        // The camera moved when the tracks moved by a pixel or more over most of the image: a
        // mover in front of a still camera moves those in a few cells only. (Counted over the
        // cells, not the pixels: a walk through a plain room changes only a fifth of them.)
        // And only while the view slides as one (a turn): a walk ahead leaves the point it heads
        // for in place, as an overlay stays, and moves the rest outwards, every way.
        let occupied = cells.iter().filter(|c| c.0 >= 2).count();
        let moving = cells.iter().filter(|c| c.0 >= 2 && 2 * c.1 >= c.0).count();
        let slides = length > 0.0 && distance(sum.0, sum.1) >= 0.8 * length;
        Ok(occupied >= 4 && 2 * moving >= occupied && slides)
    }

    /// Where the corners `from` of the previous frame are in the frame of pyramid `image`, by
    /// pyramidal Lucas-Kanade forward and back (`None`: lost, outside the frame, or not found
    /// again where it started), searching from `from` moved by `shift` if given.
    fn flow(
        &self,
        image: &Vector<Mat>,
        from: &Vector<Point2f>,
        shift: Option<core::Point2d>,
    ) -> Result<Vec<Option<Point2f>>, VoError> {
        let moved = |pts: &Vector<Point2f>, sign: f64| -> Vector<Point2f> {
            let d = shift.unwrap_or_default();
            pts.iter()
                .map(|p| Point2f::new(p.x + (sign * d.x) as f32, p.y + (sign * d.y) as f32))
                .collect()
        };
        let flags = if shift.is_some() {
            opencv::video::OPTFLOW_USE_INITIAL_FLOW
        } else {
            0
        };
        let lk = |a: &Vector<Mat>,
                  b: &Vector<Mat>,
                  pts: &Vector<Point2f>,
                  sign: f64|
         -> Result<(Vector<Point2f>, Vector<u8>), VoError> {
            let mut to = moved(pts, sign);
            let mut status = Vector::<u8>::new();
            let mut err = Vector::<f32>::new();
            opencv::video::calc_optical_flow_pyr_lk(
                a,
                b,
                pts,
                &mut to,
                &mut status,
                &mut err,
                Size::new(LK_WINDOW, LK_WINDOW),
                LK_LEVELS,
                TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01)?,
                flags,
                1e-4,
            )?;
            Ok((to, status))
        };
        let (to, ok) = lk(&self.previous_pyramid, image, from, 1.0)?;
        let (back, ok_back) = lk(image, &self.previous_pyramid, &to, -1.0)?;
        let (w, h) = (self.camera.width as f32, self.camera.height as f32);
        let mut found = Vec::with_capacity(from.len());
        for k in 0..from.len() {
            let (p, q, r) = (from.get(k)?, to.get(k)?, back.get(k)?);
            let inside = q.x >= 0.0 && q.y >= 0.0 && q.x < w && q.y < h;
            let consistent = (p.x - r.x).hypot(p.y - r.y) < 1.0;
            found.push(
                (ok.get(k)? == 1 && ok_back.get(k)? == 1 && inside && consistent).then_some(q),
            );
        }
        Ok(found)
    }

    /// How far the whole previous frame moved into `image` (pixels), by phase correlation;
    /// `None` when its peak is weak (a blank view, or a view that changed).
    fn image_shift(&self, image: &Mat) -> Result<Option<core::Point2d>, VoError> {
        let (mut a, mut b, mut window) = (Mat::default(), Mat::default(), Mat::default());
        self.previous.convert_to(&mut a, core::CV_32F, 1.0, 0.0)?;
        image.convert_to(&mut b, core::CV_32F, 1.0, 0.0)?;
        opencv::imgproc::create_hanning_window(&mut window, a.size()?, core::CV_32F)?;
        let mut response = 0.0;
        let d = opencv::imgproc::phase_correlate(&a, &b, &window, Some(&mut response))?;
        Ok((response >= 0.05 && d.x.is_finite() && d.y.is_finite()).then_some(d))
    }

    /// The rotation from the previous frame to `image` (OpenCV convention) if the whole image
    /// moved sideways: a turn about the vertical axis by the angle the shift subtends.
    fn image_turn(&self, image: &Mat) -> Result<Option<Rotation3<f64>>, VoError> {
        let Some(d) = self.image_shift(image)? else {
            return Ok(None);
        };
        if d.x.abs() > 0.3 * self.camera.width as f64 {
            return Ok(None);
        }
        let angle = (d.x / self.camera.fx).atan();
        Ok(Some(Rotation3::from_axis_angle(&Vector3::y_axis(), angle)))
    }

    fn median_shift(&self) -> f64 {
        let Some(kf) = &self.keyframe else { return 0.0 };
        let d = kf
            .points
            .iter()
            .zip(&self.tracks)
            .filter_map(|(a, b)| b.map(|b| ((a.x - b.x) as f64).hypot((a.y - b.y) as f64)))
            .collect();
        median(d).unwrap_or(0.0)
    }

    /// The motion from the keyframe's camera to the current one (OpenCV convention:
    /// x_current = R x_keyframe + t).
    fn relative(&self, t: f64) -> Result<(Motion, Method), VoError> {
        let Some(kf) = &self.keyframe else {
            return Ok((Motion::identity(), Method::Kept));
        };
        let pairs = self.pairs(kf);
        if pairs.len() < 8 {
            return Ok(self.kept(kf));
        }
        let c = &self.camera;
        let a: Vec<Vector3<f64>> = pairs.iter().map(|p| bearing(c, p.1)).collect();
        let b: Vec<Vector3<f64>> = pairs.iter().map(|p| bearing(c, p.2)).collect();
        // A camera that stands still while a hand, a box or a person moves in front of it: the
        // background's corners stay where they were all over the image, however many corners
        // move. (Only to the pixel: a slow turn or walk moves every corner by a few.)
        let unmoved = self.unmoved(&pairs);
        if self.coverage(&pairs, |i| unmoved[i]) >= 0.5 {
            return Ok((Motion::identity(), Method::Still));
        }
        let (sway, stayed) = self.stayed(&pairs, &a, &b);
        let pure = self.pure_rotation(&pairs, &a, &b);
        // The camera's own motion moves the whole background; a motion that fewer parts of the
        // image agree with than stood still is something moving in front of a still camera
        // (the corners on it may be most of the corners).
        let against_rotation =
            self.background_disagrees(&pairs, &stayed, &pure.errors, &pure.inlier);
        if pure.residual < pure.tolerance {
            if against_rotation {
                return Ok((sway, Method::Still));
            }
            return Ok((pure.motion, Method::Rotation));
        }
        if let Some((m, method)) = self.pnp(kf, &pairs, &pure)? {
            // With depth, where the motion puts every corner is known: a camera orbiting what
            // it looks at leaves that in place too, and is not a still one.
            let against = if method == Method::Pnp {
                let off = self.reprojection_3d(&m, &pairs, &a, |i, _| kf.depth[i]);
                self.background_disagrees(&pairs, &stayed, &off, &self.agreeing(&off))
            } else {
                against_rotation
            };
            if against {
                return Ok((sway, Method::Still));
            }
            return Ok((m, method));
        }
        // Without depth, a walk's corners are no rotation's, and those far ahead, which barely
        // move, would pass for a still background: before the essential matrix has its say,
        // only corners that did not move at all count against the rotation.
        if self.background_disagrees(&pairs, &unmoved, &pure.errors, &pure.inlier) {
            return Ok((Motion::identity(), Method::Still));
        }
        // The floor near the camera shows a walk long before the far view has
        // the parallax the essential matrix needs: measure it there first, with the rotation as
        // found (a walk that is not measured before the next keyframe is lost).
        let all = vec![true; pairs.len()];
        if let Some(m) =
            self.floor_translation(kf, &pairs, &all, &pure.motion.r, farthest(t - kf.t))
            && m.t.norm() > 0.0
        {
            if self.floor_disagrees(kf, &m, &pairs, &a, &stayed) {
                return Ok((sway, Method::Still));
            }
            return Ok((m, Method::Floor));
        }
        // No walk on the floor: a rotation that a still background's corners contradict is a
        // mover's.
        if against_rotation {
            return Ok((sway, Method::Still));
        }
        // Did the camera move, or only turn? The essential matrix against the rotation, by
        // their GRIC: in a hand-held walk around a table the rotation alone fits the tracks to
        // within a few pixels, by turning too far, and taking it made the camera drift by a
        // degree a second.
        let Some(essential) = self.essential(&pairs)? else {
            // Too few corners, or too few agreeing, for the essential matrix (the end of a fast
            // turn, most corners lost): the rotation of the corners left only if it fits them
            // well, else the whole image's shift. Taking that rotation whatever its fit cost
            // synthetic tours 30 degrees of a turn, with depth too, and 7-Scenes 2 degrees of
            // median heading; always taking the shift split the bundled tour's last turn and
            // cost fr1_rpy, whose tilts the shift cannot follow.
            if pure.residual < (8.0 * pure.tolerance).max(0.1 * self.median_shift()) {
                return Ok((pure.motion, Method::Rotation));
            }
            // (Nor the whole image's shift, when the background stood still: it follows
            // whatever in view has the most contrast, a cup turned in front of a wall.)
            if self.background_stays(&pairs, |i| stayed[i]) {
                return Ok((sway, Method::Still));
            }
            return Ok(self.kept(kf));
        };
        let sigma = 0.5 * (c.width as f64 / 640.0).max(1.0);
        let se = sampson_errors(c, &mat3(&essential.e)?, &a, &b);
        if gric(&se, sigma, 3.0, 5.0) >= gric(&pure.errors, sigma, 2.0, 3.0) {
            if against_rotation {
                return Ok((sway, Method::Still));
            }
            return Ok((pure.motion, Method::Rotation));
        }
        let off = self.reprojection(&essential.r, &pairs, &a);
        if self.background_disagrees(&pairs, &stayed, &off, &essential.inlier) {
            return Ok((sway, Method::Still));
        }
        if let Some(m) = self.floor(kf, &pairs, &essential, t) {
            if self.floor_disagrees(kf, &m, &pairs, &a, &stayed) {
                return Ok((sway, Method::Still));
            }
            return Ok((m, Method::Floor));
        }
        let (m, method) = self.speed(kf, &a, &b, &pure, &essential)?;
        // A walk ahead at the prior's pace moves the corners low in the view as it moves the
        // floor's. A step sideways or back moves every corner: a crate crossing a still
        // camera's view passes for one, the background that stayed put to the pixel taken for
        // one at infinity, and that background contradicts it.
        if method == Method::Speed
            && if ahead(&m) {
                self.floor_disagrees(kf, &m, &pairs, &a, &stayed)
            } else {
                self.background_stays(&pairs, |i| unmoved[i])
            }
        {
            return Ok((sway, Method::Still));
        }
        Ok((m, method))
    }

    /// The walking speed the prior assumes ([`prior_pace`] of the paces the floor measured).
    fn walking_speed(&self) -> f64 {
        prior_pace(self.pace.iter().copied().collect(), self.opts.walking_speed)
    }

    /// The cell of a 4×4 grid over the image that pixel `p` falls in.
    fn cell(&self, p: Point2f) -> usize {
        let (w, h) = (self.camera.width as f32, self.camera.height as f32);
        let x = ((p.x / w * 4.0).floor() as i64).clamp(0, 3) as usize;
        let y = ((p.y / h * 4.0).floor() as i64).clamp(0, 3) as usize;
        4 * y + x
    }

    /// How much of the image the tracks for which `pick` holds cover: the share of the grid
    /// cells with two or more tracks in which at least half pick out (0 with none).
    fn coverage(&self, pairs: &[Pair], pick: impl Fn(usize) -> bool) -> f64 {
        let (mut all, mut picked) = ([0usize; 16], [0usize; 16]);
        for (i, p) in pairs.iter().enumerate() {
            let c = self.cell(p.1);
            all[c] += 1;
            picked[c] += pick(i) as usize;
        }
        let occupied = all.iter().filter(|&&n| n >= 2).count();
        let covered = (0..16)
            .filter(|&c| all[c] >= 2 && 2 * picked[c] >= all[c])
            .count();
        if occupied == 0 {
            0.0
        } else {
            covered as f64 / occupied as f64
        }
    }

    /// Which tracks are where they were in the keyframe, to the pixel; none unless 8 or more
    /// are. When they cover half of the image's grid cells or more the camera stood still: one
    /// that turns or walks moves every corner but those near the point it heads for, which
    /// fill a cell or four of the sixteen, while something moving in front of a still camera
    /// moves only the corners on it.
    fn unmoved(&self, pairs: &[Pair]) -> Vec<bool> {
        let tol = (self.camera.width as f64 / 640.0).max(1.0);
        let unmoved: Vec<bool> = pairs
            .iter()
            .map(|(_, a, b)| (((a.x - b.x) as f64).hypot((a.y - b.y) as f64)) < tol)
            .collect();
        if unmoved.iter().filter(|&&s| s).count() < 8 {
            return vec![false; pairs.len()];
        }
        unmoved
    }

    /// Which tracks stayed where they were in the keyframe up to the sway of a camera held or
    /// set down to film something (a rotation of a degree or two, found by consensus among the
    /// tracks that moved that little), and that sway; none unless 8 or more did. These are
    /// the background a motion that only a mover's corners agree with must leave in place:
    /// to the pixel, the half-degree nod of the camera filming a hand turning a cup took the
    /// cup's turn for the camera's.
    fn stayed(
        &self,
        pairs: &[Pair],
        a: &[Vector3<f64>],
        b: &[Vector3<f64>],
    ) -> (Motion, Vec<bool>) {
        // The stillest group first: a hand that moves slowly must not pass for the sway.
        for degrees in [0.5, 1.0, STILL_SWAY_DEG] {
            let reach = self.camera.fx * f64::to_radians(degrees).tan();
            let near: Vec<usize> = (0..pairs.len())
                .filter(|&i| {
                    let (_, p, q) = pairs[i];
                    (((p.x - q.x) as f64).hypot((p.y - q.y) as f64)) < reach
                })
                .collect();
            if near.len() < 8 {
                continue;
            }
            let pick = |v: &[Vector3<f64>]| near.iter().map(|&i| v[i]).collect::<Vec<_>>();
            let subset: Vec<Pair> = near.iter().map(|&i| pairs[i]).collect();
            let sway = self.pure_rotation(&subset, &pick(a), &pick(b)).motion;
            if turn_deg(&sway.r) > degrees {
                continue;
            }
            let stayed = self.agreeing(&self.reprojection(&sway.r, pairs, a));
            if stayed.iter().filter(|&&s| s).count() >= 8 {
                return (sway, stayed);
            }
        }
        (Motion::identity(), vec![false; pairs.len()])
    }

    /// Whether a camera motion that the tracks `inlier` agree with is contradicted by the
    /// background: the corners that stayed put and that it does not explain cover a quarter of
    /// the image, or more of it than the motion's own corners do. The camera's own motion moves
    /// the whole background; a motion that only the corners on something moving in front of a
    /// still camera agree with leaves the rest of the image where it was (the corners on the
    /// mover may be most of the corners). Corners that stay put near where a walking camera
    /// heads agree with its motion, and do not count against it.
    fn background_disagrees(
        &self,
        pairs: &[Pair],
        stayed: &[bool],
        off: &[f64],
        inlier: &[bool],
    ) -> bool {
        // A motion that leaves the background about where it is (a slow turn, the sway itself)
        // is not contradicted by it, whatever its inliers: `off` is how far (pixels) each track
        // is from where the motion puts it (by its rotation alone where depth is unknown).
        let agree = self.agree_px();
        let background = (0..pairs.len())
            .filter(|&i| stayed[i])
            .map(|i| off[i])
            .collect();
        if median(background).is_none_or(|d| d < 3.0 * agree) {
            return false;
        }
        let against = self.coverage(pairs, |i| stayed[i] && !inlier[i]);
        if against >= 0.25 || against > self.coverage(pairs, |i| inlier[i]) {
            return true;
        }
        self.background_stays(pairs, |i| stayed[i] && !inlier[i])
    }

    /// Whether the tracks `pick` picks out could be a still camera's background that shows
    /// only a few marks on a plain wall around a mover filling the middle of the view: a dozen
    /// corners or more, three or more in each of two cells or more, outside the four middle
    /// cells. (Those are where a camera walking ahead heads, whose corners barely move: in a
    /// synthetic walk they passed for a background and cut its distance short.)
    fn background_stays(&self, pairs: &[Pair], pick: impl Fn(usize) -> bool) -> bool {
        let mut cells = [0usize; 16];
        for (i, p) in pairs.iter().enumerate() {
            cells[self.cell(p.1)] += pick(i) as usize;
        }
        for middle in [5, 6, 9, 10] {
            cells[middle] = 0;
        }
        cells.iter().sum::<usize>() >= 12 && cells.iter().filter(|&&n| n >= 3).count() >= 2
    }

    /// The keyframe's corners still tracked: (index, where in the keyframe, where now), where
    /// they would be without the lens's distortion: every fit below is a pinhole camera's. (The
    /// corners are tracked where they are seen; only their positions are undistorted, not the
    /// frames.)
    fn pairs(&self, kf: &Keyframe) -> Vec<Pair> {
        let c = &self.camera;
        let ideal = |p: Point2f| {
            let [x, y] = c.ideal(p.x as f64, p.y as f64);
            Point2f::new(x as f32, y as f32)
        };
        kf.points
            .iter()
            .zip(&self.tracks)
            .enumerate()
            .filter_map(|(i, (&a, b))| b.map(|b| (i, ideal(a), ideal(b))))
            .collect()
    }

    /// No new estimate: the previous frame's pose, as a motion from the keyframe.
    fn kept(&self, kf: &Keyframe) -> (Motion, Method) {
        (self.last.inverse().then(&kf.world), Method::Kept)
    }

    /// How far (pixels) each track is from where rotation `r` takes its keyframe bearing `a`.
    fn reprojection(&self, r: &Rotation3<f64>, pairs: &[Pair], a: &[Vector3<f64>]) -> Vec<f64> {
        let turn = Motion {
            r: *r,
            t: Vector3::zeros(),
        };
        self.reprojection_3d(&turn, pairs, a, |_, _| None)
    }

    /// How far (pixels) each track is from where motion `m` takes its keyframe corner: its
    /// 3-D point where the keyframe has its depth, else its bearing turned by `m`'s rotation.
    fn reprojection_3d(
        &self,
        m: &Motion,
        pairs: &[Pair],
        a: &[Vector3<f64>],
        depth: impl Fn(usize, &Vector3<f64>) -> Option<f64>,
    ) -> Vec<f64> {
        let c = &self.camera;
        pairs
            .iter()
            .zip(a)
            .map(|(p, x)| {
                let y = match depth(p.0, x) {
                    Some(d) => m.r * (x * d) + m.t,
                    None => m.r * x,
                };
                let (u, v) = (c.cx + c.fx * y.x / y.z, c.cy + c.fy * y.y / y.z);
                distance(u - p.2.x as f64, v - p.2.y as f64)
            })
            .collect()
    }

    /// How near (pixels) a track must be to where a motion puts it to agree with it.
    fn agree_px(&self) -> f64 {
        2.0 * (self.camera.width as f64 / 640.0).max(1.0)
    }

    /// Which tracks agree with a motion, given how far (`off`, pixels) each is from where the
    /// motion puts it.
    fn agreeing(&self, off: &[f64]) -> Vec<bool> {
        off.iter().map(|&e| e < self.agree_px()).collect()
    }

    /// Whether a walk `m` the floor measured is contradicted by the still background: it puts
    /// the corners below the horizon on the floor, `eye_height` below the keyframe's camera,
    /// and turns the others. A hand moving a cup low in front of a still camera has a floor's
    /// parallax; the marks on the wall behind it do not.
    fn floor_disagrees(
        &self,
        kf: &Keyframe,
        m: &Motion,
        pairs: &[Pair],
        a: &[Vector3<f64>],
        stayed: &[bool],
    ) -> bool {
        let down = kf.world.r.inverse() * Vector3::new(0.0, 1.0, 0.0);
        let h = self.opts.eye_height;
        let off = self.reprojection_3d(m, pairs, a, |_, x| {
            let below = x.dot(&down);
            (below > 0.15 * x.norm()).then(|| h / below)
        });
        self.background_disagrees(pairs, stayed, &off, &self.agreeing(&off))
    }

    /// The rotation that best explains the tracks (bearings `a` to `b`) on its own, and its
    /// median reprojection error.
    fn pure_rotation(
        &self,
        pairs: &[Pair],
        a: &[Vector3<f64>],
        b: &[Vector3<f64>],
    ) -> PureRotation {
        let c = &self.camera;
        // Pure rotation: one rotation maps every corner where it went. Found by consensus
        // (rotations through two corners at a time, the one most corners agree with, refitted
        // on those), since some tracks slip or stick in a fast turn and would drag a
        // least-squares fit towards no turn at all.
        let reprojection = |r: &Rotation3<f64>| self.reprojection(r, pairs, a);
        let agree = self.agree_px();
        let half = a.len() / 2;
        let mut best = (fit_rotation(a, b), 0);
        for i in (0..half).step_by((half / 40).max(1)) {
            let r = fit_rotation(&[a[i], a[i + half]], &[b[i], b[i + half]]);
            let n = reprojection(&r).iter().filter(|&&e| e < agree).count();
            if n > best.1 {
                best = (r, n);
            }
        }
        let errors = reprojection(&best.0);
        let keep: Vec<usize> = (0..a.len()).filter(|&i| errors[i] < agree).collect();
        let r = if keep.len() >= 8 {
            let pick = |v: &[Vector3<f64>]| keep.iter().map(|&i| v[i]).collect::<Vec<_>>();
            fit_rotation(&pick(a), &pick(b))
        } else {
            best.0
        };
        let errors = reprojection(&r);
        let inlier = self.agreeing(&errors);
        let residual = median(errors.clone()).unwrap_or(f64::INFINITY);
        let tolerance = 0.75 * (c.width as f64 / 640.0).max(1.0);
        PureRotation {
            motion: Motion {
                r,
                t: Vector3::zeros(),
            },
            residual,
            tolerance,
            inlier,
            errors,
        }
    }

    /// With depth: PnP on the keyframe's 3-D corners (or the pure rotation if it does about as
    /// well); `None` when too few corners have depth or PnP finds no pose.
    fn pnp(
        &self,
        kf: &Keyframe,
        pairs: &[Pair],
        pure: &PureRotation,
    ) -> Result<Option<(Motion, Method)>, VoError> {
        let c = &self.camera;
        let with_depth: Vec<&Pair> = pairs.iter().filter(|p| kf.depth[p.0].is_some()).collect();
        if with_depth.len() < 12 {
            return Ok(None);
        }
        let object: Vector<Point3f> = with_depth
            .iter()
            .map(|p| {
                let d = kf.depth[p.0].unwrap_or(1.0);
                let x = bearing(c, p.1) * d;
                Point3f::new(x.x as f32, x.y as f32, x.z as f32)
            })
            .collect();
        let image: Vector<Point2f> = with_depth.iter().map(|p| p.2).collect();
        let (mut rvec, mut tvec, mut inliers) = (Mat::default(), Mat::default(), Mat::default());
        let found = opencv::calib3d::solve_pnp_ransac(
            &object,
            &image,
            &self.k,
            &core::no_array(),
            &mut rvec,
            &mut tvec,
            false,
            200,
            2.0,
            0.999,
            &mut inliers,
            opencv::calib3d::SOLVEPNP_SQPNP,
        )?;
        if !(found && inliers.rows() >= 8) {
            return Ok(None);
        }
        let mut rm = Mat::default();
        opencv::calib3d::rodrigues(&rvec, &mut rm, &mut core::no_array())?;
        let m = Motion {
            r: nearest_rotation(&mat3(&rm)?),
            t: vec3(&tvec)?,
        };
        // Prefer the simpler motion unless the translation explains the corners
        // clearly better: small parallax makes PnP trade rotation for translation.
        let fit = median(
            with_depth
                .iter()
                .map(|p| {
                    let x = m.r * (bearing(c, p.1) * kf.depth[p.0].unwrap_or(1.0)) + m.t;
                    let (u, v) = (c.cx + c.fx * x.x / x.z, c.cy + c.fy * x.y / x.z);
                    (u - p.2.x as f64).hypot(v - p.2.y as f64)
                })
                .collect(),
        )
        .unwrap_or(f64::INFINITY);
        if pure.residual <= 1.5 * fit + 0.5 * pure.tolerance {
            return Ok(Some((pure.motion, Method::Rotation)));
        }
        Ok(Some((m, Method::Pnp)))
    }

    /// The essential matrix of the tracks and the rotation and direction it gives; `None` when
    /// there are too few corners or inliers to trust it.
    fn essential(&self, pairs: &[Pair]) -> Result<Option<Essential>, VoError> {
        // The essential matrix's five-point RANSAC on a handful of corners (a plain wall
        // filling the view) can return any rotation: with too few, let the caller fall back on
        // the whole image's shift.
        if pairs.len() < 30 {
            return Ok(None);
        }
        let c = &self.camera;
        let xy = |p: Point2f| [p.x as f64, p.y as f64];
        let (a, b): (Vec<_>, Vec<_>) = pairs.iter().map(|p| (xy(p.1), xy(p.2))).unzip();
        let k = essential::Intrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
        };
        let Some(found) = essential::find(&a, &b, k, 0.999, 1.0, 1000) else {
            return Ok(None);
        };
        let e = Mat::from_slice_2d(&[
            [found.e[(0, 0)], found.e[(0, 1)], found.e[(0, 2)]],
            [found.e[(1, 0)], found.e[(1, 1)], found.e[(1, 2)]],
            [found.e[(2, 0)], found.e[(2, 1)], found.e[(2, 2)]],
        ])?;
        let agree: Vec<u8> = found.inlier.iter().map(|&i| i as u8).collect();
        let mut mask = Mat::from_slice(&agree)?.t()?.to_mat()?;
        // Which of the four motions the matrix allows puts the corners in front of both
        // cameras: OpenCV's cheirality check.
        let p1: Vector<Point2f> = pairs.iter().map(|p| p.1).collect();
        let p2: Vector<Point2f> = pairs.iter().map(|p| p.2).collect();
        let (mut rm, mut tm) = (Mat::default(), Mat::default());
        let good = opencv::calib3d::recover_pose_estimated(
            &e, &p1, &p2, &self.k, &mut rm, &mut tm, &mut mask,
        )?;
        if good < 8 {
            return Ok(None);
        }
        let r = nearest_rotation(&mat3(&rm)?);
        let dir = vec3(&tm)?;
        let inlier: Vec<bool> = (0..pairs.len())
            .map(|i| mask.at::<u8>(i as i32).is_ok_and(|&m| m != 0))
            .collect();
        // The camera's motion moves the whole background: a motion that only the corners in
        // one part of the image agree with is something moving in front of the camera.
        if self.coverage(pairs, |i| inlier[i]) < 0.4 {
            return Ok(None);
        }
        Ok(Some(Essential { e, r, dir, inlier }))
    }

    /// The motion the floor gives, in metres, from the essential matrix's rotation; `None` when
    /// no floor is seen.
    fn floor(
        &self,
        kf: &Keyframe,
        pairs: &[Pair],
        essential: &Essential,
        t: f64,
    ) -> Option<Motion> {
        let longest = farthest(t - kf.t);
        self.floor_translation(kf, pairs, &essential.inlier, &essential.r, longest)
    }

    /// The essential matrix's motion scaled by the walking-speed prior, at the keyframe's
    /// height; its rotation alone when the camera did not clearly move.
    fn speed(
        &self,
        kf: &Keyframe,
        a: &[Vector3<f64>],
        b: &[Vector3<f64>],
        pure: &PureRotation,
        essential: &Essential,
    ) -> Result<(Motion, Method), VoError> {
        // No floor to check the translation against: a step at the prior's pace only if the
        // epipolar geometry explains the corners clearly better than the rotation alone does,
        // and the rotation leaves more than a few pixels unexplained (tracking errors grow with
        // how far corners moved, so a fast turn or a shaking hand needs more parallax).
        let sampson =
            median(sampson_errors(&self.camera, &mat3(&essential.e)?, a, b)).unwrap_or(0.0);
        if pure.residual < 3.0 * sampson + pure.tolerance
            || pure.residual < (4.0 * pure.tolerance).max(0.1 * self.median_shift())
        {
            return Ok((essential.scaled(0.0), Method::Rotation));
        }
        // In whichever direction the essential matrix gives: a hand-held camera steps sideways
        // and back as often as ahead (7-Scenes' camera, circling a table, mostly sideways; taking
        // only the steps ahead left its path no closer to the truth than a point is). The pace
        // is a walk's along the floor, so the step keeps the keyframe's height: a hand's rise
        // and fall at that pace made the path climb 0.3 m in ten seconds.
        let m = essential.scaled(self.walking_speed() * self.moving);
        let mut world = kf.world.then(&m.inverse());
        world.t.y = kf.world.t.y;
        Ok((world.inverse().then(&kf.world), Method::Speed))
    }

    /// The motion (OpenCV: x_current = R x_keyframe + t, metres) that carries the corners on
    /// the floor, `eye_height` below the keyframe's camera, to where they were tracked, from
    /// the rotation `r` (refined on the floor); `None` when no floor is seen, `r` without
    /// translation when standing still explains the floor as well as any motion up to
    /// `longest` metres does.
    ///
    /// A floor point seen along bearing `a` lies at `a · h / (a · down)`; with the rotation
    /// known, its image in the current frame is linear in `t`, two equations a point, so `t` is
    /// found by least squares on the floor points, inside a consensus (RANSAC over pairs of
    /// corners below the horizon, since walls and furniture there are not on the floor).
    /// Fitting all of `t` to the floor, rather than only a length along the essential matrix's
    /// direction, keeps a slightly wrong direction (short baselines, a turn under way) from
    /// making the floor seem absent, which left the distance to the walking-speed prior.
    fn floor_translation(
        &self,
        kf: &Keyframe,
        pairs: &[Pair],
        inlier: &[bool],
        r: &Rotation3<f64>,
        longest: f64,
    ) -> Option<Motion> {
        let c = &self.camera;
        // World down (OpenCV world y) in the keyframe's camera frame.
        let down = kf.world.r.inverse() * Vector3::new(0.0, 1.0, 0.0);
        // (the corner on the floor in the keyframe's camera; where it was tracked to, in
        // normalised image coordinates)
        let raw: Vec<(Vector3<f64>, [f64; 2])> = pairs
            .iter()
            .zip(inlier)
            .filter(|(_, ok)| **ok)
            .filter_map(|((_, p, q), _)| {
                let a = bearing(c, *p);
                // Only corners well below the horizon can be on the floor (near the horizon
                // the floor is too far for its distance to be measured).
                let below = a.dot(&down);
                // Nor can a corner whose floor point would lie beyond 8 m: it is more likely on
                // a wall, in front of that point, and would make the walk seem longer.
                let x = a * (self.opts.eye_height / below.max(1e-9));
                (below > 0.15 * a.norm() && x.norm() < 8.0)
                    .then(|| (x, [(q.x as f64 - c.cx) / c.fx, (q.y as f64 - c.cy) / c.fy]))
            })
            .collect();
        if raw.len() < 15 {
            return None;
        }
        let turned = |rot: &Rotation3<f64>| -> Vec<(Vector3<f64>, [f64; 2])> {
            raw.iter().map(|(x, q)| (rot * x, *q)).collect()
        };
        let tolerance = 1.5 * (c.width as f64 / 640.0).max(1.0);
        let error = |(x, q): &(Vector3<f64>, [f64; 2]), t: &Vector3<f64>| {
            let y = x + t;
            if y.z <= 1e-6 {
                return f64::INFINITY;
            }
            distance(c.fx * (y.x / y.z - q[0]), c.fy * (y.y / y.z - q[1]))
        };
        let on_floor = |floor: &[(Vector3<f64>, [f64; 2])], t: &Vector3<f64>| {
            floor.iter().filter(|f| error(f, t) < tolerance).count()
        };
        let floor = turned(r);
        // A walking camera keeps its height: the translation lies along the floor, in the plane
        // across the world's vertical as the current camera sees it (the camera centre moves
        // by −Rᵀt, level when t ⟂ R·down). That leaves two unknowns, and keeps the height
        // from soaking up what does not fit (a wall ahead taken for floor).
        let level = |rot: &Rotation3<f64>| -> [Vector3<f64>; 2] {
            let d = (rot * down).normalize();
            let side = d
                .cross(&Vector3::z())
                .try_normalize(1e-9)
                .unwrap_or(Vector3::x());
            [side, d.cross(&side)]
        };
        let [e1, e2] = level(r);
        let solve = |idx: &mut dyn Iterator<Item = usize>| fit_level(&floor, idx, [e1, e2]);
        // Consensus over single floor corners (each fixes both unknowns), drawn the same way
        // every time. A short walk moves the floor's corners by little more than the
        // tolerance, so many motions explain as many corners: they are told apart by how
        // closely they do (MSAC's truncated squared error), not only by how many.
        let cost = |floor: &[(Vector3<f64>, [f64; 2])], t: &Vector3<f64>| -> f64 {
            floor
                .iter()
                .map(|f| error(f, t).min(tolerance).powi(2))
                .sum()
        };
        let mut rng = crate::rng::Rng::new(0x5eed ^ floor.len() as u64);
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for _ in 0..150 {
            let i = rng.below(floor.len());
            let Some(t) = solve(&mut [i].into_iter()) else {
                continue;
            };
            if t.norm().is_nan() || t.norm() > longest {
                continue;
            }
            let e = cost(&floor, &t);
            if best.is_none_or(|(_, b)| e < b) {
                best = Some((t, e));
            }
        }
        // Refitted on the corners it explains, twice (the refit may fit them better).
        let mut best = best?;
        for _ in 0..2 {
            let keep: Vec<usize> = (0..floor.len())
                .filter(|&i| error(&floor[i], &best.0) < tolerance)
                .collect();
            if keep.len() < 3 {
                break;
            }
            match solve(&mut keep.into_iter()) {
                Some(t) if t.norm() <= longest && cost(&floor, &t) <= best.1 => {
                    best = (t, cost(&floor, &t));
                }
                _ => break,
            }
        }
        let best = (best.0, on_floor(&floor, &best.0));
        // A floor needs corners on it; when standing still explains them about as well as
        // the motion does, the camera only turned.
        let need = 15.max(floor.len() / 5);
        let still = on_floor(&floor, &Vector3::zeros());
        let (t, count) = best;
        if !(count > still + 5.max(floor.len() / 10) && count >= need) {
            return (still >= need).then(|| Motion {
                r: *r,
                t: Vector3::zeros(),
            });
        }
        // The rotation came from all the corners (or the essential matrix), and may have
        // taken up part of the walk (floor corners sliding down the image look like a nod):
        // refine it together with the translation on the floor's own corners. With the
        // rotation corrected by a small ω, X ↦ X + ω × X + t, which is linear in (ω, t). (The
        // level directions are taken from the rotation before its correction.)
        let (mut rot, mut t) = (*r, t);
        for _ in 0..2 {
            let floor = turned(&rot);
            let keep: Vec<usize> = (0..floor.len())
                .filter(|&i| error(&floor[i], &t) < tolerance)
                .collect();
            if keep.len() < need {
                break;
            }
            type V5 = nalgebra::SVector<f64, 5>;
            let [e1, e2] = level(&rot);
            let (mut ata, mut atb) = (nalgebra::SMatrix::<f64, 5, 5>::zeros(), V5::zeros());
            for &i in &keep {
                let (z, [u, v]) = &floor[i];
                // (ω, t) coefficients of each equation, t then taken along e1 and e2.
                let rows = [
                    (
                        [-u * z.y, z.z + u * z.x, -z.y],
                        Vector3::new(1.0, 0.0, -u),
                        u * z.z - z.x,
                    ),
                    (
                        [-z.z - v * z.y, v * z.x, z.x],
                        Vector3::new(0.0, 1.0, -v),
                        v * z.z - z.y,
                    ),
                ];
                let w = 1.0 / (z.z * z.z).max(1e-6);
                for (om, tr, rhs) in rows {
                    let row =
                        V5::from_column_slice(&[om[0], om[1], om[2], tr.dot(&e1), tr.dot(&e2)]);
                    ata += w * row * row.transpose();
                    atb += w * row * rhs;
                }
            }
            let Some(x) = ata.try_inverse().map(|m| m * atb) else {
                break;
            };
            let (omega, t2) = (Vector3::new(x[0], x[1], x[2]), e1 * x[3] + e2 * x[4]);
            // A correction of a few degrees at most: more is not the small slip it models.
            if omega.norm() > 3f64.to_radians() || t2.norm().is_nan() || t2.norm() > longest {
                break;
            }
            let rot2 = Rotation3::new(omega) * rot;
            let (before, after) = (turned(&rot), turned(&rot2));
            if cost(&after, &t2) > cost(&before, &t) {
                break;
            }
            (rot, t) = (rot2, t2);
        }
        // A wall ahead, filling the lower view, passes for floor: its corners, put on a floor
        // farther away than the wall is, seem to have moved for a long walk. A wall (a vertical
        // plane, of any heading) fits a wall's corners better than the floor does, and a
        // floor's worse; when one does clearly better, the floor is not what is seen. The wall
        // is given the same level walk as the floor: with a free height it had one unknown
        // more, fitted the noise of a short walk better, and threw away floors truly seen.
        let floor_cost = cost(&turned(&rot), &t);
        let walk = level(&rot);
        let wall_cost = (-3..=3)
            .map(|k| {
                let a = (k as f64 * 20.0).to_radians();
                let n = Vector3::new(a.sin(), 0.0, a.cos());
                // Each corner on the wall at unit distance (the walk's length is then the
                // ratio to the wall's distance, which does not matter here).
                let wall: Vec<(Vector3<f64>, [f64; 2])> = raw
                    .iter()
                    .map(|(x, q)| (rot * (x / x.dot(&n).max(1e-6)), *q))
                    .collect();
                self.plane_cost(&wall, tolerance, walk)
            })
            .fold(f64::INFINITY, f64::min);
        if wall_cost < 0.8 * floor_cost {
            return None;
        }
        Some(Motion { r: rot, t })
    }

    /// The truncated squared error (MSAC, pixels², `tolerance` at most per corner) of the best
    /// level translation (along `level`) that carries the 3-D corners `points` (with where they
    /// were tracked to, in normalised coordinates) to where they were seen, by least squares
    /// refitted twice on the corners it explains.
    fn plane_cost(
        &self,
        points: &[(Vector3<f64>, [f64; 2])],
        tolerance: f64,
        level: [Vector3<f64>; 2],
    ) -> f64 {
        let c = &self.camera;
        let error = |(x, q): &(Vector3<f64>, [f64; 2]), t: &Vector3<f64>| {
            let y = x + t;
            if y.z <= 1e-6 {
                return tolerance;
            }
            distance(c.fx * (y.x / y.z - q[0]), c.fy * (y.y / y.z - q[1])).min(tolerance)
        };
        let cost = |t: &Vector3<f64>| points.iter().map(|p| error(p, t).powi(2)).sum::<f64>();
        let Some(mut t) = fit_level(points, &mut (0..points.len()), level) else {
            return f64::INFINITY;
        };
        let mut best = cost(&t);
        for _ in 0..2 {
            let mut keep = (0..points.len()).filter(|&i| error(&points[i], &t) < tolerance);
            match fit_level(points, &mut keep, level) {
                Some(t2) if cost(&t2) < best => {
                    best = cost(&t2);
                    t = t2;
                }
                _ => break,
            }
        }
        best
    }
}

/// The translation t = α e1 + β e2 (`level`: a walking camera keeps its height) that carries
/// the 3-D corners `points[i]`, `i` from `idx`, to where they were tracked (normalised image
/// coordinates), by least squares: (X + t) projects to q, i.e. t.x − u t.z = u X.z − X.x and
/// t.y − v t.z = v X.z − X.y, each weighted by the corner's nearness so that the error is about
/// pixels.
fn fit_level(
    points: &[(Vector3<f64>, [f64; 2])],
    idx: &mut dyn Iterator<Item = usize>,
    [e1, e2]: [Vector3<f64>; 2],
) -> Option<Vector3<f64>> {
    let (mut ata, mut atb) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    for i in idx {
        let (x, [u, v]) = &points[i];
        for (row, rhs) in [
            (Vector3::new(1.0, 0.0, -u), u * x.z - x.x),
            (Vector3::new(0.0, 1.0, -v), v * x.z - x.y),
        ] {
            let row = nalgebra::Vector2::new(row.dot(&e1), row.dot(&e2));
            let w = 1.0 / (x.z * x.z).max(1e-6);
            ata += w * row * row.transpose();
            atb += w * row * rhs;
        }
    }
    ata.try_inverse()
        .map(|m| m * atb)
        .map(|ab| e1 * ab.x + e2 * ab.y)
}

/// The walking speed the prior assumes: the median of the paces the floor measured (from five
/// on); with fewer, that median weighed against the `given` pace as though it were two
/// measurements (a narrow view sees the floor only now and then, and a walk twice the given
/// pace would otherwise be taken at the given one throughout).
fn prior_pace(measured: Vec<f64>, given: f64) -> f64 {
    let n = measured.len() as f64;
    let Some(m) = median(measured) else {
        return given;
    };
    let w = if n >= 5.0 { 1.0 } else { n / (n + 2.0) };
    (w * m + (1.0 - w) * given).clamp(0.2, 2.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_floor_paces_move_the_prior_part_way_and_five_decide_it() {
        assert_eq!(prior_pace(vec![], 0.6), 0.6);
        // One measurement counts a third, three count three fifths.
        assert!((prior_pace(vec![1.2], 0.6) - 0.8).abs() < 1e-12);
        assert!((prior_pace(vec![1.0, 1.4, 1.2], 0.6) - 0.96).abs() < 1e-12);
        // From five on, the median alone (an outlier does not move it).
        assert!((prior_pace(vec![1.2, 1.1, 1.3, 9.0, 1.2], 0.6) - 1.2).abs() < 1e-12);
        assert_eq!(prior_pace(vec![0.01; 6], 0.6), 0.2);
    }

    #[test]
    fn kabsch_recovers_a_rotation() {
        let r = Rotation3::from_euler_angles(0.05, -0.3, 0.02);
        let a: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new((i as f64 * 0.37).sin(), (i as f64 * 0.11).cos() * 0.5, 1.0))
            .collect();
        let b: Vec<Vector3<f64>> = a.iter().map(|x| r * x).collect();
        let fit = fit_rotation(&a, &b);
        assert!((fit.inverse() * r).angle() < 1e-9);
    }

    #[test]
    fn a_level_walk_is_fitted_exactly_and_a_height_change_is_not_taken_up() {
        // Floor corners 1.6 m below a camera (OpenCV: y down) walking 0.3 m ahead and 0.1 m
        // aside; with level directions x and z, the fit finds that walk from the projections.
        let level = [Vector3::x(), Vector3::z()];
        let floor: Vec<Vector3<f64>> = (0..30)
            .map(|i| Vector3::new(-2.0 + 0.13 * i as f64, 1.6, 3.0 + 0.17 * i as f64))
            .collect();
        let seen = |t: Vector3<f64>| -> Vec<(Vector3<f64>, [f64; 2])> {
            floor
                .iter()
                .map(|x| {
                    let y = x + t;
                    (*x, [y.x / y.z, y.y / y.z])
                })
                .collect()
        };
        let walk = Vector3::new(0.1, 0.0, -0.3);
        let fit = fit_level(&seen(walk), &mut (0..30), level).unwrap();
        assert!((fit - walk).norm() < 1e-9, "{fit:?}");
        // A rise of the camera is not a level walk: the fit stays in the floor's plane.
        let fit = fit_level(
            &seen(walk + Vector3::new(0.0, -0.2, 0.0)),
            &mut (0..30),
            level,
        );
        assert!(fit.unwrap().y.abs() < 1e-12);
        // Too few corners to fix two unknowns.
        assert!(fit_level(&seen(walk), &mut std::iter::empty(), level).is_none());
    }

    #[test]
    fn opencv_motion_becomes_a_habitat_pose() {
        // Turning right by 30° about OpenCV's y (down) axis is turning right in Habitat too.
        let m = Motion {
            r: Rotation3::from_axis_angle(&Vector3::y_axis(), 30f64.to_radians()),
            t: Vector3::new(0.0, 0.0, 2.0),
        };
        let p = to_pose(&m);
        // Habitat yaw is left-positive.
        assert!(
            (p.yaw().to_degrees() + 30.0).abs() < 1e-9,
            "{}",
            p.yaw().to_degrees()
        );
        // OpenCV z forward 2 m is Habitat −z.
        assert!((p.t[2] + 2.0).abs() < 1e-12 && p.t[1].abs() < 1e-12);
        let back = m.then(&m.inverse());
        assert!(back.r.angle() < 1e-12 && back.t.norm() < 1e-12);
    }
}

#[cfg(test)]
mod synthetic {
    use super::*;
    use crate::actions::{Action, ActionSpace};
    use crate::synth::{Motion as Walk, Spec, Tour};

    fn tour(actions: &[u8], seed: u64) -> Tour {
        Tour::new(Spec {
            seed,
            rooms: 2,
            camera: Camera::from_hfov(320, 240, 70.0).unwrap(),
            eye_height: 1.5,
            fps: 10,
            space: ActionSpace::PAPER,
            motion: Walk::default(),
            actions: Some(
                actions
                    .iter()
                    .map(|&a| Action::try_from(a).unwrap())
                    .collect(),
            ),
        })
        .unwrap()
    }

    /// A frame's true camera pose relative to the first frame's, on the floor plane:
    /// (x, z, yaw in degrees).
    fn relative(t: &Tour, k: usize) -> (f64, f64, f64) {
        let (g0, g) = (t.camera_pose(0), t.camera_pose(k));
        let y0 = g0.yaw();
        let (dx, dz) = (g.t[0] - g0.t[0], g.t[2] - g0.t[2]);
        let (c, s) = (y0.cos(), y0.sin());
        (
            c * dx - s * dz,
            s * dx + c * dz,
            crate::geometry::wrap_degrees((g.yaw() - y0).to_degrees()),
        )
    }

    #[test]
    fn with_true_depth_the_path_follows_a_synthetic_tour() {
        let t = Tour::new(Spec {
            actions: None,
            rooms: 3,
            ..tour(&[1], 5).spec
        })
        .unwrap();
        let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
        let (mut worst_yaw, mut worst_pos, mut travelled) = (0.0f64, 0.0f64, 0.0);
        for k in 0..t.frames.len() {
            let v = t.render(k);
            let e = vo.push(&v.rgb, Some(&v.depth), t.frames[k].t).unwrap();
            let (x, z, yaw) = relative(&t, k);
            if k > 0 {
                let (px, pz, _) = relative(&t, k - 1);
                travelled += (x - px).hypot(z - pz);
            }
            let dyaw = crate::geometry::wrap_degrees(e.pose.yaw().to_degrees() - yaw).abs();
            worst_yaw = worst_yaw.max(dyaw);
            worst_pos = worst_pos.max((e.pose.t[0] - x).hypot(e.pose.t[2] - z));
        }
        assert!(travelled > 3.0, "{travelled}");
        assert!(worst_yaw < 5.0, "heading off by {worst_yaw:.1} degrees");
        assert!(
            worst_pos < 0.1 * travelled,
            "position off by {worst_pos:.2} m of {travelled:.1} m"
        );
    }

    #[test]
    fn the_whole_image_shift_gives_the_turn_between_frames() {
        let t = tour(&[2, 3, 3], 4);
        let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
        let (mut checked, mut worst) = (0, 0.0f64);
        for k in 0..t.frames.len() {
            let v = t.render(k);
            let image = gray(&v.rgb, 320, 240).unwrap();
            if k > 0 {
                let turned = relative(&t, k).2 - relative(&t, k - 1).2;
                if let Some(r) = vo.image_turn(&image).unwrap() {
                    // As a camera pose: the inverse of the frame-to-frame motion.
                    let pose = to_pose(
                        &Motion {
                            r,
                            t: Vector3::zeros(),
                        }
                        .inverse(),
                    );
                    let got = pose.yaw().to_degrees();
                    worst = worst.max((got - turned).abs());
                    checked += 1;
                }
            }
            vo.previous = image;
        }
        assert!(
            checked + 2 >= t.frames.len(),
            "{checked} of {} frames",
            t.frames.len()
        );
        assert!(worst < 1.0, "off by {worst:.2} degrees");
    }

    #[test]
    fn a_turn_on_the_spot_is_a_pure_rotation() {
        let t = tour(&[2, 2, 2, 3], 3);
        let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
        let mut last = None;
        for k in 0..t.frames.len() {
            let v = t.render(k);
            last = Some(vo.push(&v.rgb, None, t.frames[k].t).unwrap());
        }
        let e = last.unwrap();
        // Three lefts and a right: 60° to the left, and no distance.
        assert!(
            (e.pose.yaw().to_degrees() - 60.0).abs() < 2.0,
            "{}",
            e.pose.yaw().to_degrees()
        );
        assert!(
            e.pose.t.iter().map(|x| x * x).sum::<f64>().sqrt() < 0.05,
            "{:?}",
            e.pose.t
        );
    }

    /// Frames half a second apart, a camera turning on the spot at 40–60° a second (20–30°
    /// between frames, far more than optical flow searches): the tracks are looked for again
    /// from where the whole image's shift puts them, and the turns add up to the true heading.
    /// Rooms, fields of view (60–90°), sizes and turning speeds vary.
    #[test]
    fn frames_far_apart_are_followed_through_a_turn() {
        let mut off = Vec::new();
        for seed in 1..=6u64 {
            let (w, h) = [(320, 240), (480, 360), (400, 300)][seed as usize % 3];
            let hfov = [60.0, 75.0, 90.0][(seed as usize / 2) % 3];
            let actions: &[u8] =
                [&[2, 2, 3, 2][..], &[3, 3, 2, 3], &[2, 3, 3, 3]][seed as usize % 3];
            let t = Tour::new(Spec {
                camera: Camera::from_hfov(w, h, hfov).unwrap(),
                fps: 2,
                motion: Walk {
                    turn_dps: [40.0, 50.0, 60.0][seed as usize % 3],
                    ..Walk::default()
                },
                ..tour(actions, seed).spec
            })
            .unwrap();
            let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
            let mut last = None;
            for k in 0..t.frames.len() {
                let v = t.render(k);
                last = Some(vo.push(&v.rgb, None, t.frames[k].t).unwrap());
            }
            let truth = relative(&t, t.frames.len() - 1).2;
            let got = last.unwrap().pose.yaw().to_degrees();
            let e = crate::geometry::wrap_degrees(got - truth);
            if e.abs() > 5.0 {
                off.push(format!(
                    "seed {seed} ({w}x{h}, {hfov}°): {got:+.1}° of {truth:+.1}°"
                ));
            }
        }
        assert!(off.is_empty(), "{off:?}");
    }

    /// A turn and a walk filmed with a channel's logo and a line of subtitles drawn over them
    /// (high-contrast marks that stay put on screen): the walk is found, not taken for a still
    /// camera filming a mover. The overlay is learnt in the turn, where the whole view slides
    /// under it.
    #[test]
    fn a_walk_under_a_logo_and_subtitles_is_found() {
        let mut short = Vec::new();
        for seed in 1..=3u64 {
            let t = tour(&[3, 3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1], seed);
            let (w, h) = (320usize, 240usize);
            // A logo top right (white stripes on a dark box), and a line of subtitles at the
            // bottom (white blocky letters outlined in black), as video editors draw them.
            let letter = |x: usize, y: usize| {
                (40..280).contains(&x)
                    && (205..221).contains(&y)
                    && (x / 5 * 7 + y / 4 * 3 + seed as usize) % 5 < 2
            };
            let paint = |x: usize, y: usize| -> Option<u8> {
                if (250..310).contains(&x) && (12..36).contains(&y) {
                    return Some(if (x / 4 + y / 6) % 2 == 0 { 250 } else { 30 });
                }
                if letter(x, y) {
                    return Some(250);
                }
                let outline = [(x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)]
                    .iter()
                    .any(|&(u, v)| letter(u, v));
                outline.then_some(10)
            };
            let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
            let mut last = None;
            for k in 0..t.frames.len() {
                let mut v = t.render(k);
                for y in 1..h - 1 {
                    for x in 1..w - 1 {
                        if let Some(g) = paint(x, y) {
                            v.rgb[3 * (y * w + x)..3 * (y * w + x) + 3].fill(g);
                        }
                    }
                }
                last = Some(vo.push(&v.rgb, None, t.frames[k].t).unwrap());
            }
            let (x, z, _) = relative(&t, t.frames.len() - 1);
            let truth = x.hypot(z);
            let got = last.unwrap().pose.t;
            let walked = got[0].hypot(got[2]);
            if walked < 0.5 * truth {
                short.push(format!("seed {seed}: {walked:.2} m of {truth:.2} m"));
            }
        }
        assert!(short.is_empty(), "{short:?}");
    }

    /// A hand-held camera stepping sideways (left or right, 0.2–0.4 m/s) is tracked in the
    /// direction it stepped, not taken for one turning on the spot: in 7 of these 10 rooms (in 2
    /// when only steps ahead were taken). Not yet in every room: where the walls are far, the floor's fit, which
    /// comes first, can take the step for a turn and a step ahead; and the heading still takes
    /// up part of the step (degrees to tens of degrees), so only the direction is held here.
    #[test]
    fn a_camera_stepping_sideways_moves_sideways() {
        use crate::geometry::{Pose, forward_xz};
        let seconds = 3.0;
        let mut wrong = Vec::new();
        for seed in 1..=10u64 {
            let speed = [0.3, -0.25, 0.4, -0.2, 0.35][seed as usize % 5];
            let t = tour(&[1], seed);
            let start = t.frames[0].pose;
            let y0 = start.yaw();
            // Right of the start's heading, on the floor plane.
            let right = forward_xz(y0 - std::f64::consts::FRAC_PI_2);
            let mut vo = Odometry::new(t.spec.camera, Options::default()).unwrap();
            let mut last = None;
            for k in 0..=(10.0 * seconds) as usize {
                let s = k as f64 / 10.0;
                let (dx, dz) = (right[0] * speed * s, right[1] * speed * s);
                let pose = Pose::from_yaw([start.t[0] + dx, start.t[1], start.t[2] + dz], y0);
                let v = crate::synth::render(&t.layout, &t.spec.camera, &pose, t.spec.eye_height);
                last = Some(vo.push(&v.rgb, None, s).unwrap());
            }
            let e = last.unwrap();
            // In the first frame's axes: x to the right, z backwards.
            let (x, z) = (e.pose.t[0] * speed.signum(), e.pose.t[2]);
            if !(x > 0.25 * speed.abs() * seconds && z.atan2(x).to_degrees().abs() < 30.0) {
                wrong.push(format!("seed {seed}: {:+.2} m to the right tracked at ({:+.2}, {z:+.2})", speed * seconds, e.pose.t[0]));
            }
        }
        assert!(wrong.len() <= 3, "{wrong:?}");
    }
}

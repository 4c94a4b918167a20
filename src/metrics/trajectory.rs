//! A tracked camera path against ground truth, scored as the `evo` package scores it: poses
//! associated by time, the estimate aligned to the truth (not at all, by a rigid motion, by a
//! similarity (Umeyama's method) or at the first pose), then the absolute trajectory error of the
//! positions (ATE), the relative pose error over a fixed number of frames (RPE, translation and
//! rotation), the ratio of the path lengths and the rotation error at the end; and, for
//! navigation, the heading: the yaw about the truth's up and the turn legs ([`super::heading`]).
//!
//! Orientations are compared in OpenCV's camera axes (x right, y down, z forward), those of TUM,
//! 7-Scenes and KITTI ground truth; vti's own poses (y up, looking along −z) are turned into them
//! on reading.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;

use super::heading;

/// A file that cannot be read as a trajectory, or trajectories that cannot be compared.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct TrajectoryError(String);

fn fail(path: &Path, line: usize, what: impl std::fmt::Display) -> TrajectoryError {
    TrajectoryError(format!("{}:{line}: {what}", path.display()))
}

/// Camera poses in time: camera-to-world, OpenCV camera axes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Seconds.
    pub t: Vec<f64>,
    /// Positions, metres.
    pub p: Vec<Vector3<f64>>,
    /// Orientations.
    pub r: Vec<Rotation3<f64>>,
}

impl Trajectory {
    fn push(&mut self, t: f64, p: Vector3<f64>, r: Rotation3<f64>) {
        self.t.push(t);
        self.p.push(p);
        self.r.push(r);
    }

    fn keep(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            t: ids.iter().map(|&i| self.t[i]).collect(),
            p: ids.iter().map(|&i| self.p[i]).collect(),
            r: ids.iter().map(|&i| self.r[i]).collect(),
        }
    }

    /// The length of the path through its positions, metres.
    pub fn length(&self) -> f64 {
        self.p.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// How a trajectory file is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// `timestamp tx ty tz qx qy qz qw` per line (TUM RGB-D), spaces or commas, `#` comments.
    Tum,
    /// The same fields as TUM with commas, after an optional header line.
    Csv,
    /// Twelve numbers per line, a 3×4 camera-to-world matrix row by row (KITTI); time from --fps.
    Kitti,
    /// A 7-Scenes folder of `frame-NNNNNN.pose.txt` 4×4 matrices; time from the frame number and --fps.
    SevenScenes,
    /// vti's own: `vti track --poses` lines, records with a `camera_path`, or the truth of a
    /// `vti synth` tour (VIDEO.gt.json).
    Vti,
}

impl Format {
    /// The format a truth file's name suggests: a folder is 7-Scenes', `.csv` CSV, `.json` and
    /// `.jsonl` vti's own, anything else TUM's.
    pub fn of_path(path: &Path) -> Format {
        let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase());
        match ext.as_deref() {
            _ if path.is_dir() => Format::SevenScenes,
            Some("csv") => Format::Csv,
            Some("json" | "jsonl") => Format::Vti,
            _ => Format::Tum,
        }
    }
}

/// A vti camera path (seconds, and camera poses in vti's axes) as a trajectory.
pub fn from_vti<'a>(points: impl IntoIterator<Item = (f64, &'a crate::geometry::Pose)>) -> Trajectory {
    let mut out = Trajectory::default();
    for (t, pose) in points {
        out.push(t, Vector3::from(pose.t), from_vti_axes(rotation(pose.q)));
    }
    out
}

/// OpenCV's camera axes from vti's (a half turn about x).
fn from_vti_axes(r: Rotation3<f64>) -> Rotation3<f64> {
    r * Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))
}

fn rotation(q: [f64; 4]) -> Rotation3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])).to_rotation_matrix()
}

fn numbers(path: &Path, line: usize, text: &str) -> Result<Vec<f64>, TrajectoryError> {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| fail(path, line, format!("not a number: {s:?}"))))
        .collect()
}

/// A 3×4 or 4×4 matrix's rotation (re-orthonormalised) and translation.
fn rigid(m: &[f64]) -> (Rotation3<f64>, Vector3<f64>) {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    (
        Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity()),
        Vector3::new(m[3], m[7], m[11]),
    )
}

/// Reads a trajectory; `fps` times formats without timestamps (KITTI, 7-Scenes, vti poses
/// without `t`).
pub fn read(path: &Path, format: Format, fps: f64) -> Result<Trajectory, TrajectoryError> {
    let mut out = Trajectory::default();
    if format == Format::SevenScenes {
        return read_seven_scenes(path, fps);
    }
    let text = std::fs::read_to_string(path).map_err(|e| fail(path, 0, e))?;
    for (i, raw) in text.lines().enumerate() {
        let (n, line) = (i + 1, raw.trim());
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        match format {
            Format::Tum | Format::Csv => {
                if format == Format::Csv && out.t.is_empty() && line.starts_with(|c: char| c.is_alphabetic()) {
                    continue;
                }
                let v = numbers(path, n, line)?;
                if v.len() != 8 {
                    return Err(fail(path, n, format!("{} numbers, not 8 (t x y z qx qy qz qw)", v.len())));
                }
                out.push(v[0], Vector3::new(v[1], v[2], v[3]), rotation([v[4], v[5], v[6], v[7]]));
            }
            Format::Kitti => {
                let v = numbers(path, n, line)?;
                if v.len() != 12 {
                    return Err(fail(path, n, format!("{} numbers, not 12 (a 3x4 matrix)", v.len())));
                }
                let (r, p) = rigid(&v);
                out.push(out.t.len() as f64 / fps, p, r);
            }
            Format::Vti => read_vti_line(path, n, line, fps, &mut out)?,
            Format::SevenScenes => unreachable!("read above"),
        }
    }
    if out.t.is_empty() {
        return Err(TrajectoryError(format!("{}: no poses", path.display())));
    }
    Ok(out)
}

fn read_vti_line(path: &Path, n: usize, line: &str, fps: f64, out: &mut Trajectory) -> Result<(), TrajectoryError> {
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| fail(path, n, e))?;
    let points: Vec<serde_json::Value> = match v.get("camera_path").or_else(|| v.get("frames")) {
        // A record: its path, once (a file of several records gives the first one's); or the
        // truth `vti synth` writes beside a tour (VIDEO.gt.json), its frames.
        Some(serde_json::Value::Array(a)) if out.t.is_empty() => a.clone(),
        Some(_) => return Ok(()),
        None => vec![v],
    };
    /// A line of `vti track --poses`, or a point of a record's `camera_path`.
    #[derive(serde::Deserialize)]
    struct Point {
        t: Option<f64>,
        frame: Option<u64>,
        pose: crate::geometry::Pose,
    }
    for p in points {
        let point: Point =
            serde_json::from_value(p).map_err(|e| fail(path, n, format!("not a camera pose ({e})")))?;
        let t = match (point.t, point.frame) {
            (Some(t), _) => t,
            (None, Some(f)) => f as f64 / fps,
            (None, None) => return Err(fail(path, n, "a pose without t or frame")),
        };
        out.push(t, Vector3::from(point.pose.t), from_vti_axes(rotation(point.pose.q)));
    }
    Ok(())
}

fn read_seven_scenes(dir: &Path, fps: f64) -> Result<Trajectory, TrajectoryError> {
    let mut files: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .map_err(|e| fail(dir, 0, e))?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let index = name.strip_prefix("frame-")?.strip_suffix(".pose.txt")?.parse().ok()?;
            Some((index, e.path()))
        })
        .collect();
    files.sort();
    let mut out = Trajectory::default();
    for (index, file) in files {
        let text = std::fs::read_to_string(&file).map_err(|e| fail(&file, 0, e))?;
        let v = numbers(&file, 1, &text)?;
        if v.len() != 16 {
            return Err(fail(&file, 1, format!("{} numbers, not 16 (a 4x4 matrix)", v.len())));
        }
        let (r, p) = rigid(&v);
        out.push(index as f64 / fps, p, r);
    }
    if out.t.is_empty() {
        return Err(TrajectoryError(format!("{}: no frame-NNNNNN.pose.txt files", dir.display())));
    }
    Ok(out)
}

/// Pairs the poses of two trajectories whose times (the estimate's shifted by `offset`) are
/// within `max_diff` seconds: each pose of the shorter is matched to the nearest of the longer,
/// as evo's `associate_trajectories` does. Returns (estimate, truth), pose for pose.
pub fn associate(est: &Trajectory, gt: &Trajectory, max_diff: f64, offset: f64) -> (Trajectory, Trajectory) {
    let est_longer = est.t.len() > gt.t.len();
    let (short, long, shift) = if est_longer { (gt, est, offset) } else { (est, gt, -offset) };
    let (mut ids_short, mut ids_long) = (Vec::new(), Vec::new());
    let sorted = long.t.windows(2).all(|w| w[0] <= w[1]);
    let distance = |j: usize, t: f64| ((long.t[j] + shift) - t).abs();
    for (i, &t) in short.t.iter().enumerate() {
        // The nearest time: by bisection when the times are in order (they nearly always are),
        // else by a scan; the first of equally near ones either way, as evo's argmin takes.
        let candidates: Vec<usize> = if sorted {
            let k = long.t.partition_point(|&u| u + shift < t);
            (k.saturating_sub(1)..(k + 1).min(long.t.len())).collect()
        } else {
            (0..long.t.len()).collect()
        };
        let (j, d) = candidates
            .into_iter()
            .map(|j| (j, distance(j, t)))
            .fold((0, f64::INFINITY), |best, x| if x.1 < best.1 { x } else { best });
        if d <= max_diff {
            ids_short.push(i);
            ids_long.push(j);
        }
    }
    let (s, l) = (short.keep(&ids_short), long.keep(&ids_long));
    if est_longer { (l, s) } else { (s, l) }
}

/// The similarity (rotation `r`, translation `t`, scale `c`) taking points `x` closest to `y`
/// in the least-squares sense (Umeyama 1991); scale 1 unless `with_scale`.
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>], with_scale: bool) -> (Rotation3<f64>, Vector3<f64>, f64) {
    let n = x.len() as f64;
    let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n;
    let (mx, my) = (mean(x), mean(y));
    let sigma_x = x.iter().map(|p| (p - mx).norm_squared()).sum::<f64>() / n;
    let cov: Matrix3<f64> = x.iter().zip(y).map(|(a, b)| (b - my) * (a - mx).transpose()).sum::<Matrix3<f64>>() / n;
    let svd = cov.svd(true, true);
    // Both are computed when asked for, as here.
    let (u, vt) = (svd.u.expect("u was asked for"), svd.v_t.expect("v_t was asked for"));
    let mut s = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * vt;
    // An estimate that never moves has no scale to fit: it is left at its own.
    let c = if with_scale && sigma_x > 1e-18 {
        (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / sigma_x
    } else {
        1.0
    };
    (Rotation3::from_matrix_unchecked(r), my - c * r * mx, c)
}

/// How the estimate is aligned to the truth before scoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Align {
    /// Not at all.
    None,
    /// By the rigid motion that fits the positions best.
    Se3,
    /// By the similarity that fits them best (monocular tracking has no scale).
    Sim3,
    /// By the motion that puts the first pose on the truth's.
    Origin,
}

/// Summary statistics of errors, as evo reports them (std is the population's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Standard deviation (of the population).
    pub std: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
}

impl Stats {
    pub(crate) fn of(e: &[f64]) -> Stats {
        let n = e.len().max(1) as f64;
        let sse: f64 = e.iter().map(|x| x * x).sum();
        let mean = e.iter().sum::<f64>() / n;
        let mut sorted = e.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = match sorted.len() {
            0 => f64::NAN,
            k if k % 2 == 1 => sorted[k / 2],
            k => 0.5 * (sorted[k / 2 - 1] + sorted[k / 2]),
        };
        Stats {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
            min: sorted.first().copied().unwrap_or(f64::NAN),
            max: sorted.last().copied().unwrap_or(f64::NAN),
            sse,
        }
    }
}

/// What the RPE's step counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeltaUnit {
    /// Associated poses.
    Frames,
    /// Metres walked along the aligned estimate, as evo's `--delta_unit m`.
    Metres,
    /// Seconds of the estimate's time.
    Seconds,
}

/// How to score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// The alignment.
    pub align: Align,
    /// Association tolerance, seconds.
    pub max_diff: f64,
    /// Added to the estimate's times.
    pub offset: f64,
    /// RPE over pairs this far apart, in `delta_unit`s.
    pub delta: f64,
    /// What `delta` counts.
    pub delta_unit: DeltaUnit,
    /// The truth's up direction, for the heading (`None`: the mean of its cameras' up axes).
    pub up: Option<Vector3<f64>>,
}

/// The scores of an estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    /// Associated pose pairs.
    pub pairs: usize,
    /// The alignment used.
    pub align: Align,
    /// The alignment's scale (1 but for sim3).
    pub scale: f64,
    /// Absolute trajectory error of the positions, metres.
    pub ate: Stats,
    /// Relative pose error over `delta` poses: translation, metres.
    pub rpe_translation: Stats,
    /// Relative pose error over `delta` poses: rotation, degrees.
    pub rpe_rotation_deg: Stats,
    /// The RPE's step.
    pub delta: f64,
    /// What it counts.
    pub delta_unit: DeltaUnit,
    /// The truth's path length over the associated poses, metres.
    pub length: f64,
    /// The aligned estimate's, metres.
    pub estimate_length: f64,
    /// The rotation between the last poses, degrees, after alignment.
    pub final_rotation_deg: f64,
    /// The yaw about up, and the turns.
    pub heading: Heading,
    /// The truth's positions and the aligned estimate's, pose for pose (for the picture).
    #[serde(skip)]
    pub paths: (Vec<Vector3<f64>>, Vec<Vector3<f64>>),
}

/// How an estimate's heading compares with the truth's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Heading {
    /// The truth's up direction, in its world.
    pub up: [f64; 3],
    /// |yaw error| at each pose, degrees, both yaws counted from the first pose.
    pub error_deg: Stats,
    /// The signed yaw error at the last pose, degrees (the estimate's net turn less the truth's).
    pub final_deg: f64,
    /// The truth's net yaw, degrees.
    pub truth_net_deg: f64,
    /// The estimate's.
    pub estimate_net_deg: f64,
    /// The truth's legs, degrees, left positive.
    pub truth_legs_deg: Vec<f64>,
    /// The estimate's.
    pub estimate_legs_deg: Vec<f64>,
    /// Yaws over time for plotting: (t, truth, estimate), degrees from the first pose.
    #[serde(skip)]
    pub series: Vec<(f64, f64, f64)>,
}

/// The heading of `est` against `gt` (associated pose for pose; orientations camera-to-world in
/// OpenCV axes). The estimate is turned so that its first orientation is the truth's, however
/// its positions were aligned: a camera turning on the spot has positions too close together to
/// fix a rotation, and an instruction's turns are counted from where the walk starts. Both yaws
/// are about `up` (the truth's world; its [`heading::mean_up`] when `None`).
pub fn compare_heading(t: &[f64], est: &[Rotation3<f64>], gt: &[Rotation3<f64>], up: Option<Vector3<f64>>) -> Heading {
    let up = up.and_then(|u| u.try_normalize(1e-12)).unwrap_or_else(|| heading::mean_up(gt));
    let start = gt[0] * est[0].inverse();
    let turned: Vec<Rotation3<f64>> = est.iter().map(|r| start * r).collect();
    let (ye, yg) = (heading::yaws(&turned, &up), heading::yaws(gt, &up));
    let rel = |y: &[f64]| y.iter().map(|v| (v - y[0]).to_degrees()).collect::<Vec<f64>>();
    let (ye, yg) = (rel(&ye), rel(&yg));
    let errors: Vec<f64> = ye.iter().zip(&yg).map(|(a, b)| (a - b).abs()).collect();
    let last = ye.len() - 1;
    let radians = |y: &[f64]| y.iter().map(|v| v.to_radians()).collect::<Vec<f64>>();
    Heading {
        up: [up.x, up.y, up.z],
        error_deg: Stats::of(&errors),
        final_deg: ye[last] - yg[last],
        truth_net_deg: yg[last],
        estimate_net_deg: ye[last],
        truth_legs_deg: heading::legs(t, &radians(&yg)),
        estimate_legs_deg: heading::legs(t, &radians(&ye)),
        series: t.iter().zip(yg.iter().zip(&ye)).map(|(&t, (&g, &e))| (t, g, e)).collect(),
    }
}

fn angle_deg(r: &Rotation3<f64>) -> f64 {
    ((r.matrix().trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Scores `est` against `gt`.
pub fn score(est: &Trajectory, gt: &Trajectory, opts: &Options) -> Result<Score, TrajectoryError> {
    let (mut est, gt) = associate(est, gt, opts.max_diff, opts.offset);
    if est.t.len() < 3 {
        return Err(TrajectoryError(format!(
            "{} poses matched in time (within {} s): too few to score; check the times, --max-diff and --offset",
            est.t.len(),
            opts.max_diff
        )));
    }
    let frames = opts.delta_unit == DeltaUnit::Frames;
    if !(opts.delta > 0.0) || (frames && (opts.delta.fract() != 0.0 || opts.delta >= est.t.len() as f64)) {
        return Err(TrajectoryError(format!("--delta {} for {} matched poses", opts.delta, est.t.len())));
    }
    let (r, t, c) = match opts.align {
        Align::None => (Rotation3::identity(), Vector3::zeros(), 1.0),
        Align::Se3 | Align::Sim3 => umeyama(&est.p, &gt.p, opts.align == Align::Sim3),
        Align::Origin => {
            let r = gt.r[0] * est.r[0].inverse();
            (r, gt.p[0] - r * est.p[0], 1.0)
        }
    };
    for (p, q) in est.p.iter_mut().zip(est.r.iter_mut()) {
        *p = r * (c * *p) + t;
        *q = r * *q;
    }
    let ate: Vec<f64> = est.p.iter().zip(&gt.p).map(|(a, b)| (a - b).norm()).collect();
    // Relative motions between poses `delta` apart, the estimate's against the truth's: as evo
    // pairs them, ids 0, delta, 2·delta, … (frames) or each pose where the estimate has walked
    // `delta` metres since the last (metres), and each with the next.
    let ids: Vec<usize> = match opts.delta_unit {
        DeltaUnit::Frames => (0..est.t.len()).step_by(opts.delta as usize).collect(),
        DeltaUnit::Metres => {
            let (mut ids, mut walked) = (vec![0], 0.0);
            for i in 1..est.p.len() {
                walked += (est.p[i] - est.p[i - 1]).norm();
                if walked >= opts.delta {
                    ids.push(i);
                    walked = 0.0;
                }
            }
            ids
        }
        DeltaUnit::Seconds => {
            let mut ids = vec![0];
            for i in 1..est.t.len() {
                if est.t[i] - est.t[ids[ids.len() - 1]] >= opts.delta - 1e-9 {
                    ids.push(i);
                }
            }
            ids
        }
    };
    if ids.len() < 2 {
        return Err(TrajectoryError(format!(
            "--delta {} {}: no pair of poses that far apart",
            opts.delta,
            serde_json::to_value(opts.delta_unit).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default()
        )));
    }
    let (mut rpe_t, mut rpe_r) = (Vec::new(), Vec::new());
    for w in ids.windows(2) {
        let (i, j) = (w[0], w[1]);
        let rel = |tr: &Trajectory| (tr.r[i].inverse() * tr.r[j], tr.r[i].inverse() * (tr.p[j] - tr.p[i]));
        let ((qr, qt), (pr, pt)) = (rel(&gt), rel(&est));
        let er = qr.inverse() * pr;
        let et = qr.inverse() * (pt - qt);
        rpe_t.push(et.norm());
        rpe_r.push(angle_deg(&er));
    }
    let last = est.t.len() - 1;
    Ok(Score {
        pairs: est.t.len(),
        align: opts.align,
        scale: c,
        ate: Stats::of(&ate),
        rpe_translation: Stats::of(&rpe_t),
        rpe_rotation_deg: Stats::of(&rpe_r),
        delta: opts.delta,
        delta_unit: opts.delta_unit,
        length: gt.length(),
        estimate_length: est.length(),
        final_rotation_deg: angle_deg(&(gt.r[last].inverse() * est.r[last])),
        heading: compare_heading(&gt.t, &est.r, &gt.r, opts.up),
        paths: (gt.p.clone(), est.p.clone()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn helix(n: usize) -> Trajectory {
        let mut t = Trajectory::default();
        for i in 0..n {
            let a = i as f64 * 0.1;
            t.push(i as f64 * 0.05, Vector3::new(a.cos(), 0.1 * a, a.sin()), Rotation3::from_euler_angles(0.1 * a, a, 0.0));
        }
        t
    }

    #[test]
    fn a_similar_copy_aligns_back_exactly() {
        let gt = helix(50);
        let (r, t, c) = (Rotation3::from_euler_angles(0.3, -1.1, 0.5), Vector3::new(2.0, -1.0, 0.5), 0.4);
        let mut est = gt.clone();
        for (p, q) in est.p.iter_mut().zip(est.r.iter_mut()) {
            *p = r * (c * *p) + t;
            *q = r * *q;
        }
        let opts = Options { align: Align::Sim3, max_diff: 0.01, offset: 0.0, delta: 1.0, delta_unit: DeltaUnit::Frames, up: None };
        let s = score(&est, &gt, &opts).unwrap();
        // (Angles near zero come from an arccos, as evo's do: exact to about 1e-6 degrees.)
        assert!(s.ate.max < 1e-9 && s.rpe_rotation_deg.max < 1e-5, "{s:?}");
        assert!((s.scale - 1.0 / c).abs() < 1e-9);
        assert!((s.estimate_length / s.length - 1.0).abs() < 1e-9);
        // Without scale the shape cannot be fitted; without alignment not even its place.
        let se3 = score(&est, &gt, &Options { align: Align::Se3, ..opts }).unwrap();
        let none = score(&est, &gt, &Options { align: Align::None, ..opts }).unwrap();
        assert!(se3.ate.rmse > 0.1 && none.ate.rmse > se3.ate.rmse);
        // RPE's rotation does not depend on the world frame, the first pose's alignment neither.
        assert!(none.rpe_rotation_deg.max < 1e-5);
    }

    #[test]
    fn association_pairs_the_nearest_times_within_the_tolerance() {
        let gt = helix(10);
        let mut est = helix(10);
        est.t.iter_mut().for_each(|t| *t += 0.003);
        est.t[4] += 1.0;
        let (e, g) = associate(&est, &gt, 0.01, 0.0);
        assert_eq!(e.t.len(), 9);
        assert!(e.t.iter().zip(&g.t).all(|(a, b)| (a - b).abs() < 0.004));
        let (e, _) = associate(&est, &gt, 0.01, -0.003);
        assert_eq!(e.t.len(), 9);
    }

    #[test]
    fn stats_are_evos() {
        let s = Stats::of(&[1.0, 2.0, 4.0, 3.0]);
        assert_eq!((s.mean, s.median, s.min, s.max, s.sse), (2.5, 2.5, 1.0, 4.0, 30.0));
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-12 && (s.std - 1.25f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn vti_axes_turn_into_opencvs() {
        // vti's camera looks along −z with y up; OpenCV's along +z with y down: the same view.
        let r = from_vti_axes(Rotation3::identity());
        assert!((r * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert!((r * Vector3::y() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    fn turning_about_z(yaw_deg: &[f64]) -> Vec<Rotation3<f64>> {
        // OpenCV camera axes in a z-up world: a level camera looking along world x, turned
        // about world z (counter-clockwise seen from above, positive).
        let base = Rotation3::from_matrix_unchecked(Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
        yaw_deg.iter().map(|y| Rotation3::from_axis_angle(&Vector3::z_axis(), y.to_radians()) * base).collect()
    }

    #[test]
    fn heading_error_is_counted_from_the_first_pose() {
        let gt = turning_about_z(&[0.0, 30.0, 60.0, 90.0]);
        // The estimate's world is another one (a quarter turn about x away), and it turns 10 %
        // too little.
        let other = Rotation3::from_euler_angles(1.2, 0.3, -0.7);
        let est: Vec<Rotation3<f64>> =
            turning_about_z(&[0.0, 27.0, 54.0, 81.0]).iter().map(|r| other * r).collect();
        let t = [0.0, 1.0, 2.0, 3.0];
        let h = compare_heading(&t, &est, &gt, Some(Vector3::z()));
        assert!((h.final_deg + 9.0).abs() < 1e-9, "{h:?}");
        assert!((h.error_deg.max - 9.0).abs() < 1e-9 && (h.truth_net_deg - 90.0).abs() < 1e-9);
    }
}

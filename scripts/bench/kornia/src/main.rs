//! kornia-rs against OpenCV for the pieces of `vti track`: corners, pyramidal Lucas–Kanade, the
//! five-point essential matrix, and (for frames far apart) ORB matching. Each is timed on real
//! frames and its rotation scored against the sequence's ground truth.
//!
//! Usage: bench-kornia FRAMES_DIR TRUTH_CSV FX,FY,CX,CY [STEP] [WIDE]
//!
//! FRAMES_DIR holds grey PNGs in frame order (row i of TRUTH_CSV, `t,x,y,z,qx,qy,qz,qw` camera to
//! world in OpenCV axes, is frame i). Near pairs are STEP frames apart (default 3: 10 fps of a
//! 30 fps video), wide pairs WIDE apart (default 30: 1 fps). Prints one JSON object.

use std::time::Instant;

use kornia_3d::pose::{
    EssentialNister5ptSolver, RansacParams, TwoViewEstimator, decompose_essential,
    ransac_essential_5pt,
};
use kornia_algebra::{Mat3F64, Vec2F64};
use kornia_image::{Image, ImageSize};
use kornia_imgproc::features::{FastDetector, OrbDetector, OrbMatchConfig, match_orb_descriptors};
use kornia_imgproc::optical_flow_pyr_lk::{PyrLKParams, calc_optical_flow_pyr_lk};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use opencv::core::{self, DMatch, KeyPoint, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

struct Frame {
    w: usize,
    h: usize,
    grey: Vec<u8>,
    mat: Mat,
}

#[derive(Default)]
struct Stat {
    ms: Vec<f64>,
    err_deg: Vec<f64>,
    count: Vec<f64>,
    failed: usize,
}

impl Stat {
    fn json(&self) -> serde_json::Value {
        let q = |v: &[f64], p: f64| {
            if v.is_empty() {
                return f64::NAN;
            }
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            s[((s.len() - 1) as f64 * p).round() as usize]
        };
        serde_json::json!({
            "runs": self.ms.len(),
            "ms_median": q(&self.ms, 0.5),
            "err_deg_median": q(&self.err_deg, 0.5),
            "err_deg_p90": q(&self.err_deg, 0.9),
            "count_median": q(&self.count, 0.5),
            "failed": self.failed,
        })
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench-kornia: {e}");
        std::process::exit(1);
    }
}

fn run() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: bench-kornia FRAMES_DIR TRUTH_CSV FX,FY,CX,CY [STEP] [WIDE]".into());
    }
    let k: Vec<f64> = args[3].split(',').map(str::parse).collect::<Result<_, _>>()?;
    let [fx, fy, cx, cy] = k[..] else {
        return Err("intrinsics are FX,FY,CX,CY".into());
    };
    let step: usize = args.get(4).map_or(Ok(3), |s| s.parse())?;
    let wide: usize = args.get(5).map_or(Ok(30), |s| s.parse())?;
    let frames = load_frames(&args[1])?;
    let truth = load_truth(&args[2])?;
    let n = frames.len().min(truth.len());
    let kmat = Mat::from_slice_2d(&[[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])?;
    let kk = Mat3F64::from_cols_array(&[fx, 0.0, 0.0, 0.0, fy, 0.0, cx, cy, 1.0]);
    // The true rotation taking points from camera i's frame into camera j's.
    let relative = |i: usize, j: usize| truth[j].inverse() * truth[i];

    let names = [
        "corners_opencv_gftt",
        "corners_kornia_fast",
        "lk_opencv",
        "lk_kornia",
        "lk_agreement_px",
        "essential_opencv",
        "essential_opencv_far",
        "essential_kornia_5pt",
        "essential_kornia_twoview",
        "wide_lk_opencv",
        "wide_orb_opencv",
        "wide_orb_kornia",
    ];
    let mut stats: Vec<Stat> = names.iter().map(|_| Stat::default()).collect();
    let idx = |name: &str| names.iter().position(|n| *n == name).unwrap();

    for i in (0..n.saturating_sub(step)).step_by(step) {
        let (a, b) = (&frames[i], &frames[i + step]);
        let size = ImageSize {
            width: a.w,
            height: a.h,
        };

        let t = Instant::now();
        let corners = gftt(&a.mat, a.w.max(a.h))?;
        push_time(&mut stats[idx("corners_opencv_gftt")], t, corners.len());

        let ka = Image::<u8, 1>::new(size, a.grey.clone())?;
        let t = Instant::now();
        let mut fast = FastDetector::new(size, 10.0 / 255.0, 9, (a.w.max(a.h) / 80).max(4))?;
        fast.compute_corner_response_u8(&ka);
        let found = fast.extract_keypoints_top_k(500)?;
        push_time(&mut stats[idx("corners_kornia_fast")], t, found.len());

        let t = Instant::now();
        let cv = lk_opencv(&a.mat, &b.mat, &corners)?;
        push_time(&mut stats[idx("lk_opencv")], t, cv.iter().flatten().count());

        let fa = to_f32(a, size)?;
        let fb = to_f32(b, size)?;
        let t = Instant::now();
        let ko = lk_kornia(&fa, &fb, &corners)?;
        push_time(&mut stats[idx("lk_kornia")], t, ko.iter().flatten().count());
        let gaps: Vec<f64> = cv
            .iter()
            .zip(&ko)
            .filter_map(|(p, q)| {
                let (p, q) = ((*p)?, (*q)?);
                Some(((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64))
            })
            .collect();
        let s = &mut stats[idx("lk_agreement_px")];
        s.count.push(gaps.len() as f64);
        s.err_deg.extend(gaps);

        // Both essential matrices get the corners OpenCV's LK tracked: this compares solvers.
        let (p1, p2): (Vec<[f32; 2]>, Vec<[f32; 2]>) = corners
            .iter()
            .zip(&cv)
            .filter_map(|(p, q)| Some((*p, (*q)?)))
            .unzip();
        let truth_r = relative(i, i + step);
        if p1.len() < 30 {
            for name in ["essential_opencv", "essential_opencv_far", "essential_kornia_5pt", "essential_kornia_twoview"] {
                stats[idx(name)].failed += 1;
            }
            continue;
        }
        let t = Instant::now();
        let r = essential_opencv(&p1, &p2, &kmat, 50.0)?;
        score(&mut stats[idx("essential_opencv")], t, r, &truth_r);
        let t = Instant::now();
        let r = essential_opencv(&p1, &p2, &kmat, 1e4)?;
        score(&mut stats[idx("essential_opencv_far")], t, r, &truth_r);

        let x1: Vec<Vec2F64> = p1.iter().map(|p| Vec2F64::new(p[0] as f64, p[1] as f64)).collect();
        let x2: Vec<Vec2F64> = p2.iter().map(|p| Vec2F64::new(p[0] as f64, p[1] as f64)).collect();
        let params = RansacParams {
            max_iterations: 1000,
            threshold: 1.0,
            min_inliers: 8,
            random_seed: Some(7),
            refit: false,
        };
        let t = Instant::now();
        let r = essential_kornia(&x1, &x2, &kk, &params);
        score(&mut stats[idx("essential_kornia_5pt")], t, r, &truth_r);

        let estimator = TwoViewEstimator::builder()
            .epipolar_solver(EssentialNister5ptSolver { ransac: params })
            .build();
        let t = Instant::now();
        let r = estimator
            .estimate(&x1, &x2, &kk, &kk)
            .ok()
            .map(|r| (mat3(&r.rotation), r.inliers.iter().filter(|&&b| b).count()));
        score(&mut stats[idx("essential_kornia_twoview")], t, r, &truth_r);
    }

    // Frames a second apart: what a time-lapse tour gives.
    let mut orb_cv = opencv::features2d::ORB::create_def()?;
    orb_cv.set_max_features(1000)?;
    let mut orb_k = OrbDetector::new();
    orb_k.n_keypoints = 1000;
    for i in (0..n.saturating_sub(wide)).step_by(wide / 2) {
        let (a, b) = (&frames[i], &frames[i + wide]);
        let truth_r = relative(i, i + wide);

        let t = Instant::now();
        let corners = gftt(&a.mat, a.w.max(a.h))?;
        let cv = lk_opencv(&a.mat, &b.mat, &corners)?;
        let (p1, p2): (Vec<[f32; 2]>, Vec<[f32; 2]>) = corners
            .iter()
            .zip(&cv)
            .filter_map(|(p, q)| Some((*p, (*q)?)))
            .unzip();
        let r = if p1.len() >= 8 { essential_opencv(&p1, &p2, &kmat, 50.0)? } else { None };
        score(&mut stats[idx("wide_lk_opencv")], t, r, &truth_r);

        let t = Instant::now();
        let (p1, p2) = orb_opencv(&mut orb_cv, &a.mat, &b.mat)?;
        let r = if p1.len() >= 8 { essential_opencv(&p1, &p2, &kmat, 50.0)? } else { None };
        score(&mut stats[idx("wide_orb_opencv")], t, r, &truth_r);

        let size = ImageSize {
            width: a.w,
            height: a.h,
        };
        let t = Instant::now();
        let fa = orb_k.detect_and_extract_u8(&Image::<u8, 1>::new(size, a.grey.clone())?)?;
        let fb = orb_k.detect_and_extract_u8(&Image::<u8, 1>::new(size, b.grey.clone())?)?;
        let m = match_orb_descriptors(
            &fa.orientations,
            &fa.descriptors,
            &fb.orientations,
            &fb.descriptors,
            OrbMatchConfig::default(),
        );
        let p1: Vec<[f32; 2]> = m.iter().map(|&(i, _)| fa.keypoints_xy[i]).collect();
        let p2: Vec<[f32; 2]> = m.iter().map(|&(_, j)| fb.keypoints_xy[j]).collect();
        let r = if p1.len() >= 8 { essential_opencv(&p1, &p2, &kmat, 50.0)? } else { None };
        score(&mut stats[idx("wide_orb_kornia")], t, r, &truth_r);
    }

    let mut out = serde_json::Map::new();
    out.insert("frames".into(), n.into());
    out.insert("step".into(), step.into());
    out.insert("wide".into(), wide.into());
    out.insert("opencv".into(), core::get_version_string()?.into());
    for (name, s) in names.iter().zip(&stats) {
        out.insert((*name).into(), s.json());
    }
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}

fn push_time(s: &mut Stat, t: Instant, count: usize) {
    s.ms.push(t.elapsed().as_secs_f64() * 1e3);
    s.count.push(count as f64);
}

/// Records a rotation estimate's time, inliers and angle from the truth.
fn score(s: &mut Stat, t: Instant, r: Option<(Matrix3<f64>, usize)>, truth: &Rotation3<f64>) {
    s.ms.push(t.elapsed().as_secs_f64() * 1e3);
    match r {
        Some((r, inliers)) => {
            let r = Rotation3::from_matrix(&r);
            s.err_deg.push((truth.inverse() * r).angle().to_degrees());
            s.count.push(inliers as f64);
        }
        None => s.failed += 1,
    }
}

fn load_frames(dir: &str) -> Res<Vec<Frame>> {
    let mut paths: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let img = image::open(p)?.to_luma8();
            let (w, h) = (img.width() as usize, img.height() as usize);
            let grey = img.into_raw();
            let mat = Mat::new_rows_cols_with_data(h as i32, w as i32, &grey)?.try_clone()?;
            Ok(Frame { w, h, grey, mat })
        })
        .collect()
}

fn load_truth(path: &str) -> Res<Vec<Rotation3<f64>>> {
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>()?;
            if v.len() < 8 {
                return Err(format!("{path}: a row needs t,x,y,z,qx,qy,qz,qw").into());
            }
            let q = nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]);
            Ok(UnitQuaternion::from_quaternion(q).to_rotation_matrix())
        })
        .collect()
}

/// vti's corner detector (`tracker.rs`, `start_keyframe`).
fn gftt(image: &Mat, side: usize) -> Res<Vec<[f32; 2]>> {
    let mut corners = Vector::<Point2f>::new();
    let min_distance = (side as f64 / 80.0).max(4.0);
    opencv::imgproc::good_features_to_track(
        image,
        &mut corners,
        500,
        0.001,
        min_distance,
        &core::no_array(),
        5,
        false,
        0.04,
    )?;
    Ok(corners.iter().map(|p| [p.x, p.y]).collect())
}

/// vti's tracking step (`tracker.rs`, `follow`): forward and back, kept when they agree to 1 px.
fn lk_opencv(a: &Mat, b: &Mat, pts: &[[f32; 2]]) -> Res<Vec<Option<[f32; 2]>>> {
    let lk = |a: &Mat, b: &Mat, from: &Vector<Point2f>| -> Res<(Vector<Point2f>, Vector<u8>)> {
        let (mut to, mut status, mut err) = (Vector::new(), Vector::new(), Vector::<f32>::new());
        opencv::video::calc_optical_flow_pyr_lk(
            a,
            b,
            from,
            &mut to,
            &mut status,
            &mut err,
            Size::new(21, 21),
            3,
            TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01)?,
            0,
            1e-4,
        )?;
        Ok((to, status))
    };
    let from: Vector<Point2f> = pts.iter().map(|p| Point2f::new(p[0], p[1])).collect();
    let (to, ok) = lk(a, b, &from)?;
    let (back, ok_back) = lk(b, a, &to)?;
    Ok((0..pts.len())
        .map(|k| {
            let (p, q, r) = (from.get(k).ok()?, to.get(k).ok()?, back.get(k).ok()?);
            let good = ok.get(k).ok()? == 1
                && ok_back.get(k).ok()? == 1
                && (p.x - r.x).hypot(p.y - r.y) < 1.0;
            good.then_some([q.x, q.y])
        })
        .collect())
}

fn to_f32(f: &Frame, size: ImageSize) -> Res<Image<f32, 1>> {
    Ok(Image::new(size, f.grey.iter().map(|&v| v as f32).collect())?)
}

/// The same step with kornia's pyramidal LK (21 x 21 window, 3 levels, 30 iterations, 0.01).
fn lk_kornia(a: &Image<f32, 1>, b: &Image<f32, 1>, pts: &[[f32; 2]]) -> Res<Vec<Option<[f32; 2]>>> {
    let params = PyrLKParams::default();
    let fwd = calc_optical_flow_pyr_lk(a, b, pts, None, &params)?;
    let back = calc_optical_flow_pyr_lk(b, a, &fwd.next_pts, None, &params)?;
    let (w, h) = (a.width() as f32, a.height() as f32);
    Ok((0..pts.len())
        .map(|k| {
            let (p, q, r) = (pts[k], fwd.next_pts[k], back.next_pts[k]);
            let inside = q[0] >= 0.0 && q[1] >= 0.0 && q[0] < w && q[1] < h;
            let good = fwd.status[k] == 1
                && back.status[k] == 1
                && inside
                && (p[0] - r[0]).hypot(p[1] - r[1]) < 1.0;
            good.then_some(q)
        })
        .collect())
}

/// vti's essential matrix (`tracker.rs`, `essential`): RANSAC 0.999, 1 px, then recoverPose,
/// which counts the corners triangulated in front of both cameras and nearer than `far`
/// baselines (OpenCV's default is 50).
fn essential_opencv(
    p1: &[[f32; 2]],
    p2: &[[f32; 2]],
    k: &Mat,
    far: f64,
) -> Res<Option<(Matrix3<f64>, usize)>> {
    let a: Vector<Point2f> = p1.iter().map(|p| Point2f::new(p[0], p[1])).collect();
    let b: Vector<Point2f> = p2.iter().map(|p| Point2f::new(p[0], p[1])).collect();
    let mut mask = Mat::default();
    let e = opencv::calib3d::find_essential_mat(&a, &b, k, opencv::calib3d::RANSAC, 0.999, 1.0, 1000, &mut mask)?;
    if e.rows() != 3 || e.cols() != 3 {
        return Ok(None);
    }
    let (mut r, mut t) = (Mat::default(), Mat::default());
    let good = opencv::calib3d::recover_pose_triangulated(
        &e,
        &a,
        &b,
        k,
        &mut r,
        &mut t,
        far,
        &mut mask,
        &mut core::no_array(),
    )?;
    if good < 8 {
        return Ok(None);
    }
    let mut m = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = *r.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(Some((m, good as usize)))
}

/// kornia's five-point RANSAC, then the decomposition that puts most corners in front of both
/// cameras (what recoverPose does).
fn essential_kornia(
    x1: &[Vec2F64],
    x2: &[Vec2F64],
    k: &Mat3F64,
    params: &RansacParams,
) -> Option<(Matrix3<f64>, usize)> {
    let fit = ransac_essential_5pt(x1, x2, k, k, params).ok()?;
    let kinv = mat3(&k.inverse());
    let rays = |x: &Vec2F64| kinv * Vector3::new(x.x, x.y, 1.0);
    let mut best = None;
    for (r, t) in decompose_essential(&fit.model)? {
        let (r, t) = (mat3(&r), Vector3::new(t.x, t.y, t.z));
        let front = (0..x1.len())
            .filter(|&i| fit.inliers[i])
            .filter(|&i| in_front(&r, &t, &rays(&x1[i]), &rays(&x2[i])))
            .count();
        if best.is_none_or(|(_, n)| front > n) {
            best = Some((r, front));
        }
    }
    best
}

/// Whether the midpoint triangulation of two rays lies in front of both cameras (x2 = R x1 + t).
fn in_front(r: &Matrix3<f64>, t: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
    // Solve s*R a + t = u*b in least squares for the depths s (camera 1) and u (camera 2).
    let ra = r * a;
    let m = nalgebra::Matrix3x2::from_columns(&[ra, -b]);
    let Some(st) = (m.transpose() * m).try_inverse().map(|i| i * m.transpose() * (-t)) else {
        return false;
    };
    st[0] > 0.0 && st[1] > 0.0
}

fn mat3(m: &Mat3F64) -> Matrix3<f64> {
    let c = m.to_cols_array();
    Matrix3::from_column_slice(&c)
}

/// OpenCV's ORB with a cross-checked brute-force Hamming matcher.
fn orb_opencv(
    orb: &mut opencv::core::Ptr<opencv::features2d::ORB>,
    a: &Mat,
    b: &Mat,
) -> Res<(Vec<[f32; 2]>, Vec<[f32; 2]>)> {
    let detect = |orb: &mut opencv::core::Ptr<opencv::features2d::ORB>,
                  m: &Mat|
     -> Res<(Vector<KeyPoint>, Mat)> {
        let (mut kp, mut d) = (Vector::<KeyPoint>::new(), Mat::default());
        orb.detect_and_compute(m, &core::no_array(), &mut kp, &mut d, false)?;
        Ok((kp, d))
    };
    let (ka, da) = detect(orb, a)?;
    let (kb, db) = detect(orb, b)?;
    let matcher = opencv::features2d::BFMatcher::new(core::NORM_HAMMING, true)?;
    let mut matches = Vector::<DMatch>::new();
    matcher.train_match(&da, &db, &mut matches, &core::no_array())?;
    let mut p1 = Vec::new();
    let mut p2 = Vec::new();
    for m in matches.iter() {
        let (p, q) = (ka.get(m.query_idx as usize)?.pt(), kb.get(m.train_idx as usize)?.pt());
        p1.push([p.x, p.y]);
        p2.push([q.x, q.y]);
    }
    Ok((p1, p2))
}

//! The essential matrix's RANSAC: vti's five-point solver against OpenCV's `findEssentialMat`
//! (method RANSAC, as `vti track` called it before), on the same pairs, with the same settings
//! (confidence 0.999, 1 px, at most 1000 samples). `scripts/bench/bench_essential.sh` runs it.
//!
//! cargo run --release --example bench_essential -- [CASES] [SEED]
//!
//! Each case is a scene of 40 to 440 points seen from two cameras (a turn of up to ±17°, a step
//! in any direction, a focal length of 250–750 px), the second view's corners off by up to
//! 0.15 or 1.5 px, a share of 0 to 70 % of the pairs moved 5–45 px (movers, lost tracks): many
//! outliers make RANSAC draw all its samples, as on a clip with a hand in front of the camera.
//! Prints one JSON line: milliseconds a call for each (median and mean), and in how many cases
//! the two agree on every pair's inlier flag.

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;
use vti::perception::vo::essential::{self, Intrinsics};

struct Case {
    p1: Vec<[f64; 2]>,
    p2: Vec<[f64; 2]>,
    k: Intrinsics,
}

fn cases(n: usize, seed: u64) -> Vec<Case> {
    let mut s = seed;
    let mut unit = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|case| {
            let r = Rotation3::from_euler_angles(
                0.1 * (unit() - 0.5),
                0.6 * (unit() - 0.5),
                0.1 * (unit() - 0.5),
            );
            let t = Vector3::new(unit() - 0.5, 0.3 * (unit() - 0.5), unit() - 0.3).normalize();
            let f = 250.0 + 500.0 * unit();
            let k = Intrinsics {
                fx: f,
                fy: f * (0.98 + 0.04 * unit()),
                cx: 320.0 + 10.0 * (unit() - 0.5),
                cy: 240.0 + 10.0 * (unit() - 0.5),
            };
            let noise = if case % 2 == 0 { 0.3 } else { 3.0 };
            let outliers = 0.7 * unit();
            let points = 40 + (unit() * 400.0) as usize;
            let (mut p1, mut p2) = (Vec::new(), Vec::new());
            for _ in 0..points {
                let x = Vector3::new(4.0 * unit() - 2.0, 3.0 * unit() - 1.5, 2.0 + 6.0 * unit());
                let y = r * x + t;
                let bad = unit() < outliers;
                let (dx, dy) = if bad {
                    (40.0 * unit() + 5.0, -30.0 * unit() - 5.0)
                } else {
                    (noise * (unit() - 0.5), noise * (unit() - 0.5))
                };
                let pixel = |v: f64, f: f64, c: f64| (f * v + c) as f32 as f64;
                p1.push([pixel(x.x / x.z, k.fx, k.cx), pixel(x.y / x.z, k.fy, k.cy)]);
                p2.push([
                    pixel(y.x / y.z, k.fx, k.cx) + dx,
                    pixel(y.y / y.z, k.fy, k.cy) + dy,
                ]);
            }
            Case { p1, p2, k }
        })
        .collect()
}

fn opencv(c: &Case) -> opencv::Result<Vec<bool>> {
    let points = |v: &[[f64; 2]]| -> Vector<Point2f> {
        v.iter()
            .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
            .collect()
    };
    let k = Mat::from_slice_2d(&[
        [c.k.fx, 0.0, c.k.cx],
        [0.0, c.k.fy, c.k.cy],
        [0.0, 0.0, 1.0],
    ])?;
    let mut mask = Mat::default();
    opencv::calib3d::find_essential_mat(
        &points(&c.p1),
        &points(&c.p2),
        &k,
        opencv::calib3d::RANSAC,
        0.999,
        1.0,
        1000,
        &mut mask,
    )?;
    (0..c.p1.len() as i32)
        .map(|i| Ok(*mask.at::<u8>(i)? != 0))
        .collect()
}

fn stats(mut ms: Vec<f64>) -> (f64, f64) {
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    (ms[ms.len() / 2], mean)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(200);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let cases = cases(n.max(1), seed);
    let (mut theirs, mut ours, mut same) = (Vec::new(), Vec::new(), 0);
    for c in &cases {
        let start = Instant::now();
        let mask = match opencv(c) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("bench_essential: OpenCV: {e}");
                std::process::exit(1);
            }
        };
        theirs.push(start.elapsed().as_secs_f64() * 1e3);
        let start = Instant::now();
        let found = essential::find(&c.p1, &c.p2, c.k, 0.999, 1.0, 1000);
        ours.push(start.elapsed().as_secs_f64() * 1e3);
        same += found.is_some_and(|f| f.inlier == mask) as usize;
    }
    let ((tm, ta), (om, oa)) = (stats(theirs), stats(ours));
    println!(
        "{{\"cases\":{},\"opencv_ms\":{{\"median\":{tm:.3},\"mean\":{ta:.3}}},\"vti_ms\":{{\"median\":{om:.3},\"mean\":{oa:.3}}},\"speedup_mean\":{:.2},\"same_inliers\":{same}}}",
        cases.len(),
        ta / oa
    );
}

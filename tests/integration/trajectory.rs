//! `vti eval trajectory` against the evo package (`scripts/parity/parity_trajectory.py`, with the
//! evo that scripts/setup.sh installs): the same pairs and the same ATE and RPE statistics, to
//! 1e-6, under each alignment, on a synthetic walk with a similarity, noise, jittered times and
//! missing poses, and on 7-Scenes' real ground truth where ../shared/data/real is at hand; the
//! heading and turn legs as the real sequences' own summaries count them; and `vti track` on
//! those sequences, from the video alone and with depth maps, held to issue 32's goals that it
//! meets (the numbers of all of them: scripts/bench/bench_real.py).

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde_json::Value;

use crate::common::vti;

type Pose = (f64, Vector3<f64>, Rotation3<f64>);

fn write_tum(path: &Path, poses: &[Pose]) {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (t, p, r) in poses {
        let q = UnitQuaternion::from_rotation_matrix(r);
        s += &format!("{t:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n", p.x, p.y, p.z, q.i, q.j, q.k, q.w);
    }
    std::fs::write(path, s).unwrap();
}

/// A deterministic sequence of numbers in [-1, 1).
fn noise(seed: u64) -> impl FnMut() -> f64 {
    let mut x = seed;
    move || {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// The estimate: `gt` through a similarity, with noise on positions and orientations, times
/// jittered by a few milliseconds and every 37th pose lost.
fn estimate_of(gt: &[Pose], scale: f64, seed: u64) -> Vec<Pose> {
    let (r, t) = (Rotation3::from_euler_angles(0.2, -2.1, 0.4), Vector3::new(3.0, -0.5, 1.2));
    let mut n = noise(seed);
    gt.iter()
        .enumerate()
        .filter(|(i, _)| i % 37 != 5)
        .map(|(_, (time, p, q))| {
            let wobble = Rotation3::from_euler_angles(0.01 * n(), 0.02 * n(), 0.01 * n());
            let p = r * (scale * (p + Vector3::new(n(), n(), n()) * 0.02)) + t;
            (time + 0.003 * n(), p, r * q * wobble)
        })
        .collect()
}

fn synthetic_truth() -> Vec<Pose> {
    (0..400)
        .map(|i| {
            let s = i as f64 * 0.02;
            let p = Vector3::new(2.0 * s.cos(), 0.05 * (5.0 * s).sin(), 1.5 * (2.0 * s).sin());
            let yaw = (2.0 * s).cos().atan2(-s.sin());
            (1000.0 + i as f64 / 30.0, p, Rotation3::from_euler_angles(0.05 * s.sin(), yaw, 0.02))
        })
        .collect()
}

fn evo(dir: &Path, gt: &Path, est: &Path, delta: &[&str]) -> Value {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(root.join(".deps/venv/bin/python"))
        .arg(root.join("scripts/parity/parity_trajectory.py"))
        .args([gt, est])
        .args(delta)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "evo: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The same numbers as evo under each alignment, for RPE steps `delta` (`--delta D
/// --delta-unit U`, or nothing: one frame).
fn same_as_evo(dir: &Path, gt: &Path, est: &Path, delta: &[&str]) {
    let theirs = evo(dir, gt, est, delta);
    for align in ["none", "se3", "sim3", "origin"] {
        let mut args = vec!["eval", "trajectory", "--est-format", "tum", "--gt-format", "tum", "--align", align,
                            "--format", "json"];
        args.extend_from_slice(delta);
        args.extend([est.to_str().unwrap(), gt.to_str().unwrap()]);
        let ours = vti(&args, b"", dir)
        .ok()
        .stdout();
        let ours: Value = serde_json::from_str(ours.trim()).unwrap();
        assert_eq!(ours["pairs"], theirs["pairs"], "{align}");
        for part in ["ate", "rpe_translation", "rpe_rotation_deg"] {
            for stat in ["rmse", "mean", "median", "std", "min", "max"] {
                let (a, b) = (ours[part][stat].as_f64().unwrap(), theirs[align][part][stat].as_f64().unwrap());
                assert!((a - b).abs() <= 1e-6, "{align} {delta:?} {part} {stat}: vti {a}, evo {b}");
            }
        }
    }
}

#[test]
fn the_errors_are_evos_on_a_synthetic_walk() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let gt = synthetic_truth();
    write_tum(&d.join("gt.tum"), &gt);
    for (scale, seed) in [(1.0, 1), (0.37, 2)] {
        write_tum(&d.join("est.tum"), &estimate_of(&gt, scale, seed));
        same_as_evo(d, &d.join("gt.tum"), &d.join("est.tum"), &[]);
    }
    // RPE over other steps: five frames, and half a metre walked.
    same_as_evo(d, &d.join("gt.tum"), &d.join("est.tum"), &["--delta", "5", "--delta-unit", "frames"]);
    same_as_evo(d, &d.join("gt.tum"), &d.join("est.tum"), &["--delta", "0.5", "--delta-unit", "metres"]);
    // Sim(3) recovers the scale the estimate was drawn with.
    let s = vti(
        &["eval", "trajectory", "--est-format", "tum", "--gt-format", "tum", "--format", "json", "est.tum", "gt.tum"],
        b"",
        d,
    )
    .ok()
    .stdout();
    let s: Value = serde_json::from_str(s.trim()).unwrap();
    assert!((s["scale"].as_f64().unwrap() * 0.37 - 1.0).abs() < 0.01, "{s}");
}

#[cfg_attr(
    not(real_data),
    ignore = "no ../shared/data/real (or $VTI_REAL_DIR) when the tests were built"
)]
#[test]
fn the_errors_are_evos_on_real_ground_truth() {
    let real = std::env::var_os("VTI_REAL_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"));
    let csv = std::fs::read_to_string(real.join("7scenes-tsdf-fusion-1000/groundtruth.csv")).unwrap();
    let gt: Vec<Pose> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]));
            (v[0], Vector3::new(v[1], v[2], v[3]), q.to_rotation_matrix())
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_tum(&d.join("gt.tum"), &gt);
    write_tum(&d.join("est.tum"), &estimate_of(&gt, 0.6, 3));
    same_as_evo(d, &d.join("gt.tum"), &d.join("est.tum"), &[]);
    same_as_evo(d, &d.join("gt.tum"), &d.join("est.tum"), &["--delta", "0.25", "--delta-unit", "metres"]);
    // The CSV itself reads as the same trajectory.
    let a = vti(
        &["eval", "trajectory", "--est-format", "tum", "--format", "json", "est.tum", "gt.tum"],
        b"",
        d,
    )
    .ok()
    .stdout();
    let gt_csv = real.join("7scenes-tsdf-fusion-1000/groundtruth.csv");
    let b = vti(
        &["eval", "trajectory", "--est-format", "tum", "--gt-format", "csv", "--format", "json", "est.tum",
          gt_csv.to_str().unwrap()],
        b"",
        d,
    )
    .ok()
    .stdout();
    let (a, b): (Value, Value) = (serde_json::from_str(&a).unwrap(), serde_json::from_str(&b).unwrap());
    assert!((a["ate"]["rmse"].as_f64().unwrap() - b["ate"]["rmse"].as_f64().unwrap()).abs() < 1e-6);
}

#[test]
fn bad_inputs_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("short.tum"), "0 0 0 0 0 0 0 1\n1 1 0 0\n").unwrap();
    std::fs::write(d.join("gt.tum"), "0 0 0 0 0 0 0 1\n").unwrap();
    let err = vti(&["eval", "trajectory", "--est-format", "tum", "short.tum", "gt.tum"], b"", d).fails().stderr();
    assert!(err.contains("short.tum:2: 4 numbers, not 8"), "{err}");
    write_tum(&d.join("a.tum"), &synthetic_truth()[..50]);
    let later: Vec<Pose> = synthetic_truth()[..50].iter().map(|(t, p, r)| (t + 100.0, *p, *r)).collect();
    write_tum(&d.join("b.tum"), &later);
    let err = vti(&["eval", "trajectory", "--est-format", "tum", "a.tum", "b.tum"], b"", d).fails().stderr();
    assert!(err.contains("0 poses matched in time"), "{err}");
    let err = vti(&["eval", "trajectory", "missing.jsonl", "gt.tum"], b"", d).fails().stderr();
    assert!(err.contains("missing.jsonl"), "{err}");
}

fn real_dir() -> PathBuf {
    std::env::var_os("VTI_REAL_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"))
}

#[cfg_attr(
    not(real_data),
    ignore = "no ../shared/data/real (or $VTI_REAL_DIR) when the tests were built"
)]
#[test]
fn heading_and_turn_legs_are_those_the_sequences_publish() {
    // The truth against itself: no error, and the net yaw and the legs of the sequences'
    // motion_summary.json (their tools/motion_summary.py), about the up it used.
    let real = real_dir();
    let dir = tempfile::tempdir().unwrap();
    for (seq, up) in [("7scenes-tsdf-fusion-1000", None), ("tum-fr1-rpy-gpu-odometry", Some("0,0,1"))] {
        let gt = real.join(seq).join("groundtruth.csv");
        let gt = gt.to_str().unwrap();
        let png = dir.path().join(format!("{seq}.png"));
        let mut args = vec!["eval", "trajectory", "--est-format", "csv", "--gt-format", "csv", "--format", "json",
                            "--plot", png.to_str().unwrap(), gt, gt];
        if let Some(u) = up {
            args.extend(["--up", u]);
        }
        let s: Value = serde_json::from_str(vti(&args, b"", dir.path()).ok().stdout().trim()).unwrap();
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(real.join(seq).join("motion_summary.json")).unwrap()).unwrap();
        let h = &s["heading"];
        assert!(h["error_deg"]["max"].as_f64().unwrap() < 1e-6, "{seq}: {h}");
        let (ours, theirs) = (h["truth_legs_deg"].as_array().unwrap(), summary["yaw_legs_deg"].as_array().unwrap());
        // Their net yaw is at the last whole 0.2 s step (33.2 s of 33.3 in 7-Scenes), ours at the
        // last pose: a fraction of a degree apart.
        let net = h["truth_net_deg"].as_f64().unwrap();
        assert!((net - summary["net_yaw_deg_ccw"].as_f64().unwrap()).abs() < 1.0, "{seq}: {h}");
        assert_eq!(ours.len(), theirs.len(), "{seq}: {h}");
        for (a, b) in ours.iter().zip(theirs) {
            assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 0.1, "{seq}: {ours:?} vs {theirs:?}");
        }
        // The picture: both paths and both yaws, the estimate (orange) drawn over the truth.
        let img = image::open(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1000, 480));
        assert!(img.pixels().any(|p| p.0 == [220, 100, 20]), "{seq}: the estimate is drawn");
    }
}

/// `vti track` of a shared real sequence (monocular, or with its depth maps) scored by `vti eval
/// trajectory`: the JSON score.
fn track_real(dir: &Path, seq: &str, extra: &[&str], up: Option<&str>) -> Value {
    let real = real_dir().join(seq);
    // Row i of groundtruth.csv is video frame i, at 30 fps.
    let csv = std::fs::read_to_string(real.join("groundtruth.csv")).unwrap();
    let retimed: String = csv
        .lines()
        .skip(1)
        .enumerate()
        .map(|(i, l)| format!("{},{}\n", i as f64 / 30.0, l.split_once(',').unwrap().1))
        .collect();
    std::fs::write(dir.join("gt.csv"), retimed).unwrap();
    let video = real.join("video.mp4");
    let mut args = vec!["track", "--poses", "poses.jsonl"];
    args.extend(extra);
    args.push(video.to_str().unwrap());
    vti(&args, b"", dir).ok();
    let mut args = vec!["eval", "trajectory", "poses.jsonl", "gt.csv", "--gt-format", "csv", "--format", "json"];
    if let Some(u) = up {
        args.extend(["--up", u]);
    }
    serde_json::from_str(vti(&args, b"", dir).ok().stdout().trim()).unwrap()
}

#[cfg_attr(
    not(real_data),
    ignore = "no ../shared/data/real (or $VTI_REAL_DIR) when the tests were built"
)]
#[test]
fn real_footage_keeps_its_heading_from_the_video_alone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // TUM fr1_rpy: turning on the spot through a distorting lens, with much roll and pitch.
    let s = track_real(
        d,
        "tum-fr1-rpy-gpu-odometry",
        &["--intrinsics", "517.3,516.5,318.6,255.3", "--distortion", "0.2624,-0.9531,-0.0054,0.0026,1.1633"],
        Some("0,0,1"),
    );
    let h = &s["heading"];
    assert!(h["final_deg"].as_f64().unwrap().abs() <= 5.0, "{h}");
    let turns = |k: &str| -> Vec<f64> {
        h[k].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).filter(|l| l.abs() > 45.0).collect()
    };
    let (est, truth) = (turns("estimate_legs_deg"), turns("truth_legs_deg"));
    assert_eq!(est.len(), truth.len(), "{h}");
    for (e, t) in est.iter().zip(&truth) {
        assert!(e.signum() == t.signum() && (e - t).abs() <= 30.0, "{h}");
    }
    // 7-Scenes: a hand-held walk around a table, mostly sideways: its steps are taken at the
    // walking pace in the essential matrix's direction (with only the steps ahead, its path was
    // 0.50 m from the truth, a point 0.61 m).
    let s = track_real(d, "7scenes-tsdf-fusion-1000", &["--intrinsics", "585,585,320,240"], None);
    assert!(s["heading"]["final_deg"].as_f64().unwrap().abs() <= 5.0, "{}", s["heading"]);
    assert!(s["heading"]["error_deg"]["median"].as_f64().unwrap() <= 3.0, "{}", s["heading"]);
    assert!(s["ate"]["rmse"].as_f64().unwrap() <= 0.3, "{}", s["ate"]);
}

#[cfg_attr(
    not(real_data),
    ignore = "no ../shared/data/real (or $VTI_REAL_DIR) when the tests were built"
)]
#[test]
fn real_footage_with_its_depth_maps_follows_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The 7-Scenes depth maps under the names --depth-dir reads (frame index, six digits).
    let depth = real_dir().join("7scenes-tsdf-fusion-1000/depth10fps");
    std::fs::create_dir(d.join("depth")).unwrap();
    for e in std::fs::read_dir(&depth).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(i) = name.strip_prefix("frame-").and_then(|n| n.strip_suffix(".depth.png")) {
            let i: u32 = i.parse().unwrap();
            std::os::unix::fs::symlink(e.path(), d.join(format!("depth/{i:06}.png"))).unwrap();
        }
    }
    let s = track_real(d, "7scenes-tsdf-fusion-1000", &["--intrinsics", "585,585,320,240", "--depth-dir", "depth"], None);
    assert!(s["heading"]["final_deg"].as_f64().unwrap().abs() <= 1.0, "{}", s["heading"]);
    assert!(s["ate"]["rmse"].as_f64().unwrap() <= 0.085, "{}", s["ate"]);
}

//! Depth and pose models through ONNX Runtime, with the tiny models of `tests/fixtures/onnx`
//! (written by `scripts/fixtures/make_onnx_models.py`), which compute known functions of their input.

use std::path::PathBuf;

use vti::geometry::Camera;
use vti::perception::depth::{DepthModel, Kind};
use vti::perception::learned::PoseModel;

fn model(name: &str) -> PathBuf {
    crate::common::use_onnx_runtime();
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
}

fn open(name: &str) -> DepthModel {
    DepthModel::open(&model(name), None, 1.5, 1).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A frame whose green and blue rise along x (or y) from 0 to 255 while red stays 0, so that
/// each channel's normalisation matters.
fn ramp(w: u32, h: u32, along_x: bool) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((3 * w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let g = if along_x {
                255.0 * (x as f64 + 0.5) / w as f64
            } else {
                255.0 * (y as f64 + 0.5) / h as f64
            };
            rgb.extend([0, g.round() as u8, g.round() as u8]);
        }
    }
    rgb
}

/// The largest difference from `expect(mean of the channels)` away from the frame's outermost pixels, as a
/// fraction of the largest depth expected.
fn worst(depth: &[f32], rgb: &[u8], w: u32, h: u32, expect: impl Fn(f64) -> f64) -> f64 {
    let (mut worst, mut top) = (0.0f64, 0.0f64);
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let i = (y * w + x) as usize;
            let want = expect(rgb[3 * i..3 * i + 3].iter().map(|&c| c as f64).sum::<f64>() / 3.0);
            top = top.max(want);
            worst = worst.max((depth[i] as f64 - want).abs());
        }
    }
    worst / top
}

#[test]
fn metric3d_letterboxes_the_frame_and_rescales_from_the_canonical_focal() {
    let mut m = open("metric3d.onnx");
    assert_eq!(m.kind(), Kind::Metric3d);
    // 4:3 is padded left and right, 12:5 above and below; the ramp runs across the padding.
    for (w, h, along_x) in [(320, 240, true), (480, 200, false)] {
        let camera = Camera::from_hfov(w, h, 70.0).unwrap();
        let rgb = ramp(w, h, along_x);
        let depth = m.predict(&rgb, &camera).unwrap().unwrap();
        assert_eq!(depth.len(), (w * h) as usize);
        let s = (616.0 / h as f64).min(1064.0 / w as f64);
        let focal = camera.fx * s;
        let err = worst(&depth, &rgb, w, h, |g| g / 25.5 * focal / 1000.0);
        assert!(err < 0.01, "{w}x{h}: relative error {err}");
    }
}

#[test]
fn depth_anything_3_metric_scales_by_the_focal_length_at_any_input_size() {
    for name in ["da3_metric.onnx", "da3_metric_dynamic.onnx"] {
        let mut m = open(name);
        assert_eq!(m.kind(), Kind::DepthAnything3Metric);
        let (w, h) = (320, 240);
        let camera = Camera::from_hfov(w, h, 70.0).unwrap();
        let rgb = ramp(w, h, true);
        let depth = m.predict(&rgb, &camera).unwrap().unwrap();
        // Fixed 336x504 (stretched); dynamic: the aspect kept, 378x504.
        let (ih, iw) = if name.contains("dynamic") {
            (378.0, 504.0)
        } else {
            (336.0, 504.0)
        };
        let focal = (camera.fx * iw / w as f64 + camera.fy * ih / h as f64) / 2.0;
        let err = worst(&depth, &rgb, w, h, |g| 10.0 * g / 255.0 * focal / 300.0);
        // The dynamic model answers at half resolution: a little more blur at the edges.
        assert!(err < 0.01, "{name}: relative error {err}");
    }
}

#[test]
fn depth_anything_v2_disparity_gets_its_scale_from_the_floor() {
    let mut m = open("depth_anything_v2.onnx");
    assert_eq!(m.kind(), Kind::DepthAnythingV2);
    let (w, h) = (320, 240);
    let camera = Camera::from_hfov(w, h, 70.0).unwrap();
    // The tiny model returns red in 0..1 as its disparity: encode d = 2 / z + 0.05 of a floor
    // 1.5 m below the camera and a wall 8 m away.
    let depth_of_row = |y: u32| {
        let below = y as f64 + 0.5 - camera.cy;
        if below > 0.0 {
            (1.5 * camera.fy / below).min(8.0)
        } else {
            8.0
        }
    };
    let mut rgb = Vec::new();
    for y in 0..h {
        let d = 2.0 / depth_of_row(y) + 0.05;
        for _ in 0..w {
            rgb.extend([(255.0 * d).round() as u8, 0, 0]);
        }
    }
    let depth = m
        .predict(&rgb, &camera)
        .unwrap()
        .expect("the floor is in view");
    let mut errors = Vec::new();
    for y in (4..h - 4).filter(|&y| (depth_of_row(y) - depth_of_row(y + 3)).abs() < 0.2) {
        let z = depth[(y * w + w / 2) as usize] as f64;
        errors.push((z - depth_of_row(y)).abs() / depth_of_row(y));
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median < 0.03, "median relative error {median}");
    // Facing a blank wall there is no floor: no depth until one has been seen...
    let mut fresh = open("depth_anything_v2.onnx");
    let wall = vec![128u8; (3 * w * h) as usize];
    assert!(fresh.predict(&wall, &camera).unwrap().is_none());
    // ...and after one, the last scale carries over.
    assert!(m.predict(&wall, &camera).unwrap().is_some());
}

#[test]
fn wrong_or_missing_models_are_refused_with_a_reason() {
    let err = |p: PathBuf, kind: Option<Kind>| {
        DepthModel::open(&p, kind, 1.5, 1)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let e = err(model("wrong_shape.onnx"), None);
    assert!(
        e.contains("[1, 1, 64, 64]") && e.contains("[1, 3, height, width]"),
        "{e}"
    );
    let e = err(model("no_such.onnx"), None);
    assert!(e.contains("no such model file"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("model.onnx");
    std::fs::write(&text, "not a model\n").unwrap();
    let e = err(text, Some(Kind::Metric3d));
    assert!(e.contains("not a usable ONNX model"), "{e}");
    // The pose model's two inputs are not a depth model's one.
    let e = err(model("pose.onnx"), Some(Kind::Metric3d));
    assert!(e.contains("2 inputs"), "{e}");
    // A copy of the DA3 model under a name that says nothing must be named with --depth-kind.
    let anon = dir.path().join("model.onnx");
    std::fs::copy(model("da3_metric.onnx"), &anon).unwrap();
    let e = err(anon.clone(), None);
    assert!(e.contains("--depth-kind"), "{e}");
    assert!(DepthModel::open(&anon, Some(Kind::DepthAnything3Metric), 1.5, 1).is_ok());
}

#[test]
fn a_pose_model_is_chained_frame_to_frame_in_metres_or_by_the_speed_prior() {
    let camera = Camera::from_hfov(64, 48, 70.0).unwrap();
    let frame = ramp(64, 48, true);
    for (name, step) in [("pose.onnx", 0.25), ("pose_direction.onnx", 0.6 * 0.5)] {
        let mut m = PoseModel::open(&model(name), 0.6, 1).unwrap();
        let mut poses = Vec::new();
        for k in 0..4 {
            poses.push(m.push(&frame, &camera, k as f64 * 0.5).unwrap());
        }
        // Each pair: `step` metres straight ahead, then 10 degrees to the left.
        let (mut x, mut z, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
        for (k, p) in poses.iter().enumerate() {
            assert!(
                (p.yaw().to_degrees() - 10.0 * k as f64).abs() < 1e-4,
                "{name} {k}: {p:?}"
            );
            assert!(
                (p.t[0] - x).abs() < 1e-5 && (p.t[2] - z).abs() < 1e-5,
                "{name} {k}: {p:?}"
            );
            x -= step * yaw.sin();
            z -= step * yaw.cos();
            yaw += 10f64.to_radians();
        }
    }
    let e = PoseModel::open(&model("metric3d.onnx"), 0.6, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("two images"), "{e}");
}

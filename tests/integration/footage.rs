//! Integration tests: what real footage has and clean tours lack. Edited videos with shot cuts,
//! a still camera filming something that moves, a shaky hand-held camera, walking faster than
//! the walking-speed prior, lenses that distort, the end of a fast turn, trimming, and a swaying
//! camera filming a box turned by hand. The videos are made with `vti synth` (and ffmpeg to join
//! two tours at a hard cut, or from frames drawn here).

use std::path::Path;
use std::process::Command;

use crate::common::vti;
use serde_json::Value;

fn actions(record: &Value) -> Vec<u64> {
    record["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(|s| s["action"].as_u64().expect("action id"))
        .collect()
}

fn count(ids: &[u64], action: u64) -> usize {
    ids.iter().filter(|&&a| a == action).count()
}

fn synth(dir: &Path, name: &str, extra: &[&str]) -> Value {
    let mut args = vec!["synth", "--size", "320x240", "--fps", "10", name];
    args.extend_from_slice(extra);
    vti(&args, b"", dir)
        .ok()
        .records()
        .pop()
        .expect("the true record")
}

/// Joins videos end to end (a hard cut between each) into `out`.
fn concat(dir: &Path, parts: &[&str], out: &str) {
    let list: String = parts.iter().map(|p| format!("file '{p}'\n")).collect();
    std::fs::write(dir.join("list.txt"), list).unwrap();
    let status = Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "concat", "-safe", "0", "-i", "list.txt",
        ])
        .args(["-c", "copy", out])
        .current_dir(dir)
        .status()
        .expect("ffmpeg runs (scripts/setup.sh installs it)");
    assert!(status.success(), "ffmpeg concat {parts:?}");
}

/// The duration of a synthetic tour, from its ground truth.
fn duration(dir: &Path, video: &str) -> f64 {
    let gt: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(format!("{video}.gt.json"))).unwrap(),
    )
    .unwrap();
    let frames = gt["frames"].as_array().unwrap();
    frames.last().unwrap()["t"].as_f64().unwrap() + 1.0 / gt["fps"].as_f64().unwrap()
}

/// The largest height change of any step pose of a record (stairs, if big).
fn climb(record: &Value) -> f64 {
    record["steps"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|s| s["pose"]["t"][1].as_f64())
        .fold(0.0, |m, y: f64| m.max(y.abs()))
}

#[test]
fn a_hard_cut_splits_a_video_into_shots_and_fast_turns_are_no_cut() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Two different walks in two different buildings, joined at a hard cut.
    let a = synth(d, "a.mp4", &["--seed", "3", "--rooms", "2"]);
    let b = synth(d, "b.mp4", &["--seed", "8", "--rooms", "2"]);
    concat(d, &["a.mp4", "b.mp4"], "cut.mp4");
    let cut_at = duration(d, "a.mp4");

    let r = vti(&["track", "cut.mp4"], b"", d).ok();
    let shots = r.records();
    assert_eq!(shots.len(), 2, "{}", r.stdout());
    assert_eq!(shots[0]["id"], "cut#1");
    assert_eq!(shots[1]["id"], "cut#2");
    let (s1, s2) = (&shots[0]["segment"], &shots[1]["segment"]);
    assert_eq!(s1["index"], 1);
    assert_eq!(s2["index"], 2);
    assert_eq!(s1["cut_before"], false);
    assert_eq!(s2["cut_before"], true);
    let start2 = s2["start_t"].as_f64().unwrap();
    assert!(
        (start2 - cut_at).abs() <= 0.15,
        "cut at {start2} s, made at {cut_at} s"
    );
    assert!(s1["end_t"].as_f64().unwrap() < start2);
    // Each shot gives back its own walk, and nothing climbs across the cut.
    for (shot, truth) in shots.iter().zip([&a, &b]) {
        let (got, want) = (actions(shot), actions(truth));
        let (g, w) = (count(&got, 1) as f64, count(&want, 1) as f64);
        assert!((g - w).abs() <= 0.2 * w, "{} vs {} forward steps", g, w);
        // The net turn, within one step.
        let net = |ids: &[u64]| count(ids, 2) as i64 - count(ids, 3) as i64;
        assert!((net(&got) - net(&want)).abs() <= 1, "{got:?} vs {want:?}");
        assert!(climb(shot) < 0.3, "climbs {} m", climb(shot));
    }

    // --cuts fail: one line naming the time of the cut.
    let r = vti(&["track", "--cuts", "fail", "cut.mp4"], b"", d).fails();
    let err = r.stderr();
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let at: f64 = err
        .split("shot cut at ")
        .nth(1)
        .and_then(|rest| rest.split(" s").next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no time in {err}"));
    assert!((at - cut_at).abs() <= 0.15, "{err}");
    // --cuts ignore: one record, the cut listed.
    let r = vti(&["track", "--cuts", "ignore", "cut.mp4"], b"", d).ok();
    let one = r.records();
    assert_eq!(one.len(), 1);
    assert_eq!(one[0]["id"], "cut");
    assert_eq!(
        one[0]["segment"]["cuts_ignored"].as_array().unwrap().len(),
        1
    );

    // keyframes and video give every shot its own record too.
    let r = vti(&["--workdir", "w", "keyframes", "cut.mp4"], b"", d).ok();
    let ids: Vec<Value> = r.records().iter().map(|r| r["id"].clone()).collect();
    assert_eq!(ids, ["cut#1", "cut#2"]);
    let r = vti(&["video", "cut.mp4"], b"", d).ok();
    assert_eq!(r.stdout().lines().count(), 2, "{}", r.stdout());

    // An uncut tour that turns fast (120 degrees a second) and walks is one shot.
    synth(
        d,
        "fast.mp4",
        &["--seed", "5", "--rooms", "3", "--turn-speed", "120"],
    );
    let r = vti(&["track", "fast.mp4"], b"", d).ok();
    let recs = r.records();
    assert_eq!(recs.len(), 1, "{}", r.stdout());
    assert_eq!(recs[0]["id"], "fast");
    assert_eq!(recs[0]["segment"]["count"], 1);
}

/// The farthest a `vti track --poses` file's camera gets from where it started on the floor,
/// metres, and the largest heading change, degrees.
fn wander(poses: &Path) -> (f64, f64) {
    let text = std::fs::read_to_string(poses).unwrap();
    let (mut far, mut turn) = (0.0f64, 0.0f64);
    for line in text.lines() {
        let f: Value = serde_json::from_str(line).unwrap();
        let t = &f["pose"]["t"];
        let (x, z) = (t[0].as_f64().unwrap(), t[2].as_f64().unwrap());
        far = far.max(x.hypot(z));
        let q: Vec<f64> = (0..4)
            .map(|i| f["pose"]["q"][i].as_f64().unwrap())
            .collect();
        // The forward axis (−z) turned by q, on the floor plane.
        let (fx, fz) = (
            -2.0 * (q[0] * q[2] + q[3] * q[1]),
            -(1.0 - 2.0 * (q[0] * q[0] + q[1] * q[1])),
        );
        turn = turn.max((-fx).atan2(-fz).to_degrees().abs());
    }
    (far, turn)
}

#[test]
fn a_still_camera_filming_a_mover_stays_put() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A crate half as wide as the view crosses it and comes back, 1 m from the camera.
    for seed in ["2", "5"] {
        let name = format!("mover{seed}.mp4");
        synth(d, &name, &["--seed", seed, "--still", "8", "--mover"]);
        let poses = d.join(format!("{seed}.poses"));
        let r = vti(
            &["track", "--poses", poses.to_str().unwrap(), &name],
            b"",
            d,
        )
        .ok();
        let recs = r.records();
        assert_eq!(recs.len(), 1, "the crate crossing the view is no cut");
        let got = actions(&recs[0]);
        assert_eq!(got, [0], "a still camera walks and turns nowhere: {got:?}");
        let scale = &recs[0]["segment"]["scale"];
        assert!(scale["still"].as_u64().unwrap() > 0, "{scale}");
        let (far, turn) = wander(&poses);
        assert!(far < 0.05, "seed {seed}: the camera moved {far:.2} m");
        assert!(
            turn < 15.0,
            "seed {seed}: the camera turned {turn:.1} degrees"
        );
    }
}

#[test]
fn a_shaky_still_camera_stays_put() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (seed, shake) in [("4", "1.5"), ("6", "3")] {
        let name = format!("shaky{seed}.mp4");
        synth(
            d,
            &name,
            &["--seed", seed, "--still", "8", "--shake", shake],
        );
        let r = vti(&["track", &name], b"", d).ok();
        let recs = r.records();
        assert_eq!(recs.len(), 1, "shake is no cut");
        let got = actions(&recs[0]);
        assert_eq!(
            got,
            [0],
            "shake {shake} degrees walks and turns nowhere: {got:?}"
        );
    }
}

#[test]
fn walking_faster_than_the_prior_is_measured_on_the_floor() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // (speed m/s, eye height m, field of view degrees, seed): the prior is 0.6 m/s. A camera
    // 1.25 m up with a 90 degree view sees much floor; higher up and narrower it sees less, and
    // the distance is not yet within 10 % there (scripts/bench/bench_scale.py has the table).
    let (speed, eye, fov, seed) = ("1.0", "1.25", "90", "7");
    let name = format!("walk{seed}.mp4");
    let truth = synth(
        d,
        &name,
        &[
            "--seed",
            seed,
            "--rooms",
            "3",
            "--walking-speed",
            speed,
            "--eye-height",
            eye,
            "--hfov",
            fov,
        ],
    );
    let r = vti(
        &["track", "--eye-height", eye, "--hfov", fov, &name],
        b"",
        d,
    )
    .ok();
    let rec = r.records().pop().unwrap();
    let (got, want) = (
        count(&actions(&rec), 1) as f64,
        count(&actions(&truth), 1) as f64,
    );
    let case = format!("{speed} m/s, {eye} m, {fov} deg");
    assert!(want >= 12.0, "{case}: a walk of {want} steps");
    assert!(
        (got - want).abs() <= 0.1 * want,
        "{case}: {got} forward steps for {want}"
    );
    let scale = &rec["segment"]["scale"];
    assert!(
        scale["floor"].as_u64() > scale["prior"].as_u64(),
        "{case}: the floor scales most frames: {scale}"
    );
}

#[test]
fn start_and_end_trim_the_video() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(
        d,
        "walk.mp4",
        &["--seed", "3", "--actions", "1,1,1,1,1,1,1,1,1,1,1,1"],
    );
    let r = vti(
        &["track", "--start", "1.5", "--end", "3.5", "walk.mp4"],
        b"",
        d,
    )
    .ok();
    let rec = r.records().pop().unwrap();
    let seg = &rec["segment"];
    assert!(seg["start_t"].as_f64().unwrap() >= 1.5 - 1e-6, "{seg}");
    assert!(seg["end_t"].as_f64().unwrap() <= 3.5 + 1e-6, "{seg}");
    assert!(seg["frames"].as_u64().unwrap() >= 19, "{seg}");
    for s in rec["steps"].as_array().unwrap() {
        let t = s["t"].as_f64().unwrap();
        assert!((1.5 - 1e-6..=3.5 + 1e-6).contains(&t), "a step at {t} s");
    }
    // Two seconds at 0.6 m/s: about five forward steps, not the whole walk's twelve.
    let fwd = count(&actions(&rec), 1);
    assert!((3..=6).contains(&fwd), "{fwd} forward steps");
    for bad in [
        &["track", "--start", "3", "--end", "2", "walk.mp4"][..],
        &["track", "--start", "-1", "walk.mp4"],
        &["track", "--start", "100", "walk.mp4"],
    ] {
        let r = vti(bad, b"", d).fails();
        assert_eq!(
            r.stderr().trim().lines().count(),
            1,
            "{bad:?}: {}",
            r.stderr()
        );
    }
}

/// Yaw error (RMS, degrees) and ATE (RMS after Sim(3), metres) of `vti track` (with `extra`)
/// against a synthetic tour's truth.
fn tracked_error(dir: &Path, video: &str, extra: &[&str]) -> (f64, f64) {
    let mut args = vec!["track", "--poses", "poses.jsonl"];
    args.extend_from_slice(extra);
    args.push(video);
    vti(&args, b"", dir).ok();
    let truth = format!("{video}.gt.json");
    let s = vti(
        &["eval", "trajectory", "poses.jsonl", &truth, "--gt-format", "vti", "--up", "0,1,0", "--format", "json"],
        b"",
        dir,
    )
    .ok()
    .stdout();
    let s: Value = serde_json::from_str(s.trim()).unwrap();
    (s["heading"]["error_deg"]["rmse"].as_f64().unwrap(), s["ate"]["rmse"].as_f64().unwrap())
}

#[test]
fn a_distorting_lens_is_undone_on_the_tracked_corners() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A phone's barrel distortion and an action camera's fisheye, on two tours, at two fields of
    // view.
    for (seed, hfov, model, k) in [
        ("3", "90", "pinhole", "-0.30,0.09,0.001,-0.0005"),
        ("5", "100", "fisheye", "0.05,-0.01,0.002,0"),
    ] {
        let name = format!("lens{seed}.mp4");
        let truth = synth(
            d,
            &name,
            &["--seed", seed, "--rooms", "2", "--hfov", hfov, "--camera", model, "--distortion", k],
        );
        let c = &truth["camera"];
        assert_eq!(c["lens"]["model"], if model == "fisheye" { "fisheye" } else { "radial-tangential" });
        let intrinsics = format!("{},{},{},{}", c["fx"], c["fy"], c["cx"], c["cy"]);
        let (yaw, ate) = tracked_error(d, &name, &["--intrinsics", &intrinsics, "--camera", model, "--distortion", k]);
        let (yaw_pinhole, ate_pinhole) = tracked_error(d, &name, &["--intrinsics", &intrinsics]);
        let case = format!("{model} {k}: yaw {yaw:.1} deg, ATE {ate:.2} m with the lens; {yaw_pinhole:.1}, {ate_pinhole:.2} without");
        assert!(yaw < 8.0 && ate < 0.3, "{case}");
        assert!(yaw_pinhole > 2.0 * yaw && ate_pinhole > 1.5 * ate, "{case}");
    }
}

/// The opening of synthetic seed 7: a fast right turn of 90 degrees, two steps, a half turn.
/// At the end of the first turn too few corners are left for an essential matrix, and taking
/// their rotation whatever its fit lost 30 degrees of the turn, with the true depth too; the
/// whole image's shift finishes it.
#[test]
fn the_end_of_a_fast_turn_keeps_its_degrees() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let plan = "3,3,3,1,1,2,2,2,2,2,2,1,1,0";
    let args = [
        "synth", "--seed", "7", "--rooms", "4", "--size", "640x480", "--fps", "10", "--depth",
        "--actions", plan, "turn.mp4",
    ];
    let truth = vti(&args, b"", d).ok().records().pop().unwrap();
    let r = vti(&["track", "--depth-dir", "auto", "turn.mp4"], b"", d).ok();
    let got = actions(&r.records().pop().unwrap());
    // Each turn between forward steps, in degrees, left positive.
    let turns = |ids: &[u64]| -> Vec<i64> {
        ids.split(|&a| a == 1 || a == 0)
            .filter(|run| !run.is_empty())
            .map(|run| run.iter().map(|&a| if a == 2 { 30 } else { -30 }).sum())
            .collect()
    };
    let want = actions(&truth);
    assert_eq!(turns(&want), vec![-90, 180]);
    assert_eq!(turns(&got), turns(&want), "{got:?} for {want:?}");
}

/// A still camera, swaying by a few pixels, filming a hand that slides, tilts and turns a
/// textured box in front of a plain wall with a few faint marks low down (what OpenCV's sample
/// cup.mp4 shows): gray frames at 10 per second, written with ffmpeg.
fn cup_like(dir: &Path, name: &str, seed: u64, w: usize, h: usize) {
    let mut rng = vti::rng::Rng::new(seed);
    let marks: Vec<[f64; 4]> = (0..40)
        .map(|_| {
            [
                rng.range(0.2, 0.8) * w as f64,
                rng.range(0.78, 0.95) * h as f64,
                rng.range(0.6, 1.5) * w as f64 / 320.0,
                rng.range(40.0, 120.0),
            ]
        })
        .collect();
    let texture: Vec<f64> = (0..64 * 32).map(|_| if rng.chance(0.5) { 190.0 } else { 30.0 }).collect();
    let (wf, hf, phase) = (w as f64, h as f64, seed as f64);
    let mut raw = Vec::with_capacity(60 * w * h);
    for k in 0..60 {
        let t = k as f64 / 10.0;
        let (sx, sy) = (0.006 * wf * (1.3 * t + phase).sin(), 0.008 * hf * (0.9 * t).sin());
        let (cx, cy) = (wf / 2.0 + 0.12 * wf * (0.8 * t).sin(), 0.45 * hf + 0.05 * hf * (1.1 * t).sin());
        let (turn, scale) = ((25.0 * (0.6 * t + 1.0).sin()).to_radians(), 1.0 + 0.15 * (0.5 * t).sin());
        let (bw, bh) = (0.14 * wf, 0.3 * hf);
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64 - sx, y as f64 - sy);
                let mut g = 200.0 + 10.0 * py / hf - 5.0 * px / wf;
                // (Each mark out to 5 of its radii: beyond, it darkens by less than 1e-3.)
                for [mx, my, r, dark] in &marks {
                    let d2 = (px - mx).powi(2) + (py - my).powi(2);
                    if d2 < 25.0 * r * r {
                        g -= dark * (-d2 / (2.0 * r * r)).exp();
                    }
                }
                let u = ((px - cx) * turn.cos() + (py - cy) * turn.sin()) / scale;
                let v = (-(px - cx) * turn.sin() + (py - cy) * turn.cos()) / scale;
                if u.abs() < bw && v.abs() < bh {
                    let i = (((v + bh) / (2.0 * bh) * 64.0) as usize).min(63);
                    let j = (((u + bw) / (2.0 * bw) * 32.0 + 4.0 * t) as usize) % 32;
                    g = texture[i * 32 + j];
                }
                raw.push(g.clamp(0.0, 255.0) as u8);
            }
        }
    }
    let size = format!("{w}x{h}");
    let mut child = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "gray", "-s", &size, "-r", "10"])
        .args(["-i", "-", "-pix_fmt", "yuv420p", "-c:v", "libx264", name])
        .current_dir(dir)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .expect("ffmpeg runs (scripts/setup.sh installs it)");
    use std::io::Write as _;
    child.stdin.take().unwrap().write_all(&raw).unwrap();
    assert!(child.wait().unwrap().success(), "{name}");
}

#[test]
fn a_swaying_camera_filming_a_hand_turning_a_box_turns_nowhere() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // With the background still only to the pixel, the tracker followed seed 8's box through a
    // turn. (It still walks some of these a step or two: see the README's real-footage notes.)
    let mut turned = Vec::new();
    for (seed, w, h) in [(1, 640, 480), (2, 640, 480), (4, 640, 480), (7, 320, 240), (8, 480, 360), (9, 480, 360)] {
        let name = format!("box{seed}.mp4");
        cup_like(d, &name, seed, w, h);
        let recs = vti(&["track", &name], b"", d).ok().records();
        let got = actions(&recs[0]);
        if count(&got, 2) + count(&got, 3) > 0 {
            turned.push(format!("seed {seed}, {w}x{h}: {got:?}"));
        }
    }
    assert!(turned.is_empty(), "a still camera turned: {turned:?}");
}

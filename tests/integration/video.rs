//! Integration tests: synthetic tours through `vti synth`, `vti track` and `vti keyframes`,
//! against the tours' exact ground truth, and malformed videos.

use std::path::Path;
use std::process::Command;

use crate::common::vti;
use serde_json::Value;

/// The action ids of a record's steps.
fn actions(record: &Value) -> Vec<u64> {
    record["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(|s| s["action"].as_u64().expect("action id"))
        .collect()
}

/// Net turns (degrees, left positive) between forward runs, and the number of forward steps.
fn turn_events(ids: &[u64], step: i64) -> (Vec<i64>, usize) {
    let (mut events, mut turn, mut forward) = (Vec::new(), 0, 0);
    for &a in ids {
        match a {
            2 => turn += step,
            3 => turn -= step,
            _ => {
                if a == 1 {
                    forward += 1;
                }
                if turn != 0 {
                    events.push(turn);
                    turn = 0;
                }
            }
        }
    }
    (events, forward)
}

/// Runs the `ffmpeg` command (scripts/setup.sh installs it) in `dir`.
fn ffmpeg(dir: &Path, args: &[&str]) {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .current_dir(dir)
        .status()
        .expect("ffmpeg runs (scripts/setup.sh installs it)");
    assert!(status.success(), "ffmpeg {args:?}");
}

fn synth(dir: &Path, name: &str, extra: &[&str]) -> Value {
    let mut args = vec!["synth", "--size", "320x240", "--fps", "10", "--depth", name];
    args.extend_from_slice(extra);
    let r = vti(&args, b"", dir).ok();
    r.records().pop().expect("the true record")
}

#[test]
fn a_tracked_synthetic_tour_gives_back_its_actions() {
    let dir = tempfile::tempdir().unwrap();
    for seed in ["3", "11"] {
        let name = format!("tour{seed}.mp4");
        let truth = synth(dir.path(), &name, &["--seed", seed, "--rooms", "3"]);
        assert!(dir.path().join(format!("{name}.gt.json")).exists());
        let gt: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join(format!("{name}.gt.json"))).unwrap(),
        )
        .unwrap();
        let frames = gt["frames"].as_array().unwrap().len();
        assert_eq!(
            std::fs::read_dir(dir.path().join(format!("{name}.depth")))
                .unwrap()
                .count(),
            frames
        );

        // With the true depth, and without depth using the eye-height and walking-speed priors.
        for depth in [true, false] {
            let mut args = vec!["track", name.as_str()];
            if depth {
                args.extend(["--depth-dir", "auto"]);
            }
            let r = vti(&args, b"", dir.path()).ok();
            let tracked = r.records().pop().unwrap();
            assert_eq!(tracked["camera"]["width"], 320);
            let (want, got) = (actions(&truth), actions(&tracked));
            assert_eq!(got.last(), Some(&0), "ends with a stop");
            let (want_turns, want_forward) = turn_events(&want, 30);
            let (got_turns, got_forward) = turn_events(&got, 30);
            let case = format!("seed {seed}, depth {depth}: turns {want_turns:?} vs {got_turns:?}");
            // Every turn in the right direction, each within one turn step.
            let big: Vec<i64> = want_turns
                .iter()
                .copied()
                .filter(|t| t.abs() > 30)
                .collect();
            let found: Vec<i64> = got_turns.iter().copied().filter(|t| t.abs() > 30).collect();
            assert_eq!(big.len(), found.len(), "{case}");
            for (w, g) in big.iter().zip(&found) {
                assert_eq!(w.signum(), g.signum(), "{case}");
                assert!((w - g).abs() <= 30, "{case}");
            }
            let ratio = got_forward as f64 / want_forward as f64;
            assert!(
                (0.85..=1.15).contains(&ratio),
                "{case}: {got_forward} vs {want_forward} forward steps"
            );
        }
    }
}

#[test]
fn keyframes_of_a_video_are_written_and_the_pipe_describes_it() {
    let dir = tempfile::tempdir().unwrap();
    synth(
        dir.path(),
        "walk.mkv",
        &["--actions", "1,1,1,1,2,2,2,1,1,1,1,3,3,1,1"],
    );
    let r = vti(
        &[
            "--workdir",
            "work",
            "keyframes",
            "--depth-dir",
            "auto",
            "walk.mkv",
        ],
        b"",
        dir.path(),
    )
    .ok();
    let record = r.records().pop().unwrap();
    let kfs = record["keyframes"].as_array().unwrap();
    assert!(kfs.len() >= 3, "{kfs:?}");
    for k in kfs {
        let image = k["image"].as_str().expect("keyframe image");
        let png = image::open(dir.path().join("work").join(image)).expect("a readable PNG");
        assert_eq!((png.width(), png.height()), (320, 240));
    }
    let described = vti(&["describe"], r.stdout().as_bytes(), dir.path())
        .ok()
        .stdout();
    assert!(described.to_lowercase().contains("left"), "{described}");
}

#[test]
fn rotated_videos_are_read_upright() {
    let dir = tempfile::tempdir().unwrap();
    synth(dir.path(), "flat.mp4", &["--actions", "2,2"]);
    // What a phone writes for portrait video: the rotation as metadata.
    ffmpeg(
        dir.path(),
        &[
            "-i",
            "flat.mp4",
            "-c",
            "copy",
            "-metadata:s:v",
            "rotate=90",
            "turned.mp4",
        ],
    );
    let r = vti(&["track", "turned.mp4"], b"", dir.path()).ok();
    let camera = &r.records()[0]["camera"];
    assert_eq!(
        (camera["width"].as_u64(), camera["height"].as_u64()),
        (Some(240), Some(320))
    );
}

#[test]
fn bad_videos_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("empty.mp4"), b"").unwrap();
    std::fs::write(d.join("text.mp4"), b"this is not a video\n").unwrap();
    synth(d, "good.mp4", &["--actions", "1,1,1,1"]);
    let whole = std::fs::read(d.join("good.mp4")).unwrap();
    std::fs::write(d.join("cut.mp4"), &whole[..whole.len() / 3]).unwrap();
    ffmpeg(d, &["-f", "lavfi", "-i", "sine=duration=1", "sound.mp4"]);
    for (file, says) in [
        ("empty.mp4", "empty"),
        ("text.mp4", "not a video"),
        ("sound.mp4", "no video stream"),
        ("missing.mp4", "missing.mp4"),
    ] {
        let r = vti(&["track", file], b"", d).fails();
        assert!(r.stderr().contains(says), "{file}: {}", r.stderr());
        let r = vti(&["keyframes", file], b"", d).fails();
        assert!(r.stderr().contains(file), "{file}: {}", r.stderr());
    }
    // A truncated file: what is there is tracked, or a clear error; never a panic.
    let r = vti(&["track", "cut.mp4"], b"", d);
    assert!(!r.stderr().contains("panicked"), "{}", r.stderr());
    // A depth folder that is not there.
    let r = vti(&["track", "--depth-dir", "nowhere", "good.mp4"], b"", d).fails();
    assert!(r.stderr().contains("nowhere"), "{}", r.stderr());
    // A very large frame: scaled down by default, refused at full size.
    let size = "size=8192x4608:rate=5:duration=0.4";
    ffmpeg(
        d,
        &[
            "-f",
            "lavfi",
            "-i",
            &format!("testsrc={size}"),
            "-c:v",
            "libx264",
            "-preset",
            "ultrafast",
            "big.mp4",
        ],
    );
    let r = vti(&["track", "--max-side", "0", "big.mp4"], b"", d).fails();
    assert!(r.stderr().contains("too large"), "{}", r.stderr());
    let r = vti(&["track", "big.mp4"], b"", d).ok();
    assert_eq!(r.records()[0]["camera"]["width"], 640);
    // A one-frame video is a trajectory of one stop.
    ffmpeg(d, &["-i", "good.mp4", "-frames:v", "1", "one.mp4"]);
    let r = vti(&["track", "one.mp4"], b"", d).ok();
    assert_eq!(actions(&r.records()[0]), [0]);
    for bad in [
        &["synth", "--size", "31x20", "x.mp4"][..],
        &["synth", "--rooms", "1", "x.mp4"],
        &["synth", "--actions", "1,9", "x.mp4"],
    ] {
        // Argument errors are clap's (with a usage hint); a bad room count is ours.
        let r = vti(bad, b"", d);
        assert!(
            !r.out.status.success() && !r.stderr().contains("panicked"),
            "{}",
            r.stderr()
        );
        assert!(!d.join("x.mp4").exists());
    }
}

#[test]
fn a_depth_model_feeds_the_odometry_and_bad_models_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, "walk.mp4", &["--actions", "1,1,1,1,2"]);
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx");
    let model = |name: &str| models.join(name).to_string_lossy().into_owned();
    // The tiny DA3 model's depth is wrong but metric: PnP uses it, which the per-frame methods show.
    let da3 = model("da3_metric.onnx");
    let r = vti(
        &[
            "track",
            "--depth-model",
            &da3,
            "--poses",
            "poses.jsonl",
            "walk.mp4",
        ],
        b"",
        d,
    )
    .ok();
    assert_eq!(r.records().len(), 1);
    let methods = std::fs::read_to_string(d.join("poses.jsonl")).unwrap();
    assert!(methods.contains("\"pnp\""), "{methods}");
    vti(&["track", "--poses", "mono.jsonl", "walk.mp4"], b"", d).ok();
    let mono = std::fs::read_to_string(d.join("mono.jsonl")).unwrap();
    assert!(!mono.contains("\"pnp\""), "{mono}");
    for (name, says) in [
        ("wrong_shape.onnx", "not a float image"),
        ("pose.onnx", "2 inputs"),
        ("missing.onnx", "no such model file"),
    ] {
        let r = vti(
            &["track", "--depth-model", &model(name), "walk.mp4"],
            b"",
            d,
        )
        .fails();
        assert!(r.stderr().contains(says), "{name}: {}", r.stderr());
    }
    // Keyframes get the model's depth too, for the occlusion tests of `vti render`.
    let r = vti(
        &[
            "--workdir",
            "w",
            "keyframes",
            "--depth-model",
            &da3,
            "walk.mp4",
        ],
        b"",
        d,
    )
    .ok();
    for kf in r.records()[0]["keyframes"].as_array().unwrap() {
        let depth = image::open(d.join("w").join(kf["depth"].as_str().expect("depth"))).unwrap();
        assert_eq!((depth.width(), depth.height()), (320, 240));
    }
    // A learned pose model replaces the odometry: 10 degrees left per frame pair.
    let pose = model("pose.onnx");
    let r = vti(
        &[
            "track",
            "--pose-model",
            &pose,
            "--poses",
            "learned.jsonl",
            "walk.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let frames = std::fs::read_to_string(d.join("learned.jsonl")).unwrap();
    let n = frames.lines().count() as i64;
    assert!(
        frames.lines().skip(1).all(|l| l.contains("\"learned\"")),
        "{frames}"
    );
    let (turns, _) = turn_events(&actions(&r.records()[0]), 30);
    let turned: i64 = turns.iter().sum();
    assert!(
        (turned - 10 * (n - 1)).abs() <= 15,
        "{turned} vs {} ({turns:?})",
        10 * (n - 1)
    );
    let r = vti(
        &[
            "keyframes",
            "--depth-model",
            &model("wrong_shape.onnx"),
            "walk.mp4",
        ],
        b"",
        d,
    )
    .fails();
    assert!(r.stderr().contains("wrong_shape.onnx"), "{}", r.stderr());
}

#[test]
fn the_bundled_tour_gives_keyframes_on_disk_and_its_true_turns() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let video = root.join("examples/tour/tour.mp4");
    let video = video.to_str().unwrap();
    let r = vti(&["--workdir", "work", "keyframes", video], b"", dir.path()).ok();
    let record = r.records().pop().unwrap();
    let kfs = record["keyframes"].as_array().unwrap();
    assert!(!kfs.is_empty());
    for k in kfs {
        let image = k["image"].as_str().expect("keyframe image");
        assert!(dir.path().join("work").join(image).is_file(), "{image}");
    }
    let truth: Value = serde_json::from_str(
        std::fs::read_to_string(root.join("examples/tour/truth.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    let (want, _) = turn_events(&actions(&truth), 30);
    let (got, _) = turn_events(&actions(&record), 30);
    assert_eq!(got, want);
}

#[test]
fn rendered_keyframes_have_masks_that_match_their_overlays() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(
        d,
        "walk.mp4",
        &[
            "--actions",
            "1,1,1,1,1,1,1,1,1,1,1,1,1,1,2,2,2,1,1,1,1,1,1,1,1,1,1,1,1",
        ],
    );
    let kf = vti(
        &[
            "--workdir",
            "w",
            "keyframes",
            "--depth-dir",
            "auto",
            // These actions walk through a wall, which a video shows as a shot cut.
            "--cuts",
            "ignore",
            "walk.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let r = vti(&["--workdir", "w", "render"], kf.stdout().as_bytes(), d).ok();
    let record = r.records().pop().unwrap();
    let events = record["events"].as_array().unwrap();
    let kfs = record["keyframes"].as_array().unwrap();
    let mut arrows = 0;
    for (k, kf) in kfs.iter().enumerate() {
        let read = |field: &str| {
            let rel = kf[field]
                .as_str()
                .unwrap_or_else(|| panic!("keyframe {k} has no {field}"));
            image::open(d.join("w").join(rel))
                .expect("a PNG")
                .into_rgb8()
        };
        let (frame, overlay, mask) = (read("image"), read("overlay"), read("mask"));
        assert_eq!(mask.dimensions(), frame.dimensions());
        assert!(mask.pixels().flat_map(|p| p.0).all(|v| v == 0 || v == 255));
        // Where the mask is set, the overlay differs from the frame.
        let (mut set, mut changed) = (0, 0);
        for ((m, o), f) in mask.pixels().zip(overlay.pixels()).zip(frame.pixels()) {
            if m.0.iter().any(|&v| v != 0) {
                set += 1;
                changed += (o != f) as usize;
            }
        }
        assert!(
            changed as f64 >= 0.9 * set as f64,
            "keyframe {k}: {changed} of {set}"
        );
        // The keyframe that starts the turn on the spot gets the arrow and no ribbon.
        let starts = kf["event"].as_u64().map_or(0, |e| e + 1) as usize;
        if events.get(starts).is_some_and(|e| e["kind"] == "left") && k + 1 < kfs.len() {
            arrows += 1;
            assert!(mask.pixels().any(|p| p[1] == 255) && mask.pixels().all(|p| p[0] == 0));
        }
    }
    assert_eq!(arrows, 1);
    // A record without keyframes is a one-line error.
    let plain = vti(&["track", "--cuts", "ignore", "walk.mp4"], b"", d).ok();
    let r = vti(&["--workdir", "w", "render"], plain.stdout().as_bytes(), d).fails();
    assert!(r.stderr().contains("no keyframes"), "{}", r.stderr());
}

#[test]
fn vti_video_prints_one_instruction_per_video_and_keeps_files_only_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, "a.mp4", &["--actions", "1,1,1,1,2,2,2,1,1,1,1"]);
    synth(
        d,
        "b.mp4",
        &["--actions", "1,1,1,1,3,3,3,1,1,1,1", "--seed", "5"],
    );
    let r = vti(&["video", "a.mp4", "b.mp4"], b"", d).ok();
    let lines: Vec<String> = r.stdout().lines().map(String::from).collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines[0].to_lowercase().contains("left"), "{lines:?}");
    assert!(lines[1].to_lowercase().contains("right"), "{lines:?}");
    // The same instruction as the pipe of stages.
    let kf = vti(&["--workdir", "w", "keyframes", "a.mp4"], b"", d).ok();
    let rendered = vti(&["--workdir", "w", "render"], kf.stdout().as_bytes(), d).ok();
    let piped = vti(
        &["--workdir", "w", "describe"],
        rendered.stdout().as_bytes(),
        d,
    )
    .ok();
    assert_eq!(piped.stdout().trim_end(), lines[0]);
    // Videos of the same name get records (and folders) of their own.
    std::fs::create_dir_all(d.join("other")).unwrap();
    std::fs::copy(d.join("b.mp4"), d.join("other/a.mp4")).unwrap();
    let r = vti(
        &[
            "--workdir",
            "kept",
            "video",
            "--format",
            "jsonl",
            "a.mp4",
            "other/a.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let records = r.records();
    assert_eq!(records[0]["id"], "a");
    assert_eq!(records[1]["id"], "a-2");
    assert_eq!(records[1]["instruction"].as_str().unwrap(), lines[1]);
    for record in &records {
        for kf in record["keyframes"].as_array().unwrap() {
            for field in ["image", "mask", "overlay"] {
                let path = kf[field].as_str().unwrap();
                let id = record["id"].as_str().unwrap();
                assert!(path.starts_with(&format!("{id}/")), "{path}");
                assert!(d.join("kept").join(path).is_file(), "{field}");
            }
        }
    }
    let r = vti(&["video", "missing.mp4"], b"", d).fails();
    assert!(r.stderr().contains("missing.mp4"), "{}", r.stderr());
}

/// In a batch, a corrupt video and a record that cannot be processed are named on stderr and
/// left out; the others are written, and the run ends with a summary and a failure status.
/// `--fail-fast` stops at the first.
#[test]
fn a_bad_item_in_a_batch_is_reported_and_the_rest_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, "a.mp4", &["--actions", "1,1,1,1,2,2,2,1,1,1,1"]);
    synth(d, "b.mp4", &["--actions", "1,1,3,3,1,1", "--seed", "5"]);
    std::fs::write(
        d.join("corrupt.mp4"),
        b"\x00\x00\x00\x18ftypisom not really a video",
    )
    .unwrap();
    let good = r#"{"vti":2,"id":"good","action_space":{"forward_m":0.25,"turn_deg":30.0},"steps":[{"action":1},{"action":2},{"action":0}]}"#;
    let bad = r#"{"vti":2,"id":"no-actions"}"#;
    std::fs::write(d.join("records.jsonl"), format!("{good}\n{bad}\n")).unwrap();
    let inputs = ["a.mp4", "corrupt.mp4", "records.jsonl", "b.mp4"];

    let mut args = vec!["--workdir", "w", "keyframes"];
    args.extend(inputs);
    let r = vti(&args, b"", d);
    assert!(!r.out.status.success());
    let ids: Vec<String> = r
        .records()
        .iter()
        .map(|x| x["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids, ["a", "good", "b"]);
    let err = r.stderr();
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 3, "{err}");
    assert!(lines[0].starts_with("vti: corrupt.mp4:"), "{err}");
    assert!(
        lines[1].contains("records.jsonl:2") && lines[1].contains("no-actions"),
        "{err}"
    );
    assert_eq!(lines[2], "vti: 2 of 5 inputs failed");
    assert!(!err.contains("panicked"), "{err}");

    let mut args = vec!["--workdir", "w", "--fail-fast", "keyframes"];
    args.extend(inputs);
    let r = vti(&args, b"", d).fails();
    assert_eq!(
        r.records().len(),
        1,
        "only the video before the corrupt one"
    );
    assert!(
        r.stderr().starts_with("vti: corrupt.mp4:"),
        "{}",
        r.stderr()
    );

    // The same in `vti video`, and with -o the good instructions are written whole.
    let r = vti(
        &["video", "-o", "out.txt", "a.mp4", "corrupt.mp4", "b.mp4"],
        b"",
        d,
    );
    assert!(!r.out.status.success());
    assert!(
        r.stderr().ends_with("vti: 1 of 3 videos failed\n"),
        "{}",
        r.stderr()
    );
    let out = std::fs::read_to_string(d.join("out.txt")).unwrap();
    assert_eq!(out.lines().count(), 2, "{out}");
    // When everything fails there is no output file.
    let r = vti(&["video", "-o", "none.txt", "corrupt.mp4"], b"", d).fails();
    assert!(
        r.stderr().starts_with("vti: corrupt.mp4:"),
        "{}",
        r.stderr()
    );
    assert!(!d.join("none.txt").exists());
}

#[test]
fn ribbons_from_tracked_poses_fall_on_the_ribbons_of_the_true_poses() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Portrait views with a 90° field, as the authors render: the floor is in view close ahead.
    let args = [
        "synth", "--size", "256x384", "--fov", "90", "--fps", "10", "--depth",
    ];
    vti(
        &[&args[..], &["--seed", "3", "--rooms", "3", "t.mp4"]].concat(),
        b"",
        d,
    )
    .ok();
    let tracked = vti(
        &[
            "--workdir",
            "w",
            "keyframes",
            "--fov",
            "90",
            "--depth-dir",
            "auto",
            "t.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let mut record: Value = serde_json::from_str(tracked.stdout().trim()).unwrap();
    let est = vti(
        &["--workdir", "w", "render"],
        tracked.stdout().as_bytes(),
        d,
    )
    .ok();
    let est: Value = serde_json::from_str(est.stdout().trim()).unwrap();
    // The same keyframes with the true camera pose at every step's frame.
    let gt: Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("t.mp4.gt.json")).unwrap()).unwrap();
    for step in record["steps"].as_array_mut().unwrap() {
        let frame = step["frame"].as_u64().unwrap() as usize;
        step["pose"] = gt["frames"][frame]["pose"].clone();
    }
    let copy = std::fs::read_dir(d.join("w/t")).unwrap();
    std::fs::create_dir_all(d.join("w2/t")).unwrap();
    for f in copy.flatten() {
        std::fs::copy(f.path(), d.join("w2/t").join(f.file_name())).unwrap();
    }
    let truth = vti(
        &["--workdir", "w2", "render"],
        format!("{record}\n").as_bytes(),
        d,
    )
    .ok();
    let truth: Value = serde_json::from_str(truth.stdout().trim()).unwrap();
    let red = |root: &str, kf: &Value| -> Vec<bool> {
        let mask = image::open(d.join(root).join(kf["mask"].as_str().unwrap()))
            .unwrap()
            .into_rgb8();
        mask.pixels().map(|p| p[0] != 0).collect()
    };
    let mut ious = Vec::new();
    for (a, b) in est["keyframes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(truth["keyframes"].as_array().unwrap())
    {
        let (x, y) = (red("w", a), red("w2", b));
        let (both, either) = x.iter().zip(&y).fold((0, 0), |(i, u), (p, q)| {
            (i + (*p && *q) as usize, u + (*p || *q) as usize)
        });
        // Compare where the truth draws a real ribbon (more than a stub's worth of pixels).
        if y.iter().filter(|&&v| v).count() > 1500 {
            ious.push(both as f64 / either as f64);
        }
    }
    assert!(ious.len() >= 2, "{ious:?}");
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    assert!(mean > 0.6, "mean IoU {mean:.2} over {ious:?}");
}

//! Integration tests: the `vti` binary on inputs the tests write themselves.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::common::{Run, vti};

use serde_json::{Value, json};

fn gzip(path: &Path, v: &Value) {
    let f = std::fs::File::create(path).unwrap();
    let mut enc = flate2::write::GzEncoder::new(f, flate2::Compression::fast());
    enc.write_all(&serde_json::to_vec(v).unwrap()).unwrap();
    enc.finish().unwrap();
}

/// A small R2R-CE-shaped split: trajectory 7 walked by episodes 1–3, trajectory 8 by episode 4.
fn write_split(dir: &Path) -> (PathBuf, PathBuf) {
    let episode = |id: u64, traj: u64, text: &str| {
        json!({
            "episode_id": id, "trajectory_id": traj, "scene_id": "mp3d/abc/abc.glb",
            "start_position": [1.0, 0.1, 2.0], "start_rotation": [0.0, std::f64::consts::FRAC_1_SQRT_2, 0.0, std::f64::consts::FRAC_1_SQRT_2],
            "info": {"geodesic_distance": 6.0},
            "goals": [{"position": [-3.0, 0.1, 0.0], "radius": 3.0}],
            "reference_path": [[1.0, 0.1, 2.0], [-3.0, 0.1, 2.0], [-3.0, 0.1, 0.0]],
            "instruction": {"instruction_text": text, "instruction_tokens": [4, 5, 0, 0]}
        })
    };
    let episodes = json!({
        "episodes": [
            episode(1, 7, "Walk forward and turn right. Stop by the sofa. "),
            episode(2, 7, "Go straight, then right, and wait at the couch."),
            episode(3, 7, "Head down the hall and turn right at the end."),
            episode(4, 8, "Turn around and leave the room."),
        ],
        "instruction_vocab": {"word_list": []}
    });
    // Forward 4 m, turn right 90° (6 × 15°), forward 2 m; then a turn-around and a short walk.
    let mut a: Vec<u8> = vec![1; 16];
    a.extend([3; 6]);
    a.extend([1; 8]);
    a.push(0);
    let mut b: Vec<u8> = vec![2; 12];
    b.extend([1; 5]);
    b.push(0);
    let gt = json!({
        "1": {"actions": a, "forward_steps": 24},
        "2": {"actions": a, "forward_steps": 24},
        "3": {"actions": a, "forward_steps": 24},
        "4": {"actions": b, "forward_steps": 5},
    });
    let (e, g) = (
        dir.join("val_tiny.json.gz"),
        dir.join("val_tiny_gt.json.gz"),
    );
    gzip(&e, &episodes);
    gzip(&g, &gt);
    (e, g)
}

fn import(dir: &Path, extra: &[&str]) -> Run {
    let mut args = vec![
        "dataset",
        "import",
        "r2r-ce",
        "--episodes",
        "val_tiny.json.gz",
        "--gt",
        "val_tiny_gt.json.gz",
    ];
    args.extend_from_slice(extra);
    vti(&args, b"", dir).ok()
}

#[test]
fn import_keyframes_describe_pipe() {
    let dir = tempfile::tempdir().unwrap();
    write_split(dir.path());
    let imported = import(dir.path(), &[]);
    let recs = imported.records();
    assert_eq!(recs.len(), 4);
    assert_eq!(recs[0]["id"], "val_tiny-ep1");
    assert_eq!(
        recs[0]["references"],
        json!(["Walk forward and turn right. Stop by the sofa."])
    );
    assert_eq!(recs[0]["steps"].as_array().unwrap().len(), 31);

    let keyframes = vti(
        &["keyframes", "--preset", "reference"],
        imported.stdout().as_bytes(),
        dir.path(),
    )
    .ok();
    let kf = keyframes.records();
    assert_eq!(kf.len(), 4);
    let texts: Vec<&str> = kf[0]["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["text"].as_str().unwrap())
        .collect();
    assert_eq!(
        texts,
        [
            "go forward for 4m",
            "turn right for 90 degrees",
            "go forward for 2m"
        ]
    );
    let steps: Vec<u64> = kf[0]["keyframes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [0, 16, 22, 30]);
    assert_eq!(kf[0]["edtc"]["preset"], "reference");
    // Stage output keeps what earlier stages wrote.
    assert_eq!(kf[0]["references"], recs[0]["references"]);
    assert_eq!(kf[0]["source"]["geodesic_distance"], 6.0);

    let described = vti(&["describe"], keyframes.stdout().as_bytes(), dir.path()).ok();
    let lines: Vec<String> = described.stdout().lines().map(String::from).collect();
    assert_eq!(lines.len(), 4, "one instruction per episode");
    let first = lines[0].to_lowercase();
    assert!(
        first.contains("four metres")
            && first.contains("turn right")
            && first.contains("two metres"),
        "{first}"
    );
    assert!(
        lines[3].to_lowercase().starts_with("turn around"),
        "{}",
        lines[3]
    );
    // Deterministic.
    let again = vti(&["describe"], keyframes.stdout().as_bytes(), dir.path()).ok();
    assert_eq!(again.stdout(), described.stdout());
    assert!(
        described.stderr().is_empty(),
        "stderr: {}",
        described.stderr()
    );
}

#[test]
fn trajectory_grouping_and_requantisation() {
    let dir = tempfile::tempdir().unwrap();
    write_split(dir.path());
    let recs = import(dir.path(), &["--group", "trajectory", "--turn-deg", "30"]).records();
    assert_eq!(recs.len(), 2);
    assert_eq!(recs[0]["id"], "val_tiny-tr7");
    assert_eq!(recs[0]["references"].as_array().unwrap().len(), 3);
    assert_eq!(recs[0]["source"]["episode_ids"], json!([1, 2, 3]));
    assert_eq!(recs[0]["action_space"]["turn_deg"], 30.0);
    let turns = recs[0]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["action"] == 3)
        .count();
    assert_eq!(turns, 3, "6 × 15° right is 3 × 30° right");
}

#[test]
fn describe_jsonl_fills_instruction_and_keeps_unknown_fields() {
    let dir = tempfile::tempdir().unwrap();
    let rec = json!({"vti": 1, "id": "x", "action_space": {"forward_m": 0.25, "turn_deg": 30.0},
        "steps": [{"action": 1, "lidar": "scan0.bin"}, {"action": 1}, {"action": 1}, {"action": 1}, {"action": 2}, {"action": 2}, {"action": 2}, {"action": 1}, {"action": 1}, {"action": 1}, {"action": 1}, {"action": 0}],
        "my_label": {"reviewed": true}});
    let out = vti(
        &["describe", "--format", "jsonl", "--style", "rxr"],
        format!("{rec}\n").as_bytes(),
        dir.path(),
    )
    .ok();
    let r = &out.records()[0];
    assert_eq!(r["my_label"], json!({"reviewed": true}));
    assert_eq!(r["steps"][0]["lidar"], "scan0.bin");
    assert_eq!(r["speaker"]["kind"], "builtin");
    assert_eq!(r["speaker"]["style"], "rxr");
    assert!(
        r["events"].is_array(),
        "describe compresses records that have no events yet"
    );
    let words = r["instruction"]
        .as_str()
        .unwrap()
        .split_whitespace()
        .count();
    assert!((50..=120).contains(&words), "{words} words");
}

#[test]
fn malformed_input_is_a_one_line_error_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = r#"{"vti":1,"id":"a","action_space":{"forward_m":0.25,"turn_deg":30},"steps":[{"action":1},{"action":0}]}"#;
    std::fs::write(
        dir.path().join("in.jsonl"),
        format!("{good}\n{{\"vti\": 1, \"id\": \n"),
    )
    .unwrap();
    let r = vti(&["keyframes", "in.jsonl"], b"", dir.path()).fails();
    assert!(
        r.stderr().starts_with("vti: in.jsonl:2: not valid JSON"),
        "{}",
        r.stderr()
    );

    let r = vti(&["describe"], b"{\"vti\": 9, \"id\": \"a\"}\n", dir.path()).fails();
    assert!(
        r.stderr().contains("-:1: record has schema version 9"),
        "{}",
        r.stderr()
    );

    let r = vti(
        &["keyframes"],
        b"{\"vti\": 1, \"id\": \"no-actions\"}\n",
        dir.path(),
    )
    .fails();
    assert!(
        r.stderr().contains("record no-actions: has no actions"),
        "{}",
        r.stderr()
    );

    let r = vti(&["describe"], b"\xff\xfe\n", dir.path()).fails();
    assert!(r.stderr().contains("not valid UTF-8"), "{}", r.stderr());

    let r = vti(&["describe", "tour.mp4"], b"", dir.path()).fails();
    assert!(
        r.stderr()
            .contains("tour.mp4: this command reads records, not videos"),
        "{}",
        r.stderr()
    );
    let r = vti(&["keyframes", "tour.mp4"], b"", dir.path()).fails();
    assert!(r.stderr().contains("tour.mp4"), "{}", r.stderr());

    let r = vti(&["keyframes", "missing.jsonl"], b"", dir.path()).fails();
    assert!(r.stderr().contains("missing.jsonl"), "{}", r.stderr());

    let r = vti(&["keyframes", "--max-frames", "1"], b"", dir.path()).fails();
    assert!(
        r.stderr().contains("max frames must be at least 2"),
        "{}",
        r.stderr()
    );

    let r = vti(
        &["dataset", "import", "r2r-ce", "--episodes", "in.jsonl"],
        b"",
        dir.path(),
    )
    .fails();
    assert!(
        r.stderr().contains("in.jsonl: not a VLN-CE episodes file"),
        "{}",
        r.stderr()
    );
}

#[test]
fn empty_input_is_not_an_error() {
    let dir = tempfile::tempdir().unwrap();
    for stage in ["keyframes", "describe"] {
        let r = vti(&[stage], b"", dir.path()).ok();
        assert!(r.stdout().is_empty() && r.stderr().is_empty());
        let r = vti(&[stage], b"\n  \n", dir.path()).ok();
        assert!(r.stdout().is_empty());
    }
}

#[test]
fn failed_runs_leave_no_output_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = r#"{"vti":1,"id":"a","action_space":{"forward_m":0.25,"turn_deg":30},"steps":[{"action":1},{"action":0}]}"#;
    let input = format!("{good}\n{good}\nnot json\n");
    vti(
        &["keyframes", "-o", "out.jsonl"],
        input.as_bytes(),
        dir.path(),
    )
    .fails();
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(names.is_empty(), "left behind: {names:?}");
    vti(
        &["keyframes", "-o", "out.jsonl"],
        format!("{good}\n").as_bytes(),
        dir.path(),
    )
    .ok();
    assert_eq!(
        std::fs::read_to_string(dir.path().join("out.jsonl"))
            .unwrap()
            .lines()
            .count(),
        1
    );
}

#[test]
fn closed_stdout_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let rec = r#"{"vti":1,"id":"a","action_space":{"forward_m":0.25,"turn_deg":30},"steps":[{"action":1},{"action":1},{"action":3},{"action":1},{"action":0}]}"#;
    let input: String = std::iter::repeat_n(format!("{rec}\n"), 20_000).collect();
    std::fs::write(dir.path().join("many.jsonl"), input).unwrap();
    for args in [
        &["describe", "many.jsonl"][..],
        &["keyframes", "many.jsonl"][..],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_vti"))
            .args(args)
            .current_dir(dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        assert!(!first.is_empty());
        // The reader is gone now, like `| head -1`.
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "{args:?}: {:?}", out.status);
        assert!(
            out.stderr.is_empty(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn help_has_examples_and_version_is_printed() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        &["--help"][..],
        &["keyframes", "--help"],
        &["describe", "--help"],
        &["dataset", "import", "--help"],
        &["train", "sft", "--help"],
    ] {
        let mut a = args.to_vec();
        let r = vti(&a, b"", dir.path()).ok();
        assert!(r.stdout().contains("Examples:"), "{a:?}");
        a.retain(|x| *x != "--help");
        assert!(r.stdout().contains("vti"), "{a:?}");
    }
    let r = vti(&["--version"], b"", dir.path()).ok();
    assert!(r.stdout().starts_with("vti "), "{}", r.stdout());
}

#[test]
fn eval_scores_records_and_reports_what_it_cannot_compute() {
    let dir = tempfile::tempdir().unwrap();
    let recs = [
        json!({"vti": 1, "id": "t1", "instruction": "Walk past the sofa and stop.", "references": ["Walk past the sofa and stop.", "Go by the couch."], "source": {"kind": "r2r-ce", "trajectory_id": 1}}),
        json!({"vti": 1, "id": "t2", "instruction": "Turn left.", "references": ["Turn right and wait."], "source": {"kind": "r2r-ce", "trajectory_id": 2}}),
    ];
    let input: String = recs.iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(dir.path().join("pred.jsonl"), &input).unwrap();
    let r = vti(
        &[
            "eval",
            "--format",
            "json",
            "--per-item",
            "items.jsonl",
            "--meteor-data",
            "no-such-dir",
            "pred.jsonl",
        ],
        b"",
        dir.path(),
    )
    .ok();
    let v: Value = serde_json::from_str(r.stdout().trim()).unwrap();
    for k in ["BLEU-1", "BLEU-2", "BLEU-3", "BLEU-4", "ROUGE-L", "CIDEr"] {
        assert!(v[k].as_f64().is_some_and(|x| x.is_finite()), "{k}: {v}");
    }
    assert!(v["METEOR"].is_null() && v["SPICE"].is_null(), "{v}");
    assert!(
        v["unavailable"]["METEOR"]
            .as_str()
            .unwrap()
            .contains("no-such-dir"),
        "{v}"
    );
    assert!(v["unavailable"]["SPICE"].as_str().is_some());
    assert_eq!(v["items"], 2);
    let per_item = std::fs::read_to_string(dir.path().join("items.jsonl")).unwrap();
    assert_eq!(per_item.lines().count(), 2);
    assert!(per_item.lines().next().unwrap().contains("\"id\":\"t1\""));

    let table = vti(
        &["eval", "--meteor-data", "no-such-dir"],
        input.as_bytes(),
        dir.path(),
    )
    .ok()
    .stdout();
    assert!(
        table.contains("BLEU-4")
            && table.contains("METEOR    unavailable:")
            && table.contains("items     2"),
        "{table}"
    );

    // With METEOR's data (scripts/setup.sh installs it in the data directory), METEOR is a
    // number, with no variable set: the binary finds the data itself.
    crate::common::meteor_data();
    let with = vti(&["eval", "--format", "json", "pred.jsonl"], b"", dir.path()).ok();
    let w: Value = serde_json::from_str(with.stdout().trim()).unwrap();
    assert!(
        w["METEOR"]
            .as_f64()
            .is_some_and(|x| (0.0..=1.0).contains(&x)),
        "{w}"
    );

    // References joined from an R2R-style file by trajectory id.
    std::fs::write(dir.path().join("refs.json"), r#"[{"path_id": 1, "instructions": ["a", "b", "c"]}, {"path_id": 2, "instructions": ["d"]}]"#).unwrap();
    let joined = vti(
        &[
            "eval",
            "--format",
            "json",
            "--references",
            "refs.json",
            "pred.jsonl",
        ],
        b"",
        dir.path(),
    )
    .ok();
    let j: Value = serde_json::from_str(joined.stdout().trim()).unwrap();
    assert_eq!(j["items"], 2);
    assert_ne!(j["BLEU-1"], v["BLEU-1"]);
}

#[test]
fn eval_bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let r = vti(&["eval"], b"", dir.path()).fails();
    assert!(r.stderr().contains("nothing to evaluate"), "{}", r.stderr());
    let r = vti(
        &["eval"],
        b"{\"instruction\": \"go\", \"references\": []}\n",
        dir.path(),
    )
    .fails();
    assert!(
        r.stderr()
            .contains("-:1: item 1 has an empty reference list"),
        "{}",
        r.stderr()
    );
    let r = vti(
        &["eval"],
        b"{\"instruction\": \"go\"}\n{\"references\": [\"x\"]}\n",
        dir.path(),
    )
    .fails();
    assert!(
        r.stderr().contains("has no \"references\""),
        "{}",
        r.stderr()
    );
    let r = vti(&["eval"], b"{\"instruction\": \"\xff\"}\n", dir.path()).fails();
    assert!(r.stderr().contains("not valid UTF-8"), "{}", r.stderr());
    let r = vti(
        &["eval", "--references", "missing.json"],
        b"{\"instruction\": \"go\", \"trajectory_id\": 3}\n",
        dir.path(),
    )
    .fails();
    assert!(r.stderr().contains("missing.json"), "{}", r.stderr());
}

/// `vti doctor` says what it found and where; what is asked for and missing fails, in one line.
#[test]
fn doctor_lists_what_it_found() {
    let dir = tempfile::tempdir().unwrap();
    let r = vti(&["doctor"], b"", dir.path()).ok();
    let out = r.stdout();
    let line = |what: &str| {
        out.lines()
            .find(|l| l.starts_with(what))
            .unwrap_or_else(|| panic!("no {what} line:\n{out}"))
            .to_string()
    };
    assert!(line("FFmpeg").contains("libavformat"), "{out}");
    assert!(line("OpenCV").chars().any(|c| c.is_ascii_digit()), "{out}");
    // scripts/setup.sh put both in the data directory, where vti finds them unaided.
    let data = crate::common::data_dir();
    assert!(
        line("ONNX Runtime").contains(&data.join("lib").display().to_string()),
        "{out}"
    );
    crate::common::meteor_data();
    assert!(
        line("METEOR data").contains(&data.join("meteor").display().to_string()),
        "{out}"
    );
    assert!(
        line("SPICE").contains("missing:") || line("SPICE").contains("spice"),
        "{out}"
    );
    if cfg!(feature = "cuda") {
        let cuda = line("CUDA");
        assert!(cuda.contains("no usable GPU") || cuda.contains("GPU 0 usable"), "{out}");
        assert!(line("features").contains("video, cuda"), "{out}");
    } else {
        assert!(line("CUDA").contains("`cuda` feature"), "{out}");
        assert!(line("features").contains("video (built without: cuda)"), "{out}");
    }

    let need = vti(&["doctor", "--need", "onnx,meteor"], b"", dir.path()).ok();
    assert_eq!(need.stdout(), out);
    if !cfg!(feature = "cuda") {
        let r = vti(&["doctor", "--need", "cuda"], b"", dir.path()).fails();
        assert!(r.stderr().contains("CUDA"), "{}", r.stderr());
    }
    // A variable that names something missing is a mistake worth failing for.
    let bad = Command::new(env!("CARGO_BIN_EXE_vti"))
        .arg("doctor")
        .env("ORT_DYLIB_PATH", dir.path().join("no-such-lib.so"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("ONNX Runtime"), "{err}");
}

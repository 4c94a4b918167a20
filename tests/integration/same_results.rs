//! The redesign of the stages (issue 13) changed nothing that vti computes: the outputs of
//! `tests/fixtures/before/`, written by the vti of commit 949b76a with
//! `scripts/fixtures/make_before_outputs.sh`, are what this vti writes, byte for byte, once its
//! records are read back in the old schema (version 1, no `step_poses`), but for the built-in
//! speaker's wording, changed since; and `vti video` gives what the pipe of stages gives. The
//! bundled tour's three files (`tour.*`) were written again when tracking changed on purpose
//! (issue 17: the floor scale, the level walk, `segment`): its third walk is now "about three
//! metres", as in the tour's truth, where it was four. `tour.jsonl` was written once more when
//! few floor paces began to move the walking-speed prior and the floor test began to give a
//! wall the same level walk: its poses moved by millimetres and more frames are floor-scaled;
//! its events and instruction stayed. `tour.files.sha256` was written again when the prompts began
//! to be drawn by vti's own rasteriser instead of OpenCV (issue 31): the masks and overlays
//! changed, the frames did not. `tour.jsonl` and `tour.files.sha256` were written again when the
//! odometry began to choose between a turn and a walk by GRIC and to keep a turning camera's
//! pitch and roll (issue 32): poses moved by a millimetre or less, one keyframe's prompt with
//! them; the events and the instruction stayed. They were written again when steps at the
//! walking-speed prior's pace began to be taken in any direction and at the keyframe's height
//! (issue 32): the path's height, which climbed 0.14 m, stays at the floor's, and with it the
//! events' `rise_m` and one keyframe's prompt; the events' steps and the instruction stayed.
//! They were written again when the essential matrix's RANSAC became vti's own (issue 32: the
//! same samples as OpenCV's, more precise roots): poses moved by a tenth of a millimetre or less,
//! one frame's scale and one keyframe's prompt with them; the events and the instruction stayed.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::vti;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn before(name: &str) -> String {
    std::fs::read_to_string(root().join("tests/fixtures/before").join(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Records of this vti as vti 1 wrote them: schema version 1, no `step_poses`.
pub fn as_version_1(jsonl: &str) -> String {
    let mut out = String::new();
    for line in jsonl.lines() {
        let line = line
            .strip_prefix("{\"vti\":2,")
            .map(|rest| format!("{{\"vti\":1,{rest}"))
            .unwrap_or_else(|| panic!("not a version 2 record: {line}"));
        let line = line
            .replace("\"step_poses\":\"agent\",", "")
            .replace("\"step_poses\":\"camera\",", "");
        out.push_str(&line);
        out.push('\n');
    }
    out
}

/// Records without what the speaker wrote (`instruction`, `speaker`): the built-in speaker's
/// wording changed in issue 17 (it no longer leaves out turns that must be said), nothing else.
pub fn unspoken(jsonl: &str) -> String {
    let mut out = String::new();
    for line in jsonl.lines() {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("instruction");
        o.remove("speaker");
        out.push_str(&format!("{v}\n"));
    }
    out
}

/// `sha256sum` of every file under `dir`, as `make_before_outputs.sh` lists them.
pub fn file_hashes(dir: &Path) -> String {
    let out = Command::new("sh")
        .arg("-c")
        .arg("find . -type f | LC_ALL=C sort | xargs sha256sum")
        .current_dir(dir)
        .output()
        .expect("sha256sum runs");
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_main_command_gives_what_it_gave_before() {
    let text = vti(&["video", "examples/tour/tour.mp4"], b"", &root())
        .ok()
        .stdout();

    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("work");
    let w = work.to_str().unwrap();
    // vti 1's default EDTC preset was `paper`; the default is now `reference` everywhere (which
    // gives this tour the same instruction, above, from other keyframes).
    let one = vti(
        &[
            "--workdir",
            w,
            "video",
            "--edtc",
            "paper",
            "--format",
            "jsonl",
            "examples/tour/tour.mp4",
        ],
        b"",
        &root(),
    )
    .ok()
    .stdout();
    assert_eq!(
        unspoken(&as_version_1(&one)),
        unspoken(&before("tour.jsonl"))
    );
    let record: serde_json::Value = serde_json::from_str(one.lines().next().unwrap()).unwrap();
    assert_eq!(
        text,
        format!("{}\n", record["instruction"].as_str().unwrap())
    );
    assert_eq!(file_hashes(&work), before("tour.files.sha256"));

    // The same stages one per process.
    let piped = dir.path().join("piped");
    let p = piped.to_str().unwrap();
    let kf = vti(
        &[
            "--workdir",
            p,
            "keyframes",
            "--preset",
            "paper",
            "examples/tour/tour.mp4",
        ],
        b"",
        &root(),
    )
    .ok()
    .stdout();
    let rendered = vti(&["--workdir", p, "render"], kf.as_bytes(), &root())
        .ok()
        .stdout();
    let described = vti(
        &["--workdir", p, "describe", "--format", "jsonl"],
        rendered.as_bytes(),
        &root(),
    )
    .ok()
    .stdout();
    assert_eq!(described, one, "vti video and the pipe of stages differ");
    assert_eq!(file_hashes(&piped), file_hashes(&work));
}

#[test]
fn the_bundled_episodes_give_what_they_gave_before() {
    // Run where the script ran, so that records name the files alike. Nothing is written.
    let imported = vti(
        &[
            "dataset",
            "import",
            "r2r-ce",
            "--episodes",
            "examples/r2r-ce-tiny/episodes.json",
            "--gt",
            "examples/r2r-ce-tiny/episodes_gt.json",
        ],
        b"",
        &root(),
    )
    .ok()
    .stdout();
    for preset in ["reference", "paper"] {
        let kf = vti(
            &["keyframes", "--preset", preset],
            imported.as_bytes(),
            &root(),
        )
        .ok()
        .stdout();
        let described = vti(&["describe", "--format", "jsonl"], kf.as_bytes(), &root())
            .ok()
            .stdout();
        assert_eq!(
            unspoken(&as_version_1(&described)),
            unspoken(&before(&format!("r2r-ce-tiny.{preset}.jsonl"))),
            "{preset}"
        );
    }
}

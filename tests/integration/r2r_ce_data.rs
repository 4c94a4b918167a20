//! The acceptance pipe on real R2R-CE data, when it is available.
//!
//! The data is not part of the repository: it is looked for in `$VTI_R2R_CE_DIR`, else in
//! `../shared/data/r2r-ce` beside the checkout. `build.rs` looks when the tests are built;
//! without the data the test is compiled as ignored, and the test run lists it so, with why.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn data_dir() -> PathBuf {
    let dir = match std::env::var_os("VTI_R2R_CE_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/r2r-ce"),
    };
    assert!(
        dir.join("val_seen_gt.json.gz").exists(),
        "no R2R-CE data in {} (set VTI_R2R_CE_DIR)",
        dir.display()
    );
    dir
}

fn vti(args: &[&str], stdin: Vec<u8>) -> Vec<u8> {
    vti_in(Path::new("."), args, stdin)
}

/// `vti ARGS` run in `dir`.
fn vti_in(dir: &Path, args: &[&str], stdin: Vec<u8>) -> Vec<u8> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vti"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || std::io::Write::write_all(&mut input, &stdin));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(
        out.status.success(),
        "vti {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

#[test]
#[cfg_attr(
    not(r2r_ce_data),
    ignore = "no R2R-CE data in $VTI_R2R_CE_DIR or ../shared/data/r2r-ce when the tests were built"
)]
fn val_seen_gets_one_instruction_per_episode() {
    let dir = data_dir();
    let eps = dir.join("val_seen.json.gz");
    let gt = dir.join("val_seen_gt.json.gz");
    let episodes: serde_json::Value = serde_json::from_reader(flate2::read::GzDecoder::new(
        std::fs::File::open(&eps).unwrap(),
    ))
    .unwrap();
    let n = episodes["episodes"].as_array().unwrap().len();

    let imported = vti(
        &[
            "dataset",
            "import",
            "r2r-ce",
            "--episodes",
            eps.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
        ],
        Vec::new(),
    );
    let compressed = vti(&["keyframes", "--preset", "reference"], imported);
    let text = String::from_utf8(vti(&["describe"], compressed)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), n);
    for l in lines {
        let words = l.split_whitespace().count();
        assert!((15..=45).contains(&words), "{words} words: {l}");
    }
}

fn sha256(data: &[u8]) -> String {
    let mut child = Command::new("sha256sum")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("sha256sum runs");
    let mut input = child.stdin.take().unwrap();
    let data = data.to_vec();
    let writer = std::thread::spawn(move || std::io::Write::write_all(&mut input, &data));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    String::from_utf8(out.stdout).unwrap()[..64].to_string()
}

/// The redesign of issue 13 changed nothing on val_seen: keyframes, both presets, hash as the vti
/// of commit 949b76a's did (`tests/fixtures/before/val_seen.sha256`); the built-in speaker's
/// instructions are faithful to every route.
#[test]
#[cfg_attr(
    not(r2r_ce_data),
    ignore = "no R2R-CE data in $VTI_R2R_CE_DIR or ../shared/data/r2r-ce when the tests were built"
)]
fn val_seen_gives_what_it_gave_before() {
    let dir = data_dir();
    let want = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/before/val_seen.sha256"),
    )
    .unwrap();
    // Run in the data's folder, as the script did, so that records name the file alike.
    let imported = vti_in(
        &dir,
        &[
            "dataset",
            "import",
            "r2r-ce",
            "--episodes",
            "val_seen.json.gz",
            "--gt",
            "val_seen_gt.json.gz",
        ],
        Vec::new(),
    );
    let old = |out: Vec<u8>| {
        crate::same_results::as_version_1(&String::from_utf8(out).unwrap()).into_bytes()
    };
    // The built-in speaker's wording changed since (issue 17: it no longer leaves out turns that
    // must be said), so the instructions are checked for that instead of against the old bytes;
    // describe adds nothing else to the keyframes' records.
    let mut got = String::new();
    for preset in ["reference", "paper"] {
        let kf = vti(&["keyframes", "--preset", preset], imported.clone());
        let described = vti(&["describe", "--format", "jsonl"], kf.clone());
        got.push_str(&format!("{}  {preset}.kf.jsonl\n", sha256(&old(kf))));
        let eval = vti(
            &["eval", "--faithfulness", "--meteor-data", "none"],
            described,
        );
        let eval = String::from_utf8(eval).unwrap();
        assert!(
            eval.contains("Faithful  1.0000") && eval.contains("Exact     1.0000"),
            "{preset}: {eval}"
        );
    }
    let want: String = want
        .lines()
        .filter(|l| l.ends_with("kf.jsonl"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(got, want);
}

//! The acceptance pipe on real R2R-CE data, when it is available.
//!
//! The data is not part of the repository: it is looked for in `$VTI_R2R_CE_DIR`, else in
//! `../shared/data/r2r-ce` beside the checkout. Without it this test says that it was skipped.

use std::path::PathBuf;
use std::process::{Command, Stdio};

fn data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("VTI_R2R_CE_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/r2r-ce"),
    };
    dir.join("val_seen_gt.json.gz").exists().then_some(dir)
}

fn vti(args: &[&str], stdin: Vec<u8>) -> Vec<u8> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vti"))
        .args(args)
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
fn val_seen_gets_one_instruction_per_episode() {
    let Some(dir) = data_dir() else {
        eprintln!(
            "SKIPPED val_seen_gets_one_instruction_per_episode: no R2R-CE data (set VTI_R2R_CE_DIR)"
        );
        return;
    };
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

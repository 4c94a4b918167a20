//! The GPU bundle (scripts/gpu/bundle.sh, which scripts/test.sh runs before the tests): its size,
//! the lean CUDA build in it (what it links, what it still does, what it says it lacks), and its
//! check run on the CPU from an empty folder with a minimal environment, as on a GPU machine
//! that has none of this checkout.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::common::{Run, run_binary, tiny_checkpoint, vti};

/// The bundle scripts/test.sh made (`VTI_GPU_BUNDLE` names another).
fn bundle() -> PathBuf {
    let dir = std::env::var_os("VTI_GPU_BUNDLE").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("target/gpu-bundle"),
        PathBuf::from,
    );
    assert!(
        dir.join("vti.gz").is_file(),
        "no GPU bundle in {}: scripts/test.sh makes it (scripts/gpu/bundle.sh --profile dev)",
        dir.display()
    );
    dir
}

/// The bundle's lean vti, unpacked into `dir`.
fn lean_vti(dir: &Path) -> PathBuf {
    let bin = dir.join("vti-lean");
    let gz = std::fs::read(bundle().join("vti.gz")).unwrap();
    let mut out = Vec::new();
    std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&gz[..]), &mut out).unwrap();
    std::fs::write(&bin, out).unwrap();
    std::fs::set_permissions(&bin, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    bin
}

/// The environment the lean binary runs in here: CUDA's link stubs stand in for the libraries
/// a GPU machine has (this one has none).
fn stubs() -> String {
    bundle().join("stubs").display().to_string()
}

fn lean(bin: &Path, args: &[&str], stdin: &[u8], dir: &Path) -> Run {
    run_binary(bin, args, stdin, dir, &[("LD_LIBRARY_PATH", &stubs())])
}

fn du_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| {
            let m = e.metadata().unwrap();
            if m.is_dir() { du_bytes(&e.path()) } else { m.len() }
        })
        .sum()
}

#[test]
fn the_bundle_fits_in_sixty_mebibytes() {
    let bytes = du_bytes(&bundle());
    assert!(bytes <= 60 << 20, "{} MiB", bytes >> 20);
}

#[test]
fn the_lean_binary_links_only_the_c_runtime_and_cuda() {
    let dir = tempfile::tempdir().unwrap();
    let bin = lean_vti(dir.path());
    let out = Command::new("ldd")
        .arg(&bin)
        .env("LD_LIBRARY_PATH", stubs())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let allowed = [
        "linux-vdso.so.1",
        "/lib64/ld-linux-x86-64.so.2",
        "libc.so.6",
        "libm.so.6",
        "libdl.so.2",
        "libpthread.so.0",
        "librt.so.1",
        "libstdc++.so.6",
        "libgcc_s.so.1",
        "libcuda.so.1",
        "libcudart.so.13",
        "libcublas.so.13",
        "libcublasLt.so.13",
        "libcurand.so.10",
        "libnvrtc.so.13",
    ];
    let libs: Vec<&str> = text.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert!(libs.contains(&"libc.so.6") && libs.contains(&"libcuda.so.1"), "{text}");
    for lib in &libs {
        assert!(allowed.contains(lib), "the lean vti links {lib}:\n{text}");
    }
    assert!(!text.contains("not found"), "{text}");
}

#[test]
fn the_lean_binary_renders_describes_and_trains_and_names_what_it_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bin = lean_vti(d);
    let b = bundle();
    let records = std::fs::read_to_string(b.join("records/tours.jsonl")).unwrap();
    // The keyframes' frames, where the records name them, in a work folder for each build.
    for w in ["w", "w-full"] {
        let copy = Command::new("cp")
            .args(["-r", b.join("records/work").to_str().unwrap(), d.join(w).to_str().unwrap()])
            .status()
            .unwrap();
        assert!(copy.success());
    }

    // Rendering records draws the same prompts as the full build (one rasteriser, no OpenCV).
    let ours = lean(&bin, &["--workdir", "w", "render"], records.as_bytes(), d).ok();
    let theirs = vti(&["--workdir", "w-full", "render"], records.as_bytes(), d).ok();
    assert_eq!(ours.stdout(), theirs.stdout());
    let rendered = ours.records();
    assert_eq!(rendered.len(), 2);
    for kf in rendered.iter().flat_map(|r| r["keyframes"].as_array().unwrap()) {
        for field in ["mask", "overlay"] {
            let path = kf[field].as_str().unwrap();
            let (a, b) = (std::fs::read(d.join("w").join(path)), std::fs::read(d.join("w-full").join(path)));
            assert!(a.unwrap() == b.unwrap(), "{field} {path} differs between the lean and the full build");
        }
    }

    let ckpt = tiny_checkpoint(d);
    let ckpt = ckpt.to_str().unwrap();
    let rendered = ours.stdout();
    let said = lean(
        &bin,
        &["--workdir", "w", "describe", "--speaker", "vlm", "--model", ckpt, "--max-new-tokens", "8"],
        rendered.as_bytes(),
        d,
    )
    .ok();
    let full_said = vti(
        &["--workdir", "w", "describe", "--speaker", "vlm", "--model", ckpt, "--max-new-tokens", "8"],
        rendered.as_bytes(),
        d,
    )
    .ok();
    assert_eq!(said.stdout(), full_said.stdout(), "the lean build writes other instructions");
    assert_eq!(said.stdout().lines().count(), 2);

    std::fs::write(d.join("tours.jsonl"), &rendered).unwrap();
    lean(
        &bin,
        &["--workdir", "w", "train", "sft", "tours.jsonl", "--model", ckpt, "--out", "run", "--batch", "1",
          "--max-steps", "1", "--save-every", "0", "--recompute"],
        b"",
        d,
    )
    .ok();
    let log = std::fs::read_to_string(d.join("run/log.jsonl")).unwrap();
    let step: serde_json::Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
    assert!(step["loss"].as_f64().unwrap().is_finite(), "{step}");
    assert!(d.join("run/final/model.safetensors").is_file());

    // What needs the video feature says so, in one line.
    std::fs::write(d.join("tour.mp4"), b"not looked at").unwrap();
    for args in [&["video", "tour.mp4"][..], &["keyframes", "tour.mp4"], &["track", "tour.mp4"]] {
        let err = lean(&bin, args, b"", d).fails().stderr();
        assert!(err.contains("`video` feature"), "{args:?}: {err}");
    }
    // Without a GPU (the stubs answer "no device"), asking for CUDA is a one-line error.
    let err = lean(
        &bin,
        &["--workdir", "w", "describe", "--speaker", "vlm", "--model", ckpt, "--device", "cuda"],
        rendered.as_bytes(),
        d,
    )
    .fails()
    .stderr();
    assert!(err.contains("cannot use CUDA"), "{err}");
    let doctor = lean(&bin, &["doctor"], b"", d).ok().stdout();
    assert!(doctor.lines().any(|l| l.starts_with("features") && l.contains("cuda (built without: video)")), "{doctor}");
    assert!(doctor.contains("FFmpeg          missing: this vti needs vti's `video` feature"), "{doctor}");
}

#[test]
fn the_check_passes_on_the_cpu_from_an_empty_folder_with_a_minimal_environment() {
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("bundle");
    let status = Command::new("cp")
        .args(["-r", bundle().to_str().unwrap(), copy.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let table = dir.path().join("table.md");
    let out = Command::new("env")
        .args(["-i", "PATH=/usr/bin:/bin"])
        .arg(format!("HOME={}", dir.path().display()))
        .arg("bash")
        .arg(copy.join("check.sh"))
        .args(["--device", "cpu", "--quick", "--python"])
        .arg(&python)
        .arg("--out")
        .arg(&table)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "check.sh failed:\n{printed}\n{said}");
    let written = std::fs::read_to_string(&table).unwrap();
    assert_eq!(written.trim(), printed.trim(), "the table printed is the table written");
    // Part 1 compares the CPU's own kernels with the plain ops CUDA runs; 4 and 5 measure.
    for want in [
        "| 1. CPU, plain ops (VTI_PLAIN_OPS=1) vs CPU, f32 |",
        "| 1. CPU, plain ops (VTI_PLAIN_OPS=1) vs CPU, bf16 |",
        "| 4. train sft, tiny checkpoint",
        "| 4. train grpo, tiny checkpoint",
        "| 5. serve, cpu, 1 clients, --max-batch 8 |",
        "| 5. serve, cpu, 8 clients, --max-batch 8 |",
    ] {
        assert!(written.contains(want), "no row {want:?} in:\n{written}");
    }
    assert!(!written.contains("FAIL"), "{written}");
    // Parts 2 and 3 need torch, which the project's Python lacks: they say so instead of failing.
    assert!(written.contains("| 2. vti vs transformers | not run: "), "{written}");
    // Nothing it ran reached into this checkout.
    assert!(!said.contains(env!("CARGO_MANIFEST_DIR")), "{said}");
}

/// Without video the rest of the pipe is the same: R2R-CE episodes imported, keyframed from
/// their poses, described, evaluated and reported by the lean binary give what the full one
/// gives.
#[test]
fn the_lean_binary_imports_describes_evaluates_and_reports_as_the_full_one_does() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bin = lean_vti(d);
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/r2r-ce-tiny");
    let (episodes, gt) = (examples.join("episodes.json"), examples.join("episodes_gt.json"));
    let import = [
        "dataset", "import", "r2r-ce", "--episodes", episodes.to_str().unwrap(), "--gt", gt.to_str().unwrap(),
    ];
    let both = |args: &[&str], stdin: &[u8]| {
        let ours = lean(&bin, args, stdin, d).ok().stdout();
        let theirs = vti(args, stdin, d).ok().stdout();
        assert_eq!(ours, theirs, "vti {}", args.join(" "));
        ours
    };
    let imported = both(&import, b"");
    let keyframed = both(&["keyframes", "--preset", "reference"], imported.as_bytes());
    let described = both(&["describe", "--format", "jsonl"], keyframed.as_bytes());
    assert!(described.lines().count() >= 2);
    std::fs::write(d.join("described.jsonl"), &described).unwrap();
    let scores = both(&["eval", "--format", "json", "described.jsonl"], b"");
    let scores: serde_json::Value = serde_json::from_str(scores.trim()).unwrap();
    assert!(scores["CIDEr"].as_f64().is_some(), "{scores}");
    lean(&bin, &["--workdir", "w", "report", "described.jsonl", "--out", "report"], b"", d).ok();
    let index = std::fs::read_to_string(d.join("report/index.html")).unwrap();
    assert!(index.contains("<html"), "{index}");
}

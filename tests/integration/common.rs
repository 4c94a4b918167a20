//! What the integration tests share: running the `vti` binary.

#![allow(dead_code)]

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

pub struct Run {
    pub out: Output,
    pub cmd: String,
}

impl Run {
    pub fn stdout(&self) -> String {
        String::from_utf8(self.out.stdout.clone()).expect("stdout is UTF-8")
    }
    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.out.stderr).into_owned()
    }
    pub fn ok(self) -> Self {
        assert!(
            self.out.status.success(),
            "`{}` failed:\n{}",
            self.cmd,
            self.stderr()
        );
        self
    }
    pub fn fails(self) -> Self {
        assert!(
            !self.out.status.success(),
            "`{}` should have failed; stdout:\n{}",
            self.cmd,
            self.stdout()
        );
        let err = self.stderr();
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "error should be one line:\n{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        self
    }
    pub fn records(&self) -> Vec<Value> {
        self.stdout()
            .lines()
            .map(|l| serde_json::from_str(l).expect("stdout line is JSON"))
            .collect()
    }
}

/// Runs `vti ARGS` in `dir` with `stdin`, as a user who set none of vti's variables would: the
/// binary finds METEOR's data and ONNX Runtime by itself.
pub fn vti(args: &[&str], stdin: &[u8], dir: &Path) -> Run {
    vti_with_env(args, stdin, dir, &[])
}

/// [`vti`] with these environment variables set.
pub fn vti_with_env(args: &[&str], stdin: &[u8], dir: &Path, env: &[(&str, &str)]) -> Run {
    run_binary(Path::new(env!("CARGO_BIN_EXE_vti")), args, stdin, dir, env)
}

/// [`vti_with_env`] for another build of vti, at `bin`.
pub fn run_binary(bin: &Path, args: &[&str], stdin: &[u8], dir: &Path, env: &[(&str, &str)]) -> Run {
    let mut child = Command::new(bin)
        .args(args)
        .envs(env.iter().copied())
        .env_remove("VTI_METEOR_DATA")
        .env_remove("VTI_SPICE_JAR")
        .env_remove("ORT_DYLIB_PATH")
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("vti runs");
    let mut input = child.stdin.take().unwrap();
    let data = stdin.to_vec();
    let writer = std::thread::spawn(move || {
        let _ = input.write_all(&data);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    Run {
        out,
        cmd: format!("vti {}", args.join(" ")),
    }
}

/// `$var/vti` if `var` is an absolute path, else `$HOME/{under_home}/vti`: the folders the binary
/// uses (see `src/cli/locate.rs`).
fn xdg_dir(var: &str, under_home: &str) -> std::path::PathBuf {
    let absolute =
        |v: std::ffi::OsString| Some(std::path::PathBuf::from(v)).filter(|p| p.is_absolute());
    std::env::var_os(var)
        .and_then(absolute)
        .or_else(|| Some(absolute(std::env::var_os("HOME")?)?.join(under_home)))
        .expect("HOME is set")
        .join("vti")
}

/// vti's per-user data directory, where the binary finds METEOR's data and ONNX Runtime
/// (`scripts/setup.sh` fills it).
pub fn data_dir() -> std::path::PathBuf {
    xdg_dir("XDG_DATA_HOME", ".local/share")
}

/// Where the binary caches METEOR's compact tables; the tests share it, so that the tables are
/// built once.
pub fn cache_dir() -> std::path::PathBuf {
    xdg_dir("XDG_CACHE_HOME", ".cache")
}

/// METEOR's data. The test command's set-up installs it, so without it the tests fail (they do
/// not skip).
pub fn meteor_data() -> std::path::PathBuf {
    let dir = data_dir().join("meteor");
    assert!(
        dir.join("meteor-1.5.jar").is_file() && dir.join("data/paraphrase-en.gz").is_file(),
        "no METEOR data in {}: run scripts/setup.sh",
        dir.display()
    );
    dir
}

/// Points the library (the tests that use it directly) at ONNX Runtime, as the binary finds it.
pub fn use_onnx_runtime() {
    let lib = data_dir().join("lib/libonnxruntime.so");
    assert!(lib.is_file(), "no {}: run scripts/setup.sh", lib.display());
    vti::perception::onnx::set_library_candidates(vec![lib]);
}

/// The largest absolute value of a tensor.
pub fn max_abs(t: &candle_core::Tensor) -> f32 {
    t.abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// A synthetic tour taking `actions` (128x192, 90 degree view, 2 fps, with side views), its
/// keyframes rendered by `vti render` into the work directory `w` of `dir`: the record's line.
pub fn rendered_tour(dir: &Path, actions: &str) -> String {
    let truth = vti(
        &[
            "synth",
            "--size",
            "128x192",
            "--fov",
            "90",
            "--fps",
            "2",
            "--actions",
            actions,
            "--views",
            "v",
            "t.mp4",
        ],
        b"",
        dir,
    )
    .ok();
    let kf = vti(&["keyframes"], truth.stdout().as_bytes(), dir).ok();
    vti(
        &["--workdir", "w", "render", "--views", "v"],
        kf.stdout().as_bytes(),
        dir,
    )
    .ok()
    .stdout()
}

/// The tiny random Qwen3-VL checkpoint of tests/fixtures/qwen3vl with VTMod, copied into
/// `dir/ckpt`.
pub fn tiny_checkpoint(dir: &Path) -> std::path::PathBuf {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/qwen3vl");
    let ckpt = dir.join("ckpt");
    std::fs::create_dir_all(&ckpt).unwrap();
    for f in std::fs::read_dir(fixtures.join("model")).unwrap().flatten() {
        std::fs::copy(f.path(), ckpt.join(f.file_name())).unwrap();
    }
    for f in ["vp_encoder.pt", "vp_adapters.pt"] {
        std::fs::copy(fixtures.join("vtmod").join(f), ckpt.join(f)).unwrap();
    }
    ckpt
}

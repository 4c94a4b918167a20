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

/// Runs `vti ARGS` in `dir` with `stdin`.
pub fn vti(args: &[&str], stdin: &[u8], dir: &Path) -> Run {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vti"))
        .args(args)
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

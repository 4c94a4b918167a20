//! What this binary was built with: its cargo features, for `vti doctor` and for the one-line
//! errors of the commands a lean build lacks.

/// A cargo feature of vti.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Feature {
    /// Its name in Cargo.toml.
    pub name: &'static str,
    /// What it brings, for `vti doctor`.
    pub brings: &'static str,
    /// Whether this build has it.
    pub enabled: bool,
}

/// vti's features, whether or not this build has them.
pub const FEATURES: [Feature; 2] = [
    Feature {
        name: "video",
        brings: "video decoding and encoding (FFmpeg), visual odometry (OpenCV), depth and pose models (ONNX Runtime)",
        enabled: cfg!(feature = "video"),
    },
    Feature {
        name: "cuda",
        brings: "the instruction model on NVIDIA GPUs (--device cuda)",
        enabled: cfg!(feature = "cuda"),
    },
];

/// The features this build has, e.g. `video, cuda`, or `none`.
pub fn enabled() -> String {
    let names: Vec<&str> = FEATURES.iter().filter(|f| f.enabled).map(|f| f.name).collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// The end of an error for something this build lacks: "needs vti's `video` feature (…), which
/// this build lacks (cargo build --release --features video)".
pub fn missing(name: &str) -> String {
    let brings = FEATURES
        .iter()
        .find(|f| f.name == name)
        .map_or("", |f| f.brings);
    format!(
        "needs vti's `{name}` feature ({brings}), which this build lacks (cargo build --release --features {name})"
    )
}

/// The first CUDA GPU, or why there is none, in one line (candle's errors carry a backtrace when
/// `RUST_BACKTRACE` is set, and a driver's code says little on its own).
pub fn first_gpu() -> Result<candle_core::Device, String> {
    if !cfg!(feature = "cuda") {
        return Err(format!("this vti {}", missing("cuda")));
    }
    candle_core::Device::new_cuda(0).map_err(|e| {
        let first = e.to_string().lines().next().unwrap_or_default().to_string();
        if first.contains("CUDA_ERROR_NO_DEVICE") {
            "this machine has no CUDA GPU (CUDA_ERROR_NO_DEVICE)".to_string()
        } else {
            first
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_feature_is_named_with_how_to_build_it() {
        let m = missing("video");
        assert!(m.contains("`video` feature (video decoding"), "{m}");
        assert!(m.ends_with("--features video)"), "{m}");
        assert!(!m.contains('\n'));
    }

    #[test]
    fn enabled_lists_what_cfg_says() {
        let e = enabled();
        assert_eq!(e.contains("video"), cfg!(feature = "video"), "{e}");
        assert_eq!(e.contains("cuda"), cfg!(feature = "cuda"), "{e}");
    }
}

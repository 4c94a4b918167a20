//! Video files through FFmpeg: decoding to upright RGB frames, finding shot cuts, and encoding
//! (for synthetic tours).

pub mod cuts;
pub mod decode;
pub mod encode;

pub use cuts::{Change, CutDetector};
pub use decode::{Frame, Info, Reader, Sampling};
pub use encode::Writer;

use std::path::{Path, PathBuf};

/// A video that cannot be read or written, and why.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct VideoError {
    /// The video file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl VideoError {
    fn new(path: &Path, message: impl Into<String>) -> VideoError {
        VideoError {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Initialises FFmpeg once, quietly: its own log lines would interleave with ours on stderr,
/// and every problem it reports reaches the caller as an error.
fn ffmpeg_init() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ffmpeg_next::init();
        ffmpeg_next::util::log::set_level(ffmpeg_next::util::log::Level::Fatal);
    });
}

/// The FFmpeg libraries in use, e.g. `libavformat 59.27.100, libavcodec 59.37.100`.
pub fn ffmpeg_version() -> String {
    let v = |n: u32| format!("{}.{}.{}", n >> 16, (n >> 8) & 0xff, n & 0xff);
    format!(
        "libavformat {}, libavcodec {}",
        v(ffmpeg_next::format::version()),
        v(ffmpeg_next::codec::version())
    )
}

/// Decodes `video` again with `sampling` and writes the frames whose indices `wanted` names to
/// the PNG files it gives (each written whole, then moved into place).
pub fn write_frames(
    video: &Path,
    sampling: Sampling,
    wanted: &std::collections::BTreeMap<u64, PathBuf>,
) -> Result<(), VideoError> {
    let mut left = wanted.len();
    if left == 0 {
        return Ok(());
    }
    for frame in Reader::open(video, sampling)? {
        let frame = frame?;
        let Some(dest) = wanted.get(&frame.index) else {
            continue;
        };
        let err = |m: String| VideoError::new(dest, m);
        let img = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb)
            .ok_or_else(|| err("frame of the wrong size".into()))?;
        crate::workdir::save_png(&img.into(), dest).map_err(|e| err(e.to_string()))?;
        left -= 1;
        if left == 0 {
            return Ok(());
        }
    }
    Err(VideoError::new(
        video,
        format!("{left} keyframe(s) were not found on decoding again"),
    ))
}

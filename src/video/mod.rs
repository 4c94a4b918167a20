//! Video files through FFmpeg: decoding to upright RGB frames, finding shot cuts, and encoding
//! (for synthetic tours).
//!
//! FFmpeg is in builds with the `video` feature only. Without it, [`Reader`] and [`Writer`]
//! cannot be made: opening or creating a video is an error that names the feature.

pub mod cuts;
#[cfg(feature = "video")]
pub mod decode;
#[cfg(feature = "video")]
pub mod encode;
#[cfg(not(feature = "video"))]
mod without_ffmpeg;

pub use cuts::{Change, CutDetector};
#[cfg(feature = "video")]
pub use decode::Reader;
#[cfg(feature = "video")]
pub use encode::Writer;
#[cfg(not(feature = "video"))]
pub use without_ffmpeg::{Reader, Writer, ffmpeg_version};

use std::path::{Path, PathBuf};

/// What to take from a video.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Frames per second to keep (`None`: every frame).
    pub fps: Option<f64>,
    /// Longest side of the frames, in pixels (`None`: the video's size). Never enlarges.
    pub max_side: Option<u32>,
}

/// A decoded, upright frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Index of the frame among all the video's decoded frames.
    pub index: u64,
    /// Presentation time in seconds from the first frame.
    pub t: f64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB, 8 bits per channel, rows top to bottom.
    pub rgb: Vec<u8>,
}

/// About a video stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// Upright width of the decoded frames, before scaling.
    pub width: u32,
    /// Upright height.
    pub height: u32,
    /// Clockwise rotation applied to make frames upright: 0, 90, 180 or 270.
    pub rotation: u32,
    /// Average frame rate, if known.
    pub fps: Option<f64>,
    /// Duration in seconds, if known.
    pub duration: Option<f64>,
    /// The codec's name.
    pub codec: String,
}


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
#[cfg(feature = "video")]
fn ffmpeg_init() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ffmpeg_next::init();
        ffmpeg_next::util::log::set_level(ffmpeg_next::util::log::Level::Fatal);
    });
}

/// The FFmpeg libraries in use, e.g. `libavformat 59.27.100, libavcodec 59.37.100`.
#[cfg(feature = "video")]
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
// Without FFmpeg, opening the video is an error, and the loop is unreachable.
#[cfg_attr(not(feature = "video"), allow(unreachable_code, unused_mut))]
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

//! [`Reader`] and [`Writer`] in a build without FFmpeg: neither can be made, and trying says
//! which feature is missing.

use std::path::Path;

use super::{Frame, Info, Sampling, VideoError};

fn missing(path: &Path, what: &str) -> VideoError {
    VideoError::new(path, format!("{what} {}", crate::build_info::missing("video")))
}

/// No FFmpeg in this build.
pub fn ffmpeg_version() -> String {
    crate::build_info::missing("video")
}

/// An open video: none in this build.
pub enum Reader {}

impl Reader {
    /// Refuses: this build has no FFmpeg.
    pub fn open(path: &Path, _: Sampling) -> Result<Reader, VideoError> {
        Err(missing(path, "reading a video"))
    }

    /// Never called: no video is open.
    pub fn info(&self) -> &Info {
        match *self {}
    }

    /// Never called.
    pub fn frame_size(&self) -> (u32, u32) {
        match *self {}
    }

    /// Never called.
    pub fn decode_ahead<T>(
        self,
        _: usize,
        _: impl FnMut(&Frame) -> T,
    ) -> Result<std::vec::IntoIter<Result<(Frame, T), VideoError>>, VideoError> {
        match self {}
    }
}

impl Iterator for Reader {
    type Item = Result<Frame, VideoError>;

    fn next(&mut self) -> Option<Self::Item> {
        match *self {}
    }
}

/// A video being written: none in this build.
pub enum Writer {}

impl Writer {
    /// Refuses: this build has no FFmpeg.
    pub fn create(dest: &Path, _: u32, _: u32, _: u32) -> Result<Writer, VideoError> {
        Err(missing(dest, "writing a video"))
    }

    /// Never called: no video is being written.
    pub fn push(&mut self, _: &[u8]) -> Result<(), VideoError> {
        match *self {}
    }

    /// Never called.
    pub fn finish(self) -> Result<(), VideoError> {
        match self {}
    }
}

//! Writing RGB frames to a video file (H.264 where FFmpeg has an encoder for it, else MPEG-4).

use std::path::{Path, PathBuf};

use crate::workdir::Pending;

use ffmpeg::{Rational, codec, encoder, format, frame, software::scaling};
use ffmpeg_next as ffmpeg;

use super::{VideoError, ffmpeg_init};

/// A video being written. Frames go to a temporary file beside the destination, which takes its
/// name only when [`Writer::finish`] succeeds.
pub struct Writer {
    output: format::context::Output,
    encoder: encoder::Video,
    scaler: scaling::Context,
    rgb: frame::Video,
    yuv: frame::Video,
    encoder_time_base: Rational,
    stream_time_base: Rational,
    next_pts: i64,
    pending: Option<Pending>,
    dest: PathBuf,
}

impl Writer {
    /// Starts a `width` × `height` video at `fps` frames per second; the container follows the
    /// file name's extension (`.mp4`, `.mkv`, `.mov`, …).
    pub fn create(dest: &Path, width: u32, height: u32, fps: u32) -> Result<Writer, VideoError> {
        ffmpeg_init();
        let err = |m: String| VideoError::new(dest, m);
        if width == 0 || height == 0 || width % 2 == 1 || height % 2 == 1 {
            return Err(err(format!(
                "frame size {width}x{height} must be even and non-empty"
            )));
        }
        if fps == 0 {
            return Err(err("frame rate must be positive".into()));
        }
        let pending = Pending::new(dest).map_err(|e| err(e.to_string()))?;
        let format_name = dest
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| match e.to_ascii_lowercase().as_str() {
                "mkv" => "matroska".to_string(),
                other => other.to_string(),
            })
            .unwrap_or_else(|| "mp4".into());
        let mut output = format::output_as(pending.path(), &format_name)
            .map_err(|e| err(format!("cannot write a {format_name} file: {e}")))?;
        let (codec, options) = match encoder::find(codec::Id::H264) {
            Some(c) => {
                let mut o = ffmpeg::Dictionary::new();
                o.set("preset", "veryfast");
                o.set("crf", "18");
                (c, o)
            }
            None => (
                encoder::find(codec::Id::MPEG4).ok_or_else(|| {
                    err("FFmpeg has neither an H.264 nor an MPEG-4 encoder".into())
                })?,
                ffmpeg::Dictionary::new(),
            ),
        };
        let global_header = output
            .format()
            .flags()
            .contains(format::Flags::GLOBAL_HEADER);
        let mut stream = output.add_stream(codec).map_err(|e| err(e.to_string()))?;
        let mut enc = codec::context::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| err(e.to_string()))?;
        let time_base = Rational(1, fps as i32);
        enc.set_width(width);
        enc.set_height(height);
        enc.set_format(format::Pixel::YUV420P);
        enc.set_time_base(time_base);
        enc.set_frame_rate(Some(Rational(fps as i32, 1)));
        if codec.id() == codec::Id::MPEG4 {
            enc.set_bit_rate(8_000_000);
        }
        if global_header {
            enc.set_flags(codec::Flags::GLOBAL_HEADER);
        }
        let encoder = enc
            .open_with(options)
            .map_err(|e| err(format!("cannot open the {} encoder: {e}", codec.name())))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(time_base);
        output
            .write_header()
            .map_err(|e| err(format!("cannot write the header: {e}")))?;
        let stream_time_base = output.stream(0).map_or(time_base, |s| s.time_base());
        let scaler = scaling::Context::get(
            format::Pixel::RGB24,
            width,
            height,
            format::Pixel::YUV420P,
            width,
            height,
            scaling::Flags::BICUBIC,
        )
        .map_err(|e| err(e.to_string()))?;
        Ok(Writer {
            output,
            encoder,
            scaler,
            rgb: frame::Video::new(format::Pixel::RGB24, width, height),
            yuv: frame::Video::new(format::Pixel::YUV420P, width, height),
            encoder_time_base: time_base,
            stream_time_base,
            next_pts: 0,
            pending: Some(pending),
            dest: dest.to_path_buf(),
        })
    }

    /// Appends one frame: RGB, 8 bits per channel, rows top to bottom.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        let (w, h) = (self.rgb.width() as usize, self.rgb.height() as usize);
        if rgb.len() != 3 * w * h {
            return Err(self.error(format!(
                "frame of {} bytes, expected {}",
                rgb.len(),
                3 * w * h
            )));
        }
        let stride = self.rgb.stride(0);
        let data = self.rgb.data_mut(0);
        for (row, src) in rgb.chunks(3 * w).enumerate() {
            data[row * stride..row * stride + 3 * w].copy_from_slice(src);
        }
        self.scaler
            .run(&self.rgb, &mut self.yuv)
            .map_err(|e| VideoError::new(&self.dest, e.to_string()))?;
        self.yuv.set_pts(Some(self.next_pts));
        self.next_pts += 1;
        self.encoder
            .send_frame(&self.yuv)
            .map_err(|e| VideoError::new(&self.dest, format!("encoding failed: {e}")))?;
        self.drain()
    }

    fn error(&self, m: String) -> VideoError {
        VideoError::new(&self.dest, m)
    }

    fn drain(&mut self) -> Result<(), VideoError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            packet.rescale_ts(self.encoder_time_base, self.stream_time_base);
            packet
                .write_interleaved(&mut self.output)
                .map_err(|e| VideoError::new(&self.dest, format!("cannot write: {e}")))?;
        }
        Ok(())
    }

    /// Flushes the encoder, closes the file and gives it its name.
    pub fn finish(mut self) -> Result<(), VideoError> {
        self.encoder
            .send_eof()
            .map_err(|e| self.error(format!("encoding failed: {e}")))?;
        self.drain()?;
        self.output
            .write_trailer()
            .map_err(|e| self.error(format!("cannot finish the file: {e}")))?;
        if let Some(p) = self.pending.take() {
            p.commit().map_err(|e| self.error(e.to_string()))?;
        }
        Ok(())
    }
}

//! Reading a video as a stream of RGB frames, sampled at a target rate and size.
//!
//! Frames are decoded one at a time (a video is never held in memory whole), timed by their
//! presentation timestamps (so variable frame rates are handled), turned upright when the file
//! carries a rotation (phones record portrait video as rotated landscape), and scaled so that
//! their longer side is at most `max_side`.

use std::path::{Path, PathBuf};

use ffmpeg::{format, frame, media, software::scaling};
use ffmpeg_next as ffmpeg;

use super::{Frame, Info, Sampling, VideoError, ffmpeg_init};

/// The most pixels a sampled frame may have: 8K video (33 megapixels) at full size, and no
/// more, since every stage after decoding holds a few copies of each frame.
const MAX_PIXELS: u64 = 36_000_000;

/// An open video.
pub struct Reader {
    path: PathBuf,
    input: format::context::Input,
    decoder: ffmpeg::decoder::Video,
    stream: usize,
    time_base: f64,
    info: Info,
    sampling: Sampling,
    /// Output size before rotation (the scaler's).
    scaled: (u32, u32),
    scaler: Option<scaling::Context>,
    decoded: frame::Video,
    /// Frames decoded so far, the first one's timestamp, and the next time to keep.
    count: u64,
    start: Option<f64>,
    next_t: f64,
    last_t: f64,
    draining: bool,
    done: bool,
}

/// The rotation a display matrix asks for, clockwise, in whole quarter turns.
fn rotation_of(matrix: &[u8]) -> u32 {
    if matrix.len() < 36 {
        return 0;
    }
    let m: Vec<f64> = matrix
        .chunks(4)
        .take(9)
        .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64 / 65536.0)
        .collect();
    // As FFmpeg's av_display_rotation_get, negated: the clockwise turn that shows it upright.
    let (s0, s1) = (m[0].hypot(m[3]), m[1].hypot(m[4]));
    if s0 == 0.0 || s1 == 0.0 {
        return 0;
    }
    let ccw = (m[1] / s1).atan2(m[0] / s0).to_degrees();
    let cw = ccw.rem_euclid(360.0);
    ((cw / 90.0).round() as u32 % 4) * 90
}

impl Reader {
    /// Opens the best video stream of `path`.
    pub fn open(path: &Path, sampling: Sampling) -> Result<Reader, VideoError> {
        ffmpeg_init();
        let err = |m: String| VideoError::new(path, m);
        let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
        if meta.len() == 0 {
            return Err(err("the file is empty".into()));
        }
        if let Some(fps) = sampling.fps
            && !(fps.is_finite() && fps > 0.0)
        {
            return Err(err(format!("sampling rate must be positive, not {fps}")));
        }
        if sampling.max_side == Some(0) {
            return Err(err("--max-side must be positive".into()));
        }
        let input =
            format::input(path).map_err(|e| err(format!("not a video FFmpeg can read ({e})")))?;
        let stream = input
            .streams()
            .best(media::Type::Video)
            .ok_or_else(|| err("no video stream".into()))?;
        let index = stream.index();
        let time_base = f64::from(stream.time_base());
        let rotation = stream
            .side_data()
            .find(|d| d.kind() == ffmpeg::codec::packet::side_data::Type::DisplayMatrix)
            .map_or(0, |d| rotation_of(d.data()));
        let fps = {
            let r = stream.avg_frame_rate();
            (r.denominator() != 0 && r.numerator() > 0).then(|| f64::from(r))
        };
        let duration = (stream.duration() > 0)
            .then(|| stream.duration() as f64 * time_base)
            .or_else(|| (input.duration() > 0).then(|| input.duration() as f64 / 1e6));
        let context = ffmpeg::codec::context::Context::from_parameters(stream.parameters())
            .map_err(|e| err(e.to_string()))?;
        let decoder = context
            .decoder()
            .video()
            .map_err(|e| err(format!("no decoder for this video's codec ({e})")))?;
        let (w, h) = (decoder.width(), decoder.height());
        if w == 0 || h == 0 {
            return Err(err("the video stream has no frame size".into()));
        }
        let codec = decoder
            .codec()
            .map_or("unknown".into(), |c| c.name().to_string());
        let (uw, uh) = if rotation % 180 == 90 { (h, w) } else { (w, h) };
        // Scale the longer side down to max_side, keeping even sizes for the colour converter.
        let scale = sampling
            .max_side
            .map_or(1.0, |m| (m as f64 / w.max(h) as f64).min(1.0));
        let even = |x: u32| ((x as f64 * scale / 2.0).round() as u32 * 2).max(2);
        let scaled = if scale < 1.0 {
            (even(w), even(h))
        } else {
            (w, h)
        };
        if scaled.0 as u64 * scaled.1 as u64 > MAX_PIXELS {
            return Err(err(format!(
                "frames of {}x{} are too large to work on (more than {} megapixels); \
                 sample them smaller with --max-side",
                scaled.0,
                scaled.1,
                MAX_PIXELS / 1_000_000
            )));
        }
        Ok(Reader {
            path: path.to_path_buf(),
            input,
            decoder,
            stream: index,
            time_base,
            info: Info {
                width: uw,
                height: uh,
                rotation,
                fps,
                duration,
                codec,
            },
            sampling,
            scaled,
            scaler: None,
            decoded: frame::Video::empty(),
            count: 0,
            start: None,
            next_t: 0.0,
            last_t: 0.0,
            draining: false,
            done: false,
        })
    }

    /// The stream's description.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// Size of the frames this reader yields (upright, scaled).
    pub fn frame_size(&self) -> (u32, u32) {
        let (w, h) = self.scaled;
        if self.info.rotation % 180 == 90 {
            (h, w)
        } else {
            (w, h)
        }
    }

    fn error(&self, m: String) -> VideoError {
        VideoError::new(&self.path, m)
    }

    /// Decodes until a frame is ready, or the end.
    fn next_decoded(&mut self) -> Result<bool, VideoError> {
        loop {
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return Ok(true),
                Err(ffmpeg::Error::Eof) => return Ok(false),
                Err(ffmpeg::Error::Other { errno }) if errno == ffmpeg::util::error::EAGAIN => {}
                Err(e) => return Err(self.error(format!("decoding failed: {e}"))),
            }
            if self.draining {
                return Ok(false);
            }
            let mut sent = false;
            for (stream, packet) in self.input.packets() {
                if stream.index() == self.stream {
                    match self.decoder.send_packet(&packet) {
                        Ok(()) => {}
                        // A damaged packet: skip it, as players do.
                        Err(ffmpeg::Error::InvalidData) => {}
                        Err(e) => {
                            return Err(VideoError::new(
                                &self.path,
                                format!("decoding failed: {e}"),
                            ));
                        }
                    }
                    sent = true;
                    break;
                }
            }
            if !sent {
                self.draining = true;
                let _ = self.decoder.send_eof();
            }
        }
    }

    fn convert(&mut self) -> Result<Vec<u8>, VideoError> {
        let (sw, sh) = self.scaled;
        if self.scaler.is_none() {
            let s = scaling::Context::get(
                self.decoded.format(),
                self.decoded.width(),
                self.decoded.height(),
                format::Pixel::RGB24,
                sw,
                sh,
                scaling::Flags::AREA,
            )
            .map_err(|e| self.error(format!("cannot convert frames: {e}")))?;
            self.scaler = Some(s);
        }
        let mut rgb = frame::Video::empty();
        if let Some(s) = self.scaler.as_mut() {
            s.run(&self.decoded, &mut rgb)
                .map_err(|e| VideoError::new(&self.path, format!("cannot convert a frame: {e}")))?;
        }
        let stride = rgb.stride(0);
        let (w, h) = (sw as usize, sh as usize);
        let data = rgb.data(0);
        let mut packed = Vec::with_capacity(3 * w * h);
        for row in 0..h {
            packed.extend_from_slice(&data[row * stride..row * stride + 3 * w]);
        }
        Ok(rotate(&packed, w, h, self.info.rotation))
    }
}

/// Turns an RGB image clockwise by 0, 90, 180 or 270 degrees.
fn rotate(rgb: &[u8], w: usize, h: usize, cw: u32) -> Vec<u8> {
    if cw == 0 {
        return rgb.to_vec();
    }
    let mut out = vec![0u8; rgb.len()];
    for y in 0..h {
        for x in 0..w {
            let (nx, ny, nw) = match cw {
                90 => (h - 1 - y, x, h),
                180 => (w - 1 - x, h - 1 - y, w),
                _ => (y, w - 1 - x, h),
            };
            let (src, dst) = (3 * (y * w + x), 3 * (ny * nw + nx));
            out[dst..dst + 3].copy_from_slice(&rgb[src..src + 3]);
        }
    }
    out
}

impl Reader {
    /// The frames, decoded on a thread of their own up to `ahead` frames before the caller takes
    /// them, each with what `with` makes of it on that thread: decoding is a fifth of `vti
    /// track`'s work and the shot-cut check a tenth, and both then run beside the tracking.
    /// The thread ends when the frames end or the iterator is dropped.
    pub fn decode_ahead<T: Send + 'static>(
        self,
        ahead: usize,
        mut with: impl FnMut(&Frame) -> T + Send + 'static,
    ) -> Result<std::sync::mpsc::IntoIter<Result<(Frame, T), VideoError>>, VideoError> {
        let path = self.path.clone();
        let (sender, frames) = std::sync::mpsc::sync_channel(ahead);
        std::thread::Builder::new()
            .name("decode".into())
            .spawn(move || {
                for frame in self {
                    let item = frame.map(|f| {
                        let made = with(&f);
                        (f, made)
                    });
                    if sender.send(item).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| VideoError::new(&path, format!("cannot start a decoding thread ({e})")))?;
        Ok(frames.into_iter())
    }
}

// SAFETY: a Reader owns its FFmpeg contexts (demuxer, decoder, scaler, frame) and nothing else
// holds them; FFmpeg binds none of them to the thread that made it, so moving the whole Reader to
// another thread (`vti track` decodes on one) is sound. It is not Sync: one thread at a time.
unsafe impl Send for Reader {}

impl Iterator for Reader {
    type Item = Result<Frame, VideoError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.next_decoded() {
                Ok(true) => {}
                Ok(false) => {
                    self.done = true;
                    if self.count == 0 {
                        return Some(Err(self.error("no frame could be decoded".into())));
                    }
                    return None;
                }
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
            let index = self.count;
            self.count += 1;
            let stamp = self
                .decoded
                .timestamp()
                .map(|ts| ts as f64 * self.time_base);
            let t_abs = match stamp {
                Some(t) => t,
                None => self.last_t + 1.0 / self.info.fps.unwrap_or(30.0),
            };
            self.last_t = t_abs;
            let start = *self.start.get_or_insert(t_abs);
            let t = t_abs - start;
            if let Some(fps) = self.sampling.fps {
                // Keep the first frame at or after each sample time.
                if t + 1e-6 < self.next_t {
                    continue;
                }
                while self.next_t <= t + 1e-6 {
                    self.next_t += 1.0 / fps;
                }
            }
            let rgb = match self.convert() {
                Ok(rgb) => rgb,
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            };
            let (width, height) = self.frame_size();
            return Some(Ok(Frame {
                index,
                t,
                width,
                height,
                rgb,
            }));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_turns_pixels_clockwise() {
        // 2×1 image: red, green.
        let img = [255, 0, 0, 0, 255, 0];
        // A quarter turn clockwise makes it 1×2: red on top.
        assert_eq!(rotate(&img, 2, 1, 90), [255, 0, 0, 0, 255, 0]);
        assert_eq!(rotate(&img, 2, 1, 180), [0, 255, 0, 255, 0, 0]);
        assert_eq!(rotate(&img, 2, 1, 270), [0, 255, 0, 255, 0, 0]);
        // 2×2: a b / c d turned clockwise is c a / d b.
        let px = |v: u8| [v, v, v];
        let sq: Vec<u8> = [1, 2, 3, 4].into_iter().flat_map(px).collect();
        let cw: Vec<u8> = [3, 1, 4, 2].into_iter().flat_map(px).collect();
        assert_eq!(rotate(&sq, 2, 2, 90), cw);
    }

    #[test]
    fn display_matrices_give_quarter_turns() {
        let m = |a: [i32; 9]| a.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
        let one = 1 << 16;
        assert_eq!(rotation_of(&m([one, 0, 0, 0, one, 0, 0, 0, 1 << 30])), 0);
        // What `ffmpeg -metadata:s:v rotate=90` writes, [0, -1; 1, 0]: FFmpeg itself shows
        // such a video turned a quarter counter-clockwise, i.e. 270° clockwise.
        assert_eq!(rotation_of(&m([0, -one, 0, one, 0, 0, 0, 0, 1 << 30])), 270);
        assert_eq!(
            rotation_of(&m([-one, 0, 0, 0, -one, 0, 0, 0, 1 << 30])),
            180
        );
        assert_eq!(rotation_of(&m([0, one, 0, -one, 0, 0, 0, 0, 1 << 30])), 90);
        assert_eq!(rotation_of(&[0; 8]), 0);
    }
}

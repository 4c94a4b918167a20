//! A model behind an OpenAI-compatible chat-completions API as a speaker: the paper's hosted
//! and few-shot baselines (GPT, Gemini, Qwen), a model served by vLLM, SGLang or llama.cpp, or
//! vti's own instruction model under `vti serve`.
//!
//! The model is shown what [`super::vlm`] shows the instruction model (the same pieces from
//! [`model_inputs::shown`]: prompt, frames, `[Action i: …]` between them), as one user message
//! of text and image parts, the frames as base64 PNG or JPEG `data:` URLs. Sent with `masks`, each frame's
//! trajectory-prompt mask goes in vti's extension field, so `vti serve` runs VTMod exactly as
//! `--speaker vlm` would.

use std::io::Cursor;
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex};

use image::{ImageEncoder, RgbImage};
use serde_json::{Map, Value, json};

use super::{Said, Speaker, Style};
use crate::error::{Error, Result};
use crate::model_inputs::{self, Layout, Shown};
use crate::openai::client::{self, Client};
use crate::openai::{
    ChatRequest, ChatResponse, Content, ContentPart, ImageUrl, Message, Usage, VtiExtension,
    data_url,
};
use crate::record::{Record, SpeakerInfo};
use crate::stage::Context;

/// Few-shot prompt for R2R-style instructions (the paper's few-shot baselines): how to read
/// the frames, three instructions in the dataset's manner, the length. The examples are vti's
/// own, not from any dataset.
pub const R2R_FEW_SHOT: &str = "The pictures are keyframes of one walk through a building, in \
the order the walker saw them. Between two pictures, the text in brackets says how the walker \
moved; lines and arrows drawn on a picture show the path, but they are not part of the building. \
Write the instruction one person would give another to repeat this walk. Three instructions \
written in the same manner, for other walks:
1. Walk past the sofa and out through the open glass door. Turn right on the patio and stop \
beside the potted palm.
2. Go up the stairs and turn left at the top. Walk down the hall and wait in the doorway of the \
bedroom with the blue rug.
3. Turn around and leave the kitchen. Take the first left and stop just inside the laundry room, \
next to the washing machine.
Write one instruction of 15 to 45 words for the walk in the pictures: the moves in order, a few \
things seen on the way, and where to stop. Answer with the instruction only.";

/// Few-shot prompt for RxR-style narrations.
pub const RXR_FEW_SHOT: &str = "The pictures are keyframes of one walk through a building, in \
the order the walker saw them. Between two pictures, the text in brackets says how the walker \
moved; lines and arrows drawn on a picture show the path, but they are not part of the building. \
Narrate the walk step by step so that someone could follow it, as in these narrations of other \
walks:
1. You are standing next to a long wooden table. Turn slightly to your left and walk towards the \
archway with the white columns. Go through it, and you will see a grey couch on your right. Walk \
past the couch, then turn right into the corridor. Stop when the framed map is on your left.
2. Start by facing the fireplace. Turn around so that the window is in front of you, and walk \
towards it. Just before the window, turn left and go down the three steps. Keep walking along \
the bookshelf until you reach the open door on your right, and wait there.
Narrate this walk in 50 to 120 words: which way to face and turn, what to walk past or through, \
and where to stop. Answer with the narration only.";

/// How frames are encoded in a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ImageFormat {
    /// Lossless; what `vti serve` needs to give exactly `--speaker vlm`'s answers.
    #[default]
    Png,
    /// JPEG at quality 90: a fifth of the bytes, for hosted models.
    Jpeg,
}

/// Which prompt the model is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum PromptKind {
    /// vti's few-shot prompt for general chat models (the paper's baselines).
    #[default]
    FewShot,
    /// The instruction model's own prompt (`--speaker vlm`'s), for vti's model under `vti serve`.
    Model,
}

/// How the API speaker asks.
#[derive(Debug, Clone)]
pub struct ApiOptions {
    /// The server and how to talk to it.
    pub client: client::Options,
    /// The model's name on the server.
    pub model: String,
    /// What is shown.
    pub layout: Layout,
    /// How frames are encoded.
    pub image_format: ImageFormat,
    /// Frames (and masks) are scaled down to at most this many pixels before sending.
    pub max_pixels: Option<usize>,
    /// Whether each frame's mask is sent in vti's extension field (only `vti serve` takes it).
    pub masks: bool,
    /// Which of vti's prompts.
    pub prompt: PromptKind,
    /// A prompt for every style instead of vti's.
    pub custom_prompt: Option<String>,
    /// 0: greedy.
    pub temperature: f64,
    /// Nucleus sampling's mass.
    pub top_p: f64,
    /// The sampler's seed.
    pub seed: u64,
    /// The most tokens of an instruction.
    pub max_tokens: usize,
    /// Requests in flight at once.
    pub concurrency: usize,
}

/// Counts over a run, for the summary line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Instructions written.
    pub answered: usize,
    /// Of them, from the cache.
    pub cached: usize,
    /// Records that got none.
    pub failed: usize,
    /// Tokens, as the server counted them.
    pub usage: Usage,
}

/// A model behind an OpenAI-compatible API.
pub struct ApiSpeaker {
    client: Client,
    opts: ApiOptions,
    tally: Mutex<Tally>,
    slots: Slots,
}

/// At most so many requests in flight, whichever thread sends them (the jobs of a batch share
/// one speaker).
struct Slots {
    free: Mutex<usize>,
    freed: Condvar,
}

impl Slots {
    fn take(&self) -> SlotGuard<'_> {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        while *free == 0 {
            free = self.freed.wait(free).unwrap_or_else(|p| p.into_inner());
        }
        *free -= 1;
        SlotGuard(self)
    }
}

struct SlotGuard<'a>(&'a Slots);

impl Drop for SlotGuard<'_> {
    fn drop(&mut self) {
        *self.0.free.lock().unwrap_or_else(|p| p.into_inner()) += 1;
        self.0.freed.notify_one();
    }
}

impl ApiSpeaker {
    /// A speaker asking with `opts`.
    pub fn new(opts: ApiOptions) -> ApiSpeaker {
        ApiSpeaker {
            client: Client::new(opts.client.clone()),
            slots: Slots {
                free: Mutex::new(opts.concurrency.max(1)),
                freed: Condvar::new(),
            },
            opts,
            tally: Mutex::new(Tally::default()),
        }
    }

    /// Counts so far.
    pub fn tally(&self) -> Tally {
        *self.tally.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// HTTP requests sent so far.
    pub fn requests_sent(&self) -> u64 {
        self.client.sent()
    }

    /// The prompt for `style`.
    pub fn prompt(&self, style: Style) -> &str {
        if let Some(p) = &self.opts.custom_prompt {
            return p;
        }
        match (self.opts.prompt, style) {
            (PromptKind::Model, s) => model_inputs::prompt_for(None, s),
            (PromptKind::FewShot, Style::R2r) => R2R_FEW_SHOT,
            (PromptKind::FewShot, Style::Rxr) => RXR_FEW_SHOT,
        }
    }

    /// The request for `record` in `style` (artefacts resolved against `work`).
    pub fn request(&self, record: &Record, style: Style, work: &Path) -> Result<ChatRequest> {
        let shown = model_inputs::shown(
            record,
            self.prompt(style),
            self.opts.layout,
            self.opts.masks,
            work,
        )?;
        let mut parts = Vec::with_capacity(shown.len());
        let mut masks = Vec::new();
        for s in shown {
            match s {
                Shown::Text(text) => parts.push(ContentPart::Text { text }),
                Shown::Frame { image, mask } => {
                    let size = self
                        .opts
                        .max_pixels
                        .and_then(|m| fitted(image.dimensions(), m));
                    let image = match size {
                        Some((w, h)) => image::imageops::resize(
                            &image,
                            w,
                            h,
                            image::imageops::FilterType::Triangle,
                        ),
                        None => image,
                    };
                    parts.push(ContentPart::ImageUrl {
                        image_url: ImageUrl {
                            url: encode(&image, self.opts.image_format, &record.id)?,
                            detail: None,
                        },
                    });
                    if self.opts.masks {
                        let mask = match (mask, size) {
                            (Some(m), Some((w, h))) => Some(image::imageops::resize(
                                &m,
                                w,
                                h,
                                image::imageops::FilterType::Nearest,
                            )),
                            (m, _) => m,
                        };
                        masks.push(
                            mask.map(|m| encode(&m, ImageFormat::Png, &record.id))
                                .transpose()?,
                        );
                    }
                }
            }
        }
        Ok(ChatRequest {
            model: self.opts.model.clone(),
            messages: vec![Message {
                role: "user".into(),
                content: Content::Parts(parts),
            }],
            temperature: Some(self.opts.temperature),
            top_p: Some(self.opts.top_p),
            seed: Some(self.opts.seed),
            max_tokens: Some(self.opts.max_tokens),
            max_completion_tokens: None,
            n: None,
            stream: None,
            stream_options: None,
            response_format: None,
            vti: self.opts.masks.then(|| VtiExtension {
                masks: Some(masks),
                record: None,
            }),
        })
    }

    /// Asks for `record`'s instruction.
    fn ask(&self, record: &Record, style: Style, work: &Path) -> Result<Said> {
        let req = self.request(record, style, work)?;
        let answer = {
            let _slot = self.slots.take();
            self.client.complete(&req, &|a| instruction(a).map(|_| ()))
        };
        let mut tally = self.tally.lock().unwrap_or_else(|p| p.into_inner());
        let done = match answer {
            Ok(done) => done,
            Err(e) => {
                tally.failed += 1;
                return Err(Error::Unusable {
                    id: record.id.clone(),
                    message: format!("{}: {e}", self.client.url()),
                });
            }
        };
        tally.answered += 1;
        tally.cached += usize::from(done.cached);
        let mut details = Map::new();
        if let Some(u) = done.response.usage {
            tally.usage += u;
            details.insert(
                "usage".into(),
                json!({"prompt_tokens": u.prompt_tokens, "completion_tokens": u.completion_tokens,
                       "total_tokens": u.total_tokens}),
            );
        }
        if !done.response.model.is_empty() && done.response.model != self.opts.model {
            details.insert("served_model".into(), done.response.model.clone().into());
        }
        let text = instruction(&done.response).unwrap_or_default();
        Ok(Said { text, details })
    }
}

/// The instruction in an answer, its whitespace runs made single spaces (as `--speaker vlm`
/// gives it), or why the answer has none.
fn instruction(a: &ChatResponse) -> std::result::Result<String, String> {
    let text = a.text()?.split_whitespace().collect::<Vec<_>>().join(" ");
    if text.is_empty() {
        return Err("the answer is empty".into());
    }
    Ok(text)
}

/// The size of a `w`×`h` frame scaled down to at most `max` pixels, when it has more.
fn fitted((w, h): (u32, u32), max: usize) -> Option<(u32, u32)> {
    let n = w as usize * h as usize;
    if n <= max {
        return None;
    }
    let s = (max as f64 / n as f64).sqrt();
    let fit = |x: u32| ((f64::from(x) * s).floor() as u32).max(1);
    let fw = fit(w).min(max as u32);
    Some((fw, fit(h).min((max / fw as usize) as u32).max(1)))
}

/// `img` as a `data:` URL.
fn encode(img: &RgbImage, format: ImageFormat, id: &str) -> Result<String> {
    let mut bytes = Vec::new();
    let (w, h) = img.dimensions();
    let written = match format {
        ImageFormat::Png => image::codecs::png::PngEncoder::new(Cursor::new(&mut bytes))
            .write_image(img.as_raw(), w, h, image::ExtendedColorType::Rgb8),
        ImageFormat::Jpeg => {
            image::codecs::jpeg::JpegEncoder::new_with_quality(Cursor::new(&mut bytes), 90)
                .write_image(img.as_raw(), w, h, image::ExtendedColorType::Rgb8)
        }
    };
    written.map_err(|e| Error::Unusable {
        id: id.to_string(),
        message: format!("cannot encode a frame: {e}"),
    })?;
    Ok(data_url(
        match format {
            ImageFormat::Png => "image/png",
            ImageFormat::Jpeg => "image/jpeg",
        },
        &bytes,
    ))
}

/// Shared, so that the command can read the tally after the run.
impl Speaker for Arc<ApiSpeaker> {
    fn describe(&mut self, record: &Record, style: Style, cx: &Context) -> Result<Said> {
        self.ask(record, style, cx.workdir)
    }

    /// Up to `concurrency` requests at once, answers in order.
    fn describe_batch(
        &mut self,
        records: &[&Record],
        styles: &[Style],
        cx: &Context,
    ) -> Vec<Result<Said>> {
        let this: &ApiSpeaker = self;
        let asks: Vec<(&Record, Style)> = records
            .iter()
            .copied()
            .zip(styles.iter().copied())
            .collect();
        crate::parallel::map_on(&asks, this.opts.concurrency, |&(r, style)| {
            this.ask(r, style, cx.workdir)
        })
    }

    fn info(&self, style: Style) -> SpeakerInfo {
        let mut extra = Map::new();
        extra.insert("endpoint".into(), self.client.url().into());
        extra.insert("frames".into(), self.opts.layout.frames.name().into());
        extra.insert("masks".into(), self.opts.masks.into());
        extra.insert(
            "prompt".into(),
            Value::from(match (&self.opts.custom_prompt, self.opts.prompt) {
                (Some(_), _) => "custom",
                (None, PromptKind::FewShot) => "few-shot",
                (None, PromptKind::Model) => "model",
            }),
        );
        SpeakerInfo {
            kind: "api".into(),
            version: self.opts.model.clone(),
            style: Some(style.name().into()),
            extra,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_scaled_down_to_the_pixel_limit_only() {
        assert_eq!(fitted((640, 480), 640 * 480), None);
        let (w, h) = fitted((640, 480), 76800).unwrap();
        assert!(w * h <= 76800 && (w, h) == (320, 240), "{w}x{h}");
        assert_eq!(fitted((10000, 1), 100), Some((100, 1)));
    }
}

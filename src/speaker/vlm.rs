//! The instruction model as a speaker: Qwen3-VL, with VTMod when the checkpoint has it, reads
//! a record's keyframes (overlays or clean frames) and their trajectory-prompt masks in the
//! paper's interleaved layout, and writes the instruction.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use image::RgbImage;

use super::{Said, Speaker, Style};
use crate::error::{Error, Result};
use crate::record::{Record, SpeakerInfo};
use crate::stage::Context;
use crate::vlm::checkpoint::Checkpoint;
pub use crate::vlm::checkpoint::UseVtmod;
use crate::vlm::generate::{self, Prefilled, Sampling, Timing};
use crate::vlm::processor::ImageProcessor;
use crate::vlm::prompt::{Part, Role, Tokenizer, Turn};
use crate::vlm::vtmod::{Order, VtMod};
use crate::vlm::{Config, Image, Qwen3Vl, VlmError};
use crate::vtp::panorama;
use crate::workdir::{self, read_rgb};

/// The project's instruction-writer prompt for R2R-style instructions.
pub const R2R_PROMPT: &str = "You are writing one navigation instruction in the style of the R2R \
dataset. The images are keyframes of a single walk through a building, in the order they were \
seen; between two keyframes, the bracketed action says how the walker moved. Guides to the motion \
are drawn on the frames (a path on the floor, an arrow for a turn on the spot, a flag at the \
goal): follow them to understand the route, but never refer to them. Write 25 to 40 words for \
the whole walk. Name two or three things a person would notice on the way, say so when the route \
goes up or down stairs, and end with exactly where to stop, next to something visible. Answer \
with the instruction alone.";

/// The project's instruction-writer prompt for RxR-style narrations.
pub const RXR_PROMPT: &str = "You are narrating a route in English in the style of the RxR \
dataset. The images are keyframes of a single walk through a building, in the order they were \
seen; between two keyframes, the bracketed action says how the walker moved. Guides to the motion \
are drawn on the frames (a path on the floor, an arrow for a turn on the spot, a flag at the \
goal): follow them to understand the route, but never refer to them. Narrate the walk step by \
step in about 35 to 60 words, in the order things happen: say which way to face and turn (a \
slight left, a sharp right), what to pass through or walk along, and which distinctive things \
mark the way. Finish at a concrete place to wait. Avoid repeating the same sentence pattern. \
Answer with the narration alone.";

/// Which frames the vision tower sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Frames {
    /// The frames with the prompts drawn on them (`keyframes[].overlay`), as the authors train.
    #[default]
    Overlay,
    /// The frames as filmed (`keyframes[].image`, with the side views for panoramas).
    Clean,
}

impl Frames {
    /// Its name in records' speaker field (`overlay`, `clean`).
    pub fn name(self) -> &'static str {
        match self {
            Frames::Overlay => "overlay",
            Frames::Clean => "clean",
        }
    }
}

/// What the model is shown of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Which frames.
    pub frames: Frames,
    /// Whether the `[Action i: …]` text goes between frames (the paper's layout); without it
    /// only the frames (and VTMod) carry the route.
    pub action_text: bool,
}

impl Default for Layout {
    fn default() -> Self {
        Layout {
            frames: Frames::Overlay,
            action_text: true,
        }
    }
}

/// How the speaker runs.
#[derive(Debug, Clone)]
pub struct VlmOptions {
    /// Weights' precision.
    pub dtype: DType,
    /// Where the model runs.
    pub device: Device,
    /// Whether masks go through VTMod.
    pub vtmod: UseVtmod,
    /// How mask features meet the tokens.
    pub order: Order,
    /// What is shown.
    pub layout: Layout,
    /// Decoding.
    pub sampling: Sampling,
    /// The most pixels of an image after resizing, instead of the checkpoint's limit.
    pub max_pixels: Option<usize>,
    /// The instruction-writer prompt for every style, instead of vti's own for each.
    pub prompt: Option<String>,
    /// Whether each answer's timing is said on the progress channel (stderr).
    pub timings: bool,
}

impl Default for VlmOptions {
    fn default() -> Self {
        VlmOptions {
            dtype: DType::F32,
            device: Device::Cpu,
            vtmod: UseVtmod::Auto,
            order: Order::Reference,
            layout: Layout::default(),
            sampling: Sampling::default(),
            max_pixels: None,
            prompt: None,
            timings: false,
        }
    }
}

/// The model's inputs for one record.
pub struct Prepared {
    /// The chat prompt's token ids.
    pub ids: Vec<u32>,
    /// The keyframes, processed.
    pub images: Vec<Image>,
    /// Each keyframe's mask (3, height, width), when VTMod is in use.
    pub masks: Vec<Tensor>,
}

impl Prepared {
    /// VTMod's features of the masks, when `ckpt` has VTMod.
    pub fn features(&self, ckpt: &Checkpoint) -> Result<Option<Tensor>> {
        let merge = ckpt.model.config().vision_config.spatial_merge_size;
        ckpt.vtmod
            .as_ref()
            .map(|vt| self.features_of(vt, merge))
            .transpose()
    }

    /// `vt`'s features of the masks, for a vision tower merging `merge`² patches.
    fn features_of(&self, vt: &VtMod, merge: usize) -> Result<Tensor> {
        let grids: Vec<_> = self.images.iter().map(|i| i.grid).collect();
        Ok(vt.features(&self.masks, &grids, merge)?)
    }

    /// The same inputs on `device`.
    fn into_device(self, device: &Device) -> Result<Prepared> {
        let images = self
            .images
            .into_iter()
            .map(|i| {
                Ok(Image {
                    pixel_values: i.pixel_values.to_device(device)?,
                    grid: i.grid,
                })
            })
            .collect::<candle_core::Result<_>>()
            .map_err(VlmError::from)?;
        let masks = self
            .masks
            .iter()
            .map(|m| m.to_device(device))
            .collect::<candle_core::Result<_>>()
            .map_err(VlmError::from)?;
        Ok(Prepared {
            ids: self.ids,
            images,
            masks,
        })
    }
}

/// Reads prepared inputs into `model`, through VTMod when given (see [`generate::prefill`]).
fn read_prompt(
    model: &mut Qwen3Vl,
    vtmod: Option<&VtMod>,
    p: &Prepared,
    sampling: &Sampling,
) -> Result<Prefilled> {
    let Some(vt) = vtmod else {
        return Ok(generate::prefill(
            model,
            &p.ids,
            &p.images,
            &mut |_, x| Ok(x),
            sampling,
        )?);
    };
    let features = p.features_of(vt, model.config().vision_config.spatial_merge_size)?;
    Ok(generate::prefill(
        model,
        &p.ids,
        &p.images,
        &mut vt.hook(&features),
        sampling,
    )?)
}

/// A loaded checkpoint ready to describe records.
pub struct VlmSpeaker {
    /// The model and what goes with it.
    pub checkpoint: Checkpoint,
    opts: VlmOptions,
}

/// What preparing a record reads of a checkpoint: its processor, tokenizer and configuration,
/// not the weights. `--batch-size` prepares the next record with it on another thread while the
/// model reads the current one.
#[derive(Clone, Copy)]
pub struct Inputs<'a> {
    processor: &'a ImageProcessor,
    tokenizer: &'a Tokenizer,
    config: &'a Config,
    vtmod: bool,
}

impl<'a> Inputs<'a> {
    /// What `ckpt` reads its records with.
    pub fn of(ckpt: &'a Checkpoint) -> Inputs<'a> {
        Inputs {
            processor: &ckpt.processor,
            tokenizer: &ckpt.tokenizer,
            config: ckpt.model.config(),
            vtmod: ckpt.vtmod.is_some(),
        }
    }

    /// What a checkpoint with this `processor`, `tokenizer` and `config` reads its records with,
    /// with VTMod's masks when `vtmod` (`vti serve` keeps copies of them outside the checkpoint,
    /// which the model's thread owns, so that its HTTP threads prepare requests meanwhile).
    pub fn new(
        processor: &'a ImageProcessor,
        tokenizer: &'a Tokenizer,
        config: &'a Config,
        vtmod: bool,
    ) -> Inputs<'a> {
        Inputs {
            processor,
            tokenizer,
            config,
            vtmod,
        }
    }
}

/// One piece of what the model is shown: text, or a frame with its trajectory-prompt mask.
/// The instruction model reads it here; `--speaker api` sends the same pieces as a chat
/// request's parts, and `vti serve` turns a request's parts back into them, so both give the
/// same model the same inputs.
#[derive(Debug, Clone, PartialEq)]
pub enum Shown {
    /// Text, as it is.
    Text(String),
    /// A frame, with its mask when it has one (red, green, blue: VTMod's three masks).
    Frame {
        /// The frame.
        image: RgbImage,
        /// Its mask, the frame's size.
        mask: Option<RgbImage>,
    },
}

/// The frame and mask of keyframe `k`.
fn keyframe(
    record: &Record,
    k: usize,
    frames: Frames,
    work: &Path,
) -> Result<(RgbImage, Option<RgbImage>)> {
    let kf = &record.keyframes.as_deref().unwrap_or_default()[k];
    let unusable = |message: String| Error::Unusable {
        id: record.id.clone(),
        message,
    };
    let path = |p: &Option<String>| p.as_deref().map(|p| workdir::resolve(work, p));
    let frame = match frames {
        Frames::Overlay => read_rgb(&path(&kf.overlay).ok_or_else(|| {
            unusable(format!(
                "keyframe {k} has no overlay (run vti render, or use --frames clean)"
            ))
        })?)?,
        Frames::Clean => {
            let centre = read_rgb(&path(&kf.image).ok_or_else(|| {
                unusable(format!(
                    "keyframe {k} has no image (run vti keyframes on a video, or vti render --views)"
                ))
            })?)?;
            match (path(&kf.left), path(&kf.right)) {
                (Some(l), Some(r)) => panorama([&read_rgb(&l)?, &centre, &read_rgb(&r)?]),
                _ => centre,
            }
        }
    };
    let mask = match path(&kf.mask) {
        Some(m) => {
            let img = read_rgb(&m)?;
            if img.dimensions() != frame.dimensions() {
                return Err(unusable(format!(
                    "keyframe {k}'s mask is {:?} but its frame {:?}",
                    img.dimensions(),
                    frame.dimensions()
                )));
            }
            Some(img)
        }
        None => None,
    };
    Ok((frame, mask))
}

/// What the model is shown of `record` (with keyframes from `vti render`) under `prompt`, in
/// the paper's layout: the prompt, frame 0, then `[Action i: …]` and frame i for each event.
/// Masks are read only when `masks` is set.
pub fn shown(
    record: &Record,
    prompt: &str,
    layout: Layout,
    masks: bool,
    work: &Path,
) -> Result<Vec<Shown>> {
    let keyframes = record.keyframes.as_deref().unwrap_or_default();
    if keyframes.is_empty() {
        return Err(Error::Unusable {
            id: record.id.clone(),
            message: "has no keyframes; run vti keyframes and vti render first".into(),
        });
    }
    let events = record.events.as_deref().unwrap_or_default();
    let mut out = vec![Shown::Text(prompt.to_string())];
    for (k, kf) in keyframes.iter().enumerate() {
        let (image, mask) = keyframe(record, k, layout.frames, work)?;
        if k > 0 && layout.action_text {
            let text = kf
                .event
                .and_then(|e| events.get(e))
                .map(|e| e.text.as_str())
                .unwrap_or_default();
            out.push(Shown::Text(format!("[Action {k}: {text}]")));
        }
        out.push(Shown::Frame {
            image,
            mask: mask.filter(|_| masks),
        });
    }
    Ok(out)
}

/// A mask image as VTMod's (3, height, width) tensor of 0 and 1.
fn mask_tensor(img: &RgbImage, device: &Device) -> Result<Tensor> {
    let (w, h) = img.dimensions();
    let n = (w * h) as usize;
    let mut v = vec![0f32; 3 * n];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..3 {
            v[c * n + i] = f32::from(p[c] > 127);
        }
    }
    Ok(Tensor::from_vec(v, (3, h as usize, w as usize), device).map_err(VlmError::from)?)
}

/// One turn of a conversation as the model is shown it (`vti serve`'s requests).
#[derive(Debug, Clone, PartialEq)]
pub struct ShownTurn {
    /// Who speaks (frames only in user turns).
    pub role: Role,
    /// What is shown, in order.
    pub shown: Vec<Shown>,
}

/// The model's inputs for `shown` as one user turn opened for the answer: the chat prompt's
/// ids, the processed frames and (when the checkpoint has VTMod) each frame's mask, an empty
/// one for a frame without, as the authors do.
pub fn prepare_shown(inputs: Inputs, device: &Device, shown: &[Shown]) -> Result<Prepared> {
    prepare_chat(inputs, device, &[(Role::User, shown)])
}

/// The model's inputs for a conversation, opened for the assistant's answer (see
/// [`prepare_shown`], which is the conversation of one user turn).
pub fn prepare_turns(inputs: Inputs, device: &Device, turns: &[ShownTurn]) -> Result<Prepared> {
    let turns: Vec<(Role, &[Shown])> = turns.iter().map(|t| (t.role, &t.shown[..])).collect();
    prepare_chat(inputs, device, &turns)
}

/// [`prepare_turns`] of borrowed turns.
fn prepare_chat(inputs: Inputs, device: &Device, turns: &[(Role, &[Shown])]) -> Result<Prepared> {
    let mut chat = Vec::with_capacity(turns.len());
    let mut images: Vec<Image> = Vec::new();
    let mut masks = Vec::new();
    for &(role, shown) in turns {
        let mut parts = Vec::with_capacity(shown.len());
        for s in shown {
            match s {
                Shown::Text(t) => parts.push(Part::Text(t.clone())),
                Shown::Frame { image, mask } => {
                    let processed = inputs.processor.process(image, device)?;
                    parts.push(Part::Image(inputs.config.tokens_of(processed.grid)));
                    images.push(processed);
                    if inputs.vtmod {
                        let (w, h) = image.dimensions();
                        masks.push(match mask {
                            Some(m) => mask_tensor(m, device)?,
                            None => Tensor::zeros((3, h as usize, w as usize), DType::F32, device)
                                .map_err(VlmError::from)?,
                        });
                    }
                }
            }
        }
        chat.push(Turn { role, parts });
    }
    let ids = inputs.tokenizer.chat_turns(&chat)?;
    Ok(Prepared { ids, images, masks })
}

/// Reads `p` (prepared on any device) into `ckpt`'s model, through VTMod when it has it, ready
/// for [`generate::decode_each`]: what `vti serve`'s model thread does with each request.
pub fn prefill_prepared(
    ckpt: &mut Checkpoint,
    p: Prepared,
    sampling: &Sampling,
) -> Result<Prefilled> {
    let p = p.into_device(&ckpt.model.device())?;
    read_prompt(&mut ckpt.model, ckpt.vtmod.as_ref(), &p, sampling)
}

/// What `ckpt` is given for `record` (with keyframes from `vti render`) under `prompt`: the
/// chat prompt's ids (the user turn only, opened for the answer), the processed `frames` and
/// VTMod's mask features. Inference and training build their inputs here.
pub fn prepare(
    ckpt: &Checkpoint,
    record: &Record,
    prompt: &str,
    layout: Layout,
    work: &Path,
) -> Result<Prepared> {
    prepare_on(
        Inputs::of(ckpt),
        &ckpt.model.device(),
        record,
        prompt,
        layout,
        work,
    )
}

/// [`prepare`] with the tensors on `device`.
fn prepare_on(
    inputs: Inputs,
    device: &Device,
    record: &Record,
    prompt: &str,
    layout: Layout,
    work: &Path,
) -> Result<Prepared> {
    let shown = shown(record, prompt, layout, inputs.vtmod, work)?;
    prepare_shown(inputs, device, &shown)
}

impl VlmSpeaker {
    /// Loads the checkpoint in `dir`: Qwen3-VL's `config.json`, safetensors, tokenizer and
    /// processor, and VTMod's `.pt` files when asked for or present.
    pub fn load(dir: &Path, opts: VlmOptions) -> Result<VlmSpeaker> {
        let mut checkpoint =
            Checkpoint::load(dir, opts.dtype, &opts.device, opts.vtmod, opts.order)?;
        if let Some(max) = opts.max_pixels {
            let p = &mut checkpoint.processor;
            p.max_pixels = max;
            p.min_pixels = p.min_pixels.min(max);
        }
        Ok(VlmSpeaker { checkpoint, opts })
    }

    /// Whether VTMod is in use.
    pub fn has_vtmod(&self) -> bool {
        self.checkpoint.vtmod.is_some()
    }

    /// What the model is given for `record` under `prompt` (see [`prepare`]).
    pub fn prepare(&self, record: &Record, prompt: &str, work: &Path) -> Result<Prepared> {
        prepare(&self.checkpoint, record, prompt, self.opts.layout, work)
    }

    /// The instruction for `record` (with keyframes from `vti render`) under `prompt`.
    pub fn instruction(&mut self, record: &Record, prompt: &str, work: &Path) -> Result<String> {
        Ok(self.answer(record, prompt, work)?.0)
    }

    /// The instruction for `record` under `prompt`, and where its time went.
    pub fn answer(
        &mut self,
        record: &Record,
        prompt: &str,
        work: &Path,
    ) -> Result<(String, Timing)> {
        let p = self.prefill(record, prompt, work)?;
        let mut answers = self.decode(vec![p])?;
        Ok(answers.remove(0))
    }

    /// Reads `record`'s prompt into the model (see [`generate::prefill`]).
    fn prefill(&mut self, record: &Record, prompt: &str, work: &Path) -> Result<Prefilled> {
        let p = self.prepare(record, prompt, work)?;
        let ckpt = &mut self.checkpoint;
        read_prompt(
            &mut ckpt.model,
            ckpt.vtmod.as_ref(),
            &p,
            &self.opts.sampling,
        )
    }

    /// Reads the prompts of `records` into the model one after the other, each record's frames
    /// read and processed on a second thread while the model reads the record before.
    fn prefill_all(
        &mut self,
        records: &[&Record],
        prompts: &[String],
        work: &Path,
    ) -> Vec<Result<Prefilled>> {
        let Checkpoint {
            model,
            vtmod,
            processor,
            tokenizer,
            ..
        } = &mut self.checkpoint;
        let config = model.config().clone();
        let inputs = Inputs {
            processor,
            tokenizer,
            config: &config,
            vtmod: vtmod.is_some(),
        };
        let (layout, sampling, device) = (self.opts.layout, self.opts.sampling, model.device());
        std::thread::scope(|scope| {
            let (tx, rx) = std::sync::mpsc::sync_channel(1);
            scope.spawn(move || {
                for (r, prompt) in records.iter().zip(prompts) {
                    // On the CPU: the model's thread moves them to its device.
                    let p = prepare_on(inputs, &Device::Cpu, r, prompt, layout, work);
                    if tx.send(p).is_err() {
                        break;
                    }
                }
            });
            rx.into_iter()
                .map(|p| {
                    let p = p?.into_device(&device)?;
                    read_prompt(model, vtmod.as_ref(), &p, &sampling)
                })
                .collect()
        })
    }

    /// Decodes read prompts together: their instructions and timings, in order.
    fn decode(&mut self, prompts: Vec<Prefilled>) -> Result<Vec<(String, Timing)>> {
        let ckpt = &mut self.checkpoint;
        let stop = ckpt.tokenizer.stop.clone();
        let answers = generate::decode(&mut ckpt.model, prompts, &self.opts.sampling, &stop)?;
        answers
            .into_iter()
            .map(|a| Ok((ckpt.tokenizer.decode(&a.tokens)?, a.timing)))
            .collect()
    }

    /// Says `record`'s timing when asked to.
    fn say_timing(&self, id: &str, t: &Timing, cx: &Context) {
        if !self.opts.timings {
            return;
        }
        let rate = |n: usize, s: f64| if s > 0.0 { n as f64 / s } else { 0.0 };
        cx.progress.say(&format!(
            "vti: {id}: prefill {} tokens in {:.3} s ({:.1} tokens/s), decode {} tokens in {:.3} s ({:.2} tokens/s)",
            t.prompt_tokens,
            t.prefill_s,
            rate(t.prompt_tokens, t.prefill_s),
            t.decoded,
            t.decode_s,
            rate(t.decoded, t.decode_s),
        ));
    }

    /// The prompt for `style`: the one given in the options, else vti's own.
    pub fn prompt(&self, style: Style) -> &str {
        prompt_for(self.opts.prompt.as_deref(), style)
    }
}

/// The instruction-writer prompt for `style`: `custom` when given, else vti's own.
pub fn prompt_for(custom: Option<&str>, style: Style) -> &str {
    match (custom, style) {
        (Some(p), _) => p,
        (None, Style::R2r) => R2R_PROMPT,
        (None, Style::Rxr) => RXR_PROMPT,
    }
}

impl Speaker for VlmSpeaker {
    fn describe(&mut self, record: &Record, style: Style, cx: &Context) -> Result<Said> {
        cx.progress.start(&format!("describing {}", record.id), 0);
        let prompt = self.prompt(style).to_string();
        let answer = self.answer(record, &prompt, cx.workdir);
        cx.progress.finish();
        let (text, t) = answer?;
        self.say_timing(&record.id, &t, cx);
        Ok(text.into())
    }

    fn describe_batch(
        &mut self,
        records: &[&Record],
        styles: &[Style],
        cx: &Context,
    ) -> Vec<Result<Said>> {
        cx.progress
            .start(&format!("describing {} records together", records.len()), 0);
        let mut out: Vec<Option<Result<Said>>> = records.iter().map(|_| None).collect();
        let texts: Vec<String> = styles.iter().map(|&s| self.prompt(s).to_string()).collect();
        let (mut at, mut prompts) = (Vec::new(), Vec::new());
        for (i, p) in self
            .prefill_all(records, &texts, cx.workdir)
            .into_iter()
            .enumerate()
        {
            match p {
                Ok(p) => {
                    at.push(i);
                    prompts.push(p);
                }
                Err(e) => out[i] = Some(Err(e)),
            }
        }
        match self.decode(prompts) {
            Ok(answers) => {
                for (i, (text, t)) in at.into_iter().zip(answers) {
                    self.say_timing(&records[i].id, &t, cx);
                    out[i] = Some(Ok(text.into()));
                }
            }
            Err(e) => {
                for i in at {
                    out[i] = Some(Err(Error::Unusable {
                        id: records[i].id.clone(),
                        message: format!("decoding its batch failed: {e}"),
                    }));
                }
            }
        }
        cx.progress.finish();
        out.into_iter()
            .zip(records)
            .map(|(o, r)| {
                o.unwrap_or_else(|| {
                    Err(Error::Unusable {
                        id: r.id.clone(),
                        message: "was not described".into(),
                    })
                })
            })
            .collect()
    }

    fn info(&self, style: Style) -> SpeakerInfo {
        let mut extra = serde_json::Map::new();
        extra.insert("vtmod".into(), self.has_vtmod().into());
        extra.insert("frames".into(), self.opts.layout.frames.name().into());
        SpeakerInfo {
            kind: "vlm".into(),
            version: self.checkpoint.name(),
            style: Some(style.name().into()),
            extra,
        }
    }
}

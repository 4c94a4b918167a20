//! What the instruction model is shown of a record, and how it is read in: the prompt text of
//! each style, the keyframes (overlays or clean frames) with their trajectory-prompt masks and
//! the `[Action i: …]` texts in the paper's interleaved layout, turned into token ids, processed
//! images and VTMod's masks. `--speaker vlm`, training samples, `--speaker api` and `vti serve`
//! all build the model's inputs here, so each gives the model the same inputs for a record.
//!
//! A module of its own above [`crate::vlm`] (not inside it): it reads records, the work
//! directory and the prompts' drawing, which the model itself never needs.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use image::RgbImage;

use crate::error::{Error, Result};
use crate::record::Record;
use crate::style::Style;
use crate::vlm::checkpoint::Checkpoint;
use crate::vlm::generate::{self, Prefilled, Sampling};
use crate::vlm::processor::ImageProcessor;
use crate::vlm::prompt::{Part, Role, Tokenizer, Turn};
use crate::vlm::vtmod::VtMod;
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

/// The instruction-writer prompt for `style`: `custom` when given, else vti's own.
pub fn prompt_for(custom: Option<&str>, style: Style) -> &str {
    match (custom, style) {
        (Some(p), _) => p,
        (None, Style::R2r) => R2R_PROMPT,
        (None, Style::Rxr) => RXR_PROMPT,
    }
}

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

/// The model's inputs for one record.
#[derive(Clone)]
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
            .filter(|_| !self.images.is_empty())
            .map(|vt| self.features_of(vt, merge))
            .transpose()
    }

    /// `vt`'s features of the masks, for a vision tower merging `merge`² patches.
    fn features_of(&self, vt: &VtMod, merge: usize) -> Result<Tensor> {
        let grids: Vec<_> = self.images.iter().map(|i| i.grid).collect();
        Ok(vt.features(&self.masks, &grids, merge)?)
    }

    /// The same inputs on `device`.
    pub fn into_device(self, device: &Device) -> Result<Prepared> {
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
pub fn read_prompt(
    model: &mut Qwen3Vl,
    vtmod: Option<&VtMod>,
    p: &Prepared,
    sampling: &Sampling,
) -> Result<Prefilled> {
    // A prompt without images (a text-only chat request) has no masks for VTMod to read.
    let Some(vt) = vtmod.filter(|_| !p.images.is_empty()) else {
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
    let unusable = |message: String| Error::Unusable {
        id: record.id.clone(),
        message,
    };
    let events = record.events.as_deref().unwrap_or_default();
    let closes = if layout.action_text {
        if keyframes.len() > 1 && events.is_empty() {
            return Err(unusable(
                "has keyframes but no events for the [Action i: …] texts between them; run vti \
                 keyframes, or show frames only (--no-action-text)"
                    .into(),
            ));
        }
        record.keyframe_events().map_err(unusable)?
    } else {
        vec![None; keyframes.len()]
    };
    let mut out = vec![Shown::Text(prompt.to_string())];
    for (k, closes) in closes.into_iter().enumerate() {
        let (image, mask) = keyframe(record, k, layout.frames, work)?;
        if k > 0 && layout.action_text {
            let text = closes.map_or("", |e| events[e].text.as_str());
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
pub fn prepare_on(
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

//! A chat request turned into the model's inputs: its messages into the turns `--speaker vlm`
//! would show (text parts as text, image parts as the decoded frames, each with its mask), its
//! sampling fields into [`Sampling`]. Everything a client can get wrong is a 4xx [`Refusal`].

use std::io::Cursor;

use candle_core::Device;
use image::RgbImage;

use super::queue::Refusal;
use super::{Limits, Shared};
use crate::model_inputs::{Inputs, Prepared, Shown, ShownTurn, prepare_turns};
use crate::openai::{ChatRequest, Content, ContentPart, VtiExtension, parse_data_url};
use crate::record::Record;
use crate::vlm::generate::Sampling;
use crate::vlm::prompt::Role;
use crate::vtp::Drawing;

/// The most choices (`n`) one request may ask for.
pub const MAX_CHOICES: usize = 8;

/// A checked request, ready for the model.
pub struct Parsed {
    /// The model's inputs, on the CPU.
    pub prepared: Prepared,
    /// How its tokens are chosen (choice i samples with the seed plus i).
    pub sampling: Sampling,
    /// How many answers.
    pub choices: usize,
    /// Whether the answer goes as server-sent events, and then whether a last chunk carries the
    /// usage.
    pub stream: Option<Streaming>,
}

/// How a streamed answer is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Streaming {
    /// A last chunk with the usage (`stream_options.include_usage`).
    pub include_usage: bool,
}

/// Reads and checks the body of a `POST /v1/chat/completions` and prepares its inputs.
pub fn parse(body: &[u8], shared: &Shared) -> Result<Parsed, Refusal> {
    let req: ChatRequest = serde_json::from_slice(body)
        .map_err(|e| Refusal::bad(format!("the body is not a chat request: {e}")))?;
    let config = &shared.config;
    if req.model != config.served_name {
        return Err(Refusal {
            status: 404,
            message: format!(
                "the model {:?} is not served here (this server serves {:?})",
                req.model, config.served_name
            ),
            code: Some("model_not_found"),
        });
    }
    if req
        .response_format
        .as_ref()
        .is_some_and(|f| f.get("type").and_then(|t| t.as_str()) != Some("text"))
    {
        return Err(Refusal::bad(
            "response_format other than {\"type\": \"text\"} is not supported",
        ));
    }
    let choices = req.n.unwrap_or(1);
    if !(1..=MAX_CHOICES).contains(&choices) {
        return Err(Refusal::bad(format!(
            "n must be between 1 and {MAX_CHOICES} (this server's limit)"
        )));
    }
    let stream = (req.stream == Some(true)).then(|| Streaming {
        include_usage: req
            .stream_options
            .as_ref()
            .and_then(|o| o.get("include_usage"))
            .and_then(serde_json::Value::as_bool)
            .unwrap_or(false),
    });
    let sampling = sampling(&req, &config.defaults, &config.limits)?;
    let mut turns = turns(&req, &config.limits)?;
    attach_masks(&mut turns, req.vti.as_ref(), shared)?;
    let inputs = Inputs::new(
        &shared.processor,
        &shared.tokenizer,
        &shared.model_config,
        shared.vtmod,
    );
    // On the CPU: the model's thread moves the tensors to its device.
    let prepared = prepare_turns(inputs, &Device::Cpu, &turns).map_err(|e| Refusal::of(&e))?;
    Ok(Parsed {
        prepared,
        sampling,
        choices,
        stream,
    })
}

/// The request's sampling, the server's defaults for the fields it leaves out.
fn sampling(req: &ChatRequest, defaults: &Sampling, limits: &Limits) -> Result<Sampling, Refusal> {
    let temperature = req.temperature.unwrap_or(defaults.temperature);
    if !(temperature.is_finite() && temperature >= 0.0) {
        return Err(Refusal::bad("temperature must be a number of at least 0"));
    }
    let top_p = req.top_p.unwrap_or(defaults.top_p);
    if !(top_p > 0.0 && top_p <= 1.0) {
        return Err(Refusal::bad("top_p must be in (0, 1]"));
    }
    // OpenAI's newer name wins over the older one.
    let max_new_tokens = req
        .max_completion_tokens
        .or(req.max_tokens)
        .unwrap_or(defaults.max_new_tokens.min(limits.max_tokens));
    if max_new_tokens == 0 || max_new_tokens > limits.max_tokens {
        return Err(Refusal::bad(format!(
            "max_tokens must be between 1 and {} (this server's limit)",
            limits.max_tokens
        )));
    }
    Ok(Sampling {
        temperature,
        top_p,
        seed: req.seed.unwrap_or(defaults.seed),
        max_new_tokens,
        min_new_tokens: 0,
    })
}

/// The request's messages as turns of text and decoded frames (masks not yet attached).
fn turns(req: &ChatRequest, limits: &Limits) -> Result<Vec<ShownTurn>, Refusal> {
    if req.messages.is_empty() {
        return Err(Refusal::bad("messages is empty"));
    }
    let mut images = 0;
    let mut out = Vec::with_capacity(req.messages.len());
    for (i, m) in req.messages.iter().enumerate() {
        let role = match m.role.as_str() {
            // OpenAI's newer name of the system role.
            "system" | "developer" => Role::System,
            "user" => Role::User,
            "assistant" => Role::Assistant,
            other => {
                return Err(Refusal::bad(format!(
                    "messages[{i}] has the role {other:?}; only system, user and assistant are supported"
                )));
            }
        };
        let shown = match &m.content {
            Content::Text(t) => vec![Shown::Text(t.clone())],
            Content::Parts(parts) => {
                let mut shown = Vec::with_capacity(parts.len());
                for (j, p) in parts.iter().enumerate() {
                    match p {
                        ContentPart::Text { text } => shown.push(Shown::Text(text.clone())),
                        ContentPart::ImageUrl { image_url } => {
                            if role != Role::User {
                                return Err(Refusal::bad(format!(
                                    "messages[{i}] ({}) has an image; images go in user messages only",
                                    m.role
                                )));
                            }
                            images += 1;
                            if images > limits.images {
                                return Err(Refusal::bad(format!(
                                    "more than {} images in one request (this server's limit)",
                                    limits.images
                                )));
                            }
                            let image = decode_image(&image_url.url, limits).map_err(|e| {
                                Refusal::bad(format!("messages[{i}].content[{j}]: {e}"))
                            })?;
                            shown.push(Shown::Frame { image, mask: None });
                        }
                    }
                }
                shown
            }
        };
        out.push(ShownTurn { role, shown });
    }
    Ok(out)
}

/// The RGB image of a PNG or JPEG `data:` URL, refused past the pixel limit before it is
/// decoded whole.
fn decode_image(url: &str, limits: &Limits) -> Result<RgbImage, String> {
    let (mime, bytes) = parse_data_url(url)?;
    let format = match mime.as_str() {
        "image/png" => image::ImageFormat::Png,
        "image/jpeg" | "image/jpg" => image::ImageFormat::Jpeg,
        other => return Err(format!("images must be PNG or JPEG, not {other:?}")),
    };
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), format);
    let mut l = image::Limits::default();
    // Even 16-bit RGBA fits in 8 bytes a pixel.
    l.max_alloc = Some(limits.image_pixels.saturating_mul(8));
    reader.limits(l);
    let img = reader
        .decode()
        .map_err(|e| format!("the image cannot be decoded: {e}"))?;
    let pixels = u64::from(img.width()) * u64::from(img.height());
    if pixels > limits.image_pixels || pixels == 0 {
        return Err(format!(
            "the image is {}x{}; at most {} pixels are accepted",
            img.width(),
            img.height(),
            limits.image_pixels
        ));
    }
    Ok(img.to_rgb8())
}

/// The frames of `turns`, in order.
fn frames(turns: &mut [ShownTurn]) -> Vec<(&RgbImage, &mut Option<RgbImage>)> {
    turns
        .iter_mut()
        .flat_map(|t| t.shown.iter_mut())
        .filter_map(|s| match s {
            Shown::Frame { image, mask } => Some((&*image, mask)),
            Shown::Text(_) => None,
        })
        .collect()
}

/// Gives each frame its mask from `vti.masks`, or drawn from `vti.record`.
fn attach_masks(
    turns: &mut [ShownTurn],
    vti: Option<&VtiExtension>,
    shared: &Shared,
) -> Result<(), Refusal> {
    let Some(vti) = vti else { return Ok(()) };
    let limits = &shared.config.limits;
    let mut frames = frames(turns);
    if let Some(masks) = &vti.masks {
        if masks.len() != frames.len() {
            return Err(Refusal::bad(format!(
                "vti.masks has {} entries for {} images",
                masks.len(),
                frames.len()
            )));
        }
        for (k, ((image, slot), url)) in frames.iter_mut().zip(masks).enumerate() {
            let Some(url) = url else { continue };
            let mask = decode_image(url, limits)
                .map_err(|e| Refusal::bad(format!("vti.masks[{k}]: {e}")))?;
            if mask.dimensions() != image.dimensions() {
                return Err(Refusal::bad(format!(
                    "vti.masks[{k}] is {:?} but its image {:?}",
                    mask.dimensions(),
                    image.dimensions()
                )));
            }
            **slot = Some(mask);
        }
        return Ok(());
    }
    let Some(value) = &vti.record else {
        return Ok(());
    };
    let record: Record = serde_json::from_value(value.clone())
        .map_err(|e| Refusal::bad(format!("vti.record is not a vti record: {e}")))?;
    let keyframes = record.keyframes.as_deref().unwrap_or_default().len();
    if keyframes != frames.len() {
        return Err(Refusal::bad(format!(
            "vti.record has {keyframes} keyframes for {} images (the images must be its \
             keyframes' frames, in order)",
            frames.len()
        )));
    }
    if record.events.is_none() {
        return Err(Refusal::bad(
            "vti.record has no events (run vti keyframes on it first)",
        ));
    }
    let drawing = Drawing::new(&record, &shared.config.drawing);
    for (k, (image, slot)) in frames.iter_mut().enumerate() {
        let (w, h) = image.dimensions();
        let mask = drawing.mask(k, w, h).map_err(|e| {
            Refusal::bad(format!(
                "cannot draw the mask of vti.record's keyframe {k}: {}",
                plain(&e)
            ))
        })?;
        **slot = Some(mask);
    }
    Ok(())
}

/// An error's message without the record id the library puts first (the client knows which
/// record it sent).
fn plain(e: &crate::Error) -> String {
    match e {
        crate::Error::Unusable { message, .. } => message.clone(),
        other => other.to_string(),
    }
}

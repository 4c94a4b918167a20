//! The instruction model as a speaker: Qwen3-VL, with VTMod when the checkpoint has it, reads
//! a record's keyframes (overlays or clean frames) and their trajectory-prompt masks in the
//! paper's interleaved layout, and writes the instruction.

use std::path::Path;

use candle_core::{DType, Device};

use super::{Said, Speaker, Style};
use crate::error::{Error, Result};
use crate::model_inputs::{Inputs, Layout, Prepared, prepare, prepare_on, prompt_for, read_prompt};
use crate::record::{Record, SpeakerInfo};
use crate::stage::Context;
use crate::vlm::checkpoint::Checkpoint;
pub use crate::vlm::checkpoint::UseVtmod;
use crate::vlm::generate::{self, Generated, Prefilled, Sampling, Timing};
use crate::vlm::vtmod::Order;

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
    /// Give each answer's token log-probabilities (in [`Said::details`], `logprobs`).
    pub logprobs: bool,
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
            logprobs: false,
        }
    }
}

/// A loaded checkpoint ready to describe records.
pub struct VlmSpeaker {
    /// The model and what goes with it.
    pub checkpoint: Checkpoint,
    opts: VlmOptions,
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

    /// The instruction for `record` under `prompt`, with its tokens, their log-probabilities
    /// and where the time went.
    pub fn answer(
        &mut self,
        record: &Record,
        prompt: &str,
        work: &Path,
    ) -> Result<(String, Generated)> {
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
        let inputs = Inputs::new(processor, tokenizer, &config, vtmod.is_some());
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

    /// Decodes read prompts together: their instructions and answers, in order.
    fn decode(&mut self, prompts: Vec<Prefilled>) -> Result<Vec<(String, Generated)>> {
        let ckpt = &mut self.checkpoint;
        let stop = ckpt.tokenizer.stop.clone();
        let answers = generate::decode(&mut ckpt.model, prompts, &self.opts.sampling, &stop)?;
        answers
            .into_iter()
            .map(|a| Ok((ckpt.tokenizer.decode(&a.tokens)?, a)))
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

    /// What the speaker says of an answer: its text, and its tokens' log-probabilities when
    /// asked for.
    fn said(&self, text: String, a: &Generated) -> Said {
        let mut said = Said::from(text);
        if self.opts.logprobs {
            said.details.insert("logprobs".into(), a.logprobs.clone().into());
        }
        said
    }

    /// The prompt for `style`: the one given in the options, else vti's own.
    pub fn prompt(&self, style: Style) -> &str {
        prompt_for(self.opts.prompt.as_deref(), style)
    }
}

impl Speaker for VlmSpeaker {
    fn describe(&mut self, record: &Record, style: Style, cx: &Context) -> Result<Said> {
        cx.progress.start(&format!("describing {}", record.id), 0);
        let prompt = self.prompt(style).to_string();
        let answer = self.answer(record, &prompt, cx.workdir);
        cx.progress.finish();
        let (text, a) = answer?;
        self.say_timing(&record.id, &a.timing, cx);
        Ok(self.said(text, &a))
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
                for (i, (text, a)) in at.into_iter().zip(answers) {
                    self.say_timing(&records[i].id, &a.timing, cx);
                    out[i] = Some(Ok(self.said(text, &a)));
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

//! Training samples from records: the prompt the speaker would be given for the record (one
//! code path, [`crate::model_inputs::prepare`]) followed by the target instruction, with labels
//! only on the target.

use std::path::Path;

use candle_core::{D, Tensor};

use super::TrainError;
use crate::model_inputs::{Layout, prepare};
use crate::record::Record;
use crate::style::Style;
use crate::vlm::Image;
use crate::vlm::checkpoint::Checkpoint;
use crate::vlm::text::TextModel;

/// Labels of tokens that are not trained on (PyTorch's `ignore_index`).
pub const IGNORE: i64 = -100;

/// Which texts of a record are targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Target {
    /// `instruction` when the record has one, else each of `references`.
    #[default]
    Auto,
    /// `instruction` only.
    Instruction,
    /// Each of `references`, one sample each (the authors' one sample per episode).
    References,
}

/// One sequence to train on.
pub struct Sample {
    /// The record's id, and the reference's number when there are several.
    pub id: String,
    /// The prompt and the answer.
    pub ids: Vec<u32>,
    /// Tokens before the answer (their labels are [`IGNORE`]).
    pub prompt_len: usize,
    /// The keyframes, processed.
    pub images: Vec<Image>,
    /// Their masks, when VTMod is in use.
    pub masks: Vec<Tensor>,
}

impl Sample {
    /// The labels: [`IGNORE`] on the prompt, the token itself on the answer (which ends with
    /// `<|im_end|>` and a newline).
    pub fn labels(&self) -> Vec<i64> {
        self.ids
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                if i < self.prompt_len {
                    IGNORE
                } else {
                    i64::from(t)
                }
            })
            .collect()
    }

    /// Tokens the loss covers.
    pub fn answer_len(&self) -> usize {
        self.ids.len() - self.prompt_len
    }
}

/// The texts of `record` that `target` picks, trimmed; none is an error naming the record.
pub fn targets(record: &Record, target: Target) -> Result<Vec<String>, TrainError> {
    let instruction = record
        .instruction
        .as_deref()
        .map(str::trim)
        .filter(|t| !t.is_empty());
    let references: Vec<String> = record
        .references
        .iter()
        .map(|r| r.trim().to_string())
        .filter(|r| !r.is_empty())
        .collect();
    let texts = match (target, instruction) {
        (Target::Instruction, i) | (Target::Auto, i @ Some(_)) => i.map(|t| vec![t.to_string()]),
        (Target::References | Target::Auto, _) => Some(references).filter(|r| !r.is_empty()),
    };
    texts.ok_or_else(|| {
        TrainError::Data(format!(
            "{}: has no target text ({}); give records an instruction or references",
            record.id,
            match target {
                Target::Auto => "no instruction and no references",
                Target::Instruction => "no instruction",
                Target::References => "no references",
            }
        ))
    })
}

/// The samples of `record`: its keyframes prepared for `ckpt` under the prompt for its style
/// (`prompt` when given, else `default_prompt(style)`), once per target text.
pub fn samples(
    ckpt: &Checkpoint,
    record: &Record,
    target: Target,
    layout: Layout,
    prompt: &dyn Fn(Style) -> String,
    work: &Path,
) -> Result<Vec<Sample>, TrainError> {
    let texts = targets(record, target)?;
    let prompt = prompt(Style::for_record(record));
    let p = prepare(ckpt, record, &prompt, layout, work)
        .map_err(|e| TrainError::Data(e.to_string()))?;
    let many = texts.len() > 1;
    texts
        .iter()
        .enumerate()
        .map(|(i, text)| {
            let mut ids = p.ids.clone();
            ids.extend(ckpt.tokenizer.answer(text)?);
            Ok(Sample {
                id: if many {
                    format!("{}#{i}", record.id)
                } else {
                    record.id.clone()
                },
                ids,
                prompt_len: p.ids.len(),
                images: p.images.clone(),
                masks: p.masks.clone(),
            })
        })
        .collect()
}

/// The log-probabilities (answer tokens,) of the answer's tokens given the decoder's final
/// hidden states (normalised) of the whole sequence.
pub fn answer_logprobs(
    text: &TextModel,
    hidden: &Tensor,
    sample: &Sample,
) -> Result<Tensor, TrainError> {
    // Position t predicts token t + 1: the answer's tokens are predicted from one before.
    let n = sample.answer_len();
    let rows = hidden.narrow(0, sample.prompt_len - 1, n)?;
    let logits = text.logits(&rows)?;
    let targets = Tensor::new(&sample.ids[sample.prompt_len..], hidden.device())?.unsqueeze(1)?;
    let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
    Ok(logp.gather(&targets, 1)?.squeeze(1)?)
}

/// The summed negative log-likelihood of the answer's tokens (see [`answer_logprobs`]).
pub fn answer_loss(
    text: &TextModel,
    hidden: &Tensor,
    sample: &Sample,
) -> Result<Tensor, TrainError> {
    Ok(answer_logprobs(text, hidden, sample)?.neg()?.sum_all()?)
}

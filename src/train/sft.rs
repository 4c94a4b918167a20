//! Supervised fine-tuning: the authors' stage 1 (`train/sft.py`) on vti's model. Each optimiser
//! step takes a global batch of samples, one sequence at a time (the authors' per-device batch
//! of 1, so no padding), sums their gradients, and normalises the loss by the batch's answer
//! tokens (Hugging Face's token-level mean over the accumulated batch). The data order of every
//! epoch is a shuffle seeded by the seed and the epoch, so that a resumed run sees the same
//! samples at the same steps as one that was never stopped.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

use super::TrainError;
use super::data::Sample;
use super::model::TrainModel;
use super::optim::{Accumulated, AdamW, Group, Param, cosine_factor, warmup_steps};
use crate::rng::Rng;
use crate::stage::Progress;
use crate::vlm::chunked::{Mode, SCORE_BUDGET};

/// The recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SftOptions {
    /// Passes over the data.
    pub epochs: usize,
    /// Samples per optimiser step (the authors': 96 = 8 GPUs × 1 × 12 accumulated).
    pub batch: usize,
    /// Peak learning rate of the model (the authors': 3e-5).
    pub lr: f64,
    /// Peak learning rate of VTMod (the authors': 5e-4).
    pub vtmod_lr: f64,
    /// Decoupled weight decay (0.01), except for biases and norms.
    pub weight_decay: f64,
    /// Share of the steps spent warming up (0.1).
    pub warmup_ratio: f64,
    /// Gradients are clipped to this global norm (1.0; 0 for none).
    pub max_grad_norm: f64,
    /// Seeds the data order.
    pub seed: u64,
    /// A checkpoint every this many steps (and always at the end).
    pub save_every: Option<usize>,
    /// Stop after this many steps (the schedule still spans the whole run), for tests and
    /// for splitting a run.
    pub stop_after: Option<usize>,
    /// Greedy-decode the held-out set every this many steps (and at the end), when there is one.
    #[serde(default)]
    pub eval_every: Option<usize>,
    /// Recompute each block's activations in the backward pass instead of keeping them
    /// ([`super::recompute`]): a second forward pass for the memory of one block.
    #[serde(default)]
    pub recompute: bool,
    /// The parts that do not train (a resumed run keeps them).
    #[serde(default)]
    pub freeze: super::model::Freeze,
}

impl Default for SftOptions {
    fn default() -> Self {
        SftOptions {
            epochs: 3,
            batch: 96,
            lr: 3e-5,
            vtmod_lr: 5e-4,
            weight_decay: 0.01,
            warmup_ratio: 0.1,
            max_grad_norm: 1.0,
            seed: 42,
            save_every: Some(200),
            stop_after: None,
            eval_every: None,
            recompute: false,
            freeze: super::model::Freeze::default(),
        }
    }
}

/// One optimiser step, as logged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepLog {
    /// 1-based.
    pub step: usize,
    /// Of `total_steps`.
    pub total_steps: usize,
    /// 0-based.
    pub epoch: usize,
    /// Token mean of the batch's cross-entropy.
    pub loss: f64,
    /// The model's learning rate at this step.
    pub lr: f64,
    /// VTMod's.
    pub vtmod_lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Answer tokens in the batch.
    pub tokens: usize,
    /// All tokens read (prompt and answer) per second.
    pub tokens_per_s: f64,
    /// Seconds of the step.
    pub seconds: f64,
    /// Samples left out of this step because their loss was not finite.
    pub skipped: usize,
    /// The process's memory after the step.
    #[serde(flatten)]
    pub memory: Memory,
    /// The held-out set's scores, on the steps it was decoded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval: Option<EvalScores>,
}

/// Scores of greedy instructions for the held-out set (vti eval's numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalScores {
    /// Items decoded.
    pub items: usize,
    /// BLEU-4.
    pub bleu4: f64,
    /// METEOR, when its data was found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meteor: Option<f64>,
    /// Why there is no METEOR, when its data was not found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meteor_unavailable: Option<String>,
    /// CIDEr-D.
    pub cider: f64,
    /// VT-GRPO's mean reward of the instructions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward: Option<f64>,
    /// The first item's instruction, to read along.
    pub example: String,
}

/// A held-out set: prompts (samples whose answers are ignored) and their references.
pub struct EvalSet {
    /// One per record.
    pub prompts: Vec<Sample>,
    /// Each prompt's references.
    pub references: Vec<Vec<String>>,
    /// METEOR's scorer, or why there is none (its data was not found): the scores go on
    /// without METEOR and say why.
    pub meteor: Result<std::sync::Arc<crate::metrics::meteor::Meteor>, String>,
    /// The most tokens of an instruction.
    pub max_new_tokens: usize,
}

/// The greedy instruction of `model` for each of `prompts` (samples whose answers are ignored).
pub fn greedy(
    model: &mut TrainModel,
    prompts: &[Sample],
    max_new_tokens: usize,
) -> Result<Vec<String>, TrainError> {
    use crate::vlm::generate::{Sampling, generate};
    let ckpt = &mut model.checkpoint;
    ckpt.model.set_mode(Mode::Generate);
    let stop = ckpt.tokenizer.stop.clone();
    let sampling = Sampling {
        max_new_tokens,
        ..Sampling::default()
    };
    let merge = ckpt.model.config().vision_config.spatial_merge_size;
    let mut texts = Vec::with_capacity(prompts.len());
    for s in prompts {
        let ids = &s.ids[..s.prompt_len];
        let out = match &ckpt.vtmod {
            Some(vt) if !s.masks.is_empty() => {
                let grids: Vec<_> = s.images.iter().map(|i| i.grid).collect();
                let f = vt.features(&s.masks, &grids, merge)?.detach();
                generate(
                    &mut ckpt.model,
                    ids,
                    &s.images,
                    &mut vt.hook(&f),
                    &sampling,
                    &stop,
                )?
            }
            _ => generate(
                &mut ckpt.model,
                ids,
                &s.images,
                &mut |_, x| Ok(x),
                &sampling,
                &stop,
            )?,
        }
        .tokens;
        ckpt.model.text.clear_cache();
        texts.push(ckpt.tokenizer.decode(&out)?);
    }
    Ok(texts)
}

/// Greedy instructions of `model` for `set`, scored; with the instructions.
pub fn evaluate(
    model: &mut TrainModel,
    set: &EvalSet,
) -> Result<(EvalScores, Vec<String>), TrainError> {
    use crate::metrics::corpus::{self, Item, MeteorSource, Options};
    let texts = greedy(model, &set.prompts, set.max_new_tokens)?;
    let items: Vec<Item> = set
        .prompts
        .iter()
        .zip(&set.references)
        .zip(&texts)
        .map(|((s, refs), t)| Item {
            id: s.id.clone(),
            candidate: t.clone(),
            references: refs.clone(),
            route: None,
        })
        .collect();
    let opts = Options {
        meteor: set
            .meteor
            .clone()
            .map(MeteorSource::Loaded)
            .map_err(|_| crate::metrics::MetricsError::NotRequested("METEOR")),
        ..Options::default()
    };
    let report = corpus::evaluate(&items, &opts)
        .ok_or_else(|| TrainError::Data("the held-out set is empty".into()))?;
    let scores = EvalScores {
        items: report.items,
        bleu4: report.bleu[3],
        meteor: report.meteor.value(),
        meteor_unavailable: set.meteor.as_ref().err().cloned(),
        cider: report.cider,
        reward: None,
        example: texts.first().cloned().unwrap_or_default(),
    };
    Ok((scores, texts))
}

/// Where a run stands: written as `trainer_state.json` in every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    /// Optimiser steps done.
    pub step: usize,
    /// Of the whole run.
    pub total_steps: usize,
    /// Samples in the data.
    pub samples: usize,
    /// The recipe (a resumed run must use the same).
    pub options: SftOptions,
    /// The weights' dtype (`f32`, `bf16`): a resumed run keeps it.
    #[serde(default)]
    pub dtype: Option<String>,
    /// Every step's log so far.
    pub log: Vec<StepLog>,
}

/// Steps per epoch for `n` samples in batches of `batch` (the last batch may be smaller).
pub fn steps_per_epoch(n: usize, batch: usize) -> usize {
    n.div_ceil(batch.max(1))
}

/// The order of the samples in `epoch`.
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = Rng::new(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    for i in (1..n).rev() {
        order.swap(i, rng.below(i + 1));
    }
    order
}

/// The steps of a run over `n` items: which items each optimiser step takes (a seeded shuffle
/// per epoch), its learning-rate factor, and where the run stops. Both trainers step this way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    n: usize,
    batch: usize,
    seed: u64,
    per_epoch: usize,
    warmup: usize,
    /// Steps of the whole run.
    pub total: usize,
    /// The step the run stops after (`stop_after`, at most `total`).
    pub stop: usize,
}

impl Schedule {
    /// The schedule of `epochs` over `n` items in batches of `batch`, warming up for
    /// `warmup_ratio` of the steps and stopping after `stop_after` if given.
    pub fn new(
        n: usize,
        batch: usize,
        epochs: usize,
        warmup_ratio: f64,
        stop_after: Option<usize>,
        seed: u64,
    ) -> Schedule {
        let per_epoch = steps_per_epoch(n, batch);
        let total = per_epoch * epochs;
        Schedule {
            n,
            batch: batch.max(1),
            seed,
            per_epoch,
            warmup: warmup_steps(total, warmup_ratio),
            total,
            stop: stop_after.unwrap_or(total).min(total),
        }
    }

    /// The epoch of `step` (0-based) and the items of its batch.
    pub fn batch(&self, step: usize) -> (usize, Vec<usize>) {
        let (epoch, k) = (step / self.per_epoch, step % self.per_epoch);
        let order = epoch_order(self.n, self.seed, epoch);
        let items = order[k * self.batch..((k + 1) * self.batch).min(self.n)].to_vec();
        (epoch, items)
    }

    /// The learning rate's factor at `step` (warm-up, then cosine decay).
    pub fn factor(&self, step: usize) -> f64 {
        cosine_factor(step, self.total, self.warmup)
    }

    /// Whether `steps` done end an epoch.
    pub fn ends_epoch(&self, steps: usize) -> bool {
        steps % self.per_epoch == 0
    }
}

/// The summed cross-entropy of `sample`'s answer tokens under `model`.
pub fn sample_loss(model: &mut TrainModel, sample: &Sample) -> Result<Tensor, TrainError> {
    Ok(sample_logprobs(model, sample)?.neg()?.sum_all()?)
}

/// The log-probabilities (answer tokens,) of `sample`'s answer tokens under `model`, with
/// their graph (VT-GRPO's per-token terms).
pub fn sample_logprobs(model: &mut TrainModel, sample: &Sample) -> Result<Tensor, TrainError> {
    let ckpt = &mut model.checkpoint;
    ckpt.model.set_mode(Mode::Train {
        budget: SCORE_BUDGET,
    });
    let grids: Vec<_> = sample.images.iter().map(|i| i.grid).collect();
    let merge = ckpt.model.config().vision_config.spatial_merge_size;
    let hidden = match &ckpt.vtmod {
        Some(vt) if !sample.masks.is_empty() => {
            let features = vt.features(&sample.masks, &grids, merge)?;
            ckpt.model
                .hidden_states(&sample.ids, &sample.images, &mut vt.hook(&features))?
        }
        _ => ckpt
            .model
            .hidden_states(&sample.ids, &sample.images, &mut |_, x| Ok(x))?,
    };
    super::data::answer_logprobs(&ckpt.model.text, &hidden, sample)
}

/// The loss of `sample` divided by `divisor`, with the gradients of `params` added to `acc`
/// unless it is not finite.
pub fn sample_backward(
    model: &mut TrainModel,
    sample: &Sample,
    divisor: f64,
    params: &[Param],
    acc: &mut Accumulated,
    recompute: bool,
) -> Result<f64, TrainError> {
    if recompute {
        return super::recompute::backward(model, sample, divisor, params, acc);
    }
    let l = (sample_loss(model, sample)? / divisor)?;
    let value = l.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    if value.is_finite() {
        acc.add(params, &l.backward()?)?;
    }
    Ok(value)
}

/// The process's memory (Linux), as each logged step of either trainer ends with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Memory {
    /// Resident memory of the process, bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_bytes: Option<u64>,
    /// The most resident memory the process has had so far, bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_rss_bytes: Option<u64>,
}

impl Memory {
    /// The figures now, from `/proc/self/status` (`VmRSS`, `VmHWM`).
    pub fn now() -> Memory {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let field = |name: &str| {
            let line = status.lines().find(|l| l.starts_with(name))?;
            let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kb * 1024)
        };
        Memory {
            rss_bytes: field("VmRSS:"),
            peak_rss_bytes: field("VmHWM:"),
        }
    }
}

/// The optimiser for `model` under `opts`: the model's group and VTMod's.
pub fn optimiser(model: &TrainModel, opts: &SftOptions) -> Result<AdamW, TrainError> {
    let params = model.trainable();
    if params.is_empty() {
        return Err(TrainError::Options(
            "nothing to train: every part is frozen".into(),
        ));
    }
    Ok(AdamW::new(
        params,
        vec![
            Group {
                lr: opts.lr,
                weight_decay: opts.weight_decay,
            },
            Group {
                lr: opts.vtmod_lr,
                weight_decay: opts.weight_decay,
            },
        ],
    )?)
}

/// A run of SFT writing checkpoints under `out` (`checkpoint-STEP/` every `save_every` steps,
/// then the final model in `out/final`).
pub struct Run<'a> {
    /// The model.
    pub model: &'a mut TrainModel,
    /// The samples.
    pub samples: &'a [Sample],
    /// The recipe.
    pub opts: SftOptions,
    /// Where checkpoints go.
    pub out: PathBuf,
    /// The held-out set, when there is one.
    pub eval: Option<&'a EvalSet>,
}

impl Run<'_> {
    /// Trains from step `state.step` (0 for a new run, with fresh optimiser `opt`), calling
    /// `on_step` after every step; returns the final state.
    pub fn train(
        self,
        mut opt: AdamW,
        mut state: TrainerState,
        progress: &dyn Progress,
        on_step: &mut dyn FnMut(&StepLog) -> Result<(), TrainError>,
    ) -> Result<TrainerState, TrainError> {
        let Run {
            model,
            samples,
            opts,
            out,
            eval,
        } = self;
        let n = samples.len();
        if n == 0 {
            return Err(TrainError::Data("there are no samples to train on".into()));
        }
        let schedule = Schedule::new(
            n,
            opts.batch,
            opts.epochs,
            opts.warmup_ratio,
            opts.stop_after,
            opts.seed,
        );
        let (total, stop) = (schedule.total, schedule.stop);
        let begin = state.step;
        progress.start("training", (stop.saturating_sub(begin)) as u64);
        while state.step < stop {
            let started = Instant::now();
            let (epoch, items) = schedule.batch(state.step);
            let batch: Vec<&Sample> = items.iter().map(|&i| &samples[i]).collect();
            let tokens: usize = batch.iter().map(|s| s.answer_len()).sum();
            let mut acc = Accumulated::new(opt.params.len());
            let (mut loss, mut skipped, mut read) = (0f64, 0, 0);
            for s in &batch {
                let value = sample_backward(
                    model,
                    s,
                    tokens as f64,
                    &opt.params,
                    &mut acc,
                    opts.recompute,
                )?;
                if !value.is_finite() {
                    skipped += 1;
                    continue;
                }
                loss += value;
                read += s.ids.len();
            }
            if skipped == batch.len() {
                return Err(TrainError::NonFinite {
                    step: state.step + 1,
                    loss: f32::NAN,
                });
            }
            let grad_norm = acc.clip(opts.max_grad_norm)?;
            let factor = schedule.factor(state.step);
            opt.step(&acc.grads, factor)?;
            state.step += 1;
            let seconds = started.elapsed().as_secs_f64();
            let last = state.step == stop;
            let scores = match (eval, opts.eval_every) {
                (Some(set), Some(e)) if last || (e > 0 && state.step % e == 0) => {
                    progress.note("decoding the held-out set");
                    Some(evaluate(model, set)?.0)
                }
                _ => None,
            };
            let log = StepLog {
                step: state.step,
                total_steps: total,
                epoch,
                loss,
                lr: opts.lr * factor,
                vtmod_lr: opts.vtmod_lr * factor,
                grad_norm,
                tokens,
                tokens_per_s: read as f64 / seconds.max(1e-9),
                seconds,
                skipped,
                memory: Memory::now(),
                eval: scores,
            };
            on_step(&log)?;
            progress.set((state.step - begin) as u64);
            progress.note(&format!(
                "loss {:.4} lr {:.2e} {:.0} tok/s",
                log.loss, log.lr, log.tokens_per_s
            ));
            state.log.push(log);
            if last
                || opts
                    .save_every
                    .is_some_and(|e| e > 0 && state.step % e == 0)
            {
                let dest = if last {
                    out.join("final")
                } else {
                    out.join(format!("checkpoint-{}", state.step))
                };
                save(model, &opt, &state, &dest)?;
            }
        }
        progress.finish();
        Ok(state)
    }
}

/// Writes the model with the optimiser state and `trainer_state.json`, for resuming, and the
/// loss curve.
fn save(
    model: &TrainModel,
    opt: &AdamW,
    state: &TrainerState,
    dest: &Path,
) -> Result<(), TrainError> {
    let curve = super::checkpoint::Curve {
        file: "loss.png",
        label: "loss",
        points: state.log.iter().map(|l| (l.step, l.loss)).collect(),
    };
    super::checkpoint::write(model, dest, Some(opt), state, &curve)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_epoch_takes_every_item_once_in_its_own_order() {
        let s = Schedule::new(5, 2, 2, 0.0, None, 7);
        // 3 steps an epoch (the last batch has one item), 6 in all.
        assert_eq!((s.total, s.stop), (6, 6));
        for epoch in 0..2 {
            let mut seen: Vec<usize> = (0..3)
                .flat_map(|k| {
                    let (e, items) = s.batch(epoch * 3 + k);
                    assert_eq!(e, epoch);
                    items
                })
                .collect();
            seen.sort_unstable();
            assert_eq!(seen, [0, 1, 2, 3, 4]);
        }
        assert_ne!(s.batch(0).1, s.batch(3).1, "each epoch is shuffled anew");
        assert!(s.ends_epoch(3) && !s.ends_epoch(4));
        assert_eq!(Schedule::new(5, 2, 2, 0.0, Some(4), 7).stop, 4);
        assert_eq!(Schedule::new(5, 2, 2, 0.0, Some(40), 7).stop, 6);
    }
}

//! VT-GRPO, the paper's stage 2, as the authors' `train/grpo.py` runs it: for every prompt, a
//! group of sampled instructions (the rollouts), their rewards against the trajectory's
//! references, and the objective of [`super::objective`] on the policy, against a frozen
//! reference model.
//!
//! One group's update: each completion is re-tokenised as an answer; the "old" log-probabilities
//! come from a pass of the policy itself before the update (so the ratio is 1 and the clip never
//! binds at the single update), the reference's from the reference model. Each pass runs the
//! vision tower once for the group, whose completions show the same frames. The group's graph
//! is never held at once: each completion's loss is backpropagated on its own. The gate-contrastive
//! term couples the best and the worst completion, but its gradient is linear in their mean
//! log-probabilities with coefficients known from the old values, so each of the two carries
//! its part.
//!
//! The run: an optimiser step covers `batch` prompts; the gate's gradient is scaled by 0.1
//! before clipping (under Adam, whose steps do not depend on the gradient's scale, this only
//! changes the gate's share of the clipped norm); KL early stopping; `current` at the end of
//! every epoch (and every `save_every` steps) with the optimiser's state for resuming, `best`
//! whenever the moving mean reward of the last prompts improves.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use super::TrainError;
use super::data::{Sample, answer_logprobs};
use super::model::{Freeze, TrainModel, is_gate};
use super::objective::{self, Objective};
use super::optim::{Accumulated, AdamW, Group as ParamGroup, Param, cosine_factor, warmup_steps};
use super::reward::{Extras, Reward, Weights};
use super::sft::{
    EvalScores, EvalSet, epoch_order, evaluate, load_moments, memory, state_json, steps_per_epoch,
};
use crate::record::Record;
use crate::route::Move;
use crate::speaker::Style;
use crate::speaker::vlm::{Layout, Prepared, prepare};
use crate::stage::Progress;
use crate::vlm::chunked::{Mode, SCORE_BUDGET};
use crate::vlm::generate::{Sampling, rollouts};
use crate::vlm::vtmod::VtMod;

// ---------------------------------------------------------------------------------------------
// The reference model.

/// The frozen model the KL term measures the policy against.
pub enum Reference {
    /// A frozen copy of the starting checkpoint (the authors': a full copy with its own VTMod).
    Copy(Box<TrainModel>),
    /// The policy itself with its LoRA adapters off and the starting VTMod (a LoRA run: the base
    /// model is the starting checkpoint, and one copy of it serves both).
    Base {
        /// VTMod as it started (the policy's gates train), swapped in for the reference pass.
        vtmod: Option<VtMod>,
    },
}

impl Reference {
    /// The reference's log-probabilities of the answer tokens of `samples`, which show the same
    /// images (no graph).
    pub fn logprobs(
        &mut self,
        policy: &mut TrainModel,
        samples: &[Sample],
    ) -> Result<Vec<Tensor>, TrainError> {
        match self {
            Reference::Copy(model) => group_logprobs(model, samples),
            Reference::Base { vtmod } => {
                let adapters = policy.lora_off();
                std::mem::swap(&mut policy.checkpoint.vtmod, vtmod);
                let out = group_logprobs(policy, samples);
                std::mem::swap(&mut policy.checkpoint.vtmod, vtmod);
                policy.lora_on(adapters);
                out
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The vision tower, once per group.

/// The vision tower's output for the images the completions of a prompt share: the image
/// tokens and the DeepStack taps. The tower (with VTMod) runs once per pass over a group; the
/// policy's pass takes its output as leaf variables, sums their gradients over the completions,
/// and pulls the sum back through the tower once (see [`backward`]).
struct Vision {
    merged: Tensor,
    deepstack: Vec<Tensor>,
}

impl Vision {
    /// `model`'s vision tower, with VTMod, on `sample`'s images (none without images).
    fn of(model: &mut TrainModel, sample: &Sample) -> Result<Option<Vision>, TrainError> {
        let ckpt = &mut model.checkpoint;
        ckpt.model.set_mode(Mode::Train {
            budget: SCORE_BUDGET,
        });
        let grids: Vec<_> = sample.images.iter().map(|i| i.grid).collect();
        let merge = ckpt.model.config().vision_config.spatial_merge_size;
        let out = match &ckpt.vtmod {
            Some(vt) if !sample.masks.is_empty() => {
                let f = vt.features(&sample.masks, &grids, merge)?;
                ckpt.model.encode_images(&sample.images, &mut vt.hook(&f))?
            }
            _ => ckpt
                .model
                .encode_images(&sample.images, &mut |_, x| Ok(x))?,
        };
        Ok(out.map(|v| Vision {
            merged: v.merged,
            deepstack: v.deepstack,
        }))
    }

    /// The same values without their graph.
    fn detached(&self) -> Vision {
        Vision {
            merged: self.merged.detach(),
            deepstack: self.deepstack.iter().map(Tensor::detach).collect(),
        }
    }

    /// Copies of the tensors as variables, the leaves of the completions' graphs.
    fn leaves(&self) -> Result<Vec<Var>, TrainError> {
        std::iter::once(&self.merged)
            .chain(&self.deepstack)
            .map(|t| Ok(Var::from_tensor(&t.detach())?))
            .collect()
    }

    /// The output whose tensors are `leaves` (as [`Vision::leaves`] orders them).
    fn from_leaves(leaves: &[Var]) -> Vision {
        Vision {
            merged: leaves[0].as_tensor().clone(),
            deepstack: leaves[1..].iter().map(|v| v.as_tensor().clone()).collect(),
        }
    }
}

/// The log-probabilities of `sample`'s answer tokens under `model`, given the vision tower's
/// output for its images.
fn logprobs_with(
    model: &mut TrainModel,
    sample: &Sample,
    vision: Option<&Vision>,
) -> Result<Tensor, TrainError> {
    let m = &mut model.checkpoint.model;
    m.set_mode(Mode::Train {
        budget: SCORE_BUDGET,
    });
    let grids: Vec<_> = sample.images.iter().map(|i| i.grid).collect();
    let taps = vision.map(|v| (&v.merged, v.deepstack.as_slice()));
    let hidden = m.hidden_states_with(&sample.ids, &grids, taps)?;
    answer_logprobs(&m.text, &hidden, sample)
}

/// The log-probabilities of the answers of `samples` (one prompt's completions) under `model`,
/// without graph, from one pass of the vision tower.
fn group_logprobs(model: &mut TrainModel, samples: &[Sample]) -> Result<Vec<Tensor>, TrainError> {
    let Some(first) = samples.first() else {
        return Ok(Vec::new());
    };
    let vision = Vision::of(model, first)?.map(|v| v.detached());
    samples
        .iter()
        .map(|s| Ok(logprobs_with(model, s, vision.as_ref())?.detach()))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// One group's update.

/// What one group's update did, for the log.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupLoss {
    /// The objective: the group's mean completion loss plus α times the gate-contrastive term.
    pub loss: f64,
    /// The mean over completions of the mean token log-ratio to the reference, lp − lp_ref.
    pub kl: f64,
    /// The share of tokens whose ratio was clipped (none at a single update, where it is 1).
    pub clipped: f64,
    /// Whether the gradient was added (the loss was finite and at most 10 in size).
    pub applied: bool,
}

/// The samples of `prompt` answered with each of `texts`.
pub fn answered(
    model: &TrainModel,
    prompt: &Prepared,
    texts: &[String],
) -> Result<Vec<Sample>, TrainError> {
    texts
        .iter()
        .enumerate()
        .map(|(i, text)| {
            let mut ids = prompt.ids.clone();
            ids.extend(model.checkpoint.tokenizer.answer(text)?);
            Ok(Sample {
                id: format!("completion {i}"),
                ids,
                prompt_len: prompt.ids.len(),
                images: prompt.images.clone(),
                masks: prompt.masks.clone(),
            })
        })
        .collect()
}

/// Values of a (T,) tensor.
fn values(t: &Tensor) -> Result<Vec<f64>, TrainError> {
    Ok(t.to_dtype(DType::F64)?.to_vec1()?)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The completions of one prompt, as samples, and their rewards.
#[derive(Clone, Copy)]
pub struct Group<'a> {
    /// The prompt answered with each completion (see [`answered`]).
    pub samples: &'a [Sample],
    /// Their rewards.
    pub rewards: &'a [f64],
}

/// Adds to `acc` the gradient of VT-GRPO's objective for `group`, divided by `divisor` (the
/// prompts of an optimiser step); nothing is added when the loss is not usable.
pub fn backward(
    policy: &mut TrainModel,
    reference: &mut Reference,
    group: Group,
    o: &Objective,
    divisor: f64,
    params: &[Param],
    acc: &mut Accumulated,
) -> Result<GroupLoss, TrainError> {
    let Group { samples, rewards } = group;
    let g = samples.len();
    let advantages = objective::advantages(rewards);
    let old = group_logprobs(policy, samples)?;
    let refs = reference.logprobs(policy, samples)?;
    // The loss's value, with lp = old (the ratio is 1): known before any backward pass.
    let mut total = 0.0;
    let mut kl = 0.0;
    for ((old, r), a) in old.iter().zip(&refs).zip(&advantages) {
        let loss = objective::completion_loss(old, old, r, *a, o)?;
        total += loss.to_dtype(DType::F64)?.to_scalar::<f64>()? / g as f64;
        kl += mean(&values(&(old - r)?)?) / g as f64;
    }
    let means: Vec<f64> = old
        .iter()
        .map(|t| values(t).map(|v| mean(&v)))
        .collect::<Result<_, _>>()?;
    let mut coefficient = vec![0.0; g];
    if let Some((best, worst)) = objective::best_and_worst(rewards)
        && o.alpha != 0.0
    {
        let margin = (means[best] - means[worst]) / o.tau;
        let sigmoid = 1.0 / (1.0 + (-margin).exp());
        total += o.alpha * -(sigmoid + 1e-8).ln();
        // d/dm_best of −ln σ((m_best − m_worst)/τ) (the 1e-8 aside), and its opposite.
        coefficient[best] = -o.alpha * (1.0 - sigmoid) / o.tau;
        coefficient[worst] = o.alpha * (1.0 - sigmoid) / o.tau;
    }
    let mut clipped = 0.0;
    let applied = objective::usable(total);
    if applied && let Some(first) = samples.first() {
        let vision = Vision::of(policy, first)?;
        let leaves = vision.as_ref().map(Vision::leaves).transpose()?;
        let shown = leaves.as_deref().map(Vision::from_leaves);
        let mut pulled: Vec<Option<Tensor>> = vec![None; leaves.as_ref().map_or(0, Vec::len)];
        for (i, s) in samples.iter().enumerate() {
            let lp = logprobs_with(policy, s, shown.as_ref())?;
            clipped += objective::clipped_share(&lp, &old[i], o.clip)? / g as f64;
            let mut loss =
                (objective::completion_loss(&lp, &old[i], &refs[i], advantages[i], o)? / g as f64)?;
            if coefficient[i] != 0.0 {
                loss = (loss + (lp.mean_all()? * coefficient[i])?)?;
            }
            let grads = (loss / divisor)?.backward()?;
            acc.add(params, &grads)?;
            for (sum, leaf) in pulled.iter_mut().zip(leaves.iter().flatten()) {
                if let Some(grad) = grads.get(leaf.as_tensor()) {
                    *sum = Some(match sum.take() {
                        Some(s) => (s + grad)?,
                        None => grad.detach(),
                    });
                }
            }
        }
        // The completions' summed gradient, pulled back through the tower once (when anything
        // in it trains: VTMod's gates in VT-GRPO).
        if let Some(v) = vision.filter(|v| v.merged.track_op()) {
            let mut total: Option<Tensor> = None;
            for (t, grad) in std::iter::once(&v.merged).chain(&v.deepstack).zip(&pulled) {
                if let Some(grad) = grad {
                    let term = (t * grad)?.sum_all()?;
                    total = Some(match total {
                        Some(x) => (x + term)?,
                        None => term,
                    });
                }
            }
            if let Some(total) = total {
                acc.add(params, &total.backward()?)?;
            }
        }
    }
    Ok(GroupLoss {
        loss: total,
        kl,
        clipped,
        applied,
    })
}

// ---------------------------------------------------------------------------------------------
// Prompts and rollouts.

/// One prompt of the data: a record's inputs, its trajectory's references and route, and the
/// temperature its rollouts are sampled at.
pub struct Prompt {
    /// The record's id.
    pub id: String,
    /// What the model is shown.
    pub inputs: Prepared,
    /// The references the completions are scored against.
    pub references: Vec<String>,
    /// The record's route (for the faithfulness term).
    pub route: Vec<Move>,
    /// The rollouts' sampling temperature.
    pub temperature: f64,
}

/// The authors' sampling temperature for a style: 0.5 for R2R-style instructions, 1.0 for the
/// longer RxR-style ones.
pub fn temperature_for(style: Style) -> f64 {
    match style {
        Style::R2r => 0.5,
        Style::Rxr => 1.0,
    }
}

/// The trajectory a record follows: its dataset and trajectory id, or the record alone.
fn trajectory(record: &Record) -> String {
    match &record.source {
        Some(s) if s.trajectory_id.is_some() => format!(
            "{:?}/{}",
            s.kind,
            s.trajectory_id
                .as_ref()
                .map(|t| t.to_string())
                .unwrap_or_default()
        ),
        _ => format!("record/{}", record.id),
    }
}

/// Lists of texts.
pub type Texts = Vec<Vec<String>>;

/// The references of each record, and the corpus for CIDEr-D's document frequencies (one list
/// per trajectory). A record's own texts are its `references`, else its `instruction`; the
/// references of a record are the texts of every record on its trajectory (same dataset and
/// trajectory id; a record without one is a trajectory alone), in order, without repeats, as the
/// authors gather every episode's instruction of a trajectory.
pub fn trajectory_references(records: &[Record]) -> Result<(Texts, Texts), TrainError> {
    let mut order: Vec<String> = Vec::new();
    let mut texts: HashMap<String, Vec<String>> = HashMap::new();
    for r in records {
        let own: Vec<String> = match (r.references.is_empty(), &r.instruction) {
            (false, _) => r.references.clone(),
            (true, Some(i)) if !i.trim().is_empty() => vec![i.clone()],
            _ => {
                return Err(TrainError::Data(format!(
                    "{}: has no references or instruction to score rollouts against",
                    r.id
                )));
            }
        };
        let key = trajectory(r);
        let list = texts.entry(key.clone()).or_insert_with(|| {
            order.push(key);
            Vec::new()
        });
        for t in own {
            if !list.contains(&t) {
                list.push(t);
            }
        }
    }
    let per_record = records
        .iter()
        .map(|r| texts[&trajectory(r)].clone())
        .collect();
    let corpus = order.iter().map(|k| texts[k].clone()).collect();
    Ok((per_record, corpus))
}

/// The prompts of `records` (with keyframes from `vti render`) for `model`, under the prompt
/// text of each record's style, with `references` (one list per record), sampled at
/// `temperature` or at their style's.
pub fn prompts(
    model: &TrainModel,
    records: &[Record],
    references: Vec<Vec<String>>,
    layout: Layout,
    prompt: &dyn Fn(Style) -> String,
    work: &Path,
    temperature: Option<f64>,
) -> Result<Vec<Prompt>, TrainError> {
    records
        .iter()
        .zip(references)
        .map(|(r, references)| {
            let style = Style::for_record(r);
            let inputs = prepare(&model.checkpoint, r, &prompt(style), layout, work)
                .map_err(|e| TrainError::Data(e.to_string()))?;
            Ok(Prompt {
                id: r.id.clone(),
                inputs,
                references,
                route: r.route().unwrap_or_default(),
                temperature: temperature.unwrap_or(temperature_for(style)),
            })
        })
        .collect()
}

/// `group` sampled instructions for `inputs` (the prompt read once, the group decoded together),
/// with the number of tokens each took; an empty one becomes ".", as the authors make it.
pub fn rollout(
    model: &mut TrainModel,
    inputs: &Prepared,
    sampling: &Sampling,
    group: usize,
) -> Result<Vec<(String, usize)>, TrainError> {
    let ckpt = &mut model.checkpoint;
    ckpt.model.set_mode(Mode::Generate);
    let stop = ckpt.tokenizer.stop.clone();
    let merge = ckpt.model.config().vision_config.spatial_merge_size;
    let (ids, images) = (&inputs.ids, &inputs.images);
    let out = match &ckpt.vtmod {
        Some(vt) if !inputs.masks.is_empty() => {
            let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
            let f = vt.features(&inputs.masks, &grids, merge)?.detach();
            let hook = &mut vt.hook(&f);
            rollouts(&mut ckpt.model, ids, images, hook, sampling, &stop, group)
        }
        _ => rollouts(
            &mut ckpt.model,
            ids,
            images,
            &mut |_, x| Ok(x),
            sampling,
            &stop,
            group,
        ),
    };
    ckpt.model.text.clear_cache();
    out?.into_iter()
        .map(|g| {
            let text = ckpt.tokenizer.decode(&g.tokens)?;
            let text = if text.trim().is_empty() {
                ".".to_string()
            } else {
                text
            };
            Ok((text, g.tokens.len()))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The run.

/// The recipe (the authors' `run_grpo.sh` by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrpoOptions {
    /// Passes over the prompts (1).
    pub epochs: usize,
    /// Prompts per optimiser step (8: the authors' 8 GPUs, one prompt each).
    pub batch: usize,
    /// Completions per prompt, G (8).
    pub group: usize,
    /// Peak learning rate (1e-6), of the decoder and the gates alike.
    pub lr: f64,
    /// Decoupled weight decay (0.01), except for biases and norms.
    pub weight_decay: f64,
    /// Share of the steps spent warming up (0.05).
    pub warmup_ratio: f64,
    /// Gradients are clipped to this global norm (1.0; 0 for none).
    pub max_grad_norm: f64,
    /// The objective (clip, β, α, τ).
    pub objective: Objective,
    /// The gates' gradient is multiplied by this (0.1).
    pub gate_grad_scale: f64,
    /// The rollouts' temperature; by default each record's style's ([`temperature_for`]).
    pub temperature: Option<f64>,
    /// Nucleus sampling (0.9).
    pub top_p: f64,
    /// The most tokens of a completion (150).
    pub max_new_tokens: usize,
    /// The reward's metric weights.
    pub weights: Weights,
    /// The reward's extra terms.
    pub extras: Extras,
    /// Seeds the prompt order and the rollouts.
    pub seed: u64,
    /// KL early stop: the step's mean log-ratio to the reference beyond this either way (0.8) ...
    pub kl_limit: f64,
    /// ... for this many steps in a row (3).
    pub kl_patience: usize,
    /// `best` follows the moving mean reward of this many last prompts (100).
    pub best_window: usize,
    /// `current` also every this many steps (it is always written at the end of an epoch).
    pub save_every: Option<usize>,
    /// Stop after this many steps (the schedule still spans the whole run).
    pub stop_after: Option<usize>,
    /// Greedy-decode the held-out set every this many steps (and before and at the end).
    pub eval_every: Option<usize>,
    /// The parts that do not train.
    pub freeze: Freeze,
}

impl Default for GrpoOptions {
    fn default() -> Self {
        GrpoOptions {
            epochs: 1,
            batch: 8,
            group: 8,
            lr: 1e-6,
            weight_decay: 0.01,
            warmup_ratio: 0.05,
            max_grad_norm: 1.0,
            objective: Objective::reference(),
            gate_grad_scale: 0.1,
            temperature: None,
            top_p: 0.9,
            max_new_tokens: 150,
            weights: Weights::default(),
            extras: Extras::default(),
            seed: 42,
            kl_limit: 0.8,
            kl_patience: 3,
            best_window: 100,
            save_every: None,
            stop_after: None,
            eval_every: None,
            freeze: grpo_freeze(false),
        }
    }
}

/// What VT-GRPO trains: the gates and the decoder (or, with `lora`, the decoder's adapters);
/// the vision tower, VTMod's encoder and the modulators' projection and LayerNorm are frozen.
pub fn grpo_freeze(lora: bool) -> Freeze {
    Freeze {
        vit: true,
        llm: lora,
        vtmod: false,
        vtmod_but_gates: true,
    }
}

/// A mean and a (population) standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

impl Stat {
    fn of(v: &[f64]) -> Stat {
        let mean = mean(v);
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len().max(1) as f64;
        Stat {
            mean,
            std: var.sqrt(),
        }
    }
}

/// One optimiser step, as logged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrpoStepLog {
    /// 1-based.
    pub step: usize,
    /// Of `total_steps`.
    pub total_steps: usize,
    /// 0-based.
    pub epoch: usize,
    /// Prompts in the step.
    pub prompts: usize,
    /// The completions' reward.
    pub reward: Stat,
    /// Each metric of the reward (`bleu1`, `bleu4`, `meteor`, `rouge_l`, `cider`, and `extra`
    /// when extra terms are on).
    pub metrics: BTreeMap<String, Stat>,
    /// The mean group reward of the last `best_window` prompts.
    pub moving_reward: f64,
    /// The objective, mean over the step's groups.
    pub loss: f64,
    /// The mean log-ratio to the reference, lp − lp_ref (the early stop's measure).
    pub kl: f64,
    /// The share of tokens whose ratio was clipped.
    pub clipped: f64,
    /// Groups whose rewards did not spread (no advantage).
    pub flat: usize,
    /// Groups left out because their loss was not finite or larger than 10.
    pub skipped: usize,
    /// Global gradient norm before clipping (the gates' part scaled).
    pub grad_norm: f64,
    /// The L2 norm of the gates, after the step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_norm: Option<f64>,
    /// The learning rate at this step.
    pub lr: f64,
    /// Mean tokens of a completion.
    pub completion_tokens: f64,
    /// Completion tokens sampled per second of rollout.
    pub tokens_per_s: f64,
    /// Seconds of rollouts in the step.
    pub rollout_s: f64,
    /// Seconds of the step.
    pub seconds: f64,
    /// Resident memory of the process, bytes (Linux).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_bytes: Option<u64>,
    /// The most resident memory the process has had so far, bytes (Linux).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_rss_bytes: Option<u64>,
    /// The held-out set's scores, on the steps it was decoded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval: Option<EvalScores>,
}

/// Where a run stands: `trainer_state.json` of `current` and `best`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GrpoState {
    /// Optimiser steps done.
    pub step: usize,
    /// Of the whole run.
    pub total_steps: usize,
    /// Prompts in the data.
    pub prompts: usize,
    /// The recipe.
    pub options: GrpoOptions,
    /// The reference model's folder (a full copy's; a LoRA run's reference is its base).
    #[serde(default)]
    pub reference: Option<PathBuf>,
    /// The weights' dtype (`f32`, `bf16`): a resumed run keeps it.
    #[serde(default)]
    pub dtype: Option<String>,
    /// The group-mean rewards of the last `best_window` prompts.
    pub recent: Vec<f64>,
    /// The best moving mean so far (what `best` holds).
    pub best: Option<f64>,
    /// Steps in a row whose KL measure was beyond the limit.
    pub kl_streak: usize,
    /// Why the run stopped before its end, if it did.
    pub stopped: Option<String>,
    /// The held-out scores of the starting model.
    pub before: Option<EvalScores>,
    /// The gates' norm before the first step.
    #[serde(default)]
    pub gate_norm_before: Option<f64>,
    /// Every step's log so far.
    pub log: Vec<GrpoStepLog>,
}

impl GrpoState {
    /// A new run over `prompts` prompts.
    pub fn new(prompts: usize, options: GrpoOptions) -> GrpoState {
        GrpoState {
            step: 0,
            total_steps: steps_per_epoch(prompts, options.batch) * options.epochs,
            prompts,
            options,
            reference: None,
            dtype: None,
            recent: Vec::new(),
            best: None,
            kl_streak: 0,
            stopped: None,
            before: None,
            gate_norm_before: None,
            log: Vec::new(),
        }
    }
}

/// The optimiser of a run: one learning rate for every trained part, f32 master weights and
/// moments for parameters of lower precision (VT-GRPO's learning rate of 1e-6 is below bf16's
/// resolution for most weights).
pub fn optimiser(model: &TrainModel, opts: &GrpoOptions) -> Result<AdamW, TrainError> {
    let params = model.trainable();
    if params.is_empty() {
        return Err(TrainError::Options(
            "nothing to train: every part is frozen".into(),
        ));
    }
    let group = ParamGroup {
        lr: opts.lr,
        weight_decay: opts.weight_decay,
    };
    Ok(AdamW::mixed(params, vec![group, group])?)
}

/// The held-out set with the route of each prompt (for the reward's extra terms).
pub struct HeldOut {
    /// The prompts and references.
    pub set: EvalSet,
    /// Each prompt's route.
    pub routes: Vec<Vec<Move>>,
}

/// The held-out scores of `model`, with the mean reward of its greedy instructions.
pub fn evaluate_reward(
    model: &mut TrainModel,
    held: &HeldOut,
    reward: &Reward,
) -> Result<EvalScores, TrainError> {
    let (mut scores, texts) = evaluate(model, &held.set)?;
    let rewards: Vec<f64> = texts
        .iter()
        .zip(&held.set.references)
        .zip(&held.routes)
        .map(|((t, refs), route)| reward.rewards(std::slice::from_ref(t), refs, route)[0])
        .collect();
    scores.reward = Some(mean(&rewards));
    Ok(scores)
}

/// The rollouts' seed of the prompt at `index` of the data in `epoch`.
fn rollout_seed(seed: u64, epoch: usize, index: usize) -> u64 {
    let mut rng = crate::rng::Rng::new(seed ^ ((epoch as u64) << 32 | index as u64));
    rng.next_u64()
}

/// The L2 norm of the gates among `params`, if any trains.
fn gate_norm(params: &[Param]) -> Result<Option<f64>, TrainError> {
    let mut total = None;
    for p in params.iter().filter(|p| is_gate(&p.name)) {
        let sq = p
            .var
            .as_tensor()
            .to_dtype(DType::F32)?
            .sqr()?
            .sum_all()?
            .to_dtype(DType::F64)?
            .to_scalar::<f64>()?;
        total = Some(total.unwrap_or(0.0) + sq);
    }
    Ok(total.map(f64::sqrt))
}

/// A run of VT-GRPO writing `current/`, `best/` and nothing else under `out`.
pub struct Run<'a> {
    /// The policy.
    pub policy: &'a mut TrainModel,
    /// The reference.
    pub reference: &'a mut Reference,
    /// The prompts.
    pub prompts: &'a [Prompt],
    /// The reward.
    pub reward: &'a Reward,
    /// Where checkpoints go.
    pub out: PathBuf,
    /// The held-out set, when there is one.
    pub eval: Option<&'a HeldOut>,
}

impl Run<'_> {
    /// Trains from step `state.step` (0 for a new run, with fresh optimiser `opt`), calling
    /// `on_step` after every step; returns the final state.
    pub fn train(
        self,
        mut opt: AdamW,
        mut state: GrpoState,
        progress: &dyn Progress,
        on_step: &mut dyn FnMut(&GrpoStepLog) -> Result<(), TrainError>,
    ) -> Result<GrpoState, TrainError> {
        let Run {
            policy,
            reference,
            prompts,
            reward,
            out,
            eval,
        } = self;
        let o = state.options.clone();
        let n = prompts.len();
        if n == 0 {
            return Err(TrainError::Data("there are no prompts to train on".into()));
        }
        if o.group < 2 {
            return Err(TrainError::Options(
                "a group needs at least 2 completions".into(),
            ));
        }
        let spe = steps_per_epoch(n, o.batch);
        let total = spe * o.epochs;
        let warmup = warmup_steps(total, o.warmup_ratio);
        let stop = o.stop_after.unwrap_or(total).min(total);
        let window = o.best_window.clamp(1, n);
        let mut recent: VecDeque<f64> = state.recent.iter().copied().collect();
        let begin = state.step;
        if begin == 0 {
            state.gate_norm_before = gate_norm(&opt.params)?;
        }
        if let (Some(held), 0, Some(_)) = (eval, begin, o.eval_every) {
            progress.note("decoding the held-out set with the starting model");
            state.before = Some(evaluate_reward(policy, held, reward)?);
        }
        state.stopped = None;
        state.kl_streak = state.kl_streak.min(o.kl_patience.saturating_sub(1));
        progress.start("VT-GRPO", stop.saturating_sub(begin) as u64);
        while state.step < stop {
            let started = Instant::now();
            let (epoch, k) = (state.step / spe, state.step % spe);
            let order = epoch_order(n, o.seed, epoch);
            let batch = &order[k * o.batch..((k + 1) * o.batch).min(n)];
            let mut acc = Accumulated::new(opt.params.len());
            let mut all_rewards = Vec::new();
            let mut metrics: BTreeMap<String, Vec<f64>> = BTreeMap::new();
            let (mut loss, mut kl, mut clipped) = (0.0, 0.0, 0.0);
            let (mut flat, mut skipped, mut tokens, mut rollout_s) = (0, 0, 0, 0.0);
            for &i in batch {
                let p = &prompts[i];
                let sampling = Sampling {
                    temperature: p.temperature,
                    top_p: o.top_p,
                    seed: rollout_seed(o.seed, epoch, i),
                    max_new_tokens: o.max_new_tokens,
                    min_new_tokens: 0,
                };
                let t0 = Instant::now();
                let out = rollout(policy, &p.inputs, &sampling, o.group)?;
                rollout_s += t0.elapsed().as_secs_f64();
                let texts: Vec<String> = out.iter().map(|(t, _)| t.clone()).collect();
                tokens += out.iter().map(|(_, n)| n).sum::<usize>();
                let scores = reward.scores(&texts, &p.references);
                let rewards = reward.rewards(&texts, &p.references, &p.route);
                for (s, t) in scores.iter().zip(&texts) {
                    for (name, v) in [
                        ("bleu1", s.bleu1),
                        ("bleu4", s.bleu4),
                        ("meteor", s.meteor),
                        ("rouge_l", s.rouge_l),
                        ("cider", s.cider),
                    ] {
                        metrics.entry(name.into()).or_default().push(v);
                    }
                    if o.extras.any() {
                        metrics
                            .entry("extra".into())
                            .or_default()
                            .push(reward.extra(t, &p.route));
                    }
                }
                if objective::advantages(&rewards).iter().all(|&a| a == 0.0) {
                    flat += 1;
                }
                let samples = answered(policy, &p.inputs, &texts)?;
                let group = Group {
                    samples: &samples,
                    rewards: &rewards,
                };
                let g = backward(
                    policy,
                    reference,
                    group,
                    &o.objective,
                    batch.len() as f64,
                    &opt.params,
                    &mut acc,
                )?;
                if !g.applied {
                    skipped += 1;
                }
                let share = 1.0 / batch.len() as f64;
                loss += g.loss * share;
                kl += g.kl * share;
                clipped += g.clipped * share;
                recent.push_back(mean(&rewards));
                while recent.len() > window {
                    recent.pop_front();
                }
                all_rewards.extend(rewards);
            }
            acc.scale(&opt.params, |p| is_gate(&p.name), o.gate_grad_scale)?;
            let grad_norm = acc.clip(o.max_grad_norm)?;
            let factor = cosine_factor(state.step, total, warmup);
            opt.step(&acc.grads, factor)?;
            state.step += 1;
            state.kl_streak = if kl.abs() > o.kl_limit {
                state.kl_streak + 1
            } else {
                0
            };
            let kl_stop = state.kl_streak >= o.kl_patience;
            let last = state.step == stop || kl_stop;
            let scores = match (eval, o.eval_every) {
                (Some(held), Some(e)) if last || (e > 0 && state.step % e == 0) => {
                    progress.note("decoding the held-out set");
                    Some(evaluate_reward(policy, held, reward)?)
                }
                _ => None,
            };
            let moving = mean(recent.make_contiguous());
            let seconds = started.elapsed().as_secs_f64();
            let log = GrpoStepLog {
                step: state.step,
                total_steps: total,
                epoch,
                prompts: batch.len(),
                reward: Stat::of(&all_rewards),
                metrics: metrics
                    .iter()
                    .map(|(k, v)| (k.clone(), Stat::of(v)))
                    .collect(),
                moving_reward: moving,
                loss,
                kl,
                clipped,
                flat,
                skipped,
                grad_norm,
                gate_norm: gate_norm(&opt.params)?,
                lr: o.lr * factor,
                completion_tokens: tokens as f64 / all_rewards.len().max(1) as f64,
                tokens_per_s: tokens as f64 / rollout_s.max(1e-9),
                rollout_s,
                seconds,
                rss_bytes: memory("VmRSS:"),
                peak_rss_bytes: memory("VmHWM:"),
                eval: scores,
            };
            on_step(&log)?;
            progress.set((state.step - begin) as u64);
            progress.note(&format!(
                "reward {:.4} (moving {:.4}) kl {:+.4} {:.0} tok/s",
                log.reward.mean, moving, log.kl, log.tokens_per_s
            ));
            state.log.push(log);
            state.recent = recent.iter().copied().collect();
            if kl_stop {
                state.stopped = Some(format!(
                    "the mean log-ratio to the reference was beyond ±{} in each of the last {} steps",
                    o.kl_limit, o.kl_patience
                ));
            }
            if recent.len() >= window && state.best.is_none_or(|b| moving > b) {
                state.best = Some(moving);
                save(policy, None, &state, &out.join("best"))?;
            }
            let epoch_end = state.step % spe == 0;
            let due = o.save_every.is_some_and(|e| e > 0 && state.step % e == 0);
            if epoch_end || last || due {
                save(policy, Some(&opt), &state, &out.join("current"))?;
            }
            if kl_stop {
                break;
            }
        }
        progress.finish();
        Ok(state)
    }
}

/// Writes the policy to `dest` with `trainer_state.json` and the reward curve, and the
/// optimiser's state when given (for resuming).
fn save(
    model: &TrainModel,
    opt: Option<&AdamW>,
    state: &GrpoState,
    dest: &Path,
) -> Result<(), TrainError> {
    let json = state_json(state, dest)?;
    let moments = opt.map(AdamW::state).unwrap_or_default();
    model.save(dest, moments, vec![("trainer_state.json".into(), json)])?;
    let curve: Vec<(usize, f64)> = state.log.iter().map(|l| (l.step, l.reward.mean)).collect();
    super::curve::write(&dest.join("reward.png"), &curve, "reward").map_err(|e| TrainError::Io {
        path: dest.join("reward.png"),
        message: e.to_string(),
    })
}

/// The state and optimiser moments of the run whose `current` checkpoint is `dir`, for `opt`
/// (built for the same model).
pub fn resume(dir: &Path, opt: &mut AdamW) -> Result<GrpoState, TrainError> {
    let path = dir.join("trainer_state.json");
    let bad = |message: String| TrainError::Io {
        path: path.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path).map_err(|e| bad(format!("cannot resume: {e}")))?;
    let state: GrpoState = serde_json::from_str(&text)
        .map_err(|e| bad(format!("not a checkpoint of vti train grpo: {e}")))?;
    let moments = dir.join("training_state/optimizer.safetensors");
    if !moments.is_file() {
        return Err(TrainError::Io {
            path: dir.to_path_buf(),
            message: "has no optimiser state (a best/ checkpoint?): resume from current/".into(),
        });
    }
    load_moments(dir, opt, state.step)?;
    Ok(state)
}

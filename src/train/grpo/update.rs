//! One group's update: each completion is re-tokenised as an answer; the "old"
//! log-probabilities come from a pass of the policy itself before the update (so the ratio is 1
//! and the clip never binds at the single update), the reference's from the reference model.
//! Each pass runs the vision tower once for the group, whose completions show the same frames.
//! The group's graph is never held at once: each completion's loss is backpropagated on its
//! own. The gate-contrastive term couples the best and the worst completion, but its gradient
//! is linear in their mean log-probabilities with coefficients known from the old values, so
//! each of the two carries its part.

use candle_core::{DType, Tensor, Var};

use super::mean;
use crate::model_inputs::Prepared;
use crate::train::TrainError;
use crate::train::data::{Sample, answer_logprobs};
use crate::train::model::TrainModel;
use crate::train::objective::{self, Objective};
use crate::train::optim::{Accumulated, Param};
use crate::vlm::chunked::{Mode, SCORE_BUDGET};
use crate::vlm::vtmod::VtMod;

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

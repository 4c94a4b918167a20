//! One VT-GRPO update on a group of completions of a prompt: their log-probabilities under the
//! policy and the frozen reference, and the objective's gradient (see [`super::objective`]).
//!
//! As in the authors' trainer, each completion is re-tokenised as an answer, the "old"
//! log-probabilities come from a pass of the policy itself before the update (so the ratio is 1
//! and the clip never binds at the single update), and the reference's from the reference
//! model. The group's graph is never held at once: each completion's loss is backpropagated on
//! its own. The gate-contrastive term couples the best and the worst completion, but its
//! gradient is linear in their mean log-probabilities with coefficients known from the old
//! values, so each of the two carries its part.

use candle_core::{DType, Tensor};

use super::TrainError;
use super::data::Sample;
use super::model::TrainModel;
use super::objective::{self, Objective};
use super::optim::{Accumulated, Param};
use super::sft::sample_logprobs;
use crate::speaker::vlm::Prepared;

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
    reference: &mut TrainModel,
    group: Group,
    o: &Objective,
    divisor: f64,
    params: &[Param],
    acc: &mut Accumulated,
) -> Result<GroupLoss, TrainError> {
    let Group { samples, rewards } = group;
    let g = samples.len();
    let advantages = objective::advantages(rewards);
    let mut old = Vec::with_capacity(g);
    let mut refs = Vec::with_capacity(g);
    for s in samples {
        old.push(sample_logprobs(policy, s)?.detach());
        refs.push(sample_logprobs(reference, s)?.detach());
    }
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
    if applied {
        for (i, s) in samples.iter().enumerate() {
            let lp = sample_logprobs(policy, s)?;
            clipped += objective::clipped_share(&lp, &old[i], o.clip)? / g as f64;
            let mut loss =
                (objective::completion_loss(&lp, &old[i], &refs[i], advantages[i], o)? / g as f64)?;
            if coefficient[i] != 0.0 {
                loss = (loss + (lp.mean_all()? * coefficient[i])?)?;
            }
            acc.add(params, &(loss / divisor)?.backward()?)?;
        }
    }
    Ok(GroupLoss {
        loss: total,
        kl,
        clipped,
        applied,
    })
}

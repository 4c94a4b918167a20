//! VT-GRPO's recipe (the authors' `run_grpo.sh` by default) and its optimiser, what one step
//! logs, and where a run stands (`trainer_state.json` of `current` and `best`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::mean;
use crate::train::TrainError;
use crate::train::model::{Freeze, TrainModel};
use crate::train::objective::Objective;
use crate::train::optim::{AdamW, Group as ParamGroup};
use crate::train::reward::{Extras, Weights};
use crate::train::sft::{EvalScores, Memory, steps_per_epoch};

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
    /// The rollouts' temperature; by default each record's style's ([`super::temperature_for`]).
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
    /// The mean and spread of `v`.
    pub fn of(v: &[f64]) -> Stat {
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
    /// The process's memory after the step.
    #[serde(flatten)]
    pub memory: Memory,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_run_spans_every_epoch_and_trains_the_gates_and_the_decoder() {
        let options = GrpoOptions {
            batch: 4,
            epochs: 3,
            ..GrpoOptions::default()
        };
        let s = GrpoState::new(10, options);
        // 10 prompts in batches of 4: 3 steps an epoch.
        assert_eq!((s.step, s.total_steps, s.prompts), (0, 9, 10));
        let full = grpo_freeze(false);
        assert!(full.vit && !full.llm && full.vtmod_but_gates && !full.vtmod);
        assert!(
            grpo_freeze(true).llm,
            "LoRA trains adapters on a frozen decoder"
        );
    }

    #[test]
    fn stats_are_the_mean_and_the_population_spread() {
        let s = Stat::of(&[1.0, 3.0]);
        assert_eq!((s.mean, s.std), (2.0, 1.0));
        assert_eq!(Stat::of(&[]), Stat::default());
    }

    #[test]
    fn a_state_reads_back_as_written() {
        let mut s = GrpoState::new(3, GrpoOptions::default());
        s.recent = vec![0.5, 0.25];
        s.best = Some(0.375);
        let back: GrpoState = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }
}

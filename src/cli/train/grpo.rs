//! `vti train grpo`: VT-GRPO on records with keyframes and references.

use std::path::PathBuf;

use super::RunArgs;
use crate::cli::{Bars, Globals};
use crate::preset::Preset;
use crate::train::grpo::{GrpoOptions, grpo_freeze};
use crate::train::objective::Objective;
use crate::train::reward::{Extras, LengthWindow, Weights};
use crate::train::run::GrpoJob;

pub(super) const HELP: &str = "\
VT-GRPO, the paper's stage 2, as the authors run it, on one machine and without Java.

For every prompt (a record with keyframes from vti render, and references), --group instructions
are sampled (temperature 0.5 for R2R-style records and 1.0 for RxR-style ones unless
--temperature, top-p 0.9, at most --max-new-tokens), the prompt's vision tower and prefill run
once for the group. Each is rewarded with BLEU-1, BLEU-4, METEOR, ROUGE-L and CIDEr-D against the
references of its trajectory (every record with the same dataset and trajectory id), computed as
vti eval computes them per item, CIDEr-D's document frequencies from the data (one document per
trajectory). The objective: mean-centred advantages clamped to ±3 (none for a group whose rewards
do not spread), PPO's clipped ratio, a k3 KL term to the frozen reference model (β), and the
gate-contrastive term on the best and the worst completion (α: 0.01 with --preset reference,
0.05 with --preset paper). The vision tower, VTMod's encoder and its modulators' projection and
LayerNorm are frozen; the gates (their gradient scaled by --gate-grad-scale) and the decoder
train, or LoRA adapters on the decoder with --lora-rank (the reference is then the starting model
with the adapters off, so one copy of the weights serves both: what the 8B needs on one GPU).
Parameters in bf16 are updated through f32 master copies, as a step of 1e-6 is below bf16's
resolution.

OUT/current is written at the end of every epoch (and every --save-every steps) with the
optimiser's state for --resume; OUT/best whenever the mean reward of the last --best-window
prompts (or of all prompts, when there are fewer) improves. Both hold reward.png and trainer_state.json. Every step is a line of
OUT/log.jsonl (reward mean and spread per metric, KL, clip share, gate norm, tokens/s). The run
saves and stops early when the mean log-ratio to the reference stays beyond --kl-limit for
--kl-patience steps.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti train grpo train.jsonl --model runs/sft/final --out runs/grpo
  vti train grpo train.jsonl --model runs/sft/final --out runs/grpo --preset paper --eval val.jsonl
  vti train grpo train.jsonl --model 8b-sft --out runs/8b-grpo --device cuda --lora-rank 64
  vti train grpo train.jsonl --resume runs/grpo/current --out runs/grpo";

#[derive(Debug, clap::Args)]
pub(in crate::cli) struct GrpoArgs {
    #[command(flatten)]
    run: RunArgs,
    /// The checkpoint to start from (stage 1's); also the reference model.
    #[arg(long, value_name = "DIR", required_unless_present = "resume")]
    model: Option<PathBuf>,
    /// Go on from OUT/current of a run this command wrote.
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// The reference model [default: --model, or the resumed run's].
    #[arg(long, value_name = "DIR")]
    reference: Option<PathBuf>,
    /// Which reading of the method: the gate-contrastive weight (reference 0.01, paper 0.05)
    /// and VTMod's token order.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// The gate-contrastive weight α [default: --preset's].
    #[arg(long)]
    alpha: Option<f64>,
    /// The KL term's weight β.
    #[arg(long, default_value_t = 0.04)]
    beta: f64,
    /// PPO's clip range.
    #[arg(long, default_value_t = 0.2)]
    clip: f64,
    /// The gate-contrastive temperature τ.
    #[arg(long, default_value_t = 1.0)]
    tau: f64,
    /// Completions per prompt.
    #[arg(long, value_name = "G", default_value_t = 8)]
    group: usize,
    /// Prompts per optimiser step.
    #[arg(long, value_name = "N", default_value_t = 8)]
    batch: usize,
    /// Passes over the data.
    #[arg(long, default_value_t = 1)]
    epochs: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-6)]
    lr: f64,
    /// Weight decay (not on biases and norms).
    #[arg(long, default_value_t = 0.01)]
    weight_decay: f64,
    /// Share of the steps spent warming up.
    #[arg(long, default_value_t = 0.05)]
    warmup_ratio: f64,
    /// Clip gradients to this global norm (0: never).
    #[arg(long, default_value_t = 1.0)]
    max_grad_norm: f64,
    /// The gates' gradient is multiplied by this.
    #[arg(long, default_value_t = 0.1)]
    gate_grad_scale: f64,
    /// Sample every rollout at this temperature [default: 0.5 for R2R-style, 1.0 for RxR-style].
    #[arg(long)]
    temperature: Option<f64>,
    /// Nucleus sampling.
    #[arg(long, default_value_t = 0.9)]
    top_p: f64,
    /// The most tokens of a completion.
    #[arg(long, value_name = "N", default_value_t = 150)]
    max_new_tokens: usize,
    /// Reward weight of BLEU-1.
    #[arg(long, default_value_t = 0.25)]
    bleu1: f64,
    /// Reward weight of BLEU-4.
    #[arg(long, default_value_t = 0.25)]
    bleu4: f64,
    /// Reward weight of METEOR.
    #[arg(long, default_value_t = 0.25)]
    meteor: f64,
    /// Reward weight of ROUGE-L.
    #[arg(long, default_value_t = 0.20)]
    rouge_l: f64,
    /// Reward weight of CIDEr-D (on its 0-10 scale).
    #[arg(long, default_value_t = 0.05)]
    cider: f64,
    /// Penalise instructions outside LO..=HI words (the authors' unused length penalty: 25,40).
    #[arg(long, value_name = "LO,HI", value_delimiter = ',')]
    length_window: Vec<usize>,
    /// The largest length penalty.
    #[arg(long, default_value_t = 0.3)]
    length_weight: f64,
    /// Reward weight of faithfulness: the turns and stairs the text states against the record's
    /// route (as `vti eval --faithfulness` scores it).
    #[arg(long, default_value_t = 0.0)]
    faithfulness: f64,
    /// For faithfulness, route turns of at least this many degrees must be said.
    #[arg(long, default_value_t = 45.0)]
    min_turn_deg: f64,
    /// Seeds the prompt order and the rollouts.
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// KL early stop: the mean log-ratio to the reference beyond this either way ...
    #[arg(long, default_value_t = 0.8)]
    kl_limit: f64,
    /// ... for this many steps in a row.
    #[arg(long, value_name = "N", default_value_t = 3)]
    kl_patience: usize,
    /// OUT/best follows the mean reward of this many last prompts.
    #[arg(long, value_name = "N", default_value_t = 100)]
    best_window: usize,
    /// Also write OUT/current every N steps (0: at the end of each epoch only).
    #[arg(long, value_name = "N", default_value_t = 0)]
    save_every: usize,
    /// A held-out set of records, greedy-decoded and scored (BLEU-4, METEOR, CIDEr-D and the
    /// mean reward) before training, every --eval-every steps and at the end.
    #[arg(long, value_name = "FILE")]
    eval: Vec<PathBuf>,
    /// Decode the held-out set every N steps.
    #[arg(long, value_name = "N", default_value_t = 50)]
    eval_every: usize,
}

impl GrpoArgs {
    /// The job these flags ask for.
    fn options(&self, g: &Globals) -> anyhow::Result<GrpoJob> {
        Ok(GrpoJob {
            setup: self
                .run
                .setup(&self.model, &self.resume, &self.eval, self.preset, g)?,
            recipe: self.recipe()?,
            reference: self.reference.clone(),
        })
    }

    /// The recipe of a new run.
    fn recipe(&self) -> anyhow::Result<GrpoOptions> {
        let base = match self.preset {
            Preset::Reference => Objective::reference(),
            Preset::Paper => Objective::paper(),
        };
        let length = match self.length_window.as_slice() {
            [] => None,
            &[lo, hi] if lo <= hi && hi > 0 => Some(LengthWindow {
                lo,
                hi,
                weight: self.length_weight,
            }),
            _ => anyhow::bail!("--length-window takes LO,HI with LO ≤ HI"),
        };
        Ok(GrpoOptions {
            epochs: self.epochs,
            batch: self.batch,
            group: self.group,
            lr: self.lr,
            weight_decay: self.weight_decay,
            warmup_ratio: self.warmup_ratio,
            max_grad_norm: self.max_grad_norm,
            objective: Objective {
                clip: self.clip,
                beta: self.beta,
                alpha: self.alpha.unwrap_or(base.alpha),
                tau: self.tau,
            },
            gate_grad_scale: self.gate_grad_scale,
            temperature: self.temperature,
            top_p: self.top_p,
            max_new_tokens: self.max_new_tokens,
            weights: Weights {
                bleu1: self.bleu1,
                bleu4: self.bleu4,
                meteor: self.meteor,
                rouge_l: self.rouge_l,
                cider: self.cider,
            },
            extras: Extras {
                length,
                faithfulness: self.faithfulness,
                min_turn_deg: self.min_turn_deg,
            },
            seed: self.seed,
            kl_limit: self.kl_limit,
            kl_patience: self.kl_patience,
            best_window: self.best_window,
            save_every: Some(self.save_every).filter(|&n| n > 0),
            stop_after: self.run.max_steps,
            eval_every: Some(self.eval_every).filter(|_| !self.eval.is_empty()),
            freeze: grpo_freeze(self.run.lora.lora_rank.is_some()),
        })
    }
}

pub(super) fn run(a: GrpoArgs, g: &Globals) -> anyhow::Result<()> {
    let job = a.options(g)?;
    let bars = Bars::default();
    let end = crate::train::run::grpo(job, &bars)?;
    drop(bars);
    if let Some(before) = &end.before
        && let Some(after) = end.log.iter().rev().find_map(|l| l.eval.as_ref())
    {
        eprintln!(
            "vti: held-out mean reward {:.4} -> {:.4}, CIDEr-D {:.4} -> {:.4}",
            before.reward.unwrap_or_default(),
            after.reward.unwrap_or_default(),
            before.cider,
            after.cider
        );
    }
    if let Some(why) = &end.stopped {
        eprintln!("vti: stopped early at step {}: {why}", end.step);
    }
    if let Some(last) = end.log.last() {
        eprintln!(
            "vti: {} steps, mean reward {:.4} (last {} prompts {:.4}); the model is in {}",
            end.step,
            last.reward.mean,
            end.recent.len(),
            last.moving_reward,
            a.run.out.join("current").display()
        );
    }
    Ok(())
}

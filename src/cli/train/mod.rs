//! `vti train init`, `vti train sft` and `vti train grpo` ([`grpo`]): a new random checkpoint,
//! supervised fine-tuning, VT-GRPO.

mod grpo;

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;

use super::args::{DTypeArg, DeviceArg, ShownArgs};
use super::{Bars, Globals};
use crate::preset::Preset;
use crate::train::data::Target;
use crate::train::init::{PIXELS, TokenizerFrom, init};
use crate::train::lora::LoraSpec;
use crate::train::model::Freeze;
use crate::train::run::{MeteorData, Setup, SftJob, VtmodFrom};
use crate::train::sft::SftOptions;
use crate::vlm::vtmod::Order;

pub(super) const HELP: &str = "\
Trains the instruction model (Qwen3-VL with VTMod) with vti itself, on the CPU or one GPU.

`vti train sft` is the paper's stage 1 as the authors run it: every record with keyframes (from
vti render) and a target becomes a sample, the same prompt the speaker would be given followed by
the target instruction; the loss covers the instruction and the closing <|im_end|> and newline.
AdamW with two groups (the model at --lr, VTMod at --vtmod-lr), weight decay except on biases and
norms, a cosine schedule with warm-up, gradient accumulation to --batch samples per step and
clipping to --max-grad-norm. Checkpoints (OUT/checkpoint-STEP every --save-every steps, OUT/final
at the end) have the Hugging Face layout plus vp_encoder.pt and vp_adapters.pt, so vti describe,
transformers and the authors' scripts load them; each also holds the optimiser's state for
--resume, a loss curve (loss.png) and trainer_state.json. Every step is a line of OUT/log.jsonl.
A resumed run keeps its recipe, frozen parts and LoRA adapters, and ends with the weights of one
never stopped. --recompute keeps only each block's input and recomputes its activations in the
backward pass, so that large models with many frames fit.

`vti train grpo` is the paper's stage 2, VT-GRPO, on a stage-1 checkpoint (see its --help).

`vti train init` writes a checkpoint with random weights from a config.json, with a tokenizer
taken from another checkpoint or trained on the targets of records, for small experiments.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti train init --config config.json --train-tokenizer train.jsonl --vocab 2000 --out tiny
  vti train sft train.jsonl --model tiny --out runs/tiny --epochs 20 --batch 8 --lr 1e-3
  vti train sft train.jsonl --model Qwen3-VL-8B-Instruct --out runs/8b --device cuda
  vti train sft train.jsonl --resume runs/8b/checkpoint-200 --out runs/8b
  vti train grpo train.jsonl --model runs/8b/final --out runs/8b-grpo --device cuda --lora-rank 64";

#[derive(Debug, Subcommand)]
pub(super) enum Command {
    /// A checkpoint with random weights from a config.json.
    #[command(long_about = HELP, after_help = EXAMPLES)]
    Init(InitArgs),
    /// Supervised fine-tuning on records with keyframes and targets.
    #[command(long_about = HELP, after_help = EXAMPLES)]
    Sft(Box<SftArgs>),
    /// VT-GRPO: reinforcement learning with a native reward, after SFT.
    #[command(long_about = grpo::HELP, after_help = grpo::EXAMPLES)]
    Grpo(Box<grpo::GrpoArgs>),
}

#[derive(Debug, clap::Args)]
pub(super) struct InitArgs {
    /// A Qwen3-VL config.json.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Take the tokenizer, chat template and processor files of this checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with = "train_tokenizer")]
    tokenizer_from: Option<PathBuf>,
    /// Train a byte-level BPE on the instructions and references of these records.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    train_tokenizer: Vec<PathBuf>,
    /// Learned tokens of a trained tokenizer (Qwen's special tokens come after).
    #[arg(long, value_name = "N", default_value_t = 2000)]
    vocab: usize,
    /// Seeds the weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames are resized to at least this many pixels (Qwen3-VL's processor: 65536).
    #[arg(long, value_name = "N", default_value_t = PIXELS.0)]
    min_pixels: usize,
    /// And to at most this many.
    #[arg(long, value_name = "N", default_value_t = PIXELS.1)]
    max_pixels: usize,
    /// The new checkpoint folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Part {
    Vit,
    Llm,
    Vtmod,
}

/// LoRA on the decoder, for `sft` and `grpo`.
#[derive(Debug, clap::Args)]
struct LoraArgs {
    /// Train LoRA adapters of this rank on the decoder instead of the decoder itself (its
    /// weights are frozen; checkpoints hold the merged weights, and the adapters in adapter/).
    #[arg(long, value_name = "R")]
    lora_rank: Option<usize>,
    /// LoRA's alpha (the update is scaled by alpha / rank) [default: twice the rank].
    #[arg(long, value_name = "A")]
    lora_alpha: Option<f64>,
    /// The decoder layers LoRA adapts.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "q_proj,k_proj,v_proj,o_proj,gate_proj,up_proj,down_proj"
    )]
    lora_targets: Vec<String>,
}

impl LoraArgs {
    /// The adapters asked for, if any.
    fn spec(&self) -> Option<LoraSpec> {
        self.lora_rank.map(|rank| LoraSpec {
            rank,
            alpha: self.lora_alpha.unwrap_or(2.0 * rank as f64),
            targets: self.lora_targets.clone(),
        })
    }
}

#[derive(Debug, clap::Args)]
pub(super) struct SftArgs {
    #[command(flatten)]
    run: RunArgs,
    /// The checkpoint to start from (Hub layout; with or without VTMod). With --resume of a
    /// LoRA run: its base model, if it is no longer where the run recorded it.
    #[arg(long, value_name = "DIR", required_unless_present = "resume")]
    model: Option<PathBuf>,
    /// Go on from a checkpoint this command wrote (its weights, optimiser and step; for a LoRA
    /// run, its adapters on the base model it recorded).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Passes over the data.
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    /// Samples per optimiser step (gradients are accumulated over them).
    #[arg(long, value_name = "N", default_value_t = 96)]
    batch: usize,
    /// Peak learning rate of the model.
    #[arg(long, default_value_t = 3e-5)]
    lr: f64,
    /// Peak learning rate of VTMod.
    #[arg(long, default_value_t = 5e-4)]
    vtmod_lr: f64,
    /// Weight decay (not on biases and norms).
    #[arg(long, default_value_t = 0.01)]
    weight_decay: f64,
    /// Share of the steps spent warming up.
    #[arg(long, default_value_t = 0.1)]
    warmup_ratio: f64,
    /// Clip gradients to this global norm (0: never).
    #[arg(long, default_value_t = 1.0)]
    max_grad_norm: f64,
    /// Seeds the data order and a new VTMod.
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// A checkpoint every N steps (0: only at the end).
    #[arg(long, value_name = "N", default_value_t = 200)]
    save_every: usize,
    /// Keep only each block's input and recompute its activations in the backward pass: the
    /// memory of one block for a second forward pass (what the 8B with 32 frames needs).
    #[arg(long)]
    recompute: bool,
    /// Parts that do not train.
    #[arg(long, value_enum, value_delimiter = ',')]
    freeze: Vec<Part>,
    /// Where VTMod comes from.
    #[arg(long, value_enum, default_value = "auto")]
    vtmod: VtmodFrom,
    /// The tower block a new VTMod modulates (0-based) [default: 7, or as deep for small towers].
    #[arg(long, value_name = "N")]
    vtmod_block: Option<usize>,
    /// Which texts are targets.
    #[arg(long, value_enum, default_value = "auto")]
    target: Target,
    /// Which reading of the method: VTMod's token order.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// A held-out set of records, greedy-decoded and scored (BLEU-4, METEOR, CIDEr-D) every
    /// --eval-every steps and at the end.
    #[arg(long, value_name = "FILE")]
    eval: Vec<PathBuf>,
    /// Decode the held-out set every N steps.
    #[arg(long, value_name = "N", default_value_t = 100)]
    eval_every: usize,
    /// Leave out samples longer than this many tokens.
    #[arg(long, value_name = "N")]
    max_length: Option<usize>,
}

pub(super) fn run(cmd: Command, g: &Globals) -> anyhow::Result<()> {
    match cmd {
        Command::Init(a) => run_init(a),
        Command::Sft(a) => run_sft(*a, g),
        Command::Grpo(a) => grpo::run(*a, g),
    }
}

fn run_init(a: InitArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.config)
        .with_context(|| format!("cannot read {}", a.config.display()))?;
    let config: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", a.config.display()))?;
    let texts: Vec<String>;
    let from = match (&a.tokenizer_from, a.train_tokenizer.is_empty()) {
        (Some(dir), true) => TokenizerFrom::Checkpoint(dir),
        (None, false) => {
            texts = crate::io::read_records(&a.train_tokenizer)?
                .into_iter()
                .flat_map(|r| r.instruction.into_iter().chain(r.references))
                .collect();
            if texts.is_empty() {
                anyhow::bail!(
                    "the records have no instructions or references to train a tokenizer on"
                );
            }
            TokenizerFrom::Corpus {
                texts: &texts,
                vocab: a.vocab,
            }
        }
        _ => anyhow::bail!("give --tokenizer-from DIR or --train-tokenizer RECORDS"),
    };
    init(&a.out, &config, from, a.seed, (a.min_pixels, a.max_pixels))?;
    eprintln!("vti: wrote {}", a.out.display());
    Ok(())
}

/// The flags both trainers take.
#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Record files (JSON Lines, - for stdin) with keyframes from vti render, and targets (sft)
    /// or references (grpo).
    #[arg(value_name = "DATA")]
    data: Vec<PathBuf>,
    /// Where checkpoints and the log go.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Stop after N steps (the schedule still spans every epoch).
    #[arg(long, value_name = "N")]
    max_steps: Option<usize>,
    #[command(flatten)]
    lora: LoraArgs,
    #[command(flatten)]
    shown: ShownArgs,
    /// How VTMod's mask features meet the vision tokens [default: --preset's].
    #[arg(long, value_enum)]
    token_order: Option<Order>,
    /// METEOR's data, for the held-out scores and VT-GRPO's reward [default: meteor/ in vti's
    /// data directory].
    #[arg(long, value_name = "DIR")]
    meteor_data: Option<PathBuf>,
    /// Where the model trains.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// Weights' precision [cpu: f32, cuda: bf16].
    #[arg(long, value_enum)]
    dtype: Option<DTypeArg>,
}

impl RunArgs {
    /// What a run of either trainer is given, with its start (`model`, `resume`), held-out set
    /// and `preset`.
    fn setup(
        &self,
        model: &Option<PathBuf>,
        resume: &Option<PathBuf>,
        eval: &[PathBuf],
        preset: Preset,
        g: &Globals,
    ) -> anyhow::Result<Setup> {
        let found = super::locate::meteor_data(self.meteor_data.as_deref());
        Ok(Setup {
            data: self.data.clone(),
            model: model.clone(),
            resume: resume.clone(),
            out: self.out.clone(),
            lora: self.lora.spec(),
            layout: self.shown.layout(),
            prompt: self.shown.prompt()?,
            order: self.token_order.unwrap_or(Order::from(preset)),
            eval: eval.to_vec(),
            meteor: MeteorData {
                found: found
                    .to_result()
                    .map(std::path::Path::to_path_buf)
                    .map_err(|e| e.to_string()),
                cache: super::locate::cache_dir(),
            },
            device: self.device.device()?,
            dtype: self.dtype.map(DTypeArg::dtype),
            workdir: g.workdir(),
            max_steps: self.max_steps,
        })
    }
}

impl SftArgs {
    /// The job these flags ask for.
    fn options(&self, g: &Globals) -> anyhow::Result<SftJob> {
        let lora = self.run.lora.lora_rank.is_some();
        let freeze = (!self.freeze.is_empty() || lora).then(|| Freeze {
            vit: self.freeze.contains(&Part::Vit),
            llm: self.freeze.contains(&Part::Llm) || lora,
            vtmod: self.freeze.contains(&Part::Vtmod),
            vtmod_but_gates: false,
        });
        Ok(SftJob {
            setup: self
                .run
                .setup(&self.model, &self.resume, &self.eval, self.preset, g)?,
            recipe: SftOptions {
                epochs: self.epochs,
                batch: self.batch,
                lr: self.lr,
                vtmod_lr: self.vtmod_lr,
                weight_decay: self.weight_decay,
                warmup_ratio: self.warmup_ratio,
                max_grad_norm: self.max_grad_norm,
                seed: self.seed,
                save_every: Some(self.save_every).filter(|&n| n > 0),
                stop_after: self.run.max_steps,
                eval_every: Some(self.eval_every).filter(|_| !self.eval.is_empty()),
                recompute: self.recompute,
                freeze: freeze.unwrap_or_default(),
            },
            freeze,
            vtmod: self.vtmod,
            vtmod_block: self.vtmod_block,
            target: self.target,
            max_length: self.max_length,
        })
    }
}

fn run_sft(a: SftArgs, g: &Globals) -> anyhow::Result<()> {
    let job = a.options(g)?;
    let bars = Bars::default();
    let end = crate::train::run::sft(job, &bars)?;
    drop(bars);
    if let Some(last) = end.log.last() {
        eprintln!(
            "vti: {} steps, loss {:.4}; the model is in {}",
            end.step,
            last.loss,
            a.run.out.join("final").display()
        );
    }
    Ok(())
}

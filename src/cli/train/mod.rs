//! `vti train init`, `vti train sft` and `vti train grpo` ([`grpo`]): a new random checkpoint,
//! supervised fine-tuning, VT-GRPO.

mod grpo;

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;

use super::args::{DTypeArg, DeviceArg, ShownArgs, device_and_dtype, recorded_dtype};
use super::{Bars, Globals};
use crate::io::{open_input, or_stdin};
use crate::preset::Preset;
use crate::record::{Record, RecordReader};
use crate::speaker::Style;
use crate::speaker::vlm::prompt_for;
use crate::train::data::{Sample, Target, samples};
use crate::train::init::{PIXELS, TokenizerFrom, init};
use crate::train::lora::LoraSpec;
use crate::train::model::{Freeze, TrainModel, VtmodStart, default_block};
use crate::train::sft::{EvalSet, Run, SftOptions, TrainerState, optimiser, resume};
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum VtmodArg {
    /// The checkpoint's VTMod when it has one, else a new one.
    Auto,
    /// A new VTMod (gate 0.002), replacing the checkpoint's.
    New,
    /// No VTMod: frames only.
    Off,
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

/// `OUT/log.jsonl`: the steps of a resumed run first, then a line per step as it ends.
struct StepLogFile {
    file: std::fs::File,
    path: PathBuf,
}

impl StepLogFile {
    fn create<T: serde::Serialize>(out: &std::path::Path, earlier: &[T]) -> anyhow::Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join("log.jsonl");
        let file = std::fs::File::create(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let mut log = StepLogFile { file, path };
        for l in earlier {
            log.append(l)?;
        }
        Ok(log)
    }

    fn append(&mut self, step: &impl serde::Serialize) -> Result<(), crate::train::TrainError> {
        let io = |message: String| crate::train::TrainError::Io {
            path: self.path.clone(),
            message,
        };
        let line = serde_json::to_string(step).map_err(|e| io(e.to_string()))?;
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .map_err(|e| io(e.to_string()))
    }
}

#[derive(Debug, clap::Args)]
pub(super) struct SftArgs {
    /// Record files (JSON Lines, - for stdin) with keyframes and targets.
    #[arg(value_name = "DATA")]
    data: Vec<PathBuf>,
    /// The checkpoint to start from (Hub layout; with or without VTMod). With --resume of a
    /// LoRA run: its base model, if it is no longer where the run recorded it.
    #[arg(long, value_name = "DIR", required_unless_present = "resume")]
    model: Option<PathBuf>,
    /// Go on from a checkpoint this command wrote (its weights, optimiser and step; for a LoRA
    /// run, its adapters on the base model it recorded).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Where checkpoints and the log go.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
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
    /// Stop after N steps (the schedule still spans every epoch).
    #[arg(long, value_name = "N")]
    max_steps: Option<usize>,
    /// Keep only each block's input and recompute its activations in the backward pass: the
    /// memory of one block for a second forward pass (what the 8B with 32 frames needs).
    #[arg(long)]
    recompute: bool,
    /// Parts that do not train.
    #[arg(long, value_enum, value_delimiter = ',')]
    freeze: Vec<Part>,
    #[command(flatten)]
    lora: LoraArgs,
    /// Where VTMod comes from.
    #[arg(long, value_enum, default_value = "auto")]
    vtmod: VtmodArg,
    /// The tower block a new VTMod modulates (0-based) [default: 7, or as deep for small towers].
    #[arg(long, value_name = "N")]
    vtmod_block: Option<usize>,
    /// Which texts are targets.
    #[arg(long, value_enum, default_value = "auto")]
    target: Target,
    #[command(flatten)]
    shown: ShownArgs,
    /// Which reading of the method: VTMod's token order.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// How VTMod's mask features meet the vision tokens [default: --preset's].
    #[arg(long, value_enum)]
    token_order: Option<Order>,
    /// A held-out set of records, greedy-decoded and scored (BLEU-4, METEOR, CIDEr-D) every
    /// --eval-every steps and at the end.
    #[arg(long, value_name = "FILE")]
    eval: Vec<PathBuf>,
    /// Decode the held-out set every N steps.
    #[arg(long, value_name = "N", default_value_t = 100)]
    eval_every: usize,
    /// METEOR's data for the held-out scores [default: meteor/ in vti's data directory].
    #[arg(long, value_name = "DIR")]
    meteor_data: Option<PathBuf>,
    /// Leave out samples longer than this many tokens.
    #[arg(long, value_name = "N")]
    max_length: Option<usize>,
    /// Where the model trains.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// Weights' precision [cpu: f32, cuda: bf16].
    #[arg(long, value_enum)]
    dtype: Option<DTypeArg>,
}

pub(super) fn run(cmd: Command, g: &Globals) -> anyhow::Result<()> {
    match cmd {
        Command::Init(a) => run_init(a),
        Command::Sft(a) => run_sft(*a, g),
        Command::Grpo(a) => grpo::run(*a, g),
    }
}

/// Every record of `paths`, in order.
pub(super) fn read_records(paths: Vec<PathBuf>) -> anyhow::Result<Vec<Record>> {
    let mut out = Vec::new();
    for path in or_stdin(paths) {
        let mut reader = RecordReader::new(open_input(&path)?, &path);
        while let Some((_, r)) = reader.next_record()? {
            out.push(r);
        }
    }
    Ok(out)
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
            texts = read_records(a.train_tokenizer.clone())?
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

fn run_sft(a: SftArgs, g: &Globals) -> anyhow::Result<()> {
    if a.batch == 0 || a.epochs == 0 {
        anyhow::bail!("--batch and --epochs must be at least 1");
    }
    let dir = a
        .resume
        .clone()
        .or(a.model.clone())
        .context("give --model or --resume")?;
    let lora_checkpoint = a
        .resume
        .as_ref()
        .is_some_and(|d| d.join("adapter/adapter_config.json").is_file());
    if a.resume.is_some() && a.lora.lora_rank.is_some() {
        anyhow::bail!("--lora-rank starts a LoRA run; a resumed one keeps the adapters it saved");
    }
    if a.resume.is_some() && a.model.is_some() && !lora_checkpoint {
        anyhow::bail!(
            "--resume goes on from the checkpoint's own weights; --model goes with it only for a LoRA run's base model"
        );
    }
    let saved: Option<TrainerState> = match &a.resume {
        Some(dir) => Some(serde_json::from_str(
            &std::fs::read_to_string(dir.join("trainer_state.json")).with_context(|| {
                format!("{} is not a checkpoint of vti train sft", dir.display())
            })?,
        )?),
        None => None,
    };
    // A resumed run keeps its precision unless told otherwise.
    let recorded = recorded_dtype(saved.as_ref().and_then(|s| s.dtype.as_deref()));
    let (device, dtype) = device_and_dtype(a.device, a.dtype.or(recorded))?;
    let freeze = match &saved {
        // A resumed run trains what it trained.
        Some(s) if a.freeze.is_empty() => s.options.freeze,
        Some(_) => anyhow::bail!("a resumed run keeps the parts it froze: leave out --freeze"),
        None => Freeze {
            vit: a.freeze.contains(&Part::Vit),
            llm: a.freeze.contains(&Part::Llm) || a.lora.lora_rank.is_some(),
            vtmod: a.freeze.contains(&Part::Vtmod),
            vtmod_but_gates: false,
        },
    };
    let config = crate::vlm::Config::from_file(&dir.join("config.json"))?;
    let depth = config.vision_config.depth;
    let has_vtmod = dir.join("vp_encoder.pt").is_file() && dir.join("vp_adapters.pt").is_file();
    let vtmod = match (a.vtmod, a.resume.is_some()) {
        (VtmodArg::Off, _) => VtmodStart::Off,
        // A resumed run goes on with what it saved.
        (_, true) if has_vtmod => VtmodStart::Checkpoint,
        (_, true) => VtmodStart::Off,
        (VtmodArg::Auto, false) if has_vtmod => VtmodStart::Checkpoint,
        (VtmodArg::Auto | VtmodArg::New, false) => VtmodStart::New {
            blocks: vec![a.vtmod_block.unwrap_or_else(|| default_block(depth))],
            gate: 0.002,
            seed: a.seed,
        },
    };
    let order = a.token_order.unwrap_or(Order::from(a.preset));
    let bar = Bars::spinner(&format!("loading {}", dir.display()));
    let mut model = if lora_checkpoint {
        let base = a.model.as_deref();
        TrainModel::resume_lora(&dir, base, dtype, &device, &vtmod, order, freeze)?
    } else {
        TrainModel::load(&dir, dtype, &device, &vtmod, order, freeze)?
    };
    if let Some(spec) = a.lora.spec() {
        model.attach_lora(spec, a.seed)?;
    }
    drop(bar);

    let records = read_records(a.data.clone())?;
    let custom = a.shown.prompt()?;
    let prompt = |style: Style| prompt_for(custom.as_deref(), style).to_string();
    let work = g.workdir();
    let layout = a.shown.layout();
    let limit = a.max_length.or(model
        .checkpoint
        .model
        .config()
        .text_config
        .max_position_embeddings);
    let mut all: Vec<Sample> = Vec::new();
    let (mut long, bar) = (0, Bars::default());
    crate::stage::Progress::start(&bar, "preparing samples", records.len() as u64);
    for (i, r) in records.iter().enumerate() {
        for s in samples(&model.checkpoint, r, a.target, layout, &prompt, &work)? {
            if limit.is_some_and(|l| s.ids.len() > l) {
                long += 1;
            } else {
                all.push(s);
            }
        }
        crate::stage::Progress::set(&bar, i as u64 + 1);
    }
    drop(bar);
    if long > 0 {
        eprintln!(
            "vti: left out {long} samples longer than {} tokens",
            limit.unwrap_or_default()
        );
    }
    if all.is_empty() {
        anyhow::bail!("no samples to train on");
    }

    let eval_set = if a.eval.is_empty() {
        None
    } else {
        let mut prompts = Vec::new();
        let mut references = Vec::new();
        for r in read_records(a.eval.clone())? {
            let refs: Vec<String> = match (r.references.is_empty(), &r.instruction) {
                (false, _) => r.references.clone(),
                (true, Some(i)) => vec![i.clone()],
                (true, None) => {
                    anyhow::bail!("held-out record {} has no references or instruction", r.id)
                }
            };
            let mut s = samples(&model.checkpoint, &r, Target::Auto, layout, &prompt, &work)?;
            prompts.push(s.remove(0));
            references.push(refs);
        }
        let meteor = super::locate::meteor_data(a.meteor_data.as_deref())
            .to_result()
            .ok()
            .and_then(|dir| {
                crate::metrics::meteor::Meteor::load_with_cache(
                    dir,
                    super::locate::cache_dir().as_deref(),
                )
                .ok()
            })
            .map(std::sync::Arc::new);
        Some(EvalSet {
            prompts,
            references,
            meteor,
            max_new_tokens: 150,
        })
    };
    let mut opt;
    let state = match (&a.resume, saved) {
        (Some(dir), Some(saved)) => {
            opt = optimiser(&model, &saved.options)?;
            let mut state = resume(dir, &mut opt)?;
            if state.samples != all.len() {
                anyhow::bail!(
                    "the checkpoint was trained on {} samples, these data give {}",
                    state.samples,
                    all.len()
                );
            }
            state.options.stop_after = a.max_steps;
            state.options.recompute = a.recompute;
            state
        }
        _ => {
            let options = SftOptions {
                epochs: a.epochs,
                batch: a.batch,
                lr: a.lr,
                vtmod_lr: a.vtmod_lr,
                weight_decay: a.weight_decay,
                warmup_ratio: a.warmup_ratio,
                max_grad_norm: a.max_grad_norm,
                seed: a.seed,
                save_every: Some(a.save_every).filter(|&n| n > 0),
                stop_after: a.max_steps,
                eval_every: Some(a.eval_every).filter(|_| !a.eval.is_empty()),
                recompute: a.recompute,
                freeze,
            };
            opt = optimiser(&model, &options)?;
            let spe = crate::train::sft::steps_per_epoch(all.len(), options.batch);
            TrainerState {
                step: 0,
                total_steps: spe * options.epochs,
                samples: all.len(),
                options,
                dtype: Some(dtype.as_str().to_string()),
                log: Vec::new(),
            }
        }
    };
    let mut log = StepLogFile::create(&a.out, &state.log)?;
    let options = state.options.clone();
    let bars = Bars::default();
    let mut on_step = |l: &crate::train::sft::StepLog| log.append(l);
    let run = Run {
        model: &mut model,
        samples: &all,
        opts: options,
        out: a.out.clone(),
        eval: eval_set.as_ref(),
    };
    let end = run.train(opt, state, &bars, &mut on_step)?;
    drop(bars);
    if let Some(last) = end.log.last() {
        eprintln!(
            "vti: {} steps, loss {:.4}; the model is in {}",
            end.step,
            last.loss,
            a.out.join("final").display()
        );
    }
    Ok(())
}

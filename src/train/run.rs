//! A whole training run from resolved options, as `vti train sft` and `vti train grpo` start
//! one: where the model comes from (a checkpoint, or a run to resume and what it recorded), how
//! VTMod and LoRA start, the reference model, the samples or prompts of the data (too long ones
//! left out), the held-out set with METEOR when its data is there, the optimiser (restored on
//! resume), the step log, and the loop of [`super::sft`] or [`super::grpo`].
//!
//! The command line resolves its flags into an [`SftJob`] or a [`GrpoJob`] and calls [`sft()`] or
//! [`grpo()`]; nothing here looks at flags, the environment or the terminal.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::{DType, Device};

use super::TrainError;
use super::checkpoint::{Probe, StepLogFile, load_moments, read_state};
use super::data::{Sample, Target, samples};
use super::grpo::{self, GrpoOptions, GrpoState, HeldOut, Reference};
use super::lora::LoraSpec;
use super::model::{Freeze, TrainModel, VtmodStart, default_block};
use super::reward::Reward;
use super::sft::{self, EvalSet, SftOptions, TrainerState};
use crate::metrics::meteor::Meteor;
use crate::model_inputs::{Layout, prompt_for};
use crate::record::Record;
use crate::stage::Progress;
use crate::style::Style;
use crate::vlm::vtmod::{Order, VtMod};

/// Where METEOR's data is, or why it was not found (the command line looks for it).
#[derive(Debug, Clone)]
pub struct MeteorData {
    /// The folder with METEOR's data, or why there is none.
    pub found: Result<PathBuf, String>,
    /// Where its parsed tables are cached between runs.
    pub cache: Option<PathBuf>,
}

/// What both trainers are given besides their recipe.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Record files (JSON Lines; `-` for stdin) with keyframes and targets or references.
    pub data: Vec<PathBuf>,
    /// The checkpoint to start from (with `resume`: the base model of a LoRA run, if moved).
    pub model: Option<PathBuf>,
    /// A checkpoint of an earlier run of the same trainer to go on from.
    pub resume: Option<PathBuf>,
    /// Where checkpoints and the step log go.
    pub out: PathBuf,
    /// LoRA adapters to attach to a new run's decoder.
    pub lora: Option<LoraSpec>,
    /// What the model is shown of a record.
    pub layout: Layout,
    /// The instruction-writer prompt for every style, instead of vti's own for each.
    pub prompt: Option<String>,
    /// How VTMod's mask features meet the vision tokens.
    pub order: Order,
    /// Record files of a held-out set, greedy-decoded and scored during the run.
    pub eval: Vec<PathBuf>,
    /// METEOR's data for the held-out scores (and VT-GRPO's reward).
    pub meteor: MeteorData,
    /// Where the model trains.
    pub device: Device,
    /// The weights' precision; by default a resumed run's own, else f32 on the CPU and bf16 on
    /// a GPU.
    pub dtype: Option<DType>,
    /// The work directory the records' keyframe paths are relative to.
    pub workdir: PathBuf,
    /// Stop after this many optimiser steps (the schedule still spans every epoch).
    pub max_steps: Option<usize>,
}

/// Where a new SFT run's VTMod comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum VtmodFrom {
    /// The checkpoint's VTMod when it has one, else a new one.
    #[default]
    Auto,
    /// A new VTMod (gate 0.002), replacing the checkpoint's.
    New,
    /// No VTMod: frames only.
    Off,
}

/// One `vti train sft`.
#[derive(Debug, Clone)]
pub struct SftJob {
    /// What both trainers share.
    pub setup: Setup,
    /// A new run's recipe (a resumed run keeps its own but for `stop_after` and `recompute`).
    pub recipe: SftOptions,
    /// The parts frozen, when the command line names any (a resumed run keeps its own).
    pub freeze: Option<Freeze>,
    /// Where VTMod comes from.
    pub vtmod: VtmodFrom,
    /// The tower block a new VTMod modulates [default: [`default_block`]].
    pub vtmod_block: Option<usize>,
    /// Which texts of a record are targets.
    pub target: Target,
    /// Leave out samples longer than this many tokens [default: the model's positions].
    pub max_length: Option<usize>,
}

/// One `vti train grpo`.
#[derive(Debug, Clone)]
pub struct GrpoJob {
    /// What both trainers share.
    pub setup: Setup,
    /// A new run's recipe (a resumed run keeps its own but for `stop_after`).
    pub recipe: GrpoOptions,
    /// The reference model's folder [default: the starting checkpoint, or the resumed run's].
    pub reference: Option<PathBuf>,
}

/// A refusal of options that do not fit together.
fn refused(message: impl Into<String>) -> TrainError {
    TrainError::Options(message.into())
}

/// The checkpoint a run starts from: `resume`, else `model`.
fn start(setup: &Setup) -> Result<PathBuf, TrainError> {
    setup
        .resume
        .clone()
        .or(setup.model.clone())
        .ok_or_else(|| refused("give --model or --resume"))
}

/// The precision: the one asked for, else the one a resumed run `recorded`, else the device's.
fn dtype(setup: &Setup, recorded: Option<&str>) -> DType {
    let recorded = match recorded {
        Some("bf16") => Some(DType::BF16),
        Some("f32") => Some(DType::F32),
        _ => None,
    };
    setup.dtype.or(recorded).unwrap_or(match setup.device {
        Device::Cpu => DType::F32,
        _ => DType::BF16,
    })
}

/// How a run loads the checkpoint it starts from.
struct Loading<'a> {
    /// The folder.
    dir: &'a Path,
    /// Whether it is a LoRA run's checkpoint, whose adapters go on its base model (`base`, or
    /// the one the adapters record).
    lora: bool,
    base: Option<&'a Path>,
    vtmod: VtmodStart,
    freeze: Freeze,
    dtype: DType,
    /// Seeds new LoRA adapters.
    seed: u64,
}

/// Loads the checkpoint to train, with new LoRA adapters attached when the setup asks for
/// them; a spinner while it loads.
fn load(l: Loading, setup: &Setup, progress: &dyn Progress) -> Result<TrainModel, TrainError> {
    progress.start(&format!("loading {}", l.dir.display()), 0);
    let (device, order) = (&setup.device, setup.order);
    let mut model = if l.lora {
        TrainModel::resume_lora(l.dir, l.base, l.dtype, device, &l.vtmod, order, l.freeze)?
    } else {
        TrainModel::load(l.dir, l.dtype, device, &l.vtmod, order, l.freeze)?
    };
    if let Some(spec) = &setup.lora {
        model.attach_lora(spec.clone(), l.seed)?;
    }
    progress.finish();
    Ok(model)
}

/// The prompt text for each style.
fn prompt_text(setup: &Setup) -> impl Fn(Style) -> String + '_ {
    move |style| prompt_for(setup.prompt.as_deref(), style).to_string()
}

/// METEOR's scorer for the held-out scores and the reward, or why there is none. Missing data
/// is said once and the run goes on without METEOR, unless the reward `needs` it.
fn meteor(
    data: &MeteorData,
    needs: bool,
    progress: &dyn Progress,
) -> Result<Result<Arc<Meteor>, String>, TrainError> {
    let loaded = data.found.clone().and_then(|dir| {
        progress.start("loading METEOR's data", 0);
        let m = Meteor::load_with_cache(&dir, data.cache.as_deref()).map_err(|e| e.to_string());
        progress.finish();
        m
    });
    match loaded {
        Ok(m) => Ok(Ok(Arc::new(m))),
        Err(why) if needs => Err(refused(format!(
            "METEOR is part of the reward but {why}; run scripts/setup.sh or give --meteor 0"
        ))),
        Err(why) => {
            progress.say(&format!(
                "vti: METEOR is left out of the held-out scores: {why} (run scripts/setup.sh)"
            ));
            Ok(Err(why))
        }
    }
}

/// The held-out records' prompts (samples whose answers are ignored), one per record.
fn held_out_prompts(
    model: &TrainModel,
    records: &[Record],
    setup: &Setup,
) -> Result<Vec<Sample>, TrainError> {
    let prompt = prompt_text(setup);
    records
        .iter()
        .map(|r| {
            let mut s = samples(
                &model.checkpoint,
                r,
                Target::Auto,
                setup.layout,
                &prompt,
                &setup.workdir,
            )?;
            Ok(s.remove(0))
        })
        .collect()
}

/// A record's texts: its references, else its instruction.
fn own_texts(r: &Record) -> Result<Vec<String>, TrainError> {
    match (r.references.is_empty(), &r.instruction) {
        (false, _) => Ok(r.references.clone()),
        (true, Some(i)) => Ok(vec![i.clone()]),
        (true, None) => Err(TrainError::Data(format!(
            "held-out record {} has no references or instruction",
            r.id
        ))),
    }
}

/// Where a new SFT run's VTMod starts, or a resumed one's.
fn sft_vtmod(job: &SftJob, probe: &Probe, depth: usize) -> VtmodStart {
    match (job.vtmod, job.setup.resume.is_some()) {
        (VtmodFrom::Off, _) => VtmodStart::Off,
        // A resumed run goes on with what it saved.
        (_, true) if probe.vtmod => VtmodStart::Checkpoint,
        (_, true) => VtmodStart::Off,
        (VtmodFrom::Auto, false) if probe.vtmod => VtmodStart::Checkpoint,
        (VtmodFrom::Auto | VtmodFrom::New, false) => VtmodStart::New {
            blocks: vec![job.vtmod_block.unwrap_or_else(|| default_block(depth))],
            gate: 0.002,
            seed: job.recipe.seed,
        },
    }
}

/// Runs `job`: supervised fine-tuning, from a checkpoint or resumed; returns where the run
/// ended. Checkpoints and `log.jsonl` go to the job's `out`.
pub fn sft(job: SftJob, progress: &dyn Progress) -> Result<TrainerState, TrainError> {
    let setup = &job.setup;
    if job.recipe.batch == 0 || job.recipe.epochs == 0 {
        return Err(refused("--batch and --epochs must be at least 1"));
    }
    let dir = start(setup)?;
    if setup.resume.is_some() && setup.lora.is_some() {
        return Err(refused(
            "--lora-rank starts a LoRA run; a resumed one keeps the adapters it saved",
        ));
    }
    let saved: Option<TrainerState> = match &setup.resume {
        Some(dir) => Some(read_state(dir, "vti train sft")?),
        None => None,
    };
    let probe = Probe::of(&dir)?;
    if setup.resume.is_some() && setup.model.is_some() && !probe.lora {
        return Err(refused(
            "--resume goes on from the checkpoint's own weights; --model goes with it only for a LoRA run's base model",
        ));
    }
    let dtype = dtype(setup, saved.as_ref().and_then(|s| s.dtype.as_deref()));
    let freeze = match (&saved, job.freeze) {
        // A resumed run trains what it trained.
        (Some(s), None) => s.options.freeze,
        (Some(_), Some(_)) => {
            return Err(refused(
                "a resumed run keeps the parts it froze: leave out --freeze",
            ));
        }
        (None, f) => f.unwrap_or_default(),
    };
    let depth = crate::vlm::Config::from_file(&dir.join("config.json"))?
        .vision_config
        .depth;
    let resumed_lora = setup.resume.is_some() && probe.lora;
    let loading = Loading {
        dir: &dir,
        lora: resumed_lora,
        base: setup.model.as_deref().filter(|_| resumed_lora),
        vtmod: sft_vtmod(&job, &probe, depth),
        freeze,
        dtype,
        seed: job.recipe.seed,
    };
    let mut model = load(loading, setup, progress)?;

    let records = crate::io::read_records(&setup.data)?;
    let limit = job.max_length.or(model
        .checkpoint
        .model
        .config()
        .text_config
        .max_position_embeddings);
    let prompt = prompt_text(setup);
    let mut all: Vec<Sample> = Vec::new();
    let mut long = 0;
    progress.start("preparing samples", records.len() as u64);
    for (i, r) in records.iter().enumerate() {
        for s in samples(
            &model.checkpoint,
            r,
            job.target,
            setup.layout,
            &prompt,
            &setup.workdir,
        )? {
            if limit.is_some_and(|l| s.ids.len() > l) {
                long += 1;
            } else {
                all.push(s);
            }
        }
        progress.set(i as u64 + 1);
    }
    progress.finish();
    if long > 0 {
        progress.say(&format!(
            "vti: left out {long} samples longer than {} tokens",
            limit.unwrap_or_default()
        ));
    }
    if all.is_empty() {
        return Err(TrainError::Data("no samples to train on".into()));
    }

    let eval = if setup.eval.is_empty() {
        None
    } else {
        let records = crate::io::read_records(&setup.eval)?;
        let references = records.iter().map(own_texts).collect::<Result<_, _>>()?;
        Some(EvalSet {
            prompts: held_out_prompts(&model, &records, setup)?,
            references,
            meteor: meteor(&setup.meteor, false, progress)?,
            max_new_tokens: 150,
        })
    };
    let (opt, state) = match (&setup.resume, saved) {
        (Some(dir), Some(mut state)) => {
            if state.samples != all.len() {
                return Err(TrainError::Data(format!(
                    "the checkpoint was trained on {} samples, these data give {}",
                    state.samples,
                    all.len()
                )));
            }
            let mut opt = sft::optimiser(&model, &state.options)?;
            load_moments(dir, &mut opt, state.step)?;
            state.options.stop_after = setup.max_steps;
            state.options.recompute = job.recipe.recompute;
            (opt, state)
        }
        _ => {
            let options = SftOptions {
                freeze,
                stop_after: setup.max_steps,
                ..job.recipe.clone()
            };
            let opt = sft::optimiser(&model, &options)?;
            let total = sft::steps_per_epoch(all.len(), options.batch) * options.epochs;
            let state = TrainerState {
                step: 0,
                total_steps: total,
                samples: all.len(),
                options,
                dtype: Some(dtype.as_str().to_string()),
                log: Vec::new(),
            };
            (opt, state)
        }
    };
    let mut log = StepLogFile::create(&setup.out, &state.log)?;
    let run = sft::Run {
        model: &mut model,
        samples: &all,
        opts: state.options.clone(),
        out: setup.out.clone(),
        eval: eval.as_ref(),
    };
    run.train(opt, state, progress, &mut |l| log.append(l))
}

/// The reference model of a GRPO run whose policy started from `dir`.
fn reference(
    job: &GrpoJob,
    policy: &TrainModel,
    (dir, probe, saved): (&Path, &Probe, Option<&GrpoState>),
    dtype: DType,
    progress: &dyn Progress,
) -> Result<Reference, TrainError> {
    let setup = &job.setup;
    if policy.lora.is_some() && job.reference.is_none() {
        // The adapters' base, with VTMod as it started.
        let start = if probe.lora { &policy.lora_base } else { dir };
        let vtmod = match probe.vtmod {
            true => {
                let c = policy.checkpoint.model.config();
                let (hidden, depth) = (c.vision_config.hidden_size, c.vision_config.depth);
                let mut vt = VtMod::load(start, hidden, depth, dtype, &setup.device)?;
                vt.order = setup.order;
                Some(vt)
            }
            false => None,
        };
        return Ok(Reference::Base { vtmod });
    }
    let from = match (&job.reference, saved) {
        (Some(r), _) => r.clone(),
        (None, Some(s)) => s.reference.clone().ok_or_else(|| {
            refused("the resumed run does not say its reference model: give --reference")
        })?,
        (None, None) => dir.to_path_buf(),
    };
    let vtmod = if Probe::of(&from)?.vtmod {
        VtmodStart::Checkpoint
    } else {
        VtmodStart::Off
    };
    let frozen = Freeze {
        vit: true,
        llm: true,
        vtmod: true,
        vtmod_but_gates: false,
    };
    progress.start(&format!("loading the reference {}", from.display()), 0);
    let model = TrainModel::load(&from, dtype, &setup.device, &vtmod, setup.order, frozen)?;
    progress.finish();
    Ok(Reference::Copy(Box::new(model)))
}

/// Runs `job`: VT-GRPO, from a stage-1 checkpoint or resumed from a run's `current`; returns
/// where the run ended. `current/`, `best/` and `log.jsonl` go to the job's `out`.
pub fn grpo(job: GrpoJob, progress: &dyn Progress) -> Result<GrpoState, TrainError> {
    let setup = &job.setup;
    if job.recipe.batch == 0 || job.recipe.epochs == 0 {
        return Err(refused("--batch and --epochs must be at least 1"));
    }
    if job.recipe.group < 2 {
        return Err(refused(
            "--group must be at least 2: advantages compare completions of a prompt",
        ));
    }
    if setup.resume.is_some() && (setup.model.is_some() || setup.lora.is_some()) {
        return Err(refused(
            "--resume goes on with the run's own weights and adapters: leave out --model and --lora-rank",
        ));
    }
    let saved: Option<GrpoState> = match &setup.resume {
        Some(dir) => Some(read_state(dir, "vti train grpo")?),
        None => None,
    };
    let dtype = dtype(setup, saved.as_ref().and_then(|s| s.dtype.as_deref()));
    let mut options = match &saved {
        Some(s) => s.options.clone(),
        None => job.recipe.clone(),
    };
    options.stop_after = setup.max_steps;
    let dir = start(setup)?;
    let probe = Probe::of(&dir)?;
    // A LoRA run's checkpoint (resumed, or a LoRA SFT run's) goes on with its adapters.
    let loading = Loading {
        dir: &dir,
        lora: probe.lora,
        base: None,
        vtmod: if probe.vtmod {
            VtmodStart::Checkpoint
        } else {
            VtmodStart::Off
        },
        freeze: options.freeze,
        dtype,
        seed: options.seed,
    };
    let mut policy = load(loading, setup, progress)?;
    let mut reference = reference(
        &job,
        &policy,
        (&dir, &probe, saved.as_ref()),
        dtype,
        progress,
    )?;

    let records = crate::io::read_records(&setup.data)?;
    if records.is_empty() {
        return Err(TrainError::Data("no records to train on".into()));
    }
    let (references, corpus) = grpo::trajectory_references(&records)?;
    let needs_meteor = options.weights.meteor != 0.0;
    let meteor = if needs_meteor || !setup.eval.is_empty() {
        meteor(&setup.meteor, needs_meteor, progress)?
    } else {
        Err("not needed".into())
    };
    let mut reward = Reward::new(&corpus, meteor.clone().ok(), options.weights);
    reward.extras = options.extras;

    progress.start("preparing prompts", 0);
    let prompt = prompt_text(setup);
    let all = grpo::prompts::prompts(
        &policy,
        &records,
        references,
        setup.layout,
        &prompt,
        &setup.workdir,
        options.temperature,
    )?;
    progress.finish();

    let held = if setup.eval.is_empty() {
        None
    } else {
        let records = crate::io::read_records(&setup.eval)?;
        let (references, _) = grpo::trajectory_references(&records)?;
        Some(HeldOut {
            set: EvalSet {
                prompts: held_out_prompts(&policy, &records, setup)?,
                references,
                meteor,
                max_new_tokens: options.max_new_tokens,
            },
            routes: records
                .iter()
                .map(|r| r.route().unwrap_or_default())
                .collect(),
        })
    };

    let mut opt = grpo::optimiser(&policy, &options)?;
    let state = match saved {
        Some(mut state) => {
            if state.prompts != all.len() {
                return Err(TrainError::Data(format!(
                    "the run was trained on {} prompts, these data give {}",
                    state.prompts,
                    all.len()
                )));
            }
            load_moments(&dir, &mut opt, state.step)?;
            state.options.stop_after = setup.max_steps;
            state
        }
        None => {
            let mut s = GrpoState::new(all.len(), options);
            let reference = job.reference.as_ref().unwrap_or(&dir);
            s.reference = Some(std::path::absolute(reference).map_err(|e| TrainError::Io {
                path: reference.clone(),
                message: e.to_string(),
            })?);
            s.dtype = Some(dtype.as_str().to_string());
            s
        }
    };
    let mut log = StepLogFile::create(&setup.out, &state.log)?;
    let run = grpo::Run {
        policy: &mut policy,
        reference: &mut reference,
        prompts: &all,
        reward: &reward,
        out: setup.out.clone(),
        eval: held.as_ref(),
    };
    run.train(opt, state, progress, &mut |l| log.append(l))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    /// Progress that keeps the lines said.
    #[derive(Default)]
    struct Said(RefCell<Vec<String>>);

    impl Progress for Said {
        fn start(&self, _: &str, _: u64) {}
        fn set(&self, _: u64) {}
        fn say(&self, line: &str) {
            self.0.borrow_mut().push(line.to_string());
        }
        fn finish(&self) {}
    }

    fn setup() -> Setup {
        Setup {
            data: Vec::new(),
            model: Some("nowhere".into()),
            resume: None,
            out: "out".into(),
            lora: None,
            layout: Layout::default(),
            prompt: None,
            order: Order::Reference,
            eval: Vec::new(),
            meteor: MeteorData {
                found: Err("no meteor/ in the data directory".into()),
                cache: None,
            },
            device: Device::Cpu,
            dtype: None,
            workdir: "w".into(),
            max_steps: None,
        }
    }

    #[test]
    fn missing_meteor_data_is_said_once_unless_the_reward_needs_it() {
        let said = Said::default();
        let data = setup().meteor;
        let Err(e) = meteor(&data, true, &said) else {
            panic!("the reward needs METEOR")
        };
        assert!(
            e.to_string()
                .contains("METEOR is part of the reward but no meteor/"),
            "{e}"
        );
        let Ok(Err(why)) = meteor(&data, false, &said) else {
            panic!("the held-out scores go on without METEOR")
        };
        assert_eq!(why, "no meteor/ in the data directory");
        let lines = said.0.borrow();
        assert_eq!(lines.len(), 1);
        assert!(
            lines[0].contains("left out of the held-out scores"),
            "{lines:?}"
        );
    }

    #[test]
    fn the_precision_is_the_one_asked_for_else_the_runs_else_the_devices() {
        let mut s = setup();
        assert_eq!(dtype(&s, None), DType::F32);
        assert_eq!(dtype(&s, Some("bf16")), DType::BF16);
        s.dtype = Some(DType::F32);
        assert_eq!(dtype(&s, Some("bf16")), DType::F32);
    }

    #[test]
    fn a_new_sft_run_gets_a_new_vtmod_unless_the_checkpoint_has_one() {
        let job = |vtmod, resume: bool| SftJob {
            setup: Setup {
                resume: resume.then(|| "ckpt".into()),
                ..setup()
            },
            recipe: SftOptions::default(),
            freeze: None,
            vtmod,
            vtmod_block: None,
            target: Target::Auto,
            max_length: None,
        };
        let probe = |vtmod| Probe {
            vtmod,
            lora: false,
            moments: true,
            state: true,
        };
        let new = VtmodStart::New {
            blocks: vec![7],
            gate: 0.002,
            seed: 42,
        };
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::Auto, false), &probe(true), 27),
            VtmodStart::Checkpoint
        );
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::Auto, false), &probe(false), 27),
            new
        );
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::New, false), &probe(true), 27),
            new
        );
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::Off, false), &probe(true), 27),
            VtmodStart::Off
        );
        // A resumed run goes on with what it saved, whatever is asked.
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::New, true), &probe(false), 27),
            VtmodStart::Off
        );
        assert_eq!(
            sft_vtmod(&job(VtmodFrom::New, true), &probe(true), 27),
            VtmodStart::Checkpoint
        );
    }

    #[test]
    fn recipes_that_cannot_run_are_refused_before_anything_is_read() {
        let sft_job = SftJob {
            setup: setup(),
            recipe: SftOptions {
                batch: 0,
                ..SftOptions::default()
            },
            freeze: None,
            vtmod: VtmodFrom::Auto,
            vtmod_block: None,
            target: Target::Auto,
            max_length: None,
        };
        let e = sft(sft_job, &Said::default()).unwrap_err().to_string();
        assert!(e.contains("--batch and --epochs must be at least 1"), "{e}");
        let grpo_job = GrpoJob {
            setup: setup(),
            recipe: GrpoOptions {
                group: 1,
                ..GrpoOptions::default()
            },
            reference: None,
        };
        let e = grpo(grpo_job, &Said::default()).unwrap_err().to_string();
        assert!(e.contains("--group must be at least 2"), "{e}");
        let e = sft(
            SftJob {
                setup: setup(),
                recipe: SftOptions::default(),
                freeze: None,
                vtmod: VtmodFrom::Auto,
                vtmod_block: None,
                target: Target::Auto,
                max_length: None,
            },
            &Said::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("nowhere: is not a checkpoint folder"), "{e}");
    }
}

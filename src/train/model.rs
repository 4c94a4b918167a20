//! The model being trained: Qwen3-VL with VTMod, its tensors split into trained variables and
//! frozen constants by part, and written back as a checkpoint.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use candle_nn::var_builder::SimpleBackend;

use super::TrainError;
use super::lora::{self, Adapter, LoraSpec};
use super::save::{self, Contents};
use super::weights::{Layered, Registry, Source, builder, vtmod_draw};
use crate::vlm::checkpoint::Checkpoint;
use crate::vlm::model::{Qwen3Vl, safetensors_files};
use crate::vlm::vtmod::{Order, VtMod};
use crate::vlm::{Config, VlmError};

/// Parts of the model that do not train.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Freeze {
    /// The vision tower and its mergers (`model.visual.*`).
    pub vit: bool,
    /// The text decoder and its head (`model.language_model.*`, `lm_head.*`).
    pub llm: bool,
    /// VTMod's encoder and modulators.
    pub vtmod: bool,
    /// Of VTMod only the gates train (VT-GRPO): the encoder and the modulators' projection and
    /// LayerNorm are frozen.
    #[serde(default)]
    pub vtmod_but_gates: bool,
}

/// Where VTMod starts.
#[derive(Debug, Clone, PartialEq)]
pub enum VtmodStart {
    /// No VTMod: the model sees frames only.
    Off,
    /// The checkpoint's `vp_encoder.pt` and `vp_adapters.pt`.
    Checkpoint,
    /// New modules as the authors initialise them, a modulator after each of `blocks`.
    New {
        /// 0-based blocks of the vision tower.
        blocks: Vec<usize>,
        /// Every gate element's start (the authors': 0.002).
        gate: f32,
        /// Seeds the draw.
        seed: u64,
    },
}

/// The safetensors files of the checkpoint in `dir`, read tensor by tensor.
fn stored(dir: &Path) -> Result<Box<dyn SimpleBackend>, TrainError> {
    let files =
        crate::vlm::tensor_files::TensorFiles::open(&safetensors_files(dir)?).map_err(|e| {
            VlmError::Weights {
                dir: dir.into(),
                message: crate::vlm::plain(&e),
            }
        })?;
    Ok(Box::new(files))
}

/// Whether `name` (in `vp_adapters.pt` or as [`TrainModel::trainable`] names it) is a gate.
pub fn is_gate(name: &str) -> bool {
    name == "gate" || name.ends_with(".gate")
}

/// The block a new VTMod modulates in a tower of `depth` blocks: the authors' 7 (of 27), or the
/// block as deep for towers of 8 blocks or fewer.
pub fn default_block(depth: usize) -> usize {
    if depth > 7 { 7 } else { depth * 7 / 27 }
}

/// Qwen3-VL and VTMod with their tensors, ready to train.
pub struct TrainModel {
    /// The model, VTMod, processor and tokenizer (the speaker's own code runs on them).
    pub checkpoint: Checkpoint,
    /// The model's tensors.
    pub base: Registry,
    /// VTMod's encoder and modulators' tensors, when in use.
    pub vtmod: Option<(Registry, Registry)>,
    /// The folder the model came from (configuration and tokenizer files are copied from it).
    pub source: PathBuf,
    /// LoRA adapters on the decoder, when attached.
    pub lora: Option<(LoraSpec, Vec<Adapter>)>,
    /// The folder with the decoder's unmerged weights, which LoRA adapters update: `source`,
    /// or the base model of a resumed LoRA run.
    pub lora_base: PathBuf,
}

impl TrainModel {
    /// Loads the checkpoint in `dir` in `dtype` on `device`, with VTMod from `vtmod`, every part
    /// but the `freeze`d ones trainable.
    pub fn load(
        dir: &Path,
        dtype: DType,
        device: &Device,
        vtmod: &VtmodStart,
        order: Order,
        freeze: Freeze,
    ) -> Result<TrainModel, TrainError> {
        Self::load_from(dir, stored(dir)?, dtype, device, vtmod, order, freeze)
    }

    /// Resumes the LoRA run whose checkpoint is `dir`: every tensor from the checkpoint but the
    /// adapted layers' weights, which come unmerged from the base model the adapters record
    /// (or from `base` if given), and the adapters from `dir/adapter`.
    pub fn resume_lora(
        dir: &Path,
        base: Option<&Path>,
        dtype: DType,
        device: &Device,
        vtmod: &VtmodStart,
        order: Order,
        freeze: Freeze,
    ) -> Result<TrainModel, TrainError> {
        let (spec, recorded, saved) = lora::read(dir)?;
        let base = base.map(Path::to_path_buf).unwrap_or(recorded);
        if !base.join("config.json").is_file() {
            return Err(TrainError::Options(format!(
                "the base model of this LoRA run, {}, is not there: give its folder with --model",
                base.display()
            )));
        }
        let config = Config::from_file(&dir.join("config.json"))?;
        let layered = Layered {
            top: stored(&base)?,
            names: lora::adapted_weights(&spec, config.text_config.num_hidden_layers)
                .into_iter()
                .collect(),
            bottom: stored(dir)?,
        };
        let mut model =
            Self::load_from(dir, Box::new(layered), dtype, device, vtmod, order, freeze)?;
        let m = &mut model.checkpoint.model;
        let (device, dtype) = (m.device(), m.text.embed_dtype());
        let adapters = lora::attach(m, &spec, 0, Some(&saved), dtype, &device)?;
        model.lora = Some((spec, adapters));
        model.lora_base = base;
        Ok(model)
    }

    fn load_from(
        dir: &Path,
        files: Box<dyn SimpleBackend>,
        dtype: DType,
        device: &Device,
        vtmod: &VtmodStart,
        order: Order,
        freeze: Freeze,
    ) -> Result<TrainModel, TrainError> {
        let weights = |message: String| VlmError::Weights {
            dir: dir.into(),
            message,
        };
        let config = Config::from_file(&dir.join("config.json"))?;
        let (vb, base) = builder(
            Source::Files(files),
            move |name| {
                if name.starts_with("model.visual.") {
                    !freeze.vit
                } else {
                    !freeze.llm
                }
            },
            dtype,
            device,
        );
        let model = Qwen3Vl::from_var_builder(vb, config.clone())
            .map_err(|e| weights(crate::vlm::plain(&e)))?;
        let hidden = config.vision_config.hidden_size;
        let depth = config.vision_config.depth;
        let encoder_trains = move |_: &str| !freeze.vtmod && !freeze.vtmod_but_gates;
        let adapter_trains =
            move |name: &str| !freeze.vtmod && (!freeze.vtmod_but_gates || is_gate(name));
        let (module, registries) = match vtmod {
            VtmodStart::Off => (None, None),
            VtmodStart::Checkpoint => {
                let pth = |name: &str| -> Result<Box<dyn SimpleBackend>, TrainError> {
                    let path = dir.join(name);
                    let t = candle_core::pickle::PthTensors::new(&path, None).map_err(|e| {
                        VlmError::Weights {
                            dir: path.clone(),
                            message: crate::vlm::plain(&e),
                        }
                    })?;
                    Ok(Box::new(t))
                };
                // The blocks are read from the checkpoint as the speaker reads them.
                let blocks: Vec<usize> = VtMod::load(dir, hidden, depth, DType::F32, &Device::Cpu)?
                    .adapters
                    .iter()
                    .map(|(b, _)| *b)
                    .collect();
                let (evb, enc) = builder(
                    Source::Files(pth("vp_encoder.pt")?),
                    encoder_trains,
                    dtype,
                    device,
                );
                let (avb, ad) = builder(
                    Source::Files(pth("vp_adapters.pt")?),
                    adapter_trains,
                    dtype,
                    device,
                );
                let vt = VtMod::build(evb, avb, &blocks, hidden, order)
                    .map_err(|e| weights(crate::vlm::plain(&e)))?;
                (Some(vt), Some((enc, ad)))
            }
            VtmodStart::New { blocks, gate, seed } => {
                if let Some(b) = blocks.iter().find(|&&b| b >= depth) {
                    return Err(TrainError::Options(format!(
                        "VTMod block {b} does not exist: the vision tower has {depth} blocks (0 to {})",
                        depth - 1
                    )));
                }
                let draw = |s: u64| Source::Random {
                    draw: vtmod_draw(*gate),
                    seed: s,
                };
                let (evb, enc) = builder(draw(*seed), encoder_trains, dtype, device);
                let (avb, ad) = builder(draw(seed.wrapping_add(1)), adapter_trains, dtype, device);
                let vt = VtMod::build(evb, avb, blocks, hidden, order)?;
                (Some(vt), Some((enc, ad)))
            }
        };
        let checkpoint = Checkpoint::assemble(dir, model, module)?;
        Ok(TrainModel {
            checkpoint,
            base: base.clone(),
            vtmod: registries,
            source: dir.to_path_buf(),
            lora: None,
            lora_base: dir.to_path_buf(),
        })
    }

    /// Attaches LoRA adapters (`spec`, drawn with `seed`) to the decoder, whose own weights must
    /// be frozen.
    pub fn attach_lora(&mut self, spec: LoraSpec, seed: u64) -> Result<(), TrainError> {
        if self
            .base
            .trainable()
            .iter()
            .any(|(n, _)| n.starts_with("model.language_model."))
        {
            return Err(TrainError::Options(
                "LoRA trains adapters on a frozen decoder (add --freeze llm)".into(),
            ));
        }
        let m = &mut self.checkpoint.model;
        let (device, dtype) = (m.device(), m.text.embed_dtype());
        let adapters = lora::attach(m, &spec, seed, None, dtype, &device)?;
        self.lora = Some((spec, adapters));
        Ok(())
    }

    /// Takes the LoRA updates off the decoder's layers, leaving the base model, and returns
    /// them for [`TrainModel::lora_on`]. VT-GRPO's reference in a LoRA run is the policy with
    /// its adapters off.
    pub fn lora_off(&mut self) -> Vec<Option<crate::vlm::nn::Lora>> {
        let layers = self.checkpoint.model.text.linears_mut();
        layers.into_iter().map(|(_, l)| l.lora.take()).collect()
    }

    /// Puts back the updates [`TrainModel::lora_off`] took.
    pub fn lora_on(&mut self, taken: Vec<Option<crate::vlm::nn::Lora>>) {
        for ((_, l), lora) in self
            .checkpoint
            .model
            .text
            .linears_mut()
            .into_iter()
            .zip(taken)
        {
            l.lora = lora;
        }
    }

    /// Every trained variable with its group: 0 for the model (and LoRA), 1 for VTMod.
    pub fn trainable(&self) -> Vec<(String, candle_core::Var, usize)> {
        let mut out: Vec<_> = self
            .base
            .trainable()
            .into_iter()
            .map(|(n, v)| (n, v, 0))
            .collect();
        if let Some((_, adapters)) = &self.lora {
            for a in adapters {
                out.push((format!("{}.lora_A.weight", a.module), a.a.clone(), 0));
                out.push((format!("{}.lora_B.weight", a.module), a.b.clone(), 0));
            }
        }
        if let Some((enc, ad)) = &self.vtmod {
            out.extend(
                enc.trainable()
                    .into_iter()
                    .map(|(n, v)| (format!("vp_encoder.{n}"), v, 1)),
            );
            out.extend(
                ad.trainable()
                    .into_iter()
                    .map(|(n, v)| (format!("vp_adapters.{n}"), v, 1)),
            );
        }
        out
    }

    /// Writes the model as a checkpoint folder `dest`, with `state` and `files` beside it.
    pub fn save(
        &self,
        dest: &Path,
        state: Vec<(String, candle_core::Tensor)>,
        files: Vec<(String, String)>,
    ) -> Result<(), TrainError> {
        let (model, adapters) = match &self.lora {
            Some((spec, adapters)) => (
                lora::merged(self.base.tensors(), adapters, spec)?,
                Some((
                    lora::peft_tensors(adapters),
                    spec.peft_config(&std::path::absolute(&self.lora_base).map_err(|e| {
                        TrainError::Io {
                            path: self.lora_base.clone(),
                            message: e.to_string(),
                        }
                    })?),
                )),
            ),
            None => (self.base.tensors(), None),
        };
        save::save(
            dest,
            &Contents {
                model,
                adapters,
                vtmod: self.vtmod.as_ref().map(|(e, a)| (e.tensors(), a.tensors())),
                companions_from: &self.source,
                state,
                files,
                shard_bytes: save::SHARD_BYTES,
            },
        )
    }
}

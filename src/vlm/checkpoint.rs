//! A checkpoint folder loaded whole: the model, VTMod when it is there or wanted, the image
//! processor and the tokenizer. The speaker and the trainer start from the same one.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};

use super::VlmError;
use super::model::Qwen3Vl;
use super::processor::ImageProcessor;
use super::prompt::Tokenizer;
use super::vtmod::{Order, VtMod};

/// Whether the masks go through VTMod.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum UseVtmod {
    /// When the checkpoint has `vp_encoder.pt` and `vp_adapters.pt`.
    #[default]
    Auto,
    /// Always (an error without the weights).
    On,
    /// Never: the model sees the frames only.
    Off,
}

/// Everything a checkpoint folder holds, loaded.
pub struct Checkpoint {
    /// Qwen3-VL.
    pub model: Qwen3Vl,
    /// VTMod, when in use.
    pub vtmod: Option<VtMod>,
    /// How images become patches.
    pub processor: ImageProcessor,
    /// The tokenizer and the chat prompt's special tokens.
    pub tokenizer: Tokenizer,
    /// The folder.
    pub dir: PathBuf,
}

impl Checkpoint {
    /// Loads the checkpoint in `dir` in `dtype` on `device`; VTMod as `vtmod` says, its features
    /// meeting the tokens in `order`.
    pub fn load(
        dir: &Path,
        dtype: DType,
        device: &Device,
        vtmod: UseVtmod,
        order: Order,
    ) -> Result<Checkpoint, VlmError> {
        let model = Qwen3Vl::load(dir, dtype, device)?;
        let wanted = match vtmod {
            UseVtmod::Off => false,
            UseVtmod::On => true,
            UseVtmod::Auto => VtMod::in_folder(dir)?,
        };
        let vtmod = if wanted {
            let v = &model.config().vision_config;
            let mut vt = VtMod::load(dir, v.hidden_size, v.depth, dtype, device)?;
            vt.order = order;
            Some(vt)
        } else {
            None
        };
        Self::assemble(dir, model, vtmod)
    }

    /// A checkpoint of `model` and `vtmod` as built by the caller (the trainer builds them from
    /// its own tensors), with the tokenizer and image processor of `dir`.
    pub fn assemble(
        dir: &Path,
        model: Qwen3Vl,
        vtmod: Option<VtMod>,
    ) -> Result<Checkpoint, VlmError> {
        let tokenizer = Tokenizer::for_checkpoint(dir, model.config())?;
        let processor = ImageProcessor::for_checkpoint(dir, &model.config().vision_config)?;
        Ok(Checkpoint {
            model,
            vtmod,
            processor,
            tokenizer,
            dir: dir.to_path_buf(),
        })
    }

    /// The folder's name (what records name the speaker by).
    pub fn name(&self) -> String {
        self.dir
            .canonicalize()
            .unwrap_or_else(|_| self.dir.clone())
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }
}

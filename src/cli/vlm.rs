//! The instruction model's options, shared by `vti describe` and `vti video`.

use std::path::PathBuf;

use anyhow::Context;

use crate::speaker::vlm::{Frames, R2R_PROMPT, RXR_PROMPT, UseVtmod, VlmOptions, VlmSpeaker};
use crate::vlm::generate::Sampling;
use crate::vlm::vtmod::Order;

/// Which speaker writes the instructions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum SpeakerArg {
    /// Deterministic template speaker; no model needed.
    Builtin,
    /// A Qwen3-VL checkpoint (--model), with VTMod when it has one.
    Vlm,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum DTypeArg {
    /// 32-bit floats (CPU default).
    F32,
    /// bfloat16 (CUDA default; half the memory).
    Bf16,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum DeviceArg {
    /// The CPU.
    Cpu,
    /// The first CUDA GPU (a build with `--features cuda`).
    Cuda,
}

#[derive(Debug, Clone, clap::Args)]
pub(super) struct VlmArgs {
    /// The checkpoint folder (--speaker vlm).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Where the model runs.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// Weights' precision [cpu: f32, cuda: bf16].
    #[arg(long, value_enum)]
    dtype: Option<DTypeArg>,
    /// Whether the masks go through VTMod.
    #[arg(long, value_enum, default_value = "auto")]
    vtmod: UseVtmod,
    /// How VTMod's mask features meet the vision tokens (reference: as the released weights).
    #[arg(long, value_enum, default_value = "reference")]
    token_order: Order,
    /// Which frames the model sees.
    #[arg(long, value_enum, default_value = "overlay")]
    frames: Frames,
    /// The instruction-writer prompt, from a file, instead of vti's for the style.
    #[arg(long, value_name = "FILE")]
    prompt_file: Option<PathBuf>,
    /// Sampling temperature; 0 decodes greedily.
    #[arg(long, value_name = "T", default_value_t = 0.0)]
    temperature: f64,
    /// Nucleus sampling mass.
    #[arg(long, value_name = "P", default_value_t = 0.9)]
    top_p: f64,
    /// Seeds the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The most tokens of an instruction.
    #[arg(long, value_name = "N", default_value_t = 150)]
    max_new_tokens: usize,
    /// Resize frames to at most this many pixels (default: the checkpoint's limit, 4096x4096 for
    /// Qwen3-VL). The authors' panoramas have 294912 (768x384).
    #[arg(long, value_name = "N")]
    max_pixels: Option<usize>,
}

/// A loaded model with the prompt to give it.
pub(super) struct Vlm {
    pub(super) speaker: VlmSpeaker,
    prompt: Option<String>,
}

impl Vlm {
    /// The prompt for records of `style` (`r2r` or `rxr`).
    pub(super) fn prompt(&self, style: &str) -> &str {
        match (&self.prompt, style) {
            (Some(p), _) => p,
            (None, "rxr") => RXR_PROMPT,
            (None, _) => R2R_PROMPT,
        }
    }
}

impl VlmArgs {
    /// Loads the model named by --model.
    pub(super) fn load(&self) -> anyhow::Result<Vlm> {
        let dir = self
            .model
            .as_ref()
            .context("--speaker vlm needs --model DIR, a Qwen3-VL checkpoint folder")?;
        if !(self.top_p > 0.0 && self.top_p <= 1.0) || !self.temperature.is_finite() {
            anyhow::bail!("--top-p must be in (0, 1] and --temperature a number");
        }
        if self.max_new_tokens == 0 {
            anyhow::bail!("--max-new-tokens must be at least 1");
        }
        if self.max_pixels.is_some_and(|n| n < 1024) {
            anyhow::bail!("--max-pixels must be at least 1024 (32x32)");
        }
        let device = match self.device {
            DeviceArg::Cpu => candle_core::Device::Cpu,
            DeviceArg::Cuda => candle_core::Device::new_cuda(0).context(
                "cannot use CUDA (vti must be built with --features cuda, on a machine with a GPU)",
            )?,
        };
        let dtype = match self.dtype.unwrap_or(match self.device {
            DeviceArg::Cpu => DTypeArg::F32,
            DeviceArg::Cuda => DTypeArg::Bf16,
        }) {
            DTypeArg::F32 => candle_core::DType::F32,
            DTypeArg::Bf16 => candle_core::DType::BF16,
        };
        let prompt = match &self.prompt_file {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read the prompt {}", p.display()))?;
                if text.trim().is_empty() {
                    anyhow::bail!("the prompt {} is empty", p.display());
                }
                Some(text.trim_end().to_string())
            }
            None => None,
        };
        let opts = VlmOptions {
            dtype,
            device,
            vtmod: self.vtmod,
            order: self.token_order,
            frames: self.frames,
            sampling: Sampling {
                temperature: self.temperature,
                top_p: self.top_p,
                seed: self.seed,
                max_new_tokens: self.max_new_tokens,
            },
            max_pixels: self.max_pixels,
        };
        let bar = crate::progress::spinner(&format!("loading {}", dir.display()));
        let speaker = VlmSpeaker::load(dir, opts);
        bar.finish_and_clear();
        Ok(Vlm {
            speaker: speaker?,
            prompt,
        })
    }
}

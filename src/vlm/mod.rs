//! The instruction model: Qwen3-VL (vision tower and Qwen3 text decoder) with the VTMod adapter,
//! on candle, loading Hugging Face checkpoints by tensor name.
//!
//! - [`config`]: the checkpoint's `config.json`;
//! - [`nn`]: the layers, in differentiable ops so that the model can be trained, switching to
//!   the CPU kernels of [`elementwise`] and [`matvec`] where nothing needs a gradient;
//! - [`chunked`]: attention in chunks, with a backward pass that recomputes its scores;
//! - [`processor`]: images to patches;
//! - [`prompt`]: the tokenizer and the chat prompt;
//! - [`generate`]: greedy and sampled decoding;
//! - [`vision`]: the vision tower with its DeepStack taps and a hook after every block;
//! - [`text`]: the text decoder with interleaved multimodal RoPE and a KV cache;
//! - [`model`]: both joined: image tokens, position ids, logits;
//! - [`vtmod`]: the VTP encoder and the gated modulator.

pub mod checkpoint;
pub mod chunked;
pub mod config;
pub mod elementwise;
pub mod fast_paths;
pub mod generate;
pub mod matvec;
pub mod model;
pub mod nn;
pub mod processor;
pub mod prompt;
pub mod resize;
pub mod tensor_files;
pub mod text;
pub mod vision;
pub mod vtmod;

use std::path::PathBuf;

pub use config::Config;
pub use model::{Image, Qwen3Vl};

/// Errors of the instruction model.
#[derive(Debug, thiserror::Error)]
pub enum VlmError {
    /// `config.json` is missing, malformed or inconsistent.
    #[error("{}: {message}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The checkpoint's tensors are missing or do not fit the configuration.
    #[error("{}: {message}", dir.display())]
    Weights {
        /// The checkpoint folder.
        dir: PathBuf,
        /// Which tensor, and how.
        message: String,
    },
    /// The inputs do not fit the model or its limits.
    #[error("{0}")]
    Input(String),
    /// A tensor operation failed.
    #[error("tensor operation failed: {}", plain(.0))]
    Tensor(#[from] candle_core::Error),
}

/// candle's message without the backtrace candle adds when `RUST_BACKTRACE` is set, so that an
/// error stays one line.
pub fn plain(e: &candle_core::Error) -> String {
    match e {
        candle_core::Error::WithBacktrace { inner, .. } => plain(inner),
        other => other.to_string(),
    }
}

/// The largest absolute difference between two tensors of one shape, for tests.
#[cfg(test)]
pub(crate) fn max_diff(a: &candle_core::Tensor, b: &candle_core::Tensor) -> f32 {
    (a - b)
        .and_then(|d| {
            d.abs()?
                .max_all()?
                .to_dtype(candle_core::DType::F32)?
                .to_scalar::<f32>()
        })
        .expect("tensors of one shape")
}

//! Training the instruction model with vti itself: supervised fine-tuning (the paper's stage 1)
//! and VT-GRPO (stage 2) on candle, from a Hub-layout checkpoint or from random weights, writing
//! checkpoints in the layout it reads.
//!
//! - [`weights`]: the model's tensors as trainable variables or frozen constants;
//! - [`init`]: a new checkpoint with random weights from a `config.json`;
//! - [`model`]: the model being trained, split into trained and frozen parts;
//! - [`lora`]: low-rank adapters on the decoder, merged on export;
//! - [`data`]: training samples from records (the inference prompt plus the target);
//! - [`optim`]: AdamW with parameter groups, the learning-rate schedule, gradient clipping;
//! - [`save`]: checkpoints (sharded safetensors, the configuration files, VTMod's `.pt` files);
//! - [`checkpoint`]: what a training run adds to them (probing, trainer state, the optimiser's
//!   moments, the step log), for both trainers;
//! - [`pt`]: PyTorch state-dict files;
//! - [`sft`]: the training loop;
//! - [`recompute`]: the backward pass block by block, recomputing activations;
//! - [`curve`]: the loss curve as a picture;
//! - [`reward`]: VT-GRPO's reward, the weighted metrics of a completion;
//! - [`objective`]: VT-GRPO's loss for a group of completions;
//! - [`grpo`]: VT-GRPO: rollouts, one group's update completion by completion, the run;
//! - [`run`]: a whole run of either trainer from resolved options (what `vti train` calls).

pub mod checkpoint;
pub mod curve;
pub mod data;
pub mod grpo;
pub mod init;
pub mod lora;
pub mod model;
pub mod objective;
pub mod optim;
pub mod pt;
pub mod recompute;
pub mod reward;
pub mod run;
pub mod save;
pub mod sft;
pub mod weights;

use std::path::PathBuf;

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The data cannot be trained on.
    #[error("{0}")]
    Data(String),
    /// The options do not fit together or the model.
    #[error("{0}")]
    Options(String),
    /// The loss is not a finite number.
    #[error("step {step}: the loss is {loss}; lower the learning rate or check the data")]
    NonFinite {
        /// The optimiser step.
        step: usize,
        /// The loss.
        loss: f32,
    },
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Records or their keyframes could not be read.
    #[error(transparent)]
    Input(#[from] crate::Error),
    /// The model failed.
    #[error(transparent)]
    Model(#[from] crate::vlm::VlmError),
    /// A tensor operation failed.
    #[error("tensor operation failed: {}", crate::vlm::plain(.0))]
    Tensor(#[from] candle_core::Error),
}

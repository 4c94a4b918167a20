//! vti: from a first-person walk through a building to a navigation instruction.
//!
//! The library behind the `vti` command. Each pipeline stage is a module that works on
//! [`record::Record`]s, the JSON Lines records that flow between subcommands:
//!
//! - [`datasets`]: R2R-CE / RxR-CE episodes to records.
//! - [`track`]: videos to camera paths and pseudo-actions.
//! - [`edtc`]: event-driven trajectory compression to keyframes.
//! - [`vtp`]: visual trajectory prompts drawn on keyframes ([`views`]: simulator frames on disk).
//! - [`speaker`]: instructions from the events.
//! - [`vlm`]: the instruction model, Qwen3-VL with VTMod, on candle.
//! - [`metrics`]: BLEU, METEOR, ROUGE-L, CIDEr-D and SPICE as the coco-caption toolkit computes them.
//!
//! The [`cli`] module holds the command-line front end; nothing else prints.

#![deny(missing_docs)]

pub mod actions;
pub mod cli;
pub mod datasets;
pub mod edtc;
pub mod error;
pub mod features;
pub mod geometry;
pub mod io;
pub mod metrics;
pub mod onnx;
pub mod parallel;
pub mod progress;
pub mod record;
pub mod speaker;
pub mod synth;
pub mod track;
pub mod video;
pub mod views;
pub mod vlm;
pub mod vtp;
pub mod workdir;

pub use error::{Error, Result};

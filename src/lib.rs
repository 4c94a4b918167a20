//! vti: from a first-person walk through a building to a navigation instruction.
//!
//! # Architecture
//!
//! The method is a chain of **stages**, each a library value implementing [`stage::Stage`]: it
//! is configured once and applied to one [`record::Record`] at a time, filling its own fields and
//! keeping all others. Records are the JSON Lines lines that flow between subcommands; binary
//! artefacts (frames, depth maps, overlays, masks) are files in the work directory
//! ([`workdir`]), named in the record by relative paths.
//!
//! ```text
//!  video ──track──▶ steps (camera poses, pseudo-actions)          track.rs, perception/
//!  dataset ─import─▶ steps (agent poses, GT actions), references   datasets/
//!  synth ──────────▶ video + truth, steps                          synth/
//!        ──keyframes (EDTC)──▶ events, keyframes                   edtc.rs
//!        ──keyframe images──▶ keyframes[].image, .depth            keyframe_images.rs
//!        ──views──▶ keyframes[].image, .depth, .left, .right        views.rs (simulator frames)
//!        ──render (VTP)──▶ keyframes[].overlay, .mask              vtp/
//!        ──describe──▶ instruction, speaker                        speaker/ (builtin, vlm/, api)
//!        ──filter──▶ quality (a judge's score)                     judge.rs
//!        ──eval──▶ BLEU, METEOR, ROUGE-L, CIDEr-D, SPICE           metrics/
//!        ──report, humaneval──▶ static HTML pages for people       report/
//! ```
//!
//! | stage | type | where |
//! |---|---|---|
//! | track a video | [`track::Track`] | `src/track.rs`, odometry and models in `src/perception/` |
//! | import R2R-CE / RxR-CE | [`datasets::vlnce::import`] (a source of records) | `src/datasets/vlnce.rs` |
//! | synthetic tour | [`synth::Synthesize`] | `src/synth/` |
//! | EDTC | [`edtc::Compress`] | `src/edtc.rs` |
//! | keyframe images | [`keyframe_images::KeyframeImages`] | `src/keyframe_images.rs` |
//! | simulator views | [`views::AttachViews`] | `src/views.rs` |
//! | prompts | [`vtp::Render`] | `src/vtp/` |
//! | instructions | [`speaker::Describe`] with a [`speaker::Speaker`] | `src/speaker/`, the model in `src/vlm/`, its inputs in `src/model_inputs.rs` |
//! | quality filtering (a judge model's scores) | [`judge::Judge`] | `src/judge.rs`, `vti filter` |
//! | the method's chain, video to instruction | [`method::Method`] | `src/method.rs`, `vti video` |
//! | many videos, sharded and resumable (not a stage: it runs the chain per item) | [`batch::run`] | `src/batch/`, `vti batch` |
//! | HTML report, human-evaluation sheet (not stages: they read finished records) | [`report::write`], [`report::humaneval`] | `src/report/`, `vti report`, `vti humaneval` |
//! | supervised fine-tuning (not a stage: it reads all records at once) | [`train::run::sft`] | `src/train/` (`sft.rs`, `run.rs`, `checkpoint.rs`), `vti train sft` |
//! | VT-GRPO | [`train::run::grpo`] | `src/train/grpo/`, `vti train grpo` |
//! | serving the model over an OpenAI-compatible API (not a stage: it answers requests) | [`serve::run`] | `src/serve/`, `vti serve` |
//!
//! Work that spreads over threads (metrics, API requests, a batch's videos) goes through the one
//! bounded pool of [`parallel`], sized by `--threads`.
//!
//! The [`stage::Runner`] reads inputs in order (record files, or videos as seed records),
//! applies a [`stage::Pipeline`] to each, and reports a record that fails without stopping the
//! others. `vti video` is the same stages in one process as `vti keyframes | vti render |
//! vti describe`, with the same results. Both readings of the method, `paper` and `reference`,
//! are parameters of the stages ([`preset`]).
//!
//! Dependencies point one way: the command line ([`cli`], which alone looks at flags,
//! environment variables and the per-user data directory, and alone prints) → stages → records,
//! [`geometry`], [`video`]. The library takes paths and reports progress through
//! [`stage::Progress`].

#![deny(missing_docs)]

pub mod actions;
pub mod allocator;
pub mod batch;
pub mod bitmap_font;
pub mod build_info;
pub mod cli;
pub mod datasets;
pub mod edtc;
pub mod error;
pub mod features;
pub mod geometry;
pub mod io;
pub mod judge;
pub mod keyframe_images;
pub mod method;
pub mod metrics;
pub mod model_inputs;
pub mod npy;
pub mod number_words;
pub mod openai;
pub mod parallel;
pub mod perception;
pub mod preset;
pub mod record;
pub mod report;
pub mod rng;
pub mod route;
pub mod serve;
pub mod speaker;
pub mod stage;
pub mod style;
pub mod synth;
pub mod track;
pub mod train;
pub mod video;
pub mod views;
pub mod vlm;
pub mod vtp;
pub mod workdir;

pub use error::{Error, Result};

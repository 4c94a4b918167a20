//! The integration tests, one module per area, in one test binary (each binary links the whole
//! native stack, FFmpeg, OpenCV and candle, so one links once). They run the `vti` binary on
//! inputs the project makes itself: synthetic tours with exact truth, tiny ONNX models, a tiny
//! random Qwen3-VL checkpoint, the metric toolkit's golden numbers; the pages `vti report` and
//! `vti humaneval` write are opened in a real headless Chromium (`webdriver`). The Qwen3-VL
//! parity tests, which have a CUDA-only part, are the separate target `qwen3vl_parity`.

mod common;

mod api;
mod batch;
mod cli;
mod footage;
mod gpu_bundle;
mod grpo;
mod layering;
mod metrics;
mod onnx_models;
mod r2r_ce_data;
mod report;
mod same_results;
mod serve;
mod train;
mod trajectory;
mod video;
mod vlm_speaker;
mod vtp_golden;
mod vtp_views;
mod webdriver;

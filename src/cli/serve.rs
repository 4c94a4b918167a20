//! `vti serve`: the instruction model behind an OpenAI-compatible HTTP API.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context as _;

use crate::preset::Preset;
use crate::serve::{self, Limits};
use crate::vtp;

use super::args::{DecodingArgs, ModelArgs, load_vlm};

pub(super) const HELP: &str = "\
Serves a Qwen3-VL checkpoint (with VTMod when it has vp_encoder.pt and vp_adapters.pt) over an
OpenAI-compatible HTTP API on CPU or CUDA: POST /v1/chat/completions (messages of text and
image parts, images as PNG or JPEG data: URLs), GET /v1/models, GET /health. `vti describe
--speaker api --api-prompt model --send-masks` against it gives exactly the instructions of
`vti describe --speaker vlm` with the same checkpoint.

Concurrent requests are decoded together: the model takes up to --max-batch waiting requests
(waiting up to --batch-wait-ms for more once one is there), reads each prompt and decodes them
in one pass over the weights per token; each request gets the text it gets alone. --max-batch 1
decodes one request at a time.

VTMod's masks come in vti's extension field of the request: `\"vti\": {\"masks\": [...]}`, one
PNG data: URL (or null) per image part, in order; or `\"vti\": {\"record\": {...}}`, a vti record
whose keyframes are the request's images, from whose events, poses and camera the server draws
the masks as `vti render` does (without occlusion tests: the keyframes' depth maps are not sent).

Fields a request leaves out take --temperature, --top-p, --seed and --max-new-tokens.
It listens on 127.0.0.1 only unless --bind says otherwise; with --api-key-env VAR every /v1
request needs `Authorization: Bearer $VAR` (the key is never printed or logged). SIGINT or
SIGTERM stops accepting connections, answers the requests in hand and exits 0; a second signal
exits at once.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti serve --model VTInstructor-8b --device cuda --max-batch 8
  VTI_KEY=secret vti serve --model ckpt --bind 0.0.0.0:8000 --api-key-env VTI_KEY
  vti describe --speaker api --endpoint http://127.0.0.1:8000/v1 --api-model ckpt \\
    --api-prompt model --send-masks rendered.jsonl";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    #[command(flatten)]
    checkpoint: ModelArgs,
    #[command(flatten)]
    decoding: DecodingArgs,
    /// The reading of the method: VTMod's token order, and how masks are drawn from records.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// The address to listen on (port 0: any free port, said on stderr).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8000")]
    bind: String,
    /// The model's name in requests and answers [default: the checkpoint folder's name].
    #[arg(long, value_name = "NAME")]
    served_model_name: Option<String>,
    /// The environment variable that holds the API key requests must send as a bearer token.
    #[arg(long, value_name = "VAR")]
    api_key_env: Option<String>,
    /// The most requests decoded together (1: no batching).
    #[arg(long, value_name = "N", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=256))]
    max_batch: u32,
    /// How long the model waits for more requests once one is there, milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 10)]
    batch_wait_ms: u64,
    /// HTTP threads: requests read and prepared at once (and so in flight at most).
    #[arg(long, value_name = "N", default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=1024))]
    workers: u32,
    /// The largest request body, bytes (larger ones get 413).
    #[arg(long, value_name = "BYTES", default_value_t = 32 << 20)]
    max_request_bytes: usize,
    /// The most images in one request.
    #[arg(long, value_name = "N", default_value_t = 64)]
    max_images: usize,
    /// The most tokens one request may ask for (max_tokens).
    #[arg(long, value_name = "N", default_value_t = 1024)]
    max_tokens_limit: usize,
    /// The camera's height above the floor, metres, for masks drawn from records (overrides the
    /// record's `camera_height`).
    #[arg(long, value_name = "M")]
    eye_height: Option<f64>,
    /// Horizontal field of view, degrees, of records without a camera, for masks drawn from them.
    #[arg(long, value_name = "DEG", default_value_t = vtp::SIMULATOR_HFOV_DEG)]
    hfov: f64,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let api_key = match &args.api_key_env {
        None => None,
        Some(var) => match std::env::var(var) {
            Ok(k) if !k.trim().is_empty() => Some(k.trim().to_string()),
            _ => anyhow::bail!("the environment variable {var} (--api-key-env) is not set"),
        },
    };
    if args.max_request_bytes < 1024 || args.max_images == 0 || args.max_tokens_limit == 0 {
        anyhow::bail!(
            "--max-request-bytes must be at least 1024, --max-images and --max-tokens-limit at least 1"
        );
    }
    if !(args.hfov > 0.0 && args.hfov < 180.0)
        || args.eye_height.is_some_and(|h| !(h.is_finite() && h > 0.0))
    {
        anyhow::bail!("--hfov must be in (0, 180) degrees and --eye-height positive");
    }
    let defaults = args.decoding.sampling(0)?;
    let (dir, opts) = args.checkpoint.options(args.preset, "vti serve")?;
    let ckpt = load_vlm(&dir, opts)?.checkpoint;
    let served_name = args
        .served_model_name
        .clone()
        .unwrap_or_else(|| ckpt.name());
    let config = serve::Config {
        bind: args.bind.clone(),
        served_name,
        api_key,
        limits: Limits {
            request_bytes: args.max_request_bytes,
            images: args.max_images,
            max_tokens: args.max_tokens_limit,
            ..Limits::default()
        },
        max_batch: args.max_batch as usize,
        batch_wait: Duration::from_millis(args.batch_wait_ms),
        workers: args.workers as usize,
        defaults,
        drawing: vtp::Options {
            preset: args.preset,
            eye_height: args.eye_height,
            hfov_deg: args.hfov,
        },
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // A second signal, while the first is being honoured, exits at once (status 1).
        signal_hook::flag::register_conditional_shutdown(signal, 1, stop.clone())
            .and_then(|_| signal_hook::flag::register(signal, stop.clone()))
            .context("cannot handle SIGINT and SIGTERM")?;
    }
    let log: Arc<serve::Log> = Arc::new(|line: &str| eprintln!("{line}"));
    serve::run(ckpt, config, &stop, log)?;
    Ok(())
}

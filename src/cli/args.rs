//! Argument groups that several subcommands share, and how each resolves into library options.
//! The same quantity has the same flag name in every command.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::actions::ActionSpace;
use crate::geometry::camera::{DEFAULT_HFOV_DEG, parse_intrinsics};
use crate::geometry::lens::{Lens, Model, parse_coefficients};
use crate::io::Output;
use crate::model_inputs::{Frames, Layout};
use crate::openai::cache::Cache;
use crate::openai::client;
use crate::perception::depth::Kind;
use crate::perception::vo;
use crate::preset::Preset;
use crate::record::Record;
use crate::speaker::api::{ApiOptions, ApiSpeaker, ImageFormat, PromptKind};
use crate::speaker::vlm::{UseVtmod, VlmOptions, VlmSpeaker};
use crate::speaker::{BuiltinSpeaker, Speaker, Style};
use crate::track::{self, Cuts, Depth, Intrinsics};
use crate::video::Sampling;
use crate::vlm::generate::Sampling as Decoding;
use crate::vlm::vtmod::Order;

/// What a final stage prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum Format {
    /// The instruction only, one line per record.
    Text,
    /// The whole record as JSON Lines.
    Jsonl,
}

impl Format {
    /// Writes a finished record in this format.
    pub(super) fn write(self, out: &mut Output, record: &Record) -> crate::Result<()> {
        match self {
            Format::Text => out.line(record.instruction.as_deref().unwrap_or_default()),
            Format::Jsonl => out.record(record),
        }
    }
}

/// The instruction style, or the one each record's dataset calls for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum StyleArg {
    /// rxr for records from rxr-ce, r2r for all others.
    Auto,
    /// Concise, 15-45 words.
    R2r,
    /// Step by step, 50-120 words.
    Rxr,
}

impl StyleArg {
    /// The fixed style, or `None` to pick it per record.
    pub(super) fn style(self) -> Option<Style> {
        match self {
            StyleArg::Auto => None,
            StyleArg::R2r => Some(Style::R2r),
            StyleArg::Rxr => Some(Style::Rxr),
        }
    }
}

/// Which speaker writes the instructions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum SpeakerArg {
    /// Deterministic template speaker; no model needed.
    Builtin,
    /// A Qwen3-VL checkpoint (--model), with VTMod when it has one.
    Vlm,
    /// A model behind an OpenAI-compatible server (--endpoint, --api-model).
    Api,
}

/// How videos are read and tracked (`track`, `keyframes`, `video`).
#[derive(Debug, clap::Args)]
#[command(next_help_heading = "Video input")]
#[command(group(clap::ArgGroup::new("depth_source").args(["depth_dir", "depth_model"])))]
pub(super) struct VideoArgs {
    /// Frames per second to sample (0: every frame).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Longest frame side in pixels after scaling (0: full size).
    #[arg(long, value_name = "PX", default_value_t = 640)]
    max_side: u32,
    /// Horizontal field of view, degrees [default: 70].
    #[arg(long, value_name = "DEG", alias = "fov", conflicts_with = "intrinsics")]
    hfov: Option<f64>,
    /// Camera intrinsics fx,fy,cx,cy in pixels of the full-size upright video.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    intrinsics: Option<[f64; 4]>,
    /// Lens distortion: k1,k2,p1,p2[,k3] (OpenCV's radial-tangential model, as TUM and phone
    /// calibrations publish it), or k1,k2,k3,k4 with --camera fisheye.
    #[arg(long, value_name = "K1,K2,P1,P2[,K3]", allow_hyphen_values = true)]
    distortion: Option<String>,
    /// The lens model: pinhole, or fisheye (OpenCV's equidistant model of action cameras,
    /// which needs --distortion k1,k2,k3,k4).
    #[arg(long, value_enum, default_value = "pinhole", requires_if("fisheye", "distortion"))]
    camera: Model,
    /// Folder of depth maps named by frame index: 16-bit PNGs in millimetres (000042.png), or
    /// float .npy arrays (000042.npy: metres, or a depth model's raw outputs with --depth-kind);
    /// `auto`: VIDEO.depth beside each video.
    #[arg(long, value_name = "DIR", conflicts_with = "depth_model")]
    depth_dir: Option<PathBuf>,
    /// A monocular depth model in ONNX (Metric3D v2, Depth-Anything-V2 or Depth Anything 3
    /// metric) run on every sampled frame.
    #[arg(long, value_name = "MODEL.onnx")]
    depth_model: Option<PathBuf>,
    /// Which family --depth-model belongs to [default: from its output names or file name]; with
    /// --depth-dir, the family whose raw outputs its .npy files are (without it they are metres).
    #[arg(long, value_name = "KIND", requires = "depth_source")]
    depth_kind: Option<Kind>,
    /// A learned two-frame pose model in ONNX to use instead of visual odometry (the contract
    /// it must meet is in the documentation of vti::perception::learned).
    #[arg(long, value_name = "MODEL.onnx", conflicts_with_all = ["depth_dir", "depth_model"])]
    pose_model: Option<PathBuf>,
    /// Without depth: the camera's height above the floor, metres.
    #[arg(long, value_name = "M", default_value_t = 1.5)]
    eye_height: f64,
    /// Without depth and no floor in view: the walking speed, m/s.
    #[arg(long, value_name = "M/S", default_value_t = 0.6)]
    walking_speed: f64,
    /// Degrees per turn step of the pseudo-actions.
    #[arg(long, value_name = "DEG", default_value_t = 30.0)]
    turn_deg: f64,
    /// At a shot cut (an edited video jumping to another shot): split tracks each shot as a
    /// record of its own (ID#1, ID#2, ...), ignore tracks across it, fail makes the video an
    /// error naming the cut's time.
    #[arg(long, value_enum, default_value = "split")]
    cuts: CutsArg,
    /// Track from this time on, seconds of video.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    start: Option<f64>,
    /// Track up to this time, seconds of video.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    end: Option<f64>,
}

/// What to do at a shot cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum CutsArg {
    /// Each shot is tracked on its own and becomes its own record.
    Split,
    /// Tracked across as one shot (the cuts are listed in extra.segment.cuts_ignored).
    Ignore,
    /// The video is an error naming the time of the cut.
    Fail,
}

impl VideoArgs {
    fn lens(&self) -> Result<Lens, String> {
        let k = match &self.distortion {
            Some(s) => parse_coefficients(s)?,
            None => Vec::new(),
        };
        Lens::new(self.camera, &k)
    }

    /// Tracking options.
    pub(super) fn options(&self) -> anyhow::Result<track::Options> {
        let depth = match (&self.depth_dir, &self.depth_model) {
            (Some(d), _) if d.as_os_str() == "auto" => Depth::BesideVideo,
            (Some(d), _) => Depth::Folder(d.clone()),
            (None, Some(m)) => Depth::Model(m.clone(), self.depth_kind),
            (None, None) => Depth::None,
        };
        Ok(track::Options {
            sampling: Sampling {
                fps: (self.fps > 0.0).then_some(self.fps),
                max_side: (self.max_side > 0).then_some(self.max_side),
            },
            intrinsics: match self.intrinsics {
                Some(k) => Intrinsics::Explicit(k),
                None => Intrinsics::Fov(self.hfov.unwrap_or(DEFAULT_HFOV_DEG)),
            },
            lens: self.lens().map_err(|e| anyhow::anyhow!("--distortion: {e}"))?,
            folder_kind: if self.depth_dir.is_some() { self.depth_kind } else { None },
            depth,
            odometry: vo::Options {
                eye_height: self.eye_height,
                walking_speed: self.walking_speed,
                ..vo::Options::default()
            },
            pose_model: self.pose_model.clone(),
            space: ActionSpace {
                forward_m: 0.25,
                turn_deg: self.turn_deg,
            },
            cuts: match self.cuts {
                CutsArg::Split => Cuts::Split,
                CutsArg::Ignore => Cuts::Ignore,
                CutsArg::Fail => Cuts::Fail,
            },
            start: self.start,
            end: self.end,
        })
    }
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

/// How each stage reads the method (`video`, `batch`).
#[derive(Debug, Clone, clap::Args)]
pub(super) struct MethodArgs {
    /// The reading of the method every stage follows.
    #[arg(long, value_enum, default_value = "reference")]
    pub(super) preset: Preset,
    /// EDTC's preset, instead of --preset's.
    #[arg(long, value_enum, value_name = "PRESET")]
    edtc: Option<crate::edtc::Preset>,
    /// How the prompts are drawn, instead of --preset's.
    #[arg(long, value_enum, value_name = "PRESET")]
    prompts: Option<Preset>,
}

impl MethodArgs {
    /// The method with tracking as `track` says.
    pub(super) fn method(&self, track: crate::track::Options) -> crate::method::Method {
        crate::method::Method {
            track,
            edtc: self.edtc.unwrap_or(crate::edtc::Preset::from(self.preset)),
            prompts: self.prompts.unwrap_or(self.preset),
        }
    }
}

/// What the instruction model is shown of a record (`describe`, `video`, `train sft`).
#[derive(Debug, Clone, clap::Args)]
pub(super) struct ShownArgs {
    /// Which frames the model sees.
    #[arg(long, value_enum, default_value = "overlay")]
    frames: Frames,
    /// Leave the `[Action i: …]` text out of the prompt: only the frames carry the route.
    #[arg(long)]
    no_action_text: bool,
    /// The instruction-writer prompt, from a file, instead of vti's for each style.
    #[arg(long, value_name = "FILE")]
    prompt_file: Option<PathBuf>,
}

impl ShownArgs {
    /// The frames and whether the action text is shown.
    pub(super) fn layout(&self) -> Layout {
        Layout {
            frames: self.frames,
            action_text: !self.no_action_text,
        }
    }

    /// The text of --prompt-file, when given.
    pub(super) fn prompt(&self) -> anyhow::Result<Option<String>> {
        prompt_file(self.prompt_file.as_deref())
    }
}

/// The instruction model's options (`describe`, `video`).
#[derive(Debug, Clone, clap::Args)]
#[command(
    next_help_heading = "Instruction model (--speaker vlm; the prompt and decoding also --speaker api)"
)]
pub(super) struct VlmArgs {
    #[command(flatten)]
    pub(super) checkpoint: ModelArgs,
    #[command(flatten)]
    shown: ShownArgs,
    #[command(flatten)]
    pub(super) decoding: DecodingArgs,
    /// Pass over stop tokens until this many are out (to time a fixed length).
    #[arg(long, value_name = "N", default_value_t = 0)]
    min_new_tokens: usize,
    /// Say on stderr, for each record, the prefill's and the decoding's tokens and seconds.
    #[arg(long)]
    timings: bool,
    /// Put each generated token's log-probability in the record's `speaker` field (`logprobs`,
    /// with --format jsonl): to compare one device, precision or build with another.
    #[arg(long)]
    logprobs: bool,
}

/// Which checkpoint, where and how it runs (`describe`, `video`, `serve`).
#[derive(Debug, Clone, clap::Args)]
pub(super) struct ModelArgs {
    /// The checkpoint folder.
    #[arg(long, value_name = "DIR")]
    pub(super) model: Option<PathBuf>,
    /// Where the model runs.
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// Weights' precision [cpu: f32, cuda: bf16].
    #[arg(long, value_enum)]
    dtype: Option<DTypeArg>,
    /// Whether the masks go through VTMod.
    #[arg(long, value_enum, default_value = "auto")]
    vtmod: UseVtmod,
    /// How VTMod's mask features meet the vision tokens [default: --preset's].
    #[arg(long, value_enum)]
    token_order: Option<Order>,
    /// Resize frames to at most this many pixels (default: the checkpoint's limit, 4096x4096 for
    /// Qwen3-VL). The authors' panoramas have 294912 (768x384).
    #[arg(long, value_name = "N")]
    max_pixels: Option<usize>,
}

/// How tokens are chosen (`describe`, `video`; `serve`'s defaults for requests).
#[derive(Debug, Clone, clap::Args)]
pub(super) struct DecodingArgs {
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
}

impl DecodingArgs {
    /// The sampling these flags ask for, refusing values that mean nothing.
    pub(super) fn sampling(&self, min_new_tokens: usize) -> anyhow::Result<Decoding> {
        if !(self.top_p > 0.0 && self.top_p <= 1.0 && self.temperature.is_finite()) {
            anyhow::bail!("--top-p must be in (0, 1] and --temperature a number");
        }
        if self.max_new_tokens == 0 {
            anyhow::bail!("--max-new-tokens must be at least 1");
        }
        Ok(Decoding {
            temperature: self.temperature,
            top_p: self.top_p,
            seed: self.seed,
            max_new_tokens: self.max_new_tokens,
            min_new_tokens: min_new_tokens.min(self.max_new_tokens),
        })
    }
}

impl ModelArgs {
    /// The checkpoint folder and the options of loading it (VTMod's token order from `preset`
    /// unless --token-order says otherwise), the rest of the options at their defaults; `what`
    /// names the command in errors.
    pub(super) fn options(
        &self,
        preset: Preset,
        what: &str,
    ) -> anyhow::Result<(PathBuf, VlmOptions)> {
        let dir = self
            .model
            .clone()
            .with_context(|| format!("{what} needs --model DIR, a Qwen3-VL checkpoint folder"))?;
        if self.max_pixels.is_some_and(|n| n < 1024) {
            anyhow::bail!("--max-pixels must be at least 1024 (32x32)");
        }
        let (device, dtype) = device_and_dtype(self.device, self.dtype)?;
        Ok((
            dir,
            VlmOptions {
                dtype,
                device,
                vtmod: self.vtmod,
                order: self.token_order.unwrap_or(Order::from(preset)),
                max_pixels: self.max_pixels,
                ..VlmOptions::default()
            },
        ))
    }
}

/// Loads the checkpoint in `dir` with `opts`, with a spinner while it loads.
pub(super) fn load_vlm(dir: &Path, opts: VlmOptions) -> anyhow::Result<VlmSpeaker> {
    let bar = super::Bars::spinner(&format!("loading {}", dir.display()));
    let speaker = VlmSpeaker::load(dir, opts);
    drop(bar);
    Ok(speaker?)
}

impl VlmArgs {
    /// Loads the model named by --model, with VTMod's token order from `preset` unless
    /// --token-order says otherwise.
    pub(super) fn load(&self, preset: Preset) -> anyhow::Result<VlmSpeaker> {
        let (dir, base) = self.checkpoint.options(preset, "--speaker vlm")?;
        let opts = VlmOptions {
            layout: self.shown.layout(),
            sampling: self.decoding.sampling(self.min_new_tokens)?,
            prompt: self.shown.prompt()?,
            timings: self.timings,
            logprobs: self.logprobs,
            ..base
        };
        load_vlm(&dir, opts)
    }

    /// Refuses decoding options that mean nothing.
    fn check(&self) -> anyhow::Result<()> {
        self.decoding.sampling(self.min_new_tokens)?;
        if self.checkpoint.max_pixels.is_some_and(|n| n < 1024) {
            anyhow::bail!("--max-pixels must be at least 1024 (32x32)");
        }
        Ok(())
    }
}

/// An OpenAI-compatible server and how to talk to it (`--speaker api`, `vti filter`).
#[derive(Debug, Clone, clap::Args)]
#[command(next_help_heading = "OpenAI-compatible server")]
pub(super) struct EndpointArgs {
    /// The server's base URL (http://127.0.0.1:8000/v1), or its chat-completions URL.
    #[arg(long, value_name = "URL")]
    endpoint: Option<String>,
    /// The model's name on the server.
    #[arg(long, value_name = "NAME")]
    api_model: Option<String>,
    /// The environment variable that holds the API key, sent as a bearer token (never printed,
    /// logged or written). Without it, no key is sent.
    #[arg(long, value_name = "VAR")]
    api_key_env: Option<String>,
    /// Requests in flight at once.
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=256))]
    concurrency: u32,
    /// Attempts after the first, on 429, 5xx, connection errors, stalls and malformed answers.
    #[arg(long, value_name = "N", default_value_t = 5)]
    retries: u32,
    /// The wait before the first retry, seconds; it doubles with each retry (with jitter, up to
    /// 30 s) unless the server's Retry-After says how long.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    backoff: f64,
    /// The longest one request may take, seconds.
    #[arg(long, value_name = "S", default_value_t = 120.0)]
    request_timeout: f64,
    /// The longest all requests may take together, seconds.
    #[arg(long, value_name = "S")]
    total_timeout: Option<f64>,
    /// The most HTTP requests to send, retries included (records past it are reported; a rerun
    /// goes on, the answers so far coming from the cache).
    #[arg(long, value_name = "N")]
    request_budget: Option<u64>,
    /// Where answers are cached by a hash of the request [default: $XDG_CACHE_HOME/vti/api].
    #[arg(long, value_name = "DIR", conflicts_with = "no_api_cache")]
    api_cache: Option<PathBuf>,
    /// Neither read nor keep cached answers.
    #[arg(long)]
    no_api_cache: bool,
}

impl EndpointArgs {
    /// The client's options and the model's name; `what` names the command in errors.
    pub(super) fn options(&self, what: &str) -> anyhow::Result<(client::Options, String)> {
        let endpoint = self
            .endpoint
            .clone()
            .with_context(|| format!("{what} needs --endpoint URL, an OpenAI-compatible server"))?;
        if !(endpoint.starts_with("http://") || endpoint.starts_with("https://")) {
            anyhow::bail!("--endpoint must be an http:// or https:// URL, not {endpoint:?}");
        }
        let model = self.api_model.clone().with_context(|| {
            format!("{what} needs --api-model NAME, the model's name on the server")
        })?;
        let key = match &self.api_key_env {
            None => None,
            Some(var) => match std::env::var(var) {
                Ok(k) if !k.trim().is_empty() => Some(k.trim().to_string()),
                _ => anyhow::bail!("the environment variable {var} (--api-key-env) is not set"),
            },
        };
        let seconds = |flag: &str, s: f64| {
            if s.is_finite() && s > 0.0 && s < 1e7 {
                Ok(std::time::Duration::from_secs_f64(s))
            } else {
                Err(anyhow::anyhow!(
                    "{flag} must be a positive number of seconds"
                ))
            }
        };
        let cache = if self.no_api_cache {
            None
        } else {
            self.api_cache
                .clone()
                .or_else(|| super::locate::cache_dir().map(|d| d.join("api")))
                .map(Cache::new)
        };
        let mut opts = client::Options::new(endpoint);
        opts.key = key;
        opts.retries = self.retries;
        opts.backoff = seconds("--backoff", self.backoff)?;
        opts.timeout = seconds("--request-timeout", self.request_timeout)?;
        opts.total_timeout = self
            .total_timeout
            .map(|s| seconds("--total-timeout", s))
            .transpose()?;
        opts.budget = self.request_budget;
        opts.cache = cache;
        Ok((opts, model))
    }

    /// Requests in flight at once.
    pub(super) fn concurrency(&self) -> usize {
        self.concurrency as usize
    }
}

/// What `--speaker api` sends besides the instruction model's options.
#[derive(Debug, Clone, clap::Args)]
#[command(next_help_heading = "OpenAI-compatible server")]
pub(super) struct ApiArgs {
    #[command(flatten)]
    endpoint: EndpointArgs,
    /// Which of vti's prompts the model gets (--prompt-file overrides both): few-shot for
    /// general chat models, model for vti's instruction model under `vti serve`.
    #[arg(long, value_enum, default_value = "few-shot")]
    api_prompt: PromptKind,
    /// How frames are sent (png is lossless; jpeg is smaller).
    #[arg(long, value_enum, default_value = "png")]
    image_format: ImageFormat,
    /// Send each keyframe's VTMod mask in the request's `vti` field (only `vti serve` reads it;
    /// other servers refuse unknown fields).
    #[arg(long)]
    send_masks: bool,
}

impl ApiArgs {
    /// The API speaker, with the prompt, frames and decoding of `vlm`.
    pub(super) fn load(&self, vlm: &VlmArgs) -> anyhow::Result<std::sync::Arc<ApiSpeaker>> {
        vlm.check()?;
        let (client, model) = self.endpoint.options("--speaker api")?;
        Ok(std::sync::Arc::new(ApiSpeaker::new(ApiOptions {
            client,
            model,
            layout: vlm.shown.layout(),
            image_format: self.image_format,
            max_pixels: vlm.checkpoint.max_pixels,
            masks: self.send_masks,
            prompt: self.api_prompt,
            custom_prompt: vlm.shown.prompt()?,
            temperature: vlm.decoding.temperature,
            top_p: vlm.decoding.top_p,
            seed: vlm.decoding.seed,
            max_tokens: vlm.decoding.max_new_tokens,
            concurrency: self.endpoint.concurrency(),
        })))
    }

    /// Records handed to the speaker at once: enough to keep `--concurrency` requests going.
    pub(super) fn batch(&self, batch_size: u32) -> usize {
        (batch_size as usize).max(self.endpoint.concurrency() * 4)
    }
}

/// The speaker `kind` names: a new built-in or instruction-model speaker, or a handle on `api`
/// (which must be given for `--speaker api`; one API speaker serves every job of a batch).
pub(super) fn speaker(
    kind: SpeakerArg,
    vlm: &VlmArgs,
    api: Option<&std::sync::Arc<ApiSpeaker>>,
    preset: Preset,
) -> anyhow::Result<Box<dyn Speaker>> {
    Ok(match (kind, api) {
        (SpeakerArg::Builtin, _) => Box::new(BuiltinSpeaker),
        (SpeakerArg::Vlm, _) => Box::new(vlm.load(preset)?),
        (SpeakerArg::Api, Some(a)) => Box::new(a.clone()),
        (SpeakerArg::Api, None) => anyhow::bail!("--speaker api has no server"),
    })
}

/// The summary line of an API speaker's run, for stderr.
pub(super) fn api_summary(api: &ApiSpeaker) -> String {
    let t = api.tally();
    format!(
        "vti: api: {} described ({} from the cache), {} failed, {} requests sent, {} tokens ({} prompt, {} answer)",
        t.answered,
        t.cached,
        t.failed,
        api.requests_sent(),
        t.usage.total_tokens,
        t.usage.prompt_tokens,
        t.usage.completion_tokens
    )
}

impl DeviceArg {
    /// The device (the first GPU for `cuda`).
    pub(super) fn device(self) -> anyhow::Result<candle_core::Device> {
        Ok(match self {
            DeviceArg::Cpu => candle_core::Device::Cpu,
            DeviceArg::Cuda => crate::build_info::first_gpu()
                .map_err(|e| anyhow::anyhow!("cannot use CUDA: {e}"))?,
        })
    }
}

impl DTypeArg {
    /// The candle dtype.
    pub(super) fn dtype(self) -> candle_core::DType {
        match self {
            DTypeArg::F32 => candle_core::DType::F32,
            DTypeArg::Bf16 => candle_core::DType::BF16,
        }
    }
}

/// The device, and the dtype asked for or the device's default (f32 on the CPU, bf16 on CUDA).
pub(super) fn device_and_dtype(
    device: DeviceArg,
    dtype: Option<DTypeArg>,
) -> anyhow::Result<(candle_core::Device, candle_core::DType)> {
    let t = dtype.unwrap_or(match device {
        DeviceArg::Cpu => DTypeArg::F32,
        DeviceArg::Cuda => DTypeArg::Bf16,
    });
    Ok((device.device()?, t.dtype()))
}

/// The text of a `--prompt-file`, trailing whitespace removed; an empty one is an error.
fn prompt_file(path: Option<&Path>) -> anyhow::Result<Option<String>> {
    let Some(p) = path else { return Ok(None) };
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("cannot read the prompt {}", p.display()))?;
    if text.trim().is_empty() {
        anyhow::bail!("the prompt {} is empty", p.display());
    }
    Ok(Some(text.trim_end().to_string()))
}

/// The name a file gives to records made from it (`tours/a.mp4` → `a`).
pub(super) fn stem(path: &Path, fallback: &str) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| fallback.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn styles_resolve() {
        assert_eq!(StyleArg::Auto.style(), None);
        assert_eq!(StyleArg::Rxr.style(), Some(Style::Rxr));
    }
}

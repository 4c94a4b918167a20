//! `vti video`: from videos to instructions in one process.

use std::path::PathBuf;

use crate::speaker::Describe;
use crate::stage::Pipeline;

use super::args::{
    ApiArgs, Format, MethodArgs, SpeakerArg, StyleArg, VideoArgs, VlmArgs, api_summary, speaker,
};

pub(super) const HELP: &str = "\
Runs the whole method on each video and prints one instruction per video: tracking (camera path
and pseudo-actions), EDTC keyframes, the visual trajectory prompts on every keyframe, and the
speaker. The same stages as `vti keyframes VIDEO | vti render | vti describe`, in one process,
with the same results.

--preset sets every stage's reading of the method (EDTC, prompt drawing, VTMod's token order;
see `vti keyframes --help`); --edtc, --prompts and --token-order override it for one stage.

Keyframe images, depth maps, masks and overlays go to the work directory when --workdir names
one (the records' paths are relative to it), else to a temporary directory removed at the end.

The speaker is the built-in one unless --speaker vlm names a Qwen3-VL checkpoint with --model
(see `vti describe --help`).";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti video tour.mp4 > instruction.txt
  vti --workdir work video --format jsonl tours/*.mp4 > described.jsonl
  vti video --preset paper tour.mp4
  vti video --speaker vlm --model VTInstructor-8b --device cuda tour.mp4";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Videos to describe.
    #[arg(value_name = "VIDEO", required = true)]
    videos: Vec<PathBuf>,
    #[command(flatten)]
    method: MethodArgs,
    /// Instruction style.
    #[arg(long, value_enum, default_value = "auto")]
    style: StyleArg,
    /// Which speaker writes the instructions.
    #[arg(long, value_enum, default_value = "builtin")]
    speaker: SpeakerArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    video: VideoArgs,
    #[command(flatten)]
    vlm: VlmArgs,
    #[command(flatten)]
    api: ApiArgs,
}

/// A directory removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let (work, _scratch) = match &g.workdir {
        Some(dir) => (dir.clone(), None),
        None => {
            let dir = std::env::temp_dir().join(format!("vti-video-{}", std::process::id()));
            (dir.clone(), Some(Scratch(dir)))
        }
    };
    std::fs::create_dir_all(&work).map_err(|e| crate::Error::io(&work, e))?;
    let api = match args.speaker {
        SpeakerArg::Api => Some(args.api.load(&args.vlm)?),
        _ => None,
    };
    let speaker = speaker(args.speaker, &args.vlm, api.as_ref(), args.method.preset)?;
    let method = args.method.method(args.video.options()?);
    let mut pipeline = Pipeline::videos(method.stages(Describe {
        speaker,
        style: args.style.style(),
        compress: None,
    }));
    let format = args.format;
    let ran = super::run_pipeline(
        g,
        &work,
        &args.videos,
        &mut pipeline,
        args.output.as_deref(),
        &|out, r| format.write(out, r),
    );
    if let Some(a) = &api {
        eprintln!("{}", api_summary(a));
    }
    ran
}

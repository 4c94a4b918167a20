//! `vti video`: from videos to instructions in one process.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::edtc::{self, Preset};
use crate::io::Output;
use crate::speaker::{self, BuiltinSpeaker, Style};
use crate::vtp;

pub(super) const HELP: &str = "\
Runs the whole method on each video and prints one instruction per video: tracking (camera path
and pseudo-actions), EDTC keyframes, the visual trajectory prompts on every keyframe, and the
speaker. The same as `vti keyframes VIDEO | vti render | vti describe`, without the pipes.

Keyframe images, depth maps, masks and overlays go to a temporary directory that is removed at
the end, unless --keep names a directory to keep them in (the records' paths are relative to it).

The speaker is the built-in one unless --speaker vlm names a Qwen3-VL checkpoint with --model
(see `vti describe --help`).";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti video tour.mp4 > instruction.txt
  vti video --keep work --format jsonl tours/*.mp4 > described.jsonl
  vti video --speaker vlm --model VTInstructor-8b --device cuda tour.mp4";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    /// The instruction only, one line per video.
    Text,
    /// The whole record as JSON Lines.
    Jsonl,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum StyleArg {
    /// Concise, 15-45 words.
    R2r,
    /// Step by step, 50-120 words.
    Rxr,
}

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Videos to describe.
    #[arg(value_name = "VIDEO", required = true)]
    videos: Vec<PathBuf>,
    /// EDTC parameter preset.
    #[arg(long, value_enum, default_value = "paper")]
    edtc: Preset,
    /// How the ribbon is smoothed.
    #[arg(long, value_enum, default_value = "authors")]
    prompts: vtp::Preset,
    /// Instruction style.
    #[arg(long, value_enum, default_value = "r2r")]
    style: StyleArg,
    /// Which speaker writes the instructions.
    #[arg(long, value_enum, default_value = "builtin")]
    speaker: super::vlm::SpeakerArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Keep keyframes, depth maps, masks and overlays in this directory.
    #[arg(long, value_name = "DIR")]
    keep: Option<PathBuf>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    video: super::track::VideoArgs,
    #[command(flatten)]
    vlm: super::vlm::VlmArgs,
}

/// A directory removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let (work, _scratch) = match &args.keep {
        Some(dir) => (dir.clone(), None),
        None => {
            let dir = std::env::temp_dir().join(format!("vti-video-{}", std::process::id()));
            (dir.clone(), Some(Scratch(dir)))
        }
    };
    std::fs::create_dir_all(&work).map_err(|e| crate::Error::io(&work, e))?;
    let style = match args.style {
        StyleArg::R2r => Style::R2r,
        StyleArg::Rxr => Style::Rxr,
    };
    let mut vlm = match args.speaker {
        super::vlm::SpeakerArg::Builtin => None,
        super::vlm::SpeakerArg::Vlm => Some(args.vlm.load()?),
    };
    let opts = vtp::Options {
        preset: args.prompts,
        ..vtp::Options::default()
    };
    let mut out = Output::create(args.output.as_deref())?;
    let mut ids = super::track::VideoIds::default();
    for video in &args.videos {
        let mut record = args.video.track(video, &ids.next(video))?.record;
        describe(&mut record, video, &args, &opts, style, vlm.as_mut(), &work)
            .with_context(|| format!("{}", video.display()))?;
        match args.format {
            Format::Text => out.line(record.instruction.as_deref().unwrap_or_default())?,
            Format::Jsonl => out.record(&record)?,
        }
    }
    out.finish()?;
    Ok(())
}

fn describe(
    record: &mut crate::record::Record,
    video: &Path,
    args: &Args,
    opts: &vtp::Options,
    style: Style,
    vlm: Option<&mut super::vlm::Vlm>,
    work: &Path,
) -> anyhow::Result<()> {
    edtc::compress_record(record, args.edtc, &args.edtc.params(), work)?;
    super::keyframes::write_keyframe_images(record, video, &args.video.options(video), work)?;
    vtp::render_record(record, work, opts)?;
    match vlm {
        None => speaker::describe_record(record, &BuiltinSpeaker { style }, work)?,
        Some(v) => {
            let prompt = v.prompt(style.name()).to_string();
            v.speaker
                .describe_record(record, &prompt, style.name(), work)?;
        }
    }
    Ok(())
}

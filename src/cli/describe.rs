//! `vti describe`: one instruction per record.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::io::{Output, for_each_record};
use crate::record::Record;
use crate::speaker::{self, BuiltinSpeaker, Style};

pub(super) const HELP: &str = "\
Writes a navigation instruction for each record and prints it, one line per record, or the whole
record with `instruction` and `speaker` filled in (--format jsonl).

The built-in speaker (the default; it needs no model weights) writes from the events alone: it
merges fine steps into the moves a person would say (\"turn around\", \"make a slight right\",
\"walk about three metres\") and never names landmarks or objects, since it cannot see any.
Style r2r writes one or two concise sentences (15-45 words); rxr a step-by-step narration
(50-120 words). With --style auto, records from rxr-ce get rxr and all others r2r.

Records that have not been through `vti keyframes` are compressed with its default preset first.

With --speaker vlm, a Qwen3-VL checkpoint laid out as on the Hugging Face Hub (--model DIR:
config.json, *.safetensors, tokenizer.json, preprocessor_config.json) writes the instruction from
the keyframes that `vti render` prepared: the prompt, frame 0, then `[Action i: ...]` and frame i
for each event. With VTInstructor's vp_encoder.pt and vp_adapters.pt in DIR, the trajectory-prompt
masks go through VTMod (--vtmod). The R2R and RxR prompts are vti's own; a checkpoint trained
with another prompt needs that prompt, given with --prompt-file. Each record is decoded with the
same --seed, so results do not depend on the order of records.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes episodes.jsonl | vti describe
  vti describe --style rxr --format jsonl keyframes.jsonl > described.jsonl
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti describe | head -3
  vti keyframes tour.mp4 | vti render | vti describe --speaker vlm --model VTInstructor-8b
  vti describe --speaker vlm --model Qwen3-VL-8B-Instruct --vtmod off --frames clean r.jsonl";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum StyleArg {
    /// rxr for records from rxr-ce, r2r for all others.
    Auto,
    /// Concise, 15-45 words.
    R2r,
    /// Step by step, 50-120 words.
    Rxr,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    /// The instruction only, one line per record.
    Text,
    /// The whole record as JSON Lines.
    Jsonl,
}

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Which speaker writes the instructions.
    #[arg(long, value_enum, default_value = "builtin")]
    speaker: super::vlm::SpeakerArg,
    /// Instruction style.
    #[arg(long, value_enum, default_value = "auto")]
    style: StyleArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    vlm: super::vlm::VlmArgs,
}

fn style_for(arg: StyleArg, record: &Record) -> Style {
    match arg {
        StyleArg::R2r => Style::R2r,
        StyleArg::Rxr => Style::Rxr,
        StyleArg::Auto => match record.source.as_ref().map(|s| s.kind.as_str()) {
            Some("rxr-ce") => Style::Rxr,
            _ => Style::R2r,
        },
    }
}

pub(super) fn run(args: Args, workdir: &Path) -> anyhow::Result<()> {
    let mut vlm = match args.speaker {
        super::vlm::SpeakerArg::Builtin => None,
        super::vlm::SpeakerArg::Vlm => Some(args.vlm.load()?),
    };
    let mut out = Output::create(args.output.as_deref())?;
    for_each_record(
        &args.inputs,
        |path, line, mut record| -> anyhow::Result<()> {
            let style = style_for(args.style, &record);
            match vlm.as_mut() {
                None => speaker::describe_record(&mut record, &BuiltinSpeaker { style }, workdir),
                Some(v) => {
                    let bar = crate::progress::spinner(&format!("describing {}", record.id));
                    let prompt = v.prompt(style.name()).to_string();
                    let done =
                        v.speaker
                            .describe_record(&mut record, &prompt, style.name(), workdir);
                    bar.finish_and_clear();
                    done
                }
            }
            .with_context(|| super::at(path, line))?;
            match args.format {
                Format::Text => out.line(record.instruction.as_deref().unwrap_or_default())?,
                Format::Jsonl => out.record(&record)?,
            }
            Ok(())
        },
    )?;
    out.finish()?;
    Ok(())
}

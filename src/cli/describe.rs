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

Records that have not been through `vti keyframes` are compressed with its default preset first.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes episodes.jsonl | vti describe
  vti describe --style rxr --format jsonl keyframes.jsonl > described.jsonl
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti describe | head -3";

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SpeakerArg {
    /// Deterministic template speaker; no model needed.
    Builtin,
}

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Which speaker writes the instructions.
    #[arg(long, value_enum, default_value = "builtin")]
    speaker: SpeakerArg,
    /// Instruction style.
    #[arg(long, value_enum, default_value = "auto")]
    style: StyleArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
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
    let SpeakerArg::Builtin = args.speaker;
    let mut out = Output::create(args.output.as_deref())?;
    for_each_record(
        &args.inputs,
        |path, line, mut record| -> anyhow::Result<()> {
            let speaker = BuiltinSpeaker {
                style: style_for(args.style, &record),
            };
            speaker::describe_record(&mut record, &speaker, workdir)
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

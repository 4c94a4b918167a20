//! `vti describe`: one instruction per record.

use std::path::PathBuf;

use crate::edtc::{self, Compress};
use crate::preset::Preset;
use crate::speaker::Describe;
use crate::stage::Pipeline;

use super::args::{ApiArgs, Format, SpeakerArg, StyleArg, VlmArgs, api_summary, speaker};

pub(super) const HELP: &str = "\
Writes a navigation instruction for each record and prints it, one line per record, or the whole
record with `instruction` and `speaker` filled in (--format jsonl).

The built-in speaker (the default; it needs no model weights) writes from the events alone: it
merges fine steps into the moves a person would say (\"turn around\", \"make a slight right\",
\"walk about three metres\") and never names landmarks or objects, since it cannot see any.
Style r2r writes one or two concise sentences (15-45 words); rxr a step-by-step narration
(50-120 words). With --style auto, records from rxr-ce get rxr and all others r2r.

Records that have not been through `vti keyframes` are compressed with EDTC's --preset first,
whichever the speaker (the instruction model then still needs the keyframes' images, which only
`vti keyframes VIDEO` or `vti render --views` provide).

With --speaker vlm, a Qwen3-VL checkpoint laid out as on the Hugging Face Hub (--model DIR:
config.json, *.safetensors, tokenizer.json, preprocessor_config.json) writes the instruction from
the keyframes that `vti render` prepared: the prompt, frame 0, then `[Action i: ...]` and frame i
for each event. With VTInstructor's vp_encoder.pt and vp_adapters.pt in DIR, the trajectory-prompt
masks go through VTMod (--vtmod), their features meeting the vision tokens in --preset's order
(--token-order overrides it). The R2R and RxR prompts are vti's own; a checkpoint trained with
another prompt needs that prompt, given with --prompt-file. Each record is decoded with the same
--seed, so results do not depend on the order of records.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes episodes.jsonl | vti describe
  vti describe --style rxr --format jsonl keyframes.jsonl > described.jsonl
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti describe | head -3
  vti keyframes tour.mp4 | vti render | vti describe --speaker vlm --model VTInstructor-8b
  vti describe --speaker vlm --model Qwen3-VL-8B-Instruct --vtmod off --frames clean r.jsonl";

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
    /// The reading of the method: EDTC's preset for records without events, VTMod's token order.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// Output format.
    #[arg(long, value_enum, default_value = "text")]
    format: Format,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Records the instruction model decodes together (each gives the text it gives alone;
    /// up to 8 share every pass over the weights).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=4096))]
    batch_size: u32,
    #[command(flatten)]
    vlm: VlmArgs,
    #[command(flatten)]
    api: ApiArgs,
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let api = match args.speaker {
        SpeakerArg::Api => Some(args.api.load(&args.vlm)?),
        _ => None,
    };
    let speaker = speaker(args.speaker, &args.vlm, api.as_ref(), args.preset)?;
    let mut pipeline = Pipeline::records(vec![Box::new(Describe {
        speaker,
        style: args.style.style(),
        compress: Some(Compress::new(edtc::Preset::from(args.preset))),
    })])
    .batched(match api {
        Some(_) => args.api.batch(args.batch_size),
        None => args.batch_size as usize,
    });
    let format = args.format;
    let ran = super::run_pipeline(
        g,
        &g.workdir(),
        &args.inputs,
        &mut pipeline,
        args.output.as_deref(),
        &|out, r| format.write(out, r),
    );
    if let Some(a) = &api {
        eprintln!("{}", api_summary(a));
    }
    ran
}

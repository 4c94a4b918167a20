//! The `vti` command line: argument definitions and glue, one file per subcommand.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::workdir;

mod dataset;
mod describe;
mod eval;
mod keyframes;
mod render;
mod synth;
mod tokenize;
mod track;
mod video;
mod vlm;

const ABOUT: &str = "Turn a first-person walk through a building into a navigation instruction.";

const LONG_ABOUT: &str = "\
Turn a first-person walk through a building into a navigation instruction.

vti implements VTInstructor (MM '26) as Unix-style stages that pass JSON Lines records, one
trajectory per line, from stdin or files to stdout. Each stage fills its own fields and keeps
all others. Logs and errors go to stderr; stdout carries only data.";

const EXAMPLES: &str = "\
Examples:
  # R2R-CE ground truth to instructions, one per episode:
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti keyframes --preset reference | vti describe

  # The same, one record per trajectory with all its human instructions as references:
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz --group trajectory --turn-deg 30 \\
    | vti keyframes | vti describe --format jsonl

Run 'vti <command> --help' for each command's options and examples.";

/// The `vti` command line.
#[derive(Debug, Parser)]
#[command(name = "vti", version, about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,

    /// Directory for stage artefacts (frames, masks, overlays); paths in records are relative to it.
    #[arg(long, global = true, value_name = "DIR", default_value = workdir::DEFAULT)]
    workdir: PathBuf,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// From videos to instructions in one go: track, keyframes, prompts, speaker.
    #[command(long_about = video::HELP, after_help = video::EXAMPLES)]
    Video(video::Args),
    /// Import public navigation datasets as records.
    #[command(subcommand, after_help = dataset::IMPORT_EXAMPLES)]
    Dataset(dataset::Command),
    /// Estimate camera motion in videos and turn it into pseudo-actions.
    #[command(long_about = track::HELP, after_help = track::EXAMPLES)]
    Track(track::Args),
    /// Compress each trajectory into navigation events and keyframes (EDTC).
    #[command(long_about = keyframes::HELP, after_help = keyframes::EXAMPLES)]
    Keyframes(keyframes::Args),
    /// Draw the visual trajectory prompts (ribbon, arrow, marker) on every keyframe.
    #[command(long_about = render::HELP, after_help = render::EXAMPLES)]
    Render(render::Args),
    /// Write an instruction for each trajectory.
    #[command(long_about = describe::HELP, after_help = describe::EXAMPLES)]
    Describe(describe::Args),
    /// Score instructions against references (BLEU, METEOR, ROUGE-L, CIDEr, SPICE).
    #[command(long_about = eval::HELP, after_help = eval::EXAMPLES)]
    Eval(eval::Args),
    /// Render a synthetic room tour to video, with its ground truth.
    #[command(long_about = synth::HELP, after_help = synth::EXAMPLES)]
    Synth(synth::Args),
    /// Show the tokens the metrics see (the toolkit's PTB tokenisation).
    #[command(long_about = tokenize::HELP, after_help = tokenize::EXAMPLES)]
    Tokenize(tokenize::Args),
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Video(args) => video::run(args),
        Command::Dataset(cmd) => dataset::run(cmd),
        Command::Keyframes(args) => keyframes::run(args, &cli.workdir),
        Command::Render(args) => render::run(args, &cli.workdir),
        Command::Describe(args) => describe::run(args, &cli.workdir),
        Command::Eval(args) => eval::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Track(args) => track::run(args),
        Command::Tokenize(args) => tokenize::run(args),
    }
}

/// `path` with `suffix` appended to its file name (`tour.mp4` → `tour.mp4.depth`).
fn beside(path: &std::path::Path, suffix: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{name}{suffix}"))
}

/// Context for an error about one record of an input.
fn at(path: &std::path::Path, line: usize) -> String {
    format!("{}:{line}", path.display())
}

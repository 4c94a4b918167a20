//! The `vti` command line: one file per subcommand that parses its arguments, resolves them into
//! stage options and runs them. Subcommand files share only [`args`] (argument groups), [`locate`]
//! (finding data at the edge) and what this file holds: the runner's glue and progress bars.

use std::cell::RefCell;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::io::Output;
use crate::record::Record;
use crate::stage::{Context, Failure, Pipeline, Progress, Runner};
use crate::workdir;

mod args;
mod batch;
mod dataset;
mod describe;
mod doctor;
mod eval;
mod filter;
mod humaneval;
mod keyframes;
mod locate;
mod render;
mod report;
mod serve;
mod synth;
mod tokenize;
mod track;
mod train;
mod video;

const ABOUT: &str = "Turn a first-person walk through a building into a navigation instruction.";

const LONG_ABOUT: &str = "\
Turn a first-person walk through a building into a navigation instruction.

vti implements VTInstructor (MM '26) as Unix-style stages that pass JSON Lines records, one
trajectory per line, from stdin or files to stdout. Each stage fills its own fields and keeps
all others. Logs and errors go to stderr; stdout carries only data.

A record or video that cannot be processed is reported on stderr with its id and the reason and
left out of the output; the others go on, and the exit status is 1 at the end, with a summary
(--fail-fast stops at the first instead). A malformed input line stops the run at once.";

const EXAMPLES: &str = "\
Examples:
  # R2R-CE ground truth to instructions, one per episode:
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti keyframes --preset reference | vti describe

  # The same, one record per trajectory with all its human instructions as references:
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz --group trajectory --turn-deg 30 \\
    | vti keyframes | vti describe --format jsonl

  # What this vti can use, and where it found it:
  vti doctor

Run 'vti <command> --help' for each command's options and examples.";

/// The `vti` command line.
#[derive(Debug, Parser)]
#[command(name = "vti", version, about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,

    /// Directory for stage artefacts (frames, masks, overlays); paths in records are relative to
    /// it [default: vti-work; for `vti video`, a temporary one removed at the end].
    #[arg(long, global = true, value_name = "DIR")]
    workdir: Option<PathBuf>,

    /// Stop at the first record or video that fails, instead of reporting it and going on.
    #[arg(long, global = true)]
    fail_fast: bool,

    /// Threads for the model's kernels and the parallel stages [default: every core].
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    threads: Option<u32>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// From videos to instructions in one go: track, keyframes, prompts, speaker.
    #[command(long_about = video::HELP, after_help = video::EXAMPLES)]
    Video(video::Args),
    /// Many videos at once: sharded, resumable, one result per video.
    #[command(long_about = batch::HELP, after_help = batch::EXAMPLES)]
    Batch(batch::Args),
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
    /// Score instructions with a judge model and keep the good ones (quality filtering).
    #[command(long_about = filter::HELP, after_help = filter::EXAMPLES)]
    Filter(filter::Args),
    /// Write a static HTML report of records: keyframes, path plot, events, instruction.
    #[command(long_about = report::HELP, after_help = report::EXAMPLES)]
    Report(report::Args),
    /// Human evaluation: a blinded rating sheet, and the summary of raters' scores.
    #[command(subcommand, long_about = humaneval::HELP, after_help = humaneval::EXAMPLES)]
    Humaneval(humaneval::Command),
    /// Serve the instruction model over an OpenAI-compatible HTTP API, batching requests.
    #[command(long_about = serve::HELP, after_help = serve::EXAMPLES)]
    Serve(serve::Args),
    /// Render a synthetic room tour to video, with its ground truth.
    #[command(long_about = synth::HELP, after_help = synth::EXAMPLES)]
    Synth(synth::Args),
    /// Show the tokens the metrics see (the toolkit's PTB tokenisation).
    #[command(long_about = tokenize::HELP, after_help = tokenize::EXAMPLES)]
    Tokenize(tokenize::Args),
    /// Train the instruction model: a random checkpoint, supervised fine-tuning.
    #[command(subcommand, long_about = train::HELP, after_help = train::EXAMPLES)]
    Train(train::Command),
    /// Say what this vti can use (FFmpeg, OpenCV, ONNX Runtime, METEOR data, SPICE, CUDA) and
    /// where it found it.
    #[command(long_about = doctor::HELP)]
    Doctor(doctor::Args),
}

/// How a subcommand runs: the global options.
pub(super) struct Globals {
    workdir: Option<PathBuf>,
    fail_fast: bool,
}

impl Globals {
    /// The work directory: --workdir, else `vti-work`.
    fn workdir(&self) -> PathBuf {
        self.workdir
            .clone()
            .unwrap_or_else(|| PathBuf::from(workdir::DEFAULT))
    }
}

/// Runs the parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(n) = cli.threads {
        crate::parallel::set_threads(n as usize);
    }
    crate::perception::onnx::set_library_candidates(locate::onnx_runtime().candidates);
    let g = Globals {
        workdir: cli.workdir,
        fail_fast: cli.fail_fast,
    };
    match cli.command {
        Command::Video(args) => video::run(args, &g),
        Command::Batch(args) => batch::run(args, &g),
        Command::Dataset(cmd) => dataset::run(cmd, &g),
        Command::Keyframes(args) => keyframes::run(args, &g),
        Command::Render(args) => render::run(args, &g),
        Command::Describe(args) => describe::run(args, &g),
        Command::Eval(args) => eval::run(args),
        Command::Filter(args) => filter::run(args, &g),
        Command::Report(args) => report::run(args, &g),
        Command::Humaneval(cmd) => humaneval::run(cmd, &g),
        Command::Serve(args) => serve::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Track(args) => track::run(args, &g),
        Command::Tokenize(args) => tokenize::run(args),
        Command::Doctor(args) => doctor::run(args),
        Command::Train(cmd) => train::run(cmd, &g),
    }
}

/// Runs `pipeline` over `inputs` with the work directory `work`, writing each finished record
/// with `write` to `output` (stdout when `None`), reporting failures on stderr. The records that
/// did not fail are written whole (no output file when all failed); then an error says how many
/// failed.
pub(super) fn run_pipeline(
    g: &Globals,
    work: &Path,
    inputs: &[PathBuf],
    pipeline: &mut Pipeline,
    output: Option<&Path>,
    write: &dyn Fn(&mut Output, &Record) -> crate::Result<()>,
) -> anyhow::Result<()> {
    let mut out = Output::create(output)?;
    let reads_stdin = inputs.is_empty() || inputs.iter().any(|p| p.as_os_str() == "-");
    if reads_stdin && std::io::stdin().is_terminal() {
        eprintln!("vti: reading records from standard input (end with Ctrl-D)");
    }
    let bars = Bars::default();
    // A bar left by the work that failed goes before the failure is reported.
    let mut report = |f: &Failure| {
        bars.finish();
        eprintln!("vti: {f}");
    };
    let mut runner = Runner::new(&mut report);
    runner.fail_fast = g.fail_fast;
    let cx = Context::new(work, &bars);
    let summary = runner.run(inputs, pipeline, &cx, &mut |r| write(&mut out, r))?;
    // The output holds what did not fail, whole; when everything failed there is none (an
    // unfinished file output is removed).
    if summary.failed == 0 || summary.failed < summary.total {
        out.finish()?;
    }
    if summary.failed > 0 {
        // A run of one item has said all there is to say in that item's line.
        if summary.total == 1 {
            return Err(Reported.into());
        }
        let what = match summary.videos {
            0 => "records",
            n if n == summary.total => "videos",
            _ => "inputs",
        };
        anyhow::bail!("{} of {} {what} failed", summary.failed, summary.total);
    }
    Ok(())
}

/// A failure that has been reported on stderr already: the run ends with exit status 1 and no
/// further message.
#[derive(Debug)]
pub struct Reported;

impl std::fmt::Display for Reported {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("failed (reported above)")
    }
}

impl std::error::Error for Reported {}

/// Progress bars on stderr, drawn only when a person is watching.
#[derive(Default)]
pub(super) struct Bars(RefCell<Option<ProgressBar>>);

impl Bars {
    /// A spinner that ticks until dropped.
    pub(super) fn spinner(label: &str) -> Bars {
        let bars = Bars::default();
        bars.start(label, 0);
        bars
    }
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        let bar = if total == 0 {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            bar.enable_steady_tick(std::time::Duration::from_millis(200));
            bar
        } else {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            if let Ok(style) = ProgressStyle::with_template(
                "{msg} {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}]",
            ) {
                bar.set_style(style);
            }
            bar
        };
        bar.set_message(label.to_string());
        if let Some(old) = self.0.replace(Some(bar)) {
            old.finish_and_clear();
        }
    }

    fn set(&self, done: u64) {
        if let Some(bar) = self.0.borrow().as_ref() {
            bar.set_position(done);
        }
    }

    fn note(&self, text: &str) {
        if let Some(bar) = self.0.borrow().as_ref() {
            bar.set_message(text.to_string());
        }
    }

    fn say(&self, line: &str) {
        match self.0.borrow().as_ref() {
            Some(bar) => bar.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = self.0.take() {
            bar.finish_and_clear();
        }
    }
}

impl Drop for Bars {
    fn drop(&mut self) {
        self.finish();
    }
}

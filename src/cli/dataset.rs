//! `vti dataset import`: VLN-CE episode files to records.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

use crate::datasets::authors;
use crate::datasets::vlnce::{self, Dataset, Grouping, ImportOptions};
use crate::io::Output;

const IMPORT_HELP: &str = "\
Reads a VLN-CE episodes file (R2R-CE or RxR-CE, .json or .json.gz) and writes one record per
episode: its actions with poses, its goal, and its instruction as the reference. With
--group trajectory, one record per trajectory carries all of its instructions as references,
the standard protocol for evaluating instruction generators.

Actions come from the ground-truth file (--gt) when given. Without it (R2R-CE train has none),
they are derived from reference_path: the agent turns towards each waypoint by the nearest whole
number of turn steps and walks the nearest whole number of forward steps. This ignores walls, so
it approximates the simulator's follower rather than replaying it.

R2R-CE turns by 15°, RxR-CE by 30°. --turn-deg 30 re-expresses the turns with the paper's 30°
steps: each run of consecutive turns is converted by its net angle and the remainder is carried
to the next run, so the heading never drifts by more than half a step. A 15° remainder that ties
(an odd number of 15° steps) is rounded in the direction of the run itself.";

pub(super) const IMPORT_EXAMPLES: &str = "\
Examples:
  vti dataset import r2r-ce --episodes val_unseen.json.gz \\
    --gt val_unseen_gt.json.gz > val_unseen.jsonl
  vti dataset import r2r-ce --episodes train.json.gz --turn-deg 30 -o train.jsonl
  vti dataset import rxr-ce --episodes val_unseen_guide.json.gz \\
    --gt val_unseen_guide_gt.json.gz --group trajectory";

#[derive(Debug, Subcommand)]
pub(super) enum Command {
    /// Import a dataset as records: VLN-CE episodes (R2R-CE, RxR-CE) or the authors' layout.
    #[command(subcommand, after_help = IMPORT_EXAMPLES)]
    Import(Import),
    /// Export records: generated instructions into VLN-CE episodes, or the authors' layout.
    #[command(subcommand)]
    Export(Export),
}

#[derive(Debug, Subcommand)]
pub(super) enum Import {
    /// An R2R-CE episodes file.
    #[command(name = "r2r-ce", long_about = IMPORT_HELP, after_help = IMPORT_EXAMPLES)]
    R2rCe(ImportArgs),
    /// An RxR-CE episodes file.
    #[command(name = "rxr-ce", long_about = IMPORT_HELP, after_help = IMPORT_EXAMPLES)]
    RxrCe(ImportArgs),
    /// The authors' rendered layout (episode_*/sample.json with frames, overlays and masks).
    #[command(long_about = AUTHORS_HELP)]
    Authors(AuthorsImport),
}

#[derive(Debug, Subcommand)]
pub(super) enum Export {
    /// The authors' rendered layout, for their trainer.
    #[command(long_about = AUTHORS_HELP)]
    Authors(AuthorsExport),
    /// Generated instructions into VLN-CE episode files (augmentation data, the paper's Setting B).
    #[command(long_about = VLNCE_EXPORT_HELP, after_help = VLNCE_EXPORT_EXAMPLES)]
    Vlnce(VlnceExport),
}

const VLNCE_EXPORT_HELP: &str = "\
Writes the episodes of a VLN-CE episodes file (R2R-CE, RxR-CE) with the instructions of records
in place of the human ones, for training a navigation agent on generated instructions (the
paper's Setting B). Each episode is copied whole but for instruction.instruction_text, replaced,
and instruction.instruction_tokens, dropped (they index the old text's vocabulary); episodes that
no record gives an instruction are left out. A record stands for the episodes named in its
source.episode_id or source.episode_ids (records of `vti dataset import`, per episode or per
trajectory), or else for every episode of its source.trajectory_id. The output is gzip-compressed
when its name ends in .gz, and written atomically.";

const VLNCE_EXPORT_EXAMPLES: &str = "\
Examples:
  vti dataset import r2r-ce --episodes train.json.gz | vti keyframes | vti describe \\
    --format jsonl > described.jsonl
  vti dataset export vlnce --template train.json.gz --out train_generated.json.gz described.jsonl";

#[derive(Debug, clap::Args)]
pub(super) struct VlnceExport {
    /// Record files (JSON Lines, - for stdin) with instructions.
    records: Vec<PathBuf>,
    /// The VLN-CE episodes file whose episodes are copied.
    #[arg(long, value_name = "FILE")]
    template: PathBuf,
    /// The episodes file to write (.json or .json.gz).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

const AUTHORS_HELP: &str = "\
The authors' rendered layout: one folder episode_<id>/ per trajectory, with a sample.json that
names its actions, events (action_events, action_events_text), frames (the overlays), clean
frames and VTP masks. `vti dataset import authors DIR` reads every episode as a record (events
with the authors' texts, keyframes with overlay, image and mask, the instruction as the
reference), so vti trains and evaluates on data the authors' scripts made. `vti dataset export
authors --out DIR RECORDS` writes records that went through vti render in that layout (PNG copies
of overlays, clean frames and masks), so the authors' trainer can train on data vti made.";

#[derive(Debug, clap::Args)]
pub(super) struct AuthorsImport {
    /// The folder with the episode_* folders.
    dir: PathBuf,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub(super) struct AuthorsExport {
    /// Record files (JSON Lines, - for stdin) with keyframes from vti render.
    records: Vec<PathBuf>,
    /// The folder to write the episode_* folders into.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub(super) struct ImportArgs {
    /// Episodes file (.json or .json.gz).
    #[arg(long, value_name = "FILE")]
    episodes: PathBuf,
    /// Ground-truth actions for the episodes (the matching *_gt.json.gz).
    #[arg(long, value_name = "FILE")]
    gt: Option<PathBuf>,
    /// One record per episode, or one per trajectory with all its instructions as references.
    #[arg(long, value_enum, default_value = "episode")]
    group: Grouping,
    /// Re-express turns with this step in degrees (30 for the paper's action space).
    #[arg(long, value_name = "DEG")]
    turn_deg: Option<f64>,
    /// Turn step of the file's actions, if not the dataset's usual one (15 for R2R-CE, 30 for RxR-CE).
    #[arg(long, value_name = "DEG")]
    source_turn_deg: Option<f64>,
    /// Split name written into records [default: the file name without .json.gz].
    #[arg(long)]
    split: Option<String>,
    /// Keep only instructions whose language code starts with this [default: en for rxr-ce, all for r2r-ce].
    #[arg(long, value_name = "CODE")]
    language: Option<String>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

pub(super) fn run(cmd: Command, g: &super::Globals) -> anyhow::Result<()> {
    let (dataset, args) = match cmd {
        Command::Import(Import::R2rCe(a)) => (Dataset::R2rCe, a),
        Command::Import(Import::RxrCe(a)) => (Dataset::RxrCe, a),
        Command::Import(Import::Authors(a)) => {
            let records = authors::import(&a.dir)?;
            let mut out = Output::create(a.output.as_deref())?;
            for r in &records {
                out.record(r).context("writing records")?;
            }
            out.finish()?;
            return Ok(());
        }
        Command::Export(Export::Authors(a)) => {
            let records = crate::io::read_records(&a.records)?;
            let n = authors::export(&records, &g.workdir(), &a.out)?;
            eprintln!("vti: wrote {n} episodes to {}", a.out.display());
            return Ok(());
        }
        Command::Export(Export::Vlnce(a)) => {
            let records = crate::io::read_records(&a.records)?;
            let done = crate::datasets::vlnce::export(&a.template, &records, &a.out)?;
            eprintln!(
                "vti: wrote {} episodes with generated instructions to {} ({} without one left out)",
                done.written,
                a.out.display(),
                done.left_out
            );
            return Ok(());
        }
    };
    let native = dataset.native_space();
    let opts = ImportOptions {
        dataset,
        split: args.split,
        group: args.group,
        native_space: args.source_turn_deg.map(|t| crate::actions::ActionSpace {
            turn_deg: t,
            ..native
        }),
        turn_deg: args.turn_deg,
        language: args
            .language
            .or_else(|| (dataset == Dataset::RxrCe).then(|| "en".to_string())),
    };
    let records = vlnce::import(&args.episodes, args.gt.as_deref(), &opts)?;
    let mut out = Output::create(args.output.as_deref())?;
    for r in &records {
        out.record(r).context("writing records")?;
    }
    out.finish()?;
    Ok(())
}

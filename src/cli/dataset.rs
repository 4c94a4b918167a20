//! `vti dataset import`: VLN-CE episode files to records.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;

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
    /// Import a VLN-CE episodes file (R2R-CE, RxR-CE).
    #[command(long_about = IMPORT_HELP, after_help = IMPORT_EXAMPLES)]
    Import(ImportArgs),
}

#[derive(Debug, clap::Args)]
pub(super) struct ImportArgs {
    /// Dataset the file belongs to (decides the native turn step).
    #[arg(value_enum)]
    dataset: Dataset,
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

pub(super) fn run(cmd: Command) -> anyhow::Result<()> {
    let Command::Import(args) = cmd;
    let native = args.dataset.native_space();
    let opts = ImportOptions {
        dataset: args.dataset,
        split: args.split,
        group: args.group,
        native_space: args.source_turn_deg.map(|t| crate::actions::ActionSpace {
            turn_deg: t,
            ..native
        }),
        turn_deg: args.turn_deg,
        language: args
            .language
            .or_else(|| (args.dataset == Dataset::RxrCe).then(|| "en".to_string())),
    };
    let records = vlnce::import(&args.episodes, args.gt.as_deref(), &opts)?;
    let mut out = Output::create(args.output.as_deref())?;
    for r in &records {
        out.record(r).context("writing records")?;
    }
    out.finish()?;
    Ok(())
}

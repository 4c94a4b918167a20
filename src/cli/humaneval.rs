//! `vti humaneval`: the rating sheet of the human evaluation, and the summary of its ratings.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Subcommand;

use crate::io::Output;
use crate::report::humaneval::{self, System};

pub(super) const HELP: &str = "\
The human evaluation of the paper's §4.6 (Table 7): raters score instructions from several
systems on four 1-5 scales, Action (the moves and turns, in order), Landmark (the objects and
places named), Direction (headings and turn angles) and Followability (whether a newcomer could
walk the route), seeing the keyframes without overlays so that only the instruction is judged.

`sheet` writes the page raters fill in; `summarize` turns the files they send back into the
table.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti --workdir w humaneval sheet --system vti=vti.jsonl --system gpt=gpt.jsonl --out sheet
  # send sheet/index.html and sheet/images/ to each rater; keep sheet/key.json
  vti humaneval summarize --key sheet/key.json ratings-*.json
  vti humaneval summarize --key sheet/key.json --format json alice.json bob.json";

const SHEET_HELP: &str = "\
Writes a static rating sheet to the folder --out: index.html (open it from disk; no server and
no network), images/ (each keyframe's plain view, never its overlay) and key.json.

Every record of every system (--system NAME=RECORDS, records with `instruction` and keyframe
images, e.g. from `vti video --format jsonl` with a --workdir) is one item under an opaque id.
The page shows no system names. A rater enters a name or id and gets the items one at a time in
an order shuffled from that id and --seed (the same order every time the rater opens the
sheet), with the four scales, previous/next, progress, and a button that downloads the ratings
as JSON (rater id, sheet id, each rated item's opaque id and its four scores). Work in progress
is kept in the browser's local storage.

key.json maps each opaque id to its system and record. It is not part of the page: keep it
from raters, and give it to `vti humaneval summarize`. Records with the same id in different
systems (the same video) show the same keyframes. The folder is written whole or not at all.";

const SUMMARIZE_HELP: &str = "\
Summarises downloaded ratings (one file per rater) against the sheet's key: per system and
dimension, each rater's scores are first averaged over the items of that system they rated;
the table gives the mean of those per-rater means ± their sample standard deviation (n - 1)
across raters (n/a with one rater), like the paper's \"mean±std over annotators\", with the
number of raters and of rated items.

Refused with a one-line error: ratings of another sheet, item ids the key does not have, scores
that are not whole numbers from 1 to 5, an item rated twice in a file, and two files of one
rater.";

#[derive(Debug, Subcommand)]
pub(super) enum Command {
    /// Write the rating sheet (a static page, its images and the key).
    #[command(long_about = SHEET_HELP, after_help = EXAMPLES)]
    Sheet(SheetArgs),
    /// Summarise raters' downloaded ratings as the table of mean ± std over raters.
    #[command(long_about = SUMMARIZE_HELP, after_help = EXAMPLES)]
    Summarize(SummarizeArgs),
}

#[derive(Debug, clap::Args)]
pub(super) struct SheetArgs {
    /// A system and its records (JSON Lines); give one per system.
    #[arg(long = "system", value_name = "NAME=RECORDS", required = true)]
    systems: Vec<String>,
    /// The folder to write the sheet to.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seeds the opaque ids and every rater's order.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    /// A table like the paper's Table 7.
    Table,
    /// One JSON object: per system, each dimension's mean and std, raters and items.
    Json,
}

#[derive(Debug, clap::Args)]
pub(super) struct SummarizeArgs {
    /// The sheet's key.json.
    #[arg(long, value_name = "FILE")]
    key: PathBuf,
    /// Ratings files downloaded from the sheet, one per rater.
    #[arg(value_name = "RATINGS", required = true)]
    ratings: Vec<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
}

pub(super) fn run(cmd: Command, g: &super::Globals) -> anyhow::Result<()> {
    match cmd {
        Command::Sheet(args) => sheet(args, g),
        Command::Summarize(args) => summarize(args),
    }
}

fn sheet(args: SheetArgs, g: &super::Globals) -> anyhow::Result<()> {
    let mut systems = Vec::new();
    for spec in &args.systems {
        let Some((name, path)) = spec.split_once('=') else {
            bail!("--system {spec}: expected NAME=RECORDS");
        };
        let name = name.trim();
        if name.is_empty() || path.is_empty() {
            bail!("--system {spec}: expected NAME=RECORDS");
        }
        let records = crate::report::read_records(path.as_ref())?;
        systems.push(System {
            name: name.to_string(),
            records,
        });
    }
    let key = humaneval::write_sheet(&systems, &g.workdir(), args.seed, &args.out)
        .with_context(|| format!("writing the sheet to {}", args.out.display()))?;
    eprintln!(
        "vti: sheet {} with {} items from {} systems: {} (keep {} from raters)",
        key.sheet,
        key.items.len(),
        key.systems.len(),
        args.out.join("index.html").display(),
        args.out.join("key.json").display()
    );
    Ok(())
}

fn summarize(args: SummarizeArgs) -> anyhow::Result<()> {
    let key = humaneval::read_key(&args.key)?;
    let ratings = args
        .ratings
        .iter()
        .map(|p| humaneval::read_ratings(p, &key))
        .collect::<crate::Result<Vec<_>>>()?;
    let summary = humaneval::summarize(&key, &ratings)?;
    let mut out = Output::create(None)?;
    match args.format {
        Format::Table => {
            for line in humaneval::table(&summary).lines() {
                out.line(line)?;
            }
        }
        Format::Json => out.line(&humaneval::to_json(&key, &summary, ratings.len()).to_string())?,
    }
    out.finish()?;
    Ok(())
}

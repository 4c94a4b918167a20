//! `vti report`: a static HTML report of records.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::report::{self, Entry, Options};

pub(super) const HELP: &str = "\
Writes a static HTML report of records to the folder --out: index.html with one row per record
(thumbnail, id, instruction, events, faithfulness score, time) and the items that failed, and
records/ID/index.html for each record: its keyframes beside their overlays, a top-down plot of
the path (the pseudo-action path from the steps' poses, the tracked camera path, the
keyframes), the events, the instruction, the references, faithfulness (the record's
`faithfulness` object, every key shown), the stage timings (`batch.seconds`) and the segment of
the video (`segment`), when the record has them.

The tracked camera path comes from --poses (what `vti track --poses` writes; its lines are
matched to records by id), else from the record's `camera_path` (a list of {t, frame, pose,
method}). Keyframe images and overlays are copied from the work directory (--workdir, where the
records' paths point) into the report, so the folder can be moved; a missing one is an error.
The pages need no server and no network: open index.html from disk. The folder is written whole
or not at all, and replaces a report written there before; any other folder that is not empty
is refused.

A RECORDS argument that is a folder is a batch folder (`vti batch --out`): its *.jsonl files
other than failures.jsonl are read as records (in name order: results.jsonl), its
failures.jsonl (lines {\"item\", \"error\"}) lists the items that failed, and its work/ is the
work directory of its records unless --workdir is given. --failures names a failures list
directly.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti --workdir w video --format jsonl tour.mp4 > described.jsonl
  vti --workdir w report described.jsonl --out report && xdg-open report/index.html
  vti track --poses poses.jsonl tour.mp4 > /dev/null
  vti --workdir w report described.jsonl --poses poses.jsonl --out report
  vti report batch/ --out batch-report     # batch/results.jsonl, failures.jsonl, work/";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, plain or gzip; `-` for stdin), or batch folders.
    #[arg(value_name = "RECORDS", required = true)]
    inputs: Vec<PathBuf>,
    /// The folder to write the report to.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Per-frame camera poses from `vti track --poses`, for the tracked camera path.
    #[arg(long, value_name = "FILE")]
    poses: Option<PathBuf>,
    /// Failed items to list (JSON Lines of {\"item\", \"error\"}), as a batch writes them.
    #[arg(long, value_name = "FILE")]
    failures: Option<PathBuf>,
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let mut options = Options::default();
    let mut entries = Vec::new();
    let mut add = |records: Vec<crate::record::Record>, workdir: &Path| {
        entries.extend(records.into_iter().map(|record| Entry {
            record,
            workdir: workdir.to_path_buf(),
        }));
    };
    for input in &args.inputs {
        if input.is_dir() {
            // A batch folder keeps its artefacts in its own work/ (what `vti batch` writes),
            // unless --workdir says otherwise.
            let workdir = match &g.workdir {
                Some(w) => w.clone(),
                None if input.join("work").is_dir() => input.join("work"),
                None => g.workdir(),
            };
            for f in &batch_files(input)? {
                add(report::read_records(f)?, &workdir);
            }
            let failures = input.join("failures.jsonl");
            if failures.is_file() {
                options.failures.extend(report::read_failures(&failures)?);
            }
        } else if input.exists() || input.as_os_str() == "-" {
            add(report::read_records(input)?, &g.workdir());
        } else {
            bail!("{}: no such file or folder", input.display());
        }
        options.inputs.push(input.display().to_string());
    }
    if let Some(f) = &args.failures {
        options.failures.extend(report::read_failures(f)?);
    }
    if let Some(p) = &args.poses {
        options.poses = report::read_poses(p)?;
    }
    let written = report::write(&entries, &options, &args.out)
        .with_context(|| format!("writing the report to {}", args.out.display()))?;
    eprintln!(
        "vti: report of {} records ({} images, {} failed items): {}",
        written.pages,
        written.images,
        options.failures.len(),
        args.out.join("index.html").display()
    );
    Ok(())
}

/// The record files of a batch folder: its `*.jsonl` files but `failures.jsonl`, by name.
fn batch_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|e| e == "jsonl")
                && p.file_name().is_some_and(|n| n != "failures.jsonl")
        })
        .collect();
    files.sort();
    if files.is_empty() && !dir.join("failures.jsonl").is_file() {
        bail!("{}: a folder with no record files (*.jsonl)", dir.display());
    }
    Ok(files)
}

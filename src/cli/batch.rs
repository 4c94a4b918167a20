//! `vti batch`: many videos, sharded and resumable.

use std::path::PathBuf;

use crate::batch::{self, Batch, Shard, Store};

use super::args::{
    ApiArgs, MethodArgs, SpeakerArg, StyleArg, VideoArgs, VlmArgs, api_summary, speaker,
};
use super::{Bars, Globals};

pub(super) const HELP: &str = "\
Runs `vti video` over many videos: every video below a folder, the files a glob names (quote it:
'tours/*.mp4'), or a manifest (.csv with a header, or .jsonl) of paths with optional per-video
id, fov, intrinsics (\"fx fy cx cy\"), distortion (\"k1 k2 p1 p2 [k3]\", OpenCV's
radial-tangential model, or \"k1 k2 k3 k4\" with camera fisheye), eye_height, start and end
(seconds), and truth (a ground-truth camera path; truth_format tum, csv, kitti, seven-scenes or
vti; truth_up \"x y z\" where the truth's mean up is not its up, e.g. \"0 0 1\" for TUM's): each
record then carries its scores against it and their picture, which `vti report` shows.
Relative manifest paths are relative to the manifest.

--shard I/N takes the I-th of N shares (counted from 1; by a hash of each video's id, so adding
videos does not move the others), so that the jobs of a Slurm array or a Kubernetes indexed job
split the work with no coordination; they may share one --out folder. --shard auto reads the
share from the scheduler: a Slurm array task's SLURM_ARRAY_TASK_ID among SLURM_ARRAY_TASK_COUNT
(from SLURM_ARRAY_TASK_MIN), or a Kubernetes indexed job's JOB_COMPLETION_INDEX among --shards N
(the job's completions, which Kubernetes does not tell its pods); examples/slurm/ and
examples/k8s/ hold a job script and a job for each. Each finished video is
stored at once and atomically in OUT/items/ (its records, one per segment of the video; a video
that fails is stored with its reason and the others go on); a rerun skips finished videos and
tries failed ones again, so a killed batch resumes where it stopped. After each run
OUT/results.jsonl (every finished video's records, by id), OUT/failures.jsonl ({item, video,
error}) and OUT/summary.json are rebuilt from all stored videos, whichever shards ran: the same
as one uninterrupted run, but for the timings. Keyframes and overlays go to OUT/work/ (the
records' paths are relative to it: `vti report OUT --out OUT/report`).

Each record has `batch` ({item, video, seconds per stage}), `faithfulness` (how the instruction
agrees with the route: see `vti eval --help`, with its score) and `camera_path` (every tracked
frame: t, frame, pose, method). Nothing goes to stdout; the summary goes to stderr and the exit
status is 1 when a video failed.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti batch tours/ --out runs/tours
  vti batch 'tours/*.mp4' --out runs/tours --jobs 4
  vti batch manifest.csv --out runs/yt --shard 3/16
  sbatch --array=0-15 examples/slurm/batch.sbatch      (runs vti batch ... --shard auto)";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Folders, globs, manifests (.csv, .jsonl) or videos.
    #[arg(value_name = "INPUT", required = true)]
    inputs: Vec<PathBuf>,
    /// The output folder (created; shared by all shards and reruns).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Take the I-th of N shares of the videos, or `auto`: the share a Slurm array task or a
    /// Kubernetes indexed job is.
    #[arg(long, value_name = "I/N|auto", default_value = "1/1")]
    shard: ShardArg,
    /// The number of shares for --shard auto in a Kubernetes indexed job (its completions); in
    /// a Slurm array, if given, the array's size.
    #[arg(long, value_name = "N")]
    shards: Option<u64>,
    /// Videos processed at once [default: half of --threads or the cores, at least one].
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    #[command(flatten)]
    method: MethodArgs,
    /// Instruction style.
    #[arg(long, value_enum, default_value = "auto")]
    style: StyleArg,
    /// Which speaker writes the instructions (a VLM is loaded once per job).
    #[arg(long, value_enum, default_value = "builtin")]
    speaker: SpeakerArg,
    #[command(flatten)]
    video: VideoArgs,
    #[command(flatten)]
    vlm: VlmArgs,
    #[command(flatten)]
    api: ApiArgs,
}

/// `--shard`: a share, or the scheduler's.
#[derive(Debug, Clone, Copy)]
enum ShardArg {
    Auto,
    Given(Shard),
}

impl std::str::FromStr for ShardArg {
    type Err = String;
    fn from_str(s: &str) -> Result<ShardArg, String> {
        match s {
            "auto" => Ok(ShardArg::Auto),
            _ => s.parse().map(ShardArg::Given),
        }
    }
}

impl Args {
    /// This job's share of the videos.
    fn shard(&self) -> anyhow::Result<Shard> {
        match self.shard {
            ShardArg::Given(s) if self.shards.is_some_and(|n| n != s.count) => anyhow::bail!(
                "--shards {} does not fit --shard {}/{}",
                self.shards.unwrap_or_default(),
                s.index,
                s.count
            ),
            ShardArg::Given(s) => Ok(s),
            ShardArg::Auto => {
                let var = |name: &str| std::env::var(name).ok();
                Shard::from_scheduler(&var, self.shards).map_err(anyhow::Error::msg)
            }
        }
    }
}

pub(super) fn run(args: Args, g: &Globals) -> anyhow::Result<()> {
    let shard = args.shard()?;
    let items = batch::discover(&args.inputs)?;
    if items.is_empty() {
        anyhow::bail!(
            "no videos in {}",
            args.inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let store = Store::open(&args.out)?;
    let api = match args.speaker {
        SpeakerArg::Api => Some(args.api.load(&args.vlm)?),
        _ => None,
    };
    let job = Batch {
        items: &items,
        shard,
        jobs: args
            .jobs
            .unwrap_or_else(|| (crate::parallel::threads() / 2).max(1)),
        method: args.method.method(args.video.options()?),
        style: args.style.style(),
        fail_fast: g.fail_fast,
    };
    let make_speaker = || {
        speaker(args.speaker, &args.vlm, api.as_ref(), args.method.preset)
            .map_err(|e| crate::Error::Usage(format!("{e:#}")))
    };
    let bars = Bars::default();
    let report = batch::run(&job, &store, &make_speaker, &bars);
    drop(bars);
    if let Some(a) = &api {
        eprintln!("{}", api_summary(a));
    }
    let report = report?;
    eprintln!("{}", said(shard, &report, &args.out));
    if report.failed > 0 {
        return Err(super::Reported.into());
    }
    Ok(())
}

/// The run's line on stderr: this shard's videos, and where all shards stand.
fn said(shard: Shard, report: &batch::Report, out: &std::path::Path) -> String {
    let summary = &report.summary;
    let rate = if report.ran > 0 {
        format!(
            " ({:.2} s per video, {} jobs)",
            report.seconds / report.ran as f64,
            report.jobs
        )
    } else {
        String::new()
    };
    format!(
        "batch {}/{}: {} videos run ({} failed), {} already done, in {:.1} s{rate}; \
         all shards: {} of {} done, {} failed, {} pending ({})",
        shard.index,
        shard.count,
        report.ran,
        report.failed,
        report.skipped,
        report.seconds,
        summary["done"],
        summary["items"],
        summary["failed"],
        summary["pending"],
        out.join("summary.json").display(),
    )
}

//! `vti batch`: many videos, sharded and resumable.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::json;

use crate::batch::{self, Item, Outcome, Shard, Store};
use crate::edtc::{self, Compress};
use crate::keyframe_images::KeyframeImages;
use crate::preset::Preset;
use crate::record::Record;
use crate::speaker::Describe;
use crate::stage::{Context, Quiet, Stage};
use crate::track::{self, Intrinsics};
use crate::vtp::{self, Render};

use super::args::{ApiArgs, SpeakerArg, StyleArg, VideoArgs, VlmArgs, api_summary, speaker};

pub(super) const HELP: &str = "\
Runs `vti video` over many videos: every video below a folder, the files a glob names (quote it:
'tours/*.mp4'), or a manifest (.csv with a header, or .jsonl) of paths with optional per-video
id, fov, intrinsics (\"fx fy cx cy\"), eye_height, start and end (seconds). Relative manifest
paths are relative to the manifest.

--shard I/N takes the I-th of N shares (counted from 1; by a hash of each video's id, so adding
videos does not move the others), so that the jobs of a Slurm array or a Kubernetes indexed job
split the work with no coordination; they may share one --out folder. Each finished video is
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
  vti batch manifest.csv --out runs/yt --shard $SLURM_ARRAY_TASK_ID/16";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Folders, globs, manifests (.csv, .jsonl) or videos.
    #[arg(value_name = "INPUT", required = true)]
    inputs: Vec<PathBuf>,
    /// The output folder (created; shared by all shards and reruns).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Take the I-th of N shares of the videos.
    #[arg(long, value_name = "I/N", default_value = "1/1")]
    shard: Shard,
    /// Videos processed at once [default: half the cores, at least one].
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// The reading of the method every stage follows.
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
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

/// The track options for `item`: the command line's, with the manifest's camera and extent.
fn options_for(base: &track::Options, item: &Item) -> track::Options {
    let mut opts = base.clone();
    if let Some(k) = item.intrinsics {
        opts.intrinsics = Intrinsics::Explicit(k);
    } else if let Some(f) = item.fov {
        opts.intrinsics = Intrinsics::Fov(f);
    }
    if let Some(h) = item.eye_height {
        opts.odometry.eye_height = h;
    }
    opts.start = item.start.or(opts.start);
    opts.end = item.end.or(opts.end);
    opts
}

/// One job's stages: the speaker is made once, the rest per video. A video with shot cuts gives
/// one record per segment (`--cuts`), each described on its own.
struct Job<'a> {
    args: &'a Args,
    base: track::Options,
    describe: Describe,
}

impl Job<'_> {
    fn run(&mut self, item: &Item, store: &Store) -> crate::Result<Vec<Record>> {
        let workdir = store.workdir();
        let cx = Context::new(&workdir, &Quiet);
        let opts = options_for(&self.base, item);
        let clock = Instant::now();
        let segments = track::track_segments(&item.video, &item.id, &opts, &Quiet)?;
        // Tracking is one pass over the video: its time is shared by the segments.
        let track_s = clock.elapsed().as_secs_f64() / segments.len().max(1) as f64;
        let mut records = Vec::with_capacity(segments.len());
        for tracked in segments {
            let mut record = tracked.record;
            record.extra.insert(
                "camera_path".into(),
                json!(
                    tracked
                        .frames
                        .iter()
                        .map(|f| json!({"t": f.t, "frame": f.index, "pose": f.pose,
                        "method": format!("{:?}", f.method).to_lowercase()}))
                        .collect::<Vec<_>>()
                ),
            );
            let mut seconds = BTreeMap::from([("track".to_string(), track_s)]);
            let mut stages: Vec<(&str, Box<dyn Stage>)> = vec![
                (
                    "keyframes",
                    Box::new(Compress::new(edtc::Preset::from(self.args.preset))),
                ),
                ("frames", Box::new(KeyframeImages { opts: opts.clone() })),
                (
                    "render",
                    Box::new(Render {
                        opts: vtp::Options {
                            preset: self.args.preset,
                            ..vtp::Options::default()
                        },
                    }),
                ),
            ];
            for (name, stage) in &mut stages {
                let clock = Instant::now();
                stage.apply(&mut record, &cx)?;
                seconds.insert(name.to_string(), clock.elapsed().as_secs_f64());
            }
            let clock = Instant::now();
            self.describe.apply(&mut record, &cx)?;
            seconds.insert("describe".into(), clock.elapsed().as_secs_f64());
            batch::annotate(&mut record, item, &seconds);
            records.push(record);
        }
        Ok(records)
    }
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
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
    let mine: Vec<&Item> = items.iter().filter(|i| args.shard.takes(&i.id)).collect();
    let todo: Vec<&Item> = mine
        .iter()
        .copied()
        .filter(|i| !store.is_done(&i.id))
        .collect();
    let skipped = mine.len() - todo.len();
    let jobs = args
        .jobs
        .unwrap_or_else(|| (std::thread::available_parallelism().map_or(1, |n| n.get()) / 2).max(1))
        .clamp(1, todo.len().max(1));
    let bar = ProgressBar::with_draw_target(Some(todo.len() as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} videos, {elapsed} (ETA {eta}) {msg}",
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("batch {}/{}", args.shard.index, args.shard.count));
    let api = match args.speaker {
        SpeakerArg::Api => Some(args.api.load(&args.vlm)?),
        _ => None,
    };
    let clock = Instant::now();
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<(&Item, Outcome)>();
    let mut failed_now = 0;
    let stored: anyhow::Result<()> = std::thread::scope(|scope| {
        let mut handles = Vec::new();
        for _ in 0..jobs {
            let (tx, next, todo, store, args, api) =
                (tx.clone(), &next, &todo, &store, &args, &api);
            handles.push(scope.spawn(move || -> anyhow::Result<()> {
                let speaker = speaker(args.speaker, &args.vlm, api.as_ref(), args.preset)?;
                let mut job = Job {
                    args,
                    base: args.video.options(),
                    describe: Describe {
                        speaker,
                        style: args.style.style(),
                        compress: None,
                    },
                };
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(item) = todo.get(k) else {
                        return Ok(());
                    };
                    let outcome = match job.run(item, store) {
                        Ok(records) => Outcome::Done(records),
                        Err(e) => Outcome::Failed(e.to_string()),
                    };
                    if tx.send((item, outcome)).is_err() {
                        return Ok(());
                    }
                }
            }));
        }
        drop(tx);
        for (item, outcome) in rx {
            if let Outcome::Failed(why) = &outcome {
                failed_now += 1;
                bar.suspend(|| eprintln!("vti: {why}"));
                if g.fail_fast {
                    store.put(item, &outcome)?;
                    anyhow::bail!("stopped at the first failure (--fail-fast)");
                }
            }
            store.put(item, &outcome)?;
            bar.inc(1);
        }
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("a batch job stopped unexpectedly"))??;
        }
        Ok(())
    });
    bar.finish_and_clear();
    if let Some(a) = &api {
        eprintln!("{}", api_summary(a));
    }
    stored?;
    let summary = store.collect(&items)?;
    let ran = todo.len();
    let took = clock.elapsed().as_secs_f64();
    eprintln!(
        "batch {}/{}: {ran} videos run ({failed_now} failed), {skipped} already done, in {took:.1} s{}; \
         all shards: {} of {} done, {} failed, {} pending ({})",
        args.shard.index,
        args.shard.count,
        if ran > 0 {
            format!(" ({:.2} s per video, {jobs} jobs)", took / ran as f64)
        } else {
            String::new()
        },
        summary["done"],
        summary["items"],
        summary["failed"],
        summary["pending"],
        args.out.join("summary.json").display(),
    );
    if failed_now > 0 {
        return Err(super::Reported.into());
    }
    Ok(())
}

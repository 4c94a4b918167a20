//! Many videos at once: the items of a folder, a glob or a manifest, split into shards that
//! independent jobs run with no coordination (a Slurm array, a Kubernetes indexed job), each
//! item's result stored atomically so that a killed run resumes where it stopped.
//!
//! The output folder holds, per item, `items/<id>.jsonl` (its records, one per video segment) or
//! `items/<id>.failed.json` (`{item, video, error}`), each written to a temporary file and
//! renamed. After every run, `results.jsonl` (every finished item's records, by id),
//! `failures.jsonl` and `summary.json` are rebuilt from the item files, so they are the same
//! whichever shards ran, in whatever order, and however often they were interrupted. Artefacts
//! (keyframes, overlays) go to `work/`, which the records' paths are relative to.

mod items;
mod shard;
mod store;

pub use items::{Item, Truth, discover, manifest};
pub use shard::Shard;
pub use store::{Outcome, Store, annotate};

use std::collections::BTreeMap;
use std::time::Instant;

use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::method::Method;
use crate::record::Record;
use crate::speaker::{Describe, Speaker, Style};
use crate::stage::{Context, Progress, Quiet, Stage};
use crate::metrics::trajectory;
use crate::track::{self, Intrinsics};

/// One run of a batch: this shard's share of the items, the method, and how many at once.
pub struct Batch<'a> {
    /// Every item of the batch (all shards').
    pub items: &'a [Item],
    /// This job's share.
    pub shard: Shard,
    /// Items processed at once, each job with a speaker of its own.
    pub jobs: usize,
    /// How each stage reads the method (the manifest's camera overrides `track`'s per item).
    pub method: Method,
    /// The instruction style; `None` picks it per record.
    pub style: Option<Style>,
    /// Stop at the first item that fails.
    pub fail_fast: bool,
}

/// How a run of a batch went.
#[derive(Debug, Clone)]
pub struct Report {
    /// Items run now.
    pub ran: usize,
    /// Of which failed.
    pub failed: usize,
    /// This shard's items finished in earlier runs.
    pub skipped: usize,
    /// Jobs that ran them.
    pub jobs: usize,
    /// Wall time of the run.
    pub seconds: f64,
    /// `summary.json`, over every shard's stored items.
    pub summary: Value,
}

/// The track options for `item`: `base`, with the manifest's camera and extent.
fn options_for(base: &track::Options, item: &Item) -> track::Options {
    let mut opts = base.clone();
    if let Some(k) = item.intrinsics {
        opts.intrinsics = Intrinsics::Explicit(k);
    } else if let Some(f) = item.fov {
        opts.intrinsics = Intrinsics::Fov(f);
    }
    if let Some(lens) = item.lens {
        opts.lens = lens;
    }
    if let Some(h) = item.eye_height {
        opts.odometry.eye_height = h;
    }
    opts.start = item.start.or(opts.start);
    opts.end = item.end.or(opts.end);
    opts
}

/// The method applied to one item: tracking (one record per shot of the video), then every
/// later stage on each record, timed per stage.
fn run_item(
    method: &Method,
    describe: &mut Describe,
    item: &Item,
    store: &Store,
) -> Result<Vec<Record>> {
    let workdir = store.workdir();
    let cx = Context::new(&workdir, &Quiet);
    let opts = options_for(&method.track, item);
    let clock = Instant::now();
    // The truth is read before the video is tracked: a missing or malformed one fails the item
    // at once.
    let truth = match &item.truth {
        Some(t) => Some(read_truth(t).map_err(|message| Error::Unusable {
            id: item.id.clone(),
            message,
        })?),
        None => None,
    };
    let segments = track::track_segments(&item.video, &item.id, &opts, &Quiet)?;
    // Tracking is one pass over the video: its time is shared by the segments.
    let track_s = clock.elapsed().as_secs_f64() / segments.len().max(1) as f64;
    let mut records = Vec::with_capacity(segments.len());
    for tracked in segments {
        let mut record = tracked.record;
        let path: Vec<Value> = tracked
            .frames
            .iter()
            .map(|f| {
                json!({"t": f.t, "frame": f.index, "pose": f.pose,
                       "method": format!("{:?}", f.method).to_lowercase()})
            })
            .collect();
        record.extra.insert("camera_path".into(), json!(path));
        if let (Some(gt), Some(t)) = (&truth, &item.truth) {
            let scored = against_truth(&record.id, &tracked.frames, gt, t, &workdir)?;
            record.extra.insert("truth".into(), scored);
        }
        let mut seconds = BTreeMap::from([("track".to_string(), track_s)]);
        for (name, mut stage) in method.after_tracking(&opts) {
            let clock = Instant::now();
            stage.apply(&mut record, &cx)?;
            seconds.insert(name.to_string(), clock.elapsed().as_secs_f64());
        }
        let clock = Instant::now();
        describe.apply(&mut record, &cx)?;
        seconds.insert("describe".into(), clock.elapsed().as_secs_f64());
        annotate(&mut record, item, &seconds);
        records.push(record);
    }
    Ok(records)
}

/// The truth's poses, its times counted from its first pose (the video's start).
fn read_truth(truth: &Truth) -> std::result::Result<trajectory::Trajectory, String> {
    // KITTI and 7-Scenes poses carry no times: their frames are taken at 30 per second.
    let mut gt = trajectory::read(&truth.path, truth.format, 30.0).map_err(|e| format!("truth: {e}"))?;
    let t0 = gt.t.first().copied().unwrap_or(0.0);
    gt.t.iter_mut().for_each(|t| *t -= t0);
    Ok(gt)
}

/// A segment's tracked path scored against the truth as `vti eval trajectory` does by default
/// (Sim(3) alignment, since a monocular path has no scale of its own; RPE over a second; the
/// heading about the truth's `up`, else its mean up), its picture written into `workdir`
/// (`truth/ID.png`): `{path, format, plot, score}` for the record's `truth`.
fn against_truth(
    id: &str,
    frames: &[track::TrackedFrame],
    gt: &trajectory::Trajectory,
    truth: &Truth,
    workdir: &std::path::Path,
) -> Result<Value> {
    let est = trajectory::from_vti(frames.iter().map(|f| (f.t, &f.pose)));
    let opts = trajectory::Options {
        align: trajectory::Align::Sim3,
        // Half a frame at 30 per second: truths sampled at the video's frames pair with them.
        max_diff: 0.02,
        offset: 0.0,
        delta: 1.0,
        delta_unit: trajectory::DeltaUnit::Seconds,
        up: truth.up.map(nalgebra::Vector3::from),
    };
    let unusable = |message: String| Error::Unusable {
        id: id.into(),
        message,
    };
    let score = trajectory::score(&est, gt, &opts).map_err(|e| unusable(format!("against the truth: {e}")))?;
    let plot = format!("truth/{}.png", store::file_name(id));
    let file = workdir.join(&plot);
    crate::report::trajectory::write(&file, &score).map_err(|e| Error::io(&file, e))?;
    Ok(json!({
        "path": truth.path,
        "format": truth.format,
        "plot": plot,
        "score": score,
    }))
}

/// Runs `batch`'s share of the items not yet done in `store`, `batch.jobs` at a time, each job
/// with a speaker from `speaker`; stores each item's outcome as it finishes, then rebuilds the
/// store's results and summary. A failed item is said on `progress` and the others go on
/// (unless `fail_fast`).
pub fn run(
    batch: &Batch,
    store: &Store,
    speaker: &(dyn Fn() -> Result<Box<dyn Speaker>> + Sync),
    progress: &dyn Progress,
) -> Result<Report> {
    let mine: Vec<&Item> = batch
        .items
        .iter()
        .filter(|i| batch.shard.takes(&i.id))
        .collect();
    let todo: Vec<&Item> = mine
        .iter()
        .copied()
        .filter(|i| !store.is_done(&i.id))
        .collect();
    let jobs = batch.jobs.clamp(1, todo.len().max(1));
    let clock = Instant::now();
    progress.start(
        &format!("batch {}/{}: videos", batch.shard.index, batch.shard.count),
        todo.len() as u64,
    );
    let (mut finished, mut failed) = (0, 0);
    let mut stored: Result<()> = Ok(());
    let ran = crate::parallel::pool(
        &todo,
        jobs,
        || {
            Ok::<_, Error>(Describe {
                speaker: speaker()?,
                style: batch.style,
                compress: None,
            })
        },
        |describe, item| match run_item(&batch.method, describe, item, store) {
            Ok(records) => Outcome::Done(records),
            Err(e) => Outcome::Failed(e.to_string()),
        },
        |i, outcome| {
            if let Outcome::Failed(why) = &outcome {
                failed += 1;
                progress.say(&format!("vti: {why}"));
            }
            if stored.is_ok() {
                stored = store.put(todo[i], &outcome);
            }
            finished += 1;
            progress.set(finished);
            let stop = batch.fail_fast && failed > 0;
            stored.is_ok() && !stop
        },
    );
    progress.finish();
    ran?;
    stored?;
    if batch.fail_fast && failed > 0 {
        return Err(Error::Usage(
            "stopped at the first failure (--fail-fast)".into(),
        ));
    }
    Ok(Report {
        ran: todo.len(),
        failed,
        skipped: mine.len() - todo.len(),
        jobs,
        seconds: clock.elapsed().as_secs_f64(),
        summary: store.collect(batch.items)?,
    })
}

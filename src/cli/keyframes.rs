//! `vti keyframes`: EDTC on records that carry actions.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::edtc::{self, Cap, Preset};
use crate::io::{Output, for_each_record};

pub(super) const HELP: &str = "\
Compresses each record's action sequence into navigation events and keyframes with event-driven
trajectory compression (EDTC): run-length segments, a split of over-long walks, combos of small
steps, and a cap on the number of frames. Writes the record with `events`, `keyframes` (the start
frame, then the frame after each event) and `edtc` (the parameters used) filled in.

Presets:
  paper          split walks above 4 m, combos of up to 6 small steps, and dynamic
                 priority-based compression (DPC) down to 32 frames
  reference      the authors' code for R2R-CE, as the released checkpoint expects: split above
                 6 m, combos of up to 5, keep the first 32 frames
  reference-rxr  the authors' code for RxR-CE: no split, small walks up to 0.75 m, combos of 5,
                 keep the first 32 frames

Every constant can be overridden. DPC removes the event boundary with the lowest priority
J = lambda_vis * (1 - cosine of appearance features) + lambda_geo * (metres / geo-unit-m +
|net degrees| / geo-unit-deg), merging that event into the next one, until the cap holds; the
first and last frames always stay. The visual term is used when every event boundary has a
feature (steps[].feature) or an image (steps[].image, relative to --workdir); otherwise J is
geometric. Truncation drops the tail of long trajectories, as the authors' code does.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes episodes.jsonl > keyframes.jsonl
  vti dataset import r2r-ce --episodes val_seen.json.gz \\
    --gt val_seen_gt.json.gz | vti keyframes --preset reference
  vti keyframes --preset paper --max-frames 16 --split-m off episodes.jsonl";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Parameter preset; the flags below override single values.
    #[arg(long, value_enum, default_value = "paper")]
    preset: Preset,
    /// Split walks longer than this many metres in two (`off`: never) [paper 4, reference 6].
    #[arg(long, value_name = "M|off", value_parser = parse_split)]
    split_m: Option<SplitArg>,
    /// A walk of at most this many metres is a small step [0.5; reference-rxr 0.75].
    #[arg(long, value_name = "M")]
    small_forward_m: Option<f64>,
    /// A turn of at most this many degrees is a small step [30].
    #[arg(long, value_name = "DEG")]
    small_turn_deg: Option<f64>,
    /// Most small steps in one combo event [paper 6, reference 5].
    #[arg(long, value_name = "N")]
    max_parts: Option<usize>,
    /// Most frames kept, counting the start frame [32].
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
    /// How the frame cap is enforced [paper dpc, reference truncate].
    #[arg(long, value_enum)]
    cap: Option<Cap>,
    /// DPC weight of visual change [1].
    #[arg(long, value_name = "W")]
    lambda_vis: Option<f64>,
    /// DPC weight of geometric change [1].
    #[arg(long, value_name = "W")]
    lambda_geo: Option<f64>,
    /// Metres of walking that count as one unit of geometric change [1].
    #[arg(long, value_name = "M")]
    geo_unit_m: Option<f64>,
    /// Degrees of turning that count as one unit of geometric change [45].
    #[arg(long, value_name = "DEG")]
    geo_unit_deg: Option<f64>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    video: super::track::VideoArgs,
}

/// Saves the video frame of each keyframe as `ID/kfNN.png` under the work directory, and
/// names it in the keyframe's `image`.
pub(super) fn write_keyframe_images(
    record: &mut crate::record::Record,
    video: &Path,
    opts: &crate::track::Options,
    workdir: &Path,
) -> anyhow::Result<()> {
    let mut wanted = std::collections::BTreeMap::new();
    let steps = &record.steps;
    for (n, kf) in record.keyframes.iter_mut().flatten().enumerate() {
        let Some(frame) = steps
            .get(kf.step.min(steps.len().saturating_sub(1)))
            .and_then(|s| s.frame)
        else {
            continue;
        };
        let rel = format!("{}/kf{n:02}.png", record.id);
        wanted.entry(frame).or_insert_with(|| workdir.join(&rel));
        let at = wanted[&frame]
            .strip_prefix(workdir)
            .map_or(rel.clone(), |p| p.to_string_lossy().into_owned());
        kf.extra.insert("image".into(), at.into());
    }
    crate::video::write_frames(video, opts.sampling, &wanted)
        .with_context(|| format!("cannot write the keyframes of {}", video.display()))?;
    // With a depth folder, each keyframe's depth map goes beside its image (for the occlusion
    // tests of `vti render`).
    if let crate::track::Depth::Folder(dir) = &opts.depth {
        for kf in record.keyframes.iter_mut().flatten() {
            let Some(frame) = steps.get(kf.step).and_then(|s| s.frame) else {
                continue;
            };
            let Some(image) = kf.extra.get("image").and_then(|v| v.as_str()) else {
                continue;
            };
            let rel = format!("{}.depth.png", image.strip_suffix(".png").unwrap_or(image));
            let (from, to) = (dir.join(format!("{frame:06}.png")), workdir.join(&rel));
            let partial = to.with_extension("partial");
            std::fs::copy(&from, &partial)
                .and_then(|_| std::fs::rename(&partial, &to))
                .with_context(|| format!("cannot copy the depth map {}", from.display()))?;
            kf.extra.insert("depth".into(), rel.into());
        }
    }
    // With a depth model, it is run again on the keyframes (tracking keeps no depth maps).
    if let crate::track::Depth::Model(path, kind) = &opts.depth {
        let camera = record.camera.context("a tracked record has a camera")?;
        let mut model =
            crate::geometry::depth::DepthModel::open(path, *kind, opts.odometry.eye_height, 0)?;
        for kf in record.keyframes.iter_mut().flatten() {
            let Some(image) = kf
                .extra
                .get("image")
                .and_then(|v| v.as_str())
                .map(String::from)
            else {
                continue;
            };
            let frame = image::open(workdir.join(&image))
                .with_context(|| format!("cannot read {image}"))?
                .into_rgb8();
            let Some(depth) = model.predict(frame.as_raw(), &camera)? else {
                continue;
            };
            let mm: Vec<u16> = depth
                .iter()
                .map(|&d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16)
                .collect();
            let rel = format!("{}.depth.png", image.strip_suffix(".png").unwrap_or(&image));
            let png = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
                camera.width,
                camera.height,
                mm,
            )
            .context("a depth map of the frame's size")?;
            let to = workdir.join(&rel);
            crate::workdir::save_png(&png.into(), &to)
                .with_context(|| format!("cannot write {}", to.display()))?;
            kf.extra.insert("depth".into(), rel.into());
        }
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
struct SplitArg(Option<f64>);

fn parse_split(s: &str) -> Result<SplitArg, String> {
    if s.eq_ignore_ascii_case("off") {
        return Ok(SplitArg(None));
    }
    s.parse::<f64>()
        .map(|v| SplitArg(Some(v)))
        .map_err(|_| format!("expected metres or `off`, got `{s}`"))
}

pub(super) fn run(args: Args, workdir: &Path) -> anyhow::Result<()> {
    let mut p = args.preset.params();
    if let Some(SplitArg(v)) = args.split_m {
        p.split_m = v;
    }
    p.small_forward_m = args.small_forward_m.unwrap_or(p.small_forward_m);
    p.small_turn_deg = args.small_turn_deg.unwrap_or(p.small_turn_deg);
    p.max_parts = args.max_parts.unwrap_or(p.max_parts);
    p.max_frames = args.max_frames.unwrap_or(p.max_frames);
    p.cap = args.cap.unwrap_or(p.cap);
    p.lambda_vis = args.lambda_vis.unwrap_or(p.lambda_vis);
    p.lambda_geo = args.lambda_geo.unwrap_or(p.lambda_geo);
    p.geo_unit_m = args.geo_unit_m.unwrap_or(p.geo_unit_m);
    p.geo_unit_deg = args.geo_unit_deg.unwrap_or(p.geo_unit_deg);
    p.validate()?;

    let mut out = Output::create(args.output.as_deref())?;
    let inputs = crate::io::or_stdin(args.inputs.clone());
    // Videos are tracked first; record files go through as they are. Order is kept.
    let mut ids = super::track::VideoIds::default();
    for group in inputs.chunk_by(|a, b| crate::io::is_video(a) == crate::io::is_video(b)) {
        if !crate::io::is_video(&group[0]) {
            for_each_record(group, |path, line, mut record| -> anyhow::Result<()> {
                edtc::compress_record(&mut record, args.preset, &p, workdir)
                    .with_context(|| super::at(path, line))?;
                Ok(out.record(&record)?)
            })?;
            continue;
        }
        for video in group {
            let mut record = args.video.track(video, &ids.next(video))?.record;
            edtc::compress_record(&mut record, args.preset, &p, workdir)
                .with_context(|| format!("{}", video.display()))?;
            write_keyframe_images(&mut record, video, &args.video.options(video), workdir)?;
            out.record(&record)?;
        }
    }
    out.finish()?;
    Ok(())
}

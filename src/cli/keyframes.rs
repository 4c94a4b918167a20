//! `vti keyframes`: EDTC on records that carry actions, and on videos (tracked first).

use std::path::PathBuf;

use crate::edtc::{self, Cap, Compress};
use crate::keyframe_images::KeyframeImages;
use crate::stage::{Pipeline, Stage};
use crate::track::Track;

use super::args::VideoArgs;

pub(super) const HELP: &str = "\
Compresses each record's action sequence into navigation events and keyframes with event-driven
trajectory compression (EDTC): run-length segments, a split of over-long walks, combos of small
steps, and a cap on the number of frames. Writes the record with `events`, `keyframes` (the start
frame, then the frame after each event) and `edtc` (the parameters used) filled in.

Videos among the inputs are tracked first (see `vti track --help`), and each keyframe's frame is
saved as ID/kfNN.png in the work directory (with --depth-dir or --depth-model, its depth as
ID/kfNN.depth.png), named in keyframes[].image and keyframes[].depth.

Presets:
  reference      the authors' code for R2R-CE, as the released checkpoint expects: split above
                 6 m, combos of up to 5, keep the first 32 frames (the default)
  paper          split walks above 4 m, combos of up to 6 small steps, and dynamic
                 priority-based compression (DPC) down to 32 frames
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
  vti keyframes --preset paper --max-frames 16 --split-m off episodes.jsonl
  vti --workdir w keyframes --depth-dir auto tour.mp4 | vti --workdir w render";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped) or videos; `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Parameter preset; the flags below override single values.
    #[arg(long, value_enum, default_value = "reference")]
    preset: edtc::Preset,
    /// Split walks longer than this many metres in two (`off`: never) [paper 4, reference 6].
    #[arg(long, value_name = "M|off", value_parser = parse_split)]
    split_m: Option<Split>,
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
    video: VideoArgs,
}

impl Args {
    /// The EDTC stage: the preset's parameters with the flags' overrides.
    fn compress(&self) -> crate::Result<Compress> {
        let mut p = self.preset.params();
        if let Some(Split(v)) = self.split_m {
            p.split_m = v;
        }
        p.small_forward_m = self.small_forward_m.unwrap_or(p.small_forward_m);
        p.small_turn_deg = self.small_turn_deg.unwrap_or(p.small_turn_deg);
        p.max_parts = self.max_parts.unwrap_or(p.max_parts);
        p.max_frames = self.max_frames.unwrap_or(p.max_frames);
        p.cap = self.cap.unwrap_or(p.cap);
        p.lambda_vis = self.lambda_vis.unwrap_or(p.lambda_vis);
        p.lambda_geo = self.lambda_geo.unwrap_or(p.lambda_geo);
        p.geo_unit_m = self.geo_unit_m.unwrap_or(p.geo_unit_m);
        p.geo_unit_deg = self.geo_unit_deg.unwrap_or(p.geo_unit_deg);
        p.validate()?;
        Ok(Compress {
            preset: self.preset,
            params: p,
        })
    }
}

/// `--split-m`: metres, or `off`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Split(Option<f64>);

fn parse_split(s: &str) -> Result<Split, String> {
    if s.eq_ignore_ascii_case("off") {
        return Ok(Split(None));
    }
    s.parse::<f64>()
        .map(|v| Split(Some(v)))
        .map_err(|_| format!("expected metres or `off`, got `{s}`"))
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let compress = args.compress()?;
    let opts = args.video.options()?;
    let video_stages: Vec<Box<dyn Stage>> = vec![
        Box::new(Track::new(opts.clone())),
        Box::new(compress),
        Box::new(KeyframeImages { opts }),
    ];
    let mut pipeline = Pipeline::records(vec![Box::new(compress)]).and_videos(video_stages);
    super::run_pipeline(
        g,
        &g.workdir(),
        &args.inputs,
        &mut pipeline,
        args.output.as_deref(),
        &|out, r| out.record(r),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_takes_metres_or_off() {
        assert_eq!(parse_split("off"), Ok(Split(None)));
        assert_eq!(parse_split("OFF"), Ok(Split(None)));
        assert_eq!(parse_split("4.5"), Ok(Split(Some(4.5))));
        assert!(parse_split("far").is_err());
    }
}

//! `vti render`: visual trajectory prompts on every keyframe.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::io::{Output, for_each_record};
use crate::vtp::{self, Preset};

pub(super) const HELP: &str = "\
Draws the visual trajectory prompts on each keyframe of each record and prints the record with
every keyframe's `overlay` (the frame with the prompts, for people) and `mask` (a 3-channel
binary PNG: red the path ribbon, green the rotation arrow, blue the endpoint marker, the input
of the VTP encoder) filled in; both are written beside the keyframe's image.

The keyframe that starts a turn on the spot gets an arrow the way of the turn, labelled with its
angle; any other gets the ribbon: the route of its event and the next one, projected on the floor
of the view and joined to the bottom of the image. Where the keyframe has a depth map
(keyframes[].depth, which `vti keyframes --depth-dir` writes), the route behind walls is left out;
a route hidden entirely gets the arrow if the event turns, else a short stub. The four keyframes
before the last also get a flag on the goal when it is in view. The last keyframe gets nothing.

--eye-height is the camera's height above the floor: tracked videos carry camera poses, with the
floor that far below them; synthetic tours and datasets carry the agent's pose on the floor, with
the camera that far above it (VLN-CE's camera is 1.25 m up).";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes tour.mp4 | vti render | vti describe
  vti --workdir w keyframes --depth-dir auto t.mp4 | vti --workdir w render --preset paper";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// How the ribbon is smoothed: as the authors' renderer (authors) or as the paper says (paper).
    #[arg(long, value_enum, default_value = "authors")]
    preset: Preset,
    /// The camera's height above the floor, metres.
    #[arg(long, value_name = "M", default_value_t = 1.5)]
    eye_height: f64,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

pub(super) fn run(args: Args, workdir: &Path) -> anyhow::Result<()> {
    let opts = vtp::Options {
        preset: args.preset,
        eye_height: args.eye_height,
    };
    let mut out = Output::create(args.output.as_deref())?;
    for_each_record(
        &args.inputs,
        |path, line, mut record| -> anyhow::Result<()> {
            vtp::render_record(&mut record, workdir, &opts)
                .with_context(|| super::at(path, line))?;
            out.record(&record)?;
            Ok(())
        },
    )?;
    out.finish()?;
    Ok(())
}

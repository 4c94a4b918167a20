//! `vti render`: visual trajectory prompts on every keyframe.

use std::path::PathBuf;

use crate::preset::Preset;
use crate::stage::{Pipeline, Stage};
use crate::views::AttachViews;
use crate::vtp::{self, Render};

pub(super) const HELP: &str = "\
Draws the visual trajectory prompts on each keyframe of each record and prints the record with
every keyframe's `overlay` (the frame with the prompts, for people) and `mask` (a 3-channel
binary PNG: red the path ribbon, green the rotation arrow, blue the endpoint marker, the input
of the VTP encoder) filled in; both are written as ID/kfNN.overlay.png and ID/kfNN.mask.png in
the work directory.

The keyframe that starts a turn on the spot gets an arrow the way of the turn, labelled with its
angle; any other gets the ribbon: the route of its event and the next one, projected on the floor
of the view and joined to the bottom of the image. Where the keyframe has a depth map
(keyframes[].depth, which `vti keyframes --depth-dir` writes), the route behind walls is left out;
a route hidden entirely gets the arrow if the event turns, else a short stub. The four keyframes
before the last also get a flag on the goal when it is in view. The last keyframe gets nothing.
--preset reference smooths the ribbon as the authors' renderer does (2 px densification and
rounded corners); paper as the paper says (Chaikin corner cutting, two Gaussian passes, and the
occlusion test again).

Keyframes come with their images from `vti keyframes VIDEO`. Simulator episodes (records from
`vti dataset import`, or `vti synth`) take theirs from a folder with --views, laid out as
  DIR/ID/0000.png          the view after 0 actions (the start), any size (.jpg too)
  DIR/ID/0000.depth.png    its z-depth, 16-bit PNG of millimetres (optional)
  DIR/ID/0000.left.png     the views turned 90 degrees left and right (optional, both or
  DIR/ID/0000.right.png    neither), which give the panorama layout: left | centre | right,
                           the prompts on the centre only and the sides of the mask zero
and so on for each keyframe's step (at least four digits). `vti synth --views DIR` writes one.

The camera's height above the floor is --eye-height, else the record's camera_height (tracked
videos and synthetic tours carry one), else 1.25 m (Habitat's default sensor height; the
authors' renders put it at 0.75 m). Records
without a camera (simulator episodes) get a pinhole camera of --hfov degrees.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti keyframes tour.mp4 | vti render | vti describe
  vti --workdir w keyframes --depth-dir auto t.mp4 | vti --workdir w render --preset paper
  vti dataset import r2r-ce --episodes val_seen.json.gz --gt val_seen_gt.json.gz \\
    | vti keyframes --preset reference | vti render --views habitat-views --eye-height 0.75";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// How the ribbon is smoothed (`authors` is another name for `reference`).
    #[arg(long, value_enum, default_value = "reference")]
    preset: Preset,
    /// Keyframes without images take their views from this folder (see the layout above).
    #[arg(long, value_name = "DIR")]
    views: Option<PathBuf>,
    /// The camera's height above the floor, metres, instead of the record's.
    #[arg(long, value_name = "M")]
    eye_height: Option<f64>,
    /// Horizontal field of view of records without a camera, degrees.
    #[arg(long, value_name = "DEG", alias = "fov", default_value_t = vtp::SIMULATOR_HFOV_DEG)]
    hfov: f64,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    if let Some(h) = args.eye_height
        && !(h.is_finite() && h > 0.0)
    {
        anyhow::bail!("--eye-height must be a positive number of metres, not {h}");
    }
    let mut stages: Vec<Box<dyn Stage>> = Vec::new();
    if let Some(dir) = args.views {
        stages.push(Box::new(AttachViews::new(&dir)?));
    }
    stages.push(Box::new(Render {
        opts: vtp::Options {
            preset: args.preset,
            eye_height: args.eye_height,
            hfov_deg: args.hfov,
        },
    }));
    super::run_pipeline(
        g,
        &g.workdir(),
        &args.inputs,
        &mut Pipeline::records(stages),
        args.output.as_deref(),
        &|out, r| out.record(r),
    )
}

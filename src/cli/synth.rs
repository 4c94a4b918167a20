//! `vti synth`: a synthetic room tour on video, with its ground truth.

use std::path::{Path, PathBuf};

use crate::Error;
use crate::actions::{Action, ActionSpace};
use crate::geometry::Camera;
use crate::geometry::camera::DEFAULT_HFOV_DEG;
use crate::geometry::lens::{Lens, Model, parse_coefficients};
use crate::io::Output;
use crate::record::{Record, Source, SourceKind};
use crate::stage::{Context, Stage};
use crate::synth::{Footage, Motion, Spec, Synthesize, Tour};

use super::args::stem;

pub(super) const HELP: &str = "\
Renders a procedural indoor tour to a video: a chain of rooms and corridors with textured walls,
floors and furniture, walked through in whole actions (forward 0.25 m, turns of 30 degrees, stop)
along a planned route or the actions given. Beside VIDEO it writes VIDEO.gt.json, the ground
truth: the camera, the true actions and every frame's time and camera pose (Habitat's frame:
y up, the camera looking along -z). With --depth it also writes each frame's depth as a 16-bit
PNG of millimetres in VIDEO.depth/ (000000.png, 000001.png, ...). With --views DIR it also
renders the view after every action as a simulator would (centre, 90 degrees left and right,
and the centre's depth) in the layout `vti render --views DIR` reads (see `vti render --help`).

The true trajectory is printed as a record (one JSON line), so that it can go straight through
the pipeline: `vti synth tour.mp4 | vti keyframes | vti describe`. Everything is determined by
--seed.

Real footage has more than a clean walk: --still SECONDS films from one spot instead of walking,
--shake DEG adds a hand-held camera's shake (smooth random rotation about every axis up to DEG
degrees, and displacement up to --shake-m metres), and --mover carries a large tiled crate
across the view and back, 1.6 m in front of the camera's start. The ground truth has the shaken
poses; tracking should find no walking and no turns in a still, shaky or mover video.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti synth tour.mp4 > truth.jsonl
  vti synth --seed 7 --rooms 5 --size 320x240 --depth small.mp4 | vti describe
  vti synth --actions 1,1,1,2,2,1,1,3,1 --fps 15 walk.mkv
  vti synth --size 256x384 --hfov 90 --views views t.mp4 | vti keyframes | vti render --views views
  vti synth --still 6 --mover --shake 1.5 handheld.mp4
  vti synth --walking-speed 1.0 --eye-height 1.25 --hfov 90 fast.mp4
  vti synth --hfov 100 --camera fisheye --distortion 0.05,-0.01,0.002,0 action-cam.mp4";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// The video to write (.mp4, .mkv, .mov, ...).
    #[arg(value_name = "VIDEO")]
    video: PathBuf,
    /// Seeds the floor plan, route and furniture.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Rooms and corridors in the plan (at least 2).
    #[arg(long, default_value_t = 4)]
    rooms: usize,
    /// Frame size WIDTHxHEIGHT (even numbers).
    #[arg(long, default_value = "640x480", value_parser = parse_size)]
    size: (u32, u32),
    /// Frames per second.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, value_name = "DEG", alias = "fov", default_value_t = DEFAULT_HFOV_DEG)]
    hfov: f64,
    /// Lens distortion: k1,k2,p1,p2[,k3] (OpenCV's radial-tangential model), or k1,k2,k3,k4
    /// with --camera fisheye; the truth's camera carries it.
    #[arg(long, value_name = "K1,K2,P1,P2[,K3]", allow_hyphen_values = true)]
    distortion: Option<String>,
    /// The lens model: pinhole, or fisheye (OpenCV's equidistant model; needs --distortion).
    #[arg(long, value_enum, default_value = "pinhole", requires_if("fisheye", "distortion"))]
    camera: Model,
    /// Eye height above the floor, metres.
    #[arg(long, value_name = "M", default_value_t = 1.5)]
    eye_height: f64,
    /// Walking speed, metres per second.
    #[arg(long, value_name = "M/S", alias = "speed", default_value_t = 0.6)]
    walking_speed: f64,
    /// Turning speed, degrees per second.
    #[arg(long, value_name = "DEG/S", default_value_t = 60.0)]
    turn_speed: f64,
    /// Degrees per turn step.
    #[arg(long, value_name = "DEG", default_value_t = 30.0)]
    turn_deg: f64,
    /// Actions to walk instead of a planned route: ids 1 forward, 2 left, 3 right, 0 stop,
    /// separated by commas.
    #[arg(long, value_name = "IDS", value_parser = parse_actions)]
    actions: Option<ActionList>,
    /// A still camera for this many seconds instead of a walk (at the first room's centre).
    #[arg(long, value_name = "SECONDS", conflicts_with = "actions")]
    still: Option<f64>,
    /// Hand-held shake: the largest rotation about each axis, degrees.
    #[arg(long, value_name = "DEG", default_value_t = 0.0)]
    shake: f64,
    /// Hand-held shake: the largest displacement along each axis, metres [default: 0.01 per
    /// degree of --shake].
    #[arg(long, value_name = "M")]
    shake_m: Option<f64>,
    /// A large tiled crate is carried across the view and back, 1.6 m in front of the start.
    #[arg(long)]
    mover: bool,
    /// Also write each frame's depth (VIDEO.depth/).
    #[arg(long)]
    depth: bool,
    /// Also write every step's views as a simulator would, for `vti render --views DIR`: centre,
    /// left, right and depth in DIR/ID/.
    #[arg(long, value_name = "DIR")]
    views: Option<PathBuf>,
    /// Write the record to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("size must be WIDTHxHEIGHT with even numbers, e.g. 640x480, not {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if w < 16 || h < 16 || w % 2 == 1 || h % 2 == 1 || w > 7680 || h > 7680 {
        return Err(bad());
    }
    Ok((w, h))
}

/// Actions given on the command line.
#[derive(Debug, Clone)]
struct ActionList(Vec<Action>);

fn parse_actions(s: &str) -> Result<ActionList, String> {
    s.split(',')
        .map(|a| {
            a.trim()
                .parse::<u8>()
                .map_err(|_| format!("actions are ids 0-3 separated by commas, not {s:?}"))
                .and_then(Action::try_from)
        })
        .collect::<Result<_, _>>()
        .map(ActionList)
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let (w, h) = args.size;
    let coefficients = match &args.distortion {
        Some(d) => parse_coefficients(d).map_err(|e| anyhow::anyhow!("--distortion: {e}"))?,
        None => Vec::new(),
    };
    let lens = Lens::new(args.camera, &coefficients).map_err(|e| anyhow::anyhow!("--distortion: {e}"))?;
    let camera = Camera::from_hfov(w, h, args.hfov).map_err(Error::Parameter)?.with_lens(lens);
    let shake_m = args.shake_m.unwrap_or(0.01 * args.shake);
    if !(args.shake.is_finite()
        && (0.0..=20.0).contains(&args.shake)
        && shake_m.is_finite()
        && (0.0..=0.5).contains(&shake_m))
    {
        anyhow::bail!("--shake must be 0-20 degrees and --shake-m 0-0.5 m");
    }
    if let Some(s) = args.still
        && !(s.is_finite() && s > 0.0 && s <= 3600.0)
    {
        anyhow::bail!("--still must be a positive number of seconds (at most 3600), not {s}");
    }
    let mut motion = Motion {
        speed_mps: args.walking_speed,
        turn_dps: args.turn_speed,
        ..Motion::default()
    };
    let actions = match args.still {
        // Standing still is a lone stop that lasts the whole video.
        Some(seconds) => {
            motion.lead_s = 0.0;
            motion.stop_s = seconds;
            Some(vec![Action::Stop])
        }
        None => args.actions.clone().map(|a| a.0),
    };
    let mut tour = Tour::new(Spec {
        seed: args.seed,
        rooms: args.rooms,
        camera,
        eye_height: args.eye_height,
        fps: args.fps,
        space: ActionSpace {
            forward_m: 0.25,
            turn_deg: args.turn_deg,
        },
        motion,
        actions,
    })
    .map_err(Error::Parameter)?;
    tour.footage = Footage {
        shake_deg: args.shake,
        shake_m,
        mover: args.mover,
    };
    if !tour.is_clear() {
        eprintln!("vti: warning: the given actions walk into walls or furniture");
    }
    let mut record = Record::new(stem(&args.video, "tour"));
    record.source = Some(Source::new(SourceKind::Synth, Some(&args.video)));
    let mut stage = Synthesize {
        tour,
        depth: args.depth,
        views: args.views.clone(),
    };
    let bars = super::Bars::default();
    stage.apply(&mut record, &Context::new(Path::new("."), &bars))?;
    drop(bars);
    let mut out = Output::create(args.output.as_deref())?;
    out.record(&record)?;
    out.finish().map_err(Into::into)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_even_and_bounded() {
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert_eq!(parse_size("256X384"), Ok((256, 384)));
        for bad in ["640", "641x480", "8x8", "9000x480", "ax480", ""] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn actions_are_ids_separated_by_commas() {
        let ids = |s: &str| {
            parse_actions(s).map(|a| a.0.iter().map(|&x| u8::from(x)).collect::<Vec<_>>())
        };
        assert_eq!(ids("1, 2,3,0"), Ok(vec![1, 2, 3, 0]));
        assert!(ids("1,4").is_err());
        assert!(ids("1,,2").is_err());
    }
}

//! `vti eval trajectory`: a tracked camera path against ground truth.

use std::path::PathBuf;

use crate::io::Output;
use crate::metrics::trajectory::{self, Align, DeltaUnit, Format, Options, Stats};
use crate::report;

pub(in crate::cli) const HELP: &str = "\
Scores a tracked camera path against ground truth as the evo package (evo_ape, evo_rpe) does:
poses are associated by time (each pose of the shorter trajectory with the nearest of the other,
within --max-diff seconds, the estimate's times shifted by --offset), the estimate is aligned to
the truth (--align: none; se3, the rigid motion that fits the positions best; sim3, the
similarity, for monocular tracking, which has no scale; origin, the first poses), then:
  ATE       the absolute trajectory error: the distance of each aligned position from the truth
  RPE       the relative pose error between poses --delta apart (--delta-unit frames, or
            metres walked along the aligned estimate): translation and rotation
  length    the truth's path length and the aligned estimate's, over the associated poses
  final     the rotation between the last poses after alignment
  heading   the yaw about the truth's up direction (--up, in the truth's world; by default the
            mean of its cameras' up axes), both counted from the first pose whatever the
            alignment: |error| over the poses, the error at the end, and the turn legs (the yaw
            between reversals of 15 degrees, resampled every 0.2 s; legs over 45 degrees are
            the turns an instruction states), as ../data/real/tools/motion_summary.py counts them
each as rmse, mean, median, std (of the population), min and max. --plot draws both paths from
above and both yaws against time (PNG).

Formats (--est-format, --gt-format): tum (timestamp tx ty tz qx qy qz qw), csv (the same with
commas after an optional header, as ../data/real's groundtruth.csv), kitti (3x4 matrices, timed
by --fps), seven-scenes (a folder of frame-NNNNNN.pose.txt, timed by the frame number and --fps),
vti (`vti track --poses` lines, the camera_path of the first record that has one, or the
VIDEO.gt.json truth of a `vti synth` tour). Poses are
camera-to-world; orientations are compared in OpenCV's camera axes (TUM's, 7-Scenes', KITTI's):
vti's own (y up, looking along -z) are turned into them.";

pub(in crate::cli) const EXAMPLES: &str = "\
Examples:
  vti track --poses est.jsonl tour.mp4 > /dev/null
  vti eval trajectory est.jsonl groundtruth.csv --gt-format csv --align sim3
  vti eval trajectory --est-format tum --gt-format tum est.txt gt.txt --align se3 --format json
  vti eval trajectory poses.jsonl scene/seq-01 --gt-format seven-scenes --fps 30
  vti eval trajectory est.jsonl groundtruth.csv --gt-format csv --up 0,0,1 --plot paths.png";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Out {
    /// A table for people.
    Table,
    /// One JSON object.
    Json,
}

#[derive(Debug, clap::Args)]
pub(in crate::cli) struct Args {
    /// The estimate.
    #[arg(value_name = "ESTIMATE")]
    estimate: PathBuf,
    /// The ground truth.
    #[arg(value_name = "TRUTH")]
    truth: PathBuf,
    /// The estimate's format.
    #[arg(long, value_enum, default_value = "vti")]
    est_format: Format,
    /// The truth's format.
    #[arg(long, value_enum, default_value = "tum")]
    gt_format: Format,
    /// How the estimate is aligned to the truth.
    #[arg(long, value_enum, default_value = "sim3")]
    align: Align,
    /// Greatest time difference of an associated pair, seconds.
    #[arg(long, value_name = "S", default_value_t = 0.01)]
    max_diff: f64,
    /// Added to the estimate's times before association, seconds.
    #[arg(long, value_name = "S", default_value_t = 0.0, allow_negative_numbers = true)]
    offset: f64,
    /// RPE between poses this far apart (in --delta-unit).
    #[arg(long, value_name = "D", default_value_t = 1.0)]
    delta: f64,
    /// What --delta counts: associated poses, seconds, or metres walked along the aligned estimate.
    #[arg(long, value_enum, default_value = "frames")]
    delta_unit: DeltaUnit,
    /// Frames per second, for formats without times.
    #[arg(long, value_name = "FPS", default_value_t = 30.0)]
    fps: f64,
    /// The truth's up direction in its world, for the heading [default: the mean of its
    /// cameras' up axes].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_up, allow_negative_numbers = true)]
    up: Option<nalgebra::Vector3<f64>>,
    /// Also draw both paths from above and both yaws against time into this PNG.
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    format: Out,
}

fn parse_up(s: &str) -> Result<nalgebra::Vector3<f64>, String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match v[..] {
        [x, y, z] if (x * x + y * y + z * z) > 1e-12 && [x, y, z].iter().all(|c| c.is_finite()) => {
            Ok(nalgebra::Vector3::new(x, y, z))
        }
        _ => Err(format!("{s:?} is not a direction x,y,z")),
    }
}

pub(in crate::cli) fn run(args: Args) -> anyhow::Result<()> {
    if !(args.fps.is_finite() && args.fps > 0.0) {
        anyhow::bail!("--fps must be positive, not {}", args.fps);
    }
    let est = trajectory::read(&args.estimate, args.est_format, args.fps)?;
    let gt = trajectory::read(&args.truth, args.gt_format, args.fps)?;
    let opts = Options {
        align: args.align,
        max_diff: args.max_diff,
        offset: args.offset,
        delta: args.delta,
        delta_unit: args.delta_unit,
        up: args.up,
    };
    let s = trajectory::score(&est, &gt, &opts)?;
    if let Some(path) = &args.plot {
        report::trajectory::write(path, &s).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    let mut out = Output::create(None)?;
    match args.format {
        Out::Json => out.line(&serde_json::to_string(&s)?)?,
        Out::Table => {
            out.line(&format!(
                "{} pairs, aligned {} (scale {:.4}); RPE over {} {}",
                s.pairs,
                serde_json::to_value(s.align)?.as_str().unwrap_or_default(),
                s.scale,
                s.delta,
                serde_json::to_value(s.delta_unit)?.as_str().unwrap_or_default()
            ))?;
            out.line(&format!(
                "{:<16} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
                "", "rmse", "mean", "median", "std", "min", "max"
            ))?;
            let row = |name: &str, st: &Stats| {
                format!(
                    "{name:<16} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
                    st.rmse, st.mean, st.median, st.std, st.min, st.max
                )
            };
            out.line(&row("ATE (m)", &s.ate))?;
            out.line(&row("RPE (m)", &s.rpe_translation))?;
            out.line(&row("RPE (deg)", &s.rpe_rotation_deg))?;
            out.line(&format!(
                "length: truth {:.3} m, estimate {:.3} m ({:.3}x); final rotation error {:.2} deg",
                s.length,
                s.estimate_length,
                s.estimate_length / s.length.max(1e-12),
                s.final_rotation_deg
            ))?;
            let h = &s.heading;
            let legs = |l: &[f64]| l.iter().map(|d| format!("{d:+.0}")).collect::<Vec<_>>().join(" ");
            out.line(&row("yaw error (deg)", &h.error_deg))?;
            out.line(&format!(
                "heading: net yaw truth {:+.1} deg, estimate {:+.1} deg (final error {:+.1} deg)",
                h.truth_net_deg, h.estimate_net_deg, h.final_deg
            ))?;
            out.line(&format!("turn legs (deg, left +): truth {}", legs(&h.truth_legs_deg)))?;
            out.line(&format!("                     estimate {}", legs(&h.estimate_legs_deg)))?;
        }
    }
    out.finish()?;
    Ok(())
}

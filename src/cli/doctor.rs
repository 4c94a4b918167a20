//! `vti doctor`: what this vti can use, and where it found it.

use super::locate;

pub(super) const HELP: &str = "\
Says, one line each, what this vti can use and where it found it: the cargo features it was built
with (`video`: FFmpeg, OpenCV and ONNX Runtime; `cuda`: NVIDIA GPUs), the FFmpeg and OpenCV it was
built with, ONNX Runtime (for --depth-model and --pose-model), METEOR's data (for vti eval), the
SPICE jar and Java, and CUDA (for --speaker vlm --device cuda).

vti looks for its data in this order: the command's flag (--meteor-data, --spice-jar), an
environment variable (VTI_METEOR_DATA, VTI_SPICE_JAR, ORT_DYLIB_PATH), then the per-user data
directory ($XDG_DATA_HOME/vti, else ~/.local/share/vti), which scripts/setup.sh fills:
  meteor/meteor-1.5.jar, meteor/data/paraphrase-en.gz   METEOR 1.5's data (from pycocoevalcap)
  lib/libonnxruntime.so                                  ONNX Runtime
  spice/spice-1.0.jar                                    SPICE (not installed by set-up)
ONNX Runtime is also looked for beside the executable and on the system's library path.

The exit status is 1 when something named with --need is missing, or when an environment
variable names something that is not there; otherwise 0, whatever is missing.";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum Need {
    /// ONNX Runtime.
    Onnx,
    /// METEOR's data.
    Meteor,
    /// The SPICE jar and Java.
    Spice,
    /// A CUDA GPU in a build with CUDA.
    Cuda,
}

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Fail unless these are available (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "WHAT")]
    need: Vec<Need>,
}

/// One line of the report.
struct Line {
    what: &'static str,
    found: Result<String, String>,
    /// Asked for, by --need or by an environment variable.
    required: bool,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let mut missing = Vec::new();
    let mut out = crate::io::Output::create(None)?;
    for l in &report(&args) {
        let text = match &l.found {
            Ok(s) => format!("{:<15} {s}", l.what),
            Err(why) => format!("{:<15} missing: {why}", l.what),
        };
        out.line(&text)?;
        if l.found.is_err() && l.required {
            missing.push(l.what);
        }
    }
    out.finish()?;
    if !missing.is_empty() {
        anyhow::bail!("missing what was asked for: {}", missing.join(", "));
    }
    Ok(())
}

/// The build's features, e.g. "video, cuda", and those it lacks.
fn features() -> String {
    let lacks: Vec<&str> = crate::build_info::FEATURES
        .iter()
        .filter(|f| !f.enabled)
        .map(|f| f.name)
        .collect();
    let mut s = crate::build_info::enabled();
    if !lacks.is_empty() {
        s += &format!(" (built without: {})", lacks.join(", "));
    }
    s
}

/// What the video feature brings, or why it is not there.
fn video_part(version: fn() -> String) -> Result<String, String> {
    if cfg!(feature = "video") {
        Ok(version())
    } else {
        Err(format!("this vti {}", crate::build_info::missing("video")))
    }
}

/// The report's lines.
fn report(args: &Args) -> Vec<Line> {
    let needs = |n: Need| args.need.contains(&n);
    let mut lines = vec![
        Line {
            what: "features",
            found: Ok(features()),
            required: false,
        },
        Line {
            what: "FFmpeg",
            found: video_part(crate::video::ffmpeg_version),
            required: false,
        },
        Line {
            what: "OpenCV",
            found: video_part(crate::perception::vo::opencv_version),
            required: false,
        },
    ];
    let ort = locate::onnx_runtime();
    lines.push(Line {
        what: "ONNX Runtime",
        found: crate::perception::onnx::runtime()
            .map(|p| {
                let from = if ort.explicit {
                    ort.source.as_str()
                } else if locate::data_dir().is_some_and(|d| p.starts_with(d)) {
                    "the data directory"
                } else if p.is_absolute() {
                    "beside vti"
                } else {
                    "the system's library path"
                };
                format!("{} ({from})", p.display())
            })
            .map_err(|e| e.to_string()),
        required: needs(Need::Onnx) || ort.explicit,
    });
    let meteor = locate::meteor_data(None);
    lines.push(Line {
        what: "METEOR data",
        found: meteor.found(),
        required: needs(Need::Meteor) || meteor.explicit(),
    });
    let spice = locate::spice(None);
    lines.push(Line {
        what: "SPICE",
        found: spice.found(),
        required: needs(Need::Spice) || spice.explicit(),
    });
    lines.push(Line {
        what: "CUDA",
        found: cuda(),
        required: needs(Need::Cuda),
    });
    lines.push(Line {
        what: "data directory",
        found: locate::data_dir()
            .map(|d| d.display().to_string())
            .ok_or_else(|| "none (neither XDG_DATA_HOME nor HOME is an absolute path)".to_string()),
        required: false,
    });
    lines
}

fn cuda() -> Result<String, String> {
    crate::build_info::first_gpu()
        .map(|_| "GPU 0 usable".to_string())
        .map_err(|e| format!("no usable GPU: {e}"))
}

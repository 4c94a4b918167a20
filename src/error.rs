//! The library's error type.
//!
//! Every error names the thing that was wrong (a file and line, a record id, a parameter), so the
//! binary can print it on one line without further context.

use std::io;
use std::path::PathBuf;

/// Errors raised by the vti library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file (or stdin/stdout) failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file, or `-` for stdin/stdout.
        path: PathBuf,
        /// The underlying error; a `BrokenPipe` here means the reader went away.
        #[source]
        source: io::Error,
    },
    /// A line of a JSON Lines input is not a valid record.
    #[error("{}:{line}: {message}", path.display())]
    Record {
        /// The input file, or `-` for stdin.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// A dataset file (episodes, ground truth) does not have the expected layout.
    #[error("{}: {message}", path.display())]
    Dataset {
        /// The dataset file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A file a command reads beside records (a failures list, a poses file, a human-evaluation
    /// key or ratings) has content the command cannot use.
    #[error("{}: {message}", path.display())]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong with it (with the line, for JSON Lines).
        message: String,
    },
    /// A record is well-formed but cannot be processed by a stage (e.g. it has no actions).
    #[error("record {id}: {message}")]
    Unusable {
        /// The record's id.
        id: String,
        /// Why the stage cannot use it.
        message: String,
    },
    /// A parameter value is out of range.
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// The command was asked for something it does not do (e.g. a video where records are read).
    #[error("{0}")]
    Usage(String),
    /// An image file cannot be read.
    #[error(transparent)]
    Image(#[from] crate::workdir::ImageError),
    /// A record or video failed, and the run was to stop at the first failure.
    #[error("{0}")]
    Failed(Box<Failure>),
    /// A video cannot be read or written.
    #[error(transparent)]
    Video(#[from] crate::video::VideoError),
    /// Visual odometry failed.
    #[error(transparent)]
    Odometry(#[from] crate::perception::vo::VoError),
    /// An ONNX model cannot be loaded or run.
    #[error(transparent)]
    Onnx(#[from] crate::perception::onnx::OnnxError),
    /// The instruction model cannot be loaded or run.
    #[error(transparent)]
    Vlm(#[from] crate::vlm::VlmError),
    /// A metric cannot be computed (METEOR's data, SPICE).
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
}

/// Shorthand for results with the library's error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// A record or video that failed in a run of stages ([`crate::stage::Runner`]), and why.
#[derive(Debug)]
pub struct Failure {
    /// The record's id.
    pub id: String,
    /// Where it came from: `FILE:LINE` for records, the path for videos.
    pub at: String,
    /// What went wrong.
    pub error: Error,
    /// Whether the input was a video (else a record read from `at`).
    pub video: bool,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let error = self.error.to_string();
        match &self.error {
            // Errors about a video mostly name it already.
            _ if error.starts_with(&self.at) => f.write_str(&error),
            // These name the record already.
            Error::Unusable { .. } => write!(f, "{}: {error}", self.at),
            // A video's path names it.
            _ if self.video => write!(f, "{}: {error}", self.at),
            _ => write!(f, "{}: record {}: {error}", self.at, self.id),
        }
    }
}

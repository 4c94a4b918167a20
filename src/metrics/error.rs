//! Why a metric could not be computed.
//!
//! Each message is one line and names the file or program concerned. The sources are shared
//! (`Arc`) so that an error can be cloned: a corpus report keeps the reason a metric is
//! unavailable, and options that say "unavailable because …" can be reused across evaluations.

use std::path::PathBuf;
use std::process::ExitStatus;
use std::sync::Arc;

/// Errors of the metrics: missing or damaged METEOR data, SPICE not set up or failing.
#[derive(Debug, Clone, thiserror::Error)]
pub enum MetricsError {
    /// The caller did not ask for this metric (the default [`Options`](super::corpus::Options)).
    #[error("{0} was not requested")]
    NotRequested(&'static str),
    /// What a metric needs was not found; the message says what and where it was looked for
    /// (written by whoever looked: the library itself looks nowhere).
    #[error("{0}")]
    NotFound(String),
    /// A METEOR data folder lacks one of its two files.
    #[error("METEOR data incomplete: {} is missing", .0.display())]
    MeteorDataIncomplete(PathBuf),
    /// A data file cannot be read (or, for the gzip-compressed paraphrase table, decompressed).
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: Arc<std::io::Error>,
    },
    /// `meteor-1.5.jar` is not a readable jar.
    #[error("{}: not a jar: {source}", path.display())]
    NotAJar {
        /// The jar.
        path: PathBuf,
        /// The zip reader's error.
        source: Arc<zip::result::ZipError>,
    },
    /// An entry of `meteor-1.5.jar` is missing or cannot be read.
    #[error("{}: cannot read {entry}: {source}", path.display())]
    JarEntry {
        /// The jar.
        path: PathBuf,
        /// The entry, e.g. `synonym/english.synsets`.
        entry: &'static str,
        /// The zip reader's error.
        source: Arc<zip::result::ZipError>,
    },
    /// A table read from a data file (WordNet's synsets in the jar, the paraphrase table) cannot
    /// be used.
    #[error("{}: {source}", path.display())]
    Table {
        /// The data file the table comes from.
        path: PathBuf,
        /// What is wrong with the table.
        source: TableError,
    },
    /// The SPICE jar is not there.
    #[error("SPICE jar {} not found", .0.display())]
    SpiceJarMissing(PathBuf),
    /// One of the Stanford CoreNLP jars SPICE needs beside its jar is not there.
    #[error("SPICE needs Stanford CoreNLP 3.6.0: {} is missing", .0.display())]
    CoreNlpMissing(PathBuf),
    /// The Java executable given is not there.
    #[error("SPICE needs Java, and {} is not a file", .0.display())]
    JavaMissing(PathBuf),
    /// SPICE's working files (its input, its output, the folder for them) cannot be written or
    /// read.
    #[error("SPICE: cannot {action} {}: {source}", path.display())]
    SpiceFiles {
        /// What failed: "create", "write", "read".
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: Arc<std::io::Error>,
    },
    /// Java could not be started.
    #[error("cannot run {}: {source}", java.display())]
    SpiceStart {
        /// The Java executable.
        java: PathBuf,
        /// The underlying error.
        source: Arc<std::io::Error>,
    },
    /// The SPICE jar ran and failed.
    #[error("the SPICE jar failed ({status}): {message}")]
    SpiceFailed {
        /// Its exit status.
        status: ExitStatus,
        /// The last line it wrote to stderr.
        message: String,
    },
    /// The SPICE jar's output is not the JSON it should write.
    #[error("SPICE output is not JSON: {0}")]
    SpiceOutput(Arc<serde_json::Error>),
    /// The SPICE jar scored none of the items.
    #[error("SPICE scored no item")]
    SpiceScoredNothing,
}

/// What is wrong with a table, before it is known which file it came from (see
/// [`MetricsError::Table`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    /// The text is not UTF-8.
    #[error("not UTF-8 text")]
    NotUtf8,
    /// The table is beyond the limits of vti's compact form (16-bit word ids and lengths,
    /// 32-bit offsets).
    #[error("{0}")]
    TooLarge(String),
    /// A compact form (as cached on disk) is damaged: named "synonym cache" or "paraphrase
    /// cache".
    #[error("corrupt {0}")]
    Corrupt(&'static str),
}

impl MetricsError {
    /// A read error, with the file it concerns.
    pub(crate) fn read(path: impl Into<PathBuf>, source: std::io::Error) -> MetricsError {
        MetricsError::Read {
            path: path.into(),
            source: Arc::new(source),
        }
    }

    /// A table error, with the file the table comes from.
    pub(crate) fn table(path: impl Into<PathBuf>, source: TableError) -> MetricsError {
        MetricsError::Table {
            path: path.into(),
            source,
        }
    }
}

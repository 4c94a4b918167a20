//! Where vti's optional data and tools are on this machine.
//!
//! The library takes paths and looks nowhere; the command line looks here, in one documented
//! order per thing, and says where each path came from:
//!
//! - METEOR's data: `--meteor-data`, else `VTI_METEOR_DATA`, else `meteor/` in the data
//!   directory ([`meteor_data`]);
//! - SPICE: `--spice-jar`, else `VTI_SPICE_JAR`, else `spice/spice-1.0.jar` in the data
//!   directory, and `java` on `PATH` ([`spice`]);
//! - caches: [`cache_dir`].
//!
//! A path named explicitly (a flag, a variable) that does not hold what it should is reported as
//! such, never replaced by another place: a user who pointed somewhere must learn it was wrong.

use std::path::{Path, PathBuf};

use crate::metrics::{MetricsError, meteor, spice as spice_jar};

/// vti's per-user data directory: `$XDG_DATA_HOME/vti`, else `$HOME/.local/share/vti`; `None`
/// when neither gives an absolute path.
///
/// `scripts/setup.sh` fills it: `meteor/meteor-1.5.jar`, `meteor/data/paraphrase-en.gz`,
/// `lib/libonnxruntime.so`. A user may add `spice/spice-1.0.jar` (with CoreNLP in
/// `spice/lib/`).
pub(crate) fn data_dir() -> Option<PathBuf> {
    xdg_dir("XDG_DATA_HOME", ".local/share")
}

/// Where vti caches what it derives from its data (METEOR's compact tables):
/// `$XDG_CACHE_HOME/vti`, else `$HOME/.cache/vti`; `None` when neither gives an absolute path
/// (then nothing is cached).
pub(crate) fn cache_dir() -> Option<PathBuf> {
    xdg_dir("XDG_CACHE_HOME", ".cache")
}

/// `$var/vti`, else `$HOME/{under_home}/vti`. Relative values are ignored, as the XDG base
/// directory specification asks: they would depend on the current directory.
fn xdg_dir(var: &str, under_home: &str) -> Option<PathBuf> {
    let absolute = |name: &str| {
        let path = PathBuf::from(std::env::var_os(name)?);
        path.is_absolute().then_some(path)
    };
    let base = absolute(var).or_else(|| Some(absolute("HOME")?.join(under_home)))?;
    Some(base.join("vti"))
}

/// A file or folder vti looked for: the path it settled on, where that came from, and what is
/// wrong with it, if anything.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Found {
    /// The path looked at: the first place that named one (even when it is unusable, so that it
    /// can be shown); `None` when no place named one.
    pub(crate) path: Option<PathBuf>,
    /// Where `path` came from, or where it would have: `--meteor-data`, `VTI_METEOR_DATA`,
    /// `the data directory`, `PATH`, ….
    pub(crate) source: String,
    /// Why `path` cannot be used (or why there is none), in one line; `None` when it can.
    pub(crate) problem: Option<String>,
    /// Whether the user named the path (a flag, an environment variable) rather than vti's
    /// defaults: a problem with it is then the user's mistake, worth failing for.
    pub(crate) explicit: bool,
}

impl Found {
    /// The path, when it is usable.
    pub(crate) fn usable(&self) -> Option<&Path> {
        match self.problem {
            None => self.path.as_deref(),
            Some(_) => None,
        }
    }

    /// Whether the user named the path (see the field).
    pub(crate) fn explicit(&self) -> bool {
        self.explicit
    }

    /// For a report: "PATH (SOURCE)", or why there is no usable path.
    pub(crate) fn found(&self) -> Result<String, String> {
        self.to_result()
            .map(|p| format!("{} ({})", p.display(), self.source))
            .map_err(|e| e.to_string())
    }

    /// The usable path, or why there is none (as the reason a metric is unavailable).
    pub(crate) fn to_result(&self) -> Result<&Path, MetricsError> {
        match (self.usable(), &self.problem) {
            (Some(path), _) => Ok(path),
            (None, Some(problem)) => Err(MetricsError::NotFound(problem.clone())),
            (None, None) => Err(MetricsError::NotFound(format!(
                "nothing found ({})",
                self.source
            ))),
        }
    }
}

/// An explicit choice: the flag if given, else the environment variable if set and not empty
/// (`VAR= vti …` is the usual way to unset one for a command).
fn explicit(flag: Option<&Path>, flag_name: &str, var: &str) -> Option<(PathBuf, String)> {
    match flag {
        Some(f) => Some((f.to_path_buf(), flag_name.to_string())),
        None => std::env::var_os(var)
            .filter(|v| !v.is_empty())
            .map(|v| (PathBuf::from(v), var.to_string())),
    }
}

const DATA_DIR: &str = "the data directory";

/// METEOR's data folder (holding `meteor-1.5.jar` and `data/paraphrase-en.gz`): `flag`
/// (`--meteor-data`), else `VTI_METEOR_DATA`, else `meteor/` in [`data_dir`].
pub(crate) fn meteor_data(flag: Option<&Path>) -> Found {
    if let Some((dir, source)) = explicit(flag, "--meteor-data", "VTI_METEOR_DATA") {
        let problem = meteor::resources::check(&dir)
            .err()
            .map(|e| format!("{e} (folder from {source})"));
        return Found {
            path: Some(dir),
            source,
            problem,
            explicit: true,
        };
    }
    let Some(dir) = data_dir().map(|d| d.join("meteor")) else {
        return Found {
            path: None,
            source: DATA_DIR.into(),
            problem: Some(
                "no METEOR data: neither --meteor-data nor VTI_METEOR_DATA is given, and there is \
                 no data directory (neither XDG_DATA_HOME nor HOME is an absolute path)"
                    .into(),
            ),
            explicit: false,
        };
    };
    let hint = "scripts/setup.sh installs it there; or name a folder holding meteor-1.5.jar and \
                data/paraphrase-en.gz with --meteor-data or VTI_METEOR_DATA";
    let problem = match meteor::resources::check(&dir) {
        Ok(()) => None,
        Err(MetricsError::MeteorDataIncomplete(missing)) => Some(format!(
            "no METEOR data: {} is missing ({hint})",
            missing.display()
        )),
        Err(e) => Some(format!("{e} ({hint})")),
    };
    Found {
        path: Some(dir),
        source: DATA_DIR.into(),
        problem,
        explicit: false,
    }
}

/// What SPICE needs: its jar and Java.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spice {
    /// `spice-1.0.jar`, with Stanford CoreNLP 3.6.0 in `lib/` beside it.
    pub(crate) jar: Found,
    /// The `java` executable.
    pub(crate) java: Found,
}

impl Spice {
    /// SPICE's setup, or why SPICE cannot run (the jar's problem first).
    pub(crate) fn setup(&self) -> Result<spice_jar::Setup, MetricsError> {
        let jar = self.jar.to_result()?;
        let java = self.java.to_result()?;
        spice_jar::Setup::new(jar.to_path_buf(), java.to_path_buf())
    }

    /// For a report: "JAR (SOURCE), Java JAVA (PATH)", or why SPICE cannot run.
    pub(crate) fn found(&self) -> Result<String, String> {
        let (jar, java) = (self.jar.found()?, self.java.found()?);
        self.setup().map_err(|e| e.to_string())?;
        Ok(format!("{jar}, Java {java}"))
    }

    /// Whether the user named the jar (see [`Found::explicit`]).
    pub(crate) fn explicit(&self) -> bool {
        self.jar.explicit
    }
}

/// SPICE's jar: `flag` (`--spice-jar`), else `VTI_SPICE_JAR`, else `spice/spice-1.0.jar` in
/// [`data_dir`]; and `java`, the first on `PATH`.
pub(crate) fn spice(flag: Option<&Path>) -> Spice {
    let jar = match explicit(flag, "--spice-jar", "VTI_SPICE_JAR") {
        Some((jar, source)) => {
            let problem = spice_jar::check_jar(&jar)
                .err()
                .map(|e| format!("{e} (jar from {source})"));
            Found {
                path: Some(jar),
                source,
                problem,
                explicit: true,
            }
        }
        None => {
            let jar = data_dir().map(|d| d.join("spice/spice-1.0.jar"));
            let problem = match jar.as_deref().map(spice_jar::check_jar) {
                Some(Ok(())) => None,
                // The usual case: SPICE is not set up at all.
                None | Some(Err(MetricsError::SpiceJarMissing(_))) => Some(format!(
                    "no SPICE jar given (--spice-jar or VTI_SPICE_JAR) and none in the data \
                     directory{}; see README",
                    jar.as_deref()
                        .map(|j| format!(" ({})", j.display()))
                        .unwrap_or_default()
                )),
                Some(Err(e)) => Some(format!("{e} (jar from {DATA_DIR})")),
            };
            Found {
                path: jar,
                source: DATA_DIR.into(),
                problem,
                explicit: false,
            }
        }
    };
    let java = on_path("java");
    let java = Found {
        problem: java
            .is_none()
            .then(|| "SPICE needs Java, and `java` is not on PATH".to_string()),
        path: java,
        source: "PATH".into(),
        explicit: false,
    };
    Spice { jar, java }
}

/// The first file called `name` in the folders of `PATH`.
fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Where ONNX Runtime may be, most specific first.
pub(crate) struct OnnxRuntime {
    /// The files to try, in order.
    pub(crate) candidates: Vec<PathBuf>,
    /// Where they came from.
    pub(crate) source: String,
    /// Whether the user named the library (`ORT_DYLIB_PATH`).
    pub(crate) explicit: bool,
}

/// ONNX Runtime: `ORT_DYLIB_PATH` alone when set (falling back would hide a mistake); else
/// beside the executable (and in `../lib` from it), `lib/` in [`data_dir`], and the system's
/// library path.
pub(crate) fn onnx_runtime() -> OnnxRuntime {
    use crate::perception::onnx::LIBRARY;
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        return OnnxRuntime {
            candidates: vec![PathBuf::from(p)],
            source: "ORT_DYLIB_PATH".into(),
            explicit: true,
        };
    }
    let mut candidates = Vec::new();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        candidates.push(dir.join(LIBRARY));
        candidates.push(dir.join("../lib").join(LIBRARY));
    }
    if let Some(d) = data_dir() {
        candidates.push(d.join("lib").join(LIBRARY));
    }
    candidates.retain(|p| p.is_file());
    candidates.push(PathBuf::from(LIBRARY));
    OnnxRuntime {
        candidates,
        source: "beside vti, the data directory, or the system's library path".into(),
        explicit: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explicit_folder_that_lacks_the_data_is_reported_not_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let f = meteor_data(Some(dir.path()));
        assert_eq!(f.path.as_deref(), Some(dir.path()));
        assert_eq!(f.source, "--meteor-data");
        let problem = f.problem.clone().unwrap();
        assert!(
            problem.contains("meteor-1.5.jar is missing") && problem.contains("--meteor-data"),
            "{problem}"
        );
        assert!(f.usable().is_none() && f.to_result().is_err());

        std::fs::create_dir_all(dir.path().join("data")).unwrap();
        for file in meteor::resources::FILES {
            std::fs::write(dir.path().join(file), b"").unwrap();
        }
        let f = meteor_data(Some(dir.path()));
        assert_eq!(f.problem, None);
        assert_eq!(f.usable(), Some(dir.path()));
    }

    #[test]
    fn an_explicit_spice_jar_is_checked() {
        let f = spice(Some(Path::new("/nonexistent/spice-1.0.jar")));
        assert_eq!(f.jar.source, "--spice-jar");
        let why = f.setup().unwrap_err().to_string();
        assert!(
            why.contains("/nonexistent/spice-1.0.jar not found") && why.contains("--spice-jar"),
            "{why}"
        );
    }
}

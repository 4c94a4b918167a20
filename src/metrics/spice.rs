//! SPICE through the official jar (SPICE 1.0, as bundled with pycocoevalcap).
//!
//! SPICE parses sentences into scene graphs with Stanford CoreNLP 3.6.0, which cannot be
//! reproduced natively. Given Java and the SPICE jar, with CoreNLP's two jars in `lib/` beside
//! it (where pycocoevalcap's `get_stanford_models` puts them on a machine with internet), vti
//! runs the jar exactly as the toolkit does (`-subset -silent`, an 8 GB heap) on the
//! PTB-tokenised texts. Otherwise SPICE is reported as unavailable with the reason, never as 0.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use serde_json::{Value, json};

use super::MetricsError;
use super::numpy;

/// The CoreNLP jars SPICE needs, relative to the SPICE jar's directory.
pub const CORENLP_JARS: [&str; 2] = [
    "lib/stanford-corenlp-3.6.0.jar",
    "lib/stanford-corenlp-3.6.0-models.jar",
];

/// Where SPICE and Java are.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    /// `spice-1.0.jar`.
    pub jar: PathBuf,
    /// The `java` executable.
    pub java: PathBuf,
}

/// Checks a SPICE jar: it is there, and so are the CoreNLP jars beside it ([`CORENLP_JARS`]).
pub fn check_jar(jar: &Path) -> Result<(), MetricsError> {
    if !jar.is_file() {
        return Err(MetricsError::SpiceJarMissing(jar.to_path_buf()));
    }
    let dir = jar.parent().unwrap_or(Path::new("."));
    match CORENLP_JARS
        .iter()
        .map(|j| dir.join(j))
        .find(|p| !p.is_file())
    {
        Some(missing) => Err(MetricsError::CoreNlpMissing(missing)),
        None => Ok(()),
    }
}

impl Setup {
    /// SPICE's jar (checked with [`check_jar`]) and the Java executable to run it with.
    pub fn new(jar: PathBuf, java: PathBuf) -> Result<Setup, MetricsError> {
        check_jar(&jar)?;
        if !java.is_file() {
            return Err(MetricsError::JavaMissing(java));
        }
        Ok(Setup { jar, java })
    }
}

fn files(action: &'static str, path: &Path, e: std::io::Error) -> MetricsError {
    MetricsError::SpiceFiles {
        action,
        path: path.to_path_buf(),
        source: Arc::new(e),
    }
}

fn truncate(s: &str, max_words: Option<usize>) -> String {
    match max_words {
        Some(n) => s.split(' ').take(n).collect::<Vec<_>>().join(" "),
        None => s.to_string(),
    }
}

/// SPICE of tokenised candidates against tokenised references: the corpus mean of the items'
/// `All` F-scores (items SPICE cannot score are left out, as the authors' evaluator does) and
/// the item scores. `max_words` cuts every text to that many words first (the authors' protocol).
pub fn score(
    setup: &Setup,
    candidates: &[String],
    references: &[Vec<String>],
    max_words: Option<usize>,
) -> Result<(f64, Vec<Option<f64>>), MetricsError> {
    static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let unique = format!("vti-spice-{}-{n}", std::process::id());
    let dir = std::env::temp_dir().join(unique);
    std::fs::create_dir_all(&dir).map_err(|e| files("create", &dir, e))?;
    let result = run(setup, &dir, candidates, references, max_words);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn run(
    setup: &Setup,
    dir: &Path,
    candidates: &[String],
    references: &[Vec<String>],
    max_words: Option<usize>,
) -> Result<(f64, Vec<Option<f64>>), MetricsError> {
    let input: Vec<Value> = candidates
        .iter()
        .zip(references)
        .enumerate()
        .map(|(i, (c, r))| {
            json!({
                "image_id": i,
                "test": truncate(c, max_words),
                "refs": r.iter().map(|x| truncate(x, max_words)).collect::<Vec<_>>(),
            })
        })
        .collect();
    let (inp, out, cache) = (
        dir.join("input.json"),
        dir.join("output.json"),
        dir.join("cache"),
    );
    std::fs::write(&inp, Value::Array(input).to_string()).map_err(|e| files("write", &inp, e))?;
    let run = Command::new(&setup.java)
        .arg("-jar")
        .arg("-Xmx8G")
        .arg(&setup.jar)
        .arg(&inp)
        .arg("-cache")
        .arg(&cache)
        .arg("-out")
        .arg(&out)
        .args(["-subset", "-silent"])
        .current_dir(setup.jar.parent().unwrap_or(Path::new(".")))
        .output()
        .map_err(|e| MetricsError::SpiceStart {
            java: setup.java.clone(),
            source: Arc::new(e),
        })?;
    if !run.status.success() {
        let err = String::from_utf8_lossy(&run.stderr);
        let last = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("no message");
        return Err(MetricsError::SpiceFailed {
            status: run.status,
            message: last.to_string(),
        });
    }
    let text = std::fs::read_to_string(&out).map_err(|e| files("read", &out, e))?;
    let results: Value =
        serde_json::from_str(&text).map_err(|e| MetricsError::SpiceOutput(Arc::new(e)))?;
    let mut items = vec![None; candidates.len()];
    for r in results.as_array().map(Vec::as_slice).unwrap_or_default() {
        let id = r["image_id"].as_u64().map(|i| i as usize);
        let f = r["scores"]["All"]["f"].as_f64().filter(|f| f.is_finite());
        if let (Some(i), Some(f)) = (id, f) {
            if i < items.len() {
                items[i] = Some(f);
            }
        }
    }
    let scored: Vec<f64> = items.iter().flatten().copied().collect();
    if scored.is_empty() {
        return Err(MetricsError::SpiceScoredNothing);
    }
    Ok((numpy::mean(&scored), items))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_pieces_are_reasons() {
        let java = PathBuf::from("/nonexistent/java");
        let e = Setup::new("/nonexistent/spice-1.0.jar".into(), java.clone()).unwrap_err();
        assert!(e.to_string().contains("not found"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let jar = dir.path().join("spice-1.0.jar");
        std::fs::write(&jar, b"").unwrap();
        let e = Setup::new(jar.clone(), java.clone()).unwrap_err();
        assert!(
            e.to_string()
                .contains("stanford-corenlp-3.6.0.jar is missing"),
            "{e}"
        );
        for j in CORENLP_JARS {
            std::fs::create_dir_all(dir.path().join("lib")).unwrap();
            std::fs::write(dir.path().join(j), b"").unwrap();
        }
        assert!(check_jar(&jar).is_ok());
        let e = Setup::new(jar, java).unwrap_err();
        assert!(
            e.to_string().contains("/nonexistent/java is not a file"),
            "{e}"
        );
    }

    #[cfg(unix)]
    #[test]
    fn runs_the_jar_as_the_toolkit_does_and_reads_its_output() {
        use std::os::unix::fs::PermissionsExt;
        // A stand-in for `java` that records its arguments and input and writes SPICE-shaped
        // output: item 0 scores 0.5, item 1 is unscorable (NaN), item 2 scores 0.25.
        let dir = tempfile::tempdir().unwrap();
        let java = dir.path().join("java");
        let log = dir.path().join("args.txt");
        let script = format!(
            "#!/bin/sh\necho \"$@\" > {log}\ncp \"$4\" {copy}\nout=\"\"\nprev=\"\"\nfor a in \"$@\"; do [ \"$prev\" = -out ] && out=\"$a\"; prev=\"$a\"; done\n\
             printf '[{{\"image_id\":0,\"scores\":{{\"All\":{{\"f\":0.5}}}}}},{{\"image_id\":1,\"scores\":{{\"All\":{{\"f\":\"NaN\"}}}}}},{{\"image_id\":2,\"scores\":{{\"All\":{{\"f\":0.25}}}}}}]' > \"$out\"\n",
            log = log.display(),
            copy = dir.path().join("input-copy.json").display()
        );
        std::fs::write(&java, script).unwrap();
        std::fs::set_permissions(&java, std::fs::Permissions::from_mode(0o755)).unwrap();
        let setup = Setup {
            jar: dir.path().join("spice-1.0.jar"),
            java,
        };
        let cands = vec![
            "walk to the door".to_string(),
            "a".into(),
            "turn left now please".into(),
        ];
        let refs = vec![
            vec!["go to the door".to_string()],
            vec!["b".into()],
            vec!["turn left".into(), "go left".into()],
        ];
        let (mean, items) = score(&setup, &cands, &refs, Some(2)).unwrap();
        assert_eq!(items, [Some(0.5), None, Some(0.25)]);
        assert_eq!(mean, 0.375);
        let args = std::fs::read_to_string(&log).unwrap();
        assert!(
            args.starts_with("-jar -Xmx8G ") && args.contains("-subset -silent"),
            "{args}"
        );
        let input: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("input-copy.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(
            input[2]["test"], "turn left",
            "texts are cut to --max-words"
        );
        assert_eq!(input[2]["refs"], json!(["turn left", "go left"]));
    }
}

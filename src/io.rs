//! Inputs and outputs of the pipe stages.
//!
//! Inputs are files or `-` (stdin), plain or gzip-compressed (detected by content). Outputs go to
//! stdout, or to a file that appears only when complete: data is written to a temporary file beside
//! it and renamed into place by [`Output::finish`], so an interrupted run never leaves a partial
//! file behind.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::record::{Record, RecordReader, to_line};
use crate::workdir::Pending;

/// Opens an input for reading; `-` is stdin.
pub fn open_input(path: &Path) -> Result<Box<dyn BufRead>> {
    let raw: Box<dyn io::Read> = if path == Path::new("-") {
        Box::new(io::stdin())
    } else {
        Box::new(File::open(path).map_err(|e| Error::io(path, e))?)
    };
    let mut reader = BufReader::with_capacity(1 << 16, raw);
    let is_gzip = reader
        .fill_buf()
        .map_err(|e| Error::io(path, e))?
        .starts_with(&[0x1f, 0x8b]);
    Ok(if is_gzip {
        Box::new(BufReader::new(flate2::bufread::MultiGzDecoder::new(reader)))
    } else {
        Box::new(reader)
    })
}

/// The file endings taken for videos.
const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mkv", "webm", "mov", "avi", "m4v"];

/// Whether a path names a video (by its extension).
pub fn is_video(path: &Path) -> bool {
    path.extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.as_str()))
}

/// The input files a command was given, or stdin (`-`) when none.
pub fn or_stdin(inputs: Vec<PathBuf>) -> Vec<PathBuf> {
    if inputs.is_empty() {
        vec![PathBuf::from("-")]
    } else {
        inputs
    }
}

/// Every record of the files `paths` (stdin when none, or for `-`), in order.
pub fn read_records(paths: &[PathBuf]) -> Result<Vec<Record>> {
    let mut records = Vec::new();
    for path in or_stdin(paths.to_vec()) {
        let mut reader = RecordReader::new(open_input(&path)?, &path);
        while let Some((_, r)) = reader.next_record()? {
            records.push(r);
        }
    }
    Ok(records)
}

/// Where a stage writes its output.
pub struct Output {
    sink: Sink,
    line_buffered: bool,
}

enum Sink {
    Stdout(BufWriter<io::Stdout>),
    File {
        writer: Option<BufWriter<File>>,
        pending: Option<Pending>,
    },
}

impl Output {
    /// Stdout when `dest` is `None` or `-`, otherwise an atomically written file.
    pub fn create(dest: Option<&Path>) -> Result<Output> {
        match dest {
            None => Ok(Output::stdout()),
            Some(p) if p == Path::new("-") => Ok(Output::stdout()),
            Some(dest) => {
                let pending = Pending::new(dest).map_err(|e| Error::io(dest, e))?;
                let file = File::create(pending.path()).map_err(|e| Error::io(dest, e))?;
                Ok(Output {
                    sink: Sink::File {
                        writer: Some(BufWriter::new(file)),
                        pending: Some(pending),
                    },
                    line_buffered: false,
                })
            }
        }
    }

    fn stdout() -> Output {
        // Flush every line when a person is watching; batch otherwise.
        let line_buffered = io::stdout().is_terminal();
        Output {
            sink: Sink::Stdout(BufWriter::with_capacity(1 << 16, io::stdout())),
            line_buffered,
        }
    }

    /// Writes one line (a newline is added).
    pub fn line(&mut self, text: &str) -> Result<()> {
        let (w, path): (&mut dyn Write, &Path) = match &mut self.sink {
            Sink::Stdout(w) => (w, Path::new("-")),
            Sink::File {
                writer: Some(w),
                pending: Some(p),
            } => (w, p.dest()),
            Sink::File { .. } => {
                return Err(Error::io("-", io::Error::other("output already finished")));
            }
        };
        w.write_all(text.as_bytes())
            .and_then(|_| w.write_all(b"\n"))
            .map_err(|e| Error::io(path, e))?;
        if self.line_buffered {
            w.flush().map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    }

    /// Writes a record as one JSON line.
    pub fn record(&mut self, record: &Record) -> Result<()> {
        self.line(&to_line(record))
    }

    /// Flushes, and for a file moves it into place.
    pub fn finish(mut self) -> Result<()> {
        match &mut self.sink {
            Sink::Stdout(w) => w.flush().map_err(|e| Error::io("-", e)),
            Sink::File { writer, pending } => {
                let (Some(w), Some(pending)) = (writer.take(), pending.take()) else {
                    return Err(Error::io("-", io::Error::other("output already finished")));
                };
                let dest = pending.dest().to_path_buf();
                let file = w
                    .into_inner()
                    .map_err(|e| Error::io(&dest, e.into_error()))?;
                file.sync_all().map_err(|e| Error::io(&dest, e))?;
                // Unfinished outputs (an error happened) are discarded by `Pending`'s drop.
                pending.commit().map_err(|e| Error::io(&dest, e))
            }
        }
    }
}

/// Whether an error (anywhere in its chain) is a write to a closed pipe.
pub fn is_broken_pipe(err: &(dyn std::error::Error + 'static)) -> bool {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(err);
    while let Some(e) = cur {
        if let Some(io) = e.downcast_ref::<io::Error>() {
            if io.kind() == io::ErrorKind::BrokenPipe {
                return true;
            }
        }
        cur = e.source();
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn file_output_appears_only_when_finished() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.jsonl");
        let mut out = Output::create(Some(&dest)).unwrap();
        out.line("one").unwrap();
        assert!(!dest.exists());
        out.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&dest).unwrap(), "one\n");

        let mut out = Output::create(Some(&dest)).unwrap();
        out.line("partial").unwrap();
        drop(out); // as on an error path
        assert_eq!(std::fs::read_to_string(&dest).unwrap(), "one\n");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "temporary file left behind"
        );
    }

    #[test]
    fn gzip_inputs_are_read_transparently() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("in.jsonl.gz");
        let mut enc =
            flate2::write::GzEncoder::new(File::create(&p).unwrap(), flate2::Compression::fast());
        enc.write_all(b"{\"vti\":1,\"id\":\"z\"}\n").unwrap();
        enc.finish().unwrap();
        let mut text = String::new();
        open_input(&p).unwrap().read_to_string(&mut text).unwrap();
        assert_eq!(text, "{\"vti\":1,\"id\":\"z\"}\n");
    }

    #[test]
    fn broken_pipe_is_found_in_the_chain() {
        let e = Error::io("-", io::Error::from(io::ErrorKind::BrokenPipe));
        assert!(is_broken_pipe(&e));
        assert!(!is_broken_pipe(&Error::io(
            "-",
            io::Error::from(io::ErrorKind::NotFound)
        )));
    }
}

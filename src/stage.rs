//! Stages and the runner that applies them.
//!
//! Every step of the method is a [`Stage`]: a library value, configured once, applied to one
//! [`Record`] at a time with a [`Context`] (the work directory and a progress reporter). A stage
//! fills its own fields of the record and keeps every other. `vti video` applies several stages
//! to each video in one process; `vti keyframes VIDEO | vti render | vti describe` applies the same
//! stages one per process, with byte-identical results, since the record between them carries
//! everything (its artefacts as files in the work directory).
//!
//! The [`Runner`] reads the inputs in order (record files, or videos, each of which becomes a
//! [`Record::for_video`] seed), applies a [`Pipeline`] to each, and hands the results to a sink.
//! A record or video that fails is reported and left out, and the run goes on (unless it is to
//! stop at the first failure); a malformed input line stops the run, naming the file and line.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

pub use crate::error::Failure;
use crate::error::{Error, Result};
use crate::io::{is_video, open_input};
use crate::record::{Record, RecordReader};

/// One step of the method, applied to a record.
pub trait Stage {
    /// Fills this stage's fields of `record`.
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()>;

    /// Fills them for several records at once (a model decodes them together); one result per
    /// record, in order. By default, one after another.
    fn apply_batch(&mut self, records: &mut [&mut Record], cx: &Context) -> Vec<Result<()>> {
        records.iter_mut().map(|r| self.apply(r, cx)).collect()
    }

    /// Fills this stage's fields, possibly splitting the record into several: tracking makes
    /// one record per shot of an edited video. The later stages go on with each. By default,
    /// [`Stage::apply`]: the one record.
    fn split(&mut self, mut record: Record, cx: &Context) -> Result<Vec<Record>> {
        self.apply(&mut record, cx)?;
        Ok(vec![record])
    }
}

/// Reports the progress of long work (tracking a video, rendering a tour, decoding with a model).
/// The library never prints; the command line shows these as progress bars.
pub trait Progress {
    /// Work called `label` begins, `total` units long (0: unknown, a spinner).
    fn start(&self, label: &str, total: u64);
    /// `done` units of it are done.
    fn set(&self, done: u64);
    /// What to show beside the bar now (a training loss, say).
    fn note(&self, _text: &str) {}
    /// A line for the person watching, kept (timings, say); stdout stays data only.
    fn say(&self, _line: &str) {}
    /// It is over.
    fn finish(&self);
}

/// Progress that nobody watches.
pub struct Quiet;

impl Progress for Quiet {
    fn start(&self, _: &str, _: u64) {}
    fn set(&self, _: u64) {}
    fn finish(&self) {}
}

/// What every stage is applied with.
pub struct Context<'a> {
    /// Where artefacts are written; paths in records are relative to it.
    pub workdir: &'a Path,
    /// Where long work reports its progress.
    pub progress: &'a dyn Progress,
}

impl<'a> Context<'a> {
    /// A context writing to `workdir`, reporting to `progress`.
    pub fn new(workdir: &'a Path, progress: &'a dyn Progress) -> Self {
        Context { workdir, progress }
    }
}

/// The stages applied to each input: one list for records read from files, one for videos.
#[derive(Default)]
pub struct Pipeline {
    records: Option<Vec<Box<dyn Stage>>>,
    videos: Option<Vec<Box<dyn Stage>>>,
    /// Records read before the stages run on them together (0 or 1: one at a time).
    batch: usize,
}

impl Pipeline {
    /// A pipeline that reads records and applies `stages` to each.
    pub fn records(stages: Vec<Box<dyn Stage>>) -> Self {
        Pipeline {
            records: Some(stages),
            videos: None,
            batch: 1,
        }
    }

    /// A pipeline that reads videos only and applies `stages` to each video's seed record.
    pub fn videos(stages: Vec<Box<dyn Stage>>) -> Self {
        Pipeline {
            records: None,
            videos: Some(stages),
            batch: 1,
        }
    }

    /// Applies the record stages to `n` records at a time (videos still go one by one).
    pub fn batched(mut self, n: usize) -> Self {
        self.batch = n.max(1);
        self
    }

    /// Also accepts videos, applying `stages` to each video's seed record.
    pub fn and_videos(mut self, stages: Vec<Box<dyn Stage>>) -> Self {
        self.videos = Some(stages);
        self
    }

    /// Applies `stages` to `record` and to every record a stage splits it into: the records
    /// that came through, and each one that failed with its error.
    fn apply(
        stages: &mut [Box<dyn Stage>],
        record: Record,
        cx: &Context,
    ) -> Vec<std::result::Result<Record, (Record, Error)>> {
        let mut live = vec![record];
        let mut failed = Vec::new();
        for stage in stages {
            let mut next = Vec::with_capacity(live.len());
            for r in live {
                match stage.split(r.clone(), cx) {
                    Ok(parts) => next.extend(parts),
                    Err(e) => failed.push((r, e)),
                }
            }
            live = next;
        }
        live.into_iter()
            .map(Ok)
            .chain(failed.into_iter().map(Err))
            .collect()
    }
}

/// How a run went.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Records made: one per input (record or video) seen, and one more for every extra segment
    /// a video was split into at its shot cuts.
    pub total: usize,
    /// Of those, how many were videos.
    pub videos: usize,
    /// Of those, how many failed.
    pub failed: usize,
}

/// Reads inputs, applies a pipeline to each, and passes the results on.
pub struct Runner<'a> {
    /// Stop at the first failure instead of reporting it and going on.
    pub fail_fast: bool,
    /// Called for each failure (when the run goes on).
    pub on_failure: &'a mut dyn FnMut(&Failure),
    ids: VideoIds,
}

impl<'a> Runner<'a> {
    /// A runner that reports failures to `on_failure` and goes on.
    pub fn new(on_failure: &'a mut dyn FnMut(&Failure)) -> Self {
        Runner {
            fail_fast: false,
            on_failure,
            ids: VideoIds::default(),
        }
    }

    /// Applies `pipeline` to every input in order (stdin when `inputs` is empty) and gives each
    /// finished record to `sink`. With `fail_fast`, the first failure is the error returned;
    /// otherwise failures are reported and counted in the summary. Errors reading an input and
    /// errors of the sink (a full disk, a closed pipe) always stop the run.
    pub fn run(
        &mut self,
        inputs: &[PathBuf],
        pipeline: &mut Pipeline,
        cx: &Context,
        sink: &mut dyn FnMut(&Record) -> Result<()>,
    ) -> Result<Summary> {
        let inputs = crate::io::or_stdin(inputs.to_vec());
        if inputs.iter().filter(|p| p.as_os_str() == "-").count() > 1 {
            return Err(Error::Usage(
                "standard input (-) can be read only once".into(),
            ));
        }
        // A pipeline of videos only takes every input for a video, whatever its name; one that
        // reads records too tells videos by their extension.
        let videos_only = pipeline.records.is_none();
        let as_video = |p: &Path| videos_only || is_video(p);
        // Refuse what cannot be read before doing any work.
        if pipeline.videos.is_none()
            && let Some(video) = inputs.iter().find(|p| is_video(p))
        {
            return Err(Error::Usage(format!(
                "{}: this command reads records, not videos (track it first: vti keyframes VIDEO)",
                video.display(),
            )));
        }
        let mut summary = Summary::default();
        for path in &inputs {
            if as_video(path) {
                summary.videos += 1;
                let id = self.ids.next(path);
                let record = Record::for_video(&id, path);
                let stages = pipeline.videos.as_mut().map_or(&mut [][..], |s| &mut s[..]);
                let at = (path.display().to_string(), true);
                self.one(record, at, stages, cx, sink, &mut summary)?;
                continue;
            }
            let mut reader = RecordReader::new(open_input(path)?, path);
            let batch = pipeline.batch.max(1);
            let stages = pipeline
                .records
                .as_mut()
                .map_or(&mut [][..], |s| &mut s[..]);
            let mut group = Vec::with_capacity(batch);
            while let Some((line, record)) = reader.next_record()? {
                let at = (format!("{}:{line}", path.display()), false);
                if batch == 1 {
                    self.one(record, at, stages, cx, sink, &mut summary)?;
                    continue;
                }
                group.push((record, at));
                if group.len() == batch {
                    self.group(std::mem::take(&mut group), stages, cx, sink, &mut summary)?;
                }
            }
            if !group.is_empty() {
                self.group(group, stages, cx, sink, &mut summary)?;
            }
        }
        Ok(summary)
    }

    /// Applies `stages` to a group of records together, then hands each on in order.
    fn group(
        &mut self,
        mut group: Vec<(Record, (String, bool))>,
        stages: &mut [Box<dyn Stage>],
        cx: &Context,
        sink: &mut dyn FnMut(&Record) -> Result<()>,
        summary: &mut Summary,
    ) -> Result<()> {
        summary.total += group.len();
        let mut errors: Vec<Option<Error>> = group.iter().map(|_| None).collect();
        for stage in stages.iter_mut() {
            let live: Vec<usize> = (0..group.len()).filter(|&i| errors[i].is_none()).collect();
            let mut records: Vec<&mut Record> = group
                .iter_mut()
                .zip(&errors)
                .filter(|(_, e)| e.is_none())
                .map(|((r, _), _)| r)
                .collect();
            for (i, result) in live.into_iter().zip(stage.apply_batch(&mut records, cx)) {
                errors[i] = result.err();
            }
        }
        for ((record, at), error) in group.into_iter().zip(errors) {
            match error {
                None => sink(&record)?,
                Some(error) => self.failed(&record, at, error, summary)?,
            }
        }
        Ok(())
    }

    fn one(
        &mut self,
        record: Record,
        (at, video): (String, bool),
        stages: &mut [Box<dyn Stage>],
        cx: &Context,
        sink: &mut dyn FnMut(&Record) -> Result<()>,
        summary: &mut Summary,
    ) -> Result<()> {
        let results = Pipeline::apply(stages, record, cx);
        summary.total += results.len();
        for result in results {
            match result {
                Ok(record) => sink(&record)?,
                Err((record, error)) => {
                    self.failed(&record, (at.clone(), video), error, summary)?
                }
            }
        }
        Ok(())
    }

    /// Reports a record that failed, or stops the run with it under --fail-fast.
    fn failed(
        &mut self,
        record: &Record,
        (at, video): (String, bool),
        error: Error,
        summary: &mut Summary,
    ) -> Result<()> {
        let failure = Failure {
            id: record.id.clone(),
            at,
            error,
            video,
        };
        if self.fail_fast {
            return Err(Error::Failed(Box::new(failure)));
        }
        summary.failed += 1;
        (self.on_failure)(&failure);
        Ok(())
    }
}

/// Record ids for the videos of one run: the file stem, made unique with `-2`, `-3`, … so that
/// `a/tour.mp4 b/tour.mp4` do not share a folder in the work directory.
#[derive(Debug, Default)]
pub struct VideoIds(HashSet<String>);

impl VideoIds {
    /// The id of the next video, `video`.
    pub fn next(&mut self, video: &Path) -> String {
        let stem = video
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "video".into());
        let id = (1..)
            .map(|n| match n {
                1 => stem.clone(),
                n => format!("{stem}-{n}"),
            })
            .find(|id| !self.0.contains(id))
            .unwrap_or(stem);
        self.0.insert(id.clone());
        id
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct FailOn(&'static str);

    impl Stage for FailOn {
        fn apply(&mut self, record: &mut Record, _: &Context) -> Result<()> {
            if record.id == self.0 {
                return Err(Error::Unusable {
                    id: record.id.clone(),
                    message: "is the one that fails".into(),
                });
            }
            record.instruction = Some(format!("seen {}", record.id));
            Ok(())
        }
    }

    fn input(dir: &Path) -> PathBuf {
        let p = dir.join("in.jsonl");
        std::fs::write(
            &p,
            "{\"vti\":2,\"id\":\"a\"}\n{\"vti\":2,\"id\":\"b\"}\n{\"vti\":2,\"id\":\"c\"}\n",
        )
        .unwrap();
        p
    }

    /// Runs `runner` on three records, the second failing; the ids written, and the result.
    fn run_three(runner: &mut Runner) -> (Vec<String>, Result<Summary>) {
        let dir = tempfile::tempdir().unwrap();
        let inputs = [input(dir.path())];
        let mut pipeline = Pipeline::records(vec![Box::new(FailOn("b"))]);
        let mut out = Vec::new();
        let result = runner.run(
            &inputs,
            &mut pipeline,
            &Context::new(dir.path(), &Quiet),
            &mut |r| {
                out.push(r.id.clone());
                Ok(())
            },
        );
        (out, result)
    }

    #[test]
    fn a_failing_record_is_reported_and_the_rest_go_on() {
        let mut failures = Vec::new();
        let mut report = |f: &Failure| failures.push(f.to_string());
        let (out, summary) = run_three(&mut Runner::new(&mut report));
        assert_eq!(out, ["a", "c"]);
        let summary = summary.unwrap();
        assert_eq!(
            summary,
            Summary {
                total: 3,
                videos: 0,
                failed: 1
            }
        );
        assert_eq!(failures.len(), 1);
        assert!(failures[0].contains("in.jsonl:2") && failures[0].contains("record b"));
    }

    #[test]
    fn fail_fast_stops_at_the_first_failure() {
        let mut report = |_: &Failure| panic!("fail-fast reports through the error");
        let mut runner = Runner::new(&mut report);
        runner.fail_fast = true;
        let (out, result) = run_three(&mut runner);
        let err = result.unwrap_err();
        assert_eq!(out, ["a"]);
        assert!(err.to_string().contains("in.jsonl:2"), "{err}");
    }

    /// Splits every record into two, `ID#1` and `ID#2`.
    struct Halves;

    impl Stage for Halves {
        fn apply(&mut self, _: &mut Record, _: &Context) -> Result<()> {
            Err(Error::Usage("splits, never applies alone".into()))
        }

        fn split(&mut self, record: Record, _: &Context) -> Result<Vec<Record>> {
            Ok((1..=2)
                .map(|k| Record::new(format!("{}#{k}", record.id)))
                .collect())
        }
    }

    #[test]
    fn a_stage_that_splits_a_record_hands_on_every_part() {
        let dir = tempfile::tempdir().unwrap();
        let inputs = [input(dir.path())];
        let mut pipeline = Pipeline::records(vec![Box::new(Halves), Box::new(FailOn("b#2"))]);
        let (mut out, mut failures) = (Vec::new(), Vec::new());
        let mut report = |f: &Failure| failures.push(f.id.clone());
        let summary = Runner::new(&mut report)
            .run(
                &inputs,
                &mut pipeline,
                &Context::new(dir.path(), &Quiet),
                &mut |r| {
                    out.push((r.id.clone(), r.instruction.clone()));
                    Ok(())
                },
            )
            .unwrap();
        let ids: Vec<&str> = out.iter().map(|(id, _)| id.as_str()).collect();
        assert_eq!(ids, ["a#1", "a#2", "b#1", "c#1", "c#2"]);
        // The later stages ran on each part.
        assert_eq!(out[0].1.as_deref(), Some("seen a#1"));
        assert_eq!(failures, ["b#2"]);
        assert_eq!(summary.total, 6);
        assert_eq!(summary.failed, 1);
    }

    #[test]
    fn videos_get_ids_of_their_own() {
        let mut ids = VideoIds::default();
        assert_eq!(ids.next(Path::new("a/tour.mp4")), "tour");
        assert_eq!(ids.next(Path::new("b/tour.mp4")), "tour-2");
        assert_eq!(ids.next(Path::new("c.mkv")), "c");
    }
}

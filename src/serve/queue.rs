//! The requests waiting for the model, and the model's thread: it takes up to `max_batch` of
//! them at a time, reads each prompt into the model and decodes them together.

use std::collections::VecDeque;
use std::sync::mpsc;
use std::sync::{Condvar, Mutex};
use std::time::Instant;

use super::Config;
use crate::error::Error;
use crate::model_inputs::{Prepared, prefill_prepared};
use crate::vlm::VlmError;
use crate::vlm::checkpoint::Checkpoint;
use crate::vlm::generate::{self, Sampling};

/// A request's answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Answer {
    /// The text, its whitespace runs made single spaces (as `--speaker vlm` writes it).
    pub text: String,
    /// Tokens of the prompt, image tokens included.
    pub prompt_tokens: usize,
    /// Tokens generated.
    pub completion_tokens: usize,
    /// Whether the answer ran into its token limit (`length`) rather than ending (`stop`).
    pub hit_limit: bool,
}

/// Why a request got no answer: the HTTP status and the message for the client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    /// 4xx: the request's fault; 5xx: the server's.
    pub status: u16,
    /// For the client.
    pub message: String,
    /// OpenAI's error code, when there is one (`model_not_found`, …).
    pub code: Option<&'static str>,
}

impl Refusal {
    /// A 400 for `message`.
    pub fn bad(message: impl Into<String>) -> Refusal {
        Refusal {
            status: 400,
            message: message.into(),
            code: None,
        }
    }

    /// A refusal of `e`: the request's fault when its inputs do not fit the model, else the
    /// server's.
    pub fn of(e: &Error) -> Refusal {
        match e {
            Error::Vlm(VlmError::Input(m)) => Refusal::bad(m.clone()),
            Error::Unusable { message, .. } => Refusal::bad(message.clone()),
            other => Refusal {
                status: 500,
                message: other.to_string(),
                code: None,
            },
        }
    }
}

/// One queued request: its inputs (on the CPU), its sampling, and where its answer goes.
pub struct Job {
    /// The model's inputs.
    pub prepared: Prepared,
    /// How its tokens are chosen.
    pub sampling: Sampling,
    /// Where the answer goes (the HTTP thread waits on it).
    pub reply: mpsc::Sender<Result<Answer, Refusal>>,
}

#[derive(Default)]
struct State {
    jobs: VecDeque<Job>,
    closed: bool,
}

/// The requests waiting for the model.
#[derive(Default)]
pub struct Queue {
    state: Mutex<State>,
    changed: Condvar,
}

impl Queue {
    /// Queues `job`; `false` (and the job dropped) once the queue is closed.
    pub fn push(&self, job: Job) -> bool {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if s.closed {
            return false;
        }
        s.jobs.push_back(job);
        self.changed.notify_all();
        true
    }

    /// No more jobs: the model's thread ends once it has answered those queued.
    pub fn close(&self) {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        self.changed.notify_all();
    }

    /// Up to `max` jobs: waits for one, then up to `config.batch_wait` for more; `None` once
    /// the queue is closed and empty.
    fn take(&self, max: usize, config: &Config) -> Option<Vec<Job>> {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        while s.jobs.is_empty() {
            if s.closed {
                return None;
            }
            s = self.changed.wait(s).unwrap_or_else(|p| p.into_inner());
        }
        let deadline = Instant::now() + config.batch_wait;
        while s.jobs.len() < max && !s.closed {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            s = self
                .changed
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        let n = s.jobs.len().min(max);
        Some(s.jobs.drain(..n).collect())
    }
}

/// The model's loop: answers batches of queued jobs until the queue is closed and empty.
pub fn serve_model(ckpt: &mut Checkpoint, queue: &Queue, config: &Config, log: &super::Log) {
    let max = config.max_batch.max(1);
    while let Some(batch) = queue.take(max, config) {
        let n = batch.len();
        // A panic inside the model answers this batch with errors (its reply channels close)
        // and leaves the server running.
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| answer(ckpt, batch)));
        if run.is_err() {
            log(&format!(
                "vti serve: the model failed on a batch of {n} requests"
            ));
        }
    }
}

/// Reads each job's prompt, decodes them together and answers each.
fn answer(ckpt: &mut Checkpoint, batch: Vec<Job>) {
    let mut prompts = Vec::with_capacity(batch.len());
    let mut replies = Vec::with_capacity(batch.len());
    for job in batch {
        match prefill_prepared(ckpt, job.prepared, &job.sampling) {
            Ok(p) => {
                prompts.push((p, job.sampling));
                replies.push((job.reply, job.sampling.max_new_tokens));
            }
            Err(e) => {
                let _ = job.reply.send(Err(Refusal::of(&e)));
            }
        }
    }
    if prompts.is_empty() {
        return;
    }
    let stop = ckpt.tokenizer.stop.clone();
    match generate::decode_each(&mut ckpt.model, prompts, &stop) {
        Ok(answers) => {
            for ((reply, max), a) in replies.into_iter().zip(answers) {
                let answer = ckpt
                    .tokenizer
                    .decode(&a.tokens)
                    .map(|text| Answer {
                        text,
                        prompt_tokens: a.timing.prompt_tokens,
                        completion_tokens: a.tokens.len(),
                        hit_limit: a.tokens.len() >= max,
                    })
                    .map_err(|e| Refusal::of(&Error::Vlm(e)));
                let _ = reply.send(answer);
            }
        }
        Err(e) => {
            let refusal = Refusal {
                status: 500,
                message: format!("decoding failed: {e}"),
                code: None,
            };
            for (reply, _) in replies {
                let _ = reply.send(Err(refusal.clone()));
            }
        }
    }
}

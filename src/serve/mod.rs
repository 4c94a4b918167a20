//! `vti serve`: vti's own instruction model (Qwen3-VL, with VTMod when the checkpoint has it)
//! behind an OpenAI-compatible HTTP API, so that `vti describe --speaker api`, or any OpenAI
//! client, gets from it exactly what `--speaker vlm` writes.
//!
//! - `http`: the connections: a minimal HTTP/1.1 server of its own (one request per
//!   connection, bodies only with `Content-Length`, within the size limit before a byte of the
//!   body is read), the bearer token, the routes and the JSON error answers;
//! - `request`: a chat request turned into the model's inputs (the same [`Shown`] pieces
//!   `--speaker api` sent, read by the same [`prepare_turns`]), its masks from `vti.masks` or
//!   drawn from `vti.record`, its sampling;
//! - `queue`: the model's thread, which owns the checkpoint and decodes waiting requests
//!   together.
//!
//! # Threads
//!
//! The calling thread accepts connections and hands them to `workers` HTTP threads; each reads
//! and checks one request, decodes its images and prepares its inputs on the CPU, queues it and
//! waits for its answer. The model's thread takes up to `max_batch` queued requests (waiting
//! `batch_wait` for more once one is there), reads each prompt into the model and decodes them
//! together: each answer is the one its request gets alone ([`generate::decode_each`]).
//!
//! # vti's extension
//!
//! A request may carry `"vti": {"masks": [...]}` or `"vti": {"record": {...}}`
//! ([`crate::openai::VtiExtension`]), VTMod's trajectory-prompt masks for its images:
//!
//! - `masks`: one entry per image part of the request, in order: a PNG `data:` URL of that
//!   frame's mask (its size; red, green, blue are VTMod's ribbon, arrow and marker masks, a
//!   channel above 127 counting as 1), or `null` for an empty mask;
//! - `record` (read only when `masks` is absent): a vti record whose keyframes are the request's
//!   images, in order; the server draws each keyframe's mask from the record's events, step
//!   poses and camera with `vti render`'s code ([`crate::vtp::Drawing::mask`]). The record's
//!   file paths are never opened, so there are no occlusion tests (they need the keyframes'
//!   depth maps): the masks are `vti render`'s for keyframes without `depth`. A keyframe with
//!   `left` and `right` is taken as a panorama of three views. Send `masks` for masks drawn
//!   with depth.
//!
//! Without either, every frame gets an empty mask, as `--speaker vlm` gives a frame without one.
//! A checkpoint without VTMod ignores both.
//!
//! [`Shown`]: crate::model_inputs::Shown
//! [`prepare_turns`]: crate::model_inputs::prepare_turns
//! [`generate::decode_each`]: crate::vlm::generate::decode_each

mod http;
mod queue;
mod request;

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, SystemTime};

use crate::vlm::checkpoint::Checkpoint;
use crate::vlm::generate::Sampling;
use crate::vlm::processor::ImageProcessor;
use crate::vlm::prompt::Tokenizer;
use crate::vtp;

/// Where a log line goes (the command prints it on stderr). Lines never hold the token or
/// request contents.
pub type Log = dyn Fn(&str) + Send + Sync;

/// What the server refuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// The largest request body, bytes (413 past it).
    pub request_bytes: usize,
    /// The most images in one request.
    pub images: usize,
    /// The most tokens one request may ask for.
    pub max_tokens: usize,
    /// The most pixels of one decoded image (or mask).
    pub image_pixels: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            request_bytes: 32 << 20,
            images: 64,
            max_tokens: 1024,
            image_pixels: 4096 * 4096,
        }
    }
}

/// How the server runs.
#[derive(Debug, Clone)]
pub struct Config {
    /// The address to listen on (`127.0.0.1:8000`; port 0 picks a free one).
    pub bind: String,
    /// The model's name, which requests must give in `model`.
    pub served_name: String,
    /// The bearer token requests must send; `None`: none is asked for.
    pub api_key: Option<String>,
    /// What is refused.
    pub limits: Limits,
    /// The most requests decoded together (1: one at a time).
    pub max_batch: usize,
    /// How long the model waits for more requests once one is there.
    pub batch_wait: Duration,
    /// HTTP threads (requests read and prepared at once, and so in flight at most).
    pub workers: usize,
    /// The sampling of requests that leave fields out.
    pub defaults: Sampling,
    /// How masks are drawn from a request's `vti.record`.
    pub drawing: vtp::Options,
}

/// Why the server could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The address cannot be listened on.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// Accepting connections failed for good.
    #[error("the listening socket failed: {0}")]
    Accept(std::io::Error),
    /// A thread could not be started.
    #[error("cannot start a thread: {0}")]
    Thread(std::io::Error),
}

/// What the HTTP threads share: the configuration, copies of what preparing a request reads of
/// the checkpoint (the model's thread owns the checkpoint itself), the queue.
pub(crate) struct Shared {
    pub(crate) config: Config,
    pub(crate) processor: ImageProcessor,
    pub(crate) tokenizer: Tokenizer,
    pub(crate) model_config: crate::vlm::Config,
    pub(crate) vtmod: bool,
    pub(crate) queue: queue::Queue,
    pub(crate) started: u64,
    pub(crate) log: Arc<Log>,
}

/// Seconds since the Unix epoch.
pub(crate) fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or_default()
}

/// Serves `ckpt` as `config` says until `stop` is set (the command sets it on SIGINT or
/// SIGTERM): then it stops accepting connections, answers the requests it has (those being
/// read, queued or decoded) and returns. Says `vti serve: listening on http://ADDR/v1` through
/// `log` once it listens, with the real port.
pub fn run(
    ckpt: Checkpoint,
    config: Config,
    stop: &AtomicBool,
    log: Arc<Log>,
) -> Result<(), ServeError> {
    let listener = TcpListener::bind(&config.bind).map_err(|source| ServeError::Bind {
        addr: config.bind.clone(),
        source,
    })?;
    let addr = listener.local_addr().map_err(ServeError::Accept)?;
    // Non-blocking, so that the loop below sees `stop` between connections.
    listener.set_nonblocking(true).map_err(ServeError::Accept)?;
    let shared = Arc::new(Shared {
        processor: ckpt.processor.clone(),
        tokenizer: ckpt.tokenizer.clone(),
        model_config: ckpt.model.config().clone(),
        vtmod: ckpt.vtmod.is_some(),
        queue: queue::Queue::default(),
        started: unix_now(),
        log: log.clone(),
        config,
    });
    let model = {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name("vti-serve-model".into())
            .spawn(move || {
                let mut ckpt = ckpt;
                queue::serve_model(&mut ckpt, &shared.queue, &shared.config, &*shared.log);
            })
            .map_err(ServeError::Thread)?
    };
    let workers = shared.config.workers.max(1);
    let (tx, rx) = mpsc::sync_channel::<std::net::TcpStream>(workers * 4);
    let rx = Arc::new(Mutex::new(rx));
    let mut threads = Vec::with_capacity(workers);
    for i in 0..workers {
        let (rx, shared) = (rx.clone(), shared.clone());
        let t = std::thread::Builder::new()
            .name(format!("vti-serve-http-{i}"))
            .spawn(move || {
                loop {
                    // The lock is held only while waiting for the next connection.
                    let next = rx.lock().unwrap_or_else(|p| p.into_inner()).recv();
                    match next {
                        Ok(stream) => http::handle(stream, &shared),
                        Err(_) => break,
                    }
                }
            })
            .map_err(ServeError::Thread)?;
        threads.push(t);
    }
    log(&format!("vti serve: listening on http://{addr}/v1"));
    let accepted = accept(&listener, &tx, stop, &shared);
    // Stop accepting: the socket closes, the HTTP threads answer what they hold and end, then
    // the model's thread finishes the queue.
    drop(listener);
    drop(tx);
    for t in threads {
        let _ = t.join();
    }
    shared.queue.close();
    let _ = model.join();
    log("vti serve: stopped");
    accepted
}

/// Hands accepted connections to the HTTP threads until `stop`.
fn accept(
    listener: &TcpListener,
    tx: &mpsc::SyncSender<std::net::TcpStream>,
    stop: &AtomicBool,
    shared: &Shared,
) -> Result<(), ServeError> {
    let mut failures = 0u32;
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                failures = 0;
                if stream.set_nonblocking(false).is_err() {
                    continue;
                }
                match tx.try_send(stream) {
                    Ok(()) => {}
                    // Every HTTP thread is busy and the hand-over is full: refuse at once
                    // rather than let connections pile up.
                    Err(mpsc::TrySendError::Full(stream)) => http::busy(stream, shared),
                    Err(mpsc::TrySendError::Disconnected(_)) => break,
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            // A connection reset before it was accepted, or out of file descriptors for a
            // moment: wait and go on, unless it keeps failing.
            Err(e) => {
                failures += 1;
                if failures > 1000 {
                    return Err(ServeError::Accept(e));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Ok(())
}

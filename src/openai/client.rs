//! A client of an OpenAI-compatible server: one chat completion per call, retried with
//! exponential backoff and jitter on what is worth retrying (429, 5xx, 408, connection errors,
//! stalls, cut-off or malformed answers), honouring `Retry-After`, within a per-request and a
//! total timeout and a budget of requests, with answers cached on disk.
//!
//! The key travels only in the `Authorization` header: it is not part of the cache key, of any
//! error message or of anything written.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use super::cache::Cache;
use super::{ChatRequest, ChatResponse, ErrorResponse};
use crate::rng::Rng;

/// The largest answer read (a chat completion is a few kilobytes).
const MAX_ANSWER_BYTES: u64 = 16 << 20;
/// The longest `Retry-After` honoured; a server asking for more is given up on.
const MAX_RETRY_AFTER: Duration = Duration::from_secs(600);

/// How a [`Client`] talks to its server.
#[derive(Debug, Clone)]
pub struct Options {
    /// The server's base URL (`http://127.0.0.1:8000/v1`), or its chat-completions URL.
    pub endpoint: String,
    /// The bearer token, when the server wants one.
    pub key: Option<String>,
    /// The longest one request may take, from connecting to the last byte.
    pub timeout: Duration,
    /// The longest all requests of this client may take together; `None`: no limit.
    pub total_timeout: Option<Duration>,
    /// Attempts after the first.
    pub retries: u32,
    /// The wait before the first retry; it doubles with each retry, up to `max_backoff`.
    pub backoff: Duration,
    /// The longest wait between attempts (unless the server's `Retry-After` says longer).
    pub max_backoff: Duration,
    /// The most HTTP requests sent, retries included; `None`: no limit.
    pub budget: Option<u64>,
    /// Where answers are kept; `None`: not kept.
    pub cache: Option<Cache>,
}

impl Options {
    /// Defaults for `endpoint`: 120 s per request, 5 retries from 1 s up to 30 s, no budget.
    pub fn new(endpoint: impl Into<String>) -> Options {
        Options {
            endpoint: endpoint.into(),
            key: None,
            timeout: Duration::from_secs(120),
            total_timeout: None,
            retries: 5,
            backoff: Duration::from_secs(1),
            max_backoff: Duration::from_secs(30),
            budget: None,
            cache: None,
        }
    }
}

/// Why a request got no usable answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApiError {
    /// The server refused it for good (a 4xx other than 408 and 429).
    #[error("the server refused the request: HTTP {status}: {message}")]
    Refused {
        /// The HTTP status.
        status: u16,
        /// The server's reason.
        message: String,
    },
    /// Every attempt failed; the last one's reason.
    #[error("no usable answer after {attempts} attempts: {last}")]
    GaveUp {
        /// Attempts made.
        attempts: u32,
        /// What went wrong the last time.
        last: String,
    },
    /// The request budget was spent before an answer came.
    #[error("the budget of {0} requests is spent (rerun to go on: answers so far are cached)")]
    Budget(u64),
    /// The total timeout passed before an answer came.
    #[error("the total timeout of {0} s passed")]
    TotalTimeout(f64),
    /// The request could not be written.
    #[error("cannot write the request: {0}")]
    Request(String),
}

/// An answer and how it was got.
#[derive(Debug, Clone)]
pub struct Completion {
    /// The answer.
    pub response: ChatResponse,
    /// Whether it came from the cache (no request was sent).
    pub cached: bool,
    /// Requests sent for it.
    pub attempts: u32,
}

/// What one attempt came to.
enum Attempt {
    Answer(ChatResponse),
    /// Worth another try, after the server's wait when it named one.
    Retry(String, Option<Duration>),
    Refused(u16, String),
}

/// A client of one server; share it between threads.
pub struct Client {
    opts: Options,
    url: String,
    agent: ureq::Agent,
    sent: AtomicU64,
    started: Instant,
}

impl Client {
    /// A client with `opts`.
    pub fn new(opts: Options) -> Client {
        let base = opts.endpoint.trim_end_matches('/');
        let url = if base.ends_with("/chat/completions") {
            base.to_string()
        } else {
            format!("{base}/chat/completions")
        };
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            // Endpoints are named in full; a proxy from the environment would turn loopback
            // servers into remote ones.
            .proxy(None)
            .timeout_global(Some(opts.timeout))
            .build()
            .new_agent();
        Client {
            opts,
            url,
            agent,
            sent: AtomicU64::new(0),
            started: Instant::now(),
        }
    }

    /// The chat-completions URL requests go to.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// HTTP requests sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// The answer to `req`: from the cache when it is there, else from the server, retried
    /// until `accept` takes it (an answer it refuses, with its reason, is retried like a
    /// malformed one and never cached).
    pub fn complete(
        &self,
        req: &ChatRequest,
        accept: &dyn Fn(&ChatResponse) -> Result<(), String>,
    ) -> Result<Completion, ApiError> {
        let body = serde_json::to_vec(req).map_err(|e| ApiError::Request(e.to_string()))?;
        let key = Cache::key(&self.url, &body);
        if let Some(hit) = self.opts.cache.as_ref().and_then(|c| c.get(&key))
            && accept(&hit).is_ok()
        {
            return Ok(Completion {
                response: hit,
                cached: true,
                attempts: 0,
            });
        }
        let deadline = self.opts.total_timeout.map(|t| self.started + t);
        let mut jitter = Rng::new(u64::from_str_radix(&key[..16], 16).unwrap_or(0));
        let mut last = String::new();
        let attempts = self.opts.retries.saturating_add(1);
        for attempt in 1..=attempts {
            self.take_from_budget()?;
            let wait = match self.attempt(&body, deadline)? {
                Attempt::Answer(response) => match accept(&response) {
                    Ok(()) => {
                        if let Some(c) = &self.opts.cache {
                            // A cache that cannot be written costs a rerun, not this answer.
                            let _ = c.put(&key, &response);
                        }
                        return Ok(Completion {
                            response,
                            cached: false,
                            attempts: attempt,
                        });
                    }
                    Err(reason) => {
                        last = reason;
                        None
                    }
                },
                Attempt::Retry(reason, after) => {
                    last = reason;
                    after
                }
                Attempt::Refused(status, message) => {
                    return Err(ApiError::Refused { status, message });
                }
            };
            if attempt == attempts {
                break;
            }
            let wait = wait.unwrap_or_else(|| self.backoff(attempt, &mut jitter));
            if wait > MAX_RETRY_AFTER {
                last = format!("{last} (the server asked to wait {} s)", wait.as_secs());
                break;
            }
            if let Some(d) = deadline
                && Instant::now() + wait >= d
            {
                return Err(self.total_timeout());
            }
            std::thread::sleep(wait);
        }
        Err(ApiError::GaveUp {
            attempts,
            last: if last.is_empty() {
                "no answer".into()
            } else {
                last
            },
        })
    }

    fn total_timeout(&self) -> ApiError {
        ApiError::TotalTimeout(self.opts.total_timeout.unwrap_or_default().as_secs_f64())
    }

    fn take_from_budget(&self) -> Result<(), ApiError> {
        let n = self.sent.fetch_add(1, Ordering::Relaxed);
        match self.opts.budget {
            Some(b) if n >= b => {
                self.sent.fetch_sub(1, Ordering::Relaxed);
                Err(ApiError::Budget(b))
            }
            _ => Ok(()),
        }
    }

    /// The wait before retry `attempt` (1-based): the backoff doubled `attempt - 1` times, capped,
    /// then drawn between half and all of it, so that clients that failed together do not all
    /// come back together.
    fn backoff(&self, attempt: u32, jitter: &mut Rng) -> Duration {
        let full = self
            .opts
            .backoff
            .saturating_mul(1u32 << (attempt - 1).min(20))
            .min(self.opts.max_backoff);
        full.mul_f64(jitter.range(0.5, 1.0))
    }

    /// One request.
    fn attempt(&self, body: &[u8], deadline: Option<Instant>) -> Result<Attempt, ApiError> {
        let mut timeout = self.opts.timeout;
        if let Some(d) = deadline {
            let left = d.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(self.total_timeout());
            }
            timeout = timeout.min(left);
        }
        let mut req = self
            .agent
            .post(&self.url)
            .header("Content-Type", "application/json")
            .header("Accept", "application/json");
        if let Some(k) = &self.opts.key {
            req = req.header("Authorization", format!("Bearer {k}"));
        }
        let sent = req
            .config()
            .timeout_global(Some(timeout))
            .build()
            .send(body);
        let mut resp = match sent {
            Ok(r) => r,
            Err(ureq::Error::Timeout(_)) => {
                return Ok(Attempt::Retry(
                    format!("no answer within {:.0} s", timeout.as_secs_f64()),
                    None,
                ));
            }
            Err(e) => {
                return Ok(Attempt::Retry(
                    format!("cannot reach the server: {e}"),
                    None,
                ));
            }
        };
        let status = resp.status().as_u16();
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s >= 0.0)
            .map(Duration::from_secs_f64);
        let text = match resp
            .body_mut()
            .with_config()
            .limit(MAX_ANSWER_BYTES)
            .read_to_string()
        {
            Ok(t) => t,
            Err(ureq::Error::Timeout(_)) => {
                return Ok(Attempt::Retry("the answer stalled".into(), None));
            }
            Err(e) => return Ok(Attempt::Retry(format!("the answer was cut off: {e}"), None)),
        };
        let reason = || match serde_json::from_str::<ErrorResponse>(&text) {
            Ok(e) => e.error.message,
            Err(_) => excerpt(&text),
        };
        Ok(match status {
            200..=299 => match serde_json::from_str::<ChatResponse>(&text) {
                Ok(a) => Attempt::Answer(a),
                Err(e) => Attempt::Retry(format!("the answer is not a chat completion: {e}"), None),
            },
            408 | 429 | 500..=599 => {
                Attempt::Retry(format!("HTTP {status}: {}", reason()), retry_after)
            }
            _ => Attempt::Refused(status, reason()),
        })
    }
}

/// The start of a body for an error message, on one line.
fn excerpt(text: &str) -> String {
    let one: String = text.split_whitespace().collect::<Vec<_>>().join(" ");
    if one.chars().count() > 200 {
        format!("{}…", one.chars().take(200).collect::<String>())
    } else if one.is_empty() {
        "(empty body)".into()
    } else {
        one
    }
}

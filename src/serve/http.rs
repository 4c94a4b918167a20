//! The connections: a small HTTP/1.1 server of vti's own, one request per connection.
//!
//! It is written here rather than taken from a crate so that every limit holds before memory is
//! spent: the head is read up to 16 KiB, a body only with a `Content-Length` within
//! `--max-request-bytes` (else 413 before a byte of it is read), every read within a timeout and
//! the whole request within a deadline. Answers close the connection (`Connection: close`);
//! after an error the rest of what the client sends is read and dropped for a moment, so that
//! the client reads the error instead of a reset connection.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::Shared;
use super::queue::{Job, Refusal};
use super::request;
use crate::openai::{
    AnswerMessage, ChatResponse, Choice, ErrorBody, ErrorResponse, ModelCard, ModelList, Usage,
};

/// The longest request head (request line and headers).
const MAX_HEAD: usize = 16 << 10;
/// The longest wait for one read of a request.
const READ_TIMEOUT: Duration = Duration::from_secs(15);
/// The longest a client may take to send a whole request.
const REQUEST_DEADLINE: Duration = Duration::from_secs(120);
/// How long, and how much, is read and dropped after an error answer.
const LINGER: Duration = Duration::from_secs(5);
const LINGER_BYTES: usize = 256 << 20;

/// Completions answered so far, for their ids.
static COMPLETIONS: AtomicU64 = AtomicU64::new(0);

/// A request's line and headers.
struct Head {
    method: String,
    /// The target without its query.
    path: String,
    headers: Vec<(String, String)>,
}

impl Head {
    /// The value of header `name` (case-insensitive), the first when repeated.
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }
}

/// An answer to send.
struct Reply {
    status: u16,
    content_type: &'static str,
    body: Vec<u8>,
    headers: Vec<(&'static str, String)>,
}

impl Reply {
    fn json(status: u16, value: &impl serde::Serialize) -> Reply {
        Reply {
            status,
            content_type: "application/json",
            body: serde_json::to_vec(value).unwrap_or_default(),
            headers: Vec::new(),
        }
    }

    fn refusal(r: &Refusal) -> Reply {
        let kind = match r.status {
            401 => "authentication_error",
            404 if r.code == Some("model_not_found") => "invalid_request_error",
            404 => "not_found_error",
            s if s >= 500 => "server_error",
            _ => "invalid_request_error",
        };
        let mut reply = Reply::json(
            r.status,
            &ErrorResponse {
                error: ErrorBody {
                    message: r.message.clone(),
                    kind: kind.into(),
                    code: r.code.map(String::from),
                },
            },
        );
        if r.status == 401 {
            reply
                .headers
                .push(("WWW-Authenticate", "Bearer".to_string()));
        }
        reply
    }
}

fn refuse(status: u16, message: impl Into<String>) -> Refusal {
    Refusal {
        status,
        message: message.into(),
        code: None,
    }
}

/// Answers one connection's request and closes it; says one log line (method, path, status,
/// milliseconds).
pub(super) fn handle(mut stream: TcpStream, shared: &Shared) {
    let start = Instant::now();
    let _ = stream.set_read_timeout(Some(READ_TIMEOUT));
    let _ = stream.set_write_timeout(Some(READ_TIMEOUT));
    let (head, reply, body_read) = match serve(&mut stream, shared, start) {
        Ok((head, reply)) => (Some(head), reply, true),
        Err(failed) => {
            let (head, refusal, body_read) = *failed;
            (head, Reply::refusal(&refusal), body_read)
        }
    };
    let status = reply.status;
    // A HEAD answer has the GET answer's headers and no body.
    let with_body = head.as_ref().is_none_or(|h| h.method != "HEAD");
    let sent = send(&mut stream, &reply, with_body);
    if status >= 400 || !body_read {
        linger(&mut stream);
    }
    let what = match &head {
        Some(h) => format!("{} {}", h.method, printable(&h.path)),
        None => "(unreadable request)".to_string(),
    };
    let lost = if sent.is_err() {
        " (the client left)"
    } else {
        ""
    };
    (shared.log)(&format!(
        "vti serve: {what} {status} {} ms{lost}",
        start.elapsed().as_millis()
    ));
}

/// A 503 for a connection that no HTTP thread can take now.
pub(super) fn busy(mut stream: TcpStream, shared: &Shared) {
    let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
    let r = refuse(503, "the server is busy; try again");
    let mut reply = Reply::refusal(&r);
    reply.headers.push(("Retry-After", "1".to_string()));
    let _ = send(&mut stream, &reply, true);
    let _ = stream.shutdown(Shutdown::Both);
    (shared.log)("vti serve: (connection refused: busy) 503");
}

/// What went wrong, the head when it was read, and whether the body was read whole.
type Failed = Box<(Option<Head>, Refusal, bool)>;

/// Reads, routes and answers the request on `stream`.
fn serve(stream: &mut TcpStream, shared: &Shared, start: Instant) -> Result<(Head, Reply), Failed> {
    let (head, rest) = read_head(stream, start).map_err(|r| Box::new((None, r, false)))?;
    let fail = |head: Head, r: Refusal| Err(Box::new((Some(head), r, false)));
    let allowed = match head.path.as_str() {
        "/health" => "GET, HEAD",
        "/v1/models" => "GET, HEAD",
        "/v1/chat/completions" => "POST",
        _ => return fail(head, refuse(404, "no such path")),
    };
    if !allowed.split(", ").any(|m| m == head.method) {
        return fail(head, refuse(405, format!("use {allowed} here")));
    }
    if head.path == "/health" {
        let body = serde_json::json!({"status": "ready", "model": shared.config.served_name});
        return Ok((head, Reply::json(200, &body)));
    }
    if let Err(r) = authorize(&head, shared) {
        return fail(head, r);
    }
    if head.path == "/v1/models" {
        let list = ModelList {
            object: "list".into(),
            data: vec![ModelCard {
                id: shared.config.served_name.clone(),
                object: "model".into(),
                created: shared.started,
                owned_by: "vti".into(),
            }],
        };
        return Ok((head, Reply::json(200, &list)));
    }
    let body = match read_body(stream, &head, rest, shared, start) {
        Ok(b) => b,
        Err(r) => return fail(head, r),
    };
    match chat(&body, shared) {
        Ok(reply) => Ok((head, reply)),
        Err(r) => Err(Box::new((Some(head), r, true))),
    }
}

/// The request's head, and the bytes read past it (the body's start).
fn read_head(stream: &mut TcpStream, start: Instant) -> Result<(Head, Vec<u8>), Refusal> {
    let mut buf = Vec::with_capacity(2048);
    let mut chunk = [0u8; 4096];
    let end = loop {
        if let Some(i) = find(&buf, b"\r\n\r\n") {
            break i;
        }
        if buf.len() > MAX_HEAD {
            return Err(refuse(431, "the request's headers are too long"));
        }
        if start.elapsed() > REQUEST_DEADLINE {
            return Err(refuse(408, "the request took too long to arrive"));
        }
        match stream.read(&mut chunk) {
            Ok(0) => return Err(refuse(400, "the connection closed before a request")),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return Err(refuse(408, "the request took too long to arrive")),
        }
    };
    let rest = buf[end + 4..].to_vec();
    let text = std::str::from_utf8(&buf[..end])
        .map_err(|_| refuse(400, "the request's head is not UTF-8"))?;
    let mut lines = text.split("\r\n");
    let line = lines.next().unwrap_or_default();
    let mut words = line.split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (words.next(), words.next(), words.next(), words.next())
    else {
        return Err(refuse(400, "malformed request line"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(refuse(505, "only HTTP/1.x is spoken here"));
    }
    let mut headers = Vec::new();
    for l in lines {
        let (name, value) = l
            .split_once(':')
            .ok_or_else(|| refuse(400, "malformed header line"))?;
        headers.push((name.trim().to_string(), value.trim().to_string()));
    }
    let path = target.split('?').next().unwrap_or_default().to_string();
    Ok((
        Head {
            method: method.to_string(),
            path,
            headers,
        },
        rest,
    ))
}

/// Where `needle` starts in `hay`.
fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Refuses a request without the server's bearer token (compared in constant time).
fn authorize(head: &Head, shared: &Shared) -> Result<(), Refusal> {
    let Some(key) = &shared.config.api_key else {
        return Ok(());
    };
    let given = head
        .header("Authorization")
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim);
    let ok = given.is_some_and(|g| same(g.as_bytes(), key.as_bytes()));
    if ok {
        return Ok(());
    }
    Err(Refusal {
        status: 401,
        message: if given.is_some() {
            "the API key is wrong".into()
        } else {
            "an API key is needed (Authorization: Bearer KEY)".into()
        },
        code: Some("invalid_api_key"),
    })
}

/// Whether `a` and `b` are equal, in a time that does not depend on where they differ.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// The body, within the size limit.
fn read_body(
    stream: &mut TcpStream,
    head: &Head,
    mut body: Vec<u8>,
    shared: &Shared,
    start: Instant,
) -> Result<Vec<u8>, Refusal> {
    if head.header("Transfer-Encoding").is_some() {
        return Err(refuse(
            411,
            "chunked bodies are not accepted; send Content-Length",
        ));
    }
    let len: usize = head
        .header("Content-Length")
        .ok_or_else(|| refuse(411, "the request has no Content-Length"))?
        .parse()
        .map_err(|_| refuse(400, "Content-Length is not a number"))?;
    let max = shared.config.limits.request_bytes;
    if len > max {
        return Err(refuse(
            413,
            format!("the body has {len} bytes; at most {max} are accepted"),
        ));
    }
    if body.len() > len {
        return Err(refuse(400, "more bytes than Content-Length says"));
    }
    if head
        .header("Expect")
        .is_some_and(|e| e.eq_ignore_ascii_case("100-continue"))
    {
        stream
            .write_all(b"HTTP/1.1 100 Continue\r\n\r\n")
            .map_err(|_| refuse(400, "the client left"))?;
    }
    body.reserve(len - body.len());
    let mut chunk = vec![0u8; 64 << 10];
    while body.len() < len {
        if start.elapsed() > REQUEST_DEADLINE {
            return Err(refuse(408, "the request took too long to arrive"));
        }
        let want = (len - body.len()).min(chunk.len());
        match stream.read(&mut chunk[..want]) {
            Ok(0) => return Err(refuse(400, "the body is shorter than Content-Length says")),
            Ok(n) => body.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return Err(refuse(408, "the request took too long to arrive")),
        }
    }
    Ok(body)
}

/// A chat completion for `body`: checked and prepared here, answered by the model's thread
/// (each of `n` choices a request of its own, choice i sampled with the seed plus i, so that
/// they are batched together and each is what it would be alone).
fn chat(body: &[u8], shared: &Shared) -> Result<Reply, Refusal> {
    let parsed = request::parse(body, shared)?;
    let mut waiting = Vec::with_capacity(parsed.choices);
    for i in 0..parsed.choices {
        let (tx, rx) = mpsc::channel();
        let mut sampling = parsed.sampling;
        sampling.seed = sampling.seed.wrapping_add(i as u64);
        let queued = shared.queue.push(Job {
            prepared: parsed.prepared.clone(),
            sampling,
            reply: tx,
        });
        if !queued {
            return Err(refuse(503, "the server is shutting down"));
        }
        waiting.push(rx);
    }
    let mut answers = Vec::with_capacity(waiting.len());
    for rx in waiting {
        answers.push(
            rx.recv()
                .map_err(|_| refuse(500, "the model failed on this request"))??,
        );
    }
    let n = COMPLETIONS.fetch_add(1, Ordering::Relaxed);
    let created = super::unix_now();
    let p = answers.first().map_or(0, |a| a.prompt_tokens as u64);
    let c: u64 = answers.iter().map(|a| a.completion_tokens as u64).sum();
    let finish = |a: &super::queue::Answer| if a.hit_limit { "length" } else { "stop" };
    let response = ChatResponse {
        id: format!("chatcmpl-vti-{created:x}-{n}"),
        object: "chat.completion".into(),
        created,
        model: shared.config.served_name.clone(),
        choices: answers
            .iter()
            .enumerate()
            .map(|(i, a)| Choice {
                index: i,
                message: AnswerMessage {
                    role: "assistant".into(),
                    content: Some(a.text.clone()),
                },
                finish_reason: Some(finish(a).into()),
            })
            .collect(),
        usage: Some(Usage {
            prompt_tokens: p,
            completion_tokens: c,
            total_tokens: p + c,
        }),
    };
    Ok(match parsed.stream {
        None => Reply::json(200, &response),
        Some(s) => events(&response, s),
    })
}

/// `response` as the server-sent events of a streamed answer: for each choice a chunk with the
/// role, one with its text and one with why it ended, then the usage when asked for, then
/// `[DONE]`. The answer is decoded whole first, so the events come together.
fn events(response: &ChatResponse, s: request::Streaming) -> Reply {
    let chunk = |choices: serde_json::Value| {
        serde_json::json!({
            "id": response.id, "object": "chat.completion.chunk", "created": response.created,
            "model": response.model, "choices": choices,
        })
    };
    let mut events = Vec::new();
    for c in &response.choices {
        let i = c.index;
        let text = c.message.content.clone().unwrap_or_default();
        events.push(chunk(serde_json::json!([
            {"index": i, "delta": {"role": "assistant", "content": ""}, "finish_reason": null}
        ])));
        events.push(chunk(serde_json::json!([
            {"index": i, "delta": {"content": text}, "finish_reason": null}
        ])));
        events.push(chunk(serde_json::json!([
            {"index": i, "delta": {}, "finish_reason": c.finish_reason}
        ])));
    }
    if s.include_usage {
        let mut last = chunk(serde_json::json!([]));
        last["usage"] = serde_json::json!(response.usage);
        events.push(last);
    }
    let mut body = String::new();
    for e in events {
        body.push_str(&format!("data: {e}\n\n"));
    }
    body.push_str("data: [DONE]\n\n");
    Reply {
        status: 200,
        content_type: "text/event-stream",
        body: body.into_bytes(),
        headers: vec![("Cache-Control", "no-cache".to_string())],
    }
}

/// Writes `reply` (its body only `with_body`) with `Connection: close`.
fn send(stream: &mut TcpStream, reply: &Reply, with_body: bool) -> std::io::Result<()> {
    let mut head = format!(
        "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\n",
        reply.status,
        reason(reply.status),
        reply.content_type,
        reply.body.len()
    );
    for (name, value) in &reply.headers {
        head.push_str(&format!("{name}: {value}\r\n"));
    }
    head.push_str("\r\n");
    stream.write_all(head.as_bytes())?;
    if with_body {
        stream.write_all(&reply.body)?;
    }
    stream.flush()
}

/// Ends the sending side, then reads and drops what the client still sends for a moment: a
/// socket closed with unread data resets the connection, and the client would lose the answer.
fn linger(stream: &mut TcpStream) {
    let _ = stream.shutdown(Shutdown::Write);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(500)));
    let start = Instant::now();
    let mut chunk = [0u8; 64 << 10];
    let mut dropped = 0;
    while start.elapsed() < LINGER && dropped < LINGER_BYTES {
        match stream.read(&mut chunk) {
            Ok(0) | Err(_) => break,
            Ok(n) => dropped += n,
        }
    }
}

/// The reason phrase of `status`.
fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        401 => "Unauthorized",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        411 => "Length Required",
        413 => "Content Too Large",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        505 => "HTTP Version Not Supported",
        _ => "",
    }
}

/// `s` safe for a log line: printable ASCII, at most 100 characters.
fn printable(s: &str) -> String {
    s.chars()
        .take(100)
        .map(|c| if c.is_ascii_graphic() { c } else { '?' })
        .collect()
}

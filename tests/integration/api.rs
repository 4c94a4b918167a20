//! `--speaker api` and `vti filter` against a scripted OpenAI-compatible server on loopback
//! that misbehaves on purpose: 429 with Retry-After, 500, a stalled connection, a cut-off body,
//! malformed JSON, an empty choice list, a refusal. Every record must end described or
//! reported with its reason, none lost or duplicated; a rerun finishes the rest from the cache;
//! the key appears nowhere but in the Authorization header.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;

use crate::common::{rendered_tour, vti, vti_with_env};

const KEY: &str = "sk-test-5f1e0c9a-never-written";

/// What the server does with one request.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Act {
    Answer,
    TooMany,
    Error500,
    Stall,
    CutOff,
    Malformed,
    NoChoices,
    Refuse,
}

/// A scripted server: each request names its record with a `(rN)` marker (the tests put it in
/// the events' text); the record's script says what each of its requests gets, then answers.
struct FakeServer {
    port: u16,
    state: Arc<State>,
}

struct State {
    scripts: Mutex<HashMap<String, Vec<Act>>>,
    seen: Mutex<HashMap<String, usize>>,
    healthy: AtomicBool,
    in_flight: AtomicUsize,
    most_in_flight: AtomicUsize,
    delay: Duration,
    answer: Box<dyn Fn(&str) -> String + Send + Sync>,
    bodies: Mutex<Vec<String>>,
}

impl FakeServer {
    fn start(
        scripts: &[(&str, &[Act])],
        delay: Duration,
        answer: impl Fn(&str) -> String + Send + Sync + 'static,
    ) -> FakeServer {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let state = Arc::new(State {
            scripts: Mutex::new(
                scripts
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.to_vec()))
                    .collect(),
            ),
            seen: Mutex::new(HashMap::new()),
            healthy: AtomicBool::new(false),
            in_flight: AtomicUsize::new(0),
            most_in_flight: AtomicUsize::new(0),
            delay,
            answer: Box::new(answer),
            bodies: Mutex::new(Vec::new()),
        });
        let s = state.clone();
        std::thread::spawn(move || {
            for conn in listener.incoming().flatten() {
                let s = s.clone();
                std::thread::spawn(move || serve(conn, &s));
            }
        });
        FakeServer { port, state }
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}/v1", self.port)
    }

    fn requests_for(&self, marker: &str) -> usize {
        *self.state.seen.lock().unwrap().get(marker).unwrap_or(&0)
    }
}

/// The first `(rN)` in `body`.
fn marker(body: &str) -> String {
    body.match_indices("(r")
        .find_map(|(a, _)| {
            let digits: String = body[a + 2..]
                .chars()
                .take_while(char::is_ascii_digit)
                .collect();
            let end = a + 2 + digits.len();
            (!digits.is_empty() && body[end..].starts_with(')')).then(|| body[a..=end].to_string())
        })
        .unwrap_or_default()
}

fn serve(mut conn: TcpStream, s: &State) {
    let mut reader = BufReader::new(conn.try_clone().unwrap());
    let mut length = 0;
    let mut auth = String::new();
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            return;
        }
        let l = line.trim_end().to_ascii_lowercase();
        if l.is_empty() {
            break;
        }
        if let Some(v) = l.strip_prefix("content-length:") {
            length = v.trim().parse().unwrap_or(0);
        }
        if l.starts_with("authorization:") {
            auth = line.trim_end()["authorization:".len()..].trim().to_string();
        }
    }
    let mut body = vec![0; length];
    if reader.read_exact(&mut body).is_err() {
        return;
    }
    let body = String::from_utf8_lossy(&body).into_owned();
    s.bodies.lock().unwrap().push(body.clone());
    let marker = marker(&body);
    let n = {
        let mut seen = s.seen.lock().unwrap();
        let n = seen.entry(marker.clone()).or_insert(0);
        *n += 1;
        *n
    };
    let now = s.in_flight.fetch_add(1, Ordering::SeqCst) + 1;
    s.most_in_flight.fetch_max(now, Ordering::SeqCst);
    std::thread::sleep(s.delay);
    let act = if auth != format!("Bearer {KEY}") {
        None
    } else if s.healthy.load(Ordering::SeqCst) {
        Some(Act::Answer)
    } else {
        let scripts = s.scripts.lock().unwrap();
        let script = scripts.get(&marker).map(Vec::as_slice).unwrap_or(&[]);
        Some(match script.last() {
            // A script ending in a fault repeats it for ever.
            Some(&last) if n > script.len() && last != Act::Answer => last,
            _ => script.get(n - 1).copied().unwrap_or(Act::Answer),
        })
    };
    let reply = |status: &str, extra: &str, body: &str| {
        format!(
            "HTTP/1.1 {status}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n{extra}Connection: close\r\n\r\n{body}",
            body.len()
        )
    };
    let ok = |text: &str| {
        serde_json::json!({
            "id": "c1", "object": "chat.completion", "created": 1, "model": "fake-1",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 100, "completion_tokens": 7, "total_tokens": 107}
        })
        .to_string()
    };
    let out = match act {
        None => reply(
            "401 Unauthorized",
            "",
            r#"{"error":{"message":"bad key","type":"auth"}}"#,
        ),
        Some(Act::Answer) => reply("200 OK", "", &ok(&(s.answer)(&marker))),
        Some(Act::TooMany) => reply(
            "429 Too Many Requests",
            "Retry-After: 1\r\n",
            r#"{"error":{"message":"slow down","type":"rate_limit"}}"#,
        ),
        Some(Act::Error500) => reply(
            "500 Internal Server Error",
            "",
            r#"{"error":{"message":"the model fell over","type":"server_error"}}"#,
        ),
        Some(Act::Stall) => {
            // The client gives up on it: it no longer counts as in flight.
            s.in_flight.fetch_sub(1, Ordering::SeqCst);
            std::thread::sleep(Duration::from_secs(4));
            return;
        }
        Some(Act::CutOff) => {
            let full = reply("200 OK", "", &ok("never whole"));
            full[..full.len() - 40].to_string()
        }
        Some(Act::Malformed) => reply("200 OK", "", r#"{"choices": [{"message": {"content": "#),
        Some(Act::NoChoices) => reply("200 OK", "", r#"{"id":"c2","choices":[]}"#),
        Some(Act::Refuse) => reply(
            "400 Bad Request",
            "",
            r#"{"error":{"message":"this model does not take images","type":"invalid_request_error"}}"#,
        ),
    };
    let _ = conn.write_all(out.as_bytes());
    let _ = conn.flush();
    s.in_flight.fetch_sub(1, Ordering::SeqCst);
}

/// A rendered synthetic tour's record copied `n` times, copy k with id `tour-k` and `(rk)` in
/// its first event's text, so that each copy asks its own request.
fn records(dir: &Path, n: usize) -> String {
    let rendered = rendered_tour(dir, "1,1,2,2,1,1,3,1");
    let base: Value = serde_json::from_str(rendered.lines().next().unwrap()).unwrap();
    (1..=n)
        .map(|k| {
            let mut r = base.clone();
            r["id"] = format!("tour-{k}").into();
            let t = r["events"][0]["text"].as_str().unwrap().to_string();
            r["events"][0]["text"] = format!("{t} (r{k})").into();
            r.to_string() + "\n"
        })
        .collect()
}

fn describe(dir: &Path, server: &FakeServer, input: &str, extra: &[&str]) -> crate::common::Run {
    let url = server.url();
    let mut args = vec![
        "--workdir",
        "w",
        "describe",
        "--speaker",
        "api",
        "--endpoint",
        &url,
        "--api-model",
        "fake",
        "--api-key-env",
        "FAKE_KEY",
        "--format",
        "jsonl",
        "--retries",
        "3",
        "--request-timeout",
        "1",
    ];
    // The defaults the tests use, unless a test gives its own.
    if !extra.contains(&"--backoff") {
        args.extend(["--backoff", "0.05"]);
    }
    if !extra.contains(&"--no-api-cache") {
        args.extend(["--api-cache", "cache"]);
    }
    args.extend_from_slice(extra);
    vti_with_env(&args, input.as_bytes(), dir, &[("FAKE_KEY", KEY)])
}

/// Every file under `dir`, read.
fn all_files(dir: &Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out
}

#[test]
fn faults_end_in_an_answer_or_a_reason_and_a_rerun_finishes_from_the_cache() {
    use Act::*;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = records(d, 9);
    let server = FakeServer::start(
        &[
            ("(r1)", &[TooMany, Answer]),
            ("(r2)", &[Error500, Error500, Answer]),
            ("(r3)", &[Stall, Answer]),
            ("(r4)", &[CutOff, Answer]),
            ("(r5)", &[Malformed, Answer]),
            ("(r6)", &[NoChoices, Answer]),
            ("(r7)", &[Error500]),
            ("(r8)", &[Refuse]),
            ("(r9)", &[NoChoices]),
        ],
        Duration::from_millis(50),
        |m| format!("Walk ahead and stop {m}."),
    );
    let run = describe(d, &server, &input, &["--concurrency", "3"]);
    assert!(!run.out.status.success(), "three records must fail");
    let err = run.stderr();
    let recs = run.records();
    let ids: Vec<&str> = recs.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(
        ids,
        ["tour-1", "tour-2", "tour-3", "tour-4", "tour-5", "tour-6"],
        "{err}"
    );
    for (k, r) in recs.iter().enumerate() {
        assert_eq!(
            r["instruction"],
            format!("Walk ahead and stop (r{}).", k + 1)
        );
        assert_eq!(r["speaker"]["kind"], "api");
        assert_eq!(r["speaker"]["version"], "fake");
        assert_eq!(r["speaker"]["served_model"], "fake-1");
        assert_eq!(r["speaker"]["usage"]["total_tokens"], 107);
        assert!(
            r["speaker"]["endpoint"]
                .as_str()
                .unwrap()
                .ends_with("/v1/chat/completions")
        );
    }
    let line = |id: &str| {
        err.lines()
            .find(|l| l.contains(&format!("record {id}:")))
            .unwrap_or_else(|| panic!("no line for {id} in:\n{err}"))
            .to_string()
    };
    assert!(
        line("tour-7").contains("HTTP 500: the model fell over"),
        "{err}"
    );
    assert!(line("tour-7").contains("after 4 attempts"), "{err}");
    assert!(
        line("tour-8").contains("HTTP 400: this model does not take images"),
        "{err}"
    );
    assert!(line("tour-9").contains("no choices"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // Retried only as often as the script asked; the refusal was not retried.
    for (m, n) in [
        ("(r1)", 2),
        ("(r2)", 3),
        ("(r3)", 2),
        ("(r6)", 2),
        ("(r7)", 4),
        ("(r8)", 1),
    ] {
        assert_eq!(server.requests_for(m), n, "{m}");
    }
    // At most --concurrency requests at once.
    assert!(server.state.most_in_flight.load(Ordering::SeqCst) <= 3);
    assert!(
        err.contains("6 described (0 from the cache), 3 failed"),
        "{err}"
    );

    // The rerun asks only for what failed; the rest comes from the cache, unchanged.
    server.state.healthy.store(true, Ordering::SeqCst);
    let again = describe(d, &server, &input, &["--concurrency", "3"]).ok();
    let recs2 = again.records();
    assert_eq!(recs2.len(), 9);
    assert_eq!(
        &recs2[..6],
        &recs[..],
        "cached answers give the same records"
    );
    for (m, n) in [
        ("(r1)", 2),
        ("(r6)", 2),
        ("(r7)", 5),
        ("(r8)", 2),
        ("(r9)", 5),
    ] {
        assert_eq!(server.requests_for(m), n, "{m}");
    }
    assert!(
        again
            .stderr()
            .contains("9 described (6 from the cache), 0 failed, 3 requests sent"),
        "{}",
        again.stderr()
    );

    // The key is in no output, no message, no cached file; the cache holds answers only.
    let cached = all_files(&d.join("cache"));
    assert_eq!(cached.len(), 9);
    for text in [run.stdout(), err.clone(), again.stdout(), again.stderr()] {
        assert!(!text.contains(KEY) && !text.contains("5f1e0c9a"));
    }
    for (p, bytes) in &cached {
        let text = String::from_utf8_lossy(bytes);
        assert!(!text.contains("5f1e0c9a"), "{}", p.display());
        assert!(
            !text.contains("base64"),
            "{} holds the request",
            p.display()
        );
    }
    // Sent as the instruction model is shown the record: the prompt, then the frames with the
    // actions between them, as PNG data URLs; no vti extension unless asked.
    let body: Value = serde_json::from_str(&server.state.bodies.lock().unwrap()[0]).unwrap();
    let parts = body["messages"][0]["content"].as_array().unwrap();
    assert_eq!(parts[0]["type"], "text");
    assert_eq!(parts[1]["type"], "image_url");
    assert!(
        parts[1]["image_url"]["url"]
            .as_str()
            .unwrap()
            .starts_with("data:image/png;base64,")
    );
    assert!(
        parts[2]["text"]
            .as_str()
            .unwrap()
            .starts_with("[Action 1: ")
    );
    assert!(body.get("vti").is_none());
    assert_eq!(body["seed"], 0);
    assert_eq!(body["temperature"], 0.0);
}

#[test]
fn budgets_timeouts_and_missing_keys_are_clear() {
    use Act::*;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = records(d, 3);
    let server = FakeServer::start(
        &[
            ("(r1)", &[Error500]),
            ("(r2)", &[Error500]),
            ("(r3)", &[Error500]),
        ],
        Duration::ZERO,
        |m| m.to_string(),
    );
    // Two requests in all: the first record spends them, the others are told why.
    let run = describe(
        d,
        &server,
        &input,
        &["--request-budget", "2", "--concurrency", "1"],
    );
    let err = run.stderr();
    assert!(run.records().is_empty());
    assert_eq!(
        server.state.seen.lock().unwrap().values().sum::<usize>(),
        2,
        "{err}"
    );
    assert!(
        err.contains("record tour-3:") && err.contains("budget of 2 requests is spent"),
        "{err}"
    );

    // A total timeout shorter than the retries' waits.
    let slow = describe(
        d,
        &server,
        &input,
        &["--total-timeout", "0.5", "--backoff", "2", "--no-api-cache"],
    );
    let err = slow.stderr();
    assert_eq!(
        err.matches("the total timeout of 0.5 s passed").count(),
        3,
        "{err}"
    );

    // A named key variable that is unset is an error before anything is sent; no key is 401.
    let before = server.state.seen.lock().unwrap().values().sum::<usize>();
    let url = server.url();
    vti(
        &[
            "describe",
            "--speaker",
            "api",
            "--endpoint",
            &url,
            "--api-model",
            "m",
            "--api-key-env",
            "VTI_SURELY_UNSET_KEY",
        ],
        input.as_bytes(),
        d,
    )
    .fails();
    assert_eq!(
        server.state.seen.lock().unwrap().values().sum::<usize>(),
        before
    );
    let unauth = vti(
        &[
            "--workdir",
            "w",
            "describe",
            "--speaker",
            "api",
            "--endpoint",
            &url,
            "--api-model",
            "m",
            "--no-api-cache",
        ],
        input.as_bytes(),
        d,
    );
    assert!(
        unauth.stderr().contains("HTTP 401: bad key"),
        "{}",
        unauth.stderr()
    );
    vti(
        &["describe", "--speaker", "api", "--api-model", "m"],
        input.as_bytes(),
        d,
    )
    .fails();
    vti(
        &[
            "describe",
            "--speaker",
            "api",
            "--endpoint",
            "ftp://x",
            "--api-model",
            "m",
        ],
        input.as_bytes(),
        d,
    )
    .fails();
}

#[test]
fn the_judge_scores_keeps_drops_and_never_guesses() {
    use Act::*;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut input = String::new();
    for (k, text) in [
        "Walk ahead and turn left.",
        "Go.",
        "Turn right at the sofa.",
        "Stop.",
    ]
    .iter()
    .enumerate()
    {
        let r = serde_json::json!({
            "vti": 1, "id": format!("ep-{}", k + 1), "steps": [],
            "instruction": format!("{text} (r{})", k + 1),
            "events": [{"kind": "forward", "count": 4, "start_step": 0, "end_step": 3,
                        "forward_m": 1.0, "turn_deg": 0.0, "text": "go forward for 1m"}]
        });
        input.push_str(&(r.to_string() + "\n"));
    }
    let server = FakeServer::start(
        &[("(r3)", &[Malformed, Answer]), ("(r4)", &[Answer])],
        Duration::ZERO,
        |m| match m {
            "(r1)" => r#"{"score": 8, "reason": "Clear and concrete."}"#.into(),
            "(r2)" => "```json\n{\"score\": 3, \"reason\": \"Too short.\"}\n```".into(),
            "(r3)" => "Score: 6".into(),
            _ => "I cannot rate this.".into(),
        },
    );
    let url = server.url();
    let base = [
        "filter",
        "--endpoint",
        &url,
        "--api-model",
        "judge",
        "--api-key-env",
        "FAKE_KEY",
        "--backoff",
        "0.05",
        "--retries",
        "2",
        "--api-cache",
        "jc",
    ];
    let run = vti_with_env(&base, input.as_bytes(), d, &[("FAKE_KEY", KEY)]).ok();
    let recs = run.records();
    let scores: Vec<&Value> = recs.iter().map(|r| &r["quality"]["score"]).collect();
    assert_eq!(
        scores,
        [
            &Value::from(8),
            &Value::from(3),
            &Value::from(6),
            &Value::Null
        ]
    );
    assert_eq!(recs[0]["quality"]["reason"], "Clear and concrete.");
    assert_eq!(recs[0]["quality"]["judge"]["model"], "judge");
    assert!(
        recs[3]["quality"]["error"]
            .as_str()
            .unwrap()
            .contains("no score")
    );
    // The unusable answer was asked again (three attempts in all), the malformed one once more.
    assert_eq!(server.requests_for("(r4)"), 3);
    assert_eq!(server.requests_for("(r3)"), 2);
    // The judge saw the route and the rubric.
    let body: Value = serde_json::from_str(&server.state.bodies.lock().unwrap()[0]).unwrap();
    assert_eq!(body["messages"][0]["role"], "system");
    assert!(
        body["messages"][1]["content"]
            .as_str()
            .unwrap()
            .contains("[Action 1: go forward for 1m]")
    );

    // With a threshold: kept on stdout, the rest in --rejected; answers come from the cache.
    let mut args = base.to_vec();
    args.extend(["--threshold", "6", "--rejected", "dropped.jsonl"]);
    let asked = server.state.seen.lock().unwrap().values().sum::<usize>();
    let kept = vti_with_env(&args, input.as_bytes(), d, &[("FAKE_KEY", KEY)]).ok();
    let ids = |rs: Vec<Value>| {
        rs.iter()
            .map(|r| r["id"].as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(ids(kept.records()), ["ep-1", "ep-3"]);
    let dropped: Vec<Value> = std::fs::read_to_string(d.join("dropped.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(ids(dropped), ["ep-2", "ep-4"]);
    // Only the unscored record is asked again.
    assert_eq!(
        server.state.seen.lock().unwrap().values().sum::<usize>(),
        asked + 3
    );
    assert!(
        kept.stderr().contains("2 written, 2 dropped"),
        "{}",
        kept.stderr()
    );
}

#[test]
fn a_batch_shares_one_request_limit_across_its_jobs_and_reruns_from_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tours = d.join("tours");
    std::fs::create_dir_all(&tours).unwrap();
    for (k, size) in ["160x120", "192x128", "128x160"].iter().enumerate() {
        let seed = (k + 1).to_string();
        vti(
            &[
                "synth",
                "--size",
                size,
                "--fps",
                "10",
                "--seed",
                &seed,
                "--actions",
                "1,1,2,2,1,1",
                &format!("t{k}.mp4"),
            ],
            b"",
            &tours,
        )
        .ok();
    }
    std::fs::write(tours.join("broken.mp4"), b"not a video").unwrap();
    // The first request of all gets a 500 and is retried.
    let server = FakeServer::start(
        &[("", &[Act::Error500, Act::Answer])],
        Duration::from_millis(150),
        |_| "Walk ahead, turn right and stop.".into(),
    );
    let url = server.url();
    let batch = |out: &str| {
        vti_with_env(
            &[
                "batch",
                "tours",
                "--out",
                out,
                "--jobs",
                "3",
                "--speaker",
                "api",
                "--endpoint",
                &url,
                "--api-model",
                "fake",
                "--api-key-env",
                "FAKE_KEY",
                "--concurrency",
                "1",
                "--backoff",
                "0.05",
                "--api-cache",
                "cache",
            ],
            b"",
            d,
            &[("FAKE_KEY", KEY)],
        )
    };
    let first = batch("one");
    let results = |out: &str| -> Vec<Value> {
        std::fs::read_to_string(d.join(out).join("results.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let one = results("one");
    let described: Vec<&Value> = one
        .iter()
        .filter(|r| r["instruction"].is_string())
        .collect();
    assert_eq!(described.len(), 3, "{}", first.stderr());
    for r in &described {
        assert_eq!(r["instruction"], "Walk ahead, turn right and stop.");
        assert_eq!(r["speaker"]["kind"], "api");
        assert_eq!(r["speaker"]["usage"]["total_tokens"], 107);
    }
    assert_eq!(one.len(), 3);
    let failures = std::fs::read_to_string(d.join("one/failures.jsonl")).unwrap();
    assert!(
        failures.contains("broken"),
        "the broken video is reported: {failures}"
    );
    assert_eq!(
        server.state.most_in_flight.load(Ordering::SeqCst),
        1,
        "--concurrency holds across the batch's jobs"
    );
    let sent = server.requests_for("");
    assert_eq!(sent, 4, "three answers and one retry");
    assert!(
        first.stderr().contains("3 described (0 from the cache)"),
        "{}",
        first.stderr()
    );
    // A fresh batch over the same videos asks nothing again.
    let again = batch("two");
    assert_eq!(server.requests_for(""), sent, "{}", again.stderr());
    let instructions = |rs: &[Value]| {
        let mut v: Vec<(String, Value)> = rs
            .iter()
            .map(|r| {
                (
                    r["id"].as_str().unwrap_or_default().to_string(),
                    r["instruction"].clone(),
                )
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    assert_eq!(instructions(&results("two")), instructions(&one));
    assert!(
        again.stderr().contains("3 described (3 from the cache)"),
        "{}",
        again.stderr()
    );
    for (path, bytes) in all_files(d) {
        assert!(
            !String::from_utf8_lossy(&bytes).contains(KEY),
            "the key is in {}",
            path.display()
        );
    }
    assert!(!first.stderr().contains(KEY) && !again.stderr().contains(KEY));
}

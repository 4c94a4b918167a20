//! `vti serve` with the tiny random checkpoint: `vti describe --speaker api` against it writes
//! exactly what `--speaker vlm` writes (with and without masks, alone and batched), bad requests
//! get 4xx JSON errors and never bring it down, and SIGTERM lets the request in flight finish.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;

use serde_json::{Value, json};

use crate::common::{rendered_tour, tiny_checkpoint, vti};

/// A rendered synthetic tour in `dir` (work directory `w`; `depth: false` renders it again
/// without the depth maps, as the server draws masks), and a checkpoint folder with VTMod.
fn setup(dir: &Path, depth: bool) -> (String, PathBuf) {
    let mut rendered = rendered_tour(dir, "1,1,1,1,2,2,2,1,1,1,3,1,1");
    if !depth {
        let mut r: Value = serde_json::from_str(rendered.trim()).unwrap();
        for k in r["keyframes"].as_array_mut().unwrap() {
            k.as_object_mut().unwrap().remove("depth");
        }
        rendered = vti(
            &["--workdir", "w", "render"],
            format!("{r}\n").as_bytes(),
            dir,
        )
        .ok()
        .stdout();
    }
    (rendered, tiny_checkpoint(dir))
}

/// A running `vti serve`, killed when dropped.
struct Server {
    child: Option<Child>,
    port: u16,
    log: mpsc::Receiver<String>,
}

impl Server {
    fn start(ckpt: &Path, extra: &[&str], env: &[(&str, &str)]) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_vti"));
        cmd.args([
            "serve",
            "--model",
            ckpt.to_str().unwrap(),
            "--bind",
            "127.0.0.1:0",
        ])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("vti serve starts");
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut server = Server {
            child: Some(child),
            port: 0,
            log: rx,
        };
        loop {
            let line = server.log.recv().expect("vti serve says where it listens");
            if let Some(rest) = line.strip_prefix("vti serve: listening on http://") {
                let addr = rest.trim_end_matches("/v1");
                server.port = addr.rsplit(':').next().unwrap().parse().unwrap();
                break;
            }
        }
        server
    }

    fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}/v1", self.port)
    }

    /// Sends raw `bytes` and returns the status and the JSON body of the answer.
    fn raw(&self, bytes: &[u8]) -> (u16, Value) {
        let mut s = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        let _ = s.write_all(bytes);
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        let text = String::from_utf8_lossy(&out).into_owned();
        let status = text
            .split(' ')
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or(0);
        let body = text.split("\r\n\r\n").nth(1).unwrap_or_default();
        (status, serde_json::from_str(body).unwrap_or(Value::Null))
    }

    fn call(&self, method: &str, path: &str, body: &[u8], headers: &[&str]) -> (u16, Value) {
        let mut req = format!(
            "{method} {path} HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n",
            body.len()
        );
        for h in headers {
            req.push_str(h);
            req.push_str("\r\n");
        }
        req.push_str("\r\n");
        let mut bytes = req.into_bytes();
        bytes.extend_from_slice(body);
        self.raw(&bytes)
    }

    fn post(&self, body: &Value, headers: &[&str]) -> (u16, Value) {
        self.call(
            "POST",
            "/v1/chat/completions",
            body.to_string().as_bytes(),
            headers,
        )
    }

    /// Sends SIGTERM.
    fn terminate(&self) {
        let pid = self.child.as_ref().unwrap().id();
        Command::new("kill")
            .args(["-TERM", &pid.to_string()])
            .status()
            .unwrap();
    }

    fn wait(&mut self) -> std::process::ExitStatus {
        self.child.take().unwrap().wait().unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn instructions(dir: &Path, records: &str, args: &[&str]) -> Vec<String> {
    let mut all = vec![
        "--workdir",
        "w",
        "describe",
        "--format",
        "jsonl",
        "--max-new-tokens",
        "12",
    ];
    all.extend_from_slice(args);
    vti(&all, records.as_bytes(), dir)
        .ok()
        .records()
        .iter()
        .map(|r| r["instruction"].as_str().unwrap().to_string())
        .collect()
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn api(server: &Server, name: &str, more: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = [
        "--speaker",
        "api",
        "--endpoint",
        &server.endpoint(),
        "--api-model",
        name,
        "--api-prompt",
        "model",
        "--no-api-cache",
        "--retries",
        "0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.extend(more.iter().map(|s| s.to_string()));
    v
}

#[test]
fn describe_through_the_server_writes_exactly_what_the_model_writes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d, true);
    let ck = ckpt.to_str().unwrap();
    let two = format!(
        "{}\n{}\n",
        records.trim_end(),
        records.trim_end().replace("\"id\":\"t\"", "\"id\":\"t2\"")
    );
    let local = instructions(d, &records, &["--speaker", "vlm", "--model", ck]);
    let local_off = instructions(
        d,
        &records,
        &["--speaker", "vlm", "--model", ck, "--vtmod", "off"],
    );
    let sampled = ["--temperature", "1", "--seed", "3"];
    let local_sampled: Vec<String> = instructions(
        d,
        &records,
        &[&["--speaker", "vlm", "--model", ck][..], &sampled[..]].concat(),
    );
    assert_ne!(local, local_off, "VTMod changes the text");
    // The tiny random model's greedy text does not depend on the masks' content, its sampled
    // text does: so the sampled comparisons below show the masks arrive.
    let mut unmasked: Value = serde_json::from_str(records.trim()).unwrap();
    for k in unmasked["keyframes"].as_array_mut().unwrap() {
        k.as_object_mut().unwrap().remove("mask");
    }
    let unmasked_sampled = instructions(
        d,
        &format!("{unmasked}\n"),
        &[&["--speaker", "vlm", "--model", ck][..], &sampled[..]].concat(),
    );
    assert_ne!(
        local_sampled, unmasked_sampled,
        "the masks change the sampled text"
    );

    let server = Server::start(&ckpt, &["--max-batch", "8", "--batch-wait-ms", "200"], &[]);
    let with_masks = api(&server, "ckpt", &["--send-masks"]);
    assert_eq!(instructions(d, &records, &args(&with_masks)), local);
    // Two records at once (batched together on the server), each as alone.
    let mut both = with_masks.clone();
    both.extend(["--concurrency".to_string(), "2".to_string()]);
    assert_eq!(
        instructions(d, &two, &args(&both)),
        [local[0].clone(), local[0].clone()]
    );
    // Sampled, per request.
    let mut s = with_masks.clone();
    s.extend(sampled.iter().map(|x| x.to_string()));
    assert_eq!(instructions(d, &records, &args(&s)), local_sampled);
    s.extend(["--concurrency".to_string(), "2".to_string()]);
    assert_eq!(
        instructions(d, &two, &args(&s)),
        [local_sampled[0].clone(), local_sampled[0].clone()]
    );
    drop(server);

    // Without VTMod on either side: no masks sent, none read.
    let off = Server::start(&ckpt, &["--vtmod", "off", "--max-batch", "1"], &[]);
    assert_eq!(
        instructions(d, &records, &args(&api(&off, "ckpt", &[]))),
        local_off
    );
    drop(off);

    // Frames scaled down by the server's processor, as --speaker vlm --max-pixels scales them
    // (the panoramas have 384x128 pixels), sampled so that the masks count.
    let small = ["--max-pixels", "8192"];
    let local_small = instructions(
        d,
        &records,
        &[
            &["--speaker", "vlm", "--model", ck][..],
            &small[..],
            &sampled[..],
        ]
        .concat(),
    );
    assert_ne!(local_small, local_sampled, "the frames were scaled");
    let scaled = Server::start(&ckpt, &small, &[]);
    let mut s = api(&scaled, "ckpt", &["--send-masks"]);
    s.extend(sampled.iter().map(|x| x.to_string()));
    assert_eq!(instructions(d, &records, &args(&s)), local_small);
}

/// The request `vti describe --speaker api --send-masks` sends for the first record, as the
/// library builds it.
fn request_of(d: &Path, record: &Value, masks: bool) -> Value {
    use vti::speaker::Style;
    use vti::speaker::api::{ApiOptions, ApiSpeaker, ImageFormat, PromptKind};
    let speaker = ApiSpeaker::new(ApiOptions {
        client: vti::openai::client::Options::new("http://127.0.0.1:1/v1"),
        model: "ckpt".into(),
        layout: Default::default(),
        image_format: ImageFormat::Png,
        max_pixels: None,
        masks,
        prompt: PromptKind::Model,
        custom_prompt: None,
        temperature: 0.0,
        top_p: 0.9,
        seed: 0,
        max_tokens: 12,
        concurrency: 1,
    });
    let r: vti::record::Record = serde_json::from_value(record.clone()).unwrap();
    serde_json::to_value(speaker.request(&r, Style::R2r, &d.join("w")).unwrap()).unwrap()
}

#[test]
fn masks_drawn_from_a_record_are_those_vti_render_draws_without_depth() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d, false);
    let record: Value = serde_json::from_str(records.trim()).unwrap();
    // The masks the server draws are, pixel for pixel, those vti render wrote.
    let r: vti::record::Record = serde_json::from_value(record.clone()).unwrap();
    let drawing = vti::vtp::Drawing::new(&r, &vti::vtp::Options::default());
    let mut drawn_any = false;
    for (k, kf) in r.keyframes.as_deref().unwrap().iter().enumerate() {
        let written = image::open(d.join("w").join(kf.mask.as_deref().unwrap()))
            .unwrap()
            .to_rgb8();
        let (w, h) = written.dimensions();
        let drawn = drawing.mask(k, w, h).unwrap();
        drawn_any |= drawn.pixels().any(|p| p.0 != [0, 0, 0]);
        assert!(
            drawn == written,
            "keyframe {k}'s mask differs from vti render's"
        );
    }
    assert!(drawn_any, "every mask is empty");
    let server = Server::start(&ckpt, &[], &[]);
    // Sampled and longer: the tiny random model's greedy text does not depend on its masks.
    let sampled = |masks: bool| {
        let mut v = request_of(d, &record, masks);
        v["temperature"] = 1.into();
        v["seed"] = 5.into();
        v["max_tokens"] = 30.into();
        v
    };
    let (status, with_masks) = server.post(&sampled(true), &[]);
    assert_eq!(status, 200, "{with_masks}");
    let mut by_record = sampled(false);
    by_record["vti"] = json!({ "record": record });
    let (status, drawn) = server.post(&by_record, &[]);
    assert_eq!(status, 200, "{drawn}");
    let text = |v: &Value| v["choices"][0]["message"]["content"].clone();
    assert_eq!(text(&drawn), text(&with_masks));
    let (_, none) = server.post(&sampled(false), &[]);
    assert_ne!(text(&none), text(&with_masks), "the masks matter");
    let mut greedy = request_of(d, &record, false);
    greedy["vti"] = json!({ "record": record });
    let (_, greedy) = server.post(&greedy, &[]);
    assert_eq!(greedy["usage"]["completion_tokens"], 12);
    assert_eq!(greedy["choices"][0]["finish_reason"], "length");
    assert_eq!(greedy["model"], "ckpt");
    // A record without poses cannot be drawn: 400, said.
    let mut bare = record.clone();
    for s in bare["steps"].as_array_mut().unwrap() {
        s.as_object_mut().unwrap().remove("pose");
    }
    by_record["vti"] = json!({ "record": bare });
    let (status, err) = server.post(&by_record, &[]);
    assert_eq!(status, 400, "{err}");
    assert!(
        err["error"]["message"].as_str().unwrap().contains("pose"),
        "{err}"
    );
}

#[test]
fn bad_requests_get_json_errors_and_the_server_stays_up() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d, true);
    let record: Value = serde_json::from_str(records.trim()).unwrap();
    let good = request_of(d, &record, true);
    let server = Server::start(
        &ckpt,
        &[
            "--api-key-env",
            "VTI_TEST_KEY",
            "--max-request-bytes",
            "2000000",
            "--served-model-name",
            "m",
        ],
        &[("VTI_TEST_KEY", "s3cret")],
    );
    let auth = "Authorization: Bearer s3cret";
    let mut good = good;
    good["model"] = "m".into();
    let is_error = |(status, body): (u16, Value), want: u16| {
        assert_eq!(status, want, "{body}");
        assert!(body["error"]["message"].is_string(), "{body}");
    };
    // The key.
    is_error(server.post(&good, &[]), 401);
    is_error(server.post(&good, &["Authorization: Bearer wrong"]), 401);
    let (status, ok) = server.post(&good, &[auth]);
    assert_eq!(status, 200, "{ok}");
    assert!(
        !ok["choices"][0]["message"]["content"]
            .as_str()
            .unwrap()
            .is_empty()
    );
    // Models and health.
    let (status, models) = server.call("GET", "/v1/models", b"", &[auth]);
    assert_eq!((status, models["data"][0]["id"].clone()), (200, json!("m")));
    is_error(server.call("GET", "/v1/models", b"", &[]), 401);
    let (status, health) = server.call("GET", "/health", b"", &[]);
    assert_eq!(
        (status, health["status"].clone(), health["model"].clone()),
        (200, json!("ready"), json!("m"))
    );
    // HEAD: the headers alone.
    assert_eq!(server.call("HEAD", "/health", b"", &[]), (200, Value::Null));
    // Paths and methods.
    is_error(server.call("GET", "/v2/nothing", b"", &[auth]), 404);
    is_error(
        server.call("GET", "/v1/chat/completions", b"", &[auth]),
        405,
    );
    // Bodies.
    is_error(
        server.call("POST", "/v1/chat/completions", b"{not json", &[auth]),
        400,
    );
    is_error(
        server.call(
            "POST",
            "/v1/chat/completions",
            b"{\"model\":\"m\",\"messages\":3}",
            &[auth],
        ),
        400,
    );
    let big = vec![b' '; 2_100_000];
    is_error(
        server.call("POST", "/v1/chat/completions", &big, &[auth]),
        413,
    );
    let with = |f: &dyn Fn(&mut Value)| {
        let mut v = good.clone();
        f(&mut v);
        v
    };
    let cases: Vec<(Value, u16)> = vec![
        (with(&|v| v["n"] = 0.into()), 400),
        (with(&|v| v["n"] = 9.into()), 400),
        (
            with(&|v| v["response_format"] = json!({"type": "json_object"})),
            400,
        ),
        (with(&|v| v["model"] = "other".into()), 404),
        (with(&|v| v["max_tokens"] = 100000.into()), 400),
        (
            with(&|v| {
                v["messages"][0]["content"][1]["image_url"]["url"] =
                    "https://example.com/a.png".into()
            }),
            400,
        ),
        (
            with(&|v| {
                v["messages"][0]["content"][1]["image_url"]["url"] =
                    "data:image/png;base64,AAAA".into()
            }),
            400,
        ),
        (
            with(&|v| {
                v["messages"][0]["content"][1]["image_url"]["url"] =
                    "data:image/gif;base64,AAAA".into()
            }),
            400,
        ),
        (with(&|v| v["messages"][0]["role"] = "tool".into()), 400),
        (with(&|v| v["vti"]["masks"] = json!([null])), 400),
        (with(&|v| v["messages"] = json!([])), 400),
    ];
    for (body, want) in cases {
        is_error(server.post(&body, &[auth]), want);
    }
    // Junk on a raw connection, and a connection that closes at once.
    let (status, _) = server.raw(b"\x00\x01garbage\r\n\r\n");
    assert_eq!(status, 400);
    drop(TcpStream::connect(("127.0.0.1", server.port)).unwrap());
    let (status, again) = server.post(&good, &[auth]);
    assert_eq!(status, 200, "{again}");
    assert_eq!(
        again["choices"][0]["message"]["content"],
        ok["choices"][0]["message"]["content"]
    );
    // The key is never logged.
    let log: Vec<String> = server.log.try_iter().collect();
    assert!(log.iter().all(|l| !l.contains("s3cret")), "{log:?}");
    assert!(
        log.iter()
            .any(|l| l.contains("POST /v1/chat/completions 200")),
        "{log:?}"
    );
}

#[test]
fn sigterm_lets_the_request_in_flight_finish_then_exits_0() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (records, ckpt) = setup(d, true);
    let record: Value = serde_json::from_str(records.trim()).unwrap();
    let mut long = request_of(d, &record, true);
    long["max_tokens"] = 400.into();
    let mut server = Server::start(&ckpt, &["--max-tokens-limit", "400"], &[]);
    let body = long.to_string();
    // The request's head and half its body are in the server's hands when SIGTERM comes; the
    // rest follows after it.
    let mut s = TcpStream::connect(("127.0.0.1", server.port)).unwrap();
    let half = body.len() / 2;
    write!(
        s,
        "POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\n\r\n{}",
        body.len(),
        &body[..half]
    )
    .unwrap();
    // Connections are accepted in order: once a later one is answered, this one was accepted.
    let (status, _) = server.call("GET", "/health", b"", &[]);
    assert_eq!(status, 200);
    server.terminate();
    let rest = body[half..].to_string();
    let client = std::thread::spawn(move || {
        s.write_all(rest.as_bytes()).unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out
    });
    let answer = client.join().unwrap();
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    let body: Value = serde_json::from_str(answer.split("\r\n\r\n").nth(1).unwrap()).unwrap();
    assert!(body["usage"]["completion_tokens"].as_u64().unwrap() > 0);
    let status = server.wait();
    assert!(status.success(), "{status:?}");
}

/// The project venv's Python, with the `openai` package `scripts/setup.sh` installs.
fn venv_python() -> PathBuf {
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".deps/venv/bin/python");
    let has_openai = Command::new(&python)
        .args(["-c", "import openai"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        has_openai,
        "{} cannot import openai: run scripts/setup.sh",
        python.display()
    );
    python
}

#[test]
fn the_official_openai_client_is_answered_as_the_api_documents() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (rendered, ckpt) = setup(d, true);
    let record: Value = serde_json::from_str(rendered.trim()).unwrap();
    let image = d
        .join("w")
        .join(record["keyframes"][1]["overlay"].as_str().unwrap());
    let server = Server::start(
        &ckpt,
        &[
            "--api-key-env",
            "VTI_TEST_KEY",
            "--served-model-name",
            "tour-model",
        ],
        &[("VTI_TEST_KEY", "s3cret")],
    );
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/openai_client.py");
    let out = Command::new(venv_python())
        .arg(&script)
        .args(["--base-url", &server.endpoint(), "--key", "s3cret"])
        .args(["--model", "tour-model", "--image", image.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    // A text-only request to a checkpoint with VTMod is answered (it was a 500).
    assert!(
        !report["text_only"].as_str().unwrap().is_empty(),
        "{report}"
    );
    assert_eq!(report["stream"], report["with_image"], "{report}");
    assert_eq!(report["n"].as_array().unwrap().len(), 3, "{report}");
    assert!(
        report["too_many_choices"]
            .as_str()
            .unwrap()
            .contains("between 1 and 8"),
        "{report}"
    );
}

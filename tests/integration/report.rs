//! `vti report` and `vti humaneval` in a real headless Chromium: the pages open from disk
//! without console errors or network, every image loads, the plot is there, and two scripted
//! raters fill the sheet, download their ratings and get the table their scores make.
//!
//! Screenshots go to the test's temporary folder, and also to $VTI_SHOTS_DIR when it is set
//! (look at them when changing the pages: `VTI_SHOTS_DIR=/tmp/vti-shots cargo test … report::`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::common::vti;
use crate::webdriver::Browser;

/// Two synthetic tours tracked and described with keyframes in `dir/w`: their records (from
/// `vti video --format jsonl`) and every frame's pose (`vti track --poses`).
fn tours(dir: &Path) -> (Vec<Value>, Vec<Value>) {
    for (name, actions) in [
        ("a.mp4", "1,1,1,1,2,2,2,1,1,1,1,3,3,3,1,1"),
        ("b.mp4", "1,1,1,3,3,3,1,1,1,1"),
    ] {
        let args = [
            "synth",
            "--size",
            "320x240",
            "--fps",
            "10",
            "--actions",
            actions,
            name,
        ];
        vti(&args, b"", dir).ok();
    }
    let described = vti(
        &[
            "--workdir",
            "w",
            "video",
            "--format",
            "jsonl",
            "a.mp4",
            "b.mp4",
        ],
        b"",
        dir,
    )
    .ok()
    .records();
    vti(
        &["track", "--poses", "poses.jsonl", "a.mp4", "b.mp4"],
        b"",
        dir,
    )
    .ok();
    let poses = std::fs::read_to_string(dir.join("poses.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(described.len(), 2);
    (described, poses)
}

fn write_jsonl(path: &Path, values: &[Value]) {
    let text: String = values.iter().map(|v| format!("{v}\n")).collect();
    std::fs::write(path, text).unwrap();
}

fn file_url(path: &Path) -> String {
    format!("file://{}", path.canonicalize().unwrap().display())
}

/// Saves a screenshot under `dir` and, when $VTI_SHOTS_DIR is set, a copy there.
fn screenshot(browser: &Browser, dir: &Path, name: &str) -> PathBuf {
    let path = dir.join(name);
    browser.screenshot(&path);
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size > 10_000, "{name}: a {size}-byte screenshot is blank");
    if let Some(shots) = std::env::var_os("VTI_SHOTS_DIR") {
        std::fs::create_dir_all(&shots).unwrap();
        std::fs::copy(&path, Path::new(&shots).join(name)).unwrap();
    }
    path
}

/// Waits for the page's images, then checks that every one decoded; returns their count.
fn images_resolve(browser: &Browser, page: &str) -> usize {
    browser.wait_for("Array.from(document.images).every(i => i.complete)");
    let bad = browser.exec(
        "return Array.from(document.images).filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src);",
    );
    assert_eq!(bad, json!([]), "{page}: images that did not load");
    browser
        .exec("return document.images.length;")
        .as_u64()
        .unwrap() as usize
}

/// Every resource the page loaded came from disk: nothing asked for the network.
fn only_local_resources(browser: &Browser, page: &str) {
    let remote = browser.exec(
        "return performance.getEntriesByType('resource').map(e => e.name).filter(u => !u.startsWith('file:'));",
    );
    assert_eq!(remote, json!([]), "{page}: resources not from disk");
}

#[test]
fn a_report_opens_from_disk_with_its_images_plot_and_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (mut records, poses) = tours(d);
    // Record a carries its own camera path and the fields other stages add; record b's path
    // comes from --poses.
    records[0]["camera_path"] = Value::Array(
        poses
            .iter()
            .filter(|p| p["video"] == "a")
            .map(|p| json!({"t": p["t"], "frame": p["frame"], "pose": p["pose"], "method": p["method"]}))
            .collect(),
    );
    records[0]["faithfulness"] = json!({"score": 0.75, "turns": {"named": 2, "made": 2}});
    records[0]["batch"] = json!({"seconds": {"track": 1.5, "keyframes": 0.25, "describe": 0.25}});
    records[0]["segment"] = json!({"start_s": 0.0, "end_s": 8.5});
    records[0]["references"] = json!(["Walk ahead, <b>then</b> turn left & stop."]);
    let markup = "Go <b>left</b> & \"stop\" <script>window.injected = 1</script>";
    records[1]["instruction"] = json!(markup);
    write_jsonl(&d.join("records.jsonl"), &records);
    let b_poses: Vec<Value> = poses
        .iter()
        .filter(|p| p["video"] == "b")
        .cloned()
        .collect();
    write_jsonl(&d.join("b.poses.jsonl"), &b_poses);
    std::fs::write(
        d.join("failures.jsonl"),
        "{\"item\": \"broken.mp4\", \"error\": \"cannot decode <broken.mp4>\"}\n",
    )
    .unwrap();
    vti(
        &[
            "--workdir",
            "w",
            "report",
            "records.jsonl",
            "--poses",
            "b.poses.jsonl",
            "--failures",
            "failures.jsonl",
            "--out",
            "report",
        ],
        b"",
        d,
    )
    .ok();
    // The folder stands alone: move it away from the work directory before opening it.
    std::fs::rename(d.join("report"), d.join("moved")).unwrap();
    std::fs::rename(d.join("w"), d.join("w-gone")).unwrap();
    let out = d.join("moved");

    let downloads = tempfile::tempdir().unwrap();
    let browser = Browser::start(downloads.path());
    browser.goto(&file_url(&out.join("index.html")));
    browser.assert_no_console_errors("index.html");
    assert_eq!(
        images_resolve(&browser, "index.html"),
        2,
        "a thumbnail per record"
    );
    only_local_resources(&browser, "index.html");
    let rows = browser.exec(
        "return Array.from(document.querySelectorAll('table.summary tbody tr')).map(r => Array.from(r.cells).map(c => c.innerText.trim()));",
    );
    assert_eq!(rows[0][1], "a");
    assert_eq!(rows[0][3], "5", "a's events");
    assert_eq!(rows[0][4], "0.75", "a's faithfulness score");
    assert_eq!(rows[0][5], "2", "a's time");
    assert_eq!(rows[1][1], "b");
    // Markup in an instruction is text, not markup.
    assert_eq!(rows[1][2], markup);
    assert_eq!(
        browser.exec("return window.injected === undefined;"),
        json!(true)
    );
    let failures = browser.exec(
        "return Array.from(document.querySelectorAll('table.failures td')).map(c => c.innerText);",
    );
    assert_eq!(
        failures,
        json!(["broken.mp4", "cannot decode <broken.mp4>"])
    );
    screenshot(&browser, d, "report-index.png");

    let links = browser.exec(
        "return Array.from(document.querySelectorAll('table.summary td:nth-child(2) a')).map(a => a.href);",
    );
    let links: Vec<String> = serde_json::from_value(links).unwrap();
    assert_eq!(links.len(), 2);
    for (record, link) in records.iter().zip(&links) {
        let id = record["id"].as_str().unwrap();
        browser.goto(link);
        browser.assert_no_console_errors(id);
        let keyframes = record["keyframes"].as_array().unwrap().len();
        assert!(keyframes >= 3, "{id}: {keyframes} keyframes");
        assert_eq!(
            images_resolve(&browser, id),
            2 * keyframes,
            "{id}: each keyframe's view and overlay"
        );
        only_local_resources(&browser, id);
        let plot = browser.exec(
            "const s = document.querySelector('.plot svg'); if (!s) return null; \
             const pts = c => { const l = s.querySelector('polyline.' + c); return l ? l.points.numberOfItems : 0; }; \
             return {action: pts('action'), track: pts('track'), marks: s.querySelectorAll('g.mark').length, \
                     width: s.getBoundingClientRect().width, height: s.getBoundingClientRect().height};",
        );
        assert!(plot.is_object(), "{id}: no plot");
        let steps = record["steps"].as_array().unwrap().len() as u64;
        assert_eq!(
            plot["action"],
            json!(steps + 1),
            "{id}: each step's pose and the end"
        );
        let frames = poses.iter().filter(|p| p["video"] == id).count();
        assert_eq!(plot["track"], json!(frames), "{id}: the tracked path");
        assert_eq!(plot["marks"], json!(keyframes), "{id}: a mark per keyframe");
        assert!(
            plot["width"].as_f64().unwrap() > 300.0 && plot["height"].as_f64().unwrap() > 150.0,
            "{plot}"
        );
        let events =
            browser.exec("return document.querySelectorAll('table.events tbody tr').length;");
        assert_eq!(
            events.as_u64().unwrap() as usize,
            record["events"].as_array().unwrap().len(),
            "{id}: a row per event"
        );
    }
    // The pages link to each other: a's "next" is b, b's "previous" is a.
    browser.goto(&links[0]);
    browser.click("nav a:last-child");
    browser.wait_for("location.pathname.endsWith('/records/b/index.html')");
    browser.click("nav a:last-child");
    browser.wait_for("location.pathname.endsWith('/records/a/index.html')");
    // Record a's page shows what the other stages added.
    let text = browser.exec("return document.body.innerText;");
    let text = text.as_str().unwrap();
    for want in [
        "turns.named",
        "0.75",
        "keyframes",
        "total",
        "end_s",
        "8.5",
        "Walk ahead, <b>then</b> turn left & stop.",
    ] {
        assert!(text.contains(want), "page a lacks {want:?}");
    }
    browser.window(1280, 3400);
    screenshot(&browser, d, "report-page.png");
    browser.assert_no_console_errors("a, after all");
}

/// How a scripted rater scores: per system, the four scores (Action varies by record for Alice,
/// so that her per-system mean is not any one item's score).
fn scores(rater: &str, system: &str, record: &str) -> [u8; 4] {
    match (rater, system) {
        ("alice", "sysalpha") => [if record == "a" { 5 } else { 4 }, 4, 5, 4],
        ("alice", "sysbeta") => [2, 2, 1, 2],
        ("bob", "sysalpha") => [3, 4, 4, 5],
        ("bob", "sysbeta") => [1, 3, 2, 2],
        _ => unreachable!(),
    }
}

const DIMS: [&str; 4] = ["action", "landmark", "direction", "followability"];

/// Rates every item of the open sheet as `rater`, downloads the ratings into `downloads` and
/// returns the file and the order the items came in.
fn rate(
    browser: &Browser,
    key: &Value,
    rater: &str,
    downloads: &Path,
    shots: &Path,
) -> (PathBuf, Vec<String>) {
    browser.type_into("#rater", rater);
    browser.click("#start");
    browser.wait_for("!document.getElementById('rating').classList.contains('hidden')");
    let n = key["items"].as_object().unwrap().len();
    let mut order = Vec::new();
    for k in 0..n {
        let id = browser.exec("return document.getElementById('item').dataset.item;");
        let id = id.as_str().unwrap().to_string();
        let item = &key["items"][&id];
        let s = scores(
            rater,
            item["system"].as_str().unwrap(),
            item["record"].as_str().unwrap(),
        );
        // The keyframes show without overlays, and load.
        let srcs = browser.exec("return Array.from(document.querySelectorAll('#frames img')).map(i => i.getAttribute('src'));");
        assert!(!srcs.as_array().unwrap().is_empty(), "{id}: no keyframes");
        images_resolve(browser, &id);
        for (dim, score) in DIMS.iter().zip(s) {
            browser.click(&format!(
                ".scale button[data-dim='{dim}'][data-score='{score}']"
            ));
        }
        let pressed = browser.exec("return Array.from(document.querySelectorAll('.scale button[aria-pressed=true]')).map(b => Number(b.dataset.score));");
        assert_eq!(pressed, json!(s), "{id}: the pressed buttons");
        let progress = browser.exec("return document.getElementById('progress').innerText;");
        assert!(
            progress.as_str().unwrap().starts_with(&format!(
                "Route {} of {n} · {} rated",
                k + 1,
                k + 1
            )),
            "{progress}"
        );
        if rater == "alice" && k == 1 {
            browser.window(1280, 1000);
            screenshot(browser, shots, "sheet.png");
        }
        order.push(id);
        if k + 1 < n {
            browser.click("#next");
        }
    }
    assert_eq!(
        browser.exec("return document.getElementById('next').disabled;"),
        json!(true)
    );
    browser.click("#download");
    // Wait for the finished download (Chromium writes *.crdownload until then).
    let t0 = Instant::now();
    let file = loop {
        let found = std::fs::read_dir(downloads)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| {
                p.extension().is_some_and(|e| e == "json")
                    && p.file_name().unwrap().to_string_lossy().contains(rater)
            });
        if let Some(f) = found {
            break f;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{rater}'s ratings were not downloaded"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    (file, order)
}

#[test]
fn two_scripted_raters_fill_the_blinded_sheet_and_summarize_to_their_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (records, _) = tours(d);
    write_jsonl(&d.join("alpha.jsonl"), &records);
    let mut beta = records.clone();
    for r in &mut beta {
        r["instruction"] = json!("Walk to the end of the corridor.");
    }
    write_jsonl(&d.join("beta.jsonl"), &beta);
    vti(
        &[
            "--workdir",
            "w",
            "humaneval",
            "sheet",
            "--system",
            "sysalpha=alpha.jsonl",
            "--system",
            "sysbeta=beta.jsonl",
            "--seed",
            "7",
            "--out",
            "sheet",
        ],
        b"",
        d,
    )
    .ok();
    let sheet = d.join("sheet");
    let key: Value =
        serde_json::from_str(&std::fs::read_to_string(sheet.join("key.json")).unwrap()).unwrap();
    assert_eq!(key["systems"], json!(["sysalpha", "sysbeta"]));
    assert_eq!(key["items"].as_object().unwrap().len(), 4);
    // Blinded: the page names no system and no record file.
    let html = std::fs::read_to_string(sheet.join("index.html")).unwrap();
    for secret in ["sysalpha", "sysbeta", "alpha.jsonl", "overlay"] {
        assert!(!html.contains(secret), "the page mentions {secret}");
    }
    // The images are the keyframes' plain views, each once; no overlay among them.
    let plain: BTreeMap<Vec<u8>, ()> = records
        .iter()
        .flat_map(|r| r["keyframes"].as_array().unwrap().clone())
        .map(|k| {
            (
                std::fs::read(d.join("w").join(k["image"].as_str().unwrap())).unwrap(),
                (),
            )
        })
        .collect();
    let copied: Vec<Vec<u8>> = std::fs::read_dir(sheet.join("images"))
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    let views: usize = records
        .iter()
        .map(|r| r["keyframes"].as_array().unwrap().len())
        .sum();
    assert_eq!(
        copied.len(),
        views,
        "each record's keyframes once, shared by both systems"
    );
    assert!(
        copied.iter().all(|c| plain.contains_key(c)),
        "a copied image is not a plain view"
    );

    let downloads = tempfile::tempdir().unwrap();
    let browser = Browser::start(downloads.path());
    let url = file_url(&sheet.join("index.html"));
    browser.goto(&url);
    browser.assert_no_console_errors("sheet");
    only_local_resources(&browser, "sheet");
    screenshot(&browser, d, "sheet-start.png");
    let (alice, alice_order) = rate(&browser, &key, "alice", downloads.path(), d);
    browser.assert_no_console_errors("sheet, alice");
    browser.goto(&url);
    let (bob, bob_order) = rate(&browser, &key, "bob", downloads.path(), d);
    browser.assert_no_console_errors("sheet, bob");
    let mut sorted = alice_order.clone();
    sorted.sort();
    let mut ids: Vec<String> = key["items"].as_object().unwrap().keys().cloned().collect();
    ids.sort();
    assert_eq!(sorted, ids, "every item once");
    assert_ne!(
        alice_order, bob_order,
        "each rater has an order of their own"
    );
    // Alice again: her own order and ratings come back (the shuffle is seeded by her id).
    browser.goto(&url);
    browser.type_into("#rater", "alice");
    browser.click("#start");
    let shown = browser.exec("return [document.getElementById('item').dataset.item, document.getElementById('progress').innerText];");
    assert_eq!(
        shown[0],
        json!(alice_order[3]),
        "bob's order was {bob_order:?}"
    );
    assert!(shown[1].as_str().unwrap().contains("4 rated"), "{shown}");

    let downloaded: Value =
        serde_json::from_str(&std::fs::read_to_string(&alice).unwrap()).unwrap();
    assert_eq!(downloaded["rater"], "alice");
    assert_eq!(downloaded["sheet"], key["sheet"]);
    assert_eq!(downloaded["ratings"].as_array().unwrap().len(), 4);
    assert_eq!(downloaded["order"], json!(alice_order));

    let (a, b) = (alice.to_str().unwrap(), bob.to_str().unwrap());
    let table = vti(
        &["humaneval", "summarize", "--key", "sheet/key.json", a, b],
        b"",
        d,
    )
    .ok()
    .stdout();
    // Per-rater means, then mean ± sample std across the two raters:
    // sysalpha Action: Alice (5+4)/2 = 4.5, Bob 3 → 3.75 ± 1.5/√2; Landmark 4, 4 → 4 ± 0; …
    let want = "\
system    Action       Landmark     Direction    Follow.      raters  items
sysalpha  3.75 ± 1.06  4.00 ± 0.00  4.50 ± 0.71  4.50 ± 0.71       2      2
sysbeta   1.50 ± 0.71  2.50 ± 0.71  1.50 ± 0.71  2.00 ± 0.00       2      2
";
    assert_eq!(table, want);
    let json = vti(
        &[
            "humaneval",
            "summarize",
            "--key",
            "sheet/key.json",
            "--format",
            "json",
            a,
            b,
        ],
        b"",
        d,
    )
    .ok()
    .records();
    let alpha = &json[0]["systems"][0];
    assert_eq!(alpha["system"], "sysalpha");
    assert_eq!(alpha["Action"]["mean"], json!(3.75));
    assert!((alpha["Action"]["std"].as_f64().unwrap() - 1.5 / 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(json[0]["raters"], json!(2));

    // Bad ratings are refused with one line each.
    let e = vti(
        &["humaneval", "summarize", "--key", "sheet/key.json", a, a],
        b"",
        d,
    )
    .fails();
    assert!(e.stderr().contains("also rated in"), "{}", e.stderr());
    let text = std::fs::read_to_string(&alice).unwrap();
    let first = &alice_order[0];
    let tampered = [
        (
            "seven.json",
            text.replacen("\"action\": ", "\"action\": 7, \"x\": ", 1),
            "not a whole number from 1 to 5",
        ),
        (
            "unknown.json",
            text.replace(first.as_str(), "i0000000000"),
            "is not in the key",
        ),
    ];
    for (name, body, want) in tampered {
        std::fs::write(d.join(name), body).unwrap();
        let e = vti(
            &["humaneval", "summarize", "--key", "sheet/key.json", name],
            b"",
            d,
        )
        .fails();
        assert!(e.stderr().contains(want), "{name}: {}", e.stderr());
    }
}

#[test]
fn bad_inputs_get_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let record = json!({"vti": 2, "id": "r1", "instruction": "Walk.",
        "keyframes": [{"step": 0, "image": "r1/kf00.png", "overlay": "r1/kf00.overlay.png"}]});
    write_jsonl(&d.join("r.jsonl"), &[record]);
    let run = |args: &[&str]| vti(args, b"", d).fails().stderr();
    let e = run(&["report", "missing.jsonl", "--out", "o"]);
    assert!(e.contains("missing.jsonl: no such file"), "{e}");
    let e = run(&["--workdir", "nowhere", "report", "r.jsonl", "--out", "o"]);
    assert!(
        e.contains("record r1: keyframe 0's image nowhere/r1/kf00.png"),
        "{e}"
    );
    assert!(
        !d.join("o").exists(),
        "a failed report leaves nothing behind"
    );
    std::fs::create_dir(d.join("mine")).unwrap();
    std::fs::write(d.join("mine/notes.txt"), "keep me").unwrap();
    std::fs::create_dir_all(d.join("w/r1")).unwrap();
    std::fs::write(d.join("w/r1/kf00.png"), b"png").unwrap();
    std::fs::write(d.join("w/r1/kf00.overlay.png"), b"png").unwrap();
    let e = run(&["--workdir", "w", "report", "r.jsonl", "--out", "mine"]);
    assert!(e.contains("was not written by vti"), "{e}");
    assert!(d.join("mine/notes.txt").is_file());
    std::fs::write(d.join("poses.jsonl"), "{\"video\": \"r1\"}\n").unwrap();
    let e = run(&[
        "--workdir",
        "w",
        "report",
        "r.jsonl",
        "--poses",
        "poses.jsonl",
        "--out",
        "o",
    ]);
    assert!(
        e.contains("poses.jsonl: line 1: missing field `pose`"),
        "{e}"
    );
    std::fs::write(d.join("fail.jsonl"), "not json\n").unwrap();
    let e = run(&[
        "--workdir",
        "w",
        "report",
        "r.jsonl",
        "--failures",
        "fail.jsonl",
        "--out",
        "o",
    ]);
    assert!(e.contains("fail.jsonl: line 1: not valid JSON"), "{e}");
    // The same report works, and runs again over its own output.
    vti(
        &["--workdir", "w", "report", "r.jsonl", "--out", "o"],
        b"",
        d,
    )
    .ok();
    vti(
        &["--workdir", "w", "report", "r.jsonl", "--out", "o"],
        b"",
        d,
    )
    .ok();
    assert!(d.join("o/records/r1/kf00.overlay.png").is_file());

    let e = run(&[
        "--workdir",
        "w",
        "humaneval",
        "sheet",
        "--system",
        "r.jsonl",
        "--out",
        "s",
    ]);
    assert!(e.contains("expected NAME=RECORDS"), "{e}");
    let e = run(&[
        "--workdir",
        "w",
        "humaneval",
        "sheet",
        "--system",
        "x=r.jsonl",
        "--system",
        "x=r.jsonl",
        "--out",
        "s",
    ]);
    assert!(e.contains("system x is given twice"), "{e}");
    write_jsonl(&d.join("bare.jsonl"), &[json!({"vti": 2, "id": "r2"})]);
    let e = run(&[
        "--workdir",
        "w",
        "humaneval",
        "sheet",
        "--system",
        "x=bare.jsonl",
        "--out",
        "s",
    ]);
    assert!(e.contains("record r2: has no instruction"), "{e}");
    let e = run(&["humaneval", "summarize", "--key", "nokey.json", "r.json"]);
    assert!(e.contains("nokey.json"), "{e}");
}

#[test]
fn a_batch_folder_gives_its_records_and_failures_and_outputs_are_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // As `vti batch --out batch` leaves it: records, failures, artefacts in work/.
    std::fs::create_dir_all(d.join("batch/work/r1")).unwrap();
    std::fs::write(d.join("batch/work/r1/kf00.png"), b"plain").unwrap();
    std::fs::write(d.join("batch/work/r1/kf00.overlay.png"), b"overlay").unwrap();
    let record = |id: &str| {
        json!({"vti": 2, "id": id, "instruction": format!("Walk & stop at {id}."),
               "keyframes": [{"step": 0, "image": "r1/kf00.png", "overlay": "r1/kf00.overlay.png"}]})
    };
    write_jsonl(&d.join("batch/shard-1.jsonl"), &[record("r2")]);
    write_jsonl(&d.join("batch/shard-0.jsonl"), &[record("r1")]);
    std::fs::write(
        d.join("batch/failures.jsonl"),
        "{\"item\": \"v3.mp4\", \"error\": \"no frames <x>\"}\n",
    )
    .unwrap();
    // Its own work/, or the one --workdir names.
    vti(&["report", "batch", "--out", "one"], b"", d).ok();
    vti(
        &["--workdir", "batch/work", "report", "batch", "--out", "two"],
        b"",
        d,
    )
    .ok();
    let index = std::fs::read_to_string(d.join("one/index.html")).unwrap();
    let (r1, r2) = (
        index.find(">r1</a>").unwrap(),
        index.find(">r2</a>").unwrap(),
    );
    assert!(r1 < r2, "shards are read in name order");
    assert!(index.contains("Walk &amp; stop at r1."));
    assert!(index.contains("<td>v3.mp4</td><td class=\"error\">no frames &lt;x&gt;</td>"));
    assert_eq!(
        std::fs::read(d.join("one/records/r2/kf00.overlay.png")).unwrap(),
        b"overlay"
    );
    for page in ["index.html", "records/r1/index.html"] {
        assert_eq!(
            std::fs::read(d.join("one").join(page)).unwrap(),
            std::fs::read(d.join("two").join(page)).unwrap(),
            "{page} differs between two runs"
        );
    }
    // The sheet: the same seed gives the same ids and page; another seed other ids.
    let sheet = |out: &str, seed: &str| {
        vti(
            &[
                "--workdir",
                "batch/work",
                "humaneval",
                "sheet",
                "--system",
                "x=batch/shard-0.jsonl",
                "--system",
                "y=batch/shard-1.jsonl",
                "--seed",
                seed,
                "--out",
                out,
            ],
            b"",
            d,
        )
        .ok();
        (
            std::fs::read_to_string(d.join(out).join("key.json")).unwrap(),
            std::fs::read_to_string(d.join(out).join("index.html")).unwrap(),
        )
    };
    let (k1, p1) = sheet("s1", "3");
    let (k2, p2) = sheet("s2", "3");
    let (k3, _) = sheet("s3", "4");
    assert_eq!((&k1, &p1), (&k2, &p2));
    assert_ne!(k1, k3);
    // One image file, the plain view, shared by both systems' items.
    let images: Vec<_> = std::fs::read_dir(d.join("s1/images")).unwrap().collect();
    assert_eq!(images.len(), 1);
    let image = images.into_iter().next().unwrap().unwrap().path();
    assert_eq!(std::fs::read(image).unwrap(), b"plain");
}

#[test]
fn a_batch_scored_against_its_truth_shows_the_scores_and_picture() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // vti synth writes each tour's true path beside it (VIDEO.gt.json, vti's own format).
    for (seed, actions) in [("3", "1,1,1,2,2,2,1,1,1"), ("6", "1,1,3,3,3,1,1,1")] {
        let args = ["synth", "--size", "320x240", "--fps", "10", "--seed", seed, "--actions", actions];
        vti(&[&args[..], &[&format!("t{seed}.mp4")]].concat(), b"", d).ok();
    }
    std::fs::write(d.join("m.csv"), "path,id,truth,truth_up\nt3.mp4,a,t3.mp4.gt.json,\nt6.mp4,b,t6.mp4.gt.json,0 -1 0\nt3.mp4,c,missing.txt,\n").unwrap();
    let run = vti(&["batch", "m.csv", "--out", "out"], b"", d);
    assert!(!run.out.status.success(), "a missing truth fails its video");
    let failures = std::fs::read_to_string(d.join("out/failures.jsonl")).unwrap();
    assert!(failures.contains("missing.txt") && failures.lines().count() == 1, "{failures}");
    let records: Vec<Value> = std::fs::read_to_string(d.join("out/results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 2);
    for r in &records {
        let truth = &r["truth"];
        assert_eq!(truth["format"], "vti", "{truth}");
        let s = &truth["score"];
        // Every tracked frame pairs with a true one, and the tracked path is the true one to
        // within a few tens of centimetres after alignment, its turn found.
        assert_eq!(s["pairs"].as_u64().unwrap() as usize, r["camera_path"].as_array().unwrap().len());
        assert!(s["ate"]["rmse"].as_f64().unwrap() < 0.3, "{}: {s}", r["id"]);
        // The turns: legs over 45 degrees.
        let turns = |legs: &Value| -> Vec<f64> {
            legs.as_array().unwrap().iter().filter_map(Value::as_f64).filter(|l| l.abs() > 45.0).collect()
        };
        let (t, e) = (turns(&s["heading"]["truth_legs_deg"]), turns(&s["heading"]["estimate_legs_deg"]));
        assert!(t.len() == 1 && e.len() == 1 && (t[0] - e[0]).abs() < 30.0, "{}: {t:?} {e:?}", r["id"]);
        // b's right turn, about the up its manifest row gives (downwards), is a turn to the left.
        if r["id"] == "b" {
            assert_eq!(s["heading"]["up"], serde_json::json!([0.0, -1.0, 0.0]));
            assert!(t[0] > 0.0, "{t:?}");
        }
        assert!(d.join("out/work").join(truth["plot"].as_str().unwrap()).exists());
    }
    vti(&["report", "out", "--out", "rep"], b"", d).ok();
    let downloads = tempfile::tempdir().unwrap();
    let browser = Browser::start(downloads.path());
    let page = d.join("rep/records/a/index.html");
    browser.goto(&file_url(&page));
    browser.assert_no_console_errors("records/a");
    images_resolve(&browser, "records/a");
    let shown = browser.exec(
        "const i = document.querySelector('img.truth-plot'); \
         return [document.getElementById('truth').innerText, i.naturalWidth, \
                 document.querySelector('table.truth').innerText];",
    );
    assert_eq!(shown[0], "Against the truth");
    assert!(shown[1].as_u64().unwrap() > 500, "{shown}");
    assert!(shown[2].as_str().unwrap().contains("ATE"), "{shown}");
}

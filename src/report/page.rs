//! The report's pages: one per record (keyframes, plot, events, instruction, references,
//! faithfulness, timings, segment) and the index (one row per record, then the failures).

use std::fmt::Write as _;

use serde_json::{Map, Value};

use super::html::{escape, key_values, number, page, value};
use super::plot::{self, Line, Mark};
use super::{CameraPoint, Failed, KeyframeFiles};
use crate::actions::{ActionSpace, dead_reckon};
use crate::record::{Event, EventKind, Record};

/// The pseudo-action path on the floor: the pose at which each step starts, then the pose after
/// the last step (dead-reckoned from it, with the record's action space), so that the final
/// keyframe, which comes after every action, has a place. Empty when the steps have no poses.
pub fn action_path(record: &Record) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = Vec::new();
    let mut last = None;
    for step in &record.steps {
        // A step without a pose (a dataset's GT actions without poses) breaks the path: plotting
        // only some steps would draw a walk that did not happen.
        let Some(pose) = step.pose else {
            return Vec::new();
        };
        out.push([pose.t[0], pose.t[2]]);
        last = Some((pose, step.action));
    }
    if let Some((pose, action)) = last {
        let space = record.action_space.unwrap_or(ActionSpace::PAPER);
        let after = dead_reckon(pose, &[action, crate::actions::Action::Stop], space);
        if let Some(end) = after.get(1) {
            out.push([end.t[0], end.t[2]]);
        }
    }
    out
}

/// The record's stage timings, `batch.seconds`: stage → seconds, in the record's order.
pub fn seconds(record: &Record) -> Option<&Map<String, Value>> {
    record.extra.get("batch")?.get("seconds")?.as_object()
}

/// The total of the stage timings that are numbers.
pub fn total_seconds(record: &Record) -> Option<f64> {
    let s = seconds(record)?;
    Some(s.values().filter_map(Value::as_f64).sum())
}

/// The record's faithfulness score for the index: `faithfulness.score` when it is a number,
/// else the first number among the object's values, with its key.
pub fn faithfulness_score(record: &Record) -> Option<(String, f64)> {
    let f = record.extra.get("faithfulness")?.as_object()?;
    if let Some(s) = f.get("score").and_then(Value::as_f64) {
        return Some(("score".to_string(), s));
    }
    f.iter()
        .find_map(|(k, v)| v.as_f64().map(|x| (k.clone(), x)))
}

/// The records beside one in the report, as (folder name, id), for its page's links.
#[derive(Debug, Clone, Copy, Default)]
pub struct Neighbours<'a> {
    /// The record before it.
    pub previous: Option<(&'a str, &'a str)>,
    /// The record after it.
    pub next: Option<(&'a str, &'a str)>,
}

/// The page of one record; `images` are its keyframes' copies (beside the page), `track` the
/// tracked camera path when known, `nav` the records before and after it.
pub fn record(
    record: &Record,
    images: &[KeyframeFiles],
    track: Option<&[CameraPoint]>,
    truth_plot: Option<&str>,
    nav: &Neighbours,
) -> String {
    let mut b = String::from("<nav><a href=\"../../index.html\">↑ all records</a>");
    for (before, after, n) in [
        ("← previous: ", "", nav.previous),
        ("next: ", " →", nav.next),
    ] {
        if let Some((folder, id)) = n {
            let _ = write!(
                b,
                " · <a href=\"../{}/index.html\">{before}{}{after}</a>",
                escape(folder),
                escape(id)
            );
        }
    }
    let _ = writeln!(b, "</nav>\n<h1>{}</h1>", escape(&record.id));
    let _ = writeln!(
        b,
        "<p class=\"muted\">{}</p>",
        escape(&describe_source(record))
    );

    b.push_str("<h2 id=\"instruction\">Instruction</h2>\n");
    match &record.instruction {
        Some(text) => {
            let _ = writeln!(b, "<p class=\"instruction\">{}</p>", escape(text));
            if let Some(s) = &record.speaker {
                let style = s
                    .style
                    .as_deref()
                    .map(|x| format!(", style {x}"))
                    .unwrap_or_default();
                let _ = writeln!(
                    b,
                    "<p class=\"muted\">speaker: {} {}{}</p>",
                    escape(&s.kind),
                    escape(&s.version),
                    escape(&style)
                );
            }
        }
        None => b.push_str("<p class=\"none\">no instruction (run vti describe)</p>\n"),
    }

    keyframes_section(&mut b, record, images);
    plot_section(&mut b, record, track);
    truth_section(&mut b, record, truth_plot);
    events_section(&mut b, record);

    b.push_str("<h2 id=\"references\">References</h2>\n");
    if record.references.is_empty() {
        b.push_str("<p class=\"none\">none</p>\n");
    } else {
        b.push_str("<ol class=\"references\">\n");
        for r in &record.references {
            let _ = writeln!(b, "<li>{}</li>", escape(r));
        }
        b.push_str("</ol>\n");
    }

    b.push_str("<h2 id=\"faithfulness\">Faithfulness</h2>\n");
    match record.extra.get("faithfulness") {
        Some(Value::Object(f)) => b.push_str(&key_values(f, "faithfulness")),
        Some(other) => {
            let _ = writeln!(b, "<p>{}</p>", value(other));
        }
        None => b.push_str("<p class=\"none\">not measured</p>\n"),
    }

    b.push_str("<h2 id=\"timings\">Timings</h2>\n");
    match seconds(record) {
        Some(s) => {
            b.push_str("<table class=\"timings\">\n<thead><tr><th>stage</th><th class=\"num\">seconds</th></tr></thead>\n");
            for (stage, secs) in s {
                let _ = writeln!(
                    b,
                    "<tr><td>{}</td><td class=\"num\">{}</td></tr>",
                    escape(stage),
                    value(secs)
                );
            }
            if let Some(t) = total_seconds(record) {
                let _ = writeln!(
                    b,
                    "<tr><th>total</th><th class=\"num\">{}</th></tr>",
                    number(t, 3)
                );
            }
            b.push_str("</table>\n");
        }
        None => b.push_str("<p class=\"none\">not recorded</p>\n"),
    }

    b.push_str("<h2 id=\"segment\">Segment</h2>\n");
    match record.extra.get("segment") {
        Some(Value::Object(s)) => b.push_str(&key_values(s, "segment")),
        Some(other) => {
            let _ = writeln!(b, "<p>{}</p>", value(other));
        }
        None => b.push_str("<p class=\"none\">the whole video</p>\n"),
    }
    page(&format!("{} · vti report", record.id), &b)
}

/// One line on where the record came from and how long it is.
fn describe_source(record: &Record) -> String {
    let mut parts = Vec::new();
    if let Some(s) = &record.source {
        let mut what = s.kind.as_str().to_string();
        if let Some(p) = &s.path {
            what.push_str(&format!(" {p}"));
        }
        if let Some(split) = &s.split {
            what.push_str(&format!(", {split}"));
        }
        if let Some(e) = &s.episode_id {
            what.push_str(&format!(
                ", episode {}",
                e.as_str().map(String::from).unwrap_or(e.to_string())
            ));
        }
        parts.push(what);
    }
    parts.push(format!("{} actions", record.steps.len()));
    if let Some(e) = &record.events {
        parts.push(format!("{} events", e.len()));
    }
    if let Some(k) = &record.keyframes {
        parts.push(format!("{} keyframes", k.len()));
    }
    parts.join(" · ")
}

fn keyframes_section(b: &mut String, record: &Record, images: &[KeyframeFiles]) {
    b.push_str("<h2 id=\"keyframes\">Keyframes</h2>\n");
    let Some(keyframes) = &record.keyframes else {
        b.push_str("<p class=\"none\">no keyframes (run vti keyframes)</p>\n");
        return;
    };
    b.push_str("<div class=\"keyframes\">\n");
    let closes = record
        .keyframe_events()
        .unwrap_or_else(|_| keyframes.iter().map(|k| k.event).collect());
    for (k, (kf, files)) in keyframes.iter().zip(images).enumerate() {
        b.push_str("<figure class=\"keyframe\">\n<div class=\"pair\">\n");
        for (file, what) in [(&files.image, "view"), (&files.overlay, "with prompts")] {
            if let Some(f) = file {
                let _ = writeln!(
                    b,
                    "<img src=\"{}\" alt=\"keyframe {k}, {what}\">",
                    escape(f)
                );
            }
        }
        if files.image.is_none() && files.overlay.is_none() {
            b.push_str("<p class=\"none\">no image</p>\n");
        }
        b.push_str("</div>\n");
        let event = match closes[k] {
            None => " · start".to_string(),
            Some(e) => match record.events.as_ref().and_then(|events| events.get(e)) {
                Some(ev) => format!(" · end of event {e}: {}", ev.text),
                None => format!(" · end of event {e}"),
            },
        };
        let _ = writeln!(
            b,
            "<figcaption><b>keyframe {k}</b> · step {}{}</figcaption>\n</figure>",
            kf.step,
            escape(&event)
        );
    }
    b.push_str("</div>\n");
}

fn plot_section(b: &mut String, record: &Record, track: Option<&[CameraPoint]>) {
    b.push_str("<h2 id=\"plot\">Path, seen from above</h2>\n");
    let actions = action_path(record);
    let mut lines = Vec::new();
    if !actions.is_empty() {
        lines.push(Line {
            label: format!("pseudo-action path ({} actions)", record.steps.len()),
            class: "action",
            points: actions.clone(),
        });
    }
    if let Some(t) = track {
        lines.push(Line {
            label: format!("tracked camera path ({} frames)", t.len()),
            class: "track",
            points: t.iter().map(|p| [p.pose.t[0], p.pose.t[2]]).collect(),
        });
    }
    let marks: Vec<Mark> = record
        .keyframes
        .iter()
        .flatten()
        .enumerate()
        .filter_map(|(k, kf)| {
            let at = *actions.get(kf.step)?;
            Some(Mark {
                at,
                label: k.to_string(),
                title: format!("keyframe {k}, step {}", kf.step),
            })
        })
        .collect();
    let _ = writeln!(b, "<div class=\"plot\">{}</div>", plot::svg(&lines, &marks));
    b.push_str("<p class=\"legend\">");
    if !actions.is_empty() {
        b.push_str("<span><i class=\"swatch\" style=\"background:#d9480f;opacity:.6\"></i>pseudo-action path (steps' poses)</span>");
    }
    match track {
        Some(t) => {
            let _ = write!(
                b,
                "<span><i class=\"swatch\" style=\"background:#2458c6\"></i>tracked camera path ({} frames)</span>",
                t.len()
            );
        }
        None => b.push_str("<span class=\"none\">no tracked camera path (give report --poses, or a record with camera_path)</span>"),
    }
    b.push_str("<span>● start, ■ end, numbered circles: keyframes</span></p>\n");
}

/// The tracked path against the truth (`vti batch` with a manifest's `truth`): the numbers a
/// reader of `vti eval trajectory` looks at first, and its picture.
fn truth_section(b: &mut String, record: &Record, plot: Option<&str>) {
    let Some(truth) = record.extra.get("truth") else {
        return;
    };
    b.push_str("<h2 id=\"truth\">Against the truth</h2>\n");
    let s = &truth["score"];
    let f = |v: &Value, d: usize| v.as_f64().map(|x| number(x, d)).unwrap_or_else(|| "—".into());
    let legs = |v: &Value| {
        let l: Vec<String> = v
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_f64)
            .map(|d| format!("{d:+.0}"))
            .collect();
        if l.is_empty() { "none".to_string() } else { l.join(" ") }
    };
    let ratio = match (s["estimate_length"].as_f64(), s["length"].as_f64()) {
        (Some(e), Some(t)) if t > 0.0 => format!("{}×", number(e / t, 2)),
        _ => "—".into(),
    };
    let _ = writeln!(
        b,
        "<p class=\"muted\">{} ({}), {} poses paired, aligned {} (scale {})</p>",
        escape(truth["path"].as_str().unwrap_or_default()),
        escape(truth["format"].as_str().unwrap_or_default()),
        s["pairs"],
        escape(s["align"].as_str().unwrap_or_default()),
        f(&s["scale"], 3)
    );
    let h = &s["heading"];
    let rows = [
        ("ATE, RMSE (m)", f(&s["ate"]["rmse"], 3)),
        ("RPE over 1 s, RMSE (m, °)", format!("{}, {}", f(&s["rpe_translation"]["rmse"], 3), f(&s["rpe_rotation_deg"]["rmse"], 2))),
        ("path length, tracked / true", ratio),
        ("yaw error, median / max (°)", format!("{} / {}", f(&h["error_deg"]["median"], 1), f(&h["error_deg"]["max"], 1))),
        ("yaw error at the end (°)", f(&h["final_deg"], 1)),
        ("turns, true (°, left +)", legs(&h["truth_legs_deg"])),
        ("turns, tracked (°, left +)", legs(&h["estimate_legs_deg"])),
    ];
    b.push_str("<table class=\"truth\">\n");
    for (k, v) in rows {
        let _ = writeln!(b, "<tr><th>{}</th><td class=\"num\">{}</td></tr>", escape(k), escape(&v));
    }
    b.push_str("</table>\n");
    if let Some(p) = plot {
        let _ = writeln!(
            b,
            "<p><img class=\"truth-plot\" src=\"{}\" alt=\"the tracked and true paths from above, and their yaws against time\"></p>",
            escape(p)
        );
    }
}

fn events_section(b: &mut String, record: &Record) {
    b.push_str("<h2 id=\"events\">Events</h2>\n");
    let Some(events) = &record.events else {
        b.push_str("<p class=\"none\">no events (run vti keyframes)</p>\n");
        return;
    };
    b.push_str(
        "<table class=\"events\">\n<thead><tr><th class=\"num\">#</th><th>kind</th>\
         <th class=\"num\">count</th><th>steps</th><th class=\"num\">forward (m)</th>\
         <th class=\"num\">turn (°)</th><th class=\"num\">rise (m)</th><th>snippet</th></tr></thead>\n",
    );
    for (k, e) in events.iter().enumerate() {
        let _ = writeln!(
            b,
            "<tr><td class=\"num\">{k}</td><td>{}</td><td class=\"num\">{}</td><td>{}–{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td></tr>",
            escape(&kind_text(e)),
            e.count,
            e.start_step,
            e.end_step,
            number(e.forward_m, 2),
            number(e.turn_deg, 1),
            e.rise_m.map(|r| number(r, 2)).unwrap_or_else(|| "—".into()),
            escape(&e.text)
        );
    }
    b.push_str("</table>\n");
}

/// An event's kind, with a combo's parts (`combo: forward×2 left×3`).
fn kind_text(e: &Event) -> String {
    let name = |k: EventKind| match k {
        EventKind::Forward => "forward",
        EventKind::Left => "left",
        EventKind::Right => "right",
        EventKind::Combo => "combo",
    };
    match &e.parts {
        Some(parts) if e.kind == EventKind::Combo => {
            let p: Vec<String> = parts
                .iter()
                .map(|p| format!("{}×{}", name(p.kind), p.count))
                .collect();
            format!("combo: {}", p.join(" "))
        }
        _ => name(e.kind).to_string(),
    }
}

/// A record's row on the index page.
pub struct Row<'a> {
    /// The record.
    pub record: &'a Record,
    /// Its page, relative to the index.
    pub href: String,
    /// Its thumbnail, relative to the index.
    pub thumb: Option<String>,
}

/// The index page: a summary, one row per record, and the failed items with their reasons.
pub fn index(rows: &[Row], failures: &[Failed], inputs: &[String]) -> String {
    let mut b = String::from("<h1>vti report</h1>\n");
    let events: usize = rows
        .iter()
        .filter_map(|r| r.record.events.as_ref())
        .map(Vec::len)
        .sum();
    let _ = writeln!(
        b,
        "<p class=\"muted\">{} records, {} events, {} failed{}</p>",
        rows.len(),
        events,
        failures.len(),
        if inputs.is_empty() {
            String::new()
        } else {
            format!(" · from {}", escape(&inputs.join(", ")))
        }
    );
    b.push_str(
        "<table class=\"summary\">\n<thead><tr><th></th><th>id</th><th>instruction</th>\
         <th class=\"num\">events</th><th class=\"num\">faithfulness</th>\
         <th class=\"num\">time (s)</th></tr></thead>\n<tbody>\n",
    );
    for r in rows {
        let thumb = match &r.thumb {
            Some(t) => format!(
                "<a href=\"{}\"><img class=\"thumb\" src=\"{}\" alt=\"first keyframe of {}\"></a>",
                escape(&r.href),
                escape(t),
                escape(&r.record.id)
            ),
            None => String::new(),
        };
        let faith = match faithfulness_score(r.record) {
            Some((k, s)) if k == "score" => number(s, 3),
            Some((k, s)) => format!("{} ({})", number(s, 3), escape(&k)),
            None => "—".to_string(),
        };
        let events = match &r.record.events {
            Some(e) => {
                let texts: Vec<&str> = e.iter().map(|e| e.text.as_str()).collect();
                format!(
                    "<span title=\"{}\">{}</span>",
                    escape(&texts.join("; ")),
                    e.len()
                )
            }
            None => "—".to_string(),
        };
        let _ = writeln!(
            b,
            "<tr><td>{thumb}</td><td><a href=\"{}\">{}</a></td><td>{}</td><td class=\"num\">{events}</td>\
             <td class=\"num\">{faith}</td><td class=\"num\">{}</td></tr>",
            escape(&r.href),
            escape(&r.record.id),
            r.record
                .instruction
                .as_deref()
                .map(escape)
                .unwrap_or_else(|| "<span class=\"none\">none</span>".to_string()),
            total_seconds(r.record)
                .map(|t| number(t, 2))
                .unwrap_or_else(|| "—".into())
        );
    }
    b.push_str("</tbody>\n</table>\n");
    b.push_str("<h2 id=\"failures\">Failed items</h2>\n");
    if failures.is_empty() {
        b.push_str("<p class=\"none\">none</p>\n");
    } else {
        b.push_str(
            "<table class=\"failures\">\n<thead><tr><th>item</th><th>error</th></tr></thead>\n",
        );
        for f in failures {
            let _ = writeln!(
                b,
                "<tr><td>{}</td><td class=\"error\">{}</td></tr>",
                escape(&f.item),
                escape(&f.error)
            );
        }
        b.push_str("</table>\n");
    }
    page("vti report", &b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::geometry::Pose;
    use crate::record::Step;
    use serde_json::json;

    fn walk() -> Record {
        let mut r = Record::new("w<1>");
        // Facing -z: forward, forward, left, forward.
        let poses = [
            Pose::from_yaw([0.0, 0.0, 0.0], 0.0),
            Pose::from_yaw([0.0, 0.0, -0.25], 0.0),
            Pose::from_yaw([0.0, 0.0, -0.5], 0.0),
            Pose::from_yaw([0.0, 0.0, -0.5], std::f64::consts::FRAC_PI_2),
        ];
        for (p, a) in poses.iter().zip([
            Action::Forward,
            Action::Forward,
            Action::Left,
            Action::Forward,
        ]) {
            let mut s = Step::new(a);
            s.pose = Some(*p);
            r.steps.push(s);
        }
        r
    }

    #[test]
    fn the_action_path_ends_after_the_last_action() {
        let path = action_path(&walk());
        assert_eq!(path.len(), 5);
        assert_eq!(path[0], [0.0, 0.0]);
        assert_eq!(path[3], [0.0, -0.5]);
        // The last step walks 0.25 m towards -x (facing left of -z).
        assert!(
            (path[4][0] + 0.25).abs() < 1e-12 && (path[4][1] + 0.5).abs() < 1e-12,
            "{path:?}"
        );
        let mut gap = walk();
        gap.steps[1].pose = None;
        assert!(action_path(&gap).is_empty());
    }

    #[test]
    fn timings_and_faithfulness_are_read_generically() {
        let mut r = walk();
        assert_eq!(total_seconds(&r), None);
        assert_eq!(faithfulness_score(&r), None);
        r.extra.insert(
            "batch".into(),
            json!({"seconds": {"track": 1.5, "describe": 0.25, "note": "x"}}),
        );
        r.extra.insert(
            "faithfulness".into(),
            json!({"method": "turns", "turns": 0.75}),
        );
        assert_eq!(total_seconds(&r), Some(1.75));
        assert_eq!(faithfulness_score(&r), Some(("turns".into(), 0.75)));
        r.extra
            .insert("faithfulness".into(), json!({"turns": 0.75, "score": 0.5}));
        assert_eq!(faithfulness_score(&r), Some(("score".into(), 0.5)));
    }

    #[test]
    fn a_record_page_escapes_every_text_and_shows_every_section() {
        let mut r = walk();
        r.instruction = Some("Go <b>left</b> & stop".into());
        r.references = vec!["ref \"one\"".into()];
        r.extra
            .insert("faithfulness".into(), json!({"score": 0.5, "why": "<i>"}));
        r.extra
            .insert("segment".into(), json!({"start_s": 1.0, "end_s": 9.5}));
        let html = record(&r, &[], None, None, &Neighbours::default());
        assert!(!html.contains("previous"));
        let nav = Neighbours {
            previous: Some(("p_1", "p<1>")),
            next: None,
        };
        let linked = record(&r, &[], None, None, &nav);
        assert!(linked.contains("<a href=\"../p_1/index.html\">← previous: p&lt;1&gt;</a>"));
        assert!(html.contains("<h1>w&lt;1&gt;</h1>"));
        assert!(html.contains("Go &lt;b&gt;left&lt;/b&gt; &amp; stop"));
        assert!(html.contains("ref &quot;one&quot;"));
        assert!(html.contains("<td>&lt;i&gt;</td>"));
        assert!(html.contains("<th scope=\"row\">end_s</th><td>9.5</td>"));
        assert!(!html.contains("<b>left"));
        for id in [
            "instruction",
            "keyframes",
            "plot",
            "events",
            "references",
            "faithfulness",
            "timings",
            "segment",
        ] {
            assert!(html.contains(&format!("<h2 id=\"{id}\">")), "{id}");
        }
        assert!(html.contains("<svg"));
        assert!(
            !html.contains("http://")
                || html.matches("http://").count()
                    == html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count()
        );
    }

    #[test]
    fn the_index_lists_records_and_failures() {
        let mut r = walk();
        r.instruction = Some("walk".into());
        r.extra
            .insert("batch".into(), json!({"seconds": {"track": 2.0}}));
        let rows = [Row {
            record: &r,
            href: "records/w_1_/index.html".into(),
            thumb: None,
        }];
        let failed = [Failed {
            item: "bad.mp4".into(),
            error: "cannot decode <x>".into(),
        }];
        let html = index(&rows, &failed, &["in.jsonl".into()]);
        assert!(html.contains("1 records, 0 events, 1 failed · from in.jsonl"));
        assert!(html.contains("<a href=\"records/w_1_/index.html\">w&lt;1&gt;</a>"));
        assert!(html.contains("<td class=\"error\">cannot decode &lt;x&gt;</td>"));
        assert!(html.contains("<td class=\"num\">2</td></tr>"));
    }
}

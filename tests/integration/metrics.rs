//! Metrics against golden numbers from the coco-caption toolkit itself.
//!
//! `tests/fixtures/metrics/` holds our own instruction-like items and tokenizer probes, and the
//! toolkit's outputs for them, written by `scripts/fixtures/make_metric_fixtures.py` (pycocoevalcap 1.2).

use serde_json::Value;
use vti::metrics::corpus::{self, Item};
use vti::metrics::ptb;

fn fixture(name: &str) -> Value {
    let path = format!(
        "{}/tests/fixtures/metrics/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(&path).expect(&path)).expect(&path)
}

/// The fixture items, whitespace-normalised as every reader does.
fn fixture_items() -> Vec<Item> {
    fixture("items.json")
        .as_array()
        .unwrap()
        .iter()
        .map(|i| Item {
            id: i["id"].as_str().unwrap().into(),
            candidate: ptb::normalise_whitespace(i["prediction"].as_str().unwrap()),
            references: i["references"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| ptb::normalise_whitespace(r.as_str().unwrap()))
                .collect(),
            route: None,
        })
        .collect()
}

#[test]
fn tokenizer_matches_the_toolkit() {
    let pairs = fixture("ptb.json");
    let pairs = pairs.as_array().unwrap();
    let inputs: Vec<&str> = pairs.iter().map(|p| p[0].as_str().unwrap()).collect();
    // The toolkit tokenises all captions in one go, so do the same.
    let ours = ptb::tokenize_captions(&inputs);
    for (p, got) in pairs.iter().zip(&ours) {
        assert_eq!(got, p[1].as_str().unwrap(), "input: {}", p[0]);
    }
}

#[test]
fn bleu_rouge_cider_equal_the_toolkit_exactly() {
    let items = fixture_items();
    let golden = fixture("golden.json");
    let report = corpus::evaluate(&items, &corpus::Options::default()).unwrap();
    let c = &golden["corpus"];
    let f = |v: &Value| v.as_f64().unwrap();
    for k in 0..4 {
        assert_eq!(
            report.bleu[k],
            f(&c[format!("BLEU-{}", k + 1)]),
            "corpus BLEU-{}",
            k + 1
        );
    }
    assert_eq!(report.rouge_l, f(&c["ROUGE-L"]));
    assert_eq!(report.cider, f(&c["CIDEr"]));
    for (ours, theirs) in report
        .per_item
        .iter()
        .zip(golden["per_item"].as_array().unwrap())
    {
        assert_eq!(ours.id, theirs["id"].as_str().unwrap());
        for k in 0..4 {
            assert_eq!(
                ours.bleu[k],
                f(&theirs[format!("BLEU-{}", k + 1)]),
                "{} BLEU-{}",
                ours.id,
                k + 1
            );
        }
        assert_eq!(ours.rouge_l, f(&theirs["ROUGE-L"]), "{} ROUGE-L", ours.id);
        assert_eq!(ours.cider, f(&theirs["CIDEr"]), "{} CIDEr", ours.id);
    }
    assert_eq!(report.items, golden["per_item"].as_array().unwrap().len());
}

#[test]
fn meteor_equals_the_jar() {
    let dir = crate::common::meteor_data();
    let cache = crate::common::cache_dir();
    let meteor = vti::metrics::meteor::Meteor::load_with_cache(&dir, Some(&cache)).unwrap();
    let items = fixture_items();
    let (cands, refs) = corpus::tokenize(&items);
    let (score, per_item) = meteor.corpus(&cands, &refs);
    let golden = fixture("golden.json");
    let want = golden["corpus"]["METEOR"].as_f64().unwrap();
    assert!(
        (score - want).abs() <= 1e-6,
        "corpus METEOR {score} vs {want}"
    );
    for ((ours, theirs), item) in per_item
        .iter()
        .zip(golden["per_item"].as_array().unwrap())
        .zip(&items)
    {
        let t = theirs["METEOR"].as_f64().unwrap();
        assert!(
            (ours - t).abs() <= 1e-6,
            "{}: METEOR {ours} vs {t}",
            item.id
        );
    }

    // The normaliser on raw and tokenised lines, against METEOR's own Normalizer.
    let cache = crate::common::cache_dir();
    let res =
        vti::metrics::meteor::resources::Resources::load_with_cache(&dir, Some(&cache)).unwrap();
    for pair in fixture("meteor_norm.json").as_array().unwrap() {
        let (input, want) = (pair[0].as_str().unwrap(), pair[1].as_str().unwrap());
        let got = vti::metrics::meteor::normalize::normalize(input, &res.prefixes).to_lowercase();
        assert_eq!(got, want, "input: {input}");
    }
}

/// VT-GRPO's reward scores a completion as `vti eval` scores the item (the toolkit's golden
/// values, METEOR included) when its CIDEr-D table comes from the same corpus; raw texts are
/// read as the readers read them.
#[test]
fn the_grpo_reward_equals_the_per_item_scores() {
    use vti::train::reward::{Reward, Weights};
    let raw = fixture("items.json");
    let raw = raw.as_array().unwrap();
    let text = |v: &Value| v.as_str().unwrap().to_string();
    let references: Vec<Vec<String>> = raw
        .iter()
        .map(|i| {
            i["references"]
                .as_array()
                .unwrap()
                .iter()
                .map(text)
                .collect()
        })
        .collect();
    let dir = crate::common::meteor_data();
    let cache = crate::common::cache_dir();
    let meteor = vti::metrics::meteor::Meteor::load_with_cache(&dir, Some(&cache)).unwrap();
    let reward = Reward::new(
        &references,
        Some(std::sync::Arc::new(meteor)),
        Weights::default(),
    );
    let golden = fixture("golden.json");
    let f = |v: &Value| v.as_f64().unwrap();
    for ((item, refs), want) in raw
        .iter()
        .zip(&references)
        .zip(golden["per_item"].as_array().unwrap())
    {
        let got = reward.scores(&[text(&item["prediction"])], refs)[0];
        let id = item["id"].as_str().unwrap();
        assert_eq!(got.bleu1, f(&want["BLEU-1"]), "{id} BLEU-1");
        assert_eq!(got.bleu4, f(&want["BLEU-4"]), "{id} BLEU-4");
        assert_eq!(got.rouge_l, f(&want["ROUGE-L"]), "{id} ROUGE-L");
        assert_eq!(got.cider, f(&want["CIDEr"]), "{id} CIDEr");
        assert!(
            (got.meteor - f(&want["METEOR"])).abs() <= 1e-6,
            "{id} METEOR"
        );
        let total = 0.25 * got.bleu1
            + 0.25 * got.bleu4
            + 0.25 * got.meteor
            + 0.2 * got.rouge_l
            + 0.05 * got.cider;
        assert!((reward.rewards(&[text(&item["prediction"])], refs, &[])[0] - total).abs() < 1e-12);
    }
}

/// With events in every record, `vti eval` also reports faithfulness (the mean of each item's
/// score, in the table, the JSON and per item); without them it does not. `--faithfulness` gives
/// the breakdown and scores records that have no references.
#[test]
fn eval_reports_faithfulness_when_records_have_events() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let event = |kind: &str, count: u32| {
        let deg = match kind {
            "left" => 15.0 * count as f64,
            "right" => -15.0 * count as f64,
            _ => 0.0,
        };
        let metres = if kind == "forward" {
            0.25 * count as f64
        } else {
            0.0
        };
        serde_json::json!({"kind": kind, "count": count, "start_step": 0, "end_step": 0,
            "forward_m": metres, "turn_deg": deg, "text": ""})
    };
    let events = serde_json::json!([event("left", 6), event("forward", 8), event("right", 6)]);
    let record = |id: &str, text: &str| {
        serde_json::json!({"vti": 2, "id": id, "instruction": text, "references": ["Go left and right."],
            "action_space": {"forward_m": 0.25, "turn_deg": 15.0}, "events": events})
    };
    let records = [
        // Both turns right: 1.
        record("a", "Turn left, walk two metres, then turn right."),
        // One of two turns on the wrong side: 0.5.
        record("b", "Turn left, then left again."),
        // Both turns left out: 0.
        record("c", "Walk two metres."),
    ];
    let text: String = records.iter().map(|r| format!("{r}\n")).collect();
    std::fs::write(d.join("p.jsonl"), &text).unwrap();
    let table = crate::common::vti(&["eval", "p.jsonl", "--per-item", "items.jsonl"], b"", d).ok();
    assert!(
        table.stdout().contains("Faithful  0.5000"),
        "{}",
        table.stdout()
    );
    assert!(!table.stdout().contains("Direction"), "{}", table.stdout());
    let per_item: Vec<f64> = std::fs::read_to_string(d.join("items.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["Faithful"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert_eq!(per_item, [1.0, 0.5, 0.0]);
    let json = crate::common::vti(
        &["eval", "--format", "json", "--faithfulness", "p.jsonl"],
        b"",
        d,
    )
    .ok();
    let json = &json.records()[0];
    assert_eq!(json["Faithful"], 0.5);
    let f = &json["faithfulness"];
    // 3 right sides of 4 aligned turns; 2 of 6 route turns left out; nothing invented.
    assert_eq!(
        (f["direction"].as_f64(), f["missing"].as_f64()),
        (Some(0.75), Some(2.0 / 6.0))
    );
    assert_eq!(
        (f["invented"].as_f64(), f["exact"].as_f64()),
        (Some(0.0), Some(1.0 / 3.0))
    );
    // Turns under 100 degrees need not be said: "walk two metres" is faithful then.
    let lax = crate::common::vti(&["eval", "--min-turn-deg", "100", "p.jsonl"], b"", d).ok();
    assert!(
        lax.stdout().contains("Faithful  0.8333"),
        "{}",
        lax.stdout()
    );
    // Without references, --faithfulness scores faithfulness alone.
    let bare: String = records
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.as_object_mut().unwrap().remove("references");
            format!("{r}\n")
        })
        .collect();
    std::fs::write(d.join("bare.jsonl"), bare).unwrap();
    let alone = crate::common::vti(&["eval", "--faithfulness", "bare.jsonl"], b"", d).ok();
    assert!(
        alone.stdout().contains("Faithful  0.5000"),
        "{}",
        alone.stdout()
    );
    assert!(
        alone.stdout().contains("Direction 0.7500"),
        "{}",
        alone.stdout()
    );
    assert!(!alone.stdout().contains("BLEU"), "{}", alone.stdout());
    crate::common::vti(&["eval", "bare.jsonl"], b"", d).fails();
    // Without events there is nothing to check against.
    let mut no_events = records[0].clone();
    no_events.as_object_mut().unwrap().remove("events");
    std::fs::write(d.join("q.jsonl"), format!("{no_events}\n{}\n", records[1])).unwrap();
    let out = crate::common::vti(&["eval", "q.jsonl"], b"", d).ok();
    assert!(!out.stdout().contains("Faithful"), "{}", out.stdout());
    let err = crate::common::vti(&["eval", "--faithfulness", "q.jsonl"], b"", d).fails();
    assert!(err.stderr().contains("no events"), "{}", err.stderr());
}

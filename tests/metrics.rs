//! Metrics against golden numbers from the coco-caption toolkit itself.
//!
//! `tests/fixtures/metrics/` holds our own instruction-like items and tokenizer probes, and the
//! toolkit's outputs for them, written by `scripts/make_metric_fixtures.py` (pycocoevalcap 1.2).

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
    let items: Vec<Item> = fixture("items.json")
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
        })
        .collect();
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
    assert_eq!(report.items, 20);
}

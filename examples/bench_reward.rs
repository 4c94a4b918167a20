//! VT-GRPO's reward throughput: completions scored per second, all five metrics, as
//! `vti train grpo` computes them (`scripts/bench/bench_reward.py` runs it beside the METEOR jar).
//!
//! cargo run --release --example bench_reward -- CORPUS.jsonl GROUPS.jsonl METEOR_DIR [CACHE_DIR]
//!
//! CORPUS: one JSON array of reference texts per line (a trajectory each: CIDEr-D's documents).
//! GROUPS: one `{"completions": [...], "references": [...]}` per line. Prints one JSON line.

use std::sync::Arc;
use std::time::Instant;

use vti::metrics::meteor::Meteor;
use vti::train::reward::{Reward, Weights};

fn lines(path: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn texts(v: &serde_json::Value) -> Vec<String> {
    v.as_array()
        .expect("an array of texts")
        .iter()
        .map(|t| t.as_str().expect("a text").to_string())
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [corpus, groups, meteor_dir, rest @ ..] = args.as_slice() else {
        eprintln!("usage: bench_reward CORPUS.jsonl GROUPS.jsonl METEOR_DIR [CACHE_DIR]");
        std::process::exit(2);
    };
    let t0 = Instant::now();
    let cache = rest.first().map(std::path::PathBuf::from);
    let meteor =
        Meteor::load_with_cache(meteor_dir.as_ref(), cache.as_deref()).expect("METEOR's data");
    let corpus: Vec<Vec<String>> = lines(corpus).iter().map(texts).collect();
    let reward = Reward::new(&corpus, Some(Arc::new(meteor)), Weights::default());
    let load_s = t0.elapsed().as_secs_f64();
    let groups = lines(groups);
    let t1 = Instant::now();
    let (mut scored, mut sum) = (0, 0.0);
    for g in &groups {
        let r = reward.rewards(&texts(&g["completions"]), &texts(&g["references"]));
        scored += r.len();
        sum += r.iter().sum::<f64>();
    }
    let seconds = t1.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({"completions": scored, "seconds": seconds, "per_second": scored as f64 / seconds,
                           "load_s": load_s, "mean_reward": sum / scored.max(1) as f64})
    );
}

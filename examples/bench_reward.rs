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

fn lines(path: &str) -> Result<Vec<serde_json::Value>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| format!("{path}:{}: {e}", i + 1)))
        .collect()
}

fn texts(v: &serde_json::Value) -> Result<Vec<String>, String> {
    v.as_array()
        .and_then(|a| a.iter().map(|t| t.as_str().map(String::from)).collect())
        .ok_or_else(|| format!("expected an array of texts, got {v}"))
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench_reward: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [corpus, groups, meteor_dir, rest @ ..] = args.as_slice() else {
        return Err("usage: bench_reward CORPUS.jsonl GROUPS.jsonl METEOR_DIR [CACHE_DIR]".into());
    };
    let t0 = Instant::now();
    let cache = rest.first().map(std::path::PathBuf::from);
    let meteor = Meteor::load_with_cache(meteor_dir.as_ref(), cache.as_deref())
        .map_err(|e| e.to_string())?;
    let corpus: Vec<Vec<String>> = lines(corpus)?.iter().map(texts).collect::<Result<_, _>>()?;
    let reward = Reward::new(&corpus, Some(Arc::new(meteor)), Weights::default());
    let load_s = t0.elapsed().as_secs_f64();
    let groups = lines(groups)?;
    let t1 = Instant::now();
    let (mut scored, mut sum) = (0, 0.0);
    for g in &groups {
        let r = reward.rewards(&texts(&g["completions"])?, &texts(&g["references"])?, &[]);
        scored += r.len();
        sum += r.iter().sum::<f64>();
    }
    let seconds = t1.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({"completions": scored, "seconds": seconds, "per_second": scored as f64 / seconds,
                           "load_s": load_s, "mean_reward": sum / scored.max(1) as f64})
    );
    Ok(())
}

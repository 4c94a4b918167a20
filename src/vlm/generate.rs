//! Decoding: greedy, or seeded sampling with temperature and nucleus (top-p) truncation.

use std::time::Instant;

use candle_core::{Result as CResult, Tensor};

use super::VlmError;
use super::matvec::MAX_ROWS;
use super::model::{Image, Qwen3Vl, Sequence};
use crate::rng::Rng;

/// How tokens are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// 0 or less: greedy; else logits are divided by it before sampling.
    pub temperature: f64,
    /// Sample only from the most likely tokens whose probabilities add up to this.
    pub top_p: f64,
    /// Seeds the sampler.
    pub seed: u64,
    /// The most tokens generated.
    pub max_new_tokens: usize,
    /// Stop tokens are passed over until this many tokens are out (benchmarks use it to decode a
    /// fixed length, as transformers' `min_new_tokens`).
    pub min_new_tokens: usize,
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            temperature: 0.0,
            top_p: 0.9,
            seed: 0,
            max_new_tokens: 150,
            min_new_tokens: 0,
        }
    }
}

/// Picks the next token from `logits` (vocab,).
fn choose(logits: &[f32], s: &Sampling, rng: &mut Rng) -> u32 {
    let argmax = || {
        logits
            .iter()
            .enumerate()
            .fold(
                (0, f32::NEG_INFINITY),
                |b, (i, &v)| if v > b.1 { (i, v) } else { b },
            )
            .0 as u32
    };
    if s.temperature <= 0.0 {
        return argmax();
    }
    let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
    let mut p: Vec<(u32, f64)> = logits
        .iter()
        .enumerate()
        .map(|(i, &v)| (i as u32, ((v as f64 - max) / s.temperature).exp()))
        .collect();
    p.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let total: f64 = p.iter().map(|x| x.1).sum();
    // The nucleus: the most likely tokens up to the one that brings the mass to top_p.
    let (mut mass, mut keep) = (0.0, 0);
    for (_, q) in &p {
        keep += 1;
        mass += q / total;
        if mass >= s.top_p {
            break;
        }
    }
    let kept = &p[..keep];
    let sum: f64 = kept.iter().map(|x| x.1).sum();
    let mut u = rng.unit() * sum;
    for &(id, q) in kept {
        if u < q {
            return id;
        }
        u -= q;
    }
    kept[kept.len() - 1].0
}

/// Where the time of one answer went.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timing {
    /// Tokens of the prompt (image tokens included).
    pub prompt_tokens: usize,
    /// Seconds of the prefill: the vision tower, the prompt through the decoder and the first
    /// token's logits.
    pub prefill_s: f64,
    /// Tokens fed back one at a time after the first.
    pub decoded: usize,
    /// Seconds of those steps.
    pub decode_s: f64,
}

/// An answer and its timing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Generated {
    /// The answer's tokens, without the stop token.
    pub tokens: Vec<u32>,
    /// Each token's log-probability under the model (its softmax at temperature 1, whatever
    /// the sampling), as training computes it: VT-GRPO's "old" policy.
    pub logprobs: Vec<f32>,
    /// Where the time went.
    pub timing: Timing,
}

/// The log-probability of `token` under `logits` (vocab,).
fn logprob(logits: &[f32], token: u32) -> f32 {
    let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    logits[token as usize] - max - super::elementwise::sum_exp(logits, max).ln() as f32
}

/// A prompt the model has read, ready to decode.
pub struct Prefilled {
    seq: Sequence,
    /// The first answer token's logits.
    logits: Vec<f32>,
    timing: Timing,
    /// Which of the sampler's streams for `Sampling::seed` this answer draws from (0 for a
    /// record's answer; `0..G` for a group of rollouts of one prompt).
    stream: u64,
}

impl Prefilled {
    /// `n` answers to the same prompt, drawing from streams `0..n`: the prompt is read once and
    /// its KV cache copied, so each answer goes on from it on its own.
    pub fn fork(self, n: usize) -> Result<Vec<Prefilled>, VlmError> {
        let mut out = Vec::with_capacity(n);
        for stream in 1..n as u64 {
            out.push(Prefilled {
                seq: self.seq.fork()?,
                logits: self.logits.clone(),
                timing: self.timing,
                stream,
            });
        }
        if n > 0 {
            out.insert(0, self);
        }
        Ok(out)
    }
}

/// The sampler of stream `stream` for `seed` (stream 0 is the seed's own).
fn sampler(seed: u64, stream: u64) -> Rng {
    Rng::new(seed.wrapping_add(stream.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
}

/// Reads the prompt `ids` with `images` (`after_block` hooks the vision tower, for VTMod) and
/// keeps its KV cache for [`decode`]; refuses a prompt whose answer could run past the model's
/// positions.
pub fn prefill(
    model: &mut Qwen3Vl,
    ids: &[u32],
    images: &[Image],
    after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
    sampling: &Sampling,
) -> Result<Prefilled, VlmError> {
    let limit = model.config().text_config.max_position_embeddings;
    let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
    let (_, delta) = model.positions(ids, &grids)?;
    let last = ids.len() as i64 + delta + sampling.max_new_tokens as i64;
    if let Some(limit) = limit
        && last > limit as i64
    {
        return Err(VlmError::Input(format!(
            "the prompt ({} tokens, positions up to {}) and {} new tokens exceed the model's \
             max_position_embeddings of {limit}",
            ids.len(),
            ids.len() as i64 + delta,
            sampling.max_new_tokens
        )));
    }
    let start = Instant::now();
    let logits = model.prefill(ids, images, after_block, false)?;
    let logits: Vec<f32> = logits.flatten_all()?.to_vec1()?;
    let mut seq = model.take_sequence();
    seq.cache.reserve(sampling.max_new_tokens)?;
    Ok(Prefilled {
        seq,
        logits,
        timing: Timing {
            prompt_tokens: ids.len(),
            prefill_s: start.elapsed().as_secs_f64(),
            ..Timing::default()
        },
        stream: 0,
    })
}

/// One answer being decoded.
struct Decoding {
    seq: Sequence,
    row: Vec<f32>,
    sampling: Sampling,
    rng: Rng,
    out: Generated,
    done: bool,
}

/// Decodes the answers to `prompts` together: each step feeds every unfinished answer its next
/// token in passes of at most [`MAX_ROWS`] rows (so that each row's sums are the ones it gets
/// alone), until each has `max_new_tokens` or reaches one of `stop`. Every answer is sampled with
/// its own generator, seeded by `sampling.seed` and its stream, so the answers do not depend on
/// their company.
pub fn decode(
    model: &mut Qwen3Vl,
    prompts: Vec<Prefilled>,
    sampling: &Sampling,
    stop: &[u32],
) -> Result<Vec<Generated>, VlmError> {
    decode_each(
        model,
        prompts.into_iter().map(|p| (p, *sampling)).collect(),
        stop,
    )
}

/// [`decode`] with each prompt's own sampling (`vti serve` decodes requests that ask for
/// different temperatures, seeds and lengths together); each answer is the one it gets alone.
pub fn decode_each(
    model: &mut Qwen3Vl,
    prompts: Vec<(Prefilled, Sampling)>,
    stop: &[u32],
) -> Result<Vec<Generated>, VlmError> {
    let mut all: Vec<Decoding> = prompts
        .into_iter()
        .map(|(p, sampling)| Decoding {
            seq: p.seq,
            row: p.logits,
            sampling,
            rng: sampler(sampling.seed, p.stream),
            out: Generated {
                tokens: Vec::new(),
                logprobs: Vec::new(),
                timing: p.timing,
            },
            done: false,
        })
        .collect();
    let start = Instant::now();
    loop {
        let mut feed: Vec<(usize, u32)> = Vec::new();
        for (i, d) in all.iter_mut().enumerate().filter(|(_, d)| !d.done) {
            let s = d.sampling;
            let token = choose(&d.row, &s, &mut d.rng);
            let stopped = stop.contains(&token) && d.out.tokens.len() >= s.min_new_tokens;
            if !stopped {
                d.out.tokens.push(token);
                d.out.logprobs.push(logprob(&d.row, token));
            }
            if stopped || d.out.tokens.len() >= s.max_new_tokens {
                d.done = true;
                d.out.timing.decode_s = start.elapsed().as_secs_f64();
                d.seq = Sequence::default();
            } else {
                feed.push((i, token));
            }
        }
        if feed.is_empty() {
            break;
        }
        for pass in feed.chunks(MAX_ROWS) {
            let tokens: Vec<u32> = pass.iter().map(|&(_, t)| t).collect();
            let mut seqs: Vec<&mut Sequence> = all
                .iter_mut()
                .enumerate()
                .filter(|(i, _)| pass.iter().any(|&(j, _)| j == *i))
                .map(|(_, d)| &mut d.seq)
                .collect();
            let rows: Vec<Vec<f32>> = model.step_rows(&tokens, &mut seqs)?.to_vec2()?;
            for (&(i, _), row) in pass.iter().zip(rows) {
                all[i].row = row;
                all[i].out.timing.decoded += 1;
            }
        }
    }
    Ok(all.into_iter().map(|d| d.out).collect())
}

/// `group` sampled answers to `ids` with `images` (VT-GRPO's rollouts): the prompt's vision
/// tower and prefill run once, the answers are decoded together, answer `i` drawing from
/// sampler stream `i`; each is what prefilling alone and decoding from stream `i` gives.
pub fn rollouts(
    model: &mut Qwen3Vl,
    ids: &[u32],
    images: &[Image],
    after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
    sampling: &Sampling,
    stop: &[u32],
    group: usize,
) -> Result<Vec<Generated>, VlmError> {
    let p = prefill(model, ids, images, after_block, sampling)?;
    decode(model, p.fork(group)?, sampling, stop)
}

/// Generates an answer to `ids` with `images`: up to `max_new_tokens` tokens, ending before the
/// first of `stop` (once `min_new_tokens` are out). `after_block` hooks the vision tower (VTMod).
pub fn generate(
    model: &mut Qwen3Vl,
    ids: &[u32],
    images: &[Image],
    after_block: &mut dyn FnMut(usize, Tensor) -> CResult<Tensor>,
    sampling: &Sampling,
    stop: &[u32],
) -> Result<Generated, VlmError> {
    Ok(rollouts(model, ids, images, after_block, sampling, stop, 1)?.remove(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tokens_logprob_is_its_log_softmax() {
        let l = logprob(&[0.0, 3f32.ln()], 1);
        assert!((l - 0.75f32.ln()).abs() < 1e-6);
        assert!((logprob(&[1000.0, 0.0], 0)).abs() < 1e-6);
    }

    #[test]
    fn greedy_takes_the_best_and_sampling_stays_in_the_nucleus() {
        let logits = [0.0f32, 3.0, 2.9, -5.0];
        let greedy = Sampling::default();
        assert_eq!(choose(&logits, &greedy, &mut Rng::new(1)), 1);
        let s = Sampling {
            temperature: 1.0,
            top_p: 0.9,
            ..greedy
        };
        let mut rng = Rng::new(7);
        let picks: Vec<u32> = (0..400).map(|_| choose(&logits, &s, &mut rng)).collect();
        // Tokens 1 and 2 hold about 0.95 of the mass together, so 0 and 3 are cut.
        assert!(picks.iter().all(|&t| t == 1 || t == 2));
        assert!(picks.contains(&1) && picks.contains(&2));
        let again: Vec<u32> = {
            let mut rng = Rng::new(7);
            (0..400).map(|_| choose(&logits, &s, &mut rng)).collect()
        };
        assert_eq!(picks, again, "the same seed gives the same tokens");
        let narrow = Sampling { top_p: 0.1, ..s };
        assert!((0..50).all(|_| choose(&logits, &narrow, &mut rng) == 1));
    }
}

//! BLEU-1…4 as the toolkit's `Bleu(4)` computes them ("closest" reference length).

use super::ngrams::{Counts, N};
use super::numpy::py_pow;

const TINY: f64 = 1e-15;
const SMALL: f64 = 1e-9;

/// The sufficient statistics of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Candidate length in words.
    pub testlen: usize,
    /// The reference length closest to it (ties: the shorter).
    pub reflen: usize,
    /// Candidate n-grams per order.
    pub guess: [usize; N],
    /// Clipped matches per order.
    pub correct: [usize; N],
}

/// Statistics of a candidate against its references, all given as n-gram counts.
pub fn stats(candidate: &Counts, references: &[&Counts]) -> Stats {
    let testlen = candidate.len;
    let reflen = references
        .iter()
        .map(|r| r.len)
        .min_by_key(|&l| (l.abs_diff(testlen), l))
        .unwrap_or(0);
    let mut guess = [0; N];
    for (k, g) in guess.iter_mut().enumerate() {
        *g = (testlen + 1).saturating_sub(k + 1);
    }
    let mut correct = [0; N];
    for (g, k, n) in &candidate.items {
        // Clipped by the most any one reference has.
        let most = references.iter().map(|r| r.get(g)).max().unwrap_or(0);
        correct[*k as usize] += most.min(*n) as usize;
    }
    Stats {
        testlen,
        reflen,
        guess,
        correct,
    }
}

fn score(testlen: f64, reflen: f64, guess: &[usize; N], correct: &[usize; N]) -> [f64; N] {
    let mut out = [0.0; N];
    let mut bleu = 1.0f64;
    for k in 0..N {
        bleu *= (correct[k] as f64 + TINY) / (guess[k] as f64 + SMALL);
        out[k] = py_pow(bleu, 1.0 / (k as f64 + 1.0));
    }
    let ratio = (testlen + TINY) / (reflen + SMALL);
    if ratio < 1.0 {
        for o in &mut out {
            *o *= (1.0 - 1.0 / ratio).exp();
        }
    }
    out
}

/// BLEU-1…4 of one candidate on its own (the toolkit's per-item values).
pub fn sentence(s: &Stats) -> [f64; N] {
    score(s.testlen as f64, s.reflen as f64, &s.guess, &s.correct)
}

/// Corpus BLEU-1…4 from summed statistics (not a mean of sentence scores).
pub fn corpus(all: &[Stats]) -> [f64; N] {
    let (mut testlen, mut reflen) = (0usize, 0usize);
    let (mut guess, mut correct) = ([0usize; N], [0usize; N]);
    for s in all {
        testlen += s.testlen;
        reflen += s.reflen;
        for k in 0..N {
            guess[k] += s.guess[k];
            correct[k] += s.correct[k];
        }
    }
    score(testlen as f64, reflen as f64, &guess, &correct)
}

#[cfg(test)]
mod tests {
    use super::super::ngrams::Vocab;
    use super::*;

    fn stats_of(c: &str, refs: &[&str]) -> Stats {
        let mut v = Vocab::default();
        let c = Counts::new(&v.sentence(c));
        let refs: Vec<Counts> = refs.iter().map(|r| Counts::new(&v.sentence(r))).collect();
        stats(&c, &refs.iter().collect::<Vec<_>>())
    }

    #[test]
    fn exact_match_scores_one_and_brevity_is_penalised() {
        let b = sentence(&stats_of(
            "walk to the door and stop",
            &["walk to the door and stop"],
        ));
        for v in b {
            assert!((v - 1.0).abs() < 1e-9, "{b:?}");
        }
        let short = sentence(&stats_of(
            "walk to the door",
            &["walk to the door and stop"],
        ));
        assert!(short[0] < 0.75 && short[0] > 0.5, "{short:?}");
    }

    #[test]
    fn counts_are_clipped_by_the_best_single_reference() {
        let s = stats_of("the the the the", &["the cat", "the the dog"]);
        assert_eq!(s.correct[0], 2);
        assert_eq!(s.guess, [4, 3, 2, 1]);
        // Closest reference length to 4 among 2 and 3 is 3.
        assert_eq!(s.reflen, 3);
        // Ties go to the shorter reference.
        assert_eq!(stats_of("a b c", &["a b c d", "a b"]).reflen, 2);
    }
}

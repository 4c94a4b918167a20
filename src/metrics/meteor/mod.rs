//! METEOR 1.5, natively, as the coco-caption toolkit runs it (`-l en -norm`, default "rank"
//! parameters: α 0.85, β 0.2, γ 0.6, δ 0.75; module weights 1.0 0.6 0.8 0.6 for exact, stem,
//! synonym and paraphrase matches).
//!
//! Each candidate is aligned with each of its references and keeps the statistics of the best
//! one; the item score is computed from those statistics, and the corpus score from their sums
//! (not a mean of item scores), as the jar's `EVAL` does. The synonym and paraphrase data are
//! read from a folder the caller names (pycocoevalcap's `meteor/`, or vti's data directory; see
//! [`resources`]).
//!
//! Dependencies point one way: `align` uses `resources`, which uses `normalize`; both use
//! `hash`.

pub mod align;
pub mod hash;
pub mod normalize;
pub mod resources;

use std::path::Path;

use rustc_hash::{FxHashMap, FxHashSet};

use align::{Alignment, Line, SynonymPairs, Word};
use resources::{Paraphrases, Resources};

use super::MetricsError;

const ALPHA: f64 = 0.85;
const BETA: f64 = 0.2;
const GAMMA: f64 = 0.6;
const DELTA: f64 = 0.75;
const WEIGHTS: [f64; 4] = [1.0, 0.6, 0.8, 0.6];

/// METEOR's sufficient statistics (what the jar prints for a `SCORE` line).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    test_length: f64,
    reference_length: f64,
    test_function_words: f64,
    reference_function_words: f64,
    test_content: [f64; 4],
    reference_content: [f64; 4],
    test_function: [f64; 4],
    reference_function: [f64; 4],
    chunks: f64,
    test_word_matches: f64,
    reference_word_matches: f64,
}

impl Stats {
    fn from_alignment(a: &Alignment) -> Stats {
        let f = |x: [usize; 4]| x.map(|v| v as f64);
        let sum = |a: &[usize; 4], b: &[usize; 4]| a.iter().chain(b).sum::<usize>() as f64;
        Stats {
            test_length: a.len1 as f64,
            reference_length: a.len2 as f64,
            test_function_words: a.function1 as f64,
            reference_function_words: a.function2 as f64,
            test_content: f(a.content1),
            reference_content: f(a.content2),
            test_function: f(a.functional1),
            reference_function: f(a.functional2),
            chunks: a.chunks as f64,
            test_word_matches: sum(&a.content1, &a.functional1),
            reference_word_matches: sum(&a.content2, &a.functional2),
        }
    }

    fn test_total(&self) -> f64 {
        (0..4)
            .map(|i| self.test_content[i] + self.test_function[i])
            .fold(0.0, |s, x| s + x)
    }

    fn reference_total(&self) -> f64 {
        (0..4)
            .map(|i| self.reference_content[i] + self.reference_function[i])
            .fold(0.0, |s, x| s + x)
    }

    fn is_perfect(&self) -> bool {
        self.test_total() == self.test_length
            && self.reference_total() == self.reference_length
            && self.chunks == 1.0
    }

    /// The METEOR score of these statistics.
    pub fn score(&self) -> f64 {
        let twl = DELTA * (self.test_length - self.test_function_words)
            + (1.0 - DELTA) * self.test_function_words;
        let rwl = DELTA * (self.reference_length - self.reference_function_words)
            + (1.0 - DELTA) * self.reference_function_words;
        // Four separate passes, in the jar's order, so the sums round the same way.
        let (mut twm, mut rwm) = (0.0, 0.0);
        for (c, w) in self.test_content.iter().zip(WEIGHTS) {
            twm += c * w * DELTA;
        }
        for (c, w) in self.reference_content.iter().zip(WEIGHTS) {
            rwm += c * w * DELTA;
        }
        for (f, w) in self.test_function.iter().zip(WEIGHTS) {
            twm += f * w * (1.0 - DELTA);
        }
        for (f, w) in self.reference_function.iter().zip(WEIGHTS) {
            rwm += f * w * (1.0 - DELTA);
        }
        let precision = twm / twl;
        let recall = rwm / rwl;
        let fmean = 1.0 / ((1.0 - ALPHA) / precision + ALPHA / recall);
        let frag = if self.is_perfect() {
            0.0
        } else {
            self.chunks / ((self.test_word_matches + self.reference_word_matches) / 2.0)
        };
        let penalty = GAMMA * frag.powf(BETA);
        let score = fmean * (1.0 - penalty);
        if score.is_nan() { 0.0 } else { score.max(0.0) }
    }

    /// Adds another item's statistics; a perfect item's single chunk is not counted, as in the jar.
    pub fn add(&mut self, o: &Stats) {
        self.test_length += o.test_length;
        self.reference_length += o.reference_length;
        self.test_function_words += o.test_function_words;
        self.reference_function_words += o.reference_function_words;
        for i in 0..4 {
            self.test_content[i] += o.test_content[i];
            self.reference_content[i] += o.reference_content[i];
            self.test_function[i] += o.test_function[i];
            self.reference_function[i] += o.reference_function[i];
        }
        if !o.is_perfect() {
            self.chunks += o.chunks;
        }
        self.test_word_matches += o.test_word_matches;
        self.reference_word_matches += o.reference_word_matches;
    }
}

/// A loaded METEOR scorer.
pub struct Meteor {
    res: Resources,
    stemmer: rust_stemmers::Stemmer,
}

impl Meteor {
    /// Loads METEOR's data from the folder `dir` (pycocoevalcap's `meteor/`), building its
    /// compact tables in memory (seconds: see [`Meteor::load_with_cache`]).
    pub fn load(dir: &Path) -> Result<Meteor, MetricsError> {
        Meteor::load_with_cache(dir, None)
    }

    /// Loads METEOR's data from the folder `dir`, keeping the compact forms of its tables in
    /// the folder `cache` so that later loads map them instead of building them; `None` builds
    /// them in memory.
    pub fn load_with_cache(dir: &Path, cache: Option<&Path>) -> Result<Meteor, MetricsError> {
        Ok(Meteor {
            res: Resources::load_with_cache(dir, cache)?,
            stemmer: align::stemmer(),
        })
    }

    fn prepare(&self, s: &str) -> String {
        normalize::normalize(s.trim(), &self.res.prefixes).to_lowercase()
    }

    /// Normalised candidate and references, as the jar prepares a `SCORE` line.
    fn prepare_item(&self, candidate: &str, references: &[String]) -> (String, Vec<String>) {
        let cand = self.prepare(&candidate.replace("|||", "").replace("  ", " "));
        (cand, references.iter().map(|r| self.prepare(r)).collect())
    }

    fn best(
        &self,
        cand: &str,
        refs: &[String],
        words: &FxHashMap<&str, Word>,
        synonyms: &SynonymPairs,
        table: &Paraphrases,
    ) -> Stats {
        let line = |s: &str| {
            let w = s.split_whitespace().filter_map(|w| words.get(w)).collect();
            Line::new(w, table)
        };
        let candidate = line(cand);
        let mut best: Option<(f64, Stats)> = None;
        for r in refs {
            let s = Stats::from_alignment(&align::align(&candidate, &line(r), synonyms));
            let score = s.score();
            if best.as_ref().is_none_or(|(b, _)| score > *b) {
                best = Some((score, s));
            }
        }
        best.map(|(_, s)| s).unwrap_or_default()
    }

    /// Statistics of prepared items against their best references, with the paraphrase table
    /// cut down to the words that occur in them.
    fn stats_of(&self, prepared: &[(String, Vec<String>)]) -> Vec<Stats> {
        let distinct: FxHashSet<&str> = prepared
            .iter()
            .flat_map(|(c, r)| {
                c.split_whitespace()
                    .chain(r.iter().flat_map(|x| x.split_whitespace()))
            })
            .collect();
        // Only entries made of these words can ever match.
        let corpus: Vec<&str> = distinct.iter().copied().collect();
        let table = self.res.paraphrases.table(Some(&corpus));
        let looked_up =
            crate::parallel::map(&corpus, |w| Word::new(w, &self.res, &table, &self.stemmer));
        let mut words: FxHashMap<&str, Word> = corpus.iter().copied().zip(looked_up).collect();
        let synonyms = SynonymPairs::new(words.values_mut());
        crate::parallel::map(prepared, |(c, r)| {
            self.best(c, r, &words, &synonyms, &table)
        })
    }

    /// The statistics of a tokenised candidate against its best reference.
    pub fn stats(&self, candidate: &str, references: &[String]) -> Stats {
        let prepared = [self.prepare_item(candidate, references)];
        self.stats_of(&prepared).pop().unwrap_or_default()
    }

    /// Corpus METEOR (from summed statistics) and item scores of tokenised texts.
    pub fn corpus(&self, candidates: &[String], references: &[Vec<String>]) -> (f64, Vec<f64>) {
        let pairs: Vec<(&String, &Vec<String>)> = candidates.iter().zip(references).collect();
        let prepared = crate::parallel::map(&pairs, |(c, r)| self.prepare_item(c, r));
        let stats = self.stats_of(&prepared);
        let mut total = Stats::default();
        for s in &stats {
            total.add(s);
        }
        (total.score(), stats.iter().map(Stats::score).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(len: f64, matched: f64, chunks: f64) -> Stats {
        Stats {
            test_length: len,
            reference_length: len,
            test_content: [matched, 0.0, 0.0, 0.0],
            reference_content: [matched, 0.0, 0.0, 0.0],
            chunks,
            test_word_matches: matched,
            reference_word_matches: matched,
            ..Stats::default()
        }
    }

    #[test]
    fn perfect_matches_have_no_fragmentation_penalty() {
        assert_eq!(stats(5.0, 5.0, 1.0).score(), 1.0);
        // Same words in two chunks: penalty γ·(2/5)^β.
        let s = stats(5.0, 5.0, 2.0).score();
        assert!(
            (s - (1.0 - 0.6 * (2.0f64 / 5.0).powf(0.2))).abs() < 1e-12,
            "{s}"
        );
        // Nothing matched: 0, not NaN.
        assert_eq!(stats(5.0, 0.0, 0.0).score(), 0.0);
        assert_eq!(Stats::default().score(), 0.0);
    }

    #[test]
    fn the_corpus_sums_statistics_and_skips_perfect_items_chunks() {
        let mut total = Stats::default();
        total.add(&stats(4.0, 4.0, 1.0));
        total.add(&stats(6.0, 3.0, 2.0));
        assert_eq!(
            (total.test_length, total.chunks, total.test_word_matches),
            (10.0, 2.0, 7.0)
        );
        // Not the mean of the item scores.
        let mean = (stats(4.0, 4.0, 1.0).score() + stats(6.0, 3.0, 2.0).score()) / 2.0;
        assert!((total.score() - mean).abs() > 1e-3);
    }
}

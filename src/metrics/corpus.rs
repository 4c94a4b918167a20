//! Scoring a corpus the way the coco-caption toolkit's `COCOEvalCap` does.
//!
//! One candidate per item, one or more references. All references are tokenised together, then
//! all candidates, as the toolkit does; BLEU is aggregated from summed statistics, ROUGE-L and
//! CIDEr-D are numpy means of the item scores, CIDEr's document frequencies come from the
//! evaluated references.

use serde::Serialize;

use super::MetricsError;
use super::ngrams::{Counts, Overlay, Vocab};
use super::{bleu, cider, meteor, numpy, ptb, rouge, spice};

/// One item to score: a candidate and its references, as raw text.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    /// Identifier, echoed in per-item scores.
    pub id: String,
    /// The generated instruction.
    pub candidate: String,
    /// Human references (at least one).
    pub references: Vec<String>,
    /// The trajectory's route, when the input record has events and an action space: what
    /// [`super::faithfulness`] reads the instruction against.
    pub route: Option<Vec<crate::route::Move>>,
}

/// A corpus-level score, or why there is none (never a 0 in its place).
#[derive(Debug, Clone)]
pub enum Score {
    /// The value.
    Value(f64),
    /// Not computed, with the reason.
    Unavailable(MetricsError),
}

impl Score {
    /// The value, if any.
    pub fn value(&self) -> Option<f64> {
        match self {
            Score::Value(v) => Some(*v),
            Score::Unavailable(_) => None,
        }
    }
}

/// Scores of one item.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ItemScores {
    /// The item's id.
    pub id: String,
    /// BLEU-1…4.
    pub bleu: [f64; 4],
    /// METEOR, when available.
    pub meteor: Option<f64>,
    /// ROUGE-L.
    pub rouge_l: f64,
    /// CIDEr-D.
    pub cider: f64,
    /// SPICE, when available.
    pub spice: Option<f64>,
}

/// Corpus scores.
#[derive(Debug, Clone)]
pub struct Report {
    /// Number of items.
    pub items: usize,
    /// BLEU-1…4.
    pub bleu: [f64; 4],
    /// METEOR.
    pub meteor: Score,
    /// ROUGE-L.
    pub rouge_l: f64,
    /// CIDEr-D.
    pub cider: f64,
    /// SPICE.
    pub spice: Score,
    /// Per-item scores, in input order.
    pub per_item: Vec<ItemScores>,
}

/// Where METEOR comes from.
pub enum MeteorSource {
    /// METEOR's data folder (pycocoevalcap's `meteor/`), loaded while the other metrics are
    /// computed.
    Data {
        /// The data folder.
        dir: std::path::PathBuf,
        /// The folder for the compact forms of its tables (see
        /// [`meteor::Meteor::load_with_cache`]); `None` builds them in memory.
        cache: Option<std::path::PathBuf>,
    },
    /// A scorer loaded before (to reuse it across evaluations).
    Loaded(std::sync::Arc<meteor::Meteor>),
}

/// How to evaluate beyond the defaults.
pub struct Options {
    /// METEOR's data or a loaded scorer, or why METEOR cannot run.
    pub meteor: Result<MeteorSource, MetricsError>,
    /// SPICE's jar and Java, or why SPICE cannot run.
    pub spice: Result<spice::Setup, MetricsError>,
    /// Cut texts to this many words before SPICE (the authors' protocol: 100, 150 for RxR).
    pub max_words: Option<usize>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            meteor: Err(MetricsError::NotRequested("METEOR")),
            spice: Err(MetricsError::NotRequested("SPICE")),
            max_words: None,
        }
    }
}

/// Tokenises candidates and references as the toolkit does: (candidates, references per item).
pub fn tokenize(items: &[Item]) -> (Vec<String>, Vec<Vec<String>>) {
    let flat: Vec<&str> = items
        .iter()
        .flat_map(|i| i.references.iter().map(String::as_str))
        .collect();
    let cands: Vec<&str> = items.iter().map(|i| i.candidate.as_str()).collect();
    let ref_toks = ptb::tokenize_captions(&flat);
    let cand_toks = ptb::tokenize_captions(&cands);
    let mut toks = ref_toks.into_iter();
    let refs = items
        .iter()
        .map(|i| toks.by_ref().take(i.references.len()).collect())
        .collect();
    (cand_toks, refs)
}

/// Scores a corpus; `None` when it is empty.
pub fn evaluate(items: &[Item], opts: &Options) -> Option<Report> {
    if items.is_empty() {
        return None;
    }
    std::thread::scope(|scope| {
        // METEOR's data take a while to load: do it alongside the other metrics.
        let meteor = match &opts.meteor {
            Ok(MeteorSource::Data { dir, cache }) => Pending::Loading(scope.spawn(|| {
                meteor::Meteor::load_with_cache(dir, cache.as_deref()).map(std::sync::Arc::new)
            })),
            Ok(MeteorSource::Loaded(m)) => Pending::Ready(Ok(m.clone())),
            Err(why) => Pending::Ready(Err(why.clone())),
        };
        Some(evaluate_with(items, opts, meteor))
    })
}

/// METEOR's scorer, or why there is none, possibly still being loaded.
enum Pending<'s> {
    Ready(Loaded),
    Loading(std::thread::ScopedJoinHandle<'s, Loaded>),
}

/// A loaded METEOR scorer, or why there is none.
type Loaded = Result<std::sync::Arc<meteor::Meteor>, MetricsError>;

impl Pending<'_> {
    fn get(self) -> Loaded {
        match self {
            Pending::Ready(r) => r,
            Pending::Loading(h) => h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)),
        }
    }
}

fn evaluate_with(items: &[Item], opts: &Options, meteor: Pending<'_>) -> Report {
    let (cands, refs) = tokenize(items);
    // METEOR needs only the tokens: it runs beside the other metrics.
    let (meteor, mut report) = std::thread::scope(|s| {
        let meteor = s.spawn(|| meteor.get().map(|m| m.corpus(&cands, &refs)));
        let report = score_ngram_metrics(items, &cands, &refs);
        (
            meteor
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p)),
            report,
        )
    });
    report.meteor = match meteor {
        Ok((corpus, scores)) => {
            for (p, s) in report.per_item.iter_mut().zip(scores) {
                p.meteor = Some(s);
            }
            Score::Value(corpus)
        }
        Err(why) => Score::Unavailable(why),
    };
    report.spice = match &opts.spice {
        Ok(setup) => match spice::score(setup, &cands, &refs, opts.max_words) {
            Ok((mean, scores)) => {
                for (p, s) in report.per_item.iter_mut().zip(scores) {
                    p.spice = s;
                }
                Score::Value(mean)
            }
            Err(why) => Score::Unavailable(why),
        },
        Err(why) => Score::Unavailable(why.clone()),
    };
    report
}

/// BLEU, ROUGE-L and CIDEr-D of tokenised items (METEOR and SPICE left unavailable).
fn score_ngram_metrics(items: &[Item], cands: &[String], refs: &[Vec<String>]) -> Report {
    let mut vocab = Vocab::default();
    let cand_words: Vec<Vec<u32>> = cands.iter().map(|c| vocab.sentence(c)).collect();
    let ref_words: Vec<Vec<Vec<u32>>> = refs
        .iter()
        .map(|r| r.iter().map(|s| vocab.sentence(s)).collect())
        .collect();
    let ref_counts: Vec<Vec<Counts>> =
        crate::parallel::map(&ref_words, |r| r.iter().map(|w| Counts::new(w)).collect());
    let indices: Vec<usize> = (0..items.len()).collect();
    // BLEU and ROUGE-L do not need CIDEr's document frequencies: they are scored while the
    // table is built.
    let (df, mut scored) = std::thread::scope(|s| {
        let df = s.spawn(|| cider::DocumentFrequency::from_counts(vocab, &ref_counts));
        let scored = crate::parallel::map(&indices, |&i| {
            let c = Counts::new(&cand_words[i]);
            let rc: Vec<&Counts> = ref_counts[i].iter().collect();
            let rw: Vec<&str> = refs[i].iter().map(String::as_str).collect();
            let s = bleu::stats(&c, &rc);
            let scores = ItemScores {
                id: items[i].id.clone(),
                bleu: bleu::sentence(&s),
                meteor: None,
                rouge_l: rouge::sentence(&cands[i], &rw),
                cider: 0.0,
                spice: None,
            };
            (s, scores, c)
        });
        (
            df.join().unwrap_or_else(|p| std::panic::resume_unwind(p)),
            scored,
        )
    });
    let cider_scores = crate::parallel::map(&indices, |&i| {
        let rc: Vec<&Counts> = ref_counts[i].iter().collect();
        cider::score(&scored[i].2, &rc, &df)
    });
    for ((_, scores, _), c) in scored.iter_mut().zip(cider_scores) {
        scores.cider = c;
    }
    let (stats, per_item): (Vec<bleu::Stats>, Vec<ItemScores>) =
        scored.into_iter().map(|(s, scores, _)| (s, scores)).unzip();
    let rouge_l = numpy::mean(&per_item.iter().map(|s| s.rouge_l).collect::<Vec<_>>());
    let cider = numpy::mean(&per_item.iter().map(|s| s.cider).collect::<Vec<_>>());
    Report {
        items: items.len(),
        bleu: bleu::corpus(&stats),
        // Set by the caller.
        meteor: Score::Unavailable(MetricsError::NotRequested("METEOR")),
        rouge_l,
        cider,
        spice: Score::Unavailable(MetricsError::NotRequested("SPICE")),
        per_item,
    }
}

/// Scores of one tokenised candidate for a training reward, with a supplied CIDEr document
/// frequency table (e.g. over the whole training corpus).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sentence {
    /// BLEU-1…4 (the toolkit's per-item values).
    pub bleu: [f64; 4],
    /// ROUGE-L.
    pub rouge_l: f64,
    /// CIDEr-D.
    pub cider: f64,
}

/// Scores one already tokenised candidate against tokenised references.
pub fn score_sentence(
    candidate: &str,
    references: &[&str],
    df: &cider::DocumentFrequency,
) -> Sentence {
    let mut vocab = Overlay::new(&df.vocab);
    let cw = vocab.sentence(candidate);
    let rw: Vec<Vec<u32>> = references.iter().map(|r| vocab.sentence(r)).collect();
    let c = Counts::new(&cw);
    let rc: Vec<Counts> = rw.iter().map(|w| Counts::new(w)).collect();
    let rc: Vec<&Counts> = rc.iter().collect();
    Sentence {
        bleu: bleu::sentence(&bleu::stats(&c, &rc)),
        rouge_l: rouge::sentence(candidate, references),
        cider: cider::score(&c, &rc, df),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(id: &str, c: &str, r: &[&str]) -> Item {
        Item {
            route: None,
            id: id.into(),
            candidate: c.into(),
            references: r.iter().map(|s| s.to_string()).collect(),
        }
    }

    #[test]
    fn references_are_tokenised_per_item_in_order() {
        let items = [
            item("a", "Go, now!", &["Walk.", "Don't stop."]),
            item("b", "Turn (left).", &["Stop."]),
        ];
        let (c, r) = tokenize(&items);
        assert_eq!(c, ["go now", "turn -lrb- left -rrb-"]);
        assert_eq!(r, [vec!["walk", "do n't stop"], vec!["stop"]]);
    }

    #[test]
    fn empty_corpus_has_no_report_and_sentence_scores_use_the_given_table() {
        assert!(evaluate(&[], &Options::default()).is_none());
        let df = cider::DocumentFrequency::new(vec![
            vec!["walk to the door"],
            vec!["turn left"],
            vec!["stop"],
        ]);
        let s = score_sentence("walk to the door", &["walk to the door"], &df);
        assert!((s.bleu[3] - 1.0).abs() < 1e-9 && s.rouge_l == 1.0 && s.cider > 0.0);
    }
}

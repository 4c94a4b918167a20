//! VT-GRPO's reward: a weighted sum of the metrics `vti eval` gives each item (BLEU-1, BLEU-4,
//! METEOR, ROUGE-L, CIDEr-D) of a completion against its trajectory's references.
//!
//! Texts are tokenised as in evaluation (the PTB tokenizer); CIDEr-D's document frequencies come
//! from the training corpus, one document per trajectory, as the authors compute them; METEOR's
//! resources are loaded once and every group of completions is scored in one call. The authors
//! run the Java METEOR per sample and fall back to a unigram F-mean without Java; here the
//! native port is the only METEOR (`vti train grpo` refuses to run without its data unless
//! METEOR's weight is 0). Beyond the paper, [`Extras`] adds a length window and turn
//! faithfulness.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::metrics::cider::DocumentFrequency;
use crate::metrics::corpus::score_sentence;
use crate::metrics::meteor::Meteor;
use crate::metrics::{faithfulness, ptb};
use crate::route::Move;

/// How much each metric counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    /// BLEU-1.
    pub bleu1: f64,
    /// BLEU-4.
    pub bleu4: f64,
    /// METEOR.
    pub meteor: f64,
    /// ROUGE-L.
    pub rouge_l: f64,
    /// CIDEr-D (on its 0–10 scale, hence the small weight).
    pub cider: f64,
}

impl Default for Weights {
    /// The authors' training script's weights.
    fn default() -> Self {
        Weights {
            bleu1: 0.25,
            bleu4: 0.25,
            meteor: 0.25,
            rouge_l: 0.20,
            cider: 0.05,
        }
    }
}

/// Terms of the reward beyond the paper's, both off by default.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Extras {
    /// A length window: no penalty inside it, else the authors' (unused) length penalty.
    pub length: Option<LengthWindow>,
    /// The weight of faithfulness ([`faithfulness::assess`] against the record's route).
    pub faithfulness: f64,
    /// Route turns of at least this many degrees must be said (for faithfulness).
    pub min_turn_deg: f64,
}

impl Extras {
    /// Whether any extra term is on.
    pub fn any(&self) -> bool {
        self.length.is_some() || self.faithfulness != 0.0
    }
}

/// Instructions of `lo..=hi` words are not penalised; shorter ones get −weight·(lo − n)/lo,
/// longer ones −weight·min((n − hi)/hi, 1) (the authors' function has 25, 40 and 0.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LengthWindow {
    /// The fewest words.
    pub lo: usize,
    /// The most words.
    pub hi: usize,
    /// The largest penalty.
    pub weight: f64,
}

impl LengthWindow {
    /// The penalty (0 or negative) of an instruction of `words` words.
    pub fn penalty(&self, words: usize) -> f64 {
        let (n, lo, hi) = (words as f64, self.lo.max(1) as f64, self.hi.max(1) as f64);
        if n < lo {
            -self.weight * (lo - n) / lo
        } else if n > hi {
            -self.weight * ((n - hi) / hi).min(1.0)
        } else {
            0.0
        }
    }
}

/// One completion's metrics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Scores {
    /// BLEU-1.
    pub bleu1: f64,
    /// BLEU-4.
    pub bleu4: f64,
    /// METEOR (0 when the reward has no METEOR).
    pub meteor: f64,
    /// ROUGE-L.
    pub rouge_l: f64,
    /// CIDEr-D.
    pub cider: f64,
}

impl Scores {
    /// The weighted sum.
    pub fn total(&self, w: &Weights) -> f64 {
        w.bleu1 * self.bleu1
            + w.bleu4 * self.bleu4
            + w.meteor * self.meteor
            + w.rouge_l * self.rouge_l
            + w.cider * self.cider
    }
}

/// The reward of completions against references.
pub struct Reward {
    df: DocumentFrequency,
    meteor: Option<Arc<Meteor>>,
    /// The weights of the metrics.
    pub weights: Weights,
    /// The terms beyond the paper's.
    pub extras: Extras,
}

impl Reward {
    /// A reward whose CIDEr-D document frequencies come from `corpus`: the references of each
    /// training trajectory (raw texts), one document per trajectory.
    pub fn new(corpus: &[Vec<String>], meteor: Option<Arc<Meteor>>, weights: Weights) -> Reward {
        let documents: Vec<Vec<String>> = corpus.iter().map(|refs| tokenize(refs)).collect();
        let df = DocumentFrequency::new(
            documents
                .iter()
                .map(|d| d.iter().map(String::as_str).collect::<Vec<_>>()),
        );
        Reward {
            df,
            meteor,
            weights,
            extras: Extras::default(),
        }
    }

    /// The metrics of each completion against `references` (raw texts), as `vti eval` gives
    /// them per item with this document-frequency table. An empty completion is scored as ".",
    /// as the authors do; without references every score is 0.
    pub fn scores(&self, completions: &[String], references: &[String]) -> Vec<Scores> {
        if references.is_empty() {
            return vec![Scores::default(); completions.len()];
        }
        let completions: Vec<String> = completions
            .iter()
            .map(|c| {
                if c.trim().is_empty() {
                    ".".into()
                } else {
                    ptb::normalise_whitespace(c)
                }
            })
            .collect();
        let cands = ptb::tokenize_captions(&completions);
        let refs = tokenize(references);
        let r: Vec<&str> = refs.iter().map(String::as_str).collect();
        let meteor = match &self.meteor {
            Some(m) => m.corpus(&cands, &vec![refs.clone(); cands.len()]).1,
            _ => vec![0.0; cands.len()],
        };
        cands
            .iter()
            .zip(meteor)
            .map(|(c, meteor)| {
                let s = score_sentence(c, &r, &self.df);
                Scores {
                    bleu1: s.bleu[0],
                    bleu4: s.bleu[3],
                    meteor,
                    rouge_l: s.rouge_l,
                    cider: s.cider,
                }
            })
            .collect()
    }

    /// The reward of each completion: the weighted metrics (see [`Reward::scores`]) and the
    /// extra terms, turn faithfulness against `events`.
    pub fn rewards(
        &self,
        completions: &[String],
        references: &[String],
        route: &[Move],
    ) -> Vec<f64> {
        self.scores(completions, references)
            .iter()
            .zip(completions)
            .map(|(s, c)| s.total(&self.weights) + self.extra(c, route))
            .collect()
    }

    /// The extra terms of `completion`.
    pub fn extra(&self, completion: &str, route: &[Move]) -> f64 {
        let e = &self.extras;
        let length = e
            .length
            .map_or(0.0, |w| w.penalty(completion.split_whitespace().count()));
        let turns = if e.faithfulness == 0.0 {
            0.0
        } else {
            let opts = faithfulness::Options {
                min_turn_deg: e.min_turn_deg,
                ..faithfulness::Options::default()
            };
            e.faithfulness * faithfulness::assess(completion, route, &opts).score()
        };
        length + turns
    }
}

/// Raw texts as `vti eval` reads and tokenises them.
fn tokenize(texts: &[String]) -> Vec<String> {
    let texts: Vec<String> = texts.iter().map(|t| ptb::normalise_whitespace(t)).collect();
    ptb::tokenize_captions(&texts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texts(t: &[&str]) -> Vec<String> {
        t.iter().map(|s| s.to_string()).collect()
    }

    /// The reward follows the references (the exact reference scores highest), is the weighted
    /// sum of its metrics, takes an empty completion as ".", and CIDEr-D weighs n-grams by the
    /// corpus: a phrase every trajectory uses counts for nothing.
    #[test]
    fn rewards_follow_the_references_and_the_corpus() {
        let corpus = vec![
            texts(&[
                "Walk past the sofa and stop at the door.",
                "Go to the door.",
            ]),
            texts(&["Turn left at the table, then stop."]),
            texts(&["Walk up the stairs and stop."]),
        ];
        let reward = Reward::new(&corpus, None, Weights::default());
        let refs = &corpus[0];
        let got = reward.scores(
            &texts(&["Walk past the sofa and stop at the door.", "Turn left.", ""]),
            refs,
        );
        assert!((got[0].bleu4 - 1.0).abs() < 1e-6);
        assert_eq!(got[0].rouge_l, 1.0);
        assert!(got[0].cider > got[1].cider && got[1].bleu1 < got[0].bleu1);
        assert_eq!(got[2], reward.scores(&texts(&["."]), refs)[0]);
        let w = Weights::default();
        let total =
            0.25 * got[1].bleu1 + 0.25 * got[1].bleu4 + 0.20 * got[1].rouge_l + 0.05 * got[1].cider;
        assert!((got[1].total(&w) - total).abs() < 1e-12);
        let r = reward.rewards(
            &texts(&["Walk past the sofa and stop at the door.", "Turn left."]),
            refs,
            &[],
        );
        assert!(r[0] > r[1]);
        // "stop" is in every trajectory: its CIDEr-D weight is zero.
        assert_eq!(reward.scores(&texts(&["stop"]), refs)[0].cider, 0.0);
        assert_eq!(reward.scores(&texts(&["stop"]), &[]), [Scores::default()]);
    }

    #[test]
    fn the_extra_terms_follow_the_length_and_the_turns() {
        let w = LengthWindow {
            lo: 25,
            hi: 40,
            weight: 0.3,
        };
        assert_eq!(w.penalty(30), 0.0);
        assert!((w.penalty(20) + 0.3 * 5.0 / 25.0).abs() < 1e-12);
        assert!((w.penalty(50) + 0.3 * 10.0 / 40.0).abs() < 1e-12);
        assert_eq!(w.penalty(200), -0.3);
        let mut reward = Reward::new(&[texts(&["Turn left."])], None, Weights::default());
        let route = [Move::Turn(90.0)];
        let refs = texts(&["Turn left."]);
        let plain = reward.rewards(&texts(&["Turn right."]), &refs, &route);
        reward.extras = Extras {
            length: Some(LengthWindow {
                lo: 3,
                hi: 10,
                weight: 0.3,
            }),
            faithfulness: 0.5,
            min_turn_deg: 30.0,
        };
        let got = reward.rewards(&texts(&["Turn right.", "Turn left."]), &refs, &route);
        // "Turn right." is one word short and states the wrong turn.
        assert!((got[0] - (plain[0] - 0.3 / 3.0)).abs() < 1e-12);
        assert!(got[1] - got[0] > 0.5);
    }
}

//! CIDEr-D as the toolkit's `Cider` computes it (σ = 6, ×10, bigram-count length penalty).

use std::collections::{HashMap, HashSet};

use super::ngrams::{Counts, N, NGram};
use super::numpy::{self, py_pow};

const SIGMA: f64 = 6.0;

/// Document frequencies of reference n-grams and the log of the number of documents.
///
/// The toolkit builds this from the evaluated corpus (each item's references are one document);
/// a training reward may instead supply one built over the whole training corpus.
#[derive(Debug, Clone, Default)]
pub struct DocumentFrequency {
    df: HashMap<Box<str>, f64>,
    documents: usize,
}

fn key(g: &NGram, buf: &mut String) {
    buf.clear();
    for (i, w) in g.iter().filter(|w| !w.is_empty()).enumerate() {
        if i > 0 {
            buf.push(' ');
        }
        buf.push_str(w);
    }
}

impl DocumentFrequency {
    /// Counts, for each n-gram, the documents (reference sets) in which it occurs.
    pub fn new<'a, I, R>(documents: I) -> DocumentFrequency
    where
        I: IntoIterator<Item = R>,
        R: IntoIterator<Item = &'a str>,
    {
        let mut out = DocumentFrequency::default();
        let mut buf = String::new();
        for refs in documents {
            out.documents += 1;
            let mut seen: HashSet<Box<str>> = HashSet::new();
            for r in refs {
                for (g, _, _) in Counts::new(r).items {
                    key(&g, &mut buf);
                    if !seen.contains(buf.as_str()) {
                        seen.insert(buf.as_str().into());
                    }
                }
            }
            for g in seen {
                *out.df.entry(g).or_insert(0.0) += 1.0;
            }
        }
        out
    }

    /// Number of documents.
    pub fn documents(&self) -> usize {
        self.documents
    }

    fn get(&self, g: &NGram, buf: &mut String) -> f64 {
        key(g, buf);
        self.df.get(buf.as_str()).copied().unwrap_or(0.0)
    }
}

struct Vector<'a> {
    weights: [Vec<(NGram<'a>, f64)>; N],
    index: [HashMap<NGram<'a>, usize>; N],
    norm: [f64; N],
    length: f64,
}

fn vectorise<'a>(
    c: &Counts<'a>,
    df: &DocumentFrequency,
    ref_len: f64,
    buf: &mut String,
) -> Vector<'a> {
    let mut v = Vector {
        weights: Default::default(),
        index: Default::default(),
        norm: [0.0; N],
        length: 0.0,
    };
    let mut length = 0u64;
    for (g, n, tf) in &c.items {
        let d = df.get(g, buf).max(1.0).ln();
        let w = *tf as f64 * (ref_len - d);
        v.index[*n].insert(*g, v.weights[*n].len());
        v.weights[*n].push((*g, w));
        v.norm[*n] += py_pow(w, 2.0);
        if *n == 1 {
            length += *tf as u64;
        }
    }
    for x in &mut v.norm {
        *x = x.sqrt();
    }
    v.length = length as f64;
    v
}

fn similarity(h: &Vector, r: &Vector) -> [f64; N] {
    let delta = h.length - r.length;
    let mut val = [0.0f64; N];
    for n in 0..N {
        for (g, wh) in &h.weights[n] {
            let wr = r.index[n].get(g).map_or(0.0, |&i| r.weights[n][i].1);
            val[n] += wh.min(wr) * wr;
        }
        if h.norm[n] != 0.0 && r.norm[n] != 0.0 {
            val[n] /= h.norm[n] * r.norm[n];
        }
        val[n] *= py_pow(
            std::f64::consts::E,
            -py_pow(delta, 2.0) / (2.0 * py_pow(SIGMA, 2.0)),
        );
    }
    val
}

/// CIDEr-D of one tokenised candidate against its tokenised references, with the given
/// document frequencies.
pub fn sentence(candidate: &str, references: &[&str], df: &DocumentFrequency) -> f64 {
    let ref_len = (df.documents as f64).ln();
    let mut buf = String::new();
    let h = vectorise(&Counts::new(candidate), df, ref_len, &mut buf);
    let mut score = [0.0f64; N];
    for r in references {
        let rv = vectorise(&Counts::new(r), df, ref_len, &mut buf);
        let s = similarity(&h, &rv);
        for n in 0..N {
            score[n] += s[n];
        }
    }
    let mut avg = numpy::mean(&score);
    avg /= references.len() as f64;
    avg * 10.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn document_frequency_counts_each_ngram_once_per_document() {
        let df = DocumentFrequency::new(vec![vec!["a b a", "a c"], vec!["a"]]);
        let mut buf = String::new();
        assert_eq!(df.documents(), 2);
        assert_eq!(df.get(&["a", "", "", ""], &mut buf), 2.0);
        assert_eq!(df.get(&["a", "b", "", ""], &mut buf), 1.0);
        assert_eq!(df.get(&["z", "", "", ""], &mut buf), 0.0);
    }

    #[test]
    fn matches_score_higher_than_mismatches() {
        let docs = vec![
            vec!["walk to the door"],
            vec!["turn left at the stairs"],
            vec!["stop by the bed"],
        ];
        let df = DocumentFrequency::new(docs.clone());
        let good = sentence("walk to the door", &docs[0], &df);
        let bad = sentence("stop by the bed", &docs[0], &df);
        assert!(good > 1.0 && bad == 0.0, "{good} {bad}");
        // A single document gives zero weights everywhere (log 1 = 0), hence 0.
        let one = DocumentFrequency::new(vec![vec!["walk to the door"]]);
        assert_eq!(
            sentence("walk to the door", &["walk to the door"], &one),
            0.0
        );
    }
}

//! CIDEr-D as the toolkit's `Cider` computes it (σ = 6, ×10, bigram-count length penalty).

use rustc_hash::FxHashMap as HashMap;

use super::ngrams::{Counts, N, NGram, Overlay, Vocab};
use super::numpy::{self, py_pow};

const SIGMA: f64 = 6.0;

/// Document frequencies of reference n-grams and the number of documents.
///
/// The toolkit builds this from the evaluated corpus (each item's references are one document);
/// a training reward may instead supply one built over the whole training corpus.
#[derive(Debug, Clone, Default)]
pub struct DocumentFrequency {
    pub(crate) vocab: Vocab,
    /// Per n-gram: its document frequency and its weight for a term frequency of 1.
    df: HashMap<NGram, Entry>,
    /// The weight of an n-gram in no document.
    unseen: Weight,
    documents: usize,
}

/// What the table knows of an n-gram.
#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    documents: u32,
    /// While counting: the last document that counted the n-gram.
    last: u32,
    weight: Weight,
}

/// An n-gram's inverse document frequency, `ln(documents) - ln(max(df, 1))`, and its square
/// (the weight and squared weight of an n-gram seen once), computed once per n-gram.
#[derive(Debug, Clone, Copy, Default)]
struct Weight {
    idf: f64,
    idf_squared: f64,
}

impl Weight {
    fn new(ref_len: f64, df: f64) -> Weight {
        let idf = ref_len - df.max(1.0).ln();
        Weight {
            idf,
            idf_squared: py_pow(idf, 2.0),
        }
    }
}

impl DocumentFrequency {
    /// Builds the table from tokenised reference sets, one set per document.
    pub fn new<'a, I, R>(documents: I) -> DocumentFrequency
    where
        I: IntoIterator<Item = R>,
        R: IntoIterator<Item = &'a str>,
    {
        let mut vocab = Vocab::default();
        let docs: Vec<Vec<Counts>> = documents
            .into_iter()
            .map(|refs| {
                refs.into_iter()
                    .map(|r| Counts::new(&vocab.sentence(r)))
                    .collect()
            })
            .collect();
        DocumentFrequency::from_counts(vocab, &docs)
    }

    /// Builds the table from reference sets already counted with `vocab`'s ids.
    pub(crate) fn from_counts(vocab: Vocab, documents: &[Vec<Counts>]) -> DocumentFrequency {
        let occurrences: usize = documents.iter().flatten().map(|r| r.items.len()).sum();
        let mut df: HashMap<NGram, Entry> = HashMap::default();
        // Most reference n-grams recur across a corpus: a quarter of the occurrences is usually
        // room enough, and the table grows if not.
        df.reserve(occurrences / 4);
        for (d, refs) in documents.iter().enumerate() {
            let d = d as u32 + 1;
            for (g, _, _) in refs.iter().flat_map(|r| &r.items) {
                let e = df.entry(*g).or_default();
                if e.last != d {
                    e.documents += 1;
                    e.last = d;
                }
            }
        }
        let ref_len = (documents.len() as f64).ln();
        for e in df.values_mut() {
            e.weight = Weight::new(ref_len, e.documents as f64);
        }
        DocumentFrequency {
            vocab,
            df,
            unseen: Weight::new(ref_len, 0.0),
            documents: documents.len(),
        }
    }

    fn weight(&self, g: &NGram) -> Weight {
        self.df.get(g).map_or(self.unseen, |e| e.weight)
    }

    /// Number of documents.
    pub fn documents(&self) -> usize {
        self.documents
    }
}

/// TF-IDF weights of a sentence's n-grams, in the order of its [`Counts`] (the order the toolkit
/// iterates its dictionaries in), with the norm per order and the length (bigram count).
struct Vector {
    weights: Vec<f64>,
    norm: [f64; N],
    length: f64,
}

fn vectorise(c: &Counts, df: &DocumentFrequency) -> Vector {
    let mut v = Vector {
        weights: Vec::with_capacity(c.items.len()),
        norm: [0.0; N],
        length: 0.0,
    };
    let mut length = 0u64;
    for (g, n, tf) in &c.items {
        let idf = df.weight(g);
        let w = *tf as f64 * idf.idf;
        v.weights.push(w);
        v.norm[*n as usize] += if *tf == 1 {
            idf.idf_squared
        } else {
            py_pow(w, 2.0)
        };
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

fn similarity((hc, h): (&Counts, &Vector), (rc, r): (&Counts, &Vector)) -> [f64; N] {
    let delta = h.length - r.length;
    let mut val = [0.0f64; N];
    for ((g, n, _), wh) in hc.items.iter().zip(&h.weights) {
        let wr = rc.position(g).map_or(0.0, |i| r.weights[i]);
        val[*n as usize] += wh.min(wr) * wr;
    }
    let penalty = py_pow(
        std::f64::consts::E,
        -py_pow(delta, 2.0) / (2.0 * py_pow(SIGMA, 2.0)),
    );
    for ((v, hn), rn) in val.iter_mut().zip(h.norm).zip(r.norm) {
        if hn != 0.0 && rn != 0.0 {
            *v /= hn * rn;
        }
        *v *= penalty;
    }
    val
}

/// CIDEr-D of a candidate against its references, counted with the ids of `df`'s vocabulary.
pub(crate) fn score(candidate: &Counts, references: &[&Counts], df: &DocumentFrequency) -> f64 {
    let h = vectorise(candidate, df);
    let mut total = [0.0f64; N];
    for r in references {
        let s = similarity((candidate, &h), (r, &vectorise(r, df)));
        for n in 0..N {
            total[n] += s[n];
        }
    }
    let mut avg = numpy::mean(&total);
    avg /= references.len() as f64;
    avg * 10.0
}

/// CIDEr-D of one tokenised candidate against tokenised references with the given document
/// frequencies (words the table has never seen simply have document frequency 0).
pub fn sentence(candidate: &str, references: &[&str], df: &DocumentFrequency) -> f64 {
    let mut vocab = Overlay::new(&df.vocab);
    let c = Counts::new(&vocab.sentence(candidate));
    let refs: Vec<Counts> = references
        .iter()
        .map(|r| Counts::new(&vocab.sentence(r)))
        .collect();
    score(&c, &refs.iter().collect::<Vec<_>>(), df)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn document_frequency_counts_each_ngram_once_per_document() {
        let df = DocumentFrequency::new(vec![vec!["a b a", "a c"], vec!["a"]]);
        let id = |w: &str| df.vocab.get(w).unwrap();
        assert_eq!(df.documents(), 2);
        assert_eq!(df.df[&[id("a"), 0, 0, 0]].documents, 2);
        assert_eq!(df.df[&[id("a"), id("b"), 0, 0]].documents, 1);
        // In both documents: no weight; in one: ln 2.
        assert_eq!(df.weight(&[id("a"), 0, 0, 0]).idf, 0.0);
        assert_eq!(df.weight(&[id("b"), 0, 0, 0]).idf, 2f64.ln());
        assert!(!df.df.contains_key(&[id("b"), id("c"), 0, 0]));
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
        // Words unknown to the table still match each other.
        let unseen = sentence("open the red gate", &["open the red gate"], &df);
        assert!(unseen > 1.0, "{unseen}");
        // A single document gives zero weights everywhere (log 1 = 0), hence 0.
        let one = DocumentFrequency::new(vec![vec!["walk to the door"]]);
        assert_eq!(
            sentence("walk to the door", &["walk to the door"], &one),
            0.0
        );
    }
}

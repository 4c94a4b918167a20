//! Words as numbers and the n-gram counts of a sentence, as the toolkit's `precook` counts them.

use rustc_hash::FxHashMap as HashMap;

/// Highest n-gram order of BLEU and CIDEr.
pub const N: usize = 4;

/// An n-gram of 1 to 4 word ids; unused slots are 0 (ids start at 1).
pub type NGram = [u32; N];

/// Assigns each distinct word a number, so n-grams hash and compare cheaply.
#[derive(Debug, Clone, Default)]
pub struct Vocab {
    ids: HashMap<Box<str>, u32>,
}

impl Vocab {
    /// The id of `word`, assigning a new one if needed.
    pub fn intern(&mut self, word: &str) -> u32 {
        if let Some(&id) = self.ids.get(word) {
            return id;
        }
        let id = self.ids.len() as u32 + 1;
        self.ids.insert(word.into(), id);
        id
    }

    /// The ids of the words of a sentence (`str.split()`).
    pub fn sentence(&mut self, s: &str) -> Vec<u32> {
        s.split_whitespace().map(|w| self.intern(w)).collect()
    }

    /// The id of `word` if it has one.
    pub fn get(&self, word: &str) -> Option<u32> {
        self.ids.get(word).copied()
    }

    /// Number of words.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether no word has an id yet.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// A vocabulary extended, for one use, with words it does not know, without copying it.
pub struct Overlay<'v, 'w> {
    base: &'v Vocab,
    extra: HashMap<&'w str, u32>,
}

impl<'v, 'w> Overlay<'v, 'w> {
    /// Starts an overlay on `base`.
    pub fn new(base: &'v Vocab) -> Self {
        Overlay {
            base,
            extra: HashMap::default(),
        }
    }

    /// The ids of the words of a sentence, new words getting ids past the base's.
    pub fn sentence(&mut self, s: &'w str) -> Vec<u32> {
        s.split_whitespace()
            .map(|w| match self.base.get(w) {
                Some(id) => id,
                None => {
                    let next = (self.base.len() + self.extra.len()) as u32 + 1;
                    *self.extra.entry(w).or_insert(next)
                }
            })
            .collect()
    }
}

/// The n-gram counts of a sentence in first-occurrence order (unigrams first, then bigrams, …),
/// the order the toolkit's dictionaries iterate in; floating-point sums depend on it.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// (n-gram, order - 1, count) in first-occurrence order.
    pub items: Vec<(NGram, usize, u32)>,
    index: HashMap<NGram, usize>,
    /// Number of words.
    pub len: usize,
}

impl Counts {
    /// Counts the n-grams of a sentence given as word ids.
    pub fn new(words: &[u32]) -> Counts {
        let mut c = Counts {
            items: Vec::with_capacity(4 * words.len()),
            index: HashMap::default(),
            len: words.len(),
        };
        c.index.reserve(4 * words.len());
        for k in 1..=N {
            for w in words.windows(k) {
                let mut g: NGram = [0; N];
                g[..k].copy_from_slice(w);
                match c.index.get(&g) {
                    Some(&i) => c.items[i].2 += 1,
                    None => {
                        c.index.insert(g, c.items.len());
                        c.items.push((g, k - 1, 1));
                    }
                }
            }
        }
        c
    }

    /// Where an n-gram is in `items`.
    pub fn position(&self, g: &NGram) -> Option<usize> {
        self.index.get(g).copied()
    }

    /// The count of an n-gram (0 if absent).
    pub fn get(&self, g: &NGram) -> u32 {
        self.index.get(g).map_or(0, |&i| self.items[i].2)
    }
}

//! Counting the n-grams of a tokenised sentence the way the toolkit's `precook` does.

use std::collections::HashMap;

/// Highest n-gram order of BLEU and CIDEr.
pub const N: usize = 4;

/// An n-gram of 1 to 4 words (unused slots are empty).
pub type NGram<'a> = [&'a str; N];

/// The n-gram counts of a sentence in first-occurrence order (unigrams first, then bigrams, …),
/// which is the order the toolkit's dictionaries iterate in; floating-point sums depend on it.
#[derive(Debug, Clone, Default)]
pub struct Counts<'a> {
    /// (n-gram, order - 1, count) in first-occurrence order.
    pub items: Vec<(NGram<'a>, usize, u32)>,
    index: HashMap<NGram<'a>, usize>,
    /// Number of words.
    pub len: usize,
}

impl<'a> Counts<'a> {
    /// Counts the n-grams of the whitespace-split words of `s` (`str.split()`).
    pub fn new(s: &'a str) -> Counts<'a> {
        let words: Vec<&str> = s.split_whitespace().collect();
        let mut c = Counts {
            items: Vec::new(),
            index: HashMap::new(),
            len: words.len(),
        };
        for k in 1..=N {
            for w in words.windows(k) {
                let mut g: NGram = [""; N];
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

    /// The count of an n-gram (0 if absent).
    pub fn get(&self, g: &NGram<'a>) -> u32 {
        self.index.get(g).map_or(0, |&i| self.items[i].2)
    }
}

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
///
/// A corpus holds thousands of these, so they are kept small: the index is an open-addressing
/// table of positions in `items`, not a map of its own keys.
#[derive(Debug, Clone, Default)]
pub struct Counts {
    /// (n-gram, order - 1, count) in first-occurrence order.
    pub items: Vec<(NGram, u32, u32)>,
    /// Positions in `items` (`EMPTY`: a free slot); the length is a power of two.
    slots: Vec<u32>,
    /// Number of words.
    pub len: usize,
}

const EMPTY: u32 = u32::MAX;

fn slot_hash(g: &NGram) -> usize {
    let mut h = 0u64;
    for &x in g {
        h = (h.rotate_left(5) ^ x as u64).wrapping_mul(0x517C_C1B7_2722_0A95);
    }
    (h ^ h >> 32) as usize
}

impl Counts {
    /// Counts the n-grams of a sentence given as word ids.
    pub fn new(words: &[u32]) -> Counts {
        let most = (1..=N)
            .map(|k| (words.len() + 1).saturating_sub(k))
            .sum::<usize>();
        let mut c = Counts {
            items: Vec::with_capacity(most),
            // At most half full.
            slots: vec![EMPTY; (2 * most).next_power_of_two().max(8)],
            len: words.len(),
        };
        let mask = c.slots.len() - 1;
        for k in 1..=N {
            for w in words.windows(k) {
                let mut g: NGram = [0; N];
                g[..k].copy_from_slice(w);
                let mut i = slot_hash(&g) & mask;
                loop {
                    match c.slots[i] {
                        EMPTY => {
                            c.slots[i] = c.items.len() as u32;
                            c.items.push((g, k as u32 - 1, 1));
                            break;
                        }
                        at if c.items[at as usize].0 == g => {
                            c.items[at as usize].2 += 1;
                            break;
                        }
                        _ => i = (i + 1) & mask,
                    }
                }
            }
        }
        c
    }

    /// Where an n-gram is in `items`.
    pub fn position(&self, g: &NGram) -> Option<usize> {
        let mask = self.slots.len().checked_sub(1)?;
        let mut i = slot_hash(g) & mask;
        loop {
            match self.slots[i] {
                EMPTY => return None,
                at if self.items[at as usize].0 == *g => return Some(at as usize),
                _ => i = (i + 1) & mask,
            }
        }
    }

    /// The count of an n-gram (0 if absent).
    pub fn get(&self, g: &NGram) -> u32 {
        self.position(g).map_or(0, |i| self.items[i].2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_keep_first_occurrence_order_and_find_every_ngram() {
        let words = [1, 2, 1, 2, 3, 1, 2];
        let c = Counts::new(&words);
        let order: Vec<(NGram, u32, u32)> = c.items.iter().take(4).copied().collect();
        assert_eq!(
            order,
            [
                ([1, 0, 0, 0], 0, 3),
                ([2, 0, 0, 0], 0, 3),
                ([3, 0, 0, 0], 0, 1),
                ([1, 2, 0, 0], 1, 3)
            ]
        );
        assert_eq!(c.items.len(), 3 + 4 + 5 + 4);
        for (g, _, n) in &c.items {
            assert_eq!(c.get(g), *n);
        }
        assert_eq!(c.get(&[2, 1, 2, 3]), 1);
        assert_eq!(c.get(&[3, 2, 0, 0]), 0);
        assert_eq!(Counts::default().get(&[1, 0, 0, 0]), 0);
        let empty = Counts::new(&[]);
        assert!(empty.items.is_empty() && empty.get(&[1, 0, 0, 0]) == 0);
    }
}

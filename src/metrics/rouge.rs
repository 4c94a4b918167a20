//! ROUGE-L as the toolkit computes it (β = 1.2, precision and recall maximised separately).

use super::numpy::py_pow;

const BETA: f64 = 1.2;

/// The longest common subsequences of one word sequence with others, computed bit-parallel
/// (Hyyrö's formulation: one bit per word of the sequence, a few machine words per step).
struct Lcs {
    len: usize,
    /// Machine words per bit vector.
    width: usize,
    /// For each word id, the positions where the sequence has it.
    positions: Vec<u64>,
}

impl Lcs {
    /// `words` are ids counted from 0.
    fn new(words: &[u32]) -> Lcs {
        let width = words.len().div_ceil(64).max(1);
        let ids = words.iter().max().map_or(0, |&m| m as usize + 1);
        let mut positions = vec![0u64; ids * width];
        for (i, &w) in words.iter().enumerate() {
            positions[w as usize * width + i / 64] |= 1 << (i % 64);
        }
        Lcs {
            len: words.len(),
            width,
            positions,
        }
    }

    /// The LCS length of the sequence and `other` (`None`: a word the sequence lacks).
    fn with(&self, other: impl Iterator<Item = Option<u32>>) -> usize {
        let mut v = vec![!0u64; self.width];
        for w in other {
            let Some(row) = w.and_then(|w| self.positions.get(w as usize * self.width..)) else {
                continue;
            };
            let mut carry = false;
            for (v, &p) in v.iter_mut().zip(row) {
                // u ⊆ v, so v − u never borrows: it is v & !u.
                let u = *v & p;
                let (sum, c1) = v.overflowing_add(u);
                let (sum, c2) = sum.overflowing_add(carry as u64);
                carry = c1 || c2;
                *v = sum | (*v & !u);
            }
        }
        let zeros: usize = v.iter().map(|w| w.count_zeros() as usize).sum();
        // Bits past the sequence's end stay set.
        zeros.min(self.len)
    }
}

#[cfg(test)]
fn lcs(a: &[u32], b: &[u32]) -> usize {
    Lcs::new(a).with(b.iter().map(|&w| Some(w)))
}

/// ROUGE-L of a tokenised candidate against tokenised references. Unlike the other metrics,
/// the toolkit's ROUGE splits texts on single spaces (`split(" ")`): an empty text is one empty
/// word, and a no-break space (inside some PTB tokens) separates nothing.
pub fn sentence<'a>(candidate: &'a str, references: &[&'a str]) -> f64 {
    let mut ids: rustc_hash::FxHashMap<&'a str, u32> = Default::default();
    let c: Vec<u32> = candidate
        .split(' ')
        .map(|w| {
            let next = ids.len() as u32;
            *ids.entry(w).or_insert(next)
        })
        .collect();
    let lcs = Lcs::new(&c);
    let (mut p_max, mut r_max) = (0.0f64, 0.0f64);
    for r in references {
        let mut len = 0;
        // A word the candidate lacks matches nothing.
        let words = r
            .split(' ')
            .inspect(|_| len += 1)
            .map(|w| ids.get(w).copied());
        let l = lcs.with(words) as f64;
        p_max = p_max.max(l / c.len() as f64);
        r_max = r_max.max(l / len as f64);
    }
    if p_max != 0.0 && r_max != 0.0 {
        let b2 = py_pow(BETA, 2.0);
        ((1.0 + b2) * p_max * r_max) / (r_max + b2 * p_max)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook dynamic programme.
    fn lcs_table(a: &[u32], b: &[u32]) -> usize {
        let mut prev = vec![0usize; b.len() + 1];
        for x in a {
            let mut cur = vec![0usize; b.len() + 1];
            for (j, y) in b.iter().enumerate() {
                cur[j + 1] = if x == y {
                    prev[j] + 1
                } else {
                    prev[j + 1].max(cur[j])
                };
            }
            prev = cur;
        }
        prev[b.len()]
    }

    #[test]
    fn bit_parallel_lcs_equals_the_table_across_word_boundaries() {
        // A small linear congruential generator: repeatable sequences over few symbols, so
        // that long common subsequences occur.
        let mut state = 12345u64;
        let mut next = |n: u32| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u32 % n
        };
        for len in [1, 2, 63, 64, 65, 127, 128, 129, 200] {
            for symbols in [2, 5, 30] {
                let a: Vec<u32> = (0..len).map(|_| next(symbols)).collect();
                let b: Vec<u32> = (0..next(150) + 1).map(|_| next(symbols + 3)).collect();
                assert_eq!(
                    lcs(&a, &b),
                    lcs_table(&a, &b),
                    "len {len}, {symbols} symbols"
                );
                assert_eq!(
                    lcs(&b, &a),
                    lcs_table(&a, &b),
                    "len {len}, {symbols} symbols"
                );
            }
        }
        assert_eq!(lcs(&[0; 130], &[0; 129]), 129);
    }

    #[test]
    fn lcs_based_f_measure() {
        assert_eq!(lcs(&[1, 2, 3, 4], &[2, 4]), 2);
        assert!((sentence("a b c", &["a b c"]) - 1.0).abs() < 1e-12);
        assert_eq!(sentence("g h", &["a b"]), 0.0);
        // Precision from one reference (2/2), recall from another (1/2).
        let v = sentence("a b", &["a b c d e f", "a z"]);
        let (p, r) = (1.0, 0.5);
        let b2 = 1.2f64 * 1.2;
        assert!((v - (1.0 + b2) * p * r / (r + b2 * p)).abs() < 1e-12);
        // Like `"".split(" ")`, two empty sentences share their one (empty) word.
        assert_eq!(sentence("", &[""]), 1.0);
        assert_eq!(sentence("", &["a"]), 0.0);
        // A no-break space does not split: "5\u{a0}1/2" is one word, matching only itself.
        assert_eq!(
            sentence("walk 5\u{a0}1/2 m", &["walk 5 1/2 m"]),
            sentence("a b c", &["a x y c"])
        );
    }
}

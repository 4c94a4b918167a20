//! ROUGE-L as the toolkit computes it (β = 1.2, precision and recall maximised separately).

use super::numpy::py_pow;

const BETA: f64 = 1.2;

fn lcs(a: &[u32], b: &[u32]) -> usize {
    let (long, short) = if a.len() < b.len() { (b, a) } else { (a, b) };
    let mut prev = vec![0usize; short.len() + 1];
    let mut cur = vec![0usize; short.len() + 1];
    for x in long {
        for (j, y) in short.iter().enumerate() {
            cur[j + 1] = if x == y {
                prev[j] + 1
            } else {
                prev[j + 1].max(cur[j])
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[short.len()]
}

/// ROUGE-L of a tokenised candidate against tokenised references. Unlike the other metrics,
/// the toolkit's ROUGE splits texts on single spaces (`split(" ")`): an empty text is one empty
/// word, and a no-break space (inside some PTB tokens) separates nothing.
pub fn sentence<'a>(candidate: &'a str, references: &[&'a str]) -> f64 {
    let mut ids: rustc_hash::FxHashMap<&'a str, u32> = Default::default();
    let mut words = |s: &'a str| -> Vec<u32> {
        s.split(' ')
            .map(|w| {
                let next = ids.len() as u32;
                *ids.entry(w).or_insert(next)
            })
            .collect()
    };
    let c = words(candidate);
    let refs: Vec<Vec<u32>> = references.iter().map(|r| words(r)).collect();
    let (mut p_max, mut r_max) = (0.0f64, 0.0f64);
    for r in &refs {
        let l = lcs(r, &c) as f64;
        p_max = p_max.max(l / c.len() as f64);
        r_max = r_max.max(l / r.len() as f64);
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

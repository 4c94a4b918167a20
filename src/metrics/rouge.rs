//! ROUGE-L as the toolkit computes it (β = 1.2, precision and recall maximised separately).

use super::numpy::py_pow;

const BETA: f64 = 1.2;

/// The toolkit splits on single spaces, so an empty sentence is one empty word.
const EMPTY_WORD: u32 = u32::MAX;

fn words(s: &[u32]) -> &[u32] {
    if s.is_empty() { &[EMPTY_WORD] } else { s }
}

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

/// ROUGE-L of a candidate against its references, all given as word ids.
pub fn sentence(candidate: &[u32], references: &[&[u32]]) -> f64 {
    let c = words(candidate);
    let (mut p_max, mut r_max) = (0.0f64, 0.0f64);
    for r in references {
        let r = words(r);
        let l = lcs(r, c) as f64;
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
        assert!((sentence(&[1, 2, 3], &[&[1, 2, 3]]) - 1.0).abs() < 1e-12);
        assert_eq!(sentence(&[7, 8], &[&[1, 2]]), 0.0);
        // Precision from one reference (2/2), recall from another (1/2).
        let v = sentence(&[1, 2], &[&[1, 2, 3, 4, 5, 6], &[1, 9]]);
        let (p, r) = (1.0, 0.5);
        let b2 = 1.2f64 * 1.2;
        assert!((v - (1.0 + b2) * p * r / (r + b2 * p)).abs() < 1e-12);
        // Like `"".split(" ")`, two empty sentences share their one (empty) word.
        assert_eq!(sentence(&[], &[&[]]), 1.0);
        assert_eq!(sentence(&[], &[&[1]]), 0.0);
    }
}

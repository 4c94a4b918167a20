//! ROUGE-L as the toolkit computes it (β = 1.2, precision and recall maximised separately).

const BETA: f64 = 1.2;

fn lcs(a: &[&str], b: &[&str]) -> usize {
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

/// ROUGE-L of one tokenised candidate against its tokenised references. Like the toolkit, words
/// are what `split(" ")` gives, so an empty string counts as one empty word.
pub fn sentence(candidate: &str, references: &[&str]) -> f64 {
    let c: Vec<&str> = candidate.split(' ').collect();
    let (mut p_max, mut r_max) = (0.0f64, 0.0f64);
    for r in references {
        let r: Vec<&str> = r.split(' ').collect();
        let l = lcs(&r, &c) as f64;
        p_max = p_max.max(l / c.len() as f64);
        r_max = r_max.max(l / r.len() as f64);
    }
    if p_max != 0.0 && r_max != 0.0 {
        let b2 = super::numpy::py_pow(BETA, 2.0);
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
        assert_eq!(lcs(&["a", "b", "c", "d"], &["b", "d"]), 2);
        assert!((sentence("a b c", &["a b c"]) - 1.0).abs() < 1e-12);
        assert_eq!(sentence("x y", &["a b"]), 0.0);
        // Precision from one reference (2/2), recall from another (1/2).
        let v = sentence("a b", &["a b c d e f", "a z"]);
        let (p, r) = (1.0, 0.5);
        let b2 = 1.2f64 * 1.2;
        assert!((v - (1.0 + b2) * p * r / (r + b2 * p)).abs() < 1e-12);
    }
}

//! numpy's floating-point summation, so that means come out bit for bit as the toolkit's.

/// numpy's pairwise sum of a contiguous float64 array: plain loops below 8 elements, 8
/// accumulators up to 128, halves (at a multiple of 8) above.
pub fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for x in a {
            res += x;
        }
        res
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - n % 8 {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// Python's `x ** y` for floats: the C library's `pow`. The exponent is hidden from the optimiser,
/// which would otherwise rewrite `pow(x, 0.5)` as `sqrt(x)` or `pow(x, 2.0)` as `x * x`; glibc's
/// `pow` is not always correctly rounded, so those rewrites can change the last bit.
pub fn py_pow(x: f64, y: f64) -> f64 {
    x.powf(std::hint::black_box(y))
}

/// `numpy.mean` of a float64 array (NaN when empty, as numpy gives).
pub fn mean(a: &[f64]) -> f64 {
    pairwise_sum(a) / a.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_equal_numpy_bit_for_bit() {
        // Values printed by numpy 2.4 (`repr(float(np.mean(...)))`); a sequential sum differs in
        // the last digit for the two longer arrays.
        let harmonic = |n: usize| (0..n).map(|i| 1.0 / (i as f64 + 1.0)).collect::<Vec<_>>();
        assert_eq!(mean(&harmonic(10)), 0.2928968253968254);
        assert_eq!(mean(&harmonic(200)), 0.029390154740607223);
        assert_eq!(mean(&harmonic(1000)), 0.007485470860550345);
        let mut a = vec![1e16];
        a.extend(std::iter::repeat_n(1.0, 15));
        assert_eq!(pairwise_sum(&a), 1.0000000000000014e16);
        assert!(mean(&[]).is_nan());
    }
}

//! English number words, both ways: the built-in speaker writes them, the faithfulness reader
//! reads them back, from one table.

/// Zero to nineteen.
pub const ONES: [&str; 20] = [
    "zero",
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
    "thirteen",
    "fourteen",
    "fifteen",
    "sixteen",
    "seventeen",
    "eighteen",
    "nineteen",
];

/// Twenty to ninety, `TENS[i]` being `10 * (i + 2)`.
pub const TENS: [&str; 8] = [
    "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety",
];

/// British English number words for 0–999 (`forty-five`, `one hundred and thirty-five`);
/// larger numbers as digits.
pub fn words(n: u32) -> String {
    match n {
        0..=19 => ONES[n as usize].to_string(),
        20..=99 => {
            let (t, o) = (n / 10, n % 10);
            let tens = TENS[t as usize - 2];
            if o == 0 {
                tens.to_string()
            } else {
                format!("{tens}-{}", ONES[o as usize])
            }
        }
        100..=999 => {
            let (h, rest) = (n / 100, n % 100);
            if rest == 0 {
                format!("{} hundred", ONES[h as usize])
            } else {
                format!("{} hundred and {}", ONES[h as usize], words(rest))
            }
        }
        _ => n.to_string(),
    }
}

/// The value of one word below a hundred: digits, `seven`, `forty`, `forty-five`.
pub fn value(w: &str) -> Option<f64> {
    if let Ok(v) = w.parse::<f64>() {
        return v.is_finite().then_some(v);
    }
    if let Some(i) = ONES.iter().position(|o| *o == w) {
        return Some(i as f64);
    }
    if let Some(i) = TENS.iter().position(|t| *t == w) {
        return Some(20.0 + 10.0 * i as f64);
    }
    let (t, o) = w.split_once('-')?;
    Some(value(t)? + value(o)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_number_below_a_hundred_reads_back_as_itself() {
        for n in 0..100 {
            assert_eq!(value(&words(n)), Some(f64::from(n)), "{}", words(n));
        }
        assert_eq!(words(135), "one hundred and thirty-five");
        assert_eq!(value("4.5"), Some(4.5));
        assert_eq!(value("many"), None);
    }
}

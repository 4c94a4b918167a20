//! Numbers, distances and angles as words.

pub use crate::number_words::words as number;

/// A walking distance of at least half a metre, rounded the way people say it: to the half metre
/// below 3 m, to the metre above. `2.6` → `two and a half metres`.
pub fn metres(d: f64) -> String {
    let halves = if d < 3.0 {
        (d * 2.0).round().max(1.0) as u32
    } else {
        (d.round() as u32) * 2
    };
    let whole = halves / 2;
    match (whole, halves % 2 == 1) {
        (0, _) => "half a metre".to_string(),
        (1, false) => "one metre".to_string(),
        (1, true) => "one and a half metres".to_string(),
        (w, false) => format!("{} metres", number(w)),
        (w, true) => format!("{} and a half metres", number(w)),
    }
}

/// `about three metres`, or `less than one metre` for short distances.
pub fn about_metres(d: f64) -> String {
    if d < 0.75 {
        "less than one metre".to_string()
    } else {
        format!("about {}", metres(d))
    }
}

/// An angle magnitude rounded to 15°, in words: `ninety`, `one hundred and thirty-five`.
pub fn degrees(a: f64) -> String {
    let r = ((a.abs() / 15.0).round() as u32).max(1) * 15;
    number(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers() {
        assert_eq!(number(0), "zero");
        assert_eq!(number(45), "forty-five");
        assert_eq!(number(90), "ninety");
        assert_eq!(number(135), "one hundred and thirty-five");
        assert_eq!(number(300), "three hundred");
        assert_eq!(number(1200), "1200");
    }

    #[test]
    fn distances_round_like_people_do() {
        assert_eq!(metres(0.75), "one metre");
        assert_eq!(metres(1.25), "one and a half metres");
        assert_eq!(metres(2.6), "two and a half metres");
        assert_eq!(metres(3.4), "three metres");
        assert_eq!(metres(12.5), "thirteen metres");
        assert_eq!(about_metres(0.5), "less than one metre");
        assert_eq!(about_metres(4.0), "about four metres");
    }

    #[test]
    fn angles_round_to_fifteen() {
        assert_eq!(degrees(30.0), "thirty");
        assert_eq!(degrees(-95.0), "ninety");
        assert_eq!(degrees(3.0), "fifteen");
    }
}

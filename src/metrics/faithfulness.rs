//! Turn faithfulness: do the turns an instruction states match the turns the trajectory makes?
//! The n-gram metrics reward wording; an instruction that says "left" where the route turns
//! right loses one word of many. This metric compares only the sequence of turn directions: the
//! ones the text names, in order, against the record's events.
//!
//! The reading of the text is a word-level heuristic, in English: "left", "right" (not in "right
//! away", "right now", "right there", "all right", "right in front") and "around" / "u-turn" /
//! "turn back" are turns. A landmark on one's right ("the door on your right") is counted too, as
//! a reader would not tell it from a turn by these words alone; VT-GRPO uses this as an extra
//! reward term beside the n-gram metrics, off by default.

/// A turn's direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Left.
    Left,
    /// Right.
    Right,
    /// Around (a half turn).
    Around,
}

/// A net rotation of at least this many degrees is a half turn.
const AROUND_DEG: f64 = 135.0;

/// Words after "right" that make it not a direction.
const NOT_AFTER_RIGHT: [&str; 5] = ["away", "now", "there", "here", "in"];

/// The turns `text` names, in order.
pub fn stated(text: &str) -> Vec<Direction> {
    let lower = text.to_lowercase();
    let words: Vec<&str> = lower
        .split(|c: char| !c.is_alphanumeric() && c != '-')
        .filter(|w| !w.is_empty())
        .collect();
    let mut out = Vec::new();
    for (i, w) in words.iter().enumerate() {
        let next = words.get(i + 1).copied().unwrap_or("");
        let previous = if i > 0 { words[i - 1] } else { "" };
        match *w {
            "left" => out.push(Direction::Left),
            "right" if previous != "all" && !NOT_AFTER_RIGHT.contains(&next) => {
                out.push(Direction::Right)
            }
            "around" if previous == "turn" => out.push(Direction::Around),
            "u-turn" => out.push(Direction::Around),
            "back" if previous == "turn" => out.push(Direction::Around),
            _ => {}
        }
    }
    out
}

/// The turns of a trajectory whose events rotate by `turns_deg` (net, degrees, left positive, as
/// a record's `events[].turn_deg`): every event that rotates at least `min_turn_deg` either way
/// (at least 135 degrees is a half turn).
pub fn made(turns_deg: &[f64], min_turn_deg: f64) -> Vec<Direction> {
    turns_deg
        .iter()
        .filter(|t| t.abs() >= min_turn_deg)
        .map(|&t| match t {
            t if t.abs() >= AROUND_DEG => Direction::Around,
            t if t > 0.0 => Direction::Left,
            _ => Direction::Right,
        })
        .collect()
}

/// Levenshtein distance between two sequences.
fn edit_distance(a: &[Direction], b: &[Direction]) -> usize {
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, x) in a.iter().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, y) in b.iter().enumerate() {
            let substitute = diagonal + usize::from(x != y);
            diagonal = row[j + 1];
            row[j + 1] = substitute.min(row[j] + 1).min(row[j + 1] + 1);
        }
    }
    row[b.len()]
}

/// How well the turns of `text` follow the events' turns (see [`made`]): 1 minus the edit
/// distance between the two sequences over the longer one's length (1 when neither has a turn),
/// in [0, 1].
pub fn score(text: &str, turns_deg: &[f64], min_turn_deg: f64) -> f64 {
    let (said, truth) = (stated(text), made(turns_deg, min_turn_deg));
    let longest = said.len().max(truth.len());
    if longest == 0 {
        return 1.0;
    }
    1.0 - edit_distance(&said, &truth) as f64 / longest as f64
}

#[cfg(test)]
mod tests {
    use super::Direction::{Around, Left, Right};
    use super::*;

    #[test]
    fn the_text_names_its_turns_in_order() {
        assert_eq!(
            stated("Turn LEFT, walk right away to the hall, then turn right; turn around."),
            [Left, Right, Around]
        );
        assert_eq!(stated("Make a U-turn and go back."), [Around]);
        assert_eq!(stated("All right, stop right there."), []);
    }

    #[test]
    fn events_turn_when_they_rotate_enough() {
        let events = [90.0, -15.0, -60.0, 180.0];
        assert_eq!(made(&events, 30.0), [Left, Right, Around]);
        assert_eq!(made(&events, 10.0), [Left, Right, Right, Around]);
    }

    #[test]
    fn the_score_is_one_minus_the_normalised_edit_distance() {
        let events = [90.0, -90.0];
        assert_eq!(score("Turn left, then right.", &events, 30.0), 1.0);
        // One substitution of two.
        assert_eq!(score("Turn left, then left.", &events, 30.0), 0.5);
        // Two deletions of two, and one insertion of three.
        assert_eq!(score("Walk on.", &events, 30.0), 0.0);
        assert!((score("Left, right, left.", &events, 30.0) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(score("Walk on.", &[], 30.0), 1.0);
        assert_eq!(edit_distance(&[Left, Right], &[Right, Left]), 2);
    }
}

//! Reading the action content of an English instruction: the turns it tells the follower to
//! make (side and size), the flights of stairs, the distances and whether it says where to stop.
//!
//! This is a word-level reading, not a parser. What it gets right and why:
//! - A side word is a turn when a verb of turning or moving governs it ("turn left", "go to the
//!   right", "make a slight left", "bear right"), when it names a turn ("the first left turn"), or
//!   when it opens a clause ("Left at the sofa."). It is a landmark's side, not a turn, after
//!   "on" ("the door on your right") or before "of" ("to the left of the sink"), and it is no side
//!   at all in "right away", "right there", "all right" and the like.
//! - "around" is a half turn after "turn" or "spin" ("turn all the way around"); a side named in
//!   the same phrase says which way ("turn around to your left"), it is not a second turn.
//! - Sizes: "slight", "slightly", "a little", "bear", "veer" make a slight turn; "around",
//!   "u-turn", "turn back" and 135 degrees or more a half turn; a number of degrees in the phrase
//!   says the size itself.
//! - Stairs are a flight only when the text moves the follower on them ("go up the stairs", "walk
//!   downstairs", "climb the steps"); "at the top of the stairs" is a landmark.

use crate::number_words;

/// Which way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Left.
    Left,
    /// Right.
    Right,
}

/// How far a turn goes, as people name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// A slight turn, a bear or a veer (under about 60 degrees).
    Slight,
    /// An ordinary turn (about 90 degrees).
    Turn,
    /// A half turn.
    Around,
}

/// A turn the text states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatedTurn {
    /// The side; a half turn may leave it open.
    pub side: Option<Side>,
    /// Its size.
    pub size: Size,
    /// Whether the text says the size ("slight", "around", "45 degrees") rather than a plain turn.
    pub sized: bool,
    /// The angle the text gives, degrees.
    pub deg: Option<f64>,
}

/// One action the text states, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stated {
    /// A turn.
    Turn(StatedTurn),
    /// A flight of stairs, up (`Some(true)`), down, or either.
    Stairs(Option<bool>),
    /// A walk of a stated distance, metres.
    Walk(f64),
    /// Where to stop or wait.
    Stop,
}

/// Verbs that turn the follower by themselves: the side word after them is the turn's side.
const TURN_VERBS: [&str; 16] = [
    "turn", "turns", "turned", "turning", "bear", "bearing", "veer", "veering", "hang", "swing",
    "pivot", "rotate", "spin", "curve", "angle", "face",
];
/// Verbs of moving, which make a following side word a turn ("go left", "take a right").
const MOVE_VERBS: [&str; 18] = [
    "go", "going", "walk", "walking", "head", "heading", "make", "take", "exit", "step", "move",
    "continue", "proceed", "cut", "swerve", "come", "enter", "hook",
];
/// After "right" these make it "immediately" or "exactly", not a side.
const NOT_A_SIDE_AFTER_RIGHT: [&str; 17] = [
    "away", "now", "there", "here", "behind", "before", "after", "by", "next", "beside", "inside",
    "outside", "under", "above", "below", "in", "at",
];
/// Words that may stand between a verb and its side ("turn slightly to your left", "take the
/// first right").
const FILLERS: [&str; 19] = [
    "to",
    "your",
    "the",
    "a",
    "an",
    "slight",
    "slightly",
    "little",
    "bit",
    "hard",
    "sharp",
    "quick",
    "immediate",
    "immediately",
    "yourself",
    "first",
    "second",
    "third",
    "next",
];
/// Words that may open a clause before a side that is a turn ("a slight left at the sofa").
const OPENERS: [&str; 6] = ["a", "slight", "hard", "sharp", "quick", "immediate"];
const SLIGHT: [&str; 6] = ["slight", "slightly", "little", "bit", "bear", "veer"];
/// Words between "turn" and "around" in a half turn.
const AROUND_FILLERS: [&str; 6] = ["all", "the", "way", "yourself", "completely", "fully"];
const STAIRS: [&str; 6] = [
    "stairs",
    "staircase",
    "stairway",
    "stair",
    "steps",
    "flight",
];
const UP: [&str; 5] = ["up", "climb", "climbing", "ascend", "upward"];
const DOWN: [&str; 4] = ["down", "descend", "descending", "downward"];
const STOP: [&str; 6] = ["stop", "wait", "halt", "stand", "finish", "done"];
/// Words that start a new action, as punctuation does.
const BREAKS: [&str; 8] = [
    "then", "and", "until", "once", "when", "after", "before", "where",
];

/// The lower-case words of `text`, in clauses: split at punctuation and at words that start a
/// new action ("then", "and" — but not the "and" of "one and a half" or "a hundred and twenty").
fn clauses(text: &str) -> Vec<Vec<String>> {
    let mut pieces: Vec<Option<String>> = Vec::new(); // None: punctuation
    let mut word = String::new();
    let lower: Vec<char> = text.chars().flat_map(char::to_lowercase).collect();
    for (k, &c) in lower.iter().enumerate() {
        // A decimal point stays in its number ("2.5 metres").
        let decimal = c == '.'
            && word.chars().next().is_some_and(|d| d.is_ascii_digit())
            && lower.get(k + 1).is_some_and(char::is_ascii_digit);
        if c.is_alphanumeric() || c == '-' || c == '\'' || decimal {
            word.push(c);
            continue;
        }
        if !word.is_empty() {
            pieces.push(Some(std::mem::take(&mut word)));
        }
        if ".,;:!?()".contains(c) {
            pieces.push(None);
        }
    }
    if !word.is_empty() {
        pieces.push(Some(word));
    }
    let mut out = vec![Vec::new()];
    for k in 0..pieces.len() {
        let is_break = match pieces[k].as_deref() {
            None => true,
            Some("and") => {
                let before = k.checked_sub(1).and_then(|b| pieces[b].as_deref());
                let after = pieces.get(k + 1).and_then(|a| a.as_deref());
                let numeric =
                    before.is_some_and(|b| number_words::value(b).is_some() || b == "hundred");
                !(numeric && after.is_some_and(|a| a == "a" || number_words::value(a).is_some()))
            }
            Some(w) => BREAKS.contains(&w),
        };
        match &pieces[k] {
            _ if is_break => out.push(Vec::new()),
            Some(w) => out.last_mut().map(|c| c.push(w.clone())).unwrap_or(()),
            None => {}
        }
    }
    out.retain(|c| !c.is_empty());
    out
}

/// The number written from word `i` on ("one hundred and thirty-five", "two and a half", "3",
/// "half a"), and the index after it.
fn number_at(words: &[&str], i: usize) -> Option<(f64, usize)> {
    if words.get(i..i + 2) == Some(&["half", "a"][..]) {
        return Some((0.5, i + 2));
    }
    let mut value = number_words::value(words.get(i)?)?;
    let mut j = i + 1;
    if words.get(j) == Some(&"hundred") {
        value *= 100.0;
        j += 1;
        if words.get(j) == Some(&"and") {
            if let Some(rest) = words.get(j + 1).and_then(|w| number_words::value(w)) {
                value += rest;
                j += 2;
            }
        } else if let Some(rest) = words.get(j).and_then(|w| number_words::value(w)) {
            value += rest;
            j += 1;
        }
    }
    if words.get(j..j + 3) == Some(&["and", "a", "half"][..]) {
        value += 0.5;
        j += 3;
    }
    if words.get(j) == Some(&"more") {
        j += 1;
    }
    Some((value, j))
}

/// Metres per unit word.
fn unit(w: &str) -> Option<f64> {
    match w {
        "m" | "metre" | "metres" | "meter" | "meters" => Some(1.0),
        "feet" | "foot" | "ft" => Some(0.3048),
        "yard" | "yards" => Some(0.9144),
        _ => None,
    }
}

/// The actions `text` states, in order.
pub fn read(text: &str) -> Vec<Stated> {
    let mut out = Vec::new();
    for clause in clauses(text) {
        let words: Vec<&str> = clause.iter().map(String::as_str).collect();
        read_clause(&words, &mut out);
    }
    // Stairs mentioned twice in a row are one flight; a repeated stop is one.
    let mut merged: Vec<Stated> = Vec::with_capacity(out.len());
    for s in out {
        match (merged.last_mut(), s) {
            (Some(Stated::Stairs(a)), Stated::Stairs(b))
                if a.is_none() || b.is_none() || *a == b =>
            {
                *a = a.or(b);
            }
            (Some(Stated::Stop), Stated::Stop) => {}
            _ => merged.push(s),
        }
    }
    merged
}

fn turn(side: Option<Side>, size: Size, sized: bool) -> Stated {
    Stated::Turn(StatedTurn {
        side,
        size,
        sized,
        deg: None,
    })
}

/// Whether every word of `between` is one of `allowed`.
fn only(between: &[&str], allowed: &[&str]) -> bool {
    between.iter().all(|w| allowed.contains(w))
}

/// Reads one clause into `out`. A verb governs only the words of its own clause.
fn read_clause(words: &[&str], out: &mut Vec<Stated>) {
    // The last turning (true) or moving verb of the clause, by position.
    let mut verb: Option<(usize, bool)> = None;
    // The turn this clause stated, and the word that stated it.
    let mut stated: Option<(usize, usize)> = None;
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let previous = if i > 0 { words[i - 1] } else { "" };
        let next = words.get(i + 1).copied().unwrap_or("");
        if TURN_VERBS.contains(&w) {
            verb = Some((i, true));
        } else if MOVE_VERBS.contains(&w) {
            verb = Some((i, false));
        }
        match w {
            "left" | "right" => {
                let side = if w == "left" { Side::Left } else { Side::Right };
                let governed =
                    verb.is_some_and(|(v, _)| i - v <= 5 && only(&words[v + 1..i], &FILLERS));
                // "walk right into the kitchen" is straight in; "turn right into it" is a turn.
                let turned = governed && verb.is_some_and(|(_, strong)| strong);
                // "make a right at the rug": a right is a turn, whatever follows.
                let noun = previous == "a" && verb.is_some();
                let not_a_side = w == "right"
                    && !noun
                    && (previous == "all" || (NOT_A_SIDE_AFTER_RIGHT.contains(&next) && !turned));
                let landmark = words[i.saturating_sub(2)..i].contains(&"on")
                    || next == "of"
                    || (matches!(next, "side" | "hand") && !governed);
                // The side of a turn this clause already stated ("turn around to your left").
                let same_turn = stated.filter(|&(_, at)| only(&words[at + 1..i], &FILLERS));
                // Where to go, farther from its verb: "take the first hallway to the left", "go
                // out the door to your right".
                let heading = verb.is_some()
                    && matches!(previous, "the" | "your")
                    && i >= 2
                    && words[i - 2] == "to";
                // A turn whose side is its landmark's: "turn into the last door on your right".
                let turning_into = stated.is_none()
                    && verb.is_some_and(|(_, strong)| strong)
                    && words[i.saturating_sub(2)..i].contains(&"on")
                    && next != "of";
                if turning_into {
                    out.push(turn(Some(side), Size::Turn, false));
                    stated = Some((out.len() - 1, i));
                } else if not_a_side || landmark {
                } else if let Some((k, _)) = same_turn {
                    if let Stated::Turn(t) = &mut out[k] {
                        t.side.get_or_insert(side);
                    }
                } else if governed
                    || heading
                    || matches!(next, "turn" | "turns")
                    || only(&words[..i], &OPENERS)
                {
                    let slight = words[i.saturating_sub(3)..i]
                        .iter()
                        .any(|f| SLIGHT.contains(f))
                        || verb.is_some_and(|(v, _)| SLIGHT.contains(&words[v]));
                    let size = if slight { Size::Slight } else { Size::Turn };
                    out.push(turn(Some(side), size, slight));
                    stated = Some((out.len() - 1, i));
                }
            }
            "around" | "back" => {
                let turned = verb
                    .is_some_and(|(v, strong)| strong && only(&words[v + 1..i], &AROUND_FILLERS));
                if turned {
                    out.push(turn(None, Size::Around, true));
                    stated = Some((out.len() - 1, i));
                }
            }
            "u-turn" | "uturn" | "about-face" => {
                out.push(turn(None, Size::Around, true));
                stated = Some((out.len() - 1, i));
            }
            "upstairs" | "downstairs" => out.push(Stated::Stairs(Some(w == "upstairs"))),
            _ if STAIRS.contains(&w) => {
                // Moved on ("go up the stairs", "take the stairs down", "climb the steps"), not
                // a landmark ("at the top of the stairs") nor a count ("ten steps").
                let before = &words[i.saturating_sub(3)..i];
                let after = &words[i + 1..(i + 3).min(words.len())];
                // "climb up to the top of the stairs": a verb of climbing anywhere before.
                let climbed = |verbs: &[&str]| words[..i].iter().any(|f| verbs.contains(f));
                let up = before.iter().chain(after).any(|f| UP.contains(f))
                    || climbed(&["climb", "climbing", "ascend", "ascending"]);
                let down = before.iter().chain(after).any(|f| DOWN.contains(f))
                    || climbed(&["descend", "descending"]);
                let taken = verb.is_some_and(|(v, _)| {
                    i - v <= 3 && only(&words[v + 1..i], &["the", "a", "some", "those", "these"])
                });
                // "ten steps", "a few steps": paces, not stairs.
                let counted = w == "steps"
                    && (number_words::value(previous).is_some()
                        || matches!(previous, "few" | "several" | "couple" | "of" | "a" | "some"));
                if (up || down || taken) && !counted {
                    out.push(Stated::Stairs(match (up, down) {
                        (true, false) => Some(true),
                        (false, true) => Some(false),
                        _ => None,
                    }));
                }
            }
            _ if STOP.contains(&w) => out.push(Stated::Stop),
            _ => {}
        }
        // A number: the degrees of a turn, or a distance.
        if let Some((value, after)) = number_at(words, i) {
            match words.get(after).copied() {
                Some("degrees" | "degree") => {
                    let k = match stated {
                        Some((k, _)) => Some(k),
                        // "turn 90 degrees to the left": a turn whose side may follow.
                        None if verb.is_some_and(|(_, strong)| strong) => {
                            out.push(turn(None, size_of(value), true));
                            stated = Some((out.len() - 1, after));
                            stated.map(|(k, _)| k)
                        }
                        // "turn left, about ninety degrees": the turn just before.
                        None if verb.is_none() => out
                            .iter()
                            .rposition(|s| matches!(s, Stated::Turn(_)))
                            .filter(|&k| k + 1 == out.len()),
                        None => None,
                    };
                    if let Some(Stated::Turn(t)) = k.map(|k| &mut out[k]) {
                        t.deg = Some(value);
                        t.sized = true;
                        t.size = size_of(value);
                    }
                    i = after + 1;
                    continue;
                }
                // A distance to walk, not one to stop at ("stop two feet from the corner").
                Some(u) if unit(u).is_some() => {
                    if verb.is_some() && !words[..i].iter().any(|w| STOP.contains(w)) {
                        out.push(Stated::Walk(value * unit(u).unwrap_or(1.0)));
                    }
                    i = after + 1;
                    continue;
                }
                _ => {}
            }
        }
        if matches!(words.get(i..i + 2), Some(["a", "metre" | "meter"])) {
            out.push(Stated::Walk(1.0));
        }
        i += 1;
    }
}

/// How people name a turn of `deg` degrees.
pub fn size_of(deg: f64) -> Size {
    match deg.abs() {
        d if d >= 135.0 => Size::Around,
        d if d < 60.0 => Size::Slight,
        _ => Size::Turn,
    }
}

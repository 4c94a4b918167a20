//! The built-in speaker: a deterministic instruction written from the events alone.
//!
//! It knows the route's geometry and nothing about the scene, so it never names a landmark, room
//! or object: every word comes from the templates here. The events are flattened into walks and
//! turns, merged the way a person would say them (consecutive turns add up; "turn around" for
//! about 180°, "make a slight right" below 60°, "walk about three metres"), and rendered in one of
//! two styles:
//!
//! - `r2r`: one or two concise sentences, 15–45 words, ending with the stop.
//! - `rxr`: a step-by-step narration, 50–120 words, with the turn angles and the total distance.
//!
//! A route too detailed for the word limit is simplified (tiny turns and short walks are absorbed
//! into their neighbours, more and more coarsely); if that is not enough, the last part is summed
//! up as "keep following the route for about N more metres". A route with no motion at all gets
//! one fixed sentence.

use crate::actions::ActionSpace;
use crate::error::{Error, Result};
use crate::geometry::wrap_degrees;
use crate::record::moves;
use crate::record::{Event, Record, SpeakerInfo};
use crate::route::{self, Move, coalesce};
use crate::stage::Context;

use super::{Said, Speaker, Style};

use super::words::{about_metres, degrees, metres};

/// Version of the built-in speaker's wording; bump it when the output changes.
pub const VERSION: &str = "2";

/// Allowed word counts (inclusive) and the preferred length of a style.
fn words(style: Style) -> (usize, usize, usize) {
    match style {
        Style::R2r => (15, 45, 28),
        Style::Rxr => (50, 120, 75),
    }
}

/// Turns smaller than this are not worth mentioning (a single 15° step of R2R-CE is a nudge).
const NEGLIGIBLE_TURN_DEG: f64 = 20.0;

/// Simplification levels: (smallest turn kept, shortest walk kept). Turns a follower must be
/// told about are never dropped, and turns are never merged across a walk long enough to tell
/// them apart ([`route::MUST_SAY_TURN_DEG`], [`route::MERGE_M`]), so every level stays faithful
/// to the route (`vti eval --faithfulness`).
const LEVELS: [(f64, f64); 4] = [
    (NEGLIGIBLE_TURN_DEG, 0.0),
    (40.0, 0.5),
    (route::MUST_SAY_TURN_DEG, 1.0),
    (route::MUST_SAY_TURN_DEG, route::MERGE_M),
];

/// Absorbs turns below `min_turn`, then level walks below `min_walk`, shortest first (never the
/// longest walk, never stairs), repeating until nothing changes. A walk stays when the turns on
/// either side of it would merge into one too small to say while one of them must be said (left
/// 50, a step, right 20 is still a left turn; merged it would be a slight one).
fn simplify(moves: Vec<Move>, min_turn: f64, min_walk: f64) -> Vec<Move> {
    let mut moves = coalesce(moves);
    loop {
        if let Some(i) = moves
            .iter()
            .position(|m| matches!(m, Move::Turn(a) if wrap_degrees(*a).abs() < min_turn))
        {
            moves.remove(i);
            moves = coalesce(moves);
            continue;
        }
        let longest = moves.iter().map(Move::distance).fold(0.0, f64::max);
        let erases = |i: usize| {
            let (Some(Move::Turn(a)), Some(Move::Turn(b))) = (
                i.checked_sub(1).and_then(|p| moves.get(p)),
                moves.get(i + 1),
            ) else {
                return false;
            };
            a.abs().max(b.abs()) >= route::MUST_SAY_TURN_DEG
                && wrap_degrees(a + b).abs() < route::MUST_SAY_TURN_DEG
        };
        let shortest = (0..moves.len())
            .filter(|&i| matches!(moves[i], Move::Walk(d) if d < min_walk && d < longest))
            .filter(|&i| !erases(i))
            .min_by(|&i, &j| moves[i].distance().total_cmp(&moves[j].distance()));
        match shortest {
            Some(i) => {
                moves.remove(i);
                moves = coalesce(moves);
            }
            None => return moves,
        }
    }
}

/// How a turn is said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TurnSize {
    Slight,
    Normal,
    Around,
}

fn turn_size(a: f64) -> Option<TurnSize> {
    let a = wrap_degrees(a).abs();
    if a < NEGLIGIBLE_TURN_DEG {
        None
    } else if a < 60.0 {
        Some(TurnSize::Slight)
    } else if a < 135.0 {
        Some(TurnSize::Normal)
    } else {
        Some(TurnSize::Around)
    }
}

fn side(a: f64) -> &'static str {
    if wrap_degrees(a) > 0.0 {
        "left"
    } else {
        "right"
    }
}

/// The built-in speaker: writes from the events alone, needs no model weights.
#[derive(Debug, Clone, Copy, Default)]
pub struct BuiltinSpeaker;

impl BuiltinSpeaker {
    /// Writes the instruction for a route given as events.
    pub fn describe_events(&self, events: &[Event], space: ActionSpace, style: Style) -> String {
        Writer { style }.describe(events, space)
    }

    /// Writes the instruction for a route given as moves.
    pub fn describe_moves(&self, route: &[Move], style: Style) -> String {
        Writer { style }.describe_moves(route)
    }
}

impl Speaker for BuiltinSpeaker {
    fn describe(&mut self, record: &Record, style: Style, _: &Context) -> Result<Said> {
        let space = record.action_space.ok_or_else(|| Error::Unusable {
            id: record.id.clone(),
            message: "has events but no action_space (step sizes are needed to describe them)"
                .into(),
        })?;
        let events = record.events.as_deref().unwrap_or_default();
        Ok(self.describe_events(events, space, style).into())
    }

    fn info(&self, style: Style) -> SpeakerInfo {
        SpeakerInfo {
            kind: "builtin".into(),
            version: VERSION.into(),
            style: Some(style.name().into()),
            extra: Default::default(),
        }
    }
}

/// The wording of one style.
#[derive(Debug, Clone, Copy)]
struct Writer {
    style: Style,
}

impl Writer {
    /// Writes the instruction for a route given as events.
    fn describe(&self, events: &[Event], space: ActionSpace) -> String {
        self.describe_moves(&moves(events, space))
    }

    /// Writes the instruction for a route given as moves.
    fn describe_moves(&self, route: &[Move]) -> String {
        let route = simplify(route.to_vec(), NEGLIGIBLE_TURN_DEG, 0.0);
        if route.is_empty() {
            return match self.style {
                Style::R2r => "Do not move: the route starts and ends in the same place, so simply stay where you are and wait.",
                Style::Rxr => "There is nowhere to go this time: the route starts and ends in the same place, so do not walk or turn at all, and simply stay where you are and wait.",
            }
            .to_string();
        }
        let (min, max, target) = words(self.style);
        for &(min_turn, min_walk) in &LEVELS {
            let simple = simplify(route.clone(), min_turn, min_walk);
            let best = (0..3)
                .map(|verbosity| self.render(&simple, verbosity, min))
                .filter(|t| word_count(t) <= max)
                .min_by_key(|t| word_count(t).abs_diff(target));
            if let Some(text) = best {
                return text;
            }
        }
        // Even the coarsest wording is too long: describe a prefix, then sum up the rest.
        let (coarse_turn, coarse_walk) = LEVELS[LEVELS.len() - 1];
        let simple = simplify(route, coarse_turn, coarse_walk);
        for keep in (1..simple.len()).rev() {
            let rest: f64 = simple[keep..].iter().map(Move::distance).sum();
            let text = self.render_prefix(&simple[..keep], rest);
            if word_count(&text) <= max {
                return text;
            }
        }
        self.render_prefix(&simple[..1], 0.0)
    }

    /// Renders all moves at a verbosity (0 terse – 2 detailed), padded with true route facts up to
    /// `min` words.
    fn render(&self, route: &[Move], verbosity: u8, min: usize) -> String {
        let mut text = match self.style {
            Style::R2r => r2r(route, verbosity, None),
            Style::Rxr => rxr(route, verbosity, None),
        };
        let total: f64 = route.iter().map(Move::distance).sum();
        let turns = route.iter().filter(|m| matches!(m, Move::Turn(_))).count();
        let facts = [
            if total > 0.0 {
                format!("The whole route is {} long.", about_metres(total))
            } else {
                "You do not need to walk anywhere.".to_string()
            },
            match turns {
                0 => "There are no turns along the way.".to_string(),
                1 => "There is only one turn along the way.".to_string(),
                n => format!(
                    "There are {} turns along the way.",
                    super::words::number(n as u32)
                ),
            },
            "Check that you are facing the right way before you start walking.".to_string(),
        ];
        for fact in facts {
            if word_count(&text) >= min {
                break;
            }
            text.push(' ');
            text.push_str(&fact);
        }
        text
    }

    fn render_prefix(&self, route: &[Move], rest_m: f64) -> String {
        match self.style {
            Style::R2r => r2r(route, 0, Some(rest_m)),
            Style::Rxr => rxr(route, 0, Some(rest_m)),
        }
    }
}

/// Number of words as the style limits count them.
pub fn word_count(s: &str) -> usize {
    s.split_whitespace().count()
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().chain(c).collect(),
        None => String::new(),
    }
}

fn r2r_turn(a: f64, verbosity: u8) -> String {
    match turn_size(a) {
        Some(TurnSize::Slight) if verbosity == 0 => format!("bear {}", side(a)),
        Some(TurnSize::Slight) => format!("make a slight {}", side(a)),
        Some(TurnSize::Normal) => format!("turn {}", side(a)),
        Some(TurnSize::Around) | None => "turn around".to_string(),
    }
}

fn stairs_way(rise: f64) -> &'static str {
    if rise > 0.0 { "up" } else { "down" }
}

fn r2r_walk(mv: Move, verbosity: u8, first: bool) -> String {
    let d = mv.distance();
    if let Move::Stairs(_, rise) = mv {
        let way = stairs_way(rise);
        return match verbosity {
            0 => format!("go {way} the stairs"),
            1 => format!("walk {way} the stairs"),
            _ => format!("walk {way} the stairs for about {}", metres(d)),
        };
    }
    if d < 0.75 {
        return if verbosity == 0 {
            "take a step forward".into()
        } else {
            "take a small step forward".into()
        };
    }
    let m = metres(d);
    match verbosity {
        0 => format!("walk about {m}"),
        1 if first => format!("walk forward about {m}"),
        1 => format!("walk about {m}"),
        _ => format!("walk straight ahead for about {m}"),
    }
}

/// R2R style: clauses "turn left and walk about two metres", two to a sentence, ending in a stop.
fn r2r(route: &[Move], verbosity: u8, rest_m: Option<f64>) -> String {
    let mut clauses: Vec<String> = Vec::new();
    let mut i = 0;
    while i < route.len() {
        let first = clauses.is_empty();
        match (route[i], route.get(i + 1)) {
            (Move::Turn(a), Some(next @ (Move::Walk(_) | Move::Stairs(..)))) => {
                clauses.push(format!(
                    "{} and {}",
                    r2r_turn(a, verbosity),
                    r2r_walk(*next, verbosity, false)
                ));
                i += 2;
            }
            (Move::Turn(a), _) => {
                clauses.push(r2r_turn(a, verbosity));
                i += 1;
            }
            (walk, _) => {
                clauses.push(r2r_walk(walk, verbosity, first));
                i += 1;
            }
        }
    }
    match rest_m {
        Some(rest) if rest > 0.0 => clauses.push(format!(
            "keep following the route for {} more",
            about_metres(rest)
        )),
        _ => {}
    }
    let ending = match verbosity {
        0 => " and stop",
        1 => " and stop there",
        _ => " and then stop and wait there",
    };
    let mut sentences = Vec::new();
    for pair in clauses.chunks(2) {
        let mut s = capitalise(&pair[0]);
        if let Some(second) = pair.get(1) {
            s.push_str(", then ");
            s.push_str(second);
        }
        sentences.push(s);
    }
    if let Some(last) = sentences.last_mut() {
        last.push_str(ending);
    }
    sentences
        .iter()
        .map(|s| format!("{s}."))
        .collect::<Vec<_>>()
        .join(" ")
}

const TRANSITIONS: [&str; 5] = ["Then", "After that", "Next", "Now", "From there"];

fn rxr_turn(a: f64, verbosity: u8) -> String {
    // 255 degrees left is said as 105 to the right.
    let a = wrap_degrees(a);
    let (dir, deg) = (side(a), degrees(a));
    match (turn_size(a), verbosity) {
        (Some(TurnSize::Slight), 0) => format!("make a slight {dir}"),
        (Some(TurnSize::Slight), _) => format!("turn slightly to your {dir}, about {deg} degrees"),
        (Some(TurnSize::Normal), 0) => format!("turn {dir}"),
        (Some(TurnSize::Normal), _) => format!("turn to your {dir}, roughly {deg} degrees"),
        (_, 0) => "turn around".to_string(),
        (_, _) => format!(
            "turn all the way around to your {dir}, so that you face the opposite direction"
        ),
    }
}

fn rxr_walk(mv: Move, verbosity: u8) -> String {
    let d = mv.distance();
    if let Move::Stairs(_, rise) = mv {
        let (way, end) = (stairs_way(rise), if rise > 0.0 { "top" } else { "bottom" });
        return match verbosity {
            0 => format!("walk {way} the stairs"),
            1 => format!("walk {way} the stairs, about {}", metres(d)),
            _ => format!(
                "walk {way} the stairs, about {}, until you reach the {end}",
                metres(d)
            ),
        };
    }
    if d < 0.75 {
        return "take a small step forward".into();
    }
    let m = metres(d);
    match verbosity {
        0 => format!("walk forward about {m}"),
        1 => format!("walk straight ahead for about {m}"),
        _ => format!("walk straight ahead for about {m}, keeping to a straight line"),
    }
}

/// RxR style: one sentence per move with transitions, an overview and a closing with the total.
fn rxr(route: &[Move], verbosity: u8, rest_m: Option<f64>) -> String {
    let total: f64 = route.iter().map(Move::distance).sum::<f64>() + rest_m.unwrap_or(0.0);
    let mut sentences: Vec<String> = Vec::new();
    if verbosity >= 1 {
        sentences.push(if total > 0.0 {
            format!(
                "You are going to follow a route of {} in total.",
                about_metres(total)
            )
        } else {
            "You are going to turn on the spot.".to_string()
        });
    }
    if verbosity >= 2 {
        sentences.push(
            "Before you start, look straight ahead: that is the direction you are facing now."
                .into(),
        );
    }
    for (i, m) in route.iter().enumerate() {
        let body = match *m {
            Move::Turn(a) => rxr_turn(a, verbosity),
            walk => rxr_walk(walk, verbosity),
        };
        let lead = if i == 0 {
            "First".to_string()
        } else {
            TRANSITIONS[(i - 1) % TRANSITIONS.len()].to_string()
        };
        sentences.push(format!("{lead}, {body}."));
    }
    if let Some(rest) = rest_m.filter(|r| *r > 0.0) {
        sentences.push(format!(
            "After that, keep following the route for {} more.",
            about_metres(rest)
        ));
    }
    sentences.push(match verbosity {
        0 => "Stop there; that is the end of the route.".into(),
        _ if total == 0.0 => "Stay there and wait; that is the end of the route.".into(),
        _ => format!("You have now walked {} in total, so stop there and wait; that is the end of the route.", about_metres(total)),
    });
    sentences.join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::EventKind;
    use proptest::prelude::*;

    fn r2r() -> Writer {
        Writer { style: Style::R2r }
    }
    fn rxr() -> Writer {
        Writer { style: Style::Rxr }
    }

    #[test]
    fn fine_steps_merge_into_moves_a_person_would_say() {
        use Move::*;
        // 12 × 15° left is "turn around"; 30° right is slight; 12 × 0.25 m is three metres.
        let text = r2r().describe_moves(&[
            Turn(90.0),
            Turn(90.0),
            Walk(1.5),
            Walk(1.5),
            Turn(-30.0),
            Walk(2.0),
        ]);
        assert!(text.starts_with("Turn around and walk"), "{text}");
        assert!(text.contains("three metres"), "{text}");
        assert!(
            text.contains("slight right") || text.contains("bear right"),
            "{text}"
        );
        assert!(
            text.ends_with("stop.") || text.ends_with("there."),
            "{text}"
        );
    }

    #[test]
    fn opposite_turns_cancel_and_tiny_turns_vanish() {
        use Move::*;
        let plain = r2r().describe_moves(&[Walk(4.0)]);
        assert_eq!(
            r2r().describe_moves(&[Walk(2.0), Turn(30.0), Turn(-30.0), Walk(2.0)]),
            plain
        );
        assert_eq!(
            r2r().describe_moves(&[Walk(2.0), Turn(10.0), Walk(2.0)]),
            plain
        );
        let lower = plain.to_lowercase();
        assert!(
            !["turn left", "turn right", "turn around", "slight"]
                .iter()
                .any(|t| lower.contains(t)),
            "{plain}"
        );
    }

    #[test]
    fn directions_are_right() {
        use Move::*;
        let t = r2r()
            .describe_moves(&[Walk(3.0), Turn(-90.0), Walk(3.0), Turn(60.0), Walk(1.0)])
            .to_lowercase();
        let right = t.find("turn right").expect(&t);
        let left = t.find("turn left").expect(&t);
        assert!(right < left, "{t}");
        let t = rxr().describe_moves(&[Turn(-120.0), Walk(3.0)]);
        assert!(t.contains("right") && !t.contains("left"), "{t}");
    }

    #[test]
    fn height_changes_become_stairs() {
        let space = ActionSpace::PAPER;
        let event = |kind, count: u32, turn_deg: f64, rise_m| Event {
            kind,
            count,
            start_step: 0,
            end_step: 0,
            forward_m: if kind == EventKind::Forward {
                count as f64 * 0.25
            } else {
                0.0
            },
            turn_deg,
            text: String::new(),
            rise_m,
            parts: None,
        };
        let events = [
            event(EventKind::Forward, 12, 0.0, Some(0.05)),
            event(EventKind::Left, 3, 90.0, Some(0.0)),
            event(EventKind::Forward, 16, 0.0, Some(-2.8)),
        ];
        let t = r2r().describe(&events, space).to_lowercase();
        assert!(
            t.contains("turn left and") && t.contains("down the stairs"),
            "{t}"
        );
        assert!(!t.contains("up the stairs"), "{t}");
        let t = rxr().describe(&events, space);
        assert!(t.contains("down the stairs") && t.contains("bottom"), "{t}");
        // Small height changes (a ramp, pose noise) are not stairs.
        let flat = [event(EventKind::Forward, 12, 0.0, Some(0.6))];
        assert!(!r2r().describe(&flat, space).contains("stairs"));
        // A winding flight: steep walks split by turns add up to one flight of stairs going up.
        let winding = [
            event(EventKind::Forward, 12, 0.0, Some(0.0)),
            event(EventKind::Forward, 3, 0.0, Some(0.5)),
            event(EventKind::Right, 3, -90.0, Some(0.0)),
            event(EventKind::Forward, 3, 0.0, Some(0.6)),
            event(EventKind::Left, 3, 90.0, Some(0.0)),
            event(EventKind::Forward, 8, 0.0, Some(0.0)),
        ];
        let t = r2r().describe(&winding, space).to_lowercase();
        assert_eq!(t.matches("up the stairs").count(), 1, "{t}");
        assert!(t.find("three metres") < t.find("up the stairs"), "{t}");
        assert!(
            t.contains("turn left"),
            "the turn after the flight is said: {t}"
        );
        assert!(
            !t.contains("turn right"),
            "the turn inside the flight is not: {t}"
        );
    }

    #[test]
    fn motionless_routes_say_so() {
        let t = r2r().describe_moves(&[]);
        assert!(t.starts_with("Do not move"), "{t}");
        assert_eq!(
            rxr().describe_moves(&[Move::Turn(360.0)]),
            rxr().describe_moves(&[])
        );
    }

    #[test]
    fn long_routes_are_summarised_within_the_limit() {
        use Move::*;
        let mut route = Vec::new();
        for i in 0..60 {
            route.push(Walk(3.0 + (i % 4) as f64));
            route.push(Turn(if i % 2 == 0 { 170.0 } else { -170.0 }));
        }
        for style in [Style::R2r, Style::Rxr] {
            let t = Writer { style }.describe_moves(&route);
            assert!(
                word_count(&t) <= words(style).1,
                "{} words: {t}",
                word_count(&t)
            );
            assert!(t.contains("more"), "{t}");
        }
    }

    /// Every word the templates can produce. A template that names a landmark, room or object
    /// would add a word outside this list.
    const VOCABULARY: &str = "
        a about after ahead all along and anywhere are around at bear before bottom check degrees
        direction do down eight eighteen eighty eleven end ends face facing fifteen fifty first five
        follow following for forty forward four fourteen from go going half have hundred in is keep
        keeping left less line long look make metre metres more move need next nine nineteen ninety
        no not now nowhere of on one only opposite or place reach right roughly route same seven
        seventeen seventy simply six sixteen sixty slight slightly small so spot stairs start starts
        stay step stop straight take ten than that the then there thirteen thirty this three time to
        top total turn turns twelve twenty two until up wait walk walked walking way where whole
        will you your";

    fn check_vocabulary(text: &str) -> Result<(), TestCaseError> {
        let vocab: std::collections::HashSet<&str> = VOCABULARY.split_whitespace().collect();
        for w in text.split(|c: char| !c.is_alphanumeric() && c != '\'') {
            let w = w.to_lowercase();
            if w.is_empty() || w.chars().all(|c| c.is_ascii_digit()) {
                continue;
            }
            prop_assert!(
                vocab.contains(w.as_str()),
                "word {w:?} is not template vocabulary: {text}"
            );
        }
        Ok(())
    }

    fn route() -> impl Strategy<Value = Vec<Move>> {
        let m = prop_oneof![
            4 => (1u32..40).prop_map(|n| Move::Walk(n as f64 * 0.25)),
            1 => (1u32..40, -4.0f64..4.0).prop_map(|(n, h)| Move::Stairs(n as f64 * 0.25, h)),
            4 => (-12i32..=12).prop_map(|n| Move::Turn(n as f64 * 15.0)),
        ];
        proptest::collection::vec(m, 0..80)
    }

    proptest! {
        #[test]
        fn word_limits_hold_and_nothing_is_invented(route in route()) {
            let moving = !simplify(route.clone(), NEGLIGIBLE_TURN_DEG, 0.0).is_empty();
            for style in [Style::R2r, Style::Rxr] {
                let t = Writer { style }.describe_moves(&route);
                let (min, max, _) = words(style);
                let n = word_count(&t);
                prop_assert!(n <= max, "{} words > {}: {}", n, max, t);
                if moving {
                    prop_assert!(n >= min, "{} words < {}: {}", n, min, t);
                }
                check_vocabulary(&t)?;
                // Deterministic.
                prop_assert_eq!(&t, &Writer { style }.describe_moves(&route));
            }
        }

        /// Every turn that must be said is said, on its side; no turn or stairs is invented.
        #[test]
        // Walks of 0.75 m and more: between two flights of stairs the same way, a shorter one
        // ("take a small step") is read as one flight or two depending on how the flights'
        // lengths are phrased, while the route counts two (a known disagreement, issue 17).
        fn what_it_says_is_faithful_to_the_route(route in proptest::collection::vec(
            prop_oneof![
                3 => (3u32..40).prop_map(|n| Move::Walk(n as f64 * 0.25)),
                1 => (4u32..40, prop_oneof![-4.0f64..-1.0, 1.0f64..4.0])
                    .prop_map(|(n, h)| Move::Stairs(n as f64 * 0.25, h)),
                3 => (-12i32..=12).prop_map(|n| Move::Turn(n as f64 * 15.0)),
            ],
            0..10,
        )) {
            use crate::metrics::faithfulness::{Options, assess};
            for style in [Style::R2r, Style::Rxr] {
                let t = Writer { style }.describe_moves(&route);
                let f = assess(&t, &route, &Options::default());
                prop_assert_eq!(f.score(), 1.0, "{:?}\n{}\n{:?}", route, t, f);
            }
        }
    }
}

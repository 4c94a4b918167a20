//! Faithfulness: does an instruction tell the follower to do what the trajectory does? The n-gram
//! metrics reward wording; an instruction that says "left" where the route turns right loses one
//! word of many. This metric reads only the action content of the text ([`reading`]: turns with
//! their side and size, flights of stairs, distances, the stop) and aligns it with the route the
//! record's events make ([`crate::route`]). It needs no references, so it scores any speaker's
//! text, and it is the automatic counterpart of the paper's human Action and Direction ratings.
//!
//! The route's turns are its merged turns (consecutive turns add up) of at least
//! [`NOTICEABLE_DEG`]. Those of at least [`Options::min_turn_deg`] must be said; smaller ones may
//! be ("make a slight left" for 30 degrees is right, leaving it out is no error). A stated turn
//! may stand for several turns of the same side with only short walks between them ("turn
//! around" for two lefts a step apart). The alignment keeps the order and makes the fewest
//! errors: a wrong side, a turn the text leaves out (missing) or one the route does not make
//! (invented). Flights of stairs are compared by direction the same way.

pub mod reading;

use crate::route::Move;
pub use reading::{Side, Size, Stated, StatedTurn, read};

/// Route turns smaller than this are not turns at all (a nudge of one 15-degree step).
pub const NOTICEABLE_DEG: f64 = 20.0;

/// What counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Route turns of at least this many degrees must be said.
    pub min_turn_deg: f64,
    /// One stated turn may stand for route turns of one side this close together, metres of
    /// walking between them.
    pub merge_m: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            min_turn_deg: crate::route::MUST_SAY_TURN_DEG,
            merge_m: crate::route::MERGE_M,
        }
    }
}

/// A turn of the route: its signed angle (left positive), the walking before it, and whether it
/// must be said.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RouteTurn {
    deg: f64,
    walked_before_m: f64,
    required: bool,
}

/// The route's turns and its flights of stairs (up: true).
fn route_turns(route: &[Move], opts: &Options) -> (Vec<RouteTurn>, Vec<bool>, f64) {
    let mut turns = Vec::new();
    let mut stairs = Vec::new();
    let (mut walked, mut total) = (0.0, 0.0);
    // Stairs that go on the same way after a turn too small to notice are the same flight.
    let mut on_stairs = false;
    for m in crate::route::coalesce(route.to_vec()) {
        match m {
            Move::Turn(deg) => {
                let deg = crate::geometry::wrap_degrees(deg);
                if deg.abs() >= NOTICEABLE_DEG {
                    turns.push(RouteTurn {
                        deg,
                        walked_before_m: walked,
                        required: deg.abs() >= opts.min_turn_deg,
                    });
                    walked = 0.0;
                    on_stairs = false;
                }
            }
            Move::Walk(d) => {
                walked += d;
                total += d;
                on_stairs = false;
            }
            Move::Stairs(d, rise) => {
                walked += d;
                total += d;
                if !(on_stairs && stairs.last() == Some(&(rise > 0.0))) {
                    stairs.push(rise > 0.0);
                }
                on_stairs = true;
            }
        }
    }
    // A wiggle — turns a few steps apart that cancel out (a sidestep round a chair: left 45,
    // a step, right 45) — leaves the walker facing the way they went: nothing to say.
    let mut start = 0;
    while start < turns.len() {
        let mut end = start + 1;
        while end < turns.len() && turns[end].walked_before_m < opts.merge_m {
            end += 1;
        }
        let net: f64 = turns[start..end].iter().map(|t| t.deg).sum();
        if end - start > 1 && net.abs() < NOTICEABLE_DEG {
            turns[start..end]
                .iter_mut()
                .for_each(|t| t.required = false);
        }
        start = end;
    }
    // So is a turn undone a step or two later, among other turns.
    for j in 1..turns.len() {
        if turns[j].walked_before_m < opts.merge_m
            && (turns[j - 1].deg + turns[j].deg).abs() < NOTICEABLE_DEG
        {
            turns[j - 1].required = false;
            turns[j].required = false;
        }
    }
    (turns, stairs, total)
}

/// How one instruction fares against its route.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Faithfulness {
    /// Turns the text states.
    pub stated_turns: usize,
    /// Turns the route makes that must be said.
    pub route_turns: usize,
    /// Stated turns aligned with route turns of their side.
    pub right: usize,
    /// Stated turns aligned with a route turn of the other side.
    pub wrong: usize,
    /// Route turns that must be said and are not.
    pub missing: usize,
    /// Stated turns the route does not make.
    pub invented: usize,
    /// Of the right turns, those whose stated size fits the angle.
    pub right_size: usize,
    /// Stated turns of a side the route turns to as often or more, order aside: the right turns
    /// an instruction with its turns in any order could have.
    pub right_any_order: usize,
    /// Flights of stairs the text states in the route's direction, leaves out, or invents.
    pub stairs_right: usize,
    /// Flights of stairs the route takes and the text does not.
    pub stairs_missing: usize,
    /// Flights of stairs the text states and the route does not take.
    pub stairs_invented: usize,
    /// Whether the text says where to stop.
    pub says_stop: bool,
    /// The distances the text states, summed, metres.
    pub stated_m: Option<f64>,
    /// The distance the route walks, metres.
    pub route_m: f64,
}

impl Faithfulness {
    /// The share of the action content that agrees: right turns and flights of stairs over all
    /// that were stated or should have been (1 when the route makes no turn, takes no stairs and
    /// the text states none).
    pub fn score(&self) -> f64 {
        let right = self.right + self.stairs_right;
        let all = right
            + self.wrong
            + self.missing
            + self.invented
            + self.stairs_missing
            + self.stairs_invented;
        if all == 0 {
            1.0
        } else {
            right as f64 / all as f64
        }
    }
}

/// Whether stated turn `s` names a route turn of `deg` degrees in the right direction.
fn agrees(s: &StatedTurn, deg: f64) -> bool {
    match (s.size, s.side) {
        (Size::Around, _) => deg.abs() >= 110.0,
        (_, Some(Side::Left)) => deg > 0.0,
        (_, Some(Side::Right)) => deg < 0.0,
        // "turn 90 degrees": no side to be wrong about.
        (_, None) => true,
    }
}

/// Whether the size the text gives fits the angle, with the slack people take.
fn size_fits(s: &StatedTurn, deg: f64) -> bool {
    let a = deg.abs();
    match (s.deg, s.size) {
        (Some(d), _) => (d - a).abs() <= 30.0,
        (None, Size::Slight) => a < 75.0,
        (None, Size::Turn) => (40.0..150.0).contains(&a),
        (None, Size::Around) => a >= 110.0,
    }
}

/// An alignment's cost, compared in order: errors, then more right turns, then fewer wrong
/// sides (a stated turn of the wrong side where a small turn may be left out is an invention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
struct Cost {
    errors: usize,
    unright: isize,
    wrong: usize,
}

impl Cost {
    fn plus(self, errors: usize, right: usize, wrong: usize) -> Cost {
        Cost {
            errors: self.errors + errors,
            unright: self.unright - right as isize,
            wrong: self.wrong + wrong,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Step {
    Invented,
    Skipped,
    Matched(usize),
}

/// Aligns `text` with `route` (the record's route, see [`crate::record::Record::route`]).
pub fn assess(text: &str, route: &[Move], opts: &Options) -> Faithfulness {
    let stated = read(text);
    let said: Vec<StatedTurn> = stated
        .iter()
        .filter_map(|s| match s {
            Stated::Turn(t) => Some(*t),
            _ => None,
        })
        .collect();
    let (turns, flights, route_m) = route_turns(route, opts);
    let required = |j: usize| turns[j].required;
    let (n, m) = (said.len(), turns.len());
    // best[i][j]: the cheapest alignment of the first i stated and the first j route turns.
    let mut best = vec![vec![None::<(Cost, Step)>; m + 1]; n + 1];
    best[0][0] = Some((Cost::default(), Step::Skipped));
    for i in 0..=n {
        for j in 0..=m {
            let Some((cost, _)) = best[i][j] else {
                continue;
            };
            let mut offer = |i2: usize, j2: usize, c: Cost, step: Step| {
                if best[i2][j2].is_none_or(|(b, _)| c < b) {
                    best[i2][j2] = Some((c, step));
                }
            };
            if i < n {
                offer(i + 1, j, cost.plus(1, 0, 0), Step::Invented);
            }
            if j < m {
                offer(
                    i,
                    j + 1,
                    cost.plus(usize::from(required(j)), 0, 0),
                    Step::Skipped,
                );
            }
            if i < n {
                // Stated turn i for route turns j..=k of one side, close together.
                let mut net = 0.0;
                for k in j..m {
                    let t = turns[k];
                    if k > j
                        && (t.deg.signum() != turns[j].deg.signum()
                            || t.walked_before_m >= opts.merge_m)
                    {
                        break;
                    }
                    net += t.deg;
                    // Three lefts of 90 face the way one right does.
                    let ok = agrees(&said[i], crate::geometry::wrap_degrees(net));
                    let errors = usize::from(!ok);
                    offer(
                        i + 1,
                        k + 1,
                        cost.plus(errors, usize::from(ok), errors),
                        Step::Matched(j),
                    );
                }
            }
        }
    }
    // Walk back through the choices.
    let mut f = Faithfulness {
        stated_turns: n,
        route_turns: (0..m).filter(|&j| required(j)).count(),
        route_m,
        says_stop: stated.iter().any(|s| matches!(s, Stated::Stop)),
        ..Faithfulness::default()
    };
    let (mut i, mut j) = (n, m);
    while i > 0 || j > 0 {
        let Some((_, step)) = best[i][j] else { break };
        match step {
            Step::Invented => {
                f.invented += 1;
                i -= 1;
            }
            Step::Skipped => {
                j -= 1;
                f.missing += usize::from(required(j));
            }
            Step::Matched(first) => {
                let net =
                    crate::geometry::wrap_degrees(turns[first..j].iter().map(|t| t.deg).sum());
                let s = &said[i - 1];
                if agrees(s, net) {
                    f.right += 1;
                    f.right_size += usize::from(size_fits(s, net));
                } else {
                    f.wrong += 1;
                }
                i -= 1;
                j = first;
            }
        }
    }
    f.right_any_order = any_order(&said, &turns);
    // Stairs: by direction, in order.
    let stated_flights: Vec<Option<bool>> = stated
        .iter()
        .filter_map(|s| match s {
            Stated::Stairs(up) => Some(*up),
            _ => None,
        })
        .collect();
    f.stairs_right = matched_flights(&stated_flights, &flights);
    f.stairs_missing = flights.len() - f.stairs_right;
    f.stairs_invented = stated_flights.len() - f.stairs_right;
    let distances: Vec<f64> = stated
        .iter()
        .filter_map(|s| match s {
            Stated::Walk(d) => Some(*d),
            _ => None,
        })
        .collect();
    f.stated_m = (!distances.is_empty()).then(|| distances.iter().sum());
    f
}

/// Right turns with the order ignored: per direction, the fewer of stated and required.
fn any_order(said: &[StatedTurn], turns: &[RouteTurn]) -> usize {
    let kind = |around: bool, left: bool| (around, left);
    let mut stated = std::collections::HashMap::new();
    for s in said {
        let k = match (s.size, s.side) {
            (Size::Around, _) => kind(true, false),
            (_, Some(side)) => kind(false, side == Side::Left),
            (_, None) => continue,
        };
        *stated.entry(k).or_insert(0usize) += 1;
    }
    let mut route = std::collections::HashMap::new();
    for t in turns.iter().filter(|t| t.required) {
        let k = if t.deg.abs() >= 110.0 {
            kind(true, false)
        } else {
            kind(false, t.deg > 0.0)
        };
        *route.entry(k).or_insert(0usize) += 1;
    }
    stated
        .iter()
        .map(|(k, &c)| c.min(route.get(k).copied().unwrap_or(0)))
        .sum()
}

/// The longest in-order agreement of stated flights (direction or either) with the route's.
fn matched_flights(stated: &[Option<bool>], route: &[bool]) -> usize {
    let mut previous = vec![0usize; route.len() + 1];
    for s in stated {
        let mut row = vec![0usize; route.len() + 1];
        for (j, r) in route.iter().enumerate() {
            let along = if s.is_none_or(|s| s == *r) {
                previous[j] + 1
            } else {
                0
            };
            row[j + 1] = along.max(previous[j + 1]).max(row[j]);
        }
        previous = row;
    }
    previous[route.len()]
}

/// Faithfulness over a corpus.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Instructions.
    pub items: usize,
    /// Mean of the instructions' [`Faithfulness::score`].
    pub score: f64,
    /// Right sides over all aligned turns (right and wrong).
    pub direction: Option<f64>,
    /// Route turns left out, over the route turns that must be said.
    pub missing: Option<f64>,
    /// Stated turns the route does not make, over all stated turns.
    pub invented: Option<f64>,
    /// Right sizes over right turns.
    pub size: Option<f64>,
    /// Right turns in order over right turns in any order: below 1 when turns come in the wrong
    /// order.
    pub order: Option<f64>,
    /// Share of instructions with every turn and flight right and nothing missing or invented.
    pub exact: f64,
    /// Flights of stairs the route takes and the texts state / leave out / that the texts invent.
    pub stairs_right: usize,
    /// See `stairs_right`.
    pub stairs_missing: usize,
    /// See `stairs_right`.
    pub stairs_invented: usize,
    /// Share of instructions that say where to stop.
    pub says_stop: f64,
    /// Median over instructions that state distances of stated / walked metres.
    pub distance_ratio: Option<f64>,
}

impl Summary {
    /// The summary of `items` (`None` when empty).
    pub fn of(items: &[Faithfulness]) -> Option<Summary> {
        if items.is_empty() {
            return None;
        }
        let sum = |f: fn(&Faithfulness) -> usize| items.iter().map(f).sum::<usize>();
        let share = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
        let n = items.len() as f64;
        let (right, wrong) = (sum(|f| f.right), sum(|f| f.wrong));
        let mut ratios: Vec<f64> = items
            .iter()
            .filter_map(|f| Some(f.stated_m? / f.route_m).filter(|r| r.is_finite()))
            .collect();
        ratios.sort_by(f64::total_cmp);
        Some(Summary {
            items: items.len(),
            score: items.iter().map(Faithfulness::score).sum::<f64>() / n,
            direction: share(right, right + wrong),
            missing: share(sum(|f| f.missing), sum(|f| f.route_turns)),
            invented: share(sum(|f| f.invented), sum(|f| f.stated_turns)),
            size: share(sum(|f| f.right_size), right),
            order: share(right, sum(|f| f.right_any_order).max(right)),
            exact: items.iter().filter(|f| f.score() == 1.0).count() as f64 / n,
            stairs_right: sum(|f| f.stairs_right),
            stairs_missing: sum(|f| f.stairs_missing),
            stairs_invented: sum(|f| f.stairs_invented),
            says_stop: items.iter().filter(|f| f.says_stop).count() as f64 / n,
            distance_ratio: (!ratios.is_empty()).then(|| ratios[ratios.len() / 2]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::Move::{Stairs, Turn, Walk};
    use super::*;

    fn sides(text: &str) -> Vec<(Option<Side>, Size)> {
        read(text)
            .into_iter()
            .filter_map(|s| match s {
                Stated::Turn(t) => Some((t.side, t.size)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn turns_are_read_with_their_side_and_size() {
        use Side::{Left, Right};
        use Size::{Around, Slight, Turn};
        assert_eq!(
            sides("Turn LEFT, walk right away to the hall, then turn right; turn around."),
            [(Some(Left), Turn), (Some(Right), Turn), (None, Around)]
        );
        assert_eq!(sides("Make a U-turn and go back."), [(None, Around)]);
        assert_eq!(sides("All right, stop right there."), []);
        assert_eq!(
            sides("Bear left past the sofa and make a slight right, then take the first left."),
            [
                (Some(Left), Slight),
                (Some(Right), Slight),
                (Some(Left), Turn)
            ]
        );
        // Landmark sides are not turns; a side in the same phrase as a half turn is its side.
        assert_eq!(
            sides("Walk past the door on your right and the sink to the left of the oven."),
            []
        );
        assert_eq!(
            sides("Turn all the way around to your left."),
            [(Some(Left), Around)]
        );
        assert_eq!(
            sides("Turn slightly to your right, about thirty degrees. Left at the lamp."),
            [(Some(Right), Slight), (Some(Left), Turn)]
        );
        assert_eq!(sides("Turn 180 degrees and go."), [(None, Around)]);
        assert_eq!(
            sides("Turn right, roughly ninety degrees."),
            [(Some(Right), Turn)]
        );
    }

    #[test]
    fn stairs_distances_and_the_stop_are_read() {
        let read = read(
            "Walk up the stairs, at the top of the stairs walk about two and a half metres, \
             take ten steps and go downstairs. Wait by the door.",
        );
        assert_eq!(
            read,
            [
                Stated::Stairs(Some(true)),
                Stated::Walk(2.5),
                Stated::Stairs(Some(false)),
                Stated::Stop
            ]
        );
        assert_eq!(
            super::reading::read("walk 1.5 m then stop.")[0],
            Stated::Walk(1.5)
        );
    }

    #[test]
    fn stairs_on_after_a_turn_too_small_to_notice_are_one_flight() {
        let opts = Options::default();
        // Left 30 then right 15 on the stairs: 15 degrees in all, not a turn anyone says.
        let route = [
            Stairs(1.0, -1.0),
            Turn(30.0),
            Turn(-15.0),
            Stairs(1.0, -1.0),
        ];
        let f = assess(
            "Walk down the stairs for about two metres and stop.",
            &route,
            &opts,
        );
        assert_eq!((f.stairs_right, f.stairs_missing), (1, 0), "{f:?}");
        // A walk, or a turn one notices, between them: two flights.
        for between in [Walk(2.0), Turn(90.0)] {
            let route = [Stairs(1.0, -1.0), between, Stairs(1.0, -1.0)];
            let f = assess("Walk down the stairs and stop.", &route, &opts);
            assert_eq!((f.stairs_right, f.stairs_missing), (1, 1), "{between:?}");
        }
    }

    #[test]
    fn the_alignment_counts_right_wrong_missing_and_invented_turns() {
        let opts = Options::default();
        let route = [Walk(3.0), Turn(-90.0), Walk(2.0), Turn(90.0), Walk(1.0)];
        let f = assess(
            "Walk ahead, turn right, then turn left and stop.",
            &route,
            &opts,
        );
        assert_eq!((f.right, f.wrong, f.missing, f.invented), (2, 0, 0, 0));
        assert_eq!(f.score(), 1.0);
        assert!(f.says_stop);
        let f = assess("Walk ahead, turn left, then turn left.", &route, &opts);
        assert_eq!((f.right, f.wrong, f.missing, f.invented), (1, 1, 0, 0));
        let f = assess("Turn right.", &route, &opts);
        assert_eq!((f.right, f.missing, f.score()), (1, 1, 0.5));
        let f = assess("Turn right, turn left, turn right.", &route, &opts);
        assert_eq!((f.right, f.invented), (2, 1));
        // In the wrong order: one right in order, two in any order.
        let f = assess("Turn left, then turn right.", &route, &opts);
        assert_eq!((f.right, f.right_any_order), (1, 2));
        // A small turn may be said or not; two lefts a step apart may be one half turn.
        let route = [
            Turn(30.0),
            Walk(3.0),
            Turn(90.0),
            Walk(0.5),
            Turn(90.0),
            Walk(2.0),
        ];
        assert_eq!(assess("Turn around and walk.", &route, &opts).score(), 1.0);
        let f = assess("Make a slight left, walk, and turn around.", &route, &opts);
        assert_eq!((f.right, f.right_size, f.score()), (2, 2, 1.0));
        let f = assess("Turn left, walk, turn left, turn left.", &route, &opts);
        assert_eq!(f.score(), 1.0);
        // A sidestep (left, a step, right) need not be said; three lefts face right.
        let route = [Walk(2.0), Turn(45.0), Walk(0.5), Turn(-45.0), Walk(2.0)];
        assert_eq!(assess("Walk ahead.", &route, &opts).score(), 1.0);
        let route = [
            Turn(90.0),
            Walk(0.25),
            Turn(90.0),
            Walk(0.25),
            Turn(90.0),
            Walk(2.0),
        ];
        assert_eq!(assess("Turn right and walk.", &route, &opts).score(), 1.0);
        assert_eq!(assess("Walk on.", &[], &opts).score(), 1.0);
    }

    #[test]
    fn stairs_are_compared_by_direction() {
        let opts = Options::default();
        let route = [Walk(2.0), Stairs(4.0, 2.0), Walk(1.0)];
        let f = assess("Walk up the stairs.", &route, &opts);
        assert_eq!(
            (f.stairs_right, f.stairs_missing, f.stairs_invented),
            (1, 0, 0)
        );
        let f = assess("Walk down the stairs.", &route, &opts);
        assert_eq!(
            (f.stairs_right, f.stairs_missing, f.stairs_invented),
            (0, 1, 1)
        );
        let f = assess("Go downstairs.", &[Walk(3.0)], &opts);
        assert_eq!((f.stairs_invented, f.score()), (1, 0.0));
    }

    /// Real instructions nobody here wrote (R2R-CE train), labelled by hand:
    /// tests/fixtures/faithfulness/README.md.
    #[test]
    fn the_reader_agrees_with_hand_labels_of_human_instructions() {
        // The reader was revised after reading the first set; the second was labelled after
        // that and has not been used to change the reader.
        let sets = [
            ("r2r_train_annotated.jsonl", 30, 1),
            ("r2r_train_heldout.jsonl", 20, HELD_OUT_DISAGREEING),
        ];
        for (file, n, most) in sets {
            let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/faithfulness");
            agrees_with_labels(&format!("{dir}/{file}"), n, most);
        }
    }

    /// Of the 20 held-out instructions, how many the reader reads otherwise than labelled.
    const HELD_OUT_DISAGREEING: usize = 3;

    fn agrees_with_labels(path: &str, n: usize, most: usize) {
        let text = std::fs::read_to_string(path).unwrap();
        let mut disagree = Vec::new();
        let lines: Vec<&str> = text.lines().collect();
        for line in &lines {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let labels = |k: &str| -> Vec<String> {
                v[k].as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_str().unwrap().to_string())
                    .collect()
            };
            let (mut turns, mut stairs) = (Vec::new(), Vec::new());
            for s in read(v["text"].as_str().unwrap()) {
                match s {
                    Stated::Turn(t) => turns.push(
                        match (t.size, t.side) {
                            (Size::Around, _) => "A",
                            (_, Some(Side::Left)) => "L",
                            (_, Some(Side::Right)) => "R",
                            (_, None) => "?",
                        }
                        .to_string(),
                    ),
                    Stated::Stairs(up) => stairs.push(
                        match up {
                            Some(true) => "up",
                            Some(false) => "down",
                            None => "either",
                        }
                        .to_string(),
                    ),
                    _ => {}
                }
            }
            if turns != labels("turns") || stairs != labels("stairs") {
                disagree.push(format!(
                    "{}: read {turns:?} {stairs:?}, labelled {:?} {:?}",
                    v["text"],
                    labels("turns"),
                    labels("stairs")
                ));
            }
        }
        assert_eq!(lines.len(), n);
        let report = format!(
            "{path}: {} of {n} disagree:\n{}",
            disagree.len(),
            disagree.join("\n")
        );
        assert!(disagree.len() <= most, "{report}");
        eprintln!("{report}");
    }

    #[test]
    fn the_summary_pools_counts() {
        let opts = Options::default();
        let route = [Turn(-90.0), Walk(2.0)];
        let items = [
            assess("Turn right and walk two metres.", &route, &opts),
            assess("Turn left and walk four metres.", &route, &opts),
        ];
        let s = Summary::of(&items).unwrap();
        assert_eq!((s.score, s.direction, s.exact), (0.5, Some(0.5), 0.5));
        assert_eq!(s.distance_ratio, Some(2.0));
        assert_eq!(Summary::of(&[]), None);
    }
}

//! A route as a person would describe it: walks, flights of stairs and turns, from a record's
//! events. The built-in speaker writes it out; the faithfulness metric reads instructions against it.

use crate::actions::ActionSpace;
use crate::geometry::wrap_degrees;
use crate::record::{Event, EventKind, Record};

/// One thing a person would say: walk a distance, take stairs, or turn by a signed angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Move {
    /// Walk forward this many metres on the level.
    Walk(f64),
    /// Walk this many metres while climbing (rise > 0) or descending this many metres.
    Stairs(f64, f64),
    /// Turn by this many degrees, left positive.
    Turn(f64),
}

impl Move {
    /// Metres walked (none for a turn).
    pub fn distance(&self) -> f64 {
        match self {
            Move::Walk(d) | Move::Stairs(d, _) => *d,
            Move::Turn(_) => 0.0,
        }
    }
}

/// A turn this large must be said: leaving it out sends the follower the wrong way.
pub const MUST_SAY_TURN_DEG: f64 = 45.0;

/// Turns of one side less than this far apart (metres of walking) may be said as one ("turn
/// around" for two lefts a step apart); farther apart, they are two turns.
pub const MERGE_M: f64 = 1.5;

/// Walking that climbs or descends at least this steeply (rise over distance) may be stairs…
const STAIRS_SLOPE: f64 = 0.25;
/// …and is said to take the stairs once a flight of them changes height by this many metres.
const STAIRS_RISE_M: f64 = 1.0;

/// The walks and turns of a list of events, merged.
///
/// Stairs are recognised from the events' height changes (`rise_m`): a flight is a stretch of
/// steep walking in one direction, possibly with turns in between (landings, winding stairs),
/// that changes height by at least [`STAIRS_RISE_M`]. It becomes one [`Move::Stairs`]; the turns
/// inside it are part of taking the stairs and are not said separately.
pub fn moves(events: &[Event], space: ActionSpace) -> Vec<Move> {
    // Walks with their share of the event's height change.
    let mut raw: Vec<(Move, f64)> = Vec::new();
    for e in events {
        let rise = e.rise_m.unwrap_or(0.0);
        for r in e.runs() {
            let n = r.count as f64;
            raw.push(match r.kind {
                EventKind::Forward => {
                    let d = n * space.forward_m;
                    (
                        Move::Walk(d),
                        if e.forward_m > 0.0 {
                            rise * d / e.forward_m
                        } else {
                            0.0
                        },
                    )
                }
                EventKind::Left => (Move::Turn(n * space.turn_deg), 0.0),
                EventKind::Right => (Move::Turn(-n * space.turn_deg), 0.0),
                EventKind::Combo => continue,
            });
        }
    }
    let steep = |(m, rise): &(Move, f64), sign: f64| {
        m.distance() > 0.0 && rise * sign / m.distance() >= STAIRS_SLOPE
    };
    let mut out = Vec::with_capacity(raw.len());
    let mut i = 0;
    while i < raw.len() {
        let sign = raw[i].1.signum();
        if !steep(&raw[i], sign) {
            out.push(raw[i].0);
            i += 1;
            continue;
        }
        // Extend over steep walks of the same direction and the turns between them.
        let (mut end, mut j) = (i, i + 1);
        while j < raw.len() && (matches!(raw[j].0, Move::Turn(_)) || steep(&raw[j], sign)) {
            if steep(&raw[j], sign) {
                end = j;
            }
            j += 1;
        }
        let flight = &raw[i..=end];
        let rise: f64 = flight.iter().map(|x| x.1).sum();
        if rise.abs() >= STAIRS_RISE_M {
            out.push(Move::Stairs(
                flight.iter().map(|x| x.0.distance()).sum(),
                rise,
            ));
        } else {
            out.extend(flight.iter().map(|x| x.0));
        }
        i = end + 1;
    }
    coalesce(out)
}

/// Merges neighbouring moves of the same type and drops empty ones (turns that cancel out let the
/// walks around them join up).
pub fn coalesce(moves: Vec<Move>) -> Vec<Move> {
    let zero = |m: &Move| match m {
        Move::Walk(d) | Move::Stairs(d, _) => *d <= 1e-9,
        Move::Turn(a) => wrap_degrees(*a).abs() <= 1e-9,
    };
    let mut out: Vec<Move> = Vec::with_capacity(moves.len());
    for m in moves.into_iter().filter(|m| !zero(m)) {
        match (out.last_mut(), m) {
            (Some(Move::Walk(a)), Move::Walk(b)) => *a += b,
            (Some(Move::Stairs(a, h)), Move::Stairs(b, g)) if h.signum() == g.signum() => {
                *a += b;
                *h += g;
            }
            (Some(Move::Turn(a)), Move::Turn(b)) => {
                *a += b;
                if out.last().is_some_and(zero) {
                    out.pop();
                }
            }
            _ => out.push(m),
        }
    }
    out
}

/// The route of a record that has events and an action space (`None` otherwise).
pub fn of(record: &Record) -> Option<Vec<Move>> {
    Some(moves(record.events.as_deref()?, record.action_space?))
}

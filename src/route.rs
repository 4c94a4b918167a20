//! A route as a person would describe it: walks, flights of stairs and turns (a record's events
//! give it: [`crate::record::Record::route`]). The built-in speaker writes it out; the
//! faithfulness metric reads instructions against it. Nothing here knows records, so the metrics
//! can use it.

use crate::geometry::wrap_degrees;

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

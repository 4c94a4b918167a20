//! Procedural floor plans: a chain of rectangular rooms and corridors joined by doorways, with
//! furniture against the walls.
//!
//! Coordinates are Habitat's world frame (y up, floor at y = 0); points on the floor plane are
//! written [x, z].

use crate::rng::Rng;

/// The look of a surface: a base colour and a pattern.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Linear RGB in 0..1.
    pub color: [f32; 3],
    /// The pattern drawn over it.
    pub pattern: Pattern,
    /// Seeds the pattern's noise, so equal materials still differ.
    pub seed: u32,
}

/// Surface patterns, each with enough texture for feature tracking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// Mottled paint.
    Plaster,
    /// Vertical stripes with this period in metres.
    Stripes(f32),
    /// Floor boards this wide, along x or z.
    Planks(f32, bool),
    /// Square tiles this wide, with grout lines.
    Tiles(f32),
    /// Wood grain, for furniture.
    Wood,
}

/// A vertical wall face between two floor points, seen from the side its normal points to.
#[derive(Debug, Clone, PartialEq)]
pub struct Wall {
    /// Ends on the floor plane.
    pub a: [f64; 2],
    /// The other end.
    pub b: [f64; 2],
    /// Lowest height covered.
    pub y0: f64,
    /// Highest height covered.
    pub y1: f64,
    /// Unit normal on the floor plane, towards the side that sees the face.
    pub normal: [f64; 2],
    /// Its look.
    pub material: Material,
    /// Pictures hung on it: (start along the wall, end, bottom, top) in metres, and a seed.
    pub posters: Vec<([f64; 4], u32)>,
}

/// A box of furniture standing on the floor.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Floor-plane corner with the smallest coordinates.
    pub min: [f64; 2],
    /// The opposite corner.
    pub max: [f64; 2],
    /// Height of its top.
    pub height: f64,
    /// Its look.
    pub material: Material,
}

/// A rectangular room (or corridor).
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// Floor-plane corner with the smallest coordinates.
    pub min: [f64; 2],
    /// The opposite corner.
    pub max: [f64; 2],
    /// The floor's look.
    pub floor: Material,
}

impl Room {
    /// Whether a floor point is inside, at least `margin` from every wall.
    pub fn contains(&self, p: [f64; 2], margin: f64) -> bool {
        (0..2).all(|k| p[k] >= self.min[k] + margin && p[k] <= self.max[k] - margin)
    }

    fn overlaps(&self, o: &Room) -> bool {
        (0..2).all(|k| self.min[k] < o.max[k] - 1e-9 && o.min[k] < self.max[k] - 1e-9)
    }
}

/// A doorway in the wall between room `from` and room `from + 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Door {
    /// Centre on the floor plane.
    pub center: [f64; 2],
    /// The axis the wall is perpendicular to (0: the wall is x = const, 1: z = const).
    pub axis: usize,
    /// +1 or −1: the direction along `axis` from room `from` into the next room.
    pub sign: f64,
    /// Opening width.
    pub width: f64,
}

/// Height of every door's lintel.
pub const DOOR_HEIGHT: f64 = 2.1;

/// A whole floor plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The rooms, each joined to the next by `doors[i]`.
    pub rooms: Vec<Room>,
    /// The doorways.
    pub doors: Vec<Door>,
    /// Every wall face, lintels above doors included.
    pub walls: Vec<Wall>,
    /// Furniture.
    pub blocks: Vec<Block>,
    /// Ceiling height.
    pub height: f64,
    /// The ceiling's look.
    pub ceiling: Material,
}

fn wall_material(rng: &mut Rng) -> Material {
    let palette: [[f32; 3]; 6] = [
        [0.85, 0.82, 0.74],
        [0.70, 0.78, 0.82],
        [0.80, 0.70, 0.62],
        [0.72, 0.80, 0.66],
        [0.88, 0.86, 0.84],
        [0.62, 0.60, 0.70],
    ];
    let pattern = if rng.chance(0.4) {
        Pattern::Stripes(rng.range(0.12, 0.3) as f32)
    } else {
        Pattern::Plaster
    };
    Material {
        color: palette[rng.below(palette.len())],
        pattern,
        seed: rng.next_u32(),
    }
}

fn floor_material(rng: &mut Rng) -> Material {
    if rng.chance(0.5) {
        Material {
            color: [0.55, 0.38, 0.24],
            pattern: Pattern::Planks(rng.range(0.12, 0.22) as f32, rng.chance(0.5)),
            seed: rng.next_u32(),
        }
    } else {
        let c: [[f32; 3]; 3] = [[0.75, 0.74, 0.70], [0.45, 0.47, 0.50], [0.70, 0.62, 0.52]];
        Material {
            color: c[rng.below(3)],
            pattern: Pattern::Tiles(rng.range(0.3, 0.6) as f32),
            seed: rng.next_u32(),
        }
    }
}

impl Layout {
    /// A random plan of up to `rooms` rooms (at least two).
    pub fn random(rng: &mut Rng, rooms: usize) -> Layout {
        let height = rng.range(2.5, 2.8);
        let first = Room {
            min: [0.0, 0.0],
            max: [rng.range(3.5, 6.0), rng.range(3.5, 6.0)],
            floor: floor_material(rng),
        };
        let mut plan = Layout {
            rooms: vec![first],
            doors: Vec::new(),
            walls: Vec::new(),
            blocks: Vec::new(),
            height,
            ceiling: Material {
                color: [0.92, 0.92, 0.90],
                pattern: Pattern::Plaster,
                seed: rng.next_u32(),
            },
        };
        'grow: while plan.rooms.len() < rooms.max(2) {
            for _ in 0..40 {
                if let Some((room, door)) = plan.next_room(rng) {
                    plan.rooms.push(room);
                    plan.doors.push(door);
                    continue 'grow;
                }
            }
            break;
        }
        plan.build_walls(rng);
        plan
    }

    /// A room (or corridor) beside the last one, and the door between them, if it fits.
    fn next_room(&self, rng: &mut Rng) -> Option<(Room, Door)> {
        let last = self.rooms.last()?;
        let axis = rng.below(2);
        let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let other = 1 - axis;
        let corridor = rng.chance(0.35);
        // Depth along the door's axis, width along the wall.
        let (depth, width) = if corridor {
            (rng.range(4.0, 7.0), rng.range(1.6, 2.0))
        } else {
            (rng.range(3.0, 5.5), rng.range(3.0, 5.5))
        };
        let (lo, hi) = (last.min[other], last.max[other]);
        // The shared stretch of wall must hold a 1 m door with 0.4 m on each side.
        let start = rng.range(lo - width + 1.8, hi - 1.8);
        let (s0, s1) = (start, start + width);
        let (shared0, shared1) = (s0.max(lo), s1.min(hi));
        if shared1 - shared0 < 1.8 {
            return None;
        }
        let wall = if sign > 0.0 {
            last.max[axis]
        } else {
            last.min[axis]
        };
        let mut min = [0.0; 2];
        let mut max = [0.0; 2];
        min[other] = s0;
        max[other] = s1;
        if sign > 0.0 {
            min[axis] = wall;
            max[axis] = wall + depth;
        } else {
            min[axis] = wall - depth;
            max[axis] = wall;
        }
        let room = Room {
            min,
            max,
            floor: floor_material(rng),
        };
        if self.rooms.iter().any(|r| r.overlaps(&room)) {
            return None;
        }
        let mut center = [0.0; 2];
        center[axis] = wall;
        center[other] = rng.range(shared0 + 0.9, shared1 - 0.9);
        Some((
            room,
            Door {
                center,
                axis,
                sign,
                width: 1.0,
            },
        ))
    }

    /// The wall faces of every room, with doorways cut out and lintels above them.
    pub(super) fn build_walls(&mut self, rng: &mut Rng) {
        let mut walls = Vec::new();
        for (i, room) in self.rooms.iter().enumerate() {
            let material = wall_material(rng);
            for axis in 0..2 {
                for side in [room.min[axis], room.max[axis]] {
                    let inward = if side == room.min[axis] { 1.0 } else { -1.0 };
                    let other = 1 - axis;
                    let (lo, hi) = (room.min[other], room.max[other]);
                    // Openings on this side: doors of this room's walls.
                    let mut cuts: Vec<(f64, f64)> = self
                        .doors
                        .iter()
                        .enumerate()
                        .filter(|(k, d)| (*k == i || *k + 1 == i) && d.axis == axis)
                        .filter(|(_, d)| (d.center[axis] - side).abs() < 1e-9)
                        .map(|(_, d)| {
                            (
                                d.center[other] - d.width / 2.0,
                                d.center[other] + d.width / 2.0,
                            )
                        })
                        .collect();
                    cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let point = |s: f64| {
                        let mut p = [0.0; 2];
                        p[axis] = side;
                        p[other] = s;
                        p
                    };
                    let mut normal = [0.0; 2];
                    normal[axis] = inward;
                    let mut face = |s0: f64, s1: f64, y0: f64, y1: f64, rng: &mut Rng| {
                        if s1 - s0 < 1e-6 {
                            return;
                        }
                        let mut posters = Vec::new();
                        let len = s1 - s0;
                        if y0 == 0.0 && len > 1.4 {
                            for _ in 0..rng.below(3) {
                                let w = rng.range(0.4, 0.9).min(len - 0.4);
                                let at = rng.range(0.2, len - w - 0.2);
                                let bottom = rng.range(1.0, 1.5);
                                let h = rng.range(0.35, 0.7);
                                if posters.iter().all(|(p, _): &([f64; 4], u32)| {
                                    at > p[1] + 0.1 || at + w < p[0] - 0.1
                                }) {
                                    posters
                                        .push(([at, at + w, bottom, bottom + h], rng.next_u32()));
                                }
                            }
                        }
                        walls.push(Wall {
                            a: point(s0),
                            b: point(s1),
                            y0,
                            y1,
                            normal,
                            material,
                            posters,
                        });
                    };
                    let mut at = lo;
                    for (c0, c1) in cuts {
                        face(at, c0, 0.0, self.height, rng);
                        face(c0, c1, DOOR_HEIGHT, self.height, rng);
                        at = c1;
                    }
                    face(at, hi, 0.0, self.height, rng);
                }
            }
        }
        self.walls = walls;
    }

    /// Puts up to `per_room` pieces of furniture against the walls of each room, keeping
    /// clear of the doors and of every point in `keep_clear` (by `clearance` metres).
    pub fn furnish(
        &mut self,
        rng: &mut Rng,
        per_room: usize,
        keep_clear: &[[f64; 2]],
        clearance: f64,
    ) {
        let colors: [[f32; 3]; 5] = [
            [0.45, 0.30, 0.20],
            [0.30, 0.35, 0.55],
            [0.60, 0.20, 0.18],
            [0.25, 0.45, 0.30],
            [0.75, 0.72, 0.65],
        ];
        for room in self.rooms.clone() {
            for _ in 0..per_room {
                let (w, d) = (rng.range(0.6, 1.6), rng.range(0.4, 0.7));
                let height = rng.range(0.4, 1.1);
                let axis = rng.below(2);
                let other = 1 - axis;
                let at_min = rng.chance(0.5);
                let (lo, hi) = (room.min[other], room.max[other]);
                if hi - lo < w + 0.2 {
                    continue;
                }
                let s = rng.range(lo + 0.1, hi - w - 0.1);
                let mut min = [0.0; 2];
                let mut max = [0.0; 2];
                min[other] = s;
                max[other] = s + w;
                if at_min {
                    min[axis] = room.min[axis] + 0.02;
                    max[axis] = min[axis] + d;
                } else {
                    max[axis] = room.max[axis] - 0.02;
                    min[axis] = max[axis] - d;
                }
                let near = |p: [f64; 2], margin: f64| {
                    (0..2).all(|k| p[k] > min[k] - margin && p[k] < max[k] + margin)
                };
                if self.doors.iter().any(|door| near(door.center, 0.9))
                    || keep_clear.iter().any(|&p| near(p, clearance))
                    || self
                        .blocks
                        .iter()
                        .any(|b| (0..2).all(|k| b.min[k] < max[k] + 0.1 && min[k] < b.max[k] + 0.1))
                {
                    continue;
                }
                self.blocks.push(Block {
                    min,
                    max,
                    height,
                    material: Material {
                        color: colors[rng.below(colors.len())],
                        pattern: Pattern::Wood,
                        seed: rng.next_u32(),
                    },
                });
            }
        }
    }

    /// Whether a floor point is walkable: inside a room (or a doorway) at least `margin` from
    /// walls and furniture.
    pub fn walkable(&self, p: [f64; 2], margin: f64) -> bool {
        let in_room = self.rooms.iter().any(|r| r.contains(p, margin));
        let in_door = self.doors.iter().any(|d| {
            let other = 1 - d.axis;
            (p[d.axis] - d.center[d.axis]).abs() <= margin + 0.05
                && (p[other] - d.center[other]).abs() <= d.width / 2.0 - margin
        });
        let blocked = self
            .blocks
            .iter()
            .any(|b| (0..2).all(|k| p[k] > b.min[k] - margin && p[k] < b.max[k] + margin));
        (in_room || in_door) && !blocked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rooms_chain_without_overlapping_and_doors_sit_on_shared_walls() {
        for seed in 0..30 {
            let mut rng = Rng::new(seed);
            let plan = Layout::random(&mut rng, 4);
            assert!(plan.rooms.len() >= 2, "seed {seed}");
            assert_eq!(plan.doors.len(), plan.rooms.len() - 1);
            for (i, a) in plan.rooms.iter().enumerate() {
                for b in &plan.rooms[i + 1..] {
                    assert!(!a.overlaps(b), "seed {seed}");
                }
            }
            for (i, d) in plan.doors.iter().enumerate() {
                // Just inside each of the two rooms, on either side of the door.
                let mut before = d.center;
                before[d.axis] -= d.sign * 0.3;
                let mut after = d.center;
                after[d.axis] += d.sign * 0.3;
                assert!(plan.rooms[i].contains(before, 0.2), "seed {seed}");
                assert!(plan.rooms[i + 1].contains(after, 0.2), "seed {seed}");
                assert!(plan.walkable(d.center, 0.2), "seed {seed}");
            }
        }
    }
}

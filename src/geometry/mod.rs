//! Geometry, math only: poses and headings, and camera intrinsics (`camera`). What estimates
//! them from images (odometry, depth and pose models) is [`crate::perception`].
//!
//! Poses follow the Habitat convention that R2R-CE and RxR-CE use.
//!
//! The world is y-up; an agent (or camera) with identity rotation looks along its local −z axis, so
//! a positive rotation about +y turns it to the left. Headings (yaw) are in radians, 0 when facing
//! −z, increasing to the left.

use serde::{Deserialize, Serialize};

pub mod camera;
pub mod lens;

pub use camera::Camera;

/// A pose: position `t` = [x, y, z] and orientation `q` = [x, y, z, w] (local → world).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position in metres.
    pub t: [f64; 3],
    /// Unit quaternion, scalar last.
    pub q: [f64; 4],
}

impl Pose {
    /// A pose at `t` facing heading `yaw` (radians, left positive), upright.
    pub fn from_yaw(t: [f64; 3], yaw: f64) -> Pose {
        let (s, c) = (yaw / 2.0).sin_cos();
        Pose {
            t,
            q: [0.0, s, 0.0, c],
        }
    }

    /// A point in the pose's local frame, in world coordinates.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = rotate(self.q, p);
        [r[0] + self.t[0], r[1] + self.t[1], r[2] + self.t[2]]
    }

    /// The heading of the pose's forward axis projected on the floor plane.
    pub fn yaw(&self) -> f64 {
        let f = rotate(self.q, [0.0, 0.0, -1.0]);
        (-f[0]).atan2(-f[2])
    }
}

/// The unit floor-plane vector pointing along heading `yaw`.
pub fn forward_xz(yaw: f64) -> [f64; 2] {
    [-yaw.sin(), -yaw.cos()]
}

/// The heading that points from `from` to `to` on the floor plane (y ignored).
pub fn yaw_towards(from: [f64; 3], to: [f64; 3]) -> f64 {
    let (dx, dz) = (to[0] - from[0], to[2] - from[2]);
    (-dx).atan2(-dz)
}

/// Wraps an angle in degrees to (−180, 180].
pub fn wrap_degrees(a: f64) -> f64 {
    let r = a.rem_euclid(360.0);
    if r > 180.0 { r - 360.0 } else { r }
}

fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    // v' = v + 2w(u×v) + 2u×(u×v), with u the vector part.
    let u = [x, y, z];
    let uv = cross(u, v);
    let uuv = cross(u, uv);
    [
        v[0] + 2.0 * (w * uv[0] + uuv[0]),
        v[1] + 2.0 * (w * uv[1] + uuv[1]),
        v[2] + 2.0 * (w * uv[2] + uuv[2]),
    ]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_round_trips_and_left_is_positive() {
        for deg in [-170.0f64, -90.0, -30.0, 0.0, 15.0, 90.0, 179.0] {
            let p = Pose::from_yaw([0.0; 3], deg.to_radians());
            assert!((p.yaw().to_degrees() - deg).abs() < 1e-9, "{deg}");
        }
        // Facing −z and turning left by 90° faces −x.
        let f = forward_xz(90f64.to_radians());
        assert!((f[0] + 1.0).abs() < 1e-12 && f[1].abs() < 1e-12);
    }

    #[test]
    fn habitat_start_rotation_gives_expected_heading() {
        // val_seen episode 1: [0, sin(θ/2), 0, cos(θ/2)] with θ = 210°, i.e. a heading of −150°.
        let p = Pose {
            t: [0.0; 3],
            q: [0.0, 0.9659258262890683, 0.0, -0.25881904510252063],
        };
        assert!((wrap_degrees(p.yaw().to_degrees()) + 150.0).abs() < 1e-6);
        let y = yaw_towards([0.0; 3], [-1.0, 5.0, 0.0]);
        assert!((y.to_degrees() - 90.0).abs() < 1e-9);
    }

    #[test]
    fn wrap_degrees_range() {
        assert_eq!(wrap_degrees(180.0), 180.0);
        assert_eq!(wrap_degrees(-180.0), 180.0);
        assert_eq!(wrap_degrees(270.0), -90.0);
        assert_eq!(wrap_degrees(-390.0), -30.0);
    }
}

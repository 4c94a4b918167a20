//! Heading: the yaw of a camera about the world's up direction, and the turns it makes, as a
//! navigation instruction states them ("turn left", "turn around"): roll and pitch do not count,
//! a turn is a leg of the yaw between reversals.
//!
//! The definitions are those of `tools/motion_summary.py` beside the shared real sequences, so
//! that the numbers here can be read against theirs: the yaw of the camera's forward axis
//! projected on the plane across up, counter-clockwise seen from above (a left turn is
//! positive), unwrapped, resampled every 0.2 s against jitter; legs by a zig-zag that closes a
//! leg once the yaw has come back 15° from its extreme.

use nalgebra::{Rotation3, Vector3};

/// Seconds between the resampled yaws the legs are found on.
const STEP_S: f64 = 0.2;

/// A leg ends when the yaw has come back this far from its extreme, degrees.
const REVERSAL_DEG: f64 = 15.0;

/// The up direction of a camera path: the mean of the cameras' up axes (OpenCV's −y), which is
/// near the world's up for a camera held roughly upright.
pub fn mean_up(r: &[Rotation3<f64>]) -> Vector3<f64> {
    let s: Vector3<f64> = r.iter().map(|r| -(r * Vector3::y())).sum();
    s.try_normalize(1e-9).unwrap_or(-Vector3::y())
}

/// The unwrapped yaw, radians, of each orientation (camera-to-world, OpenCV camera axes) about
/// `up`.
pub fn yaws(r: &[Rotation3<f64>], up: &Vector3<f64>) -> Vec<f64> {
    let up = up.normalize();
    let a = if up.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (a - up * a.dot(&up)).normalize();
    let e2 = up.cross(&e1);
    let mut out: Vec<f64> = Vec::with_capacity(r.len());
    for rot in r {
        let f = rot * Vector3::z();
        let mut y = f.dot(&e2).atan2(f.dot(&e1));
        if let Some(&prev) = out.last() {
            let tau = std::f64::consts::TAU;
            y += tau * ((prev - y) / tau).round();
        }
        out.push(y);
    }
    out
}

/// The legs of the yaws `yaw` at times `t` (seconds, increasing), degrees, signed (left
/// positive), in order.
pub fn legs(t: &[f64], yaw: &[f64]) -> Vec<f64> {
    let Some((&t0, &t1)) = t.first().zip(t.last()) else {
        return Vec::new();
    };
    let steps = ((t1 - t0) / STEP_S + 1e-9).floor() as usize;
    let resampled: Vec<f64> = (0..=steps).map(|k| interpolate(t, yaw, t0 + k as f64 * STEP_S)).collect();
    let reversal = REVERSAL_DEG.to_radians();
    let (mut legs, mut start, mut extreme, mut direction) = (Vec::new(), resampled[0], resampled[0], 0i8);
    for &y in &resampled[1..] {
        if direction >= 0 && y > extreme {
            extreme = y;
            if y - start > 1e-9 {
                direction = 1;
            }
        } else if direction <= 0 && y < extreme {
            extreme = y;
            if start - y > 1e-9 {
                direction = -1;
            }
        }
        if (direction == 1 && extreme - y > reversal) || (direction == -1 && y - extreme > reversal) {
            legs.push(extreme - start);
            start = extreme;
            extreme = y;
            direction = -direction;
        }
    }
    legs.push(extreme - start);
    legs.into_iter().map(f64::to_degrees).collect()
}

/// `v` at time `x` by linear interpolation of the samples (`t` increasing), held at the ends.
fn interpolate(t: &[f64], v: &[f64], x: f64) -> f64 {
    let k = t.partition_point(|&u| u <= x);
    if k == 0 {
        return v[0];
    }
    if k == t.len() {
        return v[k - 1];
    }
    let (a, b) = (t[k - 1], t[k]);
    let s = if b > a { (x - a) / (b - a) } else { 0.0 };
    v[k - 1] + s * (v[k] - v[k - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turning(yaw_deg: &[f64]) -> Vec<Rotation3<f64>> {
        // OpenCV camera axes in a z-up world: a level camera looking along world x, turned
        // about world z (counter-clockwise seen from above, positive).
        let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        yaw_deg
            .iter()
            .map(|y| Rotation3::from_axis_angle(&Vector3::z_axis(), y.to_radians()) * base)
            .collect()
    }

    #[test]
    fn yaw_is_counter_clockwise_about_up_and_unwrapped() {
        let r = turning(&[0.0, 90.0, 179.0, 181.0, 270.0, 370.0]);
        let up = mean_up(&r);
        assert!((up - Vector3::z()).norm() < 1e-12);
        let y: Vec<f64> = yaws(&r, &up).iter().map(|v| (v - yaws(&r, &up)[0]).to_degrees()).collect();
        for (got, want) in y.iter().zip([0.0, 90.0, 179.0, 181.0, 270.0, 370.0]) {
            assert!((got - want).abs() < 1e-9, "{y:?}");
        }
        // Roll and pitch do not change the yaw.
        let tilted: Vec<Rotation3<f64>> = r.iter().map(|q| q * Rotation3::from_euler_angles(0.4, 0.0, 0.3)).collect();
        let yt = yaws(&tilted, &Vector3::z());
        let y0 = yaws(&r, &Vector3::z());
        assert!(yt.iter().zip(&y0).all(|(a, b)| ((a - yt[0]) - (b - y0[0])).abs() < 1e-9));
    }

    #[test]
    fn legs_close_at_a_reversal_of_fifteen_degrees() {
        // Left 90, back right 60, a wobble of 10 (no leg), then left 50.
        let path = [0.0, 45.0, 90.0, 60.0, 30.0, 40.0, 30.0, 55.0, 80.0];
        let t: Vec<f64> = (0..path.len()).map(|i| i as f64 * 0.2).collect();
        let y: Vec<f64> = path.iter().map(|d: &f64| d.to_radians()).collect();
        let l = legs(&t, &y);
        assert_eq!(l.len(), 3, "{l:?}");
        assert!((l[0] - 90.0).abs() < 1e-9 && (l[1] + 60.0).abs() < 1e-9 && (l[2] - 50.0).abs() < 1e-9);
    }
}

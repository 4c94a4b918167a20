//! World points into a keyframe's image, and whether the keyframe's depth hides them.

use crate::geometry::{Camera, Pose};

/// A point in the camera frame of `pose` (Habitat: x right, y up, looking along −z).
fn to_camera(pose: &Pose, p: [f64; 3]) -> [f64; 3] {
    // The inverse rotation is the conjugate quaternion.
    let [x, y, z, w] = pose.q;
    let inverse = Pose {
        t: [0.0; 3],
        q: [-x, -y, -z, w],
    };
    inverse.apply([p[0] - pose.t[0], p[1] - pose.t[1], p[2] - pose.t[2]])
}

/// Where world point `p` lands in the image of a camera at `pose`: pixel x, pixel y (continuous:
/// pixel (i, j) spans [i, i+1) × [j, j+1)) and depth along the viewing axis, or `None` behind the
/// camera.
pub fn project(camera: &Camera, pose: &Pose, p: [f64; 3]) -> Option<[f64; 3]> {
    let c = to_camera(pose, p);
    let z = -c[2];
    (z > 1e-4).then(|| {
        [
            camera.cx + camera.fx * c[0] / z,
            camera.cy - camera.fy * c[1] / z,
            z,
        ]
    })
}

/// The depth map's value under an image point, if the point is inside and the value is valid.
pub fn depth_at(camera: &Camera, depth: &[f32], u: f64, v: f64) -> Option<f64> {
    let (w, h) = (camera.width as f64, camera.height as f64);
    if !(u >= 0.0 && v >= 0.0 && u < w && v < h) {
        return None;
    }
    let d = depth[v as usize * camera.width as usize + u as usize] as f64;
    (d.is_finite() && d > 0.0).then_some(d)
}

/// Whether a projected point is in view and not behind the surface the depth map sees there by
/// more than `tolerance` metres. Without a depth map, everything in the image is visible.
pub fn visible(camera: &Camera, depth: Option<&[f32]>, p: &[f64; 3], tolerance: f64) -> bool {
    let inside =
        p[0] >= 0.0 && p[1] >= 0.0 && p[0] < camera.width as f64 && p[1] < camera.height as f64;
    match depth {
        None => inside,
        Some(d) => inside && depth_at(camera, d, p[0], p[1]).is_some_and(|s| p[2] <= s + tolerance),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_ahead_and_below_lands_below_the_centre() {
        let camera = Camera::from_hfov(320, 240, 90.0).unwrap();
        // Facing −z from 1.5 m up: the floor 3 m ahead is 1.5 m below the axis.
        let pose = Pose::from_yaw([0.0, 1.5, 0.0], 0.0);
        let p = project(&camera, &pose, [0.0, 0.0, -3.0]).unwrap();
        assert!((p[0] - 160.0).abs() < 1e-9 && (p[1] - (120.0 + 160.0 * 0.5)).abs() < 1e-9);
        assert!((p[2] - 3.0).abs() < 1e-12);
        // Turned 90° left (facing −x), −z is on the camera's right: 45° off the axis is the
        // image's right edge.
        let left = Pose::from_yaw([0.0, 1.5, 3.0], 90f64.to_radians());
        let ahead = project(&camera, &left, [-3.0, 1.5, 3.0]).unwrap();
        assert!((ahead[0] - 160.0).abs() < 1e-9 && (ahead[1] - 120.0).abs() < 1e-9);
        let right = project(&camera, &left, [-3.0, 1.5, 0.0]).unwrap();
        assert!((right[0] - 320.0).abs() < 1e-9, "{right:?}");
        assert!(project(&camera, &pose, [0.0, 0.0, 3.0]).is_none(), "behind");
    }

    #[test]
    fn a_wall_nearer_than_the_point_hides_it() {
        let camera = Camera::from_hfov(4, 4, 90.0).unwrap();
        let depth = vec![2.0f32; 16];
        assert!(visible(&camera, Some(&depth), &[1.0, 1.0, 2.1], 0.2));
        assert!(!visible(&camera, Some(&depth), &[1.0, 1.0, 2.3], 0.2));
        assert!(
            !visible(&camera, Some(&depth), &[4.0, 1.0, 1.0], 0.2),
            "outside"
        );
        assert!(visible(&camera, None, &[1.0, 1.0, 50.0], 0.2));
    }
}

//! The path ribbon: the upcoming route as a centreline in the keyframe's image.

use super::project::{project, visible};
use super::smooth::{self, Point};
use crate::geometry::{Camera, Pose};
pub use crate::preset::Preset;

/// Route points are lifted this far above the floor so that the ribbon is not lost in it.
const LIFT_M: f64 = 0.02;
/// Depth slack of the occlusion test, metres.
pub const OCCLUSION_M: f64 = 0.20;

/// The ribbon's centreline for a camera at `pose`, from the route's floor points in world
/// coordinates (the first one under the camera): the bottom-centre connector, then the visible
/// part of the route (entering through the bottom edge when it starts below the view),
/// smoothed. `None` when fewer than two route points are visible.
pub fn centreline(
    camera: &Camera,
    pose: &Pose,
    depth: Option<&[f32]>,
    route: &[[f64; 3]],
    preset: Preset,
) -> Option<Vec<Point>> {
    let projected: Vec<Point> = route
        .iter()
        .filter_map(|p| project(camera, pose, [p[0], p[1] + LIFT_M, p[2]]))
        .collect();
    // The floor just ahead is often below a landscape view: the route enters the image through
    // its bottom edge, where the part below the image meets the first visible point.
    let h = camera.height as f64;
    let first = projected
        .iter()
        .position(|p| visible(camera, depth, p, OCCLUSION_M))?;
    let mut seen: Vec<Point> = Vec::new();
    if first > 0 {
        let (a, b) = (projected[first - 1], projected[first]);
        if a[1] >= h - 2.0 && b[1] < a[1] {
            let t = (a[1] - (h - 2.0)) / (a[1] - b[1]);
            seen.push([a[0] + (b[0] - a[0]) * t, h - 2.0, a[2] + (b[2] - a[2]) * t]);
        }
    }
    seen.extend(
        projected[first..]
            .iter()
            .filter(|p| visible(camera, depth, p, OCCLUSION_M)),
    );
    if seen.len() < 2 {
        return None;
    }
    let path = match preset {
        // As the authors' released renderer: densified at 2 px, corners of 10° or more rounded
        // with quadratic Béziers.
        Preset::Reference => smooth::round_corners(&smooth::densify(&seen, 2.0), 10.0),
        // As the paper describes: densified, Chaikin corner cutting, two rounds of Gaussian
        // smoothing, then the occlusion test again on the smoothed points.
        Preset::Paper => {
            let cut = smooth::densify(&smooth::chaikin(&seen, 2), 2.0);
            let once = smooth::gaussian(&cut, 3.0);
            let smoothed = smooth::gaussian(&once, 3.0);
            // Smoothing may pull points over an edge into a wall: test them again.
            smoothed
                .into_iter()
                .filter(|p| visible(camera, depth, p, OCCLUSION_M))
                .collect()
        }
    };
    if path.len() < 2 {
        return None;
    }
    let mut line = smooth::connector(&path[0], camera.width, camera.height);
    line.extend(path);
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::from_hfov(256, 384, 90.0).unwrap()
    }

    #[test]
    fn a_straight_route_ahead_runs_up_the_middle_towards_the_horizon() {
        let c = camera();
        let pose = Pose::from_yaw([0.0, 1.25, 0.0], 0.0);
        let route: Vec<[f64; 3]> = (0..12).map(|i| [0.0, 0.0, -0.25 * i as f64]).collect();
        let line = centreline(&c, &pose, None, &route, Preset::Reference).unwrap();
        assert_eq!(line[0][..2], [128.0, 382.0]);
        assert!(line.iter().all(|p| (p[0] - 128.0).abs() < 1e-6), "{line:?}");
        // Further along is higher in the image, never above the horizon.
        assert!(line.windows(2).all(|w| w[1][1] <= w[0][1] + 1e-9));
        assert!(line.iter().all(|p| p[1] > c.cy));
    }

    #[test]
    fn a_route_that_starts_below_a_landscape_view_enters_through_its_bottom_edge() {
        // 70° landscape at 1.5 m: the floor is in view from 2.86 m on.
        let c = Camera::from_hfov(320, 240, 70.0).unwrap();
        let pose = Pose::from_yaw([0.0, 1.5, 0.0], 0.0);
        let route: Vec<[f64; 3]> = (0..14)
            .map(|i| [0.25 * i as f64 / 2.0, 0.0, -0.25 * i as f64])
            .collect();
        let line = centreline(&c, &pose, None, &route, Preset::Reference).unwrap();
        let entry = line
            .iter()
            .find(|p| (p[1] - 238.0).abs() < 1e-9 && p[0] != 160.0)
            .expect("an entry point");
        // The route bears right, so it enters right of the centre.
        assert!(entry[0] > 160.0, "{entry:?}");
        // Too short to reach the view: nothing.
        assert!(centreline(&c, &pose, None, &route[..8], Preset::Reference).is_none());
    }

    #[test]
    fn the_route_behind_a_wall_is_not_drawn() {
        let c = camera();
        let pose = Pose::from_yaw([0.0, 1.25, 0.0], 0.0);
        let route: Vec<[f64; 3]> = (0..20).map(|i| [0.0, 0.0, -0.25 * i as f64]).collect();
        // A wall 2 m ahead fills the upper image; below it the floor (depth to the floor).
        let mut depth = vec![0.0f32; (c.width * c.height) as usize];
        for y in 0..c.height {
            for x in 0..c.width {
                let below = y as f64 + 0.5 - c.cy;
                let floor = if below > 0.0 {
                    1.25 * c.fy / below
                } else {
                    f64::INFINITY
                };
                depth[(y * c.width + x) as usize] = floor.min(2.0) as f32;
            }
        }
        let line = centreline(&c, &pose, Some(&depth), &route, Preset::Reference).unwrap();
        let wall_row = c.cy + 1.25 * c.fy / 2.0;
        let furthest = line.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        // Up to the wall's foot (within the 0.2 m slack), and no further.
        let slack_row = c.cy + 1.25 * c.fy / 2.2;
        assert!(
            furthest >= slack_row - 1.0 && furthest <= wall_row + 20.0,
            "{furthest}"
        );
        for preset in [Preset::Reference, Preset::Paper] {
            let line = centreline(&c, &pose, Some(&depth), &route, preset).unwrap();
            assert!(
                line.iter().all(|p| p[2] <= 2.2 + 1e-9 || p[1] > 380.0),
                "{preset:?}"
            );
        }
        // Facing the wall from 0.1 m: nothing of the route is visible.
        let close = vec![0.1f32; depth.len()];
        assert!(centreline(&c, &pose, Some(&close), &route, Preset::Reference).is_none());
    }
}

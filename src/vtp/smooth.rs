//! Smoothing of a projected route in the image plane.
//!
//! Points are `[u, v, z]`: pixel coordinates and the camera depth of the route there, carried
//! along (interpolated like the pixels) so that smoothed points can still be tested against the
//! depth map. The `authors` preset densifies and rounds corners with quadratic Béziers, as the
//! authors' released renderer does; the `paper` preset densifies, cuts corners (Chaikin) and
//! smooths twice with a Gaussian, as the paper describes.

/// A route point in the image: pixel x, pixel y, depth in metres.
pub type Point = [f64; 3];

fn lerp(a: &Point, b: &Point, t: f64) -> Point {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn dist(a: &Point, b: &Point) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Resamples a polyline at `step` pixels of arc length: `max(2, floor(L / step) + 1)` points
/// evenly spread from the first point to the last.
pub fn densify(points: &[Point], step: f64) -> Vec<Point> {
    if points.len() < 2 {
        return points.to_vec();
    }
    let mut cum = vec![0.0];
    for w in points.windows(2) {
        cum.push(cum[cum.len() - 1] + dist(&w[0], &w[1]));
    }
    let total = cum[cum.len() - 1];
    let n = ((total / step).floor() as usize + 1).max(2);
    let mut out = Vec::with_capacity(n);
    let mut seg = 0;
    for i in 0..n {
        let s = total * i as f64 / (n - 1) as f64;
        while seg + 2 < cum.len() && cum[seg + 1] < s {
            seg += 1;
        }
        let len = cum[seg + 1] - cum[seg];
        let t = if len > 0.0 {
            ((s - cum[seg]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(lerp(&points[seg], &points[seg + 1], t));
    }
    out
}

/// Replaces every interior corner that turns by at least `min_deg` with a quadratic Bézier from
/// `c` before it to `c` after it (control point the corner), `c` = 22% of the shorter adjacent
/// segment, clamped to 2..12 px.
pub fn round_corners(points: &[Point], min_deg: f64) -> Vec<Point> {
    if points.len() < 3 {
        return points.to_vec();
    }
    let mut out = vec![points[0]];
    for i in 1..points.len() - 1 {
        let (a, p, b) = (&points[i - 1], &points[i], &points[i + 1]);
        let (lin, lout) = (dist(a, p), dist(p, b));
        let turn = if lin > 0.0 && lout > 0.0 {
            let (ux, uy) = ((p[0] - a[0]) / lin, (p[1] - a[1]) / lin);
            let (wx, wy) = ((b[0] - p[0]) / lout, (b[1] - p[1]) / lout);
            (ux * wx + uy * wy).clamp(-1.0, 1.0).acos().to_degrees()
        } else {
            0.0
        };
        if turn < min_deg {
            out.push(*p);
            continue;
        }
        let c = (0.22 * lin.min(lout)).clamp(2.0, 12.0);
        let q = lerp(p, a, (c / lin).min(1.0));
        let r = lerp(p, b, (c / lout).min(1.0));
        out.push(q);
        for k in 1..7 {
            let t = k as f64 / 7.0;
            let s = 1.0 - t;
            let mut x = [0.0; 3];
            for d in 0..3 {
                x[d] = s * s * q[d] + 2.0 * s * t * p[d] + t * t * r[d];
            }
            out.push(x);
        }
        out.push(r);
    }
    out.push(points[points.len() - 1]);
    out
}

/// Chaikin corner cutting: each segment gives its points at 1/4 and 3/4; the ends stay.
pub fn chaikin(points: &[Point], rounds: usize) -> Vec<Point> {
    let mut p = points.to_vec();
    for _ in 0..rounds {
        if p.len() < 3 {
            break;
        }
        let mut out = vec![p[0]];
        for w in p.windows(2) {
            out.push(lerp(&w[0], &w[1], 0.25));
            out.push(lerp(&w[0], &w[1], 0.75));
        }
        out.push(p[p.len() - 1]);
        p = out;
    }
    p
}

/// Gaussian smoothing along the polyline (by index, edges clamped), ends kept in place.
pub fn gaussian(points: &[Point], sigma: f64) -> Vec<Point> {
    if points.len() < 3 || sigma <= 0.0 {
        return points.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let weights: Vec<f64> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let n = points.len() as i64;
    let mut out = Vec::with_capacity(points.len());
    for i in 0..n {
        if i == 0 || i == n - 1 {
            out.push(points[i as usize]);
            continue;
        }
        let (mut acc, mut total) = ([0.0; 3], 0.0);
        for (j, w) in (-radius..=radius).zip(&weights) {
            let p = &points[(i + j).clamp(0, n - 1) as usize];
            for d in 0..3 {
                acc[d] += w * p[d];
            }
            total += w;
        }
        out.push(acc.map(|x| x / total));
    }
    out
}

/// The curve from the bottom-centre anchor `(w/2, h − 2)` up to the route's first point `s`
/// (a quadratic Bézier that leaves the anchor upwards), without `s` itself.
pub fn connector(s: &Point, w: u32, h: u32) -> Vec<Point> {
    let a = [w as f64 / 2.0, h as f64 - 2.0, s[2]];
    let d = dist(&a, s);
    if d < 2.0 {
        return vec![a];
    }
    let control = [
        (a[0] + s[0]) / 2.0,
        s[1].max(h as f64 - (26f64).min(0.22 * d)),
        s[2],
    ];
    (0..9)
        .map(|k| {
            let t = k as f64 / 9.0;
            let u = 1.0 - t;
            let mut x = [0.0; 3];
            for i in 0..3 {
                x[i] = u * u * a[i] + 2.0 * u * t * control[i] + t * t * s[i];
            }
            x
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn densify_spaces_points_evenly_and_keeps_the_ends() {
        let p = densify(&[[0.0, 0.0, 1.0], [10.0, 0.0, 2.0], [10.0, 10.0, 3.0]], 2.0);
        assert_eq!(p.len(), 11);
        assert_eq!(p[0], [0.0, 0.0, 1.0]);
        assert_eq!(p[10], [10.0, 10.0, 3.0]);
        for w in p.windows(2) {
            assert!((dist(&w[0], &w[1]) - 2.0).abs() < 1e-9);
        }
        // Depth is carried along with the pixels.
        assert!((p[5][2] - 2.0).abs() < 1e-9);
    }

    #[test]
    fn corners_are_rounded_inside_the_corner_and_straight_runs_kept() {
        let p = round_corners(
            &[[0.0, 0.0, 1.0], [50.0, 0.0, 1.0], [50.0, 50.0, 1.0]],
            10.0,
        );
        // q, six Bézier points and r replace the corner; the cut is 11 px (22% of 50).
        assert_eq!(p.len(), 2 + 8);
        assert_eq!(p[1], [39.0, 0.0, 1.0]);
        assert_eq!(p[8], [50.0, 11.0, 1.0]);
        // Long sides: the cut stops at 12 px.
        let long = round_corners(
            &[[0.0, 0.0, 1.0], [100.0, 0.0, 1.0], [100.0, 100.0, 1.0]],
            10.0,
        );
        assert_eq!(long[1], [88.0, 0.0, 1.0]);
        assert!(p[2..8].iter().all(|x| x[0] < 50.0 && x[1] > 0.0));
        let straight = [[0.0, 0.0, 1.0], [5.0, 0.1, 1.0], [10.0, 0.0, 1.0]];
        assert_eq!(round_corners(&straight, 10.0), straight.to_vec());
    }

    #[test]
    fn chaikin_and_gaussian_smooth_but_keep_the_ends() {
        let zigzag: Vec<Point> = (0..6)
            .map(|i| [i as f64 * 10.0, (i % 2) as f64 * 10.0, 1.0])
            .collect();
        let c = chaikin(&zigzag, 2);
        assert_eq!((c[0], c[c.len() - 1]), (zigzag[0], zigzag[5]));
        let g = gaussian(&densify(&c, 2.0), 3.0);
        let wiggle = |p: &[Point]| {
            p.iter().map(|x| x[1]).fold(0.0f64, f64::max)
                - p.iter().map(|x| x[1]).fold(f64::INFINITY, f64::min)
        };
        assert!(wiggle(&g[3..g.len() - 3]) < wiggle(&zigzag));
    }

    #[test]
    fn the_connector_rises_from_the_bottom_centre_to_the_route() {
        let c = connector(&[200.0, 300.0, 2.0], 256, 384);
        assert_eq!(c[0][..2], [128.0, 382.0]);
        assert!(c.iter().all(|p| p[1] <= 382.0 && p[1] >= 300.0));
        assert_eq!(connector(&[128.0, 381.0, 1.0], 256, 384).len(), 1);
    }
}

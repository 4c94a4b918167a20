//! Renders a floor plan from a camera: colour and exact depth by ray casting.
//!
//! The camera is upright (no pitch or roll), so a pixel column sees every wall at one depth and
//! a pixel row sees the floor (or ceiling) at one depth; each pixel only picks the nearest of
//! those its height allows. Textures fade their finer detail with distance (a pixel covers more
//! surface), which keeps them from shimmering on video.

use super::layout::{Layout, Material, Pattern};
use crate::geometry::{Camera, Pose};

/// One rendered view.
#[derive(Debug, Clone)]
pub struct View {
    /// RGB, 8 bits per channel, row by row.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis in metres, row by row.
    pub depth: Vec<f32>,
}

/// A vertical face as one pixel column sees it.
struct Hit {
    s: f64,
    y0: f64,
    y1: f64,
    /// Distance along the face from its first end, metres.
    along: f64,
    /// Which face: a wall index, or blocks after the walls.
    face: usize,
    /// The face's normal on the floor plane.
    normal: [f64; 2],
}

const LIGHT: [f64; 3] = [0.42, 0.82, 0.38];

/// Renders `plan` seen by `camera` at `pose` (on the floor), the eye `eye_height` above it.
pub fn render(plan: &Layout, camera: &Camera, pose: &Pose, eye_height: f64) -> View {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let eye = [pose.t[0], eye_height, pose.t[2]];
    let yaw = pose.yaw();
    let (sin, cos) = yaw.sin_cos();
    // Per column: the horizontal ray direction (for depth 1), and the faces it meets.
    let columns: Vec<usize> = (0..w).collect();
    let hits = crate::parallel::map(&columns, |&u| {
        let x = (u as f64 + 0.5 - camera.cx) / camera.fx;
        // Camera x right, −z forward, turned by the heading about +y.
        let d = [x * cos - sin, -x * sin - cos];
        let mut hits = column_hits(plan, [eye[0], eye[2]], d);
        hits.sort_by(|a, b| a.s.total_cmp(&b.s));
        (d, hits)
    });
    let rows: Vec<usize> = (0..h).collect();
    let lines = crate::parallel::map(&rows, |&v| {
        let dy = -(v as f64 + 0.5 - camera.cy) / camera.fy;
        let mut rgb = vec![0u8; 3 * w];
        let mut depth = vec![0f32; w];
        for u in 0..w {
            let (d, col) = &hits[u];
            let (s, color) = shade_pixel(plan, camera, eye, *d, dy, col);
            depth[u] = s as f32;
            for c in 0..3 {
                rgb[3 * u + c] = (color[c].clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + 0.5) as u8;
            }
        }
        (rgb, depth)
    });
    let mut view = View {
        rgb: Vec::with_capacity(3 * w * h),
        depth: Vec::with_capacity(w * h),
    };
    for (rgb, depth) in lines {
        view.rgb.extend(rgb);
        view.depth.extend(depth);
    }
    view
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Where the ray from `o` along `d` (per unit depth) crosses segment a–b facing `normal`:
/// (depth, distance along from a).
fn cross_segment(
    o: [f64; 2],
    d: [f64; 2],
    a: [f64; 2],
    b: [f64; 2],
    normal: [f64; 2],
) -> Option<(f64, f64)> {
    if d[0] * normal[0] + d[1] * normal[1] >= 0.0 {
        return None;
    }
    let e = [b[0] - a[0], b[1] - a[1]];
    let den = cross(d, e);
    if den.abs() < 1e-12 {
        return None;
    }
    let ao = [a[0] - o[0], a[1] - o[1]];
    let s = cross(ao, e) / den;
    let f = cross(ao, d) / den;
    (s > 1e-6 && (0.0..=1.0).contains(&f)).then(|| (s, f * (e[0] * e[0] + e[1] * e[1]).sqrt()))
}

fn column_hits(plan: &Layout, o: [f64; 2], d: [f64; 2]) -> Vec<Hit> {
    let mut hits = Vec::new();
    for (i, wall) in plan.walls.iter().enumerate() {
        if let Some((s, along)) = cross_segment(o, d, wall.a, wall.b, wall.normal) {
            hits.push(Hit {
                s,
                y0: wall.y0,
                y1: wall.y1,
                along,
                face: i,
                normal: wall.normal,
            });
        }
    }
    for (i, b) in plan.blocks.iter().enumerate() {
        let corners = [
            ([b.min[0], b.min[1]], [b.max[0], b.min[1]], [0.0, -1.0]),
            ([b.max[0], b.min[1]], [b.max[0], b.max[1]], [1.0, 0.0]),
            ([b.max[0], b.max[1]], [b.min[0], b.max[1]], [0.0, 1.0]),
            ([b.min[0], b.max[1]], [b.min[0], b.min[1]], [-1.0, 0.0]),
        ];
        for (a, e, n) in corners {
            if let Some((s, along)) = cross_segment(o, d, a, e, n) {
                hits.push(Hit {
                    s,
                    y0: 0.0,
                    y1: b.height,
                    along,
                    face: plan.walls.len() + i,
                    normal: n,
                });
            }
        }
    }
    hits
}

fn shade_pixel(
    plan: &Layout,
    camera: &Camera,
    eye: [f64; 3],
    d: [f64; 2],
    dy: f64,
    col: &[Hit],
) -> (f64, [f64; 3]) {
    // Floor, ceiling, and furniture tops: horizontal planes.
    let mut best: Option<(f64, [f64; 3])> = None;
    let plane = |y: f64| (y - eye[1]) / dy;
    if dy < 0.0 {
        let s = plane(0.0);
        let p = [eye[0] + s * d[0], eye[2] + s * d[1]];
        let floor = plan
            .rooms
            .iter()
            .find(|r| r.contains(p, -0.01))
            .map_or(plan.rooms[0].floor, |r| r.floor);
        best = Some((
            s,
            texture(&floor, p[0], p[1], s / camera.fx, [0.0, 1.0, 0.0]),
        ));
        for b in &plan.blocks {
            let s = plane(b.height);
            let p = [eye[0] + s * d[0], eye[2] + s * d[1]];
            if s > 0.0
                && best.is_none_or(|(bs, _)| s < bs)
                && (0..2).all(|k| p[k] >= b.min[k] && p[k] <= b.max[k])
            {
                best = Some((
                    s,
                    texture(&b.material, p[0], p[1], s / camera.fx, [0.0, 1.0, 0.0]),
                ));
            }
        }
    } else if dy > 0.0 {
        let s = plane(plan.height);
        let p = [eye[0] + s * d[0], eye[2] + s * d[1]];
        best = Some((
            s,
            texture(&plan.ceiling, p[0], p[1], s / camera.fx, [0.0, -1.0, 0.0]),
        ));
    }
    for hit in col {
        if best.is_some_and(|(bs, _)| bs <= hit.s) {
            break;
        }
        let y = eye[1] + hit.s * dy;
        if y < hit.y0 || y > hit.y1 {
            continue;
        }
        let normal = [hit.normal[0], 0.0, hit.normal[1]];
        let color = if hit.face < plan.walls.len() {
            let wall = &plan.walls[hit.face];
            match wall
                .posters
                .iter()
                .find(|(r, _)| hit.along >= r[0] && hit.along <= r[1] && y >= r[2] && y <= r[3])
            {
                Some((r, seed)) => poster(
                    *seed,
                    (hit.along - r[0]) / (r[1] - r[0]),
                    (y - r[2]) / (r[3] - r[2]),
                    normal,
                ),
                None => {
                    let mut c = texture(&wall.material, hit.along, y, hit.s / camera.fx, normal);
                    if y < 0.1 {
                        // A skirting board.
                        c = [c[0] * 0.45, c[1] * 0.42, c[2] * 0.40];
                    }
                    c
                }
            }
        } else {
            let b = &plan.blocks[hit.face - plan.walls.len()];
            texture(&b.material, hit.along, y, hit.s / camera.fx, normal)
        };
        best = Some((hit.s, color));
        break;
    }
    let (s, c) = best.unwrap_or((plan.height * 10.0, [0.0; 3]));
    // A little haze with distance, as indoor lighting falls off.
    let fade = (1.0 / (1.0 + 0.04 * s)).max(0.4);
    (s, [c[0] * fade, c[1] * fade, c[2] * fade])
}

fn lambert(normal: [f64; 3]) -> f64 {
    let n = normal[0] * LIGHT[0] + normal[1] * LIGHT[1] + normal[2] * LIGHT[2];
    0.62 + 0.38 * n.abs()
}

fn hash(x: i64, y: i64, seed: u32) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (seed as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1].
fn noise(x: f64, y: f64, seed: u32) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (i, j) = (xf as i64, yf as i64);
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let a = hash(i, j, seed) + sx * (hash(i + 1, j, seed) - hash(i, j, seed));
    let b = hash(i, j + 1, seed) + sx * (hash(i + 1, j + 1, seed) - hash(i, j + 1, seed));
    a + sy * (b - a)
}

/// Noise over octaves from `base` cycles per metre, each faded out once a pixel (`footprint`
/// metres) covers most of its cycle.
fn fbm(x: f64, y: f64, seed: u32, base: f64, footprint: f64) -> f64 {
    let (mut sum, mut weight, mut f, mut amp) = (0.0, 0.0, base, 1.0);
    for k in 0..4 {
        let visible = (1.0 - (f * footprint - 0.25) / 0.25).clamp(0.0, 1.0);
        sum += amp * visible * (noise(x * f, y * f, seed.wrapping_add(k)) - 0.5);
        weight += amp;
        f *= 2.0;
        amp *= 0.55;
    }
    0.5 + sum / weight
}

/// A soft 0/1 edge: 1 within `width` of a multiple of `period`, blurred over a pixel.
fn lines(x: f64, period: f64, width: f64, footprint: f64) -> f64 {
    let r = x.rem_euclid(period);
    let dist = r.min(period - r);
    let blur = footprint.max(1e-4);
    (1.0 - (dist - width / 2.0) / blur).clamp(0.0, 1.0)
}

/// Scattered marks a few centimetres across (0 to 1), so that walls have corners to track.
fn marks(x: f64, y: f64, seed: u32, footprint: f64) -> f64 {
    let n = noise(x * 9.0, y * 9.0, seed ^ 0xAA);
    let visible = (1.0 - (9.0 * footprint - 0.25) / 0.25).clamp(0.0, 1.0);
    ((n - 0.78) / 0.06).clamp(0.0, 1.0) * visible
}

fn texture(m: &Material, x: f64, y: f64, footprint: f64, normal: [f64; 3]) -> [f64; 3] {
    let c = m.color.map(|v| v as f64);
    let seed = m.seed;
    let (tone, tint) = match m.pattern {
        Pattern::Plaster => {
            // Mottled paint with fine speckle, so that bare walls still have corners to track.
            let mottle = fbm(x, y, seed, 2.5, footprint);
            let speckle = fbm(x, y, seed ^ 0x55, 14.0, footprint);
            (
                0.62 + 0.55 * mottle + 0.35 * (speckle - 0.5) - 0.35 * marks(x, y, seed, footprint),
                0.0,
            )
        }
        Pattern::Stripes(p) => {
            let band = ((x / p as f64).floor() as i64).rem_euclid(2) as f64;
            let soft = lines(x, p as f64, 0.004, footprint);
            let tone =
                0.82 + 0.12 * band + 0.3 * (fbm(x, y, seed, 3.0, footprint) - 0.5) - 0.15 * soft;
            (tone - 0.3 * marks(x, y, seed, footprint), 0.06 * band)
        }
        Pattern::Planks(width, along_x) => {
            let (across, along) = if along_x { (y, x) } else { (x, y) };
            let board = (across / width as f64).floor() as i64;
            let shift = hash(board, 0, seed) * 3.0;
            let grain = fbm(along * 0.6 + shift, across * 12.0, seed, 1.0, footprint);
            let seam = lines(across, width as f64, 0.006, footprint).max(lines(
                along + shift,
                1.6,
                0.006,
                footprint,
            ));
            (
                0.7 + 0.35 * hash(board, 1, seed) + 0.4 * (grain - 0.5) - 0.45 * seam,
                0.0,
            )
        }
        Pattern::Tiles(size) => {
            let s = size as f64;
            let (i, j) = ((x / s).floor() as i64, (y / s).floor() as i64);
            let grout = lines(x, s, 0.01, footprint).max(lines(y, s, 0.01, footprint));
            (
                0.85 + 0.2 * hash(i, j, seed) + 0.25 * (fbm(x, y, seed, 4.0, footprint) - 0.5)
                    - 0.5 * grout,
                0.0,
            )
        }
        Pattern::Wood => {
            let g = fbm(x * 1.5, y * 9.0, seed, 1.0, footprint);
            (0.75 + 0.5 * (g - 0.5), 0.0)
        }
    };
    let light = lambert(normal) * tone;
    [c[0] * light + tint, c[1] * light + tint * 0.5, c[2] * light]
}

/// A framed picture: a grid of coloured patches, (u, v) in 0..1 across it.
fn poster(seed: u32, u: f64, v: f64, normal: [f64; 3]) -> [f64; 3] {
    let light = lambert(normal);
    if !(0.06..=0.94).contains(&u) || !(0.06..=0.94).contains(&v) {
        return [0.12 * light, 0.1 * light, 0.08 * light];
    }
    let cells = 3 + (seed % 4) as i64;
    let (i, j) = ((u * cells as f64) as i64, (v * cells as f64) as i64);
    let c = [hash(i, j, seed), hash(i, j, seed ^ 1), hash(i, j, seed ^ 2)];
    [c[0] * light, c[1] * light, c[2] * light]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn depth_is_exact_on_walls_and_floor() {
        let mut rng = Rng::new(3);
        let mut plan = Layout::random(&mut rng, 2);
        plan.rooms.truncate(1);
        plan.rooms[0].min = [0.0, 0.0];
        plan.rooms[0].max = [4.0, 4.0];
        plan.doors.clear();
        plan.blocks.clear();
        plan.build_walls(&mut rng);
        let camera = Camera::from_hfov(64, 48, 60.0).unwrap();
        // Facing −z from z = 3.9: every pixel that sees the far wall has depth 3.9.
        let view = render(&plan, &camera, &Pose::from_yaw([2.0, 0.0, 3.9], 0.0), 1.5);
        assert!((view.depth[24 * 64 + 32] - 3.9).abs() < 1e-5);
        assert!((view.depth[10 * 64 + 5] - 3.9).abs() < 1e-5);
        // The bottom row sees the floor 1.5 m down, nearer than the wall.
        let dy = (47.5 - camera.cy) / camera.fy;
        assert!((view.depth[47 * 64 + 32] as f64 - 1.5 / dy).abs() < 1e-4);
        // Turned left by 90°, facing −x from x = 2.
        let view = render(
            &plan,
            &camera,
            &Pose::from_yaw([2.0, 0.0, 3.0], 90f64.to_radians()),
            1.5,
        );
        assert!((view.depth[24 * 64 + 32] - 2.0).abs() < 1e-5);
        assert_eq!(view.rgb.len(), 64 * 48 * 3);
        // Textured, not flat: many levels of green.
        let levels: std::collections::HashSet<u8> = view.rgb.chunks(3).map(|p| p[1]).collect();
        assert!(levels.len() > 30, "{}", levels.len());
    }
}

//! What real footage has and a clean tour lacks: a hand-held camera's shake, something large
//! moving through the view while the camera stands still, and a lens that distorts.
//!
//! They test that tracking does not turn either into walking or turning. The shake is smooth
//! noise (a few sinusoids per axis, 0.7–4 Hz, as hand tremor and footsteps) in yaw, pitch, roll
//! and position; the renderer draws upright cameras only, so pitch and roll are applied to the
//! upright view as the homography of a pure rotation (exact for any scene; the few pixels the
//! upright view does not cover repeat its border). The mover is a tall tiled crate carried
//! across the view in front of where the tour starts and back, coming as near as 1 m. A
//! distorting lens (the tour camera's `lens`) sees a wider pinhole view resampled through it.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};

use super::Tour;
use super::layout::{Block, Material, Pattern};
use super::render::{View, render};
use crate::geometry::{Camera, Pose, forward_xz};
use crate::rng::Rng;

/// Disturbances added to a tour.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Footage {
    /// Hand-held shake: the largest rotation about each axis, degrees (0: none).
    pub shake_deg: f64,
    /// Hand-held shake: the largest displacement along each axis, metres.
    pub shake_m: f64,
    /// A large textured crate carried across the view.
    pub mover: bool,
}

impl Footage {
    /// Whether it adds anything.
    pub fn is_plain(&self) -> bool {
        self.shake_deg == 0.0 && self.shake_m == 0.0 && !self.mover
    }
}

/// The shake at one instant: rotation (radians) and displacement (metres, in the agent's
/// frame: right, up, back).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Shake {
    yaw: f64,
    pitch: f64,
    roll: f64,
    offset: [f64; 3],
}

/// Smooth noise in −1..1: three sinusoids of random frequency and phase, drawn from `seed`.
fn wobble(seed: u64, t: f64) -> f64 {
    let mut rng = Rng::new(seed);
    let mut v = 0.0;
    for k in 0..3 {
        let f = rng.range(0.7, 4.0);
        let phase = rng.range(0.0, std::f64::consts::TAU);
        v += (std::f64::consts::TAU * f * t + phase).sin() / (k as f64 + 1.0);
    }
    v / (1.0 + 0.5 + 1.0 / 3.0)
}

fn shake_at(footage: &Footage, seed: u64, t: f64) -> Shake {
    let channel = |c: u64| wobble(seed.wrapping_mul(31).wrapping_add(1000 + c), t);
    let r = footage.shake_deg.to_radians();
    let m = footage.shake_m;
    Shake {
        yaw: r * channel(0),
        pitch: r * channel(1),
        roll: r * channel(2),
        offset: [m * channel(3), m * channel(4), m * channel(5)],
    }
}

/// The crate at time `t` of a tour lasting `duration` seconds that starts at `start`.
fn mover_at(start: &Pose, t: f64, duration: f64) -> Block {
    let yaw = start.yaw();
    let f = forward_xz(yaw);
    let right = [-f[1], f[0]];
    // Across and back, −1.2 m to +1.2 m from the line of sight, coming closest (1.0 m, where it
    // fills half the view of a 70° camera) as it crosses it.
    let phase = (t / duration.max(1e-6) * 2.0).min(2.0);
    let along = if phase <= 1.0 { phase } else { 2.0 - phase };
    let side = -1.2 + 2.4 * along;
    let d = 1.8 - 0.8 * (std::f64::consts::PI * along).sin();
    let half = 0.3;
    let c = [
        start.t[0] + d * f[0] + side * right[0],
        start.t[2] + d * f[1] + side * right[1],
    ];
    Block {
        min: [c[0] - half, c[1] - half],
        max: [c[0] + half, c[1] + half],
        height: 1.9,
        material: Material {
            color: [0.8, 0.35, 0.2],
            pattern: Pattern::Tiles(0.12),
            seed: 77,
        },
    }
}

/// The true camera pose at frame `k` of `tour`, shake included.
pub fn camera_pose(tour: &Tour, k: usize) -> Pose {
    let frame = &tour.frames[k];
    let mut p = frame.pose;
    p.t[1] = tour.spec.eye_height;
    if tour.footage.shake_deg == 0.0 && tour.footage.shake_m == 0.0 {
        return p;
    }
    let s = shake_at(&tour.footage, tour.spec.seed, frame.t);
    let yaw = p.yaw() + s.yaw;
    let (f, up) = (forward_xz(p.yaw()), s.offset[1]);
    let right = [-f[1], f[0]];
    // Back is −forward.
    let t = [
        p.t[0] + s.offset[0] * right[0] - s.offset[2] * f[0],
        p.t[1] + up,
        p.t[2] + s.offset[0] * right[1] - s.offset[2] * f[1],
    ];
    let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw) * tilt(&s);
    Pose {
        t,
        q: [q.i, q.j, q.k, q.w],
    }
}

/// The pitch and roll of a shake, in the camera's frame (Habitat's: x right, y up, looking −z).
fn tilt(s: &Shake) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), s.pitch)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), s.roll)
}

/// Renders frame `k` of `tour` with its footage's disturbances, through its camera's lens.
pub fn render_frame(tour: &Tour, k: usize) -> View {
    let camera = &tour.spec.camera;
    // The renderer draws pinhole views; a distorting lens sees a pinhole view resampled, one
    // large enough to hold every ray the lens sees.
    let pinhole = if camera.lens.is_pinhole() { *camera } else { covering_pinhole(camera) };
    let pose = camera_pose(tour, k);
    let agent = Pose::from_yaw([pose.t[0], 0.0, pose.t[2]], pose.yaw());
    let eye = pose.t[1];
    let upright = if tour.footage.mover {
        let mut layout = tour.layout.clone();
        let duration = tour.frames.last().map_or(1.0, |f| f.t);
        let start = tour.frames.first().map_or(tour.start, |f| f.pose);
        layout
            .blocks
            .push(mover_at(&start, tour.frames[k].t, duration));
        render(&layout, &pinhole, &agent, eye)
    } else {
        render(&tour.layout, &pinhole, &agent, eye)
    };
    if tour.footage.shake_deg == 0.0 && camera.lens.is_pinhole() {
        return upright;
    }
    let q = if tour.footage.shake_deg == 0.0 {
        Rotation3::identity()
    } else {
        tilt(&shake_at(&tour.footage, tour.spec.seed, tour.frames[k].t)).to_rotation_matrix()
    };
    resampled(&upright, &pinhole, camera, q)
}

/// A pinhole camera of `c`'s focal lengths whose image holds every ray `c`'s lens sees: `c`'s
/// image with a margin as wide as the lens pushes its border out.
fn covering_pinhole(c: &Camera) -> Camera {
    let (w, h) = (c.width as f64, c.height as f64);
    let (mut mx, mut my) = (0.0f64, 0.0f64);
    let n = 64;
    for i in 0..=n {
        let s = i as f64 / n as f64;
        for (u, v) in [(s * w, 0.0), (s * w, h), (0.0, s * h), (w, s * h)] {
            let [x, y] = c.ideal(u, v);
            mx = mx.max(-x).max(x - w);
            my = my.max(-y).max(y - h);
        }
    }
    let (mx, my) = (mx.ceil() + 2.0, my.ceil() + 2.0);
    Camera {
        width: c.width + 2 * mx as u32,
        height: c.height + 2 * my as u32,
        cx: c.cx + mx,
        cy: c.cy + my,
        lens: crate::geometry::lens::Lens::Pinhole,
        ..*c
    }
}

/// The view of camera `c` (its lens included), turned by `q` (camera frame) from the upright
/// pinhole camera `from` that saw `view`.
fn resampled(view: &View, from: &Camera, c: &Camera, q: Rotation3<f64>) -> View {
    let (w, h) = (c.width as usize, c.height as usize);
    let (fw, fh) = (from.width as usize, from.height as usize);
    let mut out = View {
        rgb: vec![0; 3 * w * h],
        depth: vec![0.0; w * h],
    };
    for v in 0..h {
        for u in 0..w {
            // The pixel's ray in the tilted camera, in the upright camera's frame.
            let d = q * Vector3::from(c.ray(u as f64 + 0.5, v as f64 + 0.5));
            if d.z >= -1e-6 {
                continue;
            }
            let x = (from.cx + from.fx * (d.x / -d.z) - 0.5).clamp(0.0, fw as f64 - 1.0);
            let y = (from.cy - from.fy * (d.y / -d.z) - 0.5).clamp(0.0, fh as f64 - 1.0);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(fw - 1), (y0 + 1).min(fh - 1));
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let i = v * w + u;
            for ch in 0..3 {
                let p = |xx: usize, yy: usize| view.rgb[3 * (yy * fw + xx) + ch] as f64;
                let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                out.rgb[3 * i + ch] = (top * (1.0 - fy) + bottom * fy).round() as u8;
            }
            // Depth along the tilted axis of the point the upright view saw there.
            let (nx, ny) = (x.round() as usize, y.round() as usize);
            let du = view.depth[ny * fw + nx] as f64;
            let point = d * (du / -d.z);
            out.depth[i] = (-(q.inverse() * point).z) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shake_stays_within_its_amplitude_and_moves() {
        let f = Footage {
            shake_deg: 2.0,
            shake_m: 0.01,
            mover: false,
        };
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for k in 0..300 {
            let s = shake_at(&f, 3, k as f64 / 30.0);
            for a in [s.yaw, s.pitch, s.roll] {
                assert!(a.abs() <= 2f64.to_radians() + 1e-12);
                lo = lo.min(a);
                hi = hi.max(a);
            }
            assert!(s.offset.iter().all(|x| x.abs() <= 0.01 + 1e-12));
        }
        assert!(hi - lo > 1f64.to_radians(), "{lo} {hi}");
    }

    #[test]
    fn no_tilt_is_the_upright_view() {
        let c = Camera::from_hfov(32, 24, 70.0).unwrap();
        let view = View {
            rgb: (0..32 * 24 * 3).map(|i| (i % 251) as u8).collect(),
            depth: (0..32 * 24).map(|i| 1.0 + i as f32 / 100.0).collect(),
        };
        let same = resampled(&view, &c, &c, Rotation3::identity());
        assert_eq!(same.rgb, view.rgb);
        assert!(
            same.depth
                .iter()
                .zip(&view.depth)
                .all(|(a, b)| (a - b).abs() < 1e-5)
        );
    }
}

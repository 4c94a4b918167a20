//! The picture of a tracked path against its truth: both paths from above (on the plane across
//! the truth's up direction, the estimate after its alignment) and both yaws against time.

use image::RgbImage;
use nalgebra::Vector3;

use crate::metrics::trajectory::Score;
use crate::bitmap_font::text;
use crate::vtp::raster::{Canvas, Edge};

const W: usize = 1000;
const H: usize = 480;
/// Margins of each panel: left, top, right, bottom.
const MARGIN: [f64; 4] = [60.0, 40.0, 20.0, 40.0];
const TRUTH: [u8; 3] = [60, 60, 60];
const ESTIMATE: [u8; 3] = [220, 100, 20];
const GRID: [u8; 3] = [225, 225, 225];

/// A panel's box on the canvas: x0, y0, x1, y1.
type Panel = [f64; 4];

/// The picture of `score` (whose paths and yaws it draws).
pub fn draw(score: &Score) -> RgbImage {
    let mut c = Canvas::new(W, H, 3);
    c.data.fill(255);
    let left: Panel = [MARGIN[0], MARGIN[1], 440.0 - MARGIN[2], H as f64 - MARGIN[3]];
    let right: Panel = [440.0 + MARGIN[0], MARGIN[1], W as f64 - MARGIN[2], H as f64 - MARGIN[3]];
    let mut labels = Vec::new();
    key(&mut c);
    paths(&mut c, score, left, &mut labels);
    yaws(&mut c, score, right, &mut labels);
    let mut img = RgbImage::from_raw(W as u32, H as u32, c.data).expect("the canvas is W×H×3");
    for (x, y, s) in labels {
        text(&mut img, x.max(0.0) as u32, y.max(0.0) as u32, &s, 2);
    }
    // The key, bottom centre.
    text(&mut img, 470, (H - 14) as u32, "truth", 2);
    text(&mut img, 600, (H - 14) as u32, "estimate", 2);
    img
}

fn frame(c: &mut Canvas, p: Panel) {
    let box_ = [[p[0], p[1]], [p[2], p[1]], [p[2], p[3]], [p[0], p[3]]];
    c.stroke(&box_, true, 1.0, [150, 150, 150], Edge::Smooth);
}

/// The key: which colour is which path.
fn key(c: &mut Canvas) {
    let y = H as f64 - 9.0;
    c.stroke(&[[440.0, y], [464.0, y]], false, 3.0, TRUTH, Edge::Smooth);
    c.stroke(&[[570.0, y], [594.0, y]], false, 3.0, ESTIMATE, Edge::Smooth);
}

/// An axis label for `v` on a grid of `step`: as many decimals as the step needs.
fn number(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).clamp(0.0, 4.0) as usize;
    let s = format!("{v:.decimals$}");
    // No "-0.0" for a grid line at zero.
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') { s.trim_start_matches('-').to_string() } else { s }
}

/// The paths from above, at one scale for both axes, with a grid line every "nice" step.
fn paths(c: &mut Canvas, s: &Score, p: Panel, labels: &mut Vec<(f64, f64, String)>) {
    frame(c, p);
    labels.push((p[0], 8.0, "from above (m)".into()));
    let up = Vector3::from(s.heading.up);
    let a = if up.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = (a - up * a.dot(&up)).normalize();
    let e2 = up.cross(&e1);
    let flat = |v: &[Vector3<f64>]| v.iter().map(|q| [q.dot(&e1), q.dot(&e2)]).collect::<Vec<_>>();
    let (truth, est) = (flat(&s.paths.0), flat(&s.paths.1));
    let all = truth.iter().chain(&est);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for q in all {
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    if !lo[0].is_finite() {
        return;
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * 1.1;
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let side = (p[2] - p[0]).min(p[3] - p[1]);
    let centre = [(p[0] + p[2]) / 2.0, (p[1] + p[3]) / 2.0];
    // Seen from above with up towards the viewer: e1 to the right, e2 up the page.
    let at = |q: &[f64; 2]| [centre[0] + (q[0] - mid[0]) / span * side, centre[1] - (q[1] - mid[1]) / span * side];
    let step = nice(span / 4.0);
    let mut g = ((mid[0] - span / 2.0) / step).ceil() * step;
    while g <= mid[0] + span / 2.0 {
        let x = at(&[g, mid[1]])[0];
        c.stroke(&[[x, p[1] + 1.0], [x, p[3] - 1.0]], false, 1.0, GRID, Edge::Smooth);
        labels.push((x - 8.0, p[3] + 8.0, number(g, step)));
        g += step;
    }
    let mut g = ((mid[1] - span / 2.0) / step).ceil() * step;
    while g <= mid[1] + span / 2.0 {
        let y = at(&[mid[0], g])[1];
        c.stroke(&[[p[0] + 1.0, y], [p[2] - 1.0, y]], false, 1.0, GRID, Edge::Smooth);
        labels.push((p[0] - 50.0, y - 5.0, number(g, step)));
        g += step;
    }
    for (path, colour) in [(&truth, TRUTH), (&est, ESTIMATE)] {
        let pts: Vec<[f64; 2]> = path.iter().map(at).collect();
        c.stroke(&pts, false, 2.0, colour, Edge::Smooth);
        if let Some(first) = pts.first() {
            c.disc(*first, 5.0, colour, Edge::Smooth);
        }
    }
}

/// The yaws against time, degrees from the first pose.
fn yaws(c: &mut Canvas, s: &Score, p: Panel, labels: &mut Vec<(f64, f64, String)>) {
    frame(c, p);
    labels.push((p[0], 8.0, "yaw (deg, left +) against time (s)".into()));
    let series = &s.heading.series;
    let (Some(first), Some(last)) = (series.first(), series.last()) else { return };
    let (t0, t1) = (first.0, last.0.max(first.0 + 1e-3));
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for &(_, g, e) in series {
        lo = lo.min(g).min(e);
        hi = hi.max(g).max(e);
    }
    let pad = 0.05 * (hi - lo).max(10.0);
    let (lo, hi) = (lo - pad, hi + pad);
    let at = |t: f64, y: f64| [p[0] + (t - t0) / (t1 - t0) * (p[2] - p[0]), p[3] - (y - lo) / (hi - lo) * (p[3] - p[1])];
    let step = nice((hi - lo) / 5.0);
    let mut g = (lo / step).ceil() * step;
    while g <= hi {
        let y = at(t0, g)[1];
        c.stroke(&[[p[0] + 1.0, y], [p[2] - 1.0, y]], false, 1.0, GRID, Edge::Smooth);
        labels.push((p[0] - 50.0, y - 5.0, number(g, step)));
        g += step;
    }
    let tstep = nice((t1 - t0) / 6.0);
    let mut g = (t0 / tstep).ceil() * tstep;
    while g <= t1 {
        labels.push((at(g, lo)[0] - 8.0, p[3] + 8.0, number(g, tstep)));
        g += tstep;
    }
    for (k, colour) in [(1, TRUTH), (2, ESTIMATE)] {
        let pts: Vec<[f64; 2]> =
            series.iter().map(|&(t, g, e)| at(t, if k == 1 { g } else { e })).collect();
        c.stroke(&pts, false, 2.0, colour, Edge::Smooth);
    }
}

/// 1, 2 or 5 times a power of ten, near `x`.
fn nice(x: f64) -> f64 {
    let e = 10f64.powf(x.max(1e-9).log10().floor());
    let m = x / e;
    e * if m < 1.5 { 1.0 } else if m < 3.5 { 2.0 } else if m < 7.5 { 5.0 } else { 10.0 }
}

/// Writes the picture of `score` to `path` (PNG, whole or not at all).
pub fn write(path: &std::path::Path, score: &Score) -> std::io::Result<()> {
    crate::workdir::save_png(&image::DynamicImage::ImageRgb8(draw(score)), path)
}

//! Drawing the prompts: a coloured overlay for people and a 3-channel binary mask for the model
//! (channel 0 the ribbon, 1 the rotation arrow, 2 the endpoint marker).
//!
//! Each cue is drawn into its own layer and composited onto the frame where the layer is not
//! black: out = frame · (1 − α) + layer · α (α 0.55 for the ribbon and marker, 0.80 for the
//! arrow). Sizes are in pixels of a 256-pixel-wide view and scale with the view's width.

use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc::{self, LINE_8, LINE_AA};
use opencv::prelude::*;

use super::smooth;

/// A cue to draw on one view.
#[derive(Debug, Clone, PartialEq)]
pub enum Cue {
    /// The route's centreline (from [`super::ribbon::centreline`]).
    Ribbon(Vec<smooth::Point>),
    /// A short straight stub up from the bottom centre: the route goes on but is hidden.
    Stub,
    /// A turn on the spot: left or right, by this many degrees.
    Arrow {
        /// Turning left.
        left: bool,
        /// The turn's angle.
        degrees: u32,
    },
    /// The goal, at this pixel.
    Marker([f64; 2]),
}

/// Drawing failed inside OpenCV.
#[derive(Debug, thiserror::Error)]
#[error("drawing visual prompts: {0}")]
pub struct DrawError(String);

impl From<opencv::Error> for DrawError {
    fn from(e: opencv::Error) -> Self {
        DrawError(e.to_string())
    }
}

const SILVER: [f64; 3] = [208.0, 210.0, 216.0];
const NEAR: [f64; 3] = [18.0, 42.0, 138.0];
const FAR: [f64; 3] = [28.0, 112.0, 52.0];
const ARROW_EDGE: [f64; 3] = [0.0, 96.0, 170.0];
const ARROW_FILL: [f64; 3] = [30.0, 220.0, 255.0];

fn rgb(c: [f64; 3]) -> Scalar {
    Scalar::new(c[0], c[1], c[2], 0.0)
}

fn blank(w: i32, h: i32, kind: i32) -> Result<Mat, DrawError> {
    Ok(Mat::new_rows_cols_with_default(
        h,
        w,
        kind,
        Scalar::all(0.0),
    )?)
}

/// `base` ← `base`·(1−α) + `layer`·α wherever `layer` is not black.
fn composite(base: &mut [u8], layer: &Mat, alpha: f64) -> Result<(), DrawError> {
    for (b, l) in base
        .chunks_exact_mut(3)
        .zip(layer.data_bytes()?.chunks_exact(3))
    {
        if l.iter().any(|&v| v != 0) {
            for k in 0..3 {
                b[k] = (b[k] as f64 * (1.0 - alpha) + l[k] as f64 * alpha).round() as u8;
            }
        }
    }
    Ok(())
}

fn polyline(points: &[[f64; 2]]) -> Vector<Vector<Point>> {
    let line: Vector<Point> = points
        .iter()
        .map(|p| Point::new(p[0] as i32, p[1] as i32))
        .collect();
    Vector::from_iter([line])
}

/// The view drawn on: its size in pixels, and the scale from a 256-pixel-wide view to it.
#[derive(Debug, Clone, Copy)]
struct View {
    w: i32,
    h: i32,
    scale: f64,
}

impl View {
    /// `x` pixels of a 256-pixel-wide view in this view's pixels (at least one).
    fn px(self, x: f64) -> i32 {
        ((x * self.scale).round() as i32).max(1)
    }
}

/// Draws `cues` on an RGB frame of `w`×`h`: returns the overlay (RGB) and the mask (RGB, each
/// channel 0 or 255).
pub fn draw(frame: &[u8], w: u32, h: u32, cues: &[Cue]) -> Result<(Vec<u8>, Vec<u8>), DrawError> {
    if frame.len() != 3 * (w * h) as usize {
        return Err(DrawError(format!(
            "{} bytes for a {w}x{h} frame",
            frame.len()
        )));
    }
    let view = View {
        w: w as i32,
        h: h as i32,
        scale: w as f64 / 256.0,
    };
    let mut overlay = frame.to_vec();
    let mut masks = [
        blank(view.w, view.h, core::CV_8UC1)?,
        blank(view.w, view.h, core::CV_8UC1)?,
        blank(view.w, view.h, core::CV_8UC1)?,
    ];
    for cue in cues {
        let mut layer = blank(view.w, view.h, core::CV_8UC3)?;
        match cue {
            Cue::Ribbon(line) => {
                ribbon(&mut layer, &mut masks[0], view, line)?;
                composite(&mut overlay, &layer, 0.55)?;
            }
            Cue::Stub => {
                stub(&mut layer, &mut masks[0], view)?;
                composite(&mut overlay, &layer, 0.55)?;
            }
            Cue::Arrow { left, degrees } => {
                let centre = arrow(&mut layer, &mut masks[1], view, *left)?;
                composite(&mut overlay, &layer, 0.80)?;
                // The label goes on the picture only: the mask carries the arrow's shape.
                arrow_label(&mut overlay, view, centre, *left, *degrees)?;
            }
            Cue::Marker(at) => {
                marker(&mut layer, &mut masks[2], view, *at)?;
                composite(&mut overlay, &layer, 0.55)?;
            }
        }
    }
    let mask = interleave(&masks, overlay.len())?;
    Ok((overlay, mask))
}

/// The route's ribbon: a silver band with a near-blue to far-green core on `layer`, the band on
/// `mask`.
fn ribbon(
    layer: &mut Mat,
    mask: &mut Mat,
    view: View,
    line: &[smooth::Point],
) -> Result<(), DrawError> {
    let xy: Vec<[f64; 2]> = line.iter().map(|p| [p[0], p[1]]).collect();
    imgproc::polylines(
        layer,
        &polyline(&xy),
        false,
        rgb(SILVER),
        view.px(24.0),
        LINE_AA,
        0,
    )?;
    // The core runs from near blue to far green along the route.
    let mut cum = vec![0.0];
    for s in xy.windows(2) {
        cum.push(cum[cum.len() - 1] + (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]));
    }
    let total = cum[cum.len() - 1].max(1e-9);
    for (i, s) in xy.windows(2).enumerate() {
        let t = cum[i] / total;
        let f = ((t - 0.35) / 0.65).clamp(0.0, 1.0);
        let c = [0, 1, 2].map(|k| (NEAR[k] + (FAR[k] - NEAR[k]) * f).round());
        let (a, b) = (
            Point::new(s[0][0] as i32, s[0][1] as i32),
            Point::new(s[1][0] as i32, s[1][1] as i32),
        );
        imgproc::line(layer, a, b, rgb(c), view.px(20.0), LINE_AA, 0)?;
    }
    imgproc::polylines(
        mask,
        &polyline(&xy),
        false,
        Scalar::all(255.0),
        view.px(24.0),
        LINE_8,
        0,
    )?;
    Ok(())
}

/// The stub: a short straight ribbon up from the bottom centre on `layer`, its band on `mask`.
fn stub(layer: &mut Mat, mask: &mut Mat, view: View) -> Result<(), DrawError> {
    let (a, b) = (
        Point::new(view.w / 2, view.h - 2),
        Point::new(view.w / 2, view.h - 2 - view.px(32.0)),
    );
    imgproc::line(layer, a, b, rgb(SILVER), view.px(24.0), LINE_AA, 0)?;
    imgproc::line(layer, a, b, rgb(NEAR), view.px(20.0), LINE_AA, 0)?;
    imgproc::line(mask, a, b, Scalar::all(255.0), view.px(24.0), LINE_8, 0)?;
    Ok(())
}

/// The rotation arrow, pointing left or right, on `layer` and its shape on `mask`; returns its
/// centre (the label is placed by it).
fn arrow(layer: &mut Mat, mask: &mut Mat, view: View, left: bool) -> Result<Point, DrawError> {
    let (cx, cy, half) = (view.w / 2, view.h - view.px(52.0), view.px(34.0));
    let (tail, tip) = if left {
        (cx + half, cx - half)
    } else {
        (cx - half, cx + half)
    };
    let head = if left { -view.px(16.0) } else { view.px(16.0) };
    let tri: Vector<Point> = Vector::from_iter([
        Point::new(tip + head, cy),
        Point::new(tip, cy - view.px(11.0)),
        Point::new(tip, cy + view.px(11.0)),
    ]);
    let (a, b) = (Point::new(tail, cy), Point::new(tip, cy));
    let (edge, fill) = (rgb(ARROW_EDGE), rgb(ARROW_FILL));
    let white = Scalar::all(255.0);
    imgproc::line(layer, a, b, edge, view.px(7.0), LINE_AA, 0)?;
    imgproc::line(layer, a, b, fill, view.px(3.0), LINE_AA, 0)?;
    imgproc::fill_convex_poly(layer, &tri, fill, LINE_AA, 0)?;
    let outline: Vector<Vector<Point>> = Vector::from_iter([tri.clone()]);
    imgproc::polylines(layer, &outline, true, edge, view.px(2.0), LINE_AA, 0)?;
    imgproc::line(mask, a, b, white, view.px(7.0), LINE_8, 0)?;
    imgproc::fill_convex_poly(mask, &tri, white, LINE_8, 0)?;
    Ok(Point::new(cx, cy))
}

/// The arrow's label ("left 60 degrees"), written straight onto the composited `overlay` below
/// the arrow centred at `centre`.
fn arrow_label(
    overlay: &mut [u8],
    view: View,
    centre: Point,
    left: bool,
    degrees: u32,
) -> Result<(), DrawError> {
    let (wi, hi, cx, cy) = (view.w, view.h, centre.x, centre.y);
    let text = format!("{} {degrees} degrees", if left { "left" } else { "right" });
    let mut picture = Mat::new_rows_cols_with_data(hi, wi * 3, overlay)?
        .reshape(3, hi)?
        .try_clone()?;
    let at = Point::new(
        (cx - view.px(86.0)).max(view.px(8.0)),
        (cy + view.px(34.0)).min(hi - view.px(8.0)),
    );
    let size = 0.68 * view.scale;
    imgproc::put_text(
        &mut picture,
        &text,
        at,
        imgproc::FONT_HERSHEY_SIMPLEX,
        size,
        Scalar::all(255.0),
        view.px(4.0),
        LINE_AA,
        false,
    )?;
    imgproc::put_text(
        &mut picture,
        &text,
        at,
        imgproc::FONT_HERSHEY_SIMPLEX,
        size,
        rgb(ARROW_EDGE),
        view.px(2.0),
        LINE_AA,
        false,
    )?;
    overlay.copy_from_slice(picture.data_bytes()?);
    Ok(())
}

/// The goal marker at pixel `[u, v]`: a disc with a red flag on a pole above it, on `layer`,
/// and its shape on `mask`.
fn marker(layer: &mut Mat, mask: &mut Mat, view: View, [u, v]: [f64; 2]) -> Result<(), DrawError> {
    let (x, y) = (u as i32, v as i32);
    let top = y - view.px(42.0);
    let pole_x = x + view.px(5.0);
    let flag: Vector<Point> = Vector::from_iter([
        Point::new(pole_x + view.px(1.0), top + view.px(2.0)),
        Point::new(pole_x + view.px(28.0), top + view.px(11.0)),
        Point::new(pole_x + view.px(1.0), top + view.px(26.0)),
    ]);
    let (foot, head) = (
        Point::new(pole_x, y + view.px(8.0)),
        Point::new(pole_x, top),
    );
    let white = Scalar::all(255.0);
    imgproc::circle(
        layer,
        Point::new(x, y),
        view.px(12.0),
        white,
        -1,
        LINE_AA,
        0,
    )?;
    imgproc::circle(
        layer,
        Point::new(x, y),
        view.px(9.0),
        rgb(NEAR),
        -1,
        LINE_AA,
        0,
    )?;
    imgproc::line(
        layer,
        foot,
        head,
        Scalar::all(240.0),
        view.px(5.0),
        LINE_AA,
        0,
    )?;
    imgproc::line(
        layer,
        foot,
        head,
        Scalar::all(120.0),
        view.px(2.0),
        LINE_AA,
        0,
    )?;
    imgproc::fill_convex_poly(layer, &flag, rgb([225.0, 28.0, 28.0]), LINE_AA, 0)?;
    let outline: Vector<Vector<Point>> = Vector::from_iter([flag.clone()]);
    imgproc::polylines(
        layer,
        &outline,
        true,
        rgb([255.0, 240.0, 240.0]),
        view.px(2.0),
        LINE_AA,
        0,
    )?;
    imgproc::circle(mask, Point::new(x, y), view.px(12.0), white, -1, LINE_8, 0)?;
    imgproc::line(mask, foot, head, white, view.px(5.0), LINE_8, 0)?;
    imgproc::fill_convex_poly(mask, &flag, white, LINE_8, 0)?;
    Ok(())
}

/// The three one-channel masks as one RGB mask of `len` bytes, each value 0 or 255.
fn interleave(masks: &[Mat; 3], len: usize) -> Result<Vec<u8>, DrawError> {
    let mut mask = vec![0u8; len];
    for (c, m) in masks.iter().enumerate() {
        for (i, &v) in m.data_bytes()?.iter().enumerate() {
            mask[3 * i + c] = if v > 127 { 255 } else { 0 };
        }
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(mask: &[u8], c: usize) -> Vec<usize> {
        (0..mask.len() / 3)
            .filter(|&i| mask[3 * i + c] != 0)
            .collect()
    }

    #[test]
    fn each_cue_has_its_own_mask_channel_where_the_overlay_changed() {
        let (w, h) = (256u32, 384u32);
        let frame = vec![90u8; (3 * w * h) as usize];
        let line = vec![
            [128.0, 382.0, 1.0],
            [128.0, 300.0, 2.0],
            [150.0, 250.0, 3.0],
        ];
        let cues = [Cue::Ribbon(line), Cue::Marker([60.0, 200.0])];
        let (overlay, mask) = draw(&frame, w, h, &cues).unwrap();
        let (ribbon, marker) = (channel(&mask, 0), channel(&mask, 2));
        assert!(!ribbon.is_empty() && !marker.is_empty() && channel(&mask, 1).is_empty());
        // Mask pixels are where the overlay differs from the frame, and far from there it does not.
        let changed = |i: usize| overlay[3 * i..3 * i + 3] != frame[3 * i..3 * i + 3];
        let agree = ribbon
            .iter()
            .chain(&marker)
            .filter(|&&i| changed(i))
            .count();
        assert!(agree as f64 > 0.95 * (ribbon.len() + marker.len()) as f64);
        assert!(
            !changed(10 * w as usize + 250),
            "a corner far from every cue"
        );
        // The ribbon's centreline pixel is in the mask; the marker's disc too.
        assert!(ribbon.contains(&(300 * w as usize + 128)));
        assert!(marker.contains(&(200 * w as usize + 60)));
    }

    #[test]
    fn the_arrow_points_the_way_of_the_turn() {
        let (w, h) = (256u32, 384u32);
        let frame = vec![0u8; (3 * w * h) as usize];
        for left in [true, false] {
            let (_, mask) = draw(&frame, w, h, &[Cue::Arrow { left, degrees: 90 }]).unwrap();
            let px = channel(&mask, 1);
            // The head is the widest part: find the column with the most arrow pixels.
            let mut count = vec![0usize; w as usize];
            for &i in &px {
                count[i % w as usize] += 1;
            }
            let widest = (0..w as usize).max_by_key(|&x| count[x]).unwrap();
            assert_eq!(widest < 128, left, "head at column {widest}");
        }
    }
}

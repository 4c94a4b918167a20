//! Drawing the prompts: a coloured overlay for people and a 3-channel binary mask for the model
//! (channel 0 the ribbon, 1 the rotation arrow, 2 the endpoint marker).
//!
//! Each cue is drawn into its own layer and composited onto the frame where the layer is not
//! black: out = frame · (1 − α) + layer · α (α 0.55 for the ribbon and marker, 0.80 for the
//! arrow). Sizes are in pixels of a 256-pixel-wide view and scale with the view's width.

use super::raster::{Canvas, Edge};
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

/// A frame that cannot be drawn on.
#[derive(Debug, thiserror::Error)]
#[error("drawing visual prompts: {0}")]
pub struct DrawError(String);

const SILVER: [u8; 3] = [208, 210, 216];
const NEAR: [u8; 3] = [18, 42, 138];
const FAR: [u8; 3] = [28, 112, 52];
const ARROW_EDGE: [u8; 3] = [0, 96, 170];
const ARROW_FILL: [u8; 3] = [30, 220, 255];
const WHITE: [u8; 3] = [255, 255, 255];

/// `base` ← `base`·(1−α) + `layer`·α wherever `layer` is not black.
fn composite(base: &mut [u8], layer: &Canvas, alpha: f64) {
    for (b, l) in base.chunks_exact_mut(3).zip(layer.data.chunks_exact(3)) {
        if l.iter().any(|&v| v != 0) {
            for k in 0..3 {
                b[k] = (b[k] as f64 * (1.0 - alpha) + l[k] as f64 * alpha).round() as u8;
            }
        }
    }
}

/// The view drawn on: its size in pixels, and the scale from a 256-pixel-wide view to it.
#[derive(Debug, Clone, Copy)]
struct View {
    w: usize,
    h: usize,
    scale: f64,
}

impl View {
    /// `x` pixels of a 256-pixel-wide view in this view's pixels (at least one).
    fn px(self, x: f64) -> f64 {
        (x * self.scale).round().max(1.0)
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
        w: w as usize,
        h: h as usize,
        scale: w as f64 / 256.0,
    };
    let mut overlay = frame.to_vec();
    let mut masks = [0, 1, 2].map(|_| Canvas::new(view.w, view.h, 1));
    for cue in cues {
        let mut layer = Canvas::new(view.w, view.h, 3);
        match cue {
            Cue::Ribbon(line) => {
                ribbon(&mut layer, &mut masks[0], view, line);
                composite(&mut overlay, &layer, 0.55);
            }
            Cue::Stub => {
                stub(&mut layer, &mut masks[0], view);
                composite(&mut overlay, &layer, 0.55);
            }
            Cue::Arrow { left, degrees } => {
                let centre = arrow(&mut layer, &mut masks[1], view, *left);
                composite(&mut overlay, &layer, 0.80);
                // The label goes on the picture only: the mask carries the arrow's shape.
                arrow_label(&mut overlay, view, centre, *left, *degrees);
            }
            Cue::Marker(at) => {
                marker(&mut layer, &mut masks[2], view, *at);
                composite(&mut overlay, &layer, 0.55);
            }
        }
    }
    Ok((overlay, interleave(&masks)))
}

/// The route's ribbon: a silver band with a near-blue to far-green core on `layer`, the band on
/// `mask`.
fn ribbon(layer: &mut Canvas, mask: &mut Canvas, view: View, line: &[smooth::Point]) {
    let xy: Vec<[f64; 2]> = line.iter().map(|p| [p[0], p[1]]).collect();
    layer.stroke(&xy, false, view.px(24.0), SILVER, Edge::Smooth);
    // The core runs from near blue to far green along the route.
    let mut cum = vec![0.0];
    for s in xy.windows(2) {
        cum.push(cum[cum.len() - 1] + (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]));
    }
    let total = cum[cum.len() - 1].max(1e-9);
    for (i, s) in xy.windows(2).enumerate() {
        let f = ((cum[i] / total - 0.35) / 0.65).clamp(0.0, 1.0);
        let c = [0, 1, 2].map(|k| (NEAR[k] as f64 + (FAR[k] as f64 - NEAR[k] as f64) * f).round() as u8);
        layer.stroke(s, false, view.px(20.0), c, Edge::Smooth);
    }
    mask.stroke(&xy, false, view.px(24.0), WHITE, Edge::Hard);
}

/// The stub: a short straight ribbon up from the bottom centre on `layer`, its band on `mask`.
fn stub(layer: &mut Canvas, mask: &mut Canvas, view: View) {
    let x = (view.w / 2) as f64;
    let bottom = view.h as f64 - 2.0;
    let line = [[x, bottom], [x, bottom - view.px(32.0)]];
    layer.stroke(&line, false, view.px(24.0), SILVER, Edge::Smooth);
    layer.stroke(&line, false, view.px(20.0), NEAR, Edge::Smooth);
    mask.stroke(&line, false, view.px(24.0), WHITE, Edge::Hard);
}

/// The rotation arrow, pointing left or right, on `layer` and its shape on `mask`; returns its
/// centre (the label is placed by it).
fn arrow(layer: &mut Canvas, mask: &mut Canvas, view: View, left: bool) -> [f64; 2] {
    let (cx, cy, half) = ((view.w / 2) as f64, view.h as f64 - view.px(52.0), view.px(34.0));
    let (tail, tip) = if left {
        (cx + half, cx - half)
    } else {
        (cx - half, cx + half)
    };
    let head = if left { -view.px(16.0) } else { view.px(16.0) };
    let tri = [
        [tip + head, cy],
        [tip, cy - view.px(11.0)],
        [tip, cy + view.px(11.0)],
    ];
    let shaft = [[tail, cy], [tip, cy]];
    layer.stroke(&shaft, false, view.px(7.0), ARROW_EDGE, Edge::Smooth);
    layer.stroke(&shaft, false, view.px(3.0), ARROW_FILL, Edge::Smooth);
    layer.fill_convex(&tri, ARROW_FILL, Edge::Smooth);
    layer.stroke(&tri, true, view.px(2.0), ARROW_EDGE, Edge::Smooth);
    mask.stroke(&shaft, false, view.px(7.0), WHITE, Edge::Hard);
    mask.fill_convex(&tri, WHITE, Edge::Hard);
    [cx, cy]
}

/// The arrow's label ("left 60 degrees"), written straight onto the composited `overlay` below
/// the arrow centred at `centre`.
fn arrow_label(overlay: &mut [u8], view: View, [cx, cy]: [f64; 2], left: bool, degrees: u32) {
    let text = format!("{} {degrees} degrees", if left { "left" } else { "right" });
    let mut picture = Canvas {
        w: view.w,
        h: view.h,
        channels: 3,
        data: overlay.to_vec(),
    };
    let at = [
        (cx - view.px(86.0)).max(view.px(8.0)),
        (cy + view.px(34.0)).min(view.h as f64 - view.px(8.0)),
    ];
    let size = 0.68 * view.scale;
    picture.text(&text, at, size, view.px(4.0), WHITE, Edge::Smooth);
    picture.text(&text, at, size, view.px(2.0), ARROW_EDGE, Edge::Smooth);
    overlay.copy_from_slice(&picture.data);
}

/// The goal marker at pixel `[u, v]`: a disc with a red flag on a pole above it, on `layer`,
/// and its shape on `mask`.
fn marker(layer: &mut Canvas, mask: &mut Canvas, view: View, [u, v]: [f64; 2]) {
    let (x, y) = (u.trunc(), v.trunc());
    let top = y - view.px(42.0);
    let pole_x = x + view.px(5.0);
    let flag = [
        [pole_x + view.px(1.0), top + view.px(2.0)],
        [pole_x + view.px(28.0), top + view.px(11.0)],
        [pole_x + view.px(1.0), top + view.px(26.0)],
    ];
    let pole = [[pole_x, y + view.px(8.0)], [pole_x, top]];
    layer.disc([x, y], view.px(12.0), WHITE, Edge::Smooth);
    layer.disc([x, y], view.px(9.0), NEAR, Edge::Smooth);
    layer.stroke(&pole, false, view.px(5.0), [240; 3], Edge::Smooth);
    layer.stroke(&pole, false, view.px(2.0), [120; 3], Edge::Smooth);
    layer.fill_convex(&flag, [225, 28, 28], Edge::Smooth);
    layer.stroke(&flag, true, view.px(2.0), [255, 240, 240], Edge::Smooth);
    mask.disc([x, y], view.px(12.0), WHITE, Edge::Hard);
    mask.stroke(&pole, false, view.px(5.0), WHITE, Edge::Hard);
    mask.fill_convex(&flag, WHITE, Edge::Hard);
}

/// The three one-channel masks as one RGB mask, each value 0 or 255.
fn interleave(masks: &[Canvas; 3]) -> Vec<u8> {
    let mut mask = vec![0u8; 3 * masks[0].data.len()];
    for (c, m) in masks.iter().enumerate() {
        for (i, &v) in m.data.iter().enumerate() {
            mask[3 * i + c] = if v > 127 { 255 } else { 0 };
        }
    }
    mask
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

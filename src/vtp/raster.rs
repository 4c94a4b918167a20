//! A small rasteriser for the visual prompts: round-capped strokes, filled convex polygons, discs
//! and a stroke font, anti-aliased or hard-edged, on 8-bit images of one or three channels.
//!
//! Every shape is a signed distance `d` from its edge (positive inside, in pixels, measured at
//! pixel centres, which sit on integer coordinates). A hard-edged shape covers the pixels with
//! `d ≥ 0`; an anti-aliased one covers `clamp(d + ½, 0, 1)` of each, blended over what is there.
//! Pure Rust, so that drawing needs no image library and a build without OpenCV draws the same
//! prompts as one with it.

/// An 8-bit image being drawn on, rows top to bottom, channels interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    /// Width in pixels.
    pub w: usize,
    /// Height in pixels.
    pub h: usize,
    /// 1 (a mask) or 3 (RGB).
    pub channels: usize,
    /// The pixels.
    pub data: Vec<u8>,
}

/// How a shape's edge is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Edge {
    /// Blended by coverage (for pictures).
    Smooth,
    /// Each pixel in or out (for masks).
    Hard,
}

type Point = [f64; 2];

fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: Point, b: Point) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let (ab, ap) = (sub(b, a), sub(p, a));
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 {
        (dot(ap, ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
    (p[0] - q[0]).hypot(p[1] - q[1])
}

/// The pixels within `margin` of the points' bounding box, clipped to the canvas: (x0, y0, x1,
/// y1), exclusive ends.
fn bounds(points: &[Point], margin: f64, w: usize, h: usize) -> Option<(usize, usize, usize, usize)> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let clip = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
    let (x0, x1) = (clip((lo[0] - margin).floor(), w), clip((hi[0] + margin).ceil() + 1.0, w));
    let (y0, y1) = (clip((lo[1] - margin).floor(), h), clip((hi[1] + margin).ceil() + 1.0, h));
    (x0 < x1 && y0 < y1 && lo[0].is_finite()).then_some((x0, y0, x1, y1))
}

impl Canvas {
    /// A black canvas.
    pub fn new(w: usize, h: usize, channels: usize) -> Canvas {
        Canvas {
            w,
            h,
            channels,
            data: vec![0; w * h * channels],
        }
    }

    /// Covers pixel (x, y) by `coverage` (0–1) of `color` (a mask takes its first channel).
    fn blend(&mut self, x: usize, y: usize, coverage: f64, color: [u8; 3]) {
        let at = (y * self.w + x) * self.channels;
        for (k, v) in self.data[at..at + self.channels].iter_mut().enumerate() {
            let c = color[k] as f64;
            *v = (*v as f64 * (1.0 - coverage) + c * coverage).round() as u8;
        }
    }

    /// Paints the pixels of the box by the signed distance `d(x, y)`.
    fn paint(
        &mut self,
        (x0, y0, x1, y1): (usize, usize, usize, usize),
        color: [u8; 3],
        edge: Edge,
        d: impl Fn(f64, f64) -> f64,
    ) {
        for y in y0..y1 {
            for x in x0..x1 {
                let d = d(x as f64, y as f64);
                let coverage = match edge {
                    Edge::Smooth => (d + 0.5).clamp(0.0, 1.0),
                    Edge::Hard => f64::from(u8::from(d >= 0.0)),
                };
                if coverage > 0.0 {
                    self.blend(x, y, coverage, color);
                }
            }
        }
    }

    /// A stroke `width` pixels wide with round caps and joins along `points` (back to the first
    /// when `closed`).
    pub fn stroke(&mut self, points: &[Point], closed: bool, width: f64, color: [u8; 3], edge: Edge) {
        // A smooth stroke is solid across its whole width, with its blended fringe outside it.
        let r = match edge {
            Edge::Smooth => width / 2.0 + 0.5,
            Edge::Hard => width / 2.0,
        };
        let mut path = points.to_vec();
        if closed && let Some(&first) = points.first() {
            path.push(first);
        }
        let Some(bbox) = bounds(&path, r + 1.0, self.w, self.h) else {
            return;
        };
        // The nearest distance to any segment, gathered segment by segment over each one's own
        // box, so that a long route costs its length, not its length times its box.
        let (bw, bh) = (bbox.2 - bbox.0, bbox.3 - bbox.1);
        let mut nearest = vec![f64::INFINITY; bw * bh];
        let segments: Vec<(Point, Point)> = if path.len() == 1 {
            vec![(path[0], path[0])]
        } else {
            path.windows(2).map(|s| (s[0], s[1])).collect()
        };
        for (a, b) in segments {
            let Some((x0, y0, x1, y1)) = bounds(&[a, b], r + 1.0, self.w, self.h) else {
                continue;
            };
            for y in y0..y1 {
                for x in x0..x1 {
                    let i = (y - bbox.1) * bw + (x - bbox.0);
                    nearest[i] = nearest[i].min(segment_distance([x as f64, y as f64], a, b));
                }
            }
        }
        self.paint(bbox, color, edge, |x, y| {
            r - nearest[(y as usize - bbox.1) * bw + (x as usize - bbox.0)]
        });
    }

    /// A filled convex polygon.
    pub fn fill_convex(&mut self, points: &[Point], color: [u8; 3], edge: Edge) {
        if points.len() < 3 {
            return self.stroke(points, false, 1.0, color, edge);
        }
        let Some(bbox) = bounds(points, 1.0, self.w, self.h) else {
            return;
        };
        // Twice the signed area says which way round the corners go, and so which side of
        // each edge is inside.
        let n = points.len();
        let area2: f64 = (0..n)
            .map(|i| {
                let (a, b) = (points[i], points[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        let turn = if area2 >= 0.0 { 1.0 } else { -1.0 };
        let edges: Vec<(Point, Point, f64)> = (0..n)
            .map(|i| {
                let (a, b) = (points[i], points[(i + 1) % n]);
                let len = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-12);
                (a, b, len)
            })
            .collect();
        self.paint(bbox, color, edge, |x, y| {
            edges
                .iter()
                .map(|&(a, b, len)| {
                    turn * ((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])) / len
                })
                .fold(f64::INFINITY, f64::min)
        });
    }

    /// A filled disc of radius `r` about `c`.
    pub fn disc(&mut self, c: Point, r: f64, color: [u8; 3], edge: Edge) {
        if let Some(bbox) = bounds(&[c], r + 1.0, self.w, self.h) {
            self.paint(bbox, color, edge, |x, y| r - (x - c[0]).hypot(y - c[1]));
        }
    }

    /// `text` in the stroke font, its baseline starting at `origin`, `size` pixels to the font's
    /// unit (a digit is 21 units tall), strokes `width` pixels wide.
    pub fn text(&mut self, text: &str, origin: Point, size: f64, width: f64, color: [u8; 3], edge: Edge) {
        let mut x = origin[0];
        for ch in text.chars() {
            let glyph = font::glyph(ch);
            for stroke in &glyph.strokes {
                let points: Vec<Point> = stroke
                    .iter()
                    .map(|p| [x + p[0] * size, origin[1] - p[1] * size])
                    .collect();
                self.stroke(&points, false, width, color, edge);
            }
            x += glyph.advance * size;
        }
    }
}

/// A stroke font for the prompts' labels: digits and the letters of "left", "right" and
/// "degrees", in units of a 21-unit cap height above the baseline (y up), 14-unit x-height.
pub mod font {
    use std::f64::consts::PI;

    /// A glyph: its strokes (polylines) and how far the pen moves after it.
    pub struct Glyph {
        /// Polylines, in font units.
        pub strokes: Vec<Vec<[f64; 2]>>,
        /// The pen's move after the glyph, in font units.
        pub advance: f64,
    }

    /// Every character the font has.
    pub const CHARACTERS: &str = "0123456789 defghilrst";

    /// Points on the ellipse about `c` with radii `r`, from angle `a0` to `a1` (degrees,
    /// counter-clockwise from +x).
    fn arc(c: [f64; 2], r: [f64; 2], a0: f64, a1: f64) -> Vec<[f64; 2]> {
        let n = (((a1 - a0).abs() / 15.0).ceil() as usize).max(2);
        (0..=n)
            .map(|i| {
                let a = (a0 + (a1 - a0) * i as f64 / n as f64) * PI / 180.0;
                [c[0] + r[0] * a.cos(), c[1] + r[1] * a.sin()]
            })
            .collect()
    }

    fn line(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
        points.to_vec()
    }

    fn shape(strokes: Vec<Vec<[f64; 2]>>, width: f64) -> Glyph {
        Glyph {
            strokes,
            advance: width + 5.0,
        }
    }

    /// The glyph of `ch`; a character the font lacks is a box, so that it shows.
    pub fn glyph(ch: char) -> Glyph {
        let bowl = || arc([7.0, 7.0], [6.0, 7.0], 0.0, 360.0);
        match ch {
            ' ' => shape(vec![], 6.0),
            'd' => shape(vec![bowl(), line(&[[13.0, 21.0], [13.0, 0.0]])], 14.0),
            'e' => {
                let mut e = line(&[[1.0, 7.5], [13.0, 7.5]]);
                e.extend(arc([7.0, 7.0], [6.0, 7.0], 10.0, 320.0));
                shape(vec![e], 14.0)
            }
            'f' => shape(
                vec![
                    line(&[[10.0, 21.0], [7.0, 21.0], [5.0, 20.0], [4.0, 17.0], [4.0, 0.0]]),
                    line(&[[1.0, 14.0], [9.0, 14.0]]),
                ],
                10.0,
            ),
            'g' => {
                let mut tail = line(&[[13.0, 14.0], [13.0, -2.0]]);
                tail.extend(arc([7.0, -2.0], [6.0, 5.0], 0.0, -150.0));
                shape(vec![bowl(), tail], 14.0)
            }
            'h' => {
                let mut arch = arc([7.5, 8.0], [5.5, 6.0], 180.0, 0.0);
                arch.push([13.0, 0.0]);
                shape(vec![line(&[[2.0, 21.0], [2.0, 0.0]]), arch], 14.0)
            }
            'i' => shape(
                vec![line(&[[2.0, 14.0], [2.0, 0.0]]), line(&[[2.0, 20.0], [2.0, 21.0]])],
                4.0,
            ),
            'l' => shape(vec![line(&[[2.0, 21.0], [2.0, 0.0]])], 4.0),
            'r' => shape(
                vec![
                    line(&[[2.0, 14.0], [2.0, 0.0]]),
                    arc([9.0, 6.0], [7.0, 8.0], 180.0, 90.0),
                ],
                10.0,
            ),
            's' => {
                let mut s = arc([7.0, 10.5], [5.5, 3.5], 20.0, 270.0);
                s.extend(arc([7.0, 3.5], [6.0, 3.5], 90.0, -160.0));
                shape(vec![s], 13.0)
            }
            't' => {
                let mut t = line(&[[4.0, 20.0], [4.0, 3.0]]);
                t.extend(arc([7.0, 3.0], [3.0, 3.0], 180.0, 270.0));
                t.push([9.0, 0.0]);
                shape(vec![t, line(&[[1.0, 14.0], [8.0, 14.0]])], 9.0)
            }
            '0' => shape(vec![arc([7.0, 10.5], [6.0, 10.5], 0.0, 360.0)], 14.0),
            '1' => shape(vec![line(&[[3.0, 17.0], [7.0, 21.0], [7.0, 0.0]])], 10.0),
            '2' => {
                let mut two = arc([7.0, 15.0], [6.0, 6.0], 160.0, -30.0);
                two.extend([[1.0, 0.0], [14.0, 0.0]]);
                shape(vec![two], 14.0)
            }
            '3' => {
                let mut three = line(&[[2.0, 21.0], [13.0, 21.0], [7.0, 13.0]]);
                three.extend(arc([7.0, 6.5], [6.0, 6.5], 90.0, -150.0));
                shape(vec![three], 14.0)
            }
            '4' => shape(vec![line(&[[10.0, 0.0], [10.0, 21.0], [0.0, 6.0], [14.0, 6.0]])], 14.0),
            '5' => {
                let mut five = line(&[[12.0, 21.0], [2.0, 21.0], [1.0, 12.0]]);
                five.extend(arc([7.0, 6.5], [6.0, 6.5], 140.0, -150.0));
                shape(vec![five], 14.0)
            }
            '6' => {
                let mut six = arc([7.0, 13.0], [6.0, 8.0], 40.0, 180.0);
                six.extend(arc([7.0, 6.5], [6.0, 6.5], 180.0, 540.0));
                shape(vec![six], 14.0)
            }
            '7' => shape(vec![line(&[[1.0, 21.0], [14.0, 21.0], [5.0, 0.0]])], 14.0),
            '8' => shape(
                vec![
                    arc([7.0, 16.0], [5.0, 5.0], 0.0, 360.0),
                    arc([7.0, 5.5], [6.0, 5.5], 0.0, 360.0),
                ],
                14.0,
            ),
            '9' => {
                let mut nine = arc([7.0, 14.5], [6.0, 6.5], 0.0, 360.0);
                nine.extend(arc([7.0, 8.0], [6.0, 8.0], 0.0, -140.0));
                shape(vec![nine], 14.0)
            }
            _ => shape(
                vec![line(&[[1.0, 0.0], [1.0, 21.0], [13.0, 21.0], [13.0, 0.0], [1.0, 0.0]])],
                14.0,
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(c: &Canvas) -> usize {
        c.data.iter().filter(|&&v| v > 127).count()
    }

    #[test]
    fn a_hard_disc_covers_its_area() {
        let mut c = Canvas::new(64, 64, 1);
        c.disc([32.0, 32.0], 10.0, [255; 3], Edge::Hard);
        let area = std::f64::consts::PI * 100.0;
        assert!((count(&c) as f64 - area).abs() < 0.05 * area, "{}", count(&c));
        assert_eq!(c.data[32 * 64 + 32], 255);
        assert_eq!(c.data[32 * 64 + 43], 0);
    }

    #[test]
    fn a_stroke_is_as_wide_as_asked_with_round_caps() {
        let mut c = Canvas::new(100, 40, 1);
        c.stroke(&[[20.0, 20.0], [80.0, 20.0]], false, 9.0, [255; 3], Edge::Hard);
        let column = |x: usize| (0..40).filter(|&y| c.data[y * 100 + x] == 255).count();
        assert_eq!(column(50), 9);
        // The caps reach half the width beyond each end, and no further.
        assert_eq!(column(24), 9);
        assert!(column(16) > 0 && column(25 - 15) == 0);
    }

    #[test]
    fn smooth_edges_blend_and_hard_ones_do_not() {
        let mut c = Canvas::new(40, 40, 3);
        c.fill_convex(&[[5.5, 5.0], [30.0, 8.0], [12.0, 33.0]], [200, 100, 50], Edge::Smooth);
        let partial = c.data.chunks(3).filter(|p| p[0] > 0 && p[0] < 200).count();
        assert!(partial > 10, "{partial} edge pixels");
        let mut h = Canvas::new(40, 40, 1);
        h.fill_convex(&[[5.5, 5.0], [30.0, 8.0], [12.0, 33.0]], [255; 3], Edge::Hard);
        assert!(h.data.iter().all(|&v| v == 0 || v == 255));
    }

    #[test]
    fn a_polygon_is_filled_whichever_way_round_its_corners_go() {
        let tri = [[5.0, 5.0], [35.0, 5.0], [20.0, 35.0]];
        let reversed = [tri[2], tri[1], tri[0]];
        let mut a = Canvas::new(40, 40, 1);
        let mut b = Canvas::new(40, 40, 1);
        a.fill_convex(&tri, [255; 3], Edge::Hard);
        b.fill_convex(&reversed, [255; 3], Edge::Hard);
        assert_eq!(a, b);
        assert!((count(&a) as f64 - 450.0).abs() < 40.0, "{}", count(&a));
    }

    #[test]
    fn shapes_off_the_canvas_are_clipped() {
        let mut c = Canvas::new(10, 10, 1);
        c.stroke(&[[-50.0, 5.0], [50.0, 5.0]], false, 3.0, [255; 3], Edge::Hard);
        c.disc([100.0, 100.0], 5.0, [255; 3], Edge::Hard);
        assert_eq!(count(&c), 30);
    }

    #[test]
    fn every_character_of_the_labels_has_a_glyph_inside_its_box() {
        for ch in font::CHARACTERS.chars() {
            let g = font::glyph(ch);
            for p in g.strokes.iter().flatten() {
                assert!(p[0] >= -0.5 && p[0] <= g.advance && p[1] >= -7.5 && p[1] <= 21.5, "{ch}: {p:?}");
            }
        }
        // A character outside the font shows as a box, not as nothing.
        assert!(!font::glyph('x').strokes.is_empty());
    }

    #[test]
    fn text_marks_pixels_along_its_baseline() {
        let mut c = Canvas::new(200, 40, 1);
        c.text("left 90 degrees", [4.0, 30.0], 0.6, 2.0, [255; 3], Edge::Smooth);
        let ink: Vec<usize> = (0..200).filter(|&x| (0..40).any(|y| c.data[y * 200 + x] > 127)).collect();
        assert!(ink.len() > 60, "{} inked columns", ink.len());
        assert!(*ink.first().unwrap() < 10 && *ink.last().unwrap() < 200);
        // Nothing above the caps (more than 21 units above the baseline).
        assert!((0..200).all(|x| c.data[5 * 200 + x] == 0));
    }
}

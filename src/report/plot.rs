//! The top-down plot of a trajectory, as inline SVG: the floor plane seen from above, with the
//! tracked camera path, the pseudo-action path and the keyframes on it.
//!
//! World coordinates follow [`crate::geometry`] (y up), so the floor plane is (x, z). Seen from
//! above with y towards the viewer, +x points right and +z points down the page, which is also
//! SVG's y direction: a point maps to (x, z) scaled, with no mirror, so a left turn in the video
//! is a left turn on the page.

use std::fmt::Write as _;

use super::html::escape;

/// The plot's width in SVG units; its height follows the trajectory's aspect within limits.
const WIDTH: f64 = 720.0;
const MIN_HEIGHT: f64 = 260.0;
const MAX_HEIGHT: f64 = 720.0;
/// Space around the drawing for labels, SVG units.
const MARGIN: f64 = 36.0;
/// The smallest extent shown, metres, so that a turn on the spot is not magnified to a blur.
const MIN_EXTENT_M: f64 = 2.0;

/// A path to draw: floor points (x, z) in metres, in order.
#[derive(Debug, Clone)]
pub struct Line {
    /// What it is, for the legend and the tooltip.
    pub label: String,
    /// A CSS class naming its role (`track`, `action`), which picks its colour and width.
    pub class: &'static str,
    /// The points.
    pub points: Vec<[f64; 2]>,
}

/// A labelled point (a keyframe).
#[derive(Debug, Clone)]
pub struct Mark {
    /// Floor point (x, z), metres.
    pub at: [f64; 2],
    /// A short label drawn beside it.
    pub label: String,
    /// A longer text shown on hover.
    pub title: String,
}

/// The mapping from floor metres to SVG units: one scale for both axes, centred.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// SVG units per metre.
    pub scale: f64,
    /// The floor point at the centre of the drawing.
    pub centre: [f64; 2],
    /// The SVG canvas.
    pub width: f64,
    /// The SVG canvas.
    pub height: f64,
}

impl Frame {
    /// The frame that shows all `points` inside the margins, or `None` when there are none.
    pub fn fit(points: &[[f64; 2]]) -> Option<Frame> {
        let first = points.first()?;
        let (mut lo, mut hi) = (*first, *first);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let dx = (hi[0] - lo[0]).max(MIN_EXTENT_M);
        let dz = (hi[1] - lo[1]).max(MIN_EXTENT_M);
        let inner_w = WIDTH - 2.0 * MARGIN;
        let height = (inner_w * dz / dx + 2.0 * MARGIN)
            .clamp(MIN_HEIGHT, MAX_HEIGHT)
            .round();
        let scale = (inner_w / dx).min((height - 2.0 * MARGIN) / dz);
        Some(Frame {
            scale,
            centre: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
            width: WIDTH,
            height,
        })
    }

    /// A floor point (x, z) in SVG coordinates.
    pub fn to_svg(self, p: [f64; 2]) -> [f64; 2] {
        [
            self.width / 2.0 + (p[0] - self.centre[0]) * self.scale,
            self.height / 2.0 + (p[1] - self.centre[1]) * self.scale,
        ]
    }

    /// The floor point at an SVG point (the inverse of [`Frame::to_svg`]).
    fn to_floor(self, s: [f64; 2]) -> [f64; 2] {
        [
            self.centre[0] + (s[0] - self.width / 2.0) / self.scale,
            self.centre[1] + (s[1] - self.height / 2.0) / self.scale,
        ]
    }
}

/// Grid spacing in metres: the first of 0.5, 1, 2, 5, 10, … that gives at most 12 lines across
/// `extent_m`.
pub fn grid_step(extent_m: f64) -> f64 {
    let mut k = 0;
    loop {
        let step = [0.5, 1.0, 2.0][k % 3] * 10f64.powi((k / 3) as i32);
        // The bound on k ends the search for extents that are not finite.
        if extent_m / step <= 12.0 || k >= 30 {
            return step;
        }
        k += 1;
    }
}

/// The SVG of `lines` and `marks`; a plot saying "no poses" when there is nothing to draw.
pub fn svg(lines: &[Line], marks: &[Mark]) -> String {
    let mut all: Vec<[f64; 2]> = lines
        .iter()
        .flat_map(|l| l.points.iter().copied())
        .collect();
    all.extend(marks.iter().map(|m| m.at));
    let Some(frame) = Frame::fit(&all) else {
        return format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {WIDTH} {MIN_HEIGHT}\" \
             role=\"img\" aria-label=\"no poses\"><text x=\"{}\" y=\"{}\" text-anchor=\"middle\" \
             fill=\"#5b6475\">no poses to plot</text></svg>",
            WIDTH / 2.0,
            MIN_HEIGHT / 2.0
        );
    };
    let (w, h) = (frame.width, frame.height);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {w} {h}\" class=\"path-plot\" role=\"img\" \
         aria-label=\"top-down view of the trajectory\">\n\
         <title>Top-down view (x right, z down; metres)</title>\n"
    );
    grid(&mut s, &frame);
    for line in lines.iter().filter(|l| !l.points.is_empty()) {
        let pts: Vec<String> = line
            .points
            .iter()
            .map(|p| {
                let q = frame.to_svg(*p);
                format!("{:.1},{:.1}", q[0], q[1])
            })
            .collect();
        let _ = writeln!(
            s,
            "<polyline class=\"{}\" points=\"{}\"><title>{}</title></polyline>",
            line.class,
            pts.join(" "),
            escape(&line.label)
        );
    }
    // Start and end of the first path that has points: where the walk begins and stops.
    if let Some(line) = lines.iter().find(|l| !l.points.is_empty()) {
        let a = frame.to_svg(line.points[0]);
        let b = frame.to_svg(line.points[line.points.len() - 1]);
        let _ = writeln!(
            s,
            "<circle class=\"start\" cx=\"{:.1}\" cy=\"{:.1}\" r=\"7\"><title>start</title></circle>\n\
             <rect class=\"end\" x=\"{:.1}\" y=\"{:.1}\" width=\"12\" height=\"12\"><title>end</title></rect>",
            a[0],
            a[1],
            b[0] - 6.0,
            b[1] - 6.0
        );
    }
    for m in marks {
        let p = frame.to_svg(m.at);
        let _ = writeln!(
            s,
            "<g class=\"mark\"><title>{}</title><circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4.5\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\">{}</text></g>",
            escape(&m.title),
            p[0],
            p[1],
            p[0] + 7.0,
            p[1] - 7.0,
            escape(&m.label)
        );
    }
    // A style inside an inline SVG applies to the whole page: every rule is scoped to the plot.
    s.push_str(
        "<style>.path-plot polyline{fill:none;stroke-linejoin:round;stroke-linecap:round}\
         .path-plot .action{stroke:#d9480f;stroke-width:6;opacity:.45}\
         .path-plot .track{stroke:#2458c6;stroke-width:2}\
         .path-plot .grid line{stroke:#e3e7ee;stroke-width:1}\
         .path-plot .grid text{fill:#8a93a3;font-size:11px}\
         .path-plot .start{fill:#2b8a3e}.path-plot .end{fill:#1d2330}\
         .path-plot .mark circle{fill:#fff;stroke:#1d2330;stroke-width:1.5}\
         .path-plot .mark text{font-size:12px;fill:#1d2330;paint-order:stroke;stroke:#fff;stroke-width:3px}\
         </style>\n</svg>",
    );
    s
}

/// Metre grid lines with their coordinates, and a scale note.
fn grid(s: &mut String, f: &Frame) {
    let lo = f.to_floor([0.0, 0.0]);
    let hi = f.to_floor([f.width, f.height]);
    let step = grid_step((hi[0] - lo[0]).max(hi[1] - lo[1]));
    s.push_str("<g class=\"grid\">\n");
    let mut x = (lo[0] / step).ceil() * step;
    while x <= hi[0] {
        let sx = f.to_svg([x, 0.0])[0];
        let _ = writeln!(
            s,
            "<line x1=\"{sx:.1}\" y1=\"0\" x2=\"{sx:.1}\" y2=\"{}\"/><text x=\"{:.1}\" y=\"{}\">{}</text>",
            f.height,
            sx + 2.0,
            f.height - 4.0,
            super::html::number(x, 1)
        );
        x += step;
    }
    let mut z = (lo[1] / step).ceil() * step;
    while z <= hi[1] {
        let sz = f.to_svg([0.0, z])[1];
        let _ = writeln!(
            s,
            "<line x1=\"0\" y1=\"{sz:.1}\" x2=\"{}\" y2=\"{sz:.1}\"/><text x=\"3\" y=\"{:.1}\">{}</text>",
            f.width,
            sz - 3.0,
            super::html::number(z, 1)
        );
        z += step;
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"14\" text-anchor=\"end\">grid {} m · x →, z ↓</text>\n</g>",
        f.width - 6.0,
        super::html::number(step, 1)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inside(f: &Frame, p: [f64; 2]) -> bool {
        let q = f.to_svg(p);
        (MARGIN - 1e-9..=f.width - MARGIN + 1e-9).contains(&q[0])
            && (MARGIN - 1e-9..=f.height - MARGIN + 1e-9).contains(&q[1])
    }

    #[test]
    fn every_point_lands_inside_the_margins_at_one_scale() {
        let pts = [[-3.0, 1.0], [5.0, 2.0], [0.5, -4.0], [2.0, 9.5]];
        let f = Frame::fit(&pts).unwrap();
        assert!(pts.iter().all(|p| inside(&f, *p)), "{f:?}");
        // The same distance along x and along z is the same length on the page.
        let a = f.to_svg([0.0, 0.0]);
        let bx = f.to_svg([1.0, 0.0]);
        let bz = f.to_svg([0.0, 1.0]);
        assert!(((bx[0] - a[0]) - (bz[1] - a[1])).abs() < 1e-9);
        // The limiting axis fills its span exactly: z spans 13.5 m, x 8 m, height is capped.
        let span_z = f.to_svg([0.0, 9.5])[1] - f.to_svg([0.0, -4.0])[1];
        let span_x = f.to_svg([5.0, 0.0])[0] - f.to_svg([-3.0, 0.0])[0];
        assert_eq!(f.height, MAX_HEIGHT);
        assert!(
            (span_z - (MAX_HEIGHT - 2.0 * MARGIN)).abs() < 1e-9,
            "{span_z}"
        );
        assert!(span_x < WIDTH - 2.0 * MARGIN);
        // Centred.
        let c = f.to_svg([1.0, 2.75]);
        assert!((c[0] - WIDTH / 2.0).abs() < 1e-9 && (c[1] - f.height / 2.0).abs() < 1e-9);
    }

    #[test]
    fn x_points_right_and_z_points_down_without_a_mirror() {
        let f = Frame::fit(&[[0.0, 0.0], [4.0, 3.0]]).unwrap();
        let o = f.to_svg([0.0, 0.0]);
        assert!(f.to_svg([1.0, 0.0])[0] > o[0]);
        assert!(f.to_svg([0.0, 1.0])[1] > o[1]);
        // Facing -z (up the page), a left turn heads towards -x (left on the page).
        let left = crate::geometry::forward_xz(std::f64::consts::FRAC_PI_2);
        assert!(f.to_svg([left[0], left[1]])[0] < o[0]);
    }

    #[test]
    fn a_turn_on_the_spot_is_shown_at_the_smallest_extent() {
        let f = Frame::fit(&[[1.0, 1.0]]).unwrap();
        let q = f.to_svg([1.0, 1.0]);
        assert_eq!(q, [WIDTH / 2.0, f.height / 2.0]);
        // A square extent: the canvas is square too.
        assert_eq!(f.height, WIDTH);
        assert!((f.scale - (WIDTH - 2.0 * MARGIN) / MIN_EXTENT_M).abs() < 1e-9);
        // A long, thin walk along x gets the smallest height, not a sliver.
        let g = Frame::fit(&[[0.0, 0.0], [30.0, 0.0]]).unwrap();
        assert_eq!(g.height, MIN_HEIGHT);
        assert!(Frame::fit(&[]).is_none());
    }

    #[test]
    fn grid_steps_keep_the_lines_few() {
        assert_eq!(grid_step(3.0), 0.5);
        assert_eq!(grid_step(6.5), 1.0);
        assert_eq!(grid_step(20.0), 2.0);
        assert_eq!(grid_step(50.0), 5.0);
        assert_eq!(grid_step(1000.0), 100.0);
    }

    #[test]
    fn the_svg_draws_each_line_and_mark_and_escapes_labels() {
        let lines = [
            Line {
                label: "tracked".into(),
                class: "track",
                points: vec![[0.0, 0.0], [1.0, 0.0], [1.0, -2.0]],
            },
            Line {
                label: "actions".into(),
                class: "action",
                points: vec![[0.0, 0.0], [1.0, -2.0]],
            },
        ];
        let marks = [Mark {
            at: [1.0, -2.0],
            label: "2".into(),
            title: "<end>".into(),
        }];
        let s = svg(&lines, &marks);
        assert!(s.starts_with("<svg") && s.ends_with("</svg>"));
        assert_eq!(s.matches("<polyline class=\"track\"").count(), 1);
        let track = s
            .split("<polyline class=\"track\" points=\"")
            .nth(1)
            .unwrap();
        let pts = track.split('"').next().unwrap();
        assert_eq!(pts.split(' ').count(), 3, "{pts}");
        assert!(s.contains("<title>&lt;end&gt;</title>"));
        assert_eq!(s.matches("class=\"mark\"").count(), 1);
        assert!(svg(&[], &[]).contains("no poses"));
    }
}

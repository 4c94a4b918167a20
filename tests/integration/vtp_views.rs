//! Visual trajectory prompts on simulator-style views (`vti synth --views`, then
//! `vti render --views`), checked against the tours' exact geometry: the camera, the true floor
//! path and the renderer's depth, recomputed here independently of the library.

use std::path::Path;

use crate::common::vti;
use image::RgbImage;
use serde_json::Value;

const EYE: f64 = 1.5;

/// A pinhole camera at an agent's pose, as the record gives them.
struct Cam {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    w: u32,
    h: u32,
    eye: [f64; 3],
    yaw: f64,
}

impl Cam {
    fn at(record: &Value, step: usize) -> Cam {
        let c = &record["camera"];
        let f = |k: &str| c[k].as_f64().unwrap();
        let pose = &record["steps"][step]["pose"];
        let t: Vec<f64> = pose["t"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let q = pose["q"].as_array().unwrap();
        Cam {
            fx: f("fx"),
            fy: f("fy"),
            cx: f("cx"),
            cy: f("cy"),
            w: c["width"].as_u64().unwrap() as u32,
            h: c["height"].as_u64().unwrap() as u32,
            eye: [t[0], t[1] + EYE, t[2]],
            yaw: 2.0 * q[1].as_f64().unwrap().atan2(q[3].as_f64().unwrap()),
        }
    }

    /// Pixel and depth along the optical axis of world point `p`, if in front.
    fn project(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let d = [p[0] - self.eye[0], p[1] - self.eye[1], p[2] - self.eye[2]];
        let (s, c) = self.yaw.sin_cos();
        let (x, y, z) = (c * d[0] - s * d[2], d[1], -(s * d[0] + c * d[2]));
        (z > 1e-4).then(|| (self.cx + self.fx * x / z, self.cy - self.fy * y / z, z))
    }

    fn inside(&self, u: f64, v: f64) -> bool {
        u >= 0.0 && v >= 0.0 && u < self.w as f64 && v < self.h as f64
    }
}

fn floor(record: &Value, step: usize) -> [f64; 3] {
    let t = &record["steps"][step]["pose"]["t"];
    [t[0].as_f64().unwrap(), 0.0, t[2].as_f64().unwrap()]
}

fn depth(path: &Path) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    image::open(path).unwrap().into_luma16()
}

fn depth_at(d: &image::ImageBuffer<image::Luma<u16>, Vec<u16>>, u: f64, v: f64) -> f64 {
    d.get_pixel(u as u32, v as u32)[0] as f64 / 1000.0
}

fn dist_to_polyline(p: (f64, f64), line: &[(f64, f64)]) -> f64 {
    let seg = |a: (f64, f64), b: (f64, f64)| {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
    };
    match line {
        [] => f64::INFINITY,
        [a] => seg(*a, *a),
        _ => line
            .windows(2)
            .map(|w| seg(w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

/// What the checks saw, summed over tours, so that the test knows each rule was exercised.
#[derive(Default, Debug)]
struct Seen {
    ribbons: usize,
    hidden_route_points: usize,
    markers: usize,
    hidden_goals: usize,
    arrows: usize,
}

/// A planned tour through a random floor plan, rendered as a simulator's views.
fn synth_tour(dir: &Path, seed: &str) -> Value {
    let synth = [
        "synth", "--size", "256x384", "--fov", "90", "--fps", "2", "--rooms", "3", "--seed", seed,
        "--views", "views",
    ];
    let video = format!("t{seed}.mp4");
    let truth = vti(&[&synth[..], &[video.as_str()]].concat(), b"", dir).ok();
    let kf = vti(
        &["keyframes", "--preset", "reference"],
        truth.stdout().as_bytes(),
        dir,
    )
    .ok();
    render(dir, kf.stdout().as_bytes())
}

fn render(dir: &Path, records: &[u8]) -> Value {
    let out = vti(
        &["--workdir", "w", "render", "--views", "views"],
        records,
        dir,
    )
    .ok();
    out.records().remove(0)
}

/// A room with a partition wall: the walk passes its end and turns in behind it, so that from
/// the start the end of the route is hidden, and so is the goal.
fn behind_the_partition(dir: &Path) -> Value {
    use vti::actions::{Action, ActionSpace};
    use vti::synth::layout::{Block, Layout, Material, Pattern, Room, Wall};
    let paint = |seed: u32| Material {
        color: [0.8, 0.78, 0.7],
        pattern: Pattern::Plaster,
        seed,
    };
    let (x1, z1) = (6.0, 8.0);
    let wall = |a: [f64; 2], b: [f64; 2], normal: [f64; 2], seed: u32| Wall {
        a,
        b,
        y0: 0.0,
        y1: 2.6,
        normal,
        material: paint(seed),
        posters: Vec::new(),
    };
    let layout = Layout {
        rooms: vec![Room {
            min: [0.0, 0.0],
            max: [x1, z1],
            floor: Material {
                color: [0.55, 0.38, 0.24],
                pattern: Pattern::Planks(0.15, false),
                seed: 1,
            },
        }],
        doors: Vec::new(),
        walls: vec![
            wall([0.0, 0.0], [x1, 0.0], [0.0, 1.0], 2),
            wall([x1, 0.0], [x1, z1], [-1.0, 0.0], 3),
            wall([x1, z1], [0.0, z1], [0.0, -1.0], 4),
            wall([0.0, z1], [0.0, 0.0], [1.0, 0.0], 5),
        ],
        blocks: vec![Block {
            min: [1.75, 3.0],
            max: [4.5, 3.3],
            height: 2.4,
            material: paint(6),
        }],
        height: 2.6,
        ceiling: paint(7),
    };
    // Forward 1.5 m to the partition's end, then one combo of small steps curving in behind
    // it (with --max-parts 9): right 30, 0.5 m, right 30, 0.5 m, right 30, 0.5 m.
    use Action::*;
    let mut actions = vec![Forward; 6];
    for _ in 0..3 {
        actions.extend([Right, Forward, Forward]);
    }
    actions.push(Stop);
    let spec = vti::synth::Spec {
        seed: 0,
        rooms: 1,
        camera: vti::geometry::Camera::from_hfov(256, 384, 90.0).unwrap(),
        eye_height: EYE,
        fps: 2,
        space: ActionSpace {
            forward_m: 0.25,
            turn_deg: 30.0,
        },
        motion: vti::synth::Motion::default(),
        actions: None,
    };
    let tour = vti::synth::Tour {
        layout,
        start: vti::geometry::Pose::from_yaw([1.5, 0.0, 4.5], 0.0),
        actions,
        frames: Vec::new(),
        spec,
        footage: Default::default(),
    };
    assert!(tour.is_clear());
    let folder = dir.join("views/partition");
    for (step, pose) in tour.step_poses().iter().enumerate() {
        let views = vti::views::step_views(&folder, step);
        let [centre, left, right] = tour.views_at(pose);
        for (v, path) in [
            (centre.clone(), views.centre),
            (left, views.left),
            (right, views.right),
        ] {
            vti::workdir::save_png(&RgbImage::from_raw(256, 384, v.rgb).unwrap().into(), &path)
                .unwrap();
        }
        let depth = vti::workdir::depth_png(&centre.depth, 256, 384).unwrap();
        vti::workdir::save_png(&depth.into(), &views.depth).unwrap();
    }
    let record = serde_json::to_string(&tour.record("partition", "none")).unwrap();
    let kf = vti(
        &["keyframes", "--preset", "reference", "--max-parts", "9"],
        format!("{record}\n").as_bytes(),
        dir,
    )
    .ok();
    render(dir, kf.stdout().as_bytes())
}

/// Checks the panorama, masks and cues of every keyframe of a rendered record against the
/// geometry of its views.
fn check(dir: &Path, record: &Value, seen: &mut Seen) {
    let id = record["id"].as_str().unwrap();
    let events = record["events"].as_array().unwrap();
    let kfs = record["keyframes"].as_array().unwrap();
    let n = kfs.len();
    let steps = record["steps"].as_array().unwrap().len();
    let goal = floor(record, steps - 1);
    for (k, kf) in kfs.iter().enumerate() {
        let step = kf["step"].as_u64().unwrap() as usize;
        let views = dir.join("views").join(id);
        let view = |suffix: &str| {
            image::open(views.join(format!("{step:04}{suffix}.png")))
                .unwrap()
                .into_rgb8()
        };
        let open = |key: &str| -> RgbImage {
            image::open(dir.join("w").join(kf[key].as_str().unwrap()))
                .unwrap()
                .into_rgb8()
        };
        let (overlay, mask) = (open("overlay"), open("mask"));
        let cam = Cam::at(record, step);
        let (w, h) = (cam.w, cam.h);
        // The panorama: left | centre | right, the prompts on the centre only.
        assert_eq!(overlay.dimensions(), (3 * w, h), "kf {k}");
        assert_eq!(mask.dimensions(), (3 * w, h), "kf {k}");
        let (left, right) = (view(".left"), view(".right"));
        for y in 0..h {
            for x in 0..w {
                assert_eq!(
                    overlay.get_pixel(x, y),
                    left.get_pixel(x, y),
                    "kf {k} left at {x},{y}"
                );
                assert_eq!(
                    overlay.get_pixel(x + 2 * w, y),
                    right.get_pixel(x, y),
                    "kf {k} right"
                );
                assert_eq!(
                    mask.get_pixel(x, y).0,
                    [0, 0, 0],
                    "kf {k} left mask at {x},{y}"
                );
                assert_eq!(
                    mask.get_pixel(x + 2 * w, y).0,
                    [0, 0, 0],
                    "kf {k} right mask"
                );
            }
        }
        let channel = |c: usize| -> Vec<(f64, f64)> {
            let mut px = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    let v = mask.get_pixel(x + w, y)[c];
                    assert!(v == 0 || v == 255, "kf {k}: mask is binary");
                    if v != 0 {
                        px.push((x as f64, y as f64));
                    }
                }
            }
            px
        };
        let (ribbon, arrow, marker) = (channel(0), channel(1), channel(2));
        let d = depth(&views.join(format!("{step:04}.depth.png")));
        let starting = kf["event"].as_u64().map_or(0, |e| e as usize + 1);

        // The goal marker: on the four keyframes before the last, exactly when the goal is in
        // view and not behind a wall (the farthest depth around it, plus 0.35 m of slack).
        let near_end = k + 5 >= n && k + 1 < n;
        let goal_visible =
            cam.project(goal)
                .filter(|&(u, v, _)| cam.inside(u, v))
                .map(|(u, v, z)| {
                    let mut far: f64 = 0.0;
                    for dy in -2..=2 {
                        for dx in -2..=2 {
                            let (x, y) = (u + dx as f64, v + dy as f64);
                            if cam.inside(x, y) {
                                far = far.max(depth_at(&d, x, y));
                            }
                        }
                    }
                    z <= far + 0.35
                });
        if near_end && goal_visible == Some(true) {
            assert!(
                !marker.is_empty(),
                "kf {k}: the goal is in view but has no marker"
            );
            let (u, v, _) = cam.project(goal).unwrap();
            assert!(
                dist_to_polyline((u, v), &marker) < 2.0,
                "kf {k}: marker off the goal"
            );
            seen.markers += 1;
        } else {
            assert!(
                marker.is_empty(),
                "kf {k}: a marker where the goal is not to be seen"
            );
            if near_end && goal_visible == Some(false) {
                seen.hidden_goals += 1;
            }
        }

        let Some(event) = events.get(starting).filter(|_| k + 1 < n) else {
            assert!(
                ribbon.is_empty() && arrow.is_empty(),
                "kf {k}: the last keyframe has no cues"
            );
            continue;
        };
        if event["forward_m"].as_f64().unwrap() == 0.0 {
            // A turn on the spot: an arrow pointing the turn's way, no ribbon.
            assert!(ribbon.is_empty(), "kf {k}");
            let left = event["turn_deg"].as_f64().unwrap() > 0.0;
            // The head is the tallest part of the arrow, on the side the turn goes to.
            let height = |x: f64| arrow.iter().filter(|p| p.0 == x).count();
            let tallest = (0..w).map(f64::from).max_by_key(|&x| height(x)).unwrap();
            let which = if left { "left" } else { "right" };
            assert_eq!(
                tallest < w as f64 / 2.0,
                left,
                "kf {k}: the arrow of a {which} turn points the other way"
            );
            seen.arrows += 1;
            continue;
        }
        assert!(arrow.is_empty() || ribbon.is_empty(), "kf {k}");
        // The route of this event and the next (and the two after, which the ribbon may look
        // ahead to when that much is out of view), on the floor, split by what the true depth
        // sees: points surely in the open, points not surely hidden, and points hidden by more
        // than τ = 0.2 m with a margin.
        let first = event["start_step"].as_u64().unwrap() as usize;
        let end_of = |e: usize| {
            events[e.min(events.len() - 1)]["end_step"]
                .as_u64()
                .unwrap() as usize
        };
        let project = |last: usize| {
            let (mut open, mut drawable, mut hidden) = (Vec::new(), Vec::new(), Vec::new());
            for s in first..=(last + 1).min(steps - 1) {
                let mut p = floor(record, s);
                p[1] += 0.02;
                let Some((u, v, z)) = cam.project(p) else {
                    continue;
                };
                if !cam.inside(u.round(), v.round()) {
                    // The last point below the view, where the route comes in from.
                    if v >= h as f64 && hidden.is_empty() && open.is_empty() {
                        drawable = vec![(u, v)];
                    }
                    continue;
                }
                let dz = depth_at(&d, u.round(), v.round());
                if z <= dz + 0.15 {
                    open.push((u, v));
                }
                if z <= dz + 0.5 {
                    drawable.push((u, v));
                } else {
                    hidden.push((u, v));
                }
            }
            (open, drawable, hidden)
        };
        let anchor = (w as f64 / 2.0, h as f64 - 2.0);
        // The route behind walls is never drawn (away from where the route in the open is).
        let (open, drawable, near_hidden) = project(end_of(starting + 1));
        let (_, drawable_far, hidden) = project(end_of(starting + 3));
        for &p in &hidden {
            if dist_to_polyline(p, &drawable_far) > 30.0 && dist_to_polyline(p, &[anchor]) > 30.0 {
                assert!(
                    dist_to_polyline(p, &ribbon) > 3.0,
                    "kf {k}: ribbon shows through a wall at {p:?}"
                );
                seen.hidden_route_points += near_hidden.contains(&p) as usize;
            }
        }
        if ribbon.len() < 1500 || open.len() < 2 {
            continue; // a stub, or a ribbon reaching further ahead than one event
        }
        seen.ribbons += 1;
        // Every ribbon pixel lies on the projected true path, within the ribbon's half width
        // and the smoothing's cut corners, or on the connector from the bottom of the image to
        // where the path comes into view.
        // Where the path comes into view: its first point, or where it crosses the bottom edge.
        let (mut lo, mut hi) = (anchor.0.min(open[0].0), anchor.0.max(open[0].0));
        let mut top = open[0].1;
        if let [b, s, ..] = drawable[..]
            && b.1 >= h as f64
        {
            let x = b.0 + (s.0 - b.0) * (b.1 - anchor.1) / (b.1 - s.1);
            (lo, hi, top) = (lo.min(x).min(s.0), hi.max(x).max(s.0), s.1);
        }
        let (lo, hi) = (lo - 14.0, hi + 14.0);
        for &p in &ribbon {
            let on_path = dist_to_polyline(p, &drawable) <= 18.0;
            let on_connector = p.1 >= top - 12.0 && p.0 >= lo && p.0 <= hi;
            assert!(
                on_path || on_connector,
                "kf {k}: ribbon pixel {p:?} is off the path {drawable:?}"
            );
        }
        // ...and it reaches every visible point of the route.
        for &p in &open {
            assert!(
                dist_to_polyline(p, &ribbon) <= 3.0,
                "kf {k}: ribbon misses {p:?}"
            );
        }
    }
}

#[test]
fn prompts_on_simulator_views_follow_the_true_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let mut seen = Seen::default();
    let partition = behind_the_partition(dir.path());
    check(dir.path(), &partition, &mut seen);
    assert!(
        seen.hidden_route_points >= 2 && seen.hidden_goals >= 1,
        "{seen:?}"
    );
    for seed in ["3", "5", "8"] {
        check(dir.path(), &synth_tour(dir.path(), seed), &mut seen);
    }
    eprintln!("{seen:?}");
    assert!(seen.ribbons >= 5 && seen.arrows >= 3, "{seen:?}");
    assert!(seen.markers >= 1, "{seen:?}");
}

#[test]
fn bad_views_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let truth = vti(
        &[
            "synth",
            "--size",
            "64x96",
            "--fps",
            "2",
            "--actions",
            "1,1,1,1,2,1,1",
            "--views",
            "v",
            "t.mp4",
        ],
        b"",
        d,
    )
    .ok();
    let kf = vti(&["keyframes"], truth.stdout().as_bytes(), d).ok();
    let records = kf.stdout();
    let render = |args: &[&str]| vti(&[&["render"], args].concat(), records.as_bytes(), d);
    // Without images, or with a view missing, a side view missing or the wrong size.
    let err = render(&[]).fails().stderr();
    assert!(
        err.contains("has no image") && err.contains("--views"),
        "{err}"
    );
    let err = render(&["--views", "nowhere"]).fails().stderr();
    assert!(
        err.contains("keyframe 0 has no view") && err.contains("0000.png"),
        "{err}"
    );
    std::fs::remove_file(d.join("v/t/0004.right.png")).unwrap();
    let err = render(&["--views", "v"]).fails().stderr();
    assert!(err.contains("0004.right.png is missing"), "{err}");
    image::RgbImage::new(32, 96)
        .save(d.join("v/t/0004.right.png"))
        .unwrap();
    let err = render(&["--views", "v"]).fails().stderr();
    assert!(err.contains("side views are not the size"), "{err}");
    std::fs::write(d.join("v/t/0004.right.png"), b"not a png").unwrap();
    let err = render(&["--views", "v"]).fails().stderr();
    assert!(
        err.contains("0004.right.png") && err.contains("cannot read"),
        "{err}"
    );
    let err = render(&["--views", "v", "--eye-height=-1"])
        .fails()
        .stderr();
    assert!(err.contains("--eye-height"), "{err}");
    // Nothing was printed, and no half-written image is left in the work directory.
    assert!(
        !std::fs::read_dir(d.join("vti-work/t"))
            .map(|r| r
                .flatten()
                .any(|e| e.file_name().to_string_lossy().contains("partial")))
            .unwrap_or(false)
    );
}

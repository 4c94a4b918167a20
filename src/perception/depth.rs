//! Per-frame depth from a monocular depth model in ONNX.
//!
//! Three families of model are understood, each with its own input size, normalisation and
//! meaning of the output:
//!
//! | kind | input | output |
//! |---|---|---|
//! | Metric3D v2 | RGB 0–255, resized keeping the aspect ratio into 616×1064 and padded with the ImageNet mean | metric depth for a canonical camera of focal 1000 px: metres = raw · f / 1000, f the focal length in the resized image |
//! | Depth-Anything-V2 | RGB normalised with the ImageNet mean and std, 518×518 | relative disparity (affine-invariant inverse depth): metres recovered from the floor, see below |
//! | Depth Anything 3 metric | as Depth-Anything-V2, 336×504 | metres = f · raw / 300, f the mean focal length in the resized image |
//!
//! A model whose input has fixed height and width is fed that size; a model with dynamic sizes
//! gets the family's default (Depth Anything: the aspect ratio kept and both sides multiples of
//! the ViT's 14-pixel patch). The output is resized back to the frame with bilinear
//! interpolation (Metric3D's padding cut off first).
//!
//! **Scale of relative disparity.** A disparity map d from Depth-Anything-V2 equals a·(1/z) + b
//! for unknown a > 0 and b. Both are recovered from the floor in the lower part of the frame:
//! with the camera `eye_height` above a level floor, the floor at image row y lies at depth
//! z = eye_height · fy / (y − cy). Per-row medians of d over the central columns are fitted to
//! that 1/z by least squares (rows far off the line, where furniture hides the floor, are
//! dropped and the line refitted). A frame whose floor does not fit well keeps the previous
//! frame's a and b; until a floor has been seen frames get no depth and the odometry uses its
//! monocular priors.

use std::path::Path;

use crate::geometry::Camera;
use crate::perception::onnx::{IMAGENET_MEAN, IMAGENET_STD, Model, OnnxError, channel, resample};

/// Depth beyond this is not trusted (Metric3D's own clamp), metres.
const MAX_DEPTH: f32 = 300.0;

/// A family of depth model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// Metric3D v2 (metric, canonical focal 1000).
    #[value(name = "metric3d")]
    Metric3d,
    /// Depth-Anything-V2 (relative disparity).
    #[value(name = "depth-anything-v2", alias = "da2")]
    DepthAnythingV2,
    /// Depth Anything 3 metric (metres = focal · raw / 300).
    #[value(name = "depth-anything-3-metric", alias = "da3")]
    DepthAnything3Metric,
}

impl Kind {
    /// The input size (height, width) used when the model's is dynamic, for a `w`×`h` frame.
    fn default_size(self, w: u32, h: u32) -> (usize, usize) {
        let patch = |x: f64| ((x / 14.0).round().max(1.0) * 14.0) as usize;
        let (w, h) = (w as f64, h as f64);
        match self {
            Kind::Metric3d => (616, 1064),
            // Shorter side 518, as the model was trained.
            Kind::DepthAnythingV2 => {
                let s = 518.0 / w.min(h);
                (patch(h * s), patch(w * s))
            }
            // Longer side 504, the model's default processing resolution.
            Kind::DepthAnything3Metric => {
                let s = 504.0 / w.max(h);
                (patch(h * s), patch(w * s))
            }
        }
    }

    /// Guesses the family from the output names, then from the file's path.
    fn detect(model: &Model) -> Option<Kind> {
        if model.outputs.iter().any(|o| o.name == "pred_depth") {
            return Some(Kind::Metric3d);
        }
        let path = model
            .path()
            .to_string_lossy()
            .to_lowercase()
            .replace(['_', ' '], "-");
        let has = |words: &[&str]| words.iter().any(|w| path.contains(w));
        if has(&["metric3d"]) {
            Some(Kind::Metric3d)
        } else if has(&[
            "da3",
            "depth-anything-3",
            "depthanything3",
            "depth-anything-v3",
        ]) {
            Some(Kind::DepthAnything3Metric)
        } else if has(&["da2", "dav2", "depth-anything-v2", "depthanythingv2"])
            || model.outputs.iter().any(|o| o.name == "predicted_depth")
        {
            Some(Kind::DepthAnythingV2)
        } else {
            None
        }
    }
}

/// Where a frame lands in the model's input.
#[derive(Debug, Clone, Copy)]
struct Placement {
    /// Input size (height, width).
    size: (usize, usize),
    /// The frame's rectangle in the input: top, left, height, width.
    top: usize,
    left: usize,
    height: usize,
    width: usize,
}

/// Disparity-to-inverse-depth fit: d = a / z + b.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Affine {
    a: f64,
    b: f64,
}

/// A depth model ready to run on frames.
#[derive(Debug)]
pub struct DepthModel {
    model: Model,
    kind: Kind,
    input: String,
    /// The input's fixed (height, width), if the model has one.
    fixed: Option<(usize, usize)>,
    scaling: Scaling,
}

impl DepthModel {
    /// Opens the model at `path`; `kind` overrides detection. `eye_height` (metres) sets the
    /// scale of relative models.
    pub fn open(
        path: &Path,
        kind: Option<Kind>,
        eye_height: f64,
        threads: usize,
    ) -> Result<DepthModel, OnnxError> {
        let model = Model::open(path, threads)?;
        let fail = |what: String| OnnxError(format!("{}: {what}", path.display()));
        let [input] = model.inputs.as_slice() else {
            return Err(fail(format!(
                "a depth model takes one image, this one has {} inputs",
                model.inputs.len()
            )));
        };
        let dims = &input.shape;
        if dims.len() != 4 || !matches!(dims[1], 3 | -1) || !matches!(dims[0], 1 | -1) {
            return Err(fail(format!(
                "input {} has shape {dims:?}, not a float image [1, 3, height, width]",
                input.name
            )));
        }
        let fixed = (dims[2] > 0 && dims[3] > 0).then(|| (dims[2] as usize, dims[3] as usize));
        if model.outputs.is_empty() || model.outputs[0].shape.is_empty() {
            return Err(fail("its first output is not a float tensor".into()));
        }
        let out = &model.outputs[0].shape;
        let channels_ok = match out.len() {
            3 => true,
            4 => matches!(out[1], 1 | -1),
            _ => false,
        };
        if !channels_ok {
            return Err(fail(format!(
                "output {} has shape {out:?}, not a depth map [1, height, width] or [1, 1, height, width]",
                model.outputs[0].name
            )));
        }
        let kind = match kind.or_else(|| Kind::detect(&model)) {
            Some(k) => k,
            None => {
                return Err(fail(
                    "cannot tell which depth model this is (output names and file name say nothing); \
                     pass --depth-kind metric3d, depth-anything-v2 or depth-anything-3-metric"
                        .into(),
                ));
            }
        };
        if !(eye_height.is_finite() && eye_height > 0.0) {
            return Err(fail(format!(
                "eye height {eye_height} is not a positive length"
            )));
        }
        Ok(DepthModel {
            input: input.name.clone(),
            model,
            kind,
            fixed,
            scaling: Scaling::new(kind, eye_height),
        })
    }

    /// The model's family.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    fn placement(&self, w: u32, h: u32) -> Placement {
        let size = self.fixed.unwrap_or_else(|| self.kind.default_size(w, h));
        match self.kind {
            Kind::Metric3d => {
                let s = (size.0 as f64 / h as f64).min(size.1 as f64 / w as f64);
                let height = ((h as f64 * s).round() as usize).clamp(1, size.0);
                let width = ((w as f64 * s).round() as usize).clamp(1, size.1);
                Placement {
                    size,
                    top: (size.0 - height) / 2,
                    left: (size.1 - width) / 2,
                    height,
                    width,
                }
            }
            _ => Placement {
                size,
                top: 0,
                left: 0,
                height: size.0,
                width: size.1,
            },
        }
    }

    /// The model's input tensor (planar, channel-major) for an RGB frame.
    fn preprocess(&self, rgb: &[u8], w: u32, h: u32, p: &Placement) -> Vec<f32> {
        let (ih, iw) = p.size;
        let mut input = Vec::with_capacity(3 * ih * iw);
        for c in 0..3 {
            let inner = channel(rgb, c, w, h, p.width, p.height);
            let value = |v: f32| match self.kind {
                Kind::Metric3d => v,
                _ => (v / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c],
            };
            // Metric3D pads with the mean colour, which its own normalisation maps to zero.
            let pad = value(IMAGENET_MEAN[c] * 255.0);
            for y in 0..ih {
                for x in 0..iw {
                    let inside = (p.top..p.top + p.height).contains(&y)
                        && (p.left..p.left + p.width).contains(&x);
                    input.push(if inside {
                        value(inner[(y - p.top) * p.width + (x - p.left)])
                    } else {
                        pad
                    });
                }
            }
        }
        input
    }

    /// Depth in metres for an RGB frame of `camera`'s size (0: unknown), or `None` when a
    /// relative model has not yet seen a floor to take its scale from.
    pub fn predict(&mut self, rgb: &[u8], camera: &Camera) -> Result<Option<Vec<f32>>, OnnxError> {
        let (w, h) = (camera.width, camera.height);
        if rgb.len() != 3 * (w * h) as usize {
            return Err(OnnxError(format!(
                "{} bytes for a {w}x{h} RGB frame",
                rgb.len()
            )));
        }
        let p = self.placement(w, h);
        let data = self.preprocess(rgb, w, h, &p);
        let shape = vec![1, 3, p.size.0 as i64, p.size.1 as i64];
        let outputs = self.model.run(vec![(self.input.clone(), (shape, data))])?;
        let path = self.model.path().display().to_string();
        let (oshape, raw) = outputs
            .into_iter()
            .next()
            .ok_or_else(|| OnnxError(format!("{path}: the model returned nothing")))?;
        let n = oshape.len();
        if n < 2 || oshape[..n - 2].iter().product::<i64>() != 1 {
            return Err(OnnxError(format!(
                "{path}: output of shape {oshape:?} is not one depth map"
            )));
        }
        let (oh, ow) = (oshape[n - 2] as usize, oshape[n - 1] as usize);
        // The frame's rectangle in output pixels (the output may be smaller than the input).
        let (sy, sx) = (oh as f64 / p.size.0 as f64, ow as f64 / p.size.1 as f64);
        let rect = (
            p.left as f64 * sx,
            p.top as f64 * sy,
            p.width as f64 * sx,
            p.height as f64 * sy,
        );
        let map = resample(&raw, ow, oh, rect, w as usize, h as usize);
        // Focal lengths in the model's input pixels.
        let fx = camera.fx * p.width as f64 / w as f64;
        let fy = camera.fy * p.height as f64 / h as f64;
        Ok(self.scaling.metres(&map, camera, (fx, fy)))
    }
}

/// What turns a depth model's output, resampled to the frame, into metres: its family's rule,
/// and for relative disparity the floor's fit, kept from frame to frame.
#[derive(Debug, Clone)]
pub struct Scaling {
    kind: Kind,
    eye_height: f64,
    floor: Option<Affine>,
}

impl Scaling {
    /// The scaling of `kind`'s outputs, for a camera `eye_height` metres above the floor.
    pub fn new(kind: Kind, eye_height: f64) -> Scaling {
        Scaling {
            kind,
            eye_height,
            floor: None,
        }
    }

    /// Metres for the output `map` (at `camera`'s size), `focal` the focal lengths (x, y) in
    /// the model's input pixels; `None` while a relative model has not yet seen a floor.
    pub fn metres(&mut self, map: &[f32], camera: &Camera, (fx, fy): (f64, f64)) -> Option<Vec<f32>> {
        let metric = |scale: f64| {
            map.iter()
                .map(|&v| {
                    let z = v * scale as f32;
                    if z.is_finite() && z > 0.0 {
                        z.min(MAX_DEPTH)
                    } else {
                        0.0
                    }
                })
                .collect::<Vec<f32>>()
        };
        match self.kind {
            Kind::Metric3d => Some(metric(fx / 1000.0)),
            Kind::DepthAnything3Metric => Some(metric((fx + fy) / 2.0 / 300.0)),
            Kind::DepthAnythingV2 => {
                if let Some(fit) = fit_floor(map, camera, self.eye_height) {
                    self.floor = Some(fit);
                }
                self.floor.map(|Affine { a, b }| {
                    map.iter()
                        .map(|&d| {
                            let z = a / (d as f64 - b);
                            if z.is_finite() && z > 0.0 {
                                (z as f32).min(MAX_DEPTH)
                            } else {
                                0.0
                            }
                        })
                        .collect()
                })
            }
        }
    }
}

/// A depth model's output computed elsewhere (a float `.npy` of shape [H, W], [1, H, W] or
/// [1, 1, H, W], at the model's input size), in metres for a frame of `camera`: resampled to
/// the frame and scaled by `scaling` (Metric3D and Depth Anything 3 metric take the map's size
/// for the model's input size), or taken as metres already without one.
pub fn precomputed(path: &Path, camera: &Camera, scaling: Option<&mut Scaling>) -> Result<Option<Vec<f32>>, OnnxError> {
    let fail = |what: String| OnnxError(format!("{}: {what}", path.display()));
    let (shape, raw) = crate::npy::read_f32(path).map_err(|e| fail(e.to_string()))?;
    let n = shape.len();
    if n < 2 || shape[..n - 2].iter().product::<usize>() != 1 || shape[n - 1] == 0 || shape[n - 2] == 0 {
        return Err(fail(format!("an array of shape {shape:?} is not one depth map")));
    }
    let (mh, mw) = (shape[n - 2], shape[n - 1]);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let map = resample(&raw, mw, mh, (0.0, 0.0, mw as f64, mh as f64), w, h);
    Ok(match scaling {
        Some(s) => s.metres(&map, camera, (camera.fx * mw as f64 / w as f64, camera.fy * mh as f64 / h as f64)),
        None => Some(map.into_iter().map(|z| if z.is_finite() && z > 0.0 { z.min(MAX_DEPTH) } else { 0.0 }).collect()),
    })
}

/// The least-squares line y = a x + b through `points`.
fn least_squares(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let (sxx, sxy) = points.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + (p.0 - mx).powi(2), b + (p.0 - mx) * (p.1 - my))
    });
    (sxx > 0.0).then(|| (sxy / sxx, my - sxy / sxx * mx))
}

/// Fits disparity = a / z + b on the floor rows of a disparity map (see the module's notes).
fn fit_floor(disparity: &[f32], camera: &Camera, eye_height: f64) -> Option<Affine> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let first = (camera.cy + 0.1 * (h as f64 - camera.cy)).ceil().max(0.0) as usize;
    let (x0, x1) = (w / 4, (3 * w / 4).max(w / 4 + 1));
    // (1/z of the floor at the row, median disparity of the row)
    let mut rows: Vec<(f64, f64)> = Vec::new();
    for y in first..h {
        let below = y as f64 + 0.5 - camera.cy;
        if below <= 0.0 {
            continue;
        }
        let mut v: Vec<f32> = disparity[y * w + x0..y * w + x1]
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .collect();
        if v.is_empty() {
            continue;
        }
        let mid = v.len() / 2;
        let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
        rows.push((below / (eye_height * camera.fy), *m as f64));
    }
    let min_rows = 8.max(rows.len() / 4);
    if rows.len() < min_rows {
        return None;
    }
    let (lo, hi) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    let tolerance = 0.01 * (hi - lo) + 1e-6;
    let residual = |(a, b): (f64, f64), p: &(f64, f64)| (p.1 - a * p.0 - b).abs();
    // Rows on the line, and how much the line's disparity changes over them: a line that
    // barely rises (through a wall's rows, whose disparity is constant) is not the floor.
    let support = |line: (f64, f64)| {
        let (mut n, mut lo, mut hi) = (0, f64::INFINITY, f64::NEG_INFINITY);
        for r in rows.iter().filter(|r| residual(line, r) <= tolerance) {
            n += 1;
            lo = lo.min(r.0);
            hi = hi.max(r.0);
        }
        (n, line.0 * (hi - lo))
    };
    // Rows where walls or furniture hide the floor do not lie on its line: take the line
    // through two rows that most rows agree with (every pair is tried, so the answer does not
    // depend on chance), then refit it on those rows.
    let step = (rows.len() / 60).max(1);
    let mut best: Option<((f64, f64), usize)> = None;
    for i in (0..rows.len()).step_by(step) {
        for j in (i + step..rows.len()).step_by(step) {
            let (p, q) = (rows[i], rows[j]);
            let a = (q.1 - p.1) / (q.0 - p.0);
            if !(a > 0.0 && a.is_finite()) {
                continue;
            }
            let line = (a, p.1 - a * p.0);
            let (n, rise) = support(line);
            if rise > 20.0 * tolerance && best.is_none_or(|(_, m)| n > m) {
                best = Some((line, n));
            }
        }
    }
    let (mut line, _) = best?;
    let mut kept = Vec::new();
    for _ in 0..2 {
        kept = rows
            .iter()
            .copied()
            .filter(|r| residual(line, r) <= tolerance)
            .collect();
        if kept.len() < min_rows {
            return None;
        }
        line = least_squares(&kept)?;
    }
    let (a, b) = line;
    let n = kept.len() as f64;
    // The floor must get nearer down the image, and the line must explain it: the spread of
    // the rows about it small against the disparity's change over the floor.
    let span = a
        * (kept.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max)
            - kept.iter().map(|p| p.0).fold(f64::INFINITY, f64::min));
    let spread = (kept
        .iter()
        .map(|p| residual((a, b), p).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (a > 0.0 && spread < 0.05 * span).then_some(Affine { a, b })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor_disparity(camera: &Camera, eye: f64, a: f64, b: f64, wall: f64) -> Vec<f32> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut d = vec![0.0f32; w * h];
        for y in 0..h {
            let below = y as f64 + 0.5 - camera.cy;
            let z = if below > 0.0 {
                (eye * camera.fy / below).min(wall)
            } else {
                wall
            };
            for x in 0..w {
                d[y * w + x] = (a / z + b) as f32;
            }
        }
        d
    }

    #[test]
    fn the_floor_gives_relative_disparity_its_scale_and_shift() {
        let camera = Camera::from_hfov(320, 240, 70.0).unwrap();
        let d = floor_disparity(&camera, 1.4, 3.0, 0.2, 4.0);
        let fit = fit_floor(&d, &camera, 1.4).unwrap();
        assert!(
            (fit.a - 3.0).abs() < 1e-3 && (fit.b - 0.2).abs() < 1e-3,
            "{fit:?}"
        );
        // The eye height sets the scale: a camera assumed twice as high sees a floor twice as far.
        let fit2 = fit_floor(&d, &camera, 2.8).unwrap();
        assert!((fit2.a - 6.0).abs() < 1e-2, "{fit2:?}");
    }

    #[test]
    fn furniture_on_the_floor_is_left_out_of_the_fit_and_a_wall_gives_none() {
        let camera = Camera::from_hfov(320, 240, 70.0).unwrap();
        let mut d = floor_disparity(&camera, 1.5, 2.0, 0.1, 6.0);
        // A box covering the central columns of a few floor rows, nearer than the floor.
        for y in 200..215 {
            for x in 60..260 {
                d[y * 320 + x] = 1.5;
            }
        }
        let fit = fit_floor(&d, &camera, 1.5).unwrap();
        assert!(
            (fit.a - 2.0).abs() < 0.02 && (fit.b - 0.1).abs() < 0.01,
            "{fit:?}"
        );
        // Facing a wall: disparity constant down the image, no floor to fit.
        let wall = vec![0.5f32; 320 * 240];
        assert_eq!(fit_floor(&wall, &camera, 1.5), None);
    }

    #[test]
    fn depth_anything_sizes_keep_the_aspect_in_whole_patches() {
        assert_eq!(Kind::DepthAnythingV2.default_size(640, 480), (518, 686));
        assert_eq!(
            Kind::DepthAnything3Metric.default_size(640, 480),
            (378, 504)
        );
        assert_eq!(Kind::Metric3d.default_size(640, 480), (616, 1064));
    }
}

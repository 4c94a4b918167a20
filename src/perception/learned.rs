//! Camera pose from a learned two-frame pose model in ONNX, for users who have one.
//!
//! No pose network is published in ONNX, so vti defines the contract a model must meet:
//!
//! - **Inputs**: the first two inputs are the earlier and the later frame, each a float image
//!   `[1, 3, H, W]` in RGB. A fixed `H`×`W` is what the frames are resized to; a dynamic one takes
//!   the frames at their sampled size. Values are normalised with the ImageNet mean and standard
//!   deviation unless the model's metadata key `vti:normalise` says `unit` (RGB in 0..1) or `raw`
//!   (0..255). An optional third input of 4 values receives `fx, fy, cx, cy` in the input's
//!   pixels.
//! - **Output**: the first output is the later camera's pose in the earlier camera's frame, in
//!   OpenCV's camera axes (x right, y down, z forward): either 7 values, the translation then a
//!   quaternion `x, y, z, w`, or a 4×4 matrix.
//! - **Scale**: the translation is in metres, unless the metadata key `vti:translation` says
//!   `direction`, in which case only its direction counts and its length is the walking-speed
//!   prior times the time between the frames (as for monocular odometry without a floor).
//!
//! Poses are chained frame to frame from the first frame, which is taken to be level.

use std::path::Path;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::vo::{Motion, nearest_rotation, to_pose};
use crate::geometry::{Camera, Pose};
use crate::perception::onnx::{IMAGENET_MEAN, IMAGENET_STD, Model, OnnxError, channel, describe};

/// How a pose model wants its pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Normalise {
    ImageNet,
    Unit,
    Raw,
}

/// A learned two-frame pose model, chaining its estimates into camera poses.
#[derive(Debug)]
pub struct PoseModel {
    model: Model,
    inputs: [String; 2],
    intrinsics: Option<(String, Vec<i64>)>,
    fixed: Option<(usize, usize)>,
    normalise: Normalise,
    direction_only: bool,
    walking_speed: f64,
    previous: Option<(Vec<f32>, f64)>,
    world: Motion,
}

impl PoseModel {
    /// Opens the model at `path`; `walking_speed` (m/s) scales models that give only the
    /// direction of travel.
    pub fn open(path: &Path, walking_speed: f64, threads: usize) -> Result<PoseModel, OnnxError> {
        let model = Model::open(path, threads)?;
        let fail = |what: String| OnnxError(format!("{}: {what}", path.display()));
        let image = |i: usize| {
            model.inputs.get(i).filter(|p| {
                p.shape.len() == 4 && matches!(p.shape[0], 1 | -1) && matches!(p.shape[1], 3 | -1)
            })
        };
        let (Some(a), Some(b)) = (image(0), image(1)) else {
            return Err(fail(format!(
                "a pose model takes two images [1, 3, H, W] first; this one takes {}",
                describe(&model.inputs)
            )));
        };
        if a.shape != b.shape {
            return Err(fail(format!(
                "its two images differ in shape ({:?}, {:?})",
                a.shape, b.shape
            )));
        }
        let intrinsics = match model.inputs.get(2) {
            None => None,
            Some(p) if p.shape.iter().product::<i64>().abs() == 4 => {
                Some((p.name.clone(), p.shape.iter().map(|&d| d.max(1)).collect()))
            }
            Some(p) => {
                return Err(fail(format!(
                    "its third input {} {:?} is not the 4 intrinsics fx, fy, cx, cy",
                    p.name, p.shape
                )));
            }
        };
        match model
            .outputs
            .first()
            .map(|o| o.shape.iter().product::<i64>().abs())
        {
            Some(7 | 16) => {}
            // Dynamic dimensions make the product negative or odd: checked when it runs.
            Some(_) if model.outputs[0].shape.contains(&-1) => {}
            _ => {
                return Err(fail(format!(
                    "a pose model's first output is a pose [1, 7] or [1, 4, 4]; this one gives {}",
                    describe(&model.outputs)
                )));
            }
        }
        let normalise = match model.metadata("vti:normalise").as_deref() {
            None | Some("imagenet") => Normalise::ImageNet,
            Some("unit") => Normalise::Unit,
            Some("raw") => Normalise::Raw,
            Some(other) => {
                return Err(fail(format!(
                    "metadata vti:normalise is {other:?}, not imagenet, unit or raw"
                )));
            }
        };
        let direction_only = match model.metadata("vti:translation").as_deref() {
            None | Some("metric") => false,
            Some("direction") => true,
            Some(other) => {
                return Err(fail(format!(
                    "metadata vti:translation is {other:?}, not metric or direction"
                )));
            }
        };
        let fixed =
            (a.shape[2] > 0 && a.shape[3] > 0).then(|| (a.shape[2] as usize, a.shape[3] as usize));
        Ok(PoseModel {
            inputs: [a.name.clone(), b.name.clone()],
            intrinsics,
            fixed,
            normalise,
            direction_only,
            walking_speed,
            model,
            previous: None,
            world: Motion::identity(),
        })
    }

    fn tensor(&self, rgb: &[u8], w: u32, h: u32, (ih, iw): (usize, usize)) -> Vec<f32> {
        let mut out = Vec::with_capacity(3 * ih * iw);
        for c in 0..3 {
            out.extend(
                channel(rgb, c, w, h, iw, ih)
                    .into_iter()
                    .map(|v| match self.normalise {
                        Normalise::ImageNet => (v / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c],
                        Normalise::Unit => v / 255.0,
                        Normalise::Raw => v,
                    }),
            );
        }
        out
    }

    /// Starts again from nothing, as at a shot cut: the next frame is a first frame, at the
    /// origin.
    pub fn restart(&mut self) {
        self.previous = None;
        self.world = Motion::identity();
    }

    /// Takes the next frame (RGB, `camera`'s size) at time `t` seconds and returns its pose.
    pub fn push(&mut self, rgb: &[u8], camera: &Camera, t: f64) -> Result<Pose, OnnxError> {
        let (w, h) = (camera.width, camera.height);
        let size = self.fixed.unwrap_or((h as usize, w as usize));
        let image = self.tensor(rgb, w, h, size);
        let Some((before, t0)) = self.previous.replace((image.clone(), t)) else {
            return Ok(to_pose(&self.world));
        };
        let shape = vec![1, 3, size.0 as i64, size.1 as i64];
        let mut inputs = vec![
            (self.inputs[0].clone(), (shape.clone(), before)),
            (self.inputs[1].clone(), (shape, image)),
        ];
        if let Some((name, shape)) = &self.intrinsics {
            let (sx, sy) = (size.1 as f64 / w as f64, size.0 as f64 / h as f64);
            let k = [
                camera.fx * sx,
                camera.fy * sy,
                camera.cx * sx,
                camera.cy * sy,
            ];
            inputs.push((name.clone(), (shape.clone(), k.map(|v| v as f32).to_vec())));
        }
        let path = self.model.path().display().to_string();
        let outputs = self.model.run(inputs)?;
        let (oshape, v) = outputs
            .into_iter()
            .next()
            .ok_or_else(|| OnnxError(format!("{path}: the model returned nothing")))?;
        let v: Vec<f64> = v.iter().map(|&x| x as f64).collect();
        if v.iter().any(|x| !x.is_finite()) {
            return Err(OnnxError(format!("{path}: the model's pose is not finite")));
        }
        let mut step = match v.len() {
            7 => Motion {
                r: UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]))
                    .to_rotation_matrix(),
                t: Vector3::new(v[0], v[1], v[2]),
            },
            16 => Motion {
                r: nearest_rotation(&Matrix3::new(
                    v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10],
                )),
                t: Vector3::new(v[3], v[7], v[11]),
            },
            _ => {
                return Err(OnnxError(format!(
                    "{path}: output of shape {oshape:?} is not a pose [1, 7] or [1, 4, 4]"
                )));
            }
        };
        if self.direction_only {
            let n = step.t.norm();
            step.t = if n > 1e-9 {
                step.t * (self.walking_speed * (t - t0).max(0.0) / n)
            } else {
                Vector3::zeros()
            };
        }
        self.world = self.world.then(&step);
        Ok(to_pose(&self.world))
    }
}

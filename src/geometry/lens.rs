//! Lens distortion: where a ray through the ideal pinhole image lands on the real one, and back.
//!
//! Two models, with OpenCV's conventions and coefficients so that a published calibration can be
//! pasted in:
//! - **radial-tangential** (Brown–Conrady: `k1, k2, p1, p2[, k3]`), what TUM RGB-D, phones and
//!   `cv::calibrateCamera` publish;
//! - **fisheye** (equidistant: `k1…k4`, OpenCV's `cv::fisheye`), the wide lenses of action
//!   cameras, with which many room tours are filmed.
//!
//! Both work on normalised image coordinates (pixels less the principal point, over the focal
//! length), so they do not change when the image is resized.

use serde::{Deserialize, Serialize};

/// A lens model and its coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "model", rename_all = "kebab-case")]
pub enum Lens {
    /// No distortion.
    #[default]
    Pinhole,
    /// OpenCV's radial-tangential model: `k1, k2, p1, p2, k3`.
    RadialTangential {
        /// `k1, k2, p1, p2, k3`.
        k: [f64; 5],
    },
    /// OpenCV's fisheye (equidistant) model: `k1, k2, k3, k4`.
    Fisheye {
        /// `k1, k2, k3, k4`.
        k: [f64; 4],
    },
}

/// Which model a list of coefficients is for (`--camera`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Model {
    /// A pinhole camera, with radial-tangential distortion if coefficients are given.
    #[default]
    Pinhole,
    /// The equidistant fisheye model of action cameras.
    Fisheye,
}

impl Lens {
    /// The lens of `model` with `coefficients` (`k1,k2,p1,p2[,k3]` for a pinhole camera,
    /// `k1,k2,k3,k4` for a fisheye one; none: no distortion).
    pub fn new(model: Model, coefficients: &[f64]) -> Result<Lens, String> {
        if let Some(bad) = coefficients.iter().find(|c| !c.is_finite()) {
            return Err(format!("distortion coefficient {bad} is not finite"));
        }
        match (model, coefficients) {
            (Model::Pinhole, []) => Ok(Lens::Pinhole),
            (Model::Pinhole, &[k1, k2, p1, p2]) => Ok(Lens::RadialTangential { k: [k1, k2, p1, p2, 0.0] }),
            (Model::Pinhole, &[k1, k2, p1, p2, k3]) => Ok(Lens::RadialTangential { k: [k1, k2, p1, p2, k3] }),
            (Model::Fisheye, &[k1, k2, k3, k4]) => Ok(Lens::Fisheye { k: [k1, k2, k3, k4] }),
            (Model::Pinhole, c) => {
                Err(format!("radial-tangential distortion takes 4 or 5 coefficients (k1,k2,p1,p2[,k3]), not {}", c.len()))
            }
            (Model::Fisheye, c) => {
                Err(format!("fisheye distortion takes 4 coefficients (k1,k2,k3,k4), not {}", c.len()))
            }
        }
    }

    /// Whether the lens does not distort (for serialising cameras without the field).
    pub fn is_pinhole(&self) -> bool {
        match self {
            Lens::Pinhole => true,
            Lens::RadialTangential { k } => k.iter().all(|&c| c == 0.0),
            Lens::Fisheye { .. } => false,
        }
    }

    /// Where the ideal normalised point (x, y) (a ray through (x, y, 1)) is seen.
    pub fn distort(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        match *self {
            Lens::Pinhole => [x, y],
            Lens::RadialTangential { k: [k1, k2, p1, p2, k3] } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                [
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                ]
            }
            Lens::Fisheye { k } => {
                let r = x.hypot(y);
                if r < 1e-12 {
                    return [x, y];
                }
                let theta = r.atan();
                let s = theta_distorted(theta, &k) / r;
                [x * s, y * s]
            }
        }
    }

    /// The ideal normalised point seen at distorted normalised point (xd, yd): the inverse of
    /// [`Lens::distort`], found by Newton's method (OpenCV's fixed-point iteration stalls on the
    /// strong radial terms of some published calibrations, e.g. TUM fr1's k3 = 1.16).
    pub fn undistort(&self, [xd, yd]: [f64; 2]) -> [f64; 2] {
        match *self {
            Lens::Pinhole => [xd, yd],
            Lens::RadialTangential { .. } => {
                let mut p = [xd, yd];
                for _ in 0..30 {
                    let d = self.distort(p);
                    let (ex, ey) = (d[0] - xd, d[1] - yd);
                    if ex.hypot(ey) < 1e-13 {
                        break;
                    }
                    // The Jacobian by central differences: the model is a cubic polynomial in
                    // few terms, so this is as good as the analytic one at this step.
                    let h = 1e-7;
                    let (a, b) = (self.distort([p[0] + h, p[1]]), self.distort([p[0] - h, p[1]]));
                    let (c, e) = (self.distort([p[0], p[1] + h]), self.distort([p[0], p[1] - h]));
                    let j = [
                        [(a[0] - b[0]) / (2.0 * h), (c[0] - e[0]) / (2.0 * h)],
                        [(a[1] - b[1]) / (2.0 * h), (c[1] - e[1]) / (2.0 * h)],
                    ];
                    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
                    if det.abs() < 1e-12 {
                        break;
                    }
                    p[0] -= (j[1][1] * ex - j[0][1] * ey) / det;
                    p[1] -= (-j[1][0] * ex + j[0][0] * ey) / det;
                }
                p
            }
            Lens::Fisheye { k } => {
                let rd = xd.hypot(yd);
                if rd < 1e-12 {
                    return [xd, yd];
                }
                // θ from θd by Newton, kept short of a quarter turn (a ray at 90° or more has no
                // point on the z = 1 plane).
                let mut theta = rd.min(1.5);
                for _ in 0..30 {
                    let f = theta_distorted(theta, &k) - rd;
                    let t2 = theta * theta;
                    let df = 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
                    if df.abs() < 1e-12 {
                        break;
                    }
                    let next = (theta - f / df).clamp(0.0, 1.55);
                    let done = (next - theta).abs() < 1e-14;
                    theta = next;
                    if done {
                        break;
                    }
                }
                let s = theta.tan() / rd;
                [xd * s, yd * s]
            }
        }
    }
}

/// The fisheye model's distorted angle θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸).
fn theta_distorted(theta: f64, k: &[f64; 4]) -> f64 {
    let t2 = theta * theta;
    theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
}

/// Parses `k1,k2,…` (the count is checked against the model by [`Lens::new`]).
pub fn parse_coefficients(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("distortion must be numbers separated by commas (k1,k2,p1,p2[,k3]), not {s:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TUM fr1's published calibration: strong radial terms.
    const FR1: [f64; 5] = [0.2624, -0.9531, -0.0054, 0.0026, 1.1633];

    #[test]
    fn undistortion_inverts_distortion_across_the_image() {
        let lenses = [
            Lens::RadialTangential { k: FR1 },
            Lens::RadialTangential { k: [-0.28, 0.07, 0.001, -0.0005, 0.0] },
            Lens::Fisheye { k: [0.02, -0.01, 0.003, -0.0004] },
            Lens::Fisheye { k: [-0.05, 0.01, 0.0, 0.0] },
        ];
        for lens in lenses {
            for i in -8..=8 {
                for j in -6..=6 {
                    // Out to the corners of a 640x480 image at f = 520 (|x| <= 0.62, |y| <= 0.46).
                    let p = [i as f64 * 0.62 / 8.0, j as f64 * 0.46 / 6.0];
                    let back = lens.undistort(lens.distort(p));
                    assert!((back[0] - p[0]).abs() < 1e-10 && (back[1] - p[1]).abs() < 1e-10, "{lens:?} {p:?} {back:?}");
                }
            }
        }
    }

    #[test]
    fn the_models_match_known_values() {
        // Radial only: x (1 + k1 r²).
        let l = Lens::new(Model::Pinhole, &[0.1, 0.0, 0.0, 0.0]).unwrap();
        let d = l.distort([0.5, 0.0]);
        assert!((d[0] - 0.5 * 1.025).abs() < 1e-15 && d[1] == 0.0);
        // A fisheye without coefficients is the equidistant projection: r_d = θ.
        let f = Lens::new(Model::Fisheye, &[0.0; 4]).unwrap();
        let d = f.distort([1.0, 0.0]);
        assert!((d[0] - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    }

    #[test]
    fn coefficients_are_checked() {
        assert_eq!(Lens::new(Model::Pinhole, &[]).unwrap(), Lens::Pinhole);
        assert!(Lens::new(Model::Pinhole, &[0.1, 0.2]).unwrap_err().contains("4 or 5"));
        assert!(Lens::new(Model::Fisheye, &FR1).unwrap_err().contains("4 coefficients"));
        assert!(Lens::new(Model::Pinhole, &[f64::NAN, 0.0, 0.0, 0.0]).is_err());
        assert!(parse_coefficients("0.1,x").is_err());
        assert!(Lens::new(Model::Pinhole, &[0.0; 5]).unwrap().is_pinhole());
    }
}

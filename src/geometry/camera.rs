//! Pinhole camera intrinsics.
//!
//! Image coordinates have their origin at the top-left corner of the top-left pixel, x to the
//! right and y down; the centre of pixel (u, v) is at (u + 0.5, v + 0.5). The camera frame is
//! Habitat's: x right, y up, looking along −z.

use serde::{Deserialize, Serialize};

use super::lens::Lens;

/// The horizontal field of view assumed for a video whose camera is not described: the main
/// camera of a phone (about 26 mm full-frame equivalent) filming landscape, which is what most
/// room-tour videos are shot with.
pub const DEFAULT_HFOV_DEG: f64 = 70.0;

/// Image size and intrinsics, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Lens distortion (none: not written).
    #[serde(default, skip_serializing_if = "Lens::is_pinhole")]
    pub lens: Lens,
}

impl Camera {
    /// A camera with square pixels, the principal point at the image centre and the given
    /// horizontal field of view.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Result<Camera, String> {
        if !(hfov_deg > 1.0 && hfov_deg < 179.0) {
            return Err(format!(
                "field of view must be between 1 and 179 degrees, not {hfov_deg}"
            ));
        }
        let f = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Camera::new(
            width,
            height,
            [f, f, width as f64 / 2.0, height as f64 / 2.0],
        )
    }

    /// A camera with explicit intrinsics `[fx, fy, cx, cy]`.
    pub fn new(width: u32, height: u32, [fx, fy, cx, cy]: [f64; 4]) -> Result<Camera, String> {
        if width == 0 || height == 0 {
            return Err(format!("image size {width}x{height} is empty"));
        }
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(format!("focal lengths must be positive (fx {fx}, fy {fy})"));
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(format!("principal point ({cx}, {cy}) is not finite"));
        }
        Ok(Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            lens: Lens::Pinhole,
        })
    }

    /// The same camera with lens distortion `lens`.
    pub fn with_lens(self, lens: Lens) -> Camera {
        Camera { lens, ..self }
    }

    /// Where image point (x, y) would be on an undistorted (pinhole) image of the same
    /// intrinsics.
    pub fn ideal(&self, x: f64, y: f64) -> [f64; 2] {
        if self.lens == Lens::Pinhole {
            return [x, y];
        }
        let [u, v] = self.lens.undistort([(x - self.cx) / self.fx, (y - self.cy) / self.fy]);
        [self.cx + self.fx * u, self.cy + self.fy * v]
    }

    /// Where the undistorted image point (x, y) is seen through the lens: the inverse of
    /// [`Camera::ideal`].
    pub fn distorted(&self, x: f64, y: f64) -> [f64; 2] {
        if self.lens == Lens::Pinhole {
            return [x, y];
        }
        let [u, v] = self.lens.distort([(x - self.cx) / self.fx, (y - self.cy) / self.fy]);
        [self.cx + self.fx * u, self.cy + self.fy * v]
    }

    /// The same camera for the image resized to `width` × `height`.
    pub fn resized(&self, width: u32, height: u32) -> Camera {
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        Camera {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            // Distortion acts on normalised coordinates, which resizing leaves as they are.
            lens: self.lens,
        }
    }

    /// The horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        2.0 * (self.width as f64 / 2.0 / self.fx).atan().to_degrees()
    }

    /// The camera-frame direction through image point (x, y) (seen through the lens), with z = −1: a point at depth d
    /// along it is d times this vector.
    pub fn ray(&self, x: f64, y: f64) -> [f64; 3] {
        let [x, y] = self.ideal(x, y);
        [(x - self.cx) / self.fx, -(y - self.cy) / self.fy, -1.0]
    }

    /// The image point (through the lens) of a camera-frame point in front of the camera (z < 0).
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] < 0.0).then(|| {
            let d = -p[2];
            self.distorted(self.cx + self.fx * p[0] / d, self.cy - self.fy * p[1] / d)
        })
    }
}

/// Parses `fx,fy,cx,cy`.
pub fn parse_intrinsics(s: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("intrinsics must be four numbers fx,fy,cx,cy, not {s:?}"))?;
    <[f64; 4]>::try_from(v)
        .map_err(|_| format!("intrinsics must be four numbers fx,fy,cx,cy, not {s:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_of_view_sets_the_focal_length() {
        let c = Camera::from_hfov(640, 480, 90.0).unwrap();
        assert!((c.fx - 320.0).abs() < 1e-9 && c.fx == c.fy);
        assert!((c.hfov_deg() - 90.0).abs() < 1e-9);
        assert!(Camera::from_hfov(640, 480, 0.0).is_err());
        assert!(Camera::from_hfov(0, 480, 60.0).is_err());
        let half = c.resized(320, 240);
        assert!((half.fx - 160.0).abs() < 1e-9 && (half.cy - 120.0).abs() < 1e-9);
    }

    #[test]
    fn rays_and_projection_are_inverse() {
        let c = Camera::new(640, 480, [500.0, 510.0, 318.0, 242.0]).unwrap();
        let r = c.ray(100.5, 400.25);
        let p = c.project([r[0] * 3.0, r[1] * 3.0, r[2] * 3.0]).unwrap();
        assert!((p[0] - 100.5).abs() < 1e-9 && (p[1] - 400.25).abs() < 1e-9);
        assert!(c.project([0.0, 0.0, 1.0]).is_none());
        // Through a distorting lens too: the ray is undistorted, the projection distorted.
        let lens = super::super::lens::Lens::RadialTangential { k: [0.26, -0.95, -0.005, 0.003, 1.16] };
        let d = c.with_lens(lens).resized(320, 240);
        let r = d.ray(20.5, 230.0);
        let p = d.project([r[0] * 2.0, r[1] * 2.0, r[2] * 2.0]).unwrap();
        assert!((p[0] - 20.5).abs() < 1e-7 && (p[1] - 230.0).abs() < 1e-7, "{p:?}");
        assert!((d.ray(20.5, 230.0)[0] - c.resized(320, 240).ray(20.5, 230.0)[0]).abs() > 1e-3);
    }

    #[test]
    fn intrinsics_parse() {
        assert_eq!(
            parse_intrinsics("525, 525,319.5,239.5").unwrap(),
            [525.0, 525.0, 319.5, 239.5]
        );
        assert!(parse_intrinsics("1,2,3").is_err());
        assert!(parse_intrinsics("a,b,c,d").is_err());
    }
}

//! Classical visual odometry on OpenCV: the camera's pose at every frame of a video.
//!
//! Corners found in a keyframe are followed from frame to frame with pyramidal Lucas–Kanade
//! optical flow (checked backwards), and each frame's pose is estimated against the keyframe,
//! not the previous frame, so that small errors do not pile up frame by frame:
//!
//! - **pure rotation** (the commonest motion in room tours: panning on the spot) is detected
//!   first: when one rotation, found by consensus over pairs of corners, explains the tracks to
//!   within a pixel, that rotation is the motion and the position stays;
//! - **with depth** (an RGB-D camera, a depth model, or a synthetic tour's truth) the
//!   keyframe's corners are lifted to 3-D and the pose comes from PnP with RANSAC, in metres;
//! - **without depth** the rotation and the essential matrix are weighed by their GRIC (the
//!   essential matrix pays for its extra dimension); when it wins it gives the rotation and the
//!   direction of travel, and the distance comes from a prior: the camera is assumed to be
//!   `eye_height` above a level floor, so corners below the horizon are placed on it and the
//!   distance that carries most of them to where they were tracked is taken. When no floor is
//!   seen, a walking-speed prior is used for the time in which the view kept changing;
//! - **too few corners** (a plain wall in a turn): the turn since the previous frame comes from
//!   the shift of the whole image (phase correlation).
//!
//! A new keyframe is taken when too few corners survive, the view has shifted too far, or the
//! camera has turned too much. World coordinates are Habitat's (y up, the camera looking along
//! −z) with the first frame's camera at the origin; the first frame is assumed level. The tracked
//! corners are undistorted through the camera's lens (`Camera::lens`) before any fit.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::geometry::Pose;

// The tracker itself is OpenCV's, so it is in builds with the `video` feature only; a build
// without it has an `Odometry` that cannot be made and says which feature it needs.
#[cfg(feature = "video")]
pub mod essential;
#[cfg(feature = "video")]
mod tracker;
#[cfg(feature = "video")]
pub use tracker::{Odometry, opencv_version};
#[cfg(not(feature = "video"))]
pub use without_video::{Odometry, opencv_version};

/// Settings of the odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Most corners per keyframe.
    pub max_corners: i32,
    /// A new keyframe once fewer corners than this are left.
    pub min_tracked: usize,
    /// A new keyframe once the median corner has moved this fraction of the image width.
    pub max_shift: f64,
    /// A new keyframe once the camera has turned this far from the keyframe, degrees.
    pub max_turn_deg: f64,
    /// Without depth: the camera's assumed height above the floor, metres.
    pub eye_height: f64,
    /// Without depth, when the floor is not seen: the assumed walking speed, m/s.
    pub walking_speed: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_corners: 500,
            min_tracked: 60,
            max_shift: 0.08,
            max_turn_deg: 20.0,
            eye_height: 1.5,
            walking_speed: 0.6,
        }
    }
}

/// How a frame's pose was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The first frame, or a keyframe.
    Keyframe,
    /// One rotation explained every track.
    Rotation,
    /// The background stood still (most of the image, all over it, did not move): whatever
    /// moved was in front of the camera, not the camera.
    Still,
    /// PnP on the keyframe's depth.
    Pnp,
    /// Essential matrix, scaled by the floor-height prior.
    Floor,
    /// Essential matrix, scaled by the walking-speed prior.
    Speed,
    /// Too few corners: the turn since the previous frame came from the shift of the whole
    /// image (phase correlation), the position was kept.
    Shift,
    /// Too little to go on: the previous pose was kept.
    Kept,
    /// A learned pose model (see [`super::learned`]).
    Learned,
}

/// One frame's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The camera's world pose (Habitat's camera frame: x right, y up, looking along −z).
    pub pose: Pose,
    /// Corners followed into this frame.
    pub tracked: usize,
    /// How the pose was found.
    pub method: Method,
}

/// An odometry error (OpenCV's own, with context).
#[derive(Debug, thiserror::Error)]
#[error("visual odometry: {0}")]
pub struct VoError(String);

#[cfg(feature = "video")]
impl From<opencv::Error> for VoError {
    fn from(e: opencv::Error) -> Self {
        VoError(e.message)
    }
}

/// A rigid motion in OpenCV's camera convention (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Motion {
    pub(crate) r: Rotation3<f64>,
    pub(crate) t: Vector3<f64>,
}

impl Motion {
    pub(crate) fn identity() -> Motion {
        Motion {
            r: Rotation3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// `self` after `o`: x ↦ self(o(x)).
    pub(crate) fn then(&self, o: &Motion) -> Motion {
        Motion {
            // Re-orthonormalised: over a long video, rounding in the products (and in
            // OpenCV's single-precision results) would otherwise grow until the inverse, taken
            // as the transpose, is no longer one.
            r: nearest_rotation(&(self.r * o.r).into_inner()),
            t: self.r * o.t + self.t,
        }
    }
}

/// The rotation nearest to a 3×3 matrix (the identity if it has none).
pub(crate) fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Rotation3::identity();
    };
    let d = (u * vt).determinant().signum();
    Rotation3::from_matrix_unchecked(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
}

/// OpenCV camera axes to Habitat's: y and z flip.
fn flip() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0))
}

/// The Habitat world pose of a camera whose OpenCV-frame world-from-camera motion is `m`
/// (the OpenCV world being the first camera's frame).
pub(crate) fn to_pose(m: &Motion) -> Pose {
    let f = flip();
    let r = f * m.r * f;
    let t = f * m.t;
    let q = UnitQuaternion::from_rotation_matrix(&r);
    Pose {
        t: [t.x, t.y, t.z],
        q: [q.i, q.j, q.k, q.w],
    }
}

#[cfg(not(feature = "video"))]
mod without_video {
    use super::{Estimate, Options, VoError};

    use crate::geometry::Camera;

    /// No OpenCV in this build.
    pub fn opencv_version() -> String {
        crate::build_info::missing("video").to_string()
    }

    /// Visual odometry: not in a build without the `video` feature, so none can be made.
    pub enum Odometry {}

    impl Odometry {
        /// Refuses: this build has no OpenCV.
        pub fn new(_: Camera, _: Options) -> Result<Odometry, VoError> {
            Err(VoError(format!("tracking a video {}", crate::build_info::missing("video"))))
        }

        /// Never called: no odometry exists.
        pub fn push(&mut self, _: &[u8], _: Option<&[f32]>, _: f64) -> Result<Estimate, VoError> {
            match *self {}
        }
    }
}

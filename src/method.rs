//! The method's chain of stages from a video to an instruction, built once for `vti video` and
//! `vti batch`: tracking (camera path and pseudo-actions), EDTC keyframes, the keyframes'
//! images, the visual trajectory prompts, and a speaker. `vti keyframes VIDEO | vti render |
//! vti describe` applies the same stages one per process.

use crate::edtc::{self, Compress};
use crate::keyframe_images::KeyframeImages;
use crate::preset::Preset;
use crate::speaker::Describe;
use crate::stage::Stage;
use crate::track::{self, Track};
use crate::vtp::{self, Render};

/// How each stage of the method reads it.
#[derive(Debug, Clone)]
pub struct Method {
    /// Tracking: the camera, sampling and odometry.
    pub track: track::Options,
    /// EDTC's constants.
    pub edtc: edtc::Preset,
    /// How the prompts are drawn.
    pub prompts: Preset,
}

impl Method {
    /// The stages after tracking, by name: keyframes (EDTC), their images (read from the video
    /// with `track`'s camera and sampling), and the prompts drawn on them.
    pub fn after_tracking(&self, track: &track::Options) -> Vec<(&'static str, Box<dyn Stage>)> {
        vec![
            ("keyframes", Box::new(Compress::new(self.edtc))),
            (
                "frames",
                Box::new(KeyframeImages {
                    opts: track.clone(),
                }),
            ),
            (
                "render",
                Box::new(Render {
                    opts: vtp::Options {
                        preset: self.prompts,
                        ..vtp::Options::default()
                    },
                }),
            ),
        ]
    }

    /// The whole chain for a video's seed record: tracking, the stages after it, and
    /// `describe` last.
    pub fn stages(&self, describe: Describe) -> Vec<Box<dyn Stage>> {
        let mut stages: Vec<Box<dyn Stage>> = vec![Box::new(Track::new(self.track.clone()))];
        stages.extend(self.after_tracking(&self.track).into_iter().map(|(_, s)| s));
        stages.push(Box::new(describe));
        stages
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracking_is_followed_by_keyframes_their_images_and_the_prompts() {
        let m = Method {
            track: track::Options::default(),
            edtc: edtc::Preset::Paper,
            prompts: Preset::Reference,
        };
        let names: Vec<&str> = m
            .after_tracking(&m.track)
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["keyframes", "frames", "render"]);
    }
}

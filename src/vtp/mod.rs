//! Visual trajectory prompts (the paper's §3.4): the path ribbon, the rotation arrow and the
//! endpoint marker drawn on a keyframe, as a coloured overlay and as the 3-channel binary mask
//! the VTP encoder reads.
//!
//! - [`project`]: world points into a keyframe's view, and the occlusion test on its depth;
//! - [`smooth`]: the 2-D smoothing presets of the projected route;
//! - [`ribbon`]: the route's centreline in the view;
//! - [`prompt`]: which cues a keyframe gets;
//! - [`draw`]: overlays and masks.

pub mod draw;
pub mod project;
pub mod prompt;
pub mod ribbon;
pub mod smooth;

//! Instruction metrics, computed exactly as the coco-caption toolkit (`pycocoevalcap` 1.2) does.

pub mod ptb;

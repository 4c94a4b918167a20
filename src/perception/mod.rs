//! Perception: what vti estimates from images. Visual odometry on OpenCV ([`vo`]), monocular
//! depth models ([`depth`]) and learned two-frame pose models ([`learned`]) in ONNX, through ONNX
//! Runtime loaded at run time ([`onnx`]).

pub mod depth;
pub mod learned;
pub mod onnx;
pub mod vo;

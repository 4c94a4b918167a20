//! ONNX Runtime: finding the shared library at run time and opening models.
//!
//! vti links nothing of ONNX Runtime at build time (`ort`'s `load-dynamic`), so the same binary
//! runs where no ONNX Runtime exists as long as no model is asked for. Where the library is
//! looked for is the caller's to say ([`set_library_candidates`]).

#[cfg(feature = "video")]
use std::path::Path;
use std::path::PathBuf;
use std::sync::OnceLock;

#[cfg(feature = "video")]
use ort::session::Session;
#[cfg(feature = "video")]
use ort::value::{Tensor, ValueType};

/// The ImageNet mean and standard deviation of RGB in 0..1, with which most vision models
/// normalise their input.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// See [`IMAGENET_MEAN`].
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The library's file name on this platform.
pub const LIBRARY: &str = "libonnxruntime.so";

/// An ONNX model cannot be loaded or run.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct OnnxError(pub String);

/// Where to look for the library, set once by the caller (the command line resolves it from
/// `ORT_DYLIB_PATH`, the executable's folder and the data directory); without it, only the
/// system's library path is searched.
static CANDIDATES: OnceLock<Vec<PathBuf>> = OnceLock::new();

/// Sets where the ONNX Runtime library may be, most specific first; the first that loads is
/// used. Only the first call counts, and it must come before any model is opened.
pub fn set_library_candidates(paths: Vec<PathBuf>) {
    let _ = CANDIDATES.set(paths);
}

#[cfg(feature = "video")]
/// The loaded environment and the library it came from.
type Loaded = (ort::environment::Environment, PathBuf);

#[cfg(feature = "video")]
/// The process's ONNX Runtime environment, loaded on first use.
fn environment() -> Result<&'static Loaded, OnnxError> {
    static ENV: OnceLock<Result<Loaded, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let mut tried = Vec::new();
        let candidates = CANDIDATES
            .get()
            .cloned()
            .unwrap_or_else(|| vec![PathBuf::from(LIBRARY)]);
        for path in candidates {
            match ort::init_from(&path) {
                Ok(builder) => {
                    return builder
                        .with_name("vti")
                        .build()
                        .map(|env| (env, path.clone()))
                        .map_err(|e| format!("ONNX Runtime at {}: {e}", path.display()));
                }
                Err(e) => tried.push(e.to_string()),
            }
        }
        Err(format!(
            "cannot load ONNX Runtime ({}); run scripts/setup.sh or set ORT_DYLIB_PATH to libonnxruntime.so",
            tried.join("; ")
        ))
    })
    .as_ref()
    .map_err(|e| OnnxError(e.clone()))
}

#[cfg(feature = "video")]
/// Loads ONNX Runtime now, and says from where.
pub fn runtime() -> Result<PathBuf, OnnxError> {
    environment().map(|(_, path)| path.clone())
}

/// A float tensor: its shape and its values in row-major order.
pub type Array = (Vec<i64>, Vec<f32>);

/// A model's input or output: its name and shape (−1 for a dimension fixed only at run time).
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    /// The tensor's name in the graph.
    pub name: String,
    /// The shape; empty when the port is not a float tensor.
    pub shape: Vec<i64>,
}

#[cfg(feature = "video")]
/// An opened ONNX model.
pub struct Model {
    path: PathBuf,
    session: Session,
    /// The graph's inputs, in order.
    pub inputs: Vec<Port>,
    /// The graph's outputs, in order.
    pub outputs: Vec<Port>,
}

#[cfg(feature = "video")]
impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish()
    }
}

#[cfg(feature = "video")]
fn ports<'a>(outlets: impl Iterator<Item = (&'a str, &'a ValueType)>) -> Vec<Port> {
    outlets
        .map(|(name, ty)| Port {
            name: name.to_string(),
            shape: match ty {
                ValueType::Tensor {
                    ty: ort::value::TensorElementType::Float32,
                    shape,
                    ..
                } => shape.iter().copied().collect(),
                _ => Vec::new(),
            },
        })
        .collect()
}

#[cfg(feature = "video")]
impl Model {
    /// Opens the model at `path`, running on `threads` CPU threads (0: ONNX Runtime's choice).
    pub fn open(path: &Path, threads: usize) -> Result<Model, OnnxError> {
        let fail = |what: String| OnnxError(format!("{}: {what}", path.display()));
        if !path.is_file() {
            return Err(fail("no such model file".into()));
        }
        let (env, _) = environment()?;
        let mut builder = Session::builder(env).map_err(|e| fail(e.to_string()))?;
        if threads > 0 {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| fail(e.to_string()))?;
        }
        let session = builder
            .commit_from_file(path)
            .map_err(|e| fail(format!("not a usable ONNX model ({e})")))?;
        let inputs = ports(session.inputs().iter().map(|o| (o.name(), o.dtype())));
        let outputs = ports(session.outputs().iter().map(|o| (o.name(), o.dtype())));
        Ok(Model {
            path: path.to_path_buf(),
            session,
            inputs,
            outputs,
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A custom metadata value of the model (`metadata_props` in the ONNX file).
    pub fn metadata(&self, key: &str) -> Option<String> {
        self.session.metadata().ok()?.custom(key)
    }

    /// Runs the model on named float inputs and returns every output, in order.
    pub fn run(&mut self, inputs: Vec<(String, Array)>) -> Result<Vec<Array>, OnnxError> {
        let path = self.path.clone();
        let fail = |what: String| OnnxError(format!("{}: {what}", path.display()));
        let mut values = Vec::with_capacity(inputs.len());
        for (name, (shape, data)) in inputs {
            let t = Tensor::from_array((shape, data)).map_err(|e| fail(e.to_string()))?;
            values.push((
                std::borrow::Cow::from(name),
                ort::session::SessionInputValue::from(t),
            ));
        }
        let outputs = self
            .session
            .run(values)
            .map_err(|e| fail(format!("inference failed ({e})")))?;
        let mut out = Vec::with_capacity(outputs.len());
        for (name, value) in outputs.iter() {
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| fail(format!("output {name} is not a float tensor ({e})")))?;
            out.push((shape.iter().copied().collect(), data.to_vec()));
        }
        Ok(out)
    }
}

#[cfg(not(feature = "video"))]
pub use without_ort::{Model, runtime};

#[cfg(not(feature = "video"))]
mod without_ort {
    use std::path::{Path, PathBuf};

    use super::{Array, OnnxError, Port};

    fn missing(what: &str) -> OnnxError {
        OnnxError(format!("{what} {}", crate::build_info::missing("video")))
    }

    /// No ONNX Runtime in this build.
    pub fn runtime() -> Result<PathBuf, OnnxError> {
        Err(missing("ONNX Runtime"))
    }

    /// An opened ONNX model: none in this build.
    #[derive(Debug)]
    pub struct Model {
        /// The graph's inputs (as in a build with ONNX Runtime).
        pub inputs: Vec<Port>,
        /// The graph's outputs.
        pub outputs: Vec<Port>,
        never: std::convert::Infallible,
    }

    impl Model {
        /// Refuses: this build has no ONNX Runtime.
        pub fn open(path: &Path, _: usize) -> Result<Model, OnnxError> {
            Err(missing(&format!("{}: running an ONNX model", path.display())))
        }

        /// Never called: no model exists.
        pub fn path(&self) -> &Path {
            match self.never {}
        }

        /// Never called.
        pub fn metadata(&self, _: &str) -> Option<String> {
            match self.never {}
        }

        /// Never called.
        pub fn run(&mut self, _: Vec<(String, Array)>) -> Result<Vec<Array>, OnnxError> {
            match self.never {}
        }
    }
}

/// Channel `c` of an interleaved RGB frame of `w`×`h`, resampled to `dw`×`dh`, values 0..255.
pub fn channel(rgb: &[u8], c: usize, w: u32, h: u32, dw: usize, dh: usize) -> Vec<f32> {
    let plane: Vec<f32> = rgb.iter().skip(c).step_by(3).map(|&v| v as f32).collect();
    let full = (0.0, 0.0, w as f64, h as f64);
    resample(&plane, w as usize, h as usize, full, dw, dh)
}

/// Names and shapes of ports, for error messages (`nothing` when there are none).
pub fn describe(ports: &[Port]) -> String {
    if ports.is_empty() {
        return "nothing".into();
    }
    let each: Vec<String> = ports
        .iter()
        .map(|p| format!("{} {:?}", p.name, p.shape))
        .collect();
    each.join(", ")
}

/// Bilinear resampling of a `sw`×`sh` plane (pixel centres at half-integers, edges clamped) from
/// the rectangle `(x0, y0, cw, ch)` of the source into `dw`×`dh`.
pub fn resample(
    src: &[f32],
    sw: usize,
    sh: usize,
    (x0, y0, cw, ch): (f64, f64, f64, f64),
    dw: usize,
    dh: usize,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(dw * dh);
    let sx = cw / dw as f64;
    let sy = ch / dh as f64;
    let at = |x: usize, y: usize| src[y * sw + x];
    for j in 0..dh {
        let y = (y0 + (j as f64 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f64);
        let (ya, fy) = (y.floor() as usize, (y - y.floor()) as f32);
        let yb = (ya + 1).min(sh - 1);
        for i in 0..dw {
            let x = (x0 + (i as f64 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f64);
            let (xa, fx) = (x.floor() as usize, (x - x.floor()) as f32);
            let xb = (xa + 1).min(sw - 1);
            let top = at(xa, ya) * (1.0 - fx) + at(xb, ya) * fx;
            let bottom = at(xa, yb) * (1.0 - fx) + at(xb, yb) * fx;
            out.push(top * (1.0 - fy) + bottom * fy);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_keeps_a_ramp_and_its_alignment() {
        // A horizontal ramp x + 0.5 (the pixel centres) doubles in resolution exactly.
        let src: Vec<f32> = (0..4)
            .flat_map(|_| (0..8).map(|x| x as f32 + 0.5))
            .collect();
        let out = resample(&src, 8, 4, (0.0, 0.0, 8.0, 4.0), 16, 2);
        for (i, v) in out[..16].iter().enumerate() {
            let x = (i as f32 + 0.5) / 2.0;
            // Inside the outermost half pixels the value is the centre position, clamped at edges.
            assert!((v - x.clamp(0.5, 7.5)).abs() < 1e-5, "{i}: {v}");
        }
    }
}

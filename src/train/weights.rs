//! The model's tensors for training: each one that trains becomes a candle `Var` (so that
//! backward gives its gradient), each frozen one a plain tensor (no gradient is kept for it).
//! They come from a checkpoint's files, or are drawn at random when there are none.
//!
//! The model code loads its tensors through a `VarBuilder` by their Hugging Face names; the
//! backend here hands them out and remembers every one in load order, which is what the
//! optimiser and the checkpoint writer walk.

use std::sync::{Arc, Mutex};

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};

use crate::rng::Rng;

/// One tensor of the model.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Its name in the checkpoint.
    pub name: String,
    /// The variable when it trains.
    pub var: Option<Var>,
    /// The tensor (the variable's own when it trains).
    pub tensor: Tensor,
}

/// The tensors a model took, in the order it took them.
#[derive(Debug, Clone, Default)]
pub struct Registry(Arc<Mutex<Vec<Entry>>>);

impl Registry {
    /// Every entry.
    pub fn entries(&self) -> Vec<Entry> {
        self.0.lock().expect("registry lock").clone()
    }

    /// The entries that train.
    pub fn trainable(&self) -> Vec<(String, Var)> {
        self.entries()
            .into_iter()
            .filter_map(|e| e.var.map(|v| (e.name, v)))
            .collect()
    }

    /// (name, current value) of every tensor, for saving.
    pub fn tensors(&self) -> Vec<(String, Tensor)> {
        self.entries()
            .into_iter()
            .map(|e| (e.name, e.tensor))
            .collect()
    }
}

/// How a tensor is drawn when no file has it: from its name and shape, with a generator
/// seeded for that name (so that the draw does not depend on the order of loading).
pub type Draw = dyn Fn(&str, &Shape, &mut Rng) -> Vec<f32> + Send + Sync;

/// Where tensors come from.
pub enum Source {
    /// A checkpoint's files.
    Files(Box<dyn SimpleBackend>),
    /// Random values.
    Random {
        /// The draw.
        draw: Box<Draw>,
        /// The seed.
        seed: u64,
    },
}

struct Backend {
    source: Source,
    trains: Box<dyn Fn(&str) -> bool + Send + Sync>,
    registry: Registry,
}

/// A seed for `name` under `seed` (FNV-1a of the name).
fn name_seed(name: &str, seed: u64) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325 ^ seed, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl SimpleBackend for Backend {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let t = match &self.source {
            Source::Files(files) => files.get(s.clone(), name, h, dtype, dev)?,
            Source::Random { draw, seed } => {
                let mut rng = Rng::new(name_seed(name, *seed));
                let v = draw(name, &s, &mut rng);
                Tensor::from_vec(v, s.clone(), dev)?.to_dtype(dtype)?
            }
        };
        if t.shape() != &s {
            candle_core::bail!(
                "{name} has shape {:?}, the model needs {:?}",
                t.dims(),
                s.dims()
            );
        }
        let (var, tensor) = if (self.trains)(name) {
            let var = Var::from_tensor(&t)?;
            let tensor = var.as_tensor().clone();
            (Some(var), tensor)
        } else {
            (None, t.detach())
        };
        self.registry.0.lock().expect("registry lock").push(Entry {
            name: name.to_string(),
            var,
            tensor: tensor.clone(),
        });
        Ok(tensor)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        match &self.source {
            Source::Files(files) => files.get_unchecked(name, dtype, dev),
            Source::Random { .. } => candle_core::bail!("{name}: random tensors need a shape"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        match &self.source {
            Source::Files(files) => files.contains_tensor(name),
            Source::Random { .. } => true,
        }
    }
}

/// Tensors named in `names` from `top`, every other from `bottom`: a LoRA run resumes with the
/// base model's unmerged weights of the adapted layers under the rest of its checkpoint.
pub struct Layered {
    /// Where the named tensors come from.
    pub top: Box<dyn SimpleBackend>,
    /// The names taken from `top`.
    pub names: std::collections::HashSet<String>,
    /// Where the others come from.
    pub bottom: Box<dyn SimpleBackend>,
}

impl Layered {
    fn pick(&self, name: &str) -> &dyn SimpleBackend {
        if self.names.contains(name) {
            self.top.as_ref()
        } else {
            self.bottom.as_ref()
        }
    }
}

impl SimpleBackend for Layered {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        self.pick(name).get(s, name, h, dtype, dev)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        self.pick(name).get_unchecked(name, dtype, dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.pick(name).contains_tensor(name)
    }
}

/// A `VarBuilder` over `source` whose tensors train when `trains(name)`, and the registry that
/// will list them once the model is built.
pub fn builder(
    source: Source,
    trains: impl Fn(&str) -> bool + Send + Sync + 'static,
    dtype: DType,
    device: &Device,
) -> (VarBuilder<'static>, Registry) {
    let registry = Registry::default();
    let backend = Backend {
        source,
        trains: Box::new(trains),
        registry: registry.clone(),
    };
    (
        VarBuilder::from_backend(Box::new(backend), dtype, device.clone()),
        registry,
    )
}

/// A standard normal value (Box–Muller).
pub fn normal(rng: &mut Rng) -> f32 {
    let u1 = rng.unit().max(f64::MIN_POSITIVE);
    let u2 = rng.unit();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// Hugging Face's initialisation of Qwen3-VL: norms' weights 1, biases 0, every other tensor
/// normal with the standard deviation `std` (`initializer_range`, 0.02).
pub fn qwen_draw(std: f32) -> Box<Draw> {
    Box::new(move |name, shape, rng| {
        let n = shape.elem_count();
        if name.ends_with(".bias") {
            vec![0.0; n]
        } else if name.ends_with("weight")
            && name.rsplit('.').nth(1).is_some_and(|m| m.contains("norm"))
        {
            vec![1.0; n]
        } else {
            (0..n).map(|_| std * normal(rng)).collect()
        }
    })
}

/// PyTorch's default initialisation of VTMod's layers, and the authors' gate: convolutions and
/// linear layers uniform in ±1/√fan-in (weights and biases), norms 1 and 0, every gate
/// element `gate`.
pub fn vtmod_draw(gate: f32) -> Box<Draw> {
    Box::new(move |name, shape, rng| {
        let n = shape.elem_count();
        let dims = shape.dims();
        let is_norm = name.contains("norm_vp")
            || (name.starts_with("features.") && dims.len() == 1 && {
                // GroupNorm layers sit at features.1, .4 and .7.
                matches!(name.split('.').nth(1), Some("1" | "4" | "7"))
            });
        if name.ends_with("gate") {
            return vec![gate; n];
        }
        if is_norm {
            return vec![if name.ends_with("weight") { 1.0 } else { 0.0 }; n];
        }
        let fan_in = fan_in(name, dims);
        let bound = 1.0 / (fan_in as f64).sqrt();
        (0..n).map(|_| rng.range(-bound, bound) as f32).collect()
    })
}

/// Inputs per output of a layer: a weight's elements over its first dimension; a bias takes
/// its layer's (known from VTMod's fixed shapes).
fn fan_in(name: &str, dims: &[usize]) -> usize {
    if dims.len() > 1 {
        return dims[1..].iter().product();
    }
    match name.split('.').nth(1) {
        Some("0") => 3 * 9,
        Some("3") => 64 * 9,
        Some("6") => 128 * 9,
        Some("9") => 256,
        _ => crate::vlm::vtmod::FEATURE_DIM,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trainable_tensors_are_vars_and_draws_do_not_depend_on_order() {
        let draw = || Source::Random {
            draw: qwen_draw(0.02),
            seed: 3,
        };
        let (vb, reg) = builder(draw(), |n| n.starts_with("a"), DType::F32, &Device::Cpu);
        let a = vb.get((2, 3), "a.weight").unwrap();
        let b = vb.get(4, "b.norm.weight").unwrap();
        assert_eq!(b.to_vec1::<f32>().unwrap(), [1.0; 4]);
        let (vb2, _) = builder(draw(), |_| false, DType::F32, &Device::Cpu);
        let _ = vb2.get(4, "b.norm.weight").unwrap();
        let a2 = vb2.get((2, 3), "a.weight").unwrap();
        assert_eq!(a.to_vec2::<f32>().unwrap(), a2.to_vec2::<f32>().unwrap());
        assert_eq!(reg.trainable().len(), 1);
        assert_eq!(reg.entries().len(), 2);
        let std = a
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
            .sqrt();
        assert!(std > 0.005 && std < 0.05, "{std}");
    }

    #[test]
    fn vtmod_starts_as_the_authors_do() {
        let (vb, _) = builder(
            Source::Random {
                draw: vtmod_draw(0.002),
                seed: 1,
            },
            |_| true,
            DType::F32,
            &Device::Cpu,
        );
        let gate = vb.get(8, "7.gate").unwrap().to_vec1::<f32>().unwrap();
        assert!(gate.iter().all(|&g| g == 0.002));
        let gn = vb
            .get(64, "features.1.weight")
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!(gn.iter().all(|&g| g == 1.0));
        let conv = vb.get((64, 3, 3, 3), "features.0.weight").unwrap();
        let max = conv
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(max <= 1.0 / 27f32.sqrt() && max > 0.1, "{max}");
    }
}

//! Layers written in differentiable ops: candle's fused norms, softmax and rotary kernels have no
//! backward pass, and the same model is trained. Where nothing needs a gradient (inference) the
//! norms, softmax, activations and linear layers switch to fused kernels here, in one place.

use candle_core::backend::BackendStorage;
use candle_core::{
    CpuStorage, CustomOp1, D, DType, Layout, Module, Result, Shape, Storage, Tensor,
};
use candle_nn::VarBuilder;

/// LayerNorm, computed in f32 as PyTorch does for half-precision inputs.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// Loads `weight` and `bias` of width `dim`.
    pub fn load(vb: VarBuilder, dim: usize, eps: f64) -> Result<LayerNorm> {
        Ok(LayerNorm {
            weight: vb.get(dim, "weight")?,
            bias: vb.get(dim, "bias")?,
            eps,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if inference(x, &self.weight) && x.dtype() == DType::F32 {
            return candle_nn::ops::layer_norm(
                &x.contiguous()?,
                &self.weight,
                &self.bias,
                self.eps as f32,
            );
        }
        let dtype = x.dtype();
        let x = x.to_dtype(DType::F32)?;
        let centred = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let y = centred.broadcast_div(&(var + self.eps)?.sqrt()?)?;
        y.broadcast_mul(&self.weight.to_dtype(DType::F32)?)?
            .broadcast_add(&self.bias.to_dtype(DType::F32)?)?
            .to_dtype(dtype)
    }
}

/// Qwen's RMSNorm: normalised in f32, cast back, then scaled.
#[derive(Debug, Clone)]
pub struct RmsNorm {
    weight: Tensor,
    eps: f64,
}

impl RmsNorm {
    /// Loads `weight` of width `dim`.
    pub fn load(vb: VarBuilder, dim: usize, eps: f64) -> Result<RmsNorm> {
        Ok(RmsNorm {
            weight: vb.get(dim, "weight")?,
            eps,
        })
    }
}

impl Module for RmsNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if inference(x, &self.weight) && x.dtype() == DType::F32 {
            return candle_nn::ops::rms_norm(&x.contiguous()?, &self.weight, self.eps as f32);
        }
        let dtype = x.dtype();
        let x = x.to_dtype(DType::F32)?;
        let var = x.sqr()?.mean_keepdim(D::Minus1)?;
        let y = x
            .broadcast_div(&(var + self.eps)?.sqrt()?)?
            .to_dtype(dtype)?;
        y.broadcast_mul(&self.weight)
    }
}

/// Softmax over the last dimension in f32, returned in `x`'s dtype.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    let dtype = x.dtype();
    let x = x.to_dtype(DType::F32)?;
    if x.track_op() {
        candle_nn::ops::softmax(&x, D::Minus1)?.to_dtype(dtype)
    } else {
        candle_nn::ops::softmax_last_dim(&x.contiguous()?)?.to_dtype(dtype)
    }
}

/// GELU in its tanh form (`gelu_pytorch_tanh`). At inference on the CPU half-precision values
/// are computed in f32 and rounded back, as PyTorch does.
pub fn gelu_tanh(x: &Tensor) -> Result<Tensor> {
    if !x.track_op()
        && super::fast_paths::own_kernels(x.device())
        && let Some(y) = super::elementwise::gelu_tanh(&x.to_dtype(DType::F32)?)?
    {
        return y.to_dtype(x.dtype());
    }
    x.gelu()
}

/// `silu(gate) · up`, the gated MLP's product (in f32 at inference on the CPU, as above).
pub fn silu_mul(gate: &Tensor, up: &Tensor) -> Result<Tensor> {
    if !gate.track_op()
        && !up.track_op()
        && super::fast_paths::own_kernels(gate.device())
        && let Some(y) =
            super::elementwise::silu_mul(&gate.to_dtype(DType::F32)?, &up.to_dtype(DType::F32)?)?
    {
        return y.to_dtype(gate.dtype());
    }
    gate.silu()? * up
}

/// Whether nothing here needs a gradient, so that candle's fused kernels (which have no
/// backward pass) may run.
fn inference(x: &Tensor, weight: &Tensor) -> bool {
    !x.track_op() && !weight.track_op()
}

/// `[-x2, x1]` for the halves x1, x2 of the last dimension.
pub fn rotate_half(x: &Tensor) -> Result<Tensor> {
    let half = x.dim(D::Minus1)? / 2;
    let x1 = x.narrow(D::Minus1, 0, half)?;
    let x2 = x.narrow(D::Minus1, half, half)?;
    Tensor::cat(&[&x2.neg()?, &x1], D::Minus1)
}

/// Rotary embedding `x·cos + rotate_half(x)·sin` (cos and sin broadcast against `x`).
pub fn apply_rotary(x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<Tensor> {
    if !x.track_op()
        && super::fast_paths::own_kernels(x.device())
        && let Some(y) = super::elementwise::rotary(x, cos, sin)?
    {
        return Ok(y);
    }
    x.broadcast_mul(cos)?
        .add(&rotate_half(x)?.broadcast_mul(sin)?)
}

/// Scaled dot-product attention of (heads, q, d) queries on (heads, k, d) keys and values, with
/// an optional additive (q, k) mask; the scores are normalised in f32.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
    let scale = 1.0 / (q.dim(D::Minus1)? as f64).sqrt();
    let mut scores = (q.matmul(&k.t()?)? * scale)?;
    if let Some(m) = mask {
        scores = scores.broadcast_add(&m.to_dtype(scores.dtype())?)?;
    }
    softmax(&scores)?.matmul(v)
}

/// A low-rank update of a linear layer (LoRA): `x·Aᵀ·Bᵀ·scale` is added to its output.
#[derive(Debug, Clone)]
pub struct Lora {
    /// (rank, in).
    pub a: Tensor,
    /// (out, rank).
    pub b: Tensor,
    /// alpha / rank.
    pub scale: f64,
}

/// A linear layer, with a LoRA update when one is attached (training only).
#[derive(Debug, Clone)]
pub struct Linear {
    inner: candle_nn::Linear,
    /// The low-rank update, if any.
    pub lora: Option<Lora>,
}

impl Linear {
    /// A layer of `weight` (out, in) and `bias`.
    pub fn new(weight: Tensor, bias: Option<Tensor>) -> Linear {
        Linear {
            inner: candle_nn::Linear::new(weight, bias),
            lora: None,
        }
    }

    /// The weight (out, in).
    pub fn weight(&self) -> &Tensor {
        self.inner.weight()
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let frozen = !self.weight().track_op() && !self.inner.bias().is_some_and(Tensor::track_op);
        let y = if frozen && !x.track_op() {
            // Inference: decoding's few rows stream the weight through a matrix-vector product.
            match super::matvec::matvec(x, self.weight())? {
                Some(y) => {
                    let y = y.to_dtype(x.dtype())?;
                    match self.inner.bias() {
                        Some(b) => y.broadcast_add(b)?,
                        None => y,
                    }
                }
                None => self.inner.forward(x)?,
            }
        } else if frozen && x.track_op() {
            // candle's matmul backward computes a weight-sized gradient for every operand, a
            // frozen weight's included, and keeps it to the end of the pass; this op's backward
            // gives the input's gradient only.
            let out = hand_over(self.inner.forward(&x.detach())?)?;
            x.apply_op1(FrozenWeight {
                weight: self.weight().clone(),
                out,
            })?
        } else {
            self.inner.forward(x)?
        };
        match &self.lora {
            None => Ok(y),
            Some(l) => {
                let low = x.broadcast_matmul(&l.a.t()?)?.broadcast_matmul(&l.b.t()?)?;
                y + (low * l.scale)?
            }
        }
    }
}

/// A frozen linear layer's output computed beforehand, whose backward pass is `grad · weight`.
struct FrozenWeight {
    weight: Tensor,
    out: Tensor,
}

impl CustomOp1 for FrozenWeight {
    fn name(&self) -> &'static str {
        "frozen-linear"
    }

    fn cpu_fwd(&self, _: &CpuStorage, _: &Layout) -> Result<(CpuStorage, Shape)> {
        cpu_storage(&self.out)
    }

    #[cfg(feature = "cuda")]
    fn cuda_fwd(
        &self,
        _: &candle_core::CudaStorage,
        _: &Layout,
    ) -> Result<(candle_core::CudaStorage, Shape)> {
        cuda_storage(&self.out)
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.detach().broadcast_matmul(&self.weight)?))
    }
}

/// `t` laid out contiguously from the start of its own storage, so that a custom op can hand
/// its storage over as its output.
pub fn hand_over(t: Tensor) -> Result<Tensor> {
    if t.is_contiguous() && t.layout().start_offset() == 0 {
        Ok(t)
    } else {
        t.copy()
    }
}

/// A copy of the storage of `t` (see [`hand_over`]) on the CPU.
pub fn cpu_storage(t: &Tensor) -> Result<(CpuStorage, Shape)> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(s) => Ok((s.try_clone(layout)?, layout.shape().clone())),
        _ => candle_core::bail!("a precomputed output is not on the CPU"),
    }
}

/// A copy of the storage of `t` (see [`hand_over`]) on the GPU.
#[cfg(feature = "cuda")]
pub fn cuda_storage(t: &Tensor) -> Result<(candle_core::CudaStorage, Shape)> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cuda(s) => Ok((s.try_clone(layout)?, layout.shape().clone())),
        _ => candle_core::bail!("a precomputed output is not on the GPU"),
    }
}

/// Loads a linear layer, naming the tensor in the error.
pub fn linear(vb: VarBuilder, inp: usize, out: usize, bias: bool) -> Result<Linear> {
    let l = candle_nn::linear_b(inp, out, bias, vb)?;
    Ok(Linear {
        inner: l,
        lora: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The fused kernels that inference switches to give what the differentiable ops give.
    #[test]
    fn inference_kernels_match_the_differentiable_ops() {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 2.0, (5, 48), &dev).unwrap();
        let tracked = Var::from_tensor(&x).unwrap();
        let w = (Tensor::randn(0f32, 0.1, 48, &dev).unwrap() + 1.0).unwrap();
        let b = Tensor::randn(0f32, 0.1, 48, &dev).unwrap();
        let diff = crate::vlm::max_diff;
        let rms = RmsNorm {
            weight: w.clone(),
            eps: 1e-6,
        };
        let (fast, slow) = (
            rms.forward(&x).unwrap(),
            rms.forward(tracked.as_tensor()).unwrap(),
        );
        assert!(diff(&fast, &slow) < 1e-5);
        let ln = LayerNorm {
            weight: w.clone(),
            bias: b.clone(),
            eps: 1e-6,
        };
        let (fast, slow) = (
            ln.forward(&x).unwrap(),
            ln.forward(tracked.as_tensor()).unwrap(),
        );
        assert!(diff(&fast, &slow) < 1e-5);
        let (fast, slow) = (softmax(&x).unwrap(), softmax(tracked.as_tensor()).unwrap());
        assert!(diff(&fast, &slow) < 1e-6);
        let (fast, slow) = (
            gelu_tanh(&x).unwrap(),
            gelu_tanh(tracked.as_tensor()).unwrap(),
        );
        assert!(diff(&fast, &slow) < 1e-5);
        let up = x.sin().unwrap();
        let (fast, slow) = (
            silu_mul(&x, &up).unwrap(),
            silu_mul(tracked.as_tensor(), &up).unwrap(),
        );
        assert!(diff(&fast, &slow) < 1e-5);
        let half = x.to_dtype(DType::BF16).unwrap();
        let (fast, slow) = (gelu_tanh(&half).unwrap(), half.gelu().unwrap());
        assert_eq!(fast.dtype(), DType::BF16);
        // One bf16 step where the f32 values round differently (a step is 1/16 for |y| < 16).
        assert!(diff(&fast, &slow) < 0.07);
        let lin = Linear::new(
            Tensor::randn(0f32, 0.2, (7, 48), &dev).unwrap(),
            Some(b.narrow(0, 0, 7).unwrap()),
        );
        let (fast, slow) = (
            lin.forward(&x).unwrap(),
            lin.forward(tracked.as_tensor()).unwrap(),
        );
        assert!(diff(&fast, &slow) < 1e-5);
    }

    /// A frozen layer passes the input's gradient of the plain product, and no gradient of its
    /// weight is computed.
    #[test]
    fn a_frozen_layer_gives_the_input_gradient_and_none_for_its_weight() {
        let dev = Device::Cpu;
        let values = |n: usize, k: f32| (0..n).map(|i| ((i as f32) * k).sin()).collect::<Vec<_>>();
        let w = Tensor::from_vec(values(12, 0.7), (4, 3), &dev).unwrap();
        let b = Tensor::from_vec(values(4, 1.3), 4, &dev).unwrap();
        let x =
            Var::from_tensor(&Tensor::from_vec(values(6, 0.4), (1, 2, 3), &dev).unwrap()).unwrap();
        let layer = Linear::new(w.clone(), Some(b.clone()));
        let y = layer.forward(x.as_tensor()).unwrap();
        let plain = x
            .as_tensor()
            .broadcast_matmul(&w.t().unwrap())
            .unwrap()
            .broadcast_add(&b)
            .unwrap();
        let diff = crate::vlm::max_diff;
        assert!(diff(&y, &plain) < 1e-6);
        let weights = Tensor::from_vec(values(8, 2.1), (1, 2, 4), &dev).unwrap();
        let ours = (y * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let want = (plain * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let (gx, wx) = (
            ours.get(x.as_tensor()).unwrap(),
            want.get(x.as_tensor()).unwrap(),
        );
        assert!(diff(gx, wx) < 1e-6);
        // candle's own product keeps a gradient for the (transposed) weight and the bias too.
        assert_eq!(want.get_ids().count(), 4);
        assert_eq!(ours.get_ids().count(), 2, "x and the constant factor only");
    }
}

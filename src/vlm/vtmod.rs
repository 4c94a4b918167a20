//! VTMod, VTInstructor's adapter: a small CNN encodes each keyframe's 3-channel trajectory-prompt
//! mask onto the vision tower's patch grid, and a gated modulator adds the result to the tower's
//! hidden states after one block: h' = h + g ⊙ LayerNorm(W·v + b).
//!
//! The released weights were trained with the mask features in raster order added to tokens in
//! merge-window order ([`Order::Reference`]); [`Order::Paper`] gives each token its own patch's
//! feature instead, for models trained that way.

use std::collections::BTreeSet;
use std::path::Path;

use candle_core::{D, DType, Device, Module, Result as CResult, Tensor};
use candle_nn::VarBuilder;

use super::VlmError;
use super::nn::{LayerNorm, Linear, linear};
use super::vision::{Grid, window_order};

/// Channels of the encoder's stages, and of its output.
const STAGES: [usize; 3] = [64, 128, 256];
/// Width of the mask features.
pub const FEATURE_DIM: usize = 384;
const GROUPS: usize = 8;

/// How mask features meet the vision tower's tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Order {
    /// As the authors' code: the j-th raster feature on the j-th token (what the released
    /// weights expect).
    #[default]
    Reference,
    /// Each token gets the feature of its own patch, as the paper describes the method.
    #[value(alias = "aligned")]
    Paper,
}

impl From<crate::preset::Preset> for Order {
    fn from(p: crate::preset::Preset) -> Self {
        match p {
            crate::preset::Preset::Paper => Order::Paper,
            crate::preset::Preset::Reference => Order::Reference,
        }
    }
}

/// GroupNorm in differentiable ops.
struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    groups: usize,
}

impl GroupNorm {
    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let dtype = x.dtype();
        let g = x
            .to_dtype(DType::F32)?
            .reshape((b, self.groups, (c / self.groups) * h * w))?;
        let centred = g.broadcast_sub(&g.mean_keepdim(D::Minus1)?)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let y = centred
            .broadcast_div(&(var + 1e-5)?.sqrt()?)?
            .reshape((b, c, h, w))?;
        let scale = self.weight.to_dtype(DType::F32)?.reshape((1, c, 1, 1))?;
        let shift = self.bias.to_dtype(DType::F32)?.reshape((1, c, 1, 1))?;
        y.broadcast_mul(&scale)?
            .broadcast_add(&shift)?
            .to_dtype(dtype)
    }
}

/// Rows averaging the bins of adaptive average pooling from `from` to `to` cells: bin k spans
/// [⌊k·from/to⌋, ⌈(k+1)·from/to⌉).
fn pooling(from: usize, to: usize, device: &Device) -> CResult<Tensor> {
    let mut m = vec![0f32; to * from];
    for k in 0..to {
        let lo = k * from / to;
        let hi = ((k + 1) * from).div_ceil(to);
        for j in lo..hi {
            m[k * from + j] = 1.0 / (hi - lo) as f32;
        }
    }
    Tensor::from_vec(m, (to, from), device)
}

/// A convolution (PyTorch's Conv2d) as one matrix product over gathered patches. candle's own
/// conv2d computes its input gradient with a direct transposed convolution that is slow on the
/// CPU (most of a small model's training step) and drops the last row or column when the stride
/// does not divide the padded size. Here the patches are gathered with one `index_select` over
/// channels-last pixels, whose backward is one scatter-add, and both passes stay on gemm.
struct Conv {
    weight: Tensor,
    bias: Tensor,
    stride: usize,
    padding: usize,
}

impl Conv {
    fn load(
        vb: VarBuilder,
        inp: usize,
        out: usize,
        k: usize,
        stride: usize,
        padding: usize,
    ) -> CResult<Conv> {
        Ok(Conv {
            weight: vb.get((out, inp, k, k), "weight")?,
            bias: vb.get(out, "bias")?,
            stride,
            padding,
        })
    }

    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let (o, _, k, _) = self.weight.dims4()?;
        let (s, p) = (self.stride, self.padding);
        let (hp, wp) = (h + 2 * p, w + 2 * p);
        let (oh, ow) = ((hp - k) / s + 1, (wp - k) / s + 1);
        // Pixels as rows of channels: (b·hp·wp, c).
        let pixels = x
            .pad_with_zeros(2, p, p)?
            .pad_with_zeros(3, p, p)?
            .permute((0, 2, 3, 1))?
            .reshape((b * hp * wp, c))?;
        // For every output position, the k·k pixels it reads, tap by tap.
        let mut idx = Vec::with_capacity(b * oh * ow * k * k);
        for bi in 0..b {
            for oy in 0..oh {
                for ox in 0..ow {
                    for dy in 0..k {
                        let row = bi * hp * wp + (oy * s + dy) * wp + ox * s;
                        idx.extend((0..k).map(|dx| (row + dx) as u32));
                    }
                }
            }
        }
        let n = idx.len();
        let cols = pixels
            .index_select(&Tensor::from_vec(idx, n, x.device())?, 0)?
            .reshape((b * oh * ow, k * k * c))?;
        // The weight's columns in the same (dy, dx, channel) order.
        let weight = self.weight.permute((0, 2, 3, 1))?.reshape((o, k * k * c))?;
        cols.matmul(&weight.t()?)?
            .broadcast_add(&self.bias)?
            .reshape((b, oh, ow, o))?
            .permute((0, 3, 1, 2))?
            .contiguous()
    }
}

/// The VTP encoder (`vp_encoder.pt`, keys `features.*`).
pub struct VpEncoder {
    convs: Vec<Conv>,
    norms: Vec<GroupNorm>,
    head: Conv,
}

impl VpEncoder {
    /// Loads the encoder from `vb` (the state dict's root).
    pub fn load(vb: VarBuilder) -> CResult<VpEncoder> {
        let vb = vb.pp("features");
        let (mut convs, mut norms, mut c) = (Vec::new(), Vec::new(), 3);
        for (i, &d) in STAGES.iter().enumerate() {
            convs.push(Conv::load(vb.pp(3 * i), c, d, 3, 2, 1)?);
            let n = vb.pp(3 * i + 1);
            norms.push(GroupNorm {
                weight: n.get(d, "weight")?,
                bias: n.get(d, "bias")?,
                groups: GROUPS.min(d),
            });
            c = d;
        }
        let head = Conv::load(vb.pp(9), c, FEATURE_DIM, 1, 1, 0)?;
        Ok(VpEncoder { convs, norms, head })
    }

    /// Features of one image's mask (3, H, W), values in [0, 1], pooled to its patch grid and
    /// flattened row by row: (frames·rows·columns, 384).
    pub fn forward(&self, mask: &Tensor, grid: Grid) -> CResult<Tensor> {
        let map = self.maps(&mask.unsqueeze(0)?)?.squeeze(0)?;
        pool(&map, grid)
    }

    /// The CNN's feature maps of masks of one size, (n, 3, H, W) → (n, 384, H/8, W/8): the
    /// masks of a record go through together, which is much faster than one by one.
    pub fn maps(&self, masks: &Tensor) -> CResult<Tensor> {
        let mut x = masks.to_dtype(self.head.weight.dtype())?;
        for (conv, norm) in self.convs.iter().zip(&self.norms) {
            x = norm.forward(&conv.forward(&x)?)?.gelu_erf()?;
        }
        self.head.forward(&x)
    }
}

/// A feature map (384, h', w') pooled to an image's grid and flattened row by row:
/// (frames·rows·columns, 384).
fn pool(map: &Tensor, grid: Grid) -> CResult<Tensor> {
    let [t, h, w] = grid;
    let (_, fh, fw) = map.dims3()?;
    let (device, dtype) = (map.device(), map.dtype());
    let ph = pooling(fh, h, device)?.to_dtype(dtype)?;
    let pw = pooling(fw, w, device)?.to_dtype(dtype)?;
    let pooled = ph.broadcast_matmul(map)?.broadcast_matmul(&pw.t()?)?;
    let rows = pooled.flatten_from(1)?.t()?.contiguous()?;
    Tensor::cat(&vec![&rows; t], 0)
}

/// One gated modulator (`vp_adapters.pt`, keys `N.vp_proj.*`, `N.norm_vp.*`, `N.gate`).
pub struct Adapter {
    proj: Linear,
    norm: LayerNorm,
    gate: Tensor,
}

impl Adapter {
    /// Loads the adapter of a tower of width `hidden` from `vb` (at its block number).
    pub fn load(vb: VarBuilder, hidden: usize) -> CResult<Adapter> {
        Ok(Adapter {
            proj: linear(vb.pp("vp_proj"), FEATURE_DIM, hidden, true)?,
            norm: LayerNorm::load(vb.pp("norm_vp"), hidden, 1e-5)?,
            gate: vb.get(hidden, "gate")?,
        })
    }

    /// `h + gate ⊙ LayerNorm(W·v + b)` for hidden states `h` and features `v` of equal length.
    pub fn forward(&self, h: &Tensor, v: &Tensor) -> CResult<Tensor> {
        let m = self
            .norm
            .forward(&self.proj.forward(&v.to_dtype(h.dtype())?)?)?;
        h + m.broadcast_mul(&self.gate.to_dtype(h.dtype())?)?
    }
}

/// The whole adapter: the encoder and a modulator after each of some blocks.
pub struct VtMod {
    /// The encoder.
    pub encoder: VpEncoder,
    /// (block, modulator), by block.
    pub adapters: Vec<(usize, Adapter)>,
    /// How features meet tokens.
    pub order: Order,
}

/// Names in a `.pt` state dict.
fn pt_names(path: &Path) -> Result<BTreeSet<String>, VlmError> {
    let infos = candle_core::pickle::read_pth_tensor_info(path, false, None).map_err(|e| {
        VlmError::Weights {
            dir: path.into(),
            message: format!("cannot read the PyTorch file ({e})"),
        }
    })?;
    Ok(infos.into_iter().map(|i| i.name).collect())
}

impl VtMod {
    /// VTMod's files in a checkpoint folder: the encoder's and the modulators' state dicts.
    pub const FILES: [&'static str; 2] = ["vp_encoder.pt", "vp_adapters.pt"];

    /// Whether the checkpoint folder `dir` holds VTMod: both of [`VtMod::FILES`], or neither;
    /// one without the other is an error naming the missing one (the speaker, the server and
    /// both trainers probe folders this one way).
    pub fn in_folder(dir: &Path) -> Result<bool, VlmError> {
        let [encoder, adapters] = Self::FILES.map(|f| dir.join(f).is_file());
        match (encoder, adapters) {
            (true, true) => Ok(true),
            (false, false) => Ok(false),
            _ => {
                let (has, lacks) = if encoder { (0, 1) } else { (1, 0) };
                Err(VlmError::Weights {
                    dir: dir.into(),
                    message: format!(
                        "has {} but not {}: VTMod needs both",
                        Self::FILES[has],
                        Self::FILES[lacks]
                    ),
                })
            }
        }
    }

    /// Loads `vp_encoder.pt` and `vp_adapters.pt` from `dir` for a tower of width `hidden` and
    /// `depth` blocks. Keys must match exactly, as the authors load them.
    pub fn load(
        dir: &Path,
        hidden: usize,
        depth: usize,
        dtype: DType,
        device: &Device,
    ) -> Result<VtMod, VlmError> {
        let [enc_path, ad_path] = Self::FILES.map(|f| dir.join(f));
        let weights = |path: &Path, message: String| VlmError::Weights {
            dir: path.into(),
            message,
        };
        let mut expected: BTreeSet<String> = BTreeSet::new();
        for i in [0, 3, 6] {
            for p in ["weight", "bias"] {
                expected.insert(format!("features.{i}.{p}"));
                expected.insert(format!("features.{}.{p}", i + 1));
            }
        }
        expected.insert("features.9.weight".into());
        expected.insert("features.9.bias".into());
        let found = pt_names(&enc_path)?;
        if let Some(extra) = found.difference(&expected).next() {
            return Err(weights(&enc_path, format!("unexpected tensor {extra}")));
        }
        let vb = VarBuilder::from_pth(&enc_path, dtype, device)
            .map_err(|e| weights(&enc_path, super::plain(&e)))?;
        let encoder = VpEncoder::load(vb).map_err(|e| weights(&enc_path, super::plain(&e)))?;

        let names = pt_names(&ad_path)?;
        let mut blocks = BTreeSet::new();
        for name in &names {
            let block = name
                .split('.')
                .next()
                .and_then(|b| b.parse::<usize>().ok())
                .filter(|&b| b < depth)
                .ok_or_else(|| weights(&ad_path, format!("unexpected tensor {name}")))?;
            blocks.insert(block);
        }
        if blocks.is_empty() {
            return Err(weights(&ad_path, "holds no adapter".into()));
        }
        for &b in &blocks {
            for n in [
                "vp_proj.weight",
                "vp_proj.bias",
                "norm_vp.weight",
                "norm_vp.bias",
                "gate",
            ] {
                expected.insert(format!("{b}.{n}"));
            }
        }
        if let Some(extra) = names.iter().find(|n| !expected.contains(*n)) {
            return Err(weights(&ad_path, format!("unexpected tensor {extra}")));
        }
        let vb = VarBuilder::from_pth(&ad_path, dtype, device)
            .map_err(|e| weights(&ad_path, super::plain(&e)))?;
        let adapters = blocks
            .into_iter()
            .map(|b| Adapter::load(vb.pp(b), hidden).map(|a| (b, a)))
            .collect::<CResult<Vec<_>>>()
            .map_err(|e| weights(&ad_path, super::plain(&e)))?;
        Ok(VtMod {
            encoder,
            adapters,
            order: Order::Reference,
        })
    }

    /// Builds VTMod from tensors named as in its `.pt` files: the encoder's from `encoder`,
    /// a modulator after each of `blocks` from `adapters`.
    pub fn build(
        encoder: VarBuilder,
        adapters: VarBuilder,
        blocks: &[usize],
        hidden: usize,
        order: Order,
    ) -> CResult<VtMod> {
        Ok(VtMod {
            encoder: VpEncoder::load(encoder)?,
            adapters: blocks
                .iter()
                .map(|&b| Adapter::load(adapters.pp(b), hidden).map(|a| (b, a)))
                .collect::<CResult<_>>()?,
            order,
        })
    }

    /// The features of every image's mask, concatenated in the images' order and arranged for
    /// the tower's tokens by `self.order`: (patches, 384).
    pub fn features(
        &self,
        masks: &[Tensor],
        grids: &[Grid],
        merge: usize,
    ) -> Result<Tensor, VlmError> {
        if masks.len() != grids.len() {
            return Err(VlmError::Input(format!(
                "{} masks for {} images",
                masks.len(),
                grids.len()
            )));
        }
        for (i, mask) in masks.iter().enumerate() {
            let dims = mask.dims();
            if dims.len() != 3 || dims[0] != 3 {
                return Err(VlmError::Input(format!(
                    "mask {i} has shape {dims:?}, not (3, height, width)"
                )));
            }
            if dims[1] < 8 || dims[2] < 8 {
                return Err(VlmError::Input(format!(
                    "mask {i} of {dims:?} is smaller than 8x8"
                )));
            }
        }
        // Runs of masks of one size go through the CNN together.
        let mut maps = Vec::with_capacity(masks.len());
        let mut start = 0;
        while start < masks.len() {
            let end = (start..masks.len())
                .find(|&j| masks[j].dims() != masks[start].dims())
                .unwrap_or(masks.len());
            let batch = self.encoder.maps(&Tensor::stack(&masks[start..end], 0)?)?;
            for k in 0..end - start {
                maps.push(batch.get(k)?);
            }
            start = end;
        }
        let mut parts = Vec::with_capacity(masks.len());
        for (map, &grid) in maps.iter().zip(grids) {
            let f = pool(map, grid)?;
            let f = match self.order {
                Order::Reference => f,
                Order::Paper => {
                    let [t, h, w] = grid;
                    let frame: Vec<u32> = window_order(h, w, merge)
                        .into_iter()
                        .map(|(r, c)| (r * w + c) as u32)
                        .collect();
                    let idx: Vec<u32> = (0..t as u32)
                        .flat_map(|k| frame.iter().map(move |&j| j + k * (h * w) as u32))
                        .collect();
                    let n = idx.len();
                    f.index_select(&Tensor::from_vec(idx, n, f.device())?, 0)?
                }
            };
            parts.push(f);
        }
        Ok(Tensor::cat(&parts, 0)?)
    }

    /// The hook for [`super::vision::VisionModel::forward`] that adds `features` after the
    /// adapted blocks.
    pub fn hook<'a>(
        &'a self,
        features: &'a Tensor,
    ) -> impl FnMut(usize, Tensor) -> CResult<Tensor> + 'a {
        move |block, h| self.modulate(block, h, features)
    }

    /// The hidden states `h` after `block` with `features` added, if a modulator sits there.
    pub fn modulate(&self, block: usize, h: Tensor, features: &Tensor) -> CResult<Tensor> {
        match self.adapters.iter().find(|(b, _)| *b == block) {
            Some((_, a)) => a.forward(&h, features),
            None => Ok(h),
        }
    }

    /// Whether a modulator sits after `block`.
    pub fn modulates(&self, block: usize) -> bool {
        self.adapters.iter().any(|(b, _)| *b == block)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gathered convolution against candle's own conv2d forward, for strides that do and
    /// do not divide the padded size and for a 1×1 head.
    #[test]
    fn conv_matches_candle_conv2d() {
        let dev = Device::Cpu;
        for (b, c, h, w, o, k, s, p) in [
            (2, 3, 9, 14, 5, 3, 2, 1),
            (1, 4, 8, 8, 6, 3, 2, 1),
            (3, 2, 7, 5, 4, 3, 1, 1),
            (2, 6, 5, 3, 7, 1, 1, 0),
        ] {
            let x = Tensor::randn(0f32, 1., (b, c, h, w), &dev).unwrap();
            let conv = Conv {
                weight: Tensor::randn(0f32, 1., (o, c, k, k), &dev).unwrap(),
                bias: Tensor::randn(0f32, 1., o, &dev).unwrap(),
                stride: s,
                padding: p,
            };
            let want = x
                .conv2d(&conv.weight, p, s, 1, 1)
                .unwrap()
                .broadcast_add(&conv.bias.reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            let got = conv.forward(&x).unwrap();
            assert_eq!(got.dims(), want.dims());
            let diff = crate::vlm::max_diff(&got, &want);
            assert!(diff < 1e-4, "{:?}: {diff}", (b, c, h, w, k, s, p));
        }
    }
}

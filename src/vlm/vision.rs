//! Qwen3-VL's vision tower: patch embedding, interpolated learned positions, 2-D rotary
//! attention within each image, the patch merger and the DeepStack mergers.
//!
//! Patches arrive in the processor's merge-window order (for each 2×2 window of patches, its four
//! patches in raster order), and every per-patch quantity here — position embedding, rotary
//! angles — is laid out the same way, so that the merger can join each window's four rows.

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::chunked::{self, Mode};
use super::config::VisionConfig;
use super::nn::{self, LayerNorm, Linear, apply_rotary, linear};

/// One image's patch grid: frames (temporal patches), rows and columns of patches.
pub type Grid = [usize; 3];

/// The row and column of each patch of a `rows`×`cols` grid, in merge-window order.
pub fn window_order(rows: usize, cols: usize, merge: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(rows * cols);
    for br in 0..rows / merge {
        for bc in 0..cols / merge {
            for ir in 0..merge {
                for ic in 0..merge {
                    out.push((br * merge + ir, bc * merge + ic));
                }
            }
        }
    }
    out
}

struct Mlp {
    fc1: Linear,
    fc2: Linear,
    exact: bool,
}

impl Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.fc1.forward(x)?;
        let h = if self.exact {
            h.gelu_erf()?
        } else {
            nn::gelu_tanh(&h)?
        };
        self.fc2.forward(&h)
    }
}

struct Block {
    norm1: LayerNorm,
    norm2: LayerNorm,
    qkv: Linear,
    proj: Linear,
    mlp: Mlp,
    heads: usize,
}

impl Block {
    fn load(vb: VarBuilder, c: &VisionConfig) -> Result<Block> {
        let h = c.hidden_size;
        Ok(Block {
            norm1: LayerNorm::load(vb.pp("norm1"), h, 1e-6)?,
            norm2: LayerNorm::load(vb.pp("norm2"), h, 1e-6)?,
            qkv: linear(vb.pp("attn.qkv"), h, 3 * h, true)?,
            proj: linear(vb.pp("attn.proj"), h, h, true)?,
            mlp: Mlp {
                fc1: linear(vb.pp("mlp.linear_fc1"), h, c.intermediate_size, true)?,
                fc2: linear(vb.pp("mlp.linear_fc2"), c.intermediate_size, h, true)?,
                exact: c.hidden_act == "gelu",
            },
            heads: c.num_heads,
        })
    }

    /// `x` is (tokens, hidden); attention runs within each image of `ctx`.
    fn forward(&self, x: &Tensor, ctx: &Context) -> Result<Tensor> {
        let (cos, sin) = (&ctx.cos, &ctx.sin);
        let (n, hidden) = x.dims2()?;
        let hd = hidden / self.heads;
        let qkv = self
            .qkv
            .forward(&self.norm1.forward(x)?)?
            .reshape((n, 3, self.heads, hd))?;
        let dtype = x.dtype();
        // Rotary in f32, as the reference does; cos/sin are (tokens, 1, head_dim).
        let rot = |t: Tensor| -> Result<Tensor> {
            apply_rotary(&t.to_dtype(DType::F32)?, cos, sin)?.to_dtype(dtype)
        };
        let q = rot(qkv.narrow(1, 0, 1)?.squeeze(1)?)?;
        let k = rot(qkv.narrow(1, 1, 1)?.squeeze(1)?)?;
        let v = qkv.narrow(1, 2, 1)?.squeeze(1)?;
        let mut outs = Vec::with_capacity(ctx.segments.len());
        for &(start, len) in &ctx.segments {
            let part = |t: &Tensor| t.narrow(0, start, len)?.transpose(0, 1)?.contiguous();
            let o = chunked::attend(&part(&q)?, &part(&k)?, &part(&v)?, None, ctx.mode)?;
            outs.push(o.transpose(0, 1)?.reshape((len, hidden))?);
        }
        let attn = self.proj.forward(&Tensor::cat(&outs, 0)?)?;
        let x = (x + attn)?;
        let m = self.mlp.forward(&self.norm2.forward(&x)?)?;
        x + m
    }
}

/// Joins each merge window's patches into one token of the text decoder's width.
struct Merger {
    norm: LayerNorm,
    mlp: Mlp,
    /// DeepStack mergers normalise after joining the window; the final one before.
    post_shuffle: bool,
    window: usize,
}

impl Merger {
    fn load(vb: VarBuilder, c: &VisionConfig, post_shuffle: bool) -> Result<Merger> {
        let window = c.hidden_size * c.spatial_merge_size * c.spatial_merge_size;
        let norm_dim = if post_shuffle { window } else { c.hidden_size };
        Ok(Merger {
            norm: LayerNorm::load(vb.pp("norm"), norm_dim, 1e-6)?,
            mlp: Mlp {
                fc1: linear(vb.pp("linear_fc1"), window, window, true)?,
                fc2: linear(vb.pp("linear_fc2"), window, c.out_hidden_size, true)?,
                exact: true,
            },
            post_shuffle,
            window,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = if self.post_shuffle {
            self.norm.forward(&x.reshape(((), self.window))?)?
        } else {
            self.norm.forward(x)?.reshape(((), self.window))?
        };
        self.mlp.forward(&x)
    }
}

/// What the tower gives the text decoder.
#[derive(Debug, Clone)]
pub struct VisionOutput {
    /// The patch embedding plus positions, before the blocks: (patches, hidden).
    pub embedded: Tensor,
    /// The image tokens: (patches / merge², text hidden).
    pub merged: Tensor,
    /// One per DeepStack tap, the same shape as `merged`.
    pub deepstack: Vec<Tensor>,
}

/// The vision tower (`model.visual`).
pub struct VisionModel {
    patch_weight: Tensor,
    patch_bias: Tensor,
    pos_embed: Tensor,
    blocks: Vec<Block>,
    merger: Merger,
    deepstack: Vec<Merger>,
    config: VisionConfig,
    mode: Mode,
}

/// What every block of one call shares: the rotary angles and where each image's patches are.
pub struct Context {
    cos: Tensor,
    sin: Tensor,
    /// (first patch, patches) of each image.
    segments: Vec<(usize, usize)>,
    mode: Mode,
}

impl VisionModel {
    /// Loads the tower from `vb` (at `model.visual`).
    pub fn load(vb: VarBuilder, config: &VisionConfig) -> Result<VisionModel> {
        let c = config;
        let w = vb.get(
            (
                c.hidden_size,
                c.in_channels,
                c.temporal_patch_size,
                c.patch_size,
                c.patch_size,
            ),
            "patch_embed.proj.weight",
        )?;
        Ok(VisionModel {
            // The Conv3d's kernel equals its stride: a matrix product over each patch's values.
            patch_weight: w.reshape((c.hidden_size, c.patch_values()))?,
            patch_bias: vb.get(c.hidden_size, "patch_embed.proj.bias")?,
            pos_embed: vb.get(
                (c.num_position_embeddings, c.hidden_size),
                "pos_embed.weight",
            )?,
            blocks: (0..c.depth)
                .map(|i| Block::load(vb.pp(format!("blocks.{i}")), c))
                .collect::<Result<_>>()?,
            merger: Merger::load(vb.pp("merger"), c, false)?,
            deepstack: (0..c.deepstack_visual_indexes.len())
                .map(|i| Merger::load(vb.pp(format!("deepstack_merger_list.{i}")), c, true))
                .collect::<Result<_>>()?,
            config: c.clone(),
            mode: Mode::Generate,
        })
    }

    /// Sets how attention runs.
    pub fn set_mode(&mut self, mode: Mode) {
        self.mode = mode;
    }

    /// The configuration.
    pub fn config(&self) -> &VisionConfig {
        &self.config
    }

    /// The learned position table resampled bilinearly (corners aligned) to each grid, in
    /// merge-window order: (patches, hidden).
    fn positions(&self, grids: &[Grid], device: &Device) -> Result<Tensor> {
        let side = self.config.position_grid_side();
        let merge = self.config.spatial_merge_size;
        let taps = |i: usize, n: usize| -> [(u32, f32); 2] {
            let src = if n > 1 {
                i as f64 * (side - 1) as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let lo = src.floor();
            let frac = (src - lo) as f32;
            let lo = lo as usize;
            [
                (lo.min(side - 1) as u32, 1.0 - frac),
                ((lo + 1).min(side - 1) as u32, frac),
            ]
        };
        let mut index: [Vec<u32>; 4] = Default::default();
        let mut weight: [Vec<f32>; 4] = Default::default();
        for &[t, h, w] in grids {
            for _ in 0..t {
                for (r, c) in window_order(h, w, merge) {
                    let (rt, ct) = (taps(r, h), taps(c, w));
                    for (k, ((ri, rw), (ci, cw))) in [
                        (rt[0], ct[0]),
                        (rt[0], ct[1]),
                        (rt[1], ct[0]),
                        (rt[1], ct[1]),
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        index[k].push(ri * side as u32 + ci);
                        weight[k].push(rw * cw);
                    }
                }
            }
        }
        let mut sum: Option<Tensor> = None;
        for k in 0..4 {
            let n = index[k].len();
            let idx = Tensor::from_vec(std::mem::take(&mut index[k]), n, device)?;
            let wts = Tensor::from_vec(std::mem::take(&mut weight[k]), (n, 1), device)?
                .to_dtype(self.pos_embed.dtype())?;
            let term = self.pos_embed.index_select(&idx, 0)?.broadcast_mul(&wts)?;
            sum = Some(match sum {
                Some(s) => (s + term)?,
                None => term,
            });
        }
        sum.ok_or_else(|| candle_core::Error::Msg("no patches".into()))
    }

    /// cos and sin of the 2-D rotary angles: (patches, 1, head_dim), f32.
    fn rotary(&self, grids: &[Grid], device: &Device) -> Result<(Tensor, Tensor)> {
        let hd = self.config.head_dim();
        let quarter = hd / 4;
        let theta = self.config.rope_theta();
        let inv: Vec<f64> = (0..quarter)
            .map(|i| 1.0 / theta.powf((2 * i) as f64 / (hd / 2) as f64))
            .collect();
        let (mut cos, mut sin) = (Vec::new(), Vec::new());
        for &[t, h, w] in grids {
            for _ in 0..t {
                for (r, c) in window_order(h, w, self.config.spatial_merge_size) {
                    let angles: Vec<f64> = inv
                        .iter()
                        .map(|f| r as f64 * f)
                        .chain(inv.iter().map(|f| c as f64 * f))
                        .collect();
                    for _ in 0..2 {
                        cos.extend(angles.iter().map(|a| a.cos() as f32));
                        sin.extend(angles.iter().map(|a| a.sin() as f32));
                    }
                }
            }
        }
        let n = cos.len() / hd;
        Ok((
            Tensor::from_vec(cos, (n, 1, hd), device)?,
            Tensor::from_vec(sin, (n, 1, hd), device)?,
        ))
    }

    /// The patch embedding plus positions of `pixel_values` (patches, channels·frames·patch²)
    /// of the images with `grids`, and what the blocks need to run on it.
    pub fn embed(&self, pixel_values: &Tensor, grids: &[Grid]) -> Result<(Tensor, Context)> {
        let device = pixel_values.device();
        let x = pixel_values
            .to_dtype(self.patch_weight.dtype())?
            .matmul(&self.patch_weight.t()?)?
            .broadcast_add(&self.patch_bias)?;
        let embedded = (x + self.positions(grids, device)?)?;
        let (cos, sin) = self.rotary(grids, device)?;
        let mut segments = Vec::new();
        let mut start = 0;
        for &[t, h, w] in grids {
            for _ in 0..t {
                segments.push((start, h * w));
                start += h * w;
            }
        }
        let ctx = Context {
            cos,
            sin,
            segments,
            mode: self.mode,
        };
        Ok((embedded, ctx))
    }

    /// Blocks in the tower.
    pub fn depth(&self) -> usize {
        self.blocks.len()
    }

    /// Block `i` on `x`.
    pub fn block(&self, i: usize, x: &Tensor, ctx: &Context) -> Result<Tensor> {
        self.blocks[i].forward(x, ctx)
    }

    /// The DeepStack tap after block `i`, if there is one: which tap, and its features of `x`.
    pub fn tap(&self, i: usize, x: &Tensor) -> Result<Option<(usize, Tensor)>> {
        let idx = &self.config.deepstack_visual_indexes;
        match idx.iter().position(|&j| j == i) {
            Some(k) => Ok(Some((k, self.deepstack[k].forward(x)?))),
            None => Ok(None),
        }
    }

    /// The image tokens of the last block's output.
    pub fn merge(&self, x: &Tensor) -> Result<Tensor> {
        self.merger.forward(x)
    }

    /// Runs the tower on `pixel_values` (patches, channels·frames·patch²) of the images with
    /// `grids`. `after_block(i, hidden)` may change the hidden states after block `i` (0-based),
    /// before any DeepStack tap there; VTMod hooks in this way.
    pub fn forward(
        &self,
        pixel_values: &Tensor,
        grids: &[Grid],
        after_block: &mut dyn FnMut(usize, Tensor) -> Result<Tensor>,
    ) -> Result<VisionOutput> {
        let (embedded, ctx) = self.embed(pixel_values, grids)?;
        let mut x = embedded.clone();
        let mut deepstack = Vec::with_capacity(self.deepstack.len());
        for i in 0..self.depth() {
            x = after_block(i, self.block(i, &x, &ctx)?)?;
            if let Some((_, tap)) = self.tap(i, &x)? {
                deepstack.push(tap);
            }
        }
        let merged = self.merge(&x)?;
        Ok(VisionOutput {
            embedded,
            merged,
            deepstack,
        })
    }
}

/// Total patches of `grids`.
pub fn patch_count(grids: &[Grid]) -> usize {
    grids.iter().map(|g| g[0] * g[1] * g[2]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_windows_list_their_patches_row_by_row() {
        let order = window_order(4, 6, 2);
        assert_eq!(
            &order[..8],
            &[
                (0, 0),
                (0, 1),
                (1, 0),
                (1, 1),
                (0, 2),
                (0, 3),
                (1, 2),
                (1, 3)
            ]
        );
        assert_eq!(order[12], (2, 0));
        assert_eq!(order.len(), 24);
    }
}

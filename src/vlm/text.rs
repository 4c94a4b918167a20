//! The Qwen3 text decoder of Qwen3-VL: grouped-query attention with per-head q/k RMSNorm,
//! interleaved multimodal RoPE, a SwiGLU MLP, DeepStack additions after the first layers, and a
//! KV cache for generation.

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{Embedding, VarBuilder};

use super::chunked::{self, Mode};
use super::config::TextConfig;
use super::nn::{self, Linear, RmsNorm, apply_rotary, attention, linear};

/// Positions of tokens on the three rotary axes (time, height, width).
pub type Position = [i64; 3];

/// cos and sin of the interleaved multimodal rotary angles, (tokens, head_dim), in f32.
///
/// Frequency `i` of `head_dim / 2` follows the height id when `i % 3 == 1` and
/// `i < 3 · section[1]`, the width id when `i % 3 == 2` and `i < 3 · section[2]`, else the time id.
pub fn mrope(
    positions: &[Position],
    head_dim: usize,
    theta: f64,
    section: &[usize],
    device: &Device,
) -> Result<(Tensor, Tensor)> {
    let half = head_dim / 2;
    let axis: Vec<usize> = (0..half)
        .map(|i| match i % 3 {
            1 if i < 3 * section[1] => 1,
            2 if i < 3 * section[2] => 2,
            _ => 0,
        })
        .collect();
    let inv: Vec<f64> = (0..half)
        .map(|i| 1.0 / theta.powf((2 * i) as f64 / head_dim as f64))
        .collect();
    let (mut cos, mut sin) = (Vec::new(), Vec::new());
    for p in positions {
        let angles: Vec<f64> = (0..half).map(|i| p[axis[i]] as f64 * inv[i]).collect();
        for _ in 0..2 {
            cos.extend(angles.iter().map(|a| a.cos() as f32));
            sin.extend(angles.iter().map(|a| a.sin() as f32));
        }
    }
    let n = positions.len();
    Ok((
        Tensor::from_vec(cos, (n, head_dim), device)?,
        Tensor::from_vec(sin, (n, head_dim), device)?,
    ))
}

/// One layer's keys and values of one sequence, (kv_heads, capacity, head_dim) each, filled to
/// `len`: a step writes its token in place, and the buffers double when full, instead of every
/// step copying the whole cache into a new one.
#[derive(Debug)]
pub struct Kv {
    k: Tensor,
    v: Tensor,
    len: usize,
}

impl Kv {
    /// A cache holding `k` and `v` (kv_heads, tokens, head_dim).
    fn new(k: Tensor, v: Tensor) -> Kv {
        let len = k.dims().get(1).copied().unwrap_or(0);
        Kv { k, v, len }
    }

    /// Makes room for `total` tokens in all.
    fn reserve(&mut self, total: usize) -> Result<()> {
        if total <= self.k.dim(1)? {
            return Ok(());
        }
        let (kvh, _, d) = self.k.dims3()?;
        let bigger = |old: &Tensor| -> Result<Tensor> {
            let t = Tensor::zeros((kvh, total, d), old.dtype(), old.device())?;
            t.slice_set(&old.narrow(1, 0, self.len)?.contiguous()?, 1, 0)?;
            Ok(t)
        };
        self.k = bigger(&self.k)?;
        self.v = bigger(&self.v)?;
        Ok(())
    }

    /// Appends `k` and `v` (kv_heads, tokens, head_dim), doubling the buffers when they are full
    /// (generation reserves its room beforehand, see [`Cache::reserve`]).
    fn push(&mut self, k: &Tensor, v: &Tensor) -> Result<()> {
        let n = k.dim(1)?;
        let capacity = self.k.dim(1)?;
        if self.len + n > capacity {
            self.reserve((2 * capacity).max(self.len + n).max(16))?;
        }
        self.k.slice_set(&k.contiguous()?, 1, self.len)?;
        self.v.slice_set(&v.contiguous()?, 1, self.len)?;
        self.len += n;
        Ok(())
    }

    /// The keys and values so far (views into the buffers).
    fn filled(&self) -> Result<(Tensor, Tensor)> {
        Ok((
            self.k.narrow(1, 0, self.len)?,
            self.v.narrow(1, 0, self.len)?,
        ))
    }
}

struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    o_proj: Linear,
    q_norm: RmsNorm,
    k_norm: RmsNorm,
    heads: usize,
    kv_heads: usize,
    head_dim: usize,
    cache: Option<Kv>,
    mode: Mode,
}

impl Attention {
    fn load(vb: VarBuilder, c: &TextConfig) -> Result<Attention> {
        let (h, hd) = (c.hidden_size, c.head_dim());
        let (heads, kv) = (c.num_attention_heads, c.num_kv_heads());
        Ok(Attention {
            q_proj: linear(vb.pp("q_proj"), h, heads * hd, c.attention_bias)?,
            k_proj: linear(vb.pp("k_proj"), h, kv * hd, c.attention_bias)?,
            v_proj: linear(vb.pp("v_proj"), h, kv * hd, c.attention_bias)?,
            o_proj: linear(vb.pp("o_proj"), heads * hd, h, c.attention_bias)?,
            q_norm: RmsNorm::load(vb.pp("q_norm"), hd, c.rms_norm_eps)?,
            k_norm: RmsNorm::load(vb.pp("k_norm"), hd, c.rms_norm_eps)?,
            heads,
            kv_heads: kv,
            head_dim: hd,
            cache: None,
            mode: Mode::Generate,
        })
    }

    /// `x` is (tokens, hidden); cos/sin (tokens, head_dim); mask (tokens, cached + tokens).
    fn forward(
        &mut self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        mask: Option<&Tensor>,
    ) -> Result<Tensor> {
        let (n, _) = x.dims2()?;
        let hd = self.head_dim;
        let (q, k, v) = self.project(x, cos, sin)?;
        let q = q.transpose(0, 1)?.contiguous()?;
        let k = k.transpose(0, 1)?.contiguous()?;
        let v = v.transpose(0, 1)?.contiguous()?;
        let (k, v) = match &mut self.cache {
            Some(c) => {
                c.push(&k, &v)?;
                c.filled()?
            }
            None => {
                // Training keeps no cache: it would hold every layer's keys and their graph.
                if self.mode == Mode::Generate {
                    self.cache = Some(Kv::new(k.clone(), v.clone()));
                }
                (k, v)
            }
        };
        let o = chunked::attend(&q, &self.expand(&k)?, &self.expand(&v)?, mask, self.mode)?;
        self.o_proj
            .forward(&o.transpose(0, 1)?.reshape((n, self.heads * hd))?)
    }

    /// The queries and keys (normalised per head, rotated) and the values of `x` (tokens,
    /// hidden), each (tokens, heads, head_dim).
    fn project(&self, x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let (n, _) = x.dims2()?;
        let hd = self.head_dim;
        let (cos, sin) = (cos.unsqueeze(1)?, sin.unsqueeze(1)?);
        let (cos, sin) = (cos.to_dtype(x.dtype())?, sin.to_dtype(x.dtype())?);
        let q = self
            .q_norm
            .forward(&self.q_proj.forward(x)?.reshape((n, self.heads, hd))?)?;
        let k = self
            .k_norm
            .forward(&self.k_proj.forward(x)?.reshape((n, self.kv_heads, hd))?)?;
        let v = self.v_proj.forward(x)?.reshape((n, self.kv_heads, hd))?;
        Ok((
            apply_rotary(&q, &cos, &sin)?,
            apply_rotary(&k, &cos, &sin)?,
            v,
        ))
    }

    /// One new token for each of several sequences: row `b` of `x` (rows, hidden), at the
    /// angles of row `b` of cos/sin, attends to what `caches[b]` holds and itself, and is added
    /// to it. The projections run on all rows at once (the weights stream once for them all).
    fn forward_rows(
        &self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        caches: &mut [&mut Option<Kv>],
    ) -> Result<Tensor> {
        let (n, _) = x.dims2()?;
        let hd = self.head_dim;
        let (q, k, v) = self.project(x, cos, sin)?;
        let mut rows = Vec::with_capacity(n);
        let groups = self.heads / self.kv_heads;
        for (b, cache) in caches.iter_mut().enumerate() {
            let one = |t: &Tensor| t.narrow(0, b, 1)?.transpose(0, 1)?.contiguous();
            let (kb, vb) = (one(&k)?, one(&v)?);
            let kv = match cache.take() {
                Some(mut kv) => {
                    kv.push(&kb, &vb)?;
                    kv
                }
                None => Kv::new(kb, vb),
            };
            let (kb, vb) = kv.filled()?;
            // The query heads that share a key/value head attend together, as rows of one
            // product, so that the keys are not copied once per head.
            let q = q.narrow(0, b, 1)?.reshape((self.kv_heads, groups, hd))?;
            let o = attention(&q, &kb, &vb, None)?;
            rows.push(o.reshape((1, self.heads * hd))?);
            **cache = Some(kv);
        }
        self.o_proj.forward(&Tensor::cat(&rows, 0)?)
    }

    /// Each key/value head repeated for the heads / kv_heads query heads it serves.
    fn expand(&self, t: &Tensor) -> Result<Tensor> {
        let groups = self.heads / self.kv_heads;
        let (kvh, len, d) = t.dims3()?;
        t.unsqueeze(1)?
            .broadcast_as((kvh, groups, len, d))?
            .reshape((kvh * groups, len, d))
    }
}

struct Layer {
    attn: Attention,
    gate: Linear,
    up: Linear,
    down: Linear,
    input_norm: RmsNorm,
    post_norm: RmsNorm,
}

impl Layer {
    fn load(vb: VarBuilder, c: &TextConfig) -> Result<Layer> {
        let (h, i) = (c.hidden_size, c.intermediate_size);
        Ok(Layer {
            attn: Attention::load(vb.pp("self_attn"), c)?,
            gate: linear(vb.pp("mlp.gate_proj"), h, i, false)?,
            up: linear(vb.pp("mlp.up_proj"), h, i, false)?,
            down: linear(vb.pp("mlp.down_proj"), i, h, false)?,
            input_norm: RmsNorm::load(vb.pp("input_layernorm"), h, c.rms_norm_eps)?,
            post_norm: RmsNorm::load(vb.pp("post_attention_layernorm"), h, c.rms_norm_eps)?,
        })
    }

    fn forward(
        &mut self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        mask: Option<&Tensor>,
    ) -> Result<Tensor> {
        let a = self
            .attn
            .forward(&self.input_norm.forward(x)?, cos, sin, mask)?;
        self.mlp(&(x + a)?)
    }

    /// The residual MLP after attention.
    fn mlp(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.post_norm.forward(x)?;
        let m = self.down.forward(&nn::silu_mul(
            &self.gate.forward(&h)?,
            &self.up.forward(&h)?,
        )?)?;
        x + m
    }

    /// One new token for each of several sequences (see [`Attention::forward_rows`]).
    fn forward_rows(
        &self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        caches: &mut [&mut Option<Kv>],
    ) -> Result<Tensor> {
        let a = self
            .attn
            .forward_rows(&self.input_norm.forward(x)?, cos, sin, caches)?;
        self.mlp(&(x + a)?)
    }
}

/// What one sequence has cached for generation: its keys and values, layer by layer.
#[derive(Debug, Default)]
pub struct Cache {
    layers: Vec<Option<Kv>>,
    len: usize,
}

impl Cache {
    /// Tokens cached.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is cached.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Makes room for `tokens` more in every layer at once, so that decoding them copies
    /// nothing (doubling would copy the prompt's keys and values and, for a long prompt, hold
    /// twice its size).
    pub fn reserve(&mut self, tokens: usize) -> Result<()> {
        for kv in self.layers.iter_mut().flatten() {
            kv.reserve(self.len + tokens)?;
        }
        Ok(())
    }

    /// A copy with buffers of its own (a shallow clone would append into the same buffers).
    pub fn fork(&self) -> Result<Cache> {
        let layers = self
            .layers
            .iter()
            .map(|kv| {
                kv.as_ref()
                    .map(|kv| {
                        Ok(Kv {
                            k: kv.k.copy()?,
                            v: kv.v.copy()?,
                            len: kv.len,
                        })
                    })
                    .transpose()
            })
            .collect::<Result<_>>()?;
        Ok(Cache {
            layers,
            len: self.len,
        })
    }

    /// Tokens the buffers of the first layer have room for.
    pub fn capacity(&self) -> usize {
        self.layers
            .iter()
            .flatten()
            .next()
            .map_or(0, |kv| kv.k.dim(1).unwrap_or(0))
    }
}

/// Visual features the decoder adds to the hidden states of image tokens after its first
/// layers (DeepStack).
pub struct DeepStack<'a> {
    /// Indexes of the image tokens among the tokens of this call.
    pub positions: &'a Tensor,
    /// One (image tokens, hidden) tensor per layer, from layer 0 on.
    pub features: &'a [Tensor],
}

/// What every layer of one call shares: the rotary angles and the causal mask.
pub struct Context {
    cos: Tensor,
    sin: Tensor,
    mask: Option<Tensor>,
}

/// The text decoder (`model.language_model`) and `lm_head`.
pub struct TextModel {
    embed: Embedding,
    layers: Vec<Layer>,
    norm: RmsNorm,
    lm_head: Linear,
    config: TextConfig,
    cached: usize,
}

impl TextModel {
    /// Loads the decoder from `vb` (at `model.language_model`) and the head from `head`
    /// (`lm_head`), or ties the head to the embedding.
    pub fn load(
        vb: VarBuilder,
        head: Option<VarBuilder>,
        config: &TextConfig,
    ) -> Result<TextModel> {
        let c = config;
        let table = vb.get((c.vocab_size, c.hidden_size), "embed_tokens.weight")?;
        let lm_head = match head {
            Some(h) => Linear::new(h.get((c.vocab_size, c.hidden_size), "weight")?, None),
            None => Linear::new(table.clone(), None),
        };
        Ok(TextModel {
            embed: Embedding::new(table, c.hidden_size),
            layers: (0..c.num_hidden_layers)
                .map(|i| Layer::load(vb.pp(format!("layers.{i}")), c))
                .collect::<Result<_>>()?,
            norm: RmsNorm::load(vb.pp("norm"), c.hidden_size, c.rms_norm_eps)?,
            lm_head,
            config: c.clone(),
            cached: 0,
        })
    }

    /// The embeddings of `ids` (tokens,) : (tokens, hidden).
    pub fn embed(&self, ids: &Tensor) -> Result<Tensor> {
        self.embed.forward(ids)
    }

    /// The dtype of the weights.
    pub fn embed_dtype(&self) -> DType {
        self.embed.embeddings().dtype()
    }

    /// Tokens in the KV cache.
    pub fn cached(&self) -> usize {
        self.cached
    }

    /// The decoder's linear layers by their checkpoint names (`model.language_model.layers.0.
    /// self_attn.q_proj`, …), for attaching LoRA.
    pub fn linears_mut(&mut self) -> Vec<(String, &mut Linear)> {
        let mut out = Vec::new();
        for (i, l) in self.layers.iter_mut().enumerate() {
            let p = format!("model.language_model.layers.{i}");
            let a = &mut l.attn;
            out.push((format!("{p}.self_attn.q_proj"), &mut a.q_proj));
            out.push((format!("{p}.self_attn.k_proj"), &mut a.k_proj));
            out.push((format!("{p}.self_attn.v_proj"), &mut a.v_proj));
            out.push((format!("{p}.self_attn.o_proj"), &mut a.o_proj));
            out.push((format!("{p}.mlp.gate_proj"), &mut l.gate));
            out.push((format!("{p}.mlp.up_proj"), &mut l.up));
            out.push((format!("{p}.mlp.down_proj"), &mut l.down));
        }
        out
    }

    /// Empties the KV cache.
    pub fn clear_cache(&mut self) {
        for l in &mut self.layers {
            l.attn.cache = None;
        }
        self.cached = 0;
    }

    /// Moves the KV cache out (what a prefill left), leaving the model's empty.
    pub fn take_cache(&mut self) -> Cache {
        let layers = self
            .layers
            .iter_mut()
            .map(|l| l.attn.cache.take())
            .collect();
        Cache {
            layers,
            len: std::mem::take(&mut self.cached),
        }
    }

    /// Makes `cache` the model's own again.
    pub fn put_cache(&mut self, cache: Cache) {
        for (l, kv) in self.layers.iter_mut().zip(cache.layers) {
            l.attn.cache = kv;
        }
        self.cached = cache.len;
    }

    /// One new token for each of several sequences: `embeds` (rows, hidden) at `positions`,
    /// row `b` after what `caches[b]` holds; returns the final hidden states (rows, hidden),
    /// normalised. Each row gives what the same token alone after the same cache gives.
    pub fn step_rows(
        &mut self,
        embeds: &Tensor,
        positions: &[Position],
        caches: &mut [&mut Cache],
    ) -> Result<Tensor> {
        let (cos, sin) = mrope(
            positions,
            self.config.head_dim(),
            self.config.rope_theta(),
            &self.config.mrope_section(),
            embeds.device(),
        )?;
        let mut x = embeds.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            let mut kv: Vec<&mut Option<Kv>> = caches
                .iter_mut()
                .map(|c| {
                    while c.layers.len() <= i {
                        c.layers.push(None);
                    }
                    &mut c.layers[i]
                })
                .collect();
            x = layer.forward_rows(&x, &cos, &sin, &mut kv)?;
        }
        for c in caches.iter_mut() {
            c.len += 1;
        }
        self.norm(&x)
    }

    /// Sets how attention runs and whether the KV cache fills.
    pub fn set_mode(&mut self, mode: Mode) {
        for l in &mut self.layers {
            l.attn.mode = mode;
        }
        self.clear_cache();
    }

    /// The rotary angles and causal mask of `n` tokens at `positions` after what the cache holds.
    pub fn context(&self, positions: &[Position], device: &Device) -> Result<Context> {
        let n = positions.len();
        let (cos, sin) = mrope(
            positions,
            self.config.head_dim(),
            self.config.rope_theta(),
            &self.config.mrope_section(),
            device,
        )?;
        let past = self.cached;
        let mask = if n > 1 {
            let m: Vec<f32> = (0..n)
                .flat_map(|i| {
                    (0..past + n).map(move |j| if j > past + i { f32::NEG_INFINITY } else { 0.0 })
                })
                .collect();
            Some(Tensor::from_vec(m, (n, past + n), device)?)
        } else {
            None
        };
        Ok(Context { cos, sin, mask })
    }

    /// Layers in the decoder.
    pub fn depth(&self) -> usize {
        self.layers.len()
    }

    /// Layer `i` on `x`, then the DeepStack features `tap` added at their positions.
    pub fn layer(
        &mut self,
        i: usize,
        x: &Tensor,
        ctx: &Context,
        tap: Option<(&Tensor, &Tensor)>,
    ) -> Result<Tensor> {
        let x = self.layers[i].forward(x, &ctx.cos, &ctx.sin, ctx.mask.as_ref())?;
        match tap {
            Some((at, f)) => x.index_add(at, &f.to_dtype(x.dtype())?, 0),
            None => Ok(x),
        }
    }

    /// The final norm.
    pub fn norm(&self, x: &Tensor) -> Result<Tensor> {
        self.norm.forward(x)
    }

    /// Runs `embeds` (tokens, hidden) at `positions` after what the cache holds, and returns the
    /// final hidden states (tokens, hidden), normalised.
    pub fn forward(
        &mut self,
        embeds: &Tensor,
        positions: &[Position],
        deepstack: Option<&DeepStack>,
    ) -> Result<Tensor> {
        let ctx = self.context(positions, embeds.device())?;
        let mut x = embeds.clone();
        for i in 0..self.layers.len() {
            let tap = deepstack.and_then(|ds| ds.features.get(i).map(|f| (ds.positions, f)));
            x = self.layer(i, &x, &ctx, tap)?;
        }
        self.cached += positions.len();
        self.norm(&x)
    }

    /// Logits of hidden states (tokens, hidden), in f32.
    pub fn logits(&self, hidden: &Tensor) -> Result<Tensor> {
        self.lm_head.forward(hidden)?.to_dtype(DType::F32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cache holds what was pushed in order whether it doubled or was reserved; after
    /// `reserve(n)` the next n tokens go into the same buffers.
    #[test]
    fn the_cache_keeps_its_tokens_and_reserved_room() {
        let dev = Device::Cpu;
        let tokens = |from: usize, n: usize| {
            Tensor::arange(from as f32, (from + n) as f32, &dev)
                .unwrap()
                .reshape((1, n, 1))
                .unwrap()
        };
        let mut cache = Cache {
            layers: vec![Some(Kv::new(tokens(0, 3), tokens(0, 3))), None],
            len: 3,
        };
        cache.reserve(4).unwrap();
        assert_eq!(cache.capacity(), 7);
        let kv = cache.layers[0].as_mut().unwrap();
        for i in 3..7 {
            kv.push(&tokens(i, 1), &tokens(i, 1)).unwrap();
        }
        assert_eq!(
            kv.k.dim(1).unwrap(),
            7,
            "no growth within the reserved room"
        );
        kv.push(&tokens(7, 2), &tokens(7, 2)).unwrap();
        assert_eq!(
            kv.k.dim(1).unwrap(),
            16,
            "doubles when full, to 16 at least"
        );
        let (k, v) = kv.filled().unwrap();
        let want: Vec<f32> = (0..9).map(|i| i as f32).collect();
        assert_eq!(k.flatten_all().unwrap().to_vec1::<f32>().unwrap(), want);
        assert_eq!(v.flatten_all().unwrap().to_vec1::<f32>().unwrap(), want);
    }
}
